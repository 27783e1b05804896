//! The local map of a scene: roadblocks (and roadblock connectors) holding lanes (and lane connectors),
//! intersections, car parks and the route, as nuPlan's map API exposes them to NAVSIM.
//!
//! Object order is input order everywhere (lanes within a roadblock, objects within a layer); graph edges are
//! derived from lane `outgoing` lists: roadblock A → B when some lane of A has an outgoing lane in B.

use std::collections::HashMap;

use crate::geometry::{Point, Polygon, Polyline};
use crate::state::Pose2;

/// Index of a roadblock (or roadblock connector) in [`Map::roadblocks`].
pub type RoadblockIdx = usize;

/// A lane's position: (roadblock index, lane index inside it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LaneRef {
    pub roadblock: RoadblockIdx,
    pub lane: usize,
}

/// A lane (in a roadblock) or a lane connector (in a roadblock connector).
#[derive(Clone, Debug)]
pub struct Lane {
    pub id: String,
    pub polygon: Polygon,
    /// Baseline in the driving direction.
    pub baseline: Polyline,
    /// Baseline vertices with nuPlan's headings: each towards its successor, the last repeats the previous.
    pub discrete_path: Vec<Pose2>,
    pub speed_limit_mps: Option<f64>,
    pub outgoing: Vec<LaneRef>,
    pub incoming: Vec<LaneRef>,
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
    roadblock_by_id: HashMap<String, RoadblockIdx>,
    lane_by_id: HashMap<String, LaneRef>,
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
        let mut roadblock_by_id = HashMap::new();
        let mut lane_by_id = HashMap::new();
        let mut all_ids: HashMap<&str, ()> = HashMap::new();
        for (ri, rb) in roadblocks.iter().enumerate() {
            if all_ids.insert(rb.id.as_str(), ()).is_some() {
                return Err(MapError::DuplicateId { field: format!("map.roadblocks[{ri}].id"), id: rb.id.clone() });
            }
            roadblock_by_id.insert(rb.id.clone(), ri);
            for (li, lane) in rb.lanes.iter().enumerate() {
                if all_ids.insert(lane.id.as_str(), ()).is_some() {
                    return Err(MapError::DuplicateId {
                        field: format!("map.roadblocks[{ri}].lanes[{li}].id"),
                        id: lane.id.clone(),
                    });
                }
                lane_by_id.insert(lane.id.clone(), LaneRef { roadblock: ri, lane: li });
            }
        }
        for (field, areas) in [("intersections", &intersections), ("carparks", &carparks)] {
            for (i, a) in areas.iter().enumerate() {
                if all_ids.insert(a.id.as_str(), ()).is_some() {
                    return Err(MapError::DuplicateId { field: format!("map.{field}[{i}].id"), id: a.id.clone() });
                }
            }
        }

        let mut built: Vec<Roadblock> = Vec::with_capacity(roadblocks.len());
        for (ri, rb) in roadblocks.into_iter().enumerate() {
            let mut lanes = Vec::with_capacity(rb.lanes.len());
            for (li, lane) in rb.lanes.into_iter().enumerate() {
                let field = || format!("map.roadblocks[{ri}].lanes[{li}]");
                let mut outgoing = Vec::with_capacity(lane.outgoing.len());
                for (oi, o) in lane.outgoing.iter().enumerate() {
                    match lane_by_id.get(o) {
                        Some(r) => outgoing.push(*r),
                        None => {
                            return Err(MapError::UnknownLane {
                                field: format!("{}.outgoing[{oi}]", field()),
                                id: o.clone(),
                            })
                        }
                    }
                }
                let baseline = Polyline::new(lane.centerline.clone());
                if lane.centerline.len() < 2 || !(baseline.length() > 0.0) {
                    return Err(MapError::DegenerateCenterline { field: format!("{}.centerline", field()) });
                }
                lanes.push(Lane {
                    id: lane.id,
                    polygon: lane.polygon,
                    discrete_path: discrete_path_of(&lane.centerline),
                    baseline,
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
        for ri in 0..n {
            let inc: Vec<RoadblockIdx> = (0..n).filter(|&src| built[src].outgoing.contains(&ri)).collect();
            built[ri].incoming = inc;
        }
        Ok(Map { roadblocks: built, intersections, carparks, route_roadblock_ids, roadblock_by_id, lane_by_id })
    }

    pub fn roadblock_index(&self, id: &str) -> Option<RoadblockIdx> {
        self.roadblock_by_id.get(id).copied()
    }

    pub fn lane_ref(&self, id: &str) -> Option<LaneRef> {
        self.lane_by_id.get(id).copied()
    }

    pub fn lane(&self, r: LaneRef) -> &Lane {
        &self.roadblocks[r.roadblock].lanes[r.lane]
    }

    /// All lanes in input order.
    pub fn lanes(&self) -> impl Iterator<Item = (LaneRef, &Lane)> + '_ {
        self.roadblocks.iter().enumerate().flat_map(|(ri, rb)| {
            rb.lanes.iter().enumerate().map(move |(li, l)| (LaneRef { roadblock: ri, lane: li }, l))
        })
    }
}
