//! # s2sim-eval — the evaluation pipeline as a library
//!
//! Everything between scene files and scored rows, used by the `s2sim` CLI (a thin layer over this crate) and by
//! the Python package. The dependency direction is `sim ← scorer ← planner ← s2sim-eval ← {s2sim CLI, python}`.
//!
//! | step | API |
//! |---|---|
//! | find and load scenes (files, folders, MCAP logs, JSON lines) | [`inputs::collect`], [`inputs::load_all`] |
//! | prepare a scene once, score many trajectories against it | [`evaluate::evaluate_scene`], [`evaluate::scene_rows`]; many proposals: [`vocabulary::plan_scene`] then [`vocabulary::score_planned`] |
//! | batch over files, in input order, on a rayon pool | [`run::score_inputs`], [`run::score_paths`] |
//! | the EP reference (PDM-Closed) cached across runs | [`reference_cache::ReferenceCache`] |
//! | scene files cached in binary across runs (no JSON parsing) | [`scene_cache::SceneCache`] (inside the reference cache's folder) |
//! | planners and submissions as candidates | [`plan`], [`submission`] |
//! | NAVSIM's metric caches and its result CSV | [`navsim_cache`], [`navsim_csv`] |
//! | rows out (CSV, JSON) | [`report::render`] |
//! | why a row is invalid | [`EvalError`] (its `Display` is the row's message) |
//!
//! # Examples
//!
//! ```no_run
//! // Score every scene of a folder with its own candidates, on all cores, and print the CLI's CSV.
//! let rows = s2sim_eval::run::score_paths(&["scenarios/scenes".into()], 0).unwrap();
//! print!("{}", s2sim_eval::report::render(&rows, s2sim_eval::report::Format::Csv));
//! ```

pub mod camera_image;
mod error;
pub mod evaluate;
pub mod inputs;
pub mod navsim_cache;
pub mod navsim_csv;
pub mod plan;
pub mod progress;
pub mod reference_cache;
pub mod report;
pub mod run;
pub mod scene_cache;
pub mod submission;
pub mod vocabulary;

pub use error::EvalError;
