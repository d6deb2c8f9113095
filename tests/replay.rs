//! `armsight replay` on a recording of a short run, under Xvfb: at an instant it shows what the
//! run's CSV says at that instant; bad files get one line.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_armsight");

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("armsight-replay-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Records `ik-follow` for 3 s; returns the folder (with `run.mcap` and `out/timeseries.csv`).
fn recorded() -> PathBuf {
    let dir = temp("run");
    let mcap = dir.join("run.mcap");
    let out = dir.join("out");
    let status = Command::new(BIN)
        .args(["run", "ik-follow", "--duration", "3", "--quiet", "--out"])
        .arg(&out)
        .arg("--mcap")
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(status.status.success(), "{status:?}");
    dir
}

/// Opens the replay at `at` for a few seconds with a screenshot; returns its stdout and the shot.
fn replay_at(mcap: &Path, at: &str, shot: &Path) -> (String, image::RgbaImage) {
    let args = [
        "replay",
        mcap.to_str().unwrap(),
        "--at",
        at,
        "--exit-after",
        "5",
        "--screenshot",
        shot.to_str().unwrap(),
        "--out",
        shot.parent().unwrap().to_str().unwrap(),
    ];
    let stdout = common::on_display(&args);
    (stdout, image::open(shot).unwrap().to_rgba8())
}

/// The CSV's row at `time`: its true joint angles.
fn csv_truth(csv: &Path, time: f64) -> Vec<f64> {
    let mut reader = csv::Reader::from_path(csv).unwrap();
    let headers = reader.headers().unwrap().clone();
    let columns: Vec<usize> = (1..=4)
        .map(|j| {
            headers
                .iter()
                .position(|h| h == format!("joint{j}_true"))
                .unwrap()
        })
        .collect();
    for record in reader.records() {
        let record = record.unwrap();
        if (record[0].parse::<f64>().unwrap() - time).abs() < 1e-6 {
            return columns
                .iter()
                .map(|&c| record[c].parse().unwrap())
                .collect();
        }
    }
    panic!("no row at {time}");
}

/// The instant and true angles the replay says it showed.
fn shown(stdout: &str) -> (f64, Vec<f64>) {
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("replay: t = "))
        .unwrap_or_else(|| panic!("no replay line in {stdout}"));
    let time = line.split(' ').next().unwrap().parse().unwrap();
    let truth = line
        .split("truth ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    (time, truth)
}

#[test]
fn replay_shows_at_an_instant_what_the_csv_says_there() {
    let dir = recorded();
    let mcap = dir.join("run.mcap");
    let csv = dir.join("out/timeseries.csv");
    let (stdout, late) = replay_at(&mcap, "2.5", &dir.join("late.png"));
    let (time, truth) = shown(&stdout);
    assert!((time - 2.5).abs() < 1e-6, "{stdout}");
    let want = csv_truth(&csv, 2.5);
    for (got, want) in truth.iter().zip(&want) {
        assert!((got - want).abs() < 1e-6, "shown {truth:?}, CSV {want:?}");
    }
    // The window: the panels' dark frames, the markers in the 3D view and the camera panes.
    let (w, h) = late.dimensions();
    let dark = (h / 4..h * 3 / 4).filter(|&y| common::is_dark(&late, 5, y));
    assert!(dark.count() as u32 > h / 4);
    for (name, rgb) in common::MARKER_COLOURS {
        assert!(common::pixels_near(&late, rgb) > 20, "{name} not on screen");
    }
    // Another instant shows the arm elsewhere: the 3D view (the middle of the window) differs.
    let (stdout, early) = replay_at(&mcap, "0.5", &dir.join("early.png"));
    assert!((shown(&stdout).0 - 0.5).abs() < 1e-6, "{stdout}");
    let differing = (h / 8..h * 5 / 8)
        .flat_map(|y| (w * 3 / 10..w * 7 / 10).map(move |x| (x, y)))
        .filter(|&(x, y)| early.get_pixel(x, y) != late.get_pixel(x, y))
        .count();
    assert!(
        differing > 2000,
        "{differing} pixels differ between 0.5 s and 2.5 s"
    );
    // Cut short (as by a kill), it replays up to where it ends: the span `--at` is checked
    // against ends early.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let output = Command::new(BIN)
        .args(["replay", cut.to_str().unwrap(), "--at", "99"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    let end: f64 = stderr
        .split(" s to ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{stderr}"));
    assert!(end > 0.5 && end < 2.9, "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_files_get_one_line() {
    let dir = temp("bad");
    let not_mcap = dir.join("not.mcap");
    std::fs::write(&not_mcap, "hello").unwrap();
    let foreign = dir.join("foreign.mcap");
    // An MCAP file of another program: a header and nothing of ours.
    let mut writer = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&foreign).unwrap(),
    ))
    .unwrap();
    writer.finish().unwrap();
    drop(writer);
    for (file, message) in [
        (dir.join("missing.mcap"), "No such file"),
        (not_mcap, "not an MCAP file"),
        (foreign, "not an armsight recording"),
    ] {
        let output = Command::new(BIN).arg("replay").arg(&file).output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success());
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.contains(message), "{stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
