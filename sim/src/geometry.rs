//! Planar geometry with shapely 2 / GEOS semantics (spec §8.6).
//!
//! * [`Polygon::contains_point`] is *strict*: a point on the boundary is outside (`shapely.contains`).
//! * [`Polygon::intersects`] and [`Quad::intersects`] count touching as intersecting (`shapely.intersects`).
//! * [`Polyline::project`] is GEOS `LengthIndexedLine::project`: the arc length of the nearest point, clamped to
//!   `[0, length]`, first segment wins on ties.
//! * [`Polygon::centroid`] is GEOS's triangle-fan centroid, so it rounds as shapely does.
//!
//! Boxes (ego and agents) are [`Quad`]s; their intersection test runs on parry's convex polygons (GJK) in f64,
//! because a third of the scenes sit at UTM-scale coordinates.

use std::sync::OnceLock;

use nalgebra::{Point2, Vector2};
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::shape::ConvexPolygon;

/// A point in some planar frame, metres.
pub type Point = Point2<f64>;

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Point,
    pub max: Point,
}

impl Aabb {
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Point>) -> Aabb {
        let mut min = Point::new(f64::INFINITY, f64::INFINITY);
        let mut max = Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            min.x = min.x.min(p.x);
            min.y = min.y.min(p.y);
            max.x = max.x.max(p.x);
            max.y = max.y.max(p.y);
        }
        Aabb { min, max }
    }

    /// The square `[c ± r] × [c ± r]`.
    pub fn square(center: &Point, half_size_m: f64) -> Aabb {
        Aabb {
            min: Point::new(center.x - half_size_m, center.y - half_size_m),
            max: Point::new(center.x + half_size_m, center.y + half_size_m),
        }
    }

    /// The smallest box holding both (a NaN coordinate of one gives way to the other's, as `f64::min` does).
    #[inline]
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb {
            min: Point::new(self.min.x.min(other.min.x), self.min.y.min(other.min.y)),
            max: Point::new(self.max.x.max(other.max.x), self.max.y.max(other.max.y)),
        }
    }

    #[inline]
    pub fn intersects(&self, other: &Aabb) -> bool {
        self.min.x <= other.max.x && other.min.x <= self.max.x && self.min.y <= other.max.y && other.min.y <= self.max.y
    }

    #[inline]
    pub fn contains_point(&self, p: &Point) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// Squared distance from `p` to the box (0 inside or on it). A NaN coordinate gives 0 on its axis (`max`
    /// drops NaN), so a NaN point is never found far.
    #[inline]
    pub fn distance_sq_to_point(&self, p: &Point) -> f64 {
        let dx = (self.min.x - p.x).max(p.x - self.max.x).max(0.0);
        let dy = (self.min.y - p.y).max(p.y - self.max.y).max(0.0);
        dx * dx + dy * dy
    }

    /// Squared distance between the two boxes (0 when they meet): a lower bound of the distance between any
    /// shapes they hold. A NaN coordinate gives 0 on its axis (`max` drops NaN), so NaN is never found far.
    #[inline]
    pub fn distance_sq_to(&self, other: &Aabb) -> f64 {
        let dx = (other.min.x - self.max.x).max(self.min.x - other.max.x).max(0.0);
        let dy = (other.min.y - self.max.y).max(self.min.y - other.max.y).max(0.0);
        dx * dx + dy * dy
    }

    /// The four corners, counter-clockwise from the minimum.
    pub fn corners(&self) -> [Point; 4] {
        [self.min, Point::new(self.max.x, self.min.y), self.max, Point::new(self.min.x, self.max.y)]
    }
}

/// The index after `i` in a ring of `n` vertices (`(i + 1) % n` for `i < n`, without the integer division: the
/// ring walks of the polygon tests, the centroid and the area grid do this once an edge).
///
/// # Examples
///
/// ```
/// assert_eq!(sim::geometry::next_index(2, 4), 3);
/// assert_eq!(sim::geometry::next_index(3, 4), 0);
/// ```
#[inline]
pub fn next_index(i: usize, n: usize) -> usize {
    if i + 1 == n {
        0
    } else {
        i + 1
    }
}

/// Twice the signed area of the triangle (a, b, c): > 0 when counter-clockwise.
#[inline]
pub fn orient(a: &Point, b: &Point, c: &Point) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

#[inline]
fn on_segment_given_collinear(a: &Point, b: &Point, p: &Point) -> bool {
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

/// Whether the closed segments [a, b] and [c, d] share a point.
pub fn segments_intersect(a: &Point, b: &Point, c: &Point, d: &Point) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    (d1 == 0.0 && on_segment_given_collinear(c, d, a))
        || (d2 == 0.0 && on_segment_given_collinear(c, d, b))
        || (d3 == 0.0 && on_segment_given_collinear(a, b, c))
        || (d4 == 0.0 && on_segment_given_collinear(a, b, d))
}

/// Whether the segments cross at a single interior point of both (no touching, no collinear overlap).
pub fn segments_cross_properly(a: &Point, b: &Point, c: &Point, d: &Point) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
}

/// GEOS `Distance::pointToSegment`.
pub fn point_segment_distance(p: &Point, a: &Point, b: &Point) -> f64 {
    if a.x == b.x && a.y == b.y {
        return (p - a).norm();
    }
    let len2 = (b.x - a.x) * (b.x - a.x) + (b.y - a.y) * (b.y - a.y);
    let r = ((p.x - a.x) * (b.x - a.x) + (p.y - a.y) * (b.y - a.y)) / len2;
    if r <= 0.0 {
        return dist(p, a);
    }
    if r >= 1.0 {
        return dist(p, b);
    }
    let s = ((a.y - p.y) * (b.x - a.x) - (a.x - p.x) * (b.y - a.y)) / len2;
    s.abs() * len2.sqrt()
}

/// Euclidean distance as GEOS computes it (`sqrt(dx² + dy²)`).
#[inline]
pub fn dist(a: &Point, b: &Point) -> f64 {
    let dx = a.x - b.x;
    let dy = a.y - b.y;
    (dx * dx + dy * dy).sqrt()
}

/// Distance between two closed segments (0 when they intersect).
pub fn segment_segment_distance(a: &Point, b: &Point, c: &Point, d: &Point) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

/// A simple polygon without holes; the ring is stored without the closing point.
#[derive(Clone)]
pub struct Polygon {
    ring: Vec<Point>,
    aabb: Aabb,
    /// The edges bucketed by horizontal strips of the bounding box: strip k holds every edge whose closed y-range
    /// meets the strip's closed y-range, so a point only visits the edges that can matter to it. Within a strip
    /// the edges are sorted by their larger x, decreasing, so that the crossing count stops at the first edge
    /// wholly left of the point (every later one is too). Built on the first point test: most polygons of a map
    /// are never tested (they lie outside the drivable map or far from the ego), and the strips are a function of
    /// the ring alone, so whichever thread builds them builds the same.
    strips: OnceLock<Strips>,
}

/// Equal rings (the strips follow from the ring).
impl PartialEq for Polygon {
    fn eq(&self, other: &Polygon) -> bool {
        self.ring == other.ring
    }
}

/// The ring and its box (the strips follow from the ring).
impl std::fmt::Debug for Polygon {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Polygon").field("ring", &self.ring).field("aabb", &self.aabb).finish()
    }
}

/// One edge of a strip, its end points copied in (no index arithmetic in the crossing count).
#[derive(Clone, Copy, Debug, PartialEq)]
struct StripEdge {
    a: Point,
    b: Point,
    /// `max(a.x, b.x)`; +∞ when either is NaN (such an edge is never skipped, as the unsorted test never skipped
    /// it).
    max_x: f64,
}

/// Why a ring is not a valid simple polygon.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PolygonError {
    #[error("polygon has {0} distinct vertices, needs at least 3")]
    TooFewVertices(usize),
    #[error("polygon vertex {0} is not finite")]
    NotFinite(usize),
    #[error("polygon has zero area")]
    ZeroArea,
    #[error("polygon edges {0} and {1} cross (self-intersecting ring)")]
    SelfIntersecting(usize, usize),
    /// Neither the grid (within its budget) nor the sweep line (its orientation tests overflowed) could decide;
    /// only for coordinates near 1e150 and beyond, which the scene reader refuses first.
    #[error("polygon of {0} vertices could not be checked for self-intersection (more than {1} candidate edge pairs, and the sweep line's arithmetic overflowed)")]
    TooIntricate(usize, usize),
}

impl Polygon {
    /// Builds a polygon from a ring (a closing point equal to the first is dropped) without validation.
    pub fn new_unchecked(mut ring: Vec<Point>) -> Polygon {
        if ring.len() > 1 && ring.first() == ring.last() {
            ring.pop();
        }
        let aabb = Aabb::from_points(ring.iter());
        Polygon { ring, aabb, strips: OnceLock::new() }
    }

    /// The strips, built on first use.
    #[inline]
    fn strips(&self) -> &Strips {
        self.strips.get_or_init(|| build_strips(&self.ring, &self.aabb))
    }

