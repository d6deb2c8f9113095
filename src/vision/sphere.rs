//! A sphere of known radius located in 3D from what each camera saw of it: its image centre where
//! it was seen whole, or the free rim of its region (the part of its outline next to background)
//! where something hid part of it. Each rim pixel's ray must graze the sphere, which holds exactly
//! under perspective, off the optical axis too; an image centre must be the sphere's image centre.
//!
//! Pure maths, no Bevy.

use nalgebra::{Matrix3, Point3, Vector2, Vector3};

use super::CameraCalibration;

/// Sectors (of equal angle) a rim's coverage of an outline is counted in.
pub const RIM_SECTORS: usize = 16;
/// Fewest sectors a rim must reach into to count at all: a shorter arc hardly constrains.
pub const MIN_SECTORS_PER_IMAGE: usize = 3;
/// Fewest sectors the best view's rim must reach into, unless some view is a whole image centre.
pub const MIN_RIM_SECTORS: usize = 6;
/// Fewest rim pixels, over all views.
pub const MIN_RIM: usize = 8;
/// Largest RMS distance (px) of a view's rim from the fitted outline: a sphere's outline stays
/// within a few tenths of a pixel of it, a box's corners stand off by a pixel and more.
pub const MAX_RIM_RMS_PX: f64 = 0.6;
/// Largest distance (px) between an image centre seen and the fitted sphere's image centre.
pub const MAX_REPROJECTION_PX: f64 = 1.5;
/// How well (px) a whole sphere's image centre is known: the unit of the weights here (a centre's
/// coordinate weighs 1).
pub const CENTRE_SIGMA_PX: f64 = 0.1;
/// Weight of one rim pixel, relative to one coordinate of a whole image centre: a rim pixel is
/// known to about 0.3 px, a whole sphere's centroid to about 0.1 px.
pub const RIM_WEIGHT: f64 = 0.1;

/// A pixel's ray: origin and unit direction, robot frame.
type Ray = (Point3<f64>, Vector3<f64>);

/// What one camera saw of a sphere.
#[derive(Clone, Debug, PartialEq)]
pub enum SphereView {
    /// Seen whole: its image centre (px).
    Centre(Vector2<f64>),
    /// Partly hidden: the centres (px) of its free-rim pixels.
    Rim(Vec<Vector2<f64>>),
}

/// How far (px) a predicted image centre may be off for [`rim_near`].
pub const NEAR_MARGIN_PX: f64 = 3.0;

/// The rim of a sphere whose image is predicted as a disc of `radius` px about `centre`, from
/// the regions of its colour: every region whose centroid lies on that disc (give or take
/// `margin` px, how far the prediction may be off) is a piece of it (a link in front may cut it in
/// pieces; another object of the colour beside it lies off the disc). Its free rim, and its edge
/// against any palette colour `k` for which `behind(k)` (an object behind it, so the edge is its
/// own outline).
pub fn rim_near(
    regions: &[crate::vision::Region],
    centre: Vector2<f64>,
    radius: f64,
    margin: f64,
    behind: impl Fn(usize) -> bool,
) -> Vec<Vector2<f64>> {
    regions_near(regions, centre, radius, margin)
        .flat_map(|r| {
            r.rim.iter().copied().chain(
                r.against
                    .iter()
                    .filter(|(_, k)| behind(*k))
                    .map(|(p, _)| *p),
            )
        })
        .collect()
}

/// The regions whose centroid lies on a disc of `radius` px about `centre`, give or take `margin`
/// px: the pieces of a sphere whose image is predicted there.
pub fn regions_near(
    regions: &[crate::vision::Region],
    centre: Vector2<f64>,
    radius: f64,
    margin: f64,
) -> impl Iterator<Item = &crate::vision::Region> {
    regions
        .iter()
        .filter(move |r| (r.blob.centroid - centre).norm() <= radius + margin)
}

