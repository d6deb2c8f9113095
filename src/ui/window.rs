//! The window's panels (egui): transport, the joints by hand, the target by hand, camera panes
//! that show what vision found and estimated, live plots, help, screenshots and recording.

use bevy::prelude::*;
use bevy::window::PrimaryWindow;
use bevy_egui::{EguiContexts, EguiGlobalSettings, EguiPlugin, EguiPrimaryContextPass, egui};

use super::display::{
    DisplayPace, DisplayPlugin, WindowOptions, start_panels_clock, stop_panels_clock,
    take_screenshot,
};
use super::pace::{Pace, PaceStats, Step};
use super::panes::{draw_shapes, fit_view, panels_root, plots_panel};
use super::record::{WindowRecording, WindowRecordingPlugin, restart_recordings, toggle_file};
use super::seen::{
    History, Overlays, Seen, SeenPlugin, class_colours, forget_seen, overlay_shapes, pane_pixels,
};
use super::view::OrbitCamera;
use crate::PipelineStage;
use crate::scenario::{BUILT_IN, Scenario};
use crate::sim::capture::{CameraRig, CurrentFrames};
use crate::sim::clock::SimClock;
use crate::sim::drive::{JointOverride, MANUAL_RATE, TargetOverride};
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::{EstimatedPairs, LatestEstimate, Perception, TargetTracking};
use crate::sim::record::RunRecord;
use crate::sim::restart::restart;

/// The panels' state.
#[derive(Resource, Debug)]
pub struct Panels {
    /// The keyboard help is open.
    pub help: bool,
    /// What the camera panes draw over the images.
    pub overlays: Overlays,
    /// The camera pane shown large, if any.
    pub enlarged: Option<usize>,
    /// Every processed frame pair's camera images are written as PNG.
    pub recording: bool,
    /// The joints' angles for the sliders (rad).
    pub manual_angles: Vec<f64>,
    /// The target's fields (frame of joint1, m).
    pub target_fields: [f64; 3],
    /// The path typed into "open file".
    pub file: String,
    /// The last message for the status line (an error opening a file, a screenshot written).
    pub message: String,
}

/// A restart asked for by the panels, with the scenario to start.
#[derive(Resource, Debug)]
pub struct RestartRequest(pub Scenario);

/// The panels asked to start or stop the MCAP recording.
#[derive(Resource, Debug)]
pub struct ToggleRecording;

/// The egui textures of the camera panes: (version shown, texture) per camera.
#[derive(Default)]
struct PaneTextures {
    version: u64,
    images: Vec<egui::TextureHandle>,
}

/// The window's panels, pacing controls, plots, screenshots and recording.
pub struct PanelsPlugin;

impl Plugin for PanelsPlugin {
    fn build(&self, app: &mut App) {
        let options = app.world().get_resource::<WindowOptions>();
        let live = options.and_then(|o| o.foxglove.clone());
        let file = options.and_then(|o| o.mcap.clone());
        // No bindless textures: the device has WebGL2's features (see `app::render_settings`).
        app.add_plugins(EguiPlugin {
            bindless_mode_array_size: None,
        })
        // The panels draw through a camera of their own, over the 3D view (whose viewport
        // leaves them room), never into the cameras vision works on.
        .insert_resource(EguiGlobalSettings {
            auto_create_primary_context: false,
            ..default()
        })
        .add_plugins(DisplayPlugin)
        .add_plugins(SeenPlugin)
        .add_plugins(WindowRecordingPlugin { live, file })
        .add_systems(PostStartup, init_panels)
        .add_systems(
            FixedUpdate,
            record_frames
                .after(PipelineStage::Estimate)
                .in_set(PipelineStage::Record),
        )
        .add_systems(First, (apply_restart, apply_toggle_recording))
        .add_systems(
            EguiPrimaryContextPass,
            (start_panels_clock, panels_ui, stop_panels_clock).chain(),
        )
        .add_systems(Update, keyboard);
    }
}

fn init_panels(mut commands: Commands, model: Res<RobotModel>, scenario: Res<ActiveScenario>) {
    let n = model.description.joints.len();
    let target = scenario
        .scenario
        .target
        .as_ref()
        .map_or([0.0; 3], |t| t.position(0.0));
    commands.insert_resource(Panels {
        help: false,
        overlays: Overlays::default(),
        enlarged: None,
        recording: false,
        manual_angles: vec![0.0; n],
        target_fields: target,
        file: String::new(),
        message: String::new(),
    });
}

