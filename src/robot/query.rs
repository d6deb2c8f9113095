//! The `fk` and `ik` queries of the command line and the Python package: checked input, answers in
//! the frame of joint1 or the world frame.

use nalgebra::{Point3, Vector3};

use super::description::RobotDescription;
use super::kinematics::Kinematics;
use super::reach::{REACH_TOLERANCE_M, Reach};

/// Largest coordinate or angle a query takes (m or rad): beyond it no figure means much, and
/// squares overflow.
pub const LARGEST_INPUT: f64 = 1e6;

/// The end effector and the marker centres at a pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Forward {
    /// The end effector (m).
    pub end_effector: [f64; 3],
    /// Each marker's name and centre (m), in the description's order.
    pub markers: Vec<(String, [f64; 3])>,
}

/// The closest pose to a target within the joint limits.
#[derive(Clone, Debug, PartialEq)]
pub struct Inverse {
    /// Joint angles (rad).
    pub q: Vec<f64>,
    /// Whether the solver converged.
    pub converged: bool,
    /// Whether the pose gets within [`REACH_TOLERANCE_M`] of the target.
    pub reachable: bool,
    /// Distance from the end effector to the target (m).
    pub residual_m: f64,
    /// Solver iterations.
    pub iterations: usize,
}

/// Where positions are measured from: joint1 (`world` false) or the world origin.
fn origin(k: &Kinematics, world: bool) -> Vector3<f64> {
    match world {
        true => Vector3::zeros(),
        false => k.reference_origin(),
    }
}

/// Forward kinematics at `q`; errors say in one line what is wrong with `q`.
pub fn forward(robot: &RobotDescription, q: &[f64], world: bool) -> Result<Forward, String> {
    let k = Kinematics::new(robot);
    if q.len() != k.joint_count() {
        return Err(format!(
            "robot `{}` has {} joints ({}); got {} angles",
            robot.name,
            k.joint_count(),
            robot.joint_names().join(", "),
            q.len()
        ));
    }
    if q.iter()
        .any(|a| !(a.is_finite() && a.abs() <= LARGEST_INPUT))
    {
        return Err(format!(
            "every angle must be a finite number of at most {LARGEST_INPUT} rad"
        ));
    }
    let origin = origin(&k, world);
    let ee = k.end_effector(q).coords - origin;
    let markers = robot
        .markers
        .iter()
        .zip(k.marker_centres(q))
        .map(|(m, c)| (m.name.clone(), (c.coords - origin).into()))
        .collect();
    Ok(Forward {
        end_effector: ee.into(),
        markers,
    })
}

/// The closest pose to `target` with the joints named in `freeze` (names, or `j1`..) held at 0,
/// searched from starts all over the joint ranges; errors say in one line what is wrong.
pub fn inverse(
    robot: &RobotDescription,
    target: &[f64],
    world: bool,
    freeze: &[String],
) -> Result<Inverse, String> {
    let k = Kinematics::new(robot);
    if target.len() != 3
        || target
            .iter()
            .any(|a| !(a.is_finite() && a.abs() <= LARGEST_INPUT))
    {
        return Err(format!(
            "the target must be three finite numbers of at most {LARGEST_INPUT} m"
        ));
    }
    let mut frozen = Vec::new();
    for name in freeze {
        let index = robot
            .joint_index(name)
            .or_else(|| {
                name.strip_prefix('j')
                    .and_then(|n| n.parse::<usize>().ok())
                    .filter(|&n| n >= 1 && n <= robot.joints.len())
                    .map(|n| n - 1)
            })
            .ok_or_else(|| {
                format!(
                    "--freeze {name}: no such joint (the joints are {}, or j1..j{})",
                    robot.joint_names().join(", "),
                    robot.joints.len()
                )
            })?;
        frozen.push(index);
    }
    let goal = Point3::from(Vector3::new(target[0], target[1], target[2]) + origin(&k, world));
    let flags: Vec<bool> = (0..k.joint_count()).map(|i| frozen.contains(&i)).collect();
    let solution = Reach::new(&k, &flags).closest(&goal, Some(&vec![0.0; k.joint_count()]));
    Ok(Inverse {
        reachable: solution.residual <= REACH_TOLERANCE_M,
        q: solution.q,
        converged: solution.converged,
        residual_m: solution.residual,
        iterations: solution.iterations,
    })
}
