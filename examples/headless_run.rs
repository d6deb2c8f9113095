//! A scenario from code: five sim seconds of `vision1` stepped frame pair by frame pair with the
//! stepping API (what `armsight run` and the Python package wrap), then the same scenario run to
//! its reports as `armsight run` runs it, and its summary read back.
//!
//! ```sh
//! cargo run --release --example headless_run
//! ```

use armsight::headless::{RunOptions, SimOptions, Stepper, run};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Step by step: the newest pair's estimate against the truth recorded at its instant.
    let mut sim = Stepper::new(&SimOptions::new("vision1"))?;
    let mut worst = 0.0_f64;
    while sim.time() < 5.0 {
        sim.step_frame()?;
        let (time, estimate) = sim.estimate().expect("a pair was just estimated");
        let truth = &sim
            .row_at(time)
            .expect("the row of the pair's instant")
            .truth;
        // vision1 estimates joints 2 - 4; joint1 is held at 0.
        for (q, t) in estimate.q.iter().zip(truth).skip(1) {
            worst = worst.max((q - t).abs());
        }
    }
    println!(
        "stepped: {} frame pairs in {:.1} sim s, worst joint error {worst:.4} rad",
        sim.frames_processed(),
        sim.time()
    );

    // To the end, with the reports: what `armsight run vision1 --duration 10` does.
    let out = std::env::temp_dir().join("armsight-headless-run");
    let summary = run(&RunOptions {
        scenario: "vision1".into(),
        duration: Some(10.0),
        out: out.clone(),
        robot: None,
        progress: false,
        verbose: false,
        capture: true,
        save_frames: None,
        recording: None,
    })?;
    println!(
        "{}: {:.1} sim s in {:.1} wall s, {} frame pairs",
        summary.scenario, summary.sim_s, summary.wall_s, summary.captured_frames
    );
    for (joint, e) in &summary.joints {
        println!(
            "{joint}: vision's mean error {:.4} rad, worst {:.4} rad over {} frames",
            e.mean_abs_err, e.max_abs_err, e.frames
        );
    }
    // The same figures, as other tools read them.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
    println!(
        "summary.json: j2 mean error {} rad; files in {}",
        json["joints"]["j2"]["mean_abs_err"],
        out.display()
    );
    Ok(())
}
