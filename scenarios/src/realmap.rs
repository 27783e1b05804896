//! Shared pieces of the real-data converters ([`crate::av2`], [`crate::commonroad`]): polygons, centerlines, the
//! route from a recorded path, NAVSIM's driving command, the native scene they produce, and their errors.
//!
//! The recipe follows `../shared/golden/README.md` ("Real data: Argoverse 2" / "Real data: CommonRoad"); where this
//! module simplifies, it says so:
//!
//! * **Polygons** must be simple rings for the native format. A lane ring (left boundary + reversed right
//!   boundary) that is not simple (it happens on a few tight or badly digitised segments) is replaced by the
//!   convex hull of its vertices, and a warning says so.
//! * **Intersection polygons** are the convex hulls of the connected groups of lane-connector polygons (two
//!   connectors are connected when their polygons intersect). The golden recipe takes the exact union with holes
//!   filled; the hull contains that union and fills the same holes, so it can only make DAC (where intersection
//!   polygons are drivable) more lenient at concave corners, and TTC's "inside an intersection" test slightly wider.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use sim::format::{RawArea, RawLane, RawRoadblock};
use sim::geometry::{Point, Polygon};
use sim::scenario::DrivingCommand;

/// A 2-D point `[x, y]`.
pub type P = [f64; 2];

/// A converter failure: the file (or folder) and what is wrong with it.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct ConvertError {
    pub path: PathBuf,
    pub message: String,
}

impl ConvertError {
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        ConvertError { path: path.to_path_buf(), message: message.into() }
    }
}

/// One converted scene: its token, a timestamp for MCAP (ns, from the recording) and the native JSON.
#[derive(Clone, Debug)]
pub struct ConvertedScene {
    pub token: String,
    pub time_ns: u64,
    /// The scene as `s2sim-scenario/1` JSON (pretty-printed, deterministic).
    pub json: Vec<u8>,
}

/// A converted log or file: its id, the scenes in time order, the windows a data-quality filter left out, and
/// non-fatal notes.
#[derive(Clone, Debug)]
pub struct ConvertedLog {
    pub log_id: String,
    pub scenes: Vec<ConvertedScene>,
    /// Windows that were cut but not written, in the order they were cut (CommonRoad: recorded ego off the map).
    pub dropped: Vec<DroppedWindow>,
    pub warnings: Vec<String>,
}

/// A window a converter's data-quality filter left out: the token it would have had and why.
#[derive(Clone, Debug, PartialEq)]
pub struct DroppedWindow {
    pub token: String,
    pub reason: String,
}

/// The one candidate a converted scene carries: the logged future as `expert`, 8 poses at 0.5 s.
pub fn expert_candidates(poses: Vec<[f64; 3]>) -> Option<Vec<sim::format::RawTrajectory>> {
    Some(vec![sim::format::RawTrajectory { name: Some("expert".into()), interval_length: 0.5, poses, float32: false }])
}

/// Serialises a raw scene, then checks it against the native format's own validation so a converter can never
/// write a file `s2sim score` rejects.
pub fn finish_scene(raw: &sim::format::RawScenario, path: &Path) -> Result<Vec<u8>, ConvertError> {
    finish_scene_parsed(raw, path).map(|(json, _)| json)
}

/// [`finish_scene`], also returning the scene as `s2sim score` reads it.
pub fn finish_scene_parsed(
    raw: &sim::format::RawScenario,
    path: &Path,
) -> Result<(Vec<u8>, sim::scenario::Scenario), ConvertError> {
    let json =
        serde_json::to_vec_pretty(raw).map_err(|e| ConvertError::new(path, format!("cannot serialise scene: {e}")))?;
    let scenario = sim::format::parse_scenario(&json).map_err(|e| {
        ConvertError::new(path, format!("scene `{}` fails validation: {e}", raw.token.as_deref().unwrap_or("?")))
    })?;
    Ok((json, scenario))
}

// ---------------------------------------------------------------------------------------------------------------
// Geometry
// ---------------------------------------------------------------------------------------------------------------

