//! Reports of a run: the time series (CSV), the summary (JSON and markdown) and plots (PNG).

pub mod plots;

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use nalgebra::{Point3, Vector3};

use crate::control::is_reachable;
use crate::estimate::{Visibility, end_effector_from_images};
use crate::robot::{Kinematics, RobotDescription};
use crate::scenario::JointSchedule;
use crate::sim::record::RecordRow;

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: std::path::PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The CSV writer failed.
    #[error("{file}: {source}")]
    Csv {
        /// The file.
        file: std::path::PathBuf,
        /// The underlying error.
        source: csv::Error,
    },
}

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

/// The summary of a run, written as `summary.json`. Other tools read these key names: keep them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The scenario's name.
    pub scenario: String,
    /// The robot's name.
    pub robot: String,
    /// Sim seconds run.
    pub sim_s: f64,
    /// Wall-clock seconds the run took.
    pub wall_s: f64,
    /// Camera frame pairs captured.
    pub captured_frames: u64,
    /// Physics steps run.
    pub physics_steps: u64,
    /// Physics steps per sim second.
    pub physics_hz: f64,
    /// Sim seconds per wall second.
    pub realtime_factor: f64,
    /// Seconds at the start left out of `physics_tracking`.
    pub settle_s: f64,
    /// Per joint, how closely physics followed the commands (scenario-driven runs).
    pub physics_tracking: BTreeMap<String, CommandTracking>,
    /// Per estimated joint (`j1` to `j4`), vision's error against physics truth.
    pub joints: BTreeMap<String, EstimateError>,
    /// Per camera, per marker: detection failures.
    pub detections: BTreeMap<String, BTreeMap<String, DetectionCount>>,
    /// Frame pairs estimated.
    pub estimated_frames: u64,
    /// Mean RMS image residual of the fits (px).
    pub mean_residual_px: f64,
    /// Closed-loop tracking of the target (controlled scenarios only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking: Option<Tracking>,
    /// The forward-kinematics check of held poses (pose-sequence scenarios only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fk_check: Option<FkCheck>,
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
    /// RMS distance between the target vision triangulated and the true target (m).
    pub target_vision_rms_m: f64,
    /// Rows in which vision located the target.
    pub target_seen_frames: u64,
    /// RMS change of the true joint-angle rate from one row to the next while the target is out
    /// of reach (rad per row, squared differences): jitter while holding the closest pose.
    pub hold_jitter_rad: f64,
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
/// in the frame of the first joint (SPEC's frame of `K(q)`).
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

