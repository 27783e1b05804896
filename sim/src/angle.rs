//! Angle conventions of the original (spec §8.4).
//!
//! NAVSIM and nuPlan use three different ways of bringing an angle into range; each is reproduced here
//! because they differ exactly at ±π and in rounding. s2sim's own converters use two more, kept so that converted
//! scenes stay bit-identical: [`wrap_remainder`] (synthetic scenes, NAVSIM cache → scene) and [`wrap_floored`]
//! (AV2 and CommonRoad).

use std::f64::consts::PI;

/// Below this magnitude `atan2(sin a, cos a)` is `a` itself, bit for bit: sin a = a − a³/6 rounds to a, cos a =
/// 1 − a²/2 rounds to 1 and atan2(a, 1) = a − a³/3 rounds to a (each relative correction is below 2⁻⁵⁷); ±0 and
/// subnormals included. 2⁻²⁸, a factor of four inside where the first difference shows (≈ 2⁻²⁵·⁷).
const NORMALIZE_IDENTITY_BELOW: f64 = 1.0 / (1u64 << 28) as f64;

/// `atan2(sin a, cos a)`, in (−π, π]. NAVSIM's `normalize_angle`. A tiny angle (the heading error of a rollout on a
/// straight road, the turn between two poses of a straight reference) is returned as it is, which is what the
/// three libm calls give ([`NORMALIZE_IDENTITY_BELOW`]).
#[inline]
pub fn normalize_angle(angle_rad: f64) -> f64 {
    if angle_rad.abs() < NORMALIZE_IDENTITY_BELOW {
        return angle_rad;
    }
    angle_rad.sin().atan2(angle_rad.cos())
}

/// nuPlan's `principal_value`: `((a + π) mod 2π) − π` with Python's floored modulo, in [−π, π).
#[inline]
pub fn principal_value(angle_rad: f64) -> f64 {
    python_mod(angle_rad + PI, 2.0 * PI) - PI
}

/// Python's float `%` (the result takes the sign of the divisor).
#[inline]
pub fn python_mod(a: f64, b: f64) -> f64 {
    // Python: mod = fmod(a, b); if mod != 0 and sign differs, mod += b. Zero keeps the divisor's sign.
    let m = fmod(a, b);
    if m != 0.0 {
        if (b < 0.0) != (m < 0.0) {
            m + b
        } else {
            m
        }
    } else {
        0.0_f64.copysign(b)
    }
}

/// C's `fmod` (Rust's `%`), which is `a` itself when |a| < |b| (the quotient truncates to 0; ±0 keeps its sign): an
/// angle already in range skips the remainder's loop. NaN fails the test and goes through `%`.
#[inline]
fn fmod(a: f64, b: f64) -> f64 {
    if a.abs() < b.abs() {
        a
    } else {
        a % b
    }
}