pub fn polyline_length(p: &[P]) -> f64 {
    p.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// `n` points spaced evenly by arc length along `p` (first and last kept).
pub fn resample(p: &[P], n: usize) -> Vec<P> {
    let n = n.max(2);
    if p.len() < 2 {
        return vec![p.first().copied().unwrap_or([0.0, 0.0]); n];
    }
    let mut cum = vec![0.0];
    for w in p.windows(2) {
        cum.push(cum.last().unwrap() + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
    }
    let total = *cum.last().unwrap();
    let mut out = Vec::with_capacity(n);
    let mut seg = 0;
    for i in 0..n {
        let s = total * i as f64 / (n - 1) as f64;
        while seg + 2 < cum.len() && cum[seg + 1] < s {
            seg += 1;
        }
        let l = cum[seg + 1] - cum[seg];
        let t = if l > 0.0 { ((s - cum[seg]) / l).clamp(0.0, 1.0) } else { 0.0 };
        out.push([p[seg][0] + t * (p[seg + 1][0] - p[seg][0]), p[seg][1] + t * (p[seg + 1][1] - p[seg][1])]);
    }
    out
}

/// The lane centerline: both boundaries resampled to the same number of points (about `spacing_m` apart), then
/// averaged point by point.
pub fn centerline(left: &[P], right: &[P], spacing_m: f64) -> Vec<P> {
    let len = polyline_length(left).max(polyline_length(right));
    let n = ((len / spacing_m).round() as usize + 1).max(2);
    let l = resample(left, n);
    let r = resample(right, n);
    l.iter().zip(&r).map(|(a, b)| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]).collect()
}

/// Drops consecutive duplicate vertices and a closing vertex equal to the first.
pub fn clean_ring(ring: &[P]) -> Vec<P> {
    let mut out: Vec<P> = Vec::with_capacity(ring.len());
    for p in ring {
        if out.last() != Some(p) {
            out.push(*p);
        }
    }
    while out.len() > 1 && out.first() == out.last() {
        out.pop();
    }
    out
}

/// Andrew's monotone chain, counter-clockwise, no collinear points.
pub fn convex_hull(points: &[P]) -> Vec<P> {
    let mut pts: Vec<P> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: &P, a: &P, b: &P| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut lower: Vec<P> = Vec::new();
    for p in &pts {
        while lower.len() >= 2 && cross(&lower[lower.len() - 2], &lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(*p);
    }
    let mut upper: Vec<P> = Vec::new();
    for p in pts.iter().rev() {
        while upper.len() >= 2 && cross(&upper[upper.len() - 2], &upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(*p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

fn to_points(ring: &[P]) -> Vec<Point> {
    ring.iter().map(|p| Point::new(p[0], p[1])).collect()
}

/// A simple polygon ring for `ring`: itself when valid, else its convex hull (`None` when even that is
/// degenerate). The flag says whether the hull was used.
pub fn simple_ring(ring: &[P]) -> Option<(Vec<P>, bool)> {
    let r = clean_ring(ring);
    if Polygon::new(to_points(&r)).is_ok() {
        return Some((r, false));
    }
    let h = convex_hull(&r);
    if Polygon::new(to_points(&h)).is_ok() {
        Some((h, true))
    } else {
        None
    }
}

pub fn polygon_of(ring: &[P]) -> Polygon {
    Polygon::new_unchecked(to_points(ring))
}

/// Heading of a polyline at its point nearest to `p`, with the lateral distance.
pub fn heading_at(line: &[P], p: &P) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None;
    for w in line.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let l2 = dx * dx + dy * dy;
        if l2 <= 0.0 {
            continue;
        }
        let t = (((p[0] - w[0][0]) * dx + (p[1] - w[0][1]) * dy) / l2).clamp(0.0, 1.0);
        let d = (p[0] - w[0][0] - t * dx).hypot(p[1] - w[0][1] - t * dy);
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((dy.atan2(dx), d));
        }
    }
    best
}

/// Arc length of the projection of `p` on `line`, with the pose (point, heading) there.
pub fn project(line: &[P], p: &P) -> Option<(f64, P, f64)> {
    let mut best: Option<(f64, f64, P, f64)> = None; // (dist, s, foot, heading)
    let mut s0 = 0.0;
    for w in line.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let l2 = dx * dx + dy * dy;
        let l = l2.sqrt();
        if l2 > 0.0 {
            let t = (((p[0] - w[0][0]) * dx + (p[1] - w[0][1]) * dy) / l2).clamp(0.0, 1.0);
            let foot = [w[0][0] + t * dx, w[0][1] + t * dy];
            let d = (p[0] - foot[0]).hypot(p[1] - foot[1]);
            if best.is_none_or(|b| d < b.0) {
                best = Some((d, s0 + t * l, foot, dy.atan2(dx)));
            }
        }
        s0 += l;
    }
    best.map(|(_, s, f, h)| (s, f, h))
}

/// The point at arc length `s` (clamped) on `line`.
pub fn point_at(line: &[P], s: f64) -> P {
    let mut acc = 0.0;
    for w in line.windows(2) {
        let l = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if acc + l >= s && l > 0.0 {
            let t = ((s - acc) / l).clamp(0.0, 1.0);
            return [w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])];
        }
        acc += l;
    }
    *line.last().unwrap_or(&[0.0, 0.0])
}

