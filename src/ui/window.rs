//! The window's panels (egui): transport, the joints by hand, the target by hand, camera panes
//! that show what vision found and estimated, live plots, help, screenshots and recording.

use std::path::PathBuf;

use bevy::camera::visibility::RenderLayers;
use bevy::camera::{CameraOutputMode, Viewport};
use bevy::prelude::*;
use bevy::render::render_resource::BlendState;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy::window::PrimaryWindow;
use bevy_egui::{
    EguiContexts, EguiGlobalSettings, EguiPlugin, EguiPrimaryContextPass, PrimaryEguiContext, egui,
};
use egui_plot::{Line, Plot, PlotPoints};

use super::OrbitCamera;
use super::pace::{Pace, PaceStats, Step};
use super::seen::{
    History, Overlays, Rgb8, Sample, Seen, SeenPlugin, Shape, class_colours, forget_seen,
    overlay_shapes, pane_pixels,
};
use crate::PipelineStage;
use crate::scenario::{BUILT_IN, Scenario};
use crate::sim::capture::{CameraRig, CurrentFrames};
use crate::sim::clock::SimClock;
use crate::sim::drive::{JointOverride, TargetOverride};
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::{EstimatedPairs, LatestEstimate, Perception, TargetTracking};
use crate::sim::record::RunRecord;
use crate::sim::restart::restart;
use crate::sim::timing::{StageTimes, TimingPlugin};

/// What the window does beyond showing the sim.
#[derive(Resource, Clone, Debug, Default)]
pub struct WindowOptions {
    /// Wall seconds after which the window closes by itself (after a screenshot, if asked).
    pub exit_after: Option<f64>,
    /// Where the screenshot taken at `exit_after` goes.
    pub screenshot: Option<PathBuf>,
    /// Folder for F12's screenshots and the recorded camera frames.
    pub out: PathBuf,
}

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
        app.add_plugins(EguiPlugin::default())
            // The panels draw through a camera of their own, over the 3D view (whose viewport
            // leaves them room), never into the cameras vision works on.
            .insert_resource(EguiGlobalSettings {
                auto_create_primary_context: false,
                ..default()
            })
            .init_resource::<DisplayPace>()
            .add_systems(Startup, spawn_panel_camera)
            .add_systems(First, pace_display)
            .add_plugins(SeenPlugin)
            .add_systems(PostStartup, init_panels)
            .add_systems(
                FixedUpdate,
                record_frames
                    .after(PipelineStage::Estimate)
                    .in_set(PipelineStage::Record),
            )
            .add_systems(First, apply_restart)
            .add_systems(
                EguiPrimaryContextPass,
                (start_panels_clock, panels_ui, stop_panels_clock).chain(),
            )
            .init_resource::<WindowTimes>()
            .add_systems(First, start_update_clock)
            .add_systems(Last, stop_update_clock)
            .add_systems(Update, (keyboard, exit_when_asked));
        if !app.world().contains_resource::<StageTimes>() {
            app.add_plugins(TimingPlugin);
        }
    }
}

/// The camera the panels are drawn through.
#[derive(Component, Clone, Copy, Debug)]
pub struct PanelCamera;

/// How often the window draws its 3D view and panels. On a slow renderer drawing the window
/// costs more than rendering both cameras, so it is drawn only every so often (at most half the
/// wall time goes to it) and the pipeline gets the updates between; every update while paused,
/// while the mouse or a key is in use, or when asked.
#[derive(Resource, Debug, Default)]
pub struct DisplayPace {
    /// This update draws the window.
    pub drawing: bool,
    /// Draw every update (a smoother view, fewer frame pairs per second on a slow renderer).
    pub every_update: bool,
    /// Updates drawn since the first frame pair.
    pub drawn: u64,
    /// Screenshots to take (PNG paths) in the next update, which draws the window.
    pub screenshots: Vec<PathBuf>,
    last_drawn: Option<std::time::Instant>,
    last_cost_s: f64,
    update_started: Option<std::time::Instant>,
}

