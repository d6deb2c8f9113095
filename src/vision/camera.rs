//! The pinhole camera model: where a camera is, what it sees, and how points map to pixels.
//!
//! Pixel coordinates `(u, v)`: `u` to the right, `v` down, in units of pixels, with the centre of
//! pixel `(i, j)` at `(i + 0.5, j + 0.5)` (so the image spans `0..width` by `0..height`).

use nalgebra::{Matrix2, Matrix3, Point3, Rotation3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// How a camera is placed and what it renders: the numbers that configure the Bevy camera and
/// from which its calibration is derived.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Name, e.g. `camera1`.
    pub name: String,
    /// Optical centre, robot frame (m).
    pub position: [f64; 3],
    /// Viewing direction, robot frame (need not be unit).
    pub look: [f64; 3],
    /// The world direction that appears up in the image.
    pub up: [f64; 3],
    /// Horizontal field of view (degrees).
    pub horizontal_fov_deg: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Near clip distance (m).
    pub near: f64,
    /// Far clip distance (m).
    pub far: f64,
}

impl CameraSpec {
    /// The two cameras of the assignment (docs/robot.md): camera1 at (18, 0, 6) looking along -x, camera2 at (0, -18, 6)
    /// looking along +y; 80 degrees horizontal, up = +z, near 0.02, far 300; `width` x `height`.
    pub fn spec_pair(width: u32, height: u32) -> [CameraSpec; 2] {
        let camera = |name: &str, position: [f64; 3], look: [f64; 3]| CameraSpec {
            name: name.into(),
            position,
            look,
            up: [0.0, 0.0, 1.0],
            horizontal_fov_deg: 80.0,
            width,
            height,
            near: 0.02,
            far: 300.0,
        };
        [
            camera("camera1", [18.0, 0.0, 6.0], [-1.0, 0.0, 0.0]),
            camera("camera2", [0.0, -18.0, 6.0], [0.0, 1.0, 0.0]),
        ]
    }

    /// Vertical field of view (radians), from the horizontal one and the aspect ratio.
    pub fn vertical_fov(&self) -> f64 {
        let half_h = (self.horizontal_fov_deg.to_radians() / 2.0).tan();
        2.0 * (half_h * self.height as f64 / self.width as f64).atan()
    }

    /// The calibration of this camera.
    pub fn calibration(&self) -> CameraCalibration {
        let forward = Vector3::from(self.look).normalize();
        let up = Vector3::from(self.up);
        let right = forward.cross(&up).normalize();
        let down = forward.cross(&right);
        // Rows: the camera axes (x right, y down, z forward) in world coordinates.
        let rotation =
            Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
        let focal = self.width as f64 / 2.0 / (self.horizontal_fov_deg.to_radians() / 2.0).tan();
        CameraCalibration {
            width: self.width,
            height: self.height,
            fx: focal,
            fy: focal,
            cx: self.width as f64 / 2.0,
            cy: self.height as f64 / 2.0,
            world_to_camera: Rotation3::from_matrix_unchecked(rotation),
            position: Point3::from(self.position),
        }
    }
}

/// Intrinsics and extrinsics of a pinhole camera with square pixels and no distortion.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCalibration {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub cx: f64,
    /// Principal point v (px).
    pub cy: f64,
    /// Rotation from world to camera axes (x right, y down, z forward).
    pub world_to_camera: Rotation3<f64>,
    /// Optical centre, world (m).
    pub position: Point3<f64>,
}

/// The image of a sphere: an ellipse (a circle only on the optical axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphereImage {
    /// Centre of the ellipse, which is the centroid of its area (px).
    pub centre: Vector2<f64>,
    /// Area of the ellipse (px^2).
    pub area: f64,
}

impl SphereImage {
    /// The radius (px) of the disc of the same area.
    pub fn radius(&self) -> f64 {
        (self.area / std::f64::consts::PI).sqrt()
    }
}

