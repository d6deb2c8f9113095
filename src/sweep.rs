//! Many scenarios nobody picked by hand: `armsight sweep` draws random scenarios from a seed (joint
//! sines within the limits, held poses, target paths of every signal kind), runs each headless
//! like `armsight run`, and writes one row of figures per scenario (`sweep.csv`) and how they
//! spread (`sweep.md`: median, 95th percentile and worst of each). Scenario `i` of a seed is the
//! same on every machine, so a sweep splits into shards (`--shard I/N` runs the scenarios with
//! `i % N == I`) that `armsight sweep-merge` joins again.

use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::headless::{self, RunError, RunOptions};
use crate::report::Summary;
use crate::report::stats::{SIGHTINGS, joint_key};
use crate::rng::Xorshift;
use crate::robot::RobotDescription;
use crate::scenario::{HeldPose, JointMotion, Scenario, Signal, SineTerm, TargetMotion};

/// One part of a sweep: the scenarios whose index `i` has `i % count == index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which part, from 0.
    pub index: usize,
    /// How many parts.
    pub count: usize,
}

impl Shard {
    /// The whole sweep in one part.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Whether scenario `i` belongs to this part.
    pub fn holds(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl FromStr for Shard {
    type Err = String;

    /// `I/N`, with I from 0 to N - 1.
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: a shard is I/N, e.g. 0/4"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: a shard is I/N with whole numbers, e.g. 0/4"))
        };
        let (index, count) = (parse(i)?, parse(n)?);
        if count == 0 || index >= count {
            return Err(format!(
                "`{s}`: the shard's index runs from 0 to N - 1 (N at least 1)"
            ));
        }
        Ok(Self { index, count })
    }
}

/// What a sweep runs and where it writes.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Scenarios in the whole sweep.
    pub count: usize,
    /// Seed of the draw.
    pub seed: u64,
    /// Sim seconds of each scenario.
    pub duration: f64,
    /// The part of the sweep to run.
    pub shard: Shard,
    /// Output folder: `sweep.csv`, `sweep.md`, and each scenario's run in `runs/NNNN/`.
    pub out: PathBuf,
    /// A robot description file instead of the built-in one.
    pub robot: Option<PathBuf>,
    /// Whether to print a line per scenario.
    pub progress: bool,
}

/// Why a sweep could not be done.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A bad count or duration.
    #[error("{0}")]
    Options(String),
    /// A scenario's run failed.
    #[error("scenario {index}: {source}")]
    Run {
        /// Its index.
        index: usize,
        /// What went wrong.
        source: RunError,
    },
    /// A file could not be read or written.
    #[error("{file}: {message}")]
    File {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn file_error(file: &Path, e: impl std::fmt::Display) -> SweepError {
    SweepError::File {
        file: file.to_path_buf(),
        message: e.to_string(),
    }
}

/// The columns of `sweep.csv` after `index`, `scenario` and `kind`: the figures of one scenario,
/// each of which is the worse the larger it is (empty where it does not apply).
pub const FIGURES: &[&str] = &[
    "j1_mean_rad",
    "j2_mean_rad",
    "j3_mean_rad",
    "j4_mean_rad",
    "j1_max_rad",
    "j2_max_rad",
    "j3_max_rad",
    "j4_max_rad",
    "sign_flips",
    "mean_residual_px",
    "rms_reachable_m",
    "excess_rms_m",
    "track_whole_m",
    "track_one_camera_m",
    "track_pieces_m",
    "track_behind_m",
    "track_unseen_m",
    "fk_mean_image_vs_fk_m",
];

/// How many joints `sweep.csv` has columns for (`j1` - `j4`).
const JOINTS: usize = 4;

/// The columns of `sweep.csv` after [`FIGURES`], each joint's (`j1_sigma_frames`, ...) in turn:
/// how its estimate's sigma covers its error (the frames with a sigma, the shares of them within
/// one and two sigma, and 1 where both lie within a calibrated sigma's 95 % range on the run's
/// independent errors).
pub const CALIBRATION: &[&str] = &[
    "sigma_frames",
    "within_1_sigma",
    "within_2_sigma",
    "as_calibrated",
];

/// The names of the [`CALIBRATION`] columns of every joint, in order.
fn calibration_columns() -> impl Iterator<Item = String> {
    (0..JOINTS).flat_map(|j| {
        CALIBRATION
            .iter()
            .map(move |c| format!("{}_{c}", joint_key(j)))
    })
}

/// The bands of a calibrated sigma's shares within one and two sigma that `sweep.md` counts
/// scenarios in (a Gaussian one gives 0.68 and 0.95).
pub const CALIBRATED_BANDS: [(f64, f64); 2] = [(0.6, 0.75), (0.9, 0.98)];

/// One scenario's line of `sweep.csv`, as text (so that merged shards are byte for byte the
/// sweep run whole).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRow {
    /// The scenario's index in the sweep.
    pub index: usize,
    /// Its name.
    pub scenario: String,
    /// What kind it is: `joints`, `poses`, `follow` or `follow-all4`.
    pub kind: String,
    /// One cell per [`FIGURES`] entry, then per joint one per [`CALIBRATION`] entry.
    pub figures: Vec<String>,
}