/// Decides whether this update draws the window (first in each update).
fn pace_display(
    mut display: ResMut<DisplayPace>,
    pace: Res<Pace>,
    (buttons, keys): (Res<ButtonInput<MouseButton>>, Res<ButtonInput<KeyCode>>),
    (motion, scroll): (
        Res<bevy::input::mouse::AccumulatedMouseMotion>,
        Res<bevy::input::mouse::AccumulatedMouseScroll>,
    ),
    mut cameras: Query<&mut Camera, Or<(With<OrbitCamera>, With<PanelCamera>)>>,
    mut commands: Commands,
) {
    let now = std::time::Instant::now();
    // What the last drawn update cost, until this one began.
    if display.drawing
        && let Some(started) = display.update_started
    {
        display.last_cost_s = (now - started).as_secs_f64();
    }
    display.update_started = Some(now);
    let in_use = buttons.get_pressed().next().is_some()
        || keys.get_pressed().next().is_some()
        || motion.delta != Vec2::ZERO
        || scroll.delta != Vec2::ZERO;
    let due = display
        .last_drawn
        .is_none_or(|t| (now - t).as_secs_f64() >= 2.0 * display.last_cost_s);
    // A screenshot is taken of an update that draws the window.
    let asked = !display.screenshots.is_empty();
    for path in std::mem::take(&mut display.screenshots) {
        commands
            .spawn(Screenshot::primary_window())
            .observe(save_to_disk(path));
    }
    display.drawing = display.every_update || pace.paused || in_use || due || asked;
    if display.drawing {
        display.last_drawn = Some(now);
        display.drawn += 1;
    }
    for mut camera in &mut cameras {
        if camera.is_active != display.drawing {
            camera.is_active = display.drawing;
        }
    }
}