/// `a % 2π` (Rust's truncated remainder), then shifted by 2π into (−π, π]: the synthetic scene builder's and the
/// NAVSIM-cache converter's wrap.
#[inline]
pub fn wrap_remainder(angle_rad: f64) -> f64 {
    let mut a = angle_rad % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

/// `((a + π) mod 2π) − π` with the floored (Euclidean) modulo, moved from −π to π so the range is (−π, π]: the
/// AV2 and CommonRoad converters' wrap (it rounds differently from [`wrap_remainder`]).
#[inline]
pub fn wrap_floored(angle_rad: f64) -> f64 {
    let mut x = (angle_rad + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// `numpy.unwrap` with the default discontinuity π and period 2π, in place.
pub fn unwrap(angles_rad: &mut [f64]) {
    if angles_rad.len() < 2 {
        return;
    }
    let period = 2.0 * PI;
    let interval_high = PI;
    let interval_low = -PI;
    let mut cumulative = 0.0;
    let mut prev_raw = angles_rad[0];
    for i in 1..angles_rad.len() {
        let raw = angles_rad[i];
        let dd = raw - prev_raw;
        prev_raw = raw;
        // ddmod = mod(dd - low, period) + low  (numpy mod = floored)
        let mut ddmod = python_mod(dd - interval_low, period) + interval_low;
        // boundary_ambiguous: ddmod == high and dd > 0 -> keep high
        if ddmod == interval_low && dd > 0.0 {
            ddmod = interval_high;
        }
        let mut correction = ddmod - dd;
        if dd.abs() < PI {
            correction = 0.0;
        }
        cumulative += correction;
        angles_rad[i] = raw + cumulative;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-range shortcut gives `%`'s bits: on random values of every magnitude and sign, at the range's ends,
    /// on signed zeros, subnormals, infinities and NaN.
    #[test]
    fn fmod_shortcut_is_the_remainder_bit_for_bit() {
        let tau = 2.0 * PI;
        let mut values = vec![0.0, -0.0, f64::MIN_POSITIVE / 4.0, tau, -tau, PI, -PI, f64::INFINITY, f64::NAN];
        values.extend([tau.next_down(), tau.next_up(), (-tau).next_up(), 1e300, -7e-310]);
        let mut seed = 5u64;
        for _ in 0..20_000 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let mantissa = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let exponent = ((seed >> 3) % 40) as i32 - 20;
            values.push(if seed & 1 == 0 { 1.0 } else { -1.0 } * mantissa * 2f64.powi(exponent));
        }
        for &a in &values {
            for b in [tau, -tau, 1.5, f64::INFINITY] {
                let (got, want) = (fmod(a, b), a % b);
                assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{a} mod {b}");
            }
        }
    }

    #[test]
    fn principal_value_is_half_open() {
        assert_eq!(principal_value(PI), -PI);
        assert!((principal_value(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert_eq!(normalize_angle(PI), PI);
    }

    /// The shortcut for tiny angles gives the libm calls' bits: log-uniform magnitudes from the smallest
    /// subnormal up to 2⁻²⁰ (past the threshold, where the calls run), both signs, and the zeros.
    #[test]
    fn tiny_angles_normalise_to_themselves_as_libm_does() {
        let by_libm = |a: f64| std::hint::black_box(a).sin().atan2(std::hint::black_box(a).cos());
        let mut seed = 99u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200_000 {
            let e = -1074.0 + next() * (1074.0 - 20.0);
            let a = (1.0 + next()) * 2f64.powf(e) * if next() < 0.5 { -1.0 } else { 1.0 };
            assert_eq!(normalize_angle(a).to_bits(), by_libm(a).to_bits(), "{a:e}");
        }
        for a in [0.0, -0.0, 5e-324, -5e-324, f64::MIN_POSITIVE, NORMALIZE_IDENTITY_BELOW, -NORMALIZE_IDENTITY_BELOW] {
            assert_eq!(normalize_angle(a).to_bits(), by_libm(a).to_bits(), "{a:e}");
        }
        let below = f64::from_bits(NORMALIZE_IDENTITY_BELOW.to_bits() - 1);
        assert_eq!(normalize_angle(below).to_bits(), below.to_bits());
        assert_eq!(by_libm(below).to_bits(), below.to_bits());
        assert!(normalize_angle(f64::NAN).is_nan());
    }

    #[test]
    fn converter_wraps_are_half_open_at_minus_pi() {
        for wrap in [wrap_remainder, wrap_floored] {
            assert_eq!(wrap(PI), PI);
            assert_eq!(wrap(-PI), PI);
            assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
            assert!((wrap(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-15);
            assert_eq!(wrap(0.25), 0.25);
        }
    }

    #[test]
    fn unwrap_matches_numpy_semantics() {
        let mut a = [3.0, -3.0, 3.1, -3.1];
        unwrap(&mut a);
        let two_pi = 2.0 * PI;
        assert_eq!(a[0], 3.0);
        assert!((a[1] - (-3.0 + two_pi)).abs() < 1e-12);
        assert!((a[2] - 3.1).abs() < 1e-12);
        assert!((a[3] - (-3.1 + two_pi)).abs() < 1e-12);
    }
}
