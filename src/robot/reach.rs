//! Whether the end effector can reach a point: for reports, the controller and the command line.

use nalgebra::Point3;

use super::kinematics::{IkOptions, Kinematics};

/// Whether an end-effector position (robot frame) can be reached with the frozen joints held at
/// 0: an IK solve from several starts gets within 1 mm. For reports, which judge tracking on the
/// reachable part of a target's path.
pub fn is_reachable(kinematics: &Kinematics, target: &Point3<f64>, frozen: &[bool]) -> bool {
    let options = IkOptions {
        tolerance: 1e-4,
        frozen: (0..frozen.len()).filter(|&i| frozen[i]).collect(),
        ..IkOptions::default()
    };
    let start = vec![0.1; kinematics.joint_count()];
    let start: Vec<f64> = start
        .iter()
        .zip(frozen)
        .map(|(&q, &f)| if f { 0.0 } else { q })
        .collect();
    kinematics.solve_ik(target, &start, &options).residual <= 1e-3
}
