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
    fn bracket(&self, t: f64) -> (usize, usize) {
        Self::bracket_at(self.times_us.len(), self.times_us.partition_point(|&x| x < t))
    }

    /// `(lo, hi)` from `searchsorted`'s position.
    fn bracket_at(n: usize, pos: usize) -> (usize, usize) {
        let hi = pos.clamp(1, n - 1);
        (hi - 1, hi)
    }

    /// The simulator row at `time_us` (must lie within the span).
    pub fn state_at(&self, time_us: i64) -> StateRow {
        let t = time_us as f64;
        let (lo, hi) = self.bracket(t);
        self.state_between(lo, hi, t)
    }

    /// The row at `t` between samples `lo` and `hi`. A component that is +0.0 at both samples (a pose's
    /// velocities, accelerations and steering) is +0.0 without the arithmetic: `(+0 − +0) / dx · (t − t_lo) + +0`
    /// is +0 whenever `dx` is positive and finite and `t − t_lo` is not negative and finite, which the bracket
    /// gives for any finite times; otherwise every component is computed.
    fn state_between(&self, lo: usize, hi: usize, t: f64) -> StateRow {
        let dx = self.times_us[hi] - self.times_us[lo];
        let since = t - self.times_us[lo];
        let lerp = |y_lo: f64, y_hi: f64| (y_hi - y_lo) / dx * since + y_lo;
        let plain = dx > 0.0 && dx.is_finite() && since >= 0.0 && since.is_finite();
        let (a, b) = (&self.linear[lo], &self.linear[hi]);
        let mut lin = [0.0; 7];
        for k in 0..7 {
            lin[k] = if plain && a[k].to_bits() == 0 && b[k].to_bits() == 0 { 0.0 } else { lerp(a[k], b[k]) };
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
    /// The query times never decrease, so `searchsorted`'s position is found by walking on from the previous one
    /// (the same position as the binary search).
    pub fn sample_41(&self, t0_us: i64) -> Vec<StateRow> {
        let t0_s = t0_us as f64 * 1e-6;
        let (start, end) = (self.start_time_us(), self.end_time_us());
        let n = self.times_us.len();
        let mut pos = 0;
        (0..NUM_STATES)
            .map(|i| {
                let t_s = i as f64 * 0.1 + t0_s;
                let t = ((t_s * 1e6) as i64).clamp(start, end) as f64;
                while pos < n && self.times_us[pos] < t {
                    pos += 1;
                }
                let (lo, hi) = Self::bracket_at(n, pos);
                self.state_between(lo, hi, t)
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

    /// The walked bracket and the skipped +0 components give what a binary search and the full arithmetic give,
    /// bit for bit: random headings, speeds, accelerations (with -0.0 and zeros among them), time steps down to
    /// 1 µs and repeated times.
    #[test]
    fn sampled_states_equal_the_plain_interpolation() {
        let mut rng = crate::rng::SplitMix64::new(41);
        let mut unit = || rng.next_u64() as f64 / u64::MAX as f64;
        for case in 0..3000 {
            let n = 2 + (unit() * 10.0) as usize;
            let mut t = (unit() * 1e12) as i64;
            let pick = |u: f64| match (u * 4.0) as usize {
                0 => 0.0,
                1 => -0.0,
                _ => (u - 0.5) * 30.0,
            };
            let samples: Vec<TimedState> = (0..n)
                .map(|k| {
                    if k > 0 {
                        t += [0, 1, 7, 100_000, 500_000][(unit() * 5.0) as usize % 5];
                    }
                    let mut linear = [0.0; 7];
                    for (j, v) in linear.iter_mut().enumerate() {
                        *v = if j < 2 {
                            664_000.0 + unit() * 100.0
                        } else if case % 3 == 0 {
                            0.0
                        } else {
                            pick(unit())
                        };
                    }
                    TimedState { time_us: t, linear, heading: (unit() - 0.5) * 20.0 }
                })
                .collect();
            let it = InterpolatedTrajectory::new(&samples);
            let t0 = samples[0].time_us - (unit() * 3e5) as i64;
            let fast = it.sample_41(t0);
            let (start, end) = (it.start_time_us(), it.end_time_us());
            let t0_s = t0 as f64 * 1e-6;
            for (i, row) in fast.iter().enumerate() {
                let tq = (((i as f64 * 0.1 + t0_s) * 1e6) as i64).clamp(start, end) as f64;
                let (lo, hi) = it.bracket(tq);
                let dx = it.times_us[hi] - it.times_us[lo];
                let lerp = |a: f64, b: f64| (b - a) / dx * (tq - it.times_us[lo]) + a;
                let lin: Vec<f64> = (0..7).map(|k| lerp(it.linear[lo][k], it.linear[hi][k])).collect();
                let heading = principal_value(lerp(it.headings_unwrapped[lo], it.headings_unwrapped[hi]));
                let want = [lin[0], lin[1], heading, lin[2], lin[3], lin[4], lin[5], lin[6]];
                let got = [
                    row[idx::X],
                    row[idx::Y],
                    row[idx::HEADING],
                    row[idx::VELOCITY_X],
                    row[idx::VELOCITY_Y],
                    row[idx::ACCELERATION_X],
                    row[idx::ACCELERATION_Y],
                    row[idx::STEERING_ANGLE],
                ];
                assert_eq!(want.map(f64::to_bits), got.map(f64::to_bits), "case {case} state {i}");
            }
        }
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
