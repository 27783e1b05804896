//! The driving corridor of a path (`PDMGenerator._get_driving_corridor`): the path substring
//! `[s0, s0 + v_max·50·0.1]` buffered by half the ego width with square caps (shapely `buffer(w/2,
//! cap_style=square)`, round joins).
//!
//! The buffer is represented exactly rather than as GEOS's polygon: a geometry meets it when it is within half a
//! width of the line (the round-joined Minkowski sum) or meets one of the two square end caps. GEOS approximates
//! round joins by chords (16 per quarter circle, inside the true arc) and simplifies the input line by 1 % of the
//! buffer distance; both differ from this by at most ~1.5 cm at the outside of bends.

use sim::geometry::{point_segment_distance, segment_segment_distance, segments_intersect, Aabb, Point, Polygon};

use crate::pdm_closed::path::Substring;

/// A buffered line with square caps.
#[derive(Clone, Debug)]
pub struct Corridor {
    /// The line without repeated consecutive points (GEOS drops them before buffering).
    line: Vec<Point>,
    half_width: f64,
    /// Square caps (or the single square of a degenerate, point-like line).
    caps: Vec<Polygon>,
    aabb: Aabb,
    /// [`group_boxes`] of `line`.
    groups: Vec<Aabb>,
}

impl Corridor {
    pub fn new(sub: &Substring, half_width: f64) -> Corridor {
        let mut line: Vec<Point> = Vec::new();
        match sub {
            Substring::Line(pts) => {
                for p in pts {
                    if line.last() != Some(p) {
                        line.push(*p);
                    }
                }
            }
            Substring::Point(p) => line.push(*p),
        }
        let hw = half_width;
        let mut caps = Vec::new();
        if line.len() == 1 {
            // GEOS point curve with square caps: an axis-aligned square.
            let c = line[0];
            caps.push(Polygon::new_unchecked(vec![
                Point::new(c.x + hw, c.y + hw),
                Point::new(c.x + hw, c.y - hw),
                Point::new(c.x - hw, c.y - hw),
                Point::new(c.x - hw, c.y + hw),
            ]));
            line.clear();
        } else if line.len() >= 2 {
            let cap = |end: Point, towards: Point| -> Polygon {
                // Rectangle from `end` extending hw away from `towards`, ±hw wide.
                let dx = end.x - towards.x;
                let dy = end.y - towards.y;
                let len = (dx * dx + dy * dy).sqrt();
                let (ux, uy) = (dx / len, dy / len);
                let (nx, ny) = (-uy, ux);
                Polygon::new_unchecked(vec![
                    Point::new(end.x + hw * nx, end.y + hw * ny),
                    Point::new(end.x + hw * nx + hw * ux, end.y + hw * ny + hw * uy),
                    Point::new(end.x - hw * nx + hw * ux, end.y - hw * ny + hw * uy),
                    Point::new(end.x - hw * nx, end.y - hw * ny),
                ])
            };
            let n = line.len();
            caps.push(cap(line[0], line[1]));
            caps.push(cap(line[n - 1], line[n - 2]));
        }
        let mut aabb = Aabb::from_points(line.iter().chain(caps.iter().flat_map(|c| c.ring().iter())));
        aabb.min.x -= hw;
        aabb.min.y -= hw;
        aabb.max.x += hw;
        aabb.max.y += hw;
        let groups = group_boxes(&line);
        Corridor { line, half_width: hw, caps, aabb, groups }
    }

    /// Whether `poly` meets the corridor (touching counts).
    pub fn intersects(&self, poly: &Polygon) -> bool {
        if !self.aabb.intersects(poly.aabb()) {
            return false;
        }
        if self.caps.iter().any(|c| c.intersects(poly)) {
            return true;
        }
        self.line.len() >= 2 && within_distance_grouped(poly, &self.line, &self.groups, self.half_width)
    }
}

/// Margin by which a pair of bounding boxes must be farther apart than the distance before the pair is skipped,
/// metres: far above the rounding of a segment distance, so skipping never changes a decision.
const SKIP_MARGIN_M: f64 = 1e-6;

/// Gap between two boxes along the axis where they are farthest apart (≤ 0 when they overlap).
#[inline]
fn box_gap(a: &Aabb, b: &Aabb) -> f64 {
    let gx = (a.min.x - b.max.x).max(b.min.x - a.max.x);
    let gy = (a.min.y - b.max.y).max(b.min.y - a.max.y);
    gx.max(gy)
}

/// `polygon_polyline_distance(poly, line) <= distance`, decided the same way but with early exits: segment pairs
/// whose bounding boxes are more than `distance` (plus a micrometre) apart are skipped, and the first pair within
/// `distance` ends the search.
pub fn polygon_within_distance(poly: &Polygon, line: &[Point], distance: f64) -> bool {
    within_distance_grouped(poly, line, &group_boxes(line), distance)
}

/// Segments per group of [`group_boxes`].
const GROUP_SEGMENTS: usize = 8;