impl SweepRow {
    /// The row of a finished run.
    pub fn of(index: usize, kind: &str, summary: &Summary) -> Self {
        let number = |v: f64| format!("{v:.6}");
        let joint = |key: &str, f: fn(&crate::report::EstimateError) -> f64| {
            summary
                .joints
                .get(key)
                .map(f)
                .map(number)
                .unwrap_or_default()
        };
        let tracking = summary.tracking.as_ref();
        let mut figures: Vec<String> = Vec::new();
        for j in (0..JOINTS).map(joint_key) {
            figures.push(joint(&j, |e| e.mean_abs_err));
        }
        for j in (0..JOINTS).map(joint_key) {
            figures.push(joint(&j, |e| e.max_abs_err));
        }
        let flips: u64 = summary.joints.values().map(|e| e.sign_flips).sum();
        figures.push(flips.to_string());
        figures.push(number(summary.mean_residual_px));
        figures.push(
            tracking
                .filter(|t| t.reachable_frames > 0)
                .map(|t| number(t.rms_reachable_m))
                .unwrap_or_default(),
        );
        figures.push(
            tracking
                .filter(|t| t.frames > 0)
                .map(|t| number(t.excess_rms_m))
                .unwrap_or_default(),
        );
        // The track's error by how the cameras saw the target (`track_<how>_m`).
        for how in SIGHTINGS {
            figures.push(
                tracking
                    .and_then(|t| t.target_by_sighting.get(how))
                    .filter(|f| f.track_frames > 0)
                    .map(|f| number(f.track_rms_m))
                    .unwrap_or_default(),
            );
        }
        figures.push(
            summary
                .fk_check
                .as_ref()
                .map(|f| number(f.mean_image_vs_fk_m))
                .unwrap_or_default(),
        );
        for j in (0..JOINTS).map(joint_key) {
            let e = summary.joints.get(&j).filter(|e| e.sigma_frames > 0);
            figures.push(e.map(|e| e.sigma_frames.to_string()).unwrap_or_default());
            figures.push(e.map(|e| number(e.within_1_sigma)).unwrap_or_default());
            figures.push(e.map(|e| number(e.within_2_sigma)).unwrap_or_default());
            // 1 where both shares lie within a calibrated sigma's range on the run's errors.
            let calibrated = e.and_then(|e| {
                let c = e.calibrated.as_ref()?;
                Some(c.outside(e.within_1_sigma, e.within_2_sigma).is_empty())
            });
            figures.push(
                calibrated
                    .map(|c| u8::from(c).to_string())
                    .unwrap_or_default(),
            );
        }
        Self {
            index,
            scenario: summary.scenario.clone(),
            kind: kind.into(),
            figures,
        }
    }

    fn cells(&self) -> Vec<String> {
        let mut cells = vec![
            self.index.to_string(),
            self.scenario.clone(),
            self.kind.clone(),
        ];
        cells.extend(self.figures.iter().cloned());
        cells
    }
}

