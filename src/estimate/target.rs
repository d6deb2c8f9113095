//! The target's 3D position from the two images alone. In each image, a circle of the size a
//! sphere of the target's radius would have is fitted to the free rim of each orange region (the
//! part of its outline next to background, not next to a marker or a link in front of it), so the
//! sphere is found even when the arm hides part of it, which it does whenever the end effector is
//! on the target; a box of the same colour beside it does not fit a circle and is passed over. The
//! two centres are triangulated, correcting for the offset between a sphere's image centre and its
//! centre's projection.
//!
//! Where it cannot be located whole, what the images show of it near where its track predicts it
//! is measured, with how well each direction is: pieces of its outline in one camera or both (a
//! camera measures the two directions across its line of sight), in a camera that shows too
//! little of its outline to fit, the box its pixels bound its image centre to (where the
//! prediction lies outside it), and in a camera where nothing of it shows but a marker's disc
//! lies there, the disc it hides behind (its centre within the difference of the two image radii
//! of the disc's).
//!
//! Pure maths, no Bevy, no ground truth: the inputs are the orange regions found in each image,
//! the camera calibrations, the target's radius, the prediction and the markers as the joint
//! estimate has them.

use nalgebra::{Matrix3, Point3, Vector2, Vector3};

use crate::estimate::track::TargetTrack;
use crate::estimate::{JointEstimate, JointEstimator, Visibility};
use crate::vision::camera::triangulate;
use crate::vision::sphere::{
    CENTRE_SIGMA_PX, MAX_REPROJECTION_PX, MAX_RIM_RMS_PX, MEASURE_PULL, MIN_RIM, MIN_RIM_SECTORS,
    MIN_VIEW_RIM, NEAR_MARGIN_PX, SphereMeasurement, SphereView, locate_sphere, measure_sphere,
    regions_near, rim_near, sectors,
};
use crate::vision::{CameraCalibration, Region};

/// How far (px) the target's image may lie from where its predicted position puts it, for the
/// pieces of it that [`TargetLocator::locate`] measures when it cannot locate it whole: about 0.4 m
/// at the cameras' distance, less than the distractor box's offset.
pub const PREDICTED_MARGIN_PX: f64 = 10.0;

/// Where vision puts the target when nothing of it shows in one camera but a marker's disc lies
/// where it was predicted: behind that disc, its image centre within the difference of the two
/// image radii of the disc's centre. Never tighter than this (px).
pub const HIDDEN_MIN_SLACK_PX: f64 = 1.0;

/// The standard deviation of a hidden target's image centre about the centre of the disc that
/// hides it, as a multiple of the difference of the two image radii: not half of it, as if spread
/// evenly over the disc, since the end effector's marker hides the target while the end effector
/// is on it, off centre the same way frame after frame (docs/design.md).
pub const HIDDEN_SPREAD: f64 = 1.5;

/// How far (px) the extreme pixels of the target's colour near its prediction may spread past
/// one image diameter and still be taken for pieces of it (the image radius is the prediction's).
pub const EXTENT_SLACK_PX: f64 = 1.0;

/// The least spread (px) of an image centre measured by the extent of its pieces.
pub const EXTENT_MIN_SIGMA_PX: f64 = 0.5;

/// A sphere's image disc: centre and radius (px).
pub type ImageDisc = (Vector2<f64>, f64);

/// The markers as the joint estimate has them: the end effector's marker hides the target when
/// the end effector is on it, and a marker's edge against the target is the target's outline where
/// the marker lies behind it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MarkerScene {
    /// Each marker's centre, robot frame (m), in palette order.
    pub centres: Vec<Point3<f64>>,
    /// Each marker's radius (m).
    pub radii: Vec<f64>,
    /// Per camera, per marker: its image disc (centre, radius; px) where it was seen whole.
    pub discs: Vec<Vec<Option<ImageDisc>>>,
}

impl MarkerScene {
    /// The markers as `estimator` has them in `estimate`: centres at its joint angles, and the
    /// discs of those seen whole.
    pub fn of(estimator: &JointEstimator, estimate: &JointEstimate) -> Self {
        Self {
            centres: estimator.marker_centres(&estimate.q),
            radii: estimator.marker_radii().to_vec(),
            discs: estimate
                .detections
                .iter()
                .map(|camera| {
                    camera
                        .iter()
                        .map(|d| {
                            d.centroid
                                .filter(|_| d.visibility == Visibility::Whole)
                                .map(|c| (c, d.radius()))
                        })
                        .collect()
                })
                .collect(),
        }
    }
}

