//! Headless runs: a scenario with no window, as fast as the machine allows, written to a folder.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;

use crate::report::{self, ReportError, Summary};
use crate::robot::{DescriptionError, RobotDescription};
use crate::scenario::{Scenario, ScenarioError};
use bevy::render::pipelined_rendering::PipelinedRenderingPlugin;
use bevy::render::render_resource::PipelineCache;
use bevy::render::{RenderApp, RenderPlugin};
use bevy::window::ExitCondition;
use bevy::winit::WinitPlugin;

use crate::sim::capture::{CameraRig, CapturePlugin, CaptureQueue, CpuFrame, CurrentFrames};
use crate::sim::light::LightPlugin;
use crate::sim::perception::{PerceptionPlugin, estimator_config};
use crate::sim::record::RunRecord;
use crate::sim::visuals::SceneVisualsPlugin;
use crate::sim::{ActiveScenario, RobotModel, SimClock, SimulationPlugin};
use crate::vision::CameraSpec;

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
    /// Whether to render the cameras (off: physics only, no frames).
    pub capture: bool,
    /// Write every N-th frame pair as PNG into `out/frames/`.
    pub save_frames: Option<u64>,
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
    /// A scenario that closes its loop through the cameras was asked to run without them.
    #[error(
        "scenario {0} steers the arm from what the cameras see, so it cannot run with --no-capture"
    )]
    NeedsCapture(String),
    /// A camera frame could not be written.
    #[error("{file}: cannot write the frame: {message}")]
    Frame {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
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
    ready(app)
}

/// Finishes building a headless app (we drive `update()` ourselves, so no runner does it), with
/// every main-world schedule on the calling thread.
fn ready(mut app: App) -> App {
    app.finish();
    app.cleanup();
    single_threaded(&mut app);
    app
}

/// A windowless app that simulates `scenario`, renders both cameras at its capture rate into CPU
/// frames (see [`crate::sim::capture`]) and estimates the joints from them, one fixed step per
/// `update()`, in sim time.
pub fn rendering_app(robot: RobotDescription, scenario: Scenario) -> App {
    let mut app = capture_app(robot, scenario);
    app.add_plugins(PerceptionPlugin);
    ready(app)
}

/// Like [`rendering_app`] without perception: the frames are captured and nothing else.
pub fn capture_only_app(robot: RobotDescription, scenario: Scenario) -> App {
    ready(capture_app(robot, scenario))
}