/// The header line of `sweep.csv`.
fn header() -> Vec<String> {
    ["index", "scenario", "kind"]
        .iter()
        .chain(FIGURES)
        .map(|s| s.to_string())
        .chain(calibration_columns())
        .collect()
}

/// A signal within `[lo, hi]` that starts at 0, where the arm starts: a sine with random
/// amplitude (30 - 90 % of the half range), centre (within the amplitude of 0), period (8 - 40 s),
/// and the phase, of the two that start it at 0, drawn at random. (A random phase would start
/// the command away from where the arm is, which the motors reach in a few frames, straight up,
/// where no image shows joint1.)
fn random_sine(rng: &mut Xorshift, (lo, hi): (f64, f64)) -> Signal {
    let half = 0.5 * (hi - lo);
    let amplitude = half * rng.range(0.3, 0.9);
    let (from, to) = (
        (lo + amplitude).max(-amplitude),
        (hi - amplitude).min(amplitude),
    );
    let offset = rng.range(from, to.max(from));
    let start = (-offset / amplitude).clamp(-1.0, 1.0).asin();
    let phase = match rng.uniform() < 0.5 {
        true => start,
        false => std::f64::consts::PI - start,
    };
    Signal::Sine {
        amplitude,
        period: rng.range(8.0, 40.0),
        phase: phase.rem_euclid(TAU),
        offset,
    }
}

/// A target coordinate of a random kind (sine, sum of sines, triangle, waypoints) about `centre`,
/// within `spread` of it.
fn random_path(
    rng: &mut Xorshift,
    centre: f64,
    spread: f64,
    duration: f64,
) -> (Signal, &'static str) {
    match rng.index(4) {
        0 => (
            Signal::Sine {
                amplitude: spread * rng.range(0.4, 1.0),
                period: rng.range(15.0, 45.0),
                phase: rng.range(0.0, TAU),
                offset: centre,
            },
            "sine",
        ),
        1 => {
            let terms = 2 + rng.index(2);
            let share = spread / terms as f64;
            (
                Signal::Sines {
                    terms: (0..terms)
                        .map(|_| SineTerm {
                            amplitude: share * rng.range(0.4, 1.0),
                            period: rng.range(8.0, 45.0),
                            phase: rng.range(0.0, TAU),
                        })
                        .collect(),
                    offset: centre,
                },
                "sines",
            )
        }
        2 => (
            Signal::Triangle {
                amplitude: spread * rng.range(0.4, 1.0),
                period: rng.range(15.0, 45.0),
                phase: rng.range(0.0, TAU),
                offset: centre,
            },
            "triangle",
        ),
        _ => {
            let mut points = Vec::new();
            let mut t = 0.0;
            while t <= duration + 6.0 {
                points.push((t, centre + spread * rng.range(-1.0, 1.0)));
                t += rng.range(3.0, 6.0);
            }
            (Signal::Waypoints(points), "waypoints")
        }
    }
}

