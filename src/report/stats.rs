//! The figures of a run, from its rows: vision's errors, detections, physics against the
//! commands, the closed loop's tracking and the forward-kinematics check.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};
use serde::Serialize;

use super::calibration::{CalibratedRange, calibrated_range};
use super::record::RecordRow;
use crate::estimate::target::{TargetObservation, TargetSeen};
use crate::estimate::{Visibility, end_effector_from_images};
use crate::robot::{Kinematics, REACH_TOLERANCE_M, Reach, RobotDescription};
use crate::scenario::JointSchedule;

/// How closely physics followed the commands for one joint, after the settling time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CommandTracking {
    /// Root mean square of (true - commanded) (rad).
    pub rms_err: f64,
    /// Largest |true - commanded| (rad).
    pub max_abs_err: f64,
    /// Whether the true angle stayed within the joint's limits (with 1e-3 rad of solver slack).
    pub within_limits: bool,
}

/// Vision's error on one joint, against physics truth, over the frames it estimated.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EstimateError {
    /// Mean |estimate - truth| (rad).
    pub mean_abs_err: f64,
    /// Root mean square error (rad).
    pub rms_err: f64,
    /// Largest |estimate - truth| (rad).
    pub max_abs_err: f64,
    /// Frames whose estimate is more than pi/2 from the truth: the estimate is on another branch
    /// (the +-pi sign flips of the assignment's reports).
    pub sign_flips: u64,
    /// Frames estimated.
    pub frames: u64,
    /// Of those, frames in which a camera saw nothing of some marker.
    pub hidden_frames: u64,
    /// Mean |estimate - truth| over those frames (rad; 0 without any).
    pub hidden_mean_abs_err: f64,
    /// Largest |estimate - truth| over those frames (rad).
    pub hidden_max_abs_err: f64,
    /// Frames whose estimate has a sigma for this joint (those the two shares below are of).
    pub sigma_frames: u64,
    /// Fraction of the frames with a sigma whose |estimate - truth| is at most one sigma (0.68
    /// for a calibrated, Gaussian one).
    pub within_1_sigma: f64,
    /// The same within two sigma (0.95 for a calibrated, Gaussian one).
    pub within_2_sigma: f64,
    /// What a calibrated sigma would score on this run's independent errors: the two shares
    /// above rest on few where poses are held (none without a sigma).
    pub calibrated: Option<CalibratedRange>,
}

/// How often one marker was missed by one camera.
#[derive(Clone, Debug, PartialEq, Serialize, Default)]
pub struct DetectionCount {
    /// Frames in which the marker was hidden (no usable pixels).
    pub missed: u64,
    /// Frames in which it was partly hidden (its centroid not used).
    pub partial: u64,
}

/// The cameras that saw none of the markers in any of the `frames` estimated frames (none when
/// `frames` is 0): most likely the scene was never drawn, which every figure of the run would
/// then reflect.
pub fn blind_cameras(
    detections: &BTreeMap<String, BTreeMap<String, DetectionCount>>,
    frames: u64,
) -> Vec<String> {
    detections
        .iter()
        .filter(|(_, markers)| {
            frames > 0 && !markers.is_empty() && markers.values().all(|d| d.missed >= frames)
        })
        .map(|(camera, _)| camera.clone())
        .collect()
}

