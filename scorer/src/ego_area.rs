//! Ego-area flags per step (NAVSIM `_calculate_ego_area`, spec §1.1), shared by NC, DAC, DDC and TTC.
//!
//! Contract: rollout boxes + drivable map → per step `[non_drivable_area, oncoming_traffic]`, and
//! `multiple_lanes` on demand ([`MultipleLanes`]). Point tests are strict (`shapely.vectorized.contains`): a corner
//! on a boundary is outside.
//!
//! NAVSIM computes its three flags for every step; DAC and DDC read two of them at every step, but
//! `MULTIPLE_LANES` is read only by NC and TTC, and only at a contact with an object (is the contact at fault, is it
//! a violation). It is the costliest flag (every lane polygon under each corner), so it is computed for the steps
//! that are asked, by the same definition: the values read are the original's.

use sim::area_grid::AreaGrid;
use sim::drivable_map::DrivableMap;

use crate::ego_box::EgoBox;

/// The flags of one step that DAC and DDC read at every step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EgoAreaFlags {
    /// Fewer than four corners inside some drivable polygon (roadblock, intersection, car park).
    pub non_drivable_area: bool,
    /// The centre in no on-route lane polygon.
    pub oncoming_traffic: bool,
}

/// Computes the flags for every step of a rollout; `on_route[i]` tells whether drivable entry i is an on-route lane.
///
/// With the map's [`AreaGrid`] (`grid`: [`DrivableMap::grid_for_rollout`], taken once per rollout) the point tests
/// go through it (one cell lookup for most points); the flags are the same either way.
pub fn ego_areas(boxes: &[EgoBox], map: &DrivableMap, grid: Option<&AreaGrid>, on_route: &[bool]) -> Vec<EgoAreaFlags> {
    match grid {
        Some(grid) => boxes.iter().map(|b| flags_gridded(b, map, grid, on_route)).collect(),
        None => ego_areas_exact(boxes, map, on_route),
    }
}

/// NAVSIM's `MULTIPLE_LANES` flag of a step, computed when asked: the box's corners lie in more than one lane
/// polygon and no single lane polygon holds all four.
#[derive(Clone, Copy, Debug)]
pub struct MultipleLanes<'a> {
    map: &'a DrivableMap,
    grid: Option<&'a AreaGrid>,
}

/// Lane polygons one box's corners are tracked in on the grid path (more: the exact path).
const MAX_LANES_PER_BOX: usize = 16;

impl<'a> MultipleLanes<'a> {
    /// The flag over `map`, through `grid` when the rollout has one (the same answers either way).
    pub fn new(map: &'a DrivableMap, grid: Option<&'a AreaGrid>) -> Self {
        MultipleLanes { map, grid }
    }

    /// The flag of the step whose ego box is `b`.
    pub fn at(&self, b: &EgoBox) -> bool {
        match self.grid {
            Some(grid) => self.gridded(b, grid).unwrap_or_else(|| self.exact(b)),
            None => self.exact(b),
        }
    }

    /// Through the grid: the lane entries holding each corner, counted; `None` when more than
    /// [`MAX_LANES_PER_BOX`] lanes hold corners (never seen on real maps).
    fn gridded(&self, b: &EgoBox, grid: &AreaGrid) -> Option<bool> {
        let mut lane_corners = [(usize::MAX, 0u8); MAX_LANES_PER_BOX];
        let mut lanes_seen = 0usize;
        let mut overflow = false;
        for c in &b.quad.corners {
            grid.for_each_candidate(self.map, c, |cand| {
                if !cand.is_lane || !cand.contains(self.map, c) {
                    return;
                }
                let e = cand.entry;
                match lane_corners[..lanes_seen].iter_mut().find(|(i, _)| *i == e) {
                    Some(slot) => slot.1 += 1,
                    None if lanes_seen < MAX_LANES_PER_BOX => {
                        lane_corners[lanes_seen] = (e, 1);
                        lanes_seen += 1;
                    }
                    None => overflow = true,
                }
            });
        }
        let lanes = &lane_corners[..lanes_seen];
        (!overflow).then(|| lanes.len() > 1 && !lanes.iter().any(|&(_, n)| n == 4))
    }