/// How one camera's image counted for the target in one frame pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetSeen {
    /// Its outline counted in locating it with the other camera.
    Located,
    /// Pieces of its outline near the prediction counted, or the box its pixels there bound it to.
    Piece,
    /// Nothing of it showed near the prediction, and a marker's disc there hides it.
    Behind,
    /// Nothing counted.
    Unseen,
}

impl TargetSeen {
    /// A short lowercase name for reports.
    pub fn name(self) -> &'static str {
        match self {
            TargetSeen::Located => "located",
            TargetSeen::Piece => "piece",
            TargetSeen::Behind => "behind",
            TargetSeen::Unseen => "unseen",
        }
    }
}

/// What one camera made of the target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetSighting {
    /// How this image counted.
    pub seen: TargetSeen,
    /// Image centre (px) of the circle taken for the sphere, if one fitted.
    pub centre: Option<Vector2<f64>>,
    /// RMS distance (px) of its rim from that circle.
    pub rim_rms_px: Option<f64>,
    /// Orange regions seen in the image (the sphere, a distractor, pieces of them).
    pub regions: usize,
}

/// The target as vision saw it in one frame pair.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetObservation {
    /// The sphere's centre, robot frame (m), when both cameras saw enough of it and agree.
    pub position: Option<Point3<f64>>,
    /// What the images measure of its centre, with how well each direction is measured: the
    /// position's fit when there is one, else whatever pieces of its outline show near where it
    /// was predicted (one camera measures only the two directions across its line of sight).
    pub measurement: Option<SphereMeasurement>,
    /// Per camera: what was seen.
    pub sightings: Vec<TargetSighting>,
}

/// A circle of known radius fitted to rim pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
struct CircleFit {
    centre: Vector2<f64>,
    rms: f64,
}

/// Fits a circle to rim pixel centres by Gauss-Newton from `start`: of radius `radius` (px) when
/// given, else of the radius that fits best. `None` when the rim is too short, too narrow an arc,
/// or not a circle (of that size).
fn fit_circle(rim: &[Vector2<f64>], radius: Option<f64>, start: Vector2<f64>) -> Option<CircleFit> {
    if rim.len() < MIN_RIM {
        return None;
    }
    // A digital disc's edge pixels have their centres half a pixel inside its outline on average.
    let mut r = match radius {
        Some(radius) if radius.is_finite() && radius > 1.0 => radius - 0.5,
        Some(_) => return None,
        None => rim.iter().map(|p| (p - start).norm()).sum::<f64>() / rim.len() as f64,
    };
    let mut c = start;
    for _ in 0..20 {
        // Parameters (cx, cy, r); r held when the radius is given.
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for p in rim {
            let d = p - c;
            let dist = d.norm().max(1e-9);
            let j = Vector3::new(-d.x / dist, -d.y / dist, -1.0);
            jtj += j * j.transpose();
            jtr += j * (dist - r);
        }
        if radius.is_some() {
            // Hold r: a unit row and column for it.
            for k in 0..3 {
                jtj[(2, k)] = 0.0;
                jtj[(k, 2)] = 0.0;
            }
            jtj[(2, 2)] = 1.0;
            jtr[2] = 0.0;
        }
        let step = jtj.try_inverse()? * (-jtr);
        c += Vector2::new(step[0], step[1]);
        r += step[2];
        if step.norm() < 1e-4 {
            break;
        }
    }
    let rms = (rim
        .iter()
        .map(|p| ((p - c).norm() - r).powi(2))
        .sum::<f64>()
        / rim.len() as f64)
        .sqrt();
    let covered = sectors(rim, c);
    let finite = c.iter().all(|x| x.is_finite()) && r.is_finite() && r > 0.5;
    (finite && rms <= MAX_RIM_RMS_PX && covered >= MIN_RIM_SECTORS)
        .then_some(CircleFit { centre: c, rms })
}

/// Finds the target sphere in each frame pair, near where its [`TargetTrack`] expects it.
#[derive(Clone, Debug)]
pub struct TargetLocator {
    cameras: Vec<CameraCalibration>,
    radius: f64,
}

impl TargetLocator {
    /// A locator for a sphere of `radius` (m) seen by these cameras.
    pub fn new(cameras: Vec<CameraCalibration>, radius: f64) -> Self {
        Self { cameras, radius }
    }

    /// The image radius (px) of the sphere at `centre` in camera `c`.
    fn image_radius(&self, c: usize, centre: &Point3<f64>) -> Option<f64> {
        let image = self.cameras[c].project_sphere(centre, self.radius)?;
        Some(image.radius())
    }

    /// The best circle among a camera's regions, of image radius `radius` (px) if given.
    fn best_fit(regions: &[Region], radius: Option<f64>) -> Option<CircleFit> {
        regions
            .iter()
            .filter_map(|r| fit_circle(&r.rim, radius, r.blob.centroid))
            .min_by(|a, b| a.rms.total_cmp(&b.rms))
    }

