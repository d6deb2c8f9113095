//! Command-line parsing and dispatch (native only).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use armsight::headless::{self, RunOptions};
use armsight::scenario::{DEFAULT_SCENARIO, Scenario};

/// A robot-vision simulator: a 4-joint arm, two cameras, segmentation, triangulation, joint
/// estimation and Jacobian IK.
#[derive(Parser, Debug)]
#[command(name = "armsight", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Open the visual sim in a window (the default).
    View {
        /// A built-in scenario name or a scenario file.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
        /// A robot description file instead of the built-in ivr2021.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Run a scenario headless and write timeseries.csv and summary.json.
    Run {
        /// A built-in scenario name (vision1, vision2, all4, fk-check, ik-follow) or a scenario file.
        scenario: String,
        /// Sim seconds to run instead of the scenario's duration.
        #[arg(long, allow_hyphen_values = true)]
        duration: Option<f64>,
        /// Output folder.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// A robot description file instead of the built-in ivr2021.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Draw no progress bar.
        #[arg(long)]
        quiet: bool,
        /// Physics only: render no camera frames (much faster).
        #[arg(long)]
        no_capture: bool,
        /// Write every N-th camera frame pair as PNG into DIR/frames/.
        #[arg(long, value_name = "N")]
        save_frames: Option<u64>,
    },
}

pub fn main() -> ExitCode {
    explain_missing_adapter();
    let cli = Cli::parse();
    let result = match cli.command.unwrap_or(Command::View {
        scenario: DEFAULT_SCENARIO.into(),
        robot: None,
    }) {
        Command::View { scenario, robot } => view(&scenario, robot),
        Command::Run {
            scenario,
            duration,
            out,
            robot,
            quiet,
            no_capture,
            save_frames,
        } => run(RunOptions {
            scenario,
            duration,
            out,
            robot,
            progress: !quiet,
            capture: !no_capture,
            save_frames,
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("armsight: error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn view(scenario: &str, robot: Option<PathBuf>) -> Result<(), String> {
    if cfg!(target_os = "linux")
        && std::env::var_os("DISPLAY").is_none()
        && std::env::var_os("WAYLAND_DISPLAY").is_none()
    {
        return Err(
            "no display to open a window on (neither DISPLAY nor WAYLAND_DISPLAY is set); \
             run a scenario headless instead: armsight run vision1 --out out/vision1"
                .into(),
        );
    }
    let robot = headless::load_robot(robot.as_deref()).map_err(|e| e.to_string())?;
    let scenario = Scenario::resolve(scenario, &robot).map_err(|e| e.to_string())?;
    armsight::ui::window_app(robot, scenario).run();
    Ok(())
}

fn run(options: RunOptions) -> Result<(), String> {
    let summary = headless::run(&options).map_err(|e| e.to_string())?;
    println!(
        "{}: {:.1} sim s in {:.1} wall s ({:.1}x real time), {} physics steps",
        summary.scenario,
        summary.sim_s,
        summary.wall_s,
        summary.realtime_factor,
        summary.physics_steps
    );
    for (joint, t) in &summary.physics_tracking {
        println!(
            "  {joint}: physics vs command rms {:.5} rad, max {:.5} rad, within limits: {}",
            t.rms_err, t.max_abs_err, t.within_limits
        );
    }
    for (joint, e) in &summary.joints {
        println!(
            "  {joint} vision vs truth: mean {:.4} rad, rms {:.4}, max {:.4}, sign flips {} ({} frames)",
            e.mean_abs_err, e.rms_err, e.max_abs_err, e.sign_flips, e.frames
        );
    }
    for (camera, markers) in &summary.detections {
        let missed: Vec<String> = markers
            .iter()
            .map(|(m, d)| format!("{m} {}/{}", d.missed, d.partial))
            .collect();
        println!("  {camera} missed/partial: {}", missed.join(", "));
    }
    println!(
        "  {} camera frame pairs ({:.1} pairs per wall second)",
        summary.captured_frames,
        summary.captured_frames as f64 / summary.wall_s.max(1e-9)
    );
    println!("wrote {}", options.out.display());
    Ok(())
}

/// Bevy panics when no graphics adapter exists; say so in one line and exit non-zero instead.
fn explain_missing_adapter() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        let lower = message.to_lowercase();
        if lower.contains("adapter") || lower.contains("gpu") {
            eprintln!(
                "armsight: error: no graphics adapter to render with ({message}); install a Vulkan \
                 driver (for software rendering: apt-get install mesa-vulkan-drivers), or run \
                 physics only with --no-capture"
            );
            std::process::exit(3);
        }
        default_hook(info);
    }));
}
