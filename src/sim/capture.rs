//! The Capture stage: two cameras render into image targets, and each captured frame is read back
//! to the CPU, tagged with the camera, the frame number and the sim time of the state it shows.
//!
//! Pairing: a capture is requested in `PostUpdate`, after the update's physics steps, so the frame
//! renders the state at the clock's time at that moment, which is what it is tagged with. Bevy's
//! readback arrives one or more updates later; each request is read back exactly once
//! (`ReadbackOnce`) and in order, so a FIFO of (frame, time) per camera tags every arrival. A frame
//! is never paired with another state, however late it comes. A pair is handed on to the pipeline
//! at a fixed number of steps after its instant ([`SimClock::handover_step`]), not when it happens
//! to come back, so that how fast the machine renders does not change what the pipeline computes.

use std::collections::VecDeque;

use bevy::camera::RenderTarget;
use bevy::platform::time::Instant;
use bevy::prelude::*;
use bevy::render::gpu_readback::{ReadbackComplete, ReadbackOnce};
use bevy::render::render_resource::{PipelineCache, TextureFormat, TextureUsages};
use bevy::render::view::{DebandDither, Msaa, Tonemapping};
use bevy::render::{ExtractSchedule, MainWorld, RenderApp};

use super::clock::SimClock;
use super::frame::{robot_to_bevy_point, robot_to_bevy_vector};
use super::restart::{Restart, RestartSet};
use crate::PipelineStage;
use crate::vision::{CameraCalibration, CameraSpec};

/// One camera image on the CPU.
#[derive(Clone, Debug, PartialEq)]
pub struct CpuFrame {
    /// Index of the camera in the rig.
    pub camera: usize,
    /// Capture number, the same for both frames of a pair.
    pub frame: u64,
    /// Sim time (s) of the arm state the frame shows.
    pub time: f64,
    /// The physics step that ended on that state (see [`SimClock::handover_step`]).
    pub step: u64,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// RGBA8 pixels (sRGB), row by row from the top, rows unpadded: `width * height * 4` bytes;
    /// shared, so that a recording takes the frame without a copy.
    pub rgba: std::sync::Arc<Vec<u8>>,
}

impl CpuFrame {
    /// Writes the pixels into `out` as RGB (or BGR), three bytes a pixel, alpha left out; `out`
    /// holds `width * height * 3` bytes.
    pub fn write_rgb(&self, out: &mut [u8], bgr: bool) {
        let pixels = out.chunks_exact_mut(3).zip(self.rgba.chunks_exact(4));
        match bgr {
            true => pixels.for_each(|(o, p)| {
                o[0] = p[2];
                o[1] = p[1];
                o[2] = p[0];
            }),
            false => pixels.for_each(|(o, p)| o.copy_from_slice(&p[..3])),
        }
    }
}

/// The cameras and their calibrations, derived from the same specs.
#[derive(Resource, Clone, Debug)]
pub struct CameraRig {
    /// How each camera is placed and what it renders.
    pub specs: Vec<CameraSpec>,
    /// The calibration of each camera.
    pub calibrations: Vec<CameraCalibration>,
}

impl CameraRig {
    /// A rig from camera specs.
    pub fn new(specs: Vec<CameraSpec>) -> Self {
        let calibrations = specs.iter().map(CameraSpec::calibration).collect();
        Self {
            specs,
            calibrations,
        }
    }
}

/// A capture camera entity.
#[derive(Component, Clone, Debug)]
pub struct CaptureCamera {
    /// Index in the rig.
    pub index: usize,
    /// The image it renders into.
    pub image: Handle<Image>,
}

/// Frames in flight and frame pairs that have arrived.
#[derive(Resource, Debug, Default)]
pub struct CaptureQueue {
    next_frame: u64,
    last_capture_index: Option<u64>,
    /// Per camera: (frame, time, step, wall instant of the request) of requests not yet read back.
    pending: Vec<VecDeque<(u64, f64, u64, Instant)>>,
    /// Per camera: how many of the oldest pending requests belong to a run since restarted; their
    /// readbacks are dropped as they come.
    stale: Vec<usize>,
    /// Per camera: frames read back and waiting for their partner.
    unpaired: Vec<VecDeque<CpuFrame>>,
    /// Complete pairs not yet taken by the Capture stage, oldest first.
    pub arrived: VecDeque<Vec<CpuFrame>>,
    /// Frame pairs completed so far.
    pub pairs_completed: u64,
    /// Frames dropped because they arrived out of order (should stay 0).
    pub dropped: u64,
    /// Wall-clock timings of the frames read back so far.
    pub timings: CaptureTimings,
    /// Before the first capture, until [`CaptureQueue::cameras_ready`]: the cameras render every
    /// update and nothing is read back; the front ends hold sim time short of the first capture
    /// instant meanwhile. Bevy loads its shaders in the background, and a frame drawn before
    /// they are in comes back blank (seen in the window at every start, and headless under load).
    pub warming_up: bool,
    /// Updates in a row in which render pipelines were asked for and none waited, as the render
    /// world last saw it.
    pipelines_idle: u32,
    /// Updates before the first capture in which the pipelines were not ready.
    warm_up_updates: u32,
}

