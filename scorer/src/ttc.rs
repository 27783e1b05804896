//! Time to collision within bound (TTC, weighted 5, {0, 1}; NAVSIM `_calculate_ttc`, spec §1.6).
//!
//! Contract: rollout boxes + ego-area flags + drivable map + observation → the first violating step and the score.
//! For each step t and offset k ∈ {0, 3, 6, 9} the ego box is shifted by speed·(cos h, sin h)·k·0.1 s and compared
//! with observation frame t + k. A contact counts when the object is ahead (30° cone), or not behind while the ego
//! is in multiple lanes, off the drivable area or inside an intersection; otherwise the track is ignored from then on.

use std::collections::HashSet;

use nalgebra::Vector2;
use sim::drivable_map::{DrivableMap, MapLayer};
use sim::observation::Observation;

use crate::ego_area::EgoAreaFlags;
use crate::ego_box::EgoBox;
use crate::relative_angle::{is_agent_ahead, is_agent_behind};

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
    map: &DrivableMap,
    observation: &Observation,
    dt_s: f64,
) -> TtcResult {
    let mut ignored: HashSet<usize> = HashSet::new();
    let mut score: f64 = 1.0;
    let mut first: Option<usize> = None;
    let mut first_offset = None;
    for (t, ego) in boxes.iter().enumerate() {
        let (s, c) = ego.heading.sin_cos();
        let dxy = Vector2::new(c * ego.speed_mps, s * ego.speed_mps);
        let mut in_intersection: Option<bool> = None;
        for k in OFFSETS_STEPS {
            let Some(frame) = observation.frames.get(t + k) else { continue };
            let delta_t = k as f64 * dt_s;
            let quad = ego.quad.translated(&(dxy * delta_t));
            let aabb = quad.aabb();
            for ob in frame {
                if !ob.aabb.intersects(&aabb) || !quad.intersects(&ob.quad) {
                    continue;
                }
                let track = &observation.tracks[ob.track];
                if track.token.contains("red_light") || ignored.contains(&ob.track) || ego.speed_mps < STOPPED_SPEED_MPS
                {
                    continue;
                }
                let bad_area = areas[t].multiple_lanes || areas[t].non_drivable_area;
                let ahead = is_agent_ahead(&ego.rear_axle, ego.heading, &ob.centroid);
                let violation = ahead || {
                    let special = bad_area
                        || *in_intersection
                            .get_or_insert_with(|| map.is_in_layer(&ego.rear_axle, MapLayer::Intersection));
                    special && !is_agent_behind(&ego.rear_axle, ego.heading, &ob.centroid)
                };
                if violation {
                    score = 0.0;
                    if first.is_none() {
                        first = Some(t);
                        first_offset = Some(k);
                    }
                } else {
                    ignored.insert(ob.track);
                }
            }
        }
    }
    TtcResult { score, first_violation_step: first, first_violation_offset: first_offset }
}
