//! No at-fault collisions (NC, multiplicative, {0, 0.5, 1}; NAVSIM `_calculate_no_at_fault_collision`, spec §1.2).
//!
//! Contract: rollout boxes + ego-area flags (`multiple_lanes` read at lateral contacts) + observation → per-step
//! at-fault events and the score. A track that
//! touches the ego without fault is ignored from then on ("counts only once per track").

use std::collections::HashSet;

use sim::geometry::{Aabb, Point};
use sim::observation::Observation;

use crate::ego_area::{EgoAreaFlags, MultipleLanes};
use crate::ego_box::EgoBox;
use crate::metrics::MetricResult;
use crate::util::relative_angle::{is_agent_behind, PoseSource};

/// Ego speed at or below which a collision is the ego's `STOPPED_EGO` (m/s).
pub const STOPPED_EGO_SPEED_MPS: f64 = 0.05;

/// nuPlan collision types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CollisionType {
    StoppedEgo,
    StoppedTrack,
    ActiveFront,
    ActiveRear,
    ActiveLateral,
}

/// One ego–object contact.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionEvent {
    pub step: usize,
    pub track: usize,
    pub kind: CollisionType,
    pub at_fault: bool,
}

/// NC of one rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionResult {
    pub score: f64,
    /// First step of an at-fault collision.
    pub first_at_fault_step: Option<usize>,
    /// Every contact that was considered (not ignored), in order.
    pub events: Vec<CollisionEvent>,
}

/// The smallest box holding all of `boxes` (an empty, inverted box for none).
pub(crate) fn union_aabb(boxes: impl Iterator<Item = Aabb>) -> Aabb {
    boxes.fold(
        Aabb { min: Point::new(f64::INFINITY, f64::INFINITY), max: Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY) },
        |u, a| u.union(&a),
    )
}

/// Computes NC.
pub fn no_at_fault_collisions(
    boxes: &[EgoBox],
    areas: &[EgoAreaFlags],
    multiple_lanes: &MultipleLanes,
    observation: &Observation,
) -> CollisionResult {
    let mut ignored: HashSet<usize> = HashSet::new();
    let mut score: f64 = 1.0;
    let mut first = None;
    let mut events = Vec::new();
    let sweep = union_aabb(boxes.iter().map(|b| b.quad.aabb()));
    let query = observation.box_query(&sweep);
    // Each step's ego box against its frame (steps past the last frame have none).
    let steps = boxes.len().min(observation.num_frames());
    let queries: Vec<Option<Aabb>> = boxes[..steps].iter().map(|b| Some(b.quad.aabb())).collect();
    let (mut near, mut near_start) = (Vec::new(), Vec::new());
    query.boxes_meeting_each(&queries, &mut near, &mut near_start);
    for (t, ego) in boxes[..steps].iter().enumerate() {
        for ob in near[near_start[t]..near_start[t + 1]].iter().filter_map(|&i| observation.get(t, i)) {
            // `boxes_meeting_each` has checked the bounding boxes.
            if !ego.quad.intersects_given_meeting_boxes(&ob.quad) {
                continue;
            }
            let track = &observation.tracks[ob.track];
            if track.token.contains("red_light") || ignored.contains(&ob.track) {
                continue;
            }
            let kind = if ego.speed_mps <= STOPPED_EGO_SPEED_MPS {
                CollisionType::StoppedEgo
            } else if track.is_stopped() {
                CollisionType::StoppedTrack
            } else if is_agent_behind(&ego.rear_axle, ego.heading, &ob.centroid, PoseSource::at_step(t)) {
                CollisionType::ActiveRear
            } else if ob.quad.intersects_segment(&ego.quad.corners[0], &ego.quad.corners[3]) {
                CollisionType::ActiveFront
            } else {
                CollisionType::ActiveLateral
            };
            // A lateral contact is at fault in a bad area: several lanes under the ego, or off the drivable area.
            let at_fault = matches!(kind, CollisionType::ActiveFront | CollisionType::StoppedTrack)
                || (kind == CollisionType::ActiveLateral && (areas[t].non_drivable_area || multiple_lanes.at(ego)));
            if at_fault {
                let penalty = if track.kind.is_agent() { 0.0 } else { 0.5 };
                score = score.min(penalty);
                first.get_or_insert(t);
            } else {
                ignored.insert(ob.track);
            }
            events.push(CollisionEvent { step: t, track: ob.track, kind, at_fault });
        }
    }
    CollisionResult { score, first_at_fault_step: first, events }
}

impl MetricResult for CollisionResult {
    const NAVSIM_COLUMN: &'static str = "no_at_fault_collisions";

    fn value(&self) -> f64 {
        self.score
    }

