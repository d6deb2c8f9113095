//! armsight: a robot-vision simulator on Bevy.
//!
//! A 4-joint arm with coloured marker spheres, watched by two fixed cameras. The pipeline runs as
//! ordered ECS stages on a fixed timestep in sim time ([`PipelineStage`]); the maths behind each
//! stage lives in Bevy-free modules ([`robot`], [`scenario`]) so it can be tested and reused alone.

pub mod app;
pub mod control;
pub mod data_file;
pub mod estimate;
pub mod robot;
pub mod scenario;
pub mod sim;
pub mod vision;

#[cfg(not(target_arch = "wasm32"))]
pub mod headless;
#[cfg(not(target_arch = "wasm32"))]
pub mod recording;
pub mod report;
pub mod rng;
#[cfg(not(target_arch = "wasm32"))]
pub mod sweep;
pub mod ui;

use bevy::prelude::*;

/// The stages of one simulation step, run in this order every fixed timestep.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PipelineStage {
    /// Advance the sim clock; command the joints (from the scenario) and move the target.
    Drive,
    /// Step the physics engine and read the true joint angles back from it.
    Physics,
    /// Render the cameras into images and bring them to the CPU.
    Capture,
    /// Find the coloured spheres in each image.
    Segment,
    /// Triangulate the spheres and estimate the joint angles from them.
    Estimate,
    /// Command the joints from the estimates (closed-loop inverse kinematics).
    Control,
    /// Append this step's results to the run's record.
    Record,
}

/// Orders the [`PipelineStage`]s, once, in the fixed-timestep schedule.
pub struct PipelinePlugin;

impl Plugin for PipelinePlugin {
    fn build(&self, app: &mut App) {
        app.configure_sets(
            FixedUpdate,
            (
                PipelineStage::Drive,
                PipelineStage::Physics,
                PipelineStage::Capture,
                PipelineStage::Segment,
                PipelineStage::Estimate,
                PipelineStage::Control,
                PipelineStage::Record,
            )
                .chain(),
        );
    }
}
