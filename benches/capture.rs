//! Capture throughput: camera frame pairs per wall second, headless, at 800 x 800 and 640 x 480,
//! with the time split into the request-to-arrival wait (render, copy to the readback buffer, map)
//! and the CPU copy that strips row padding. Run with `cargo bench --bench capture`.
//!
//! Options (after `--`): `--pairs N` pairs to time per size (default 150).

use std::path::Path;
use std::time::Instant;

use armsight::headless::{
    capture_only_app, drain_frames, rendering_app, step, take_current_frames,
};
use armsight::robot::RobotDescription;
use armsight::scenario::Scenario;
use armsight::sim::capture::CaptureQueue;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let pairs: u64 = args
        .iter()
        .position(|a| a == "--pairs")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(150);
    let robot = RobotDescription::default_robot();
    println!(
        "| size | pipeline | pairs | pairs/s | ms/pair | request-to-arrival ms/frame | copy ms/frame |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (w, h, perceive) in [(800u32, 800u32, false), (640, 480, false), (800, 800, true)] {
        let text = armsight::scenario::BUILT_IN
            .iter()
            .find(|(n, _)| *n == "vision1")
            .expect("built in")
            .1;
        let mut scenario = Scenario::parse(text, Path::new("vision1.ron"), &robot).expect("valid");
        scenario.capture_width = w;
        scenario.capture_height = h;
        let steps_per_pair = scenario.steps_per_capture();
        let mut app = if perceive {
            rendering_app(robot.clone(), scenario)
        } else {
            capture_only_app(robot.clone(), scenario)
        };
        // Warm up: pipelines, buffers, the first frames.
        for _ in 0..10 * steps_per_pair {
            step(&mut app);
            take_current_frames(&mut app);
        }
        let before = app.world().resource::<CaptureQueue>().timings;
        let done_before = app.world().resource::<CaptureQueue>().pairs_completed;
        let started = Instant::now();
        for _ in 0..pairs * steps_per_pair {
            step(&mut app);
            take_current_frames(&mut app);
        }
        drain_frames(&mut app, 100);
        let wall = started.elapsed().as_secs_f64();
        let queue = app.world().resource::<CaptureQueue>();
        let done = queue.pairs_completed - done_before;
        let t = queue.timings;
        let frames = (t.frames - before.frames).max(1) as f64;
        println!(
            "| {w} x {h} | {} | {done} | {:.1} | {:.1} | {:.1} | {:.2} |",
            if perceive {
                "capture + segment + estimate"
            } else {
                "capture"
            },
            done as f64 / wall,
            wall * 1e3 / done as f64,
            (t.request_to_arrival_s - before.request_to_arrival_s) * 1e3 / frames,
            (t.copy_s - before.copy_s) * 1e3 / frames,
        );
    }
}
