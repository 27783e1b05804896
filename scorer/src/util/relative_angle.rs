//! nuPlan's ahead / behind tests (`idm/utils.py`, spec §1.2.1): the angle between the ego heading and the
//! direction from the ego rear axle to the object's polygon centroid. A zero-length direction gives NaN and so
//! neither ahead nor behind.
//!
//! The knife edge. For an object dead ahead of or behind the ego, the dot product of the two unit vectors is ±1
//! up to its last bit, and the original reads a value rounded past ±1 as NaN: neither ahead nor behind. Which way
//! it rounds depends on the last bits of the simulated states, and those differ between machines (the original's
//! own outcome changes with the CPU and BLAS kernel, `UNSTABLE.txt`) and between the original and s2sim. Read
//! as NaN at one contact and as ±1 at the next, one geometry would give NC and TTC contradicting decisions (a
//! collision judged "not from behind" after TTC judged the same track "behind"), and the outcome would turn with
//! the scene's orientation. So the test reads a pose by where it comes from ([`PoseSource`]):
//! - the recorded initial state (step 0) holds exactly the original's bits, so its arithmetic is reproduced to
//!   the last bit, NaN included (OpenBLAS `ddot`'s fused multiply-add order, see [`blas_dot2`]);
//! - a simulated state (step ≥ 1) holds nobody's exact bits, so the dot product is clamped to [−1, 1]: the
//!   geometric answer (dead ahead is ahead, dead behind is behind), the one the original gives wherever its
//!   rounding does not overshoot. Every decision on a knife edge is then the same whatever the rounding, so NC
//!   and TTC agree and a rotated scene scores the same.
//!
//! # Examples
//!
//! ```
//! use scorer::util::relative_angle::{is_agent_ahead, is_agent_behind, PoseSource};
//! use sim::geometry::Point;
//! let ego = Point::new(0.0, 0.0);
//! assert!(is_agent_ahead(&ego, 0.0, &Point::new(10.0, 1.0), PoseSource::Simulated));
//! assert!(is_agent_behind(&ego, 0.0, &Point::new(-10.0, 1.0), PoseSource::Recorded));
//! assert!(!is_agent_ahead(&ego, 0.0, &ego, PoseSource::Simulated)); // P = E: neither
//! ```

use sim::geometry::Point;

/// Where the ego pose of a test comes from, which decides how a dot product rounded past ±1 is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseSource {
    /// The recorded initial state: the original's arithmetic to the last bit, a dot product past ±1 is NaN.
    Recorded,
    /// A simulated state: the dot product clamped to [−1, 1].
    Simulated,
}

impl PoseSource {
    /// The source of rollout step `t`: step 0 is the recorded initial state, every later one is simulated.
    pub fn at_step(t: usize) -> PoseSource {
        if t == 0 {
            PoseSource::Recorded
        } else {
            PoseSource::Simulated
        }
    }
}

/// The 2-element `np.dot` of the original goes to OpenBLAS `ddot`, whose scalar tail loop
/// (`dot += y[i] * x[i]`) is compiled with FMA contraction: `fma(x1, y1, x0·y0)`. Reproducing that matters for
/// objects dead ahead at step 0, where the sum can round above 1 and turn the angle into NaN.
#[inline]
fn blas_dot2(x: [f64; 2], y: [f64; 2]) -> f64 {
    x[1].mul_add(y[1], x[0] * y[0])
}

fn relative_angle_deg(ego: &Point, ego_heading: f64, object: &Point, source: PoseSource) -> f64 {
    let v = [object.x - ego.x, object.y - ego.y];
    let norm = blas_dot2(v, v).sqrt();
    let unit = [v[0] / norm, v[1] / norm];
    let dot = blas_dot2([ego_heading.cos(), ego_heading.sin()], unit);
    // `clamp` keeps a NaN (P = E) a NaN.
    let dot = match source {
        PoseSource::Recorded => dot,
        PoseSource::Simulated => dot.clamp(-1.0, 1.0),
    };
    dot.acos().abs().to_degrees()
}

/// Within 30° of the ego heading.
pub fn is_agent_ahead(ego: &Point, ego_heading: f64, object: &Point, source: PoseSource) -> bool {
    relative_angle_deg(ego, ego_heading, object, source) < 30.0
}

/// More than 150° from the ego heading.
pub fn is_agent_behind(ego: &Point, ego_heading: f64, object: &Point, source: PoseSource) -> bool {
    relative_angle_deg(ego, ego_heading, object, source) > 150.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cones() {
        let o = Point::new(0.0, 0.0);
        for s in [PoseSource::Recorded, PoseSource::Simulated] {
            assert!(is_agent_ahead(&o, 0.0, &Point::new(10.0, 1.0), s));
            assert!(!is_agent_ahead(&o, 0.0, &Point::new(1.0, 10.0), s));
            assert!(is_agent_behind(&o, 0.0, &Point::new(-10.0, 1.0), s));
            assert!(!is_agent_ahead(&o, 0.0, &o, s) && !is_agent_behind(&o, 0.0, &o, s));
        }
    }

    /// An object dead ahead along a heading whose unit vectors round the dot product above 1: the recorded pose
    /// reads NaN (neither ahead nor behind, as the original does), a simulated pose reads it as dead ahead, and
    /// dead behind likewise.
    #[test]
    fn a_dot_product_rounded_past_one_is_nan_on_the_recorded_pose_and_clamped_on_a_simulated_one() {
        // Search a few headings for one where the computed dot product overshoots (it does for about a quarter).
        let ego = Point::new(0.0, 0.0);
        let overshoot = (1..2000)
            .map(|i| i as f64 * 1e-3)
            .find(|&h| {
                let p = Point::new(20.0 * h.cos(), 20.0 * h.sin());
                let v = [p.x, p.y];
                let n = blas_dot2(v, v).sqrt();
                blas_dot2([h.cos(), h.sin()], [v[0] / n, v[1] / n]) > 1.0
            })
            .expect("some heading overshoots");
        let ahead = Point::new(20.0 * overshoot.cos(), 20.0 * overshoot.sin());
        assert!(!is_agent_ahead(&ego, overshoot, &ahead, PoseSource::Recorded));
        assert!(!is_agent_behind(&ego, overshoot, &ahead, PoseSource::Recorded));
        assert!(is_agent_ahead(&ego, overshoot, &ahead, PoseSource::Simulated));
        // The same geometry seen from the other side: the object is dead behind an ego turned by π.
        let turned = overshoot + std::f64::consts::PI;
        let behind_dot = {
            let v = [ahead.x, ahead.y];
            let n = blas_dot2(v, v).sqrt();
            blas_dot2([turned.cos(), turned.sin()], [v[0] / n, v[1] / n])
        };
        assert!(is_agent_behind(&ego, turned, &ahead, PoseSource::Simulated));
        assert_eq!(is_agent_behind(&ego, turned, &ahead, PoseSource::Recorded), behind_dot >= -1.0);
    }

    #[test]
    fn step_zero_is_recorded_and_later_steps_are_simulated() {
        assert_eq!(PoseSource::at_step(0), PoseSource::Recorded);
        assert_eq!(PoseSource::at_step(1), PoseSource::Simulated);
        assert_eq!(PoseSource::at_step(40), PoseSource::Simulated);
    }
}
