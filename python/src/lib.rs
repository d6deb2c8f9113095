//! `armsight._armsight`: the headless simulator ([`armsight::headless::Stepper`]) behind a Python
//! class. Bevy's app is not `Send`, so each `Sim` owns a thread that builds the app and runs every
//! call on it; calls reach it as closures over a channel, with the GIL released while they run.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use armsight::data_file::DataFileError;
use armsight::headless::{self, RunError, SimOptions, Stepper};
use armsight::recording::{Profile, RecordingError, RecordingOptions};
use armsight::robot::query;
use armsight::scenario::ScenarioError;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

/// A call run on the owner thread.
type Job = Box<dyn FnOnce(&mut Stepper) + Send>;

/// How often a waiting call looks for Ctrl+C.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// What the owner thread tells the `Sim` once its app is built.
struct Facts {
    scenario: String,
    joint_names: Vec<String>,
    limits: Vec<(f64, f64)>,
    velocities: Vec<f64>,
    camera_names: Vec<String>,
    dt: f64,
    steps_per_capture: u64,
    has_target: bool,
    capture: bool,
    stop: Arc<AtomicBool>,
}

/// The text of a panic's payload.
fn panic_text(payload: Box<dyn std::any::Any + Send>) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic without a message".into())
}

/// The message of a panic on a `Sim`'s thread, once one happened.
fn panic_message(slot: &Mutex<Option<String>>) -> Option<String> {
    slot.lock().ok().and_then(|p| p.clone())
}

/// A run error as the Python exception a user expects: missing files as `FileNotFoundError`,
/// bad input as `ValueError`, each with the command line's one-line message.
fn py_error(error: RunError) -> PyErr {
    let message = error.to_string();
    let missing = |e: &DataFileError| matches!(e, DataFileError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound);
    match &error {
        RunError::Robot(e) | RunError::Scenario(ScenarioError::File(e)) if missing(e) => {
            PyFileNotFoundError::new_err(message)
        }
        RunError::Scenario(ScenarioError::Unknown(name))
            if name.contains(std::path::MAIN_SEPARATOR) || name.ends_with(".ron") =>
        {
            PyFileNotFoundError::new_err(message)
        }
        RunError::Stopped => PyKeyboardInterrupt::new_err(message),
        RunError::NoFrame(_) => PyRuntimeError::new_err(message),
        RunError::OutDir { .. }
        | RunError::Report(_)
        | RunError::Frame { .. }
        | RunError::Recording(RecordingError::File { .. } | RecordingError::Foxglove { .. }) => {
            PyOSError::new_err(message)
        }
        _ => PyValueError::new_err(message),
    }
}

/// One simulated scenario: the arm, its two cameras and armsight's whole pipeline, stepped in
/// sim time from Python. See the package's documentation for every method.
#[pyclass(module = "armsight._armsight")]
struct Sim {
    jobs: Option<mpsc::Sender<Job>>,
    thread: Option<JoinHandle<()>>,
    /// Set by the owner thread when a call panicked: the message.
    panicked: Arc<Mutex<Option<String>>>,
    facts: Facts,
}

