//! The metrics of NAVSIM v1.1's PDM score, one module each, named as NAVSIM names them.
//!
//! | module | metric | NAVSIM | kind |
//! |---|---|---|---|
//! | [`nc`] | no at-fault collisions | `_calculate_no_at_fault_collision` | multiplicative {0, ½, 1} |
//! | [`dac`] | drivable area compliance | `_calculate_drivable_area_compliance` | multiplicative {0, 1} |
//! | [`ddc`] | driving direction compliance | `_calculate_driving_direction_compliance` | weight 0 in v1.1 |
//! | [`ep`] | ego progress (raw, then normalised over proposals) | `_calculate_progress` | weight 5 |
//! | [`ttc`] | time to collision within bound | `_calculate_ttc` | weight 5 |
//! | [`comfort`] | comfort (Savitzky–Golay signals in bounds) | `_calculate_is_comfortable` | weight 2 |
//!
//! **The contract.** Each metric is one function from the rollout's shared inputs (its [`EgoBox`](crate::ego_box::EgoBox)es,
//! the [`EgoAreaFlags`](crate::ego_area::EgoAreaFlags) per step, the scene) to one result type, and every result type
//! implements [`MetricResult`]: the metric's value for the rollout, the steps at which its events happened (what a
//! viewer marks), and the first of them. The per-step detail each metric keeps (collision events, off-road
//! steps, oncoming progress per step, …) is in its result's fields.

pub mod comfort;
pub mod dac;
pub mod ddc;
pub mod ep;
pub mod nc;
pub mod ttc;

/// What every metric's result provides.
pub trait MetricResult {
    /// The column NAVSIM's CSV gives this metric.
    const NAVSIM_COLUMN: &'static str;

    /// The metric's value for this rollout (EP: the raw progress in metres, before normalisation).
    fn value(&self) -> f64;

    /// The steps (0 … 40) at which the metric's events happened, ascending: at-fault contacts (NC), off-road
    /// states (DAC), oncoming states (DDC), the first violation (TTC). Empty for EP and comfort, which judge the
    /// rollout as a whole.
    fn event_steps(&self) -> Vec<usize>;

    /// The first event step, the one a viewer jumps to.
    fn first_event_step(&self) -> Option<usize> {
        self.event_steps().first().copied()
    }
}