/// How closely the end effector followed the target, after a settling time. Distances are between
/// the true end effector and the true target (m): the controller saw neither.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Tracking {
    /// Seconds at the start left out.
    pub settle_s: f64,
    /// Rows after the settling time.
    pub frames: u64,
    /// Of those, rows whose target was within reach.
    pub reachable_frames: u64,
    /// RMS distance over all rows (m).
    pub rms_m: f64,
    /// RMS distance over the reachable rows (m): the controller's own error.
    pub rms_reachable_m: f64,
    /// Largest distance over all rows (m).
    pub max_m: f64,
    /// Largest distance over the reachable rows (m).
    pub max_reachable_m: f64,
    /// RMS over all rows of the excess of the distance over the closest any pose within the limits
    /// gets to the target (m): 0 where the arm is as close as it can be, in reach or not.
    pub excess_rms_m: f64,
    /// Largest such excess (m).
    pub excess_max_m: f64,
    /// Rows whose excess is over 0.1 m.
    pub excess_over_0_1_m_frames: u64,
    /// RMS distance between the target vision triangulated and the true target (m).
    pub target_vision_rms_m: f64,
    /// Rows in which vision located the target.
    pub target_seen_frames: u64,
    /// The target's figures by how the cameras saw it ([`sighting`]: `whole`, `one_camera`,
    /// `pieces`, `behind`, `unseen`), over the rows whose frames were estimated.
    pub target_by_sighting: BTreeMap<String, TargetSighted>,
    /// RMS change of the true joint-angle rate from one row to the next while the target is out
    /// of reach (rad per row, squared differences): jitter while holding the closest pose.
    pub hold_jitter_rad: f64,
}

/// The target's errors over the rows of one way of seeing it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TargetSighted {
    /// Rows seen this way.
    pub frames: u64,
    /// Of those, the rows with a plan that had a target.
    pub track_frames: u64,
    /// RMS distance of where the controller's track put the target at each plan from the true
    /// target at the plan's time (m), over them.
    pub track_rms_m: f64,
    /// Rows in which vision located the target (triangulated it).
    pub located_frames: u64,
    /// RMS distance of those locations from the true target (m).
    pub located_rms_m: f64,
    /// Rows seen this way whose target was in reach ([`in_reach`]).
    pub reachable_frames: u64,
    /// RMS distance of the true end effector from the true target over them (m): this way's
    /// share of `rms_reachable_m`.
    pub reachable_rms_m: f64,
    /// RMS distance of the track from the true target at each plan over them (m), as
    /// `track_rms_m`.
    pub reachable_track_rms_m: f64,
}

/// The ways [`sighting`] names, from the best seen to the least.
pub const SIGHTINGS: [&str; 5] = ["whole", "one_camera", "pieces", "behind", "unseen"];

/// How the cameras saw the target in a frame pair: `whole` (both located its outline),
/// `one_camera` (one did, the other nothing), `pieces` (some camera saw only pieces of it),
/// `behind` (some camera had it behind a marker's disc, none saw pieces), `unseen` (neither).
pub fn sighting(seen: &TargetObservation) -> &'static str {
    let kinds: Vec<TargetSeen> = seen.sightings.iter().map(|s| s.seen).collect();
    let any = |k: TargetSeen| kinds.contains(&k);
    if !kinds.is_empty() && kinds.iter().all(|&k| k == TargetSeen::Located) {
        "whole"
    } else if any(TargetSeen::Piece) {
        "pieces"
    } else if any(TargetSeen::Behind) {
        "behind"
    } else if any(TargetSeen::Located) {
        "one_camera"
    } else {
        "unseen"
    }
}

/// Task 3.1's table: per held pose, the end effector from the images against `K(q)` of the
/// estimate and of the truth.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FkCheck {
    /// Poses measured.
    pub poses: u64,
    /// Mean over the poses of |image end effector - K(q estimated)| (m).
    pub mean_image_vs_fk_m: f64,
    /// Largest of those (m).
    pub max_image_vs_fk_m: f64,
    /// Mean |image end effector - K(q true)| (m).
    pub mean_image_vs_truth_m: f64,
    /// Mean |K(q estimated) - K(q true)| (m).
    pub mean_fk_vs_truth_m: f64,
    /// The table, one row per pose (also in `fk_table.csv`).
    #[serde(skip)]
    pub rows: Vec<FkRow>,
}

