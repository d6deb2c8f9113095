//! Recordings of a run for the tools robotics people use: an MCAP file with Foxglove's schemas
//! ([`Profile::Foxglove`]) or ROS 2's ([`Profile::Ros2`]), and the same channels served live over
//! Foxglove's WebSocket protocol. Everything is encoded and written on a worker thread: the
//! pipeline hands over the frames (their pixels shared) and a copy of each row.

mod foxglove;
pub mod json;
pub mod read;
mod ros2;
mod setup;
mod snapshot;
mod world;

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use ::foxglove::{
    Context, McapAttachment, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle,
    WebSocketServerHandle,
};

use crate::report::RecordRow;
use crate::sim::capture::CpuFrame;
use crate::sim::clock::SimClock;
pub use setup::RecordingSetup;
use setup::{Writer, joint_names};
pub use snapshot::Snapshot;

/// Which schemas a recording's channels use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Profile {
    /// Foxglove's own schemas (protobuf): images, calibrations, transforms, scene, annotations,
    /// and the joints as JSON.
    #[default]
    Foxglove,
    /// ROS 2 messages (CDR, `ros2msg` schemas) on the course template's topics, for
    /// `ros2 bag play`.
    Ros2,
}

impl Profile {
    /// The profile of a name (`foxglove`, `ros2`).
    pub fn parse(name: &str) -> Result<Self, RecordingError> {
        match name {
            "foxglove" => Ok(Self::Foxglove),
            "ros2" => Ok(Self::Ros2),
            other => Err(RecordingError::Profile(other.to_string())),
        }
    }
}

/// Where a recording goes and what it holds.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingOptions {
    /// The MCAP file to write (replaced if it exists); `None` records nothing to a file.
    pub mcap: Option<PathBuf>,
    /// The schemas of the file's channels (the live server always uses Foxglove's).
    pub profile: Profile,
    /// Keep every N-th frame pair's images (1: all of them); every other channel keeps every pair.
    pub images_every: u64,
    /// Serve the channels live on this address (`host:port`) with Foxglove's WebSocket protocol.
    pub live: Option<String>,
}

impl RecordingOptions {
    /// Every frame pair, Foxglove's schemas, into `path`.
    pub fn mcap(path: impl Into<PathBuf>) -> Self {
        Self {
            mcap: Some(path.into()),
            profile: Profile::Foxglove,
            images_every: 1,
            live: None,
        }
    }
}

/// The live server's address when `--foxglove` names none.
pub const DEFAULT_LIVE_ADDRESS: &str = "127.0.0.1:8765";

/// Why a recording could not start or end.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// An unknown profile name.
    #[error("unknown recording profile `{0}` (one of: foxglove, ros2)")]
    Profile(String),
    /// `images_every` of 0.
    #[error("--mcap-images-every must be at least 1")]
    ImagesEvery,
    /// The file could not be made or written.
    #[error("cannot write {}: {source}", file.display())]
    File {
        /// The MCAP file.
        file: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The MCAP writer or the live server failed.
    #[error("recording {what}: {message}")]
    Foxglove {
        /// The file, or the live server's address.
        what: String,
        /// What went wrong.
        message: String,
    },
    /// A live address that is not `host:port`.
    #[error("--foxglove wants host:port (like {DEFAULT_LIVE_ADDRESS}), got `{0}`")]
    Address(String),
    /// The worker thread panicked.
    #[error("the recording's writer thread panicked")]
    Worker,
}

/// One thing for the worker to write.
enum Job {
    /// A frame pair's images (the pixels shared with the pipeline), at their instant.
    Images(Vec<CpuFrame>),
    /// A row, its estimate filed.
    Row(Box<RecordRow>),
    /// End the chunk and flush the file.
    Flush,
}

/// Frame pairs and rows the pipeline may hand over before it waits for the worker.
const QUEUE: usize = 8;

/// A recording in progress: the file (and the live server) fed by a worker thread.
pub struct Recorder {
    path: Option<PathBuf>,
    live: Option<WebSocketServerHandle>,
    jobs: Option<SyncSender<Job>>,
    worker: Option<JoinHandle<Option<McapWriterHandle<BufWriter<std::fs::File>>>>>,
    images_every: u64,
    /// The newest row handed over (s).
    last_row_time: f64,
    flushed_at: f64,
}

