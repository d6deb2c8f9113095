//! Joint angles from the two images alone: fit the kinematic model to the marker blobs.
//!
//! Pure maths, no Bevy, and no ground truth: the inputs are the blobs found in each camera image,
//! the robot description (marker frames, offsets and radii) and the camera calibrations.
//!
//! The fit minimises, over the estimated joints, the distance in each image between each marker's
//! blob centroid and the exact perspective image centre of that marker's sphere (so the sphere's
//! radius and its offset from the joint are modelled, and the arm's perspective too), or, for a
//! marker something hides part of, the distance of each of its free-rim pixels' rays from the
//! sphere. It starts from a prediction: the previous estimate, moved on at the rate of the last
//! two where both measured the joint well. Every marker seen in either camera contributes, so a
//! marker hidden in one camera still counts through the other. A pull towards the prediction keeps
//! joints that the images cannot see (joint1 with the arm straight up) where they were going, and
//! starting from it keeps the solution on the same branch, so there are no +-pi flips.

pub mod target;
pub mod track;

use nalgebra::{DMatrix, DVector, Point3, Vector2, Vector3};

use crate::robot::{Kinematics, RobotDescription};
use crate::vision::sphere::{
    NEAR_MARGIN_PX, RIM_WEIGHT, SphereView, locate_sphere, rim_image_centre, rim_near, rim_residual,
};
use crate::vision::{Blob, CameraCalibration, Region, SphereImage};

/// How much of a marker a camera sees, from its blob's area against the area expected there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Visibility {
    /// At least [`SEEN_WHOLE`] of the expected area (or more): the centroid is trusted.
    Whole,
    /// Some pixels, less than whole: partly hidden, the centroid is biased and not used.
    Partial,
    /// No pixels (or a few stray ones).
    Hidden,
}

/// Visible-to-expected area ratio from which a marker counts as seen whole.
pub const SEEN_WHOLE: f64 = 0.9;
/// Weight, relative to a whole marker, of a partly hidden marker's centroid in the fit: biased by
/// whatever hides it, but still worth keeping when few markers are seen whole.
pub const PARTIAL_WEIGHT: f64 = 0.15;
/// A partly hidden marker with too little free rim counts by its centroid only when at least this
/// fraction of its expected area shows.
pub const PARTIAL_CENTROID_MIN: f64 = 0.4;
/// Below this ratio a marker counts as hidden.
pub const SEEN_NONE: f64 = 0.05;

impl Visibility {
    /// Classifies a blob against the area its sphere would cover unoccluded.
    pub fn of(blob: &Blob, expected_area: f64) -> Self {
        let ratio = blob.area as f64 / expected_area.max(1.0);
        if blob.area == 0 || ratio < SEEN_NONE {
            Visibility::Hidden
        } else if ratio < SEEN_WHOLE {
            Visibility::Partial
        } else {
            Visibility::Whole
        }
    }

    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Visibility::Whole => "whole",
            Visibility::Partial => "partial",
            Visibility::Hidden => "hidden",
        }
    }
}

/// One marker as one camera saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerDetection {
    /// How much of it the camera saw.
    pub visibility: Visibility,
    /// Blob centroid (px), when any pixels were seen.
    pub centroid: Option<Vector2<f64>>,
    /// Blob area (px).
    pub area: u64,
}

impl MarkerDetection {
    /// The radius (px) of the disc of the blob's area.
    pub fn radius(&self) -> f64 {
        (self.area as f64 / std::f64::consts::PI).sqrt()
    }
}

/// The outcome of one frame pair.
#[derive(Clone, Debug, PartialEq)]
pub struct JointEstimate {
    /// Joint angles (rad), every joint; joints not estimated hold their configured value.
    pub q: Vec<f64>,
    /// Per joint, the standard deviation (rad) of the estimate from the fit's curvature, scaled by
    /// the residual; `None` for joints not estimated. Small is confident.
    pub sigma: Vec<Option<f64>>,
    /// RMS image distance between blob centroids and the fitted model (px).
    pub residual_px: f64,
    /// Per camera, per marker: what was seen.
    pub detections: Vec<Vec<MarkerDetection>>,
    /// Per marker: its centre located from both images alone (centroids where seen whole, free
    /// rims where partly hidden), when both cameras saw enough of it; robot frame (m).
    pub triangulated: Vec<Option<Point3<f64>>>,
    /// Marker observations the fit used (whole and partial).
    pub used: usize,
}

/// The end effector as the images show it: the end-effector marker's triangulated centre, moved by
/// the marker's offset from the end effector at the estimated pose. `None` when that marker was not
/// seen whole by both cameras or the robot has no such marker.
pub fn end_effector_from_images(
    kinematics: &Kinematics,
    estimate: &JointEstimate,
) -> Option<Point3<f64>> {
    let marker = kinematics.end_effector_marker()?;
    let seen = (*estimate.triangulated.get(marker)?)?;
    let offset =
        kinematics.end_effector(&estimate.q) - kinematics.marker_centres(&estimate.q)[marker];
    Some(seen + offset)
}

