//! The JSON channels' messages, one type each for the Foxglove profile to write and `armsight
//! replay` to read back. Fields in alphabetical order: the order `serde_json` writes maps in.

use serde::{Deserialize, Serialize};

/// `/joints`: one frame pair's joints (rad).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointsMessage {
    /// Commanded angles.
    pub command: Vec<f64>,
    /// Estimate minus truth, `None` where a joint is not estimated.
    pub error: Vec<Option<f64>>,
    /// Estimated angles, `None` where a joint is not estimated.
    pub estimate: Vec<Option<f64>>,
    /// The joints' names.
    pub name: Vec<String>,
    /// The fit's residual (px), when there is an estimate.
    pub residual_px: Option<f64>,
    /// The estimate's sigma, `None` where a joint is not estimated.
    pub sigma: Vec<Option<f64>>,
    /// Sim time (s).
    pub time: f64,
    /// True angles.
    pub truth: Vec<f64>,
}

/// `/tracking`: one frame pair's end effector and target (world frame, m).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingMessage {
    /// True end effector to true target.
    pub distance: Option<f64>,
    /// The true end effector.
    pub end_effector: [f64; 3],
    /// The end effector at the estimated angles.
    pub end_effector_estimated: Option<[f64; 3]>,
    /// The true target.
    pub target: Option<[f64; 3]>,
    /// The target as vision located it.
    pub target_located: Option<[f64; 3]>,
    /// Sim time (s).
    pub time: f64,
}
