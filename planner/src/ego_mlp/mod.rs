//! `ego-mlp`: the learned ego-state-only planner (feature `torch`; tch 0.26 on a CPU libtorch 2.13.0).
//!
//! The "ego-state-only control" the S²Planner paper asks for: no camera, no agents, no map. Input (20 numbers):
//! the last 4 ego poses at 2 Hz (t = −1.5 … 0 s) in the current ego frame (x, y, heading each; a shorter history
//! is padded with its oldest pose), the body-frame velocity (vx, vy) and acceleration (ax, ay), and the one-hot
//! driving command (left, straight, right, unknown; none = unknown). Output: 8 poses (x, y, heading) at 0.5 s in
//! the ego frame. An MLP with ReLU hidden layers; inputs are standardised and outputs de-standardised with the
//! training set's statistics, which the checkpoint stores. Trained with an L1 loss on the scene's `expert`
//! candidate (metres and radians), AdamW.
//!
//! # Checkpoint format
//!
//! One `.safetensors` file: float32 tensors `fc{i}.weight` `[out, in]` and `fc{i}.bias` `[out]` for
//! i = 0 … hidden_layers, and the safetensors header metadata key `s2sim` holding [`EgoMlpMeta`] as JSON
//! (`format` = [`CHECKPOINT_FORMAT`], dims, normalisation, training summary). Loading checks the format, the
//! dims against this build, every tensor's presence, dtype and shape, and that there are no others.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};
use sim::scenario::{DrivingCommand, Scenario, Trajectory};
use sim::Pose2;
use tch::{nn, nn::Module, nn::OptimizerConfig, Device, Kind, Tensor};

/// The tch crate this module is built on (for callers: thread settings, seeds).
pub use tch;

use crate::interface::{PlanError, Planner, PlannerInput, INTERVAL_LENGTH_S, NUM_POSES};

/// Registry name.
pub const NAME: &str = "ego-mlp";
/// `format` of the checkpoint metadata.
pub const CHECKPOINT_FORMAT: &str = "s2sim-ego-mlp/1";
/// Safetensors metadata key holding [`EgoMlpMeta`].
pub const META_KEY: &str = "s2sim";
/// Ego history poses used (t = −1.5, −1.0, −0.5, 0 s).
pub const HISTORY_POSES: usize = 4;
/// Input width.
pub const INPUT_DIM: usize = HISTORY_POSES * 3 + 4 + 4;
/// Output width (8 poses × (x, y, heading)).
pub const OUTPUT_DIM: usize = NUM_POSES * 3;

/// Names of the input features, in order.
pub fn input_feature_names() -> Vec<String> {
    let mut names = Vec::with_capacity(INPUT_DIM);
    for k in 0..HISTORY_POSES {
        let t = -0.5 * (HISTORY_POSES - 1 - k) as f64;
        for c in ["x", "y", "heading"] {
            names.push(format!("hist[t={t:+.1}s].{c}"));
        }
    }
    for n in ["vx", "vy", "ax", "ay", "cmd.left", "cmd.straight", "cmd.right", "cmd.unknown"] {
        names.push(n.to_string());
    }
    names
}

/// Errors of the learned planner: checkpoints, data, training.
#[derive(Debug, thiserror::Error)]
pub enum EgoMlpError {
    #[error("checkpoint {path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {path}: not a safetensors file: {message}")]
    NotSafetensors { path: PathBuf, message: String },
    #[error("checkpoint {path}: no `{META_KEY}` metadata in the safetensors header; not an s2sim ego-mlp checkpoint")]
    NoMetadata { path: PathBuf },
    #[error("checkpoint {path}: bad `{META_KEY}` metadata: {message}")]
    BadMetadata { path: PathBuf, message: String },
    #[error("checkpoint {path}: {}", crate::checkpoint_owner::wrong_planner_message(.written_by, NAME))]
    WrongPlanner { path: PathBuf, written_by: String },
    #[error("checkpoint {path}: {what} is {got}, this build expects {want}")]
    Mismatch { path: PathBuf, what: String, want: String, got: String },
    #[error("checkpoint {path}: missing tensor `{name}` (shape {shape:?}); it has: {available}")]
    MissingTensor { path: PathBuf, name: String, shape: Vec<usize>, available: String },
    #[error("checkpoint {path}: tensor `{name}` has shape {got:?} and dtype {dtype}, expected {want:?} and F32")]
    TensorShape { path: PathBuf, name: String, want: Vec<usize>, got: Vec<usize>, dtype: String },
    #[error("checkpoint {path}: unexpected tensor(s) {names}")]
    ExtraTensors { path: PathBuf, names: String },
    #[error("writing checkpoint {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("{0}")]
    Data(String),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

mod checkpoint;
mod features;
mod model;
mod planner;
mod train;

pub use checkpoint::*;
pub use features::*;
pub use model::*;
pub use planner::*;
pub use train::*;

#[cfg(test)]
mod tests;
