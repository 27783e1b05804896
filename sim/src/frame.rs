//! Frames: one set of world ↔ ego transforms for every crate.
//!
//! A pose names the frame it places: `world_from_ego: Pose2` is the ego frame's origin and heading in the world.
//! Points and poses carry their frame in their name (`point_in_world`, `pose_in_ego`). The position part of every
//! transform here is the one formula NAVSIM uses (`(p − o) @ R(o)` and its inverse); headings are wrapped by the
//! caller's convention, which differs between the codes s2sim reproduces (see [`crate::angle`]): NAVSIM's
//! `normalize_angle` for planner inputs ([`pose_in_ego`]), nuPlan's atan2 of the composed rotation for
//! trajectories ([`Pose2::compose`]), the converters' own modulo wrap for recorded data.
//!
//! # Examples
//!
//! ```
//! use sim::frame::{point_in_ego, pose_in_ego};
//! use sim::geometry::Point;
//! use sim::Pose2;
//! let world_from_ego = Pose2::new(10.0, 5.0, std::f64::consts::FRAC_PI_2);
//! let p = point_in_ego(&world_from_ego, &Point::new(10.0, 7.0)); // 2 m ahead
//! assert!((p.x - 2.0).abs() < 1e-12 && p.y.abs() < 1e-12);
//! let back = world_from_ego.compose(&pose_in_ego(&world_from_ego, &Pose2::new(3.0, 4.0, 0.5)));
//! assert!((back.x - 3.0).abs() < 1e-12 && (back.y - 4.0).abs() < 1e-12 && (back.heading - 0.5).abs() < 1e-12);
//! ```

use crate::angle::normalize_angle;
use crate::geometry::Point;
use crate::state::Pose2;

/// `point_in_world` in the ego frame: `(p − o)` rotated by `−heading`.
#[inline]
pub fn point_in_ego(world_from_ego: &Pose2, point_in_world: &Point) -> Point {
    let (x, y) = xy_in_ego(world_from_ego, point_in_world.x, point_in_world.y);
    Point::new(x, y)
}

/// The position part of [`point_in_ego`] on bare coordinates.
#[inline]
pub fn xy_in_ego(world_from_ego: &Pose2, x_in_world: f64, y_in_world: f64) -> (f64, f64) {
    let (s, c) = world_from_ego.heading.sin_cos();
    let dx = x_in_world - world_from_ego.x;
    let dy = y_in_world - world_from_ego.y;
    (dx * c + dy * s, -dx * s + dy * c)
}

/// `pose_in_world` in the ego frame, heading by NAVSIM's `normalize_angle` (`convert_absolute_to_relative_se2_array`).
/// Inverse of [`Pose2::compose`] up to rounding.
pub fn pose_in_ego(world_from_ego: &Pose2, pose_in_world: &Pose2) -> Pose2 {
    let (x, y) = xy_in_ego(world_from_ego, pose_in_world.x, pose_in_world.y);
    Pose2::new(x, y, normalize_angle(pose_in_world.heading - world_from_ego.heading))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ego_from_world_inverts_world_from_ego() {
        let world_from_ego = Pose2::new(3.0, -2.0, 2.9);
        let pose_in_ego_frame = Pose2::new(1.5, 0.25, 0.5);
        let back = pose_in_ego(&world_from_ego, &world_from_ego.compose(&pose_in_ego_frame));
        assert!((back.x - 1.5).abs() < 1e-12 && (back.y - 0.25).abs() < 1e-12 && (back.heading - 0.5).abs() < 1e-12);
        // Straight ahead of a pose heading north is +x in its frame.
        let p = point_in_ego(&Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2), &Point::new(0.0, 4.0));
        assert!((p.x - 4.0).abs() < 1e-12 && p.y.abs() < 1e-12);
    }
}
