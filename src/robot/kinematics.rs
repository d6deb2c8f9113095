//! Forward kinematics, the analytic position Jacobian and damped-least-squares inverse kinematics.
//!
//! Pure maths on a [`RobotDescription`]: no Bevy. Everything is in the robot's world frame (z up).
//! The chain may be any tree of revolute joints; the Jacobian of a point has a zero column for each
//! joint that does not move it.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use super::description::RobotDescription;

/// The most joints a chain may have (joint sets are kept as bit masks).
pub const MAX_JOINTS: usize = 64;

/// One revolute joint, prepared for fast evaluation.
#[derive(Clone, Debug)]
struct ChainJoint {
    parent: usize,
    child: usize,
    origin: Vector3<f64>,
    axis: Vector3<f64>,
    limits: (f64, f64),
    /// When the axis is a coordinate axis of the parent frame: its index, and +1 or -1 for its
    /// sense. Turning about such an axis mixes two columns of a rotation, far cheaper than a
    /// general axis-angle product (the IK solver's inner loop).
    principal: Option<(usize, f64)>,
}

impl ChainJoint {
    /// `rotation` turned by `angle` about this joint's axis (in `rotation`'s own frame).
    fn turn(&self, rotation: &Matrix3<f64>, angle: f64) -> Matrix3<f64> {
        let Some((k, sense)) = self.principal else {
            return rotation * axis_angle_matrix(&self.axis, angle);
        };
        let (s, c) = super::trig::sin_cos(sense * angle);
        // Right-multiplying by the rotation about axis k mixes the other two columns, a = k + 1
        // and b = k + 2 (mod 3): a' = a c + b s, b' = b c - a s. Written per axis so that the
        // columns stay in registers (storing them at a computed index and reading the matrix
        // back stalled the store-to-load forwarding, a fifth of the IK solver's time).
        let [x, y, z] = [0, 1, 2].map(|i| rotation.column(i).into_owned());
        let columns = match k {
            0 => [x, y * c + z * s, z * c - y * s],
            1 => [x * c - z * s, y, z * c + x * s],
            _ => [x * c + y * s, y * c - x * s, z],
        };
        Matrix3::from_columns(&columns)
    }
}

/// A point fixed to a link: a marker centre or the end effector.
#[derive(Clone, Copy, Debug)]
pub struct LinkPoint {
    /// Index of the link (in the description's order).
    pub link: usize,
    /// Position in the link frame.
    pub offset: Vector3<f64>,
}

/// The kinematic model of a robot, built once from its description.
#[derive(Clone, Debug)]
pub struct Kinematics {
    joints: Vec<ChainJoint>,
    root: usize,
    root_origin: Vector3<f64>,
    link_count: usize,
    /// Per link, the bit mask of the joints between it and the root.
    ancestors: Vec<u64>,
    markers: Vec<LinkPoint>,
    end_effector: LinkPoint,
}

/// The pose of every link and joint at one set of joint angles.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmPose {
    /// World pose of each link frame, in the description's link order.
    pub links: Vec<Isometry3<f64>>,
    /// World position of each joint.
    pub joint_origins: Vec<Point3<f64>>,
    /// World direction of each joint axis (unit).
    pub joint_axes: Vec<Vector3<f64>>,
}

