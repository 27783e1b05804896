//! Ego-area flags per step (NAVSIM `_calculate_ego_area`, spec §1.1), shared by NC, DAC, DDC and TTC.
//!
//! Contract: rollout boxes + drivable map → per step `[multiple_lanes, non_drivable_area, oncoming_traffic]`.
//! Point tests are strict (`shapely.vectorized.contains`): a corner on a boundary is outside.

use sim::drivable_map::DrivableMap;

use crate::ego_box::EgoBox;

/// Flags of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EgoAreaFlags {
    /// Corners in more than one lane polygon and no single lane holding all four.
    pub multiple_lanes: bool,
    /// Fewer than four corners inside some drivable polygon (roadblock, intersection, car park).
    pub non_drivable_area: bool,
    /// The centre in no on-route lane polygon.
    pub oncoming_traffic: bool,
}

/// Computes the flags for every step of a rollout; `on_route[i]` tells whether drivable entry i is an on-route lane.
pub fn ego_areas(boxes: &[EgoBox], map: &DrivableMap, on_route: &[bool]) -> Vec<EgoAreaFlags> {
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
    let near: Vec<usize> =
        (0..map.entries.len()).filter(|&i| map.entries[i].polygon.aabb().intersects(&rollout)).collect();
    boxes
        .iter()
        .map(|b| {
            let corners = &b.quad.corners;
            let aabb = b.quad.aabb();
            let mut lanes_touched = 0usize;
            let mut some_lane_has_all = false;
            let mut corner_drivable = [false; 4];
            let mut center_on_route = false;
            for &i in &near {
                let e = &map.entries[i];
                let is_lane = e.layer.is_lane();
                let drivable = e.layer.is_drivable();
                let pa = e.polygon.aabb();
                let box_overlaps = pa.intersects(&aabb);
                if is_lane && box_overlaps {
                    let inside = corners.iter().filter(|c| e.polygon.contains_point(c)).count();
                    if inside > 0 {
                        lanes_touched += 1;
                    }
                    if inside == 4 {
                        some_lane_has_all = true;
                    }
                }
                if drivable && box_overlaps {
                    for (k, c) in corners.iter().enumerate() {
                        if !corner_drivable[k] && e.polygon.contains_point(c) {
                            corner_drivable[k] = true;
                        }
                    }
                }
                if is_lane && on_route[i] && !center_on_route && e.polygon.contains_point(&b.center) {
                    center_on_route = true;
                }
            }
            EgoAreaFlags {
                multiple_lanes: lanes_touched > 1 && !some_lane_has_all,
                non_drivable_area: corner_drivable.iter().filter(|&&x| x).count() < 4,
                oncoming_traffic: !center_on_route,
            }
        })
        .collect()
}
