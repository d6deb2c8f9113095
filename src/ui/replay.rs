//! `armsight replay FILE.mcap`: the window on a recording, drawn from it (no re-simulation): a
//! timeline over sim time, play / pause, rate, a frame back and forward, loop; the 3D view, the
//! camera panes with their overlays, the readout and the plots at the instant shown.

use bevy::prelude::*;
use bevy::window::PrimaryWindow;
use bevy_egui::{EguiContexts, EguiGlobalSettings, EguiPlugin, EguiPrimaryContextPass, egui};

use super::display::{DisplayPace, DisplayPlugin, WindowOptions, take_screenshot};
use super::pace::Pace;
use super::panes::{draw_shapes, fit_view, panels_root, plots_panel};
use super::seen::{History, PLOT_SPAN_S, Sample, Shape};
use super::view::ViewerPlugin;
use crate::recording::read::Recording;
use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::arm::{ArmPlugin, LinkBody, TargetSphere};
use crate::sim::clock::SimClock;
use crate::sim::frame::{robot_to_bevy_point, robot_to_bevy_transform};
use crate::sim::light::LightPlugin;
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::LatestEstimate;
use crate::sim::restart::RestartPlugin;
use crate::sim::visuals::SceneVisualsPlugin;

/// The rates the replay plays at (sim seconds per wall second).
pub const RATES: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];

/// The recording and where in it the window is.
#[derive(Resource, Debug)]
pub struct Replay {
    /// The recording.
    pub recording: Recording,
    /// The instant shown (s).
    pub time: f64,
    /// Time passes.
    pub playing: bool,
    /// Sim seconds per wall second.
    pub rate: f64,
    /// Start again at the end.
    pub looping: bool,
    /// The status line (a screenshot written).
    pub message: String,
}

impl Replay {
    /// At the recording's start, playing once at 1x.
    pub fn new(recording: Recording) -> Self {
        let start = recording.span().0;
        Self {
            recording,
            time: start,
            playing: true,
            rate: 1.0,
            looping: false,
            message: String::new(),
        }
    }

    /// Moves by `frames` frame pairs (back when negative), pausing.
    pub fn step(&mut self, frames: i64) {
        self.playing = false;
        let joints = &self.recording.joints;
        let i = self.recording.index_at(self.time) as i64 + frames;
        let i = i.clamp(0, joints.len() as i64 - 1) as usize;
        self.time = joints[i].time;
    }

    /// Advances by `wall` seconds of wall time at the rate; at the end it loops or pauses.
    pub fn advance(&mut self, wall: f64) {
        if !self.playing {
            return;
        }
        let (start, end) = self.recording.span();
        self.time += wall * self.rate;
        if self.time > end {
            match self.looping {
                true => self.time = start,
                false => {
                    self.time = end;
                    self.playing = false;
                }
            }
        }
    }

    /// The plots' samples: the last [`PLOT_SPAN_S`] up to the instant shown.
    pub fn history(&self) -> History {
        let mut history = History::default();
        let tracking = &self.recording.tracking;
        for j in self
            .recording
            .joints
            .iter()
            .filter(|j| j.time <= self.time + 1e-9 && j.time >= self.time - PLOT_SPAN_S)
        {
            let distance = tracking
                .binary_search_by(|t| t.time.total_cmp(&j.time))
                .ok()
                .and_then(|i| tracking[i].distance);
            history.samples.push_back(Sample {
                time: j.time,
                joints: j
                    .truth
                    .iter()
                    .zip(&j.estimate)
                    .map(|(t, e)| (e.unwrap_or(f64::NAN), *t))
                    .collect(),
                residual_px: j.residual_px.unwrap_or(f64::NAN),
                distance,
            });
        }
        history
    }
}

/// The camera panes' textures: per camera, the image time shown and its texture.
#[derive(Default)]
struct PaneTextures {
    shown: Vec<Option<u64>>,
    images: Vec<Option<egui::TextureHandle>>,
}

