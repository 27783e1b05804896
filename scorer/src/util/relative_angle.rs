//! nuPlan's ahead / behind tests (`idm/utils.py`, spec §1.2.1): the angle between the ego heading and the
//! direction from the ego rear axle to the object's polygon centroid. A zero-length direction gives NaN and so
//! neither ahead nor behind.

use sim::geometry::Point;

/// The 2-element `np.dot` of the original goes to OpenBLAS `ddot`, whose scalar tail loop
/// (`dot += y[i] * x[i]`) is compiled with FMA contraction: `fma(x1, y1, x0·y0)`. Reproducing that matters for
/// objects dead ahead, where the sum can round above 1 and turn the angle into NaN (the golden corpus has such
/// contacts; on its states the plain sum and this one agree on every metric).
#[inline]
fn blas_dot2(x: [f64; 2], y: [f64; 2]) -> f64 {
    x[1].mul_add(y[1], x[0] * y[0])
}

fn relative_angle_deg(ego: &Point, ego_heading: f64, object: &Point) -> f64 {
    let v = [object.x - ego.x, object.y - ego.y];
    let norm = blas_dot2(v, v).sqrt();
    let unit = [v[0] / norm, v[1] / norm];
    let dot = blas_dot2([ego_heading.cos(), ego_heading.sin()], unit);
    dot.acos().abs().to_degrees()
}

/// Within 30° of the ego heading.
pub fn is_agent_ahead(ego: &Point, ego_heading: f64, object: &Point) -> bool {
    relative_angle_deg(ego, ego_heading, object) < 30.0
}

/// More than 150° from the ego heading.
pub fn is_agent_behind(ego: &Point, ego_heading: f64, object: &Point) -> bool {
    relative_angle_deg(ego, ego_heading, object) > 150.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cones() {
        let o = Point::new(0.0, 0.0);
        assert!(is_agent_ahead(&o, 0.0, &Point::new(10.0, 1.0)));
        assert!(!is_agent_ahead(&o, 0.0, &Point::new(1.0, 10.0)));
        assert!(is_agent_behind(&o, 0.0, &Point::new(-10.0, 1.0)));
        assert!(!is_agent_ahead(&o, 0.0, &o) && !is_agent_behind(&o, 0.0, &o));
    }
}
