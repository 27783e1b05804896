//! Time to collision within bound (TTC, weighted 5, {0, 1}; NAVSIM `_calculate_ttc`, spec §1.6).
//!
//! Contract: rollout boxes + ego-area flags + drivable map + observation → the first violating step and the score.
//! For each step t and offset k ∈ {0, 3, 6, 9} the ego box is shifted by speed·(cos h, sin h)·k·0.1 s and compared
//! with observation frame t + k. A contact counts when the object is ahead (30° cone), or not behind while the ego
//! is in multiple lanes, off the drivable area or inside an intersection; otherwise the track is ignored from then on.

use std::collections::HashSet;

use nalgebra::Vector2;
use sim::drivable_map::{DrivableMap, MapLayer};
use sim::geometry::{Aabb, Quad};
use sim::observation::Observation;

use crate::ego_area::{EgoAreaFlags, MultipleLanes};
use crate::ego_box::EgoBox;
use crate::metrics::nc::union_aabb;
use crate::metrics::MetricResult;
use crate::util::relative_angle::{is_agent_ahead, is_agent_behind, PoseSource};

/// Projection offsets in steps: `np.arange(0, 10, 3)`.
pub const OFFSETS_STEPS: [usize; 4] = [0, 3, 6, 9];
/// Below this ego speed (m/s) a contact is skipped (`stopped_speed_threshold`).
pub const STOPPED_SPEED_MPS: f64 = 5e-3;

/// TTC of one rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct TtcResult {
    pub score: f64,
    pub first_violation_step: Option<usize>,
    /// The (step, offset) of the first violation, for viewers.
    pub first_violation_offset: Option<usize>,
}

/// Computes TTC.
pub fn time_to_collision(
    boxes: &[EgoBox],
    areas: &[EgoAreaFlags],
    multiple_lanes: &MultipleLanes,
    map: &DrivableMap,
    observation: &Observation,
    dt_s: f64,
) -> TtcResult {
    let mut ignored: HashSet<usize> = HashSet::new();
    // The shift of every step and offset and the bounding box of the shifted ego box, computed once: the sweep
    // bounds the boxes of the steps that are tested (a standing ego's are not), the searches use them. The shifted
    // box's bounding box is the ego box's shifted (rounding is monotone, so the smallest corner coordinate stays the
    // smallest: the same bits); the shifted box itself is made only where some object box is near it.
    let projected: Vec<[(Vector2<f64>, Aabb); OFFSETS_STEPS.len()]> = boxes
        .iter()
        .map(|ego| {
            let (s, c) = ego.heading_sin_cos;
            let dxy = Vector2::new(c * ego.speed_mps, s * ego.speed_mps);
            let a = ego.quad.aabb();
            OFFSETS_STEPS.map(|k| {
                let d = dxy * (k as f64 * dt_s);
                let shifted = Aabb {
                    min: sim::geometry::Point::new(a.min.x + d.x, a.min.y + d.y),
                    max: sim::geometry::Point::new(a.max.x + d.x, a.max.y + d.y),
                };
                (d, shifted)
            })
        })
        .collect();
    // A standing ego skips every contact of its step, so such a step needs no box test at all.
    let tested = |t: &usize| !(boxes[*t].speed_mps < STOPPED_SPEED_MPS);
    let sweep = union_aabb((0..boxes.len()).filter(tested).flat_map(|t| projected[t].iter().map(|(_, a)| *a)));
    let query = observation.box_query(&sweep);
    // Each frame f is compared with up to four projected boxes (t + k = f); the frame's boxes meeting the union of
    // their bounding boxes are found once, and each (t, k) filters that short list. The same boxes in the same
    // (ascending) order as a search per (t, k): a box meeting a query box meets the union holding it.
    let mut frame_union: Vec<Option<Aabb>> = vec![None; observation.num_frames()];
    for t in (0..boxes.len()).filter(tested) {
        for (ki, k) in OFFSETS_STEPS.into_iter().enumerate() {
            if let Some(u) = frame_union.get_mut(t + k) {
                let a = projected[t][ki].1;
                *u = Some(u.map_or(a, |b| union_aabb([a, b].into_iter())));
            }
        }
    }
    // Frame f's list is `near[near_start[f]..near_start[f + 1]]`.
    let (mut near, mut near_start) = (Vec::new(), Vec::new());
    query.boxes_meeting_each(&frame_union, &mut near, &mut near_start);
    let mut meeting = Vec::new();
    for t in (0..boxes.len()).filter(tested) {
        let ego = &boxes[t];
        let mut in_intersection: Option<bool> = None;
        for (ki, k) in OFFSETS_STEPS.into_iter().enumerate() {
            if t + k >= observation.num_frames() {
                continue;
            }
            let (shift, quad_aabb) = &projected[t][ki];
            meeting.clear();
            // `near` holds the boxes of frame t + k met by the union of its queries, built by the search.
            let near_f = &near[near_start[t + k]..near_start[t + k + 1]];
            meeting.extend(
                near_f.iter().filter_map(|&i| observation.get(t + k, i)).filter(|b| b.aabb.intersects(quad_aabb)),
            );
            if meeting.is_empty() {
                continue;
            }
            let quad: Quad = ego.quad.translated(shift);
            for &ob in &meeting {
                if !quad.intersects_given_meeting_boxes(&ob.quad) {
                    continue;
                }
                let track = &observation.tracks[ob.track];
                if track.token.contains("red_light") || ignored.contains(&ob.track) {
                    continue;
                }
                // One reading of the pose for both tests, the same as NC's at this step.
                let source = PoseSource::at_step(t);
                let ahead = is_agent_ahead(&ego.rear_axle, ego.heading, &ob.centroid, source);
                let violation = ahead || {
                    let special = areas[t].non_drivable_area
                        || multiple_lanes.at(ego)
                        || *in_intersection
                            .get_or_insert_with(|| map.is_in_layer(&ego.rear_axle, MapLayer::Intersection));
                    special && !is_agent_behind(&ego.rear_axle, ego.heading, &ob.centroid, source)
                };
                if violation {
                    // The first violation settles all three fields: later ones change none of them (nor does the
                    // ignore set, which only ever skips contacts).
                    return TtcResult { score: 0.0, first_violation_step: Some(t), first_violation_offset: Some(k) };
                } else {
                    ignored.insert(ob.track);
                }
            }
        }
    }
    TtcResult { score: 1.0, first_violation_step: None, first_violation_offset: None }
}

