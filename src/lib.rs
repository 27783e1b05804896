//! # s2sim — simulation-in-the-loop evaluation of driving planners, NAVSIM v1.1 compatible
//!
//! The `s2sim` command line's own modules (one per subcommand that is not plain scoring: bench, compare, convert,
//! report pages, rendering, stress runs, training, the viewer). The pipeline itself — scenes in, scored rows out —
//! is the library crate `s2sim-eval`, re-exported here under the same module names ([`evaluate`], [`run`],
//! [`report`], …); the simulator lives in `sim`, the metrics in `scorer`, the planners in `planner`.

pub use s2sim_eval::EvalError;
pub use s2sim_eval::{
    evaluate, inputs, navsim_cache, navsim_csv, plan, progress, reference_cache, report, run, scene_cache, submission,
    vocabulary,
};

pub mod bench;
pub mod compare;
pub mod convert;
pub mod html_report;
pub mod navsim_bench;
pub mod plan_cmd;
#[cfg(feature = "reactive")]
pub mod reactive;
pub mod render;
pub mod split_cmd;
pub mod stress;
pub mod train;
pub mod train_s2planner;
pub mod viewer;
