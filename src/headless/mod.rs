//! Headless runs: a scenario with no window, as fast as the machine allows, stepped from code
//! ([`Stepper`]) or run to its end and written to a folder ([`run`]).

mod app;
mod error;
mod runner;
mod stepper;

pub use app::{
    QUIET_LOG, capture_only_app, drain_frames, headless_app, load_robot, plain_log_lines,
    render_settled, rendering_app, run_steps, save_frame, simulation_app, single_threaded, step,
    take_current_frames,
};
pub use error::RunError;
pub use runner::{RunOptions, STOP, run, stop_on_signals};
pub use stepper::{Detection, JointTruth, KEPT_ROWS, SimOptions, Stepper};