/// One held pose of the forward-kinematics check, averaged over its settled frames. Positions are
/// in the frame of the first joint (the assignment's frame of `K(q)`).
#[derive(Clone, Debug, PartialEq)]
pub struct FkRow {
    /// Pose number, from 1.
    pub pose: usize,
    /// Frames averaged.
    pub frames: u64,
    /// True joint angles (rad).
    pub q_true: Vec<f64>,
    /// Estimated joint angles (rad).
    pub q_est: Vec<f64>,
    /// End effector from the images (m).
    pub image: [f64; 3],
    /// `K(q estimated)` (m).
    pub fk_est: [f64; 3],
    /// `K(q true)` (m).
    pub fk_true: [f64; 3],
}

impl FkRow {
    fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
        (Vector3::from(*a) - Vector3::from(*b)).norm()
    }

    /// |image - K(q estimated)| (m).
    pub fn image_vs_fk(&self) -> f64 {
        Self::distance(&self.image, &self.fk_est)
    }

    /// |image - K(q true)| (m).
    pub fn image_vs_truth(&self) -> f64 {
        Self::distance(&self.image, &self.fk_true)
    }

    /// |K(q estimated) - K(q true)| (m).
    pub fn fk_vs_truth(&self) -> f64 {
        Self::distance(&self.fk_est, &self.fk_true)
    }
}

/// Seconds a pose is held before the forward-kinematics check measures it.
pub const FK_SETTLE_S: f64 = 2.0;
/// Seconds at the start of a controlled run left out of the tracking statistics.
pub const TRACKING_SETTLE_S: f64 = 5.0;

/// Task 3.1's table from the rows of a pose-sequence run; `None` for other runs.
pub fn fk_check(
    robot: &RobotDescription,
    schedule: &JointSchedule,
    rows: &[RecordRow],
) -> Option<FkCheck> {
    let k = Kinematics::new(robot);
    let origin = k.reference_origin();
    let in_reference = |p: Point3<f64>| -> [f64; 3] { (p.coords - origin).into() };
    let mut groups: BTreeMap<usize, Vec<(&RecordRow, Point3<f64>)>> = BTreeMap::new();
    for row in rows {
        let Some(pose) = schedule.settled_pose(row.time, FK_SETTLE_S) else {
            continue;
        };
        let Some(e) = &row.estimate else { continue };
        if let Some(image) = end_effector_from_images(&k, e) {
            groups.entry(pose).or_default().push((row, image));
        }
    }
    if groups.is_empty() {
        return None;
    }
    let mean = |vs: &mut dyn Iterator<Item = Vec<f64>>| -> Vec<f64> {
        let mut sum: Vec<f64> = Vec::new();
        let mut n = 0.0;
        for v in vs {
            if sum.is_empty() {
                sum = vec![0.0; v.len()];
            }
            sum.iter_mut().zip(&v).for_each(|(s, x)| *s += x);
            n += 1.0;
        }
        sum.iter().map(|s| s / n).collect()
    };
    let table: Vec<FkRow> = groups
        .iter()
        .map(|(&pose, group)| {
            let q_true = mean(&mut group.iter().map(|(r, _)| r.truth.clone()));
            let q_est = mean(
                &mut group
                    .iter()
                    .map(|(r, _)| r.estimate.as_ref().expect("grouped").q.clone()),
            );
            let image = mean(&mut group.iter().map(|(_, p)| p.coords.as_slice().to_vec()));
            FkRow {
                pose: pose + 1,
                frames: group.len() as u64,
                image: in_reference(Point3::new(image[0], image[1], image[2])),
                fk_est: in_reference(k.end_effector(&q_est)),
                fk_true: in_reference(k.end_effector(&q_true)),
                q_true,
                q_est,
            }
        })
        .collect();
    let n = table.len() as f64;
    Some(FkCheck {
        poses: table.len() as u64,
        mean_image_vs_fk_m: table.iter().map(FkRow::image_vs_fk).sum::<f64>() / n,
        max_image_vs_fk_m: table.iter().map(FkRow::image_vs_fk).fold(0.0, f64::max),
        mean_image_vs_truth_m: table.iter().map(FkRow::image_vs_truth).sum::<f64>() / n,
        mean_fk_vs_truth_m: table.iter().map(FkRow::fk_vs_truth).sum::<f64>() / n,
        rows: table,
    })
}