impl Kinematics {
    /// Builds the model of a validated description.
    ///
    /// # Panics
    /// If the description has more than [`MAX_JOINTS`] joints or refers to a missing link; a
    /// description that passed [`RobotDescription::validate`] never does the latter.
    pub fn new(robot: &RobotDescription) -> Self {
        assert!(
            robot.joints.len() <= MAX_JOINTS,
            "at most {MAX_JOINTS} joints"
        );
        let link = |name: &str| {
            robot
                .link_index(name)
                .unwrap_or_else(|| panic!("no link `{name}`: validate the description first"))
        };
        let joints: Vec<ChainJoint> = robot
            .joints
            .iter()
            .map(|j| ChainJoint {
                parent: link(&j.parent),
                child: link(&j.child),
                origin: j.origin_vector(),
                axis: j.axis_vector(),
                limits: j.limits,
                principal: {
                    let a = j.axis_vector();
                    (0..3).find_map(|k| {
                        let others = (0..3).filter(|&i| i != k).all(|i| a[i] == 0.0);
                        (others && a[k].abs() == 1.0).then(|| (k, a[k].signum()))
                    })
                },
            })
            .collect();
        let mut ancestors = vec![0u64; robot.links.len()];
        for (i, j) in joints.iter().enumerate() {
            ancestors[j.child] = ancestors[j.parent] | (1 << i);
        }
        let point = |frame: &str, offset: Vector3<f64>| LinkPoint {
            link: link(frame),
            offset,
        };
        Self {
            root: link(&robot.root),
            root_origin: Vector3::new(
                robot.root_origin.0,
                robot.root_origin.1,
                robot.root_origin.2,
            ),
            link_count: robot.links.len(),
            ancestors,
            markers: robot
                .markers
                .iter()
                .map(|m| point(&m.frame, m.offset_vector()))
                .collect(),
            end_effector: point(
                &robot.end_effector.frame,
                robot.end_effector.offset_vector(),
            ),
            joints,
        }
    }

    /// Number of joints.
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// Joint limits, in joint order.
    pub fn limits(&self) -> Vec<(f64, f64)> {
        self.joints.iter().map(|j| j.limits).collect()
    }

    /// The marker centres as link points, in the description's marker order.
    pub fn marker_points(&self) -> &[LinkPoint] {
        &self.markers
    }

    /// The end effector as a link point.
    pub fn end_effector_point(&self) -> LinkPoint {
        self.end_effector
    }

    /// The marker that stands for the end effector: the one on the end effector's link nearest to
    /// it, if any.
    pub fn end_effector_marker(&self) -> Option<usize> {
        self.markers
            .iter()
            .enumerate()
            .filter(|(_, m)| m.link == self.end_effector.link)
            .min_by(|(_, a), (_, b)| {
                let da = (a.offset - self.end_effector.offset).norm();
                let db = (b.offset - self.end_effector.offset).norm();
                da.total_cmp(&db)
            })
            .map(|(i, _)| i)
    }

    /// World position of the first joint: the origin of the frame that the assignment's `K(q)` and the target
    /// trajectory are written in (the first joint is mounted on the fixed root, so this is constant).
    pub fn reference_origin(&self) -> Vector3<f64> {
        match self.joints.first() {
            Some(j) if j.parent == self.root => self.root_origin + j.origin,
            _ => self.root_origin,
        }
    }

