//! NAVSIM's `BatchIDMPolicy` as configured by metric caching (spec §4.4, §4.6).

/// Speed-limit fractions of the 5 longitudinal policies.
pub const SPEED_LIMIT_FRACTIONS: [f64; 5] = [0.2, 0.4, 0.6, 0.8, 1.0];
/// Target velocity base when the starting lane has no speed limit, m/s.
pub const FALLBACK_TARGET_VELOCITY_MPS: f64 = 15.0;
/// Minimum gap to the lead agent, m.
pub const MIN_GAP_M: f64 = 1.0;
/// Desired time headway, s.
pub const HEADWAY_TIME_S: f64 = 1.5;
/// Maximum acceleration, m/s².
pub const ACCEL_MAX_MPS2: f64 = 1.5;
/// Maximum deceleration (positive), m/s².
pub const DECEL_MAX_MPS2: f64 = 3.0;
/// Free-road acceleration exponent δ.
pub const ACCELERATION_EXPONENT: f64 = 10.0;

/// Longitudinal IDM state along a path: (progress, velocity).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IdmState {
    pub progress_m: f64,
    pub velocity_mps: f64,
}

/// The leading-agent row (`LeadingAgentIndex`: progress, velocity, rear length).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LeadingAgent {
    pub progress_m: f64,
    pub velocity_mps: f64,
    pub length_rear_m: f64,
}

/// Target velocities of the 5 policies: fraction × speed limit, or × 15 m/s when there is none.
pub fn target_velocities(speed_limit_mps: Option<f64>) -> [f64; 5] {
    let base = speed_limit_mps.unwrap_or(FALLBACK_TARGET_VELOCITY_MPS);
    SPEED_LIMIT_FRACTIONS.map(|f| f * base)
}

/// One IDM step (`BatchIDMPolicy.propagate`) of `dt_s` for one proposal.
pub fn propagate(prev: IdmState, lead: LeadingAgent, target_velocity_mps: f64, dt_s: f64) -> IdmState {
    let v = prev.velocity_mps;
    let x = prev.progress_m;
    let s_star = MIN_GAP_M
        + v * HEADWAY_TIME_S
        + (v * (v - lead.velocity_mps)) / (2.0 * (ACCEL_MAX_MPS2 * DECEL_MAX_MPS2).sqrt());
    let s_alpha = np_maximum(lead.progress_m - x - lead.length_rear_m, MIN_GAP_M);
    let ratio = s_star / s_alpha;
    let mut v_dot = ACCEL_MAX_MPS2 * (1.0 - (v / target_velocity_mps).powf(ACCELERATION_EXPONENT) - ratio * ratio);
    // np.clip = minimum(maximum(v, lo), hi), NaN propagating.
    v_dot = np_minimum(np_maximum(v_dot, -DECEL_MAX_MPS2), ACCEL_MAX_MPS2);
    IdmState { progress_m: x + dt_s * v, velocity_mps: v + dt_s * v_dot }
}

fn np_maximum(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else if a >= b {
        a
    } else {
        b
    }
}

fn np_minimum(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else if a <= b {
        a
    } else {
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quirk (a): at step 1 the leading-agent row is the all-zero row 0 (a phantom stopped leader at progress 0),
    /// so s_α = g0 = 1 m and every policy brakes at −3 m/s²: v0 = 10 → v1 = 9.7.
    #[test]
    fn first_step_brakes_from_zero_leader_row() {
        for target in target_velocities(Some(13.41)) {
            let next =
                propagate(IdmState { progress_m: 5.0, velocity_mps: 10.0 }, LeadingAgent::default(), target, 0.1);
            assert!((next.velocity_mps - 9.7).abs() < 1e-12, "{next:?}");
            assert_eq!(next.progress_m, 5.0 + 0.1 * 10.0);
        }
    }

    #[test]
    fn free_road_accelerates_towards_target() {
        let lead = LeadingAgent { progress_m: 1000.0, velocity_mps: 0.0, length_rear_m: 2.588 };
        let next = propagate(IdmState { progress_m: 0.0, velocity_mps: 0.0 }, lead, 10.0, 0.1);
        // s* = 1, s_α = 997.412: a ≈ 1.5 (1 − 0 − 1e-6).
        assert!((next.velocity_mps - 0.15).abs() < 1e-6);
    }

    #[test]
    fn fallback_target() {
        assert_eq!(target_velocities(None)[4], 15.0);
        assert_eq!(target_velocities(None)[0], 0.2 * 15.0);
    }
}