/// Scenario `index` of the sweep of `seed`, for `robot`, lasting `duration` sim seconds, and its
/// kind. The same on every machine.
pub fn draw(
    robot: &RobotDescription,
    seed: u64,
    index: usize,
    duration: f64,
) -> (Scenario, String) {
    let mut rng = Xorshift::new(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (index as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9),
    );
    // Scramble the first draws of nearby seeds.
    for _ in 0..4 {
        rng.next_u64();
    }
    let names: Vec<String> = robot.joints.iter().map(|j| j.name.clone()).collect();
    let limits: Vec<(f64, f64)> = robot.joints.iter().map(|j| j.limits).collect();
    let kinds = ["joints", "poses", "follow", "follow-all4"];
    let kind = kinds[rng.index(kinds.len())];
    let mut description = String::new();
    let (joints, estimate) = match kind {
        "joints" => {
            // Three joints or all of them move; vision estimates the ones that move.
            let held = match rng.index(2) {
                0 => Some(rng.index(names.len())),
                _ => None,
            };
            let signals: BTreeMap<String, Signal> = names
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != held)
                .map(|(i, n)| (n.clone(), random_sine(&mut rng, limits[i])))
                .collect();
            let estimate = signals.keys().cloned().collect();
            description = format!("joint sines, {} joints moving", signals.len());
            (JointMotion::Signals(signals), estimate)
        }
        "poses" => {
            let poses = (0..4 + rng.index(3))
                .map(|_| HeldPose {
                    q: names
                        .iter()
                        .enumerate()
                        .map(|(i, n)| {
                            let (lo, hi) = limits[i];
                            let margin = 0.1 * (hi - lo);
                            (n.clone(), rng.range(lo + margin, hi - margin))
                        })
                        .collect(),
                    move_time: 2.5,
                    hold: 3.5,
                })
                .collect();
            description = "held poses".into();
            (JointMotion::Poses(poses), names.clone())
        }
        _ => {
            let frozen = match kind {
                "follow" => names.get(1).cloned().into_iter().collect(),
                _ => Vec::new(),
            };
            let estimate = names
                .iter()
                .filter(|n| !frozen.contains(n))
                .cloned()
                .collect();
            (JointMotion::Follow { frozen }, estimate)
        }
    };
    // A target in every scenario (vision sees it even where nothing follows it), its path of a
    // random kind per coordinate about a centre 3 - 5 m out from joint1's axis and 5 - 7 m up, in
    // the frame of joint1: in and out of reach.
    let (azimuth, out) = (rng.range(0.0, TAU), rng.range(3.0, 5.0));
    let (cx, cy, cz) = (
        out * azimuth.cos(),
        out * azimuth.sin(),
        rng.range(5.0, 7.0),
    );
    let (x, kx) = random_path(&mut rng, cx, 2.0, duration);
    let (y, ky) = random_path(&mut rng, cy, 2.0, duration);
    let (z, kz) = random_path(&mut rng, cz, 1.2, duration);
    if kind.starts_with("follow") {
        description = format!(
            "follow a target on {kx} / {ky} / {kz} paths{}",
            if kind == "follow" {
                ", joint2 frozen"
            } else {
                ""
            }
        );
    }
    let target = TargetMotion {
        radius: 0.25,
        x,
        y,
        z,
        distractor_box: rng.uniform() < 0.2,
    };
    let scenario = Scenario {
        name: format!("sweep-{seed}-{index:04}"),
        description,
        duration,
        physics_hz: 120.0,
        capture_hz: 30.0,
        capture_width: 800,
        capture_height: 800,
        lighting_ramp: true,
        joints,
        target: Some(target),
        estimate,
    };
    (scenario, kind.to_string())
}

