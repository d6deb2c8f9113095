//! Planning one control period: the estimate carried to now, the goal solved for by damped least
//! squares, the step ramped into the joint reference.

use std::collections::VecDeque;

use nalgebra::Point3;

use super::config::{ControllerConfig, half_range};
use super::null_space::SelfMotion;
use super::view::ArmBodies;
use crate::robot::{Kinematics, RobotDescription};

/// One ramp of the joint reference: from `from` at `start` to `to` at `start + period`.
#[derive(Clone, Debug, PartialEq)]
struct Ramp {
    start: f64,
    period: f64,
    from: Vec<f64>,
    to: Vec<f64>,
}

impl Ramp {
    fn at(&self, t: f64) -> Vec<f64> {
        let s = ((t - self.start) / self.period).clamp(0.0, 1.0);
        self.from
            .iter()
            .zip(&self.to)
            .map(|(a, b)| a + (b - a) * s)
            .collect()
    }

    fn rate(&self, t: f64) -> Vec<f64> {
        let moving = t >= self.start && t < self.start + self.period;
        self.from
            .iter()
            .zip(&self.to)
            .map(|(a, b)| if moving { (b - a) / self.period } else { 0.0 })
            .collect()
    }
}

/// What the controller planned in one period, for the record.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlStep {
    /// Sim time of the plan (s).
    pub time: f64,
    /// The end effector's position now, as vision has it (m, robot frame).
    pub end_effector: Point3<f64>,
    /// Where the target is now, as vision has it (m), if it has been seen.
    pub target: Option<Point3<f64>>,
    /// The joint reference at the end of the period (rad).
    pub reference: Vec<f64>,
}

/// Where the target's track puts the target at the start and at the end of a control period
/// (none before it has been seen): the controller's view of the target.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TargetAhead {
    /// At the start of the period (now).
    pub now: Option<Point3<f64>>,
    /// At its end.
    pub next: Option<Point3<f64>>,
}

/// The Jacobian controller: plans the joint reference from the vision estimates.
#[derive(Clone, Debug)]
pub struct JacobianController {
    kinematics: Kinematics,
    /// The arm's solids, for what it hides from the cameras.
    bodies: ArmBodies,
    limits: Vec<(f64, f64)>,
    config: ControllerConfig,
    /// The recent ramps, newest last, to look the reference up at a frame's time.
    ramps: VecDeque<Ramp>,
    /// The joint solution for the target, followed from period to period.
    solution: Option<Vec<f64>>,
    /// Whether that solution reaches the target (else it is the closest pose, held).
    reached: bool,
    /// Per joint, the arm's steady offset from its reference as the estimate sees it (rad),
    /// learnt over [`ControllerConfig::offset_time_s`].
    offset: Vec<f64>,
}

/// The learnt steady offset of a joint is at most this (rad): a sag, not a lost joint.
const MAX_OFFSET: f64 = 0.1;
/// The steady offset is learnt only with the end effector (as seen) this near the target (m).
const OFFSET_NEAR_M: f64 = 0.1;
/// Ramps kept to look the reference up in the past (more than the frames' latency).
const RAMPS_KEPT: usize = 32;
/// A solution on another branch of the arm is taken only when it gets this much closer (m).
const BRANCH_SWITCH_M: f64 = 0.25;
/// Starts spread over the joint ranges tried for a target out of reach.
const SPREAD_STARTS: usize = 8;
/// A target at least this far (m) out of reach lets the arm move to the roomiest of the equally
/// close poses; nearer, the arm stays on its branch, the target being about to come back in reach.
const WAIT_M: f64 = 0.5;
/// Closest poses for a target out of reach within this distance (m) of each other count as
/// equally close.
const HOLD_TIE_M: f64 = 0.02;
/// Among equally close poses for a target out of reach, the arm moves to another only when its
/// [`JacobianController::limit_index`] is lower by this much: for the first joint alone, from
/// about 0.58 of its half range off the middle to the mirrored pose (about 0.42).
const HOLD_SWITCH_INDEX: f64 = 0.15;

