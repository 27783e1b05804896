//! `s2sim stress`: planners closed loop in reactive traffic (highway-env through pyo3, feature `reactive`).
//!
//! The arguments live here so the command exists in every build; without `--features reactive` it says how to
//! get it. The loop itself is [`crate::reactive`].

use std::path::PathBuf;

/// Arguments of `s2sim stress`.
#[derive(clap::Args, Clone, Debug)]
pub struct StressArgs {
    /// highway-env environment(s): highway, merge, roundabout, intersection.
    #[arg(long = "env", required = true, num_args = 1..)]
    pub envs: Vec<String>,
    /// Planner (constant-velocity, pdm-closed, …).
    #[arg(long, default_value = "pdm-closed")]
    pub planner: String,
    /// Episodes per (environment, density, aggressiveness) cell; episode e uses seed `seed + e`.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Base seed (same seed, same numbers).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Traffic density multipliers to sweep (1 = the environment's default traffic).
    #[arg(long, num_args = 1.., default_values_t = vec![1.0])]
    pub density: Vec<f64>,
    /// IDM/MOBIL aggressiveness levels in [0, 1] to sweep (0 = highway-env's defaults; 1 = 40 % of the time gap
    /// and jam distance, twice the comfort acceleration, eager lane changes).
    #[arg(long, num_args = 1.., default_values_t = vec![0.0])]
    pub aggressiveness: Vec<f64>,
    /// Episode length in 0.1 s steps.
    #[arg(long, default_value_t = 120)]
    pub steps: usize,
    /// Replanning rate, Hz (10 / rate must be a whole number of 0.1 s steps).
    #[arg(long, default_value_t = 2.0)]
    pub replan_hz: f64,
    /// Write the per-episode CSV here (atomically) instead of to stdout; the summary table goes to stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write a Rerun recording of every episode that ran to this file: lanes, other vehicles, the executed
    /// ego, the planner's trajectory at each replanning step and the metric events, on the `sim_time` timeline
    /// (needs a build with `--features "reactive viewer"`).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
}

/// Runs `s2sim stress`; `Ok(false)` when some episode ended in an error row.
#[cfg(feature = "reactive")]
pub fn run_stress(args: &StressArgs) -> anyhow::Result<bool> {
    crate::reactive::run_stress(args)
}

/// Runs `s2sim stress`; this build has no Python side.
#[cfg(not(feature = "reactive"))]
pub fn run_stress(_args: &StressArgs) -> anyhow::Result<bool> {
    anyhow::bail!(
        "s2sim was built without the `reactive` feature; run `bash scripts/setup.sh` and rebuild with \
         `cargo build --release --features reactive`"
    )
}
