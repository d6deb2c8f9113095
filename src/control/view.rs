//! How much of the target's outline the arm hides from the cameras, for a redundant arm to choose
//! among the poses that reach the target one that leaves the target in view. Pure maths, no Bevy.

use nalgebra::{Point3, Vector3};

use crate::robot::{Kinematics, LinkPoint, RobotDescription};

/// Points taken around the target's outline, per camera.
const OUTLINE_POINTS: usize = 32;
/// A point of the outline counts as clear once every body of the arm is about this far (m) from
/// its line of sight: vision needs a pixel or two of background beside the outline (a pixel is
/// about 3 cm at the target from 18 m).
pub const CLEARANCE_M: f64 = 0.03;
/// A camera that sees this fraction of the target's outline sees enough of it: the end
/// effector's own marker covers about half of it whatever the pose, and the arm is not moved for
/// a view that is already good.
pub const ENOUGH_OUTLINE: f64 = 0.2;

/// The cameras that watch the target, and the target's size.
#[derive(Clone, Debug, PartialEq)]
pub struct Viewpoints {
    /// Optical centre of each camera (m, the robot's world frame).
    pub cameras: Vec<Point3<f64>>,
    /// The target sphere's radius (m).
    pub target_radius: f64,
}

/// One solid of the arm, as a segment between two link points swept by a radius (a sphere where
/// both ends are the same point).
#[derive(Clone, Copy, Debug)]
struct Body {
    from: LinkPoint,
    to: LinkPoint,
    radius: f64,
}

/// The arm's solids: each link's cylinder (as a capsule) and each marker sphere.
#[derive(Clone, Debug)]
pub struct ArmBodies {
    bodies: Vec<Body>,
}

impl ArmBodies {
    /// The solids of a robot, in the link points of `kinematics` built from the same description.
    pub fn new(robot: &RobotDescription, kinematics: &Kinematics) -> Self {
        let links = robot
            .links
            .iter()
            .enumerate()
            .filter(|(_, l)| l.length > 0.0)
            .map(|(link, l)| Body {
                from: LinkPoint {
                    link,
                    offset: Vector3::zeros(),
                },
                to: LinkPoint {
                    link,
                    offset: Vector3::new(0.0, 0.0, l.length),
                },
                radius: l.radius,
            });
        let markers = kinematics
            .marker_points()
            .iter()
            .zip(&robot.markers)
            .map(|(&p, m)| Body {
                from: p,
                to: p,
                radius: m.radius,
            });
        Self {
            bodies: links.chain(markers).collect(),
        }
    }

    /// Per camera, the fraction of the target's outline it sees past the arm at `q`, for a target
    /// at `target`: of points around the outline (as that camera sees it), those whose line of
    /// sight clears every solid of the arm, each counted smoothly (a logistic of the clearance,
    /// of width [`CLEARANCE_M`]).
    pub fn outline_in_view(
        &self,
        kinematics: &Kinematics,
        q: &[f64],
        target: &Point3<f64>,
        view: &Viewpoints,
    ) -> Vec<f64> {
        let pose = kinematics.forward(q);
        let solids: Vec<(Point3<f64>, Point3<f64>, f64)> = self
            .bodies
            .iter()
            .map(|b| {
                (
                    kinematics.point(&pose, b.from),
                    kinematics.point(&pose, b.to),
                    b.radius,
                )
            })
            .collect();
        view.cameras
            .iter()
            .map(|camera| {
                let Some(u) = (target - camera).try_normalize(1e-9) else {
                    return 0.0;
                };
                // Two directions across the line of sight.
                let helper = if u.z.abs() < 0.9 {
                    Vector3::z()
                } else {
                    Vector3::x()
                };
                let a = u.cross(&helper).normalize();
                let b = u.cross(&a);
                let seen: f64 = (0..OUTLINE_POINTS)
                    .map(|k| {
                        let angle = std::f64::consts::TAU * k as f64 / OUTLINE_POINTS as f64;
                        let point =
                            target + view.target_radius * (angle.cos() * a + angle.sin() * b);
                        let clearance = solids
                            .iter()
                            .map(|(p, q, r)| segment_distance(camera, &point, p, q) - r)
                            .fold(f64::INFINITY, f64::min);
                        // Half counted at half the clearance, nearly all at the whole.
                        let x = (clearance - 0.5 * CLEARANCE_M) / (0.3 * CLEARANCE_M);
                        1.0 / (1.0 + (-x).exp())
                    })
                    .sum();
                seen / OUTLINE_POINTS as f64
            })
            .collect()
    }

