//! The record of a run: one row per captured frame pair, which every report reads.

use crate::control::ControlStep;
use crate::estimate::JointEstimate;
use crate::estimate::target::TargetObservation;

/// One recorded instant: the truth, the command, and what vision and the controller made of it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordRow {
    /// Sim time (s).
    pub time: f64,
    /// Commanded joint angles, in joint order (rad).
    pub commanded: Vec<f64>,
    /// True joint angles from physics, in joint order (rad). Ground truth.
    pub truth: Vec<f64>,
    /// End effector position from the true angles, robot frame (m). Ground truth.
    pub end_effector: [f64; 3],
    /// The target's true position, robot frame (m), if there is a target. Ground truth.
    pub target: Option<[f64; 3]>,
    /// What vision made of the frame pair captured at this instant, once it has been processed.
    pub estimate: Option<JointEstimate>,
    /// What vision made of the target in that frame pair, when there is a target.
    pub target_seen: Option<TargetObservation>,
    /// The controller's newest plan at this instant, in controlled scenarios.
    pub control: Option<ControlStep>,
}
