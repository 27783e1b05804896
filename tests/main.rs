//! The integration tests, one binary (modules below): black-box tests of the `s2sim` CLI and of the library
//! crates on the golden corpus, the real data and bad input. Modules gated on a feature say so in their first
//! line; `common` holds the shared helpers (where `../shared` is, the loud skip, temp folders, Rerun read-back).

mod bad_input;
mod common;
mod compare;
mod determinism;
mod first_hour;
mod fuzz;
mod golden_core;
mod golden_end_to_end;
mod golden_pdm_closed;
mod hardening;
mod learned_planners;
mod mcap_io;
mod mcap_python;
mod navsim_cache;
mod openscene;
mod planners;
mod python_api;
mod reactive;
mod reactive_rerun;
mod real_data;
mod reference_cache;
mod report;
mod scene_cache;
mod viewer;
mod viewer_disabled;
mod vocabulary;
