//! The Drive stage: advance the sim clock, command the joints from the scenario, move the target.

use bevy::prelude::*;

use super::arm::{
    DistractorBox, JointCommand, RobotJoint, TargetSphere, distractor_transform, target_translation,
};
use super::clock::SimClock;
use super::model::{ActiveScenario, RobotModel};
use super::restart::{Restart, RestartSet};
use crate::PipelineStage;
use crate::scenario::{Signal, TargetMotion};

/// Adds the Drive stage's systems.
pub struct DrivePlugin;

impl Plugin for DrivePlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(
            FixedUpdate,
            (advance_clock, (command_joints, move_target))
                .chain()
                .in_set(PipelineStage::Drive),
        )
        .add_systems(
            Restart,
            (|mut commands: Commands| {
                commands.remove_resource::<JointOverride>();
                commands.remove_resource::<TargetOverride>();
            })
            .in_set(RestartSet::Clear),
        );
    }
}

/// Joint angles set by hand (the window's sliders, the stepper's commands), in joint order: while
/// present they command the joints, moving each towards its angle at `rate`, in place of the
/// scenario or the controller. Vision goes on estimating from what the cameras see.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct JointOverride {
    /// The angles asked for (rad), within the limits.
    pub angles: Vec<f64>,
    /// The fastest a joint moves towards its angle (rad/s), at most its own speed limit; `None`:
    /// at its speed limit.
    pub rate: Option<f64>,
}

/// The fastest a joint moves towards an angle set by hand (rad/s): slow enough for the cameras to
/// follow it from frame to frame.
pub const MANUAL_RATE: f64 = 1.0;

/// The target's position set by hand (frame of joint1, m): while present the target stays there
/// (its distractor box beside it) in place of the scenario's path.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct TargetOverride {
    /// Where the target is.
    pub position: [f64; 3],
}

/// Counts one more physics step.
pub fn advance_clock(mut clock: ResMut<SimClock>) {
    clock.step += 1;
}

/// Sets each joint's command to the scenario's value at the end of this step, within the joint's
/// limits and speed limit; or, with a [`JointOverride`], towards the angle set by hand. Scenarios
/// driven by the control stage are otherwise left to it.
pub fn command_joints(
    (clock, scenario, model): (Res<SimClock>, Res<ActiveScenario>, Res<RobotModel>),
    manual: Option<Res<JointOverride>>,
    mut joints: Query<(&RobotJoint, &mut JointCommand)>,
) {
    if let Some(manual) = manual {
        for (joint, mut command) in &mut joints {
            let description = &model.description.joints[joint.index];
            let goal = description.clamp(manual.angles.get(joint.index).copied().unwrap_or(0.0));
            let rate = manual.rate.unwrap_or(description.velocity);
            let most = rate.min(description.velocity) * clock.dt;
            let angle = command.angle + (goal - command.angle).clamp(-most, most);
            *command = JointCommand {
                rate: (angle - command.angle) / clock.dt,
                angle,
            };
        }
        return;
    }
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

/// Puts the target (and its distractor box, if any) where the scenario says it is at this time,
/// or where a [`TargetOverride`] puts it.
pub fn move_target(
    (clock, scenario, model): (Res<SimClock>, Res<ActiveScenario>, Res<RobotModel>),
    by_hand: Option<Res<TargetOverride>>,
    mut target: Query<&mut Transform, (With<TargetSphere>, Without<DistractorBox>)>,
    mut distractor: Query<&mut Transform, (With<DistractorBox>, Without<TargetSphere>)>,
) {
    let Some(motion) = &scenario.scenario.target else {
        return;
    };
    if let Some(by_hand) = by_hand {
        let p = by_hand.position;
        let held = TargetMotion {
            x: Signal::Constant(p[0]),
            y: Signal::Constant(p[1]),
            z: Signal::Constant(p[2]),
            ..motion.clone()
        };
        let translation = target_translation(&model, &held, 0.0);
        for mut transform in &mut target {
            transform.translation = translation;
        }
        for mut transform in &mut distractor {
            *transform = distractor_transform(&model, &held, 0.0);
        }
        return;
    }
    let translation = target_translation(&model, motion, clock.time());
    for mut transform in &mut target {
        transform.translation = translation;
    }
    for mut transform in &mut distractor {
        *transform = distractor_transform(&model, motion, clock.time());
    }
}