impl Sim {
    /// Runs `f` on the owner thread and waits for it with the GIL released; with `interruptible`,
    /// Ctrl+C stops it after the physics step in progress and raises `KeyboardInterrupt`.
    fn call<R: Send + 'static>(
        &mut self,
        py: Python<'_>,
        interruptible: bool,
        f: impl FnOnce(&mut Stepper) -> Result<R, RunError> + Send + 'static,
    ) -> PyResult<R> {
        let jobs = self.jobs.as_ref().ok_or_else(|| self.unusable())?;
        let (reply, mut answer) = mpsc::channel();
        let job: Job = Box::new(move |stepper| {
            let _ = reply.send(f(stepper));
        });
        if jobs.send(job).is_err() {
            return Err(self.broken());
        }
        let mut interrupt = None;
        loop {
            // The receiver goes into the GIL-free closure and comes back (it is not `Sync`).
            let (received, back) = py.detach(move || (answer.recv_timeout(SIGNAL_POLL), answer));
            answer = back;
            match received {
                Ok(result) => {
                    self.facts.stop.store(false, Ordering::SeqCst);
                    return match interrupt {
                        Some(e) => Err(e),
                        None => result.map_err(py_error),
                    };
                }
                Err(RecvTimeoutError::Timeout) => {
                    if interruptible
                        && interrupt.is_none()
                        && let Err(e) = py.check_signals()
                    {
                        self.facts.stop.store(true, Ordering::SeqCst);
                        interrupt = Some(e);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => return Err(self.broken()),
            }
        }
    }

    /// The error of a `Sim` that was closed or broke.
    fn unusable(&self) -> PyErr {
        match panic_message(&self.panicked) {
            Some(message) => PyRuntimeError::new_err(format!(
                "this Sim broke earlier (armsight panicked: {message}) and can no longer be used"
            )),
            None => PyValueError::new_err("this Sim is closed"),
        }
    }

    /// The owner thread has gone (a panic): the `Sim` refuses further use.
    fn broken(&mut self) -> PyErr {
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        let message =
            panic_message(&self.panicked).unwrap_or_else(|| "the simulation thread ended".into());
        PyRuntimeError::new_err(format!(
            "armsight panicked: {message}; this Sim can no longer be used"
        ))
    }

    fn needs_capture(&self, what: &str) -> PyResult<()> {
        match self.facts.capture {
            true => Ok(()),
            false => Err(PyRuntimeError::new_err(format!(
                "{what}: this Sim was made with capture=False, so the cameras do not render"
            ))),
        }
    }

    /// Ends the owner thread, dropping the app there.
    fn shut(&mut self) {
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// A float vector as a 1-D numpy array.
fn array<'py>(py: Python<'py>, values: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, values)
}

/// A frame's pixels as RGB (or BGR), row by row: three bytes a pixel, its alpha left out.
fn rgb_of(frame: &armsight::sim::capture::CpuFrame, bgr: bool) -> Vec<u8> {
    let mut out = vec![0; frame.rgba.len() / 4 * 3];
    frame.write_rgb(&mut out, bgr);
    out
}

/// A 3-vector from a Python sequence, or a `ValueError` naming `what`.
fn point(what: &str, value: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let values: Vec<f64> = value
        .extract()
        .map_err(|_| PyValueError::new_err(format!("{what} must be three numbers (x, y, z)")))?;
    <[f64; 3]>::try_from(values.as_slice()).map_err(|_| {
        PyValueError::new_err(format!(
            "{what} must be three numbers (x, y, z), got {}",
            values.len()
        ))
    })
}

/// A path-like or string argument as text.
fn path_text(value: &Bound<'_, PyAny>, what: &str) -> PyResult<String> {
    let path: PathBuf = value.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "{what} must be a name or a path (str or os.PathLike)"
        ))
    })?;
    Ok(path.to_string_lossy().into_owned())
}

#[pymethods]
impl Sim {
    #[new]
    #[pyo3(signature = (scenario = None, robot = None, capture = true))]
    fn new(
        py: Python<'_>,
        scenario: Option<&Bound<'_, PyAny>>,
        robot: Option<&Bound<'_, PyAny>>,
        capture: bool,
    ) -> PyResult<Self> {
        let options = SimOptions {
            scenario: match scenario {
                Some(s) => path_text(s, "scenario")?,
                None => "vision1".into(),
            },
            robot: robot
                .map(|r| path_text(r, "robot").map(PathBuf::from))
                .transpose()?,
            capture,
            verbose: false,
            keep_rows: Some(headless::KEPT_ROWS),
        };
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (built, facts) = mpsc::channel::<Result<Facts, RunError>>();
        let panicked = Arc::new(Mutex::new(None));
        let panic_slot = Arc::clone(&panicked);
        let thread = std::thread::Builder::new()
            .name("armsight-sim".into())
            .spawn(move || {
                let made = catch_unwind(AssertUnwindSafe(|| Stepper::new(&options)));
                let mut stepper = match made {
                    Ok(Ok(stepper)) => stepper,
                    Ok(Err(e)) => {
                        let _ = built.send(Err(e));
                        return;
                    }
                    Err(payload) => {
                        *panic_slot.lock().unwrap_or_else(|p| p.into_inner()) =
                            Some(panic_text(payload));
                        return;
                    }
                };
                let robot = stepper.robot();
                let scenario = stepper.scenario();
                let _ = built.send(Ok(Facts {
                    scenario: scenario.name.clone(),
                    joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
                    limits: robot.joints.iter().map(|j| j.limits).collect(),
                    velocities: robot.joints.iter().map(|j| j.velocity).collect(),
                    camera_names: stepper.camera_names().to_vec(),
                    dt: scenario.timestep(),
                    steps_per_capture: scenario.steps_per_capture(),
                    has_target: scenario.target.is_some(),
                    capture: stepper.captures(),
                    stop: stepper.stop_flag(),
                }));
                while let Ok(job) = inbox.recv() {
                    if let Err(payload) = catch_unwind(AssertUnwindSafe(|| job(&mut stepper))) {
                        *panic_slot.lock().unwrap_or_else(|p| p.into_inner()) =
                            Some(panic_text(payload));
                        // Its state is unknown: leaked, not dropped.
                        std::mem::forget(stepper);
                        return;
                    }
                }
            })
            .map_err(|e| PyRuntimeError::new_err(format!("cannot start a thread: {e}")))?;
        match py.detach(move || facts.recv()) {
            Ok(Ok(facts)) => Ok(Self {
                jobs: Some(jobs),
                thread: Some(thread),
                panicked,
                facts,
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(py_error(e))
            }
            Err(_) => {
                let _ = thread.join();
                let message = panic_message(&panicked)
                    .unwrap_or_else(|| "the simulation thread ended".into());
                Err(PyRuntimeError::new_err(format!(
                    "armsight panicked while building the simulation: {message}"
                )))
            }
        }
    }

    /// Ends the simulation and frees it; idempotent.
    fn close(&mut self, py: Python<'_>) {
        py.detach(|| self.shut());
    }

    /// Whether `close()` was called (or the Sim broke).
    #[getter]
    fn closed(&self) -> bool {
        self.jobs.is_none()
    }

    fn __enter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&mut self, py: Python<'_>, _args: &Bound<'_, PyTuple>) -> bool {
        self.close(py);
        false
    }

