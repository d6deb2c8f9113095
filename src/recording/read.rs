//! Reading a recording back (for `armsight replay`): the Foxglove profile's joints, tracking,
//! images and annotations, up to where the file ends.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ::foxglove::messages::{CompressedImage, ImageAnnotations};
use prost::Message as _;

pub use super::json::{JointsMessage, TrackingMessage};
use super::setup::nanos;
use crate::robot::RobotDescription;
use crate::scenario::Scenario;

/// A circle drawn over a camera image (a marker's blob).
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedCircle {
    /// Centre (px, pixel (i, j) centred at (i + 0.5, j + 0.5)).
    pub centre: [f64; 2],
    /// Diameter (px).
    pub diameter: f64,
    /// Outline colour, RGBA in 0..1.
    pub colour: [f64; 4],
    /// Its label.
    pub label: String,
}

/// A recording read back.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// The robot it recorded, from its attachment.
    pub robot: Option<RobotDescription>,
    /// The scenario it ran, from its attachment.
    pub scenario: Option<Scenario>,
    /// The cameras' names, in the order their channels came.
    pub cameras: Vec<String>,
    /// Per frame pair, in time order.
    pub joints: Vec<JointsMessage>,
    /// Per frame pair, in time order.
    pub tracking: Vec<TrackingMessage>,
    /// Per camera: (sim time in ns, PNG bytes), in time order.
    pub images: Vec<Vec<(u64, Vec<u8>)>>,
    /// Per camera: (sim time in ns, circles), in time order.
    pub annotations: Vec<Vec<(u64, Vec<RecordedCircle>)>>,
    /// Where reading stopped early (a truncated file), if it did.
    pub cut_short: Option<String>,
}

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// Not an MCAP file.
    #[error("{}: not an MCAP file ({message})", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// The reader's complaint.
        message: String,
    },
    /// MCAP, but without armsight's channels.
    #[error(
        "{}: no frame pairs on /joints: not an armsight recording with Foxglove's schemas (replay reads `armsight run --mcap`'s default profile; channels found: {found})",
        path.display()
    )]
    NotOurs {
        /// The file.
        path: PathBuf,
        /// The topics it has.
        found: String,
    },
}

