//! NAVSIM v1.1 route handling for PDM-Closed: loading the route roadblocks, the route correction of iteration 0
//! and the on-route lane list.
//!
//! Sources reproduced (NV = navsim v1.1, `pdm_planner/`):
//!
//! * `AbstractPDMPlanner._load_route_dicts` ([`load_route`], [`route_lanes`]);
//! * `utils/route_utils.py`: `get_current_roadblock_candidates`, `route_roadblock_correction`,
//!   `remove_route_loops` ([`correct_route`], [`route_roadblock_correction`]);
//! * `utils/graph_search/bfs_roadblock.py`: `BreadthFirstSearchRoadBlock` ([`bfs_roadblocks`]).
//!
//! Quirks of the original kept here on purpose:
//!
//! * the candidate test is per *lane*: a roadblock is appended to the candidate list once per qualifying lane, with
//!   that lane's displacement; `argmin` takes the first minimum;
//! * the BFS keeps no visited set and stores parents under `(id, depth)`, the *last* writer winning; the found path is
//!   rebuilt from those parents, so with two predecessors at the same depth it runs through the later one in queue
//!   order, not necessarily the one that reached the goal first;
//! * Fix 3 (loop removal) only looks at roadblock *connectors* and truncates the route at the first connector whose
//!   polygon overlaps an earlier route connector by more than 1 m².

use foldhash::{HashMap, HashMapExt, HashSet, HashSetExt};

use crate::angle::normalize_angle;
use crate::geometry::{next_index, Aabb, Point, Polygon};
use crate::map::{LaneRef, Map, RoadblockIdx};
use crate::state::EgoState;

/// Radius of the proximity query for the starting roadblock candidates (box `[x ± 1] × [y ± 1]`).
pub const CANDIDATE_RADIUS_M: f64 = 1.0;
/// Heading-error threshold of a candidate lane (exclusive), radians.
pub const HEADING_ERROR_THRESH_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Displacement-error threshold of a candidate lane (exclusive), metres.
pub const DISPLACEMENT_ERROR_THRESH_M: f64 = 3.0;
/// Depth of the backward BFS of Fix 1.
pub const SEARCH_DEPTH_BACKWARD: usize = 15;
/// Depth of the forward BFS of Fixes 1 and 2.
pub const SEARCH_DEPTH_FORWARD: usize = 30;
/// Overlap area above which a route connector closes a loop (Fix 3), m².
pub const LOOP_OVERLAP_AREA_M2: f64 = 1.0;

/// `_load_route_dicts`: drops repeated ids (keeping the first occurrence, in order) and resolves each id as a
/// ROADBLOCK or else a ROADBLOCK_CONNECTOR (ids are unique across the map, so one lookup does both).
///
/// A route id that names no roadblock or connector (the original would fail on `block.id`).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("route roadblock id `{0}` is neither a roadblock nor a roadblock connector")]
pub struct UnknownRoadblock(pub String);

/// An id that names no roadblock or connector gives `Err` naming the id.
pub fn load_route(map: &Map, ids: &[String]) -> Result<Vec<RoadblockIdx>, UnknownRoadblock> {
    let mut seen = HashSet::new();
    let mut out = Vec::with_capacity(ids.len());
    for id in ids {
        if !seen.insert(id.as_str()) {
            continue;
        }
        match map.roadblock_index(id) {
            Some(ri) => out.push(ri),
            None => return Err(UnknownRoadblock(id.clone())),
        }
    }
    Ok(out)
}

/// Drops repeated roadblocks, keeping the first occurrence (Python `dict.fromkeys`).
fn dedupe(route: &[RoadblockIdx]) -> Vec<RoadblockIdx> {
    let mut seen = HashSet::new();
    route.iter().copied().filter(|r| seen.insert(*r)).collect()
}