/// The bounding box of each run of [`GROUP_SEGMENTS`] segments of `line` (group g: points 8g ..= 8g + 8).
fn group_boxes(line: &[Point]) -> Vec<Aabb> {
    let segments = line.len().saturating_sub(1);
    (0..segments.div_ceil(GROUP_SEGMENTS))
        .map(|g| {
            let end = ((g + 1) * GROUP_SEGMENTS).min(segments);
            Aabb::from_points(line[g * GROUP_SEGMENTS..=end].iter())
        })
        .collect()
}

/// [`polygon_within_distance`] with the line's [`group_boxes`]: a group whose box misses the polygon's box holds no
/// point the polygon covers, and a group farther than `distance` from it holds no segment the segment loop would
/// test (each segment's box lies inside its group's, and the gap only shrinks as a box grows), so whole groups are
/// skipped with the same answer.
fn within_distance_grouped(poly: &Polygon, line: &[Point], groups: &[Aabb], distance: f64) -> bool {
    let within = |d: f64| d <= distance;
    let poly_box = poly.aabb();
    if line.len() == 1 {
        if poly.covers_point(&line[0]) {
            return within(0.0);
        }
        return within(polygon_polyline_distance(poly, line));
    }
    let points = |g: usize| &line[g * GROUP_SEGMENTS..=((g + 1) * GROUP_SEGMENTS).min(line.len() - 1)];
    let covered = groups
        .iter()
        .enumerate()
        .any(|(g, b)| b.intersects(poly_box) && points(g).iter().any(|p| poly.covers_point(p)));
    if covered {
        return within(0.0);
    }
    let reach = distance + SKIP_MARGIN_M;
    for (g, group_box) in groups.iter().enumerate() {
        if box_gap(group_box, poly_box) > reach {
            continue;
        }
        for w in points(g).windows(2) {
            let seg_box = Aabb::from_points([&w[0], &w[1]]);
            if box_gap(&seg_box, poly_box) > reach {
                continue;
            }
            for (c, d) in poly.edges() {
                if box_gap(&seg_box, &Aabb::from_points([c, d])) > reach {
                    continue;
                }
                if segments_intersect(&w[0], &w[1], c, d) {
                    return within(0.0);
                }
                if within(segment_segment_distance(&w[0], &w[1], c, d)) {
                    return true;
                }
            }
        }
    }
    false
}

/// Distance between a polygon (area) and a polyline: 0 when they meet.
pub fn polygon_polyline_distance(poly: &Polygon, line: &[Point]) -> f64 {
    if line.iter().any(|p| poly.covers_point(p)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for w in line.windows(2) {
        for (c, d) in poly.edges() {
            if segments_intersect(&w[0], &w[1], c, d) {
                return 0.0;
            }
            best = best.min(segment_segment_distance(&w[0], &w[1], c, d));
        }
    }
    if line.len() == 1 {
        best = poly.edges().map(|(c, d)| point_segment_distance(&line[0], c, d)).fold(f64::INFINITY, f64::min);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_at(x: f64, y: f64, h: f64) -> Polygon {
        Polygon::new_unchecked(vec![
            Point::new(x + h, y + h),
            Point::new(x - h, y + h),
            Point::new(x - h, y - h),
            Point::new(x + h, y - h),
        ])
    }

    #[test]
    fn the_early_exit_test_decides_as_the_full_distance() {
        let mut seed = 9u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        // 29 segments (groups of 8, the last short), and a line doubling back over itself in 57.
        let line: Vec<Point> = (0..30).map(|i| Point::new(i as f64 * 2.0, (i as f64 * 0.3).sin() * 4.0)).collect();
        let back: Vec<Point> = line.iter().chain(line.iter().rev().skip(1)).map(|p| Point::new(p.x, -p.y)).collect();
        for line in [line, back] {
            for _ in 0..5000 {
                let sq = square_at(next() * 70.0 - 5.0, next() * 16.0 - 8.0, 0.2 + next() * 2.0);
                for hw in [0.0, 0.5, 1.1485, 3.0] {
                    assert_eq!(polygon_within_distance(&sq, &line, hw), polygon_polyline_distance(&sq, &line) <= hw);
                }
            }
        }
    }

    #[test]
    fn buffer_with_square_caps() {
        let c = Corridor::new(&Substring::Line(vec![Point::new(0.0, 0.0), Point::new(10.0, 0.0)]), 1.0);
        assert!(c.intersects(&square_at(5.0, 1.4, 0.5)));
        assert!(!c.intersects(&square_at(5.0, 1.6, 0.5)));
        // Square cap beyond the end: the corner region (10.9, 0.9) is inside the cap.
        assert!(c.intersects(&square_at(11.3, 1.3, 0.45)));
        assert!(!c.intersects(&square_at(11.6, 0.0, 0.5)));
        assert!(c.intersects(&square_at(-1.4, 0.0, 0.5)));
    }
}