    /// The steps of at-fault contacts.
    fn event_steps(&self) -> Vec<usize> {
        let mut steps: Vec<usize> = self.events.iter().filter(|e| e.at_fault).map(|e| e.step).collect();
        steps.dedup();
        steps
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::ego_box::ego_boxes;
    use sim::drivable_map::{DrivableEntry, DrivableMap, MapLayer};
    use sim::geometry::Polygon;
    use sim::scenario::{AgentBox, AgentFrames, AgentKind};
    use sim::state::{idx, StateRow};
    use sim::VehicleParameters;

    /// 41 states along +x from the origin at `speed_mps`.
    pub(crate) fn straight_states(speed_mps: f64) -> Vec<StateRow> {
        (0..41)
            .map(|i| {
                let mut s = [0.0; idx::SIZE];
                s[idx::X] = speed_mps * 0.1 * i as f64;
                s[idx::VELOCITY_X] = speed_mps;
                s
            })
            .collect()
    }

    /// One object, the same box in all 51 frames.
    pub(crate) fn one_object(kind: AgentKind, x: f64, y: f64, vx: f64) -> Observation {
        let b =
            AgentBox { id: "obj".into(), kind, x, y, heading: 0.0, length: 4.0, width: 2.0, height: 1.5, vx, vy: 0.0 };
        Observation::build(&AgentFrames { dt_s: 0.1, frames: vec![vec![b]; 51] })
    }

    /// Two lanes along the line through the origin at `heading_rad`, 3.5 m wide on either side of it, 100 m each
    /// way: an ego driving along that line straddles them (two corners in each), so it is in multiple lanes.
    pub(crate) fn two_lanes_along(heading_rad: f64) -> DrivableMap {
        let (s, c) = heading_rad.sin_cos();
        let at = |along: f64, across: f64| Point::new(along * c - across * s, along * s + across * c);
        let lane = |w0: f64, w1: f64| DrivableEntry {
            token: String::new(),
            layer: MapLayer::Lane,
            polygon: Polygon::new(vec![at(-100.0, w0), at(100.0, w0), at(100.0, w1), at(-100.0, w1)])
                .expect("a rectangle"),
            lane: None,
        };
        DrivableMap::new(vec![lane(-3.5, 0.0), lane(0.0, 3.5)])
    }

    fn nc_on(speed_mps: f64, obs: &Observation, areas: EgoAreaFlags, map: &DrivableMap) -> CollisionResult {
        let boxes = ego_boxes(&straight_states(speed_mps), &VehicleParameters::PACIFICA);
        no_at_fault_collisions(&boxes, &vec![areas; boxes.len()], &MultipleLanes::new(map, None), obs)
    }

    fn nc(speed_mps: f64, obs: &Observation, areas: EgoAreaFlags) -> CollisionResult {
        nc_on(speed_mps, obs, areas, &DrivableMap::default())
    }

    #[test]
    fn driving_into_a_stopped_vehicle_ahead_is_at_fault() {
        // Ego front bumper reaches x = 1.461 + 2.588 + 8·t; the vehicle's rear is at 20 − 2 = 18 m.
        let r = nc(8.0, &one_object(AgentKind::Vehicle, 20.0, 0.0, 0.0), EgoAreaFlags::default());
        assert_eq!(r.score, 0.0);
        assert_eq!(r.events[0].kind, CollisionType::StoppedTrack);
        let first = r.first_event_step().expect("a collision");
        // 4.049 + 0.8·t ≥ 18 first at t = 18 (14.4 + 4.049 = 18.449).
        assert_eq!(first, 18);
    }

    #[test]
    fn a_static_object_costs_half() {
        let r = nc(8.0, &one_object(AgentKind::TrafficCone, 20.0, 0.0, 0.0), EgoAreaFlags::default());
        assert_eq!(r.score, 0.5);
    }

    #[test]
    fn stopped_ego_and_rear_contacts_are_not_at_fault_and_counted_once() {
        // The ego stands still; a moving vehicle overlaps it: STOPPED_EGO, not at fault, then ignored.
        let r = nc(0.0, &one_object(AgentKind::Vehicle, 1.0, 0.0, 3.0), EgoAreaFlags::default());
        assert_eq!(r.score, 1.0);
        assert_eq!(r.events.len(), 1);
        assert_eq!(r.events[0].kind, CollisionType::StoppedEgo);
        // A moving vehicle right behind the rear axle, the ego moving: ACTIVE_REAR.
        let r = nc(1.0, &one_object(AgentKind::Vehicle, -2.5, 0.0, 1.0), EgoAreaFlags::default());
        assert_eq!((r.score, r.events[0].kind), (1.0, CollisionType::ActiveRear));
        assert!(r.event_steps().is_empty());
    }

    #[test]
    fn lateral_contacts_are_at_fault_only_in_a_bad_area() {
        // A moving vehicle beside the ego, overlapping its side but not its front bumper.
        let obs = one_object(AgentKind::Vehicle, 1.5, 1.9, 8.0);
        let ok = nc(8.0, &obs, EgoAreaFlags::default());
        assert_eq!((ok.score, ok.events[0].kind), (1.0, CollisionType::ActiveLateral));
        // In multiple lanes (the ego straddles two), or off the drivable area.
        let bad = nc_on(8.0, &obs, EgoAreaFlags::default(), &two_lanes_along(0.0));
        assert_eq!(bad.score, 0.0);
        let bad = nc(8.0, &obs, EgoAreaFlags { non_drivable_area: true, ..Default::default() });
        assert_eq!(bad.score, 0.0);
    }
}