/// A joint's change between two estimates counts as its rate, for the next frame's prediction,
/// only where both estimated it to this (rad): in 99 % of vision2's frames joints 1 and 4 are.
pub const RATE_SIGMA: f64 = 0.06;

/// The standard deviation (px) of a whole marker's weighted centre residual, for the reported
/// sigma: the spread of the centres of whole markers about their spheres' image centres.
pub const PIXEL_SIGMA_PX: f64 = 0.082;

/// The standard deviation (rad) of a joint's move between two estimates that the prediction
/// (the last estimate moved on at the last measured rate) misses, for the reported sigma: where
/// the images hardly see a joint (joint1 with the arm straight up), its sigma grows by this each
/// frame rather than taking the prediction as known.
pub const MOTION_SIGMA_RAD: f64 = 0.02;

/// The standard deviation (rad) of a held joint (one not estimated) about where it is held, with
/// its axis horizontal: its motor holds it against gravity only so well (joint2, held at 0 in
/// vision2 and ik-follow, is off by 0.0003 rad in the median). See [`held_sigma`].
pub const HELD_SIGMA_RAD: f64 = 0.0004;
/// As [`HELD_SIGMA_RAD`], with the axis vertical: gravity does not turn it (joint1, held in
/// vision1, is off by 0.00007 rad in the median).
pub const HELD_VERTICAL_SIGMA_RAD: f64 = 0.0001;

/// The standard deviation (rad) of a held joint about where it is held, from its world `axis`
/// (unit): between [`HELD_VERTICAL_SIGMA_RAD`] and [`HELD_SIGMA_RAD`] with the axis's horizontal
/// part, the part that gravity turns.
pub fn held_sigma(axis: &Vector3<f64>) -> f64 {
    let horizontal = axis.x.hypot(axis.y).min(1.0);
    HELD_VERTICAL_SIGMA_RAD + (HELD_SIGMA_RAD - HELD_VERTICAL_SIGMA_RAD) * horizontal
}

/// Fewest free-rim pixels a partly hidden marker is fitted by (else its centroid counts).
pub const MIN_RIM_PIXELS: usize = 6;

/// How far (px) a marker's centroid may lie from the image centre its free rim fits (see
/// [`rim_image_centre`]) and still count as seen whole; farther, something hides part of it and
/// it is fitted by its rim. On vision2's first frames the centres the free rims fit lay 0.01 -
/// 0.07 px from the true image centres, the centroids of the markers a link crosses 0.3 - 0.45 px.
pub const CENTROID_OFF_RIM_PX: f64 = 0.25;

/// One piece of image evidence for the fit.
#[derive(Clone, Debug, PartialEq)]
enum Observation {
    /// A marker's blob centroid should be its sphere's image centre.
    Centroid {
        camera: usize,
        marker: usize,
        centroid: Vector2<f64>,
        weight: f64,
    },
    /// The rays of a marker's free-rim pixels (origin, unit direction) should graze its sphere.
    Rim {
        camera: usize,
        marker: usize,
        rays: Vec<(Point3<f64>, Vector3<f64>)>,
    },
}

impl Observation {
    /// Residuals it adds to the fit.
    fn residuals(&self) -> usize {
        match self {
            Observation::Centroid { .. } => 2,
            Observation::Rim { rays, .. } => rays.len(),
        }
    }

    /// Its total weight, counted as squared pixels per residual pair for the RMS residual.
    fn weight(&self) -> f64 {
        match self {
            Observation::Centroid { weight, .. } => 2.0 * weight,
            Observation::Rim { rays, .. } => RIM_WEIGHT * rays.len() as f64,
        }
    }
}

/// Which joints to estimate, and the value of the others.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimatorConfig {
    /// Per joint: estimated (true) or held at `held` (false).
    pub estimated: Vec<bool>,
    /// Values of the joints that are not estimated (rad), and the start of the others.
    pub held: Vec<f64>,
    /// Weight of the pull towards the prediction (see [`JointEstimator::estimate`]), in px^2 per
    /// rad^2.
    pub prior_weight: f64,
}

/// One frame's fit: the joint angles, the fit's own spread and the reported sigma per joint
/// (rad, where estimated), and the RMS image residual (px).
struct Fit {
    q: Vec<f64>,
    spread: Vec<Option<f64>>,
    sigma: Vec<Option<f64>>,
    residual_px: f64,
}

/// Fits joint angles to marker blobs, frame after frame.
#[derive(Clone, Debug)]
pub struct JointEstimator {
    kinematics: Kinematics,
    radii: Vec<f64>,
    limits: Vec<(f64, f64)>,
    cameras: Vec<CameraCalibration>,
    config: EstimatorConfig,
    previous: Vec<f64>,
    /// The fit's spread of each joint of `previous` (rad), where it was estimated.
    previous_spread: Vec<Option<f64>>,
    /// Per joint, its change per frame between the last two estimates that both measured it to
    /// [`RATE_SIGMA`], for a constant-rate prediction; 0 until there are such.
    rate: Vec<f64>,
    /// Per joint, the variance of the last estimate (rad^2): its sigma squared, 0 at the known
    /// start, growing by [`MOTION_SIGMA_RAD`] squared a frame while it has none.
    variance: Vec<f64>,
}

