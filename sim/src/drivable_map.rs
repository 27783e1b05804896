//! NAVSIM's `PDMDrivableMap` (spec §3.4): the map polygons around the ego that the scorer's area checks use.
//!
//! Objects whose polygon meets the axis-aligned square of half-size 100 m around the ego **centre** are taken, in
//! this order: roadblock polygons; the lanes of each roadblock, then the lane connectors of each roadblock
//! connector; intersections; car parks. Roadblock-connector polygons themselves are not stored.

use crate::area_grid::AreaGrid;
use crate::built_after::BuiltAfter;
use crate::geometry::{Aabb, Point, Polygon};
use serde::{Deserialize, Serialize};

use crate::map::{Area, LaneRef, Map};

/// Half-size of the proximity square, metres (`map_radius`).
pub const MAP_RADIUS_M: f64 = 100.0;

/// nuPlan semantic layer of a drivable-map polygon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MapLayer {
    Roadblock,
    Lane,
    LaneConnector,
    Intersection,
    CarparkArea,
}

impl MapLayer {
    pub fn as_str(self) -> &'static str {
        match self {
            MapLayer::Roadblock => "ROADBLOCK",
            MapLayer::Lane => "LANE",
            MapLayer::LaneConnector => "LANE_CONNECTOR",
            MapLayer::Intersection => "INTERSECTION",
            MapLayer::CarparkArea => "CARPARK_AREA",
        }
    }

    /// DAC's drivable group: roadblocks, intersections, car parks (not lane connectors).
    pub fn is_drivable(self) -> bool {
        matches!(self, MapLayer::Roadblock | MapLayer::Intersection | MapLayer::CarparkArea)
    }

    /// The lane group of the multiple-lanes and oncoming checks.
    pub fn is_lane(self) -> bool {
        matches!(self, MapLayer::Lane | MapLayer::LaneConnector)
    }
}

/// Where a drivable-map entry comes from in the scene's map ([`DrivableMap::select`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DrivableSource {
    /// A roadblock's own polygon (`map.roadblocks[i]`, not a connector).
    Roadblock(usize),
    /// A lane or lane connector.
    Lane(LaneRef),
    /// `map.intersections[i]`.
    Intersection(usize),
    /// `map.carparks[i]`.
    Carpark(usize),
}

impl DrivableSource {
    /// Whether `map` holds this object (an index within its list; a roadblock that is not a connector: the
    /// drivable map holds only the lanes of connectors) — exactly when [`DrivableMap::of_sources`] takes it.
    pub fn is_in(&self, map: &Map) -> bool {
        match *self {
            DrivableSource::Roadblock(ri) => map.roadblocks.get(ri).is_some_and(|rb| !rb.connector),
            DrivableSource::Lane(l) => map.get_lane(l).is_some(),
            DrivableSource::Intersection(i) => i < map.intersections.len(),
            DrivableSource::Carpark(i) => i < map.carparks.len(),
        }
    }
}

/// The entry of an intersection or car-park polygon.
fn area_entry(a: &Area, layer: MapLayer) -> DrivableEntry {
    DrivableEntry { token: a.id.clone(), layer, polygon: a.polygon.clone(), lane: None }
}

/// One polygon of the drivable map.
#[derive(Clone, Debug)]
pub struct DrivableEntry {
    pub token: String,
    pub layer: MapLayer,
    pub polygon: Polygon,
    /// The lane, for lane and lane-connector entries.
    pub lane: Option<LaneRef>,
}

/// The drivable map of one scene.
#[derive(Clone, Debug, Default)]
pub struct DrivableMap {
    pub entries: Vec<DrivableEntry>,
    /// The point-query grid, built on demand ([`DrivableMap::grid_for_rollout`]).
    grid: BuiltAfter<Option<AreaGrid>>,
}

/// Rollouts served by the exact tests alone before the grid is built. On the golden corpus a rollout's exact
/// ego-area tests take ≈ 52k instructions, its grid queries ≈ 33k, and a scene's tiles ≈ 1.4M: the grid pays from
/// ≈ 70 rollouts of a scene on (vocabularies), so a scene's PDM-Closed reference and its candidates (18 rollouts)
/// stay exact.
pub const GRID_AFTER_ROLLOUTS: usize = 24;

impl DrivableMap {
    /// Builds the map around `ego_center` (the ego box centre, world frame).
    pub fn build(map: &Map, ego_center: &Point) -> DrivableMap {
        DrivableMap::build_with_sources(map, ego_center).0
    }