/// How many of [`RIM_SECTORS`] equal sectors around `centre` the rim pixels reach into.
pub fn sectors(rim: &[Vector2<f64>], centre: Vector2<f64>) -> usize {
    let mut hit = [false; RIM_SECTORS];
    for p in rim {
        let d = p - centre;
        let a = d.y.atan2(d.x) + std::f64::consts::PI;
        let k = ((a / std::f64::consts::TAU) * RIM_SECTORS as f64) as usize;
        hit[k.min(RIM_SECTORS - 1)] = true;
    }
    hit.iter().filter(|h| **h).count()
}

/// The rim residual (px) of one pixel's ray (origin `o`, unit direction `d`) for a sphere at
/// `centre` of `radius`: the ray's distance from the centre less the radius, in pixels at the
/// sphere's depth, plus half a pixel (rim pixel centres lie that far inside the outline on
/// average).
pub fn rim_residual(
    o: &Point3<f64>,
    d: &Vector3<f64>,
    centre: &Point3<f64>,
    radius: f64,
    focal: f64,
) -> f64 {
    let v = centre - o;
    let depth = v.dot(d).max(1e-6);
    (v.cross(d).norm() - radius) * focal / depth + 0.5
}

/// What one camera saw of a sphere, with the rays of its rim pixels.
type Seen<'a> = (&'a CameraCalibration, &'a SphereView, Vec<Ray>);

/// The views that saw something, each with its rim pixels' rays.
fn seen_views<'a>(
    cameras: &'a [CameraCalibration],
    views: &'a [Option<SphereView>],
) -> Vec<Seen<'a>> {
    cameras
        .iter()
        .zip(views)
        .filter_map(|(camera, view)| {
            let view = view.as_ref()?;
            let rays = match view {
                SphereView::Centre(_) => Vec::new(),
                SphereView::Rim(rim) => rim
                    .iter()
                    .map(|p| {
                        let (o, d) = camera.back_project(p);
                        (o, d.into_inner())
                    })
                    .collect(),
            };
            Some((camera, view, rays))
        })
        .collect()
}

/// Per view, its residuals (px, rim residuals weighted by [`RIM_WEIGHT`]) for a sphere at `x`.
fn view_residuals(seen: &[Seen], x: &Point3<f64>, radius: f64) -> Option<Vec<Vec<f64>>> {
    let rim_weight = RIM_WEIGHT.sqrt();
    seen.iter()
        .map(|(camera, view, rays)| match view {
            SphereView::Centre(c) => {
                let image = camera.project_sphere(x, radius)?;
                Some(vec![c.x - image.centre.x, c.y - image.centre.y])
            }
            SphereView::Rim(_) => Some(
                rays.iter()
                    .map(|(o, d)| rim_weight * rim_residual(o, d, x, radius, camera.fx))
                    .collect(),
            ),
        })
        .collect()
}

/// `J^T J` and `J^T r` of the views' residuals at `x` (numerical Jacobian).
fn normal_equations(
    seen: &[Seen],
    x: &Point3<f64>,
    radius: f64,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let flat = |r: Vec<Vec<f64>>| -> Vec<f64> { r.into_iter().flatten().collect() };
    let r = flat(view_residuals(seen, x, radius)?);
    let h = 1e-6;
    let mut columns = Vec::with_capacity(3);
    for k in 0..3 {
        let mut plus = *x;
        plus[k] += h;
        let rp = flat(view_residuals(seen, &plus, radius)?);
        columns.push(
            rp.iter()
                .zip(&r)
                .map(|(a, b)| (a - b) / h)
                .collect::<Vec<_>>(),
        );
    }
    let mut jtj = Matrix3::zeros();
    let mut jtr = Vector3::zeros();
    for i in 0..r.len() {
        let j = Vector3::new(columns[0][i], columns[1][i], columns[2][i]);
        jtj += j * j.transpose();
        jtr += j * r[i];
    }
    Some((jtj, jtr))
}

