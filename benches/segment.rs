//! Segmentation speed on real rendered 800 x 800 frames: all five colours (four markers and the
//! orange target) in one pass, one thread.

use armsight::robot::RobotDescription;
use armsight::scenario::TARGET_COLOUR;
use armsight::vision::segment::marker_palette;
use armsight::vision::{PaletteColour, SegmentOptions, Segmenter};
use criterion::{Criterion, Throughput, criterion_main};
use std::hint::black_box;

fn frame(name: &str) -> (Vec<u8>, u32, u32) {
    let path = format!("{}/benches/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let image = image::open(&path).expect("fixture frame").to_rgba8();
    let (w, h) = image.dimensions();
    (image.into_raw(), w, h)
}

fn segment(c: &mut Criterion) {
    let robot = RobotDescription::default_robot();
    let mut palette = marker_palette(&robot);
    palette.push(PaletteColour {
        name: "target".into(),
        rgb: TARGET_COLOUR.to_array(),
    });
    let segmenter = Segmenter::new(&palette, SegmentOptions::default());
    let mut group = c.benchmark_group("segment");
    for name in [
        "camera1_vision1_frame200.png",
        "camera2_vision1_frame200.png",
    ] {
        let (rgba, w, h) = frame(name);
        let blobs = segmenter.segment(&rgba, w, h).unwrap();
        assert!(
            blobs[..4].iter().all(|b| b.area > 0),
            "every marker is in the fixture"
        );
        group.throughput(Throughput::Elements(1));
        group.bench_function(format!("{w}x{h}_five_colours_{}", &name[..7]), |b| {
            b.iter(|| segmenter.segment(black_box(&rgba), w, h).unwrap())
        });
        // What the Segment stage does per frame: the pass, then every colour's regions and rims
        // inside its bounds.
        group.bench_function(format!("{w}x{h}_with_regions_{}", &name[..7]), |b| {
            b.iter(|| {
                let blobs = segmenter.segment(black_box(&rgba), w, h).unwrap();
                blobs
                    .iter()
                    .enumerate()
                    .map(|(k, blob)| segmenter.regions(&rgba, w, h, k, blob).unwrap().len())
                    .sum::<usize>()
            })
        });
    }
    // The same frame with noise added (uniform, +-6 per channel, as a camera's sensor would give;
    // the assignment's cameras have none): no two neighbouring pixels are equal any more, so every pixel
    // goes through the colour table, the case the one-colour runs cannot speed up.
    let (mut rgba, w, h) = frame("camera1_vision1_frame200.png");
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for (i, c) in rgba.iter_mut().enumerate() {
        if i % 4 == 3 {
            continue;
        }
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        *c = (*c as i32 + (state % 13) as i32 - 6).clamp(0, 255) as u8;
    }
    group.bench_function(format!("{w}x{h}_five_colours_camera1_noisy"), |b| {
        b.iter(|| segmenter.segment(black_box(&rgba), w, h).unwrap())
    });
    group.finish();
}

/// Criterion's group, in a module of its own: its macro writes an undocumented public function.
mod group {
    criterion::criterion_group!(benches, super::segment);
}
criterion_main!(group::benches);
