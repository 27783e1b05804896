//! The ego footprint at each simulated state (NAVSIM `pdm_array_representation`, spec §1.0).

use sim::geometry::{Point, Quad};
use sim::state::{idx, StateRow};
use sim::VehicleParameters;

/// Ego box corners (FL, RL, RR, FR) and centre for one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EgoBox {
    pub quad: Quad,
    pub center: Point,
    pub rear_axle: Point,
    pub heading: f64,
    /// hypot(vx, vy), m/s.
    pub speed_mps: f64,
}

impl EgoBox {
    /// Centre = rear axle + `rear_axle_to_center` along the heading; corners ± half length / half width.
    pub fn from_state(state: &StateRow, vehicle: &VehicleParameters) -> EgoBox {
        let h = state[idx::HEADING];
        let d = vehicle.rear_axle_to_center();
        let half_pi = std::f64::consts::FRAC_PI_2;
        // translate_lon_and_lat(rear_axle, h, d, 0): lat·cos(h + π/2) + lon·cos(h)
        let center = Point::new(
            state[idx::X] + (0.0 * (h + half_pi).cos() + d * h.cos()),
            state[idx::Y] + (0.0 * (h + half_pi).sin() + d * h.sin()),
        );
        EgoBox {
            quad: Quad::from_center(&center, h, vehicle.length(), vehicle.width),
            center,
            rear_axle: Point::new(state[idx::X], state[idx::Y]),
            heading: h,
            speed_mps: state[idx::VELOCITY_X].hypot(state[idx::VELOCITY_Y]),
        }
    }
}

/// The boxes of a whole rollout.
pub fn ego_boxes(states: &[StateRow], vehicle: &VehicleParameters) -> Vec<EgoBox> {
    states.iter().map(|s| EgoBox::from_state(s, vehicle)).collect()
}
