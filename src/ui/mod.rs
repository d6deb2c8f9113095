//! The visual sim: a window with the arm, an orbit camera and a readout of the run.

#[cfg(target_arch = "wasm32")]
pub mod web;

use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;

use crate::PipelineStage;
use crate::app::ArmsightPlugin;
use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::arm::{JointCommand, JointState, RobotJoint};
#[cfg(not(target_arch = "wasm32"))]
use crate::sim::capture::{CameraRig, CaptureCamera};
use crate::sim::clock::SimClock;
use crate::sim::frame::{robot_to_bevy_point, robot_to_bevy_vector};
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::LatestEstimate;
use crate::sim::record::RunRecord;

/// An app with a window that runs `scenario` in real time.
pub fn window_app(robot: RobotDescription, scenario: Scenario) -> App {
    let mut app = App::new();
    app.add_plugins(DefaultPlugins.set(WindowPlugin {
        primary_window: Some(Window {
            title: format!("armsight - {}", scenario.name),
            canvas: Some("#armsight".into()),
            fit_canvas_to_parent: true,
            ..default()
        }),
        ..default()
    }))
    .add_plugins((ArmsightPlugin::new(robot, scenario), ViewerPlugin))
    // A window runs without end: keep the last minute of rows (at 30 frame pairs per second).
    .insert_resource(RunRecord {
        rows: Vec::new(),
        limit: Some(1800),
    });
    app
}

/// The window's camera and readout.
pub struct ViewerPlugin;

impl Plugin for ViewerPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<TruthHistory>()
            .add_systems(Startup, spawn_viewer)
            .add_systems(FixedUpdate, keep_truth.in_set(PipelineStage::Record))
            .add_systems(Update, (orbit_camera, pause_on_space));
        // The browser build shows the readout and the camera images in the page (see `web`).
        #[cfg(not(target_arch = "wasm32"))]
        app.add_systems(PostStartup, spawn_camera_panes)
            .add_systems(Update, update_readout);
    }
}

/// A camera circling a focus point: drag with the left mouse button to turn, scroll to zoom.
#[derive(Component, Clone, Copy, Debug)]
pub struct OrbitCamera {
    /// The point looked at, robot frame.
    pub focus: nalgebra::Point3<f64>,
    /// Distance from the focus (m).
    pub distance: f64,
    /// Angle about the robot's z axis (rad).
    pub yaw: f64,
    /// Angle above the horizontal (rad).
    pub pitch: f64,
}

impl OrbitCamera {
    /// The camera's transform in Bevy's frame.
    pub fn transform(&self) -> Transform {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let eye = self.focus + nalgebra::Vector3::new(cp * cy, cp * sy, sp) * self.distance;
        Transform::from_translation(robot_to_bevy_point(&eye)).looking_at(
            robot_to_bevy_point(&self.focus),
            robot_to_bevy_vector(&nalgebra::Vector3::z()),
        )
    }
}

/// The text in the window's corner.
#[cfg(not(target_arch = "wasm32"))]
#[derive(Component)]
struct Readout;

fn spawn_viewer(mut commands: Commands) {
    let orbit = OrbitCamera {
        focus: nalgebra::Point3::new(0.0, 0.0, 5.0),
        distance: 24.0,
        yaw: -0.6,
        pitch: 0.35,
    };
    // Without the tone-mapping tables (left out of the browser build), no tone mapping there.
    let tonemapping = if cfg!(target_arch = "wasm32") {
        bevy::render::view::Tonemapping::None
    } else {
        bevy::render::view::Tonemapping::default()
    };
    commands.spawn((Camera3d::default(), tonemapping, orbit.transform(), orbit));
    #[cfg(not(target_arch = "wasm32"))]
    commands.spawn((
        Readout,
        Text::new(""),
        TextFont {
            font_size: bevy::text::FontSize::Px(16.0),
            ..default()
        },
        TextColor(Color::BLACK),
        Node {
            position_type: PositionType::Absolute,
            top: Val::Px(10.0),
            left: Val::Px(10.0),
            max_width: Val::Px(640.0),
            ..default()
        },
    ));
}

/// Both capture cameras' images, as picture-in-picture panes along the window's right edge.
#[cfg(not(target_arch = "wasm32"))]
fn spawn_camera_panes(mut commands: Commands, cameras: Query<&CaptureCamera>, rig: Res<CameraRig>) {
    let mut cameras: Vec<_> = cameras.iter().collect();
    cameras.sort_by_key(|c| c.index);
    let pane = 260.0;
    for (slot, camera) in cameras.into_iter().enumerate() {
        let spec = &rig.specs[camera.index];
        let height = pane * spec.height as f32 / spec.width as f32;
        commands
            .spawn(Node {
                position_type: PositionType::Absolute,
                right: Val::Px(10.0),
                top: Val::Px(10.0 + slot as f32 * (height + 34.0)),
                flex_direction: FlexDirection::Column,
                ..default()
            })
            .with_children(|pane_node| {
                pane_node.spawn((
                    Text::new(format!("{} ({}x{})", spec.name, spec.width, spec.height)),
                    TextFont {
                        font_size: bevy::text::FontSize::Px(14.0),
                        ..default()
                    },
                    TextColor(Color::BLACK),
                ));
                pane_node.spawn((
                    ImageNode::new(camera.image.clone()),
                    Node {
                        width: Val::Px(pane),
                        height: Val::Px(height),
                        ..default()
                    },
                ));
            });
    }
}

