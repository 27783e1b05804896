//! A navsim metric cache as a native s2sim scene (`s2sim convert navsim-cache`), so `view`, `plan` and the
//! planners work on NAVSIM data.
//!
//! # Scheme
//!
//! What a cache holds is carried over: the ego state and its vehicle (scope `ego_state_only`: navsim's wiring), the
//! 51 observation frames (each box from its polygon: centre = the diagonals' midpoint, heading along the left side,
//! length and width from the sides; velocity = the track's first appearance, the only one a cache keeps; height
//! 1.5 m), the drivable polygons (roadblocks, intersections, car parks, lanes and lane connectors), and the cached
//! PDM-Closed trajectory as the EP reference (`poses` mode, its 40 states at 0.1 … 4.0 s in the ego frame).
//!
//! What a cache does not hold is made up, and changes what depends on it:
//! * the lane graph and lane baselines: each lane polygon goes into the roadblock polygon that holds its centroid
//!   (or a roadblock connector of its own); a lane's baseline is the piece of the cached centerline inside it when
//!   there is one (the route), else the polygon's longest vertex-to-vertex chord; successive route lanes are linked.
//!   The scorer never reads baselines (it uses the polygons and the centerline), but PDM-Closed and the route
//!   search do, so `--planner pdm-closed` on a converted scene is not navsim's PDM-Closed;
//! * traffic lights: none (navsim's scoring observation never holds them either);
//! * per-frame velocities and heights of the objects (see above).
//!
//! Scoring a converted scene against its `poses` reference gives navsim's numbers up to the reference's first state:
//! navsim samples the cached trajectory's own state 0 (the ego projected onto PDM-Closed's path), a `poses`
//! reference starts from the ego state itself.

use serde_json::{json, Value};
use sim::drivable_map::MapLayer;
use sim::geometry::Point;

use super::metric_cache::MetricCache;

/// A candidate to put in the converted scene: name, poses (ego frame), interval, float32.
pub struct SceneCandidate {
    pub name: String,
    pub poses: Vec<[f64; 3]>,
    pub interval_length_s: f64,
    pub float32: bool,
}

fn ring(points: &[Point]) -> Value {
    Value::Array(points.iter().map(|p| json!([p.x, p.y])).collect())
}

fn inside(ring: &[Point], p: &Point) -> bool {
    // Even-odd rule; boundary handling does not matter for the assignment of lanes to roadblocks.
    let mut c = false;
    let n = ring.len();
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            c = !c;
        }
    }
    c
}

fn centroid(ring: &[Point]) -> Point {
    let n = ring.len().max(1) as f64;
    Point::new(ring.iter().map(|p| p.x).sum::<f64>() / n, ring.iter().map(|p| p.y).sum::<f64>() / n)
}

fn longest_chord(ring: &[Point]) -> Vec<[f64; 2]> {
    let n = ring.len().min(512);
    let mut best = (0.0, 0, 1.min(n.saturating_sub(1)));
    for i in 0..n {
        for j in i + 1..n {
            let d = (ring[i] - ring[j]).norm();
            if d > best.0 {
                best = (d, i, j);
            }
        }
    }
    vec![[ring[best.1].x, ring[best.1].y], [ring[best.2].x, ring[best.2].y]]
}

use sim::angle::wrap_remainder as wrap;

