//! No at-fault collisions (NC, multiplicative, {0, 0.5, 1}; NAVSIM `_calculate_no_at_fault_collision`, spec §1.2).
//!
//! Contract: rollout boxes + ego-area flags + observation → per-step at-fault events and the score. A track that
//! touches the ego without fault is ignored from then on ("counts only once per track").

use std::collections::HashSet;

use sim::observation::Observation;

use crate::ego_area::EgoAreaFlags;
use crate::ego_box::EgoBox;
use crate::relative_angle::is_agent_behind;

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

/// Computes NC.
pub fn no_at_fault_collisions(boxes: &[EgoBox], areas: &[EgoAreaFlags], observation: &Observation) -> CollisionResult {
    let mut ignored: HashSet<usize> = HashSet::new();
    let mut score: f64 = 1.0;
    let mut first = None;
    let mut events = Vec::new();
    for (t, ego) in boxes.iter().enumerate() {
        let Some(frame) = observation.frames.get(t) else { break };
        let ego_aabb = ego.quad.aabb();
        for ob in frame {
            if !ob.aabb.intersects(&ego_aabb) || !ego.quad.intersects(&ob.quad) {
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
            } else if is_agent_behind(&ego.rear_axle, ego.heading, &ob.centroid) {
                CollisionType::ActiveRear
            } else if ob.quad.intersects_segment(&ego.quad.corners[0], &ego.quad.corners[3]) {
                CollisionType::ActiveFront
            } else {
                CollisionType::ActiveLateral
            };
            let bad_area = areas[t].multiple_lanes || areas[t].non_drivable_area;
            let at_fault = matches!(kind, CollisionType::ActiveFront | CollisionType::StoppedTrack)
                || (bad_area && kind == CollisionType::ActiveLateral);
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
