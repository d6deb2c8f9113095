//! The Foxglove profile: Foxglove's schemas, as its image, 3D and plot panels read them.

use ::foxglove::messages::{
    CameraCalibration, CircleAnnotation, Color, CompressedImage, FrameTransform, FrameTransforms,
    ImageAnnotations, LinePrimitive, Point2, Point3 as FgPoint3, Pose, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextAnnotation, Timestamp, Vector3,
};
use ::foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use nalgebra::{Isometry3, Point3};
use serde_json::{Value, json};
use std::sync::Arc;

use super::json::{JointsMessage, TrackingMessage};
use super::setup::{FrameTree, RecordingSetup, WORLD, Writer, joint_names, nanos, sec_nsec};
use super::snapshot::Snapshot;
use crate::estimate::Visibility;
use crate::sim::capture::CpuFrame;
use crate::vision::CameraCalibration as Calibration;

/// Per camera: its image, calibration and annotation channels.
struct CameraChannels {
    name: String,
    calibration: Calibration,
    image: Channel<CompressedImage>,
    info: Channel<CameraCalibration>,
    annotations: Channel<ImageAnnotations>,
}

/// The Foxglove profile's channels.
pub struct Channels {
    /// The context the channels live in (they close with it).
    _context: Arc<Context>,
    cameras: Vec<CameraChannels>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    joints: Arc<RawChannel>,
    tracking: Arc<RawChannel>,
    joint_names: Vec<String>,
    tree: FrameTree,
    markers: Vec<(String, f64, [f64; 3])>,
    target_radius: f64,
}

/// The JSON schema of `/joints`.
fn joints_schema() -> Value {
    let numbers = json!({"type": "array", "items": {"type": ["number", "null"]}});
    json!({
        "title": "armsight.Joints",
        "description": "One frame pair's joints (rad): commanded, true, estimated from the images, the estimate's sigma and error (estimate - truth); null where a joint is not estimated",
        "type": "object",
        "properties": {
            "time": {"type": "number"},
            "name": {"type": "array", "items": {"type": "string"}},
            "command": numbers, "truth": numbers, "estimate": numbers,
            "sigma": numbers, "error": numbers,
            "residual_px": {"type": ["number", "null"]}
        }
    })
}

/// The JSON schema of `/tracking`.
fn tracking_schema() -> Value {
    let point = json!({"type": ["array", "null"], "items": {"type": "number"}});
    json!({
        "title": "armsight.Tracking",
        "description": "One frame pair's end effector and target, world frame (m): true, estimated and as vision located them",
        "type": "object",
        "properties": {
            "time": {"type": "number"},
            "end_effector": point, "end_effector_estimated": point,
            "target": point, "target_located": point,
            "distance": {"type": ["number", "null"]}
        }
    })
}

/// A JSON-schema channel.
fn json_channel(context: &Arc<Context>, topic: &str, schema: Value) -> Arc<RawChannel> {
    let name = schema["title"].as_str().unwrap_or(topic).to_string();
    context
        .channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(
            name,
            "jsonschema",
            serde_json::to_vec(&schema).expect("a JSON value"),
        ))
        .build_raw()
        .expect("a new context has no such topic")
}

impl Channels {
    /// The channels of a run, in `context`.
    pub fn new(context: &Arc<Context>, setup: &RecordingSetup) -> Self {
        let robot = &setup.robot;
        let cameras = setup
            .cameras
            .iter()
            .map(|(name, calibration)| CameraChannels {
                name: name.clone(),
                calibration: calibration.clone(),
                image: context.channel_builder(format!("/{name}/image")).build(),
                info: context
                    .channel_builder(format!("/{name}/calibration"))
                    .build(),
                annotations: context
                    .channel_builder(format!("/{name}/annotations"))
                    .build(),
            })
            .collect();
        Self {
            _context: Arc::clone(context),
            cameras,
            tf: context.channel_builder("/tf").build(),
            scene: context.channel_builder("/scene").build(),
            joints: json_channel(context, "/joints", joints_schema()),
            tracking: json_channel(context, "/tracking", tracking_schema()),
            joint_names: joint_names(robot),
            tree: FrameTree::new(setup),
            markers: robot
                .markers
                .iter()
                .map(|m| (m.name.clone(), m.radius, m.colour.to_array()))
                .collect(),
            target_radius: setup.scenario.target.as_ref().map_or(0.0, |t| t.radius),
        }
    }
}

/// A frame as PNG (RGBA, as rendered), fast to write.
pub fn png(frame: &CpuFrame) -> Vec<u8> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut out = Vec::with_capacity(frame.rgba.len() / 64);
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub)
        .write_image(
            &frame.rgba,
            frame.width,
            frame.height,
            image::ExtendedColorType::Rgba8,
        )
        .expect("an in-memory PNG of a whole frame");
    out
}