/// Per row, the smallest distance (m) between its target and the end effector of any pose within
/// the limits with the `frozen` joints held at 0 ([`Reach::distance`]; none for rows without a
/// target): computed once, for the tracking figures and the plot.
pub fn reach_distances(
    robot: &RobotDescription,
    frozen: &[bool],
    rows: &[RecordRow],
) -> Vec<Option<f64>> {
    let reach = Reach::new(&Kinematics::new(robot), frozen);
    rows.iter()
        .map(|r| r.target.map(|t| reach.distance(&Point3::from(t))))
        .collect()
}

/// Whether a row's target is within reach, given its [`reach_distances`] entry.
pub fn in_reach(distance: Option<f64>) -> bool {
    distance.is_some_and(|d| d <= REACH_TOLERANCE_M)
}

/// Tracking statistics of a controlled run, given per row the closest any pose gets to its target
/// ([`reach_distances`]); `None` when no row has a control step.
pub fn tracking(rows: &[RecordRow], reach: &[Option<f64>], settle_s: f64) -> Option<Tracking> {
    if !rows.iter().any(|r| r.control.is_some()) {
        return None;
    }
    let after: Vec<(&RecordRow, Option<f64>)> = rows
        .iter()
        .zip(reach.iter().copied().chain(std::iter::repeat(None)))
        .filter(|(r, _)| r.time >= settle_s && r.target.is_some())
        .collect();
    let mut all = Vec::new();
    let mut reachable = Vec::new();
    let mut excess = Vec::new();
    let mut vision = Vec::new();
    let mut jitter = Vec::new();
    // Per way of seeing the target: its rows, the track's errors, the located errors, and in
    // reach the end effector's and the track's errors.
    let mut sighted: BTreeMap<&str, Sighted> = BTreeMap::new();
    let mut previous: Option<(&RecordRow, bool)> = None;
    let mut before_previous: Option<&RecordRow> = None;
    for &(row, closest) in &after {
        let target = Point3::from(row.target.expect("filtered"));
        let error = (Point3::from(row.end_effector) - target).norm();
        all.push(error);
        let reach = in_reach(closest);
        if reach {
            reachable.push(error);
        }
        if let Some(closest) = closest.filter(|c| c.is_finite()) {
            // Never below 0: the true end effector cannot beat the closest pose by more than the
            // solver's tolerance.
            excess.push((error - closest).max(0.0));
        }
        if let Some(seen) = row.target_seen.as_ref().and_then(|t| t.position) {
            vision.push((seen - target).norm());
        }
        if let Some(seen) = &row.target_seen {
            let class = sighted.entry(sighting(seen)).or_default();
            class.frames += 1;
            // The track as of its plan, against the true target then: the plan is up to a frame
            // period older than the row.
            if let Some((time, track)) =
                row.control.as_ref().and_then(|c| Some((c.time, c.target?)))
                && let Some(truth) = true_target_at(rows, time)
            {
                class.track.push((track - truth).norm());
                if reach {
                    class.reachable_track.push((track - truth).norm());
                }
            }
            if let Some(p) = seen.position {
                class.located.push((p - target).norm());
            }
            if reach {
                class.reachable.push(error);
            }
        }
        if let (Some((prev, prev_reach)), Some(before)) = (previous, before_previous)
            && !reach
            && !prev_reach
        {
            for i in 0..row.truth.len() {
                jitter.push(row.truth[i] - 2.0 * prev.truth[i] + before.truth[i]);
            }
        }
        before_previous = previous.map(|(p, _)| p);
        previous = Some((row, reach));
    }
    // A fold from +0: `Sum` for f64 starts from -0, which an empty list printed as "-0.0".
    let rms = |v: &[f64]| (v.iter().fold(0.0, |a, e| a + e * e) / v.len().max(1) as f64).sqrt();
    let max = |v: &[f64]| v.iter().fold(0.0f64, |m, e| m.max(*e));
    Some(Tracking {
        settle_s,
        frames: all.len() as u64,
        reachable_frames: reachable.len() as u64,
        rms_m: rms(&all),
        rms_reachable_m: rms(&reachable),
        max_m: max(&all),
        max_reachable_m: max(&reachable),
        excess_rms_m: rms(&excess),
        excess_max_m: max(&excess),
        excess_over_0_1_m_frames: excess.iter().filter(|e| **e > 0.1).count() as u64,
        target_vision_rms_m: rms(&vision),
        target_seen_frames: vision.len() as u64,
        target_by_sighting: sighted
            .into_iter()
            .map(|(name, c)| {
                let figures = TargetSighted {
                    frames: c.frames,
                    track_frames: c.track.len() as u64,
                    track_rms_m: rms(&c.track),
                    located_frames: c.located.len() as u64,
                    located_rms_m: rms(&c.located),
                    reachable_frames: c.reachable.len() as u64,
                    reachable_rms_m: rms(&c.reachable),
                    reachable_track_rms_m: rms(&c.reachable_track),
                };
                (name.to_string(), figures)
            })
            .collect(),
        hold_jitter_rad: rms(&jitter),
    })
}

