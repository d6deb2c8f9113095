//! Headless apps: built without a window or a runner, and advanced one physics step at a time in
//! sim time, rendering without advancing it while a frame pair is late.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;

use bevy::render::pipelined_rendering::PipelinedRenderingPlugin;
use bevy::render::render_resource::PipelineCache;
use bevy::render::{RenderApp, RenderPlugin};
use bevy::window::ExitCondition;
use bevy::winit::WinitPlugin;

use super::error::RunError;
use crate::app::{ArmsightPlugin, Stages};
use crate::robot::{DescriptionError, RobotDescription};
use crate::scenario::Scenario;
use crate::sim::capture::{CaptureQueue, CpuFrame, CurrentFrames};
use crate::sim::clock::SimClock;
use crate::sim::timing::UpdateTimes;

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
/// world's clock, which the main-world-only updates of [`step`] leave unsent), and the live
/// server's line for every client that goes away. `RUST_LOG` replaces it.
pub const QUIET_LOG: &str =
    "warn,bevy_render::renderer=error,bevy_time=error,foxglove::websocket::connected_client=off";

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
pub fn plain_log_lines(_: &mut App) -> Option<bevy::log::BoxedFmtLayer> {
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

/// Renders without advancing sim time while the next step may not run yet: until every frame pair
/// due at its Capture stage has come back (see [`SimClock::handover_step`]; on a busy machine a
/// readback can take longer than its two capture periods, and the pipeline must not run on
/// without it), and, before the first capture instant, while the cameras warm up (see
/// [`CaptureQueue::warming_up`]).
fn wait_for_due_frames(app: &mut App) {
    let clock = *app.world().resource::<SimClock>();
    let held = |app: &App| {
        app.world()
            .get_resource::<CaptureQueue>()
            .is_some_and(|q| q.holds(&clock, clock.step + 1))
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
