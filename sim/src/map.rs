//! The local map of a scene: roadblocks (and roadblock connectors) holding lanes (and lane connectors),
//! intersections, car parks and the route, as nuPlan's map API exposes them to NAVSIM.
//!
//! Object order is input order everywhere (lanes within a roadblock, objects within a layer); graph edges are
//! derived from lane `outgoing` lists: roadblock A → B when some lane of A has an outgoing lane in B.

use foldhash::{HashMap, HashMapExt};
use std::sync::OnceLock;

use crate::geometry::{Point, Polygon, Polyline};
use crate::state::Pose2;

/// Index of a roadblock (or roadblock connector) in [`Map::roadblocks`].
pub type RoadblockIdx = usize;

/// A lane's position: (roadblock index, lane index inside it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct LaneRef {
    pub roadblock: RoadblockIdx,
    pub lane: usize,
}

/// A lane (in a roadblock) or a lane connector (in a roadblock connector).
#[derive(Clone)]
pub struct Lane {
    pub id: String,
    pub polygon: Polygon,
    /// The baseline's vertices in the driving direction (at least two, of positive length: checked when the map
    /// is built).
    baseline_points: Vec<Point>,
    /// [`Lane::baseline`], built on first use: a scored scene whose preparation is known (the prepared-scene cache)
    /// needs no lane's, a searched one only those near the ego and on the route.
    baseline: OnceLock<Polyline>,
    /// [`Lane::discrete_path`], computed on first use: only the lanes near the ego and on the route need it, and
    /// it follows from the baseline alone.
    discrete_path: OnceLock<Vec<Pose2>>,
    pub speed_limit_mps: Option<f64>,
    pub outgoing: Vec<LaneRef>,
    pub incoming: Vec<LaneRef>,
}

impl Lane {
    /// Baseline vertices with nuPlan's headings: each towards its successor, the last repeats the previous
    /// ([`discrete_path_of`]).
    pub fn discrete_path(&self) -> &[Pose2] {
        self.discrete_path.get_or_init(|| discrete_path_of(&self.baseline_points))
    }

    /// The baseline in the driving direction (its arc lengths and chunk bounds made on first use).
    pub fn baseline(&self) -> &Polyline {
        self.baseline.get_or_init(|| Polyline::new(self.baseline_points.clone()))
    }

    /// The baseline's vertices (without building the polyline).
    pub fn baseline_points(&self) -> &[Point] {
        &self.baseline_points
    }
}

/// Every field but the discrete path's cache (it follows from the baseline); the baseline as its polyline.
impl std::fmt::Debug for Lane {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lane")
            .field("id", &self.id)
            .field("polygon", &self.polygon)
            .field("baseline", self.baseline())
            .field("speed_limit_mps", &self.speed_limit_mps)
            .field("outgoing", &self.outgoing)
            .field("incoming", &self.incoming)
            .finish()
    }
}

/// A nuPlan ROADBLOCK (`connector == false`) or ROADBLOCK_CONNECTOR.
#[derive(Clone, Debug)]
pub struct Roadblock {
    pub id: String,
    pub connector: bool,
    pub polygon: Polygon,
    pub lanes: Vec<Lane>,
    pub outgoing: Vec<RoadblockIdx>,
    pub incoming: Vec<RoadblockIdx>,
}

/// An intersection or car-park polygon.
#[derive(Clone, Debug)]
pub struct Area {
    pub id: String,
    pub polygon: Polygon,
}

/// The local map with its lookup indices.
#[derive(Clone, Debug)]
pub struct Map {
    pub roadblocks: Vec<Roadblock>,
    pub intersections: Vec<Area>,
    pub carparks: Vec<Area>,
    /// The route as given (before NAVSIM's correction).
    pub route_roadblock_ids: Vec<String>,
    /// The first route id that names no roadblock, found when the map is built.
    first_unknown_route_id: Option<usize>,
    /// Lookups by id ([`Map::roadblock_index`], [`Map::lane_ref`]), built on first use: a scene scored from the
    /// prepared-scene cache looks nothing up by id.
    roadblock_by_id: OnceLock<HashMap<String, RoadblockIdx>>,
    lane_by_id: OnceLock<HashMap<String, LaneRef>>,
}