impl Recorder {
    /// Opens the file (and starts the server) and writes the robot, the scenario and the
    /// cameras as attachments.
    pub fn start(
        options: &RecordingOptions,
        setup: RecordingSetup,
    ) -> Result<Self, RecordingError> {
        if options.images_every == 0 {
            return Err(RecordingError::ImagesEvery);
        }
        let foxglove_error = |what: &str, e: ::foxglove::FoxgloveError| RecordingError::Foxglove {
            what: what.to_string(),
            message: e.to_string(),
        };
        // One context per sink kind: the file in its profile, the live server in Foxglove's.
        let file = match &options.mcap {
            Some(path) => {
                let context = Context::new();
                let file = std::fs::File::create(path).map_err(|source| RecordingError::File {
                    file: path.clone(),
                    source,
                })?;
                let write = McapWriteOptions::new()
                    .compression(Some(McapCompression::Zstd))
                    .compression_level(1)
                    .profile(match options.profile {
                        Profile::Foxglove => "",
                        Profile::Ros2 => "ros2",
                    });
                let handle = McapWriter::with_options(write)
                    .context(&context)
                    .create(BufWriter::new(file))
                    .map_err(|e| foxglove_error(&path.display().to_string(), e))?;
                attach_setup(&handle, &setup)
                    .map_err(|e| foxglove_error(&path.display().to_string(), e))?;
                let writer: Box<dyn Writer> = match options.profile {
                    Profile::Foxglove => Box::new(foxglove::Channels::new(&context, &setup)),
                    Profile::Ros2 => Box::new(ros2::Channels::new(&context, &setup)),
                };
                Some((writer, handle))
            }
            None => None,
        };
        let live = match &options.live {
            Some(address) => {
                let (host, port) = split_address(address)?;
                let context = Context::new();
                let writer: Box<dyn Writer> = Box::new(foxglove::Channels::new(&context, &setup));
                let server = context
                    .websocket_server()
                    .name("armsight")
                    .bind(host, port)
                    .start_blocking()
                    .map_err(|e| foxglove_error(&format!("live on {address}"), e))?;
                Some((writer, server))
            }
            None => None,
        };
        let mut writers = Vec::new();
        let mcap = file.map(|(writer, handle)| {
            writers.push(writer);
            handle
        });
        let live = live.map(|(writer, server)| {
            writers.push(writer);
            server
        });
        let (jobs, queue) = sync_channel(QUEUE);
        let worker = std::thread::Builder::new()
            .name("armsight-recording".into())
            .spawn(move || work(queue, writers, setup, mcap))
            .map_err(|source| RecordingError::File {
                file: options.mcap.clone().unwrap_or_default(),
                source,
            })?;
        Ok(Self {
            path: options.mcap.clone(),
            live,
            jobs: Some(jobs),
            worker: Some(worker),
            images_every: options.images_every,
            last_row_time: f64::NEG_INFINITY,
            flushed_at: 0.0,
        })
    }

    /// The live server's port, when serving.
    pub fn live_port(&self) -> Option<u16> {
        self.live.as_ref().map(|s| s.port())
    }

    /// Hands over a frame pair's images (kept when its number is a multiple of `images_every`).
    pub fn images(&mut self, pair: &[CpuFrame]) {
        let Some(first) = pair.first() else {
            return;
        };
        if first.frame.is_multiple_of(self.images_every) {
            // The pixels are shared, not copied.
            self.send(Job::Images(pair.to_vec()));
        }
    }

    /// Hands over a row whose estimate is filed; at least every sim second the file is flushed,
    /// so that a killed run leaves what it recorded.
    pub fn row(&mut self, row: &RecordRow) {
        self.last_row_time = row.time;
        self.send(Job::Row(Box::new(row.clone())));
        if row.time >= self.flushed_at + 1.0 {
            self.send(Job::Flush);
            self.flushed_at = row.time;
        }
    }

    /// Hands over the rows not handed over yet (of `rows`, in time order) whose estimates have
    /// been filed by this step; with `wait_for_estimates` false, every one.
    pub fn rows_due(&mut self, rows: &[RecordRow], clock: &SimClock, wait_for_estimates: bool) {
        let start = rows.partition_point(|r| r.time <= self.last_row_time);
        for row in &rows[start..] {
            if wait_for_estimates && !clock.is_handed_over(row.time) {
                break;
            }
            self.row(row);
        }
    }

