//! Ego states: the initial rear-axle state of a scene and the 11-column simulator state rows.

use serde::{Deserialize, Serialize};

/// Column indices of a simulator state row (NAVSIM `StateIndex`, spec §1.0).
pub mod idx {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const HEADING: usize = 2;
    pub const VELOCITY_X: usize = 3;
    pub const VELOCITY_Y: usize = 4;
    pub const ACCELERATION_X: usize = 5;
    pub const ACCELERATION_Y: usize = 6;
    pub const STEERING_ANGLE: usize = 7;
    pub const STEERING_RATE: usize = 8;
    pub const ANGULAR_VELOCITY: usize = 9;
    pub const ANGULAR_ACCELERATION: usize = 10;
    /// Number of columns.
    pub const SIZE: usize = 11;
}

/// One simulator state: rear-axle pose (global), body-frame velocity and acceleration, steering, yaw rate.
pub type StateRow = [f64; idx::SIZE];

/// A 2D pose: position in metres and heading in radians (counter-clockwise from +x).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }

    /// `self` is `world_from_ego`; returns `pose_in_self` in the world (`world_from_ego ∘ ego_from_pose`): nuPlan's
    /// `relative_to_absolute_poses` (heading through atan2 of the composed rotation, so in (−π, π]). The inverse is
    /// [`crate::frame::pose_in_ego`].
    pub fn compose(&self, pose_in_self: &Pose2) -> Pose2 {
        let (s, c) = self.heading.sin_cos();
        // nuPlan builds 3x3 matrices and multiplies them: world_from_ego @ ego_from_pose.
        let (ps, pc) = pose_in_self.heading.sin_cos();
        let r00 = c * pc + (-s) * ps;
        let r10 = s * pc + c * ps;
        let x = c * pose_in_self.x + (-s) * pose_in_self.y + self.x;
        let y = s * pose_in_self.x + c * pose_in_self.y + self.y;
        Pose2 { x, y, heading: r10.atan2(r00) }
    }
}

/// The initial ego state of a scene (nuPlan `EgoState.build_from_rear_axle` with steering 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    /// Rear-axle pose in the world (map) frame.
    pub rear_axle: Pose2,
    /// Rear-axle velocity in the body frame, x forward, m/s.
    pub vx_mps: f64,
    /// Rear-axle velocity in the body frame, y left, m/s.
    pub vy_mps: f64,
    /// Rear-axle acceleration in the body frame, m/s².
    pub ax_mps2: f64,
    /// Rear-axle acceleration in the body frame, m/s².
    pub ay_mps2: f64,
    /// Time stamp of the current frame, µs.
    pub time_us: i64,
}

impl EgoState {
    /// The simulator row of this state: steering, steering rate, yaw rate and yaw acceleration are 0.
    pub fn to_row(&self) -> StateRow {
        let mut r = [0.0; idx::SIZE];
        r[idx::X] = self.rear_axle.x;
        r[idx::Y] = self.rear_axle.y;
        r[idx::HEADING] = self.rear_axle.heading;
        r[idx::VELOCITY_X] = self.vx_mps;
        r[idx::VELOCITY_Y] = self.vy_mps;
        r[idx::ACCELERATION_X] = self.ax_mps2;
        r[idx::ACCELERATION_Y] = self.ay_mps2;
        r
    }
}
