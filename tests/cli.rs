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

#[test]
fn bad_input_fails_clearly_without_panic() {
    let out = temp_dir("bad");
    let out = out.to_str().unwrap();
    fails_with(
        &["run", "no-such-scenario", "--out", out],
        "no scenario `no-such-scenario`",
    );
    fails_with(
        &["run", "vision1", "--duration", "-3", "--out", out],
        "--duration",
    );

    let dir = temp_dir("files");
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("typo.ron");
    std::fs::write(
        &scenario,
        "(name: \"typo\", duration: 1.0, joints: Signals({}), lightin_ramp: false)",
    )
    .unwrap();
    fails_with(
        &["run", scenario.to_str().unwrap(), "--out", out],
        "lightin_ramp",
    );

    let robot = dir.join("robot.ron");
    let text =
        armsight::robot::description::DEFAULT_ROBOT_RON.replace("radius: 0.7", "radius: -0.7");
    std::fs::write(&robot, text).unwrap();
    fails_with(
        &[
            "run",
            "vision1",
            "--robot",
            robot.to_str().unwrap(),
            "--out",
            out,
        ],
        "markers[0].radius",
    );
    fails_with(
        &[
            "run",
            "vision1",
            "--robot",
            "/no/such/robot.ron",
            "--out",
            out,
        ],
        "/no/such/robot.ron",
    );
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

    fails_with(&["fk", "1", "2", "3"], "has 4 joints");
    fails_with(&["ik", "1", "2", "3", "--freeze", "j9"], "no such joint");
}
