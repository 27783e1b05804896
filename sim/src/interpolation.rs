//! Planner trajectory → 41 reference states at 0.1 s (NAVSIM `transform_trajectory` + `get_trajectory_as_array`,
//! spec §2.1).
//!
//! The poses (ego frame) are composed with the initial rear-axle pose (`world_from_ego`), time-stamped at
//! `int((k·Δ + Δ + t0_s)·1e6)` µs, prepended with the initial ego state (its real velocity and acceleration) and
//! interpolated linearly in µs time (heading: `np.unwrap`, linear, `principal_value`). Query times
//! `int((i·0.1 + t0_s)·1e6)` are clipped to the trajectory's span, so a short horizon holds its last pose.

use crate::angle::{principal_value, unwrap};
use crate::scenario::Trajectory;
use crate::state::{idx, EgoState, Pose2, StateRow};
use crate::NUM_STATES;

/// A time-stamped sample of an interpolated trajectory (nuPlan `EgoState` split into linear and angular parts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedState {
    pub time_us: i64,
    /// x, y, vx, vy, ax, ay, steering
    pub linear: [f64; 7],
    pub heading: f64,
}

impl TimedState {
    fn from_ego(ego: &EgoState) -> Self {
        TimedState {
            time_us: ego.time_us,
            linear: [ego.rear_axle.x, ego.rear_axle.y, ego.vx_mps, ego.vy_mps, ego.ax_mps2, ego.ay_mps2, 0.0],
            heading: ego.rear_axle.heading,
        }
    }

    fn from_pose(pose: &Pose2, time_us: i64) -> Self {
        TimedState { time_us, linear: [pose.x, pose.y, 0.0, 0.0, 0.0, 0.0, 0.0], heading: pose.heading }
    }
}

/// nuPlan `_get_fixed_timesteps`: `np.arange(0, H, Δ) + Δ + t0_s`, then `int(t·1e6)` per pose.
pub fn pose_timestamps_us(ego: &EgoState, trajectory: &Trajectory) -> Vec<i64> {
    let dt = trajectory.interval_length_s;
    let horizon = trajectory.poses.len() as f64 * dt;
    let count = (horizon / dt).ceil() as usize;
    let t0_s = ego.time_us as f64 * 1e-6;
    (0..count).map(|k| (((k as f64 * dt) + dt + t0_s) * 1e6) as i64).collect()
}

/// The samples of the interpolated trajectory: the initial state, then each pose in world frame.
pub fn trajectory_samples(ego: &EgoState, trajectory: &Trajectory) -> Vec<TimedState> {
    let times = pose_timestamps_us(ego, trajectory);
    let mut out = Vec::with_capacity(trajectory.poses.len() + 1);
    out.push(TimedState::from_ego(ego));
    for (pose, t) in trajectory.poses.iter().zip(times) {
        let world_pose = ego.rear_axle.compose(pose);
        out.push(TimedState::from_pose(&world_pose, t));
    }
    out
}

/// nuPlan `InterpolatedTrajectory` over time-stamped samples.
#[derive(Clone, Debug)]
pub struct InterpolatedTrajectory {
    times_us: Vec<f64>,
    linear: Vec<[f64; 7]>,
    headings_unwrapped: Vec<f64>,
}

impl InterpolatedTrajectory {
    /// Needs ≥ 2 samples with non-decreasing times.
    pub fn new(samples: &[TimedState]) -> Self {
        let mut headings: Vec<f64> = samples.iter().map(|s| s.heading).collect();
        unwrap(&mut headings);
        InterpolatedTrajectory {
            times_us: samples.iter().map(|s| s.time_us as f64).collect(),
            linear: samples.iter().map(|s| s.linear).collect(),
            headings_unwrapped: headings,
        }
    }

    pub fn start_time_us(&self) -> i64 {
        self.times_us[0] as i64
    }

    pub fn end_time_us(&self) -> i64 {
        self.times_us[self.times_us.len() - 1] as i64
    }

