//! ECS glue: the arm's entities, physics, the drive and the record, as plugins around the pure maths.

pub mod arm;
pub mod capture;
pub mod control;
pub mod drive;
pub mod frame;
pub mod light;
pub mod perception;
pub mod physics;
pub mod record;
pub mod visuals;

use bevy::prelude::*;

use crate::PipelinePlugin;
use crate::robot::{Kinematics, RobotDescription};
use crate::scenario::{JointSchedule, Scenario};

/// The robot being simulated: its description and kinematic model.
#[derive(Resource, Clone, Debug)]
pub struct RobotModel {
    /// The description, as loaded.
    pub description: RobotDescription,
    /// The kinematic model built from it.
    pub kinematics: Kinematics,
}

impl RobotModel {
    /// Builds the model of a validated description.
    pub fn new(description: RobotDescription) -> Self {
        let kinematics = Kinematics::new(&description);
        Self {
            description,
            kinematics,
        }
    }
}

/// The scenario being run, resolved against the robot.
#[derive(Resource, Clone, Debug)]
pub struct ActiveScenario {
    /// The scenario, as loaded.
    pub scenario: Scenario,
    /// Its joint motion in the robot's joint order.
    pub schedule: JointSchedule,
}

/// Sim time, counted in fixed physics steps so that it is exact and the same on every run.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct SimClock {
    /// Physics steps completed.
    pub step: u64,
    /// Length of one step (s).
    pub dt: f64,
    /// Steps between two captured frame pairs.
    pub steps_per_capture: u64,
}

impl SimClock {
    /// Sim time (s) at the end of the current step.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Whether the cameras capture at this step.
    pub fn is_capture_step(&self) -> bool {
        self.step.is_multiple_of(self.steps_per_capture)
    }
}

/// Everything needed to simulate a scenario: the stage order, the arm, its physics, the drive and
/// the record. Rendering, windows and capture are added by the front ends.
pub struct SimulationPlugin {
    /// The robot to simulate.
    pub robot: RobotDescription,
    /// The scenario to run.
    pub scenario: Scenario,
}

impl Plugin for SimulationPlugin {
    fn build(&self, app: &mut App) {
        let dt = self.scenario.timestep();
        let step = std::time::Duration::from_secs_f64(dt);
        app.insert_resource(RobotModel::new(self.robot.clone()))
            .insert_resource(ActiveScenario {
                schedule: JointSchedule::new(&self.scenario, &self.robot),
                scenario: self.scenario.clone(),
            })
            .insert_resource(SimClock {
                step: 0,
                dt,
                steps_per_capture: self.scenario.steps_per_capture(),
            })
            .insert_resource(Time::<Fixed>::from_duration(step))
            .add_plugins((
                PipelinePlugin,
                arm::ArmPlugin,
                drive::DrivePlugin,
                physics::PhysicsPlugin { timestep: dt },
                control::ControlPlugin,
                record::RecordPlugin,
            ));
    }
}