fn capture_app(robot: RobotDescription, scenario: Scenario) -> App {
    let step = Duration::from_secs_f64(scenario.timestep());
    let specs = CameraSpec::spec_pair(scenario.capture_width, scenario.capture_height).to_vec();
    let mut app = App::new();
    app.add_plugins(
        DefaultPlugins
            .set(WindowPlugin {
                primary_window: None,
                exit_condition: ExitCondition::DontExit,
                ..default()
            })
            .set(RenderPlugin {
                // Every pipeline is ready for the first frame: no blank first frames.
                synchronous_pipeline_compilation: true,
                ..default()
            })
            // Main-world-only updates (see `step`) leave the render world's clock unsent, which
            // bevy_time warns about on every such update: expected here, so not logged.
            .set(bevy::log::LogPlugin {
                filter: format!("{},bevy_time=error", bevy::log::DEFAULT_FILTER),
                ..default()
            })
            .disable::<WinitPlugin>()
            // Rendering on its own thread breaks when some updates run the main world alone
            // (frames come back blank); `step` relies on that, and gains more from it.
            .disable::<PipelinedRenderingPlugin>(),
    )
    .insert_resource(ClearColor(Color::srgb(0.62, 0.72, 0.85)))
    .add_plugins((
        SimulationPlugin { robot, scenario },
        SceneVisualsPlugin,
        CapturePlugin { specs },
        LightPlugin,
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(step));
    app
}

/// Advances a headless app by one physics step. With rendering, only the first update (which
/// spawns the scene), each step that ends on a capture instant, and every step until the render
/// world has settled (see [`render_settled`]) update the render world too: the others run the
/// main world alone, since no camera renders in them (a full update costs a render-world pass even
/// with every camera off). Nothing of ours changes an asset in those steps, and Bevy's own loads
/// that the scene needs are done before them, so the render world misses no asset event it needs.
pub fn step(app: &mut App) {
    let clock = *app.world().resource::<SimClock>();
    let renders = app.world().contains_resource::<CaptureQueue>();
    if renders
        && clock.step > 0
        && !(clock.step + 1).is_multiple_of(clock.steps_per_capture)
        && render_settled(app)
    {
        app.main_mut().update();
    } else {
        app.update();
    }
}

/// Whether a frame pair has come back and the render world has built every pipeline it was asked
/// for. Until then every update is a full one: Bevy loads its shader libraries in the background,
/// and one that finishes loading announces itself by an asset event, which a few main-world-only
/// updates in a row let expire before the render world reads it; the scene's pipelines then wait
/// for it for ever and every frame comes back empty (seen once under load: a whole vision2 run
/// with no marker in any frame, rendered three times as fast).
pub fn render_settled(app: &App) -> bool {
    let arrived = app
        .world()
        .get_resource::<CaptureQueue>()
        .is_some_and(|queue| queue.pairs_completed > 0);
    arrived
        && app.get_sub_app(RenderApp).is_some_and(|render| {
            render
                .world()
                .get_resource::<PipelineCache>()
                .is_some_and(|cache| cache.waiting_pipelines().next().is_none())
        })
}

/// Renders without advancing sim time until every requested frame has been read back (or
/// `max_updates` updates have passed); returns the pairs that arrived.
pub fn drain_frames(app: &mut App, max_updates: usize) -> Vec<Vec<CpuFrame>> {
    app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::ZERO));
    for _ in 0..max_updates {
        if app.world().resource::<CaptureQueue>().in_flight() == 0 {
            break;
        }
        app.update();
    }
    let mut current = std::mem::take(&mut app.world_mut().resource_mut::<CurrentFrames>().pairs);
    current.extend(
        app.world_mut()
            .resource_mut::<CaptureQueue>()
            .arrived
            .drain(..),
    );
    current
}

/// Takes the frame pairs the Capture stage handed on in the last update.
pub fn take_current_frames(app: &mut App) -> Vec<Vec<CpuFrame>> {
    app.world_mut()
        .get_resource_mut::<CurrentFrames>()
        .map(|mut c| std::mem::take(&mut c.pairs))
        .unwrap_or_default()
}

/// Writes a frame as `dir/<camera name>_<frame number>.png`.
pub fn save_frame(dir: &Path, camera_name: &str, frame: &CpuFrame) -> Result<PathBuf, RunError> {
    let file = dir.join(format!("{camera_name}_{:06}.png", frame.frame));
    image::save_buffer(
        &file,
        &frame.rgba,
        frame.width,
        frame.height,
        image::ExtendedColorType::Rgba8,
    )
    .map_err(|e| RunError::Frame {
        file: file.clone(),
        message: e.to_string(),
    })?;
    Ok(file)
}

/// Runs every schedule of the main world on the calling thread. A physics step is far shorter than
/// the cost of waking worker threads for it (measured: 2 ms per step multi-threaded on 2 cores).
pub fn single_threaded(app: &mut App) {
    let mut schedules = app.world_mut().resource_mut::<Schedules>();
    for (_, schedule) in schedules.iter_mut() {
        schedule.set_executor(bevy::ecs::schedule::SingleThreadedExecutor::new());
    }
}

