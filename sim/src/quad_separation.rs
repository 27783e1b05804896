//! Clear-cut box–box overlap decisions by separating axes, before the exact test.
//!
//! Two convex quadrilaterals are disjoint exactly when an edge line of one has the other wholly on its outer side
//! (the separating-axis theorem; for polygons the face normals suffice). They certainly overlap when a corner of one
//! lies inside the other. Both are decided here with a margin: a box is *clearly* separated when all four corners
//! of the other lie more than [`MARGIN_M`] outside one of its edge lines, and *clearly* overlapping when some corner
//! of one lies more than [`MARGIN_M`] inside every edge line of the other. Everything in between (touching,
//! grazing, crossing without a corner inside, degenerate boxes) is left to the exact test, so the answer never
//! differs from it: a decision with a millimetre-scale margin cannot be overturned by rounding at metre scale.
//!
//! Coordinates are taken relative to the first box's first corner, as the exact test does, so UTM-scale positions
//! keep their precision.
//!
//! # Examples
//!
//! ```
//! use sim::geometry::{Point, Quad};
//! use sim::quad_separation::clear_overlap;
//! let a = Quad::from_center(&Point::new(0.0, 0.0), 0.0, 4.0, 2.0);
//! let far = Quad::from_center(&Point::new(10.0, 0.0), 0.3, 4.0, 2.0);
//! let near = Quad::from_center(&Point::new(3.0, 0.5), 0.3, 4.0, 2.0);
//! let touching = Quad::from_center(&Point::new(4.0, 0.0), 0.0, 4.0, 2.0);
//! assert_eq!(clear_overlap(&a, &far), Some(false));
//! assert_eq!(clear_overlap(&a, &near), Some(true));
//! assert_eq!(clear_overlap(&a, &touching), None);
//! ```

use crate::geometry::{Point, Quad};

/// Distance below which a decision is left to the exact test, metres.
pub const MARGIN_M: f64 = 1e-6;

/// Shortest edge for which the fast decision is attempted, metres (shorter: degenerate, exact test).
const MIN_EDGE_M: f64 = 1e-3;

/// Corners relative to `origin`, and each edge's length.
#[inline]
fn local(q: &Quad, origin: &Point) -> Option<([[f64; 2]; 4], [f64; 4])> {
    let c = q.corners.map(|p| [p.x - origin.x, p.y - origin.y]);
    let mut len = [0.0; 4];
    for i in 0..4 {
        let (a, b) = (c[i], c[(i + 1) % 4]);
        // sqrt(dx² + dy²), not libm's slower hypot: the length only scales the margin test.
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        len[i] = (dx * dx + dy * dy).sqrt();
        if !(len[i] >= MIN_EDGE_M) {
            return None;
        }
    }
    Some((c, len))
}

/// Signed distance of `p` to the left of the directed edge `a → b` of length `len`.
#[inline]
fn left_distance(a: [f64; 2], b: [f64; 2], len: f64, p: [f64; 2]) -> f64 {
    ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])) / len
}

/// Counter-clockwise boxes (positive length and width, corners front-left, rear-left, rear-right, front-right)
/// have their interior to the left of every edge.
#[inline]
fn separated_by_edges_of(a: &[[f64; 2]; 4], len_a: &[f64; 4], b: &[[f64; 2]; 4]) -> bool {
    (0..4).any(|i| {
        let (p, q) = (a[i], a[(i + 1) % 4]);
        b.iter().all(|&c| left_distance(p, q, len_a[i], c) < -MARGIN_M)
    })
}

#[inline]
fn corner_inside(a: &[[f64; 2]; 4], len_a: &[f64; 4], b: &[[f64; 2]; 4]) -> bool {
    b.iter().any(|&c| (0..4).all(|i| left_distance(a[i], a[(i + 1) % 4], len_a[i], c) > MARGIN_M))
}

/// `Some(false)` when the boxes are clearly apart, `Some(true)` when they clearly overlap, `None` when only the
/// exact test can tell (within [`MARGIN_M`] of touching, no corner clearly inside, or a degenerate or clockwise box).
pub fn clear_overlap(a: &Quad, b: &Quad) -> Option<bool> {
    let origin = a.corners[0];
    let (ca, la) = local(a, &origin)?;
    let (cb, lb) = local(b, &origin)?;
    // Counter-clockwise: the rear-left corner lies to the left of the front edge FR → FL.
    let ccw = |c: &[[f64; 2]; 4], l: &[f64; 4]| left_distance(c[0], c[1], l[0], c[2]) > MARGIN_M;
    if !ccw(&ca, &la) || !ccw(&cb, &lb) {
        return None;
    }
    if separated_by_edges_of(&ca, &la, &cb) || separated_by_edges_of(&cb, &lb, &ca) {
        return Some(false);
    }
    if corner_inside(&ca, &la, &cb) || corner_inside(&cb, &lb, &ca) {
        return Some(true);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn agrees_with_the_exact_test_whenever_it_decides() {
        let mut seed = 5u64;
        let (mut decided, mut total) = (0, 0);
        for _ in 0..20_000 {
            let base = [lcg(&mut seed) * 6e5, lcg(&mut seed) * 6e6];
            let a = Quad::from_center(&Point::new(base[0], base[1]), lcg(&mut seed) * 7.0, 5.2, 2.3);
            let b = Quad::from_center(
                &Point::new(base[0] + lcg(&mut seed) * 12.0 - 6.0, base[1] + lcg(&mut seed) * 12.0 - 6.0),
                lcg(&mut seed) * 7.0,
                0.5 + lcg(&mut seed) * 5.0,
                0.5 + lcg(&mut seed) * 2.0,
            );
            total += 1;
            if let Some(d) = clear_overlap(&a, &b) {
                decided += 1;
                assert_eq!(d, a.intersects_exact(&b), "{a:?} {b:?}");
            }
        }
        assert!(decided * 10 > total * 9, "decided only {decided} of {total}");
    }

    #[test]
    fn leaves_touching_and_degenerate_boxes_to_the_exact_test() {
        let a = Quad::from_center(&Point::new(0.0, 0.0), 0.0, 4.0, 2.0);
        let edge_to_edge = Quad::from_center(&Point::new(0.0, 2.0), 0.0, 4.0, 2.0);
        assert_eq!(clear_overlap(&a, &edge_to_edge), None);
        let flat = Quad::from_center(&Point::new(1.0, 0.0), 0.0, 4.0, 0.0);
        assert_eq!(clear_overlap(&a, &flat), None);
        // A cross: overlapping, but no corner of either inside the other.
        let long = Quad::from_center(&Point::new(0.0, 0.0), std::f64::consts::FRAC_PI_2, 8.0, 1.0);
        assert_eq!(clear_overlap(&a, &long), None);
        assert!(a.intersects(&long));
    }
}
