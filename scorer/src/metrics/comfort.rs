//! Comfort (C) metric of NAVSIM v1.1 (`pdm_comfort_metrics.py`, spec §1.7–§1.8).
//!
//! C = 1 iff all six checks pass; each check requires **every** sample of its signal to lie strictly inside an open
//! interval. Every signal is computed with scipy's Savitzky–Golay filter in `mode="interp"`
//! ([`crate::util::savgol`]) and rounded to 8 decimals (numpy `round`: `rint(x · 1e8) / 1e8`, ties to even) before the comparison.
//!
//! Quirks of the original that are reproduced on purpose:
//! * Longitudinal and lateral acceleration are smoothed with window `n` (= 41, one global quadratic fit).
//! * The jerk checks first smooth the acceleration with window **8** (the default of `_extract_ego_acceleration`,
//!   because `_extract_ego_jerk` does not forward its window), round, then differentiate with window `n` (= 41).
//!   The even window evaluates interior samples half a sample late (see [`crate::util::savgol`]).
//! * The yaw checks use window **5**, not `n`: `_extract_ego_yaw_rate` never forwards `window_length` to
//!   `_approximate_derivatives`, whose default is 5.
//! * The heading is unwrapped with NAVSIM's own `_phase_unwrap` (adjustments `cumsum(rint(diff(h) / 2π))`), not with
//!   `np.unwrap`.
//! * The derivative spacing Δ is `mean(diff(t))` with `t_i = i · dt_s` (as `np.arange(n).astype(float64) * dt`),
//!   summed with numpy's pairwise summation. For `dt_s = 0.1` and 41 states this Δ differs from 0.1 by a few ulp at
//!   most; it is computed exactly the numpy way anyway.
//! * `ay` of every simulated state after t = 0 is 0 (bicycle model), so the lateral check only sees the logged
//!   initial `ay` spread by the global quadratic fit.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::metrics::MetricResult;
use crate::util::numpy_sum::pairwise_sum;
use crate::util::savgol::{savgol_filter, SavgolError};

/// Lower bound (exclusive) of the smoothed longitudinal acceleration (m/s²) (`min_lon_accel`).
pub const LON_ACCEL_MIN_MPS2: f64 = -4.05;
/// Upper bound (exclusive) of the smoothed longitudinal acceleration (m/s²) (`max_lon_accel`).
pub const LON_ACCEL_MAX_MPS2: f64 = 2.40;
/// Bound of |lateral acceleration|: open interval (−4.89, 4.89) (m/s²) (`max_abs_lat_accel`).
pub const LAT_ACCEL_ABS_MAX_MPS2: f64 = 4.89;
/// Bound of the derivative of |acceleration|: open interval (−8.37, 8.37) (m/s³) (`max_abs_mag_jerk`).
/// Note it bounds d|a|/dt (signed), not |da/dt|.
pub const JERK_METRIC_ABS_MAX_MPS3: f64 = 8.37;
/// Bound of longitudinal jerk: open interval (−4.13, 4.13) (m/s³) (`max_abs_lon_jerk`).
pub const LON_JERK_ABS_MAX_MPS3: f64 = 4.13;
/// Bound of yaw acceleration: open interval (−1.93, 1.93) (rad/s²) (`max_abs_yaw_accel`).
pub const YAW_ACCEL_ABS_MAX_RADPS2: f64 = 1.93;
/// Bound of yaw rate: open interval (−0.95, 0.95) (rad/s) (`max_abs_yaw_rate`).
pub const YAW_RATE_ABS_MAX_RADPS: f64 = 0.95;

/// Window (samples) of the acceleration smoothing stage inside the jerk checks (`_extract_ego_acceleration` default).
pub const JERK_ACCEL_SMOOTHING_WINDOW: usize = 8;
/// Window (samples) of the yaw-rate / yaw-acceleration derivatives (`_approximate_derivatives` default).
pub const YAW_DERIVATIVE_WINDOW: usize = 5;
/// Polynomial order of every comfort filter except yaw acceleration.
pub const POLYORDER: usize = 2;
/// Polynomial order of the yaw-acceleration filter.
pub const YAW_ACCEL_POLYORDER: usize = 3;

