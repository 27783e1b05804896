//! PDM-Closed's starting lane and discrete centerline (NV `pdm_planner/abstract_pdm_planner.py`
//! `_get_starting_lane`, `_get_intersecting_lanes`, `_get_discrete_centerline`, and
//! `utils/graph_search/dijkstra.py`).
//!
//! Quirks of the original kept here on purpose:
//!
//! * Dijkstra starts at distance 1 (not 0) and depth 1; the edge cost is the baseline length of the lane entered;
//!   the queue pops the minimum distance with ties to the lowest queue position; an expanded lane is never
//!   re-opened, and relaxing a frontier lane also rewrites its depth;
//! * the goal is any route lane whose roadblock is the *last* of `route[s .. s + 30]`, `s` being the first route
//!   index of the starting lane's roadblock (0 when it is not on the route);
//! * without a path to the goal, the expanded lane of maximum depth (ties: smallest distance, then earliest
//!   expansion) ends the path;
//! * the centerline concatenates whole discrete baselines, so the shared endpoint of consecutive lanes appears twice.

use foldhash::{HashMap, HashMapExt, HashSet, HashSetExt};

use crate::angle::normalize_angle;
use crate::geometry::{Point, Polygon, Quad};
use crate::map::{LaneRef, Map, RoadblockIdx};
use crate::route::nearest_vertex;
use crate::state::{EgoState, Pose2};
use crate::vehicle::VehicleParameters;

/// Depth of the roadblock window searched for the Dijkstra goal (`search_depth`).
pub const CENTERLINE_SEARCH_DEPTH: usize = 30;

/// nuPlan `EgoState.center`: the rear axle moved forward by `rear_axle_to_center` along the heading.
pub fn ego_center(ego: &EgoState, vehicle: &VehicleParameters) -> Pose2 {
    let r = ego.rear_axle;
    let d = vehicle.rear_axle_to_center();
    Pose2::new(r.x + d * r.heading.cos(), r.y + d * r.heading.sin(), r.heading)
}

/// nuPlan `ego_state.car_footprint.geometry`: the ego box polygon (corners FL, RL, RR, FR).
pub fn ego_footprint(ego: &EgoState, vehicle: &VehicleParameters) -> Polygon {
    let c = ego_center(ego, vehicle);
    Polygon::from_quad(&Quad::from_center(&Point::new(c.x, c.y), c.heading, vehicle.length(), vehicle.width))
}

/// `_get_starting_lane`.
///
/// * `vehicle` is the vehicle the ego state carries (it places `ego_state.center` and the car footprint).
/// * `route_lanes` is the route lane dict in order ([`crate::route::route_lanes`] of the corrected route).
/// * `drivable_lanes_at_rear_axle` are the lane / lane-connector entries of the drivable map whose polygon
///   intersects (covers) the rear-axle point, in the order the drivable-map query returns them.
///
/// 1. Of those that are on the route, the one whose baseline vertex nearest to the rear axle has the smallest
///    |wrapped heading error| (first on ties).
/// 2. Otherwise the first route lane (dict order) whose polygon strictly contains the ego **centre**; failing that,
///    the route lane whose polygon is nearest to the ego footprint (first strict minimum; a later containing lane
///    still wins).
///
/// `None` only when there is no route lane at all.
pub fn starting_lane(
    map: &Map,
    ego: &EgoState,
    vehicle: &VehicleParameters,
    route_lanes: &[LaneRef],
    drivable_lanes_at_rear_axle: &[LaneRef],
) -> Option<LaneRef> {
    let on_route: HashSet<LaneRef> = route_lanes.iter().copied().collect();
    let pose = ego.rear_axle;

    let mut best: Option<(LaneRef, f64)> = None;
    for &lr in drivable_lanes_at_rear_axle {
        if !on_route.contains(&lr) {
            continue;
        }
        let path = map.lane(lr).discrete_path();
        let (argmin, _) = nearest_vertex(path, pose.x, pose.y);
        let heading_error = normalize_angle(path[argmin].heading - pose.heading).abs();
        if best.is_none_or(|(_, e)| heading_error < e) {
            best = Some((lr, heading_error));
        }
    }
    if let Some((lr, _)) = best {
        return Some(lr);
    }

    let center = ego_center(ego, vehicle);
    let center = Point::new(center.x, center.y);
    let footprint = ego_footprint(ego, vehicle);
    let mut starting = None;
    let mut closest = f64::INFINITY;
    for &lr in route_lanes {
        let lane = map.lane(lr);
        if lane.polygon.contains_point(&center) {
            return Some(lr);
        }
        let d = lane.polygon.distance(&footprint);
        if d < closest {
            starting = Some(lr);
            closest = d;
        }
    }
    starting
}