/// One way of seeing the target's rows, as [`tracking`] gathers them for [`TargetSighted`].
#[derive(Default)]
struct Sighted {
    frames: u64,
    track: Vec<f64>,
    located: Vec<f64>,
    reachable: Vec<f64>,
    reachable_track: Vec<f64>,
}

/// The true target at `time` (s), linearly between the two rows around it (rows in time order);
/// none outside the rows or where either has no target.
fn true_target_at(rows: &[RecordRow], time: f64) -> Option<Point3<f64>> {
    let after = rows.partition_point(|r| r.time < time);
    let next = rows.get(after)?;
    let to = Point3::from(next.target?);
    if next.time <= time || after == 0 {
        return (next.time - time <= 1e-9).then_some(to);
    }
    let previous = &rows[after - 1];
    let from = Point3::from(previous.target?);
    let s = (time - previous.time) / (next.time - previous.time);
    Some(from + (to - from) * s)
}

/// Short joint keys of the summary: `j1` for the first joint, and so on.
pub fn joint_key(index: usize) -> String {
    format!("j{}", index + 1)
}

/// Vision's error per estimated joint over the rows that have an estimate.
pub fn estimate_errors(estimated: &[bool], rows: &[RecordRow]) -> BTreeMap<String, EstimateError> {
    estimated
        .iter()
        .enumerate()
        .filter(|(_, e)| **e)
        .filter_map(|(i, _)| {
            let errors: Vec<f64> = rows
                .iter()
                .filter_map(|r| r.estimate.as_ref().map(|e| e.q[i] - r.truth[i]))
                .collect();
            if errors.is_empty() {
                return None;
            }
            // While a camera sees nothing of some marker.
            let hidden: Vec<f64> = rows
                .iter()
                .filter_map(|r| r.estimate.as_ref().map(|e| (e, r)))
                .filter(|(e, _)| {
                    e.detections
                        .iter()
                        .flatten()
                        .any(|d| d.visibility == Visibility::Hidden)
                })
                .map(|(e, r)| (e.q[i] - r.truth[i]).abs())
                .collect();
            let n = errors.len() as f64;
            // The error in sigmas, where the estimate has one.
            let z: Vec<f64> = rows
                .iter()
                .filter_map(|r| {
                    let e = r.estimate.as_ref()?;
                    let s = e.sigma[i].filter(|s| *s > 0.0)?;
                    Some((e.q[i] - r.truth[i]) / s)
                })
                .collect();
            let within =
                |k: f64| z.iter().filter(|z| z.abs() <= k).count() as f64 / z.len().max(1) as f64;
            Some((
                joint_key(i),
                EstimateError {
                    mean_abs_err: errors.iter().map(|e| e.abs()).sum::<f64>() / n,
                    rms_err: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
                    max_abs_err: errors.iter().fold(0.0, |m, e| m.max(e.abs())),
                    sign_flips: errors
                        .iter()
                        .filter(|e| e.abs() > std::f64::consts::FRAC_PI_2)
                        .count() as u64,
                    frames: errors.len() as u64,
                    hidden_frames: hidden.len() as u64,
                    hidden_mean_abs_err: hidden.iter().fold(0.0, |a, e| a + e)
                        / hidden.len().max(1) as f64,
                    hidden_max_abs_err: hidden.iter().fold(0.0, |m, e| m.max(*e)),
                    sigma_frames: z.len() as u64,
                    within_1_sigma: within(1.0),
                    within_2_sigma: within(2.0),
                    calibrated: calibrated_range(&z),
                },
            ))
        })
        .collect()
}