/// Per-check outcome of NAVSIM v1.1's six comfort checks over one rollout (`true` = within bounds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ComfortChecks {
    /// Longitudinal acceleration in (−4.05, 2.40) m/s² at every step.
    pub lon_accel: bool,
    /// Lateral acceleration in (−4.89, 4.89) m/s² at every step.
    pub lat_accel: bool,
    /// d|a|/dt in (−8.37, 8.37) m/s³ at every step.
    pub jerk_metric: bool,
    /// Longitudinal jerk in (−4.13, 4.13) m/s³ at every step.
    pub lon_jerk: bool,
    /// Yaw acceleration in (−1.93, 1.93) rad/s² at every step.
    pub yaw_accel: bool,
    /// Yaw rate in (−0.95, 0.95) rad/s at every step.
    pub yaw_rate: bool,
}

impl ComfortChecks {
    /// `true` iff all six checks pass, i.e. the comfort metric C is 1.
    pub fn all(&self) -> bool {
        self.lon_accel && self.lat_accel && self.jerk_metric && self.lon_jerk && self.yaw_accel && self.yaw_rate
    }

    /// The comfort metric C ∈ {0, 1}.
    pub fn score(&self) -> f64 {
        if self.all() {
            1.0
        } else {
            0.0
        }
    }
}

impl MetricResult for ComfortChecks {
    const NAVSIM_COLUMN: &'static str = "comfort";

    fn value(&self) -> f64 {
        self.score()
    }

    /// None: comfort judges whole signals; their per-step values are [`ComfortSignals`].
    fn event_steps(&self) -> Vec<usize> {
        Vec::new()
    }
}

/// Per-step comfort signals, one value per state, **after** the smoothing/derivatives **and** the 8-decimal rounding:
/// exactly the values the checks compare with the bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComfortSignals {
    /// Smoothed longitudinal acceleration (m/s²) (window n, order 2).
    pub lon_accel: Vec<f64>,
    /// Smoothed lateral acceleration (m/s²) (window n, order 2).
    pub lat_accel: Vec<f64>,
    /// Time derivative of the smoothed |a| = hypot(ax, ay) (m/s³) (window 8 smoothing, then window n derivative).
    pub jerk_metric: Vec<f64>,
    /// Time derivative of the smoothed ax (m/s³) (window 8 smoothing, then window n derivative).
    pub lon_jerk: Vec<f64>,
    /// Second derivative of the unwrapped heading (rad/s²) (window 5, order 3).
    pub yaw_accel: Vec<f64>,
    /// First derivative of the unwrapped heading (rad/s) (window 5, order 2).
    pub yaw_rate: Vec<f64>,
}

/// Why comfort signals could not be computed (cases in which the original code raises).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ComfortError {
    /// heading, ax and ay must have the same length.
    #[error("input lengths differ: heading {heading}, ax {ax}, ay {ay}")]
    LengthMismatch {
        /// Length of the heading series.
        heading: usize,
        /// Length of the ax series.
        ax: usize,
        /// Length of the ay series.
        ay: usize,
    },
    /// The time axis `i · dt_s` must be strictly increasing (`dx is not monotonically increasing!`).
    #[error("time step {dt_s} s does not give a strictly increasing time axis")]
    BadTimeStep {
        /// The rejected time step (s).
        dt_s: f64,
    },
    /// A filter rejected the request (too few states: at least 4 are needed).
    #[error(transparent)]
    Savgol(#[from] SavgolError),
}

/// numpy `np.round(x, 8)`: `rint(x · 1e8) / 1e8` with ties to even.
fn round_decimals(x: f64) -> f64 {
    const SCALE: f64 = 1e8;
    round_ties_even(x * SCALE) / SCALE
}

/// `f64::round_ties_even` without libm's `rint` call (baseline x86-64 has no rounding instruction): below 2⁵², adding
/// and subtracting 2⁵² rounds `|v|` to an integer in the default ties-to-even mode, exactly; the sign is put back
/// (so −0.3 gives −0, as `rint`); from 2⁵² on every float is an integer, and NaN and ±∞ are returned as they are.
#[inline]
fn round_ties_even(v: f64) -> f64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    if v.abs() < TWO_52 {
        ((v.abs() + TWO_52) - TWO_52).copysign(v)
    } else {
        v
    }
}