/// Writes `fk_table.csv`: one row per held pose.
pub fn write_fk_table(
    path: &Path,
    robot: &RobotDescription,
    check: &FkCheck,
) -> Result<(), ReportError> {
    let csv_err = |source| ReportError::Csv {
        file: path.to_path_buf(),
        source,
    };
    let mut writer = csv::Writer::from_path(path).map_err(csv_err)?;
    let mut header = vec!["pose".to_string(), "frames".to_string()];
    for suffix in ["true", "est"] {
        header.extend(robot.joints.iter().map(|j| format!("{}_{suffix}", j.name)));
    }
    for what in ["image", "fk_est", "fk_true"] {
        header.extend(["x", "y", "z"].map(|a| format!("ee_{what}_{a}")));
    }
    header.extend(
        [
            "image_vs_fk_est_m",
            "image_vs_fk_true_m",
            "fk_est_vs_fk_true_m",
        ]
        .map(String::from),
    );
    writer.write_record(&header).map_err(csv_err)?;
    for r in &check.rows {
        let mut record = vec![r.pose.to_string(), r.frames.to_string()];
        let number = |v: &f64| format!("{v:.6}");
        record.extend(r.q_true.iter().chain(&r.q_est).map(number));
        record.extend(
            r.image
                .iter()
                .chain(&r.fk_est)
                .chain(&r.fk_true)
                .map(number),
        );
        record.extend(
            [r.image_vs_fk(), r.image_vs_truth(), r.fk_vs_truth()]
                .iter()
                .map(number),
        );
        writer.write_record(&record).map_err(csv_err)?;
    }
    writer.flush().map_err(|source| ReportError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// Tracking statistics of a controlled run; `None` when no row has a control step.
pub fn tracking(
    robot: &RobotDescription,
    frozen: &[bool],
    rows: &[RecordRow],
    settle_s: f64,
) -> Option<Tracking> {
    if !rows.iter().any(|r| r.control.is_some()) {
        return None;
    }
    let k = Kinematics::new(robot);
    let after: Vec<&RecordRow> = rows
        .iter()
        .filter(|r| r.time >= settle_s && r.target.is_some())
        .collect();
    let mut all = Vec::new();
    let mut reachable = Vec::new();
    let mut vision = Vec::new();
    let mut jitter = Vec::new();
    let mut previous: Option<(&RecordRow, bool)> = None;
    let mut before_previous: Option<&RecordRow> = None;
    for row in &after {
        let target = Point3::from(row.target.expect("filtered"));
        let error = (Point3::from(row.end_effector) - target).norm();
        all.push(error);
        let reach = is_reachable(&k, &target, frozen);
        if reach {
            reachable.push(error);
        }
        if let Some(seen) = row.target_seen.as_ref().and_then(|t| t.position) {
            vision.push((seen - target).norm());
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
        target_vision_rms_m: rms(&vision),
        target_seen_frames: vision.len() as u64,
        hold_jitter_rad: rms(&jitter),
    })
}

/// Writes `plots/tracking.png`: x, y and z of the target and the end effector, true and as vision
/// saw them, and the distance between the true ones; the spans of time the target is in reach
/// (with the `frozen` joints held at 0) shaded.
pub fn write_tracking_plot(
    dir: &Path,
    robot: &RobotDescription,
    frozen: &[bool],
    rows: &[RecordRow],
) -> Result<Option<std::path::PathBuf>, ReportError> {
    if !rows.iter().any(|r| r.control.is_some()) {
        return Ok(None);
    }
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        file: dir.to_path_buf(),
        source,
    })?;
    let k = Kinematics::new(robot);
    let origin = k.reference_origin();
    let time: Vec<f64> = rows.iter().map(|r| r.time).collect();
    let axis = |i: usize, f: &dyn Fn(&RecordRow) -> Option<[f64; 3]>| -> Vec<f64> {
        rows.iter()
            .map(|r| f(r).map_or(f64::NAN, |p| p[i] - origin[i]))
            .collect()
    };
    let target_true = |r: &RecordRow| r.target;
    let target_seen = |r: &RecordRow| {
        r.target_seen
            .as_ref()
            .and_then(|t| t.position)
            .map(|p| p.coords.into())
    };
    let ee_true = |r: &RecordRow| Some(r.end_effector);
    let ee_vision = |r: &RecordRow| {
        r.estimate
            .as_ref()
            .map(|e| k.end_effector(&e.q).coords.into())
    };
    let series: Vec<[Vec<f64>; 4]> = (0..3)
        .map(|i| {
            [
                axis(i, &target_true),
                axis(i, &target_seen),
                axis(i, &ee_true),
                axis(i, &ee_vision),
            ]
        })
        .collect();
    let distance: Vec<f64> = rows
        .iter()
        .map(|r| {
            r.target.map_or(f64::NAN, |t| {
                (Vector3::from(t) - Vector3::from(r.end_effector)).norm()
            })
        })
        .collect();
    let names = ["x (m)", "y (m)", "z (m)"];
    let mut panels: Vec<plots::Panel> = series
        .iter()
        .zip(names)
        .map(|(s, y_desc)| plots::Panel {
            y_desc,
            lines: vec![
                plots::Line {
                    label: "target (truth)",
                    values: &s[0],
                    colour: plotters::style::BLACK,
                    width: 2,
                },
                plots::Line {
                    label: "target (vision)",
                    values: &s[1],
                    colour: plotters::style::RGBColor(240, 150, 30),
                    width: 1,
                },
                plots::Line {
                    label: "end effector (truth)",
                    values: &s[2],
                    colour: plotters::style::RGBColor(30, 90, 200),
                    width: 2,
                },
                plots::Line {
                    label: "end effector (vision)",
                    values: &s[3],
                    colour: plotters::style::RGBColor(220, 60, 30),
                    width: 1,
                },
            ],
            symmetric: false,
        })
        .collect();
    panels.push(plots::Panel {
        y_desc: "distance (m)",
        lines: vec![plots::Line {
            label: "|end effector - target| (truth)",
            values: &distance,
            colour: plotters::style::RGBColor(30, 90, 200),
            width: 1,
        }],
        symmetric: false,
    });
    // Spans of rows with the target in reach, as the tracking figures count them.
    let mut spans: Vec<(f64, f64)> = Vec::new();
    let mut open: Option<f64> = None;
    for r in rows {
        let reach = r
            .target
            .is_some_and(|t| is_reachable(&k, &Point3::from(t), frozen));
        match (reach, open) {
            (true, None) => open = Some(r.time),
            (false, Some(start)) => {
                spans.push((start, r.time));
                open = None;
            }
            _ => {}
        }
    }
    if let (Some(start), Some(last)) = (open, rows.last()) {
        spans.push((start, last.time));
    }
    let path = dir.join("tracking.png");
    plots::plot_panels_shaded(
        &path,
        "Target vs end effector, frame of joint1 (controller works from vision only)",
        &time,
        &panels,
        Some(plots::Shade {
            label: "target in reach",
            spans: &spans,
        }),
    )?;
    Ok(Some(path))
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
            let n = errors.len() as f64;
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

/// Writes `timeseries.csv`: one row per recorded instant.
pub fn write_timeseries(
    path: &Path,
    robot: &RobotDescription,
    camera_names: &[String],
    rows: &[RecordRow],
) -> Result<(), ReportError> {
    let csv_err = |source| ReportError::Csv {
        file: path.to_path_buf(),
        source,
    };
    let mut writer = csv::Writer::from_path(path).map_err(csv_err)?;
    let mut header = vec!["time".to_string()];
    for j in &robot.joints {
        header.push(format!("{}_cmd", j.name));
    }
    for j in &robot.joints {
        header.push(format!("{}_true", j.name));
    }
    for axis in ["x", "y", "z"] {
        header.push(format!("ee_true_{axis}"));
    }
    for axis in ["x", "y", "z"] {
        header.push(format!("target_true_{axis}"));
    }
    for j in &robot.joints {
        header.push(format!("{}_est", j.name));
    }
    for j in &robot.joints {
        header.push(format!("{}_sigma", j.name));
    }
    header.push("residual_px".into());
    for camera in camera_names {
        for m in &robot.markers {
            for f in ["state", "u", "v"] {
                header.push(format!("{camera}_{}_{f}", m.name));
            }
        }
    }
    for m in &robot.markers {
        for axis in ["x", "y", "z"] {
            header.push(format!("{}_tri_{axis}", m.name));
        }
    }
    // End effector from the estimate (K(q est)) and from the images, the target vision located
    // and what the images measured of it (pieces of it too), and what the controller used.
    for what in [
        "ee_est",
        "ee_image",
        "target_est",
        "target_measured",
        "control_ee",
        "control_target",
    ] {
        for axis in ["x", "y", "z"] {
            header.push(format!("{what}_{axis}"));
        }
    }
    // How each camera counted for the target, when there is one.
    let target_cameras = rows
        .iter()
        .find_map(|r| r.target_seen.as_ref().map(|t| t.sightings.len()))
        .unwrap_or(0)
        .min(camera_names.len());
    for camera in camera_names.iter().take(target_cameras) {
        header.push(format!("{camera}_target_state"));
    }
    writer.write_record(&header).map_err(csv_err)?;
    let kinematics = Kinematics::new(robot);
    let columns = header.len();
    let number = |v: f64| format!("{v:.9}");
    for row in rows {
        let mut record = vec![number(row.time)];
        record.extend(row.commanded.iter().map(|&v| number(v)));
        record.extend(row.truth.iter().map(|&v| number(v)));
        record.extend(row.end_effector.iter().map(|&v| number(v)));
        match row.target {
            Some(t) => record.extend(t.iter().map(|&v| number(v))),
            None => record.extend(["", "", ""].map(String::from)),
        }
        if let Some(e) = &row.estimate {
            record.extend(e.q.iter().map(|&v| number(v)));
            record.extend(e.sigma.iter().map(|s| s.map(number).unwrap_or_default()));
            record.push(number(e.residual_px));
            for camera in &e.detections {
                for d in camera {
                    record.push(d.visibility.name().into());
                    match d.centroid {
                        Some(c) => record.extend([number(c.x), number(c.y)]),
                        None => record.extend([String::new(), String::new()]),
                    }
                }
            }
            let mut point = |p: Option<Point3<f64>>| match p {
                Some(p) => record.extend(p.coords.iter().map(|&v| number(v))),
                None => record.extend(["", "", ""].map(String::from)),
            };
            for t in &e.triangulated {
                point(*t);
            }
            let target = row.target_seen.as_ref();
            point(Some(kinematics.end_effector(&e.q)));
            point(end_effector_from_images(&kinematics, e));
            point(target.and_then(|t| t.position));
            point(target.and_then(|t| t.measurement.map(|m| m.centre)));
        } else {
            record.resize(columns - 6 - target_cameras, String::new());
        }
        // What the controller worked with at this instant: the end effector and the target now.
        if let Some(c) = &row.control {
            record.extend(c.end_effector.coords.iter().map(|&v| number(v)));
            match c.target {
                Some(p) => record.extend(p.coords.iter().map(|&v| number(v))),
                None => record.extend(["", "", ""].map(String::from)),
            }
        }
        record.resize(columns - target_cameras, String::new());
        for c in 0..target_cameras {
            let seen = row.target_seen.as_ref().and_then(|t| t.sightings.get(c));
            record.push(seen.map(|s| s.seen.name()).unwrap_or_default().into());
        }
        writer.write_record(&record).map_err(csv_err)?;
    }
    writer.flush().map_err(|source| ReportError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// Writes `summary.json`.
pub fn write_summary(path: &Path, summary: &Summary) -> Result<(), ReportError> {
    let text = serde_json::to_string_pretty(summary).expect("a summary always serialises");
    std::fs::write(path, text + "\n").map_err(|source| ReportError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// Writes `plots/<joint>.png` for every estimated joint: estimate vs truth, and the error.
pub fn write_joint_plots(
    dir: &Path,
    robot: &RobotDescription,
    estimated: &[bool],
    rows: &[RecordRow],
) -> Result<Vec<std::path::PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        file: dir.to_path_buf(),
        source,
    })?;
    let with_estimate: Vec<&RecordRow> = rows.iter().filter(|r| r.estimate.is_some()).collect();
    if with_estimate.is_empty() {
        return Ok(Vec::new());
    }
    let time: Vec<f64> = with_estimate.iter().map(|r| r.time).collect();
    let mut written = Vec::new();
    for (i, joint) in robot.joints.iter().enumerate() {
        if !estimated[i] {
            continue;
        }
        let truth: Vec<f64> = with_estimate.iter().map(|r| r.truth[i]).collect();
        let estimate: Vec<f64> = with_estimate
            .iter()
            .map(|r| r.estimate.as_ref().expect("filtered").q[i])
            .collect();
        let path = dir.join(format!("{}.png", joint.name));
        plots::plot_joint(
            &path,
            &plots::JointSeries {
                name: &joint.name,
                time: &time,
                truth: &truth,
                estimate: &estimate,
            },
        )?;
        written.push(path);
    }
    Ok(written)
}

/// Writes `summary.md`: the run and, per estimated joint, vision's error, as a table.
pub fn write_summary_markdown(path: &Path, summary: &Summary) -> Result<(), ReportError> {
    let mut md = format!(
        "# {} on {}\n\n{:.1} sim s in {:.1} wall s, {} camera frame pairs, {} estimated, \
         mean fit residual {:.2} px.\n\n",
        summary.scenario,
        summary.robot,
        summary.sim_s,
        summary.wall_s,
        summary.captured_frames,
        summary.estimated_frames,
        summary.mean_residual_px
    );
    if !summary.joints.is_empty() {
        md.push_str(
            "| joint | mean abs err (rad) | RMS (rad) | max abs (rad) | sign flips | frames |\n",
        );
        md.push_str("| --- | --- | --- | --- | --- | --- |\n");
        for (joint, e) in &summary.joints {
            md.push_str(&format!(
                "| {joint} | {:.4} | {:.4} | {:.4} | {} | {} |\n",
                e.mean_abs_err, e.rms_err, e.max_abs_err, e.sign_flips, e.frames
            ));
        }
        md.push('\n');
    }
    if !summary.detections.is_empty() {
        md.push_str("| camera | marker | missed | partial |\n| --- | --- | --- | --- |\n");
        for (camera, markers) in &summary.detections {
            for (marker, d) in markers {
                md.push_str(&format!(
                    "| {camera} | {marker} | {} | {} |\n",
                    d.missed, d.partial
                ));
            }
        }
        md.push('\n');
    }
    if let Some(t) = &summary.tracking {
        md.push_str(&format!(
            "Tracking after {:.0} s ({} frames, {} with the target in reach): RMS {:.4} m over the \
             reachable part (max {:.4} m), RMS {:.4} m over all (max {:.4} m); target located by \
             vision in {} frames, {:.4} m RMS from the truth; jitter while holding {:.2e} rad.\n\n",
            t.settle_s,
            t.frames,
            t.reachable_frames,
            t.rms_reachable_m,
            t.max_reachable_m,
            t.rms_m,
            t.max_m,
            t.target_seen_frames,
            t.target_vision_rms_m,
            t.hold_jitter_rad
        ));
    }
    if let Some(fk) = &summary.fk_check {
        md.push_str(&format!(
            "Forward-kinematics check, {} held poses (frame of joint1, m; each averaged over its \
             settled frames): mean |image - K(q est)| {:.4} m (max {:.4}), mean |image - K(q true)| \
             {:.4} m, mean |K(q est) - K(q true)| {:.4} m.\n\n",
            fk.poses,
            fk.mean_image_vs_fk_m,
            fk.max_image_vs_fk_m,
            fk.mean_image_vs_truth_m,
            fk.mean_fk_vs_truth_m
        ));
        md.push_str("| pose | q true | q est | end effector from images | K(q est) | K(q true) | image vs K(q est) | image vs K(q true) |\n");
        md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
        let list = |v: &[f64], digits: usize| {
            v.iter()
                .map(|x| format!("{x:.digits$}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        for r in &fk.rows {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {:.4} | {:.4} |\n",
                r.pose,
                list(&r.q_true, 3),
                list(&r.q_est, 3),
                list(&r.image, 3),
                list(&r.fk_est, 3),
                list(&r.fk_true, 3),
                r.image_vs_fk(),
                r.image_vs_truth()
            ));
        }
        md.push('\n');
    }
    md.push_str("| joint | physics vs command RMS (rad) | max (rad) | within limits |\n| --- | --- | --- | --- |\n");
    for (joint, t) in &summary.physics_tracking {
        md.push_str(&format!(
            "| {joint} | {:.5} | {:.5} | {} |\n",
            t.rms_err, t.max_abs_err, t.within_limits
        ));
    }
    std::fs::write(path, md).map_err(|source| ReportError::Io {
        file: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
