//! A finished run's reports: its summary assembled from the rows, and every file written.

use std::path::Path;

use super::csv::{write_fk_table, write_timeseries};
use super::error::ReportError;
use super::markdown::write_summary_markdown;
use super::plots::{write_joint_plots, write_tracking_plot};
use super::record::RecordRow;
use super::stats::{
    SETTLE_S, TRACKING_SETTLE_S, command_tracking, detection_counts, estimate_errors,
    estimated_frames, fk_check, in_reach, mean_residual_px, reach_distances, tracking,
};
use super::summary::{Summary, Timing, write_summary};
use crate::robot::RobotDescription;
use crate::scenario::JointSchedule;

/// What the runner measured of a run beside its rows.
#[derive(Clone, Debug, PartialEq)]
pub struct RunFacts {
    /// The scenario's name.
    pub scenario: String,
    /// Whether the run was stopped (SIGINT, SIGTERM) before its end.
    pub interrupted: bool,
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
    /// Where the wall time went, for runs with the cameras.
    pub timing: Option<Timing>,
}

/// A run's rows with what is needed to read them: the input of every report.
#[derive(Clone, Debug)]
pub struct RunData<'a> {
    /// The robot that ran.
    pub robot: &'a RobotDescription,
    /// The scenario's joint schedule (held poses, for the forward-kinematics check).
    pub schedule: &'a JointSchedule,
    /// The cameras' names, in rig order.
    pub camera_names: &'a [String],
    /// Per joint, whether vision estimated it.
    pub estimated: &'a [bool],
    /// The rows, in time order.
    pub rows: &'a [RecordRow],
    /// Per row with a target, the closest any pose within the limits gets to it (m), with the
    /// scenario's frozen joints held: its target is in reach where that is 0.
    pub reach: Vec<Option<f64>>,
}

impl<'a> RunData<'a> {
    /// The rows of a run with `frozen` joints held at 0; finds each row's closest reach once.
    pub fn new(
        robot: &'a RobotDescription,
        schedule: &'a JointSchedule,
        frozen: &[bool],
        camera_names: &'a [String],
        estimated: &'a [bool],
        rows: &'a [RecordRow],
    ) -> Self {
        Self {
            reach: reach_distances(robot, frozen, rows),
            robot,
            schedule,
            camera_names,
            estimated,
            rows,
        }
    }

    /// The run's summary.
    pub fn summary(&self, facts: RunFacts) -> Summary {
        let RunFacts {
            scenario,
            interrupted,
            sim_s,
            wall_s,
            captured_frames,
            physics_steps,
            physics_hz,
            timing,
        } = facts;
        Summary {
            scenario,
            interrupted,
            robot: self.robot.name.clone(),
            sim_s,
            wall_s,
            captured_frames,
            physics_steps,
            physics_hz,
            realtime_factor: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
            settle_s: SETTLE_S,
            physics_tracking: command_tracking(self.robot, self.rows, SETTLE_S),
            joints: estimate_errors(self.estimated, self.rows),
            detections: detection_counts(self.robot, self.camera_names, self.rows),
            estimated_frames: estimated_frames(self.rows),
            mean_residual_px: mean_residual_px(self.rows),
            tracking: tracking(self.rows, &self.reach, TRACKING_SETTLE_S),
            fk_check: fk_check(self.robot, self.schedule, self.rows),
            timing_ms: timing,
        }
    }

    /// Writes every report of the run into `dir`: `timeseries.csv` and the others of
    /// [`RunData::write_reports`].
    pub fn write(&self, dir: &Path, summary: &Summary) -> Result<(), ReportError> {
        write_timeseries(
            &dir.join("timeseries.csv"),
            self.robot,
            self.camera_names,
            self.rows,
        )?;
        self.write_reports(dir, summary)
    }

    /// Writes the reports of the run but its time series into `dir`: `summary.json`,
    /// `summary.md`, `fk_table.csv` (pose scenarios) and `plots/`.
    pub fn write_reports(&self, dir: &Path, summary: &Summary) -> Result<(), ReportError> {
        if let Some(fk) = &summary.fk_check {
            write_fk_table(&dir.join("fk_table.csv"), self.robot, fk)?;
        }
        let plots = dir.join("plots");
        let reachable: Vec<bool> = self.reach.iter().map(|d| in_reach(*d)).collect();
        write_tracking_plot(&plots, self.robot, self.rows, &reachable)?;
        write_summary(&dir.join("summary.json"), summary)?;
        write_summary_markdown(&dir.join("summary.md"), summary)?;
        write_joint_plots(&plots, self.robot, self.estimated, self.rows)?;
        Ok(())
    }
}