impl JacobianController {
    /// A controller for this robot, starting with the reference at `start`.
    pub fn new(robot: &RobotDescription, config: ControllerConfig, start: &[f64]) -> Self {
        let kinematics = Kinematics::new(robot);
        let limits = kinematics.limits();
        let n = limits.len();
        let start: Vec<f64> = start
            .iter()
            .zip(&limits)
            .zip(&config.frozen)
            .map(|((&q, &(lo, hi)), &frozen)| if frozen { 0.0 } else { q }.clamp(lo, hi))
            .collect();
        let mut ramps = VecDeque::new();
        ramps.push_back(Ramp {
            start: f64::NEG_INFINITY,
            period: 1.0,
            from: start.clone(),
            to: start,
        });
        Self {
            bodies: ArmBodies::new(robot, &kinematics),
            kinematics,
            limits,
            config,
            ramps,
            solution: None,
            reached: false,
            offset: vec![0.0; n],
        }
    }

    /// The joint reference at time `t` (rad): what the motors should hold now.
    pub fn reference(&self, t: f64) -> Vec<f64> {
        self.ramp_at(t).at(t)
    }

    /// The joint reference's rate at time `t` (rad/s), fed forward to the motors.
    pub fn reference_rate(&self, t: f64) -> Vec<f64> {
        self.ramp_at(t).rate(t)
    }

    fn ramp_at(&self, t: f64) -> &Ramp {
        self.ramps
            .iter()
            .rev()
            .find(|r| r.start <= t)
            .unwrap_or_else(|| self.ramps.front().expect("never empty"))
    }

    /// Plans the next `period` seconds from `now`, given the joint estimate `q_est` of the frames
    /// taken at `frame_time`.
    pub fn plan(
        &mut self,
        now: f64,
        period: f64,
        frame_time: f64,
        q_est: &[f64],
        target: TargetAhead,
    ) -> ControlStep {
        let n = self.limits.len();
        let r_now = self.reference(now);
        let r_frame = self.reference(frame_time);
        // The estimate carried from the frame's time to now by the reference's own motion.
        let q_now: Vec<f64> = (0..n)
            .map(|i| {
                let q = if q_est[i].is_finite() {
                    q_est[i]
                } else {
                    r_frame[i]
                };
                (q + r_now[i] - r_frame[i]).clamp(self.limits[i].0, self.limits[i].1)
            })
            .collect();
        let end_effector = self.kinematics.end_effector(&q_now);
        let target_now = target.now;
        let dq = match (target_now, target.next) {
            (Some(here), Some(next)) => {
                // The solution is followed from period to period, not re-solved from the pose the
                // arm happens to be in, so that the branch it is on changes only by decision.
                let mut start = self.solution.clone().unwrap_or_else(|| q_now.clone());
                // With joints to spare, the solution also slides along the self-motion, away from
                // the limits, before it is refined for the target. Not while it holds the closest
                // pose to a target out of reach: there the pull away from a limit the pose needs
                // (joint4 fully bent) and the solve's return to it would shake the held arm.
                if self.self_motion().redundant() && self.reached {
                    let pull = self.self_motion().null_space_pull(&start, &here);
                    let inside = (0..n).all(|i| {
                        let (lo, hi) = self.limits[i];
                        (lo..=hi).contains(&(start[i] + pull[i]))
                    });
                    if inside {
                        start.iter_mut().zip(pull).for_each(|(q, p)| *q += p);
                    }
                }
                let solution_now = self.solve(&here, &start);
                self.reached = (self.kinematics.end_effector(&solution_now) - here).norm() <= 1e-3;
                let solution_next = self.solve(&next, &solution_now);
                let lag = self.lag(&q_now, &r_now);
                // Learnt only while the arm is on a target it reaches: on the way there, at
                // the speed limits, the lag is the motors' dynamic lag, not a steady offset.
                if self.reached && (end_effector - here).norm() <= OFFSET_NEAR_M {
                    self.learn_offset(&lag, period);
                }
                let dq = self.step(&lag, &r_now, &solution_now, &solution_next, period);
                self.solution = Some(solution_now);
                dq
            }
            _ => vec![0.0; n],
        };
        let to: Vec<f64> = (0..n)
            .map(|i| {
                if self.config.frozen[i] {
                    0.0
                } else {
                    (r_now[i] + dq[i]).clamp(self.limits[i].0, self.limits[i].1)
                }
            })
            .collect();
        self.ramps.push_back(Ramp {
            start: now,
            period,
            from: r_now,
            to: to.clone(),
        });
        while self.ramps.len() > RAMPS_KEPT {
            self.ramps.pop_front();
        }
        ControlStep {
            time: now,
            end_effector,
            target: target_now,
            reference: to,
        }
    }