    /// Builds and validates a polygon: ≥ 3 finite vertices, non-zero area, no two non-adjacent edges crossing.
    pub fn new(ring: Vec<Point>) -> Result<Polygon, PolygonError> {
        let poly = Polygon::new_known_simple(ring)?;
        match poly.self_intersection_checked() {
            Ok(None) => Ok(poly),
            Ok(Some((i, j))) => Err(PolygonError::SelfIntersecting(i, j)),
            Err(work) => Err(PolygonError::TooIntricate(poly.ring.len(), work)),
        }
    }

    /// [`Polygon::new`] without its scan for crossing edges, for a ring that passed [`Polygon::new`] before (the
    /// prepared-scene cache stores only rings it accepted): every other check is made (≥ 3 finite vertices,
    /// non-zero area), so what it returns is as safe to use as any polygon; the scan is the costly part of `new`.
    ///
    /// One pass over the vertices gives the finiteness, the bounding box and the shoelace sum together (the sum's
    /// terms in [`Polygon::signed_area`]'s order, so the same area); the errors are [`Polygon::new`]'s, in its order.
    pub fn new_known_simple(mut ring: Vec<Point>) -> Result<Polygon, PolygonError> {
        // As `new_unchecked`: a closing vertex equal to the first is dropped (it changes neither the box nor which
        // vertex is the first non-finite one: it equals the first).
        if ring.len() > 1 && ring.first() == ring.last() {
            ring.pop();
        }
        let n = ring.len();
        let Some(&o) = ring.first() else { return Err(PolygonError::TooFewVertices(0)) };
        let mut finite = true;
        let mut min = Point::new(f64::INFINITY, f64::INFINITY);
        let mut max = Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut a = 0.0;
        // Edge i is (ring[i], ring[i + 1]), the last one closing the ring: summed in that order.
        for (p, q) in ring.iter().zip(ring[1..].iter().chain(std::iter::once(&o))) {
            finite &= p.x.is_finite() & p.y.is_finite();
            min.x = min.x.min(p.x);
            min.y = min.y.min(p.y);
            max.x = max.x.max(p.x);
            max.y = max.y.max(p.y);
            a += (p.x - o.x) * (q.y - o.y) - (q.x - o.x) * (p.y - o.y);
        }
        if !finite {
            // Only for an error: the first vertex at fault.
            let i = ring.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())).unwrap_or(0);
            return Err(PolygonError::NotFinite(i));
        }
        if n < 3 {
            return Err(PolygonError::TooFewVertices(n));
        }
        if a / 2.0 == 0.0 {
            return Err(PolygonError::ZeroArea);
        }
        Ok(Polygon { ring, aabb: Aabb { min, max }, strips: OnceLock::new() })
    }

    /// [`Polygon::first_self_intersection`] within a work budget: `Err(budget)` when the grid would have to look at
    /// more than `budget` (edge, cell) entries and edge pairs and the ring is too long for the quadratic scan.
    fn self_intersection_checked(&self) -> Result<Option<(usize, usize)>, usize> {
        let n = self.ring.len();
        if n < 4 {
            return Ok(None);
        }
        if let Some(found) =
            first_crossing_pruned(&self.ring, &self.aabb, PRUNED_WORK_PER_VERTEX * n + PRUNED_WORK_BASE)
        {
            return Ok(found);
        }
        if n <= GRID_MIN_VERTICES {
            return Ok(self.first_self_intersection_quadratic());
        }
        let budget = GRID_WORK_PER_VERTEX.saturating_mul(n).saturating_add(GRID_WORK_BASE);
        match first_crossing_grid(&self.ring, &self.aabb, budget) {
            Some(found) => Ok(found),
            None if n <= QUADRATIC_MAX_VERTICES => Ok(self.first_self_intersection_quadratic()),
            // Edges crowded in some cells (a densified circle, a star of a million spikes): a Shamos–Hoey sweep,
            // O(n log n), with the scan's crossing test; the pair it names is the leftmost crossing rather than the
            // first by index. It gives up only where orient overflows (|coordinates| ~ 1e150, refused by the
            // scene reader long before).
            None => crossing_sweep(&self.ring).ok_or(budget),
        }
    }

    /// A rectangle from its four corners in order.
    pub fn from_quad(q: &Quad) -> Polygon {
        Polygon::new_unchecked(q.corners.to_vec())
    }

    pub fn ring(&self) -> &[Point] {
        &self.ring
    }

    pub fn aabb(&self) -> &Aabb {
        &self.aabb
    }

    /// The edges `(ring[i], ring[i+1])`, closing back to the first vertex.
    pub fn edges(&self) -> impl Iterator<Item = (&Point, &Point)> + '_ {
        let n = self.ring.len();
        (0..n).map(move |i| (&self.ring[i], &self.ring[next_index(i, n)]))
    }

    /// Shoelace signed area (> 0 counter-clockwise).
    pub fn signed_area(&self) -> f64 {
        let o = self.ring[0];
        let mut a = 0.0;
        for (p, q) in self.edges() {
            a += (p.x - o.x) * (q.y - o.y) - (q.x - o.x) * (p.y - o.y);
        }
        a / 2.0
    }

    /// The first pair of non-adjacent edges that cross properly (each strictly separates the other's endpoints), if
    /// any. Rings that only touch themselves (a repeated vertex, collinear overlaps), as lanelet rings built from
    /// left + reversed right bounds often do, are accepted: shapely evaluates them the same way.
    ///
    /// Near-linear: edges are bucketed in a uniform grid of about one cell per vertex by their bounding boxes and
    /// only pairs sharing a cell are tested (each pair once, in the cell holding the minimum corner of their
    /// boxes' overlap), with exactly the quadratic scan's tests, so the answer (the lexicographically first
    /// crossing pair) is the same. Past the grid's work budget, rings of up to 20 000 vertices get the quadratic
    /// scan and longer ones a sweep line (same tests, same accept/reject).
    pub fn first_self_intersection(&self) -> Option<(usize, usize)> {
        match self.self_intersection_checked() {
            Ok(found) => found,
            Err(_) => self.first_self_intersection_quadratic(),
        }
    }

    /// The reference definition of [`Polygon::first_self_intersection`]: every pair of non-adjacent edges whose
    /// bounding boxes meet, in order.
    pub fn first_self_intersection_quadratic(&self) -> Option<(usize, usize)> {
        let n = self.ring.len();
        if n < 4 {
            return None;
        }
        // Each edge's box, computed once for its n / 2 pairs.
        let boxes: Vec<Aabb> =
            (0..n).map(|i| Aabb::from_points([&self.ring[i], &self.ring[next_index(i, n)]])).collect();
        for i in 0..n {
            let (a, b) = (&self.ring[i], &self.ring[next_index(i, n)]);
            if a == b {
                continue;
            }
            let eab = &boxes[i];
            for j in (i + 2)..n {
                if i == 0 && j == n - 1 {
                    continue; // adjacent through the closing edge
                }
                if !eab.intersects(&boxes[j]) {
                    continue;
                }
                let (c, d) = (&self.ring[j], &self.ring[next_index(j, n)]);
                if c == d {
                    continue;
                }
                if segments_cross_properly(a, b, c, d) {
                    return Some((i, j));
                }
            }
        }
        None
    }

    /// Whether `p` lies on the boundary.
    pub fn boundary_contains(&self, p: &Point) -> bool {
        self.edges().any(|(a, b)| orient(a, b, p) == 0.0 && on_segment_given_collinear(a, b, p))
    }

    /// Strict containment: interior only, the boundary is outside (shapely `contains` / `within`).
    pub fn contains_point(&self, p: &Point) -> bool {
        if !self.aabb.contains_point(p) {
            return false;
        }
        // Crossing number with exact boundary detection (GEOS RayCrossingCounter). Edges whose y-range misses p.y
        // neither cross the ray nor hold p, so only the point's strip is visited.
        // An edge with both ends left of p (`a.x < p.x && b.x < p.x`, i.e. max_x < p.x) neither crosses the
        // rightward ray nor holds p; the strip is sorted by max_x decreasing, so the first such edge ends the scan.
        // The count is a parity and the early returns depend on one edge each, so the order of the edges does not
        // change the answer.
        let mut crossings = 0usize;
        let strips = self.strips();
        for e in strips.strip(strip_index(p.y, &self.aabb, strips.count())) {
            if e.max_x < p.x {
                break;
            }
            let (a, b) = (&e.a, &e.b);
            if p.x == b.x && p.y == b.y {
                return false;
            }
            if a.y == p.y && b.y == p.y {
                let (mn, mx) = if a.x < b.x { (a.x, b.x) } else { (b.x, a.x) };
                if p.x >= mn && p.x <= mx {
                    return false;
                }
                continue;
            }
            if (a.y > p.y && b.y <= p.y) || (b.y > p.y && a.y <= p.y) {
                let mut sign = orient(a, b, p);
                if sign == 0.0 {
                    return false;
                }
                if b.y < a.y {
                    sign = -sign;
                }
                if sign > 0.0 {
                    crossings += 1;
                }
            }
        }
        crossings % 2 == 1
    }

    /// Closed-set containment: interior or boundary (shapely `intersects` with a point).
    pub fn covers_point(&self, p: &Point) -> bool {
        self.contains_point(p) || (self.aabb.contains_point(p) && self.boundary_contains(p))
    }

    /// Whether the two polygons share at least one point (touching counts).
    pub fn intersects(&self, other: &Polygon) -> bool {
        if !self.aabb.intersects(&other.aabb) {
            return false;
        }
        for (a, b) in self.edges() {
            let eab = Aabb::from_points([a, b]);
            if !eab.intersects(&other.aabb) {
                continue;
            }
            for (c, d) in other.edges() {
                if segments_intersect(a, b, c, d) {
                    return true;
                }
            }
        }
        self.contains_point(&other.ring[0]) || other.contains_point(&self.ring[0])
    }

    /// Whether the polygon meets the closed axis-aligned box.
    ///
    /// A polygon whose bounding box lies within the box meets it, as the general test finds: a vertex on the
    /// box's side touches that side (the orientation of a point on an axis-parallel line is exactly 0), and with
    /// none there the first vertex lies strictly inside. So that case answers without the edge tests.
    pub fn intersects_aabb(&self, aabb: &Aabb) -> bool {
        if !self.aabb.intersects(aabb) {
            return false;
        }
        let a = &self.aabb;
        if a.min.x >= aabb.min.x && a.max.x <= aabb.max.x && a.min.y >= aabb.min.y && a.max.y <= aabb.max.y {
            return true;
        }
        self.intersects(&Polygon::new_unchecked(aabb.corners().to_vec()))
    }

    /// Whether the closed segment [a, b] meets the polygon.
    pub fn intersects_segment(&self, a: &Point, b: &Point) -> bool {
        if !self.aabb.intersects(&Aabb::from_points([a, b])) {
            return false;
        }
        self.edges().any(|(c, d)| segments_intersect(a, b, c, d)) || self.contains_point(a)
    }

    /// Shapely distance: 0 when they intersect, else the smallest edge-to-edge distance.
    pub fn distance(&self, other: &Polygon) -> f64 {
        if self.intersects(other) {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        for (a, b) in self.edges() {
            let ab = Aabb::from_points([a, b]);
            for (c, d) in other.edges() {
                // A pair whose bounding boxes are farther apart than the best distance so far cannot lower it (the
                // margin covers the few ulps either distance is rounded by); NaN never compares greater.
                let bound = best * (1.0 + 1e-9);
                if ab.distance_sq_to(&Aabb::from_points([c, d])) > bound * bound {
                    continue;
                }
                best = best.min(segment_segment_distance(a, b, c, d));
            }
        }
        best
    }

    /// Distance from a point to the polygon (0 inside or on the boundary).
    pub fn distance_to_point(&self, p: &Point) -> f64 {
        if self.covers_point(p) {
            return 0.0;
        }
        self.edges().map(|(a, b)| point_segment_distance(p, a, b)).fold(f64::INFINITY, f64::min)
    }

    /// GEOS `Centroid` of the polygon: a triangle fan from the first vertex, accumulated in ring order.
    pub fn centroid(&self) -> Point {
        centroid_of_ring(&self.ring)
    }

    /// Unsigned area.
    pub fn area(&self) -> f64 {
        self.signed_area().abs()
    }
}

