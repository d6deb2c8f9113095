//! What is being simulated: the robot's model and the scenario, as resources.

use bevy::prelude::*;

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

impl ActiveScenario {
    /// The scenario with its joint schedule for `robot`.
    pub fn new(scenario: Scenario, robot: &RobotDescription) -> Self {
        Self {
            schedule: JointSchedule::new(&scenario, robot),
            scenario,
        }
    }
}
