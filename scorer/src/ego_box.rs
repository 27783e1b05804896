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
    /// `heading.sin_cos()`, computed once for the box and for TTC's projections.
    pub heading_sin_cos: (f64, f64),
    /// hypot(vx, vy), m/s.
    pub speed_mps: f64,
}

impl EgoBox {
    /// Centre = rear axle + `rear_axle_to_center` along the heading; corners ± half length / half width.
    pub fn from_state(state: &StateRow, vehicle: &VehicleParameters) -> EgoBox {
        EgoBox::from_state_given(state, state[idx::HEADING].sin_cos(), vehicle)
    }

    /// [`EgoBox::from_state`] given `state[HEADING].sin_cos()` (the simulator's, [`sim::simulator::Rollout`]).
    pub fn from_state_given(state: &StateRow, (s, c): (f64, f64), vehicle: &VehicleParameters) -> EgoBox {
        let h = state[idx::HEADING];
        let d = vehicle.rear_axle_to_center();
        let half_pi = std::f64::consts::FRAC_PI_2;
        // The same sines and cosines for the centre and the corners (Quad::from_center's), computed once.
        let (sl, cl) = (h + half_pi).sin_cos();
        // translate_lon_and_lat(rear_axle, h, d, 0): lat·cos(h + π/2) + lon·cos(h)
        let center = Point::new(state[idx::X] + (0.0 * cl + d * c), state[idx::Y] + (0.0 * sl + d * s));
        EgoBox {
            quad: Quad::from_center_turned(&center, (s, c), (sl, cl), vehicle.length(), vehicle.width),
            center,
            rear_axle: Point::new(state[idx::X], state[idx::Y]),
            heading: h,
            heading_sin_cos: (s, c),
            speed_mps: sim::hypot::hypot(state[idx::VELOCITY_X], state[idx::VELOCITY_Y]),
        }
    }
}

/// The boxes of a whole rollout.
pub fn ego_boxes(states: &[StateRow], vehicle: &VehicleParameters) -> Vec<EgoBox> {
    states.iter().map(|s| EgoBox::from_state(s, vehicle)).collect()
}

/// [`ego_boxes`] given each state's `heading.sin_cos()` (`heading_sin_cos[k]` for `states[k]`).
pub fn ego_boxes_given(
    states: &[StateRow],
    heading_sin_cos: &[(f64, f64)],
    vehicle: &VehicleParameters,
) -> Vec<EgoBox> {
    states.iter().zip(heading_sin_cos).map(|(s, &sc)| EgoBox::from_state_given(s, sc, vehicle)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The box from sines and cosines computed once equals NAVSIM's formula written out (separate `cos`/`sin`
    /// calls for the centre, `Quad::from_center` for the corners) bit for bit.
    #[test]
    fn shared_sines_give_the_formula_bit_for_bit() {
        let vehicle = VehicleParameters::PACIFICA;
        let mut seed = 0x5eed_u64;
        for _ in 0..2000 {
            let mut next = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (seed >> 11) as f64 / (1u64 << 53) as f64
            };
            let mut state: StateRow = [0.0; idx::SIZE];
            state[idx::X] = 664_000.0 + next() * 1e3;
            state[idx::Y] = 3_997_000.0 + next() * 1e3;
            state[idx::HEADING] = (next() - 0.5) * 20.0;
            state[idx::VELOCITY_X] = next() * 20.0;
            let b = EgoBox::from_state(&state, &vehicle);
            let h = state[idx::HEADING];
            let (d, half_pi) = (vehicle.rear_axle_to_center(), std::f64::consts::FRAC_PI_2);
            let center = Point::new(
                state[idx::X] + (0.0 * (h + half_pi).cos() + d * h.cos()),
                state[idx::Y] + (0.0 * (h + half_pi).sin() + d * h.sin()),
            );
            let quad = Quad::from_center(&center, h, vehicle.length(), vehicle.width);
            let bits = |p: &Point| (p.x.to_bits(), p.y.to_bits());
            assert_eq!(bits(&b.center), bits(&center));
            assert_eq!(b.quad.corners.map(|p| bits(&p)), quad.corners.map(|p| bits(&p)));
            assert_eq!(b.heading_sin_cos, h.sin_cos());
        }
    }
}