/// Advances `app` one [`step`] at a time until the sim clock reaches `steps`, calling
/// `after_step` with the app and the step count after each step.
pub fn run_steps(app: &mut App, steps: u64, mut after_step: impl FnMut(&mut App, u64)) {
    loop {
        let done = app.world().resource::<SimClock>().step;
        if done >= steps {
            break;
        }
        step(app);
        let done = app.world().resource::<SimClock>().step;
        after_step(app, done);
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
    if scenario.is_controlled() && !options.capture {
        return Err(RunError::NeedsCapture(scenario.name.clone()));
    }
    let steps = scenario.steps_for(duration);
    let physics_hz = scenario.physics_hz;
    let name = scenario.name.clone();

    let frames_dir = options.out.join("frames");
    if options.save_frames.is_some() {
        std::fs::create_dir_all(&frames_dir).map_err(|source| RunError::OutDir {
            dir: frames_dir.clone(),
            source,
        })?;
    }

    let started = Instant::now();
    let mut app = if options.capture {
        rendering_app(robot.clone(), scenario)
    } else {
        simulation_app(robot.clone(), scenario)
    };
    let camera_names: Vec<String> = app
        .world()
        .get_resource::<CameraRig>()
        .map(|rig| rig.specs.iter().map(|s| s.name.clone()).collect())
        .unwrap_or_default();
    let mut save_error = None;
    let mut save = |pairs: Vec<Vec<CpuFrame>>| {
        let Some(every) = options.save_frames else {
            return;
        };
        for pair in pairs {
            for frame in pair.iter().filter(|f| f.frame.is_multiple_of(every.max(1))) {
                if let Err(e) = save_frame(&frames_dir, &camera_names[frame.camera], frame) {
                    save_error.get_or_insert(e);
                }
            }
        }
    };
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
    run_steps(&mut app, steps, |app, done| {
        save(take_current_frames(app));
        if done.is_multiple_of(30) || done == steps {
            bar.set_position(done);
            bar.set_message(format!("{:.1}/{:.1}", done as f64 / physics_hz, duration));
        }
    });
    if options.capture {
        save(drain_frames(&mut app, 100));
    }
    bar.finish_and_clear();
    if let Some(e) = save_error {
        return Err(e);
    }
    let wall_s = started.elapsed().as_secs_f64();

    let clock = *app.world().resource::<SimClock>();
    let estimated = estimator_config(
        app.world().resource::<RobotModel>(),
        app.world().resource::<ActiveScenario>(),
    )
    .estimated;
    let record = app.world().resource::<RunRecord>();
    let active = app.world().resource::<ActiveScenario>();
    let frozen = active.scenario.joints.frozen(&robot);
    let sim_s = clock.time();
    let summary = Summary {
        scenario: name,
        robot: robot.name.clone(),
        sim_s,
        wall_s,
        captured_frames: app
            .world()
            .get_resource::<CaptureQueue>()
            .map_or(0, |q| q.pairs_completed),
        physics_steps: clock.step,
        physics_hz,
        realtime_factor: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        settle_s: report::SETTLE_S,
        physics_tracking: report::command_tracking(&robot, &record.rows, report::SETTLE_S),
        joints: report::estimate_errors(&estimated, &record.rows),
        detections: report::detection_counts(&robot, &camera_names, &record.rows),
        estimated_frames: report::estimated_frames(&record.rows),
        mean_residual_px: report::mean_residual_px(&record.rows),
        tracking: report::tracking(&robot, &frozen, &record.rows, report::TRACKING_SETTLE_S),
        fk_check: report::fk_check(&robot, &active.schedule, &record.rows),
    };
    if let Some(fk) = &summary.fk_check {
        report::write_fk_table(&options.out.join("fk_table.csv"), &robot, fk)?;
    }
    report::write_tracking_plot(&options.out.join("plots"), &robot, &frozen, &record.rows)?;
    report::write_timeseries(
        &options.out.join("timeseries.csv"),
        &robot,
        &camera_names,
        &record.rows,
    )?;
    report::write_summary(&options.out.join("summary.json"), &summary)?;
    report::write_summary_markdown(&options.out.join("summary.md"), &summary)?;
    report::write_joint_plots(&options.out.join("plots"), &robot, &estimated, &record.rows)?;
    Ok(summary)
}