/// Runs this shard of a sweep: draws its scenarios, runs each (into `out/runs/NNNN/`, its scenario
/// file beside its reports), and writes `out/sweep.csv` (appended to as each scenario finishes,
/// so that a killed sweep keeps what ran) and `out/sweep.md`; returns the rows.
pub fn run(options: &SweepOptions) -> Result<Vec<SweepRow>, SweepError> {
    if options.count == 0 {
        return Err(SweepError::Options("--count must be at least 1".into()));
    }
    if !(options.duration.is_finite() && options.duration > 0.0) {
        return Err(SweepError::Options(format!(
            "--duration must be a positive number of seconds, got {}",
            options.duration
        )));
    }
    let robot =
        headless::load_robot(options.robot.as_deref()).map_err(|source| SweepError::Run {
            index: 0,
            source: source.into(),
        })?;
    std::fs::create_dir_all(&options.out).map_err(|e| file_error(&options.out, e))?;
    let csv_path = options.out.join("sweep.csv");
    let mut csv = std::fs::File::create(&csv_path).map_err(|e| file_error(&csv_path, e))?;
    writeln!(csv, "{}", header().join(",")).map_err(|e| file_error(&csv_path, e))?;
    let indices: Vec<usize> = (0..options.count)
        .filter(|&i| options.shard.holds(i))
        .collect();
    let mut rows = Vec::new();
    for (done, &index) in indices.iter().enumerate() {
        let (scenario, kind) = draw(&robot, options.seed, index, options.duration);
        let dir = options.out.join("runs").join(format!("{index:04}"));
        std::fs::create_dir_all(&dir).map_err(|e| file_error(&dir, e))?;
        let file = dir.join("scenario.ron");
        let text = ron::ser::to_string_pretty(&scenario, ron::ser::PrettyConfig::default())
            .map_err(|e| file_error(&file, e))?;
        std::fs::write(&file, text + "\n").map_err(|e| file_error(&file, e))?;
        let summary = headless::run(&RunOptions {
            scenario: file.to_string_lossy().into_owned(),
            duration: None,
            out: dir.clone(),
            robot: options.robot.clone(),
            progress: false,
            verbose: false,
            capture: true,
            save_frames: None,
            recording: None,
        })
        .map_err(|source| SweepError::Run { index, source })?;
        let row = SweepRow::of(index, &kind, &summary);
        writeln!(csv, "{}", row.cells().join(",")).map_err(|e| file_error(&csv_path, e))?;
        csv.flush().map_err(|e| file_error(&csv_path, e))?;
        if options.progress {
            eprintln!(
                "sweep: {}/{} {} ({kind}, {}) in {:.0} s wall",
                done + 1,
                indices.len(),
                summary.scenario,
                scenario.description,
                summary.wall_s
            );
        }
        rows.push(row);
        if summary.interrupted {
            break;
        }
    }
    write_markdown(&options.out.join("sweep.md"), &rows, options)?;
    Ok(rows)
}

/// Reads a `sweep.csv`.
pub fn read_csv(path: &Path) -> Result<Vec<SweepRow>, SweepError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e))?;
    let mut lines = text.lines();
    if lines
        .next()
        .map(|h| h.split(',').map(String::from).collect::<Vec<_>>())
        != Some(header())
    {
        return Err(file_error(
            path,
            "not a sweep.csv of this version (its header differs)",
        ));
    }
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, line)| {
            let cells: Vec<&str> = line.split(',').collect();
            let index = cells.first().and_then(|c| c.parse::<usize>().ok());
            match index {
                Some(index) if cells.len() == 3 + FIGURES.len() + JOINTS * CALIBRATION.len() => {
                    Ok(SweepRow {
                        index,
                        scenario: cells[1].into(),
                        kind: cells[2].into(),
                        figures: cells[3..].iter().map(|c| c.to_string()).collect(),
                    })
                }
                _ => Err(file_error(path, format!("line {}: not a sweep row", n + 2))),
            }
        })
        .collect()
}

/// Joins the `sweep.csv` of several shards (or folders holding one) into `out/sweep.csv` and
/// `out/sweep.md`, in index order; a scenario that two inputs both hold is taken once.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<Vec<SweepRow>, SweepError> {
    if inputs.is_empty() {
        return Err(SweepError::Options(
            "give at least one sweep folder to merge".into(),
        ));
    }
    let mut rows: BTreeMap<usize, SweepRow> = BTreeMap::new();
    for input in inputs {
        let file = if input.is_dir() {
            input.join("sweep.csv")
        } else {
            input.clone()
        };
        for row in read_csv(&file)? {
            rows.entry(row.index).or_insert(row);
        }
    }
    let rows: Vec<SweepRow> = rows.into_values().collect();
    std::fs::create_dir_all(out).map_err(|e| file_error(out, e))?;
    let csv_path = out.join("sweep.csv");
    let mut text = header().join(",") + "\n";
    for row in &rows {
        text.push_str(&(row.cells().join(",") + "\n"));
    }
    std::fs::write(&csv_path, text).map_err(|e| file_error(&csv_path, e))?;
    write_spread(&out.join("sweep.md"), &rows, "merged")?;
    Ok(rows)
}

/// The `q` quantile of sorted values (linear between neighbours).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let at = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (at - lo as f64)
}

