//! The scene's look: meshes and materials for links, markers, target and ground, and the sun.
//! Shared by the window and by the cameras that render the images vision works on.

use bevy::prelude::*;

use super::RobotModel;
use super::arm::{LinkBody, Marker, SpawnArm, TargetSphere};
use super::frame::robot_to_bevy_transform;
use crate::robot::description::Rgb;

/// The target's colour: orange.
pub const TARGET_COLOUR: Rgb = Rgb(1.0, 0.5, 0.0);

/// Gives every arm entity its mesh and material, and adds the ground and the sun.
pub struct SceneVisualsPlugin;

impl Plugin for SceneVisualsPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(Startup, dress_scene.after(SpawnArm));
    }
}

fn colour(c: Rgb) -> Color {
    Color::srgb(c.0 as f32, c.1 as f32, c.2 as f32)
}

/// Adds meshes and materials to the spawned arm and target, and spawns ground and light.
pub fn dress_scene(
    mut commands: Commands,
    model: Res<RobotModel>,
    links: Query<(Entity, &LinkBody)>,
    markers: Query<(Entity, &Marker)>,
    target: Query<Entity, With<TargetSphere>>,
    scenario: Res<super::ActiveScenario>,
    (mut meshes, mut materials): (ResMut<Assets<Mesh>>, ResMut<Assets<StandardMaterial>>),
) {
    let robot = &model.description;
    let matte = |materials: &mut Assets<StandardMaterial>, c: Rgb| {
        materials.add(StandardMaterial {
            base_color: colour(c),
            perceptual_roughness: 0.8,
            ..default()
        })
    };
    for (entity, link) in &links {
        let d = &robot.links[link.index];
        if d.length <= 0.0 || d.radius <= 0.0 {
            continue;
        }
        // Bevy's cylinder runs along its local y, centred; the link's runs along z from 0.
        let body = commands
            .spawn((
                Mesh3d(meshes.add(Cylinder::new(d.radius as f32, d.length as f32))),
                MeshMaterial3d(matte(&mut materials, d.colour)),
                Transform::from_xyz(0.0, 0.0, d.length as f32 / 2.0)
                    .with_rotation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)),
            ))
            .id();
        commands.entity(entity).add_child(body);
    }
    for (entity, marker) in &markers {
        let d = &robot.markers[marker.index];
        commands.entity(entity).insert((
            Mesh3d(meshes.add(Sphere::new(d.radius as f32).mesh().uv(48, 24))),
            MeshMaterial3d(matte(&mut materials, d.colour)),
        ));
    }
    if let Some(motion) = &scenario.scenario.target {
        for entity in &target {
            commands.entity(entity).insert((
                Mesh3d(meshes.add(Sphere::new(motion.radius as f32).mesh().uv(32, 16))),
                MeshMaterial3d(matte(&mut materials, TARGET_COLOUR)),
            ));
        }
    }
    // Ground: a plane through the robot frame's origin, normal +z.
    commands.spawn((
        Name::new("ground"),
        Mesh3d(meshes.add(Plane3d::new(Vec3::Z, Vec2::splat(40.0)))),
        MeshMaterial3d(matte(&mut materials, Rgb(0.35, 0.35, 0.35))),
        robot_to_bevy_transform(&nalgebra::Isometry3::identity()),
    ));
    // The sun: from high up, to one side, so both cameras see shaded spheres.
    let sun = nalgebra::Isometry3::face_towards(
        &nalgebra::Point3::new(20.0, 10.0, 40.0),
        &nalgebra::Point3::origin(),
        &nalgebra::Vector3::z(),
    );
    // `face_towards` points the pose's +z at the target; Bevy lights shine along their -z.
    let mut transform = robot_to_bevy_transform(&sun);
    transform.rotate_local_y(std::f32::consts::PI);
    commands.spawn((
        Name::new("sun"),
        DirectionalLight {
            illuminance: 3_000.0,
            shadow_maps_enabled: false,
            ..default()
        },
        transform,
    ));
}