/// The native scene (`s2sim-scenario/1`) of one cache, as JSON, checked by the native loader.
pub fn scene_json(token: &str, cache: &MetricCache, candidate: Option<&SceneCandidate>) -> Result<Vec<u8>, String> {
    let ego = &cache.ego;
    let entries = &cache.drivable_map.entries;
    let centerline: Vec<Point> = cache.centerline.iter().map(|p| Point::new(p.x, p.y)).collect();
    let route_set: std::collections::HashSet<&str> = cache.route_lane_ids.iter().map(|s| s.as_str()).collect();

    // Roadblocks (non-connector) from ROADBLOCK polygons; lanes assigned by centroid.
    let roadblock_idx: Vec<usize> = (0..entries.len()).filter(|&i| entries[i].layer == MapLayer::Roadblock).collect();
    let mut roadblocks: Vec<(String, bool, Vec<Point>, Vec<usize>)> = roadblock_idx
        .iter()
        .map(|&i| (entries[i].token.clone(), false, entries[i].polygon.ring().to_vec(), Vec::new()))
        .collect();
    let mut lane_parent: Vec<(usize, usize)> = Vec::new(); // (entry, roadblock)
    for (i, e) in entries.iter().enumerate() {
        if !e.layer.is_lane() {
            continue;
        }
        let c = centroid(e.polygon.ring());
        let parent =
            if e.layer == MapLayer::Lane { roadblocks.iter().position(|r| !r.1 && inside(&r.2, &c)) } else { None };
        let rb = match parent {
            Some(rb) => rb,
            None => {
                roadblocks.push((format!("{}__connector", e.token), true, e.polygon.ring().to_vec(), Vec::new()));
                roadblocks.len() - 1
            }
        };
        roadblocks[rb].3.push(i);
        lane_parent.push((i, rb));
    }
    // Baselines: the centerline's points inside the lane (in order) for route lanes, else the longest chord.
    let mut baselines: std::collections::HashMap<usize, Vec<[f64; 2]>> = std::collections::HashMap::new();
    let mut route_lanes: Vec<(usize, usize)> = Vec::new(); // (first centerline index, entry)
    for &(i, _) in &lane_parent {
        let e = &entries[i];
        let ring = e.polygon.ring();
        let idx: Vec<usize> = if route_set.contains(e.token.as_str()) {
            (0..centerline.len()).filter(|&k| inside(ring, &centerline[k])).collect()
        } else {
            Vec::new()
        };
        let mut pts: Vec<[f64; 2]> = idx.iter().map(|&k| [centerline[k].x, centerline[k].y]).collect();
        pts.dedup();
        if pts.len() >= 2 {
            route_lanes.push((idx[0], i));
            baselines.insert(i, pts);
        } else {
            baselines.insert(i, longest_chord(ring));
        }
    }
    route_lanes.sort();
    let mut outgoing: std::collections::HashMap<usize, Vec<String>> = std::collections::HashMap::new();
    for w in route_lanes.windows(2) {
        outgoing.entry(w[0].1).or_default().push(entries[w[1].1].token.clone());
    }
    let rb_of = |i: usize| lane_parent.iter().find(|(e, _)| *e == i).map(|(_, r)| *r);
    let mut route_roadblock_ids: Vec<String> = Vec::new();
    for &(_, i) in &route_lanes {
        if let Some(rb) = rb_of(i) {
            if route_roadblock_ids.last() != Some(&roadblocks[rb].0) {
                route_roadblock_ids.push(roadblocks[rb].0.clone());
            }
        }
    }
    // Roadblocks holding other route lanes (adjacent lanes, other connectors of the route) follow, so every lane of
    // `route_lane_ids` is on the route as in the cache (the oncoming-traffic and DDC checks read it).
    for &(i, rb) in &lane_parent {
        if route_set.contains(entries[i].token.as_str()) && !route_roadblock_ids.contains(&roadblocks[rb].0) {
            route_roadblock_ids.push(roadblocks[rb].0.clone());
        }
    }
    if route_roadblock_ids.is_empty() {
        return Err(
            "no route lane of the cache's route_lane_ids holds two centerline points: no route can be built".into()
        );
    }
    let roadblocks_json: Vec<Value> = roadblocks
        .iter()
        .filter(|r| !r.3.is_empty() || !r.1)
        .map(|(id, connector, ring_pts, lanes)| {
            json!({
                "id": id,
                "connector": connector,
                "polygon": ring(ring_pts),
                "lanes": lanes.iter().map(|&i| json!({
                    "id": entries[i].token,
                    "polygon": ring(entries[i].polygon.ring()),
                    "centerline": baselines[&i],
                    "speed_limit_mps": null,
                    "outgoing": outgoing.get(&i).cloned().unwrap_or_default(),
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let areas = |layer: MapLayer| -> Vec<Value> {
        entries
            .iter()
            .filter(|e| e.layer == layer)
            .map(|e| json!({"id": e.token, "polygon": ring(e.polygon.ring())}))
            .collect()
    };
    // Agents, 51 frames at 0.1 s.
    let frames: Vec<Value> = (0..cache.observation.num_frames().min(sim::NUM_OBSERVATION_FRAMES))
        .map(|t| {
            let boxes: Vec<Value> = cache
                .observation
                .frame(t)
                .filter_map(|b| {
                    let track = &cache.observation.tracks[b.track];
                    if track.token.contains("red_light") {
                        return None;
                    }
                    let c = b.quad.corners;
                    let center = Point::new((c[0].x + c[2].x) / 2.0, (c[0].y + c[2].y) / 2.0);
                    let (len, wid) = ((c[0] - c[1]).norm(), (c[1] - c[2]).norm());
                    let heading = wrap((c[0].y - c[1].y).atan2(c[0].x - c[1].x));
                    let mut o = json!({"id": &*track.token, "type": track.kind.as_str(), "x": center.x, "y": center.y,
                        "heading": heading, "length": len.max(1e-3), "width": wid.max(1e-3), "height": 1.5});
                    if track.kind.is_agent() {
                        o["vx"] = json!(track.first_velocity[0]);
                        o["vy"] = json!(track.first_velocity[1]);
                    }
                    Some(o)
                })
                .collect();
            json!({"time_s": t as f64 / 10.0, "boxes": boxes})
        })
        .collect();
    // The reference: the cached trajectory's states at 0.1 … 4.0 s, in the ego frame.
    let (s0, c0) = ego.rear_axle.heading.sin_cos();
    let to_ego = |x: f64, y: f64, h: f64| {
        let (dx, dy) = (x - ego.rear_axle.x, y - ego.rear_axle.y);
        [c0 * dx + s0 * dy, -s0 * dx + c0 * dy, wrap(h - ego.rear_axle.heading)]
    };
    let refs = reference_rows(cache);
    let ref_poses: Vec<[f64; 3]> = refs.iter().skip(1).map(|r| to_ego(r[0], r[1], r[2])).collect();
    let mut candidates = Vec::new();
    match candidate {
        Some(c) => candidates.push(
            json!({"name": c.name, "interval_length": c.interval_length_s, "poses": c.poses, "float32": c.float32}),
        ),
        None => {
            let poses: Vec<[f64; 3]> = ref_poses.iter().skip(4).step_by(5).copied().collect();
            candidates.push(json!({"name": "pdm_closed_cached", "interval_length": 0.5, "poses": poses}));
        }
    }
    let doc = json!({
        "schema": "s2sim-scenario/1",
        "token": token,
        "ego": {"x": ego.rear_axle.x, "y": ego.rear_axle.y, "heading": ego.rear_axle.heading,
                "vx": ego.vx_mps, "vy": ego.vy_mps, "ax": ego.ax_mps2, "ay": ego.ay_mps2, "time_us": ego.time_us},
        "vehicle": {"width": cache.ego_vehicle.width, "front_length": cache.ego_vehicle.front_length,
                    "rear_length": cache.ego_vehicle.rear_length, "wheel_base": cache.ego_vehicle.wheel_base,
                    "cog_position_from_rear_axle": cache.ego_vehicle.cog_position_from_rear_axle,
                    "height": cache.ego_vehicle.height},
        "vehicle_scope": "ego_state_only",
        "map": {"roadblocks": roadblocks_json, "intersections": areas(MapLayer::Intersection),
                "carparks": areas(MapLayer::CarparkArea), "route_roadblock_ids": route_roadblock_ids},
        "agents": {"frames": frames},
        "candidates": candidates,
        "reference": {"mode": "poses", "interval_length": 0.1, "poses": ref_poses},
    });
    let bytes = serde_json::to_vec_pretty(&doc).map_err(|e| format!("cannot serialise: {e}"))?;
    sim::format::parse_scenario(&bytes).map_err(|e| format!("the converted scene fails validation: {e}"))?;
    Ok(bytes)
}

/// The cached PDM-Closed trajectory at the 41 times `t0 + i·0.1 s` (x, y, heading per row).
pub fn reference_rows(cache: &MetricCache) -> Vec<[f64; 3]> {
    let rows = sim::interpolation::InterpolatedTrajectory::new(&cache.trajectory).sample_41(cache.ego.time_us);
    rows.iter().map(|r| [r[sim::state::idx::X], r[sim::state::idx::Y], r[sim::state::idx::HEADING]]).collect()
}
