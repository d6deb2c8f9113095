//! Why a headless run, or a step of the stepper, could not be done: one line each, naming the
//! file, the field or the option and the reason.

use std::path::PathBuf;

use crate::recording::RecordingError;
use crate::report::ReportError;
use crate::robot::DescriptionError;
use crate::scenario::{MAX_DURATION_S, ScenarioError};

/// Why a run could not be done.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The robot description is unusable.
    #[error(transparent)]
    Robot(#[from] DescriptionError),
    /// The scenario is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The duration given is not a positive number of seconds, at most [`MAX_DURATION_S`].
    #[error("--duration must be a positive number of seconds, at most {MAX_DURATION_S:e}, got {0}")]
    Duration(f64),
    /// Frames saved every 0 frame pairs.
    #[error("--save-frames must be at least 1 (every N-th frame pair), got 0")]
    SaveEvery,
    /// The output folder could not be made.
    #[error("{dir}: cannot create the output folder: {source}")]
    OutDir {
        /// The folder.
        dir: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A report file could not be written.
    #[error(transparent)]
    Report(#[from] ReportError),
    /// A scenario that closes its loop through the cameras was asked to run without them.
    #[error(
        "scenario {0} steers the arm from what the cameras see, so it cannot run with --no-capture"
    )]
    NeedsCapture(String),
    /// A command, a target or another value given to the stepper is unusable (the message says
    /// which and why).
    #[error("{0}")]
    Input(String),
    /// Stepping was stopped from outside (see [`super::Stepper::stop_flag`]).
    #[error("stopped")]
    Stopped,
    /// No frame pair was processed in this many physics steps (the renderer draws nothing back).
    #[error("no frame pair was processed in {0} physics steps: the renderer returns no frames")]
    NoFrame(u64),
    /// A camera frame could not be written.
    #[error("{file}: cannot write the frame: {message}")]
    Frame {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A recording could not start or be written.
    #[error(transparent)]
    Recording(#[from] RecordingError),
}
