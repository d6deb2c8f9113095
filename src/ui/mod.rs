//! The visual sim: a window with the arm, an orbit camera and a readout of the run.

use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;

use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::arm::{JointCommand, JointState, RobotJoint};
use crate::sim::capture::{CameraRig, CaptureCamera, CapturePlugin};
use crate::sim::frame::{robot_to_bevy_point, robot_to_bevy_vector};
use crate::sim::light::LightPlugin;
use crate::sim::perception::PerceptionPlugin;
use crate::sim::visuals::SceneVisualsPlugin;
use crate::sim::{ActiveScenario, RobotModel, SimClock, SimulationPlugin};
use crate::vision::CameraSpec;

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
    .insert_resource(ClearColor(Color::srgb(0.62, 0.72, 0.85)))
    .add_plugins((
        CapturePlugin {
            specs: CameraSpec::spec_pair(scenario.capture_width, scenario.capture_height).to_vec(),
        },
        LightPlugin,
        PerceptionPlugin,
        SimulationPlugin { robot, scenario },
        SceneVisualsPlugin,
        ViewerPlugin,
    ));
    app
}

/// The window's camera and readout.
pub struct ViewerPlugin;

impl Plugin for ViewerPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(Startup, spawn_viewer)
            .add_systems(PostStartup, spawn_camera_panes)
            .add_systems(Update, (orbit_camera, update_readout));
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
#[derive(Component)]
struct Readout;

fn spawn_viewer(mut commands: Commands) {
    let orbit = OrbitCamera {
        focus: nalgebra::Point3::new(0.0, 0.0, 5.0),
        distance: 24.0,
        yaw: -0.6,
        pitch: 0.35,
    };
    commands.spawn((Camera3d::default(), orbit.transform(), orbit));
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

fn update_readout(
    clock: Res<SimClock>,
    scenario: Res<ActiveScenario>,
    model: Res<RobotModel>,
    joints: Query<(&RobotJoint, &JointCommand, &JointState)>,
    mut readout: Query<&mut Text, With<Readout>>,
) {
    let mut rows: Vec<_> = joints.iter().collect();
    rows.sort_by_key(|(j, _, _)| j.index);
    let mut text = format!(
        "{}  t = {:.2} s\n{}\n\njoint    command    true\n",
        scenario.scenario.name,
        clock.time(),
        scenario.scenario.description
    );
    for (joint, command, state) in rows {
        text.push_str(&format!(
            "{:<8} {:>+8.3}  {:>+8.3}\n",
            model.description.joints[joint.index].name, command.angle, state.angle
        ));
    }
    text.push_str("\ndrag: turn   scroll: zoom");
    for mut t in &mut readout {
        t.0.clone_from(&text);
    }
}