    /// The target from each camera's orange regions (in camera order) in the frames of time `t`,
    /// given its track (where it predicts the target then, else where it was last located) and
    /// the markers as the joint estimate has them. Feed the result back to the track.
    pub fn locate(
        &self,
        regions: &[Vec<Region>],
        track: &TargetTrack,
        t: f64,
        markers: &MarkerScene,
    ) -> TargetObservation {
        let n = regions.len().min(self.cameras.len());
        let predicted = track.predict(t);
        let near = predicted.or(track.last_located());
        // Circles fitted in each image alone: of the image size where the target is predicted or
        // was last seen, or else (never seen, or seen long ago at another depth) of any size.
        let fits: Vec<Option<CircleFit>> = (0..n)
            .map(|c| {
                let expected = near.and_then(|p| self.image_radius(c, &p));
                Self::best_fit(&regions[c], expected)
                    .or_else(|| expected.and_then(|_| Self::best_fit(&regions[c], None)))
            })
            .collect();
        // A start: both circles triangulated, or else where it is predicted or was last seen.
        // Then the sphere's centre fitted to the free rims in both images at once, so that a short
        // arc in one image (the arm hiding most of the sphere there) still counts.
        let start = self.triangulate(&fits).or(near);
        let joint = start.and_then(|s| self.fit_rims(&regions[..n], s, markers));
        let position = joint.as_ref().map(|(p, _)| *p);
        // What the pieces that show measure: the position's fit, or else (the arm hides most of
        // the sphere, as it does whenever the end effector is on it) the outline near where the
        // target is predicted, in one camera or both. Only near the prediction: a box corner can
        // pass for a piece of the sphere's outline, but not there.
        let (measurement, seen) = match (&joint, predicted) {
            (Some((p, rms)), _) => (
                self.measure(&regions[..n], *p, markers),
                rms.iter()
                    .map(|r| match r {
                        Some(_) => TargetSeen::Located,
                        None => TargetSeen::Unseen,
                    })
                    .collect(),
            ),
            (None, Some(p)) => {
                self.measure_pieces(&regions[..n], p, track.held().unwrap_or(p), markers)
            }
            (None, None) => (None, Vec::new()),
        };
        TargetObservation {
            position,
            measurement,
            sightings: (0..regions.len())
                .map(|c| {
                    let (centre, rms) = match &joint {
                        Some((p, rms)) => (
                            self.cameras
                                .get(c)
                                .and_then(|cam| cam.project_sphere(p, self.radius))
                                .map(|i| i.centre),
                            rms.get(c).copied().flatten(),
                        ),
                        None => (None, None),
                    };
                    TargetSighting {
                        seen: seen.get(c).copied().unwrap_or(TargetSeen::Unseen),
                        centre,
                        rim_rms_px: rms,
                        regions: regions[c].len(),
                    }
                })
                .collect(),
        }
    }

    /// Per camera, the outline of the regions on the sphere's image at `near`, give or take
    /// `margin` px: their free rim, and their edges against markers wholly behind a sphere at
    /// `near` (one that may cut into it, as the end effector's does, may be in front at the edge).
    fn views(
        &self,
        regions: &[Vec<Region>],
        near: Point3<f64>,
        margin: f64,
        markers: &MarkerScene,
    ) -> Vec<Option<SphereView>> {
        regions
            .iter()
            .zip(&self.cameras)
            .map(|(rs, cam)| {
                let image = cam.project_sphere(&near, self.radius)?;
                let radius = image.radius();
                let depth = (near - cam.position).norm();
                let behind = |k: usize| match (markers.centres.get(k), markers.radii.get(k)) {
                    (Some(c), Some(r)) => (c - cam.position).norm() > depth + self.radius + r,
                    _ => false,
                };
                let rim = rim_near(rs, image.centre, radius, margin, behind);
                (!rim.is_empty()).then_some(SphereView::Rim(rim))
            })
            .collect()
    }

    /// The sphere's centre fitted (from `start`) to the free rim of the region near its image in
    /// each camera (see [`locate_sphere`]), with each camera's RMS rim distance (px).
    fn fit_rims(
        &self,
        regions: &[Vec<Region>],
        start: Point3<f64>,
        markers: &MarkerScene,
    ) -> Option<(Point3<f64>, Vec<Option<f64>>)> {
        locate_sphere(
            &self.cameras,
            &self.views(regions, start, NEAR_MARGIN_PX, markers),
            self.radius,
            start,
        )
    }