/// Rows that have a vision estimate.
pub fn estimated_frames(rows: &[RecordRow]) -> u64 {
    rows.iter().filter(|r| r.estimate.is_some()).count() as u64
}

/// Mean of the fits' RMS image residuals (px); 0 without estimates.
pub fn mean_residual_px(rows: &[RecordRow]) -> f64 {
    let fits: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.estimate.as_ref().map(|e| e.residual_px))
        .collect();
    // From +0 (see `tracking`), so that no estimates give 0, not -0.
    fits.iter().fold(0.0, |a, f| a + f) / fits.len().max(1) as f64
}

/// Detection failures per camera and marker.
pub fn detection_counts(
    robot: &RobotDescription,
    camera_names: &[String],
    rows: &[RecordRow],
) -> BTreeMap<String, BTreeMap<String, DetectionCount>> {
    let mut out: BTreeMap<String, BTreeMap<String, DetectionCount>> = BTreeMap::new();
    for (c, camera) in camera_names.iter().enumerate() {
        let per_marker = out.entry(camera.clone()).or_default();
        for m in &robot.markers {
            per_marker.entry(m.name.clone()).or_default();
        }
        for row in rows {
            let Some(e) = &row.estimate else { continue };
            for (m, d) in e.detections[c].iter().enumerate() {
                let count = per_marker
                    .get_mut(&robot.markers[m].name)
                    .expect("every marker has an entry");
                match d.visibility {
                    Visibility::Hidden => count.missed += 1,
                    Visibility::Partial => count.partial += 1,
                    Visibility::Whole => {}
                }
            }
        }
    }
    out
}

/// Seconds of settling left out of command-tracking statistics.
pub const SETTLE_S: f64 = 1.0;