    /// Poses of all links and joints at joint angles `q` (one per joint, in joint order).
    ///
    /// # Panics
    /// If `q` has the wrong length.
    pub fn forward(&self, q: &[f64]) -> ArmPose {
        assert_eq!(q.len(), self.joints.len(), "one angle per joint");
        let mut links = vec![Isometry3::identity(); self.link_count];
        links[self.root] = Isometry3::from_parts(
            Translation3::from(self.root_origin),
            UnitQuaternion::identity(),
        );
        let mut joint_origins = Vec::with_capacity(self.joints.len());
        let mut joint_axes = Vec::with_capacity(self.joints.len());
        for (j, &angle) in self.joints.iter().zip(q) {
            let parent = links[j.parent];
            let origin = parent * Point3::from(j.origin);
            let axis = parent.rotation * j.axis;
            let rotation = parent.rotation
                * UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(j.axis), angle);
            links[j.child] = Isometry3::from_parts(Translation3::from(origin.coords), rotation);
            joint_origins.push(origin);
            joint_axes.push(axis);
        }
        ArmPose {
            links,
            joint_origins,
            joint_axes,
        }
    }

    /// World position of a link point in a computed pose.
    pub fn point(&self, pose: &ArmPose, point: LinkPoint) -> Point3<f64> {
        pose.links[point.link] * Point3::from(point.offset)
    }

    /// World positions of all marker centres at `q`, in marker order.
    pub fn marker_centres(&self, q: &[f64]) -> Vec<Point3<f64>> {
        let pose = self.forward(q);
        self.markers.iter().map(|&m| self.point(&pose, m)).collect()
    }

    /// World position of the end effector at `q`.
    pub fn end_effector(&self, q: &[f64]) -> Point3<f64> {
        let pose = self.forward(q);
        self.point(&pose, self.end_effector)
    }

    /// The analytic position Jacobian (3 x n, as n columns) of a link point in a computed pose:
    /// column i is `a_i x (p - o_i)` for each joint i between the point's link and the root, zero
    /// for the others.
    pub fn jacobian(&self, pose: &ArmPose, point: LinkPoint) -> Vec<Vector3<f64>> {
        let p = self.point(pose, point);
        let ancestors = self.ancestors[point.link];
        (0..self.joints.len())
            .map(|i| {
                if ancestors & (1 << i) != 0 {
                    pose.joint_axes[i].cross(&(p - pose.joint_origins[i]))
                } else {
                    Vector3::zeros()
                }
            })
            .collect()
    }

    /// Position of a link point and its Jacobian at `q`, written into `columns`, without allocating.
    /// This is the inner loop of the IK solver.
    pub fn point_and_jacobian(
        &self,
        q: &[f64],
        point: LinkPoint,
        columns: &mut [Vector3<f64>],
    ) -> Point3<f64> {
        let n = self.joints.len();
        debug_assert_eq!(q.len(), n);
        debug_assert_eq!(columns.len(), n);
        let ancestors = self.ancestors[point.link];
        // The joints between the point's link and the root form a chain, in joint order (each
        // one's parent is the previous one's child), so one running frame walks it.
        // The axes go straight into the columns; the origins into a small buffer on the stack (on
        // the heap only for long chains), since zeroing a buffer sized for MAX_JOINTS cost more
        // than the rest of this function.
        const INLINE: usize = 8;
        let mut inline = [Vector3::zeros(); INLINE];
        let mut heap;
        let origins: &mut [Vector3<f64>] = if n <= INLINE {
            &mut inline[..n]
        } else {
            heap = vec![Vector3::zeros(); n];
            &mut heap
        };
        let mut rotation = Matrix3::identity();
        let mut position = self.root_origin;
        for (i, (j, column)) in self.joints.iter().zip(columns.iter_mut()).enumerate() {
            if ancestors & (1 << i) == 0 {
                *column = Vector3::zeros();
                continue;
            }
            position += rotation * j.origin;
            origins[i] = position;
            *column = match j.principal {
                Some((k, sense)) => rotation.column(k) * sense,
                None => rotation * j.axis,
            };
            rotation = j.turn(&rotation, q[i]);
        }
        let p = position + rotation * point.offset;
        for (i, column) in columns.iter_mut().enumerate() {
            if ancestors & (1 << i) != 0 {
                *column = column.cross(&(p - origins[i]));
            }
        }
        Point3::from(p)
    }
}

/// The solution of `a y = b` for a symmetric positive definite 3 x 3 `a` (the solver's every
/// iteration), by the adjugate: independent products and a single division, where a Cholesky
/// factorisation is a chain of three square roots and nine divisions, each waiting on the last;
/// `None` when `a` is not positive definite (Sylvester's test) or the result is not finite.
#[inline]
fn solve_spd3(a: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let (a00, a10, a20) = (a[(0, 0)], a[(1, 0)], a[(2, 0)]);
    let (a11, a21, a22) = (a[(1, 1)], a[(2, 1)], a[(2, 2)]);
    // Cofactors of the symmetric matrix.
    let c00 = a11 * a22 - a21 * a21;
    let c10 = a20 * a21 - a10 * a22;
    let c20 = a10 * a21 - a11 * a20;
    let c11 = a00 * a22 - a20 * a20;
    let c21 = a10 * a20 - a00 * a21;
    let c22 = a00 * a11 - a10 * a10;
    let det = a00 * c00 + a10 * c10 + a20 * c20;
    if !(a00 > 0.0 && c22 > 0.0 && det > 0.0) {
        return None;
    }
    let inv = 1.0 / det;
    let y = Vector3::new(
        (c00 * b.x + c10 * b.y + c20 * b.z) * inv,
        (c10 * b.x + c11 * b.y + c21 * b.z) * inv,
        (c20 * b.x + c21 * b.y + c22 * b.z) * inv,
    );
    y.iter().all(|v| v.is_finite()).then_some(y)
}