    /// What the pieces of the target near its predicted position `predicted` measure (see
    /// [`measure_sphere`]) and, in each camera where nothing of it shows there, the marker disc it
    /// hides behind; in the directions they do not measure, held at `held` (where the track had
    /// it at its last sighting, see [`TargetTrack::held`]).
    fn measure_pieces(
        &self,
        regions: &[Vec<Region>],
        predicted: Point3<f64>,
        held: Point3<f64>,
        markers: &MarkerScene,
    ) -> (Option<SphereMeasurement>, Vec<TargetSeen>) {
        let views = self.views(regions, predicted, PREDICTED_MARGIN_PX, markers);
        let shows = |v: &Option<SphereView>| match v {
            Some(SphereView::Rim(rim)) => rim.len() >= MIN_VIEW_RIM,
            Some(SphereView::Centre(_)) => true,
            None => false,
        };
        let mut parts = Vec::new();
        let mut seen = vec![TargetSeen::Unseen; views.len()];
        if views.iter().any(shows)
            && let Some(m) = measure_sphere(&self.cameras, &views, self.radius, held)
        {
            parts.push(m);
            for (s, v) in seen.iter_mut().zip(&views) {
                if shows(v) {
                    *s = TargetSeen::Piece;
                }
            }
        }
        // Too little outline to fit: the pixels of its colour near where it is predicted all
        // lie on its disc, which bounds its image centre.
        for (c, view) in views.iter().enumerate() {
            if !shows(view)
                && let Some(m) = self.extent(c, &regions[c], predicted, held)
            {
                parts.push(m);
                seen[c] = TargetSeen::Piece;
            }
        }
        // Hidden: not a pixel of the target's colour near where it is predicted.
        for (c, view) in views.iter().enumerate() {
            if view.is_none() && seen[c] == TargetSeen::Unseen {
                let discs: Vec<ImageDisc> = markers
                    .discs
                    .get(c)
                    .map(|d| d.iter().flatten().copied().collect())
                    .unwrap_or_default();
                if let Some(m) = self.hidden_behind(c, predicted, held, &discs) {
                    parts.push(m);
                    seen[c] = TargetSeen::Behind;
                }
            }
        }
        (combine(&parts), seen)
    }

    /// What the regions of the target's colour near its predicted image in camera `c` say of
    /// it: every one of their pixels lies on its disc, so its image centre lies within the image
    /// radius of each of their extreme pixels. Where the predicted image centre lies outside that
    /// box, the box's nearest edge measures the target across that line of sight, at the depth
    /// of `held` along it; inside, the pixels say nothing (where the arm hides the rest is no
    /// measure of the centre, and moves with the end effector). `None` when they say nothing, or
    /// span more than the disc.
    fn extent(
        &self,
        c: usize,
        regions: &[Region],
        predicted: Point3<f64>,
        held: Point3<f64>,
    ) -> Option<SphereMeasurement> {
        let camera = self.cameras.get(c)?;
        let image = camera.project_sphere(&predicted, self.radius)?;
        let radius = image.radius();
        let near: Vec<&Region> =
            regions_near(regions, image.centre, radius, PREDICTED_MARGIN_PX).collect();
        let first = near.first()?;
        let mut bounds = first.blob.bounds.map(f64::from);
        for r in &near[1..] {
            let b = r.blob.bounds.map(f64::from);
            bounds = [
                bounds[0].min(b[0]),
                bounds[1].min(b[1]),
                bounds[2].max(b[2]),
                bounds[3].max(b[3]),
            ];
        }
        // Per image axis, the centre lies from the far extreme less the radius to the near one
        // plus it (pixel centres are half a pixel past their indices): the edge nearest the
        // predicted centre if that lies outside, with the box's half width as its spread.
        let axis = |lo: f64, hi: f64, at: f64| -> Option<Option<(f64, f64)>> {
            let (from, to) = (hi + 0.5 - radius, lo + 0.5 + radius);
            if to < from - EXTENT_SLACK_PX {
                return None;
            }
            let spread = (0.5 * (to - from).max(0.0)).max(EXTENT_MIN_SIGMA_PX);
            Some(if at < from.min(to) {
                Some((from.min(to), spread))
            } else if at > to.max(from) {
                Some((to.max(from), spread))
            } else {
                None
            })
        };
        let u = axis(bounds[0], bounds[2], image.centre.x)?;
        let v = axis(bounds[1], bounds[3], image.centre.y)?;
        if u.is_none() && v.is_none() {
            return None;
        }
        let pixel = Vector2::new(
            u.map_or(image.centre.x, |(x, _)| x),
            v.map_or(image.centre.y, |(y, _)| y),
        );
        // The offset between the sphere's image centre and its centre's projection, as predicted.
        let offset = image.centre - camera.project(&predicted)?;
        let (origin, direction) = camera.back_project(&(pixel - offset));
        let depth = (held - origin).dot(&direction);
        let centre = origin + direction.into_inner() * depth;
        // The image's motion per metre at the centre, in the units of the rim and centre
        // residuals; none along an axis the pixels say nothing of.
        let projected = camera.project(&centre)?;
        let step = 1e-3;
        let weights = [u, v].map(|a| a.map_or(0.0, |(_, spread)| CENTRE_SIGMA_PX / spread));
        let mut jacobian = nalgebra::Matrix2x3::zeros();
        for k in 0..3 {
            let mut moved = centre;
            moved[k] += step;
            let d = (camera.project(&moved)? - projected) / step;
            jacobian[(0, k)] = d.x * weights[0];
            jacobian[(1, k)] = d.y * weights[1];
        }
        let information = jacobian.transpose() * jacobian;
        let pull = MEASURE_PULL * information.trace() / 3.0;
        Some(SphereMeasurement {
            centre,
            information: information + Matrix3::identity() * pull,
        })
    }

