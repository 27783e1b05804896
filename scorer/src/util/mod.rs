//! Numerical helpers that reproduce numpy / scipy / nuPlan rounding, shared by the metrics.

pub mod numpy_sum;
pub mod relative_angle;
pub mod savgol;
