//! The arm's entities: a rigid body per link joined by revolute multibody joints with position
//! motors, a marker entity per sphere, and the target.

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use super::frame::{robot_to_bevy_point, robot_to_bevy_transform};
use super::model::{ActiveScenario, RobotModel};
use super::restart::{Restart, RestartSet};
use crate::scenario::TargetMotion;

/// A link's rigid body; `index` is its place in the robot description's links.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkBody {
    /// Index into the description's links.
    pub index: usize,
}

/// A joint, on the entity of the link it turns; `index` is its place in the description's joints.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct RobotJoint {
    /// Index into the description's joints.
    pub index: usize,
}

/// What a joint's motor is told to do this step.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
pub struct JointCommand {
    /// Target angle (rad).
    pub angle: f64,
    /// Target rate (rad/s), fed forward to the motor.
    pub rate: f64,
}

/// A joint's true state, read back from physics every step. Ground truth: for metrics only.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
pub struct JointState {
    /// Angle (rad), unwrapped so that it is continuous over time.
    pub angle: f64,
    /// Rate (rad/s).
    pub rate: f64,
}

/// A marker sphere, a child of its link's body; `index` is its place in the description's markers.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Marker {
    /// Index into the description's markers.
    pub index: usize,
}

/// The orange target sphere.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct TargetSphere;

/// Everything a scenario's start spawns (the arm, the target, the ground): what a restart removes.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct SceneEntity;

/// The orange box beside the target (the 2020 edition's distractor), when the scenario asks.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct DistractorBox;

/// Spawns the arm and the target at startup.
pub struct ArmPlugin;

impl Plugin for ArmPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(Startup, spawn_arm.in_set(SpawnArm))
            .add_systems(
                Restart,
                (
                    despawn_scene.in_set(RestartSet::Clear),
                    spawn_arm.in_set(SpawnArm).in_set(RestartSet::Spawn),
                ),
            );
    }
}

/// Despawns the arm, the target and everything dressed on them (a restart respawns them).
fn despawn_scene(mut commands: Commands, scene: Query<Entity, With<SceneEntity>>) {
    for entity in &scene {
        commands.entity(entity).despawn();
    }
}

/// The system set the arm is spawned in, so that front ends can dress it after it exists.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub struct SpawnArm;

/// Spawns one rigid body per link at the home pose, joined by motorised revolute multibody joints,
/// with the markers as children of their links, and the target sphere.
pub fn spawn_arm(mut commands: Commands, model: Res<RobotModel>, scenario: Res<ActiveScenario>) {
    let robot = &model.description;
    let home = vec![0.0; robot.joints.len()];
    let pose = model.kinematics.forward(&home);

    let mut bodies = Vec::with_capacity(robot.links.len());
    for (index, link) in robot.links.iter().enumerate() {
        let com = link.centre_of_mass();
        let inertia = link.principal_inertia();
        let is_root = link.name == robot.root;
        let mut entity = commands.spawn((
            Name::new(link.name.clone()),
            SceneEntity,
            LinkBody { index },
            robot_to_bevy_transform(&pose.links[index]),
            if is_root {
                RigidBody::Fixed
            } else {
                RigidBody::Dynamic
            },
            Sleeping::disabled(),
            // So that visible children (meshes, markers) inherit visibility through the link.
            Visibility::default(),
        ));
        if !is_root {
            entity.insert(AdditionalMassProperties::MassProperties(MassProperties {
                local_center_of_mass: Vec3::new(com.x as f32, com.y as f32, com.z as f32),
                mass: link.mass as f32,
                principal_inertia_local_frame: Quat::IDENTITY,
                principal_inertia: Vec3::new(inertia.x as f32, inertia.y as f32, inertia.z as f32),
            }));
        }
        bodies.push(entity.id());
    }

    for (index, joint) in robot.joints.iter().enumerate() {
        let parent = bodies[robot.link_index(&joint.parent).expect("validated")];
        let child = bodies[robot.link_index(&joint.child).expect("validated")];
        let axis = joint.axis_vector();
        let origin = joint.origin_vector();
        let revolute =
            RevoluteJointBuilder::new(Vec3::new(axis.x as f32, axis.y as f32, axis.z as f32))
                .local_anchor1(Vec3::new(origin.x as f32, origin.y as f32, origin.z as f32))
                .local_anchor2(Vec3::ZERO)
                .limits([joint.limits.0 as f32, joint.limits.1 as f32])
                .motor_position(
                    0.0,
                    robot.motor.stiffness as f32,
                    robot.motor.damping as f32,
                )
                .motor_max_force(joint.effort as f32)
                .contacts_enabled(false);
        commands.entity(child).insert((
            RobotJoint { index },
            JointCommand::default(),
            JointState::default(),
            MultibodyJoint::new(parent, revolute),
        ));
    }

    for (index, marker) in robot.markers.iter().enumerate() {
        let link = bodies[robot.link_index(&marker.frame).expect("validated")];
        let offset = marker.offset_vector();
        let child = commands
            .spawn((
                Name::new(format!("{} marker", marker.name)),
                Marker { index },
                Transform::from_xyz(offset.x as f32, offset.y as f32, offset.z as f32),
            ))
            .id();
        commands.entity(link).add_child(child);
    }

    if let Some(target) = &scenario.scenario.target {
        commands.spawn((
            Name::new("target"),
            SceneEntity,
            TargetSphere,
            Transform::from_translation(target_translation(&model, target, 0.0)),
        ));
        if target.distractor_box {
            commands.spawn((
                Name::new("distractor box"),
                SceneEntity,
                DistractorBox,
                distractor_transform(&model, target, 0.0),
            ));
        }
    }
}

/// A point given in the frame of the first joint (where the target's path is given), as a Bevy
/// translation.
fn reference_point_translation(model: &RobotModel, p: [f64; 3]) -> Vec3 {
    let p = model.kinematics.reference_origin() + nalgebra::Vector3::from(p);
    robot_to_bevy_point(&nalgebra::Point3::from(p))
}

/// Where the target is at time `t`, as a Bevy translation.
pub fn target_translation(model: &RobotModel, motion: &TargetMotion, t: f64) -> Vec3 {
    reference_point_translation(model, motion.position(t))
}

/// The distractor box's pose at time `t`: beside the target, turned a little about the vertical so
/// that each camera sees two of its faces.
pub fn distractor_transform(model: &RobotModel, motion: &TargetMotion, t: f64) -> Transform {
    let yaw = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.3);
    let rotation = robot_to_bevy_transform(&nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        yaw,
    ))
    .rotation;
    Transform::from_translation(reference_point_translation(
        model,
        motion.distractor_position(t),
    ))
    .with_rotation(rotation)
}
