//! Reports of a run: the time series (CSV), the summary (JSON and markdown) and plots (PNG).

pub mod plots;

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::estimate::Visibility;
use crate::robot::RobotDescription;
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
    fits.iter().sum::<f64>() / fits.len().max(1) as f64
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
    writer.write_record(&header).map_err(csv_err)?;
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
            for t in &e.triangulated {
                match t {
                    Some(p) => record.extend(p.coords.iter().map(|&v| number(v))),
                    None => record.extend(["", "", ""].map(String::from)),
                }
            }
        }
        record.resize(columns, String::new());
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