/// An app with a window on a recording (its robot and scenario from the file's attachments, or
/// `robot` and `scenario` when it has none).
pub fn replay_app(
    recording: Recording,
    robot: RobotDescription,
    scenario: Scenario,
    options: WindowOptions,
) -> App {
    let robot = recording.robot.clone().unwrap_or(robot);
    let scenario = recording.scenario.clone().unwrap_or(scenario);
    let mut app = App::new();
    let name = recording
        .path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let plugins = DefaultPlugins
        .set(WindowPlugin {
            primary_window: Some(Window {
                title: format!("armsight replay - {name}"),
                resolution: bevy::window::WindowResolution::new(1600, 900),
                ..default()
            }),
            ..default()
        })
        .build();
    let plugins = super::native_window_plugins(plugins);
    let dt = scenario.timestep();
    app.add_plugins(plugins)
        .insert_resource(RobotModel::new(robot.clone()))
        .insert_resource(ActiveScenario::new(scenario.clone(), &robot))
        .insert_resource(SimClock::new(dt, scenario.steps_per_capture()))
        // Nothing is simulated: the display draws every update, no frame pair is processed.
        .insert_resource(Pace {
            paused: true,
            ..default()
        })
        .init_resource::<LatestEstimate>()
        .insert_resource(options)
        .insert_resource(Replay::new(recording))
        .add_plugins((RestartPlugin, ArmPlugin, SceneVisualsPlugin, LightPlugin))
        .add_plugins(ViewerPlugin)
        .add_plugins(EguiPlugin {
            bindless_mode_array_size: None,
        })
        .insert_resource(EguiGlobalSettings {
            auto_create_primary_context: false,
            ..default()
        })
        .add_plugins(DisplayPlugin)
        .add_systems(Update, (keyboard, advance, pose_arm).chain())
        .add_systems(Last, say_where_at_exit)
        .add_systems(EguiPrimaryContextPass, replay_ui);
    app
}

/// Space plays / pauses, the arrows step a frame pair, Home goes to the start, F12 saves a
/// screenshot.
fn keyboard(
    keys: Res<ButtonInput<KeyCode>>,
    mut replay: ResMut<Replay>,
    mut display: ResMut<DisplayPace>,
    options: Res<WindowOptions>,
) {
    if keys.just_pressed(KeyCode::Space) {
        replay.playing = !replay.playing;
    }
    if keys.just_pressed(KeyCode::ArrowRight) {
        replay.step(1);
    }
    if keys.just_pressed(KeyCode::ArrowLeft) {
        replay.step(-1);
    }
    if keys.just_pressed(KeyCode::Home) {
        replay.time = replay.recording.span().0;
    }
    if keys.just_pressed(KeyCode::F12) {
        replay.message = take_screenshot(&mut display, &options.out);
    }
}

fn advance(time: Res<Time<Real>>, mut replay: ResMut<Replay>) {
    replay.advance(time.delta_secs_f64());
}

/// When the window closes (`--exit-after`), prints what it showed: the instant and its joints.
fn say_where_at_exit(mut exits: MessageReader<AppExit>, replay: Res<Replay>) {
    if exits.read().next().is_none() {
        return;
    }
    let recording = &replay.recording;
    let index = recording.index_at(replay.time);
    if let Some(row) = recording.joints.get(index) {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let estimate: Vec<f64> = row.estimate.iter().map(|e| e.unwrap_or(f64::NAN)).collect();
        println!(
            "replay: t = {:.6} s, frame pair {} of {}, truth {}, estimate {}",
            row.time,
            index + 1,
            recording.joints.len(),
            list(&row.truth),
            list(&estimate)
        );
    }
}

/// Puts the links and the target where the recording has them at the instant shown.
fn pose_arm(
    replay: Res<Replay>,
    model: Res<RobotModel>,
    (mut latest, mut shown): (ResMut<LatestEstimate>, Local<Option<usize>>),
    mut links: Query<(&LinkBody, &mut Transform), Without<TargetSphere>>,
    mut target: Query<(&mut Transform, &mut Visibility), With<TargetSphere>>,
) {
    let recording = &replay.recording;
    let index = recording.index_at(replay.time);
    let Some(joints) = recording.joints.get(index) else {
        return;
    };
    // The frame pairs shown, for `--exit-after`'s line.
    if *shown != Some(index) {
        *shown = Some(index);
        latest.processed += 1;
    }
    if joints.truth.len() != model.kinematics.joint_count() {
        return;
    }
    let pose = model.kinematics.forward(&joints.truth);
    for (link, mut transform) in &mut links {
        if let Some(p) = pose.links.get(link.index) {
            *transform = robot_to_bevy_transform(p);
        }
    }
    let at = recording.tracking_at(replay.time).and_then(|t| t.target);
    for (mut transform, mut visibility) in &mut target {
        match at {
            Some(p) => {
                transform.translation = robot_to_bevy_point(&nalgebra::Point3::from(p));
                *visibility = Visibility::Inherited;
            }
            None => *visibility = Visibility::Hidden,
        }
    }
}

