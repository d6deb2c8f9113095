//! The controller's settings and the IK options its solves use.

use super::view::Viewpoints;
use crate::robot::{IkOptions, RobotDescription};

/// Settings of the controller.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Per joint: held at 0 (true) or moved by the controller.
    pub frozen: Vec<bool>,
    /// Fraction of the way from the current pose to the solution moved per control period, on top
    /// of the target's own motion (0 to 1): below 1, so that the motors' lag and the frames'
    /// latency do not make the loop ring.
    pub gain: f64,
    /// Fraction of the arm's lag behind its reference, as the estimate sees it, that is fed back
    /// (0 to 1): 1 corrects the lag at the full `gain`, which rang on a slow arm (all four joints
    /// free, reaching out, the motors at their torque limit); lower corrects steady offsets
    /// while the reference leads.
    pub estimate_gain: f64,
    /// Time constant (s) over which the arm's steady offset from its reference, as the estimate
    /// sees it (the motors sag under gravity, most with the arm reaching out), is learnt and
    /// added to the reference, so that the arm ends on the solution rather than below it
    /// (integral action); 0 turns it off.
    pub offset_time_s: f64,
    /// Damping `l` of the least-squares step (m): keeps steps finite at singular poses.
    pub damping: f64,
    /// Per control period, the largest move of a joint away from its limits through the null space,
    /// as a fraction of its half range (redundant chains only).
    pub null_space_gain: f64,
    /// The cameras watching the target, for a redundant arm to keep out of their lines of sight
    /// to it; `None`: no such pull.
    pub viewpoints: Option<Viewpoints>,
    /// Per joint, the speed the controller commands at most (rad/s): the joint's own limit, or
    /// [`MAX_CONTROL_RATE`] if lower, so that the cameras (30 frames/s) can follow the arm.
    pub velocity_limits: Vec<f64>,
    /// Per joint, the speed commanded at most while the arm changes branch (rad/s): the joint's
    /// own limit, so that a change the limits force is as short as it can be.
    pub swing_velocity_limits: Vec<f64>,
}

impl ControllerConfig {
    /// The defaults for a robot, with the given joints frozen (one flag per joint, as
    /// [`crate::scenario::JointMotion::frozen`] gives them).
    pub fn new(robot: &RobotDescription, frozen: Vec<bool>) -> Self {
        Self {
            frozen,
            gain: 0.35,
            estimate_gain: 0.3,
            offset_time_s: 3.0,
            damping: 0.05,
            null_space_gain: 0.02,
            viewpoints: None,
            velocity_limits: robot
                .joints
                .iter()
                .map(|j| j.velocity.min(MAX_CONTROL_RATE))
                .collect(),
            swing_velocity_limits: robot.joints.iter().map(|j| j.velocity).collect(),
        }
    }
}

impl ControllerConfig {
    /// The IK settings of the controller's solves: from the given pose, no restarts, the frozen
    /// joints held.
    pub(super) fn local_ik(&self) -> IkOptions {
        IkOptions {
            tolerance: 1e-5,
            max_iterations: 30,
            restarts: 0,
            frozen: (0..self.frozen.len()).filter(|&i| self.frozen[i]).collect(),
        }
    }
}

/// The fastest the controller moves a joint (rad/s): several times what following the assignment's target
/// needs (about 0.2 rad/s), and slow enough that no joint turns more than 0.05 rad between frames.
pub const MAX_CONTROL_RATE: f64 = 1.5;

/// Half the range of joint `i` (rad), at least 1e-6.
pub(super) fn half_range(limits: &[(f64, f64)], i: usize) -> f64 {
    let (lo, hi) = limits[i];
    (0.5 * (hi - lo)).max(1e-6)
}