/// Lane ids of the route in dict order: every interior lane of each route roadblock, in roadblock order then lane
/// order, deduplicated (`_route_lane_dict` keys).
pub fn route_lanes(map: &Map, route: &[RoadblockIdx]) -> Vec<LaneRef> {
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for &ri in route {
        for li in 0..map.roadblocks[ri].lanes.len() {
            let r = LaneRef { roadblock: ri, lane: li };
            if seen.insert(r) {
                out.push(r);
            }
        }
    }
    out
}

/// nuPlan/NAVSIM route correction as PDM-Closed applies it at iteration 0, followed by the reload of the route dict:
/// [`route_roadblock_correction`] from the ego **rear axle**, then duplicates dropped (keeping order).
///
/// `route` is the loaded route ([`load_route`]); the result is the corrected route roadblocks in order
/// (`_route_roadblock_dict` keys after `_route_roadblock_correction`).
pub fn correct_route(map: &Map, ego: &EgoState, route: &[RoadblockIdx]) -> Vec<RoadblockIdx> {
    dedupe(&route_roadblock_correction(map, ego, route))
}

/// The starting roadblock of the route correction and the candidate list it was chosen from
/// (`get_current_roadblock_candidates`). `None` when the map has no roadblock at all.
///
/// Candidates are the ROADBLOCKs, then the ROADBLOCK_CONNECTORs, whose polygon meets the box `[x ± 1] × [y ± 1]`
/// around the rear axle, in map order; when there are none, the nearest object of each of the two layers. Each
/// candidate's lanes are measured at their baseline vertex nearest to the rear axle.
pub fn current_roadblock_candidates(
    map: &Map,
    ego: &EgoState,
    route: &[RoadblockIdx],
) -> Option<(RoadblockIdx, Vec<RoadblockIdx>)> {
    let pose = ego.rear_axle;
    let p = Point::new(pose.x, pose.y);
    let patch = Aabb::square(&p, CANDIDATE_RADIUS_M);

    let mut roadblock_candidates: Vec<RoadblockIdx> = Vec::new();
    for connector in [false, true] {
        for (ri, rb) in map.roadblocks.iter().enumerate() {
            if rb.connector == connector && rb.polygon.intersects_aabb(&patch) {
                roadblock_candidates.push(ri);
            }
        }
    }
    if roadblock_candidates.is_empty() {
        for connector in [false, true] {
            let mut best: Option<(f64, RoadblockIdx)> = None;
            for (ri, rb) in map.roadblocks.iter().enumerate() {
                if rb.connector != connector {
                    continue;
                }
                let d = rb.polygon.distance_to_point(&p);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, ri));
                }
            }
            if let Some((_, ri)) = best {
                roadblock_candidates.push(ri);
            }
        }
    }
    if roadblock_candidates.is_empty() {
        return None;
    }

    let on_route: HashSet<RoadblockIdx> = route.iter().copied().collect();
    let mut on_route_candidates: Vec<(RoadblockIdx, f64)> = Vec::new();
    let mut candidates: Vec<(RoadblockIdx, f64)> = Vec::new();
    let mut roadblock_displacement_errors: Vec<f64> = Vec::with_capacity(roadblock_candidates.len());

    for &ri in &roadblock_candidates {
        let mut lane_displacement_error = f64::INFINITY;
        for lane in &map.roadblocks[ri].lanes {
            let path = lane.discrete_path();
            let (argmin, displacement_error) = nearest_vertex(path, pose.x, pose.y);
            let heading_error = normalize_angle(path[argmin].heading - pose.heading).abs();
            if displacement_error < lane_displacement_error {
                lane_displacement_error = displacement_error;
            }
            if heading_error < HEADING_ERROR_THRESH_RAD && displacement_error < DISPLACEMENT_ERROR_THRESH_M {
                if on_route.contains(&ri) {
                    on_route_candidates.push((ri, displacement_error));
                } else {
                    candidates.push((ri, displacement_error));
                }
            }
        }
        roadblock_displacement_errors.push(lane_displacement_error);
    }

    let pick = |list: &[(RoadblockIdx, f64)]| -> (RoadblockIdx, Vec<RoadblockIdx>) {
        let best = argmin_first(list.iter().map(|(_, d)| *d));
        (list[best].0, list.iter().map(|(r, _)| *r).collect())
    };
    if !on_route_candidates.is_empty() {
        return Some(pick(&on_route_candidates));
    }
    if !candidates.is_empty() {
        return Some(pick(&candidates));
    }
    let best = argmin_first(roadblock_displacement_errors.iter().copied());
    Some((roadblock_candidates[best], roadblock_candidates))
}