impl MetricResult for TtcResult {
    const NAVSIM_COLUMN: &'static str = "time_to_collision_within_bound";

    fn value(&self) -> f64 {
        self.score
    }

    /// The first violating step (TTC stops counting there).
    fn event_steps(&self) -> Vec<usize> {
        self.first_violation_step.into_iter().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ego_box::ego_boxes;
    use crate::metrics::nc::tests::{one_object, straight_states, two_lanes_along};
    use sim::scenario::AgentKind;
    use sim::VehicleParameters;

    fn ttc(speed_mps: f64, obs: &Observation) -> TtcResult {
        let boxes = ego_boxes(&straight_states(speed_mps), &VehicleParameters::PACIFICA);
        let areas = vec![EgoAreaFlags::default(); boxes.len()];
        let map = DrivableMap::default();
        time_to_collision(&boxes, &areas, &MultipleLanes::new(&map, None), &map, obs, 0.1)
    }

    #[test]
    fn an_object_ahead_within_the_projection_is_a_violation_before_contact() {
        // Stopped vehicle, rear at 18 m; the ego front at 4.049 + 0.8·t m reaches it at t = 18 (see NC), and the
        // 0.9 s projection (+7.2 m) sees it from t = 9 (4.049 + 7.2 + 7.2 = 18.449 ≥ 18).
        let r = ttc(8.0, &one_object(AgentKind::Vehicle, 20.0, 0.0, 0.0));
        assert_eq!(r.score, 0.0);
        assert_eq!((r.first_violation_step, r.first_violation_offset), (Some(9), Some(9)));
        assert_eq!(r.first_event_step(), Some(9));
    }

    /// 41 states of an ego along heading `heading_rad` from the origin at `speed_mps`, and one vehicle in the
    /// ego's line, `start_m` along it at step 0, moving along it at `object_speed_mps`.
    fn line_scene(heading_rad: f64, speed_mps: f64, start_m: f64, object_speed_mps: f64) -> (Vec<EgoBox>, Observation) {
        let (s, c) = heading_rad.sin_cos();
        let states: Vec<_> = (0..41)
            .map(|i| {
                let mut st = [0.0; sim::state::idx::SIZE];
                let d = speed_mps * 0.1 * i as f64;
                st[sim::state::idx::X] = d * c;
                st[sim::state::idx::Y] = d * s;
                st[sim::state::idx::HEADING] = heading_rad;
                st[sim::state::idx::VELOCITY_X] = speed_mps;
                st
            })
            .collect();
        let frames = (0..51)
            .map(|f| {
                let d = start_m + object_speed_mps * 0.1 * f as f64;
                vec![sim::scenario::AgentBox {
                    id: "line".into(),
                    kind: AgentKind::Vehicle,
                    x: d * c,
                    y: d * s,
                    heading: heading_rad,
                    length: 4.0,
                    width: 2.0,
                    height: 1.5,
                    vx: object_speed_mps * c,
                    vy: object_speed_mps * s,
                }]
            })
            .collect();
        let obs = Observation::build(&sim::scenario::AgentFrames { dt_s: 0.1, frames });
        (ego_boxes(&states, &VehicleParameters::PACIFICA), obs)
    }

    /// An object dead ahead or dead behind: the dot product of the angle test is ±1 up to its last bit, and
    /// rounded past ±1 it would read "neither ahead nor behind". On simulated steps it is read geometrically, so
    /// the decisions do not turn with the scene's orientation, and NC and TTC agree (spec §1.2.1 in
    /// `util::relative_angle`).
    #[test]
    fn dead_ahead_and_dead_behind_decide_the_same_at_every_orientation() {
        let headings = (0..400).map(|i| -std::f64::consts::PI + i as f64 * 0.0157);
        for h in headings {
            // Driving into a slower vehicle dead ahead: at fault, and TTC sees it ahead before contact.
            let (boxes, obs) = line_scene(h, 10.0, 25.0, 2.0);
            let areas = vec![EgoAreaFlags::default(); boxes.len()];
            let map = DrivableMap::default();
            let lanes = MultipleLanes::new(&map, None);
            let nc = crate::metrics::nc::no_at_fault_collisions(&boxes, &areas, &lanes, &obs);
            let ttc = time_to_collision(&boxes, &areas, &lanes, &map, &obs, 0.1);
            assert_eq!((nc.score, ttc.score), (0.0, 0.0), "heading {h}: front collision");
            // Rear-ended in a bad area (multiple lanes) by a faster vehicle dead behind: behind for NC (not at
            // fault) and for TTC (no violation), whatever the rounding.
            let (boxes, obs) = line_scene(h, 2.0, -12.0, 9.0);
            let map = two_lanes_along(h);
            let lanes = MultipleLanes::new(&map, None);
            assert!(boxes.iter().all(|b| lanes.at(b)), "heading {h}: the ego straddles the two lanes");
            let nc = crate::metrics::nc::no_at_fault_collisions(&boxes, &areas, &lanes, &obs);
            let ttc = time_to_collision(&boxes, &areas, &lanes, &map, &obs, 0.1);
            assert!(!nc.events.is_empty(), "heading {h}: the rear vehicle reaches the ego");
            assert_eq!((nc.score, ttc.score), (1.0, 1.0), "heading {h}: rear-ended, events {:?}", nc.events);
        }
    }

    #[test]
    fn far_objects_behind_objects_and_a_standing_ego_pass() {
        assert_eq!(ttc(8.0, &one_object(AgentKind::Vehicle, 200.0, 0.0, 0.0)).score, 1.0);
        // Behind and not in a bad area: ignored (the track joins the ignore set).
        assert_eq!(ttc(1.0, &one_object(AgentKind::Vehicle, -2.5, 0.0, 1.0)).score, 1.0);
        // Ego speed below 5 mm/s: contacts skipped.
        assert_eq!(ttc(0.0, &one_object(AgentKind::Vehicle, 3.0, 0.0, 0.0)).score, 1.0);
    }
}
