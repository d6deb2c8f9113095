//! Hostile frames through segmentation, joint estimation and the target locator: noise, one colour
//! everywhere, stripes, colours a hair off each marker's, tiny and huge blobs, all black, all
//! white, frames that look like renders, and buffers of the wrong size. Counts panics, non-finite
//! figures and estimates outside the joint limits; ends with one line and a non-zero exit if any.
//!
//! ```sh
//! cargo run --release --example fuzz -- --frames 100000 [--seed 1]
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind};

use armsight::estimate::target::{MarkerScene, TargetLocator};
use armsight::estimate::track::TargetTrack;
use armsight::estimate::{EstimatorConfig, JointEstimator};
use armsight::rng::Xorshift;
use armsight::robot::RobotDescription;
use armsight::scenario::TARGET_COLOUR;
use armsight::sim::perception::PRIOR_WEIGHT;
use armsight::vision::segment::marker_palette;
use armsight::vision::{CameraSpec, PaletteColour, Region, SegmentOptions, Segmenter};

/// The frame kinds, one after the other.
const KINDS: usize = 10;
const SIZE: u32 = 800;

/// The sRGB byte of a linear colour channel.
fn srgb(linear: f64) -> u8 {
    let c = linear.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}

/// One generated frame: (RGBA bytes, width, height); the buffer may not fit the size (kind 8).
fn frame(kind: usize, rng: &mut Xorshift, colours: &[[u8; 3]]) -> (Vec<u8>, u32, u32) {
    // Noise at smaller sizes too (16 to 400 px a side): every pixel is its own region there, and
    // a full frame of it costs 0.2 s.
    let (w, h) = match kind {
        0 => (16 + rng.index(385) as u32, 16 + rng.index(385) as u32),
        _ => (SIZE, SIZE),
    };
    let n = (w * h) as usize;
    let mut rgba = vec![255u8; n * 4];
    let put = |rgba: &mut [u8], i: usize, c: [u8; 3]| rgba[i * 4..i * 4 + 3].copy_from_slice(&c);
    let pick = |rng: &mut Xorshift| colours[rng.index(colours.len())];
    match kind {
        // Noise.
        0 => {
            for b in rgba.iter_mut() {
                *b = (rng.next_u64() & 0xff) as u8;
            }
        }
        // One colour everywhere: a marker's, or any.
        1 => {
            let c = if rng.uniform() < 0.5 {
                pick(rng)
            } else {
                [0, 1, 2].map(|_| (rng.next_u64() & 0xff) as u8)
            };
            (0..n).for_each(|i| put(&mut rgba, i, c));
        }
        // Stripes of marker colours and others, any width, either way.
        2 => {
            let vertical = rng.uniform() < 0.5;
            let mut c = pick(rng);
            let mut left = 0;
            for k in 0..(if vertical { w } else { h }) {
                if left == 0 {
                    c = if rng.uniform() < 0.7 {
                        pick(rng)
                    } else {
                        [20, 20, 20]
                    };
                    left = 1 + rng.index(40);
                }
                left -= 1;
                for j in 0..(if vertical { h } else { w }) {
                    let (x, y) = if vertical { (k, j) } else { (j, k) };
                    put(&mut rgba, (y * w + x) as usize, c);
                }
            }
        }
        // Colours a hair off each marker's, in discs.
        3 => {
            for _ in 0..12 {
                let mut c = pick(rng);
                for ch in &mut c {
                    *ch = (*ch as i32 + rng.index(7) as i32 - 3).clamp(0, 255) as u8;
                }
                disc(&mut rgba, w, h, rng, c, 5.0, 60.0);
            }
        }
        // Tiny blobs.
        4 => {
            for _ in 0..400 {
                let c = pick(rng);
                let i = rng.index(n);
                put(&mut rgba, i, c);
            }
        }
        // Huge blobs, overlapping.
        5 => {
            for _ in 0..3 {
                let c = pick(rng);
                disc(&mut rgba, w, h, rng, c, 200.0, 700.0);
            }
        }
        // All black (alpha kept), all white.
        6 => (0..n).for_each(|i| put(&mut rgba, i, [0, 0, 0])),
        7 => {}
        // A buffer of the wrong size for its width and height, or a size of zero.
        8 => {
            let len = match rng.index(4) {
                0 => n * 4 - 4,
                1 => n * 4 + 17,
                2 => 0,
                _ => 3,
            };
            rgba.resize(len, 128);
            return match rng.index(3) {
                0 => (rgba, 0, h),
                _ => (rgba, w, h),
            };
        }
        // Like a render: sky, ground, discs of every marker colour and the target's where
        // anything might put them, a little noise.
        _ => {
            for y in 0..h {
                for x in 0..w {
                    let c = if y < h / 3 {
                        [158, 184, 217]
                    } else {
                        [149, 149, 149]
                    };
                    put(&mut rgba, (y * w + x) as usize, c);
                }
            }
            for c in colours {
                if rng.uniform() < 0.8 {
                    disc(&mut rgba, w, h, rng, *c, 3.0, 30.0);
                }
            }
            if rng.uniform() < 0.5 {
                for b in rgba.iter_mut() {
                    *b = (*b as i32 + rng.index(9) as i32 - 4).clamp(0, 255) as u8;
                }
            }
        }
    }
    (rgba, w, h)
}

