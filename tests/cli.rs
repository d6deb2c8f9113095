//! The `armsight` command as a user runs it: good runs write their files, bad input fails clearly.

use std::process::Command;

fn armsight(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_armsight"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("armsight-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn two_runs_of_the_closed_loop_are_identical_byte_for_byte() {
    // The controller plans whenever a frame pair is handed on, which is at a fixed number of
    // steps after its instant however busy the machine is: the same numbers every run.
    let runs: Vec<String> = (0..2)
        .map(|i| {
            let out = temp_dir(&format!("repeat{i}"));
            let o = armsight(&[
                "run",
                "ik-follow",
                "--duration",
                "2",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            std::fs::read_to_string(out.join("timeseries.csv")).unwrap()
        })
        .collect();
    assert_eq!(runs[0].lines().count(), 61);
    assert!(runs[0] == runs[1], "two runs of ik-follow differ");
}

/// Data rows in a run's timeseries.csv so far (whole lines only).
fn rows_written(out: &std::path::Path) -> usize {
    std::fs::read_to_string(out.join("timeseries.csv"))
        .map(|t| t.matches('\n').count().saturating_sub(1))
        .unwrap_or(0)
}

/// Starts a 120 s run of vision1 into `out` and waits until at least `rows` rows are on disk,
/// noting how many rows each growth of the file brought.
fn start_run(out: &std::path::Path, rows: usize) -> (std::process::Child, Vec<usize>) {
    let child = Command::new(env!("CARGO_BIN_EXE_armsight"))
        .args(["run", "vision1", "--quiet", "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the binary runs");
    let mut growths = Vec::new();
    let mut last = 0;
    let started = std::time::Instant::now();
    while last < rows {
        assert!(started.elapsed().as_secs() < 300, "{last} rows after 300 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
        let now = rows_written(out);
        if now > last {
            growths.push(now - last);
            last = now;
        }
    }
    (child, growths)
}

/// The rows of a timeseries.csv: every line whole (the header's fields), one per frame pair from
/// 1/30 s on, without a gap.
fn whole_rows(out: &std::path::Path) -> usize {
    let text = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    assert!(text.ends_with('\n'), "a line cut short");
    let mut lines = text.lines();
    let fields = lines.next().unwrap().split(',').count();
    let mut n = 0;
    for (i, line) in lines.enumerate() {
        assert_eq!(line.split(',').count(), fields, "row {i}: {line}");
        let t: f64 = line.split(',').next().unwrap().parse().unwrap();
        assert!((t - (i + 1) as f64 / 30.0).abs() < 1e-6, "row {i} at {t} s");
        n += 1;
    }
    n
}

#[test]
fn a_killed_run_keeps_its_rows_up_to_the_last_second() {
    let out = temp_dir("kill9");
    let (mut child, growths) = start_run(&out, 90);
    let before = rows_written(&out);
    child.kill().unwrap();
    child.wait().unwrap();
    let after = whole_rows(&out);
    assert!(
        after >= before,
        "{after} rows after the kill, {before} before"
    );
    // Flushed every sim second: the file grows by a second of rows (30) at most at a time, so a
    // kill loses at most the last second and the frames not yet handed on (a few steps).
    assert!(growths.iter().all(|&g| g <= 31), "{growths:?}");
    assert!(!out.join("summary.json").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn sigterm_ends_a_run_cleanly_with_its_reports() {
    let out = temp_dir("sigterm");
    let (mut child, _) = start_run(&out, 60);
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let status = child.wait().unwrap();
    assert!(!status.success(), "an interrupted run exits non-zero");
    let rows = whole_rows(&out);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["interrupted"], true);
    // The figures are over what ran: as many rows as sim time, every estimate among them.
    let sim_s = summary["sim_s"].as_f64().unwrap();
    assert!(
        (rows as f64 - sim_s * 30.0).abs() <= 1.0,
        "{rows} rows for {sim_s} s"
    );
    assert!((2.0..120.0).contains(&sim_s), "{sim_s}");
    let frames = summary["joints"]["j2"]["frames"].as_u64().unwrap() as usize;
    assert!(
        frames <= rows && frames + 10 >= rows,
        "{frames} estimated of {rows}"
    );
    assert!(out.join("plots/joint2.png").is_file());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn run_writes_timeseries_and_summary() {
    let out = temp_dir("run");
    let o = armsight(&[
        "run",
        "vision1",
        "--duration",
        "2",
        "--quiet",
        "--save-frames",
        "30",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in ["scenario", "sim_s", "wall_s", "captured_frames"] {
        assert!(summary.get(key).is_some(), "summary lacks `{key}`");
    }
    assert_eq!(summary["scenario"], "vision1");
    assert!((summary["sim_s"].as_f64().unwrap() - 2.0).abs() < 1e-9);
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("time,joint1_cmd,"), "{header}");
    assert!(header.contains("joint4_true"), "{header}");
    // 2 s at 30 Hz: one row per captured instant, and every frame pair captured.
    assert_eq!(lines.count(), 60);
    assert_eq!(summary["captured_frames"], 60);
    // Vision estimated the scenario's joints, and the report shows them.
    for joint in ["j2", "j3", "j4"] {
        let e = &summary["joints"][joint];
        assert!(e["mean_abs_err"].as_f64().unwrap() < 0.05, "{joint}: {e}");
        assert_eq!(e["sign_flips"], 0);
    }
    assert!(
        summary["joints"].get("j1").is_none(),
        "j1 is not estimated in vision1"
    );
    assert!(summary["detections"]["camera1"]["red"]["missed"].is_u64());
    for file in [
        "summary.md",
        "plots/joint2.png",
        "plots/joint3.png",
        "plots/joint4.png",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    for name in ["camera1_000000.png", "camera2_000030.png"] {
        let path = out.join("frames").join(name);
        let listing: Vec<_> = std::fs::read_dir(out.join("frames"))
            .map(|d| d.flatten().map(|e| e.file_name()).collect())
            .unwrap_or_default();
        let frame = image::open(&path)
            .unwrap_or_else(|e| panic!("{}: {e}; frames: {listing:?}", path.display()))
            .to_rgba8();
        assert_eq!(frame.dimensions(), (800, 800));
    }
    std::fs::remove_dir_all(&out).unwrap();
}

fn fails_with(args: &[&str], needle: &str) {
    let o = armsight(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} should fail");
    assert!(
        stderr.contains(needle),
        "{args:?}: `{needle}` not in: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
}

/// One bad input: what to run (`{scenario}` and `{robot}` stand for files holding
/// `scenario_text` and `robot_text`), and a piece of the one-line error that must name what is
/// wrong.
struct BadInput {
    args: &'static [&'static str],
    scenario_text: Option<&'static str>,
    robot_text: Option<(&'static str, &'static str)>,
    says: &'static str,
}

const fn bad(args: &'static [&'static str], says: &'static str) -> BadInput {
    BadInput {
        args,
        scenario_text: None,
        robot_text: None,
        says,
    }
}

const fn bad_scenario(text: &'static str, says: &'static str) -> BadInput {
    BadInput {
        args: &["run", "{scenario}", "--duration", "0.1", "--quiet"],
        scenario_text: Some(text),
        robot_text: None,
        says,
    }
}

/// A robot file: the built-in one with `from` replaced by `to`.
const fn bad_robot(from: &'static str, to: &'static str, says: &'static str) -> BadInput {
    BadInput {
        args: &["fk", "0", "0", "0", "0", "--robot", "{robot}"],
        scenario_text: None,
        robot_text: Some((from, to)),
        says,
    }
}

const BAD_INPUTS: &[BadInput] = &[
    // Scenario files.
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({}), speed: 2.0)"#,
        "speed",
    ),
    bad_scenario(r#"(name: "x", joints: Signals({}))"#, "duration"),
    bad_scenario(
        r#"(name: "x", duration: -1.0, joints: Signals({}))"#,
        "`duration`",
    ),
    bad_scenario(
        r#"(name: "x", duration: NaN, joints: Signals({}))"#,
        "`duration`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1e308, joints: Signals({}))"#,
        "`duration`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, physics_hz: 0.0, joints: Signals({}))"#,
        "`physics_hz`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, physics_hz: 1e9, joints: Signals({}))"#,
        "`physics_hz`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, capture_hz: 500.0, joints: Signals({}))"#,
        "`capture_hz`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, capture_width: 8, joints: Signals({}))"#,
        "`capture_width`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({"joint9": Constant(0.0)}))"#,
        "joint9",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({"joint2": Sine(amplitude: 2.0, period: 3.0)}))"#,
        "limits",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({"joint2": Sine(amplitude: 1.0, period: 0.0)}))"#,
        "`joints.joint2.period`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({"joint3": Waypoints([(1.0, 0.0), (0.5, 0.2)])}))"#,
        "`joints.joint3[1]`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({"joint1": Constant(inf)}))"#,
        "`joints.joint1`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Poses([]))"#,
        "`joints`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Poses([(q: {"joint1": 1.0}, hold: -1.0)]))"#,
        "`joints[0].hold`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Follow(frozen: ["joint2"]))"#,
        "`target`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Follow(frozen: ["joint1", "joint2", "joint3", "joint4"]), target: Some((radius: 0.25, x: Constant(1.0), y: Constant(1.0), z: Constant(5.0))))"#,
        "`joints.frozen`: freezes every joint",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({}), target: Some((radius: -0.2, x: Constant(1.0), y: Constant(1.0), z: Constant(5.0))))"#,
        "`target.radius`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({}), target: Some((radius: 0.2, x: Sine(amplitude: 1e308, period: 2.0), y: Constant(1.0), z: Constant(5.0))))"#,
        "`target.x`",
    ),
    bad_scenario(
        r#"(name: "x", duration: 1.0, joints: Signals({}), estimate: ["elbow"])"#,
        "`estimate[0]`",
    ),
    bad_scenario("this is not a scenario", "1:"),
    // Robot files.
    bad_robot("radius: 0.7", "radius: -0.7", "markers[0].radius"),
    bad_robot("length: 3.2", "length: 1e308", "length"),
    bad_robot(
        "limits: (-1.5707963267948966, 1.5707963267948966), effort: 1000.0, velocity: 5.0),\n        (name: \"joint3\"",
        "limits: (1.0, -1.0), effort: 1000.0, velocity: 5.0),\n        (name: \"joint3\"",
        "limits",
    ),
    bad_robot("axis: (0.0, 0.0, 1.0)", "axis: (0.0, 0.0, 2.0)", "axis"),
    bad_robot("frame: \"link0\"", "frame: \"link9\"", "link9"),
    bad_robot(
        "mass: 5.0",
        "mass: 5.0, colour2: (1.0, 1.0, 1.0)",
        "colour2",
    ),
    // The command line.
    bad(
        &["run", "no-such-scenario"],
        "no scenario `no-such-scenario`",
    ),
    bad(&["run", "vision1", "--duration", "-3"], "--duration"),
    bad(&["run", "vision1", "--duration", "nan"], "--duration"),
    bad(&["run", "vision1", "--duration", "1e308"], "--duration"),
    bad(&["run", "vision1", "--save-frames", "0"], "--save-frames"),
    bad(
        &["run", "vision1", "--robot", "/no/such/robot.ron"],
        "/no/such/robot.ron",
    ),
    bad(&["run", "ik-follow", "--no-capture"], "--no-capture"),
    bad(&["run", "vision1", "--speed", "2"], "--speed"),
    bad(&["fk", "1", "2", "3"], "has 4 joints"),
    bad(&["fk", "1e308", "0", "0", "0", "--json"], "at most"),
    bad(&["fk", "nan", "0", "0", "0", "--json"], "finite"),
    bad(&["ik", "1", "2"], "3 values"),
    bad(&["ik", "nan", "0", "0", "--json"], "finite"),
    bad(&["ik", "1e308", "1e308", "1e308", "--json"], "at most"),
    bad(&["ik", "1", "2", "3", "--freeze", "j9"], "no such joint"),
    bad(&["sweep", "--count", "0"], "--count"),
    bad(&["sweep", "--count", "2", "--shard", "2/2"], "shard"),
    bad(&["sweep", "--count", "2", "--duration", "0"], "--duration"),
    bad(
        &["sweep-merge", "/no/such/sweep", "--out", "{out}"],
        "/no/such/sweep",
    ),
    bad(&["view", "no-such-scenario"], "no-such-scenario"),
];

#[test]
fn bad_input_fails_clearly_without_panic() {
    assert!(BAD_INPUTS.len() >= 25);
    let dir = temp_dir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let default_robot = armsight::robot::description::DEFAULT_ROBOT_RON;
    for (n, case) in BAD_INPUTS.iter().enumerate() {
        let scenario = dir.join(format!("scenario{n}.ron"));
        let robot = dir.join(format!("robot{n}.ron"));
        if let Some(text) = case.scenario_text {
            std::fs::write(&scenario, text).unwrap();
        }
        if let Some((from, to)) = case.robot_text {
            assert!(
                default_robot.contains(from),
                "case {n}: `{from}` not in the robot file"
            );
            std::fs::write(&robot, default_robot.replacen(from, to, 1)).unwrap();
        }
        let out = dir.join(format!("out{n}"));
        let args: Vec<String> = case
            .args
            .iter()
            .map(|a| {
                a.replace("{scenario}", scenario.to_str().unwrap())
                    .replace("{robot}", robot.to_str().unwrap())
                    .replace("{out}", out.to_str().unwrap())
            })
            .collect();
        let mut args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out_str = out.to_str().unwrap().to_string();
        if args[0] == "run" {
            args.extend(["--out", out_str.as_str()]);
        }
        // No display: `view` must fail on the scenario, not open a window.
        let o = Command::new(env!("CARGO_BIN_EXE_armsight"))
            .args(&args)
            .env("DISPLAY", ":0")
            .output()
            .expect("the binary runs");
        let stderr = String::from_utf8_lossy(&o.stderr);
        let stdout = String::from_utf8_lossy(&o.stdout);
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        assert!(!o.status.success(), "case {n} {args:?} should fail");
        assert_eq!(lines.len(), 1, "case {n} {args:?}: not one line: {stderr}");
        assert!(
            lines[0].contains(case.says),
            "case {n} {args:?}: `{}` not in: {stderr}",
            case.says
        );
        assert!(
            !stderr.contains("panicked"),
            "case {n} {args:?} panicked: {stderr}"
        );
        assert!(
            !stdout.contains("null") && !stdout.contains("NaN"),
            "case {n} {args:?}: {stdout}"
        );
        // A refused run leaves no (empty) output folder behind.
        assert!(!out.exists(), "case {n} {args:?} left {}", out.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn window_without_display_says_so() {
    let o = Command::new(env!("CARGO_BIN_EXE_armsight"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("no display"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn no_graphics_adapter_is_one_clear_line() {
    let out = temp_dir("noadapter");
    let o = Command::new(env!("CARGO_BIN_EXE_armsight"))
        .args([
            "run",
            "vision1",
            "--duration",
            "0.1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .env("WGPU_BACKEND", "vulkan")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("no graphics adapter"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn fk_and_ik_at_the_command_line() {
    // Seed report 001's first table row, q = (1, 0, 1, 1): its FK column is (4.610, -0.160, 6.546).
    let o = armsight(&["fk", "1", "0", "1", "1", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ee: Vec<f64> = serde_json::from_value(v["end_effector"].clone()).unwrap();
    for (a, b) in ee.iter().zip([4.610, -0.160, 6.546]) {
        assert!((a - b).abs() < 1e-3, "{ee:?}");
    }
    assert_eq!(v["markers"]["green"], serde_json::json!([0.0, 0.0, 0.35]));

    // And back: IK with joint2 frozen recovers a pose that reaches the same point.
    let o = armsight(&[
        "ik",
        "4.610058",
        "-0.160084",
        "6.546362",
        "--freeze",
        "j2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["converged"], true);
    assert!(v["residual_m"].as_f64().unwrap() < 1e-6);
    assert_eq!(v["q"][1], 0.0);

    // Out of reach: the closest pose, not converged, no NaN.
    let o = armsight(&["ik", "30", "0", "4", "--freeze", "joint2", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["converged"], false);
    assert!((v["residual_m"].as_f64().unwrap() - 24.0).abs() < 1e-6);

    assert_eq!(v["reachable"], false);

    // At the edge of the workspace, joint3 at its limit: ik-follow's target at 63 s given in the
    // world frame (as timeseries.csv writes it) is level with joint2, and reached; in the frame
    // of joint1 the same numbers are 0.5 m lower, out of reach by exactly 0.5 m.
    let o = armsight(&[
        "ik", "-2.673", "4.5", "4.5", "--world", "--freeze", "j2", "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["reachable"], true, "{v}");
    assert!((v["q"][2].as_f64().unwrap().abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    let o = armsight(&["ik", "-2.673", "4.5", "3.5", "--freeze", "j2", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["reachable"], false, "{v}");
    assert!(
        (v["residual_m"].as_f64().unwrap() - 0.5).abs() < 1e-6,
        "{v}"
    );
    let o = armsight(&["fk", "0", "0", "0", "0", "--world", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["end_effector"], serde_json::json!([0.0, 0.0, 10.5]));

    fails_with(&["fk", "1", "2", "3"], "has 4 joints");
    fails_with(&["ik", "1", "2", "3", "--freeze", "j9"], "no such joint");
    fails_with(&["ik", "1e308", "1e308", "1e308", "--json"], "at most");
}
