//! How the window is drawn and measured: drawn only every so often on a slow renderer
//! ([`DisplayPace`]), screenshots of drawn updates, where the window's time goes
//! ([`WindowTimes`]), and `--exit-after`.

use std::path::PathBuf;

use bevy::camera::CameraOutputMode;
use bevy::camera::visibility::RenderLayers;
use bevy::prelude::*;
use bevy::render::render_resource::BlendState;
use bevy::render::view::screenshot::{Screenshot, save_to_disk};
use bevy_egui::PrimaryEguiContext;

use super::pace::Pace;
use super::view::OrbitCamera;
use crate::sim::perception::LatestEstimate;
use crate::sim::timing::{StageTimes, TimingPlugin};

/// Draws the window every so often, takes its screenshots, measures it, closes it when asked.
pub struct DisplayPlugin;

impl Plugin for DisplayPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<DisplayPace>()
            .init_resource::<WindowTimes>()
            .add_systems(Startup, spawn_panel_camera)
            .add_systems(First, (pace_display, start_update_clock))
            .add_systems(Last, stop_update_clock)
            .add_systems(Update, exit_when_asked);
        if !app.world().contains_resource::<StageTimes>() {
            app.add_plugins(TimingPlugin);
        }
    }
}

/// What the window does beyond showing the sim.
#[derive(Resource, Clone, Debug, Default)]
pub struct WindowOptions {
    /// Wall seconds after which the window closes by itself (after a screenshot, if asked).
    pub exit_after: Option<f64>,
    /// Where the screenshot taken at `exit_after` goes.
    pub screenshot: Option<PathBuf>,
    /// Folder for F12's screenshots and the recorded camera frames.
    pub out: PathBuf,
    /// Serve the run live to the Foxglove app on this address (`host:port`).
    pub foxglove: Option<String>,
    /// Record the run from the start into this MCAP file (as the panel's toggle does).
    pub mcap: Option<PathBuf>,
}

/// The camera the panels are drawn through.
#[derive(Component, Clone, Copy, Debug)]
pub struct PanelCamera;

/// How often the window draws its 3D view and panels. On a slow renderer drawing the window
/// costs more than rendering both cameras, so it is drawn only every so often (at most half the
/// wall time goes to it) and the pipeline gets the updates between; every update while paused,
/// while the mouse or a key is in use, or when asked.
#[derive(Resource, Debug, Default)]
pub struct DisplayPace {
    /// This update draws the window.
    pub drawing: bool,
    /// Draw every update (a smoother view, fewer frame pairs per second on a slow renderer).
    pub every_update: bool,
    /// Updates drawn since the first frame pair.
    pub drawn: u64,
    /// Screenshots to take (PNG paths) in the next update, which draws the window.
    pub screenshots: Vec<PathBuf>,
    last_drawn: Option<std::time::Instant>,
    last_cost_s: f64,
    update_started: Option<std::time::Instant>,
}

/// Decides whether this update draws the window (first in each update).
#[allow(clippy::type_complexity)]
fn pace_display(
    mut display: ResMut<DisplayPace>,
    pace: Res<Pace>,
    (buttons, keys): (Res<ButtonInput<MouseButton>>, Res<ButtonInput<KeyCode>>),
    (motion, scroll): (
        Res<bevy::input::mouse::AccumulatedMouseMotion>,
        Res<bevy::input::mouse::AccumulatedMouseScroll>,
    ),
    mut cameras: Query<&mut Camera, Or<(With<OrbitCamera>, With<PanelCamera>)>>,
    mut commands: Commands,
) {
    let now = std::time::Instant::now();
    // What the last drawn update cost, until this one began.
    if display.drawing
        && let Some(started) = display.update_started
    {
        display.last_cost_s = (now - started).as_secs_f64();
    }
    display.update_started = Some(now);
    let in_use = buttons.get_pressed().next().is_some()
        || keys.get_pressed().next().is_some()
        || motion.delta != Vec2::ZERO
        || scroll.delta != Vec2::ZERO;
    let due = display
        .last_drawn
        .is_none_or(|t| (now - t).as_secs_f64() >= 2.0 * display.last_cost_s);
    // A screenshot is taken of an update that draws the window.
    let asked = !display.screenshots.is_empty();
    for path in std::mem::take(&mut display.screenshots) {
        commands
            .spawn(Screenshot::primary_window())
            .observe(save_to_disk(path));
    }
    display.drawing = display.every_update || pace.paused || in_use || due || asked;
    if display.drawing {
        display.last_drawn = Some(now);
        display.drawn += 1;
    }
    for mut camera in &mut cameras {
        if camera.is_active != display.drawing {
            camera.is_active = display.drawing;
        }
    }
}

fn spawn_panel_camera(mut commands: Commands) {
    commands.spawn((
        Name::new("panels"),
        PanelCamera,
        PrimaryEguiContext,
        Camera2d,
        RenderLayers::none(),
        bevy::render::view::Msaa::Off,
        Camera {
            order: 10,
            output_mode: CameraOutputMode::Write {
                blend_state: Some(BlendState::ALPHA_BLENDING),
                clear_color: ClearColorConfig::None,
            },
            clear_color: ClearColorConfig::Custom(Color::NONE),
            ..default()
        },
    ));
}