/// The Dijkstra goal roadblock of `_get_discrete_centerline`: the last roadblock of `route[s .. s + 30]` with `s`
/// the first route index of `start`'s roadblock (0 when absent). `None` for an empty route.
pub fn target_roadblock(route: &[RoadblockIdx], start: LaneRef) -> Option<RoadblockIdx> {
    let s = route.iter().position(|&r| r == start.roadblock).unwrap_or(0);
    let window = &route[s..(s + CENTERLINE_SEARCH_DEPTH).min(route.len())];
    window.last().copied()
}

/// NAVSIM's `Dijkstra(start, route_lane_ids).search(target)`: the lane path from `start`, and whether the goal
/// roadblock was reached (else the shortest of the deepest expanded paths).
///
/// Only lanes in `candidates` are entered (`start` itself need not be one). A `None` target is never reached.
pub fn dijkstra_lanes(
    map: &Map,
    start: LaneRef,
    candidates: &[LaneRef],
    target: Option<RoadblockIdx>,
) -> (Vec<LaneRef>, bool) {
    let candidate_set: HashSet<LaneRef> = candidates.iter().copied().collect();
    let mut parent: HashMap<LaneRef, Option<LaneRef>> = HashMap::new();
    parent.insert(start, None);
    // The open list, in queue order: (lane, dist, depth).
    let mut queue: Vec<(LaneRef, f64, usize)> = vec![(start, 1.0, 1)];
    let mut expanded: Vec<(LaneRef, f64, usize)> = Vec::new();
    let mut expanded_set: HashSet<LaneRef> = HashSet::new();
    let mut end = start;
    let mut found = false;

    while !queue.is_empty() {
        // min((dist, idx)): smallest distance, ties to the lowest queue index.
        let mut idx = 0;
        for (i, e) in queue.iter().enumerate() {
            if e.1 < queue[idx].1 {
                idx = i;
            }
        }
        let (current, dist, depth) = queue.remove(idx);
        if target == Some(current.roadblock) {
            end = current;
            found = true;
            break;
        }
        expanded.push((current, dist, depth));
        expanded_set.insert(current);

        for &next in &map.lane(current).outgoing {
            if !candidate_set.contains(&next) {
                continue;
            }
            let alt = dist + map.lane(next).baseline().length();
            if let Some(pos) = queue.iter().position(|e| e.0 == next) {
                if alt < queue[pos].1 {
                    parent.insert(next, Some(current));
                    queue[pos].1 = alt;
                    queue[pos].2 = depth + 1;
                }
            } else if !expanded_set.contains(&next) {
                parent.insert(next, Some(current));
                queue.push((next, alt, depth + 1));
            }
        }
    }

    if !found {
        let max_depth = expanded.iter().map(|e| e.2).max().unwrap_or(1);
        let mut best: Option<(f64, LaneRef)> = None;
        for e in expanded.iter().filter(|e| e.2 == max_depth) {
            if best.is_none_or(|(d, _)| e.1 < d) {
                best = Some((e.1, e.0));
            }
        }
        if let Some((_, lr)) = best {
            end = lr;
        }
    }

    let mut path = vec![end];
    let mut cur = end;
    while let Some(Some(p)) = parent.get(&cur) {
        path.push(*p);
        cur = *p;
    }
    path.reverse();
    (path, found)
}