    /// Joint angles that put the end effector on `goal`, nearest `q` on its branch; when that
    /// branch is stuck against a limit, a clearly closer pose on another branch.
    fn solve(&self, goal: &Point3<f64>, q: &[f64]) -> Vec<f64> {
        // Damped least squares iterated from the current pose (Levenberg-Marquardt within the
        // limits): the nearest solution on the arm's current branch, or the closest pose it can
        // reach from there.
        let local = self.config.local_ik();
        let best = self.kinematics.solve_ik(goal, q, &local);
        if best.converged {
            return best.q;
        }
        // Stuck on this branch (against a limit). Look nearby first: starts a little away from
        // the current solution, one joint at a time, keeping the one that reaches the goal with
        // the least joint motion; then anywhere. Move only for a clearly better pose, so that the
        // arm does not hop between branches of similar reach.
        let mut candidates = Vec::new();
        for i in (0..q.len()).filter(|&i| !self.config.frozen[i]) {
            for delta in [-0.6, 0.6, -1.2, 1.2] {
                let mut start = q.to_vec();
                start[i] += delta;
                candidates.push(self.kinematics.solve_ik(goal, &start, &local));
            }
        }
        let distance = |a: &[f64]| -> f64 { a.iter().zip(q).map(|(x, y)| (x - y).abs()).sum() };
        let near = candidates
            .into_iter()
            .filter(|c| c.converged)
            .min_by(|a, b| distance(&a.q).total_cmp(&distance(&b.q)));
        if let Some(near) = near {
            return if near.residual < best.residual - BRANCH_SWITCH_M {
                near.q
            } else {
                best.q
            };
        }
        // Out of reach from every nearby start: the closest poses from starts spread over the
        // ranges too. A clearly closer one is taken; else, among the poses as close as this
        // one (for an arm whose first joint turns a full circle, the same point is reached with
        // the first joint half a turn away and the others mirrored), the one farthest from the
        // limits, so that the arm waits for the target where it has the most room to follow it
        // once it comes back in reach, rather than against a limit that forces a swing then.
        let free: Vec<bool> = self.config.frozen.iter().map(|f| !f).collect();
        let mut start = q.to_vec();
        let mut spread = Vec::with_capacity(SPREAD_STARTS);
        for k in 1..=SPREAD_STARTS {
            self.kinematics.spread_start(k, q, &free, &mut start);
            spread.push(self.kinematics.solve_ik(goal, &start, &local));
        }
        let closest = spread
            .iter()
            .min_by(|a, b| a.residual.total_cmp(&b.residual))
            .expect("several starts");
        if closest.residual < best.residual - BRANCH_SWITCH_M {
            return closest.q.clone();
        }
        if best.residual < WAIT_M {
            // Just out of reach: it will be back in reach near here; stay on this branch.
            return best.q;
        }
        let roomiest = spread
            .iter()
            .filter(|c| c.residual <= best.residual + HOLD_TIE_M)
            .min_by(|a, b| self.limit_index(&a.q).total_cmp(&self.limit_index(&b.q)));
        match roomiest {
            Some(c) if self.limit_index(&c.q) < self.limit_index(&best.q) - HOLD_SWITCH_INDEX => {
                c.q.clone()
            }
            _ => best.q,
        }
    }