fn spawn_panel_camera(mut commands: Commands) {
    commands.spawn((
        Name::new("panels"),
        PanelCamera,
        PrimaryEguiContext,
        Camera2d,
        RenderLayers::none(),
        bevy::render::view::Msaa::Off,
        Camera {
            order: 10,
            output_mode: CameraOutputMode::Write {
                blend_state: Some(BlendState::ALPHA_BLENDING),
                clear_color: ClearColorConfig::None,
            },
            clear_color: ClearColorConfig::Custom(Color::NONE),
            ..default()
        },
    ));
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

/// Saves a screenshot of the window into `out`; returns the status line's message.
fn take_screenshot(display: &mut DisplayPace, out: &std::path::Path) -> String {
    if let Err(e) = std::fs::create_dir_all(out) {
        return format!("{}: {e}", out.display());
    }
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let path = out.join(format!("screenshot-{stamp}.png"));
    display.screenshots.push(path.clone());
    format!("screenshot: {}", path.display())
}

/// Where the window's wall time goes: the main world's updates (the pipeline's fixed steps, the
/// panels) and the rest (rendering the view and the cameras, presenting), since the first pair.
#[derive(Resource, Clone, Debug, Default)]
pub struct WindowTimes {
    /// Updates so far.
    pub updates: u64,
    /// Seconds in the main world's schedules (First to Last).
    pub main_s: f64,
    /// Of those, seconds building the panels.
    pub panels_s: f64,
    /// When the update or the panels now running began.
    started: Option<std::time::Instant>,
    panels_started: Option<std::time::Instant>,
}

impl WindowTimes {
    /// The line `U updates (F per second): main world M ms per update (pipeline P ms, panels
    /// E ms), rendering and presenting R ms`, over `wall` seconds with `pipeline` seconds of
    /// fixed steps.
    pub fn describe(&self, wall: f64, pipeline: f64) -> String {
        let n = self.updates.max(1) as f64;
        let per = |s: f64| s * 1e3 / n;
        format!(
            "{} updates ({:.1} per second): main world {:.1} ms per update (pipeline {:.1} ms, panels {:.1} ms), rendering and presenting {:.1} ms",
            self.updates,
            self.updates as f64 / wall.max(1e-9),
            per(self.main_s),
            per(pipeline),
            per(self.panels_s),
            per((wall - self.main_s).max(0.0)),
        )
    }
}

fn start_update_clock(mut times: ResMut<WindowTimes>) {
    times.started = Some(std::time::Instant::now());
}

fn stop_update_clock(mut times: ResMut<WindowTimes>) {
    if let Some(started) = times.started.take() {
        times.main_s += started.elapsed().as_secs_f64();
        times.updates += 1;
    }
}

fn start_panels_clock(mut times: ResMut<WindowTimes>) {
    times.panels_started = Some(std::time::Instant::now());
}

fn stop_panels_clock(mut times: ResMut<WindowTimes>) {
    if let Some(started) = times.panels_started.take() {
        times.panels_s += started.elapsed().as_secs_f64();
    }
}

/// With `--exit-after`: at that wall time, the screenshot (if asked), then the line
/// `window: N frame pairs in W s (R per second)` and the exit.
fn exit_when_asked(
    options: Res<WindowOptions>,
    latest: Res<LatestEstimate>,
    mut state: Local<(Option<std::time::Instant>, Option<u64>, u32)>,
    mut exit: MessageWriter<AppExit>,
    (mut times, mut stages): (Option<ResMut<WindowTimes>>, Option<ResMut<StageTimes>>),
    mut display: Option<ResMut<DisplayPace>>,
) {
    let Some(after) = options.exit_after else {
        return;
    };
    let started = *state.0.get_or_insert_with(std::time::Instant::now);
    let wall = started.elapsed().as_secs_f64();
    // The frame pairs processed since the first one, over the wall time since then.
    if state.1.is_none() && latest.processed > 0 {
        state.0 = Some(std::time::Instant::now());
        state.1 = Some(latest.processed);
        if let Some(times) = times.as_mut() {
            **times = WindowTimes::default();
        }
        if let Some(stages) = stages.as_mut() {
            **stages = StageTimes::default();
        }
        if let Some(display) = display.as_mut() {
            display.drawn = 0;
        }
    }
    if wall < after {
        return;
    }
    match state.2 {
        0 => {
            if let Some(path) = &options.screenshot {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    let _ = std::fs::create_dir_all(dir);
                }
                if let Some(display) = display.as_mut() {
                    display.screenshots.push(path.clone());
                }
            }
            let first = state.1.unwrap_or(0);
            let pairs = latest.processed.saturating_sub(first);
            println!(
                "window: {pairs} frame pairs in {wall:.1} s ({:.1} per second)",
                pairs as f64 / wall.max(1e-9)
            );
            if let Some(times) = times {
                let pipeline = stages.map_or(0.0, |s| s.total());
                println!("window: {}", times.describe(wall, pipeline));
            }
            if let Some(display) = display {
                println!(
                    "window: drawn {} times ({:.1} per second)",
                    display.drawn,
                    display.drawn as f64 / wall.max(1e-9)
                );
            }
            state.2 = 1;
        }
        // A few frames for the screenshot to be read back and written.
        n if n < 30 => state.2 += 1,
        _ => {
            exit.write(AppExit::Success);
        }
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
    (rig, perception, tracking): (
        Option<Res<CameraRig>>,
        Option<Res<Perception>>,
        Option<Res<TargetTracking>>,
    ),
    (manual, by_hand): (Option<Res<JointOverride>>, Option<Res<TargetOverride>>),
    mut commands: Commands,
    (options, mut display): (Res<WindowOptions>, ResMut<DisplayPace>),
    mut textures: Local<PaneTextures>,
    mut view: Query<&mut Camera, With<OrbitCamera>>,
    window: Query<&Window, With<PrimaryWindow>>,
) -> Result {
    let Some(panels) = panels.as_mut() else {
        return Ok(());
    };
    let ctx = contexts.ctx_mut()?.clone();
    let robot = &model.description;
    let mut root = egui::Ui::new(
        ctx.clone(),
        "armsight".into(),
        egui::UiBuilder::new()
            .layer_id(egui::LayerId::background())
            .max_rect(ctx.viewport_rect()),
    );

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
                ui.checkbox(&mut panels.recording, "● record frames")
                    .on_hover_text(format!("every processed pair's images into {}", options.out.join("recording").display()));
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
    let bottom = egui::Panel::bottom("plots")
        .exact_size(240.0)
        .show(&mut root, |ui| live_plots(ui, &history, robot, &scenario))
        .response
        .rect
        .height();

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
                let shapes = overlay_shapes(
                    c,
                    &seen,
                    &panels.overlays,
                    &colours,
                    rig,
                    &model,
                    target_radius,
                );
                draw_shapes(ui.painter(), response.rect, spec.width as f32, &shapes);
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
                    let shapes = overlay_shapes(
                        c,
                        &seen,
                        &panels.overlays,
                        &colours,
                        rig,
                        &model,
                        target_radius,
                    );
                    draw_shapes(ui.painter(), response.rect, spec.width as f32, &shapes);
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
        let scale = window.scale_factor();
        let (x, y) = ((left * scale) as u32, (top * scale) as u32);
        let (w, h) = (window.physical_width(), window.physical_height());
        let width = w.saturating_sub(x + (right * scale) as u32).max(1);
        let height = h.saturating_sub(y + (bottom * scale) as u32).max(1);
        camera.viewport = Some(Viewport {
            physical_position: UVec2::new(x.min(w - 1), y.min(h - 1)),
            physical_size: UVec2::new(width, height),
            ..default()
        });
    }
    Ok(())
}