    fn __repr__(&self) -> String {
        format!(
            "armsight.Sim(scenario={:?}, capture={}{})",
            self.facts.scenario,
            if self.facts.capture { "True" } else { "False" },
            if self.jobs.is_none() { ", closed" } else { "" }
        )
    }

    /// The scenario's name.
    #[getter]
    fn scenario(&self) -> String {
        self.facts.scenario.clone()
    }

    /// The joints' names, in order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.facts.joint_names.clone()
    }

    /// Each joint's limits (rad), (lower, upper).
    #[getter]
    fn joint_limits(&self) -> Vec<(f64, f64)> {
        self.facts.limits.clone()
    }

    /// Each joint's speed limit (rad/s).
    #[getter]
    fn joint_velocity_limits(&self) -> Vec<f64> {
        self.facts.velocities.clone()
    }

    /// The cameras' names, in order (empty without capture).
    #[getter]
    fn camera_names(&self) -> Vec<String> {
        self.facts.camera_names.clone()
    }

    /// The physics timestep (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.facts.dt
    }

    /// Physics steps between two frame pairs.
    #[getter]
    fn steps_per_frame(&self) -> u64 {
        self.facts.steps_per_capture
    }

    /// Whether the scenario has a target.
    #[getter]
    fn has_target(&self) -> bool {
        self.facts.has_target
    }

    /// Whether the cameras render.
    #[getter]
    fn capture(&self) -> bool {
        self.facts.capture
    }

    /// Sim time (s).
    #[getter]
    fn time(&mut self, py: Python<'_>) -> PyResult<f64> {
        self.call(py, false, |s| Ok(s.time()))
    }

    /// Physics steps since the start (or the last reset).
    #[getter]
    fn physics_step(&mut self, py: Python<'_>) -> PyResult<u64> {
        self.call(py, false, |s| Ok(s.clock().step))
    }

    /// The number of the newest frame pair (the `NNNNNN` of `armsight run --save-frames`'s
    /// `cameraK_NNNNNN.png`), or None before the first; it counts from 0 at each reset.
    #[getter]
    fn frame(&mut self, py: Python<'_>) -> PyResult<Option<u64>> {
        self.call(py, false, |s| Ok(s.newest_frame().map(|(frame, _)| frame)))
    }

    /// Frame pairs estimated since the start (or the last reset).
    #[getter]
    fn frames_processed(&mut self, py: Python<'_>) -> PyResult<u64> {
        self.call(py, false, |s| Ok(s.frames_processed()))
    }

    /// Sim time (s) the newest frame pair shows, or None before the first.
    #[getter]
    fn frame_time(&mut self, py: Python<'_>) -> PyResult<Option<f64>> {
        self.call(py, false, |s| Ok(s.newest_frame().map(|(_, time)| time)))
    }

    /// Records the run from now on into an MCAP file (replaced if it exists): Foxglove's schemas
    /// (`profile="foxglove"`) or ROS 2's (`"ros2"`), the images of every `images_every`-th frame
    /// pair; `live="host:port"` also serves it to the Foxglove app. A reset ends the recording.
    #[pyo3(signature = (path = None, profile = "foxglove", images_every = 1, live = None))]
    fn record(
        &mut self,
        py: Python<'_>,
        path: Option<&Bound<'_, PyAny>>,
        profile: &str,
        images_every: i64,
        live: Option<String>,
    ) -> PyResult<()> {
        let mcap = path
            .map(|p| path_text(p, "path"))
            .transpose()?
            .map(PathBuf::from);
        if mcap.is_none() && live.is_none() {
            return Err(PyValueError::new_err(
                "record() needs a path, a live address, or both",
            ));
        }
        let profile = Profile::parse(profile).map_err(|e| PyValueError::new_err(e.to_string()))?;
        if images_every < 1 {
            return Err(PyValueError::new_err(format!(
                "images_every must be at least 1, got {images_every}"
            )));
        }
        let options = RecordingOptions {
            mcap,
            profile,
            images_every: images_every as u64,
            live,
        };
        self.call(py, false, move |s| s.record(&options))
    }

    /// Ends the recording, writing what is left; returns the file's path (None if none).
    fn stop_recording(&mut self, py: Python<'_>) -> PyResult<Option<String>> {
        let path = self.call(py, false, |s| s.stop_recording(None))?;
        Ok(path.map(|p| p.to_string_lossy().into_owned()))
    }

    /// Whether a recording is in progress.
    #[getter]
    fn recording(&mut self, py: Python<'_>) -> PyResult<bool> {
        self.call(py, false, |s| Ok(s.is_recording()))
    }

    /// The live server's port while one serves (see `record(live=...)`).
    #[getter]
    fn live_port(&mut self, py: Python<'_>) -> PyResult<Option<u16>> {
        self.call(py, false, |s| Ok(s.live_port()))
    }

    /// Starts the scenario again from its beginning.
    fn reset(&mut self, py: Python<'_>) -> PyResult<()> {
        self.call(py, false, |s| {
            s.reset();
            Ok(())
        })
    }

    /// Runs `n` physics steps.
    #[pyo3(signature = (n = 1))]
    fn step(&mut self, py: Python<'_>, n: i64) -> PyResult<()> {
        if n < 0 {
            return Err(PyValueError::new_err(format!(
                "n must be a number of physics steps, 0 or more, got {n}"
            )));
        }
        self.call(py, true, move |s| s.step_n(n as u64))
    }

    /// Steps to the next frame pair processed; returns the physics steps taken.
    fn step_frame(&mut self, py: Python<'_>) -> PyResult<u64> {
        self.call(py, true, |s| s.step_frame())
    }

    /// Both cameras' newest images, (height, width, 3) uint8, RGB (BGR with `bgr=True`).
    #[pyo3(signature = (bgr = false))]
    fn images<'py>(&mut self, py: Python<'py>, bgr: bool) -> PyResult<Bound<'py, PyTuple>> {
        self.needs_capture("images()")?;
        let frames = self.call(py, false, move |s| {
            let pair = s.newest_frames().ok_or_else(|| {
                RunError::Input("no frame pair yet: call step_frame() first".into())
            })?;
            // One thread per camera: the renderer is idle meanwhile.
            Ok(std::thread::scope(|scope| {
                let converting: Vec<_> = pair
                    .iter()
                    .map(|frame| {
                        scope.spawn(move || (rgb_of(frame, bgr), frame.height, frame.width))
                    })
                    .collect();
                converting
                    .into_iter()
                    .map(|c| c.join().expect("a conversion does not panic"))
                    .collect::<Vec<_>>()
            }))
        })?;
        let arrays = frames
            .into_iter()
            .map(|(rgb, h, w)| PyArray1::from_vec(py, rgb).reshape([h as usize, w as usize, 3]))
            .collect::<PyResult<Vec<_>>>()?;
        PyTuple::new(py, arrays)
    }

    /// Per camera: name, K (3x3), extrinsics (4x4, world to camera), width, height, position.
    fn cameras<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let calibrations = self.call(py, false, |s| Ok(s.cameras()))?;
        let list = PyList::empty(py);
        for (name, c) in self.facts.camera_names.iter().zip(calibrations) {
            let k = vec![c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0];
            let r = c.world_to_camera.matrix();
            let t = -(r * c.position.coords);
            let mut e = vec![0.0; 16];
            for i in 0..3 {
                for j in 0..3 {
                    e[i * 4 + j] = r[(i, j)];
                }
                e[i * 4 + 3] = t[i];
            }
            e[15] = 1.0;
            let d = PyDict::new(py);
            d.set_item("name", name)?;
            d.set_item("K", array(py, k).reshape([3, 3])?)?;
            d.set_item("extrinsics", array(py, e).reshape([4, 4])?)?;
            d.set_item("width", c.width)?;
            d.set_item("height", c.height)?;
            d.set_item(
                "position",
                array(py, c.position.coords.iter().copied().collect()),
            )?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// Drives the joints by hand towards `q` (rad); None hands them back to the scenario.
    #[pyo3(signature = (q))]
    fn command(&mut self, py: Python<'_>, q: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let angles: Option<Vec<f64>> = q
            .map(|q| {
                q.extract().map_err(|_| {
                    PyValueError::new_err("q must be a sequence of joint angles (rad), or None")
                })
            })
            .transpose()?;
        self.call(py, false, move |s| s.command(angles.as_deref()))
    }

    /// The joints' true state now: angles, velocities, commanded angles.
    fn joints<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let truth = self.call(py, false, |s| Ok(s.joints()))?;
        let d = PyDict::new(py);
        d.set_item("names", self.facts.joint_names.clone())?;
        d.set_item("angles", array(py, truth.angles))?;
        d.set_item("velocities", array(py, truth.rates))?;
        d.set_item("commanded", array(py, truth.commanded))?;
        Ok(d)
    }

    /// The recorded truth at a capture instant (default: the newest frame pair's).
    #[pyo3(signature = (time = None))]
    fn truth<'py>(&mut self, py: Python<'py>, time: Option<f64>) -> PyResult<Bound<'py, PyDict>> {
        let row = self.call(py, false, move |s| {
            let at = match time {
                Some(t) => t,
                None => s.newest_frame().map(|(_, time)| time).ok_or_else(|| {
                    RunError::Input("no frame pair yet: call step_frame() first".into())
                })?,
            };
            s.row_at(at).cloned().ok_or_else(|| {
                RunError::Input(format!(
                    "no row recorded at t = {at} s: rows are kept at the capture instants of the \
                     last {} frame pairs",
                    headless::KEPT_ROWS
                ))
            })
        })?;
        let d = PyDict::new(py);
        d.set_item("time", row.time)?;
        d.set_item("angles", array(py, row.truth))?;
        d.set_item("commanded", array(py, row.commanded))?;
        d.set_item("end_effector", array(py, row.end_effector.to_vec()))?;
        d.set_item("target", row.target.map(|t| array(py, t.to_vec())))?;
        Ok(d)
    }

    /// Where the target truly is now (world frame, m), or None without a target.
    fn target<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        let p = self.call(py, false, |s| Ok(s.target()))?;
        Ok(p.map(|p| array(py, p.to_vec())))
    }

    /// Holds the target at `xyz` (world frame, m); None gives it back to its path.
    #[pyo3(signature = (xyz))]
    fn set_target(&mut self, py: Python<'_>, xyz: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let p = xyz.map(|v| point("xyz", v)).transpose()?;
        self.call(py, false, move |s| s.set_target(p))
    }

    /// armsight's estimate from the newest frame pair: angles, sigma, residual; None before one.
    fn estimate<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let estimate = self.call(py, false, |s| Ok(s.estimate().map(|(t, e)| (t, e.clone()))))?;
        let Some((time, e)) = estimate else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("time", time)?;
        d.set_item("angles", array(py, e.q.clone()))?;
        let sigma = e.sigma.iter().map(|s| s.unwrap_or(f64::NAN)).collect();
        d.set_item("sigma", array(py, sigma))?;
        d.set_item(
            "estimated",
            e.sigma.iter().map(Option::is_some).collect::<Vec<_>>(),
        )?;
        d.set_item("residual_px", e.residual_px)?;
        d.set_item("markers_used", e.used)?;
        Ok(Some(d))
    }

    /// Per camera and marker, what the newest estimate saw: state and centroid.
    fn detections<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let seen = self.call(py, false, |s| Ok(s.detections()))?;
        let list = PyList::empty(py);
        for d in seen {
            let item = PyDict::new(py);
            item.set_item("camera", d.camera)?;
            item.set_item("marker", d.marker)?;
            item.set_item("state", d.visibility.name())?;
            item.set_item("centroid", d.centroid.map(|c| (c[0], c[1])))?;
            item.set_item("area", d.area)?;
            list.append(item)?;
        }
        Ok(list)
    }

    /// The end effector of the newest estimate (world frame, m): from its angles and from the
    /// images; None before the first estimate.
    fn end_effector<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let ee = self.call(py, false, |s| Ok(s.estimated_end_effector()))?;
        let Some((from_angles, from_images)) = ee else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("from_angles", array(py, from_angles.to_vec()))?;
        d.set_item("from_images", from_images.map(|p| array(py, p.to_vec())))?;
        Ok(Some(d))
    }

    /// For tests: panics on the simulation thread, to show that a panic becomes an exception
    /// and that the Sim then refuses further use.
    fn _panic(&mut self, py: Python<'_>, message: String) -> PyResult<()> {
        self.call(py, false, move |_| -> Result<(), RunError> {
            panic!("{message}")
        })
    }

    /// Where vision located the target in the newest frame pair (world frame, m), or None.
    fn located_target<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        let p = self.call(py, false, |s| {
            Ok(s.target_seen()
                .and_then(|(_, o)| o.position)
                .map(|p| p.coords.iter().copied().collect::<Vec<f64>>()))
        })?;
        Ok(p.map(|p| array(py, p)))
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        self.shut();
    }
}

