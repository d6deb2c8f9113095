//! The summary of a run (`summary.json`): its figures under stable key names.

use std::collections::BTreeMap;

use serde::Serialize;

use super::stats::{CommandTracking, DetectionCount, EstimateError, FkCheck, Tracking};

/// The summary of a run, written as `summary.json`. Other tools read these key names: keep them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The scenario's name.
    pub scenario: String,
    /// Whether the run was stopped (SIGINT, SIGTERM) before its end; its figures are then over
    /// what ran.
    pub interrupted: bool,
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
    /// Where the wall time went, per frame pair (runs with the cameras only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing_ms: Option<Timing>,
    /// The forward-kinematics check of held poses (pose-sequence scenarios only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fk_check: Option<FkCheck>,
}

/// Writes `summary.json`.
#[cfg(not(target_arch = "wasm32"))]
pub fn write_summary(
    path: &std::path::Path,
    summary: &Summary,
) -> Result<(), super::error::ReportError> {
    let text = serde_json::to_string_pretty(summary).expect("a summary always serialises");
    std::fs::write(path, text + "\n").map_err(|source| super::error::ReportError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// Where a headless run's wall time went, in ms per frame pair (per camera frame for the last
/// two). The stages' figures are clock readings between the stages of the fixed step; the render
/// world's is the full updates' time less what a main-world-only update takes on average.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    /// Frame pairs the figures are divided by.
    pub frame_pairs: u64,
    /// All of it.
    pub wall: f64,
    /// The Drive stage.
    pub drive: f64,
    /// The Physics stage (rapier and the joints' motors).
    pub physics: f64,
    /// The Capture stage (handing on the pairs that came back).
    pub capture: f64,
    /// The Segment stage, less its regions.
    pub segment: f64,
    /// The Segment stage's regions and free rims.
    pub regions: f64,
    /// The Estimate stage (joints, target, track).
    pub estimate: f64,
    /// The Control stage.
    pub control: f64,
    /// The Record stage.
    pub record: f64,
    /// The rest of the main world's updates (Bevy's own schedules, the capture request).
    pub main_world_rest: f64,
    /// The render world: drawing both cameras, their readback, the update's fixed cost.
    pub render_world: f64,
    /// Rendering without advancing sim time, for a pair not back in time.
    pub waiting: f64,
    /// From a frame's request to its arrival on the CPU, per camera frame (spans updates: not
    /// part of the sum).
    pub request_to_arrival: f64,
    /// Stripping a readback's row padding, per camera frame.
    pub copy: f64,
}