/// Input for one lane before the graph is linked.
#[derive(Clone, Debug)]
pub struct LaneInput {
    pub id: String,
    pub polygon: Polygon,
    pub centerline: Vec<Point>,
    pub speed_limit_mps: Option<f64>,
    pub outgoing: Vec<String>,
}

/// Input for one roadblock before the graph is linked.
#[derive(Clone, Debug)]
pub struct RoadblockInput {
    pub id: String,
    pub connector: bool,
    pub polygon: Polygon,
    pub lanes: Vec<LaneInput>,
}

/// Why a map cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MapError {
    #[error("{field}: duplicate id `{id}`")]
    DuplicateId { field: String, id: String },
    #[error("{field}: unknown lane id `{id}`")]
    UnknownLane { field: String, id: String },
    #[error("{field}: centerline needs at least 2 points of positive total length")]
    DegenerateCenterline { field: String },
}

/// nuPlan `compute_linestring_heading`: heading of each vertex towards its successor; the last vertex repeats the
/// heading of the one before it.
pub fn discrete_path_of(points: &[Point]) -> Vec<Pose2> {
    let n = points.len();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let h = if n < 2 {
            0.0
        } else if i + 1 < n {
            (points[i + 1].y - points[i].y).atan2(points[i + 1].x - points[i].x)
        } else {
            (points[n - 1].y - points[n - 2].y).atan2(points[n - 1].x - points[n - 2].x)
        };
        out.push(Pose2::new(points[i].x, points[i].y, h));
    }
    out
}