impl JointEstimator {
    /// An estimator for this robot and these cameras, starting from `config.held` (the arm starts
    /// at a known pose).
    pub fn new(
        robot: &RobotDescription,
        cameras: Vec<CameraCalibration>,
        config: EstimatorConfig,
    ) -> Self {
        let kinematics = Kinematics::new(robot);
        Self {
            radii: robot.markers.iter().map(|m| m.radius).collect(),
            limits: kinematics.limits(),
            previous: config.held.clone(),
            previous_spread: vec![None; config.held.len()],
            rate: vec![0.0; config.held.len()],
            variance: vec![0.0; config.held.len()],
            kinematics,
            cameras,
            config,
        }
    }

    /// Each marker's centre at joint angles `q`, robot frame (m).
    pub fn marker_centres(&self, q: &[f64]) -> Vec<Point3<f64>> {
        self.kinematics.marker_centres(q)
    }

    /// Each marker's radius (m), from the robot description.
    pub fn marker_radii(&self) -> &[f64] {
        &self.radii
    }

    /// Where each marker's sphere appears in each camera at `q`: per camera, per marker.
    fn predict(&self, q: &[f64]) -> Vec<Vec<Option<SphereImage>>> {
        let centres = self.kinematics.marker_centres(q);
        self.cameras
            .iter()
            .map(|cam| {
                centres
                    .iter()
                    .zip(&self.radii)
                    .map(|(c, &r)| cam.project_sphere(c, r))
                    .collect()
            })
            .collect()
    }

    /// Estimates the joint angles from one blob per marker per camera (in camera, then marker
    /// order, as the segmenter returns them), and per camera per marker colour the colour's
    /// regions with their free rims (may be empty: partly hidden markers then count by their
    /// centroids, down-weighted).
    pub fn estimate(&mut self, blobs: &[Vec<Blob>], regions: &[Vec<Vec<Region>>]) -> JointEstimate {
        // The start and the prior: the previous estimate moved on at each joint's last measured
        // rate (the frames come at a fixed rate), which carries a joint through moments the
        // images cannot see it, rather than freezing it there.
        let start: Vec<f64> = self
            .previous
            .iter()
            .zip(&self.rate)
            .zip(&self.limits)
            .map(|((p, r), &(lo, hi))| (p + r).clamp(lo, hi))
            .collect();
        let prediction_variance: Vec<f64> = self
            .variance
            .iter()
            .map(|v| v + MOTION_SIGMA_RAD.powi(2))
            .collect();
        let predicted = self.predict(&start);
        // Detections, judged against the areas predicted at that start.
        let detections: Vec<Vec<MarkerDetection>> = blobs
            .iter()
            .zip(&predicted)
            .map(|(camera_blobs, camera_pred)| {
                camera_blobs
                    .iter()
                    .zip(camera_pred)
                    .map(|(blob, pred)| {
                        let expected = pred.map_or(1.0, |p| p.area);
                        MarkerDetection {
                            visibility: Visibility::of(blob, expected),
                            centroid: (blob.area > 0).then_some(blob.centroid),
                            area: blob.area,
                        }
                    })
                    .collect()
            })
            .collect();
        // A marker seen whole counts by its centroid. One partly hidden counts by its rim, where
        // its own outline is seen (next to background, or to a marker behind it at the start's
        // pose): each rim pixel's ray must graze the sphere. With too little rim, by its
        // centroid, down-weighted (biased by whatever hides it).
        let centres = self.kinematics.marker_centres(&start);
        let mut observations = Vec::new();
        let mut rims: Vec<Vec<Option<Vec<Vector2<f64>>>>> =
            vec![vec![None; self.radii.len()]; detections.len()];
        for (c, camera) in detections.iter().enumerate() {
            for (m, d) in camera.iter().enumerate() {
                let Some(centroid) = d.centroid else { continue };
                if d.visibility == Visibility::Hidden {
                    continue;
                }
                let rim = predicted[c][m]
                    .and_then(|image| {
                        let radius = image.radius();
                        let camera = self.cameras[c].position;
                        let depth = |k: usize| (centres[k] - camera).norm();
                        // Only markers (the target's depth is not known here).
                        let behind = |k: usize| k < centres.len() && depth(k) > depth(m);
                        Some(rim_near(
                            regions.get(c)?.get(m)?,
                            image.centre,
                            radius,
                            NEAR_MARGIN_PX,
                            behind,
                        ))
                    })
                    .filter(|rim| rim.len() >= MIN_RIM_PIXELS);
                // Seen whole, unless its rim says otherwise: a link in front can hide a twentieth
                // of a marker, too little to tell by its area, and move its centroid a third of a
                // pixel, which pulled joint4 0.056 rad in vision2 where the images measured little
                // else of it. The rim's own centre is where the whole sphere's image lies.
                let whole = d.visibility == Visibility::Whole
                    && !rim.as_ref().is_some_and(|rim| {
                        rim_image_centre(&self.cameras[c], rim, self.radii[m], centres[m])
                            .is_some_and(|centre| (centre - centroid).norm() > CENTROID_OFF_RIM_PX)
                    });
                if whole {
                    observations.push(Observation::Centroid {
                        camera: c,
                        marker: m,
                        centroid,
                        weight: 1.0,
                    });
                    continue;
                }
                if let Some(rim) = &rim {
                    rims[c][m] = Some(rim.clone());
                }
                // With too little rim, the centroid of what shows: only if most of the sphere
                // shows. The centroid of a sliver lies up to a radius off the centre's image, and
                // pulled the fit further than it helped.
                let shown = predicted[c][m].map_or(0.0, |p| d.area as f64 / p.area.max(1.0));
                if rim.is_none() && shown < PARTIAL_CENTROID_MIN {
                    continue;
                }
                observations.push(match rim {
                    Some(rim) => Observation::Rim {
                        camera: c,
                        marker: m,
                        rays: rim
                            .iter()
                            .map(|p| {
                                let (o, d) = self.cameras[c].back_project(p);
                                (o, d.into_inner())
                            })
                            .collect(),
                    },
                    None => Observation::Centroid {
                        camera: c,
                        marker: m,
                        centroid,
                        weight: PARTIAL_WEIGHT,
                    },
                });
            }
        }

        let Fit {
            q,
            spread,
            sigma,
            residual_px,
        } = self.fit(&observations, &start, &prediction_variance);
        // The rate of a joint from this estimate and the one before, where both measured it well:
        // one the images hardly see (joint1 with the arm straight up, a joint whose markers are
        // hidden) would carry its error on as a rate, doubling it in the next frame.
        let measured = |s: Option<f64>| s.is_some_and(|s| s <= RATE_SIGMA);
        for i in 0..q.len() {
            if measured(spread[i]) && measured(self.previous_spread[i]) {
                self.rate[i] = q[i] - self.previous[i];
            }
        }
        self.previous = q.clone();
        self.previous_spread = spread;
        self.variance = sigma
            .iter()
            .zip(&prediction_variance)
            .map(|(s, p)| s.map_or(*p, |s| s * s).min(std::f64::consts::PI.powi(2)))
            .collect();
        let triangulated = self.triangulate(&detections, &rims, &q);
        JointEstimate {
            q,
            sigma,
            residual_px,
            detections,
            triangulated,
            used: observations.len(),
        }
    }

