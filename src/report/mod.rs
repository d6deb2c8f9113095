//! Reports of a run: its record ([`RecordRow`]), its figures ([`stats`]), the summary (JSON and
//! markdown), the time series (CSV) and plots (PNG). Below the sim: nothing here knows Bevy.

pub mod calibration;
pub mod record;
pub mod stats;
pub mod summary;

#[cfg(not(target_arch = "wasm32"))]
pub mod csv;
#[cfg(not(target_arch = "wasm32"))]
pub mod error;
#[cfg(not(target_arch = "wasm32"))]
pub mod markdown;
#[cfg(not(target_arch = "wasm32"))]
pub mod plots;
#[cfg(not(target_arch = "wasm32"))]
pub mod run;

pub use record::RecordRow;
pub use stats::{
    CommandTracking, DetectionCount, EstimateError, FK_SETTLE_S, FkCheck, FkRow, SETTLE_S,
    TRACKING_SETTLE_S, Tracking, blind_cameras, joint_key,
};
pub use summary::{Summary, Timing};

#[cfg(not(target_arch = "wasm32"))]
pub use error::ReportError;
#[cfg(not(target_arch = "wasm32"))]
pub use run::{RunData, RunFacts};