fn round_all(v: Vec<f64>) -> Vec<f64> {
    v.into_iter().map(round_decimals).collect()
}

/// Δ of `_approximate_derivatives`: `mean(diff(arange(n) * dt_s))`, checking that every difference is positive.
fn derivative_spacing_s(n: usize, dt_s: f64) -> Result<f64, ComfortError> {
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt_s).collect();
    let dx: Vec<f64> = t.windows(2).map(|p| p[1] - p[0]).collect();
    // `(dx > 0).all()` (a NaN difference fails it, as in numpy).
    if !dx.iter().all(|&d| d > 0.0) || dx.is_empty() {
        return Err(ComfortError::BadTimeStep { dt_s });
    }
    Ok(pairwise_sum(&dx) / dx.len() as f64)
}

/// NAVSIM's `_phase_unwrap`: `h − 2π · cumsum(rint(diff(h) / 2π))` (ties to even).
pub fn phase_unwrap_rad(heading_rad: &[f64]) -> Vec<f64> {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut adjustment = 0.0;
    let mut out = Vec::with_capacity(heading_rad.len());
    for (i, &h) in heading_rad.iter().enumerate() {
        if i > 0 {
            adjustment += ((h - heading_rad[i - 1]) / two_pi).round_ties_even();
        }
        out.push(h - two_pi * adjustment);
    }
    out
}

/// Computes the six comfort signals of one rollout, or an error where the original code would raise.
///
/// * `heading`: rear-axle heading of every simulated state (rad) (t = 0 included);
/// * `ax`, `ay`: body-frame rear-axle acceleration of every state (m/s²);
/// * `dt_s`: time between states (s) (0.1 in NAVSIM; the original's `proposal_sampling.interval_length`).
pub fn try_comfort_signals(heading: &[f64], ax: &[f64], ay: &[f64], dt_s: f64) -> Result<ComfortSignals, ComfortError> {
    let n = heading.len();
    if ax.len() != n || ay.len() != n {
        return Err(ComfortError::LengthMismatch { heading: n, ax: ax.len(), ay: ay.len() });
    }
    let delta_s = derivative_spacing_s(n, dt_s)?;

    // (1), (2): `_extract_ego_acceleration(..., window_length=n_time)`; delta unused for deriv 0.
    let lon_accel = round_all(savgol_filter(ax, n, POLYORDER, 0, 1.0)?);
    let lat_accel = round_all(savgol_filter(ay, n, POLYORDER, 0, 1.0)?);

    // (3), (4): `_extract_ego_jerk`: smoothing with the default window 8, round, derivative with window n, round.
    let smooth_window = JERK_ACCEL_SMOOTHING_WINDOW.min(n);
    let jerk_of = |accel: &[f64]| -> Result<Vec<f64>, SavgolError> {
        let smoothed = round_all(savgol_filter(accel, smooth_window, POLYORDER, 0, 1.0)?);
        Ok(round_all(savgol_filter(&smoothed, n, POLYORDER, 1, delta_s)?))
    };
    let accel_magnitude: Vec<f64> = ax.iter().zip(ay).map(|(&x, &y)| sim::hypot::hypot(x, y)).collect();
    let jerk_metric = jerk_of(&accel_magnitude)?;
    let lon_jerk = jerk_of(ax)?;

    // (5), (6): yaw derivatives of the unwrapped heading with the default window 5.
    let unwrapped = phase_unwrap_rad(heading);
    let yaw_window = YAW_DERIVATIVE_WINDOW.min(n);
    let yaw_accel = round_all(savgol_filter(&unwrapped, yaw_window, YAW_ACCEL_POLYORDER, 2, delta_s)?);
    let yaw_rate = round_all(savgol_filter(&unwrapped, yaw_window, POLYORDER, 1, delta_s)?);

    Ok(ComfortSignals { lon_accel, lat_accel, jerk_metric, lon_jerk, yaw_accel, yaw_rate })
}