/// Starts a scenario again when the panels ask for it.
fn apply_restart(world: &mut World) {
    let Some(RestartRequest(scenario)) = world.remove_resource::<RestartRequest>() else {
        return;
    };
    restart(world, scenario);
    forget_seen(world);
    restart_recordings(world);
}

/// Starts or stops the MCAP recording when the panels ask.
fn apply_toggle_recording(world: &mut World) {
    if world.remove_resource::<ToggleRecording>().is_none() {
        return;
    }
    let out = world.resource::<WindowOptions>().out.clone();
    let message = toggle_file(world, &out);
    if let Some(mut panels) = world.get_resource_mut::<Panels>() {
        panels.message = message;
    }
}

/// While recording, writes each processed frame pair's camera images as PNG.
fn record_frames(
    frames: Res<CurrentFrames>,
    estimated: Res<EstimatedPairs>,
    panels: Option<Res<Panels>>,
    options: Res<WindowOptions>,
    rig: Option<Res<CameraRig>>,
) {
    let (Some(rig), Some(pair)) = (rig, frames.pairs.last()) else {
        return;
    };
    if !panels.is_some_and(|p| p.recording) || estimated.pairs.is_empty() {
        return;
    }
    let dir = options.out.join("recording");
    if std::fs::create_dir_all(&dir).is_ok() {
        for frame in pair {
            let _ = crate::headless::save_frame(&dir, &rig.specs[frame.camera].name, frame);
        }
    }
}

/// Space pauses, `.` steps a capture period (shift: a physics step), F1 or `?` opens the help,
/// F12 saves a screenshot, R restarts.
fn keyboard(
    keys: Res<ButtonInput<KeyCode>>,
    mut pace: ResMut<Pace>,
    mut panels: Option<ResMut<Panels>>,
    (mut commands, options, scenario): (Commands, Res<WindowOptions>, Res<ActiveScenario>),
    mut contexts: EguiContexts,
    mut display: ResMut<DisplayPace>,
) {
    // Keys typed into a text field are the field's.
    if contexts
        .ctx_mut()
        .is_ok_and(|ctx| ctx.egui_wants_keyboard_input())
    {
        return;
    }
    let shift = keys.pressed(KeyCode::ShiftLeft) || keys.pressed(KeyCode::ShiftRight);
    if keys.just_pressed(KeyCode::Space) {
        pace.paused = !pace.paused;
    }
    if keys.just_pressed(KeyCode::Period) {
        pace.paused = true;
        pace.step = Some(if shift { Step::Physics } else { Step::Capture });
    }
    if let Some(panels) = panels.as_mut() {
        if keys.just_pressed(KeyCode::F1) || (shift && keys.just_pressed(KeyCode::Slash)) {
            panels.help = !panels.help;
        }
        if keys.just_pressed(KeyCode::F12) {
            panels.message = take_screenshot(&mut display, &options.out);
        }
    }
    if keys.just_pressed(KeyCode::KeyR) {
        commands.insert_resource(RestartRequest(scenario.scenario.clone()));
    }
}