/// Rings up to this many vertices are checked by the quadratic scan (cheaper than a grid) when the sort and sweep
/// gives up.
const GRID_MIN_VERTICES: usize = 64;
/// Work budget of the sort and sweep ([`first_crossing_pruned`]): pairs of overlapping extents, per vertex and in
/// all. A lane's ring overlaps each edge with a few others along its length; past this, the grid or the scan.
const PRUNED_WORK_PER_VERTEX: usize = 16;
const PRUNED_WORK_BASE: usize = 1024;

/// The quadratic scan's answer ([`Polygon::first_self_intersection_quadratic`]) by sort and sweep: the edges'
/// boxes sorted by their start along the ring box's longer side, each compared with the following ones until they
/// start past its end, so only pairs whose extents overlap on that axis are looked at; of those whose boxes meet,
/// non-adjacent, non-degenerate and crossing properly, the lexicographically first. Every pair of meeting boxes
/// overlaps on the axis and is looked at once, so the answer is the scan's. `None` (give up) when more than
/// `budget` pairs overlap on the axis or a box is not finite.
fn first_crossing_pruned(ring: &[Point], aabb: &Aabb, budget: usize) -> Option<Option<(usize, usize)>> {
    let n = ring.len();
    let swap = aabb.max.y - aabb.min.y > aabb.max.x - aabb.min.x;
    // Per non-degenerate edge: (start, end) on the sweep axis, (start, end) on the other one, the edge's index.
    let mut spans: Vec<([f64; 4], usize)> = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (&ring[i], &ring[next_index(i, n)]);
        if a == b {
            continue;
        }
        let e = Aabb::from_points([a, b]);
        let v = if swap { [e.min.y, e.max.y, e.min.x, e.max.x] } else { [e.min.x, e.max.x, e.min.y, e.max.y] };
        if !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        spans.push((v, i));
    }
    spans.sort_unstable_by(|p, q| p.0[0].total_cmp(&q.0[0]).then(p.1.cmp(&q.1)));
    let mut best: Option<(usize, usize)> = None;
    let mut work = 0usize;
    for (k, (p, ip)) in spans.iter().enumerate() {
        for (q, iq) in &spans[k + 1..] {
            // Sorted by start (finite values: the total order is the numeric one but for ±0, which compare equal
            // here and so never end the loop early): every later span starts at or after this one.
            if q[0] > p[1] {
                break;
            }
            work += 1;
            if work > budget {
                return None;
            }
            if !(p[2] <= q[3] && q[2] <= p[3]) {
                continue;
            }
            let (i, j) = ((*ip).min(*iq), (*ip).max(*iq));
            if j < i + 2 || (i == 0 && j == n - 1) || best.is_some_and(|b| (i, j) >= b) {
                continue;
            }
            if segments_cross_properly(&ring[i], &ring[next_index(i, n)], &ring[j], &ring[next_index(j, n)]) {
                best = Some((i, j));
            }
        }
    }
    Some(best)
}
/// An edge whose box meets more grid cells than this is tested against every edge instead.
const LONG_EDGE_CELLS: usize = 64;
/// Work budget of the grid test: (edge, cell) entries plus candidate pairs, per vertex and in all.
const GRID_WORK_PER_VERTEX: usize = 32;
const GRID_WORK_BASE: usize = 4_000_000;
/// Past the grid's budget, rings up to this size still get the (exact, quadratic) scan: about 0.2 s.
const QUADRATIC_MAX_VERTICES: usize = 20_000;