    /// How near the free joints are to their limits: the sum of ((q - mid) / half range)^2,
    /// 0 with every joint mid-range, 1 per joint at a limit.
    fn limit_index(&self, q: &[f64]) -> f64 {
        (0..q.len())
            .filter(|&i| !self.config.frozen[i])
            .map(|i| {
                let (lo, hi) = self.limits[i];
                ((q[i] - 0.5 * (lo + hi)) / half_range(&self.limits, i)).powi(2)
            })
            .sum()
    }

    /// How far the arm, as seen, is behind the reference `r_now` (rad): the motors' lag and
    /// any steady offset, which the estimate corrects. With joints to spare, only its part that
    /// moves the end effector: along the self-motion the arm has no task, and feeding back the
    /// estimate's noise there (the direction the images see least well) set the arm swinging.
    fn lag(&self, q_now: &[f64], r_now: &[f64]) -> Vec<f64> {
        let n = q_now.len();
        let lag: Vec<f64> = (0..n)
            .map(|i| match self.config.frozen[i] {
                true => 0.0,
                false => r_now[i] - q_now[i],
            })
            .collect();
        match self.self_motion().redundant() {
            true => self.self_motion().task_part(q_now, &lag),
            false => lag,
        }
    }

    /// Moves the learnt steady offset towards this period's `lag` (a first-order filter of time
    /// constant [`ControllerConfig::offset_time_s`]), within [`MAX_OFFSET`].
    fn learn_offset(&mut self, lag: &[f64], period: f64) {
        let tau = self.config.offset_time_s;
        if tau.is_nan() || tau <= 0.0 {
            return;
        }
        let rate = 1.0 - (-period.max(0.0) / tau).exp();
        for (offset, &l) in self.offset.iter_mut().zip(lag) {
            if l.is_finite() {
                *offset = (*offset + rate * (l - *offset)).clamp(-MAX_OFFSET, MAX_OFFSET);
            }
        }
    }

    /// Joint motion for one period: the change of the solution from the target now to the target
    /// at the period's end (feed-forward), plus a fraction of the way from the reference to the
    /// solution shifted by the learnt steady offset, and a part of the `lag` beyond that offset
    /// (feedback); within limits and speed limits.
    fn step(
        &self,
        lag: &[f64],
        r_now: &[f64],
        solution_now: &[f64],
        solution_next: &[f64],
        period: f64,
    ) -> Vec<f64> {
        let n = r_now.len();
        let gain = self.config.gain;
        let estimate_gain = self.config.estimate_gain;
        let error: Vec<f64> = (0..n)
            .map(|i| match self.config.frozen[i] {
                true => 0.0,
                false => {
                    let offset = self.offset[i];
                    solution_now[i] + offset - r_now[i] + estimate_gain * (lag[i] - offset)
                }
            })
            .collect();
        let mut dq: Vec<f64> = (0..n)
            .map(|i| {
                if self.config.frozen[i] {
                    0.0
                } else {
                    (solution_next[i] - solution_now[i]) + gain * error[i]
                }
            })
            .collect();
        // Limits on the reference, then the speed limits, scaling the whole step.
        for i in 0..n {
            let (lo, hi) = self.limits[i];
            dq[i] = (r_now[i] + dq[i]).clamp(lo, hi) - r_now[i];
        }
        let scale = (0..n)
            .map(|i| {
                let max = self.config.velocity_limits[i] * period;
                if dq[i].abs() > max && max > 0.0 {
                    max / dq[i].abs()
                } else {
                    1.0
                }
            })
            .fold(1.0, f64::min);
        dq.iter().map(|d| d * scale).collect()
    }

    /// The arm's self-motion at this controller's settings.
    fn self_motion(&self) -> SelfMotion<'_> {
        SelfMotion {
            kinematics: &self.kinematics,
            bodies: &self.bodies,
            limits: &self.limits,
            config: &self.config,
        }
    }
}
