//! Command-line parsing and dispatch (native only).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use armsight::headless::{self, RunOptions};
use armsight::recording::{Profile, RecordingError, RecordingOptions};
use armsight::report;
use armsight::robot::query;
use armsight::scenario::{DEFAULT_SCENARIO, Scenario};
use armsight::sweep::SweepOptions;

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
        /// Close the window after this many wall seconds, printing how many frame pairs were
        /// processed (after the screenshot, if asked).
        #[arg(long, value_name = "S")]
        exit_after: Option<f64>,
        /// Save a screenshot of the window here when it closes (with --exit-after).
        #[arg(long, value_name = "FILE")]
        screenshot: Option<PathBuf>,
        /// Folder for screenshots (F12) and recordings.
        #[arg(long, default_value = "out/window")]
        out: PathBuf,
        /// Serve the run live to the Foxglove app over WebSocket, on ADDR (host:port).
        #[arg(long, value_name = "ADDR", num_args = 0..=1,
              default_missing_value = armsight::recording::DEFAULT_LIVE_ADDRESS)]
        foxglove: Option<String>,
        /// Record the run from the start into this MCAP file (the panel's "record MCAP").
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
    },
    /// Open the window on a recording (`armsight run ... --mcap FILE`): a timeline, play / pause,
    /// rate, frame steps, loop; the 3D view, camera panes, readout and plots drawn from the file.
    Replay {
        /// The MCAP file.
        file: PathBuf,
        /// Start paused at this sim time (s) instead of playing from the start.
        #[arg(long, value_name = "S", allow_hyphen_values = true)]
        at: Option<f64>,
        /// Sim seconds per wall second: 0.25, 0.5, 1, 2 or 4.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Start again at the end.
        #[arg(long = "loop")]
        looping: bool,
        /// Close the window after this many wall seconds (after the screenshot, if asked),
        /// printing the instant shown and its joints.
        #[arg(long, value_name = "S")]
        exit_after: Option<f64>,
        /// Save a screenshot of the window here when it closes (with --exit-after).
        #[arg(long, value_name = "FILE")]
        screenshot: Option<PathBuf>,
        /// Folder for screenshots (F12).
        #[arg(long, default_value = "out/window")]
        out: PathBuf,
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
        /// Show no progress (a bar on a terminal, a line per tenth of the run otherwise).
        #[arg(long)]
        quiet: bool,
        /// Show Bevy's whole log, not just the warnings that matter (`RUST_LOG` also works).
        #[arg(long)]
        verbose: bool,
        /// Physics only: render no camera frames (much faster).
        #[arg(long)]
        no_capture: bool,
        /// Write every N-th camera frame pair as PNG into DIR/frames/.
        #[arg(long, value_name = "N")]
        save_frames: Option<u64>,
        /// Record the run into this MCAP file (for Foxglove, Rerun, ros2 bag play).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
        /// The recording's schemas: foxglove (Foxglove's own, the default) or ros2 (ROS 2
        /// messages, CDR).
        #[arg(long, value_name = "PROFILE")]
        mcap_profile: Option<String>,
        /// Keep the images of every N-th frame pair only (every other channel keeps all; 1, the
        /// default: every pair's).
        #[arg(long, value_name = "N")]
        mcap_images_every: Option<u64>,
        /// Serve the run live to the Foxglove app over WebSocket, on ADDR (host:port).
        #[arg(long, value_name = "ADDR", num_args = 0..=1,
              default_missing_value = armsight::recording::DEFAULT_LIVE_ADDRESS)]
        foxglove: Option<String>,
    },
    /// Draw random scenarios (joint sines within the limits, held poses, target paths of every
    /// kind) from a seed, run each headless, and write DIR/sweep.csv (a row of figures per
    /// scenario), DIR/sweep.md (median, 95th percentile and worst of each) and each run in
    /// DIR/runs/NNNN/.
    Sweep {
        /// Scenarios in the whole sweep.
        #[arg(long)]
        count: usize,
        /// Seed of the draw: the same seed draws the same scenarios everywhere.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Sim seconds of each scenario.
        #[arg(long, default_value_t = 30.0, allow_hyphen_values = true)]
        duration: f64,
        /// Run only part I of N (I from 0): the scenarios whose index modulo N is I.
        #[arg(long, value_name = "I/N", default_value = "0/1")]
        shard: armsight::sweep::Shard,
        /// Output folder.
        #[arg(long, default_value = "out/sweep")]
        out: PathBuf,
        /// A robot description file instead of the built-in ivr2021.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Print no line per scenario.
        #[arg(long)]
        quiet: bool,
    },
    /// Join the sweep.csv of several shards (their folders) into one sweep.csv and sweep.md.
    SweepMerge {
        /// The shards' folders (or their sweep.csv files).
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Forward kinematics: the end effector and every marker centre at these joint angles (rad),
    /// in the frame of joint1 (the frame of K(q) in docs/robot.md).
    #[command(allow_negative_numbers = true)]
    Fk {
        /// One angle per joint (rad).
        #[arg(required = true)]
        q: Vec<f64>,
        /// A robot description file instead of the built-in ivr2021.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Positions in the world frame (as timeseries.csv writes them) instead of joint1's.
        #[arg(long)]
        world: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: joint angles that put the end effector at X Y Z (frame of joint1), or
    /// the closest pose within the limits when no pose reaches it (found from starts all over the
    /// joint ranges, as the reports judge reach).
    #[command(allow_negative_numbers = true)]
    Ik {
        /// Target x, y, z (m), frame of joint1.
        #[arg(num_args = 3, required = true)]
        target: Vec<f64>,
        /// X Y Z in the world frame (as timeseries.csv writes positions) instead of joint1's.
        #[arg(long)]
        world: bool,
        /// Joints held at 0, by name (`joint2`) or short name (`j2`); repeatable.
        #[arg(long)]
        freeze: Vec<String>,
        /// A robot description file instead of the built-in ivr2021.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn main() -> ExitCode {
    explain_missing_adapter();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(),
        // One line: what clap found wrong; `armsight --help` has the rest.
        Err(e) => {
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("bad arguments");
            let reason = first.strip_prefix("error: ").unwrap_or(first);
            eprintln!("armsight: error: {reason} (see armsight --help)");
            return ExitCode::from(2);
        }
    };
    let result = match cli.command.unwrap_or(Command::View {
        scenario: DEFAULT_SCENARIO.into(),
        robot: None,
        exit_after: None,
        screenshot: None,
        out: PathBuf::from("out/window"),
        foxglove: None,
        mcap: None,
    }) {
        Command::View {
            scenario,
            robot,
            exit_after,
            screenshot,
            out,
            foxglove,
            mcap,
        } => view(
            &scenario,
            robot,
            armsight::ui::display::WindowOptions {
                exit_after,
                screenshot,
                out,
                foxglove,
                mcap,
            },
        ),
        Command::Replay {
            file,
            at,
            rate,
            looping,
            exit_after,
            screenshot,
            out,
        } => replay(
            &file,
            at,
            rate,
            looping,
            armsight::ui::display::WindowOptions {
                exit_after,
                screenshot,
                out,
                foxglove: None,
                mcap: None,
            },
        ),
        Command::Run {
            scenario,
            duration,
            out,
            robot,
            quiet,
            verbose,
            no_capture,
            save_frames,
            mcap,
            mcap_profile,
            mcap_images_every,
            foxglove,
        } => recording(mcap, mcap_profile, mcap_images_every, foxglove).and_then(|recording| {
            run(RunOptions {
                scenario,
                duration,
                out,
                robot,
                progress: !quiet,
                verbose,
                capture: !no_capture,
                save_frames,
                recording,
            })
        }),
        Command::Sweep {
            count,
            seed,
            duration,
            shard,
            out,
            robot,
            quiet,
        } => sweep(SweepOptions {
            count,
            seed,
            duration,
            shard,
            out,
            robot,
            progress: !quiet,
        }),
        Command::SweepMerge { inputs, out } => sweep_merge(&inputs, &out),
        Command::Fk {
            q,
            robot,
            world,
            json,
        } => fk(&q, robot, world, json),
        Command::Ik {
            target,
            world,
            freeze,
            robot,
            json,
        } => ik(&target, world, &freeze, robot, json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("armsight: error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn replay(
    file: &std::path::Path,
    at: Option<f64>,
    rate: f64,
    looping: bool,
    options: armsight::ui::display::WindowOptions,
) -> Result<(), String> {
    use armsight::ui::replay::{RATES, Replay, replay_app};
    if !RATES.contains(&rate) {
        return Err(format!(
            "--rate must be one of 0.25, 0.5, 1, 2, 4; got {rate}"
        ));
    }
    let recording = armsight::recording::read::Recording::read(file).map_err(|e| e.to_string())?;
    let (start, end) = recording.span();
    if let Some(t) = at
        && !(t.is_finite() && (start..=end).contains(&t))
    {
        return Err(format!(
            "--at {t}: the recording runs from {start:.3} s to {end:.3} s"
        ));
    }
    window_checks(&options)?;
    let robot = armsight::robot::RobotDescription::default_robot();
    let scenario = Scenario::resolve(DEFAULT_SCENARIO, &robot).map_err(|e| e.to_string())?;
    let mut app = replay_app(recording, robot, scenario, options);
    let mut replay = app.world_mut().resource_mut::<Replay>();
    replay.rate = rate;
    replay.looping = looping;
    if let Some(t) = at {
        replay.time = t;
        replay.playing = false;
    }
    app.run();
    Ok(())
}

/// What `view` and `replay` check before they open a window.
fn window_checks(options: &armsight::ui::display::WindowOptions) -> Result<(), String> {
    if let Some(s) = options.exit_after
        && !(s.is_finite() && s > 0.0)
    {
        return Err(format!(
            "--exit-after must be a positive number of seconds, got {s}"
        ));
    }
    if options.screenshot.is_some() && options.exit_after.is_none() {
        return Err("--screenshot is taken at --exit-after: give both".into());
    }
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
    Ok(())
}

fn view(
    scenario: &str,
    robot: Option<PathBuf>,
    options: armsight::ui::display::WindowOptions,
) -> Result<(), String> {
    window_checks(&options)?;
    if let Some(address) = &options.foxglove {
        armsight::recording::check_address(address).map_err(|e| e.to_string())?;
    }
    let robot = headless::load_robot(robot.as_deref()).map_err(|e| e.to_string())?;
    let scenario = Scenario::resolve(scenario, &robot).map_err(|e| e.to_string())?;
    armsight::ui::window_app(robot, scenario, options).run();
    Ok(())
}

/// Mesa's Vulkan device-select layer looks for a Wayland compositor and, finding none, prints
/// "XDG_RUNTIME_DIR is invalid" twice; a headless run has no display to pick a device for.
fn no_device_select() {
    if std::env::var_os("NODEVICE_SELECT").is_none()
        && std::env::var_os("WAYLAND_DISPLAY").is_none()
    {
        // SAFETY: called before any app is built, while no other thread runs.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

/// The recording `armsight run` was asked for, if any.
fn recording(
    mcap: Option<PathBuf>,
    profile: Option<String>,
    images_every: Option<u64>,
    live: Option<String>,
) -> Result<Option<RecordingOptions>, String> {
    if profile.is_some() && mcap.is_none() {
        return Err("--mcap-profile is the recording's: give --mcap FILE too".into());
    }
    if images_every.is_some() && mcap.is_none() && live.is_none() {
        return Err("--mcap-images-every thins a recording: give --mcap FILE or --foxglove".into());
    }
    let profile =
        Profile::parse(profile.as_deref().unwrap_or("foxglove")).map_err(|e| e.to_string())?;
    let images_every = images_every.unwrap_or(1);
    if images_every == 0 {
        return Err(RecordingError::ImagesEvery.to_string());
    }
    Ok(
        (mcap.is_some() || live.is_some()).then_some(RecordingOptions {
            mcap,
            profile,
            images_every,
            live,
        }),
    )
}

fn run(options: RunOptions) -> Result<(), String> {
    no_device_select();
    headless::stop_on_signals().map_err(|e| format!("cannot catch SIGINT and SIGTERM: {e}"))?;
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
            "  {joint} vision vs truth: mean {:.4} rad, rms {:.4}, max {:.4}, sign flips {} ({} frames), \
             within 1 / 2 sigma {:.2} / {:.2}{}",
            e.mean_abs_err,
            e.rms_err,
            e.max_abs_err,
            e.sign_flips,
            e.frames,
            e.within_1_sigma,
            e.within_2_sigma,
            e.calibrated.as_ref().map_or_else(String::new, |c| format!(
                " (independent errors and a calibrated sigma's range, {})",
                c.describe(e.within_1_sigma, e.within_2_sigma)
            ))
        );
        if e.hidden_frames > 0 {
            println!(
                "     while a camera saw nothing of a marker: mean {:.4} rad, max {:.4} ({} frames)",
                e.hidden_mean_abs_err, e.hidden_max_abs_err, e.hidden_frames
            );
        }
    }
    for (camera, markers) in &summary.detections {
        let missed: Vec<String> = markers
            .iter()
            .map(|(m, d)| format!("{m} {}/{}", d.missed, d.partial))
            .collect();
        println!("  {camera} missed/partial: {}", missed.join(", "));
    }
    for camera in report::blind_cameras(&summary.detections, summary.estimated_frames) {
        eprintln!(
            "warning: {camera} saw none of the markers in any of the {} frames: the scene was \
             probably not drawn (look at a frame with --save-frames)",
            summary.estimated_frames
        );
    }
    println!(
        "  {} camera frame pairs ({:.1} pairs per wall second)",
        summary.captured_frames,
        summary.captured_frames as f64 / summary.wall_s.max(1e-9)
    );
    println!("wrote {}", options.out.display());
    if summary.interrupted {
        return Err(format!(
            "interrupted after {:.1} sim s; the reports in {} cover what ran",
            summary.sim_s,
            options.out.display()
        ));
    }
    Ok(())
}

fn sweep(options: SweepOptions) -> Result<(), String> {
    no_device_select();
    headless::stop_on_signals().map_err(|e| format!("cannot catch SIGINT and SIGTERM: {e}"))?;
    let rows = armsight::sweep::run(&options).map_err(|e| e.to_string())?;
    println!(
        "sweep: {} scenarios; wrote {} and {}",
        rows.len(),
        options.out.join("sweep.csv").display(),
        options.out.join("sweep.md").display()
    );
    Ok(())
}

fn sweep_merge(inputs: &[PathBuf], out: &std::path::Path) -> Result<(), String> {
    let rows = armsight::sweep::merge(inputs, out).map_err(|e| e.to_string())?;
    println!(
        "sweep-merge: {} scenarios from {} inputs; wrote {}",
        rows.len(),
        inputs.len(),
        out.join("sweep.csv").display()
    );
    Ok(())
}

fn fk(q: &[f64], robot: Option<PathBuf>, world: bool, json: bool) -> Result<(), String> {
    let robot = headless::load_robot(robot.as_deref()).map_err(|e| e.to_string())?;
    let answer = query::forward(&robot, q, world)?;
    let ee = answer.end_effector;
    if json {
        let markers: serde_json::Map<String, serde_json::Value> = answer
            .markers
            .iter()
            .map(|(n, p)| (n.clone(), serde_json::json!(p)))
            .collect();
        println!(
            "{}",
            serde_json::json!({ "end_effector": ee, "markers": markers })
        );
    } else {
        println!("end effector: {:.6} {:.6} {:.6}", ee[0], ee[1], ee[2]);
        for (name, p) in &answer.markers {
            println!("{name:>12}: {:.6} {:.6} {:.6}", p[0], p[1], p[2]);
        }
    }
    Ok(())
}

fn ik(
    target: &[f64],
    world: bool,
    freeze: &[String],
    robot: Option<PathBuf>,
    json: bool,
) -> Result<(), String> {
    let robot = headless::load_robot(robot.as_deref()).map_err(|e| e.to_string())?;
    let solution = query::inverse(&robot, target, world, freeze)?;
    if json {
        println!(
            "{}",
            serde_json::json!({
                "q": solution.q,
                "converged": solution.converged,
                "reachable": solution.reachable,
                "residual_m": solution.residual_m,
                "iterations": solution.iterations,
            })
        );
    } else {
        let q: Vec<String> = solution.q.iter().map(|a| format!("{a:.6}")).collect();
        println!("q: {}", q.join(" "));
        println!(
            "converged: {} (residual {:.3e} m, {} iterations)",
            solution.converged, solution.residual_m, solution.iterations
        );
        if !solution.reachable {
            println!(
                "the target is out of reach: this is the closest pose within the joint limits"
            );
        }
    }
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
