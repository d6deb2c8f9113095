//! The Control stage: in scenarios that follow the target, the Jacobian controller plans the joint
//! reference from each new vision estimate and commands the motors along it. Thin glue around
//! [`crate::control`]; it reads the vision estimates only, never the physics state.

use bevy::prelude::*;

use super::arm::{JointCommand, RobotJoint};
use super::capture::CameraRig;
use super::clock::SimClock;
use super::drive::JointOverride;
use super::model::{ActiveScenario, RobotModel};
use super::perception::{LatestEstimate, TargetTracking};
use super::restart::{Restart, RestartSet};
use crate::PipelineStage;
use crate::control::{ControlStep, ControllerConfig, JacobianController, TargetAhead, Viewpoints};

/// The controller of a controlled scenario, and what it last did.
#[derive(Resource, Debug)]
pub struct Control {
    /// The controller.
    pub controller: JacobianController,
    /// Frame time of the newest estimate planned from.
    pub used: Option<f64>,
    /// The newest plan.
    pub last: Option<ControlStep>,
    /// Seconds between two frame pairs: the control period.
    pub period: f64,
    /// When the scenario ends (sim s): the branch plan looks no further.
    pub end: f64,
}

/// Adds the Control stage. Needs the perception plugin for its input; without one the arm holds
/// its start pose.
pub struct ControlPlugin;

impl Plugin for ControlPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(PostStartup, setup_control)
            .add_systems(
                Restart,
                (
                    (|mut commands: Commands| commands.remove_resource::<Control>())
                        .in_set(RestartSet::Clear),
                    setup_control.in_set(RestartSet::Setup),
                ),
            )
            .add_systems(FixedUpdate, control_joints.in_set(PipelineStage::Control));
    }
}

/// Builds the controller of a controlled scenario.
pub fn setup_control(
    mut commands: Commands,
    model: Res<RobotModel>,
    scenario: Res<ActiveScenario>,
    clock: Res<SimClock>,
    rig: Option<Res<CameraRig>>,
) {
    if !scenario.scenario.is_controlled() {
        return;
    }
    let robot = &model.description;
    let mut config = ControllerConfig::new(robot, scenario.scenario.joints.frozen(robot));
    // The cameras' places are part of their calibration, which vision uses too.
    config.viewpoints = rig
        .zip(scenario.scenario.target.as_ref())
        .map(|(rig, target)| Viewpoints {
            cameras: rig.calibrations.iter().map(|c| c.position).collect(),
            target_radius: target.radius,
        });
    commands.insert_resource(Control {
        controller: JacobianController::new(robot, config, &vec![0.0; robot.joints.len()]),
        used: None,
        last: None,
        period: clock.capture_period(),
        end: scenario.scenario.duration,
    });
}

/// Plans from a new estimate, if one came, steering for where perception's track puts the target,
/// then commands every joint along the reference for the next physics step.
pub fn control_joints(
    (clock, manual): (Res<SimClock>, Option<Res<JointOverride>>),
    (latest, tracking): (Option<Res<LatestEstimate>>, Option<Res<TargetTracking>>),
    control: Option<ResMut<Control>>,
    mut joints: Query<(&RobotJoint, &mut JointCommand)>,
) {
    let Some(mut control) = control else {
        return;
    };
    // Joints set by hand are the Drive stage's.
    if manual.is_some() {
        return;
    }
    let now = clock.time();
    if let Some((t, estimate)) = latest.as_ref().and_then(|l| l.estimate.as_ref())
        && control.used.is_none_or(|used| *t > used)
    {
        let period = control.period;
        let due = control.controller.path_due(now);
        let end = control.end;
        let target = tracking.map_or_else(TargetAhead::default, |tracking| {
            let track = &tracking.track;
            let target = TargetAhead::predicted(now, period, |t| track.predict(t));
            match track.foresees(now) {
                true => target.foreseen(now, due, end, |times| track.foresee(times)),
                false => target,
            }
        });
        let step = control
            .controller
            .plan(now, period, *t, &estimate.q, target);
        control.used = Some(*t);
        control.last = Some(step);
    }
    // The command is used by the next physics step, which ends one step from now.
    let at = now + clock.dt;
    let angles = control.controller.reference(at);
    let rates = control.controller.reference_rate(at);
    for (joint, mut command) in &mut joints {
        *command = JointCommand {
            angle: angles[joint.index],
            rate: rates[joint.index],
        };
    }
}
