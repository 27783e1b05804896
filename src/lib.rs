//! # s2sim — simulation-in-the-loop evaluation of driving planners, NAVSIM v1.1 compatible
//!
//! The library behind the `s2sim` binary: [`evaluate`] turns a scenario into scored rows, [`report`] writes them.
//! The simulator lives in the `sim` crate, the metrics in `scorer`, the planners in `planner`.

pub mod bench;
pub mod compare;
pub mod convert;
pub mod evaluate;
pub mod html_report;
pub mod inputs;
pub mod navsim_bench;
pub mod navsim_cache;
pub mod navsim_csv;
pub mod plan;
pub mod progress;
#[cfg(feature = "reactive")]
pub mod reactive;
pub mod reference_cache;
pub mod render;
pub mod report;
pub mod run;
pub mod stress;
pub mod submission;
pub mod train;
pub mod train_s2planner;
pub mod viewer;
pub mod vocabulary;