fn orbit_camera(
    buttons: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    mut cameras: Query<(&mut OrbitCamera, &mut Transform)>,
) {
    for (mut orbit, mut transform) in &mut cameras {
        if buttons.pressed(MouseButton::Left) {
            orbit.yaw -= motion.delta.x as f64 * 0.005;
            orbit.pitch = (orbit.pitch + motion.delta.y as f64 * 0.005).clamp(-1.4, 1.5);
        }
        if scroll.delta.y != 0.0 {
            orbit.distance =
                (orbit.distance * (1.0 - scroll.delta.y as f64 * 0.1)).clamp(5.0, 150.0);
        }
        *transform = orbit.transform();
    }
}

/// Space pauses and resumes the sim.
fn pause_on_space(keys: Res<ButtonInput<KeyCode>>, mut time: ResMut<Time<Virtual>>) {
    if keys.just_pressed(KeyCode::Space) {
        if time.is_paused() {
            time.unpause();
        } else {
            time.pause();
        }
    }
}

/// The readout's text: the scenario, the time, and per joint the command, the truth and vision's
/// estimate with its error; then what vision made of the target.
pub fn readout_text(
    clock: &SimClock,
    scenario: &ActiveScenario,
    model: &RobotModel,
    joints: &[(RobotJoint, JointCommand, JointState)],
    latest: Option<&LatestEstimate>,
    truth: &TruthHistory,
    paused: bool,
) -> String {
    let estimate = latest.and_then(|l| l.estimate.as_ref());
    // The truth at the estimate's frames' time, for its error (frames arrive a little later).
    let truth_then = estimate.and_then(|(t, _)| truth.at(*t));
    let mut text = format!(
        "{}  t = {:.2} s{}\n{}\n\njoint    command    true  estimate   error\n",
        scenario.scenario.name,
        clock.time(),
        if paused { "  (paused)" } else { "" },
        scenario.scenario.description
    );
    for (joint, command, state) in joints {
        let i = joint.index;
        text.push_str(&format!(
            "{:<8} {:>+8.3}  {:>+8.3}",
            model.description.joints[i].name, command.angle, state.angle
        ));
        // The estimate is of frames taken a little earlier; its error is against the truth then.
        if let Some((_, e)) = estimate {
            text.push_str(&format!("  {:>+8.3}", e.q[i]));
            if let Some(angles) = truth_then {
                text.push_str(&format!("  {:>+7.3}", e.q[i] - angles[i]));
            }
        }
        text.push('\n');
    }
    if let Some(latest) = latest {
        text.push_str(&format!("\n{} frame pairs processed", latest.processed));
        if let Some((_, e)) = estimate {
            text.push_str(&format!(", fit residual {:.2} px", e.residual_px));
        }
        if let (Some(p), Some((_, e))) = (
            latest.target.as_ref().and_then(|(_, t)| t.position),
            estimate,
        ) {
            let ee = model.kinematics.end_effector(&e.q);
            text.push_str(&format!(
                "\ntarget seen at ({:.2}, {:.2}, {:.2}), end effector {:.3} m from it (vision)",
                p.x,
                p.y,
                p.z,
                (ee - p).norm()
            ));
        }
    }
    text.push_str("\n\ndrag: turn   scroll: zoom   space: pause");
    text
}

/// The true joint angles of the last few seconds, step by step, for the readout's errors (the
/// estimate shown is of frames taken some steps before). Display only: nothing estimates from it.
#[derive(Resource, Debug, Default)]
pub struct TruthHistory {
    steps: std::collections::VecDeque<(f64, Vec<f64>)>,
}

/// Seconds of truth the readout keeps.
const TRUTH_KEPT_S: f64 = 5.0;

impl TruthHistory {
    /// The true angles at sim time `t`, if still kept.
    pub fn at(&self, t: f64) -> Option<&[f64]> {
        self.steps
            .iter()
            .rev()
            .find(|(time, _)| (time - t).abs() < 1e-9)
            .map(|(_, q)| q.as_slice())
    }
}

fn keep_truth(
    clock: Res<SimClock>,
    joints: Query<(&RobotJoint, &JointCommand, &JointState)>,
    mut history: ResMut<TruthHistory>,
) {
    let angles = joint_rows(&joints)
        .iter()
        .map(|(_, _, s)| s.angle)
        .collect();
    history.steps.push_back((clock.time(), angles));
    while history
        .steps
        .front()
        .is_some_and(|(t, _)| *t < clock.time() - TRUTH_KEPT_S)
    {
        history.steps.pop_front();
    }
}

/// The joints' command and true state, in joint order.
pub fn joint_rows(
    joints: &Query<(&RobotJoint, &JointCommand, &JointState)>,
) -> Vec<(RobotJoint, JointCommand, JointState)> {
    let mut rows: Vec<_> = joints.iter().map(|(j, c, s)| (*j, *c, *s)).collect();
    rows.sort_by_key(|(j, _, _)| j.index);
    rows
}

#[cfg(not(target_arch = "wasm32"))]
fn update_readout(
    (clock, scenario, model): (Res<SimClock>, Res<ActiveScenario>, Res<RobotModel>),
    joints: Query<(&RobotJoint, &JointCommand, &JointState)>,
    (latest, truth): (Option<Res<LatestEstimate>>, Res<TruthHistory>),
    time: Res<Time<Virtual>>,
    mut readout: Query<&mut Text, With<Readout>>,
) {
    let text = readout_text(
        &clock,
        &scenario,
        &model,
        &joint_rows(&joints),
        latest.as_deref(),
        &truth,
        time.is_paused(),
    );
    for mut t in &mut readout {
        t.0.clone_from(&text);
    }
}
