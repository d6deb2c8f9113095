//! The record of a run: one row per captured frame pair, which every report reads.

use nalgebra::Point3;

use crate::control::ControlStep;
use crate::estimate::target::{TargetObservation, TargetSeen, TargetSighting};
use crate::estimate::{JointEstimate, MarkerDetection, Visibility};

/// One recorded instant: the truth, the command, and what vision and the controller made of it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordRow {
    /// Sim time (s).
    pub time: f64,
    /// Commanded joint angles, in joint order (rad).
    pub commanded: Vec<f64>,
    /// True joint angles from physics, in joint order (rad). Ground truth.
    pub truth: Vec<f64>,
    /// End effector position from the true angles, robot frame (m). Ground truth.
    pub end_effector: [f64; 3],
    /// The target's true position, robot frame (m), if there is a target. Ground truth.
    pub target: Option<[f64; 3]>,
    /// What vision made of the frame pair captured at this instant, once it has been processed.
    pub estimate: Option<JointEstimate>,
    /// What vision made of the target in that frame pair, when there is a target.
    pub target_seen: Option<TargetObservation>,
    /// The controller's newest plan at this instant, in controlled scenarios.
    pub control: Option<ControlStep>,
}

/// Rows that nothing more will be filed with, kept as the figures the reports read, packed flat
/// (about 0.4 KB a row instead of 1.6 KB) and in chunks that a long run can move to a file (see
/// [`SettledRows::write_to`]). What only the time series reads (centroids, blob areas, the
/// target's measurement and its sightings' circles, the controller's reference) is dropped: rows go to
/// `timeseries.csv` before they settle.
#[derive(Clone, Debug, Default)]
pub struct SettledRows {
    /// Every row's numbers, one after another; `None` is stored as NaN (every value kept is
    /// finite).
    numbers: Vec<f64>,
    /// Every row's flags, shape and marker visibilities, one after another.
    codes: Vec<u8>,
    /// Rows kept.
    rows: usize,
}

/// Which parts a settled row has.
const HAS_TARGET: u8 = 1;
const HAS_ESTIMATE: u8 = 2;
const HAS_TARGET_SEEN: u8 = 4;
const HAS_CONTROL: u8 = 8;

impl SettledRows {
    /// Rows kept.
    pub fn len(&self) -> usize {
        self.rows
    }

    /// Whether no row is kept.
    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    /// Bytes the rows take.
    pub fn bytes(&self) -> usize {
        8 * self.numbers.len() + self.codes.len()
    }

    /// Appends `later`'s rows.
    pub fn append(&mut self, later: SettledRows) {
        self.numbers.extend(later.numbers);
        self.codes.extend(later.codes);
        self.rows += later.rows;
    }

    /// Writes the rows as one chunk that [`SettledRows::read_from`] reads back exactly.
    pub fn write_to(&self, out: &mut impl std::io::Write) -> std::io::Result<()> {
        for n in [self.rows, self.numbers.len(), self.codes.len()] {
            out.write_all(&(n as u64).to_le_bytes())?;
        }
        for v in &self.numbers {
            out.write_all(&v.to_le_bytes())?;
        }
        out.write_all(&self.codes)
    }

