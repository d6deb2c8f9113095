//! Headless runs: a scenario with no window, as fast as the machine allows, written to a folder.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;

use crate::report::{self, ReportError, Summary};
use crate::robot::{DescriptionError, RobotDescription};
use crate::scenario::{Scenario, ScenarioError};
use crate::sim::record::RunRecord;
use crate::sim::{SimClock, SimulationPlugin};

/// What to run and where to write it.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// A built-in scenario name or a scenario file path.
    pub scenario: String,
    /// Sim seconds to run instead of the scenario's duration.
    pub duration: Option<f64>,
    /// Output folder (created if missing).
    pub out: PathBuf,
    /// A robot description file instead of the built-in `ivr2021`.
    pub robot: Option<PathBuf>,
    /// Whether to draw a progress bar on the terminal.
    pub progress: bool,
}

/// Why a run could not be done.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The robot description is unusable.
    #[error(transparent)]
    Robot(#[from] DescriptionError),
    /// The scenario is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The duration given is not a positive number of seconds.
    #[error("--duration must be a positive number of seconds, got {0}")]
    Duration(f64),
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
}

/// Loads the robot description: the given file, or the built-in one.
pub fn load_robot(path: Option<&Path>) -> Result<RobotDescription, DescriptionError> {
    match path {
        Some(p) => RobotDescription::load(p),
        None => Ok(RobotDescription::default_robot()),
    }
}

/// A windowless app that simulates `scenario`, one fixed step per `update()`, in sim time.
pub fn simulation_app(robot: RobotDescription, scenario: Scenario) -> App {
    let step = Duration::from_secs_f64(scenario.timestep());
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        SimulationPlugin { robot, scenario },
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(step));
    app.finish();
    app.cleanup();
    single_threaded(&mut app);
    app
}

/// Runs every schedule of the main world on the calling thread. A physics step is far shorter than
/// the cost of waking worker threads for it (measured: 2 ms per step multi-threaded on 2 cores).
pub fn single_threaded(app: &mut App) {
    let mut schedules = app.world_mut().resource_mut::<Schedules>();
    for (_, schedule) in schedules.iter_mut() {
        schedule.set_executor(bevy::ecs::schedule::SingleThreadedExecutor::new());
    }
}

/// Advances `app` until the sim clock reaches `steps`, calling `progress` with the step count.
pub fn run_steps(app: &mut App, steps: u64, mut progress: impl FnMut(u64)) {
    loop {
        let done = app.world().resource::<SimClock>().step;
        progress(done);
        if done >= steps {
            break;
        }
        app.update();
    }
}

/// Runs a scenario headless and writes `timeseries.csv` and `summary.json` into `options.out`.
pub fn run(options: &RunOptions) -> Result<Summary, RunError> {
    let robot = load_robot(options.robot.as_deref())?;
    let scenario = Scenario::resolve(&options.scenario, &robot)?;
    let duration = options.duration.unwrap_or(scenario.duration);
    if !(duration.is_finite() && duration > 0.0) {
        return Err(RunError::Duration(duration));
    }
    std::fs::create_dir_all(&options.out).map_err(|source| RunError::OutDir {
        dir: options.out.clone(),
        source,
    })?;
    let steps = scenario.steps_for(duration);
    let physics_hz = scenario.physics_hz;
    let name = scenario.name.clone();

    let started = Instant::now();
    let mut app = simulation_app(robot.clone(), scenario);
    let bar = if options.progress {
        indicatif::ProgressBar::new(steps)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:40}] {msg} sim s, {elapsed} elapsed, {eta} left",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(name.clone());
    run_steps(&mut app, steps, |done| {
        if done.is_multiple_of(120) || done == steps {
            bar.set_position(done);
            bar.set_message(format!("{:.1}/{:.1}", done as f64 / physics_hz, duration));
        }
    });
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();

    let clock = *app.world().resource::<SimClock>();
    let record = app.world().resource::<RunRecord>();
    let sim_s = clock.time();
    let summary = Summary {
        scenario: name,
        robot: robot.name.clone(),
        sim_s,
        wall_s,
        captured_frames: 0,
        physics_steps: clock.step,
        physics_hz,
        realtime_factor: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        settle_s: report::SETTLE_S,
        physics_tracking: report::command_tracking(&robot, &record.rows, report::SETTLE_S),
    };
    report::write_timeseries(&options.out.join("timeseries.csv"), &robot, &record.rows)?;
    report::write_summary(&options.out.join("summary.json"), &summary)?;
    Ok(summary)
}