    /// scipy `interp1d` (linear): `searchsorted` left, clipped to [1, n−1], `slope·(t − t_lo) + y_lo`.
    fn bracket(&self, t: f64) -> (usize, usize, f64) {
        let n = self.times_us.len();
        let pos = self.times_us.partition_point(|&x| x < t);
        let hi = pos.clamp(1, n - 1);
        let lo = hi - 1;
        (lo, hi, t)
    }

    /// The simulator row at `time_us` (must lie within the span).
    pub fn state_at(&self, time_us: i64) -> StateRow {
        let t = time_us as f64;
        let (lo, hi, t) = self.bracket(t);
        let dx = self.times_us[hi] - self.times_us[lo];
        let lerp = |y_lo: f64, y_hi: f64| (y_hi - y_lo) / dx * (t - self.times_us[lo]) + y_lo;
        let mut lin = [0.0; 7];
        for k in 0..7 {
            lin[k] = lerp(self.linear[lo][k], self.linear[hi][k]);
        }
        let heading = principal_value(lerp(self.headings_unwrapped[lo], self.headings_unwrapped[hi]));
        let mut row = [0.0; idx::SIZE];
        row[idx::X] = lin[0];
        row[idx::Y] = lin[1];
        row[idx::HEADING] = heading;
        row[idx::VELOCITY_X] = lin[2];
        row[idx::VELOCITY_Y] = lin[3];
        row[idx::ACCELERATION_X] = lin[4];
        row[idx::ACCELERATION_Y] = lin[5];
        row[idx::STEERING_ANGLE] = lin[6];
        row
    }

    /// NAVSIM `get_trajectory_as_array`: the 41 states at `i·0.1 + t0_s`, truncated to µs and clipped to the span.
    pub fn sample_41(&self, t0_us: i64) -> Vec<StateRow> {
        let t0_s = t0_us as f64 * 1e-6;
        let (start, end) = (self.start_time_us(), self.end_time_us());
        (0..NUM_STATES)
            .map(|i| {
                let t_s = i as f64 * 0.1 + t0_s;
                let t_us = ((t_s * 1e6) as i64).clamp(start, end);
                self.state_at(t_us)
            })
            .collect()
    }
}

/// The 41 reference states the tracker follows for a candidate trajectory.
pub fn reference_states(ego: &EgoState, trajectory: &Trajectory) -> Vec<StateRow> {
    let samples = trajectory_samples(ego, trajectory);
    InterpolatedTrajectory::new(&samples).sample_41(ego.time_us)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ego() -> EgoState {
        EgoState {
            rear_axle: Pose2::new(10.0, 5.0, 0.5),
            vx_mps: 2.0,
            vy_mps: 0.0,
            ax_mps2: 0.3,
            ay_mps2: 0.0,
            time_us: 0,
        }
    }

    #[test]
    fn first_state_is_the_ego_and_poses_land_at_half_seconds() {
        let traj =
            Trajectory { interval_length_s: 0.5, poses: (1..=8).map(|k| Pose2::new(k as f64, 0.0, 0.0)).collect() };
        let states = reference_states(&ego(), &traj);
        assert_eq!(states.len(), 41);
        assert_eq!(states[0][idx::X], 10.0);
        assert_eq!(states[0][idx::VELOCITY_X], 2.0);
        let p5 = ego().rear_axle.compose(&traj.poses[0]);
        assert!((states[5][idx::X] - p5.x).abs() < 1e-12);
        assert!((states[5][idx::Y] - p5.y).abs() < 1e-12);
        assert_eq!(states[5][idx::VELOCITY_X], 0.0, "poses carry zero velocity");
    }

    #[test]
    fn truncated_timestamps() {
        let traj = Trajectory { interval_length_s: 0.1, poses: vec![Pose2::default(); 40] };
        let ts = pose_timestamps_us(&ego(), &traj);
        assert_eq!(ts.len(), 40);
        assert_eq!(ts[0], 100000);
        // (2·0.1 + 0.1)·1e6 = 300000.00000000006 → 300000; some land one µs low.
        assert!(ts.iter().enumerate().all(|(k, &t)| (t - (k as i64 + 1) * 100000).abs() <= 1));
    }
}
