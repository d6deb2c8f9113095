//! The Drive stage: advance the sim clock, command the joints from the scenario, move the target.

use bevy::prelude::*;

use super::arm::{DistractorBox, JointCommand, RobotJoint, TargetSphere};
use super::frame::{robot_to_bevy_point, robot_to_bevy_transform};
use super::{ActiveScenario, RobotModel, SimClock};
use crate::PipelineStage;
use crate::scenario::TargetMotion;

/// Adds the Drive stage's systems.
pub struct DrivePlugin;

impl Plugin for DrivePlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(
            FixedUpdate,
            (advance_clock, (command_joints, move_target))
                .chain()
                .in_set(PipelineStage::Drive),
        );
    }
}

/// Counts one more physics step.
pub fn advance_clock(mut clock: ResMut<SimClock>) {
    clock.step += 1;
}

/// Sets each joint's command to the scenario's value at the end of this step, within the joint's
/// limits and speed limit. Scenarios driven by the control stage are left to it.
pub fn command_joints(
    clock: Res<SimClock>,
    scenario: Res<ActiveScenario>,
    model: Res<RobotModel>,
    mut joints: Query<(&RobotJoint, &mut JointCommand)>,
) {
    let Some((angles, rates)) = scenario.schedule.command(clock.time()) else {
        return;
    };
    for (joint, mut command) in &mut joints {
        let description = &model.description.joints[joint.index];
        let limit = description.velocity;
        *command = JointCommand {
            angle: description.clamp(angles[joint.index]),
            rate: rates[joint.index].clamp(-limit, limit),
        };
    }
}

/// Puts the target (and its distractor box, if any) where the scenario says it is at this time.
pub fn move_target(
    clock: Res<SimClock>,
    scenario: Res<ActiveScenario>,
    model: Res<RobotModel>,
    mut target: Query<&mut Transform, (With<TargetSphere>, Without<DistractorBox>)>,
    mut distractor: Query<&mut Transform, (With<DistractorBox>, Without<TargetSphere>)>,
) {
    let Some(motion) = &scenario.scenario.target else {
        return;
    };
    let translation = target_translation(&model, motion, clock.time());
    for mut transform in &mut target {
        transform.translation = translation;
    }
    for mut transform in &mut distractor {
        *transform = distractor_transform(&model, motion, clock.time());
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