pub use sim::angle::wrap_floored as wrap;

/// `pose` (world) expressed in the frame of `origin` (world), heading wrapped: NAVSIM's human trajectory.
pub fn relative_pose(origin: &[f64; 3], pose: &[f64; 3]) -> [f64; 3] {
    let (x, y) = sim::frame::xy_in_ego(&sim::Pose2::new(origin[0], origin[1], origin[2]), pose[0], pose[1]);
    [x, y, wrap(pose[2] - origin[2])]
}

// ---------------------------------------------------------------------------------------------------------------
// The local map as the converters build it
// ---------------------------------------------------------------------------------------------------------------

/// A lane (or lane connector) of a converted map, with the roadblock holding it.
#[derive(Clone, Debug)]
pub struct MapLane {
    pub id: String,
    pub roadblock: String,
    pub connector: bool,
    pub polygon: Vec<P>,
    pub centerline: Vec<P>,
    pub successors: Vec<String>,
    pub speed_limit_mps: Option<f64>,
}

/// The lanes of a converted map, in output order, with lookups.
pub struct LaneGraph {
    pub lanes: Vec<MapLane>,
    polygons: Vec<Polygon>,
    by_id: BTreeMap<String, usize>,
}

/// Heading tolerance for "the ego drives along this lane".
pub const ROUTE_HEADING_TOL_RAD: f64 = 50.0 * std::f64::consts::PI / 180.0;
/// How much lane the route must hold ahead of the ego.
pub const ROUTE_AHEAD_M: f64 = 100.0;

impl LaneGraph {
    pub fn new(lanes: Vec<MapLane>) -> LaneGraph {
        let polygons = lanes.iter().map(|l| polygon_of(&l.polygon)).collect();
        let by_id = lanes.iter().enumerate().map(|(i, l)| (l.id.clone(), i)).collect();
        LaneGraph { lanes, polygons, by_id }
    }

    pub fn index(&self, id: &str) -> Option<usize> {
        self.by_id.get(id).copied()
    }

    fn successors(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.lanes[i].successors.iter().filter_map(|s| self.index(s))
    }

    /// Lanes containing `p` whose direction is within the tolerance of `heading`, best aligned first.
    pub fn lanes_at(&self, pose: &[f64; 3]) -> Vec<usize> {
        let p = [pose[0], pose[1]];
        let pt = Point::new(p[0], p[1]);
        let mut found: Vec<(f64, usize)> = Vec::new();
        for (i, poly) in self.polygons.iter().enumerate() {
            if !poly.aabb().contains_point(&pt) || !poly.covers_point(&pt) {
                continue;
            }
            if let Some((h, _)) = heading_at(&self.lanes[i].centerline, &p) {
                let d = wrap(h - pose[2]).abs();
                if d <= ROUTE_HEADING_TOL_RAD {
                    found.push((d, i));
                }
            }
        }
        found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        found.into_iter().map(|(_, i)| i).collect()
    }