    /// How much the arm at `q` hides of a target at `target` from the cameras: over the cameras
    /// that see less than [`ENOUGH_OUTLINE`] of its outline ([`Self::outline_in_view`], `f`),
    /// the sum of `ln((ENOUGH_OUTLINE + 0.05) / (f + 0.05))`. 0 where every camera sees enough;
    /// steepest for the camera that sees least, so that no camera is given up for another.
    pub fn occlusion(
        &self,
        kinematics: &Kinematics,
        q: &[f64],
        target: &Point3<f64>,
        view: &Viewpoints,
    ) -> f64 {
        self.outline_in_view(kinematics, q, target, view)
            .iter()
            .map(|f| ((ENOUGH_OUTLINE + 0.05) / (f + 0.05)).ln().max(0.0))
            .sum()
    }
}

/// The shortest distance between the segments `p1 q1` and `p2 q2` (either may be a point).
fn segment_distance(p1: &Point3<f64>, q1: &Point3<f64>, p2: &Point3<f64>, q2: &Point3<f64>) -> f64 {
    // Ericson, Real-Time Collision Detection, 5.1.9.
    const EPS: f64 = 1e-12;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s = if denom > EPS {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    ((p1 + d1 * s) - (p2 + d2 * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distance_matches_simple_cases() {
        let p = |x: f64, y: f64, z: f64| Point3::new(x, y, z);
        for (what, [p1, q1, p2, q2], expected) in [
            (
                "crossing at right angles",
                [p(-1., 0., 0.), p(1., 0., 0.), p(0., -1., 1.), p(0., 1., 1.)],
                1.0,
            ),
            (
                "parallel, overlapping",
                [p(0., 0., 0.), p(2., 0., 0.), p(1., 2., 0.), p(3., 2., 0.)],
                2.0,
            ),
            (
                "a point beyond a segment's end",
                [p(0., 0., 0.), p(1., 0., 0.), p(4., 4., 0.), p(4., 4., 0.)],
                5.0,
            ),
            (
                "two points",
                [p(1., 1., 1.), p(1., 1., 1.), p(1., 1., 3.), p(1., 1., 3.)],
                2.0,
            ),
        ] {
            let d = segment_distance(&p1, &q1, &p2, &q2);
            assert!((d - expected).abs() < 1e-12, "{what}: {d}");
        }
    }

    #[test]
    fn an_arm_in_front_of_the_target_hides_it_and_one_beside_it_does_not() {
        let robot = RobotDescription::default_robot();
        let k = Kinematics::new(&robot);
        let bodies = ArmBodies::new(&robot, &k);
        let view = Viewpoints {
            cameras: vec![Point3::new(18.0, 0.0, 6.0)],
            target_radius: 0.25,
        };
        // The arm straight up: a target behind it (from the camera) is hidden, one well beside
        // it (along y) is in view.
        let home = [0.0; 4];
        let behind = Point3::new(-3.0, 0.0, 7.0);
        let beside = Point3::new(-3.0, 3.0, 7.0);
        let seen = |target: &Point3<f64>| bodies.outline_in_view(&k, &home, target, &view)[0];
        assert!(seen(&behind) < 0.15, "{}", seen(&behind));
        assert!(seen(&beside) > 0.95, "{}", seen(&beside));
        assert!(bodies.occlusion(&k, &home, &behind, &view) > 0.5);
        assert_eq!(bodies.occlusion(&k, &home, &beside, &view), 0.0);
    }
}