/// Rotation matrix of `angle` about a unit `axis` (Rodrigues).
fn axis_angle_matrix(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = super::trig::sin_cos(angle);
    let k = Matrix3::new(
        0.0, -axis.z, axis.y, //
        axis.z, 0.0, -axis.x, //
        -axis.y, axis.x, 0.0,
    );
    Matrix3::identity() * c + k * s + axis * axis.transpose() * (1.0 - c)
}

/// The IK solver's first damping, as a fraction of the largest diagonal entry of J J^T.
const INITIAL_DAMPING: f64 = 0.1;

/// The scratch space of one IK solve, one entry per joint in each.
struct Workspace<'a> {
    free: &'a mut [bool],
    start: &'a mut [f64],
    q: &'a mut [f64],
    best: &'a mut [f64],
    trial: &'a mut [f64],
    columns: &'a mut [Vector3<f64>],
    trial_columns: &'a mut [Vector3<f64>],
}

impl<'a> Workspace<'a> {
    /// The workspace of an `n`-joint solve, cut from buffers of at least `4 n` angles, `2 n`
    /// vectors and `n` flags.
    fn split(
        n: usize,
        angles: &'a mut [f64],
        vectors: &'a mut [Vector3<f64>],
        free: &'a mut [bool],
    ) -> Self {
        let (start, rest) = angles.split_at_mut(n);
        let (q, rest) = rest.split_at_mut(n);
        let (best, rest) = rest.split_at_mut(n);
        let (columns, trial_columns) = vectors.split_at_mut(n);
        Workspace {
            free: &mut free[..n],
            start,
            q,
            best,
            trial: &mut rest[..n],
            columns,
            trial_columns: &mut trial_columns[..n],
        }
    }
}

/// Settings of the damped-least-squares (Levenberg-Marquardt) IK solver.
#[derive(Clone, Debug, PartialEq)]
pub struct IkOptions {
    /// Stop once the end effector is this close to the target (m).
    pub tolerance: f64,
    /// Iterations allowed per start.
    pub max_iterations: usize,
    /// Extra starts, spread over the joint ranges, tried when a start ends in a local minimum.
    pub restarts: usize,
    /// Joints held at their start value (e.g. joint2 in task 3.2), by joint index.
    pub frozen: Vec<usize>,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-9,
            max_iterations: 100,
            restarts: 8,
            frozen: Vec::new(),
        }
    }
}

/// The outcome of an IK solve.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint angles, always within limits; the best found when not converged.
    pub q: Vec<f64>,
    /// Whether the residual reached the tolerance.
    pub converged: bool,
    /// Iterations used, over all starts.
    pub iterations: usize,
    /// Distance from the end effector to the target at `q` (m).
    pub residual: f64,
}

impl Kinematics {
    /// Joint angles that put the end effector on `target` (world frame), starting from `q0`.
    ///
    /// Damped least squares with adaptive damping (Levenberg-Marquardt), every step clamped into the
    /// joint limits. When a start stalls in a local minimum (for example at a limit) the solver tries
    /// further starts spread over the joint ranges; it returns the best pose found. For a target out
    /// of reach this is the closest reachable pose within limits, with `converged == false`.
    pub fn solve_ik(&self, target: &Point3<f64>, q0: &[f64], options: &IkOptions) -> IkSolution {
        let n = self.joints.len();
        assert_eq!(q0.len(), n, "one start angle per joint");
        // Scratch space on the stack for chains up to INLINE joints (this runs thousands of
        // times a second in the controller and the benchmarks), on the heap beyond.
        const INLINE: usize = 8;
        if n <= INLINE {
            let mut angles = [0.0; 4 * INLINE];
            let mut vectors = [Vector3::zeros(); 2 * INLINE];
            let mut free = [true; INLINE];
            let w = Workspace::split(n, &mut angles, &mut vectors, &mut free);
            self.solve_ik_in(target, q0, options, w)
        } else {
            let mut angles = vec![0.0; 4 * n];
            let mut vectors = vec![Vector3::zeros(); 2 * n];
            let mut free = vec![true; n];
            let w = Workspace::split(n, &mut angles, &mut vectors, &mut free);
            self.solve_ik_in(target, q0, options, w)
        }
    }