/// The lexicographically first pair `(i, j)`, `i < j`, of non-adjacent, non-degenerate edges of `ring` whose
/// bounding boxes meet and which cross properly — the quadratic scan's answer — found through a sparse grid:
/// cells as large as the median edge box, an edge entered in every cell its box meets (edges whose box meets more
/// than [`LONG_EDGE_CELLS`] cells are tested against every edge instead), the entries sorted by cell. Every pair
/// of meeting boxes shares a cell (cell indices are monotone in the coordinates) and is tested once, in the cell
/// of its overlap's minimum corner. `None` when more than `budget` entries and candidate pairs would be needed.
fn first_crossing_grid(ring: &[Point], aabb: &Aabb, budget: usize) -> Option<Option<(usize, usize)>> {
    let n = ring.len();
    let edge = |i: usize| (&ring[i], &ring[next_index(i, n)]);
    // Per edge: its box, None for a zero-length edge (which the scan skips).
    let boxes: Vec<Option<Aabb>> = (0..n)
        .map(|i| {
            let (a, b) = edge(i);
            (a != b).then(|| Aabb::from_points([a, b]))
        })
        .collect();
    // Cell size: the median extent of the edge boxes (halved coordinates keep spans finite near ±f64::MAX).
    let mut extents: Vec<f64> =
        boxes.iter().flatten().map(|b| (b.max.x * 0.5 - b.min.x * 0.5).max(b.max.y * 0.5 - b.min.y * 0.5)).collect();
    if extents.is_empty() {
        return Some(None);
    }
    let mid = extents.len() / 2;
    let (_, median, _) =
        extents.select_nth_unstable_by(mid, |a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    let mut size = *median;
    if !(size > 0.0) {
        // Mostly axis-aligned zero-extent edges: fall back to the bounding box over the vertex count.
        size = (aabb.max.x * 0.5 - aabb.min.x * 0.5).max(aabb.max.y * 0.5 - aabb.min.y * 0.5) / n as f64;
    }
    if !(size > 0.0 && size.is_finite()) {
        return None;
    }
    // Monotone in the coordinates: halving, subtracting and dividing by positive constants, floor, a saturating cast.
    let (ox, oy) = (aabb.min.x * 0.5, aabb.min.y * 0.5);
    let cell = |p: &Point| (((p.x * 0.5 - ox) / size).floor() as i32, ((p.y * 0.5 - oy) / size).floor() as i32);
    // At most 4 entries per vertex on average (12 bytes each); pairs and long-edge tests share `budget`.
    let entry_budget = 4 * n + (1 << 20);
    let mut work = 0usize;
    let mut long = Vec::new();
    let mut entries: Vec<(i32, i32, u32)> = Vec::with_capacity(2 * n);
    for (i, b) in boxes.iter().enumerate() {
        let Some(b) = b else { continue };
        let ((x0, y0), (x1, y1)) = (cell(&b.min), cell(&b.max));
        let cells = (x1.abs_diff(x0) as u128 + 1) * (y1.abs_diff(y0) as u128 + 1);
        if cells > LONG_EDGE_CELLS as u128 {
            long.push(i);
            continue;
        }
        work += cells as usize;
        if work > entry_budget {
            return None;
        }
        for y in y0..=y1 {
            for x in x0..=x1 {
                entries.push((x, y, i as u32));
            }
        }
    }
    if long.len().saturating_mul(n) > budget.saturating_sub(work) {
        return None;
    }
    work += long.len() * n;
    entries.sort_unstable();
    let mut best: Option<(usize, usize)> = None;
    let consider = |i: usize, j: usize, best: &mut Option<(usize, usize)>| {
        let (i, j) = (i.min(j), i.max(j));
        if j < i + 2 || (i == 0 && j == n - 1) || best.is_some_and(|b| (i, j) >= b) {
            return;
        }
        let ((a, b), (c, d)) = (edge(i), edge(j));
        if segments_cross_properly(a, b, c, d) {
            *best = Some((i, j));
        }
    };
    // Long edges against every edge (each long pair once).
    let is_long = |i: usize| long.binary_search(&i).is_ok();
    for &i in &long {
        let Some(bi) = &boxes[i] else { continue };
        for (j, bj) in boxes.iter().enumerate() {
            match bj {
                Some(bj) if j != i && !(is_long(j) && j < i) && bi.intersects(bj) => consider(i, j, &mut best),
                _ => {}
            }
        }
    }
    // Short edges, cell by cell.
    let mut start = 0;
    while start < entries.len() {
        let (cx, cy, _) = entries[start];
        let mut end = start + 1;
        while end < entries.len() && (entries[end].0, entries[end].1) == (cx, cy) {
            end += 1;
        }
        let run = &entries[start..end];
        let pairs = run.len() * (run.len() - 1) / 2;
        work = work.saturating_add(pairs);
        if work > budget {
            return None;
        }
        for (p, &(_, _, i)) in run.iter().enumerate() {
            let i = i as usize;
            let Some(bi) = &boxes[i] else { continue };
            for &(_, _, j) in &run[p + 1..] {
                let j = j as usize;
                let Some(bj) = &boxes[j] else { continue };
                if !bi.intersects(bj) {
                    continue;
                }
                // Test each pair once: in the cell of the overlap's minimum corner (inside both edges' ranges).
                if cell(&Point::new(bi.min.x.max(bj.min.x), bi.min.y.max(bj.min.y))) == (cx, cy) {
                    consider(i, j, &mut best);
                }
            }
        }
        start = end;
    }
    Some(best)
}

fn cmp_points(p: &Point, q: &Point) -> std::cmp::Ordering {
    use std::cmp::Ordering::Equal;
    p.x.partial_cmp(&q.x).unwrap_or(Equal).then(p.y.partial_cmp(&q.y).unwrap_or(Equal))
}

/// An edge in the sweep's status: ordered bottom to top. Both edges are active (their x-ranges overlap at the
/// sweep line) and, before the first crossing, do not cross, so the one that starts later lies wholly on one side
/// of the other's line near its start: that side decides (its end point breaks a tie, the edge index a collinear
/// one). Antisymmetric by construction (orient's arguments swapped negate it exactly). The end points are kept in
/// the key so that comparisons do not chase pointers.
#[derive(Clone, Copy)]
struct SweepKey {
    l: Point,
    r: Point,
    i: u32,
}

impl Ord for SweepKey {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        use std::cmp::Ordering::*;
        if self.i == other.i {
            return Equal;
        }
        let side = |s: &SweepKey, p: &Point, q: &Point| {
            let o = orient(&s.l, &s.r, p);
            if o != 0.0 {
                o
            } else {
                orient(&s.l, &s.r, q)
            }
        };
        let above = if cmp_points(&self.l, &other.l) != Less {
            side(other, &self.l, &self.r)
        } else {
            -side(self, &other.l, &other.r)
        };
        if above > 0.0 {
            Greater
        } else if above < 0.0 {
            Less
        } else {
            self.i.cmp(&other.i)
        }
    }
}