/// A disc of colour `c` at a random place, of radius between `lo` and `hi` px.
fn disc(rgba: &mut [u8], w: u32, h: u32, rng: &mut Xorshift, c: [u8; 3], lo: f64, hi: f64) {
    let (cx, cy, r) = (
        rng.range(0.0, w as f64),
        rng.range(0.0, h as f64),
        rng.range(lo, hi),
    );
    let (x0, x1) = ((cx - r).max(0.0) as u32, ((cx + r) as u32).min(w - 1));
    let (y0, y1) = ((cy - r).max(0.0) as u32, ((cy + r) as u32).min(h - 1));
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
            if dx * dx + dy * dy <= r * r {
                let i = ((y * w + x) * 4) as usize;
                rgba[i..i + 3].copy_from_slice(&c);
            }
        }
    }
}

fn main() {
    let mut frames = 10_000usize;
    let mut seed = 1u64;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let value = args.next().and_then(|v| v.parse::<u64>().ok());
        match (a.as_str(), value) {
            ("--frames", Some(v)) => frames = v as usize,
            ("--seed", Some(v)) => seed = v,
            _ => {
                eprintln!("fuzz: usage: fuzz [--frames N] [--seed S]");
                std::process::exit(2);
            }
        }
    }
    let robot = RobotDescription::default_robot();
    let cameras: Vec<_> = CameraSpec::spec_pair(SIZE, SIZE)
        .iter()
        .map(CameraSpec::calibration)
        .collect();
    let mut palette = marker_palette(&robot);
    palette.push(PaletteColour {
        name: "target".into(),
        rgb: TARGET_COLOUR.to_array(),
    });
    let colours: Vec<[u8; 3]> = palette.iter().map(|p| p.rgb.map(srgb)).collect();
    let target_colour = palette.len() - 1;
    let segmenter = Segmenter::new(&palette, SegmentOptions::default());
    let limits: Vec<(f64, f64)> = robot.joints.iter().map(|j| j.limits).collect();
    let n = robot.joints.len();
    let config = EstimatorConfig {
        estimated: vec![true; n],
        held: vec![0.0; n],
        prior_weight: PRIOR_WEIGHT,
    };
    let mut estimator = JointEstimator::new(&robot, cameras.clone(), config);
    let locator = TargetLocator::new(cameras, 0.25);
    let mut track = TargetTrack::default();
    let mut rng = Xorshift::new(seed);
    // Panics are counted, not printed each time.
    if std::env::var_os("FUZZ_SHOW_PANICS").is_none() {
        std::panic::set_hook(Box::new(|_| {}));
    }
    let (mut panics, mut non_finite, mut outside, mut refused) = (0u64, 0u64, 0u64, 0u64);
    let mut done = 0usize;
    let mut pair = 0usize;
    while done < frames {
        let frames_now: Vec<_> = (0..2)
            .map(|c| frame((pair * 2 + c) % KINDS, &mut rng, &colours))
            .collect();
        done += 2;
        let time = pair as f64 / 30.0;
        pair += 1;
        let result = catch_unwind(AssertUnwindSafe(|| {
            let mut blobs = Vec::new();
            let mut regions = Vec::new();
            for (rgba, w, h) in &frames_now {
                let Ok(b) = segmenter.segment(rgba, *w, *h) else {
                    return None;
                };
                let r: Result<Vec<Vec<Region>>, _> = b
                    .iter()
                    .enumerate()
                    .map(|(colour, blob)| segmenter.regions(rgba, *w, *h, colour, blob))
                    .collect();
                regions.push(r.ok()?);
                blobs.push(b);
            }
            let estimate = estimator.estimate(&blobs, &regions);
            let target_regions: Vec<Vec<Region>> = regions
                .iter()
                .map(|camera| camera.get(target_colour).cloned().unwrap_or_default())
                .collect();
            let markers = MarkerScene::of(&estimator, &estimate);
            let seen = locator.locate(&target_regions, &track, time, &markers);
            track.observe_sighting(time, seen.position, seen.measurement);
            Some((estimate, seen, track.predict(time + 0.1)))
        }));
        match result {
            Err(_) => panics += 1,
            Ok(None) => refused += 1,
            Ok(Some((estimate, seen, predicted))) => {
                let finite = estimate.q.iter().all(|q| q.is_finite())
                    && estimate.sigma.iter().flatten().all(|s| s.is_finite())
                    && estimate.residual_px.is_finite()
                    && seen
                        .position
                        .is_none_or(|p| p.coords.iter().all(|c| c.is_finite()))
                    && seen.measurement.is_none_or(|m| {
                        m.centre.coords.iter().all(|c| c.is_finite())
                            && m.information.iter().all(|c| c.is_finite())
                    })
                    && predicted.is_none_or(|p| p.coords.iter().all(|c| c.is_finite()));
                non_finite += u64::from(!finite);
                let within = estimate
                    .q
                    .iter()
                    .zip(&limits)
                    .all(|(q, (lo, hi))| *q >= lo - 1e-9 && *q <= hi + 1e-9);
                outside += u64::from(!within);
            }
        }
    }
    eprintln!("fuzz: {refused} frame pairs refused as malformed (an error, as they should be)");
    println!(
        "fuzz: {done} frames, {panics} panics, {non_finite} non-finite, {outside} out of limits"
    );
    if panics + non_finite + outside > 0 {
        std::process::exit(1);
    }
}