    /// The lane nearest to `pose` (centerline distance) among those within the heading tolerance.
    fn nearest_aligned(&self, pose: &[f64; 3]) -> Option<usize> {
        let p = [pose[0], pose[1]];
        let mut best: Option<(f64, usize)> = None;
        for (i, l) in self.lanes.iter().enumerate() {
            if let Some((h, d)) = heading_at(&l.centerline, &p) {
                if wrap(h - pose[2]).abs() <= ROUTE_HEADING_TOL_RAD && best.is_none_or(|b| d < b.0) {
                    best = Some((d, i));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// The route: lanes containing the recorded poses (heading within 50°), in order, then extended by the
    /// straightest successors until [`ROUTE_AHEAD_M`] of lane lies ahead of `poses[0]`. When the first pose is on
    /// no lane, the nearest aligned lane starts the route. Empty only when no lane is aligned with the ego at all.
    pub fn route(&self, poses: &[[f64; 3]]) -> Vec<usize> {
        let mut route: Vec<usize> = Vec::new();
        let mut seen = HashSet::new();
        for (k, pose) in poses.iter().enumerate() {
            let cands = self.lanes_at(pose);
            let pick = match route.last() {
                Some(&cur) if cands.contains(&cur) => None,
                Some(&cur) => {
                    let succ: Vec<usize> = self.successors(cur).collect();
                    cands.iter().copied().find(|c| succ.contains(c)).or(cands.first().copied())
                }
                None if k == 0 && cands.is_empty() => self.nearest_aligned(pose),
                None => cands.first().copied(),
            };
            if let Some(c) = pick {
                if seen.insert(c) {
                    route.push(c);
                }
            }
        }
        let Some(&first) = route.first() else { return route };
        let p0 = [poses[0][0], poses[0][1]];
        let first_line = &self.lanes[first].centerline;
        let s0 = project(first_line, &p0).map(|x| x.0).unwrap_or(0.0);
        let mut ahead = polyline_length(first_line) - s0
            + route[1..].iter().map(|&i| polyline_length(&self.lanes[i].centerline)).sum::<f64>();
        while ahead < ROUTE_AHEAD_M {
            let last = *route.last().unwrap();
            let line = &self.lanes[last].centerline;
            let n = line.len();
            let end_h = (line[n - 1][1] - line[n - 2][1]).atan2(line[n - 1][0] - line[n - 2][0]);
            let next = self
                .successors(last)
                .filter(|s| !seen.contains(s))
                .map(|s| {
                    let l = &self.lanes[s].centerline;
                    let h = (l[1][1] - l[0][1]).atan2(l[1][0] - l[0][0]);
                    (wrap(h - end_h).abs(), s)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            match next {
                Some((_, s)) => {
                    seen.insert(s);
                    route.push(s);
                    ahead += polyline_length(&self.lanes[s].centerline);
                }
                None => break,
            }
        }
        route
    }

    /// Roadblock ids of a lane route, consecutive repeats (and any later repeat) removed.
    pub fn route_roadblocks(&self, route: &[usize]) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for &i in route {
            let rb = &self.lanes[i].roadblock;
            if !out.contains(rb) {
                out.push(rb.clone());
            }
        }
        out
    }

    /// NAVSIM's driving command: on the route centerline, the point 20 m ahead of the ego's projection, in the
    /// frame of the centerline pose at that projection; lateral ≥ +2 m → left, ≤ −2 m → right, else straight;
    /// unknown without a route.
    pub fn driving_command(&self, route: &[usize], ego: &[f64; 3]) -> DrivingCommand {
        let mut line: Vec<P> = Vec::new();
        for &i in route {
            for p in &self.lanes[i].centerline {
                if line.last() != Some(p) {
                    line.push(*p);
                }
            }
        }
        if line.len() < 2 {
            return DrivingCommand::Unknown;
        }
        let Some((s, foot, h)) = project(&line, &[ego[0], ego[1]]) else { return DrivingCommand::Unknown };
        let target = point_at(&line, s + 20.0);
        let lateral = -h.sin() * (target[0] - foot[0]) + h.cos() * (target[1] - foot[1]);
        if lateral >= 2.0 {
            DrivingCommand::Left
        } else if lateral <= -2.0 {
            DrivingCommand::Right
        } else {
            DrivingCommand::Straight
        }
    }
}

/// Intersection polygons from lane-connector rings: connected groups (polygons intersecting), each replaced by its
/// convex hull (see the module docs). Deterministic: groups in order of their first member.
pub fn intersection_areas(connector_rings: &[Vec<P>]) -> Vec<RawArea> {
    let polys: Vec<Polygon> = connector_rings.iter().map(|r| polygon_of(r)).collect();
    let n = polys.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        let mut j = i;
        while p[j] != r {
            let nx = p[j];
            p[j] = r;
            j = nx;
        }
        r
    }
    for i in 0..n {
        for j in i + 1..n {
            if polys[i].aabb().intersects(polys[j].aabb()) && polys[i].intersects(&polys[j]) {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<P>> = BTreeMap::new();
    for i in 0..n {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().extend(connector_rings[i].iter().copied());
    }
    groups
        .into_values()
        .map(|pts| convex_hull(&pts))
        .filter(|h| Polygon::new(to_points(h)).is_ok())
        .enumerate()
        .map(|(i, polygon)| RawArea { id: format!("isec{i}"), polygon })
        .collect()
}

/// Roadblocks in output order from lanes grouped by `MapLane::roadblock` (first appearance order); `polygons`
/// gives each roadblock's ring (by id), defaulting to the single lane's polygon.
pub fn raw_roadblocks(
    lanes: &[MapLane],
    polygons: &BTreeMap<String, Vec<P>>,
    keep: &HashSet<String>,
) -> Vec<RawRoadblock> {
    let mut order: Vec<String> = Vec::new();
    let mut by_rb: BTreeMap<String, Vec<&MapLane>> = BTreeMap::new();
    for l in lanes {
        if !by_rb.contains_key(&l.roadblock) {
            order.push(l.roadblock.clone());
        }
        by_rb.entry(l.roadblock.clone()).or_default().push(l);
    }
    order
        .into_iter()
        .map(|rb| {
            let ls = &by_rb[&rb];
            RawRoadblock {
                polygon: polygons.get(&rb).cloned().unwrap_or_else(|| ls[0].polygon.clone()),
                connector: ls[0].connector,
                lanes: ls
                    .iter()
                    .map(|l| RawLane {
                        id: l.id.clone(),
                        polygon: l.polygon.clone(),
                        centerline: l.centerline.clone(),
                        speed_limit_mps: l.speed_limit_mps,
                        outgoing: l.successors.iter().filter(|s| keep.contains(*s)).cloned().collect(),
                    })
                    .collect(),
                id: rb,
            }
        })
        .collect()
}

/// A least-squares quadratic fit `v(t) = a + b t + c t²`; returns `(a, b, 2c)` (value, rate, second derivative at
/// t = 0). Falls back to a line (or a constant) when there are too few samples.
pub fn quadratic_fit(ts: &[f64], vs: &[f64]) -> (f64, f64, f64) {
    let n = ts.len();
    if n == 0 {
        return (0.0, 0.0, 0.0);
    }
    if n < 3 {
        if n == 2 && ts[1] != ts[0] {
            let b = (vs[1] - vs[0]) / (ts[1] - ts[0]);
            return (vs[0] - b * ts[0], b, 0.0);
        }
        return (vs[0], 0.0, 0.0);
    }
    // Normal equations of [1 t t²].
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for (&t, &v) in ts.iter().zip(vs) {
        let row = [1.0, t, t * t];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            r[i] += row[i] * v;
        }
    }
    // Gaussian elimination with partial pivoting.
    let mut a = [[0.0f64; 4]; 3];
    for i in 0..3 {
        a[i][..3].copy_from_slice(&m[i]);
        a[i][3] = r[i];
    }
    for col in 0..3 {
        let piv = (col..3).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs())).unwrap();
        a.swap(col, piv);
        if a[col][col].abs() < 1e-300 {
            return (vs[0], 0.0, 0.0);
        }
        for row in 0..3 {
            if row != col {
                let f = a[row][col] / a[col][col];
                for k in col..4 {
                    a[row][k] -= f * a[col][k];
                }
            }
        }
    }
    let x: Vec<f64> = (0..3).map(|i| a[i][3] / a[i][i]).collect();
    (x[0], x[1], 2.0 * x[2])
}

/// Central differences of samples `(t, x, y)` (one-sided at the ends, zero for a single sample).
pub fn central_velocities(samples: &[(f64, f64, f64)]) -> Vec<(f64, f64)> {
    let n = samples.len();
    (0..n)
        .map(|i| {
            if n < 2 {
                return (0.0, 0.0);
            }
            let (a, b) = if i == 0 {
                (0, 1)
            } else if i == n - 1 {
                (n - 2, n - 1)
            } else {
                (i - 1, i + 1)
            };
            let dt = samples[b].0 - samples[a].0;
            if dt <= 0.0 {
                (0.0, 0.0)
            } else {
                ((samples[b].1 - samples[a].1) / dt, (samples[b].2 - samples[a].2) / dt)
            }
        })
        .collect()
}

/// `t` seconds as the golden corpus's token suffix: 1.6 → `t01p6`.
pub fn time_tag(t_s: f64) -> String {
    let tenths = (t_s * 10.0).round().max(0.0) as u64;
    format!("t{:02}p{}", tenths / 10, tenths % 10)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centerline_is_the_mean_of_resampled_boundaries() {
        let left = [[0.0, 2.0], [10.0, 2.0]];
        let right = [[0.0, -2.0], [4.0, -2.0], [10.0, -2.0]];
        let c = centerline(&left, &right, 2.0);
        assert_eq!(c.len(), 6);
        for (i, p) in c.iter().enumerate() {
            assert!((p[0] - 2.0 * i as f64).abs() < 1e-12 && p[1].abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn quadratic_fit_recovers_a_parabola() {
        let ts: Vec<f64> = (-6..=6).map(|k| k as f64 * 0.05).collect();
        let vs: Vec<f64> = ts.iter().map(|t| 3.0 + 2.0 * t + 0.75 * t * t).collect();
        let (a, b, c2) = quadratic_fit(&ts, &vs);
        assert!((a - 3.0).abs() < 1e-9 && (b - 2.0).abs() < 1e-9 && (c2 - 1.5).abs() < 1e-9);
    }

    #[test]
    fn hull_replaces_a_bow_tie() {
        let (r, hull) = simple_ring(&[[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]]).unwrap();
        assert!(hull);
        assert_eq!(r.len(), 4);
        let (r, hull) = simple_ring(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [0.0, 0.0]]).unwrap();
        assert!(!hull);
        assert_eq!(r.len(), 4);
    }

    fn straight(id: &str, x0: f64, succ: &[&str]) -> MapLane {
        MapLane {
            id: id.into(),
            roadblock: format!("rb_{id}"),
            connector: false,
            polygon: vec![[x0, -2.0], [x0 + 50.0, -2.0], [x0 + 50.0, 2.0], [x0, 2.0]],
            centerline: vec![[x0, 0.0], [x0 + 50.0, 0.0]],
            successors: succ.iter().map(|s| s.to_string()).collect(),
            speed_limit_mps: None,
        }
    }

    #[test]
    fn route_follows_the_path_then_extends_and_command_is_straight() {
        let mut lanes = vec![straight("a", 0.0, &["b"]), straight("b", 50.0, &["c"]), straight("c", 100.0, &["d"])];
        lanes.push(straight("d", 150.0, &[]));
        // A left turn off b that must not be chosen (less straight).
        let mut turn = straight("t", 100.0, &[]);
        turn.centerline = vec![[100.0, 0.0], [110.0, 20.0]];
        lanes[1].successors.push("t".into());
        lanes.push(turn);
        let g = LaneGraph::new(lanes);
        let poses: Vec<[f64; 3]> = (0..10).map(|k| [10.0 + 5.0 * k as f64, 0.5, 0.0]).collect();
        let r = g.route(&poses);
        let ids: Vec<&str> = r.iter().map(|&i| g.lanes[i].id.as_str()).collect();
        // Stops once ≥ 100 m of lane lie ahead (40 + 50 + 50 m), not at the end of the graph.
        assert_eq!(ids, ["a", "b", "c"]);
        assert_eq!(g.driving_command(&r, &poses[0]), DrivingCommand::Straight);
        // Driving the wrong way: nothing aligned.
        assert!(g.route(&[[10.0, 0.0, std::f64::consts::PI]]).is_empty());
    }

    #[test]
    fn connected_connectors_become_one_hull() {
        let a = vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]];
        let b = vec![[3.0, 3.0], [8.0, 3.0], [8.0, 8.0], [3.0, 8.0]];
        let c = vec![[20.0, 0.0], [24.0, 0.0], [24.0, 4.0]];
        let areas = intersection_areas(&[a, b, c]);
        assert_eq!(areas.len(), 2);
        assert_eq!(areas[0].id, "isec0");
        assert_eq!(areas[0].polygon.len(), 6);
    }

    #[test]
    fn tags() {
        assert_eq!(time_tag(1.6), "t01p6");
        assert_eq!(time_tag(10.4), "t10p4");
        let r = relative_pose(&[1.0, 1.0, std::f64::consts::FRAC_PI_2], &[1.0, 3.0, 0.0]);
        assert!((r[0] - 2.0).abs() < 1e-12 && r[1].abs() < 1e-12);
    }
}