    /// By exact point-in-polygon tests of the lanes whose bounding boxes meet the box's (a lane holding a corner
    /// does). A lane's test stops once it is known touched-but-not-holding, or not holding with two lanes already
    /// touched (the count only matters up to 2); a lane holding all four corners settles the flag (false).
    fn exact(&self, b: &EgoBox) -> bool {
        let aabb = b.quad.aabb();
        let mut lanes_touched = 0usize;
        for e in self.map.entries.iter().filter(|e| e.layer.is_lane() && e.polygon.aabb().intersects(&aabb)) {
            let (mut any_in, mut any_out) = (false, false);
            for c in &b.quad.corners {
                if e.polygon.contains_point(c) {
                    any_in = true;
                } else {
                    any_out = true;
                }
                if any_out && (any_in || lanes_touched >= 2) {
                    break;
                }
            }
            if !any_out {
                return false;
            }
            if any_in {
                lanes_touched += 1;
            }
        }
        lanes_touched > 1
    }
}

/// One box's flags through the grid: per point, the polygons that contain it, then the same rules.
fn flags_gridded(b: &EgoBox, map: &DrivableMap, grid: &AreaGrid, on_route: &[bool]) -> EgoAreaFlags {
    let off_road = b.quad.corners.iter().any(|c| !grid.in_drivable(map, c));
    // Only on-route lanes decide the centre's flag, and one is enough.
    let center_on_route = grid.any_containing(map, &b.center, |cand| cand.is_lane && on_route[cand.entry]);
    EgoAreaFlags { non_drivable_area: off_road, oncoming_traffic: !center_on_route }
}