    /// Levenberg-Marquardt over the estimated joints.
    fn fit(&self, observations: &[Observation], start: &[f64], prediction_variance: &[f64]) -> Fit {
        let free: Vec<usize> = (0..start.len())
            .filter(|&i| self.config.estimated[i])
            .collect();
        let n = free.len();
        let prior = self.config.prior_weight.sqrt();
        let rim_weight = RIM_WEIGHT.sqrt();
        let image_residuals: usize = observations.iter().map(Observation::residuals).sum();
        let residuals = |q: &[f64]| -> DVector<f64> {
            let pred = self.predict(q);
            let centres = self.kinematics.marker_centres(q);
            let mut r = Vec::with_capacity(image_residuals + n);
            for observation in observations {
                match observation {
                    &Observation::Centroid {
                        camera,
                        marker,
                        centroid,
                        weight,
                    } => {
                        let w = weight.sqrt();
                        match pred[camera][marker] {
                            Some(image) => {
                                r.push(w * (centroid.x - image.centre.x));
                                r.push(w * (centroid.y - image.centre.y));
                            }
                            // Behind the camera: a large, smooth penalty.
                            None => {
                                r.push(1e3);
                                r.push(1e3);
                            }
                        }
                    }
                    Observation::Rim {
                        camera,
                        marker,
                        rays,
                    } => {
                        // Each rim pixel's ray grazes the sphere.
                        let centre = centres[*marker];
                        let radius = self.radii[*marker];
                        let f = self.cameras[*camera].fx;
                        for (o, d) in rays {
                            r.push(rim_weight * rim_residual(o, d, &centre, radius, f));
                        }
                    }
                }
            }
            for &i in &free {
                r.push(prior * (q[i] - start[i]));
            }
            DVector::from_vec(r)
        };
        let mut q = start.to_vec();
        if n == 0 || observations.is_empty() {
            return Fit {
                q,
                spread: vec![None; start.len()],
                sigma: vec![None; start.len()],
                residual_px: 0.0,
            };
        }
        let mut r = residuals(&q);
        let mut cost = r.norm_squared();
        let mut mu = 1e-3;
        let h = 1e-6;
        let mut jacobian = DMatrix::zeros(r.len(), n);
        for _ in 0..30 {
            for (k, &i) in free.iter().enumerate() {
                let mut plus = q.clone();
                let mut minus = q.clone();
                plus[i] += h;
                minus[i] -= h;
                let d = (residuals(&plus) - residuals(&minus)) / (2.0 * h);
                jacobian.set_column(k, &d);
            }
            // The model's residual is (observed - predicted): J here is d r / d q.
            let jt = jacobian.transpose();
            let jtj = &jt * &jacobian;
            let grad = &jt * &r;
            let mut improved = false;
            for _ in 0..8 {
                let mut a = jtj.clone();
                for d in 0..n {
                    a[(d, d)] += mu * (1.0 + jtj[(d, d)]);
                }
                let Some(step) = a.cholesky().map(|ch| ch.solve(&(-&grad))) else {
                    mu *= 10.0;
                    continue;
                };
                let mut trial = q.clone();
                for (k, &i) in free.iter().enumerate() {
                    trial[i] = (q[i] + step[k]).clamp(self.limits[i].0, self.limits[i].1);
                }
                let r_trial = residuals(&trial);
                let cost_trial = r_trial.norm_squared();
                if cost_trial < cost {
                    let gain = cost - cost_trial;
                    q = trial;
                    r = r_trial;
                    cost = cost_trial;
                    mu = (mu * 0.3).max(1e-9);
                    improved = gain > 1e-12 * (1.0 + cost);
                    break;
                }
                mu *= 10.0;
            }
            if !improved {
                break;
            }
        }
        let m: f64 = observations.iter().map(Observation::weight).sum();
        let image_cost: f64 = r.iter().take(image_residuals).map(|x| x * x).sum();
        let residual_px = (image_cost / m.max(1e-9)).sqrt();
        // The fit's spread, s^2 (J^T J)^-1 with s the RMS residual (at least a quarter pixel):
        // what the estimator itself goes by (a joint counts as measured for its rate below
        // RATE_SIGMA on this scale).
        let jtj = jacobian.transpose() * &jacobian;
        let scale = residual_px.max(0.25).powi(2);
        let inverse = jtj.try_inverse();
        let mut spread = vec![None; start.len()];
        for (k, &i) in free.iter().enumerate() {
            spread[i] = inverse
                .as_ref()
                .map(|inv| (inv[(k, k)].max(0.0) * scale).sqrt())
                .filter(|s| s.is_finite());
        }
        // The standard deviation reported: PIXEL_SIGMA_PX on every weighted image residual (the
        // fit's residual is mostly the models' own misfit, green's rim against the white base,
        // not the error of the centres), and what the held joints' own deviation from where they
        // are held (HELD_SIGMA_RAD: they sag under gravity) moves the fitted ones by.
        let mut sigma = vec![None; start.len()];
        if let Some(inv) = &inverse {
            // A sandwich: the image residuals at PIXEL_SIGMA_PX, the pull's rows at the
            // prediction's own variance (the last estimate's, plus a frame's unforeseen move).
            let image = jacobian.rows(0, image_residuals);
            let mut meat = image.transpose() * image * PIXEL_SIGMA_PX.powi(2);
            let w = self.config.prior_weight;
            for (k, &i) in free.iter().enumerate() {
                meat[(k, k)] += w * w * prediction_variance[i];
            }
            let mut covariance = inv * meat * inv;
            let held: Vec<usize> = (0..start.len())
                .filter(|&i| !self.config.estimated[i])
                .collect();
            if !held.is_empty() {
                let mut held_jacobian = DMatrix::zeros(r.len(), held.len());
                for (k, &i) in held.iter().enumerate() {
                    let mut plus = q.clone();
                    let mut minus = q.clone();
                    plus[i] += h;
                    minus[i] -= h;
                    held_jacobian
                        .set_column(k, &((residuals(&plus) - residuals(&minus)) / (2.0 * h)));
                }
                // How the fit moves per radian of each held joint, by how far each may be off.
                let axes = self.kinematics.forward(&q).joint_axes;
                let off = DMatrix::from_diagonal(&DVector::from_iterator(
                    held.len(),
                    held.iter().map(|&i| held_sigma(&axes[i]).powi(2)),
                ));
                let moves = inv * (jacobian.transpose() * held_jacobian);
                covariance += &moves * off * moves.transpose();
            }
            for (k, &i) in free.iter().enumerate() {
                sigma[i] = Some(covariance[(k, k)].max(0.0).sqrt()).filter(|s| s.is_finite());
            }
        }
        Fit {
            q,
            spread,
            sigma,
            residual_px,
        }
    }