impl Recording {
    /// Reads a recording; a file cut short is read up to its last whole record.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Reads a recording from its bytes.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let not_mcap = |message: String| ReadError::NotMcap {
            path: path.to_path_buf(),
            message,
        };
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(not_mcap("it does not start with MCAP's magic bytes".into()));
        }
        let records = mcap::read::ChunkFlattener::new_with_options(
            bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .map_err(|e| not_mcap(e.to_string()))?;
        let mut out = Recording {
            path: path.to_path_buf(),
            ..Default::default()
        };
        let mut topics: HashMap<u16, String> = HashMap::new();
        for record in records {
            let record = match record {
                Ok(record) => record,
                Err(e) => {
                    out.cut_short = Some(e.to_string());
                    break;
                }
            };
            match record {
                mcap::records::Record::Channel(channel) => {
                    if let Some(camera) = channel.topic.strip_suffix("/image") {
                        out.camera(camera.trim_start_matches('/'));
                    }
                    topics.insert(channel.id, channel.topic);
                }
                mcap::records::Record::Message { header, data } => {
                    let Some(topic) = topics.get(&header.channel_id) else {
                        continue;
                    };
                    out.message(topic, header.log_time, &data);
                }
                mcap::records::Record::Attachment { header, data, .. } => {
                    let text = String::from_utf8_lossy(&data);
                    match header.name.as_str() {
                        "robot.ron" => out.robot = ron::from_str(&text).ok(),
                        "scenario.ron" => out.scenario = ron::from_str(&text).ok(),
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        if out.joints.is_empty() {
            let mut found: Vec<&str> = topics.values().map(String::as_str).collect();
            found.sort();
            found.dedup();
            return Err(ReadError::NotOurs {
                path: path.to_path_buf(),
                found: match found.is_empty() {
                    true => "none".into(),
                    false => found.join(", "),
                },
            });
        }
        out.joints.sort_by(|a, b| a.time.total_cmp(&b.time));
        out.tracking.sort_by(|a, b| a.time.total_cmp(&b.time));
        out.images.iter_mut().for_each(|i| i.sort_by_key(|m| m.0));
        out.annotations
            .iter_mut()
            .for_each(|a| a.sort_by_key(|m| m.0));
        Ok(out)
    }

    /// The index of a camera, added if new.
    fn camera(&mut self, name: &str) -> usize {
        match self.cameras.iter().position(|c| c == name) {
            Some(i) => i,
            None => {
                self.cameras.push(name.to_string());
                self.images.push(Vec::new());
                self.annotations.push(Vec::new());
                self.cameras.len() - 1
            }
        }
    }

    /// Files one message; what does not decode is skipped.
    fn message(&mut self, topic: &str, time: u64, data: &[u8]) {
        match topic {
            "/joints" => {
                if let Ok(joints) = serde_json::from_slice::<JointsMessage>(data) {
                    self.joints.push(joints);
                }
            }
            "/tracking" => {
                if let Ok(tracking) = serde_json::from_slice::<TrackingMessage>(data) {
                    self.tracking.push(tracking);
                }
            }
            _ => {
                let Some((camera, kind)) = topic.trim_start_matches('/').split_once('/') else {
                    return;
                };
                match kind {
                    "image" => {
                        if let Ok(image) = CompressedImage::decode(data) {
                            let c = self.camera(camera);
                            self.images[c].push((time, image.data.to_vec()));
                        }
                    }
                    "annotations" => {
                        if let Ok(a) = ImageAnnotations::decode(data) {
                            let c = self.camera(camera);
                            let circles = a
                                .circles
                                .iter()
                                .zip(
                                    a.texts
                                        .iter()
                                        .map(|t| t.text.clone())
                                        .chain(std::iter::repeat(String::new())),
                                )
                                .map(|(circle, label)| {
                                    let p = circle.position.unwrap_or_default();
                                    let colour = circle.outline_color.unwrap_or_default();
                                    RecordedCircle {
                                        centre: [p.x, p.y],
                                        diameter: circle.diameter,
                                        colour: [colour.r, colour.g, colour.b, colour.a],
                                        label,
                                    }
                                })
                                .collect();
                            self.annotations[c].push((time, circles));
                        }
                    }
                    _ => {}
                }
            }
        }
    }

    /// The first and last frame pairs' times (s).
    pub fn span(&self) -> (f64, f64) {
        let first = self.joints.first().map_or(0.0, |j| j.time);
        let last = self.joints.last().map_or(0.0, |j| j.time);
        (first, last)
    }

    /// The index of the frame pair at or before `time` (s).
    pub fn index_at(&self, time: f64) -> usize {
        self.joints
            .partition_point(|j| j.time <= time + 1e-9)
            .saturating_sub(1)
    }

    /// Per camera, the newest image at or before `time` (s): its time (ns) and PNG bytes.
    pub fn image_at(&self, camera: usize, time: f64) -> Option<&(u64, Vec<u8>)> {
        newest_at(self.images.get(camera)?, nanos(time))
    }

    /// Per camera, the circles of the frame pair at or before `time` (s).
    pub fn circles_at(&self, camera: usize, time: f64) -> Option<&[RecordedCircle]> {
        newest_at(self.annotations.get(camera)?, nanos(time)).map(|(_, c)| c.as_slice())
    }

    /// The tracking of the frame pair at or before `time` (s).
    pub fn tracking_at(&self, time: f64) -> Option<&TrackingMessage> {
        let i = self.tracking.partition_point(|t| t.time <= time + 1e-9);
        self.tracking.get(i.checked_sub(1)?)
    }
}

/// The newest of time-ordered items at or before `time` (ns).
fn newest_at<T>(items: &[(u64, T)], time: u64) -> Option<&(u64, T)> {
    let i = items.partition_point(|(t, _)| *t <= time);
    items.get(i.checked_sub(1)?)
}
