//! Reports of a run: the time series (CSV) and the summary (JSON).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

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
    writer.write_record(&header).map_err(csv_err)?;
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
