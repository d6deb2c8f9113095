//! Headless runs: a scenario with no window, as fast as the machine allows, written to a folder.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;

use bevy::render::pipelined_rendering::PipelinedRenderingPlugin;
use bevy::render::render_resource::PipelineCache;
use bevy::render::{RenderApp, RenderPlugin};
use bevy::window::ExitCondition;
use bevy::winit::WinitPlugin;

use crate::app::{ArmsightPlugin, Stages};
use crate::report::csv::TimeseriesWriter;
use crate::report::record::SettledRows;
use crate::report::{ReportError, RunData, RunFacts, Summary, Timing};
use crate::robot::{DescriptionError, RobotDescription};
use crate::scenario::{MAX_DURATION_S, Scenario, ScenarioError};
use crate::sim::capture::{CameraRig, CaptureQueue, CpuFrame, CurrentFrames};
use crate::sim::clock::SimClock;
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::estimator_config;
use crate::sim::record::RunRecord;
use crate::sim::timing::{StageTimes, UpdateTimes};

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
    /// Whether to show progress: a bar on a terminal, a line per tenth of the run otherwise.
    pub progress: bool,
    /// Whether to show Bevy's whole log (its info lines too), not just the warnings that matter.
    pub verbose: bool,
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
    /// A camera frame could not be written.
    #[error("{file}: cannot write the frame: {message}")]
    Frame {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Set when SIGINT or SIGTERM arrives (see [`stop_on_signals`]): the run in progress ends at its
/// next step, its reports written over what ran and marked interrupted.
pub static STOP: std::sync::LazyLock<Arc<AtomicBool>> =
    std::sync::LazyLock::new(|| Arc::new(AtomicBool::new(false)));

/// Makes SIGINT and SIGTERM end headless runs cleanly ([`STOP`]); a second one ends the process
/// at once, with status 130.
pub fn stop_on_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 130, Arc::clone(&STOP))?;
        signal_hook::flag::register(signal, Arc::clone(&STOP))?;
    }
    Ok(())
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
        ArmsightPlugin {
            robot,
            scenario,
            stages: Stages::Physics,
        },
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
    headless_app(robot, scenario, Stages::All, false)
}

/// Like [`rendering_app`] without perception: the frames are captured and nothing else.
pub fn capture_only_app(robot: RobotDescription, scenario: Scenario) -> App {
    headless_app(robot, scenario, Stages::Capture, false)
}

/// Whether an app of this process has set up Bevy's log (it can only be once).
static LOG_SET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Bevy's log in headless runs: warnings, less the ones a headless run on a software renderer
/// expects (the renderer's "software rendering is slow", and bevy_time's warning about the render
/// world's clock, which the main-world-only updates of [`step`] leave unsent). `RUST_LOG`
/// replaces it.
pub const QUIET_LOG: &str = "warn,bevy_render::renderer=error,bevy_time=error";

/// A windowless app that runs `stages` of `scenario` with a renderer, one fixed step per
/// `update()`, in sim time; `verbose` shows Bevy's info lines too (else [`QUIET_LOG`], less the
/// warnings of [`crate::app::UNUSED_PLUGIN_LOG`]).
pub fn headless_app(
    robot: RobotDescription,
    scenario: Scenario,
    stages: Stages,
    verbose: bool,
) -> App {
    let step = Duration::from_secs_f64(scenario.timestep());
    // Bevy's log is set up once per process: later apps (a sweep runs many) leave it be.
    let log_set = LOG_SET.swap(true, std::sync::atomic::Ordering::SeqCst);
    let filter = match verbose {
        true => format!("{},bevy_time=error", bevy::log::DEFAULT_FILTER),
        false => format!("{QUIET_LOG},{}", crate::app::UNUSED_PLUGIN_LOG),
    };
    let mut plugins = DefaultPlugins
        .set(WindowPlugin {
            primary_window: None,
            exit_condition: ExitCondition::DontExit,
            ..default()
        })
        .set(RenderPlugin {
            // Every pipeline is ready for the first frame: no blank first frames.
            synchronous_pipeline_compilation: true,
            render_creation: crate::app::render_settings().into(),
            ..default()
        })
        .set(bevy::log::LogPlugin {
            filter,
            fmt_layer: plain_log_lines,
            ..default()
        })
        .disable::<WinitPlugin>()
        // SIGINT is ours (see `stop_on_signals`): the run ends cleanly, its reports written.
        .disable::<bevy::app::TerminalCtrlCHandlerPlugin>()
        // Rendering on its own thread breaks when some updates run the main world alone
        // (frames come back blank); `step` relies on that, and gains more from it.
        .disable::<PipelinedRenderingPlugin>();
    if log_set {
        plugins = plugins.disable::<bevy::log::LogPlugin>();
    }
    let mut app = App::new();
    app.add_plugins(plugins)
        .add_plugins(ArmsightPlugin {
            robot,
            scenario,
            stages,
        })
        .insert_resource(TimeUpdateStrategy::ManualDuration(step));
    ready(app)
}

