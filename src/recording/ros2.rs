//! The ROS 2 profile: ROS 2 messages in CDR with `ros2msg` schemas, on the course template's
//! topics, so that `ros2 bag play` publishes a run into the graph that students' nodes were
//! written for.

use std::sync::Arc;

use ::foxglove::{Context, PartialMetadata, RawChannel, Schema};
use nalgebra::Isometry3;

use super::setup::{FrameTree, RecordingSetup, Writer, joint_names, nanos, sec_nsec};
use super::snapshot::Snapshot;
use crate::sim::capture::CpuFrame;
use crate::vision::CameraCalibration as Calibration;

/// The separator between a schema's message and the definitions it uses.
const SEPARATOR: &str =
    "================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";

/// A `ros2msg` schema: the message's definition, then those it uses.
fn definition(main: &str, used: &[&str]) -> String {
    let mut text = main.to_string();
    for part in used {
        text.push_str(SEPARATOR);
        text.push_str(part);
    }
    text
}

fn image_schema() -> String {
    definition(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
        &[HEADER, TIME],
    )
}

fn camera_info_schema() -> String {
    definition(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
        &[
            HEADER,
            TIME,
            "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        ],
    )
}

fn joint_state_schema() -> String {
    definition(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        &[HEADER, TIME],
    )
}

fn tf_schema() -> String {
    definition(
        "geometry_msgs/TransformStamped[] transforms\n",
        &[
            "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
            HEADER,
            TIME,
            "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
            "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
        ],
    )
}

fn float64_schema() -> String {
    "float64 data\n".to_string()
}

/// A CDR (little-endian, plain) message being written.
pub struct Cdr(Vec<u8>);

impl Cdr {
    /// An empty message with its encapsulation header.
    pub fn new(capacity: usize) -> Self {
        Self::reuse(Vec::with_capacity(capacity + 4))
    }

    /// An empty message written into `buffer` (its old bytes dropped, its room kept).
    pub fn reuse(mut buffer: Vec<u8>) -> Self {
        buffer.clear();
        buffer.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self(buffer)
    }

    /// Pads to a multiple of `n` bytes from the body's start (after the header).
    fn align(&mut self, n: usize) {
        let pad = (n - (self.0.len() - 4) % n) % n;
        self.0.resize(self.0.len() + pad, 0);
    }

    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }

    fn f64_sequence(&mut self, values: &[f64]) {
        self.u32(values.len() as u32);
        values.iter().for_each(|&v| self.f64(v));
    }

    fn f64_array(&mut self, values: &[f64]) {
        values.iter().for_each(|&v| self.f64(v));
    }

    fn header(&mut self, time: f64, frame: &str) {
        let (sec, nsec) = sec_nsec(time);
        self.i32(sec as i32);
        self.u32(nsec);
        self.string(frame);
    }

    /// The bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        self.0
    }
}

/// A CDR channel with a `ros2msg` schema.
fn channel(context: &Arc<Context>, topic: &str, name: &str, schema: String) -> Arc<RawChannel> {
    context
        .channel_builder(topic)
        .message_encoding("cdr")
        .schema(Schema::new(name, "ros2msg", schema.into_bytes()))
        .build_raw()
        .expect("a new context has no such topic")
}

fn log(channel: &RawChannel, message: &Cdr, time: f64) {
    channel.log_with_meta(
        &message.0,
        PartialMetadata {
            log_time: Some(nanos(time)),
        },
    );
}

/// The ROS 2 profile's channels.
pub struct Channels {
    /// The context the channels live in (they close with it).
    _context: Arc<Context>,
    /// Per camera: name, calibration, image and camera_info channels.
    cameras: Vec<(String, Calibration, Arc<RawChannel>, Arc<RawChannel>)>,
    joint_states: Arc<RawChannel>,
    estimates: Arc<RawChannel>,
    commands: Vec<Arc<RawChannel>>,
    tf: Arc<RawChannel>,
    joint_names: Vec<String>,
    tree: FrameTree,
    /// The image message's buffer, kept from one image to the next (a frame's 1.9 MB).
    image_buffer: Vec<u8>,
}

