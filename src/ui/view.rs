//! The window's 3D view: an orbit camera, the target dragged by hand, and a ghost where the
//! target's track predicts it (seen by the view only, not by the cameras vision works on).

use bevy::camera::visibility::RenderLayers;
use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;

use crate::sim::arm::TargetSphere;
use crate::sim::clock::SimClock;
use crate::sim::drive::TargetOverride;
use crate::sim::frame::{bevy_to_robot_point, robot_to_bevy_point, robot_to_bevy_vector};
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::TargetTracking;
use crate::sim::visuals::LambertMaterial;

/// The window's 3D view: an orbit camera, the target dragged by hand, and a ghost where the
/// target's track predicts it (seen by the view only, not by the cameras vision works on).
pub struct ViewerPlugin;

impl Plugin for ViewerPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<TargetDrag>()
            .add_systems(Startup, spawn_viewer)
            .add_systems(Update, (drag_target, orbit_camera, place_ghost).chain());
    }
}

/// The render layer of what only the window's view shows (the track's ghost).
pub const VIEW_ONLY_LAYER: usize = 1;

/// The target's ghost: where its track predicts it now.
#[derive(Component, Clone, Copy, Debug)]
pub struct TrackGhost;

/// A drag of the target in the 3D view: the depth of its plane along the view's axis.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct TargetDrag {
    /// Whether a drag is under way.
    pub dragging: bool,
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

fn spawn_viewer(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<LambertMaterial>>,
    light: Option<Res<crate::sim::light::SceneLight>>,
) {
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
    commands.spawn((
        Camera3d::default(),
        tonemapping,
        orbit.transform(),
        orbit,
        RenderLayers::from_layers(&[0, VIEW_ONLY_LAYER]),
        // Multisampling triples the view's cost on a software renderer.
        bevy::render::view::Msaa::Off,
    ));
    // The ghost: a pale sphere, smaller than the target, for the view alone.
    let light = light.map(|l| *l).unwrap_or_default();
    commands.spawn((
        Name::new("track ghost"),
        TrackGhost,
        Mesh3d(meshes.add(Sphere::new(0.15).mesh().uv(16, 8))),
        MeshMaterial3d(materials.add(LambertMaterial::new(
            crate::robot::description::Rgb(0.95, 0.95, 0.95),
            &light,
        ))),
        Transform::default(),
        Visibility::Hidden,
        RenderLayers::layer(VIEW_ONLY_LAYER),
    ));
}

/// Moves the ghost to where the target's track predicts the target now.
fn place_ghost(
    clock: Res<SimClock>,
    tracking: Option<Res<TargetTracking>>,
    mut ghost: Query<(&mut Transform, &mut Visibility), With<TrackGhost>>,
) {
    let predicted = tracking.and_then(|t| t.track.predict(clock.time()));
    for (mut transform, mut visibility) in &mut ghost {
        match predicted {
            Some(p) => {
                transform.translation = robot_to_bevy_point(&p);
                *visibility = Visibility::Visible;
            }
            None => *visibility = Visibility::Hidden,
        }
    }
}

/// Where the pointer's ray meets the plane through `point` facing the view: (origin, direction)
/// of the ray in Bevy's frame, and the plane's normal.
fn ray_plane(origin: Vec3, direction: Vec3, point: Vec3, normal: Vec3) -> Option<Vec3> {
    let denominator = direction.dot(normal);
    if denominator.abs() < 1e-6 {
        return None;
    }
    let t = (point - origin).dot(normal) / denominator;
    (t > 0.0).then(|| origin + direction * t)
}

/// With the target moved by hand: a left drag that starts on it moves it on the plane through it
/// facing the view; the wheel while dragging moves it nearer or further.
#[allow(clippy::too_many_arguments)]
fn drag_target(
    buttons: Res<ButtonInput<MouseButton>>,
    scroll: Res<AccumulatedMouseScroll>,
    windows: Query<&Window, With<bevy::window::PrimaryWindow>>,
    cameras: Query<(&Camera, &GlobalTransform), With<OrbitCamera>>,
    target: Query<&Transform, With<TargetSphere>>,
    (mut by_hand, model, scenario): (
        Option<ResMut<TargetOverride>>,
        Res<RobotModel>,
        Res<ActiveScenario>,
    ),
    mut drag: ResMut<TargetDrag>,
) {
    let Some(by_hand) = by_hand.as_mut() else {
        drag.dragging = false;
        return;
    };
    let (Ok(window), Ok((camera, view)), Ok(target)) =
        (windows.single(), cameras.single(), target.single())
    else {
        return;
    };
    let Some(ray) = window
        .cursor_position()
        .and_then(|c| camera.viewport_to_world(view, c).ok())
    else {
        return;
    };
    let radius = scenario.scenario.target.as_ref().map_or(0.25, |t| t.radius) as f32;
    let centre = target.translation;
    if buttons.just_pressed(MouseButton::Left) {
        // On the target: the ray passes within its radius (and a margin) of its centre.
        let to = centre - ray.origin;
        let along = to.dot(*ray.direction);
        let miss = (to - *ray.direction * along).length();
        drag.dragging = along > 0.0 && miss <= radius + 0.4;
    }
    if !buttons.pressed(MouseButton::Left) {
        drag.dragging = false;
        return;
    }
    if !drag.dragging {
        return;
    }
    let normal = *view.forward();
    let mut point = ray_plane(ray.origin, *ray.direction, centre, normal).unwrap_or(centre);
    if scroll.delta.y != 0.0 {
        point += normal * scroll.delta.y * -0.3;
    }
    let p = bevy_to_robot_point(point).coords - model.kinematics.reference_origin();
    by_hand.position = [p.x, p.y, p.z];
}

fn orbit_camera(
    buttons: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    drag: Res<TargetDrag>,
    #[cfg(not(target_arch = "wasm32"))] mut contexts: bevy_egui::EguiContexts,
    mut cameras: Query<(&mut OrbitCamera, &mut Transform)>,
) {
    // The pointer is the panels' or the target's.
    #[cfg(not(target_arch = "wasm32"))]
    if contexts
        .ctx_mut()
        .is_ok_and(|ctx| ctx.is_pointer_over_egui() || ctx.egui_wants_pointer_input())
    {
        return;
    }
    if drag.dragging {
        return;
    }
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