/// Log lines on stderr, with colour only on a terminal (and not with `NO_COLOR` set).
fn plain_log_lines(_: &mut App) -> Option<bevy::log::BoxedFmtLayer> {
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    Some(Box::new(
        bevy::log::tracing_subscriber::fmt::Layer::default()
            .with_writer(std::io::stderr)
            .with_ansi(colour),
    ))
}

/// Advances a headless app by one physics step. With rendering, only the first update (which
/// spawns the scene), each step that ends on a capture instant, and every step until the render
/// world has settled (see [`render_settled`]) update the render world too: the others run the
/// main world alone, since no camera renders in them (a full update costs a render-world pass even
/// with every camera off). Nothing of ours changes an asset in those steps, and Bevy's own loads
/// that the scene needs are done before them, so the render world misses no asset event it needs.
pub fn step(app: &mut App) {
    let waited = Instant::now();
    wait_for_due_frames(app);
    let waited = waited.elapsed().as_secs_f64();
    let clock = *app.world().resource::<SimClock>();
    let renders = app.world().contains_resource::<CaptureQueue>();
    let started = Instant::now();
    let main_only =
        renders && clock.step > 0 && !clock.next_is_capture_step() && render_settled(app);
    if main_only {
        app.main_mut().update();
    } else {
        app.update();
    }
    let took = started.elapsed().as_secs_f64();
    let mut times = app.world_mut().get_resource_or_init::<UpdateTimes>();
    let kind = if main_only {
        &mut times.main_only
    } else {
        &mut times.full
    };
    kind.0 += 1;
    kind.1 += took;
    times.waiting += waited;
}

/// Where the wall time of a headless run with the cameras went, per frame pair (see [`Timing`]).
fn timing(world: &World, wall_s: f64) -> Timing {
    let stages = world
        .get_resource::<StageTimes>()
        .cloned()
        .unwrap_or_default();
    let updates = world
        .get_resource::<UpdateTimes>()
        .copied()
        .unwrap_or_default();
    let queue = world.get_resource::<CaptureQueue>();
    let pairs = queue.map_or(0, |q| q.pairs_completed);
    let per_pair = |s: f64| s * 1e3 / pairs.max(1) as f64;
    let (main_n, main_s) = updates.main_only;
    let (full_n, full_s) = updates.full;
    let main_average = if main_n > 0 {
        main_s / main_n as f64
    } else {
        0.0
    };
    let main_world = main_s + full_n as f64 * main_average;
    let frames = queue.map_or(0, |q| q.timings.frames).max(1) as f64;
    Timing {
        frame_pairs: pairs,
        wall: per_pair(wall_s),
        drive: per_pair(stages.of("drive")),
        physics: per_pair(stages.of("physics")),
        capture: per_pair(stages.of("capture")),
        segment: per_pair(stages.of("segment") - stages.regions),
        regions: per_pair(stages.regions),
        estimate: per_pair(stages.of("estimate")),
        control: per_pair(stages.of("control")),
        record: per_pair(stages.of("record")),
        main_world_rest: per_pair((main_world - stages.total()).max(0.0)),
        render_world: per_pair((full_s - full_n as f64 * main_average).max(0.0)),
        waiting: per_pair(updates.waiting),
        request_to_arrival: queue.map_or(0.0, |q| q.timings.request_to_arrival_s) * 1e3 / frames,
        copy: queue.map_or(0.0, |q| q.timings.copy_s) * 1e3 / frames,
    }
}

