//! Scene preparation: everything NAVSIM's metric cache computes once per scene before any trajectory is scored
//! (spec §3, §4.1–4.3): the corrected route and its lanes, the drivable-area map, the starting lane, the
//! centerline, and the 51-frame scoring observation.

use crate::centerline::{discrete_centerline, starting_lane};
use crate::drivable_map::DrivableMap;
use crate::geometry::{Point, Polyline};
use crate::map::{LaneRef, RoadblockIdx};
use crate::observation::Observation;
use crate::prepared_parts::{centerline_of, PreparedParts};
use crate::route::{correct_route, load_route, route_lanes};
use crate::scenario::Scenario;
use crate::state::Pose2;

/// The centerline PDM-Closed follows and EP measures progress along.
#[derive(Clone, Debug)]
pub struct Centerline {
    /// Concatenated lane baselines (shared endpoints duplicated), with nuPlan headings.
    pub discrete: Vec<Pose2>,
    /// The same points as a polyline.
    pub line: Polyline,
}

/// A scene ready for scoring.
#[derive(Clone, Debug)]
pub struct PreparedScene {
    /// The route after NAVSIM's correction.
    pub route: Vec<RoadblockIdx>,
    /// All lanes of the corrected route, in NAVSIM's dict order.
    pub route_lanes: Vec<LaneRef>,
    pub drivable_map: DrivableMap,
    /// For each drivable-map entry: whether it is an on-route lane.
    pub on_route: Vec<bool>,
    pub starting_lane: Option<LaneRef>,
    /// `None` when no starting lane could be found (no route lanes).
    pub centerline: Option<Centerline>,
    pub observation: Observation,
}

/// Why a scene cannot be prepared.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PrepareError {
    #[error("map.route_roadblock_ids: {0}")]
    Route(#[from] crate::route::UnknownRoadblock),
}

/// The ego box centre in the world frame for the ego state's own vehicle.
pub fn ego_center(scenario: &Scenario) -> Point {
    let ra = scenario.ego.rear_axle;
    let d = scenario.vehicle.rear_axle_to_center();
    let (s, c) = ra.heading.sin_cos();
    Point::new(ra.x + d * c, ra.y + d * s)
}

/// Prepares a scene.
pub fn prepare(scenario: &Scenario) -> Result<PreparedScene, PrepareError> {
    prepare_with_parts(scenario).map(|(prepared, _)| prepared)
}

/// [`prepare`], with what its searches found as stored data ([`PreparedParts`]: the prepared-scene cache keeps it,
/// and [`PreparedParts::rebuild`] gives this prepared scene back from it).
pub fn prepare_with_parts(scenario: &Scenario) -> Result<(PreparedScene, PreparedParts), PrepareError> {
    let map = &scenario.map;
    let loaded = load_route(map, &map.route_roadblock_ids).map_err(PrepareError::Route)?;
    let route = correct_route(map, &scenario.ego, &loaded);
    let lanes = route_lanes(map, &route);
    let (drivable_map, drivable) = DrivableMap::build_with_sources(map, &ego_center(scenario));
    let rear_axle = Point::new(scenario.ego.rear_axle.x, scenario.ego.rear_axle.y);
    let at_rear_axle: Vec<LaneRef> = drivable_map.lanes_at(&rear_axle);
    let start = starting_lane(map, &scenario.ego, &scenario.vehicle, &lanes, &at_rear_axle);
    let discrete = start.map(|s| discrete_centerline(map, &route, &lanes, s));
    let parts = PreparedParts {
        route: route.clone(),
        route_lanes: lanes.clone(),
        drivable,
        starting_lane: start,
        centerline: discrete.as_ref().map(|d| d.iter().map(|p| [p.x, p.y, p.heading]).collect()),
    };
    let prepared = PreparedScene {
        on_route: on_route(&drivable_map, &lanes),
        route,
        route_lanes: lanes,
        drivable_map,
        starting_lane: start,
        centerline: discrete.map(centerline_of),
        observation: Observation::build(&scenario.agents),
    };
    Ok((prepared, parts))
}

/// For each drivable-map entry: whether it is one of the route's lanes.
pub(crate) fn on_route(drivable_map: &DrivableMap, route_lanes: &[LaneRef]) -> Vec<bool> {
    drivable_map.entries.iter().map(|e| e.lane.is_some_and(|l| route_lanes.contains(&l))).collect()
}