/// The overlay of a recorded circle: its outline and a cross at its centre, labelled unless the
/// marker was seen whole.
fn shapes(circles: &[crate::recording::read::RecordedCircle]) -> Vec<Shape> {
    let mut out = Vec::new();
    for c in circles {
        let colour = [0, 1, 2].map(|i| (c.colour[i] * 255.0).round() as u8);
        out.push(Shape::Circle {
            at: c.centre,
            radius: c.diameter / 2.0,
            width: 1.5,
            colour,
        });
        let label = match c.label.as_str() {
            l if l.ends_with("partly hidden") => "partial",
            l if l.ends_with("hidden") => "hidden",
            _ => "",
        };
        out.push(Shape::Cross {
            at: c.centre,
            label,
            colour,
        });
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn replay_ui(
    mut contexts: EguiContexts,
    mut replay: ResMut<Replay>,
    (model, scenario): (Res<RobotModel>, Res<ActiveScenario>),
    mut textures: Local<PaneTextures>,
    mut view: Query<&mut Camera, With<super::view::OrbitCamera>>,
    window: Query<&Window, With<PrimaryWindow>>,
) -> Result {
    let ctx = contexts.ctx_mut()?.clone();
    let robot = &model.description;
    let mut root = panels_root(&ctx, "armsight replay");
    let (start, end) = replay.recording.span();

    // Transport and the timeline, along the top.
    let top = egui::Panel::top("transport")
        .show(&mut root, |ui| {
            ui.horizontal_wrapped(|ui| {
                let playing = replay.playing;
                if ui
                    .button(if playing { "⏸ pause" } else { "▶ play" })
                    .on_hover_text("space")
                    .clicked()
                {
                    if !playing && replay.time >= end {
                        replay.time = start;
                    }
                    replay.playing = !playing;
                }
                if ui.button("⏮ frame").on_hover_text("left arrow").clicked() {
                    replay.step(-1);
                }
                if ui.button("frame ⏭").on_hover_text("right arrow").clicked() {
                    replay.step(1);
                }
                egui::ComboBox::from_id_salt("rate")
                    .selected_text(format!("rate {}x", replay.rate))
                    .show_ui(ui, |ui| {
                        for rate in RATES {
                            ui.selectable_value(&mut replay.rate, rate, format!("{rate}x"));
                        }
                    });
                ui.checkbox(&mut replay.looping, "loop");
                let index = replay.recording.index_at(replay.time);
                ui.label(format!(
                    "t = {:.3} s of {start:.2} - {end:.2} s   frame pair {} of {}",
                    replay.time,
                    index + 1,
                    replay.recording.joints.len()
                ));
            });
            let mut time = replay.time;
            let width = ui.available_width() - 80.0;
            ui.spacing_mut().slider_width = width.max(100.0);
            if ui
                .add(egui::Slider::new(&mut time, start..=end.max(start + 1e-6)).suffix(" s"))
                .changed()
            {
                replay.time = time;
                replay.playing = false;
            }
            let file = replay.recording.path.display().to_string();
            let note = match &replay.recording.cut_short {
                Some(why) => format!("{file}: cut short ({why}); replayed up to where it ends"),
                None => file,
            };
            ui.label(egui::RichText::new(note).small());
            if !replay.message.is_empty() {
                ui.label(egui::RichText::new(&replay.message).small());
            }
        })
        .response
        .rect
        .height();

    // The plots, along the bottom.
    let history = replay.history();
    let bottom = plots_panel(&mut root, &history, robot, &scenario);

    // The readout at the instant shown, on the left.
    let recording = &replay.recording;
    let index = recording.index_at(replay.time);
    let left = egui::Panel::left("joints")
        .default_size(330.0)
        .show(&mut root, |ui| {
            ui.heading(&scenario.scenario.name);
            ui.label(egui::RichText::new("replay of a recording: nothing is simulated").small());
            ui.separator();
            let Some(row) = recording.joints.get(index) else {
                return;
            };
            ui.label(format!("at t = {:.3} s", row.time));
            let text = |v: Option<f64>, digits: usize| {
                v.map_or("-".to_string(), |v| format!("{v:+.digits$}"))
            };
            egui::Grid::new("joint table").striped(true).show(ui, |ui| {
                for h in ["joint", "command", "true", "estimate", "sigma", "error"] {
                    ui.strong(h);
                }
                ui.end_row();
                for (i, name) in row.name.iter().enumerate() {
                    ui.label(name);
                    ui.monospace(text(row.command.get(i).copied(), 3));
                    ui.monospace(text(row.truth.get(i).copied(), 3));
                    ui.monospace(text(row.estimate.get(i).copied().flatten(), 3));
                    ui.monospace(
                        row.sigma
                            .get(i)
                            .copied()
                            .flatten()
                            .map_or("-".into(), |s| format!("{s:.4}")),
                    );
                    ui.monospace(text(row.error.get(i).copied().flatten(), 4));
                    ui.end_row();
                }
            });
            if let Some(r) = row.residual_px {
                ui.label(format!("fit residual {r:.2} px"));
            }
            if let Some(t) = recording.tracking_at(replay.time) {
                ui.separator();
                let p = |v: Option<[f64; 3]>| {
                    v.map_or("-".to_string(), |p| {
                        format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
                    })
                };
                ui.label(format!(
                    "end effector {} (world, m)",
                    p(Some(t.end_effector))
                ));
                if t.target.is_some() {
                    ui.label(format!("target {}", p(t.target)));
                    ui.label(format!("located {}", p(t.target_located)));
                    if let Some(d) = t.distance {
                        ui.label(format!("end effector to target {d:.4} m"));
                    }
                }
            }
        })
        .response
        .rect
        .width();

    // The camera panes, on the right: the image of the instant shown and what vision saw.
    let cameras = recording.cameras.len();
    textures.shown.resize(cameras, None);
    textures.images.resize(cameras, None);
    for c in 0..cameras {
        let Some((time, png)) = recording.image_at(c, replay.time) else {
            continue;
        };
        if textures.shown[c] == Some(*time) {
            continue;
        }
        if let Ok(image) = image::load_from_memory_with_format(png, image::ImageFormat::Png) {
            let rgba = image.to_rgba8();
            let size = [rgba.width() as usize, rgba.height() as usize];
            let image = egui::ColorImage::from_rgba_unmultiplied(size, rgba.as_raw());
            textures.images[c] =
                Some(ctx.load_texture(format!("replay{c}"), image, egui::TextureOptions::LINEAR));
            textures.shown[c] = Some(*time);
        }
    }
    let right = egui::Panel::right("cameras")
        .default_size(420.0)
        .show(&mut root, |ui| {
            let width = ui.available_width().min(400.0);
            for c in 0..cameras {
                let name = &recording.cameras[c];
                let Some(texture) = textures.images[c].as_ref() else {
                    ui.label(format!("{name}: no image at this instant"));
                    continue;
                };
                let [w, h] = texture.size();
                let shown = textures.shown[c].unwrap_or(0) as f64 / 1e9;
                ui.label(format!("{name} ({w}x{h}), image of t = {shown:.3} s"));
                let size = egui::vec2(width, width * h as f32 / w as f32);
                let response = ui.add(egui::Image::new((texture.id(), size)));
                let circles = recording.circles_at(c, replay.time).unwrap_or(&[]);
                draw_shapes(ui.painter(), response.rect, w as f32, &shapes(circles));
            }
        })
        .response
        .rect
        .width();

    // The 3D view gets the rest of the window.
    if let (Ok(mut camera), Ok(window)) = (view.single_mut(), window.single()) {
        fit_view(&mut camera, window, [left, top, right, bottom]);
    }
    Ok(())
}