impl CameraCalibration {
    /// A world point in camera coordinates.
    pub fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.world_to_camera * (p - self.position)
    }

    /// The pixel a world point projects to, or `None` if it is not in front of the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<Vector2<f64>> {
        let c = self.to_camera(p);
        (c.z > 1e-9)
            .then(|| Vector2::new(self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy))
    }

    /// The ray through a pixel: (origin, unit direction), world frame.
    pub fn back_project(&self, pixel: &Vector2<f64>) -> (Point3<f64>, Unit<Vector3<f64>>) {
        let c = Vector3::new(
            (pixel.x - self.cx) / self.fx,
            (pixel.y - self.cy) / self.fy,
            1.0,
        );
        (
            self.position,
            Unit::new_normalize(self.world_to_camera.inverse() * c),
        )
    }

    /// The exact perspective image of a sphere, or `None` if the camera is inside it or it is not
    /// wholly in front of the camera.
    ///
    /// The rays touching the sphere form a cone of half-angle `asin(r / d)` about the direction to
    /// its centre; that cone meets the image plane in an ellipse whose centre is generally not the
    /// projection of the sphere's centre (it is pushed away from the principal point).
    pub fn project_sphere(&self, centre: &Point3<f64>, radius: f64) -> Option<SphereImage> {
        let c = self.to_camera(centre);
        let distance = c.norm();
        if distance <= radius || c.z <= radius {
            return None;
        }
        let d = c / distance;
        let cos2 = 1.0 - (radius / distance).powi(2);
        // Conic in normalised image coordinates x = (x', y', 1): x^T (d d^T - cos2 I) x = 0, with
        // the inside (x . d)^2 >= cos2 |x|^2.
        let m = d * d.transpose() - Matrix3::identity() * cos2;
        let a = Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]);
        let b = Vector2::new(m[(0, 2)], m[(1, 2)]);
        let a_inv = a.try_inverse()?;
        let centre_n = -(a_inv * b);
        // Inside is x^T(-A)x ... >= 0; at the centre the conic value is k = b.x0 + m22.
        let k = b.dot(&centre_n) + m[(2, 2)];
        // (x - x0)^T A (x - x0) + k = 0 -> ellipse area pi * k / sqrt(det A) * ... with A negative
        // definite: area = pi * |k| / sqrt(det(A)).
        let det = a.determinant();
        if det <= 0.0 || k <= 0.0 {
            return None;
        }
        let area_n = std::f64::consts::PI * k / det.sqrt();
        Some(SphereImage {
            centre: Vector2::new(
                self.fx * centre_n.x + self.cx,
                self.fy * centre_n.y + self.cy,
            ),
            area: area_n * self.fx * self.fy,
        })
    }
}

