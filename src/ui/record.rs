//! The window's recordings: the panel's MCAP toggle and `armsight view --foxglove`'s live
//! server, fed each step as a headless run's are.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use bevy::prelude::*;

use crate::PipelineStage;
use crate::recording::{Profile, Recorder, RecordingOptions};
use crate::sim::capture::CurrentFrames;
use crate::sim::clock::SimClock;
use crate::sim::model::ActiveScenario;
use crate::sim::record::{RunRecord, record_row};

/// The recordings in progress.
#[derive(Resource, Default)]
pub struct WindowRecording {
    /// The MCAP file being written (the panel's toggle) and its path.
    file: Option<(Mutex<Recorder>, PathBuf)>,
    /// The live server (`--foxglove`).
    live: Option<Mutex<Recorder>>,
    /// The live server's address, to serve again after a restart.
    live_address: Option<String>,
    /// The file to record into from the start.
    start_file: Option<PathBuf>,
}

impl WindowRecording {
    /// The file being written, if any.
    pub fn file(&self) -> Option<&Path> {
        self.file.as_ref().map(|(_, p)| p.as_path())
    }

    /// The live server's port, while serving.
    pub fn live_port(&self) -> Option<u16> {
        let live = self.live.as_ref()?.lock().ok()?;
        live.live_port()
    }
}

/// A recording of the window's run from this step.
fn start(world: &World, options: &RecordingOptions) -> Result<Recorder, String> {
    Recorder::start_in(world, options).map_err(|e| e.to_string())
}

/// Starts or stops the MCAP file (into `out`, named after the scenario); returns the status
/// line's message.
pub fn toggle_file(world: &mut World, out: &Path) -> String {
    let taken = world.resource_mut::<WindowRecording>().file.take();
    if let Some((recorder, path)) = taken {
        let recorder = recorder.into_inner().unwrap_or_else(|e| e.into_inner());
        return match recorder.finish(None) {
            Ok(_) => format!("recorded {}", path.display()),
            Err(e) => e.to_string(),
        };
    }
    if let Err(e) = std::fs::create_dir_all(out) {
        return format!("{}: {e}", out.display());
    }
    let name = world.resource::<ActiveScenario>().scenario.name.clone();
    let path = (1..)
        .map(|n| out.join(format!("{name}-{n:03}.mcap")))
        .find(|p| !p.exists())
        .expect("a free name");
    match start(world, &RecordingOptions::mcap(&path)) {
        Ok(recorder) => {
            let message = format!("recording into {}", path.display());
            world.resource_mut::<WindowRecording>().file = Some((Mutex::new(recorder), path));
            message
        }
        Err(e) => e,
    }
}

/// Ends the file (a restart starts another run) and serves the new run live.
pub fn restart_recordings(world: &mut World) {
    let taken = world.resource_mut::<WindowRecording>().file.take();
    if let Some((recorder, _)) = taken {
        let recorder = recorder.into_inner().unwrap_or_else(|e| e.into_inner());
        let _ = recorder.finish(None);
    }
    let taken = world.resource_mut::<WindowRecording>().live.take();
    if let Some(live) = taken {
        let live = live.into_inner().unwrap_or_else(|e| e.into_inner());
        let _ = live.finish(None);
        serve(world);
    }
}

/// Starts the live server on the resource's address.
fn serve(world: &mut World) {
    let Some(address) = world.resource::<WindowRecording>().live_address.clone() else {
        return;
    };
    let options = RecordingOptions {
        mcap: None,
        profile: Profile::Foxglove,
        images_every: 1,
        live: Some(address),
    };
    match start(world, &options) {
        Ok(recorder) => {
            let port = recorder.live_port();
            world.resource_mut::<WindowRecording>().live = Some(Mutex::new(recorder));
            if let Some(port) = port {
                info!("serving the run live to Foxglove on port {port}");
            }
        }
        Err(e) => error!("{e}"),
    }
}

/// Feeds the recordings this step's frame pairs and the rows whose estimates are filed.
fn feed(
    recording: Res<WindowRecording>,
    frames: Res<CurrentFrames>,
    record: Res<RunRecord>,
    clock: Res<SimClock>,
) {
    let recorders = recording
        .file
        .iter()
        .map(|(r, _)| r)
        .chain(recording.live.iter());
    for recorder in recorders {
        let Ok(mut recorder) = recorder.lock() else {
            continue;
        };
        for pair in &frames.pairs {
            recorder.images(pair);
        }
        recorder.rows_due(&record.rows, &clock, true);
    }
}

/// Records into the file asked for on the command line from the start.
fn record_from_start(world: &mut World) {
    let Some(path) = world.resource_mut::<WindowRecording>().start_file.take() else {
        return;
    };
    match start(world, &RecordingOptions::mcap(&path)) {
        Ok(recorder) => {
            world.resource_mut::<WindowRecording>().file = Some((Mutex::new(recorder), path));
        }
        Err(e) => error!("{e}"),
    }
}

/// The window's recordings; with `live`, served from the start on that address; with `file`,
/// recorded from the start into it.
pub struct WindowRecordingPlugin {
    /// The live server's address (`host:port`), if asked.
    pub live: Option<String>,
    /// An MCAP file to record into from the start, if asked.
    pub file: Option<PathBuf>,
}

impl Plugin for WindowRecordingPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(WindowRecording {
            live_address: self.live.clone(),
            start_file: self.file.clone(),
            ..default()
        })
        .add_systems(PostStartup, (serve, record_from_start))
        .add_systems(
            FixedUpdate,
            feed.after(record_row).in_set(PipelineStage::Record),
        );
    }
}