/// Saves a screenshot of the window into `out`; returns the status line's message.
pub fn take_screenshot(display: &mut DisplayPace, out: &std::path::Path) -> String {
    if let Err(e) = std::fs::create_dir_all(out) {
        return format!("{}: {e}", out.display());
    }
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let path = out.join(format!("screenshot-{stamp}.png"));
    display.screenshots.push(path.clone());
    format!("screenshot: {}", path.display())
}

/// Where the window's wall time goes: the main world's updates (the pipeline's fixed steps, the
/// panels) and the rest (rendering the view and the cameras, presenting), since the first pair.
#[derive(Resource, Clone, Debug, Default)]
pub struct WindowTimes {
    /// Updates so far.
    pub updates: u64,
    /// Seconds in the main world's schedules (First to Last).
    pub main_s: f64,
    /// Of those, seconds building the panels.
    pub panels_s: f64,
    /// When the update or the panels now running began.
    started: Option<std::time::Instant>,
    panels_started: Option<std::time::Instant>,
}

impl WindowTimes {
    /// The line `U updates (F per second): main world M ms per update (pipeline P ms, panels
    /// E ms), rendering and presenting R ms`, over `wall` seconds with `pipeline` seconds of
    /// fixed steps.
    pub fn describe(&self, wall: f64, pipeline: f64) -> String {
        let n = self.updates.max(1) as f64;
        let per = |s: f64| s * 1e3 / n;
        format!(
            "{} updates ({:.1} per second): main world {:.1} ms per update (pipeline {:.1} ms, panels {:.1} ms), rendering and presenting {:.1} ms",
            self.updates,
            self.updates as f64 / wall.max(1e-9),
            per(self.main_s),
            per(pipeline),
            per(self.panels_s),
            per((wall - self.main_s).max(0.0)),
        )
    }
}

fn start_update_clock(mut times: ResMut<WindowTimes>) {
    times.started = Some(std::time::Instant::now());
}

fn stop_update_clock(mut times: ResMut<WindowTimes>) {
    if let Some(started) = times.started.take() {
        times.main_s += started.elapsed().as_secs_f64();
        times.updates += 1;
    }
}

/// Starts the panels' clock (before they are built).
pub fn start_panels_clock(mut times: ResMut<WindowTimes>) {
    times.panels_started = Some(std::time::Instant::now());
}

/// Stops the panels' clock (after they are built).
pub fn stop_panels_clock(mut times: ResMut<WindowTimes>) {
    if let Some(started) = times.panels_started.take() {
        times.panels_s += started.elapsed().as_secs_f64();
    }
}

/// With `--exit-after`: at that wall time, the screenshot (if asked), then the line
/// `window: N frame pairs in W s (R per second)`, what the first pair showed, and the exit.
fn exit_when_asked(
    options: Res<WindowOptions>,
    latest: Res<LatestEstimate>,
    mut state: Local<(Option<std::time::Instant>, Option<u64>, u32)>,
    mut first_pair: Local<Option<(f64, usize)>>,
    mut exit: MessageWriter<AppExit>,
    (mut times, mut stages): (Option<ResMut<WindowTimes>>, Option<ResMut<StageTimes>>),
    mut display: Option<ResMut<DisplayPace>>,
) {
    let Some(after) = options.exit_after else {
        return;
    };
    let started = *state.0.get_or_insert_with(std::time::Instant::now);
    let wall = started.elapsed().as_secs_f64();
    // The frame pairs processed since the first one, over the wall time since then.
    if state.1.is_none() && latest.processed > 0 {
        state.0 = Some(std::time::Instant::now());
        state.1 = Some(latest.processed);
        *first_pair = latest.estimate.as_ref().map(|(t, e)| (*t, e.used));
        if let Some(times) = times.as_mut() {
            **times = WindowTimes::default();
        }
        if let Some(stages) = stages.as_mut() {
            **stages = StageTimes::default();
        }
        if let Some(display) = display.as_mut() {
            display.drawn = 0;
        }
    }
    if wall < after {
        return;
    }
    match state.2 {
        0 => {
            if let Some(path) = &options.screenshot {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    let _ = std::fs::create_dir_all(dir);
                }
                if let Some(display) = display.as_mut() {
                    display.screenshots.push(path.clone());
                }
            }
            let first = state.1.unwrap_or(0);
            let pairs = latest.processed.saturating_sub(first);
            println!(
                "window: {pairs} frame pairs in {wall:.1} s ({:.1} per second)",
                pairs as f64 / wall.max(1e-9)
            );
            if let Some((t, used)) = *first_pair {
                println!(
                    "window: the first frame pair (t = {t:.3} s) gave the fit {used} marker observations"
                );
            }
            if let Some(times) = times {
                let pipeline = stages.map_or(0.0, |s| s.total());
                println!("window: {}", times.describe(wall, pipeline));
            }
            if let Some(display) = display {
                println!(
                    "window: drawn {} times ({:.1} per second)",
                    display.drawn,
                    display.drawn as f64 / wall.max(1e-9)
                );
            }
            state.2 = 1;
        }
        // A few frames for the screenshot to be read back and written.
        n if n < 30 => state.2 += 1,
        _ => {
            exit.write(AppExit::Success);
        }
    }
}
