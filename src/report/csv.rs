//! The CSV files of a run: `timeseries.csv` (one row per frame pair) and `fk_table.csv`.

use std::path::Path;

use nalgebra::Point3;

use super::error::ReportError;
use super::record::RecordRow;
use super::stats::FkCheck;
use crate::estimate::end_effector_from_images;
use crate::robot::{Kinematics, RobotDescription};

/// `timeseries.csv`, written as the run goes: a header, then rows appended and flushed in whole
/// lines, so that a run stopped at any moment leaves a file whole up to its last flush.
pub struct TimeseriesWriter {
    file: std::fs::File,
    path: std::path::PathBuf,
    /// Rows formatted since the last flush.
    pending: csv::Writer<Vec<u8>>,
    kinematics: Kinematics,
    columns: usize,
    target_cameras: usize,
}

impl TimeseriesWriter {
    /// Creates the file at `path` and writes the header: the columns of `robot`'s joints and
    /// markers, per camera of `camera_names`, and per camera how it counted for the target for
    /// the first `target_cameras` (those that look for one; 0 when there is no target).
    pub fn create(
        path: &Path,
        robot: &RobotDescription,
        camera_names: &[String],
        target_cameras: usize,
    ) -> Result<Self, ReportError> {
        let io_err = |source| ReportError::Io {
            file: path.to_path_buf(),
            source,
        };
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
        let target_cameras = target_cameras.min(camera_names.len());
        for camera in camera_names.iter().take(target_cameras) {
            header.push(format!("{camera}_target_state"));
        }
        let file = std::fs::File::create(path).map_err(io_err)?;
        let mut writer = Self {
            file,
            path: path.to_path_buf(),
            pending: csv::Writer::from_writer(Vec::new()),
            kinematics: Kinematics::new(robot),
            columns: header.len(),
            target_cameras,
        };
        writer.write_record(&header)?;
        writer.flush()?;
        Ok(writer)
    }

    fn write_record(&mut self, record: &[String]) -> Result<(), ReportError> {
        self.pending
            .write_record(record)
            .map_err(|source| ReportError::Csv {
                file: self.path.clone(),
                source,
            })
    }

    /// Formats one row (written at the next [`TimeseriesWriter::flush`]).
    pub fn row(&mut self, row: &RecordRow) -> Result<(), ReportError> {
        let (kinematics, columns, target_cameras) =
            (&self.kinematics, self.columns, self.target_cameras);
        let number = |v: f64| format!("{v:.9}");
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
            point(end_effector_from_images(kinematics, e));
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
        self.write_record(&record)
    }

    /// Writes the rows formatted so far to the file, in one write of whole lines.
    pub fn flush(&mut self) -> Result<(), ReportError> {
        use std::io::Write;
        let io_err = |source| ReportError::Io {
            file: self.path.clone(),
            source,
        };
        let formatted = std::mem::replace(&mut self.pending, csv::Writer::from_writer(Vec::new()));
        let bytes = formatted.into_inner().map_err(|e| io_err(e.into_error()))?;
        self.file.write_all(&bytes).map_err(io_err)
    }
}

/// Writes `timeseries.csv`: one row per recorded instant.
pub fn write_timeseries(
    path: &Path,
    robot: &RobotDescription,
    camera_names: &[String],
    rows: &[RecordRow],
) -> Result<(), ReportError> {
    // How each camera counted for the target, when there is one.
    let target_cameras = rows
        .iter()
        .find_map(|r| r.target_seen.as_ref().map(|t| t.sightings.len()))
        .unwrap_or(0);
    let mut writer = TimeseriesWriter::create(path, robot, camera_names, target_cameras)?;
    for row in rows {
        writer.row(row)?;
    }
    writer.flush()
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