impl Map {
    /// Links the lane graph and builds the indices. Field names in errors start with `map.`.
    pub fn build(
        roadblocks: Vec<RoadblockInput>,
        intersections: Vec<Area>,
        carparks: Vec<Area>,
        route_roadblock_ids: Vec<String>,
    ) -> Result<Map, MapError> {
        let lanes: usize = roadblocks.iter().map(|rb| rb.lanes.len()).sum();
        // Every id once, borrowed from the inputs (the maps kept for lookups by id are built on first use).
        enum Named {
            Roadblock,
            Lane(LaneRef),
            Area,
        }
        let mut ids: HashMap<&str, Named> =
            HashMap::with_capacity(roadblocks.len() + lanes + intersections.len() + carparks.len());
        for (ri, rb) in roadblocks.iter().enumerate() {
            if ids.insert(rb.id.as_str(), Named::Roadblock).is_some() {
                return Err(MapError::DuplicateId { field: format!("map.roadblocks[{ri}].id"), id: rb.id.clone() });
            }
            for (li, lane) in rb.lanes.iter().enumerate() {
                if ids.insert(lane.id.as_str(), Named::Lane(LaneRef { roadblock: ri, lane: li })).is_some() {
                    return Err(MapError::DuplicateId {
                        field: format!("map.roadblocks[{ri}].lanes[{li}].id"),
                        id: lane.id.clone(),
                    });
                }
            }
        }
        for (field, areas) in [("intersections", &intersections), ("carparks", &carparks)] {
            for (i, a) in areas.iter().enumerate() {
                if ids.insert(a.id.as_str(), Named::Area).is_some() {
                    return Err(MapError::DuplicateId { field: format!("map.{field}[{i}].id"), id: a.id.clone() });
                }
            }
        }
        // Each lane's successors, and its centerline's check, lane by lane in input order (the errors' order).
        let mut links: Vec<Vec<LaneRef>> = Vec::with_capacity(lanes);
        for (ri, rb) in roadblocks.iter().enumerate() {
            for (li, lane) in rb.lanes.iter().enumerate() {
                let field = || format!("map.roadblocks[{ri}].lanes[{li}]");
                let mut outgoing = Vec::with_capacity(lane.outgoing.len());
                for (oi, o) in lane.outgoing.iter().enumerate() {
                    match ids.get(o.as_str()) {
                        Some(Named::Lane(r)) => outgoing.push(*r),
                        _ => {
                            return Err(MapError::UnknownLane {
                                field: format!("{}.outgoing[{oi}]", field()),
                                id: o.clone(),
                            })
                        }
                    }
                }
                // A positive length exactly as the polyline would sum it: some segment of positive length.
                let positive = lane.centerline.windows(2).any(|w| crate::geometry::dist(&w[0], &w[1]) > 0.0);
                if lane.centerline.len() < 2 || !positive {
                    return Err(MapError::DegenerateCenterline { field: format!("{}.centerline", field()) });
                }
                links.push(outgoing);
            }
        }
        let first_unknown_route_id =
            route_roadblock_ids.iter().position(|id| !matches!(ids.get(id.as_str()), Some(Named::Roadblock)));
        drop(ids);
        let mut links = links.into_iter();

        let mut built: Vec<Roadblock> = Vec::with_capacity(roadblocks.len());
        for rb in roadblocks {
            let mut lanes = Vec::with_capacity(rb.lanes.len());
            for lane in rb.lanes {
                // One list a lane, made above in this order.
                let outgoing = links.next().unwrap_or_default();
                lanes.push(Lane {
                    id: lane.id,
                    polygon: lane.polygon,
                    discrete_path: OnceLock::new(),
                    baseline_points: lane.centerline,
                    baseline: OnceLock::new(),
                    speed_limit_mps: lane.speed_limit_mps,
                    outgoing,
                    incoming: Vec::new(),
                });
            }
            built.push(Roadblock {
                id: rb.id,
                connector: rb.connector,
                polygon: rb.polygon,
                lanes,
                outgoing: Vec::new(),
                incoming: Vec::new(),
            });
        }
        // Lane incoming edges, in input order of the source lanes.
        let mut lane_incoming: Vec<(LaneRef, LaneRef)> = Vec::new();
        for (ri, rb) in built.iter().enumerate() {
            for (li, lane) in rb.lanes.iter().enumerate() {
                for o in &lane.outgoing {
                    lane_incoming.push((*o, LaneRef { roadblock: ri, lane: li }));
                }
            }
        }
        for (to, from) in lane_incoming {
            let inc = &mut built[to.roadblock].lanes[to.lane].incoming;
            if !inc.contains(&from) {
                inc.push(from);
            }
        }
        // Roadblock edges.
        let n = built.len();
        for ri in 0..n {
            let mut out: Vec<RoadblockIdx> = Vec::new();
            for lane in &built[ri].lanes {
                for o in &lane.outgoing {
                    if !out.contains(&o.roadblock) {
                        out.push(o.roadblock);
                    }
                }
            }
            built[ri].outgoing = out;
        }
        // Incoming: the sources in increasing order (each source's outgoing list holds a roadblock at most once).
        let mut incoming: Vec<Vec<RoadblockIdx>> = vec![Vec::new(); n];
        for (src, rb) in built.iter().enumerate() {
            for &to in &rb.outgoing {
                incoming[to].push(src);
            }
        }
        for (rb, inc) in built.iter_mut().zip(incoming) {
            rb.incoming = inc;
        }
        Ok(Map {
            roadblocks: built,
            intersections,
            carparks,
            route_roadblock_ids,
            first_unknown_route_id,
            roadblock_by_id: OnceLock::new(),
            lane_by_id: OnceLock::new(),
        })
    }

    pub fn roadblock_index(&self, id: &str) -> Option<RoadblockIdx> {
        let by_id = self
            .roadblock_by_id
            .get_or_init(|| self.roadblocks.iter().enumerate().map(|(i, rb)| (rb.id.clone(), i)).collect());
        by_id.get(id).copied()
    }

    pub fn lane_ref(&self, id: &str) -> Option<LaneRef> {
        let by_id = self.lane_by_id.get_or_init(|| self.lanes().map(|(r, l)| (l.id.clone(), r)).collect());
        by_id.get(id).copied()
    }

    /// The index of the first of [`Map::route_roadblock_ids`] that names no roadblock of the map, if any.
    pub fn first_unknown_route_id(&self) -> Option<usize> {
        self.first_unknown_route_id
    }

    pub fn lane(&self, r: LaneRef) -> &Lane {
        &self.roadblocks[r.roadblock].lanes[r.lane]
    }

    /// The lane `r` names, if the map has it (a reference from stored data, not from this map's own searches).
    pub fn get_lane(&self, r: LaneRef) -> Option<&Lane> {
        self.roadblocks.get(r.roadblock)?.lanes.get(r.lane)
    }