#[allow(clippy::too_many_arguments)]
fn panels_ui(
    mut contexts: EguiContexts,
    (mut pace, stats, clock): (ResMut<Pace>, Res<PaceStats>, Res<SimClock>),
    (model, scenario, record, latest): (
        Res<RobotModel>,
        Res<ActiveScenario>,
        Res<RunRecord>,
        Res<LatestEstimate>,
    ),
    (mut panels, seen, history): (Option<ResMut<Panels>>, Res<Seen>, Res<History>),
    (rig, perception): (Option<Res<CameraRig>>, Option<Res<Perception>>),
    tracking: Option<Res<TargetTracking>>,
    (manual, by_hand): (Option<Res<JointOverride>>, Option<Res<TargetOverride>>),
    mut commands: Commands,
    (options, mut display, recording): (
        Res<WindowOptions>,
        ResMut<DisplayPace>,
        Res<WindowRecording>,
    ),
    mut textures: Local<PaneTextures>,
    mut view: Query<&mut Camera, With<OrbitCamera>>,
    window: Query<&Window, With<PrimaryWindow>>,
) -> Result {
    let Some(panels) = panels.as_mut() else {
        return Ok(());
    };
    let ctx = contexts.ctx_mut()?.clone();
    let robot = &model.description;
    let mut root = panels_root(&ctx, "armsight");

    // Transport, along the top.
    let top = egui::Panel::top("transport")
        .show(&mut root, |ui| {
            ui.horizontal_wrapped(|ui| {
                if ui
                    .button(if pace.paused { "▶ run" } else { "⏸ pause" })
                    .on_hover_text("space")
                    .clicked()
                {
                    pace.paused = !pace.paused;
                }
                if ui.button("⏭ step").on_hover_text(". : one capture period").clicked() {
                    pace.paused = true;
                    pace.step = Some(Step::Capture);
                }
                if ui.button("step physics").on_hover_text("shift+. : one physics step").clicked() {
                    pace.paused = true;
                    pace.step = Some(Step::Physics);
                }
                let speeds = [(Some(0.25), "0.25x"), (Some(0.5), "0.5x"), (Some(1.0), "1x"), (Some(2.0), "2x"), (Some(4.0), "4x"), (None, "max")];
                let label = speeds
                    .iter()
                    .find(|(s, _)| *s == pace.speed)
                    .map_or("1x", |(_, l)| *l);
                egui::ComboBox::from_id_salt("speed")
                    .selected_text(format!("speed {label}"))
                    .show_ui(ui, |ui| {
                        for (speed, label) in speeds {
                            ui.selectable_value(&mut pace.speed, speed, label);
                        }
                    });
                ui.checkbox(&mut display.every_update, "draw every update")
                    .on_hover_text("draw the view and the panels every update: smoother, but fewer frame pairs per second on a slow renderer");
                ui.checkbox(&mut pace.real_time, "real time")
                    .on_hover_text("wall-clock time: captures the machine has no time for are skipped (counted)");
                if ui.button("⟲ restart").on_hover_text("R").clicked() {
                    commands.insert_resource(RestartRequest(scenario.scenario.clone()));
                }
                egui::ComboBox::from_id_salt("scenario")
                    .selected_text(scenario.scenario.name.clone())
                    .show_ui(ui, |ui| {
                        for (name, _) in BUILT_IN {
                            if ui.selectable_label(*name == scenario.scenario.name, *name).clicked() {
                                match Scenario::resolve(name, robot) {
                                    Ok(s) => commands.insert_resource(RestartRequest(s)),
                                    Err(e) => panels.message = e.to_string(),
                                }
                            }
                        }
                    });
                ui.add(egui::TextEdit::singleline(&mut panels.file).hint_text("scenario file").desired_width(160.0));
                if ui.button("open").clicked() {
                    match Scenario::resolve(panels.file.trim(), robot) {
                        Ok(s) => commands.insert_resource(RestartRequest(s)),
                        Err(e) => panels.message = e.to_string(),
                    }
                }
                ui.separator();
                let factor = stats
                    .realtime_factor()
                    .map_or("-".to_string(), |f| format!("{f:.2}x"));
                ui.label(format!(
                    "t = {:.2} s   {factor} real time   {} frame pairs{}",
                    clock.time(),
                    latest.processed,
                    if pace.real_time {
                        format!(", {} captures skipped", stats.skipped_captures)
                    } else {
                        String::new()
                    }
                ));
                ui.checkbox(&mut panels.recording, "record frames")
                    .on_hover_text(format!("every processed pair's images into {}", options.out.join("recording").display()));
                let mut mcap = recording.file().is_some();
                if ui
                    .checkbox(&mut mcap, "record MCAP")
                    .on_hover_text(format!("the run from now on into an MCAP file in {} (for Foxglove, Rerun, armsight replay)", options.out.display()))
                    .changed()
                {
                    commands.insert_resource(ToggleRecording);
                }
                if let Some(port) = recording.live_port() {
                    ui.label(format!("live on port {port}"))
                        .on_hover_text("open ws://localhost:PORT in the Foxglove app");
                }
                if ui.button("help").on_hover_text("F1").clicked() {
                    panels.help = !panels.help;
                }
            });
            if !panels.message.is_empty() {
                ui.label(egui::RichText::new(&panels.message).small());
            }
        })
        .response
        .rect
        .height();

    // Live plots, along the bottom.
    let bottom = plots_panel(&mut root, &history, robot, &scenario);

    // Joints and target, on the left.
    let left = egui::Panel::left("joints")
        .default_size(330.0)
        .show(&mut root, |ui| {
            ui.heading(&scenario.scenario.name);
            ui.label(egui::RichText::new(&scenario.scenario.description).small());
            ui.separator();
            // One instant: the newest row with an estimate (its frames' time).
            let row = record.rows.iter().rev().find(|r| r.estimate.is_some());
            match row {
                Some(row) => {
                    ui.label(format!("at t = {:.3} s (the newest frame pair processed)", row.time));
                    let e = row.estimate.as_ref().expect("found with one");
                    egui::Grid::new("joint table").striped(true).show(ui, |ui| {
                        for h in ["joint", "command", "true", "estimate", "sigma", "error"] {
                            ui.strong(h);
                        }
                        ui.end_row();
                        for (i, j) in robot.joints.iter().enumerate() {
                            ui.label(&j.name);
                            ui.monospace(format!("{:+.3}", row.commanded[i]));
                            ui.monospace(format!("{:+.3}", row.truth[i]));
                            ui.monospace(format!("{:+.3}", e.q[i]));
                            ui.monospace(e.sigma[i].map_or("-".into(), |s| format!("{s:.4}")));
                            ui.monospace(format!("{:+.4}", e.q[i] - row.truth[i]));
                            ui.end_row();
                        }
                    });
                    ui.label(format!("fit residual {:.2} px", e.residual_px));
                }
                None => {
                    ui.label("no frame pair processed yet");
                }
            }
            ui.separator();
            let mut manual_on = manual.is_some();
            if ui
                .checkbox(&mut manual_on, "drive the joints by hand")
                .on_hover_text("the sliders command the joints (the scenario or the controller stops); vision goes on estimating")
                .changed()
            {
                if manual_on {
                    // From where the arm is commanded now.
                    if let Some(row) = record.rows.last() {
                        panels.manual_angles.clone_from(&row.commanded);
                    }
                    commands.insert_resource(JointOverride {
                        angles: panels.manual_angles.clone(),
                        rate: Some(MANUAL_RATE),
                    });
                } else {
                    commands.remove_resource::<JointOverride>();
                }
            }
            let mut moved = false;
            for (i, j) in robot.joints.iter().enumerate() {
                let (lo, hi) = j.limits;
                moved |= ui
                    .add_enabled(
                        manual_on,
                        egui::Slider::new(&mut panels.manual_angles[i], lo..=hi).text(&j.name),
                    )
                    .changed();
            }
            if moved && manual_on {
                commands.insert_resource(JointOverride {
                    angles: panels.manual_angles.clone(),
                    rate: Some(MANUAL_RATE),
                });
            }
            if let Some(motion) = &scenario.scenario.target {
                ui.separator();
                let mut hand = by_hand.is_some();
                if ui
                    .checkbox(&mut hand, "move the target by hand")
                    .on_hover_text("drag it in the 3D view (on a plane facing the view; the wheel moves it nearer or further while dragging) or type its place")
                    .changed()
                {
                    if hand {
                        panels.target_fields = motion.position(clock.time());
                        commands.insert_resource(TargetOverride {
                            position: panels.target_fields,
                        });
                    } else {
                        commands.remove_resource::<TargetOverride>();
                    }
                }
                if let Some(by_hand) = &by_hand {
                    panels.target_fields = by_hand.position;
                }
                let mut typed = false;
                ui.horizontal(|ui| {
                    for (axis, value) in ["x", "y", "z"].iter().zip(panels.target_fields.iter_mut()) {
                        ui.label(*axis);
                        typed |= ui
                            .add_enabled(hand, egui::DragValue::new(value).speed(0.02).range(-20.0..=20.0))
                            .changed();
                    }
                });
                if typed && hand {
                    commands.insert_resource(TargetOverride {
                        position: panels.target_fields,
                    });
                }
                let origin = model.kinematics.reference_origin();
                if let Some(p) = tracking.as_ref().and_then(|t| t.track.predict(clock.time())) {
                    let p = p.coords - origin;
                    ui.label(format!("the track predicts it at ({:.2}, {:.2}, {:.2}) now (the ghost)", p.x, p.y, p.z));
                }
            }
        })
        .response
        .rect
        .width();

    // The camera panes, on the right.
    let colours = perception
        .as_ref()
        .map_or(Vec::new(), |p| class_colours(robot, &p.segmenter));
    let target_radius = scenario.scenario.target.as_ref().map_or(0.25, |t| t.radius);
    // What each pane draws over its image, for the pane and its enlarged view.
    let shapes: Vec<Vec<_>> = rig.as_ref().map_or(Vec::new(), |rig| {
        (0..seen.frames.len())
            .map(|c| {
                overlay_shapes(
                    c,
                    &seen,
                    &panels.overlays,
                    &colours,
                    rig,
                    &model,
                    target_radius,
                )
            })
            .collect()
    });
    // New images for the panes only when the window is drawn.
    if display.drawing
        && (textures.version != seen.version || textures.images.len() != seen.frames.len())
    {
        let classes = perception
            .as_ref()
            .filter(|_| panels.overlays.classes)
            .map(|p| (&p.segmenter, colours.as_slice()));
        let k = if panels.enlarged.is_some() { 1 } else { 2 };
        textures.images = seen
            .frames
            .iter()
            .enumerate()
            .map(|(c, f)| {
                let image = egui::ColorImage::from_rgba_unmultiplied(
                    [f.width as usize / k, f.height as usize / k],
                    &pane_pixels(f, k, classes),
                );
                ctx.load_texture(format!("camera{c}"), image, egui::TextureOptions::LINEAR)
            })
            .collect();
        textures.version = seen.version;
    }
    let right = egui::Panel::right("cameras")
        .default_size(420.0)
        .show(&mut root, |ui| {
            ui.horizontal_wrapped(|ui| {
                let mut changed = false;
                changed |= ui
                    .checkbox(&mut panels.overlays.classes, "classes")
                    .changed();
                ui.checkbox(&mut panels.overlays.detections, "centroids, rims");
                ui.checkbox(&mut panels.overlays.estimate, "estimate");
                ui.checkbox(&mut panels.overlays.target, "target");
                if changed {
                    textures.version = u64::MAX;
                }
            });
            let Some(rig) = rig.as_ref() else { return };
            let width = ui.available_width().min(400.0);
            let ids: Vec<egui::TextureId> = textures.images.iter().map(|t| t.id()).collect();
            for (c, texture) in ids.into_iter().enumerate() {
                let spec = &rig.specs[c];
                ui.label(format!(
                    "{} ({}x{}): click to enlarge",
                    spec.name, spec.width, spec.height
                ));
                let size = egui::vec2(width, width * spec.height as f32 / spec.width as f32);
                let response =
                    ui.add(egui::Image::new((texture, size)).sense(egui::Sense::click()));
                if response.clicked() {
                    panels.enlarged = Some(c);
                    textures.version = u64::MAX;
                }
                draw_shapes(
                    ui.painter(),
                    response.rect,
                    spec.width as f32,
                    shapes.get(c).map_or(&[], Vec::as_slice),
                );
            }
        })
        .response
        .rect
        .width();

    // An enlarged camera pane.
    if let Some(c) = panels.enlarged {
        let mut open = true;
        if let (Some(rig), Some(texture)) = (rig.as_ref(), textures.images.get(c).map(|t| t.id())) {
            let spec = &rig.specs[c];
            egui::Window::new(format!("{} (click to close)", spec.name))
                .open(&mut open)
                .default_size([spec.width as f32, spec.height as f32])
                .show(&ctx, |ui| {
                    let size = egui::vec2(spec.width as f32, spec.height as f32);
                    let response =
                        ui.add(egui::Image::new((texture, size)).sense(egui::Sense::click()));
                    draw_shapes(
                        ui.painter(),
                        response.rect,
                        spec.width as f32,
                        shapes.get(c).map_or(&[], Vec::as_slice),
                    );
                    if response.clicked() {
                        panels.enlarged = None;
                        textures.version = u64::MAX;
                    }
                });
        }
        if !open {
            panels.enlarged = None;
            textures.version = u64::MAX;
        }
    }

    if panels.help {
        egui::Window::new("keys")
            .open(&mut panels.help)
            .show(&ctx, |ui| {
                egui::Grid::new("keys").show(ui, |ui| {
                    for (key, what) in [
                        ("space", "pause / run"),
                        (".", "step one capture period (paused)"),
                        ("shift + .", "step one physics step (paused)"),
                        ("R", "restart the scenario"),
                        ("F1 or ?", "this help"),
                        ("F12", "screenshot into the out folder"),
                        (
                            "left drag",
                            "turn the view; on the target (moved by hand): drag it",
                        ),
                        ("wheel", "zoom; while dragging the target: nearer / further"),
                    ] {
                        ui.monospace(key);
                        ui.label(what);
                        ui.end_row();
                    }
                });
            });
    }

    // The 3D view gets the rest of the window: fewer pixels to draw.
    if let (Ok(mut camera), Ok(window)) = (view.single_mut(), window.single()) {
        fit_view(&mut camera, window, [left, top, right, bottom]);
    }
    Ok(())
}