/// A sim instant as a message timestamp.
fn stamp(time: f64) -> Option<Timestamp> {
    let (sec, nsec) = sec_nsec(time);
    Some(Timestamp::new(sec, nsec))
}

fn vector(v: &nalgebra::Vector3<f64>) -> Option<Vector3> {
    Some(Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    })
}

fn point(p: &Point3<f64>) -> FgPoint3 {
    FgPoint3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn quaternion(q: &nalgebra::UnitQuaternion<f64>) -> Option<Quaternion> {
    Some(Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    })
}

fn transform(time: f64, parent: &str, child: &str, pose: &Isometry3<f64>) -> FrameTransform {
    FrameTransform {
        timestamp: stamp(time),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: vector(&pose.translation.vector),
        rotation: quaternion(&pose.rotation),
    }
}

fn colour([r, g, b]: [f64; 3], a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn sphere(centre: &Point3<f64>, radius: f64, rgb: [f64; 3], a: f64) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(Pose {
            position: vector(&centre.coords),
            orientation: quaternion(&nalgebra::UnitQuaternion::identity()),
        }),
        size: vector(&nalgebra::Vector3::repeat(2.0 * radius)),
        color: colour(rgb, a),
    }
}

fn line(points: &[Point3<f64>], rgb: [f64; 3], thickness: f64) -> LinePrimitive {
    LinePrimitive {
        r#type: 0, // LINE_STRIP
        pose: Some(Pose {
            position: vector(&nalgebra::Vector3::zeros()),
            orientation: quaternion(&nalgebra::UnitQuaternion::identity()),
        }),
        thickness,
        scale_invariant: false,
        points: points.iter().map(point).collect(),
        color: colour(rgb, 1.0),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(time: f64, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: stamp(time),
        frame_id: WORLD.to_string(),
        id: id.to_string(),
        ..Default::default()
    }
}

/// The camera's intrinsic matrix, row major (pixel (i, j) has its centre at (i + 0.5, j + 0.5),
/// as in the annotations).
pub fn intrinsics(c: &Calibration) -> [f64; 9] {
    [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
}

impl Writer for Channels {
    fn images(&mut self, pair: &[CpuFrame]) {
        for frame in pair {
            let Some(camera) = self.cameras.get(frame.camera) else {
                continue;
            };
            let time = nanos(frame.time);
            camera.image.log_with_time(
                &CompressedImage {
                    timestamp: stamp(frame.time),
                    frame_id: camera.name.clone(),
                    data: png(frame).into(),
                    format: "png".into(),
                },
                time,
            );
        }
    }

    fn row(&mut self, s: &Snapshot) {
        let row = s.row;
        let t = row.time;
        let time = nanos(t);
        // The cameras' calibrations, and what each saw of each marker.
        for (index, camera) in self.cameras.iter().enumerate() {
            let c = &camera.calibration;
            let k = intrinsics(c);
            camera.info.log_with_time(
                &CameraCalibration {
                    timestamp: stamp(t),
                    frame_id: camera.name.clone(),
                    width: c.width,
                    height: c.height,
                    distortion_model: "plumb_bob".into(),
                    d: vec![0.0; 5],
                    k: k.to_vec(),
                    r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                    p: vec![
                        k[0], 0.0, k[2], 0.0, 0.0, k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0,
                    ],
                },
                time,
            );
            let mut annotations = ImageAnnotations {
                timestamp: stamp(t),
                ..Default::default()
            };
            let seen = s.detections().get(index).map_or(&[][..], Vec::as_slice);
            for (detection, (name, _, rgb)) in seen.iter().zip(&self.markers) {
                let Some(centre) = detection.centroid else {
                    continue;
                };
                let (state, alpha) = match detection.visibility {
                    Visibility::Whole => ("whole", 1.0),
                    Visibility::Partial => ("partly hidden", 0.6),
                    Visibility::Hidden => ("hidden", 0.3),
                };
                let position = Some(Point2 {
                    x: centre.x,
                    y: centre.y,
                });
                annotations.circles.push(CircleAnnotation {
                    timestamp: stamp(t),
                    position,
                    diameter: 2.0 * detection.radius() + 6.0,
                    thickness: 2.0,
                    fill_color: colour(*rgb, 0.0),
                    outline_color: colour(*rgb, alpha),
                    metadata: Vec::new(),
                });
                annotations.texts.push(TextAnnotation {
                    timestamp: stamp(t),
                    position: Some(Point2 {
                        x: centre.x + detection.radius() + 6.0,
                        y: centre.y,
                    }),
                    text: format!("{name} {state}"),
                    font_size: 12.0,
                    text_color: colour([1.0, 1.0, 1.0], 1.0),
                    background_color: colour([0.0, 0.0, 0.0], 0.5),
                    metadata: Vec::new(),
                });
            }
            camera.annotations.log_with_time(&annotations, time);
        }
        // Two trees: the arm as it is and as estimated; and the cameras.
        let transforms = self
            .tree
            .edges(s)
            .iter()
            .map(|(parent, child, pose)| transform(t, parent, child, pose))
            .collect();
        self.tf.log_with_time(&FrameTransforms { transforms }, time);
        // The scene: markers and target true and located, the arm, the path.
        let mut markers = entity(t, "markers");
        for (centre, (_, radius, rgb)) in s.markers.iter().zip(&self.markers) {
            markers.spheres.push(sphere(centre, *radius, *rgb, 0.9));
        }
        let mut located = entity(t, "markers_located");
        for (centre, (_, radius, rgb)) in s.located_markers().iter().zip(&self.markers) {
            if let Some(centre) = centre {
                located.spheres.push(sphere(centre, *radius, *rgb, 0.35));
            }
        }
        let orange = [1.0, 0.5, 0.0];
        let mut target = entity(t, "target");
        if let Some(p) = row.target {
            target
                .spheres
                .push(sphere(&Point3::from(p), self.target_radius, orange, 0.9));
        }
        let mut target_located = entity(t, "target_located");
        if let Some(p) = row.target_seen.as_ref().and_then(|o| o.position) {
            target_located
                .spheres
                .push(sphere(&p, self.target_radius, orange, 0.35));
        }
        let mut arm = entity(t, "arm");
        arm.lines.push(line(&s.arm, [0.9, 0.9, 0.9], 0.04));
        let mut estimated_arm = entity(t, "arm_estimated");
        if let Some(points) = &s.estimated_arm {
            estimated_arm
                .lines
                .push(line(points, [0.2, 0.6, 1.0], 0.02));
        }
        let mut path = entity(t, "end_effector_path");
        let points: Vec<Point3<f64>> = s.path.iter().copied().collect();
        path.lines.push(line(&points, [1.0, 0.9, 0.2], 0.01));
        self.scene.log_with_time(
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![
                    markers,
                    located,
                    target,
                    target_located,
                    arm,
                    estimated_arm,
                    path,
                ],
            },
            time,
        );
        // The joints and the tracking, for the plot panel.
        let estimate = s.estimate();
        let n = self.joint_names.len();
        let joints = JointsMessage {
            command: row.commanded.clone(),
            error: (0..n)
                .map(|i| s.estimated_angle(i).map(|q| q - row.truth[i]))
                .collect(),
            estimate: (0..n).map(|i| s.estimated_angle(i)).collect(),
            name: self.joint_names.clone(),
            residual_px: estimate.map(|e| e.residual_px),
            sigma: (0..n)
                .map(|i| estimate.and_then(|e| e.sigma.get(i).copied().flatten()))
                .collect(),
            time: t,
            truth: row.truth.clone(),
        };
        log_json(&self.joints, &joints, time);
        let located = row.target_seen.as_ref().and_then(|o| o.position);
        let tracking = TrackingMessage {
            distance: row
                .target
                .map(|p| (Point3::from(p) - Point3::from(row.end_effector)).norm()),
            end_effector: row.end_effector,
            end_effector_estimated: s.estimated_end_effector().map(|p| p.coords.into()),
            target: row.target,
            target_located: located.map(|p| p.coords.into()),
            time: t,
        };
        log_json(&self.tracking, &tracking, time);
    }
}

/// Logs a JSON message (non-finite numbers become null in `serde_json`).
fn log_json(channel: &RawChannel, value: &impl serde::Serialize, time: u64) {
    let bytes = serde_json::to_vec(value).expect("a JSON value");
    channel.log_with_meta(
        &bytes,
        PartialMetadata {
            log_time: Some(time),
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The field names of a message as `serde_json` writes it.
    fn fields(message: &impl serde::Serialize) -> Vec<String> {
        let value = serde_json::to_value(message).unwrap();
        value.as_object().unwrap().keys().cloned().collect()
    }

    /// The property names a JSON schema declares.
    fn properties(schema: &Value) -> Vec<String> {
        let mut names: Vec<String> = schema["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        names.sort();
        names
    }

    #[test]
    fn the_json_schemas_declare_what_the_messages_hold() {
        assert_eq!(
            fields(&JointsMessage::default()),
            properties(&joints_schema())
        );
        assert_eq!(
            fields(&TrackingMessage::default()),
            properties(&tracking_schema())
        );
    }
}
