//! Driving direction compliance (DDC; NAVSIM `_calculate_driving_direction_compliance`, spec §1.4). Weight 0 in
//! v1.1: computed and reported, not part of PDMS.
//!
//! Contract: rollout boxes + oncoming flags → per-step oncoming progress and the score: the largest sum of centre
//! displacement while oncoming over any 1 s window (11 samples) must stay below 2 m (1.0) or 6 m (0.5), else 0.

use crate::ego_area::EgoAreaFlags;
use crate::ego_box::EgoBox;
use crate::numpy_sum::pairwise_sum;

pub const HORIZON_S: f64 = 1.0;
pub const COMPLIANCE_THRESHOLD_M: f64 = 2.0;
pub const VIOLATION_THRESHOLD_M: f64 = 6.0;

/// DDC of one rollout and the worst window sum, metres.
pub fn driving_direction_compliance(boxes: &[EgoBox], areas: &[EgoAreaFlags], dt_s: f64) -> (f64, f64) {
    let n = boxes.len();
    let mut progress = vec![0.0; n];
    for t in 1..n {
        if areas[t].oncoming_traffic {
            let d = boxes[t].center - boxes[t - 1].center;
            progress[t] = (d.x * d.x + d.y * d.y).sqrt();
        }
    }
    let horizon = (HORIZON_S / dt_s) as usize;
    let worst =
        (0..n).map(|t| pairwise_sum(&progress[t.saturating_sub(horizon)..=t])).fold(f64::NEG_INFINITY, f64::max);
    let score = if worst < COMPLIANCE_THRESHOLD_M {
        1.0
    } else if worst < VIOLATION_THRESHOLD_M {
        0.5
    } else {
        0.0
    };
    (score, worst)
}