/// Computes the six comfort signals of one rollout (see [`try_comfort_signals`] for the arguments).
///
/// Infallible variant: where the original code would raise (mismatched lengths, fewer than 4 states, a time step
/// that is not positive and finite) every signal is a single NaN, so that [`comfort_checks`] fails every check
/// (C = 0). Use [`try_comfort_signals`] to see the reason.
pub fn comfort_signals(heading: &[f64], ax: &[f64], ay: &[f64], dt_s: f64) -> ComfortSignals {
    try_comfort_signals(heading, ax, ay, dt_s).unwrap_or_else(|_| {
        let nan = vec![f64::NAN];
        ComfortSignals {
            lon_accel: nan.clone(),
            lat_accel: nan.clone(),
            jerk_metric: nan.clone(),
            lon_jerk: nan.clone(),
            yaw_accel: nan.clone(),
            yaw_rate: nan,
        }
    })
}

/// `_within_bound`: every value strictly inside (min, max). NaN fails; an empty series passes (as `np.all`).
fn within(values: &[f64], min: f64, max: f64) -> bool {
    values.iter().all(|&v| v > min && v < max)
}

/// Evaluates the six checks on (rounded) signals from [`comfort_signals`].
pub fn comfort_checks(signals: &ComfortSignals) -> ComfortChecks {
    ComfortChecks {
        lon_accel: within(&signals.lon_accel, LON_ACCEL_MIN_MPS2, LON_ACCEL_MAX_MPS2),
        lat_accel: within(&signals.lat_accel, -LAT_ACCEL_ABS_MAX_MPS2, LAT_ACCEL_ABS_MAX_MPS2),
        jerk_metric: within(&signals.jerk_metric, -JERK_METRIC_ABS_MAX_MPS3, JERK_METRIC_ABS_MAX_MPS3),
        lon_jerk: within(&signals.lon_jerk, -LON_JERK_ABS_MAX_MPS3, LON_JERK_ABS_MAX_MPS3),
        yaw_accel: within(&signals.yaw_accel, -YAW_ACCEL_ABS_MAX_RADPS2, YAW_ACCEL_ABS_MAX_RADPS2),
        yaw_rate: within(&signals.yaw_rate, -YAW_RATE_ABS_MAX_RADPS, YAW_RATE_ABS_MAX_RADPS),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn rounding_is_half_even_after_scaling() {
        assert_eq!(round_decimals(2.5e-8), 2e-8);
        assert_eq!(round_decimals(3.5e-8), 4e-8);
        assert_eq!(round_decimals(-2.5e-8), -2e-8);
        assert_eq!(round_decimals(0.949999996), 0.95);
        assert_eq!(round_decimals(1.23456789123), 1.23456789);
    }

    #[test]
    fn round_ties_even_without_libm_is_the_standard_one_bit_for_bit() {
        let mut rng = sim::rng::SplitMix64::new(41);
        let mut values = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994];
        values.extend([4503599627370495.5, -4503599627370495.5, 4503599627370496.0, 9007199254740993.0, 1e300]);
        values.extend([f64::MIN_POSITIVE, -f64::MIN_POSITIVE / 3.0, f64::INFINITY, f64::NEG_INFINITY, f64::MAX]);
        for _ in 0..200_000 {
            let (u, exponent) = (rng.next_f64(), rng.next_u64() % 12);
            // Mostly the scaled comfort signals (|x · 1e8| up to ~1e10), exact halves among them.
            let v = (u - 0.5) * 10f64.powi(exponent as i32);
            values.push(v);
            values.push((v * 2.0).round() / 2.0);
        }
        for v in values {
            assert_eq!(round_ties_even(v).to_bits(), v.round_ties_even().to_bits(), "{v:e}");
        }
        assert!(round_ties_even(f64::NAN).is_nan());
    }

    #[test]
    fn unwrap_half_to_even() {
        let pi = std::f64::consts::PI;
        let u = phase_unwrap_rad(&[3.1, -3.1, 3.0, -3.0 + 2.0 * pi - 2.0 * pi]);
        for p in u.windows(2) {
            assert!((p[1] - p[0]).abs() <= pi);
        }
        assert!((u[1] - (2.0 * pi - 3.1)).abs() < 1e-12);
    }

    #[test]
    fn spacing_matches_numpy_mean() {
        let d = derivative_spacing_s(41, 0.1).unwrap();
        assert!((d - 0.1).abs() < 1e-16);
        assert!(derivative_spacing_s(41, 0.0).is_err());
        assert!(derivative_spacing_s(41, f64::NAN).is_err());
    }

    #[test]
    fn straight_constant_speed_is_comfortable_and_hard_brake_is_not() {
        let n = 41;
        let heading = vec![0.3; n];
        let zeros = vec![0.0; n];
        let c = comfort_checks(&comfort_signals(&heading, &zeros, &zeros, 0.1));
        assert!(c.all());
        let mut ax = vec![-6.0; n];
        ax[0] = 0.0;
        let c = comfort_checks(&comfort_signals(&heading, &ax, &zeros, 0.1));
        assert!(!c.lon_accel && !c.all());
    }

    #[test]
    fn invalid_input_fails_every_check() {
        let c = comfort_checks(&comfort_signals(&[0.0; 3], &[0.0; 3], &[0.0; 3], 0.1));
        assert_eq!(c.score(), 0.0);
        assert!(!c.lon_accel && !c.yaw_rate);
        assert!(try_comfort_signals(&[0.0; 41], &[0.0; 40], &[0.0; 41], 0.1).is_err());
    }

    fn golden_dir() -> Option<PathBuf> {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/golden/navsim-v1.1");
        if dir.is_dir() {
            return Some(dir);
        }
        if std::env::var("S2SIM_REQUIRE_SHARED").as_deref() == Ok("1") {
            panic!("../shared missing: {} not found and S2SIM_REQUIRE_SHARED=1", dir.display());
        }
        eprintln!("!!!!!!!! SKIPPED: ../shared missing ({} not found) !!!!!!!!", dir.display());
        None
    }

    /// Comfort of each rollout in `states` `[P][T][11]` (heading = 2, ax = 5, ay = 6).
    fn comfort_of(states: &serde_json::Value) -> Vec<(f64, ComfortChecks)> {
        states
            .as_array()
            .expect("states array")
            .iter()
            .map(|rollout| {
                let rows = rollout.as_array().expect("rollout array");
                let col = |k: usize| -> Vec<f64> { rows.iter().map(|r| r[k].as_f64().expect("state value")).collect() };
                let checks = comfort_checks(&comfort_signals(&col(2), &col(5), &col(6), 0.1));
                (checks.score(), checks)
            })
            .collect()
    }

    #[test]
    fn golden_comfort_matches_navsim_v1_1() {
        let Some(dir) = golden_dir() else { return };
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .expect("read golden dir")
            .map(|e| e.expect("dir entry").path())
            .filter(|p| p.to_string_lossy().ends_with(".expected.json"))
            .collect();
        files.sort();
        assert!(!files.is_empty(), "no *.expected.json in {}", dir.display());

        let (mut cases, mut rollouts, mut internal_cases, mut internal_rollouts, mut zeros) = (0, 0, 0, 0, 0);
        let mut mismatches = Vec::new();
        for path in &files {
            let text = std::fs::read_to_string(path).expect("read case");
            let v: serde_json::Value = serde_json::from_str(&text).expect("parse case");
            let name = v["name"].as_str().unwrap_or("?").to_string();
            cases += 1;
            let mut compare = |label: &str, states: &serde_json::Value, expected: &serde_json::Value| {
                let got = comfort_of(states);
                let want = expected.as_array().expect("expected c array");
                assert_eq!(got.len(), want.len(), "{name} {label}: proposal count");
                for (i, ((score, checks), w)) in got.iter().zip(want).enumerate() {
                    let w = w.as_f64().expect("c value");
                    if *score == 0.0 {
                        zeros += 1;
                    }
                    if *score != w {
                        mismatches.push(format!("{name} {label}[{i}]: got {score} ({checks:?}), expected {w}"));
                    }
                }
                got.len()
            };
            rollouts += compare("proposals", &v["dump"]["simulated_states"], &v["proposals"]["c"]);
            let internal = &v["pdm_closed_internal"];
            if internal.get("states").is_some_and(|s| !s.is_null()) {
                internal_cases += 1;
                internal_rollouts += compare("pdm_closed_internal", &internal["states"], &internal["c"]);
            }
        }
        eprintln!(
            "comfort golden: {cases} cases, {rollouts} scored rollouts, {internal_cases} cases with \
             {internal_rollouts} PDM-Closed internal rollouts, {zeros} with C = 0, {} mismatches",
            mismatches.len()
        );
        assert!(mismatches.is_empty(), "comfort mismatches:\n{}", mismatches.join("\n"));
    }
}
