//! Ego progress (EP; NAVSIM `_calculate_progress` and the normalisation in `_aggregate_scores`, spec §1.5).
//!
//! Contract: rollout boxes + centerline → raw progress (the box centre's arc length at t = 40 minus at t = 0,
//! clipped at 0); normalisation over a set of proposals: r = raw·NC·DAC, R = max r; EP = r / R when R > 5 m,
//! else 1 where NC·DAC ≠ 0 and 0 where it is 0.

use sim::geometry::Polyline;

use crate::ego_box::EgoBox;

/// Below or at this best weighted progress, progress is not discriminative (`progress_distance_threshold`, m).
pub const PROGRESS_DISTANCE_THRESHOLD_M: f64 = 5.0;

/// Raw progress along the centerline, metres.
pub fn raw_progress_m(boxes: &[EgoBox], centerline: &Polyline) -> f64 {
    let (Some(first), Some(last)) = (boxes.first(), boxes.last()) else { return 0.0 };
    let s0 = centerline.project(&first.center);
    let s1 = centerline.project(&last.center);
    (s1 - s0).max(0.0)
}

/// EP for each proposal given its weighted progress `raw·mult` and its multiplier `mult` = NC·DAC.
pub fn normalised_progress(weighted_progress_m: &[f64], multiplier: &[f64]) -> Vec<f64> {
    let max = weighted_progress_m.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max > PROGRESS_DISTANCE_THRESHOLD_M {
        weighted_progress_m.iter().map(|r| r / max).collect()
    } else {
        multiplier.iter().map(|&m| if m == 0.0 { 0.0 } else { 1.0 }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_rules() {
        assert_eq!(normalised_progress(&[10.0, 5.0], &[1.0, 1.0]), vec![1.0, 0.5]);
        assert_eq!(normalised_progress(&[4.0, 0.0], &[1.0, 0.0]), vec![1.0, 0.0]);
        assert_eq!(normalised_progress(&[5.0, 2.0], &[1.0, 1.0]), vec![1.0, 1.0]);
    }
}
