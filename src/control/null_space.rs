//! The arm's self-motion: with more free joints than the three coordinates of the end effector,
//! the joint motions that leave it where it is (the null space of the damped Jacobian), used to
//! keep the arm out of the cameras' view of the target and away from its limits.

use nalgebra::{Matrix3, Point3, Vector3};

use super::config::{ControllerConfig, half_range};
use super::view::ArmBodies;
use crate::robot::Kinematics;

/// The arm moves towards a better view of the target by at most this fraction of
/// [`ControllerConfig::null_space_gain`] per period: the self-motion still moves the real arm's
/// end effector while the motors lag behind it.
const VISIBILITY_STEP: f64 = 0.3;
/// Steps along the self-motion (rad) at which poses are tried for a better view of the target.
const VISIBILITY_PROBES: [f64; 3] = [0.05, 0.15, 0.3];
/// A pose must hide this much less of the target (see [`ArmBodies::occlusion`]) for the arm
/// to move towards it, and the arm moves only when it hides more than this.
const VISIBILITY_TIE: f64 = 0.02;

/// The damped task projection at one pose (see [`SelfMotion::task_projection`]).
struct TaskProjector<'a> {
    /// The end effector's Jacobian, one column per joint.
    columns: Vec<Vector3<f64>>,
    /// `(J J^T + l^2 I)^-1` over the free joints; `None` if singular.
    inverse: Option<Matrix3<f64>>,
    /// Per joint: held out of the projection.
    frozen: &'a [bool],
}

impl TaskProjector<'_> {
    /// `J^T (J J^T + l^2 I)^-1 J dq`, 0 for the frozen joints, as computed, finite or not; `None`
    /// if `J J^T + l^2 I` is singular.
    fn project(&self, dq: &[f64]) -> Option<Vec<f64>> {
        let free = |i: usize| !self.frozen[i];
        let mut moved = Vector3::zeros();
        for i in (0..dq.len()).filter(|&i| free(i)) {
            moved += self.columns[i] * dq[i];
        }
        let y = self.inverse? * moved;
        Some(
            (0..dq.len())
                .map(|i| {
                    if free(i) {
                        self.columns[i].dot(&y)
                    } else {
                        0.0
                    }
                })
                .collect(),
        )
    }
}

/// The controller's arm, borrowed for its self-motion.
pub(super) struct SelfMotion<'a> {
    /// The arm's kinematic model.
    pub kinematics: &'a Kinematics,
    /// The arm's solids, for what it hides from the cameras.
    pub bodies: &'a ArmBodies,
    /// Joint limits, in joint order.
    pub limits: &'a [(f64, f64)],
    /// The controller's settings.
    pub config: &'a ControllerConfig,
}