/// [`ego_areas`] by exact point-in-polygon tests against the polygons near the rollout.
fn ego_areas_exact(boxes: &[EgoBox], map: &DrivableMap, on_route: &[bool]) -> Vec<EgoAreaFlags> {
    // Only polygons meeting the rollout's bounding box can hold a corner or the centre at any step.
    let mut rollout = match boxes.first() {
        Some(b) => b.quad.aabb(),
        None => return Vec::new(),
    };
    for b in boxes {
        let a = b.quad.aabb();
        rollout.min.x = rollout.min.x.min(a.min.x);
        rollout.min.y = rollout.min.y.min(a.min.y);
        rollout.max.x = rollout.max.x.max(a.max.x);
        rollout.max.y = rollout.max.y.max(a.max.y);
    }
    let near = |keep: &dyn Fn(usize) -> bool| -> Vec<usize> {
        (0..map.entries.len()).filter(|&i| keep(i) && map.entries[i].polygon.aabb().intersects(&rollout)).collect()
    };
    let drivable = near(&|i| map.entries[i].layer.is_drivable());
    let route_lanes = near(&|i| map.entries[i].layer.is_lane() && on_route[i]);
    boxes
        .iter()
        .map(|b| {
            let aabb = b.quad.aabb();
            let mut corner_drivable = [false; 4];
            for &i in &drivable {
                let polygon = &map.entries[i].polygon;
                if !polygon.aabb().intersects(&aabb) {
                    continue;
                }
                for (k, c) in b.quad.corners.iter().enumerate() {
                    if !corner_drivable[k] && polygon.contains_point(c) {
                        corner_drivable[k] = true;
                    }
                }
                // Each corner on drivable ground: no later polygon changes the flag.
                if corner_drivable == [true; 4] {
                    break;
                }
            }
            let center_on_route = route_lanes.iter().any(|&i| map.entries[i].polygon.contains_point(&b.center));
            EgoAreaFlags { non_drivable_area: corner_drivable.contains(&false), oncoming_traffic: !center_on_route }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::drivable_map::{DrivableEntry, MapLayer};
    use sim::geometry::{Point, Polygon, Quad};

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Polygon {
        Polygon::new(vec![Point::new(x0, y0), Point::new(x1, y0), Point::new(x1, y1), Point::new(x0, y1)]).unwrap()
    }

    /// A 100 m road along +x: a roadblock y ∈ [−3.5, 3.5] holding two lanes, the left one (y > 0) on the route.
    fn road() -> (DrivableMap, Vec<bool>) {
        let entry = |layer, polygon| DrivableEntry { token: String::new(), layer, polygon, lane: None };
        let map = DrivableMap::new(vec![
            entry(MapLayer::Roadblock, rect(0.0, -3.5, 100.0, 3.5)),
            entry(MapLayer::Lane, rect(0.0, 0.0, 100.0, 3.5)),
            entry(MapLayer::Lane, rect(0.0, -3.5, 100.0, 0.0)),
        ]);
        (map, vec![false, true, false])
    }

    fn ego(x: f64, y: f64, heading: f64) -> EgoBox {
        let center = Point::new(x, y);
        EgoBox {
            quad: Quad::from_center(&center, heading, 5.0, 2.0),
            center,
            rear_axle: center,
            heading,
            heading_sin_cos: heading.sin_cos(),
            speed_mps: 0.0,
        }
    }

    /// The flags of one box on the road, and its `multiple_lanes`.
    fn flags(b: EgoBox) -> (EgoAreaFlags, bool) {
        let (map, on_route) = road();
        (ego_areas_exact(&[b], &map, &on_route)[0], MultipleLanes::new(&map, None).at(&b))
    }

    #[test]
    fn the_three_flags_on_a_two_lane_road() {
        // Inside the on-route lane.
        assert_eq!(flags(ego(50.0, 1.75, 0.0)), (EgoAreaFlags::default(), false));
        // Straddling the two lanes, centre on the route lane's side.
        let (f, lanes) = flags(ego(50.0, 0.5, 0.0));
        assert!(lanes && !f.non_drivable_area && !f.oncoming_traffic, "{f:?}");
        // In the other lane: oncoming.
        let (f, lanes) = flags(ego(50.0, -1.75, 0.0));
        assert!(!lanes && !f.non_drivable_area && f.oncoming_traffic, "{f:?}");
        // Half off the road.
        let (f, lanes) = flags(ego(50.0, 3.5, 0.0));
        assert!(f.non_drivable_area && !lanes, "{f:?}");
        // A corner exactly on the road's edge is outside (strict test).
        let (f, _) = flags(ego(50.0, 2.5, 0.0));
        assert!(f.non_drivable_area, "{f:?}");
    }

    #[test]
    fn the_grid_gives_the_exact_flags() {
        let (map, on_route) = road();
        let grid = AreaGrid::build(&map).expect("a small map gets a grid");
        let mut seed = 3u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let boxes: Vec<EgoBox> =
            (0..2000).map(|_| ego(-5.0 + next() * 110.0, -6.0 + next() * 12.0, next() * 6.3)).collect();
        // Boxes on lane edges exactly.
        let edges: Vec<EgoBox> =
            (0..50).map(|i| ego(10.0 + i as f64, if i % 2 == 0 { 1.0 } else { 2.5 }, 0.0)).collect();
        let (exact_lanes, gridded_lanes) = (MultipleLanes::new(&map, None), MultipleLanes::new(&map, Some(&grid)));
        for set in [&boxes, &edges] {
            assert_eq!(ego_areas(set, &map, Some(&grid), &on_route), ego_areas_exact(set, &map, &on_route));
            for b in set.iter() {
                assert_eq!(gridded_lanes.at(b), exact_lanes.at(b), "{b:?}");
            }
        }
        // Through the map's grid: the first rollouts have none (exact tests), later ones do; same flags.
        for _ in 0..sim::drivable_map::GRID_AFTER_ROLLOUTS + 2 {
            let grid = map.grid_for_rollout();
            assert_eq!(ego_areas(&boxes, &map, grid, &on_route), ego_areas_exact(&boxes, &map, &on_route));
        }
    }

    /// The flags and `multiple_lanes` by their definition: every polygon, every corner and the centre tested.
    fn by_definition(boxes: &[EgoBox], map: &DrivableMap, on_route: &[bool]) -> Vec<(EgoAreaFlags, bool)> {
        boxes
            .iter()
            .map(|b| {
                let inside =
                    |i: usize| b.quad.corners.iter().filter(|c| map.entries[i].polygon.contains_point(c)).count();
                let lanes: Vec<usize> =
                    (0..map.entries.len()).filter(|&i| map.entries[i].layer.is_lane()).map(inside).collect();
                let drivable =
                    |c: &Point| map.entries.iter().any(|e| e.layer.is_drivable() && e.polygon.contains_point(c));
                let flags = EgoAreaFlags {
                    non_drivable_area: !b.quad.corners.iter().all(drivable),
                    oncoming_traffic: !(0..map.entries.len()).any(|i| {
                        map.entries[i].layer.is_lane()
                            && on_route[i]
                            && map.entries[i].polygon.contains_point(&b.center)
                    }),
                };
                (flags, lanes.iter().filter(|&&n| n > 0).count() > 1 && !lanes.contains(&4))
            })
            .collect()
    }

    /// Crossing roads: two roadblocks, an intersection, three parallel lanes per road, connectors overlapping the
    /// lanes they join, some lanes on the route.
    fn junction() -> (DrivableMap, Vec<bool>) {
        let entry = |layer, polygon| DrivableEntry { token: String::new(), layer, polygon, lane: None };
        let mut entries = vec![
            entry(MapLayer::Roadblock, rect(-60.0, -5.25, -5.25, 5.25)),
            entry(MapLayer::Roadblock, rect(-5.25, 5.25, 5.25, 60.0)),
            entry(MapLayer::Intersection, rect(-5.25, -5.25, 5.25, 5.25)),
        ];
        let mut on_route = vec![false; 3];
        for k in 0..3 {
            let y0 = -5.25 + 3.5 * k as f64;
            entries.push(entry(MapLayer::Lane, rect(-60.0, y0, -5.25, y0 + 3.5)));
            on_route.push(k == 1);
            entries.push(entry(MapLayer::Lane, rect(y0, 5.25, y0 + 3.5, 60.0)));
            on_route.push(k != 0);
            // A connector from each lane into the intersection, overlapping the lane by 4 m.
            entries.push(entry(MapLayer::LaneConnector, rect(-9.25, y0 + 0.2, 5.25, y0 + 3.3)));
            on_route.push(k == 1);
        }
        (DrivableMap::new(entries), on_route)
    }

    #[test]
    fn exact_and_gridded_flags_with_their_shortcuts_equal_the_definition() {
        let mut rng = sim::rng::SplitMix64::new(9);
        let mut next = || rng.next_f64();
        for (map, on_route) in [road(), junction()] {
            let grid = AreaGrid::build(&map).expect("a small map gets a grid");
            let mut boxes: Vec<EgoBox> = (0..3000)
                .map(|_| {
                    ego(
                        -65.0 + next() * 130.0,
                        -10.0 + next() * 75.0,
                        (next() * 8.0).floor() * std::f64::consts::FRAC_PI_4,
                    )
                })
                .collect();
            // Boxes along lane and connector edges, and at 0.5 m steps across the junction.
            boxes.extend((0..60).map(|i| ego(-40.0 + i as f64, -1.75 + 0.5 * (i % 8) as f64, 0.0)));
            boxes.extend((0..400).map(|i| {
                ego(-10.0 + 0.5 * (i % 20) as f64, -5.0 + 0.5 * (i / 20) as f64, std::f64::consts::FRAC_PI_2)
            }));
            let want = by_definition(&boxes, &map, &on_route);
            let some = |f: fn(&(EgoAreaFlags, bool)) -> bool| want.iter().filter(|w| f(w)).count();
            // Each flag is both set and clear somewhere, so each shortcut is exercised.
            assert!(some(|f| f.1) > 10 && some(|f| !f.1) > 10 && some(|f| f.0.non_drivable_area) > 10, "{map:?}");
            assert!(some(|f| f.0.oncoming_traffic) > 10 && some(|f| !f.0.oncoming_traffic) > 10);
            let (exact_lanes, gridded_lanes) = (MultipleLanes::new(&map, None), MultipleLanes::new(&map, Some(&grid)));
            for chunk in boxes.chunks(41) {
                let w: Vec<EgoAreaFlags> = by_definition(chunk, &map, &on_route).iter().map(|w| w.0).collect();
                assert_eq!(ego_areas_exact(chunk, &map, &on_route), w);
                assert_eq!(ego_areas(chunk, &map, Some(&grid), &on_route), w);
            }
            for (b, w) in boxes.iter().zip(&want) {
                assert_eq!((exact_lanes.at(b), gridded_lanes.at(b)), (w.1, w.1), "{b:?}");
            }
        }
    }
}
