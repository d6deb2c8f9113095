//! The Drive stage: advance the sim clock, command the joints from the scenario, move the target.

use bevy::prelude::*;

use super::arm::{JointCommand, RobotJoint, TargetSphere};
use super::frame::robot_to_bevy_point;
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

/// Puts the target where the scenario says it is at this time.
pub fn move_target(
    clock: Res<SimClock>,
    scenario: Res<ActiveScenario>,
    model: Res<RobotModel>,
    mut target: Query<&mut Transform, With<TargetSphere>>,
) {
    let Some(motion) = &scenario.scenario.target else {
        return;
    };
    let translation = target_translation(&model, motion, clock.time());
    for mut transform in &mut target {
        transform.translation = translation;
    }
}

/// Where the target is at time `t`, as a Bevy translation (its path is given in the frame of the
/// first joint).
pub fn target_translation(model: &RobotModel, motion: &TargetMotion, t: f64) -> Vec3 {
    let p = model.kinematics.reference_origin() + nalgebra::Vector3::from(motion.position(t));
    robot_to_bevy_point(&nalgebra::Point3::from(p))
}