    /// The target hidden in camera `c` behind one of `discs` (centre, radius; px): the nearest
    /// larger one that its predicted image centre lies on. Its image centre is then within the
    /// difference of the radii of the disc's centre: a measurement of the two directions across
    /// that line of sight, at the depth of `held` along it.
    fn hidden_behind(
        &self,
        c: usize,
        predicted: Point3<f64>,
        held: Point3<f64>,
        discs: &[ImageDisc],
    ) -> Option<SphereMeasurement> {
        let camera = self.cameras.get(c)?;
        let image = camera.project_sphere(&predicted, self.radius)?;
        let radius = image.radius();
        let offset = |d: &ImageDisc| (d.0 - image.centre).norm();
        let &(disc_centre, disc_radius) = discs
            .iter()
            .filter(|d| d.1 > radius && offset(d) < d.1)
            .min_by(|a, b| offset(a).total_cmp(&offset(b)))?;
        let sigma_px = (disc_radius - radius).max(HIDDEN_MIN_SLACK_PX) * HIDDEN_SPREAD;
        let (origin, direction) = camera.back_project(&disc_centre);
        let depth = (held - origin).dot(&direction);
        let centre = origin + direction.into_inner() * depth;
        // Weights in the units of the rim and centre residuals (a whole centroid's coordinate,
        // known to CENTRE_SIGMA_PX, weighs 1), per m across the line of sight.
        let across = Matrix3::identity() - direction.into_inner() * direction.transpose();
        let weight = (CENTRE_SIGMA_PX / sigma_px).powi(2) * (camera.fx / depth.max(1e-3)).powi(2);
        let information =
            across * weight + Matrix3::identity() * (MEASURE_PULL * 2.0 * weight / 3.0);
        Some(SphereMeasurement {
            centre,
            information,
        })
    }

    /// What the outlines near `near` measure of the centre (see [`measure_sphere`]).
    fn measure(
        &self,
        regions: &[Vec<Region>],
        near: Point3<f64>,
        markers: &MarkerScene,
    ) -> Option<SphereMeasurement> {
        measure_sphere(
            &self.cameras,
            &self.views(regions, near, NEAR_MARGIN_PX, markers),
            self.radius,
            near,
        )
    }

    fn triangulate(&self, fits: &[Option<CircleFit>]) -> Option<Point3<f64>> {
        let seen: Vec<(&CameraCalibration, Vector2<f64>)> = self
            .cameras
            .iter()
            .zip(fits)
            .filter_map(|(c, f)| Some((c, (*f)?.centre)))
            .collect();
        if seen.len() < 2 {
            return None;
        }
        let rays: Vec<_> = seen.iter().map(|(c, m)| c.back_project(m)).collect();
        let mut centre = triangulate(&rays)?;
        // A sphere's image centre lies a little off its centre's projection (perspective); two
        // rounds of removing that offset, as predicted at the current estimate, converge.
        for _ in 0..2 {
            let rays: Option<Vec<_>> = seen
                .iter()
                .map(|(c, m)| {
                    let image = c.project_sphere(&centre, self.radius)?;
                    let projected = c.project(&centre)?;
                    Some(c.back_project(&(m - (image.centre - projected))))
                })
                .collect();
            centre = triangulate(&rays?)?;
        }
        // Both views must agree on one sphere.
        for (c, m) in &seen {
            let image = c.project_sphere(&centre, self.radius)?;
            if (image.centre - m).norm() > MAX_REPROJECTION_PX {
                return None;
            }
        }
        Some(centre)
    }
}