/// Updates the cameras warm up at most; then they capture anyway, with a warning.
pub const MAX_WARM_UP_UPDATES: u32 = 1000;

/// Where capture time goes, summed over the frames read back (wall clock).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CaptureTimings {
    /// Frames read back.
    pub frames: u64,
    /// Seconds from each request to its readback's arrival on the CPU: rendering, the copy into
    /// the readback buffer and its mapping, and the updates in between.
    pub request_to_arrival_s: f64,
    /// Seconds spent stripping row padding into the frame's own buffer.
    pub copy_s: f64,
}

impl CaptureQueue {
    /// Capture requests made so far: the number of rendered frames per camera.
    pub fn frames_requested(&self) -> u64 {
        self.next_frame
    }

    /// Requests still waiting for their readback.
    pub fn in_flight(&self) -> usize {
        self.pending.iter().map(VecDeque::len).sum()
    }

    /// Forgets the frames of the run so far, for a restart: those not back yet are dropped as
    /// they come, the others at once; the capture count starts again.
    pub fn forget(&mut self) {
        self.stale = self.pending.iter().map(VecDeque::len).collect();
        self.unpaired.iter_mut().for_each(VecDeque::clear);
        self.arrived.clear();
        self.last_capture_index = None;
        self.next_frame = 0;
    }

    /// Whether every render pipeline asked for was ready through two updates in a row, so that
    /// a frame drawn now shows the whole scene.
    pub fn cameras_ready(&self) -> bool {
        self.pipelines_idle >= 2
    }

    /// The one rule for when sim time may advance: whether it must stay short of physics step
    /// `step` ([`CaptureQueue::missing_by`] or [`CaptureQueue::warming_holds`]). Front ends
    /// render without advancing sim time meanwhile.
    pub fn holds(&self, clock: &SimClock, step: u64) -> bool {
        self.missing_by(clock, step) || self.warming_holds(clock, step)
    }

    /// Whether cameras still warming up hold sim time short of `step`: it would reach the first
    /// capture instant after the clock's.
    pub fn warming_holds(&self, clock: &SimClock, step: u64) -> bool {
        self.warming_up && step >= clock.step + clock.steps_to_capture()
    }

    /// Whether a frame pair due at the Capture stage of physics step `step` (see
    /// [`SimClock::handover_step`]) has not come back yet.
    pub fn missing_by(&self, clock: &SimClock, step: u64) -> bool {
        self.pending.iter().enumerate().any(|(c, pending)| {
            pending
                .iter()
                .skip(self.stale.get(c).copied().unwrap_or(0))
                .any(|&(_, _, s, _)| clock.handover_step(s) <= step)
        })
    }
}

/// The frame pairs the Capture stage handed on in this step, for Segment and after.
#[derive(Resource, Debug, Default)]
pub struct CurrentFrames {
    /// Pairs (one frame per camera, in rig order), oldest first.
    pub pairs: Vec<Vec<CpuFrame>>,
}

/// Renders the rig's cameras at the scenario's capture rate and reads the frames back.
pub struct CapturePlugin {
    /// The cameras.
    pub specs: Vec<CameraSpec>,
}

impl Plugin for CapturePlugin {
    fn build(&self, app: &mut App) {
        // Without a render world nothing reports on pipelines, and nothing waits for them.
        let renders = app.get_sub_app(RenderApp).is_some();
        app.insert_resource(CameraRig::new(self.specs.clone()))
            .insert_resource(CaptureQueue {
                pending: vec![VecDeque::new(); self.specs.len()],
                stale: vec![0; self.specs.len()],
                unpaired: vec![VecDeque::new(); self.specs.len()],
                warming_up: renders,
                ..default()
            })
            .init_resource::<CurrentFrames>()
            .add_systems(Startup, spawn_capture_cameras)
            .add_systems(Restart, forget_frames.in_set(RestartSet::Clear))
            .add_systems(PostUpdate, request_capture)
            .add_systems(
                FixedUpdate,
                take_arrived_frames.in_set(PipelineStage::Capture),
            );
        if let Some(render) = app.get_sub_app_mut(RenderApp) {
            render.add_systems(ExtractSchedule, report_pipelines);
        }
    }
}