    /// [`DrivableMap::build`], with the map objects it took ([`DrivableMap::select`]).
    pub fn build_with_sources(map: &Map, ego_center: &Point) -> (DrivableMap, Vec<DrivableSource>) {
        let sources = DrivableMap::select(map, ego_center);
        // `select` names only indices below the lengths of this map's lists, and roadblocks only when they are not
        // connectors: exactly what `of_sources` accepts, so it cannot refuse.
        let built = DrivableMap::of_sources(map, &sources)
            .expect("the selection names only objects of the map it was made from");
        (built, sources)
    }

    /// The map objects [`DrivableMap::build`] takes around `ego_center`, in its order.
    pub fn select(map: &Map, ego_center: &Point) -> Vec<DrivableSource> {
        let square = Aabb::square(ego_center, MAP_RADIUS_M);
        let near = |p: &Polygon| p.intersects_aabb(&square);
        let mut out = Vec::new();
        let near_blocks: Vec<usize> = (0..map.roadblocks.len()).filter(|&i| near(&map.roadblocks[i].polygon)).collect();
        out.extend(
            near_blocks.iter().filter(|&&ri| !map.roadblocks[ri].connector).map(|&ri| DrivableSource::Roadblock(ri)),
        );
        for connector_pass in [false, true] {
            for &ri in &near_blocks {
                let rb = &map.roadblocks[ri];
                if rb.connector == connector_pass {
                    out.extend((0..rb.lanes.len()).map(|li| DrivableSource::Lane(LaneRef { roadblock: ri, lane: li })));
                }
            }
        }
        out.extend(
            (0..map.intersections.len())
                .filter(|&i| near(&map.intersections[i].polygon))
                .map(DrivableSource::Intersection),
        );
        out.extend((0..map.carparks.len()).filter(|&i| near(&map.carparks[i].polygon)).map(DrivableSource::Carpark));
        out
    }

    /// The map of these objects of `map`, in this order; `None` when one is not in `map` (an index past its end, or
    /// a roadblock connector given as a roadblock: the drivable map holds only their lanes).
    pub fn of_sources(map: &Map, sources: &[DrivableSource]) -> Option<DrivableMap> {
        let mut entries = Vec::with_capacity(sources.len());
        for &source in sources {
            entries.push(match source {
                DrivableSource::Roadblock(ri) => {
                    let rb = map.roadblocks.get(ri).filter(|rb| !rb.connector)?;
                    DrivableEntry {
                        token: rb.id.clone(),
                        layer: MapLayer::Roadblock,
                        polygon: rb.polygon.clone(),
                        lane: None,
                    }
                }
                DrivableSource::Lane(l) => {
                    let lane = map.get_lane(l)?;
                    // `get_lane` found the lane, so its roadblock exists.
                    DrivableEntry {
                        token: lane.id.clone(),
                        layer: if map.roadblocks[l.roadblock].connector {
                            MapLayer::LaneConnector
                        } else {
                            MapLayer::Lane
                        },
                        polygon: lane.polygon.clone(),
                        lane: Some(l),
                    }
                }
                DrivableSource::Intersection(i) => area_entry(map.intersections.get(i)?, MapLayer::Intersection),
                DrivableSource::Carpark(i) => area_entry(map.carparks.get(i)?, MapLayer::CarparkArea),
            });
        }
        Some(DrivableMap::new(entries))
    }

    /// A map of these entries.
    pub fn new(entries: Vec<DrivableEntry>) -> DrivableMap {
        DrivableMap { entries, grid: BuiltAfter::default() }
    }

    /// The point-query grid of this rollout, if the map has served enough rollouts to build it: call once per
    /// rollout. `None` means: use the exact tests (`Polygon::contains_point`) directly. Either way the answers are
    /// the same (see [`crate::area_grid`]).
    pub fn grid_for_rollout(&self) -> Option<&AreaGrid> {
        self.grid.get_after(GRID_AFTER_ROLLOUTS, || AreaGrid::build(self)).and_then(Option::as_ref)
    }

    /// Lane entries whose polygon covers `point` (shapely `intersects` with a point), in map order.
    pub fn lanes_at(&self, point: &Point) -> Vec<LaneRef> {
        self.entries
            .iter()
            .filter(|e| e.layer.is_lane() && e.polygon.covers_point(point))
            .filter_map(|e| e.lane)
            .collect()
    }

    /// Whether `point` is strictly inside a polygon of `layer` (`is_in_layer`, STRtree `within`).
    pub fn is_in_layer(&self, point: &Point, layer: MapLayer) -> bool {
        self.entries.iter().any(|e| e.layer == layer && e.polygon.contains_point(point))
    }
}
