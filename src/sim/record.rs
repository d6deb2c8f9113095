//! The Record stage: one row per captured frame pair of everything a report needs, and the
//! estimates of each frame pair filed with the row of its frames' time.

use bevy::prelude::*;

use super::arm::{JointCommand, JointState, RobotJoint, TargetSphere};
use super::clock::SimClock;
use super::control::Control;
use super::frame::bevy_to_robot_point;
use super::model::RobotModel;
use super::perception::EstimatedPairs;
use super::restart::{Restart, RestartSet};
use crate::PipelineStage;
use crate::estimate::JointEstimate;
use crate::estimate::target::TargetObservation;
use crate::report::RecordRow;
use crate::report::record::SettledRows;

/// Every row recorded so far in this run.
#[derive(Resource, Clone, Debug, Default)]
pub struct RunRecord {
    /// The older rows that nothing more will be filed with, kept compactly (see
    /// [`RunRecord::settle`]); before `rows`.
    pub settled: SettledRows,
    /// The newest rows in time order, whole.
    pub rows: Vec<RecordRow>,
    /// Keep only this many of the newest rows (interactive front ends, which run without end);
    /// `None` keeps every row (headless runs, which report on all of them).
    pub limit: Option<usize>,
}

impl RunRecord {
    /// Moves the oldest `n` rows into [`RunRecord::settled`], once they are written out and no
    /// estimate will come for them any more: a long headless run's memory then grows by what the
    /// reports read, not by whole rows.
    pub fn settle(&mut self, n: usize) {
        for row in self.rows.drain(..n.min(self.rows.len())) {
            self.settled.push(&row);
        }
    }

    /// Every row in time order, the settled ones after `earlier` (those moved out of
    /// [`RunRecord::settled`] before), as [`SettledRows::rows`] gives them back.
    pub fn all_rows(&self, mut earlier: SettledRows) -> Vec<RecordRow> {
        earlier.append(self.settled.clone());
        let mut rows = earlier.rows();
        rows.extend(self.rows.iter().cloned());
        rows
    }

    /// Where among the newest rows the row recorded within `within` s of `time` is.
    fn index_at(&self, time: f64, within: f64) -> Option<usize> {
        self.rows
            .iter()
            .rposition(|r| (r.time - time).abs() < within)
    }

    /// The row recorded within `within` s of `time`, while it is among the newest rows.
    pub fn row_at(&self, time: f64, within: f64) -> Option<&RecordRow> {
        self.index_at(time, within).map(|i| &self.rows[i])
    }

    /// Files an estimate (and the target seen) with the row of its frames' time (frames arrive
    /// after their instant).
    pub fn attach_estimate(
        &mut self,
        time: f64,
        estimate: &JointEstimate,
        target: Option<&TargetObservation>,
    ) {
        if let Some(i) = self.index_at(time, 1e-9) {
            let row = &mut self.rows[i];
            row.estimate = Some(estimate.clone());
            row.target_seen = target.cloned();
        }
    }
}

/// Adds the Record stage's system.
pub struct RecordPlugin;

impl Plugin for RecordPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<RunRecord>()
            .add_systems(Restart, forget_rows.in_set(RestartSet::Clear))
            .add_systems(
                FixedUpdate,
                (
                    attach_estimates,
                    record_row.run_if(|clock: Res<SimClock>| clock.is_capture_step()),
                )
                    .chain()
                    .in_set(PipelineStage::Record),
            );
    }
}

/// Drops the rows of the run before a restart, keeping the front end's limit.
fn forget_rows(mut record: ResMut<RunRecord>) {
    *record = RunRecord {
        limit: record.limit,
        ..default()
    };
}

/// Files the estimates of this step's frame pairs with the rows of their frames' time.
pub fn attach_estimates(estimated: Option<Res<EstimatedPairs>>, mut record: ResMut<RunRecord>) {
    for pair in estimated.iter().flat_map(|e| &e.pairs) {
        record.attach_estimate(pair.time, &pair.estimate, pair.target.as_ref());
    }
}

/// Appends this step's row.
pub fn record_row(
    clock: Res<SimClock>,
    model: Res<RobotModel>,
    joints: Query<(&RobotJoint, &JointCommand, &JointState)>,
    target: Query<&Transform, With<TargetSphere>>,
    control: Option<Res<Control>>,
    mut record: ResMut<RunRecord>,
) {
    let n = model.description.joints.len();
    let mut commanded = vec![0.0; n];
    let mut truth = vec![0.0; n];
    for (joint, command, state) in &joints {
        commanded[joint.index] = command.angle;
        truth[joint.index] = state.angle;
    }
    let end_effector = model.kinematics.end_effector(&truth).coords.into();
    let target = target
        .iter()
        .next()
        .map(|t| bevy_to_robot_point(t.translation).coords.into());
    record.rows.push(RecordRow {
        time: clock.time(),
        commanded,
        truth,
        end_effector,
        target,
        estimate: None,
        target_seen: None,
        control: control.and_then(|c| c.last.clone()),
    });
    if let Some(limit) = record.limit
        && record.rows.len() > limit
    {
        let excess = record.rows.len() - limit;
        record.rows.drain(..excess);
    }
}
