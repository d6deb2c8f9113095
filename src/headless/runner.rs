//! `armsight run`: a scenario stepped headless to its end, its rows streamed into
//! `timeseries.csv` as they settle, then the summary and the plots.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use bevy::prelude::*;

use super::app::{load_robot, save_frame};
use super::error::RunError;
use super::stepper::{SimOptions, Stepper};
use crate::recording::RecordingOptions;
use crate::report::csv::TimeseriesWriter;
use crate::report::record::SettledRows;
use crate::report::{ReportError, RunData, RunFacts, Summary, Timing};
use crate::scenario::{MAX_DURATION_S, Scenario};
use crate::sim::capture::{CaptureQueue, CpuFrame};
use crate::sim::model::{ActiveScenario, RobotModel};
use crate::sim::perception::estimator_config;
use crate::sim::record::RunRecord;
use crate::sim::timing::{StageTimes, UpdateTimes};

/// What to run and where to write it.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// A built-in scenario name or a scenario file path.
    pub scenario: String,
    /// Sim seconds to run instead of the scenario's duration.
    pub duration: Option<f64>,
    /// Output folder (created if missing).
    pub out: PathBuf,
    /// A robot description file instead of the built-in `ivr2021`.
    pub robot: Option<PathBuf>,
    /// Whether to show progress: a bar on a terminal, a line per tenth of the run otherwise.
    pub progress: bool,
    /// Whether to show Bevy's whole log (its info lines too), not just the warnings that matter.
    pub verbose: bool,
    /// Whether to render the cameras (off: physics only, no frames).
    pub capture: bool,
    /// Write every N-th frame pair as PNG into `out/frames/`.
    pub save_frames: Option<u64>,
    /// Record the run (an MCAP file, a live server), if asked.
    pub recording: Option<RecordingOptions>,
}

/// Set when SIGINT or SIGTERM arrives (see [`stop_on_signals`]): the run in progress ends at its
/// next step, its reports written over what ran and marked interrupted.
pub static STOP: std::sync::LazyLock<Arc<AtomicBool>> =
    std::sync::LazyLock::new(|| Arc::new(AtomicBool::new(false)));

/// Makes SIGINT and SIGTERM end headless runs cleanly ([`STOP`]); a second one ends the process
/// at once, with status 130.
pub fn stop_on_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 130, Arc::clone(&STOP))?;
        signal_hook::flag::register(signal, Arc::clone(&STOP))?;
    }
    Ok(())
}

/// Where the wall time of a headless run with the cameras went, per frame pair (see [`Timing`]).
fn timing(world: &World, wall_s: f64) -> Timing {
    let stages = world
        .get_resource::<StageTimes>()
        .cloned()
        .unwrap_or_default();
    let updates = world
        .get_resource::<UpdateTimes>()
        .copied()
        .unwrap_or_default();
    let queue = world.get_resource::<CaptureQueue>();
    let pairs = queue.map_or(0, |q| q.pairs_completed);
    let per_pair = |s: f64| s * 1e3 / pairs.max(1) as f64;
    let (main_n, main_s) = updates.main_only;
    let (full_n, full_s) = updates.full;
    let main_average = if main_n > 0 {
        main_s / main_n as f64
    } else {
        0.0
    };
    let main_world = main_s + full_n as f64 * main_average;
    let frames = queue.map_or(0, |q| q.timings.frames).max(1) as f64;
    Timing {
        frame_pairs: pairs,
        wall: per_pair(wall_s),
        drive: per_pair(stages.of("drive")),
        physics: per_pair(stages.of("physics")),
        capture: per_pair(stages.of("capture")),
        segment: per_pair(stages.of("segment") - stages.regions),
        regions: per_pair(stages.regions),
        estimate: per_pair(stages.of("estimate")),
        control: per_pair(stages.of("control")),
        record: per_pair(stages.of("record")),
        main_world_rest: per_pair((main_world - stages.total()).max(0.0)),
        render_world: per_pair((full_s - full_n as f64 * main_average).max(0.0)),
        waiting: per_pair(updates.waiting),
        request_to_arrival: queue.map_or(0.0, |q| q.timings.request_to_arrival_s) * 1e3 / frames,
        copy: queue.map_or(0.0, |q| q.timings.copy_s) * 1e3 / frames,
    }
}