/// Gauss-Newton from `start` on the views' residuals plus `pull` (px^2 per m^2) times the squared
/// distance from `start`.
fn fit_views(seen: &[Seen], radius: f64, start: Point3<f64>, pull: f64) -> Option<Point3<f64>> {
    let mut x = start;
    for _ in 0..15 {
        let (jtj, jtr) = normal_equations(seen, &x, radius)?;
        let a = jtj + Matrix3::identity() * (pull + 1e-9);
        let step = a.try_inverse()? * (-jtr - (x - start) * pull);
        x += step;
        if !x.coords.iter().all(|c| c.is_finite()) {
            return None;
        }
        if step.norm() < 1e-7 {
            break;
        }
    }
    Some(x)
}

/// Checks each view's fit at `x`: an image centre within [`MAX_REPROJECTION_PX`], a rim within
/// [`MAX_RIM_RMS_PX`] reaching into `min_sectors` sectors. Returns each view's RMS (px), the rim
/// pixels in all, the most sectors one rim reaches into and whether some view is a centre.
fn check_views(
    seen: &[Seen],
    x: &Point3<f64>,
    radius: f64,
    min_sectors: usize,
) -> Option<(Vec<f64>, usize, usize, bool)> {
    let r = view_residuals(seen, x, radius)?;
    let mut rim_pixels = 0;
    let mut best_sectors = 0;
    let mut any_centre = false;
    let mut per_view = Vec::with_capacity(r.len());
    for ((camera, view, _), residual) in seen.iter().zip(&r) {
        match view {
            SphereView::Centre(_) => {
                any_centre = true;
                let distance = (residual[0].powi(2) + residual[1].powi(2)).sqrt();
                if distance > MAX_REPROJECTION_PX {
                    return None;
                }
                per_view.push(distance);
            }
            SphereView::Rim(rim) => {
                let image = camera.project_sphere(x, radius)?;
                let covered = sectors(rim, image.centre);
                let rms = (residual.iter().map(|e| e * e).sum::<f64>()
                    / (RIM_WEIGHT * residual.len().max(1) as f64))
                    .sqrt();
                if covered < min_sectors || rms > MAX_RIM_RMS_PX {
                    return None;
                }
                rim_pixels += rim.len();
                best_sectors = best_sectors.max(covered);
                per_view.push(rms);
            }
        }
    }
    Some((per_view, rim_pixels, best_sectors, any_centre))
}

/// Per camera (in camera order), the value of each view that saw something.
fn per_camera(views: &[Option<SphereView>], cameras: usize, values: &[f64]) -> Vec<Option<f64>> {
    let mut out = vec![None; views.len()];
    let mut k = 0;
    for (i, v) in views.iter().enumerate() {
        if v.is_some() && i < cameras {
            out[i] = Some(values[k]);
            k += 1;
        }
    }
    out
}

/// The centre of a sphere of `radius` (m) from each camera's view of it (`None`: not seen), by
/// Gauss-Newton from `start`. Returns the centre and each view's RMS residual (px), or `None` when
/// fewer than two cameras saw it, or the views do not fit one sphere of that size, or the rims are
/// too short to pin it down.
pub fn locate_sphere(
    cameras: &[CameraCalibration],
    views: &[Option<SphereView>],
    radius: f64,
    start: Point3<f64>,
) -> Option<(Point3<f64>, Vec<Option<f64>>)> {
    let seen = seen_views(cameras, views);
    if seen.len() < 2 {
        return None;
    }
    let x = fit_views(&seen, radius, start, 0.0)?;
    let (per_view, rim_pixels, best_sectors, any_centre) =
        check_views(&seen, &x, radius, MIN_SECTORS_PER_IMAGE)?;
    if !any_centre && (rim_pixels < MIN_RIM || best_sectors < MIN_RIM_SECTORS) {
        return None;
    }
    Some((x, per_camera(views, cameras.len(), &per_view)))
}

/// A sphere's centre as the views measure it, from one camera or more: each camera measures the
/// two directions across its line of sight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphereMeasurement {
    /// The fitted centre, robot frame (m).
    pub centre: Point3<f64>,
    /// How well each direction is measured: `J^T J` of the weighted pixel residuals (px^2 per
    /// m^2), plus the small pull towards the start that keeps it invertible.
    pub information: Matrix3<f64>,
}