fn write_markdown(
    path: &Path,
    rows: &[SweepRow],
    options: &SweepOptions,
) -> Result<(), SweepError> {
    let what = format!(
        "seed {}, {} of {} scenarios (shard {}/{}), {} sim s each",
        options.seed,
        rows.len(),
        options.count,
        options.shard.index,
        options.shard.count,
        options.duration
    );
    write_spread(path, rows, &what)
}

/// Writes `sweep.md`: per figure, over the scenarios it applies to, the median, the 95th
/// percentile and the worst (with the scenario it comes from).
fn write_spread(path: &Path, rows: &[SweepRow], what: &str) -> Result<(), SweepError> {
    let mut kinds: BTreeMap<&str, usize> = BTreeMap::new();
    for row in rows {
        *kinds.entry(row.kind.as_str()).or_default() += 1;
    }
    let kinds: Vec<String> = kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
    let mut md = format!(
        "# Sweep\n\n{what}: {} scenarios ({}).\n\n| figure | scenarios | median | 95th percentile | worst | worst in |\n| --- | --- | --- | --- | --- | --- |\n",
        rows.len(),
        kinds.join(", ")
    );
    for (f, name) in FIGURES.iter().enumerate() {
        let mut values: Vec<(f64, usize)> = rows
            .iter()
            .filter_map(|r| r.figures.get(f)?.parse::<f64>().ok().map(|v| (v, r.index)))
            .filter(|(v, _)| v.is_finite())
            .collect();
        if values.is_empty() {
            continue;
        }
        values.sort_by(|a, b| a.0.total_cmp(&b.0));
        let sorted: Vec<f64> = values.iter().map(|(v, _)| *v).collect();
        let (worst, at) = values[values.len() - 1];
        md.push_str(&format!(
            "| {name} | {} | {:.4} | {:.4} | {:.4} | {at:04} |\n",
            values.len(),
            quantile(&sorted, 0.5),
            quantile(&sorted, 0.95),
            worst
        ));
    }
    md.push_str(&calibration_table(rows));
    std::fs::write(path, md).map_err(|e| file_error(path, e))
}

