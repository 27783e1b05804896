//! Ego vehicle parameters (nuPlan `VehicleParameters`).

use serde::{Deserialize, Serialize};

/// Dimensions of the ego vehicle, all in metres. The reference point of the ego state is the rear axle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParameters {
    /// Full width of the body.
    pub width: f64,
    /// Rear axle to the front bumper.
    pub front_length: f64,
    /// Rear axle to the rear bumper.
    pub rear_length: f64,
    /// Rear axle to front axle.
    pub wheel_base: f64,
    /// Rear axle to the centre of gravity (unused by the scorer, kept for completeness).
    pub cog_position_from_rear_axle: f64,
    /// Body height.
    pub height: f64,
}

impl VehicleParameters {
    /// The nuPlan Chrysler Pacifica, NAVSIM's ego (NP `vehicle_parameters.py:125-138`).
    pub const PACIFICA: VehicleParameters = VehicleParameters {
        width: 1.1485 * 2.0,
        front_length: 4.049,
        rear_length: 1.127,
        wheel_base: 3.089,
        cog_position_from_rear_axle: 1.67,
        height: 1.777,
    };

    /// Bumper-to-bumper length.
    #[inline]
    pub fn length(&self) -> f64 {
        self.front_length + self.rear_length
    }

    /// Distance from the rear axle forward to the box centre: `length / 2 − rear_length`.
    #[inline]
    pub fn rear_axle_to_center(&self) -> f64 {
        self.length() / 2.0 - self.rear_length
    }

    /// Validates that every dimension is finite and positive.
    pub fn validate(&self) -> Result<(), VehicleError> {
        let fields = [
            ("width", self.width),
            ("front_length", self.front_length),
            ("rear_length", self.rear_length),
            ("wheel_base", self.wheel_base),
            ("height", self.height),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(VehicleError::NotPositive { field: name, value: v });
            }
        }
        if !self.cog_position_from_rear_axle.is_finite() {
            return Err(VehicleError::CogNotFinite);
        }
        Ok(())
    }
}

/// A vehicle dimension that cannot be simulated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum VehicleError {
    #[error("vehicle.{field} must be a positive finite number, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error("vehicle.cog_position_from_rear_axle must be finite")]
    CogNotFinite,
}

impl Default for VehicleParameters {
    fn default() -> Self {
        Self::PACIFICA
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacifica_center_offset() {
        let v = VehicleParameters::PACIFICA;
        assert!((v.rear_axle_to_center() - 1.461).abs() < 1e-12);
        assert!((v.length() - 5.176).abs() < 1e-12);
    }
}
