//! The one frame-convention boundary: robot z-up (x, y, z) to Bevy y-up (x, z, -y).
//!
//! Robot maths (kinematics, vision, estimation) works in the robot frame. Every world-level Bevy
//! transform (link bodies, cameras, target, ground, gravity) is made from robot-frame values through
//! these functions, and every world-level Bevy value read back for the robot maths goes through
//! them too. Child transforms below a link are in the link's own frame and need no conversion.

use bevy::prelude::*;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// The rotation taking robot-frame vectors to Bevy-frame vectors: -90 degrees about x.
pub fn robot_to_bevy_rotation() -> Quat {
    Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2)
}

/// A robot-frame vector in Bevy's frame.
pub fn robot_to_bevy_vector(v: &Vector3<f64>) -> Vec3 {
    Vec3::new(v.x as f32, v.z as f32, -v.y as f32)
}

/// A robot-frame point in Bevy's frame.
pub fn robot_to_bevy_point(p: &Point3<f64>) -> Vec3 {
    robot_to_bevy_vector(&p.coords)
}

/// A Bevy-frame point in the robot frame.
pub fn bevy_to_robot_point(v: Vec3) -> Point3<f64> {
    Point3::new(v.x as f64, -v.z as f64, v.y as f64)
}

/// A robot-frame pose as a Bevy world transform.
pub fn robot_to_bevy_transform(pose: &Isometry3<f64>) -> Transform {
    let q = pose.rotation.quaternion();
    let rotation = Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32);
    Transform {
        translation: robot_to_bevy_vector(&pose.translation.vector),
        rotation: robot_to_bevy_rotation() * rotation,
        scale: Vec3::ONE,
    }
}

/// A Bevy world transform as a robot-frame pose (scale ignored).
pub fn bevy_to_robot_pose(transform: &Transform) -> Isometry3<f64> {
    let r = robot_to_bevy_rotation().inverse() * transform.rotation;
    let p = bevy_to_robot_point(transform.translation);
    Isometry3::from_parts(
        Translation3::from(p.coords),
        UnitQuaternion::from_quaternion(Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_up_is_bevy_up_and_frames_stay_right_handed() {
        assert_eq!(robot_to_bevy_vector(&Vector3::z()), Vec3::Y);
        assert!((robot_to_bevy_rotation() * Vec3::Z - Vec3::Y).length() < 1e-6);
        assert!((robot_to_bevy_rotation() * Vec3::Y - Vec3::NEG_Z).length() < 1e-6);
        let x = robot_to_bevy_vector(&Vector3::x());
        let y = robot_to_bevy_vector(&Vector3::y());
        assert_eq!(x.cross(y), robot_to_bevy_vector(&Vector3::z()));
    }

    #[test]
    fn pose_round_trip() {
        let pose = Isometry3::new(Vector3::new(1.0, -2.0, 3.0), Vector3::new(0.3, -0.2, 0.9));
        let back = bevy_to_robot_pose(&robot_to_bevy_transform(&pose));
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-5);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-5);
        // A point carried by the pose lands in the same place either way.
        let local = Point3::new(0.2, 0.5, -1.0);
        let world_robot = pose * local;
        let t = robot_to_bevy_transform(&pose);
        let world_bevy = t.transform_point(Vec3::new(0.2, 0.5, -1.0));
        assert!((bevy_to_robot_point(world_bevy) - world_robot).norm() < 1e-5);
    }
}
