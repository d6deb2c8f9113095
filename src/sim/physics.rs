//! The Physics stage: hand the joint commands to the motors, step rapier, read the true joint state.

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use super::arm::{JointCommand, JointState, RobotJoint};
use super::clock::SimClock;
use super::frame::robot_to_bevy_vector;
use super::model::RobotModel;
use super::restart::{Restart, RestartSet};
use crate::PipelineStage;

/// Standard gravity, in the robot frame (m/s^2).
pub const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// Runs bevy_rapier3d inside [`PipelineStage::Physics`] on the fixed timestep.
pub struct PhysicsPlugin {
    /// The fixed physics timestep (s).
    pub timestep: f64,
}

impl Plugin for PhysicsPlugin {
    fn build(&self, app: &mut App) {
        let gravity = robot_to_bevy_vector(&nalgebra::Vector3::from(GRAVITY));
        let mut configuration = RapierConfiguration::new(1.0);
        configuration.gravity = gravity;
        app.add_plugins(
            RapierPhysicsPlugin::<NoUserData>::default()
                .in_fixed_schedule()
                .with_custom_initialization(
                    RapierContextInitialization::InitializeDefaultRapierContext {
                        integration_parameters: IntegrationParameters::default(),
                        rapier_configuration: configuration,
                        broad_phase_optimization_strategy: default(),
                    },
                ),
        )
        .insert_resource(TimestepMode::Fixed {
            dt: self.timestep as f32,
            substeps: 1,
        })
        .add_systems(Restart, timestep_of_clock.in_set(RestartSet::Clear))
        .configure_sets(
            FixedUpdate,
            (
                PhysicsSet::SyncBackend.in_set(PipelineStage::Physics),
                PhysicsSet::StepSimulation.in_set(PipelineStage::Physics),
                PhysicsSet::Writeback.in_set(PipelineStage::Physics),
            ),
        )
        .add_systems(
            FixedUpdate,
            (
                apply_joint_commands.before(PhysicsSet::SyncBackend),
                read_joint_states.after(PhysicsSet::Writeback),
            )
                .in_set(PipelineStage::Physics),
        );
    }
}

/// Steps rapier on the sim clock's timestep (a restart may bring another scenario's).
fn timestep_of_clock(clock: Res<SimClock>, mut mode: ResMut<TimestepMode>) {
    *mode = TimestepMode::Fixed {
        dt: clock.dt as f32,
        substeps: 1,
    };
}

/// Sets each joint motor's target angle and rate from its command.
pub fn apply_joint_commands(
    model: Res<RobotModel>,
    mut joints: Query<(&JointCommand, &mut MultibodyJoint), Changed<JointCommand>>,
) {
    let gains = model.description.motor;
    for (command, mut joint) in &mut joints {
        joint.data.as_mut().set_motor(
            JointAxis::AngX,
            command.angle as f32,
            command.rate as f32,
            gains.stiffness as f32,
            gains.damping as f32,
        );
    }
}

/// Reads each joint's angle and rate from the physics engine's joint coordinates.
pub fn read_joint_states(mut joints: Query<(&RobotJoint, &MultibodyJointState, &mut JointState)>) {
    for (_, state, mut out) in &mut joints {
        let raw = state.coords[JointAxis::AngX as usize] as f64;
        // Keep the angle continuous across the +-pi seam.
        let previous = out.angle;
        let delta = (raw - previous + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        *out = JointState {
            angle: previous + delta,
            rate: state.velocities[JointAxis::AngX as usize] as f64,
        };
    }
}