/// Forgets the frames of the run before a restart (see [`CaptureQueue::forget`]).
fn forget_frames(mut queue: ResMut<CaptureQueue>, mut current: ResMut<CurrentFrames>) {
    queue.forget();
    *current = CurrentFrames::default();
}

/// Tells the main world whether a render pipeline waits (for a shader still loading, say); an
/// update before any pipeline was asked for does not count as idle.
fn report_pipelines(cache: Res<PipelineCache>, mut main: ResMut<MainWorld>) {
    if let Some(mut queue) = main.get_resource_mut::<CaptureQueue>() {
        let asked = cache.pipelines().next().is_some();
        queue.pipelines_idle = match cache.waiting_pipelines().next() {
            None if asked => queue.pipelines_idle.saturating_add(1),
            _ => 0,
        };
    }
}

/// The Bevy transform of a camera spec: looking along `look`, with `up` up.
pub fn camera_transform(spec: &CameraSpec) -> Transform {
    let position = nalgebra::Point3::from(spec.position);
    Transform::from_translation(robot_to_bevy_point(&position)).looking_to(
        robot_to_bevy_vector(&nalgebra::Vector3::from(spec.look)),
        robot_to_bevy_vector(&nalgebra::Vector3::from(spec.up)),
    )
}

fn spawn_capture_cameras(
    mut commands: Commands,
    rig: Res<CameraRig>,
    mut images: ResMut<Assets<Image>>,
) {
    for (index, spec) in rig.specs.iter().enumerate() {
        let mut image =
            Image::new_target_texture(spec.width, spec.height, TextureFormat::Rgba8UnormSrgb, None);
        // Readback copies out of the texture.
        image.texture_descriptor.usage |= TextureUsages::COPY_SRC;
        let handle = images.add(image);
        commands
            .spawn((
                Name::new(spec.name.clone()),
                CaptureCamera {
                    index,
                    image: handle.clone(),
                },
                Camera3d::default(),
                Camera {
                    is_active: false,
                    order: -1 - index as isize,
                    ..default()
                },
                RenderTarget::from(handle),
                Projection::Perspective(PerspectiveProjection {
                    fov: spec.vertical_fov() as f32,
                    aspect_ratio: spec.width as f32 / spec.height as f32,
                    near: spec.near as f32,
                    far: spec.far as f32,
                    ..default()
                }),
                Msaa::Off,
                Tonemapping::None,
                DebandDither::Disabled,
                camera_transform(spec),
            ))
            .observe(on_readback);
    }
}

/// After the update's physics steps: if a capture instant has passed since the last capture,
/// render both cameras this update and ask for their readback; otherwise keep them off.
pub fn request_capture(
    mut commands: Commands,
    clock: Res<SimClock>,
    mut queue: ResMut<CaptureQueue>,
    mut cameras: Query<(Entity, &CaptureCamera, &mut Camera)>,
) {
    let index = clock.capture_index();
    let due = index > queue.last_capture_index.unwrap_or(0);
    let unready = queue.next_frame == 0 && !queue.cameras_ready();
    if unready && queue.warm_up_updates == MAX_WARM_UP_UPDATES {
        warn!("render pipelines still wait after {MAX_WARM_UP_UPDATES} updates: capturing anyway");
    }
    queue.warming_up = unready && queue.warm_up_updates < MAX_WARM_UP_UPDATES;
    if unready {
        queue.warm_up_updates = queue.warm_up_updates.saturating_add(1);
    }
    let active = due || queue.warming_up;
    for (_, _, mut camera) in &mut cameras {
        if camera.is_active != active {
            camera.is_active = active;
        }
    }
    if !due {
        return;
    }
    queue.last_capture_index = Some(index);
    let frame = queue.next_frame;
    queue.next_frame += 1;
    let time = clock.time();
    for (entity, capture, _) in &cameras {
        queue.pending[capture.index].push_back((frame, time, clock.step, Instant::now()));
        commands
            .entity(entity)
            .insert(ReadbackOnce::texture(capture.image.clone()));
    }
}