/// Draws overlay shapes over a camera pane at `rect` (of an image `width` px wide).
fn draw_shapes(painter: &egui::Painter, rect: egui::Rect, width: f32, shapes: &[Shape]) {
    let scale = rect.width() / width;
    let at = |p: [f64; 2]| rect.min + egui::vec2(p[0] as f32 * scale, p[1] as f32 * scale);
    let rgb = |c: Rgb8| egui::Color32::from_rgb(c[0], c[1], c[2]);
    for shape in shapes {
        match *shape {
            Shape::Dot { at: p, colour } => {
                painter.circle_filled(at(p), scale.max(1.0), rgb(colour));
            }
            Shape::Circle {
                at: p,
                radius,
                width,
                colour,
            } => {
                painter.circle_stroke(at(p), radius as f32 * scale, (width, rgb(colour)));
            }
            Shape::Cross {
                at: p,
                label,
                colour,
            } => {
                let (p, s) = (at(p), 5.0);
                let black = (1.5, egui::Color32::BLACK);
                painter.line_segment([p - egui::vec2(s, 0.0), p + egui::vec2(s, 0.0)], black);
                painter.line_segment([p - egui::vec2(0.0, s), p + egui::vec2(0.0, s)], black);
                painter.text(
                    p + egui::vec2(6.0, -6.0),
                    egui::Align2::LEFT_BOTTOM,
                    label,
                    egui::FontId::proportional(11.0),
                    rgb(colour),
                );
            }
        }
    }
}

/// Per joint estimate against truth and the error, the fit's residual, and in follow scenarios
/// the end effector's distance to the target, over the last [`super::seen::PLOT_SPAN_S`].
fn live_plots(
    ui: &mut egui::Ui,
    history: &History,
    robot: &crate::robot::RobotDescription,
    scenario: &ActiveScenario,
) {
    let estimated: Vec<usize> = (0..robot.joints.len())
        .filter(|&i| {
            scenario.scenario.estimate.is_empty()
                || scenario.scenario.estimate.contains(&robot.joints[i].name)
        })
        .collect();
    let follow = scenario.scenario.is_controlled();
    let plots = estimated.len() + 1 + usize::from(follow);
    let width = (ui.available_width() / plots as f32 - 8.0).max(120.0);
    let height = (ui.available_height() - 8.0).max(80.0);
    let series = |f: &dyn Fn(&Sample) -> f64| -> PlotPoints<'static> {
        history
            .samples
            .iter()
            .map(|s| [s.time, f(s)])
            .collect::<Vec<_>>()
            .into()
    };
    let (truth, estimate, error) = (
        egui::Color32::from_gray(230),
        egui::Color32::from_rgb(240, 90, 50),
        egui::Color32::from_rgb(90, 160, 255),
    );
    let small = |ui: &mut egui::Ui, text: String| {
        ui.label(egui::RichText::new(text).small());
    };
    ui.horizontal(|ui| {
        for &i in &estimated {
            let name = &robot.joints[i].name;
            ui.vertical(|ui| {
                small(ui, format!("{name}: truth (white), estimate (red), rad"));
                Plot::new(format!("joint{i}"))
                    .width(width)
                    .height(height * 0.55 - 16.0)
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        plot.line(Line::new("truth", series(&|s| s.joints[i].1)).color(truth));
                        plot.line(
                            Line::new("estimate", series(&|s| s.joints[i].0)).color(estimate),
                        );
                    });
                small(ui, format!("{name} error (rad)"));
                Plot::new(format!("error{i}"))
                    .width(width)
                    .height(height * 0.45 - 16.0)
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        plot.line(
                            Line::new("error", series(&|s| s.joints[i].0 - s.joints[i].1))
                                .color(error),
                        );
                    });
            });
        }
        ui.vertical(|ui| {
            small(ui, "fit residual (px)".into());
            Plot::new("residual")
                .width(width)
                .height(height - 16.0)
                .allow_scroll(false)
                .show(ui, |plot| {
                    plot.line(Line::new("residual", series(&|s| s.residual_px)).color(error));
                });
        });
        if follow {
            let distance: Vec<[f64; 2]> = history
                .samples
                .iter()
                .filter_map(|s| s.distance.map(|d| [s.time, d]))
                .collect();
            ui.vertical(|ui| {
                small(ui, "end effector to target, true (m)".into());
                Plot::new("distance")
                    .width(width)
                    .height(height - 16.0)
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        plot.line(
                            Line::new("distance", PlotPoints::from(distance)).color(estimate),
                        );
                    });
            });
        }
    });
}