/// Index and distance of the vertex nearest to `(x, y)` (numpy: `((p - e)**2).sum(-1)**0.5`, first minimum).
pub(crate) fn nearest_vertex(path: &[crate::state::Pose2], x: f64, y: f64) -> (usize, f64) {
    let mut best = (0usize, f64::INFINITY);
    for (i, s) in path.iter().enumerate() {
        let dx = s.x - x;
        let dy = s.y - y;
        let d = (dx * dx + dy * dy).sqrt();
        // np.argmin: first minimum; a NaN would win, but map coordinates are finite.
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// `np.argmin` over finite values: index of the first minimum (0 for an empty or all-infinite list).
fn argmin_first(values: impl Iterator<Item = f64>) -> usize {
    let mut best = (0usize, f64::INFINITY);
    for (i, v) in values.enumerate() {
        if v < best.1 {
            best = (i, v);
        }
    }
    best.0
}

/// `route_roadblock_correction` (NV `utils/route_utils.py`), without the final deduplication.
///
/// 1. Starting block from [`current_roadblock_candidates`].
/// 2. Fix 1, when the starting block is off-route: backward BFS over incoming edges from `route[0]` (depth 15) to
///    any candidate, prepending the path without `route[0]`; failing that, forward BFS from the starting block
///    (depth 30) to any of `route[..3]`, replacing the route up to and including the hit by the BFS path.
/// 3. Fix 2: for consecutive roadblocks that are not linked, a forward BFS (depth 30) between them; a path of at
///    least 3 roadblocks inserts its intermediate blocks.
/// 4. Fix 3: the route is cut before the first roadblock connector whose polygon overlaps an earlier route
///    connector by more than 1 m².
///
/// An empty route or a map without roadblocks returns `route` unchanged (the original would raise).
pub fn route_roadblock_correction(map: &Map, ego: &EgoState, route: &[RoadblockIdx]) -> Vec<RoadblockIdx> {
    let mut route: Vec<RoadblockIdx> = route.to_vec();
    if route.is_empty() {
        return route;
    }
    let Some((starting_block, starting_candidates)) = current_roadblock_candidates(map, ego, &route) else {
        return route;
    };

    // Fix 1: ego starts off-route.
    if !route.contains(&starting_block) {
        if let Some(path) = bfs_roadblocks(map, route[0], &starting_candidates, SEARCH_DEPTH_BACKWARD, false) {
            let mut new_route = path[..path.len() - 1].to_vec();
            new_route.extend_from_slice(&route);
            route = new_route;
        } else {
            let targets: Vec<RoadblockIdx> = route.iter().take(3).copied().collect();
            if let Some(path) = bfs_roadblocks(map, starting_block, &targets, SEARCH_DEPTH_FORWARD, true) {
                let hit = *path.last().expect("a found path is never empty");
                let end_idx = route.iter().position(|&r| r == hit).unwrap_or(0);
                let mut new_route = path;
                new_route.extend_from_slice(&route[end_idx + 1..]);
                route = new_route;
            }
        }
    }

    // Fix 2: link consecutive roadblocks that are not connected.
    let mut insertions: Vec<(usize, Vec<RoadblockIdx>)> = Vec::new();
    for i in 0..route.len().saturating_sub(1) {
        if map.roadblocks[route[i + 1]].incoming.contains(&route[i]) {
            continue;
        }
        if let Some(path) = bfs_roadblocks(map, route[i], &[route[i + 1]], SEARCH_DEPTH_FORWARD, true) {
            if path.len() >= 3 {
                insertions.push((i, path[1..path.len() - 1].to_vec()));
            }
        }
    }
    if !insertions.is_empty() {
        let mut new_route = Vec::with_capacity(route.len() + insertions.iter().map(|(_, p)| p.len()).sum::<usize>());
        let mut next = insertions.iter().peekable();
        for (i, &rb) in route.iter().enumerate() {
            new_route.push(rb);
            if let Some((_, path)) = next.next_if(|(at, _)| *at == i) {
                new_route.extend_from_slice(path);
            }
        }
        route = new_route;
    }

    // Fix 3: cut route loops.
    remove_route_loops(map, &route)
}

/// `remove_route_loops`: the route up to (excluding) the first roadblock connector that overlaps an earlier route
/// connector by more than [`LOOP_OVERLAP_AREA_M2`].
pub fn remove_route_loops(map: &Map, route: &[RoadblockIdx]) -> Vec<RoadblockIdx> {
    let mut seen_connectors: Vec<RoadblockIdx> = Vec::new();
    for (idx, &ri) in route.iter().enumerate() {
        let rb = &map.roadblocks[ri];
        if !rb.connector {
            continue;
        }
        let closes_loop = seen_connectors.iter().any(|&other| {
            let o = &map.roadblocks[other].polygon;
            o.aabb().intersects(rb.polygon.aabb()) && intersection_area(o, &rb.polygon) > LOOP_OVERLAP_AREA_M2
        });
        // The original's `if loop_idx:` cannot see index 0: the first connector only seeds the tree.
        if closes_loop && idx > 0 {
            return route[..idx].to_vec();
        }
        seen_connectors.push(ri);
    }
    route.to_vec()
}

/// `BreadthFirstSearchRoadBlock(start, forward_search).search(targets, max_depth)`: the path of roadblocks from
/// `start` to the first target met, in driving order for a forward search and from the target back to `start`
/// for a backward one (i.e. upstream → downstream in both cases); `None` when no target is met within `max_depth`
/// (the start itself is at depth 1).
///
/// The original queue holds every visit (no visited set); it is reproduced level by level with each distinct
/// roadblock once, keeping the two orders that matter: first occurrence (which target is popped first) and last
/// occurrence (which predecessor wrote the `(id, depth)` parent last). This is exact and stays polynomial on cyclic
/// graphs.
pub fn bfs_roadblocks(
    map: &Map,
    start: RoadblockIdx,
    targets: &[RoadblockIdx],
    max_depth: usize,
    forward: bool,
) -> Option<Vec<RoadblockIdx>> {
    let neighbors = |r: RoadblockIdx| -> &[RoadblockIdx] {
        if forward {
            &map.roadblocks[r].outgoing
        } else {
            &map.roadblocks[r].incoming
        }
    };
    // parent[(id, depth)] = the last node of depth - 1 (in queue order) that pushed id.
    let mut parent: HashMap<(RoadblockIdx, usize), RoadblockIdx> = HashMap::new();
    // The level in first-occurrence order and in last-occurrence order.
    let mut first_order: Vec<RoadblockIdx> = vec![start];
    let mut last_order: Vec<RoadblockIdx> = vec![start];
    let mut depth = 1usize;
    let found = loop {
        if depth > max_depth || first_order.is_empty() {
            break None;
        }
        if let Some(&goal) = first_order.iter().find(|r| targets.contains(r)) {
            break Some((goal, depth));
        }
        let mut next_first = Vec::new();
        let mut seen = HashSet::new();
        for &e in &first_order {
            for &n in neighbors(e) {
                if seen.insert(n) {
                    next_first.push(n);
                }
            }
        }
        let mut next_last_rev = Vec::with_capacity(next_first.len());
        let mut seen = HashSet::new();
        for &e in last_order.iter().rev() {
            for &n in neighbors(e).iter().rev() {
                if seen.insert(n) {
                    next_last_rev.push(n);
                    parent.insert((n, depth + 1), e);
                }
            }
        }
        next_last_rev.reverse();
        first_order = next_first;
        last_order = next_last_rev;
        depth += 1;
    };
    let (mut end, mut d) = found?;
    let mut path = vec![end];
    while d > 1 {
        let p = *parent.get(&(end, d)).expect("every node of depth > 1 has a parent");
        path.push(p);
        end = p;
        d -= 1;
    }
    if forward {
        path.reverse();
    }
    Some(path)
}

/// Area of the intersection of two simple polygons (shapely `a.intersection(b).area` up to rounding), by Green's
/// theorem over the boundary of the intersection: the parts of ∂A inside B, the parts of ∂B inside A, and shared
/// boundary pieces running the same way counted once.
pub(crate) fn intersection_area(a: &Polygon, b: &Polygon) -> f64 {
    if !a.aabb().intersects(b.aabb()) {
        return 0.0;
    }
    let origin = a.ring()[0];
    let ccw = |p: &Polygon| -> Vec<Point> {
        let mut r: Vec<Point> = p.ring().iter().map(|q| Point::new(q.x - origin.x, q.y - origin.y)).collect();
        if p.signed_area() < 0.0 {
            r.reverse();
        }
        r
    };
    let ra = ccw(a);
    let rb = ccw(b);
    let scale = ra.iter().chain(rb.iter()).fold(1.0_f64, |m, p| m.max(p.x.abs()).max(p.y.abs()));
    let eps = 1e-9 * scale;
    let pa = Polygon::new_unchecked(ra.clone());
    let pb = Polygon::new_unchecked(rb.clone());
    boundary_integral(&ra, &rb, &pb, eps, true) + boundary_integral(&rb, &ra, &pa, eps, false)
}

/// ½∮ x dy − y dx over the pieces of `ring`'s edges that lie inside `other` (`other_poly` is the same ring as a
/// polygon). Pieces on `other`'s boundary count only when `keep_shared` and they run in the same direction.
fn boundary_integral(ring: &[Point], other: &[Point], other_poly: &Polygon, eps: f64, keep_shared: bool) -> f64 {
    let n = ring.len();
    let m = other.len();
    let mut sum = 0.0;
    for i in 0..n {
        let p = ring[i];
        let q = ring[next_index(i, n)];
        let d = q - p;
        let len2 = d.norm_squared();
        if len2 == 0.0 {
            continue;
        }
        let len = len2.sqrt();
        let mut ts = vec![0.0, 1.0];
        for j in 0..m {
            let c = other[j];
            let e = other[next_index(j, m)];
            // Vertices of the other ring on this edge.
            let t = (c - p).dot(&d) / len2;
            if t > 0.0 && t < 1.0 && ((c - p).perp(&d) / len).abs() <= eps {
                ts.push(t);
            }
            // Proper crossings.
            let f = e - c;
            let denom = d.perp(&f);
            if denom != 0.0 {
                let t = (c - p).perp(&f) / denom;
                let u = (c - p).perp(&d) / denom;
                if t > 0.0 && t < 1.0 && (0.0..=1.0).contains(&u) {
                    ts.push(t);
                }
            }
        }
        ts.sort_by(f64::total_cmp);
        for w in ts.windows(2) {
            if (w[1] - w[0]) * len <= eps {
                continue;
            }
            let s0 = p + d * w[0];
            let s1 = p + d * w[1];
            let mid = p + d * (0.5 * (w[0] + w[1]));
            let shared = (0..m).find(|&j| {
                let c = other[j];
                let e = other[next_index(j, m)];
                crate::geometry::point_segment_distance(&mid, &c, &e) <= eps
            });
            let inside = match shared {
                Some(j) => keep_shared && (other[next_index(j, m)] - other[j]).dot(&d) > 0.0,
                None => other_poly.contains_point(&mid),
            };
            if inside {
                sum += 0.5 * (s0.x * s1.y - s1.x * s0.y);
            }
        }
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(pts: &[(f64, f64)]) -> Polygon {
        Polygon::new(pts.iter().map(|&(x, y)| Point::new(x, y)).collect()).expect("valid polygon")
    }

    #[test]
    fn intersection_area_cases() {
        let a = poly(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]);
        let b = poly(&[(1.0, 1.0), (3.0, 1.0), (3.0, 3.0), (1.0, 3.0)]);
        assert!((intersection_area(&a, &b) - 1.0).abs() < 1e-12);
        assert!((intersection_area(&a, &a) - 4.0).abs() < 1e-12);
        // Same square, clockwise and with a different start vertex.
        let a_cw = poly(&[(2.0, 2.0), (2.0, 0.0), (0.0, 0.0), (0.0, 2.0)]);
        assert!((intersection_area(&a, &a_cw) - 4.0).abs() < 1e-12);
        // Sharing an edge only.
        let c = poly(&[(2.0, 0.0), (4.0, 0.0), (4.0, 2.0), (2.0, 2.0)]);
        assert!(intersection_area(&a, &c).abs() < 1e-12);
        // Half overlap sharing two edges (same direction on the bottom edge).
        let h = poly(&[(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (0.0, 2.0)]);
        assert!((intersection_area(&a, &h) - 2.0).abs() < 1e-12);
        assert!((intersection_area(&h, &a) - 2.0).abs() < 1e-12);
        // Non-convex L against a square: L = [0,3]x[0,1] ∪ [0,1]x[0,3].
        let l = poly(&[(0.0, 0.0), (3.0, 0.0), (3.0, 1.0), (1.0, 1.0), (1.0, 3.0), (0.0, 3.0)]);
        let s = poly(&[(0.5, 0.5), (2.5, 0.5), (2.5, 2.5), (0.5, 2.5)]);
        // L ∩ S = [0.5,2.5]x[0.5,1] ∪ [0.5,1]x[1,2.5] = 1.0 + 0.75.
        assert!((intersection_area(&l, &s) - 1.75).abs() < 1e-12);
        assert!((intersection_area(&s, &l) - 1.75).abs() < 1e-12);
        // Disjoint.
        let far = poly(&[(10.0, 10.0), (11.0, 10.0), (11.0, 11.0)]);
        assert_eq!(intersection_area(&a, &far), 0.0);
        // Contained.
        let inner = poly(&[(0.5, 0.5), (1.5, 0.5), (1.5, 1.5), (0.5, 1.5)]);
        assert!((intersection_area(&a, &inner) - 1.0).abs() < 1e-12);
        assert!((intersection_area(&inner, &a) - 1.0).abs() < 1e-12);
    }

    use crate::map::{LaneInput, RoadblockInput};
    use crate::state::Pose2;
    use std::collections::VecDeque;

    /// A roadblock `[x0, x0 + 10] × [y0, y0 + 4]` holding one lane along +x (1 m vertex spacing) whose outgoing
    /// lanes are those of the roadblocks named in `next` (so the roadblock edges follow `next`'s order).
    fn block(id: &str, x0: f64, y0: f64, connector: bool, next: &[&str]) -> RoadblockInput {
        let rect = |x0: f64, y0: f64| {
            Polygon::new(vec![
                Point::new(x0, y0),
                Point::new(x0 + 10.0, y0),
                Point::new(x0 + 10.0, y0 + 4.0),
                Point::new(x0, y0 + 4.0),
            ])
            .expect("rectangle")
        };
        RoadblockInput {
            id: id.to_string(),
            connector,
            polygon: rect(x0, y0),
            lanes: vec![LaneInput {
                id: format!("{id}_l"),
                polygon: rect(x0, y0),
                centerline: (0..=10).map(|i| Point::new(x0 + i as f64, y0 + 2.0)).collect(),
                speed_limit_mps: None,
                outgoing: next.iter().map(|n| format!("{n}_l")).collect(),
            }],
        }
    }

    fn ego_at(x: f64, y: f64, heading: f64) -> EgoState {
        EgoState {
            rear_axle: Pose2::new(x, y, heading),
            vx_mps: 0.0,
            vy_mps: 0.0,
            ax_mps2: 0.0,
            ay_mps2: 0.0,
            time_us: 0,
        }
    }

    fn names(map: &Map, route: &[RoadblockIdx]) -> Vec<String> {
        route.iter().map(|&r| map.roadblocks[r].id.clone()).collect()
    }

    fn idx(map: &Map, ids: &[&str]) -> Vec<RoadblockIdx> {
        ids.iter().map(|i| map.roadblock_index(i).expect("known id")).collect()
    }

    /// A literal transcription of `BreadthFirstSearchRoadBlock.search` (queue with `None` level markers, no
    /// visited set, parents keyed by `(id, depth)`).
    fn bfs_literal(
        map: &Map,
        start: RoadblockIdx,
        targets: &[RoadblockIdx],
        max_depth: usize,
        forward: bool,
    ) -> Option<Vec<RoadblockIdx>> {
        let mut queue: VecDeque<Option<RoadblockIdx>> = VecDeque::from([Some(start), None]);
        let mut parent: HashMap<(RoadblockIdx, usize), Option<RoadblockIdx>> = HashMap::new();
        let mut depth = 1;
        parent.insert((start, 1), None);
        let mut found = None;
        while let Some(cur) = queue.pop_front() {
            if depth > max_depth {
                break;
            }
            let Some(cur) = cur else {
                depth += 1;
                queue.push_back(None);
                if queue.front() == Some(&None) {
                    break;
                }
                continue;
            };
            if targets.contains(&cur) && depth <= max_depth {
                found = Some((cur, depth));
                break;
            }
            let nb = if forward { &map.roadblocks[cur].outgoing } else { &map.roadblocks[cur].incoming };
            for &n in nb {
                queue.push_back(Some(n));
                parent.insert((n, depth + 1), Some(cur));
            }
        }
        let (mut end, mut d) = found?;
        let mut path = vec![end];
        while let Some(Some(p)) = parent.get(&(end, d)) {
            path.push(*p);
            end = *p;
            d -= 1;
        }
        if forward {
            path.reverse();
        }
        Some(path)
    }

    #[test]
    fn bfs_matches_literal_queue_on_random_graphs() {
        let mut seed: u64 = 0x2545_f491_4f6c_dd1d;
        let mut rnd = |n: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % n
        };
        let mut checked = 0;
        for _ in 0..400 {
            let n = 2 + rnd(6) as usize;
            let ids: Vec<String> = (0..n).map(|i| format!("b{i}")).collect();
            let mut blocks = Vec::new();
            for (i, id) in ids.iter().enumerate() {
                let k = rnd(4) as usize;
                let mut next: Vec<&str> = Vec::new();
                for _ in 0..k {
                    let t = ids[rnd(n as u64) as usize].as_str();
                    if !next.contains(&t) {
                        next.push(t);
                    }
                }
                blocks.push(block(id, 10.0 * i as f64, 0.0, false, &next));
            }
            let map = Map::build(blocks, vec![], vec![], vec![]).expect("map");
            for _ in 0..5 {
                let start = rnd(n as u64) as usize;
                let targets: Vec<usize> = (0..1 + rnd(2)).map(|_| rnd(n as u64) as usize).collect();
                let depth = 1 + rnd(7) as usize;
                for forward in [true, false] {
                    let a = bfs_roadblocks(&map, start, &targets, depth, forward);
                    let b = bfs_literal(&map, start, &targets, depth, forward);
                    assert_eq!(a, b, "start {start} targets {targets:?} depth {depth} forward {forward}");
                    checked += a.is_some() as usize;
                }
            }
        }
        assert!(checked > 500, "too few found paths exercised: {checked}");
    }

    #[test]
    fn bfs_parent_is_last_writer() {
        // s -> {x, y} -> g: both x and y reach g; the rebuilt path runs through y, the later one in queue order.
        let map = Map::build(
            vec![
                block("s", 0.0, 0.0, false, &["x", "y"]),
                block("x", 10.0, 0.0, false, &["g"]),
                block("y", 10.0, 10.0, false, &["g"]),
                block("g", 20.0, 0.0, false, &[]),
            ],
            vec![],
            vec![],
            vec![],
        )
        .expect("map");
        let [s, y, g] = [0, 2, 3];
        assert_eq!(bfs_roadblocks(&map, s, &[g], 30, true), Some(vec![s, y, g]));
        // Backward from g over incoming edges (x, y in map order): the last writer of s at depth 3 is y.
        assert_eq!(bfs_roadblocks(&map, g, &[s], 30, false), Some(vec![s, y, g]));
        assert_eq!(bfs_roadblocks(&map, s, &[g], 2, true), None);
        assert_eq!(bfs_roadblocks(&map, s, &[s], 1, true), Some(vec![s]));
    }

    fn chain_map(route: &[&str]) -> Map {
        // a -> b -> c -> d along +x; p is a parallel branch feeding c; q sits far away.
        Map::build(
            vec![
                block("a", 0.0, 0.0, false, &["b"]),
                block("b", 10.0, 0.0, false, &["c"]),
                block("c", 20.0, 0.0, false, &["d"]),
                block("d", 30.0, 0.0, false, &[]),
                block("p", 10.0, 20.0, false, &["c"]),
            ],
            vec![],
            vec![],
            route.iter().map(|s| s.to_string()).collect(),
        )
        .expect("map")
    }

    fn corrected(map: &Map, ego: &EgoState) -> Vec<String> {
        let route = load_route(map, &map.route_roadblock_ids).expect("route");
        names(map, &correct_route(map, ego, &route))
    }

    #[test]
    fn fix1_backward_search_prepends_path() {
        let map = chain_map(&["c", "d"]);
        assert_eq!(corrected(&map, &ego_at(5.0, 2.0, 0.0)), ["a", "b", "c", "d"]);
    }

    #[test]
    fn fix1_forward_search_replaces_prefix() {
        // p is not downstream of a, so the backward search from p fails; the forward search from a hits c.
        let map = chain_map(&["p", "c", "d"]);
        assert_eq!(corrected(&map, &ego_at(5.0, 2.0, 0.0)), ["a", "b", "c", "d"]);
    }

    #[test]
    fn fix2_inserts_missing_blocks_and_candidates_need_heading() {
        let map = chain_map(&["a", "c", "d"]);
        assert_eq!(corrected(&map, &ego_at(5.0, 2.0, 0.0)), ["a", "b", "c", "d"]);
        // Driving against the lane: no qualifying candidate, the nearest roadblock (a) is still the start.
        let (start, cands) =
            current_roadblock_candidates(&map, &ego_at(5.0, 2.0, 3.0), &idx(&map, &["a", "c", "d"])).expect("some");
        assert_eq!((start, cands), (0, vec![0]));
        // Off every polygon: nearest roadblock of the layer.
        let (start, _) = current_roadblock_candidates(&map, &ego_at(45.0, 2.0, 0.0), &[]).expect("some");
        assert_eq!(map.roadblocks[start].id, "d");
    }

    #[test]
    fn fix3_cuts_at_overlapping_connector() {
        let map = Map::build(
            vec![
                block("a", 0.0, 0.0, false, &["k1"]),
                block("k1", 10.0, 0.0, true, &["k2"]),
                block("k2", 15.0, 0.0, true, &["e"]),
                block("e", 25.0, 0.0, false, &[]),
            ],
            vec![],
            vec![],
            vec!["a".into(), "k1".into(), "k2".into(), "e".into()],
        )
        .expect("map");
        let route = load_route(&map, &map.route_roadblock_ids).expect("route");
        assert_eq!(names(&map, &remove_route_loops(&map, &route)), ["a", "k1"]);
        assert_eq!(load_route(&map, &["a".into(), "nope".into()]).unwrap_err(), UnknownRoadblock("nope".into()));
        assert_eq!(load_route(&map, &["a".into(), "e".into(), "a".into()]).expect("ok"), vec![0, 3]);
        assert_eq!(route_lanes(&map, &[3, 0, 3]).len(), 2);
    }
}
