//! The Drive stage: advance the sim clock, command the joints from the scenario, move the target.

use bevy::prelude::*;

use super::arm::{
    DistractorBox, JointCommand, RobotJoint, TargetSphere, distractor_transform, target_translation,
};
use super::clock::SimClock;
use super::model::{ActiveScenario, RobotModel};
use crate::PipelineStage;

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