/// Settled rows kept in memory before they move to the spill file (see [`Spill`]).
const SPILL_BYTES: usize = 1 << 20;

/// Where a run's settled rows go, a chunk at a time, so that a long run's memory stays flat:
/// `.record.spill` in the output folder, read back for the reports and removed.
struct Spill {
    path: PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl Spill {
    fn new(out: &Path) -> Self {
        Self {
            path: out.join(".record.spill"),
            file: None,
        }
    }

    fn error(&self, source: std::io::Error) -> ReportError {
        ReportError::Io {
            file: self.path.clone(),
            source,
        }
    }

    /// Appends a chunk of rows.
    fn write(&mut self, rows: &SettledRows) -> Result<(), ReportError> {
        if self.file.is_none() {
            let file = std::fs::File::create(&self.path).map_err(|e| self.error(e))?;
            self.file = Some(std::io::BufWriter::new(file));
        }
        let written = rows.write_to(self.file.as_mut().expect("just made"));
        written.map_err(|e| self.error(e))
    }

    /// Every row written, in order; removes the file.
    fn read_back(mut self) -> Result<SettledRows, ReportError> {
        let mut rows = SettledRows::default();
        let Some(file) = self.file.take() else {
            return Ok(rows);
        };
        // The file goes whether or not it reads back whole.
        let read = (|| {
            file.into_inner().map_err(|e| self.error(e.into_error()))?;
            let file = std::fs::File::open(&self.path).map_err(|e| self.error(e))?;
            let mut input = std::io::BufReader::new(file);
            while let Some(chunk) = SettledRows::read_from(&mut input).map_err(|e| self.error(e))? {
                rows.append(chunk);
            }
            Ok(())
        })();
        let removed = std::fs::remove_file(&self.path).map_err(|e| self.error(e));
        read.and(removed).map(|()| rows)
    }
}

impl Drop for Spill {
    /// A run that ends in an error before its reports leaves no spill file behind.
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Runs a scenario headless and writes `timeseries.csv` and `summary.json` into `options.out`.
pub fn run(options: &RunOptions) -> Result<Summary, RunError> {
    let robot = load_robot(options.robot.as_deref())?;
    let scenario = Scenario::resolve(&options.scenario, &robot)?;
    let duration = options.duration.unwrap_or(scenario.duration);
    if !(duration.is_finite() && duration > 0.0 && duration <= MAX_DURATION_S) {
        return Err(RunError::Duration(duration));
    }
    if options.save_frames == Some(0) {
        return Err(RunError::SaveEvery);
    }
    let steps = scenario.steps_for(duration);
    let has_target = scenario.target.is_some();

    let started = Instant::now();
    // The stepper refuses what cannot run before anything is written.
    let mut sim = Stepper::with(
        robot.clone(),
        scenario,
        &SimOptions {
            scenario: options.scenario.clone(),
            robot: options.robot.clone(),
            capture: options.capture,
            verbose: options.verbose,
            keep_rows: None,
        },
    )?;
    if let Some(recording) = &options.recording {
        sim.record(recording)?;
        if let Some(port) = sim.live_port() {
            eprintln!(
                "armsight: serving the run live: open ws://localhost:{port} in the Foxglove app"
            );
        }
    }
    make_dir(&options.out)?;
    let frames_dir = options.out.join("frames");
    if options.save_frames.is_some() {
        make_dir(&frames_dir)?;
    }
    let camera_names = sim.camera_names().to_vec();
    let mut frames = FrameSaver {
        every: options.save_frames,
        dir: frames_dir,
        camera_names: camera_names.clone(),
        error: None,
    };
    let mut progress = Progress::new(options.progress, sim.scenario(), steps, duration);
    let target_cameras = match options.capture && has_target {
        true => camera_names.len(),
        false => 0,
    };
    let mut rows = RowStream {
        timeseries: TimeseriesWriter::create(
            &options.out.join("timeseries.csv"),
            &robot,
            &camera_names,
            target_cameras,
        )?,
        flushed_at: 0.0,
        spill: Spill::new(&options.out),
    };
    let mut interrupted = false;
    while sim.clock().step < steps {
        if STOP.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        sim.step();
        frames.save(sim.fresh_frames());
        progress.show(sim.clock().step, started);
        rows.stream(&mut sim)?;
    }
    if options.capture && !interrupted {
        frames.save(&sim.drain());
    }
    let spilled = rows.finish(&sim)?;
    progress.finish();
    if let Some(e) = frames.error {
        return Err(e);
    }
    let wall_s = started.elapsed().as_secs_f64();
    let summary = report(&sim, spilled, interrupted, wall_s, &options.out)?;
    if sim.is_recording() {
        let json = serde_json::to_string_pretty(&summary).expect("a summary prints as JSON");
        sim.stop_recording(Some(&json))?;
    }
    Ok(summary)
}

/// Makes a folder (and its parents).
fn make_dir(dir: &Path) -> Result<(), RunError> {
    std::fs::create_dir_all(dir).map_err(|source| RunError::OutDir {
        dir: dir.to_path_buf(),
        source,
    })
}

/// Writes every N-th frame pair as PNG, keeping the first error.
struct FrameSaver {
    every: Option<u64>,
    dir: PathBuf,
    camera_names: Vec<String>,
    error: Option<RunError>,
}

impl FrameSaver {
    fn save(&mut self, pairs: &[Vec<CpuFrame>]) {
        let Some(every) = self.every else {
            return;
        };
        for pair in pairs {
            for frame in pair.iter().filter(|f| f.frame.is_multiple_of(every.max(1))) {
                if let Err(e) = save_frame(&self.dir, &self.camera_names[frame.camera], frame) {
                    self.error.get_or_insert(e);
                }
            }
        }
    }
}

/// A run's progress: a bar on a terminal; elsewhere (a log, a pipe) a line per tenth of the run.
struct Progress {
    shown: bool,
    on_terminal: bool,
    bar: indicatif::ProgressBar,
    name: String,
    steps: u64,
    duration: f64,
    physics_hz: f64,
    next_tenth: u64,
}

impl Progress {
    fn new(shown: bool, scenario: &Scenario, steps: u64, duration: f64) -> Self {
        let on_terminal = std::io::stderr().is_terminal();
        let bar = match shown && on_terminal {
            true => indicatif::ProgressBar::new(steps),
            false => indicatif::ProgressBar::hidden(),
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {msg} sim s, {elapsed} elapsed, {eta} left",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(scenario.name.clone());
        Self {
            shown,
            on_terminal,
            bar,
            name: scenario.name.clone(),
            steps,
            duration,
            physics_hz: scenario.physics_hz,
            next_tenth: 1,
        }
    }

    /// After step `done`.
    fn show(&mut self, done: u64, started: Instant) {
        let (steps, duration, hz) = (self.steps, self.duration, self.physics_hz);
        if done.is_multiple_of(30) || done == steps {
            self.bar.set_position(done);
            self.bar
                .set_message(format!("{:.1}/{:.1}", done as f64 / hz, duration));
        }
        if self.shown && !self.on_terminal && done * 10 >= self.next_tenth * steps {
            eprintln!(
                "{}: {:.1} of {duration:.1} sim s, {:.0} s wall",
                self.name,
                done as f64 / hz,
                started.elapsed().as_secs_f64()
            );
            self.next_tenth += 1;
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// `timeseries.csv` as the run goes: each row once its frames' estimate is filed (or can no
/// longer be), flushed at least every sim second, so that a killed run keeps what it ran; the
/// rows written move into the record's settled store, and from there to the spill file.
struct RowStream {
    timeseries: TimeseriesWriter,
    flushed_at: f64,
    spill: Spill,
}

impl RowStream {
    /// Writes the rows that have settled by this step.
    fn stream(&mut self, sim: &mut Stepper) -> Result<(), RunError> {
        let clock = sim.clock();
        let captures = sim.captures();
        let rows = &sim.app().world().resource::<RunRecord>().rows;
        let mut streamed = 0;
        while let Some(row) = rows.get(streamed) {
            if captures && !clock.is_handed_over(row.time) {
                break;
            }
            self.timeseries.row(row)?;
            streamed += 1;
        }
        let world = sim.app_mut().world_mut();
        let mut record = world.resource_mut::<RunRecord>();
        record.settle(streamed);
        if record.settled.bytes() >= SPILL_BYTES {
            self.spill.write(&std::mem::take(&mut record.settled))?;
        }
        if clock.time() >= self.flushed_at + 1.0 {
            self.timeseries.flush()?;
            self.flushed_at = clock.time();
        }
        Ok(())
    }

    /// Writes the rows left at the end; returns the spilled ones, read back.
    fn finish(mut self, sim: &Stepper) -> Result<SettledRows, RunError> {
        for row in &sim.app().world().resource::<RunRecord>().rows {
            self.timeseries.row(row)?;
        }
        self.timeseries.flush()?;
        Ok(self.spill.read_back()?)
    }
}

/// The run's summary, from the stepper at the run's end, and its reports written into `out`.
fn report(
    sim: &Stepper,
    spilled: SettledRows,
    interrupted: bool,
    wall_s: f64,
    out: &Path,
) -> Result<Summary, RunError> {
    let world = sim.app().world();
    let robot = sim.robot();
    let clock = sim.clock();
    let active = world.resource::<ActiveScenario>();
    let estimated = estimator_config(world.resource::<RobotModel>(), active).estimated;
    let frozen = active.scenario.joints.frozen(robot);
    let rows = world.resource::<RunRecord>().all_rows(spilled);
    let data = RunData::new(
        robot,
        &active.schedule,
        &frozen,
        sim.camera_names(),
        &estimated,
        &rows,
    );
    let summary = data.summary(RunFacts {
        scenario: active.scenario.name.clone(),
        interrupted,
        sim_s: clock.time(),
        wall_s,
        captured_frames: world
            .get_resource::<CaptureQueue>()
            .map_or(0, |q| q.pairs_completed),
        physics_steps: clock.step,
        physics_hz: active.scenario.physics_hz,
        timing: sim.captures().then(|| timing(world, wall_s)),
    });
    data.write_reports(out, &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::RecordRow;

    #[test]
    fn spilled_rows_come_back_in_order_and_the_file_goes() {
        let out = std::env::temp_dir().join(format!("armsight-spill-{}", std::process::id()));
        std::fs::create_dir_all(&out).unwrap();
        let row = |time: f64| RecordRow {
            time,
            commanded: vec![time; 4],
            truth: vec![-time; 4],
            end_effector: [time, 1.0, 2.0],
            target: (time > 1.0).then_some([3.0, time, 4.0]),
            estimate: None,
            target_seen: None,
            control: None,
        };
        let mut spill = Spill::new(&out);
        for chunk in [[0.0, 1.0], [2.0, 3.0]] {
            let mut rows = SettledRows::default();
            chunk.iter().for_each(|&t| rows.push(&row(t)));
            spill.write(&rows).unwrap();
        }
        let path = out.join(".record.spill");
        assert!(path.is_file());
        // Dropped unread (a run that failed): the file goes too.
        let mut dropped = Spill::new(&out.join("dropped"));
        std::fs::create_dir_all(out.join("dropped")).unwrap();
        dropped.write(&SettledRows::default()).unwrap();
        let dropped_path = out.join("dropped/.record.spill");
        assert!(dropped_path.is_file());
        drop(dropped);
        assert!(!dropped_path.exists(), "a spill dropped unread is removed");
        let back = spill.read_back().unwrap().rows();
        assert_eq!(back, [0.0, 1.0, 2.0, 3.0].map(row));
        assert!(!path.exists(), "the spill file is removed once read");
        // Nothing spilled: nothing to read, no file made.
        assert!(Spill::new(&out).read_back().unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&out);
    }
}