/// The lane path of `_get_discrete_centerline` (see [`target_roadblock`] and [`dijkstra_lanes`]).
pub fn centerline_lanes(map: &Map, route: &[RoadblockIdx], route_lanes: &[LaneRef], start: LaneRef) -> Vec<LaneRef> {
    dijkstra_lanes(map, start, route_lanes, target_roadblock(route, start)).0
}

/// `_get_discrete_centerline`: target roadblock, Dijkstra over the route lanes, then the lanes' discrete baselines
/// (nuPlan headings) concatenated in path order, shared endpoints duplicated.
pub fn discrete_centerline(map: &Map, route: &[RoadblockIdx], route_lanes: &[LaneRef], start: LaneRef) -> Vec<Pose2> {
    let mut out = Vec::new();
    for lr in centerline_lanes(map, route, route_lanes, start) {
        out.extend_from_slice(map.lane(lr).discrete_path());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Aabb;
    use crate::map::{Area, LaneInput, RoadblockInput};
    use crate::route::{correct_route, load_route, route_lanes};
    use serde_json::Value;
    use std::path::{Path, PathBuf};

    fn golden_dir() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/golden/navsim-v1.1"))
    }

    fn points(v: &Value) -> Vec<Point> {
        v.as_array()
            .expect("point list")
            .iter()
            .map(|p| Point::new(p[0].as_f64().expect("x"), p[1].as_f64().expect("y")))
            .collect()
    }

    fn area(v: &Value) -> Area {
        Area { id: v["id"].as_str().expect("id").to_string(), polygon: Polygon::new_unchecked(points(&v["polygon"])) }
    }

    /// The golden input's map (full or simple form), ego state and the vehicle the ego state carries.
    fn load_case(path: &Path) -> (Map, EgoState, VehicleParameters) {
        let text = std::fs::read_to_string(path).expect("read case");
        let v: Value = serde_json::from_str(&text).expect("parse case");
        let m = &v["map"];
        let map = if let Some(rbs) = m.get("roadblocks") {
            let roadblocks = rbs
                .as_array()
                .expect("roadblocks")
                .iter()
                .map(|rb| RoadblockInput {
                    id: rb["id"].as_str().expect("rb id").to_string(),
                    connector: rb["connector"].as_bool().unwrap_or(false),
                    polygon: Polygon::new_unchecked(points(&rb["polygon"])),
                    lanes: rb["lanes"]
                        .as_array()
                        .expect("lanes")
                        .iter()
                        .map(|l| LaneInput {
                            id: l["id"].as_str().expect("lane id").to_string(),
                            polygon: Polygon::new_unchecked(points(&l["polygon"])),
                            centerline: points(&l["centerline"]),
                            speed_limit_mps: l["speed_limit_mps"].as_f64(),
                            outgoing: l["outgoing"]
                                .as_array()
                                .map(|o| o.iter().map(|s| s.as_str().expect("id").to_string()).collect())
                                .unwrap_or_default(),
                        })
                        .collect(),
                })
                .collect();
            let list = |k: &str| -> Vec<Area> {
                m.get(k).and_then(|a| a.as_array()).map(|a| a.iter().map(area).collect()).unwrap_or_default()
            };
            let route = m["route_roadblock_ids"]
                .as_array()
                .expect("route")
                .iter()
                .map(|s| s.as_str().expect("id").to_string())
                .collect();
            Map::build(roadblocks, list("intersections"), list("carparks"), route).expect("map builds")
        } else {
            let mut roadblocks = Vec::new();
            let (mut intersections, mut carparks) = (Vec::new(), Vec::new());
            for a in m["drivable_areas"].as_array().expect("drivable_areas") {
                match a["type"].as_str().expect("type") {
                    "roadblock" => {
                        let polygon = Polygon::new_unchecked(points(&a["polygon"]));
                        roadblocks.push(RoadblockInput {
                            id: "route_rb".into(),
                            connector: false,
                            polygon: polygon.clone(),
                            lanes: vec![LaneInput {
                                id: "route_lane".into(),
                                polygon,
                                centerline: points(&m["route_centerline"]),
                                speed_limit_mps: m["speed_limit_mps"].as_f64(),
                                outgoing: vec![],
                            }],
                        })
                    }
                    "intersection" => intersections.push(area(a)),
                    "carpark" => carparks.push(area(a)),
                    t => panic!("unknown drivable area type {t}"),
                }
            }
            Map::build(roadblocks, intersections, carparks, vec!["route_rb".into()]).expect("map builds")
        };
        let e = &v["ego"];
        let f = |k: &str| e[k].as_f64().unwrap_or(0.0);
        let ego = EgoState {
            rear_axle: Pose2::new(f("x"), f("y"), f("heading")),
            vx_mps: f("vx"),
            vy_mps: f("vy"),
            ax_mps2: f("ax"),
            ay_mps2: f("ay"),
            time_us: e["time_us"].as_i64().unwrap_or(0),
        };
        // Both vehicle scopes put the custom vehicle into the EgoState.
        let vehicle = match v.get("vehicle") {
            Some(vv) if !vv.is_null() => {
                let g = |k: &str| vv[k].as_f64().expect("vehicle field");
                VehicleParameters {
                    width: g("width"),
                    front_length: g("front_length"),
                    rear_length: g("rear_length"),
                    wheel_base: g("wheel_base"),
                    cog_position_from_rear_axle: g("cog_position_from_rear_axle"),
                    height: g("height"),
                }
            }
            _ => VehicleParameters::PACIFICA,
        };
        (map, ego, vehicle)
    }

    /// Lanes of the 100 m drivable map (roadblock lanes, then connector lanes) whose polygon covers the rear axle.
    fn drivable_lanes_at_rear_axle(map: &Map, ego: &EgoState, vehicle: &VehicleParameters) -> Vec<LaneRef> {
        let c = ego_center(ego, vehicle);
        let square = Aabb::square(&Point::new(c.x, c.y), 100.0);
        let rear = Point::new(ego.rear_axle.x, ego.rear_axle.y);
        let mut out = Vec::new();
        for connector in [false, true] {
            for (ri, rb) in map.roadblocks.iter().enumerate() {
                if rb.connector != connector || !rb.polygon.intersects_aabb(&square) {
                    continue;
                }
                for (li, lane) in rb.lanes.iter().enumerate() {
                    if lane.polygon.covers_point(&rear) {
                        out.push(LaneRef { roadblock: ri, lane: li });
                    }
                }
            }
        }
        out
    }

    fn ids(v: &Value) -> Vec<String> {
        v.as_array().expect("id list").iter().map(|s| s.as_str().expect("id").to_string()).collect()
    }

    #[test]
    fn golden_route_and_centerline() {
        let dir = golden_dir();
        if !dir.is_dir() {
            if std::env::var("S2SIM_REQUIRE_SHARED").as_deref() == Ok("1") {
                panic!("golden corpus missing at {}", dir.display());
            }
            eprintln!("SKIPPED golden_route_and_centerline: golden corpus not found at {}", dir.display());
            return;
        }
        let mut cases: Vec<PathBuf> = std::fs::read_dir(&dir)
            .expect("read golden dir")
            .map(|e| e.expect("dir entry").path())
            .filter(|p| {
                let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                n.ends_with(".json") && !n.ends_with(".expected.json")
            })
            .collect();
        cases.sort();
        assert!(!cases.is_empty(), "no golden cases in {}", dir.display());
        let mut failures = Vec::new();
        for case in &cases {
            let name = case.file_stem().and_then(|n| n.to_str()).unwrap_or("?").to_string();
            let expected_path = case.with_extension("expected.json");
            let expected: Value =
                serde_json::from_str(&std::fs::read_to_string(&expected_path).expect("read expected")).expect("parse");
            let dump = &expected["dump"];
            let (map, ego, vehicle) = load_case(case);
            let route = load_route(&map, &map.route_roadblock_ids).expect("route loads");
            let corrected = correct_route(&map, &ego, &route);
            let got_rb: Vec<String> = corrected.iter().map(|&r| map.roadblocks[r].id.clone()).collect();
            let want_rb = ids(&dump["route_roadblock_ids_corrected"]);
            if got_rb != want_rb {
                failures.push(format!("{name}: corrected route {got_rb:?} != expected {want_rb:?}"));
                continue;
            }
            let lanes = route_lanes(&map, &corrected);
            let got_lanes: Vec<String> = lanes.iter().map(|&l| map.lane(l).id.clone()).collect();
            let want_lanes = ids(&dump["route_lane_ids"]);
            if got_lanes != want_lanes {
                failures.push(format!("{name}: route lanes {got_lanes:?} != expected {want_lanes:?}"));
                continue;
            }
            let at_rear = drivable_lanes_at_rear_axle(&map, &ego, &vehicle);
            let Some(start) = starting_lane(&map, &ego, &vehicle, &lanes, &at_rear) else {
                failures.push(format!("{name}: no starting lane"));
                continue;
            };
            let got = discrete_centerline(&map, &corrected, &lanes, start);
            let want = dump["centerline_discrete"].as_array().expect("centerline");
            if got.len() != want.len() {
                let path: Vec<&str> = centerline_lanes(&map, &corrected, &lanes, start)
                    .iter()
                    .map(|&l| map.lane(l).id.as_str())
                    .collect();
                failures.push(format!(
                    "{name}: centerline has {} points, expected {} (start {}, lanes {path:?})",
                    got.len(),
                    want.len(),
                    map.lane(start).id
                ));
                continue;
            }
            let mut worst = (0usize, 0.0f64);
            for (i, (g, w)) in got.iter().zip(want).enumerate() {
                let w: Vec<f64> = w.as_array().expect("row").iter().map(|x| x.as_f64().expect("num")).collect();
                let err = (g.x - w[0]).abs().max((g.y - w[1]).abs()).max((g.heading - w[2]).abs());
                if err.is_nan() || err > worst.1 {
                    worst = (i, err);
                }
            }
            if worst.1.is_nan() || worst.1 > 1e-9 {
                failures.push(format!("{name}: centerline point {} differs by {:e}", worst.0, worst.1));
            }
        }
        eprintln!("golden_route_and_centerline: {} cases, {} mismatches", cases.len(), failures.len());
        assert!(failures.is_empty(), "{} of {} cases mismatch:\n{}", failures.len(), cases.len(), failures.join("\n"));
    }

    /// One roadblock per lane; `len` sets the baseline length (cost of entering the lane).
    fn lane_map(spec: &[(&str, f64, &[&str])]) -> Map {
        let blocks = spec
            .iter()
            .enumerate()
            .map(|(i, (id, len, next))| {
                let y0 = 10.0 * i as f64;
                let poly = Polygon::new(vec![
                    Point::new(0.0, y0),
                    Point::new(*len, y0),
                    Point::new(*len, y0 + 4.0),
                    Point::new(0.0, y0 + 4.0),
                ])
                .expect("rect");
                RoadblockInput {
                    id: format!("rb_{id}"),
                    connector: false,
                    polygon: poly.clone(),
                    lanes: vec![LaneInput {
                        id: id.to_string(),
                        polygon: poly,
                        centerline: vec![Point::new(0.0, y0 + 2.0), Point::new(*len, y0 + 2.0)],
                        speed_limit_mps: None,
                        outgoing: next.iter().map(|n| n.to_string()).collect(),
                    }],
                }
            })
            .collect();
        Map::build(blocks, vec![], vec![], vec![]).expect("map")
    }

    fn lane_ids(map: &Map, path: &[LaneRef]) -> Vec<String> {
        path.iter().map(|&l| map.lane(l).id.clone()).collect()
    }

    #[test]
    fn dijkstra_ties_relaxation_and_deepest_fallback() {
        let map = lane_map(&[
            ("s", 5.0, &["x", "y"]),
            ("x", 10.0, &["g"]),
            ("y", 10.0, &["g"]),
            ("g", 3.0, &[]),
            ("z", 1.0, &["g"]),
        ]);
        let all: Vec<LaneRef> = map.lanes().map(|(r, _)| r).collect();
        let l = |id: &str| map.lane_ref(id).expect("lane");
        // x and y tie at 11: x pops first and parents g; y's equal cost does not relax.
        let (path, found) = dijkstra_lanes(&map, l("s"), &all, Some(l("g").roadblock));
        assert!(found);
        assert_eq!(lane_ids(&map, &path), ["s", "x", "g"]);
        // Lanes outside the candidate list are never entered: without x the path runs through y.
        let no_x: Vec<LaneRef> = all.iter().copied().filter(|&r| r != l("x")).collect();
        assert_eq!(lane_ids(&map, &dijkstra_lanes(&map, l("s"), &no_x, Some(l("g").roadblock)).0), ["s", "y", "g"]);
        // Unreachable target: the deepest expanded lane, smallest distance first.
        let (path, found) = dijkstra_lanes(&map, l("s"), &all, Some(l("z").roadblock));
        assert!(!found);
        assert_eq!(lane_ids(&map, &path), ["s", "x", "g"]);
        // Window: the target is the last of route[s..s + 30].
        let route: Vec<RoadblockIdx> = (0..40).collect();
        assert_eq!(target_roadblock(&route, LaneRef { roadblock: 5, lane: 0 }), Some(34));
        assert_eq!(target_roadblock(&route[..3], LaneRef { roadblock: 7, lane: 0 }), Some(2));
        assert_eq!(target_roadblock(&[], LaneRef { roadblock: 7, lane: 0 }), None);
        // The discrete centerline is the whole discrete baselines back to back (endpoints kept on both sides).
        let cl = discrete_centerline(&map, &[l("s").roadblock, l("x").roadblock, l("g").roadblock], &all, l("s"));
        let want: Vec<Pose2> = ["s", "x", "g"].iter().flat_map(|id| map.lane(l(id)).discrete_path().to_vec()).collect();
        assert_eq!(cl, want);
        assert_eq!(cl.len(), 6);
    }

    #[test]
    fn starting_lane_prefers_heading_then_containment_then_distance() {
        let map = lane_map(&[("a", 20.0, &[]), ("b", 20.0, &[])]);
        let (a, b) = (map.lane_ref("a").expect("a"), map.lane_ref("b").expect("b"));
        let v = VehicleParameters::PACIFICA;
        let ego = |x: f64, y: f64, h: f64| EgoState {
            rear_axle: Pose2::new(x, y, h),
            vx_mps: 0.0,
            vy_mps: 0.0,
            ax_mps2: 0.0,
            ay_mps2: 0.0,
            time_us: 0,
        };
        // Option 1: among on-route lanes at the rear axle, smallest heading error (b's baseline heads +x).
        assert_eq!(starting_lane(&map, &ego(5.0, 2.0, 0.1), &v, &[a, b], &[a, b]), Some(a));
        // Off-route lanes at the rear axle are ignored; containment of the centre decides.
        assert_eq!(starting_lane(&map, &ego(5.0, 12.0, 0.0), &v, &[a, b], &[]), Some(b));
        // Nothing contains the centre: nearest lane polygon to the footprint.
        assert_eq!(starting_lane(&map, &ego(5.0, 8.5, 0.0), &v, &[a, b], &[]), Some(b));
        assert_eq!(starting_lane(&map, &ego(5.0, 5.5, 0.0), &v, &[a, b], &[]), Some(a));
        assert_eq!(starting_lane(&map, &ego(5.0, 5.5, 0.0), &v, &[], &[]), None);
    }
}