/// Which robot: the built-in one, or a description file.
fn robot_of(robot: Option<&Bound<'_, PyAny>>) -> PyResult<armsight::robot::RobotDescription> {
    let path = robot
        .map(|r| path_text(r, "robot").map(PathBuf::from))
        .transpose()?;
    headless::load_robot(path.as_deref()).map_err(|e| py_error(RunError::Robot(e)))
}

/// Forward kinematics: the end effector and marker centres at `q` (frame of joint1, or world).
#[pyfunction]
#[pyo3(signature = (q, robot = None, world = false))]
fn fk<'py>(
    py: Python<'py>,
    q: Vec<f64>,
    robot: Option<&Bound<'_, PyAny>>,
    world: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let robot = robot_of(robot)?;
    let answer = query::forward(&robot, &q, world).map_err(PyValueError::new_err)?;
    let d = PyDict::new(py);
    d.set_item("end_effector", array(py, answer.end_effector.to_vec()))?;
    let markers = PyDict::new(py);
    for (name, p) in answer.markers {
        markers.set_item(name, array(py, p.to_vec()))?;
    }
    d.set_item("markers", markers)?;
    Ok(d)
}

/// Inverse kinematics: the closest pose to `xyz` within the limits (frame of joint1, or world).
#[pyfunction]
#[pyo3(signature = (xyz, freeze = None, robot = None, world = false))]
fn ik<'py>(
    py: Python<'py>,
    xyz: &Bound<'_, PyAny>,
    freeze: Option<Vec<String>>,
    robot: Option<&Bound<'_, PyAny>>,
    world: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let target = point("xyz", xyz)?;
    let robot = robot_of(robot)?;
    let solution = py
        .detach(|| query::inverse(&robot, &target, world, &freeze.unwrap_or_default()))
        .map_err(PyValueError::new_err)?;
    let d = PyDict::new(py);
    d.set_item("q", array(py, solution.q))?;
    d.set_item("converged", solution.converged)?;
    d.set_item("reachable", solution.reachable)?;
    d.set_item("residual_m", solution.residual_m)?;
    d.set_item("iterations", solution.iterations)?;
    Ok(d)
}

/// The names of the built-in scenarios.
#[pyfunction]
fn scenarios() -> Vec<&'static str> {
    armsight::scenario::BUILT_IN
        .iter()
        .map(|(n, _)| *n)
        .collect()
}

/// The module.
#[pymodule]
fn _armsight(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // Mesa's device-select layer looks for a Wayland compositor and, finding none, prints
    // "XDG_RUNTIME_DIR is invalid"; a headless Sim has no display to pick a device for.
    if std::env::var_os("NODEVICE_SELECT").is_none()
        && std::env::var_os("WAYLAND_DISPLAY").is_none()
    {
        // SAFETY: at import, before this module starts any thread.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    m.add_class::<Sim>()?;
    m.add_function(wrap_pyfunction!(fk, m)?)?;
    m.add_function(wrap_pyfunction!(ik, m)?)?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