    /// Reads the next chunk of [`SettledRows::write_to`]; `None` at the end of `input`.
    pub fn read_from(input: &mut impl std::io::Read) -> std::io::Result<Option<Self>> {
        let mut word = [0u8; 8];
        match input.read_exact(&mut word) {
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
            other => other?,
        }
        let rows = u64::from_le_bytes(word) as usize;
        let mut next = || -> std::io::Result<usize> {
            input.read_exact(&mut word)?;
            Ok(u64::from_le_bytes(word) as usize)
        };
        let (numbers, codes) = (next()?, next()?);
        let mut bytes = vec![0u8; 8 * numbers];
        input.read_exact(&mut bytes)?;
        let numbers = bytes
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("eight bytes")))
            .collect();
        let mut code_bytes = vec![0u8; codes];
        input.read_exact(&mut code_bytes)?;
        Ok(Some(Self {
            numbers,
            codes: code_bytes,
            rows,
        }))
    }

    /// Keeps what the reports read of `row`.
    pub fn push(&mut self, row: &RecordRow) {
        self.rows += 1;
        let point = |p: Option<&Point3<f64>>| p.map_or([f64::NAN; 3], |p| p.coords.into());
        let n = &mut self.numbers;
        n.push(row.time);
        n.push(row.truth.len() as f64);
        n.extend(&row.commanded);
        n.extend(&row.truth);
        n.extend(row.end_effector);
        n.extend(row.target.unwrap_or([f64::NAN; 3]));
        let mut flags = 0;
        flags |= HAS_TARGET * u8::from(row.target.is_some());
        if let Some(e) = &row.estimate {
            flags |= HAS_ESTIMATE;
            n.extend(&e.q);
            n.extend(e.sigma.iter().map(|s| s.unwrap_or(f64::NAN)));
            n.push(e.residual_px);
            n.push(e.used as f64);
            n.push(e.triangulated.len() as f64);
            for t in &e.triangulated {
                n.extend(point(t.as_ref()));
            }
        }
        if let Some(t) = &row.target_seen {
            flags |= HAS_TARGET_SEEN;
            n.extend(point(t.position.as_ref()));
        }
        if let Some(c) = &row.control {
            flags |= HAS_CONTROL;
            n.push(c.time);
            n.extend(point(Some(&c.end_effector)));
            n.extend(point(c.target.as_ref()));
        }
        self.codes.push(flags);
        if let Some(e) = &row.estimate {
            self.codes.push(e.detections.len() as u8);
            for camera in &e.detections {
                self.codes.push(camera.len() as u8);
                self.codes.extend(camera.iter().map(|d| match d.visibility {
                    Visibility::Whole => 0,
                    Visibility::Partial => 1,
                    Visibility::Hidden => 2,
                }));
            }
        }
        if let Some(t) = &row.target_seen {
            self.codes.push(t.sightings.len() as u8);
            self.codes.extend(t.sightings.iter().map(|s| match s.seen {
                TargetSeen::Located => 0,
                TargetSeen::Piece => 1,
                TargetSeen::Behind => 2,
                TargetSeen::Unseen => 3,
            }));
        }
    }

    /// The rows as the reports read them, in order: detections carry their visibility only (no
    /// centroid, no area), the target seen its position and how each camera counted it only, the
    /// control step no reference.
    pub fn rows(&self) -> Vec<RecordRow> {
        let (mut at, mut code) = (0, 0);
        (0..self.rows)
            .map(|_| self.decode(&mut at, &mut code))
            .collect()
    }

    /// The row whose numbers start at `next_number` and codes at `next_code`; moves both past it.
    fn decode(&self, next_number: &mut usize, next_code: &mut usize) -> RecordRow {
        let (mut at, mut code) = (*next_number, *next_code);
        let mut take = |k: usize| {
            let s = &self.numbers[at..at + k];
            at += k;
            s
        };
        let some = |v: f64| Some(v).filter(|v| !v.is_nan());
        let point = |s: &[f64]| Some(Point3::new(s[0], s[1], s[2])).filter(|p| !p.x.is_nan());
        let time = take(1)[0];
        let joints = take(1)[0] as usize;
        let commanded = take(joints).to_vec();
        let truth = take(joints).to_vec();
        let end_effector = take(3).try_into().expect("three");
        let target: [f64; 3] = take(3).try_into().expect("three");
        let flags = self.codes[code];
        code += 1;
        let estimate = (flags & HAS_ESTIMATE != 0).then(|| {
            let q = take(joints).to_vec();
            let sigma = take(joints).iter().map(|&s| some(s)).collect();
            let residual_px = take(1)[0];
            let used = take(1)[0] as usize;
            let markers = take(1)[0] as usize;
            let triangulated = (0..markers).map(|_| point(take(3))).collect();
            let cameras = self.codes[code] as usize;
            code += 1;
            let detections = (0..cameras)
                .map(|_| {
                    let count = self.codes[code] as usize;
                    code += 1;
                    let seen = &self.codes[code..code + count];
                    code += count;
                    seen.iter()
                        .map(|&v| MarkerDetection {
                            visibility: match v {
                                0 => Visibility::Whole,
                                1 => Visibility::Partial,
                                _ => Visibility::Hidden,
                            },
                            centroid: None,
                            area: 0,
                        })
                        .collect()
                })
                .collect();
            JointEstimate {
                q,
                sigma,
                residual_px,
                detections,
                triangulated,
                used,
            }
        });
        let target_seen = (flags & HAS_TARGET_SEEN != 0).then(|| {
            let cameras = self.codes[code] as usize;
            let seen = &self.codes[code + 1..code + 1 + cameras];
            code += 1 + cameras;
            TargetObservation {
                position: point(take(3)),
                measurement: None,
                sightings: seen
                    .iter()
                    .map(|&k| TargetSighting {
                        seen: match k {
                            0 => TargetSeen::Located,
                            1 => TargetSeen::Piece,
                            2 => TargetSeen::Behind,
                            _ => TargetSeen::Unseen,
                        },
                        centre: None,
                        rim_rms_px: None,
                        regions: 0,
                    })
                    .collect(),
            }
        });
        let control = (flags & HAS_CONTROL != 0).then(|| ControlStep {
            time: take(1)[0],
            end_effector: point(take(3)).unwrap_or(Point3::origin()),
            target: point(take(3)),
            reference: Vec::new(),
        });
        (*next_number, *next_code) = (at, code);
        RecordRow {
            time,
            commanded,
            truth,
            end_effector,
            target: (flags & HAS_TARGET != 0).then_some(target),
            estimate,
            target_seen,
            control,
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector2;

    use super::*;
    use crate::estimate::target::{TargetSeen, TargetSighting};
    use crate::report::stats::{
        command_tracking, detection_counts, estimate_errors, fk_check, mean_residual_px,
        reach_distances, tracking,
    };
    use crate::robot::RobotDescription;
    use crate::scenario::{JointSchedule, Scenario};

    /// Rows with every part, some of each part missing, and every visibility.
    fn rows() -> Vec<RecordRow> {
        let visibilities = [Visibility::Whole, Visibility::Partial, Visibility::Hidden];
        (0..90)
            .map(|k| {
                let t = k as f64 / 3.0;
                let q: Vec<f64> = (0..4).map(|i| (t * 0.1 + i as f64).sin()).collect();
                let estimate = (k % 7 != 3).then(|| JointEstimate {
                    q: q.iter().map(|v| v + 0.001 * (t + 1.0).cos()).collect(),
                    sigma: (0..4)
                        .map(|i| (i != 1).then_some(0.002 + 1e-4 * t))
                        .collect(),
                    residual_px: 0.3 + 0.01 * t,
                    detections: (0..2)
                        .map(|c| {
                            (0..4)
                                .map(|m| MarkerDetection {
                                    visibility: visibilities[(k + c + m) % 3],
                                    centroid: Some(Vector2::new(t, m as f64)),
                                    area: 40 + m as u64,
                                })
                                .collect()
                        })
                        .collect(),
                    triangulated: (0..4)
                        .map(|m| (m != k % 4).then(|| Point3::new(t, m as f64, 4.0)))
                        .collect(),
                    used: 7,
                });
                RecordRow {
                    time: t,
                    commanded: q.clone(),
                    truth: q.iter().map(|v| v - 0.002).collect(),
                    end_effector: [t.cos() * 5.0, t.sin() * 5.0, 4.5],
                    target: (k % 5 != 0).then_some([5.0, t * 0.1, 4.5]),
                    estimate,
                    target_seen: (k % 4 != 1).then(|| TargetObservation {
                        position: (k % 3 != 0).then(|| Point3::new(5.0, t * 0.1, 4.6)),
                        measurement: None,
                        sightings: (0..2)
                            .map(|c| TargetSighting {
                                seen: [
                                    TargetSeen::Located,
                                    TargetSeen::Piece,
                                    TargetSeen::Behind,
                                    TargetSeen::Unseen,
                                ][if c == 0 { k % 4 } else { (k / 4) % 4 }],
                                centre: Some(Vector2::new(1.0, 2.0)),
                                rim_rms_px: Some(0.1),
                                regions: 1,
                            })
                            .collect(),
                    }),
                    control: (k % 6 != 2).then(|| ControlStep {
                        time: t,
                        end_effector: Point3::new(t, 0.0, 4.0),
                        target: (k % 2 == 0).then(|| Point3::new(5.0, 0.0, 4.5)),
                        reference: q,
                    }),
                }
            })
            .collect()
    }

    #[test]
    fn settled_rows_give_every_report_the_same_figures() {
        let rows = rows();
        let mut settled = SettledRows::default();
        for row in &rows {
            settled.push(row);
        }
        let back = settled.rows();
        // In two chunks through a file, joined: the same rows.
        let (first, second) = rows.split_at(40);
        let mut file = Vec::new();
        for part in [first, second] {
            let mut chunk = SettledRows::default();
            part.iter().for_each(|r| chunk.push(r));
            chunk.write_to(&mut file).expect("to memory");
        }
        let (mut input, mut joined) = (&file[..], SettledRows::default());
        while let Some(chunk) = SettledRows::read_from(&mut input).expect("whole chunks") {
            joined.append(chunk);
        }
        assert_eq!(joined.rows(), back);
        assert_eq!(back.len(), rows.len());
        for (a, b) in rows.iter().zip(&back) {
            assert_eq!(
                (a.time, &a.commanded, &a.truth, a.end_effector, a.target),
                (b.time, &b.commanded, &b.truth, b.end_effector, b.target)
            );
            let (ea, eb) = (a.estimate.as_ref(), b.estimate.as_ref());
            assert_eq!(ea.map(|e| (&e.q, &e.sigma)), eb.map(|e| (&e.q, &e.sigma)));
            assert_eq!(ea.map(|e| &e.triangulated), eb.map(|e| &e.triangulated));
            let seen = |e: &JointEstimate| -> Vec<Vec<Visibility>> {
                let by_camera = e.detections.iter();
                by_camera
                    .map(|c| c.iter().map(|d| d.visibility).collect())
                    .collect()
            };
            assert_eq!(ea.map(seen), eb.map(seen));
            let position = |r: &RecordRow| r.target_seen.as_ref().map(|t| t.position);
            assert_eq!(position(a), position(b));
            let control = |r: &RecordRow| r.control.as_ref().map(|c| (c.time, c.target));
            assert_eq!(control(a), control(b));
        }
        let robot = RobotDescription::default_robot();
        let frozen = [false, true, false, false];
        let estimated = [true, false, true, true];
        let cameras = ["camera1".to_string(), "camera2".to_string()];
        let fk = Scenario::resolve("fk-check", &robot).expect("built in");
        let schedule = JointSchedule::new(&fk, &robot);
        let (ra, rb) = (
            reach_distances(&robot, &frozen, &rows),
            reach_distances(&robot, &frozen, &back),
        );
        assert_eq!(ra, rb);
        // The figures compared are there to compare.
        assert!(tracking(&back, &rb, 5.0).is_some_and(|t| t.target_seen_frames > 0));
        assert!(tracking(&back, &rb, 5.0).is_some_and(|t| t.target_by_sighting.len() == 5));
        assert!(fk_check(&robot, &schedule, &back).is_some_and(|f| !f.rows.is_empty()));
        assert!(estimate_errors(&estimated, &back)["j4"].hidden_frames > 0);
        assert_eq!(tracking(&rows, &ra, 5.0), tracking(&back, &rb, 5.0));
        assert_eq!(
            estimate_errors(&estimated, &rows),
            estimate_errors(&estimated, &back)
        );
        assert_eq!(
            detection_counts(&robot, &cameras, &rows),
            detection_counts(&robot, &cameras, &back)
        );
        assert_eq!(mean_residual_px(&rows), mean_residual_px(&back));
        assert_eq!(
            command_tracking(&robot, &rows, 1.0),
            command_tracking(&robot, &back, 1.0)
        );
        assert_eq!(
            fk_check(&robot, &schedule, &rows),
            fk_check(&robot, &schedule, &back)
        );
    }
}