/// The part of `sweep.md` on the estimate's sigma: per joint, the shares within one and two sigma
/// over every scenario's frames together, and how they spread from scenario to scenario.
fn calibration_table(rows: &[SweepRow]) -> String {
    let [(lo1, hi1), (lo2, hi2)] = CALIBRATED_BANDS;
    let mut md = format!(
        "\n## The estimate's sigma\n\nPer joint, the share of frames whose error is within one and within two of the \
         estimate's own sigma (a calibrated, Gaussian sigma gives 0.68 and 0.95): over all the \
         scenarios' frames together, then per scenario (median, least and most, and how many lie \
         within {lo1} - {hi1} and {lo2} - {hi2}, and how many have both shares within the 95 % range \
         a calibrated sigma gives on that scenario's independent errors: `summary.json`'s \
         `joints.jN.calibrated`).\n\n| joint | scenarios | frames | within 1 sigma | within 2 sigma | \
         per scenario, within 1: median (least - most) | within 2: median (least - most) | \
         scenarios in band, 1 / 2 sigma | scenarios as a calibrated sigma's |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
    );
    let first = FIGURES.len();
    for j in 0..JOINTS {
        let joint = joint_key(j);
        let cell = |r: &SweepRow, k: usize| -> Option<f64> {
            r.figures
                .get(first + CALIBRATION.len() * j + k)?
                .parse::<f64>()
                .ok()
        };
        let runs: Vec<[f64; 4]> = rows
            .iter()
            .filter_map(|r| {
                Some([
                    cell(r, 0)?,
                    cell(r, 1)?,
                    cell(r, 2)?,
                    cell(r, 3).unwrap_or(f64::NAN),
                ])
            })
            .filter(|[n, w1, w2, _]| *n > 0.0 && w1.is_finite() && w2.is_finite())
            .collect();
        if runs.is_empty() {
            continue;
        }
        let frames: f64 = runs.iter().map(|r| r[0]).sum();
        let pooled = |k: usize| runs.iter().map(|r| r[0] * r[k]).sum::<f64>() / frames;
        let spread = |k: usize| {
            let mut v: Vec<f64> = runs.iter().map(|r| r[k]).collect();
            v.sort_by(f64::total_cmp);
            format!(
                "{:.2} ({:.2} - {:.2})",
                quantile(&v, 0.5),
                v[0],
                v[v.len() - 1]
            )
        };
        let in_band = |k: usize, (lo, hi): (f64, f64)| {
            runs.iter().filter(|r| (lo..=hi).contains(&r[k])).count()
        };
        md.push_str(&format!(
            "| {joint} | {} | {frames} | {:.3} | {:.3} | {} | {} | {} / {} | {} |\n",
            runs.len(),
            pooled(1),
            pooled(2),
            spread(1),
            spread(2),
            in_band(1, (lo1, hi1)),
            in_band(2, (lo2, hi2)),
            runs.iter().filter(|r| r[3] == 1.0).count(),
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_split_the_indices_and_bad_ones_are_refused() {
        let shard: Shard = "1/3".parse().unwrap();
        assert_eq!(
            (0..9).filter(|&i| shard.holds(i)).collect::<Vec<_>>(),
            [1, 4, 7]
        );
        for bad in ["3/3", "1", "a/2", "1/0", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn every_drawn_scenario_is_valid_and_the_draw_is_repeatable() {
        for robot in [
            RobotDescription::default_robot(),
            RobotDescription::load(Path::new(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/assets/robots/compact.ron"
            )))
            .unwrap(),
        ] {
            let mut kinds = std::collections::BTreeSet::new();
            for i in 0..200 {
                let (s, kind) = draw(&robot, 11, i, 30.0);
                s.validate(&robot).unwrap_or_else(|e| panic!("{i}: {e:?}"));
                // The joints start where the arm starts.
                if let JointMotion::Signals(signals) = &s.joints {
                    for signal in signals.values() {
                        assert!(signal.value(0.0).abs() < 1e-9, "{i}: {signal:?}");
                    }
                }
                assert_eq!((s, kind.clone()), draw(&robot, 11, i, 30.0));
                kinds.insert(kind);
            }
            assert_eq!(kinds.len(), 4, "{kinds:?}");
        }
        assert_ne!(
            draw(&RobotDescription::default_robot(), 11, 0, 30.0),
            draw(&RobotDescription::default_robot(), 12, 0, 30.0)
        );
    }

    #[test]
    fn quantiles_interpolate() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert_eq!(quantile(&v, 1.0), 5.0);
        assert!((quantile(&v, 0.95) - 4.8).abs() < 1e-12);
    }

    #[test]
    fn the_sigma_table_pools_the_frames_and_counts_the_scenarios_in_band() {
        // Two scenarios estimating j1 (100 frames at 0.7 / 0.96, 300 at 0.5 / 0.9), one without.
        let row = |index: usize, j1: [&str; 4]| {
            let mut figures = vec![String::new(); FIGURES.len() + JOINTS * CALIBRATION.len()];
            for (k, v) in j1.iter().enumerate() {
                figures[FIGURES.len() + k] = v.to_string();
            }
            SweepRow {
                index,
                scenario: format!("s{index}"),
                kind: "joints".into(),
                figures,
            }
        };
        let rows = [
            row(0, ["100", "0.7", "0.96", "1"]),
            row(1, ["300", "0.5", "0.9", "0"]),
            row(2, ["", "", "", ""]),
        ];
        let md = calibration_table(&rows);
        // Pooled: (100 * 0.7 + 300 * 0.5) / 400 = 0.55 and (96 + 270) / 400 = 0.915; one scenario
        // in the one-sigma band, both in the two-sigma band (its ends count); one as calibrated.
        assert!(
            md.contains(
                "| j1 | 2 | 400 | 0.550 | 0.915 | 0.60 (0.50 - 0.70) | 0.93 (0.90 - 0.96) | 1 / 2 | 1 |"
            ),
            "{md}"
        );
        assert!(!md.contains("| j2 |"), "{md}");
    }
}