    fn solve_ik_in(
        &self,
        target: &Point3<f64>,
        q0: &[f64],
        options: &IkOptions,
        w: Workspace,
    ) -> IkSolution {
        for &f in &options.frozen {
            if f < w.free.len() {
                w.free[f] = false;
            }
        }
        for ((s, &a), j) in w.start.iter_mut().zip(q0).zip(&self.joints) {
            *s = clamp_finite(a, j.limits);
        }
        w.best.copy_from_slice(w.start);
        let mut best_residual =
            (target - self.point_and_jacobian(w.start, self.end_effector, w.columns)).norm();
        let mut iterations = 0;
        if target.coords.iter().all(|c| c.is_finite()) {
            for attempt in 0..=options.restarts {
                if attempt == 0 {
                    w.q.copy_from_slice(w.start);
                } else {
                    self.spread_start(attempt, w.start, w.free, w.q);
                }
                let (residual, used) = self.refine(
                    target,
                    w.q,
                    w.free,
                    options,
                    w.columns,
                    (w.trial, w.trial_columns),
                );
                iterations += used;
                if residual < best_residual {
                    w.best.copy_from_slice(w.q);
                    best_residual = residual;
                }
                if best_residual <= options.tolerance {
                    break;
                }
            }
        }
        IkSolution {
            q: w.best.to_vec(),
            converged: best_residual <= options.tolerance,
            iterations,
            residual: best_residual,
        }
    }

    /// One Levenberg-Marquardt descent from `q` (updated in place); returns the residual and the
    /// iterations used.
    fn refine(
        &self,
        target: &Point3<f64>,
        q: &mut [f64],
        free: &[bool],
        options: &IkOptions,
        columns: &mut [Vector3<f64>],
        (trial, trial_columns): (&mut [f64], &mut [Vector3<f64>]),
    ) -> (f64, usize) {
        let ee = self.end_effector;
        let mut error = target - self.point_and_jacobian(q, ee, columns);
        let mut residual = error.norm();
        // Damping starts at a tenth of the largest diagonal entry of J J^T (Nielsen's rule), so
        // it does not depend on the arm's size; it then adapts to each step's success.
        let mut mu = f64::NAN;
        let n = q.len();
        for iteration in 0..options.max_iterations {
            if residual <= options.tolerance {
                return (residual, iteration);
            }
            // The step dq = J^T (J J^T + mu I)^-1 e over the moving joints: the free ones, less
            // any that sits at a limit the step pushes it past (the step is solved again without
            // it, so that the others make up for it; clamping it instead wastes the step, and
            // along a limit the solver crept for a hundred iterations).
            let mut moving: u64 = free
                .iter()
                .enumerate()
                .filter(|(_, f)| **f)
                .fold(0, |m, (i, _)| m | (1 << i));
            let mut y = Vector3::zeros();
            let mut solved = false;
            for _ in 0..=n {
                let mut a = Matrix3::zeros();
                for (i, c) in columns.iter().enumerate() {
                    if moving & (1 << i) != 0 {
                        a += c * c.transpose();
                    }
                }
                if mu.is_nan() {
                    mu = (INITIAL_DAMPING * a.diagonal().max()).max(1e-12);
                }
                a += Matrix3::identity() * mu;
                let Some(solution) = solve_spd3(&a, &error) else {
                    solved = false;
                    break;
                };
                y = solution;
                solved = true;
                let pinned = (0..n).filter(|&i| moving & (1 << i) != 0).find(|&i| {
                    let dq = columns[i].dot(&y);
                    let (lo, hi) = self.joints[i].limits;
                    (q[i] <= lo && dq < 0.0) || (q[i] >= hi && dq > 0.0)
                });
                match pinned {
                    Some(i) => moving &= !(1 << i),
                    None => break,
                }
            }
            if !solved {
                mu *= 10.0;
                continue;
            }
            let mut step_norm = 0.0;
            for i in 0..n {
                let dq = if moving & (1 << i) != 0 {
                    columns[i].dot(&y)
                } else {
                    0.0
                };
                trial[i] = clamp_finite(q[i] + dq, self.joints[i].limits);
                step_norm += (trial[i] - q[i]).powi(2);
            }
            if step_norm < 1e-28 {
                // Pinned by the limits or at a stationary point: no further progress from here.
                return (residual, iteration + 1);
            }
            let error_trial = target - self.point_and_jacobian(trial, ee, trial_columns);
            let residual_trial = error_trial.norm();
            if residual_trial < residual {
                q.copy_from_slice(trial);
                columns.copy_from_slice(trial_columns);
                error = error_trial;
                let gain = residual - residual_trial;
                residual = residual_trial;
                mu = (mu * 0.2).max(1e-15);
                if gain < 1e-15 && residual > options.tolerance {
                    return (residual, iteration + 1);
                }
            } else {
                mu *= 8.0;
                if mu > 1e6 {
                    return (residual, iteration + 1);
                }
            }
        }
        (residual, options.max_iterations)
    }