/// Measurements of one point fused: information added, centres weighted by it.
fn combine(parts: &[SphereMeasurement]) -> Option<SphereMeasurement> {
    let information: Matrix3<f64> = parts.iter().map(|m| m.information).sum();
    let weighted: Vector3<f64> = parts.iter().map(|m| m.information * m.centre.coords).sum();
    let centre = Point3::from(information.try_inverse()? * weighted);
    centre
        .coords
        .iter()
        .all(|c| c.is_finite())
        .then_some(SphereMeasurement {
            centre,
            information,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::Blob;
    use crate::vision::sphere::spec_cameras as cameras;

    /// The region of a digitised disc (centre, radius in px), with the pixels for which
    /// `hidden(u, v)` holds taken away, and its free rim (edge pixels not next to hidden ones).
    fn disc_region(centre: Vector2<f64>, radius: f64, hidden: impl Fn(f64, f64) -> bool) -> Region {
        let inside = |u: i64, v: i64| {
            let p = Vector2::new(u as f64 + 0.5, v as f64 + 0.5);
            (p - centre).norm() <= radius
        };
        let (lo_u, lo_v) = (
            (centre.x - radius) as i64 - 2,
            (centre.y - radius) as i64 - 2,
        );
        let (hi_u, hi_v) = (
            (centre.x + radius) as i64 + 2,
            (centre.y + radius) as i64 + 2,
        );
        let mut pixels = Vec::new();
        let mut rim = Vec::new();
        for v in lo_v..=hi_v {
            for u in lo_u..=hi_u {
                let (x, y) = (u as f64 + 0.5, v as f64 + 0.5);
                if !inside(u, v) || hidden(x, y) {
                    continue;
                }
                pixels.push(Vector2::new(x, y));
                let next = [(-1, 0), (1, 0), (0, -1), (0, 1)];
                let free = next.iter().any(|(du, dv)| !inside(u + du, v + dv));
                let covered = next
                    .iter()
                    .any(|(du, dv)| hidden((u + du) as f64 + 0.5, (v + dv) as f64 + 0.5));
                if free && !covered {
                    rim.push(Vector2::new(x, y));
                }
            }
        }
        let n = pixels.len() as f64;
        let mean = pixels.iter().sum::<Vector2<f64>>() / n;
        let index = |p: &Vector2<f64>, k: usize| (p[k] - 0.5) as u32;
        let bounds = [
            pixels.iter().map(|p| index(p, 0)).min().unwrap_or(0),
            pixels.iter().map(|p| index(p, 1)).min().unwrap_or(0),
            pixels.iter().map(|p| index(p, 0)).max().unwrap_or(0),
            pixels.iter().map(|p| index(p, 1)).max().unwrap_or(0),
        ];
        Region {
            blob: Blob {
                area: pixels.len() as u64,
                centroid: mean,
                bounds,
                ..Blob::default()
            },
            max_radius: pixels.iter().map(|p| (p - mean).norm()).fold(0.0, f64::max),
            rim,
            against: Vec::new(),
        }
    }

    /// The outline of a square (centre, half side in px), as a region whose rim is its edge.
    fn square_region(centre: Vector2<f64>, half: f64) -> Region {
        let mut rim = Vec::new();
        let side = (2.0 * half) as i64;
        for k in 0..side {
            let t = -half + k as f64 + 0.5;
            for p in [
                Vector2::new(t, -half + 0.5),
                Vector2::new(t, half - 0.5),
                Vector2::new(-half + 0.5, t),
                Vector2::new(half - 0.5, t),
            ] {
                rim.push(centre + p);
            }
        }
        Region {
            blob: Blob {
                area: (side * side) as u64,
                centroid: centre,
                ..Blob::default()
            },
            max_radius: half * std::f64::consts::SQRT_2,
            rim,
            against: Vec::new(),
        }
    }

    fn views(centre: &Point3<f64>, radius: f64) -> Vec<(Vector2<f64>, f64)> {
        cameras()
            .iter()
            .map(|c| {
                let image = c.project_sphere(centre, radius).expect("in view");
                (image.centre, image.radius())
            })
            .collect()
    }

    /// The track of a target never seen: no prediction, never located.
    fn unseen() -> TargetTrack {
        TargetTrack::default()
    }

    #[test]
    fn locates_the_sphere_whole_or_half_hidden_and_passes_over_a_box() {
        for p in [[3.0, 0.5, 5.0], [-2.0, 4.0, 4.0], [0.5, -3.0, 5.5]] {
            let centre = Point3::new(p[0], p[1], p[2] + 0.5);
            for hide in [false, true] {
                let locator = TargetLocator::new(cameras(), 0.25);
                let regions: Vec<Vec<Region>> = views(&centre, 0.25)
                    .into_iter()
                    .map(|(c, r)| {
                        // Half hidden: a marker covers everything right of the centre plus 1 px.
                        let sphere = disc_region(c, r, |u, _| hide && u > c.x + 1.0);
                        let distractor = square_region(c + Vector2::new(30.0, 0.0), r * 0.9);
                        vec![distractor, sphere]
                    })
                    .collect();
                let seen = locator.locate(&regions, &unseen(), 0.0, &MarkerScene::default());
                let found = seen.position.unwrap_or_else(|| {
                    panic!(
                        "hidden {hide} {p:?}: {seen:?} {:?}",
                        regions.iter().map(|r| r[1].rim.len()).collect::<Vec<_>>()
                    )
                });
                assert!(
                    (found - centre).norm() < 0.02,
                    "hidden {hide}: {found} vs {centre}"
                );
                for (s, (c, _)) in seen.sightings.iter().zip(views(&centre, 0.25)) {
                    assert!((s.centre.expect("fitted") - c).norm() < 0.4);
                    assert_eq!(s.regions, 2);
                }
            }
        }
    }

    #[test]
    fn a_short_arc_in_one_image_counts_with_the_other_image() {
        let centre = Point3::new(2.0, 3.0, 5.0);
        let v = views(&centre, 0.25);
        let locator = TargetLocator::new(cameras(), 0.25);
        let mut track = TargetTrack::default();
        // Seen whole once, 10 cm away: the track knows roughly where and how large it is.
        let before: Vec<Vec<Region>> = views(&(centre + Vector3::new(0.1, 0.0, 0.0)), 0.25)
            .iter()
            .map(|(c, r)| vec![disc_region(*c, *r, |_, _| false)])
            .collect();
        let seen = locator.locate(&before, &track, 0.0, &MarkerScene::default());
        assert!(seen.position.is_some());
        track.observe_sighting(0.0, seen.position, seen.measurement);
        // Now camera1 sees half of it, camera2 only its left third.
        let (c1, r1) = v[0];
        let (c2, r2) = v[1];
        let regions = vec![
            vec![disc_region(c1, r1, |u, _| u > c1.x + 0.5)],
            vec![disc_region(c2, r2, |u, _| u > c2.x - 0.35 * r2)],
        ];
        assert!(
            fit_circle(&regions[1][0].rim, Some(r2), regions[1][0].blob.centroid).is_none(),
            "camera2's arc alone is too short"
        );
        let found = locator
            .locate(&regions, &track, 0.1, &MarkerScene::default())
            .position
            .expect("found");
        assert!((found - centre).norm() < 0.03, "{found} vs {centre}");
    }

    #[test]
    fn found_again_after_long_unseen_at_another_depth() {
        // Last located far from both cameras; seen next (after a long time hidden) 3 to 4 m
        // nearer to both, so its image is 15 to 30 % larger than where it was last seen.
        let locator = TargetLocator::new(cameras(), 0.25);
        let mut track = TargetTrack::default();
        for (t, p, m) in [
            (0.0, Point3::new(-0.45, 1.2, 4.9), "first"),
            (30.0, Point3::new(2.1, -3.1, 6.0), "again"),
        ] {
            let regions: Vec<Vec<Region>> = views(&p, 0.25)
                .iter()
                .map(|(c, r)| vec![disc_region(*c, *r, |_, _| false)])
                .collect();
            let seen = locator.locate(&regions, &track, t, &MarkerScene::default());
            let found = seen.position.expect(m);
            assert!((found - p).norm() < 0.02, "{m}: {found} vs {p}");
            track.observe_sighting(t, seen.position, seen.measurement);
        }
    }

    #[test]
    fn pieces_near_the_prediction_and_a_marker_hiding_it_measure_the_target() {
        let centre = Point3::new(2.0, 3.0, 5.0);
        let cams = cameras();
        let v = views(&centre, 0.25);
        // Camera1 sees nothing of it: a marker of radius 0.3 m, 2 cm off its centre, hides it.
        // Camera2 sees its left third.
        let (c2, r2) = v[1];
        let regions = vec![
            vec![],
            vec![disc_region(c2, r2, |u, _| u > c2.x - 0.35 * r2)],
        ];
        let marker = centre + Vector3::new(0.02, 0.0, 0.02);
        let disc = |c: &CameraCalibration| {
            let image = c.project_sphere(&marker, 0.3).expect("in view");
            Some((image.centre, image.radius()))
        };
        let hiding = MarkerScene {
            centres: vec![marker],
            radii: vec![0.3],
            discs: vec![vec![disc(&cams[0])], vec![None]],
        };
        let predicted = centre + Vector3::new(0.1, 0.1, -0.1);
        let locator = TargetLocator::new(cams.clone(), 0.25);
        let mut track = TargetTrack::default();
        track.observe_position(0.0, predicted);
        assert_eq!(track.predict(0.1), Some(predicted));
        let seen = locator.locate(&regions, &track, 0.1, &hiding);
        assert_eq!(seen.position, None, "too little for a position");
        let states: Vec<TargetSeen> = seen.sightings.iter().map(|s| s.seen).collect();
        assert_eq!(states, [TargetSeen::Behind, TargetSeen::Piece]);
        let m = seen.measurement.expect("measured");
        let error = m.centre - centre;
        // Camera2 measures x to its outline, and z less well (the arc that shows is its left
        // side); camera1's marker bounds y and z to the difference of the two image radii (about
        // 5 cm here), weakly (HIDDEN_SPREAD), so z keeps a little of the prediction's 0.1 m.
        assert!(error.x.abs() < 0.01 && error.z.abs() < 0.02, "{error}");
        assert!(error.y.abs() < 0.05, "{error}");
        // Without the marker, y stays where it was predicted.
        let seen = locator.locate(&regions, &track, 0.1, &MarkerScene::default());
        let error = seen.measurement.expect("measured").centre - centre;
        assert!(error.y > 0.08, "{error}");
        // Without a prediction, no piece counts.
        assert_eq!(
            locator
                .locate(&regions, &unseen(), 0.1, &hiding)
                .measurement,
            None
        );
    }

    #[test]
    fn pixels_with_too_little_outline_to_fit_still_bound_the_target() {
        let centre = Point3::new(2.0, 3.0, 5.0);
        let v = views(&centre, 0.25);
        // Camera1 sees a strip 3 px high across the middle of the disc, hidden above and below,
        // too little of its outline free to fit; camera2 sees its left third.
        let ((c1, r1), (c2, r2)) = (v[0], v[1]);
        let regions = vec![
            vec![disc_region(c1, r1, |_, y| (y - c1.y).abs() > 1.5)],
            vec![disc_region(c2, r2, |u, _| u > c2.x - 0.35 * r2)],
        ];
        assert!(regions[0][0].rim.len() < MIN_VIEW_RIM);
        let predicted = centre + Vector3::new(0.1, 0.1, -0.1);
        let locator = TargetLocator::new(cameras(), 0.25);
        let mut track = TargetTrack::default();
        track.observe_position(0.0, predicted);
        let seen = locator.locate(&regions, &track, 0.1, &MarkerScene::default());
        assert_eq!(seen.position, None, "too little for a position");
        let states: Vec<TargetSeen> = seen.sightings.iter().map(|s| s.seen).collect();
        assert_eq!(states, [TargetSeen::Piece, TargetSeen::Piece]);
        // The strip spans the disc's width in camera1, which measures y to its ends; without
        // it y stays at the prediction, 0.1 m off (the test above).
        let error = seen.measurement.expect("measured").centre - centre;
        assert!(error.y.abs() < 0.03 && error.x.abs() < 0.01, "{error}");
        // A strip wider than the disc is something else: it bounds nothing.
        let wide = disc_region(c1, r1 * 1.6, |_, y| (y - c1.y).abs() > 1.5);
        let regions = vec![vec![wide], vec![]];
        let seen = locator.locate(&regions, &track, 0.1, &MarkerScene::default());
        assert_eq!(seen.measurement, None);
    }

    #[test]
    fn a_box_alone_a_sliver_or_one_camera_gives_no_position() {
        let centre = Point3::new(1.0, 1.0, 5.0);
        let v = views(&centre, 0.25);
        let locator = TargetLocator::new(cameras(), 0.25);
        let boxes: Vec<Vec<Region>> = v.iter().map(|(c, r)| vec![square_region(*c, *r)]).collect();
        assert_eq!(
            locator
                .locate(&boxes, &unseen(), 0.0, &MarkerScene::default())
                .position,
            None
        );
        // A sliver: only the leftmost fifth of the disc shows.
        let slivers: Vec<Vec<Region>> = v
            .iter()
            .map(|(c, r)| vec![disc_region(*c, *r, |u, _| u > c.x - 0.6 * r)])
            .collect();
        assert_eq!(
            locator
                .locate(&slivers, &unseen(), 0.0, &MarkerScene::default())
                .position,
            None
        );
        let one = vec![vec![disc_region(v[0].0, v[0].1, |_, _| false)], vec![]];
        assert_eq!(
            locator
                .locate(&one, &unseen(), 0.0, &MarkerScene::default())
                .position,
            None
        );
        assert_eq!(
            locator
                .locate(&[], &unseen(), 0.0, &MarkerScene::default())
                .position,
            None
        );
    }
}