impl SphereMeasurement {
    /// How far `p` lies from the measured centre in the directions that are measured (those with
    /// at least a hundredth of the best-measured direction's information), m.
    pub fn measured_distance(&self, p: &Point3<f64>) -> f64 {
        let eigen = self.information.symmetric_eigen();
        let strongest = eigen.eigenvalues.max();
        let offset = p - self.centre;
        eigen
            .eigenvalues
            .iter()
            .zip(eigen.eigenvectors.column_iter())
            .filter(|(value, _)| **value >= 0.01 * strongest)
            .map(|(_, v)| v.dot(&offset).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// The pull towards the start of [`measure_sphere`], as a fraction of the views' mean information
/// per axis: enough to keep an unmeasured depth finite, far too little to bias a measured one.
pub const MEASURE_PULL: f64 = 1e-3;

/// The centre of a sphere of `radius` (m) measured from whatever the cameras saw of it, one view
/// or more, by Gauss-Newton from `start` (a prediction). A view counts if its rim has at least
/// [`MIN_VIEW_RIM`] pixels; every view must fit the sphere as in [`locate_sphere`]. With one camera
/// the depth along its line of sight is not measured, which the information says.
pub fn measure_sphere(
    cameras: &[CameraCalibration],
    views: &[Option<SphereView>],
    radius: f64,
    start: Point3<f64>,
) -> Option<SphereMeasurement> {
    let views: Vec<Option<SphereView>> = views
        .iter()
        .map(|v| match v {
            Some(SphereView::Rim(rim)) if rim.len() < MIN_VIEW_RIM => None,
            v => v.clone(),
        })
        .collect();
    let seen = seen_views(cameras, &views);
    if seen.is_empty() {
        return None;
    }
    let (jtj, _) = normal_equations(&seen, &start, radius)?;
    let pull = MEASURE_PULL * jtj.trace() / 3.0;
    let x = fit_views(&seen, radius, start, pull)?;
    check_views(&seen, &x, radius, MIN_SECTORS_PER_IMAGE)?;
    // Each view measures the two directions across its line of sight; what it says of the depth
    // along it (the size of the image) counts for nothing, a tenth of a pixel of bias in the
    // outline's radius being a quarter of a metre in depth.
    let mut measured = Matrix3::zeros();
    for view in &seen {
        let (jtj, _) = normal_equations(std::slice::from_ref(view), &x, radius)?;
        let sight = (x - view.0.position).normalize();
        let across = Matrix3::identity() - sight * sight.transpose();
        measured += across * jtj * across;
    }
    // The fit in the measured directions, the start in the others.
    let pulled = Matrix3::identity() * pull;
    let information = measured + pulled;
    let x =
        Point3::from(information.try_inverse()? * (measured * x.coords + pulled * start.coords));
    information
        .iter()
        .all(|v| v.is_finite())
        .then_some(SphereMeasurement {
            centre: x,
            information,
        })
}

/// Fewest rim pixels a view needs to count in [`measure_sphere`].
pub const MIN_VIEW_RIM: usize = 6;

/// Fewest of [`RIM_SECTORS`] sectors a rim must reach into for [`rim_image_centre`]: a shorter
/// arc leaves the centre it fits too loose to judge a centroid by.
pub const CENTRE_RIM_SECTORS: usize = RIM_SECTORS / 2;

/// The image centre (px) of the sphere of `radius` (m) that one camera's free rim alone fits, by
/// Gauss-Newton from `start` (a prediction of its centre), its depth free (the image's size gives
/// it, loosely; the image centre hardly depends on it): where the sphere's image would be if the
/// rim is its outline, whatever hides the rest. `None` when the rim reaches into fewer than
/// [`CENTRE_RIM_SECTORS`] sectors about it or does not fit a sphere of that size.
pub fn rim_image_centre(
    camera: &CameraCalibration,
    rim: &[Vector2<f64>],
    radius: f64,
    start: Point3<f64>,
) -> Option<Vector2<f64>> {
    let views = [Some(SphereView::Rim(rim.to_vec()))];
    let seen = seen_views(std::slice::from_ref(camera), &views);
    let (jtj, _) = normal_equations(&seen, &start, radius)?;
    let x = fit_views(&seen, radius, start, 1e-9 * jtj.trace())?;
    check_views(&seen, &x, radius, CENTRE_RIM_SECTORS)?;
    Some(camera.project_sphere(&x, radius)?.centre)
}

/// The two cameras' calibrations (docs/robot.md) at 800 x 800, for tests.
#[cfg(test)]
pub(crate) fn spec_cameras() -> Vec<CameraCalibration> {
    crate::vision::CameraSpec::spec_pair(800, 800)
        .iter()
        .map(crate::vision::CameraSpec::calibration)
        .collect()
}

#[cfg(test)]
/// The exact outline of a sphere's image over outline angles `from..to` (rad), as rim pixel
/// centres half a pixel inside it.
pub(crate) fn outline(
    camera: &CameraCalibration,
    centre: &Point3<f64>,
    radius: f64,
    (from, to): (f64, f64),
) -> Vec<Vector2<f64>> {
    let v = centre - camera.position;
    let axis = v.normalize();
    let e1 = axis.cross(&Vector3::z()).normalize();
    let e2 = axis.cross(&e1);
    let sin_a = radius / v.norm();
    let cos_a = (1.0 - sin_a * sin_a).sqrt();
    let image = camera.project_sphere(centre, radius).expect("in view");
    (0..60)
        .map(|k| {
            let t = from + (to - from) * k as f64 / 59.0;
            let d = axis * cos_a + (e1 * t.cos() + e2 * t.sin()) * sin_a;
            let p = camera
                .project(&(camera.position + d * 10.0))
                .expect("in view");
            p - (p - image.centre).normalize() * 0.5
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::spec_cameras as cameras;
    use super::*;

    #[test]
    fn locates_a_sphere_from_a_centre_and_a_short_arc() {
        let cams = cameras();
        let centre = Point3::new(1.5, -2.0, 7.0);
        for radius in [0.25, 0.6] {
            let whole = cams[0].project_sphere(&centre, radius).unwrap().centre;
            let arc = outline(&cams[1], &centre, radius, (0.3, 1.6));
            let views = vec![Some(SphereView::Centre(whole)), Some(SphereView::Rim(arc))];
            let start = centre + Vector3::new(0.3, -0.2, 0.1);
            let (found, residuals) = locate_sphere(&cams, &views, radius, start).expect("found");
            assert!((found - centre).norm() < 1e-3, "{found} vs {centre}");
            assert!(residuals.iter().all(|r| r.expect("both seen") < 0.05));
            // Both views as rims, half each.
            let views = vec![
                Some(SphereView::Rim(outline(
                    &cams[0],
                    &centre,
                    radius,
                    (0.0, 3.2),
                ))),
                Some(SphereView::Rim(outline(
                    &cams[1],
                    &centre,
                    radius,
                    (2.0, 5.0),
                ))),
            ];
            let (found, _) = locate_sphere(&cams, &views, radius, start).expect("found");
            assert!((found - centre).norm() < 1e-3, "{found} vs {centre}");
        }
    }

    #[test]
    fn a_rim_alone_gives_its_sphere_image_centre() {
        let cams = cameras();
        let centre = Point3::new(1.0, 2.0, 5.5);
        let truth = cams[0].project_sphere(&centre, 0.25).unwrap().centre;
        // Predicted 0.4 m off in depth and 5 cm off across: three quarters of the outline still
        // put the image centre where it is, whatever hides the rest.
        let start = centre + Vector3::new(0.4, 0.05, -0.05);
        let arc = outline(
            &cams[0],
            &centre,
            0.25,
            (0.5, 0.5 + 1.5 * std::f64::consts::PI),
        );
        let found = rim_image_centre(&cams[0], &arc, 0.25, start).expect("fitted");
        assert!((found - truth).norm() < 0.05, "{found} vs {truth}");
        // A quarter of the outline is too short to judge by.
        let arc = outline(
            &cams[0],
            &centre,
            0.25,
            (0.5, 0.5 + 0.5 * std::f64::consts::PI),
        );
        assert_eq!(rim_image_centre(&cams[0], &arc, 0.25, start), None);
    }

    #[test]
    fn one_view_measures_the_two_directions_across_its_line_of_sight() {
        let cams = cameras();
        let centre = Point3::new(1.0, 2.0, 5.5);
        // Camera1 (looking along -x) sees the left half of the outline; camera2 nothing.
        let arc = outline(&cams[0], &centre, 0.25, (1.6, 4.7));
        let views = vec![Some(SphereView::Rim(arc)), None];
        // Predicted 0.4 m off in depth (x) and 5 cm off across (y, z).
        let start = centre + Vector3::new(0.4, 0.05, -0.05);
        let m = measure_sphere(&cams, &views, 0.25, start).expect("measured");
        let sight = (centre - cams[0].position).normalize();
        let error = m.centre - centre;
        let across = error - sight * error.dot(&sight);
        assert!(across.norm() < 0.01, "{across} across the line of sight");
        // The depth stays where it was predicted: the image's size is not taken for it.
        assert!((error.dot(&sight) - (start - centre).dot(&sight)).abs() < 0.05);
        let eigen = m.information.symmetric_eigen();
        let weakest = eigen.eigenvalues.imin();
        assert!(eigen.eigenvalues[weakest] < 1e-2 * eigen.eigenvalues.max());
        assert!(eigen.eigenvectors.column(weakest).dot(&sight).abs() > 0.99);
        assert!(m.measured_distance(&(centre + sight * 1.0)) < 0.02);
        // Both cameras: every direction measured.
        let views = vec![
            Some(SphereView::Rim(outline(
                &cams[0],
                &centre,
                0.25,
                (1.6, 4.7),
            ))),
            Some(SphereView::Rim(outline(
                &cams[1],
                &centre,
                0.25,
                (0.0, 3.0),
            ))),
        ];
        let m = measure_sphere(&cams, &views, 0.25, start).expect("measured");
        assert!(
            (m.centre - centre).norm() < 0.01,
            "{} vs {centre}",
            m.centre
        );
        let eigen = m.information.symmetric_eigenvalues();
        assert!(eigen.min() > 0.1 * eigen.max());
        // An outline of the wrong size fits nothing, one camera alone too.
        let views = vec![
            Some(SphereView::Rim(outline(&cams[0], &centre, 0.5, (1.6, 4.7)))),
            None,
        ];
        assert!(measure_sphere(&cams, &views, 0.25, start).is_none());
    }

    #[test]
    fn one_view_a_wrong_size_or_slivers_locate_nothing() {
        let cams = cameras();
        let centre = Point3::new(1.5, -2.0, 7.0);
        let start = centre + Vector3::new(0.1, 0.1, 0.1);
        let whole = cams[0].project_sphere(&centre, 0.4).unwrap().centre;
        assert!(
            locate_sphere(&cams, &[Some(SphereView::Centre(whole)), None], 0.4, start).is_none()
        );
        // Rims of a sphere twice the size do not fit.
        let views = vec![
            Some(SphereView::Rim(outline(&cams[0], &centre, 0.8, (0.0, 3.2)))),
            Some(SphereView::Rim(outline(&cams[1], &centre, 0.8, (2.0, 5.0)))),
        ];
        assert!(locate_sphere(&cams, &views, 0.4, start).is_none());
        // Two slivers (a tenth of the outline each) are too little.
        let views = vec![
            Some(SphereView::Rim(outline(&cams[0], &centre, 0.4, (0.0, 0.6)))),
            Some(SphereView::Rim(outline(&cams[1], &centre, 0.4, (2.0, 2.6)))),
        ];
        assert!(locate_sphere(&cams, &views, 0.4, start).is_none());
    }
}