/// Renders without advancing sim time while the next step may not run yet: until every frame pair
/// due at its Capture stage has come back (see [`SimClock::handover_step`]; on a busy machine a
/// readback can take longer than its two capture periods, and the pipeline must not run on
/// without it), and, before the first capture instant, while the cameras warm up (see
/// [`CaptureQueue::warming_up`]).
fn wait_for_due_frames(app: &mut App) {
    let clock = *app.world().resource::<SimClock>();
    let held = |app: &App| {
        app.world().get_resource::<CaptureQueue>().is_some_and(|q| {
            q.missing_by(&clock, clock.step + 1) || (q.warming_up && clock.next_is_capture_step())
        })
    };
    if !held(app) {
        return;
    }
    let step = Duration::from_secs_f64(clock.dt);
    app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::ZERO));
    for _ in 0..MAX_WAIT_UPDATES {
        app.update();
        if !held(app) {
            break;
        }
    }
    app.insert_resource(TimeUpdateStrategy::ManualDuration(step));
}

/// Updates [`wait_for_due_frames`] renders at most before it gives up waiting.
const MAX_WAIT_UPDATES: usize = 1000;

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

/// Settled rows kept in memory before they move to the spill file (see [`Spill`]).
const SPILL_BYTES: usize = 1 << 20;