/// The point nearest, in the least-squares sense, to all rays (origin, unit direction); `None`
/// when the rays are (nearly) parallel.
pub fn triangulate(rays: &[(Point3<f64>, Unit<Vector3<f64>>)]) -> Option<Point3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (origin, dir) in rays {
        let p = Matrix3::identity() - dir.into_inner() * dir.transpose();
        a += p;
        b += p * origin.coords;
    }
    if a.determinant().abs() < 1e-9 {
        return None;
    }
    a.try_inverse().map(|inv| Point3::from(inv * b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn cameras() -> [CameraCalibration; 2] {
        let [a, b] = CameraSpec::spec_pair(800, 800);
        [a.calibration(), b.calibration()]
    }

    #[test]
    fn spec_focal_length_and_axes() {
        let [c1, c2] = cameras();
        assert_relative_eq!(c1.fx, 400.0 / 40f64.to_radians().tan(), epsilon = 1e-9);
        assert_relative_eq!(c1.fx, 476.7, epsilon = 0.05);
        // Straight ahead of each camera is the image centre.
        let p = c1.project(&Point3::new(0.0, 0.0, 6.0)).unwrap();
        assert_relative_eq!(p, Vector2::new(400.0, 400.0), epsilon = 1e-9);
        // Camera1 sees the y-z plane: +y to the right, +z up; camera2 the x-z plane, +x right.
        let right = c1.project(&Point3::new(0.0, 1.0, 6.0)).unwrap();
        let up = c1.project(&Point3::new(0.0, 0.0, 7.0)).unwrap();
        assert!(right.x > 400.0 && up.y < 400.0);
        let right2 = c2.project(&Point3::new(1.0, 0.0, 6.0)).unwrap();
        assert!(right2.x > 400.0);
        // About 0.038 m per pixel at 18 m.
        assert_relative_eq!(right.x - 400.0, 476.7 / 18.0, epsilon = 0.01);
        // Behind the camera: nothing.
        assert!(c1.project(&Point3::new(30.0, 0.0, 6.0)).is_none());
    }

    #[test]
    fn back_projection_inverts_projection() {
        let [c1, c2] = cameras();
        for cam in [&c1, &c2] {
            let p = Point3::new(1.3, -2.1, 7.4);
            let pixel = cam.project(&p).unwrap();
            let (origin, dir) = cam.back_project(&pixel);
            let along = (p - origin).dot(&dir);
            assert_relative_eq!(origin + dir.into_inner() * along, p, epsilon = 1e-9);
        }
    }

    #[test]
    fn two_views_triangulate_a_point_exactly() {
        let [c1, c2] = cameras();
        let p = Point3::new(-1.5, 2.5, 8.0);
        let rays = [
            c1.back_project(&c1.project(&p).unwrap()),
            c2.back_project(&c2.project(&p).unwrap()),
        ];
        assert_relative_eq!(triangulate(&rays).unwrap(), p, epsilon = 1e-9);
        assert!(triangulate(&rays[..1]).is_none());
    }

    #[test]
    fn sphere_on_axis_is_a_centred_circle() {
        let [c1, _] = cameras();
        let image = c1.project_sphere(&Point3::new(0.0, 0.0, 6.0), 1.0).unwrap();
        assert_relative_eq!(image.centre, Vector2::new(400.0, 400.0), epsilon = 1e-9);
        // Radius on the image: f * tan(asin(r/d)).
        let r = c1.fx * (1.0f64 / 18.0).asin().tan();
        assert_relative_eq!(
            image.area,
            std::f64::consts::PI * r * r,
            max_relative = 1e-9
        );
    }

    #[test]
    fn off_axis_sphere_image_is_pushed_outwards() {
        let [c1, _] = cameras();
        let centre = Point3::new(4.0, 5.0, 10.0);
        let projected = c1.project(&centre).unwrap();
        let image = c1.project_sphere(&centre, 0.7).unwrap();
        let offset = image.centre - projected;
        let outward = projected - Vector2::new(c1.cx, c1.cy);
        assert!(offset.norm() > 0.05, "{offset}");
        assert!(offset.dot(&outward) > 0.0);
        // Brute force: the centroid of the sphere's silhouette, sampled on a fine pixel grid.
        let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
        let c = c1.to_camera(&centre);
        let cos_a = (1.0 - (0.7 / c.norm()).powi(2)).sqrt();
        let step = 0.125;
        let (u0, v0) = (image.centre.x - 60.0, image.centre.y - 60.0);
        for i in 0..960 {
            for j in 0..960 {
                let u = u0 + i as f64 * step;
                let v = v0 + j as f64 * step;
                let ray = Vector3::new((u - c1.cx) / c1.fx, (v - c1.cy) / c1.fy, 1.0).normalize();
                if ray.dot(&c.normalize()) >= cos_a {
                    su += u;
                    sv += v;
                    n += 1.0;
                }
            }
        }
        assert_relative_eq!(Vector2::new(su / n, sv / n), image.centre, epsilon = 0.01);
        assert_relative_eq!(n * step * step, image.area, max_relative = 1e-3);
    }
}