impl Channels {
    /// The channels of a run, in `context`.
    pub fn new(context: &Arc<Context>, setup: &RecordingSetup) -> Self {
        let robot = &setup.robot;
        let cameras = setup
            .cameras
            .iter()
            .map(|(name, calibration)| {
                (
                    name.clone(),
                    calibration.clone(),
                    channel(
                        context,
                        &format!("/{name}/robot/image_raw"),
                        "sensor_msgs/msg/Image",
                        image_schema(),
                    ),
                    channel(
                        context,
                        &format!("/{name}/robot/camera_info"),
                        "sensor_msgs/msg/CameraInfo",
                        camera_info_schema(),
                    ),
                )
            })
            .collect();
        let joint_names = joint_names(robot);
        Self {
            _context: Arc::clone(context),
            cameras,
            joint_states: channel(
                context,
                "/robot/joint_states",
                "sensor_msgs/msg/JointState",
                joint_state_schema(),
            ),
            estimates: channel(
                context,
                "/robot/joint_estimates",
                "sensor_msgs/msg/JointState",
                joint_state_schema(),
            ),
            commands: joint_names
                .iter()
                .map(|name| {
                    channel(
                        context,
                        &format!("/robot/{name}_position_controller/command"),
                        "std_msgs/msg/Float64",
                        float64_schema(),
                    )
                })
                .collect(),
            tf: channel(context, "/tf", "tf2_msgs/msg/TFMessage", tf_schema()),
            joint_names,
            tree: FrameTree::new(setup),
            image_buffer: Vec::new(),
        }
    }

    fn joint_state(&self, time: f64, names: &[&str], positions: &[f64]) -> Cdr {
        let mut m = Cdr::new(64 + 16 * names.len());
        m.header(time, "");
        m.u32(names.len() as u32);
        names.iter().for_each(|n| m.string(n));
        m.f64_sequence(positions);
        m.f64_sequence(&[]);
        m.f64_sequence(&[]);
        m
    }
}

/// One `geometry_msgs/TransformStamped`.
fn transform(m: &mut Cdr, time: f64, parent: &str, child: &str, pose: &Isometry3<f64>) {
    m.header(time, parent);
    m.string(child);
    let t = pose.translation.vector;
    let q = pose.rotation;
    m.f64_array(&[t.x, t.y, t.z, q.i, q.j, q.k, q.w]);
}

impl Writer for Channels {
    fn images(&mut self, pair: &[CpuFrame]) {
        for frame in pair {
            let Some((name, _, image, _)) = self.cameras.get(frame.camera) else {
                continue;
            };
            let mut m = Cdr::reuse(std::mem::take(&mut self.image_buffer));
            m.header(frame.time, name);
            m.u32(frame.height);
            m.u32(frame.width);
            m.string("rgb8");
            m.u8(0);
            m.u32(frame.width * 3);
            m.u32(frame.width * frame.height * 3);
            let start = m.0.len();
            m.0.resize(start + frame.rgba.len() / 4 * 3, 0);
            frame.write_rgb(&mut m.0[start..], false);
            log(image, &m, frame.time);
            self.image_buffer = m.into_bytes();
        }
    }

    fn row(&mut self, s: &Snapshot) {
        let row = s.row;
        let t = row.time;
        for (name, c, _, info) in &self.cameras {
            // ROS puts pixel centres on whole numbers: half a pixel left and up of ours.
            let (cx, cy) = (c.cx - 0.5, c.cy - 0.5);
            let mut m = Cdr::new(400);
            m.header(t, name);
            m.u32(c.height);
            m.u32(c.width);
            m.string("plumb_bob");
            m.f64_sequence(&[0.0; 5]);
            m.f64_array(&[c.fx, 0.0, cx, 0.0, c.fy, cy, 0.0, 0.0, 1.0]);
            m.f64_array(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
            m.f64_array(&[c.fx, 0.0, cx, 0.0, 0.0, c.fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]);
            m.u32(0);
            m.u32(0);
            [0, 0, 0, 0].iter().for_each(|&v| m.u32(v));
            m.u8(0);
            log(info, &m, t);
        }
        let names: Vec<&str> = self.joint_names.iter().map(String::as_str).collect();
        log(
            &self.joint_states,
            &self.joint_state(t, &names, &row.truth),
            t,
        );
        if s.estimate().is_some() {
            let (est_names, q): (Vec<&str>, Vec<f64>) = (0..names.len())
                .filter_map(|i| Some((names[i], s.estimated_angle(i)?)))
                .unzip();
            log(&self.estimates, &self.joint_state(t, &est_names, &q), t);
        }
        for (channel, &angle) in self.commands.iter().zip(&row.commanded) {
            let mut m = Cdr::new(8);
            m.f64(angle);
            log(channel, &m, t);
        }
        let frames = self.tree.edges(s);
        let mut m = Cdr::new(128 * frames.len());
        m.u32(frames.len() as u32);
        for (parent, child, pose) in &frames {
            transform(&mut m, t, parent, child, pose);
        }
        log(&self.tf, &m, t);
    }
}