/// Where a run's settled rows go, a chunk at a time, so that a long run's memory stays flat:
/// `.record.spill` in the output folder, read back for the reports and removed.
struct Spill {
    path: PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl Spill {
    fn new(out: &Path) -> Self {
        Self {
            path: out.join(".record.spill"),
            file: None,
        }
    }

    fn error(&self, source: std::io::Error) -> ReportError {
        ReportError::Io {
            file: self.path.clone(),
            source,
        }
    }

    /// Appends a chunk of rows.
    fn write(&mut self, rows: &SettledRows) -> Result<(), ReportError> {
        if self.file.is_none() {
            let file = std::fs::File::create(&self.path).map_err(|e| self.error(e))?;
            self.file = Some(std::io::BufWriter::new(file));
        }
        let written = rows.write_to(self.file.as_mut().expect("just made"));
        written.map_err(|e| self.error(e))
    }

    /// Every row written, in order; removes the file.
    fn read_back(mut self) -> Result<SettledRows, ReportError> {
        let mut rows = SettledRows::default();
        let Some(file) = self.file.take() else {
            return Ok(rows);
        };
        // The file goes whether or not it reads back whole.
        let read = (|| {
            file.into_inner().map_err(|e| self.error(e.into_error()))?;
            let file = std::fs::File::open(&self.path).map_err(|e| self.error(e))?;
            let mut input = std::io::BufReader::new(file);
            while let Some(chunk) = SettledRows::read_from(&mut input).map_err(|e| self.error(e))? {
                rows.append(chunk);
            }
            Ok(())
        })();
        let removed = std::fs::remove_file(&self.path).map_err(|e| self.error(e));
        read.and(removed).map(|()| rows)
    }
}

impl Drop for Spill {
    /// A run that ends in an error before its reports leaves no spill file behind.
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Runs a scenario headless and writes `timeseries.csv` and `summary.json` into `options.out`.
pub fn run(options: &RunOptions) -> Result<Summary, RunError> {
    let robot = load_robot(options.robot.as_deref())?;
    let scenario = Scenario::resolve(&options.scenario, &robot)?;
    let duration = options.duration.unwrap_or(scenario.duration);
    if !(duration.is_finite() && duration > 0.0 && duration <= MAX_DURATION_S) {
        return Err(RunError::Duration(duration));
    }
    if options.save_frames == Some(0) {
        return Err(RunError::SaveEvery);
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
    let has_target = scenario.target.is_some();

    let frames_dir = options.out.join("frames");
    if options.save_frames.is_some() {
        std::fs::create_dir_all(&frames_dir).map_err(|source| RunError::OutDir {
            dir: frames_dir.clone(),
            source,
        })?;
    }

    let started = Instant::now();
    let mut app = if options.capture {
        headless_app(robot.clone(), scenario, Stages::All, options.verbose)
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
    // A bar on a terminal; elsewhere (a log, a pipe) a line per tenth of the run.
    let on_terminal = std::io::stderr().is_terminal();
    let mut next_tenth = 1;
    let bar = if options.progress && on_terminal {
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
    // timeseries.csv grows as the run goes: each row once its frames' estimate is filed (or can
    // no longer be), flushed at least every sim second, so that a killed run keeps what it ran.
    let target_cameras = match options.capture && has_target {
        true => camera_names.len(),
        false => 0,
    };
    let mut timeseries = TimeseriesWriter::create(
        &options.out.join("timeseries.csv"),
        &robot,
        &camera_names,
        target_cameras,
    )?;
    let mut flushed_at = 0.0;
    let mut spill = Spill::new(&options.out);
    let mut interrupted = false;
    loop {
        let clock = *app.world().resource::<SimClock>();
        if clock.step >= steps {
            break;
        }
        if STOP.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        step(&mut app);
        let done = app.world().resource::<SimClock>().step;
        save(take_current_frames(&mut app));
        if done.is_multiple_of(30) || done == steps {
            bar.set_position(done);
            bar.set_message(format!("{:.1}/{:.1}", done as f64 / physics_hz, duration));
        }
        if options.progress && !on_terminal && done * 10 >= next_tenth * steps {
            eprintln!(
                "{name}: {:.1} of {duration:.1} sim s, {:.0} s wall",
                done as f64 / physics_hz,
                started.elapsed().as_secs_f64()
            );
            next_tenth += 1;
        }
        let clock = *app.world().resource::<SimClock>();
        let rows = &app.world().resource::<RunRecord>().rows;
        let mut streamed = 0;
        while let Some(row) = rows.get(streamed) {
            let row_step = (row.time / clock.dt).round() as u64;
            if options.capture && clock.handover_step(row_step) > clock.step {
                break;
            }
            timeseries.row(row)?;
            streamed += 1;
        }
        let mut record = app.world_mut().resource_mut::<RunRecord>();
        record.settle(streamed);
        if record.settled.bytes() >= SPILL_BYTES {
            spill.write(&std::mem::take(&mut record.settled))?;
        }
        if clock.time() >= flushed_at + 1.0 {
            timeseries.flush()?;
            flushed_at = clock.time();
        }
    }
    if options.capture && !interrupted {
        save(drain_frames(&mut app, 100));
    }
    for row in &app.world().resource::<RunRecord>().rows {
        timeseries.row(row)?;
    }
    timeseries.flush()?;
    bar.finish_and_clear();
    if let Some(e) = save_error {
        return Err(e);
    }
    let wall_s = started.elapsed().as_secs_f64();

    let clock = *app.world().resource::<SimClock>();
    let active = app.world().resource::<ActiveScenario>();
    let estimated = estimator_config(app.world().resource::<RobotModel>(), active).estimated;
    let frozen = active.scenario.joints.frozen(&robot);
    let rows = app
        .world()
        .resource::<RunRecord>()
        .all_rows(spill.read_back()?);
    let data = RunData::new(
        &robot,
        &active.schedule,
        &frozen,
        &camera_names,
        &estimated,
        &rows,
    );
    let summary = data.summary(RunFacts {
        scenario: name,
        interrupted,
        sim_s: clock.time(),
        wall_s,
        captured_frames: app
            .world()
            .get_resource::<CaptureQueue>()
            .map_or(0, |q| q.pairs_completed),
        physics_steps: clock.step,
        physics_hz,
        timing: options.capture.then(|| timing(app.world(), wall_s)),
    });
    data.write_reports(&options.out, &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::RecordRow;

    #[test]
    fn spilled_rows_come_back_in_order_and_the_file_goes() {
        let out = std::env::temp_dir().join(format!("armsight-spill-{}", std::process::id()));
        std::fs::create_dir_all(&out).unwrap();
        let row = |time: f64| RecordRow {
            time,
            commanded: vec![time; 4],
            truth: vec![-time; 4],
            end_effector: [time, 1.0, 2.0],
            target: (time > 1.0).then_some([3.0, time, 4.0]),
            estimate: None,
            target_seen: None,
            control: None,
        };
        let mut spill = Spill::new(&out);
        for chunk in [[0.0, 1.0], [2.0, 3.0]] {
            let mut rows = SettledRows::default();
            chunk.iter().for_each(|&t| rows.push(&row(t)));
            spill.write(&rows).unwrap();
        }
        let path = out.join(".record.spill");
        assert!(path.is_file());
        // Dropped unread (a run that failed): the file goes too.
        let mut dropped = Spill::new(&out.join("dropped"));
        std::fs::create_dir_all(out.join("dropped")).unwrap();
        dropped.write(&SettledRows::default()).unwrap();
        let dropped_path = out.join("dropped/.record.spill");
        assert!(dropped_path.is_file());
        drop(dropped);
        assert!(!dropped_path.exists(), "a spill dropped unread is removed");
        let back = spill.read_back().unwrap().rows();
        assert_eq!(back, [0.0, 1.0, 2.0, 3.0].map(row));
        assert!(!path.exists(), "the spill file is removed once read");
        // Nothing spilled: nothing to read, no file made.
        assert!(Spill::new(&out).read_back().unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&out);
    }
}