    /// A deterministic start for restart `k`, written to `out`: free joints spread over their
    /// ranges (away from the limits themselves) by a low-discrepancy sequence; joints not `free`
    /// keep their `start` value.
    pub fn spread_start(&self, k: usize, start: &[f64], free: &[bool], out: &mut [f64]) {
        const PRIMES: [f64; 8] = [2.0, 3.0, 5.0, 7.0, 11.0, 13.0, 17.0, 19.0];
        for (i, (j, q)) in self.joints.iter().zip(out.iter_mut()).enumerate() {
            *q = if free[i] {
                let u = radical_inverse(k, PRIMES[i % PRIMES.len()]);
                // Keep away from the limits themselves, where the solver can stick.
                let (lo, hi) = j.limits;
                lo + (hi - lo) * (0.1 + 0.8 * u)
            } else {
                start[i]
            };
        }
    }
}

/// Van der Corput radical inverse of `k` in base `b`, in [0, 1).
fn radical_inverse(mut k: usize, b: f64) -> f64 {
    let base = b as usize;
    let mut inv = 1.0 / b;
    let mut r = 0.0;
    while k > 0 {
        r += (k % base) as f64 * inv;
        k /= base;
        inv /= b;
    }
    r
}

/// Clamps into limits; a non-finite angle becomes the nearest finite value in range (0 if inside).
fn clamp_finite(angle: f64, (lo, hi): (f64, f64)) -> f64 {
    if angle.is_finite() {
        angle.clamp(lo, hi)
    } else {
        0.0f64.clamp(lo, hi)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_3x3_solve_matches_cholesky_and_refuses_what_is_not_positive_definite() {
        use nalgebra::{Matrix3, Vector3};
        let m = Matrix3::new(2.0, 0.3, -1.0, 0.5, 1.5, 0.2, 0.1, -0.4, 3.0);
        let a = m * m.transpose() + Matrix3::identity() * 1e-3;
        let b = Vector3::new(0.3, -2.0, 1.1);
        let y = super::solve_spd3(&a, &b).expect("positive definite");
        assert!((a * y - b).norm() < 1e-12, "{}", a * y - b);
        let reference = a.cholesky().expect("positive definite").solve(&b);
        assert!((y - reference).norm() < 1e-12);
        let singular = Matrix3::new(1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert_eq!(super::solve_spd3(&singular, &b), None);
        assert_eq!(super::solve_spd3(&(-a), &b), None);
        assert_eq!(super::solve_spd3(&(a * f64::NAN), &b), None);
    }

    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn model() -> Kinematics {
        Kinematics::new(&RobotDescription::default_robot())
    }

    /// the assignment's closed form `K(q)` in the frame of joint1.
    fn spec_k(q: &[f64]) -> Vector3<f64> {
        let rz =
            |a: f64| Matrix3::new(a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0);
        let ry =
            |a: f64| Matrix3::new(a.cos(), 0.0, a.sin(), 0.0, 1.0, 0.0, -a.sin(), 0.0, a.cos());
        let rx =
            |a: f64| Matrix3::new(1.0, 0.0, 0.0, 0.0, a.cos(), -a.sin(), 0.0, a.sin(), a.cos());
        let z = |d: f64| Vector3::new(0.0, 0.0, d);
        rz(q[0]) * (z(4.0) + ry(q[1]) * rx(q[2]) * (z(3.2) + ry(q[3]) * z(2.8)))
    }

    fn angles() -> impl Strategy<Value = Vec<f64>> {
        (
            -PI..PI,
            -FRAC_PI_2..FRAC_PI_2,
            -FRAC_PI_2..FRAC_PI_2,
            -FRAC_PI_2..FRAC_PI_2,
        )
            .prop_map(|(a, b, c, d)| vec![a, b, c, d])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn fk_equals_spec_closed_form(q in angles()) {
            let k = model();
            let ee = k.end_effector(&q).coords - k.reference_origin();
            let expected = spec_k(&q);
            prop_assert!((ee - expected).norm() < 1e-12, "{ee} vs {expected}");
            // The fast path agrees with the pose path.
            let mut cols = vec![Vector3::zeros(); 4];
            let fast = k.point_and_jacobian(&q, k.end_effector_point(), &mut cols);
            prop_assert!((fast.coords - k.end_effector(&q).coords).norm() < 1e-12);
        }

        #[test]
        fn jacobian_equals_central_differences(q in angles()) {
            let k = model();
            let pose = k.forward(&q);
            let mut fast = vec![Vector3::zeros(); 4];
            k.point_and_jacobian(&q, k.end_effector_point(), &mut fast);
            let analytic = k.jacobian(&pose, k.end_effector_point());
            let h = 1e-6;
            for i in 0..4 {
                let mut plus = q.clone();
                let mut minus = q.clone();
                plus[i] += h;
                minus[i] -= h;
                let numeric = (k.end_effector(&plus) - k.end_effector(&minus)) / (2.0 * h);
                prop_assert!((numeric - analytic[i]).norm() < 1e-6, "column {i}");
                prop_assert!((fast[i] - analytic[i]).norm() < 1e-12, "fast column {i}");
            }
            // Every marker's Jacobian too (markers on earlier links have zero columns).
            for (m, &point) in k.marker_points().iter().enumerate() {
                let analytic = k.jacobian(&pose, point);
                for i in 0..4 {
                    let mut plus = q.clone();
                    let mut minus = q.clone();
                    plus[i] += h;
                    minus[i] -= h;
                    let numeric = (k.marker_centres(&plus)[m] - k.marker_centres(&minus)[m]) / (2.0 * h);
                    prop_assert!((numeric - analytic[i]).norm() < 1e-6, "marker {m} column {i}");
                }
            }
        }
    }

    #[test]
    fn spec_written_out_form_with_q2_zero() {
        let k = model();
        for &(q1, q3, q4) in &[
            (0.3f64, -0.7f64, 1.1f64),
            (-2.0, 0.4, -0.2),
            (1.0, 1.0, 1.0),
        ] {
            let (s1, c1, s3, c3, s4, c4) =
                (q1.sin(), q1.cos(), q3.sin(), q3.cos(), q4.sin(), q4.cos());
            let x = 3.2 * s1 * s3 + 2.8 * (c1 * s4 + s1 * s3 * c4);
            let y = 2.8 * (s1 * s4 - c1 * s3 * c4) - 3.2 * c1 * s3;
            let z = 2.8 * c3 * c4 + 3.2 * c3 + 4.0;
            let ee = k.end_effector(&[q1, 0.0, q3, q4]).coords - k.reference_origin();
            assert_relative_eq!(ee, Vector3::new(x, y, z), epsilon = 1e-12);
        }
    }

    #[test]
    fn home_pose_markers_match_spec() {
        let k = model();
        let centres = k.marker_centres(&[0.0; 4]);
        let expected = [0.85, 4.8, 7.9, 10.65];
        for (c, z) in centres.iter().zip(expected) {
            assert_relative_eq!(c.coords, Vector3::new(0.0, 0.0, z), epsilon = 1e-12);
        }
    }

    #[test]
    fn home_pose_is_singular_in_joint1() {
        let k = model();
        let pose = k.forward(&[0.0; 4]);
        let j = k.jacobian(&pose, k.end_effector_point());
        assert!(j[0].norm() < 1e-12);
        assert!(j.iter().all(|c| c.iter().all(|x| x.is_finite())));
    }

    fn random_angles(n: usize, seed: u64) -> Vec<Vec<f64>> {
        // A small deterministic generator, so the round trip set is the same on every run.
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let limits = model().limits();
        (0..n)
            .map(|_| {
                limits
                    .iter()
                    .map(|&(lo, hi)| lo + (hi - lo) * next())
                    .collect()
            })
            .collect()
    }

    #[test]
    fn cold_solves_take_few_iterations_even_along_a_limit() {
        // The benchmark's 1000 random reachable targets from the home pose, to the 1e-6 m.
        // With a joint pinned at a limit dropped from the step (not clamped), no solve creeps
        // along the limit: without that rule 35 solves took 33 to 327 iterations and the mean was
        // 9.6.
        let k = model();
        let options = IkOptions {
            tolerance: 1e-6,
            ..IkOptions::default()
        };
        let used: Vec<usize> = random_angles(1000, 12345)
            .iter()
            .map(|q| {
                let s = k.solve_ik(&k.end_effector(q), &[0.0; 4], &options);
                assert!(s.converged, "{q:?}");
                s.iterations
            })
            .collect();
        let mean = used.iter().sum::<usize>() as f64 / used.len() as f64;
        let most = *used.iter().max().unwrap();
        assert!(mean < 7.5, "mean iterations {mean}");
        assert!(most <= 30, "most iterations {most}");
    }

    #[test]
    fn ik_round_trips_from_cold_start() {
        let k = model();
        let limits = k.limits();
        let options = IkOptions::default();
        let mut worst: f64 = 0.0;
        for q in random_angles(1000, 7) {
            let target = k.end_effector(&q);
            let sol = k.solve_ik(&target, &[0.0; 4], &options);
            assert!(sol.converged, "did not converge for {q:?}: {sol:?}");
            assert!(sol.residual <= 1e-6);
            for (a, (lo, hi)) in sol.q.iter().zip(&limits) {
                assert!(lo <= a && a <= hi, "{a} outside [{lo}, {hi}]");
            }
            assert_relative_eq!(k.end_effector(&sol.q), target, epsilon = 1e-6);
            worst = worst.max(sol.residual);
        }
        assert!(worst <= 1e-6);
    }

    #[test]
    fn ik_with_frozen_joint_keeps_it() {
        let k = model();
        let options = IkOptions {
            frozen: vec![1],
            ..IkOptions::default()
        };
        for mut q in random_angles(300, 11) {
            q[1] = 0.0;
            let target = k.end_effector(&q);
            let sol = k.solve_ik(&target, &[0.0; 4], &options);
            assert!(sol.converged, "{q:?}: {sol:?}");
            assert_eq!(sol.q[1], 0.0);
        }
    }

    #[test]
    fn singular_home_targets_give_no_nan() {
        let k = model();
        for target in [
            Point3::new(0.0, 0.0, 10.5), // exactly the home pose
            Point3::new(0.0, 0.0, 10.6), // just beyond it, straight up
            Point3::new(0.0, 0.0, 0.5),  // at joint1
        ] {
            let sol = k.solve_ik(&target, &[0.0; 4], &IkOptions::default());
            assert!(sol.q.iter().all(|a| a.is_finite()), "{sol:?}");
            assert!(sol.residual.is_finite());
        }
    }

    #[test]
    fn unreachable_target_gives_closest_pose_within_limits() {
        let k = model();
        let target = Point3::new(30.0, 0.0, 4.5);
        let sol = k.solve_ik(&target, &[0.0; 4], &IkOptions::default());
        assert!(!sol.converged);
        let limits = k.limits();
        for (a, (lo, hi)) in sol.q.iter().zip(&limits) {
            assert!(lo <= a && a <= hi);
        }
        // The closest reachable point is links 1 and 2 stretched along +x from joint2 at (0, 0, 4.5):
        // (6, 0, 4.5), 24 m short.
        assert_relative_eq!(sol.residual, 24.0, epsilon = 1e-6);
        assert!(sol.q.iter().all(|a| a.is_finite()));
    }

    #[test]
    fn nan_target_does_not_poison_the_answer() {
        let k = model();
        let sol = k.solve_ik(
            &Point3::new(f64::NAN, 0.0, 1.0),
            &[0.1; 4],
            &IkOptions::default(),
        );
        assert!(!sol.converged);
        assert!(sol.q.iter().all(|a| a.is_finite()));
    }
}
