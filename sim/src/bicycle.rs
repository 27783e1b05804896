//! Kinematic bicycle model with rear-axle reference (NAVSIM `BatchKinematicBicycleModel`, spec §2.3).
//!
//! First-order low-pass filters on acceleration (τ = 0.2 s) and steering angle (τ = 0.05 s), explicit Euler on the
//! *old* speed, heading and steering angle, lateral velocity forced to 0, steering clipped to ±π/3.
//!
//! # Examples
//! ```
//! use sim::bicycle::{propagate, Command, SIM_STEP_S};
//! use sim::state::idx;
//! let mut s = [0.0; idx::SIZE];
//! s[idx::VELOCITY_X] = 10.0;
//! let next = propagate(&s, Command { accel_mps2: 0.0, steering_rate_radps: 0.0 }, 3.089, SIM_STEP_S);
//! assert!((next[idx::X] - 10.0 * SIM_STEP_S).abs() < 1e-12);
//! ```

use crate::angle::principal_value;
use crate::state::{idx, StateRow};

/// The simulator's step: nuPlan `TimePoint(100000).time_s` = 100000 · 1e-6, which is 0.09999999999999999.
pub const SIM_STEP_S: f64 = 100000.0 * 1e-6;
/// Steering limit, rad.
pub const MAX_STEERING_ANGLE_RAD: f64 = std::f64::consts::PI / 3.0;
/// Acceleration low-pass time constant, s.
pub const ACCEL_TIME_CONSTANT_S: f64 = 0.2;
/// Steering-angle low-pass time constant, s.
pub const STEERING_TIME_CONSTANT_S: f64 = 0.05;

/// A tracker command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub accel_mps2: f64,
    pub steering_rate_radps: f64,
}

/// Propagates one state by `dt_s` under `command`; `wheel_base_m` is the ego vehicle's.
pub fn propagate(state: &StateRow, command: Command, wheel_base_m: f64, dt_s: f64) -> StateRow {
    propagate_given(state, command, wheel_base_m, dt_s, state[idx::HEADING].sin_cos(), HeadingRate::Fresh)
}

/// Where a step's heading rate comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeadingRate {
    /// `v · tan(steering) / wheel base` of the state ([`propagate`]).
    Fresh,
    /// The state's angular velocity, for a state that a step with the same wheel base made: that step computed it
    /// as the same operands in the same order (same bits, one `tan` fewer).
    Carried,
}

/// [`propagate`] with the heading rate from `rate`, given `state[HEADING].sin_cos()`, the step's `cos`/`sin` of
/// the old heading: a caller that needs them too computes them once.
pub fn propagate_given(
    state: &StateRow,
    command: Command,
    wheel_base_m: f64,
    dt_s: f64,
    heading_sin_cos: (f64, f64),
    rate: HeadingRate,
) -> StateRow {
    let heading_rate = match rate {
        HeadingRate::Fresh => state[idx::VELOCITY_X] * state[idx::STEERING_ANGLE].tan() / wheel_base_m,
        HeadingRate::Carried => state[idx::ANGULAR_VELOCITY],
    };
    propagate_at_heading_rate(state, command, wheel_base_m, dt_s, heading_rate, heading_sin_cos)
}

fn propagate_at_heading_rate(
    state: &StateRow,
    command: Command,
    wheel_base_m: f64,
    dt_s: f64,
    heading_dot: f64,
    (sin_h, cos_h): (f64, f64),
) -> StateRow {
    let accel = state[idx::ACCELERATION_X];
    let steering = state[idx::STEERING_ANGLE];
    let ideal_steering = dt_s * command.steering_rate_radps + steering;
    let updated_accel = dt_s / (dt_s + ACCEL_TIME_CONSTANT_S) * (command.accel_mps2 - accel) + accel;
    let updated_steering = dt_s / (dt_s + STEERING_TIME_CONSTANT_S) * (ideal_steering - steering) + steering;
    let updated_steering_rate = (updated_steering - steering) / dt_s;

    // Derivatives from the old speed, heading and steering angle with the filtered commands.
    let v = state[idx::VELOCITY_X];
    let h = state[idx::HEADING];
    // `h.sin_cos()` is `(h.sin(), h.cos())`: the same calls, the same bits.
    let x_dot = v * cos_h;
    let y_dot = v * sin_h;

    let mut out = *state;
    out[idx::X] = state[idx::X] + x_dot * dt_s;
    out[idx::Y] = state[idx::Y] + y_dot * dt_s;
    out[idx::HEADING] = principal_value(h + heading_dot * dt_s);
    out[idx::VELOCITY_X] = v + updated_accel * dt_s;
    out[idx::VELOCITY_Y] = 0.0;
    out[idx::STEERING_ANGLE] =
        (steering + updated_steering_rate * dt_s).clamp(-MAX_STEERING_ANGLE_RAD, MAX_STEERING_ANGLE_RAD);
    out[idx::ANGULAR_VELOCITY] = out[idx::VELOCITY_X] * out[idx::STEERING_ANGLE].tan() / wheel_base_m;
    out[idx::ACCELERATION_X] = updated_accel;
    out[idx::ACCELERATION_Y] = 0.0;
    out[idx::ANGULAR_ACCELERATION] = (out[idx::ANGULAR_VELOCITY] - state[idx::ANGULAR_VELOCITY]) / dt_s;
    out[idx::STEERING_RATE] = updated_steering_rate;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A state the model made carries the heading rate of its next step as its angular velocity: stepping it
    /// with that is stepping it afresh, bit for bit (steering clamped or not, reversing, huge and non-finite).
    #[test]
    fn a_propagated_state_steps_on_its_angular_velocity() {
        let mut rng = crate::rng::SplitMix64::new(0xb1c7_u64);
        let mut next = || rng.next_f64() - 0.5;
        for k in 0..20_000 {
            let mut state = [0.0; idx::SIZE];
            state[idx::X] = next() * 1e6;
            state[idx::Y] = next() * 1e6;
            state[idx::HEADING] = next() * 7.0;
            state[idx::VELOCITY_X] = [next() * 60.0, 1e300, f64::NAN, -0.0][k % 4];
            state[idx::ACCELERATION_X] = next() * 8.0;
            state[idx::STEERING_ANGLE] = next() * 2.5;
            state[idx::ANGULAR_VELOCITY] = next();
            let command = |r: f64| Command { accel_mps2: r * 10.0, steering_rate_radps: r * 3.0 };
            let wheel_base = 2.5 + next().abs();
            let made = propagate(&state, command(next()), wheel_base, SIM_STEP_S);
            let c = command(next());
            let fresh = propagate(&made, c, wheel_base, SIM_STEP_S);
            let reused =
                propagate_given(&made, c, wheel_base, SIM_STEP_S, made[idx::HEADING].sin_cos(), HeadingRate::Carried);
            assert_eq!(fresh.map(f64::to_bits), reused.map(f64::to_bits), "case {k}");
        }
    }

    #[test]
    fn step_constant_is_nuplan_time_point() {
        assert_eq!(SIM_STEP_S, 0.09999999999999999);
        assert_ne!(SIM_STEP_S, 0.1);
    }

    #[test]
    fn acceleration_is_low_pass_filtered() {
        let s = [0.0; idx::SIZE];
        let n = propagate(&s, Command { accel_mps2: 1.0, steering_rate_radps: 0.0 }, 3.0, SIM_STEP_S);
        assert!((n[idx::ACCELERATION_X] - SIM_STEP_S / (SIM_STEP_S + 0.2)).abs() < 1e-15);
        assert_eq!(n[idx::X], 0.0, "position integrates the old speed");
    }
}