impl PartialOrd for SweepKey {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl PartialEq for SweepKey {
    fn eq(&self, other: &Self) -> bool {
        self.i == other.i
    }
}

impl Eq for SweepKey {}

/// Shamos–Hoey: whether two non-adjacent, non-degenerate edges cross properly (the quadratic scan's test, on the
/// quadratic scan's argument order), checking only edges that become neighbours in the sweep's status. Touching
/// is no crossing and keeps the status order consistent, so the leftmost crossing is found. `Some(None)`: simple;
/// `Some(Some((i, j)))`: a crossing pair; `None`: the status went inconsistent (rounding at a near-degenerate
/// configuration), no answer.
fn crossing_sweep(ring: &[Point]) -> Option<Option<(usize, usize)>> {
    use std::collections::BTreeSet;
    use std::ops::Bound::{Excluded, Unbounded};
    let n = ring.len();
    let edge = |i: usize| (&ring[i], &ring[next_index(i, n)]);
    let mut ids = Vec::with_capacity(n);
    let mut segs = Vec::with_capacity(n);
    let mut events: Vec<(Point, bool, u32)> = Vec::with_capacity(2 * n);
    for i in 0..n {
        let (a, b) = edge(i);
        if a == b {
            continue;
        }
        let (l, r) = if cmp_points(a, b) == std::cmp::Ordering::Greater { (*b, *a) } else { (*a, *b) };
        let k = segs.len() as u32;
        segs.push((l, r));
        ids.push(i);
        events.push((l, true, k));
        events.push((r, false, k));
    }
    // By point; at one point removals first (edges meeting at a vertex only touch), then by edge.
    events.sort_unstable_by(|x, y| cmp_points(&x.0, &y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let check = |p: u32, q: u32| -> Option<(usize, usize)> {
        let (i, j) = (ids[p as usize].min(ids[q as usize]), ids[p as usize].max(ids[q as usize]));
        if j < i + 2 || (i == 0 && j == n - 1) {
            return None;
        }
        let ((a, b), (c, d)) = (edge(i), edge(j));
        (Aabb::from_points([a, b]).intersects(&Aabb::from_points([c, d])) && segments_cross_properly(a, b, c, d))
            .then_some((i, j))
    };
    let mut status: BTreeSet<SweepKey> = BTreeSet::new();
    for (_, insert, k) in events {
        let (l, r) = segs[k as usize];
        let key = SweepKey { l, r, i: k };
        if insert {
            if !status.insert(key) {
                return None;
            }
            let below = status.range(..key).next_back().map(|s| s.i);
            let above = status.range((Excluded(key), Unbounded)).next().map(|s| s.i);
            for other in [below, above].into_iter().flatten() {
                if let Some(found) = check(k, other) {
                    return Some(Some(found));
                }
            }
        } else {
            let below = status.range(..key).next_back().map(|s| s.i);
            let above = status.range((Excluded(key), Unbounded)).next().map(|s| s.i);
            if !status.remove(&key) {
                return None;
            }
            if let (Some(p), Some(q)) = (below, above) {
                if let Some(found) = check(p, q) {
                    return Some(Some(found));
                }
            }
        }
    }
    Some(None)
}

fn strip_index(y: f64, aabb: &Aabb, count: usize) -> usize {
    let h = aabb.max.y - aabb.min.y;
    if count <= 1 || !(h > 0.0) {
        return 0;
    }
    // `floor` then clamp to [0, count - 1], without the call to libm's `floor`: a float-to-integer cast truncates
    // towards zero and saturates (NaN and negatives give 0), and for a positive value truncation is the floor.
    (((y - aabb.min.y) / h * count as f64) as usize).min(count - 1)
}

/// A polygon's edges bucketed by horizontal strips ([`Polygon::contains_point`]): strip `k` is
/// `edges[starts[k]..starts[k + 1]]`.
#[derive(Clone, Debug, Default)]
struct Strips {
    starts: Vec<usize>,
    edges: Vec<StripEdge>,
}

impl Strips {
    fn count(&self) -> usize {
        self.starts.len() - 1
    }

    fn strip(&self, k: usize) -> &[StripEdge] {
        &self.edges[self.starts[k]..self.starts[k + 1]]
    }
}

/// The strips in two allocations: the edges counted into their strips, placed in ring order, then each strip
/// sorted by `max_x` decreasing (stable: equal keys keep ring order; a strip holds a few edges, so this is an
/// insertion sort; one sort of the whole ring first, or ring scans instead of strips for a polygon's first tests,
/// both cost more instructions on the golden corpus).
fn build_strips(ring: &[Point], aabb: &Aabb) -> Strips {
    let n = ring.len();
    let count = (n / 4).clamp(1, 64);
    // strip_index is monotone in y (correctly rounded arithmetic is monotone), so every y in an edge's range maps
    // to a strip between those of its two ends.
    let span = |a: &Point, b: &Point| (strip_index(a.y.min(b.y), aabb, count), strip_index(a.y.max(b.y), aabb, count));
    let mut starts = vec![0usize; count + 1];
    for i in 0..n {
        let (lo, hi) = span(&ring[i], &ring[next_index(i, n)]);
        for k in lo..=hi {
            starts[k + 1] += 1;
        }
    }
    for k in 0..count {
        starts[k + 1] += starts[k];
    }
    let mut next: Vec<usize> = starts[..count].to_vec();
    let filler = StripEdge { a: Point::new(0.0, 0.0), b: Point::new(0.0, 0.0), max_x: 0.0 };
    let mut edges = vec![filler; starts[count]];
    for i in 0..n {
        let (a, b) = (ring[i], ring[next_index(i, n)]);
        let max_x = if a.x.is_nan() || b.x.is_nan() { f64::INFINITY } else { a.x.max(b.x) };
        let (lo, hi) = span(&a, &b);
        for slot in &mut next[lo..=hi] {
            edges[*slot] = StripEdge { a, b, max_x };
            *slot += 1;
        }
    }
    for k in 0..count {
        edges[starts[k]..starts[k + 1]].sort_by(|p, q| q.max_x.total_cmp(&p.max_x));
    }
    Strips { starts, edges }
}

/// GEOS `Centroid::addShell` on a ring given without its closing point.
pub fn centroid_of_ring(ring: &[Point]) -> Point {
    let n = ring.len();
    if n == 0 {
        return Point::new(f64::NAN, f64::NAN);
    }
    let base = ring[0];
    // GEOS orientation test (isCCW) decides the sign; for the sum only the relative sign matters because the
    // result is divided by the same signed area sum.
    let is_positive_area = !ring_is_ccw(ring);
    let sign = if is_positive_area { 1.0 } else { -1.0 };
    let (mut cx, mut cy, mut area2_sum) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let p1 = ring[i];
        let p2 = ring[next_index(i, n)];
        let tx = base.x + p1.x + p2.x;
        let ty = base.y + p1.y + p2.y;
        let area2 = (p1.x - base.x) * (p2.y - base.y) - (p2.x - base.x) * (p1.y - base.y);
        cx += sign * area2 * tx;
        cy += sign * area2 * ty;
        area2_sum += sign * area2;
    }
    if area2_sum != 0.0 {
        Point::new(cx / 3.0 / area2_sum, cy / 3.0 / area2_sum)
    } else {
        // Degenerate: GEOS falls back to the line centroid; the mean of the vertices is close enough here.
        let sx: f64 = ring.iter().map(|p| p.x).sum();
        let sy: f64 = ring.iter().map(|p| p.y).sum();
        Point::new(sx / n as f64, sy / n as f64)
    }
}

fn ring_is_ccw(ring: &[Point]) -> bool {
    let o = ring[0];
    let mut a = 0.0;
    let n = ring.len();
    for i in 0..n {
        let p = ring[i];
        let q = ring[next_index(i, n)];
        a += (p.x - o.x) * (q.y - o.y) - (q.x - o.x) * (p.y - o.y);
    }
    a > 0.0
}

/// An oriented rectangle given by its corners front-left, rear-left, rear-right, front-right (nuPlan order).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quad {
    pub corners: [Point; 4],
}

impl Quad {
    /// nuPlan `OrientedBox` corners / NAVSIM `translate_lon_and_lat`: centre ± half length along the heading,
    /// ± half width to the left.
    pub fn from_center(center: &Point, heading_rad: f64, length_m: f64, width_m: f64) -> Quad {
        let half_pi = std::f64::consts::FRAC_PI_2;
        Quad::from_center_turned(center, heading_rad.sin_cos(), (heading_rad + half_pi).sin_cos(), length_m, width_m)
    }

    /// [`Quad::from_center`] given `heading_rad.sin_cos()` and `(heading_rad + π/2).sin_cos()` (callers that
    /// need them too compute them once): the same corners, bit for bit.
    pub fn from_center_turned(
        center: &Point,
        (s, c): (f64, f64),
        (sl, cl): (f64, f64),
        length_m: f64,
        width_m: f64,
    ) -> Quad {
        let half_l = length_m / 2.0;
        let half_w = width_m / 2.0;
        let signs = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)];
        let corners = signs.map(|(lon_sign, lat_sign)| {
            let lon = lon_sign * half_l;
            let lat = lat_sign * half_w;
            Point::new(center.x + (lat * cl + lon * c), center.y + (lat * sl + lon * s))
        });
        Quad { corners }
    }

    /// The quad moved by `offset`.
    pub fn translated(&self, offset: &Vector2<f64>) -> Quad {
        Quad { corners: self.corners.map(|p| p + offset) }
    }

    pub fn aabb(&self) -> Aabb {
        Aabb::from_points(self.corners.iter())
    }

    /// GEOS centroid of the box polygon.
    pub fn centroid(&self) -> Point {
        centroid_of_ring(&self.corners)
    }

    /// Whether two boxes share a point: separating axes for clear cases, else parry's GJK on convex polygons
    /// relative to the first box's first corner; degenerate boxes fall back to the exact edge test.
    pub fn intersects(&self, other: &Quad) -> bool {
        self.aabb().intersects(&other.aabb()) && self.intersects_given_meeting_boxes(other)
    }

    /// [`Quad::intersects`] for two boxes whose bounding boxes are known to meet (a box search has just checked
    /// them): the same answer without computing both bounding boxes again.
    pub fn intersects_given_meeting_boxes(&self, other: &Quad) -> bool {
        // Separating axes first: they settle every pair that is not within a micrometre of touching.
        if let Some(overlap) = crate::quad_separation::clear_overlap(self, other) {
            return overlap;
        }
        let origin = self.corners[0].coords;
        let local = |q: &Quad| -> Vec<Vector> {
            // parry wants counter-clockwise order; FL, RL, RR, FR is counter-clockwise for a positive size.
            q.corners.iter().map(|p| Vector::new(p.x - origin.x, p.y - origin.y)).collect()
        };
        match (ConvexPolygon::from_convex_polyline(local(self)), ConvexPolygon::from_convex_polyline(local(other))) {
            (Some(a), Some(b)) => {
                let id = Pose::IDENTITY;
                match parry2d_f64::query::intersection_test(&id, &a, &id, &b) {
                    Ok(r) => r.intersecting,
                    Err(_) => self.intersects_exact(other),
                }
            }
            _ => self.intersects_exact(other),
        }
    }

    /// Exact edge-crossing / containment test.
    pub fn intersects_exact(&self, other: &Quad) -> bool {
        Polygon::from_quad(self).intersects(&Polygon::from_quad(other))
    }

    /// Whether the closed segment [a, b] meets the box.
    pub fn intersects_segment(&self, a: &Point, b: &Point) -> bool {
        Polygon::from_quad(self).intersects_segment(a, b)
    }
}

/// A polyline with cumulative arc length (GEOS semantics for projection).
#[derive(Clone, Debug, PartialEq)]
pub struct Polyline {
    points: Vec<Point>,
    /// Arc length at each vertex; `cumulative[0] = 0`.
    cumulative: Vec<f64>,
    /// The bounding box of each run of [`CHUNK_SEGMENTS`] segments (chunk c: points 16c ..= 16c + 16).
    chunks: Vec<Aabb>,
}

/// Segments per bounding box of [`Polyline::project`]'s chunk skip.
const CHUNK_SEGMENTS: usize = 16;

impl Polyline {
    pub fn new(points: Vec<Point>) -> Polyline {
        let mut cumulative = Vec::with_capacity(points.len());
        let mut s = 0.0;
        for i in 0..points.len() {
            if i > 0 {
                s += dist(&points[i - 1], &points[i]);
            }
            cumulative.push(s);
        }
        let segments = points.len().saturating_sub(1);
        let chunks = (0..segments.div_ceil(CHUNK_SEGMENTS))
            .map(|c| Aabb::from_points(points[c * CHUNK_SEGMENTS..=((c + 1) * CHUNK_SEGMENTS).min(segments)].iter()))
            .collect();
        Polyline { points, cumulative, chunks }
    }

    pub fn points(&self) -> &[Point] {
        &self.points
    }

