//! `hypot` of a vector whose second component is usually zero (the bicycle model's lateral velocity and
//! acceleration are 0 at every simulated state).
//!
//! C99 Annex F (F.9.4.3) specifies `hypot(x, ±0)` as `fabs(x)`, and glibc's `hypot` follows it, so that case skips
//! the libm call with the same bits; every other input goes to `f64::hypot`.
//!
//! # Examples
//!
//! ```
//! use sim::hypot::hypot;
//! assert_eq!(hypot(-3.0, 0.0), 3.0);
//! assert_eq!(hypot(3.0, 4.0), 5.0);
//! assert!(hypot(f64::NAN, 0.0).is_nan());
//! ```

/// `x.hypot(y)`, bit for bit, without the libm call when `y` is ±0.
#[inline]
pub fn hypot(x: f64, y: f64) -> f64 {
    if y == 0.0 {
        x.abs()
    } else {
        x.hypot(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_second_component_gives_libm_bits() {
        let mut seed = 0x51ed_u64;
        let mut values = vec![
            0.0,
            -0.0,
            5e-324,
            -5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            -f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            1.0,
            -2.5,
        ];
        for _ in 0..200_000 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            values.push(f64::from_bits(seed));
        }
        for &x in &values {
            for y in [0.0, -0.0] {
                let (got, want) = (hypot(x, y), x.hypot(y));
                assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "hypot({x:e}, {y})");
            }
            let y = x * 0.37 + 1.0;
            assert!(hypot(x, y).to_bits() == x.hypot(y).to_bits() || x.hypot(y).is_nan());
        }
    }
}