impl SelfMotion<'_> {
    /// The projection of a joint motion `dq` at `q` onto the motions that move the end effector
    /// (the row space of the damped Jacobian of the free joints): `J^T (J J^T + l^2 I)^-1 J dq`,
    /// 0 for the frozen joints and wherever it is not finite; `dq` itself if `J J^T + l^2 I` is
    /// singular.
    pub(super) fn task_part(&self, q: &[f64], dq: &[f64]) -> Vec<f64> {
        match self.task_projection(q, dq) {
            Some(t) => t
                .into_iter()
                .map(|v| if v.is_finite() { v } else { 0.0 })
                .collect(),
            None => dq.to_vec(),
        }
    }

    /// `J^T (J J^T + l^2 I)^-1 J dq` over the free joints at `q` (0 for the frozen ones), as
    /// computed, finite or not; `None` if `J J^T + l^2 I` is singular.
    fn task_projection(&self, q: &[f64], dq: &[f64]) -> Option<Vec<f64>> {
        self.task_projector(q).project(dq)
    }

    /// The damped Jacobian of the free joints at `q`, inverted once for any number of
    /// [`TaskProjector::project`]s at that pose.
    fn task_projector(&self, q: &[f64]) -> TaskProjector<'_> {
        let mut columns = vec![Vector3::zeros(); q.len()];
        self.kinematics
            .point_and_jacobian(q, self.kinematics.end_effector_point(), &mut columns);
        let frozen = &self.config.frozen;
        let mut a: Matrix3<f64> = Matrix3::identity() * self.config.damping.powi(2);
        for (c, _) in columns.iter().zip(frozen).filter(|(_, f)| !**f) {
            a += c * c.transpose();
        }
        TaskProjector {
            inverse: a.try_inverse(),
            columns,
            frozen,
        }
    }

    /// Whether more joints are free than the three position coordinates, and the null space pulls.
    pub(super) fn redundant(&self) -> bool {
        self.config.frozen.iter().filter(|f| !**f).count() > 3 && self.config.null_space_gain > 0.0
    }

    /// A joint motion that leaves the end effector where it is (to first order) and pulls each
    /// free joint towards the middle of its range, and the arm out of the cameras' lines of sight
    /// to a target at `target`: the null space of the damped Jacobian at `q`.
    pub(super) fn null_space_pull(&self, q: &[f64], target: &Point3<f64>) -> Vec<f64> {
        let n = q.len();
        let projector = self.task_projector(q);
        // Keeping the target in view comes first; else away from the limits.
        let pull = self
            .visibility_pull(q, target, &projector)
            .unwrap_or_else(|| self.limit_pull(q));
        // What is left of the pull once its part that moves the end effector is taken away.
        let Some(task) = projector.project(&pull) else {
            return vec![0.0; n];
        };
        (0..n)
            .map(|i| {
                let v = pull[i] - task[i];
                if v.is_finite() { v } else { 0.0 }
            })
            .collect()
    }

    /// Down the gradient of sum(1 / (1 - u^2)), u = (q - mid) / half range: 1 at mid-range,
    /// without bound at a limit, so the joints nearest their limits pull hardest. The whole pull
    /// is scaled so that no joint moves by more than `null_space_gain` of its half range. Not yet
    /// projected into the null space.
    fn limit_pull(&self, q: &[f64]) -> Vec<f64> {
        let free: Vec<usize> = (0..q.len()).filter(|&i| !self.config.frozen[i]).collect();
        let mut pull = vec![0.0; q.len()];
        for &i in &free {
            let (lo, hi) = self.limits[i];
            let half = half_range(self.limits, i);
            let u = ((q[i] - 0.5 * (lo + hi)) / half).clamp(-0.999, 0.999);
            // The gradient itself (d/dq, not d/du): projected, it is then a descent direction.
            pull[i] = -2.0 * u / (1.0 - u * u).powi(2) / half;
        }
        let largest = free
            .iter()
            .map(|&i| pull[i].abs() / half_range(self.limits, i))
            .fold(0.0, f64::max);
        if largest > 0.0 {
            let scale = self.config.null_space_gain / largest.max(1.0);
            pull.iter_mut().for_each(|p| *p *= scale);
        }
        pull
    }

    /// A joint motion along the self-motion that uncovers the target's outline in the cameras
    /// (see [`view`]), or `None`. Poses a little and well away along the self-motion, either way,
    /// are tried (each solved again for the target); if one hides clearly less of the target than
    /// `q`, the arm moves towards it, by at most `null_space_gain` of a joint's half range per
    /// period. A look around rather than a gradient: how much a link hides of the outline changes
    /// in steps as the outline's points pass behind it. `projector` is the task projection at `q`.
    fn visibility_pull(
        &self,
        q: &[f64],
        target: &Point3<f64>,
        projector: &TaskProjector,
    ) -> Option<Vec<f64>> {
        let n = q.len();
        let view = self.config.viewpoints.as_ref()?;
        let cost = |q: &[f64]| self.bodies.occlusion(self.kinematics, q, target, view);
        let here = cost(q);
        if here.is_nan() || here <= VISIBILITY_TIE {
            return None;
        }
        // A unit self-motion: the largest of the coordinate axes' parts outside the task (the
        // others are mostly what the damping leaves of the task).
        let along = (0..n)
            .filter(|&i| !self.config.frozen[i])
            .filter_map(|i| {
                let mut e = vec![0.0; n];
                e[i] = 1.0;
                let task = projector.project(&e)?;
                let v: Vec<f64> = e.iter().zip(&task).map(|(a, b)| a - b).collect();
                let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                norm.is_finite().then_some((v, norm))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|(_, norm)| *norm > 1e-6)
            .map(|(v, norm)| v.into_iter().map(|x| x / norm).collect::<Vec<f64>>())?;
        let local = self.config.local_ik();
        let best = VISIBILITY_PROBES
            .iter()
            .flat_map(|&s| [s, -s])
            .filter_map(|s| {
                let start: Vec<f64> = q.iter().zip(&along).map(|(q, a)| q + s * a).collect();
                let solved = self.kinematics.solve_ik(target, &start, &local);
                solved.converged.then(|| (s, cost(&solved.q)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        if best.1 > here - VISIBILITY_TIE {
            return None;
        }
        // Towards it, at most the null-space step of the joint that moves most for its range.
        let largest = (0..n)
            .map(|i| along[i].abs() / half_range(self.limits, i))
            .fold(0.0, f64::max);
        let step = best
            .0
            .abs()
            .min(VISIBILITY_STEP * self.config.null_space_gain / largest.max(1e-9));
        let pull: Vec<f64> = along.iter().map(|a| a * step * best.0.signum()).collect();
        pull.iter().all(|p| p.is_finite()).then_some(pull)
    }
}