/// Per-joint command tracking over the rows after `settle_s`.
pub fn command_tracking(
    robot: &RobotDescription,
    rows: &[RecordRow],
    settle_s: f64,
) -> BTreeMap<String, CommandTracking> {
    robot
        .joints
        .iter()
        .enumerate()
        .map(|(i, joint)| {
            let mut sum = 0.0;
            let mut max: f64 = 0.0;
            let mut count = 0usize;
            let mut within = true;
            for row in rows {
                let angle = row.truth[i];
                within &= angle >= joint.limits.0 - 1e-3 && angle <= joint.limits.1 + 1e-3;
                if row.time < settle_s {
                    continue;
                }
                let e = angle - row.commanded[i];
                sum += e * e;
                max = max.max(e.abs());
                count += 1;
            }
            let rms = if count > 0 {
                (sum / count as f64).sqrt()
            } else {
                0.0
            };
            (
                joint.name.clone(),
                CommandTracking {
                    rms_err: rms,
                    max_abs_err: max,
                    within_limits: within,
                },
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControlStep;

    /// A row at `time` with the end effector at `ee` and the target at `target` (world frame).
    fn row(time: f64, ee: [f64; 3], target: [f64; 3]) -> RecordRow {
        RecordRow {
            time,
            commanded: vec![0.0; 4],
            truth: vec![0.0; 4],
            end_effector: ee,
            target: Some(target),
            estimate: None,
            target_seen: None,
            control: Some(ControlStep {
                time,
                end_effector: Point3::from(ee),
                target: None,
                reference: vec![0.0; 4],
            }),
        }
    }

    #[test]
    fn the_excess_is_the_distance_beyond_the_closest_reach() {
        // ivr2021 with joint2 frozen; joint2 sits at (0, 0, 4.5).
        let robot = RobotDescription::default_robot();
        let frozen = [false, true, false, false];
        let rows = [
            // 0.5 m below joint2's level, beside it: the closest pose is level with joint2, 0.5
            // m above; the end effector 0.8 m from it is 0.3 m beyond the closest.
            row(6.0, [-2.673, 4.5, 4.5 + 0.3], [-2.673, 4.5, 4.0]),
            // In reach (5 m from joint2, level with it): 0.01 m off is 0.01 m beyond.
            row(7.0, [5.01, 0.0, 4.5], [5.0, 0.0, 4.5]),
            // 1 m right above joint2: the closest the arm gets is the corner of joint4 at its
            // limit and joint3 at 0, (2.8, 0, 3.2) from joint2: sqrt(2.8^2 + 2.2^2) = 3.561 m.
            // The end effector on that corner is no further than the closest.
            row(8.0, [2.8, 0.0, 7.7], [0.0, 0.0, 5.5]),
            // Before settling: left out.
            row(1.0, [9.0, 9.0, 9.0], [5.0, 0.0, 4.5]),
        ];
        let reach = reach_distances(&robot, &frozen, &rows);
        assert!((reach[0].unwrap() - 0.5).abs() < 1e-6, "{reach:?}");
        assert!(reach[1].unwrap() <= REACH_TOLERANCE_M);
        assert!((reach[2].unwrap() - (2.8f64.powi(2) + 2.2f64.powi(2)).sqrt()).abs() < 1e-4);
        let t = tracking(&rows, &reach, 5.0).expect("controlled");
        assert_eq!((t.frames, t.reachable_frames), (3, 1));
        let expected = ((0.3f64.powi(2) + 0.01f64.powi(2)) / 3.0).sqrt();
        assert!((t.excess_rms_m - expected).abs() < 1e-4, "{t:?}");
        assert!((t.excess_max_m - 0.3).abs() < 1e-4);
        assert_eq!(t.excess_over_0_1_m_frames, 1);
        assert!((t.rms_reachable_m - 0.01).abs() < 1e-9);
    }

    #[test]
    fn the_track_is_judged_against_the_target_at_its_plan_s_time() {
        use crate::estimate::target::TargetSighting;
        // A target moving 0.6 m/s along x; rows every 1/30 s, each holding the plan made one step
        // (1/120 s) after the row before, whose track has the target exactly where it then was.
        let (period, dt) = (1.0 / 30.0, 1.0 / 120.0);
        let at = |t: f64| [0.6 * t, 4.0, 5.0];
        let whole = TargetSighting {
            seen: TargetSeen::Located,
            centre: None,
            rim_rms_px: None,
            regions: 1,
        };
        let rows: Vec<RecordRow> = (0..300)
            .map(|i| {
                let time = i as f64 * period;
                let mut r = row(time, at(time), at(time));
                r.target_seen = Some(TargetObservation {
                    position: None,
                    measurement: None,
                    sightings: vec![whole; 2],
                });
                let planned = time - period + dt;
                r.control = (i > 0).then(|| ControlStep {
                    time: planned,
                    end_effector: Point3::from(at(planned)),
                    target: Some(Point3::from(at(planned))),
                    reference: vec![0.0; 4],
                });
                r
            })
            .collect();
        let reach = vec![Some(0.0); rows.len()];
        let t = tracking(&rows, &reach, 5.0).expect("controlled");
        let whole = &t.target_by_sighting["whole"];
        // Against the row's own target it would be 0.6 m/s x 0.025 s = 0.015 m.
        assert_eq!(whole.track_frames, whole.frames);
        assert!(whole.track_rms_m < 1e-9, "{whole:?}");
        assert_eq!(true_target_at(&rows, -1.0), None);
        assert_eq!(true_target_at(&rows, 1e3), None);
    }

    #[test]
    fn each_way_of_seeing_has_its_share_of_the_reachable_error() {
        use crate::estimate::target::TargetSighting;
        let sighting = |seen| TargetSighting {
            seen,
            centre: None,
            rim_rms_px: None,
            regions: 1,
        };
        // After 5 s: whole rows with the end effector 0.02 m off, pieces 0.04 m off and the track
        // 0.01 m off; every other row out of reach.
        let rows: Vec<RecordRow> = (0..40)
            .map(|i| {
                let (time, target) = (4.0 + 0.1 * i as f64, [1.0, 4.0, 5.0]);
                let (seen, off) = match i % 4 < 2 {
                    true => (TargetSeen::Located, 0.02),
                    false => (TargetSeen::Piece, 0.04),
                };
                let mut r = row(time, [1.0 + off, 4.0, 5.0], target);
                r.target_seen = Some(TargetObservation {
                    position: None,
                    measurement: None,
                    sightings: vec![sighting(seen), sighting(TargetSeen::Located)],
                });
                if let Some(c) = r.control.as_mut() {
                    c.target = Some(Point3::new(1.0, 4.0, 5.01));
                }
                r
            })
            .collect();
        let reach: Vec<Option<f64>> = (0..40)
            .map(|i| Some(if i % 2 == 0 { 0.0 } else { 1.0 }))
            .collect();
        let t = tracking(&rows, &reach, 5.0).expect("controlled");
        let (whole, pieces) = (
            &t.target_by_sighting["whole"],
            &t.target_by_sighting["pieces"],
        );
        // Rows 10..40: 14 whole (7 of them in reach) and 16 pieces (8 in reach).
        assert_eq!((whole.frames, whole.reachable_frames), (14, 7), "{whole:?}");
        assert_eq!(
            (pieces.frames, pieces.reachable_frames),
            (16, 8),
            "{pieces:?}"
        );
        assert!((whole.reachable_rms_m - 0.02).abs() < 1e-9, "{whole:?}");
        assert!((pieces.reachable_rms_m - 0.04).abs() < 1e-9, "{pieces:?}");
        assert!(
            (pieces.reachable_track_rms_m - 0.01).abs() < 1e-9,
            "{pieces:?}"
        );
        let reachable = (7.0 * 0.02f64.powi(2) + 8.0 * 0.04f64.powi(2)) / 15.0;
        assert!((t.rms_reachable_m - reachable.sqrt()).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn no_rows_give_a_plus_zero_mean_not_minus_zero() {
        // `Sum` for f64 starts from -0.0, which the summary printed as "-0.0".
        assert_eq!(mean_residual_px(&[]).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn a_camera_that_missed_every_marker_in_every_frame_is_blind() {
        let count = |missed| DetectionCount { missed, partial: 0 };
        let camera = |missed: [u64; 2]| -> BTreeMap<String, DetectionCount> {
            [
                ("green".to_string(), count(missed[0])),
                ("red".to_string(), count(missed[1])),
            ]
            .into_iter()
            .collect()
        };
        let detections: BTreeMap<String, BTreeMap<String, DetectionCount>> = [
            ("camera1".to_string(), camera([10, 10])),
            ("camera2".to_string(), camera([10, 9])),
        ]
        .into_iter()
        .collect();
        assert_eq!(blind_cameras(&detections, 10), vec!["camera1".to_string()]);
        assert!(blind_cameras(&detections, 11).is_empty());
        assert!(blind_cameras(&detections, 0).is_empty());
    }
}