    /// Each marker located in 3D from both images alone (see [`locate_sphere`]): by its centroid
    /// where a camera saw it whole, by its free rim where it was fitted by its rim. The fitted pose
    /// only gives the search its start.
    fn triangulate(
        &self,
        detections: &[Vec<MarkerDetection>],
        rims: &[Vec<Option<Vec<Vector2<f64>>>>],
        q: &[f64],
    ) -> Vec<Option<Point3<f64>>> {
        let centres = self.kinematics.marker_centres(q);
        (0..self.radii.len())
            .map(|m| {
                let views: Vec<Option<SphereView>> = detections
                    .iter()
                    .zip(rims)
                    .map(|(det, rim)| match (&rim[m], det[m].visibility) {
                        (Some(rim), _) => Some(SphereView::Rim(rim.clone())),
                        (None, Visibility::Whole) => det[m].centroid.map(SphereView::Centre),
                        (None, _) => None,
                    })
                    .collect();
                locate_sphere(&self.cameras, &views, self.radii[m], centres[m]).map(|(p, _)| p)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Xorshift;
    use crate::vision::sphere::outline;

    fn estimator(
        estimated: [bool; 4],
    ) -> (JointEstimator, Kinematics, Vec<CameraCalibration>, Vec<f64>) {
        let robot = RobotDescription::default_robot();
        let cameras = crate::vision::sphere::spec_cameras();
        let config = EstimatorConfig {
            estimated: estimated.to_vec(),
            held: vec![0.0; 4],
            prior_weight: 1.0,
        };
        let radii = robot.markers.iter().map(|m| m.radius).collect();
        (
            JointEstimator::new(&robot, cameras.clone(), config),
            Kinematics::new(&robot),
            cameras,
            radii,
        )
    }

    /// Ideal blobs: each marker's exact sphere image, as if nothing hid anything.
    fn ideal_blobs(
        k: &Kinematics,
        cameras: &[CameraCalibration],
        radii: &[f64],
        q: &[f64],
    ) -> Vec<Vec<Blob>> {
        let centres = k.marker_centres(q);
        cameras
            .iter()
            .map(|cam| {
                centres
                    .iter()
                    .zip(radii)
                    .map(|(c, &r)| {
                        let image = cam.project_sphere(c, r).unwrap();
                        Blob {
                            area: image.area.round() as u64,
                            centroid: image.centre,
                            ..Blob::default()
                        }
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn follows_a_moving_arm_from_ideal_blobs() {
        let (mut est, k, cameras, radii) = estimator([false, true, true, true]);
        // vision1's motion, sampled at 30 Hz for 10 s.
        for i in 1..=300 {
            let t = i as f64 / 30.0;
            let q = [
                0.0,
                std::f64::consts::FRAC_PI_2 * (std::f64::consts::PI * t / 15.0).sin(),
                std::f64::consts::FRAC_PI_2 * (std::f64::consts::PI * t / 20.0).sin(),
                std::f64::consts::FRAC_PI_2 * (std::f64::consts::PI * t / 18.0).sin(),
            ];
            let e = est.estimate(&ideal_blobs(&k, &cameras, &radii, &q), &[]);
            for (j, (a, b)) in e.q.iter().zip(&q).enumerate().skip(1) {
                assert!((a - b).abs() < 1e-3, "t {t}: joint {}: {a} vs {b}", j + 1);
            }
            assert_eq!(e.q[0], 0.0, "a held joint stays held");
            assert!(e.residual_px < 0.05, "{}", e.residual_px);
            // Every marker is whole in both views, so all of them triangulate, onto the truth.
            for (m, p) in e.triangulated.iter().enumerate() {
                let truth = k.marker_centres(&q)[m];
                assert!((p.unwrap() - truth).norm() < 1e-3, "marker {m}");
            }
        }
    }

    /// A standard normal draw (Box-Muller).
    fn normal(rng: &mut Xorshift) -> f64 {
        let (u, v) = (rng.uniform().max(1e-300), rng.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    #[test]
    fn the_sigma_is_calibrated_for_centroids_off_by_the_pixel_noise_it_assumes() {
        // Every whole marker's centroid off its sphere's image centre by PIXEL_SIGMA_PX per
        // coordinate, at random: the reported sigma then covers the error as a standard deviation
        // should (68 % within one, 95 % within two), for all four joints estimated, and for three
        // with the fourth held off where it is held by its own sigma (HELD_SIGMA_RAD, its axis
        // horizontal).
        let q = [0.7, 0.3, -0.4, 0.8];
        let mut rng = Xorshift::new(3);
        for (estimated, held_off) in [
            ([true; 4], 0.0),
            ([true, false, true, true], HELD_SIGMA_RAD),
        ] {
            let (mut within, mut within2, mut n) = (0usize, 0usize, 0usize);
            for _ in 0..400 {
                let (mut est, k, cameras, radii) = estimator(estimated);
                est.previous = q.to_vec();
                est.config.prior_weight = 0.0;
                let mut truth = q;
                truth[1] += held_off * normal(&mut rng);
                let mut blobs = ideal_blobs(&k, &cameras, &radii, &truth);
                for b in blobs.iter_mut().flatten() {
                    b.centroid += Vector2::new(normal(&mut rng), normal(&mut rng)) * PIXEL_SIGMA_PX;
                }
                let e = est.estimate(&blobs, &[]);
                for j in (0..4).filter(|&j| estimated[j]) {
                    let z = (e.q[j] - truth[j]).abs() / e.sigma[j].unwrap();
                    within += usize::from(z <= 1.0);
                    within2 += usize::from(z <= 2.0);
                    n += 1;
                }
            }
            let (w1, w2) = (within as f64 / n as f64, within2 as f64 / n as f64);
            assert!(
                (0.62..=0.74).contains(&w1),
                "{estimated:?}: {w1} within one sigma"
            );
            assert!(
                (0.92..=0.98).contains(&w2),
                "{estimated:?}: {w2} within two"
            );
        }
    }

    #[test]
    fn a_half_hidden_marker_counts_by_its_rim() {
        // The red marker (the end effector's) half hidden in camera1: its centroid is biased by a
        // third of its radius. By its rim, the estimate stays on the truth.
        let q = [0.0, 0.4, -0.5, 0.9];
        let run = |use_rim: bool| {
            let (mut est, k, cameras, radii) = estimator([false, true, true, true]);
            // Start from the truth, as if tracking already.
            est.previous = q.to_vec();
            let mut blobs = ideal_blobs(&k, &cameras, &radii, &q);
            let centres = k.marker_centres(&q);
            let red = 3;
            let image = cameras[0]
                .project_sphere(&centres[red], radii[red])
                .unwrap();
            let r_px = image.radius();
            blobs[0][red].area = (image.area * 0.5) as u64;
            blobs[0][red].centroid = image.centre + Vector2::new(-0.42 * r_px, 0.0);
            let mut regions = vec![vec![Vec::new(); 4]; 2];
            if use_rim {
                regions[0][red] = vec![Region {
                    blob: blobs[0][red],
                    max_radius: r_px,
                    rim: outline(&cameras[0], &centres[red], radii[red], (1.7, 4.6)),
                    against: Vec::new(),
                }];
            }
            let e = est.estimate(&blobs, &regions);
            assert_eq!(e.detections[0][red].visibility, Visibility::Partial);
            e.q.iter()
                .zip(&q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let by_rim = run(true);
        let by_centroid = run(false);
        // A sliver (a tenth of the disc) with too little rim: its centroid, 0.8 of a radius off the
        // centre's image, is left out rather than pulling the fit.
        let sliver = {
            let (mut est, k, cameras, radii) = estimator([false, true, true, true]);
            est.previous = q.to_vec();
            let mut blobs = ideal_blobs(&k, &cameras, &radii, &q);
            let red = 3;
            let image = cameras[0]
                .project_sphere(&k.marker_centres(&q)[red], radii[red])
                .unwrap();
            let r_px = image.radius();
            blobs[0][red].area = (image.area * 0.1) as u64;
            blobs[0][red].centroid = image.centre + Vector2::new(-0.8 * r_px, 0.0);
            let e = est.estimate(&blobs, &vec![vec![Vec::new(); 4]; 2]);
            assert_eq!(e.detections[0][red].visibility, Visibility::Partial);
            e.q.iter()
                .zip(&q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        assert!(sliver < 2e-3, "with a sliver: {sliver} rad");
        assert!(by_rim < 2e-3, "by rim: {by_rim} rad");
        assert!(
            by_centroid > 2.0 * by_rim,
            "by centroid {by_centroid} vs rim {by_rim}"
        );
    }

    #[test]
    fn a_marker_a_twentieth_hidden_counts_by_its_rim() {
        // As in vision2 at 88.9 s: camera1 sees neither blue nor red, and in camera2 a link in
        // front hides a twentieth of blue, too little to tell by its area (it counts as whole),
        // but its centroid lies a twentieth of a radius off its centre's image. Its rim (the
        // outline but the hidden part) puts the centre back, and the fit by it stays on the truth.
        let q = [0.3, 0.0, -0.6, 0.8];
        let (blue, red) = (2, 3);
        let run = |rim_arc: Option<(f64, f64)>, hidden: bool| {
            let (mut est, k, cameras, radii) = estimator([true, false, true, true]);
            est.previous = q.to_vec();
            let mut blobs = ideal_blobs(&k, &cameras, &radii, &q);
            for m in [blue, red] {
                blobs[0][m] = Blob::default();
            }
            let centre = k.marker_centres(&q)[blue];
            let image = cameras[1].project_sphere(&centre, radii[blue]).unwrap();
            let mut regions = vec![vec![Vec::new(); 4]; 2];
            if hidden {
                // A segment of a twentieth of the disc (half-angle 0.635 rad) towards the
                // outline's point at angle 0, whose own centroid lies 0.885 radii out.
                let side = outline(&cameras[1], &centre, radii[blue], (0.0, 0.0))[0];
                let towards = (side - image.centre).normalize();
                blobs[1][blue].area = (image.area * 0.95) as u64;
                blobs[1][blue].centroid =
                    image.centre - towards * (0.05 / 0.95 * 0.885 * image.radius());
            }
            if let Some(arc) = rim_arc {
                regions[1][blue] = vec![Region {
                    blob: blobs[1][blue],
                    max_radius: image.radius(),
                    rim: outline(&cameras[1], &centre, radii[blue], arc),
                    against: Vec::new(),
                }];
            }
            let e = est.estimate(&blobs, &regions);
            assert_eq!(e.detections[1][blue].visibility, Visibility::Whole);
            (e.q[3] - q[3]).abs()
        };
        let tau = std::f64::consts::TAU;
        let by_rim = run(Some((0.635, tau - 0.635)), true);
        let by_centroid = run(None, true);
        assert!(by_rim < 2e-3, "by its rim: {by_rim} rad");
        assert!(
            by_centroid > 3.0 * by_rim,
            "by its centroid {by_centroid} vs its rim {by_rim}"
        );
        // Seen whole, with a gap in its rim where a link behind it leaves its outline: the
        // centroid and the rim agree, and it counts by its centroid, as precisely.
        let whole = run(Some((0.3, tau - 0.3)), false);
        assert!(whole < 1e-3, "whole: {whole} rad");
    }

    #[test]
    fn the_sigma_of_a_joint_the_images_cannot_see_grows_with_its_unforeseen_moves() {
        // Straight up, no image shows joint1. It wanders off its known start by MOTION_SIGMA_RAD a
        // frame at random: its estimate stays at the prediction, and its sigma, grown by the
        // same each frame, covers the error as a standard deviation should.
        let mut rng = Xorshift::new(11);
        let (mut within, mut within2, trials) = (0usize, 0usize, 300);
        for _ in 0..trials {
            let (mut est, k, cameras, radii) = estimator([true; 4]);
            let mut truth = [0.0; 4];
            let mut z = 0.0;
            for frame in 1..=8 {
                truth[0] += MOTION_SIGMA_RAD * normal(&mut rng);
                let e = est.estimate(&ideal_blobs(&k, &cameras, &radii, &truth), &[]);
                let sigma = e.sigma[0].unwrap();
                let grown = MOTION_SIGMA_RAD * (frame as f64).sqrt();
                assert!(
                    (sigma / grown - 1.0).abs() < 0.05,
                    "frame {frame}: {sigma} rad"
                );
                z = (e.q[0] - truth[0]).abs() / sigma;
            }
            within += usize::from(z <= 1.0);
            within2 += usize::from(z <= 2.0);
        }
        let (w1, w2) = (
            within as f64 / trials as f64,
            within2 as f64 / trials as f64,
        );
        assert!((0.6..=0.76).contains(&w1), "{w1} within one sigma");
        assert!((0.92..=0.98).contains(&w2), "{w2} within two");
    }

    #[test]
    fn a_joint_the_images_hardly_see_is_not_carried_on_at_its_error_rate() {
        // Nearly straight up, joint1 hardly moves any marker's image: a twentieth of a pixel of
        // bias in one frame moves its estimate, which the next frame (exact blobs) must not take
        // for a rate and carry on (the old constant-rate start took it twice as far).
        let q = [0.0, 0.0, 0.01, 0.01];
        let (mut est, k, cameras, radii) = estimator([true, false, true, true]);
        est.previous = q.to_vec();
        let mut blobs = ideal_blobs(&k, &cameras, &radii, &q);
        blobs[1][2].centroid.x += 0.05;
        let first = est.estimate(&blobs, &[]);
        let e1 = first.q[0] - q[0];
        // Its sigma is the prediction's (the known start and a frame's unforeseen move), not
        // the images', which measure joints 3 and 4 more than ten times as closely.
        let sigma = |j: usize| first.sigma[j].unwrap();
        assert!(
            sigma(0) > 0.9 * MOTION_SIGMA_RAD && sigma(0) > 10.0 * sigma(2).max(sigma(3)),
            "joint1 is not measured there: {:?}",
            first.sigma
        );
        assert!(e1.abs() > 0.01, "the bias moves joint1: {e1}");
        let second = est.estimate(&ideal_blobs(&k, &cameras, &radii, &q), &[]);
        let e2 = second.q[0] - q[0];
        assert!(e2.abs() <= e1.abs(), "{e1} then {e2}");
    }

    #[test]
    fn garbage_blobs_give_finite_in_limit_angles() {
        let (mut est, _, _, _) = estimator([true; 4]);
        let mut rng = Xorshift::new(0x2545f4914f6cdd1d);
        let mut next = move || rng.uniform();
        for _ in 0..200 {
            let blobs: Vec<Vec<Blob>> = (0..2)
                .map(|_| {
                    (0..4)
                        .map(|_| Blob {
                            area: (next() * 3000.0) as u64,
                            centroid: Vector2::new(
                                next() * 2000.0 - 600.0,
                                next() * 2000.0 - 600.0,
                            ),
                            ..Blob::default()
                        })
                        .collect()
                })
                .collect();
            let e = est.estimate(&blobs, &[]);
            let limits = Kinematics::new(&RobotDescription::default_robot()).limits();
            for (a, (lo, hi)) in e.q.iter().zip(limits) {
                assert!(a.is_finite() && *a >= lo && *a <= hi, "{a}");
            }
            assert!(e.residual_px.is_finite());
            assert!(e.sigma.iter().flatten().all(|s| s.is_finite()));
        }
    }
}