    pub fn length(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// Arc length of the nearest point (shapely `LineString.project`).
    pub fn project(&self, p: &Point) -> f64 {
        let mut min_distance = f64::INFINITY;
        let mut measure = -1.0_f64;
        if self.points.len() == 1 {
            return 0.0;
        }
        let mut skip_until = 0;
        // A first bound: the distance to the nearest segment of the chunk whose box is nearest (an upper bound of
        // the nearest distance d*, measured as the walk measures it). Every segment at most that far is still
        // measured, in order, so the first one at d* is still the one kept; the segments farther than it are
        // skipped from the start instead of once the walk has come near. NaN gives no bound.
        let nearest_chunk = (0..self.chunks.len())
            .min_by(|&a, &b| self.chunks[a].distance_sq_to_point(p).total_cmp(&self.chunks[b].distance_sq_to_point(p)));
        let mut first_bound = f64::INFINITY;
        if let Some(c) = nearest_chunk {
            let last = (c * CHUNK_SEGMENTS + CHUNK_SEGMENTS).min(self.points.len() - 1);
            for i in c * CHUNK_SEGMENTS..last {
                first_bound = first_bound.min(point_segment_distance(p, &self.points[i], &self.points[i + 1]));
            }
        }
        // `cumulative[i]` is the running sum of segment lengths GEOS keeps as it walks the segments.
        let segments = self.points.windows(2).zip(&self.cumulative).enumerate();
        for (i, (w, &start_measure)) in segments {
            // A segment (or a chunk of them) whose bounding box is farther than the nearest distance so far cannot
            // be strictly nearer (the margin covers the few ulps either distance is rounded by), so it is skipped
            // unmeasured; a NaN never compares greater, so NaN inputs take the full path. A chunk's box holds each
            // of its segments' boxes, so it is never farther than theirs.
            let bound = min_distance.min(first_bound) * (1.0 + 1e-9);
            if i % CHUNK_SEGMENTS == 0 && self.chunks[i / CHUNK_SEGMENTS].distance_sq_to_point(p) > bound * bound {
                skip_until = i + CHUNK_SEGMENTS;
            }
            if i < skip_until {
                continue;
            }
            let (a, b) = (&w[0], &w[1]);
            let segment_box =
                Aabb { min: Point::new(a.x.min(b.x), a.y.min(b.y)), max: Point::new(a.x.max(b.x), a.y.max(b.y)) };
            if segment_box.distance_sq_to_point(p) > bound * bound {
                continue;
            }
            let seg_distance = point_segment_distance(p, a, b);
            let seg_length = dist(a, b);
            let factor = projection_factor(p, a, b);
            let seg_measure = if factor <= 0.0 {
                start_measure
            } else if factor <= 1.0 {
                start_measure + factor * seg_length
            } else {
                start_measure + seg_length
            };
            if seg_distance < min_distance && seg_measure > -1.0 {
                measure = seg_measure;
                min_distance = seg_distance;
            }
        }
        measure.max(0.0)
    }
}

/// GEOS `LineSegment::projectionFactor` (NaN for a zero-length segment, as GEOS).
fn projection_factor(p: &Point, a: &Point, b: &Point) -> f64 {
    if p == a {
        return 0.0;
    }
    if p == b {
        return 1.0;
    }
    let dx = b.x - a.x;
    let dy = b.y - a.y;
    let len2 = dx * dx + dy * dy;
    ((p.x - a.x) * dx + (p.y - a.y) * dy) / len2
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `new_known_simple` as three passes (finite check, `new_unchecked`, `signed_area`): what the one pass must
    /// equal.
    fn known_simple_in_three_passes(ring: Vec<Point>) -> Result<Polygon, PolygonError> {
        for (i, p) in ring.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(PolygonError::NotFinite(i));
            }
        }
        let poly = Polygon::new_unchecked(ring);
        if poly.ring.len() < 3 {
            return Err(PolygonError::TooFewVertices(poly.ring.len()));
        }
        if poly.signed_area() == 0.0 {
            return Err(PolygonError::ZeroArea);
        }
        Ok(poly)
    }

    #[test]
    fn one_pass_checks_give_the_three_passes_ring_box_and_errors() {
        let mut rng = crate::rng::SplitMix64::new(0xA11);
        let odd = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -0.0, 5e-324, 1e300, -1e300];
        for case in 0..4000 {
            let n = (rng.next_u64() % 9) as usize;
            let mut ring: Vec<Point> = (0..n)
                .map(|_| {
                    let c = |rng: &mut crate::rng::SplitMix64| match rng.next_u64() % 10 {
                        0 => odd[(rng.next_u64() % odd.len() as u64) as usize],
                        1..=3 => (rng.next_u64() % 3) as f64, // repeats and collinear rings
                        _ => rng.next_f64() * 100.0 - 50.0,
                    };
                    Point::new(c(&mut rng), c(&mut rng))
                })
                .collect();
            if n > 0 && rng.next_u64() % 3 == 0 {
                ring.push(ring[0]); // a closing vertex
            }
            let bits = |r: &Result<Polygon, PolygonError>| match r {
                Ok(p) => Ok((
                    p.ring.iter().map(|q| (q.x.to_bits(), q.y.to_bits())).collect::<Vec<_>>(),
                    [p.aabb.min.x, p.aabb.min.y, p.aabb.max.x, p.aabb.max.y].map(f64::to_bits),
                )),
                Err(e) => Err(e.clone()),
            };
            let (one, three) = (Polygon::new_known_simple(ring.clone()), known_simple_in_three_passes(ring.clone()));
            assert_eq!(bits(&one), bits(&three), "case {case}: {ring:?}");
        }
    }

    fn square() -> Polygon {
        Polygon::new(vec![Point::new(0.0, 0.0), Point::new(2.0, 0.0), Point::new(2.0, 2.0), Point::new(0.0, 2.0)])
            .expect("valid square")
    }

    /// The crossing count as GEOS's RayCrossingCounter writes it: every edge, in ring order, no strips.
    fn contains_point_every_edge(poly: &Polygon, p: &Point) -> bool {
        if !poly.aabb().contains_point(p) {
            return false;
        }
        let ring = poly.ring();
        let n = ring.len();
        let mut crossings = 0usize;
        for i in 0..n {
            let (a, b) = (&ring[i], &ring[(i + 1) % n]);
            if a.x < p.x && b.x < p.x {
                continue;
            }
            if p.x == b.x && p.y == b.y {
                return false;
            }
            if a.y == p.y && b.y == p.y {
                let (mn, mx) = if a.x < b.x { (a.x, b.x) } else { (b.x, a.x) };
                if p.x >= mn && p.x <= mx {
                    return false;
                }
                continue;
            }
            if (a.y > p.y && b.y <= p.y) || (b.y > p.y && a.y <= p.y) {
                let mut sign = orient(a, b, p);
                if sign == 0.0 {
                    return false;
                }
                if b.y < a.y {
                    sign = -sign;
                }
                if sign > 0.0 {
                    crossings += 1;
                }
            }
        }
        crossings % 2 == 1
    }

    /// The strip-sorted scan with its early stop decides exactly as the scan of every edge: random stars, wavy
    /// lane-like strips at UTM-scale coordinates and axis-aligned staircases (horizontal edges, shared vertex
    /// heights), queried at random points, at every vertex, at edge midpoints and at points level with vertices.
    #[test]
    fn strip_scan_decides_as_the_scan_of_every_edge() {
        let mut rng = crate::rng::SplitMix64::new(0x5EED);
        let mut rnd = || rng.next_f64();
        let mut polys = Vec::new();
        for k in 0..30 {
            let n = 8 + (rnd() * 200.0) as usize;
            let (ox, oy) = (664_000.0 + rnd() * 1e3, 3_997_000.0 + rnd() * 1e3);
            let ring: Vec<Point> = match k % 3 {
                0 => (0..n)
                    .map(|i| {
                        let a = i as f64 * std::f64::consts::TAU / n as f64;
                        let r = 5.0 + rnd() * 20.0;
                        Point::new(ox + r * a.cos(), oy + r * a.sin())
                    })
                    .collect(),
                1 => {
                    let len = 50.0 + rnd() * 150.0;
                    let mut top: Vec<Point> = (0..=n)
                        .map(|i| {
                            let x = len * i as f64 / n as f64;
                            Point::new(ox + x, oy + 4.0 + 0.3 * (x / 7.0).sin())
                        })
                        .collect();
                    let bottom: Vec<Point> = (0..=n)
                        .rev()
                        .map(|i| {
                            let x = len * i as f64 / n as f64;
                            Point::new(ox + x, oy - 0.5 * (x / 11.0).cos())
                        })
                        .collect();
                    top.extend(bottom);
                    top
                }
                _ => {
                    let steps = n.min(40);
                    let mut ring = vec![Point::new(ox, oy)];
                    for i in 0..steps {
                        ring.push(Point::new(ox + i as f64 + 1.0, oy + i as f64));
                        ring.push(Point::new(ox + i as f64 + 1.0, oy + i as f64 + 1.0));
                    }
                    ring.push(Point::new(ox, oy + steps as f64));
                    ring
                }
            };
            polys.push(Polygon::new(ring).expect("valid test polygon"));
        }
        let mut checked = 0;
        for poly in &polys {
            let a = *poly.aabb();
            let ring = poly.ring().to_vec();
            let mut points: Vec<Point> = (0..400)
                .map(|_| {
                    Point::new(
                        a.min.x - 1.0 + rnd() * (a.max.x - a.min.x + 2.0),
                        a.min.y - 1.0 + rnd() * (a.max.y - a.min.y + 2.0),
                    )
                })
                .collect();
            for (i, v) in ring.iter().enumerate() {
                let w = &ring[(i + 1) % ring.len()];
                points.push(*v);
                points.push(Point::new((v.x + w.x) / 2.0, (v.y + w.y) / 2.0));
                points.push(Point::new(a.min.x + rnd() * (a.max.x - a.min.x), v.y));
            }
            for p in &points {
                assert_eq!(poly.contains_point(p), contains_point_every_edge(poly, p), "{p:?}");
                checked += 1;
            }
        }
        assert!(checked > 20_000, "{checked}");
    }

    #[test]
    fn boundary_is_outside_for_contains() {
        let s = square();
        assert!(s.contains_point(&Point::new(1.0, 1.0)));
        assert!(!s.contains_point(&Point::new(0.0, 1.0)));
        assert!(!s.contains_point(&Point::new(2.0, 2.0)));
        assert!(!s.contains_point(&Point::new(1.0, 0.0)));
        assert!(s.covers_point(&Point::new(1.0, 0.0)));
        assert!(!s.contains_point(&Point::new(3.0, 1.0)));
    }

    #[test]
    fn touching_polygons_intersect() {
        let s = square();
        let t =
            Polygon::new(vec![Point::new(2.0, 0.0), Point::new(4.0, 0.0), Point::new(4.0, 2.0), Point::new(2.0, 2.0)])
                .expect("valid");
        assert!(s.intersects(&t));
        assert_eq!(s.distance(&t), 0.0);
        let u = Polygon::new(vec![Point::new(3.0, 0.0), Point::new(4.0, 0.0), Point::new(4.0, 2.0)]).expect("valid");
        assert!(!s.intersects(&u));
        assert!((s.distance(&u) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn self_intersection_and_degenerate_rejected() {
        let bow = vec![Point::new(0.0, 0.0), Point::new(4.0, 3.0), Point::new(4.0, 0.0), Point::new(0.0, 2.0)];
        assert!(matches!(Polygon::new(bow), Err(PolygonError::SelfIntersecting(..))));
        assert!(matches!(
            Polygon::new(vec![Point::new(0.0, 0.0), Point::new(1.0, 1.0)]),
            Err(PolygonError::TooFewVertices(2))
        ));
        let flat = vec![Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(2.0, 0.0)];
        assert!(matches!(Polygon::new(flat), Err(PolygonError::ZeroArea)));
    }

    /// Random rings of every kind the grid must agree on with the quadratic scan: star-shaped (valid), random
    /// walks (crossing), snapped to a coarse lattice (repeated vertices, collinear overlaps, touching), huge
    /// coordinates, zero-length edges.
    #[test]
    fn grid_crossing_test_agrees_with_the_quadratic_scan() {
        let mut rng = crate::rng::SplitMix64::new(17);
        let mut crossing = 0;
        let mut sweep_gave_up = 0;
        for case in 0..1500 {
            let n = 4 + rng.below(if case % 10 == 0 { 600 } else { 160 });
            let kind = case % 5;
            let scale = if case % 7 == 0 { 1e300 } else { 10.0 };
            let mut ring: Vec<Point> = (0..n)
                .map(|k| {
                    let t = k as f64 / n as f64 * std::f64::consts::TAU;
                    match kind {
                        0 => {
                            let r = rng.range(0.5, 1.0);
                            Point::new(r * t.cos(), r * t.sin())
                        }
                        1 => Point::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)),
                        2 => Point::new(rng.below(6) as f64, rng.below(6) as f64),
                        3 => {
                            let r = if k % 2 == 0 { 1.0 } else { 0.9 + 0.2 * rng.next_f64() };
                            Point::new(r * t.cos(), r * t.sin())
                        }
                        _ => Point::new(t.cos() + 0.05 * rng.range(-1.0, 1.0), t.sin() + 0.05 * rng.range(-1.0, 1.0)),
                    }
                })
                .map(|p| Point::new(p.x * scale, p.y * scale))
                .collect();
            if case % 3 == 0 && n > 5 {
                let k = rng.below(n - 1);
                ring[k + 1] = ring[k]; // a zero-length edge
            }
            let poly = Polygon::new_unchecked(ring);
            let quadratic = poly.first_self_intersection_quadratic();
            crossing += quadratic.is_some() as usize;
            assert_eq!(poly.first_self_intersection(), quadratic, "case {case} (kind {kind}, {n} vertices)");
            assert_eq!(
                first_crossing_pruned(poly.ring(), poly.aabb(), usize::MAX),
                Some(quadratic),
                "case {case}: sort and sweep itself"
            );
            let budget = GRID_WORK_PER_VERTEX * n + GRID_WORK_BASE;
            assert_eq!(
                first_crossing_grid(poly.ring(), poly.aabb(), budget),
                Some(quadratic),
                "case {case}: grid itself"
            );
            // The sweep agrees on crossing or not (it may name another crossing pair), or gives up.
            if let Some(swept) = crossing_sweep(poly.ring()) {
                assert_eq!(
                    swept.is_some(),
                    quadratic.is_some(),
                    "case {case} (kind {kind}, {n} vertices): sweep {swept:?}"
                );
                if let Some((i, j)) = swept {
                    let ring = poly.ring();
                    let e = |k: usize| (&ring[k], &ring[(k + 1) % n]);
                    assert!(segments_cross_properly(e(i).0, e(i).1, e(j).0, e(j).1), "case {case}");
                }
            } else {
                // Only where orient overflows (coordinates of 1e300, refused by the scene reader anyway).
                assert_eq!(scale, 1e300, "case {case} (kind {kind}, {n} vertices): the sweep gave up");
                sweep_gave_up += 1;
            }
        }
        assert!(sweep_gave_up < 300, "the sweep gave up on {sweep_gave_up} rings");
        assert!(crossing > 300 && crossing < 1300, "both outcomes exercised: {crossing} crossing of 1500");
    }

    /// Million-vertex rings (a densified circle, a lane-like strip with one straight and one dense side, a star of
    /// long spikes) are checked without the quadratic scan: by the grid, or past its budget by the sweep.
    #[test]
    fn million_vertex_rings_are_checked_in_near_linear_time() {
        let n = 1_000_000;
        let circle: Vec<Point> = (0..n)
            .map(|k| {
                let t = k as f64 / n as f64 * std::f64::consts::TAU;
                Point::new(100.0 * t.cos(), 100.0 * t.sin())
            })
            .collect();
        // Its edges crowd along a curve (a few hundred per grid cell): the sweep decides.
        assert!(Polygon::new(circle.clone()).is_ok());
        let mut pinched = circle;
        pinched[250_000] = Point::new(-150.0, 0.0);
        assert!(matches!(Polygon::new(pinched), Err(PolygonError::SelfIntersecting(..))));
        let mut strip: Vec<Point> =
            (0..n - 2).map(|k| Point::new(k as f64 * 1e-3, 1.0 + 0.1 * (k as f64).sin())).collect();
        strip.push(Point::new(1000.0, -1.0));
        strip.push(Point::new(0.0, -1.0));
        let strip = Polygon::new(strip).expect("valid strip");
        assert!(strip.first_self_intersection().is_none());
        // A bow tie in the middle of the dense side is found, and named as the scan would.
        let mut bow: Vec<Point> = strip.ring().to_vec();
        bow[500_000] = Point::new(500.0, -5.0);
        assert!(matches!(Polygon::new(bow), Err(PolygonError::SelfIntersecting(..))));
        // A star of a million long spikes (edge boxes overlapping en masse): past the grid's budget, the sweep.
        let mut rng = crate::rng::SplitMix64::new(5);
        let star: Vec<Point> = (0..n)
            .map(|k| {
                let t = k as f64 / n as f64 * std::f64::consts::TAU;
                let r = rng.range(0.5, 1.0);
                Point::new(r * t.cos(), r * t.sin())
            })
            .collect();
        let star = Polygon::new_unchecked(star);
        let budget = GRID_WORK_PER_VERTEX * n + GRID_WORK_BASE;
        assert_eq!(first_crossing_grid(star.ring(), star.aabb(), budget), None, "over the grid's budget");
        let strip_budget = GRID_WORK_PER_VERTEX * strip.ring().len() + GRID_WORK_BASE;
        assert_eq!(first_crossing_grid(strip.ring(), strip.aabb(), strip_budget), Some(None), "the strip: the grid");
        assert_eq!(crossing_sweep(star.ring()), Some(None));
        assert!(Polygon::new(star.ring().to_vec()).is_ok());
        let mut crossed = star.ring().to_vec();
        crossed[300_000] = Point::new(-3.0 * crossed[300_000].x, -3.0 * crossed[300_000].y); // a spike out the far side
        assert!(matches!(Polygon::new(crossed), Err(PolygonError::SelfIntersecting(..))));
    }

    #[test]
    fn quads_and_centroid() {
        let a = Quad::from_center(&Point::new(0.0, 0.0), 0.3, 4.0, 2.0);
        let b = Quad::from_center(&Point::new(3.0, 0.5), -0.2, 4.0, 2.0);
        let c = Quad::from_center(&Point::new(10.0, 0.5), -0.2, 4.0, 2.0);
        assert!(a.intersects(&b));
        assert!(!a.intersects(&c));
        assert_eq!(a.intersects(&b), a.intersects_exact(&b));
        let cen = a.centroid();
        assert!(cen.x.abs() < 1e-12 && cen.y.abs() < 1e-12);
    }

    #[test]
    fn project_clamps_and_measures() {
        let l =
            Polyline::new(vec![Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 0.0), Point::new(1.0, 2.0)]);
        assert_eq!(l.length(), 3.0);
        assert_eq!(l.project(&Point::new(-1.0, 0.5)), 0.0);
        assert_eq!(l.project(&Point::new(0.5, 0.2)), 0.5);
        assert_eq!(l.project(&Point::new(2.0, 1.0)), 2.0);
        assert_eq!(l.project(&Point::new(1.0, 5.0)), 3.0);
    }

    /// GEOS's projection walk over every segment (what [`Polyline::project`] skips segments of).
    fn project_every_segment(l: &Polyline, p: &Point) -> f64 {
        let pts = l.points();
        if pts.len() == 1 {
            return 0.0;
        }
        let (mut min_distance, mut measure, mut start_measure) = (f64::INFINITY, -1.0_f64, 0.0);
        for w in pts.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let seg_distance = point_segment_distance(p, a, b);
            let seg_length = dist(a, b);
            let factor = projection_factor(p, a, b);
            let seg_measure = if factor <= 0.0 {
                start_measure
            } else if factor <= 1.0 {
                start_measure + factor * seg_length
            } else {
                start_measure + seg_length
            };
            if seg_distance < min_distance && seg_measure > -1.0 {
                measure = seg_measure;
                min_distance = seg_distance;
            }
            start_measure += seg_length;
        }
        measure.max(0.0)
    }

    #[test]
    fn project_skipping_far_segments_is_the_walk_over_every_segment() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let mut r = || rng.next_f64();
        for case in 0..40 {
            // Winding lines at UTM-scale offsets, some doubling back (equidistant segments: the first wins).
            let (ox, oy) = (664_000.0 + r() * 1e3, 3_997_000.0 + r() * 1e3);
            let n = 2 + (r() * 200.0) as usize;
            let mut h = r() * 6.3;
            let mut pts = vec![Point::new(ox, oy)];
            for _ in 1..n {
                h += (r() - 0.5) * if case % 4 == 0 { 6.0 } else { 0.6 };
                let step = if case % 5 == 0 { (r() * 3.0).floor() } else { 0.5 + r() * 4.0 };
                let last = pts[pts.len() - 1];
                pts.push(Point::new(last.x + step * h.cos(), last.y + step * h.sin()));
            }
            if case % 7 == 0 {
                let back: Vec<Point> = pts.iter().rev().copied().collect();
                pts.extend(back);
            }
            let l = Polyline::new(pts.clone());
            let mut probes: Vec<Point> = Vec::new();
            for w in pts.windows(2) {
                probes.push(w[0]);
                probes.push(Point::new((w[0].x + w[1].x) / 2.0, (w[0].y + w[1].y) / 2.0));
            }
            for _ in 0..200 {
                probes.push(Point::new(ox + (r() - 0.5) * 300.0, oy + (r() - 0.5) * 300.0));
            }
            probes.push(Point::new(f64::NAN, oy));
            probes.push(Point::new(ox, f64::NAN));
            for p in &probes {
                assert_eq!(l.project(p).to_bits(), project_every_segment(&l, p).to_bits(), "case {case}: {p:?}");
            }
        }
    }

    /// A polygon within the box (touching its sides or not) meets it by the shortcut exactly when the general
    /// test says so; and so do polygons crossing or outside it.
    #[test]
    fn intersects_aabb_shortcut_is_the_general_test() {
        let mut rng = crate::rng::SplitMix64::new(31);
        let mut r = || rng.next_f64();
        let b = Aabb { min: Point::new(664_000.0, 3_997_000.0), max: Point::new(664_100.0, 3_997_100.0) };
        let general =
            |p: &Polygon| p.aabb().intersects(&b) && p.intersects(&Polygon::new_unchecked(b.corners().to_vec()));
        let mut inside = 0;
        for i in 0..4000 {
            let c = Point::new(b.min.x - 10.0 + r() * 120.0, b.min.y - 10.0 + r() * 120.0);
            let mut q = Quad::from_center(&c, r() * 6.3, 1.0 + r() * 8.0, 1.0 + r() * 3.0);
            // Some vertices moved onto the box's sides.
            if i % 4 == 0 {
                q.corners[0].x = b.min.x;
            }
            if i % 7 == 0 {
                q.corners[2].y = b.max.y;
            }
            let p = Polygon::new_unchecked(q.corners.to_vec());
            let within = p.aabb().min.x >= b.min.x && p.aabb().max.x <= b.max.x;
            inside += usize::from(within && p.aabb().min.y >= b.min.y && p.aabb().max.y <= b.max.y);
            assert_eq!(p.intersects_aabb(&b), general(&p), "{p:?}");
        }
        assert!(inside > 1000, "{inside} polygons within the box");
    }

    #[test]
    fn polygon_distance_skipping_far_edge_pairs_is_the_minimum_over_every_pair() {
        let mut rng = crate::rng::SplitMix64::new(23);
        let mut r = || rng.next_f64();
        let every_pair = |p: &Polygon, q: &Polygon| {
            if p.intersects(q) {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for (a, b) in p.edges() {
                for (c, d) in q.edges() {
                    best = best.min(segment_segment_distance(a, b, c, d));
                }
            }
            best
        };
        let (ox, oy) = (664_000.0, 3_997_000.0);
        let mut shapes = Vec::new();
        for i in 0..60 {
            let c = Point::new(ox + (r() - 0.5) * 40.0, oy + (r() - 0.5) * 40.0);
            let h = if i % 3 == 0 { 0.0 } else { r() * 6.3 };
            shapes.push(Polygon::from_quad(&Quad::from_center(&c, h, 1.0 + r() * 5.0, 1.0 + r() * 2.0)));
            if i % 5 == 0 {
                // A star, concave, with many edges.
                let ring: Vec<Point> = (0..16)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::TAU / 16.0;
                        let rad = if k % 2 == 0 { 4.0 } else { 1.5 };
                        Point::new(c.x + rad * a.cos(), c.y + rad * a.sin())
                    })
                    .collect();
                shapes.push(Polygon::new(ring).unwrap());
            }
        }
        for p in &shapes {
            for q in &shapes {
                let d = p.distance(q);
                assert_eq!(d.to_bits(), every_pair(p, q).to_bits());
                // The boxes' distance bounds the shapes' (as PDM-Closed's nearest-object search relies on).
                let bound = d * (1.0 + 1e-9);
                assert!(!(p.aabb().distance_sq_to(q.aabb()) > bound * bound), "{p:?} {q:?}");
            }
        }
    }

    /// The sort and sweep gives up past its budget (a ring whose edges all overlap on both axes) and on a box that
    /// is not finite, and the polygon check still answers through the grid or the scan.
    #[test]
    fn sort_and_sweep_gives_up_past_its_budget() {
        let n = 200;
        // A star: every edge passes near the centre, so all extents overlap.
        let ring: Vec<Point> = (0..n)
            .map(|k| {
                let t = k as f64 / n as f64 * std::f64::consts::TAU * 0.5 * (n as f64 - 1.0);
                Point::new(t.cos(), t.sin())
            })
            .collect();
        let poly = Polygon::new_unchecked(ring);
        assert_eq!(first_crossing_pruned(poly.ring(), poly.aabb(), 100), None);
        let full = first_crossing_pruned(poly.ring(), poly.aabb(), usize::MAX);
        assert_eq!(full, Some(poly.first_self_intersection_quadratic()));
        assert_eq!(poly.first_self_intersection(), poly.first_self_intersection_quadratic());
        let inf =
            Polygon::new_unchecked(vec![Point::new(0.0, 0.0), Point::new(f64::INFINITY, 0.0), Point::new(0.0, 1.0)]);
        assert_eq!(first_crossing_pruned(inf.ring(), inf.aabb(), usize::MAX), None);
    }
}
