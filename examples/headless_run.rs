//! A scenario run from code: ten sim seconds of `vision1`, headless, then its summary read back.
//!
//! ```sh
//! cargo run --release --example headless_run
//! ```
//!
//! `headless::run` does what `armsight run` does: it renders both cameras, runs every stage, and
//! writes `timeseries.csv`, `summary.json`, `summary.md` and `plots/` into the folder.

use armsight::headless::{RunOptions, run};

fn main() -> Result<(), Box<dyn std::error::Error>> {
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