    /// All lanes in input order.
    pub fn lanes(&self) -> impl Iterator<Item = (LaneRef, &Lane)> + '_ {
        self.roadblocks.iter().enumerate().flat_map(|(ri, rb)| {
            rb.lanes.iter().enumerate().map(move |(li, l)| (LaneRef { roadblock: ri, lane: li }, l))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64) -> Polygon {
        Polygon::new(vec![Point::new(x, 0.0), Point::new(x + 10.0, 0.0), Point::new(x + 10.0, 4.0), Point::new(x, 4.0)])
            .unwrap()
    }

    /// Roadblock `r{i}` holds lanes `r{i}l0`, `r{i}l1`; `edges` lists lane successors by id.
    fn map(n: usize, edges: &[(&str, &str)]) -> Result<Map, MapError> {
        let roadblocks = (0..n)
            .map(|i| RoadblockInput {
                id: format!("r{i}"),
                connector: false,
                polygon: square(10.0 * i as f64),
                lanes: (0..2)
                    .map(|l| LaneInput {
                        id: format!("r{i}l{l}"),
                        polygon: square(10.0 * i as f64),
                        centerline: vec![Point::new(10.0 * i as f64, 1.0), Point::new(10.0 * i as f64 + 10.0, 1.0)],
                        speed_limit_mps: None,
                        outgoing: edges
                            .iter()
                            .filter(|(from, _)| *from == format!("r{i}l{l}"))
                            .map(|(_, to)| to.to_string())
                            .collect(),
                    })
                    .collect(),
            })
            .collect();
        Map::build(roadblocks, Vec::new(), Vec::new(), vec!["r0".into()])
    }

    #[test]
    fn edges_follow_the_lane_successors_in_input_order() {
        let mut rng = crate::rng::SplitMix64::new(3);
        let n = 12;
        let mut edges = Vec::new();
        for _ in 0..40 {
            let (a, b) = (rng.next_u64() as usize % n, rng.next_u64() as usize % n);
            let (la, lb) = (rng.next_u64() % 2, rng.next_u64() % 2);
            edges.push((format!("r{a}l{la}"), format!("r{b}l{lb}")));
        }
        edges.sort();
        edges.dedup();
        let refs: Vec<(&str, &str)> = edges.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        let m = map(n, &refs).unwrap();
        for (ri, rb) in m.roadblocks.iter().enumerate() {
            // The definitions: outgoing roadblocks in order of first appearance among the lanes' successors;
            // incoming ones in increasing index.
            let mut out = Vec::new();
            for l in &rb.lanes {
                for o in &l.outgoing {
                    if !out.contains(&o.roadblock) {
                        out.push(o.roadblock);
                    }
                }
            }
            assert_eq!(rb.outgoing, out, "r{ri}");
            let inc: Vec<usize> = (0..n).filter(|&s| m.roadblocks[s].outgoing.contains(&ri)).collect();
            assert_eq!(rb.incoming, inc, "r{ri}");
            for (li, lane) in rb.lanes.iter().enumerate() {
                let me = LaneRef { roadblock: ri, lane: li };
                let want: Vec<LaneRef> = m.lanes().filter(|(_, l)| l.outgoing.contains(&me)).map(|(r, _)| r).collect();
                assert_eq!(lane.incoming, want, "r{ri}l{li}");
                assert_eq!(lane.discrete_path(), discrete_path_of(lane.baseline().points()));
            }
        }
        assert_eq!(m.lane_ref("r3l1"), Some(LaneRef { roadblock: 3, lane: 1 }));
        assert_eq!(m.roadblock_index("r5"), Some(5));
        assert_eq!(m.roadblock_index("r99"), None);
    }

    #[test]
    fn duplicate_and_unknown_ids_are_errors_naming_the_field() {
        let e = map(2, &[("r0l0", "nope")]).unwrap_err();
        assert_eq!(e.to_string(), "map.roadblocks[0].lanes[0].outgoing[0]: unknown lane id `nope`");
        let mut rbs =
            vec![RoadblockInput { id: "a".into(), connector: false, polygon: square(0.0), lanes: Vec::new() }];
        rbs.push(RoadblockInput { id: "a".into(), connector: true, polygon: square(10.0), lanes: Vec::new() });
        let e = Map::build(rbs, Vec::new(), Vec::new(), Vec::new()).unwrap_err();
        assert_eq!(e.to_string(), "map.roadblocks[1].id: duplicate id `a`");
    }

    /// Lookups by id are built on first use and answer as the ids say; a route id naming no roadblock (a lane's
    /// id, an unknown one) is found when the map is built, the first in route order.
    #[test]
    fn lookups_by_id_and_unknown_route_ids() {
        let m = map(3, &[]).unwrap();
        assert_eq!(m.first_unknown_route_id(), None);
        assert_eq!((m.roadblock_index("r2"), m.roadblock_index("r2l0"), m.roadblock_index("")), (Some(2), None, None));
        assert_eq!((m.lane_ref("r2l0"), m.lane_ref("r2")), (Some(LaneRef { roadblock: 2, lane: 0 }), None));
        let inputs = |route: &[&str]| {
            let rb = RoadblockInput {
                id: "r".into(),
                connector: false,
                polygon: square(0.0),
                lanes: vec![LaneInput {
                    id: "l".into(),
                    polygon: square(0.0),
                    centerline: vec![Point::new(0.0, 1.0), Point::new(10.0, 1.0)],
                    speed_limit_mps: None,
                    outgoing: Vec::new(),
                }],
            };
            let area = Area { id: "i".into(), polygon: square(20.0) };
            Map::build(vec![rb], vec![area], Vec::new(), route.iter().map(|s| s.to_string()).collect()).unwrap()
        };
        assert_eq!(inputs(&["r", "r"]).first_unknown_route_id(), None);
        assert_eq!(inputs(&["r", "l", "nope"]).first_unknown_route_id(), Some(1));
        assert_eq!(inputs(&["i"]).first_unknown_route_id(), Some(0));
        assert_eq!(inputs(&["r", "nope"]).first_unknown_route_id(), Some(1));
    }

    /// A lane's centerline is refused exactly when its polyline's length would not be positive (checked without
    /// building the polyline, which is built on first use): fewer than two points, all points equal, or steps so
    /// small that their squares vanish (the polyline sums √(dx² + dy²)); the polyline built later is the one the
    /// points give.
    #[test]
    fn centerlines_of_no_length_are_refused_as_the_polyline_measures_them() {
        let one = |centerline: Vec<Point>| {
            let lane = LaneInput {
                id: "l".into(),
                polygon: square(0.0),
                centerline,
                speed_limit_mps: None,
                outgoing: Vec::new(),
            };
            let rb = RoadblockInput { id: "r".into(), connector: false, polygon: square(0.0), lanes: vec![lane] };
            Map::build(vec![rb], Vec::new(), Vec::new(), vec!["r".into()])
        };
        let tiny = 1e-200; // its square underflows to 0
        let cases = [
            (vec![Point::new(1.0, 1.0)], false),
            (vec![Point::new(1.0, 1.0), Point::new(1.0, 1.0), Point::new(1.0, 1.0)], false),
            (vec![Point::new(1.0, 0.0), Point::new(1.0 + 2e-16 * 8.0, 0.0)], true),
            (vec![Point::new(0.0, 0.0), Point::new(tiny, tiny), Point::new(2.0 * tiny, 0.0)], false),
            (vec![Point::new(0.0, 0.0), Point::new(0.0, 0.0), Point::new(0.0, 1e-150)], true),
        ];
        for (points, ok) in cases {
            let length = Polyline::new(points.clone()).length();
            assert_eq!(length > 0.0, ok, "{points:?}");
            match one(points.clone()) {
                Ok(m) => {
                    assert!(ok, "{points:?}");
                    let lane = m.lane(LaneRef { roadblock: 0, lane: 0 });
                    assert_eq!(lane.baseline_points(), &points[..]);
                    assert_eq!(format!("{:?}", lane.baseline()), format!("{:?}", Polyline::new(points)));
                }
                Err(e) => {
                    assert!(!ok, "{points:?}: {e}");
                    assert_eq!(
                        e,
                        MapError::DegenerateCenterline { field: "map.roadblocks[0].lanes[0].centerline".into() }
                    );
                }
            }
        }
    }
}