    fn send(&mut self, job: Job) {
        // A worker that has gone (it panicked) is reported by `finish`.
        if let Some(jobs) = &self.jobs
            && jobs.send(job).is_err()
        {
            self.jobs = None;
        }
    }

    /// Writes what is queued, `summary` (JSON) as an attachment, and closes the file and the
    /// server; returns the file's path.
    pub fn finish(mut self, summary: Option<&str>) -> Result<Option<PathBuf>, RecordingError> {
        self.jobs = None;
        let handle = self
            .worker
            .take()
            .expect("finished once")
            .join()
            .map_err(|_| RecordingError::Worker)?;
        if let Some(server) = self.live.take() {
            let _ = server.stop();
        }
        let Some(handle) = handle else {
            return Ok(self.path.clone());
        };
        let path = self.path.clone().unwrap_or_default();
        let error = |e: ::foxglove::FoxgloveError| RecordingError::Foxglove {
            what: path.display().to_string(),
            message: e.to_string(),
        };
        if let Some(summary) = summary {
            handle
                .attach(&McapAttachment {
                    log_time: 0,
                    create_time: 0,
                    name: "summary.json".into(),
                    media_type: "application/json".into(),
                    data: summary.as_bytes().into(),
                })
                .map_err(error)?;
        }
        handle.close().map_err(error)?;
        Ok(self.path.clone())
    }
}

impl Drop for Recorder {
    /// A recording dropped unfinished still closes its file whole.
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(worker) = self.worker.take()
            && let Ok(Some(handle)) = worker.join()
        {
            let _ = handle.close();
        }
    }
}

/// The worker: writes every job to every profile's channels, in order.
fn work(
    queue: Receiver<Job>,
    mut writers: Vec<Box<dyn Writer>>,
    setup: RecordingSetup,
    mcap: Option<McapWriterHandle<BufWriter<std::fs::File>>>,
) -> Option<McapWriterHandle<BufWriter<std::fs::File>>> {
    let mut snapshots = snapshot::Snapshots::new(&setup.robot);
    for job in queue {
        match job {
            Job::Images(pair) => writers.iter_mut().for_each(|w| w.images(&pair)),
            Job::Row(row) => {
                let snapshot = snapshots.next(&row);
                writers.iter_mut().for_each(|w| w.row(&snapshot));
            }
            Job::Flush => {
                if let Some(mcap) = &mcap {
                    let _ = mcap.flush();
                }
            }
        }
    }
    mcap
}

/// Checks a live server's address (`host:port`) before anything starts.
pub fn check_address(address: &str) -> Result<(), RecordingError> {
    split_address(address).map(|_| ())
}

/// Splits `host:port`.
fn split_address(address: &str) -> Result<(String, u16), RecordingError> {
    let bad = || RecordingError::Address(address.to_string());
    let (host, port) = address.rsplit_once(':').ok_or_else(bad)?;
    let port = port.parse().map_err(|_| bad())?;
    if host.is_empty() {
        return Err(bad());
    }
    Ok((host.trim_matches(['[', ']']).to_string(), port))
}

/// The robot, the scenario and the cameras as attachments and metadata.
fn attach_setup(
    handle: &McapWriterHandle<BufWriter<std::fs::File>>,
    setup: &RecordingSetup,
) -> Result<(), ::foxglove::FoxgloveError> {
    for (name, text) in [
        ("robot.ron", ron_text(&setup.robot)),
        ("scenario.ron", ron_text(&setup.scenario)),
    ] {
        handle.attach(&McapAttachment {
            log_time: 0,
            create_time: 0,
            name: name.into(),
            media_type: "text/plain".into(),
            data: text.into_bytes().into(),
        })?;
    }
    let mut metadata = BTreeMap::new();
    metadata.insert(
        "program".into(),
        format!("armsight {}", env!("CARGO_PKG_VERSION")),
    );
    metadata.insert("robot".into(), setup.robot.name.clone());
    metadata.insert("scenario".into(), setup.scenario.name.clone());
    metadata.insert(
        "cameras".into(),
        setup
            .cameras
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    metadata.insert("joints".into(), joint_names(&setup.robot).join(","));
    handle.write_metadata("armsight", metadata)
}

/// A value as pretty RON, or the error in a comment.
fn ron_text(value: &impl serde::Serialize) -> String {
    ron::ser::to_string_pretty(value, ron::ser::PrettyConfig::default())
        .unwrap_or_else(|e| format!("// {e}"))
}