/// Tags an arrived readback with its request, strips the row padding, and pairs it.
fn on_readback(
    event: On<ReadbackComplete>,
    cameras: Query<&CaptureCamera>,
    rig: Res<CameraRig>,
    mut queue: ResMut<CaptureQueue>,
) {
    let Ok(camera) = cameras.get(event.entity) else {
        return;
    };
    let spec = &rig.specs[camera.index];
    let arrived = Instant::now();
    let Some((frame, time, step, requested)) = queue.pending[camera.index].pop_front() else {
        warn!("{}: a readback arrived that was not asked for", spec.name);
        return;
    };
    if let Some(stale) = queue.stale.get_mut(camera.index).filter(|s| **s > 0) {
        *stale -= 1;
        return;
    }
    let Some(rgba) = strip_row_padding(&event.data, spec.width, spec.height) else {
        warn!(
            "{}: readback of {} bytes does not fit {}x{} RGBA",
            spec.name,
            event.data.len(),
            spec.width,
            spec.height
        );
        queue.dropped += 1;
        return;
    };
    let copied = Instant::now();
    queue.timings.frames += 1;
    queue.timings.request_to_arrival_s += (arrived - requested).as_secs_f64();
    queue.timings.copy_s += (copied - arrived).as_secs_f64();
    queue.unpaired[camera.index].push_back(CpuFrame {
        camera: camera.index,
        frame,
        time,
        step,
        width: spec.width,
        height: spec.height,
        rgba: rgba.into(),
    });
    pair_frames(&mut queue);
}

fn pair_frames(queue: &mut CaptureQueue) {
    loop {
        if queue.unpaired.iter().any(VecDeque::is_empty) {
            return;
        }
        let fronts: Vec<u64> = queue.unpaired.iter().map(|q| q[0].frame).collect();
        let oldest = *fronts.iter().min().expect("at least one camera");
        if fronts.iter().all(|&f| f == oldest) {
            let pair = queue
                .unpaired
                .iter_mut()
                .map(|q| q.pop_front().expect("checked non-empty"))
                .collect();
            queue.arrived.push_back(pair);
            queue.pairs_completed += 1;
        } else {
            // A partner never came (it cannot, readbacks are in order): drop the orphan.
            for q in &mut queue.unpaired {
                if q[0].frame == oldest {
                    q.pop_front();
                    queue.dropped += 1;
                }
            }
        }
    }
}

/// Bevy pads every row of a readback to a multiple of 256 bytes; returns the unpadded pixels.
pub fn strip_row_padding(data: &[u8], width: u32, height: u32) -> Option<Vec<u8>> {
    let row = width as usize * 4;
    let padded = row.div_ceil(256) * 256;
    if height == 0 || data.len() < padded * (height as usize - 1) + row {
        return None;
    }
    let mut out = Vec::with_capacity(row * height as usize);
    for y in 0..height as usize {
        out.extend_from_slice(&data[y * padded..y * padded + row]);
    }
    Some(out)
}

/// The Capture stage: hands on to Segment the pairs that have come back and are due at this step
/// ([`SimClock::handover_step`]), oldest first.
pub fn take_arrived_frames(
    clock: Res<SimClock>,
    mut queue: ResMut<CaptureQueue>,
    mut current: ResMut<CurrentFrames>,
) {
    current.pairs.clear();
    while queue
        .arrived
        .front()
        .is_some_and(|pair| clock.handover_step(pair[0].step) <= clock.step)
    {
        current.pairs.extend(queue.arrived.pop_front());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_is_stripped_and_short_buffers_refused() {
        // 100 px wide: 400 bytes a row, padded to 512.
        let mut data = vec![0u8; 512 * 2];
        data[0] = 1;
        data[399] = 2;
        data[512] = 3;
        data[512 + 399] = 4;
        let out = strip_row_padding(&data, 100, 2).unwrap();
        assert_eq!(out.len(), 800);
        assert_eq!((out[0], out[399], out[400], out[799]), (1, 2, 3, 4));
        assert!(strip_row_padding(&data[..700], 100, 2).is_none());
    }

    #[test]
    fn orphans_are_dropped_and_pairs_kept_in_order() {
        let frame = |camera, frame| CpuFrame {
            camera,
            frame,
            time: frame as f64,
            step: frame,
            width: 1,
            height: 1,
            rgba: vec![0; 4].into(),
        };
        let mut q = CaptureQueue {
            pending: vec![VecDeque::new(); 2],
            unpaired: vec![VecDeque::new(); 2],
            ..default()
        };
        q.unpaired[0].extend([frame(0, 0), frame(0, 1)]);
        q.unpaired[1].extend([frame(1, 1)]);
        pair_frames(&mut q);
        assert_eq!(q.pairs_completed, 1);
        assert_eq!(q.dropped, 1);
        assert_eq!(q.arrived[0][0].frame, 1);
        assert_eq!(q.arrived[0][1].frame, 1);
    }
}
