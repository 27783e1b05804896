//! `s2planner` as a [`Planner`]: agent input only (the three front views — rendered when the scene has no
//! images — the ego history, velocity, acceleration and command). libtorch tensors are not `Sync`, so the model
//! sits behind a mutex; [`Planner::plan_batch`] runs batched forwards.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use sim::scenario::Trajectory;
use sim::Pose2;

use crate::interface::{PlanError, Planner, PlannerInput, INTERVAL_LENGTH_S, NUM_POSES};

use super::input::{batch_of, model_input, SceneInput};
use super::model::{S2Planner, S2PlannerError, NAME};

/// Scenes per forward pass in [`Planner::plan_batch`].
pub const PLAN_BATCH: usize = 8;

pub struct S2PlannerPlanner {
    model: Mutex<S2Planner>,
    checkpoint: PathBuf,
}

impl S2PlannerPlanner {
    pub fn load(checkpoint: &Path) -> Result<Self, S2PlannerError> {
        Self::load_on(checkpoint, tch::Device::Cpu)
    }

    /// [`Self::load`] with the model on `device`.
    pub fn load_on(checkpoint: &Path, device: tch::Device) -> Result<Self, S2PlannerError> {
        let model = S2Planner::load_on(checkpoint, device)?;
        Ok(S2PlannerPlanner { model: Mutex::new(model), checkpoint: checkpoint.into() })
    }

    pub fn from_model(model: S2Planner) -> Self {
        S2PlannerPlanner { model: Mutex::new(model), checkpoint: PathBuf::new() }
    }

    pub fn checkpoint(&self) -> &Path {
        &self.checkpoint
    }

    /// Runs `f` on the model.
    pub fn with_model<T>(&self, f: impl FnOnce(&S2Planner) -> T) -> T {
        f(&self.model.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

/// A 24-number row (x, y, ψ per waypoint) as a trajectory.
pub fn to_trajectory(row: &[f32; 24]) -> Trajectory {
    let poses = (0..NUM_POSES)
        .map(|k| {
            Pose2::new(row[3 * k] as f64, row[3 * k + 1] as f64, sim::angle::normalize_angle(row[3 * k + 2] as f64))
        })
        .collect();
    Trajectory { interval_length_s: INTERVAL_LENGTH_S, poses }
}

impl Planner for S2PlannerPlanner {
    fn name(&self) -> &str {
        NAME
    }

    fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError> {
        self.plan_batch(std::slice::from_ref(input)).pop().expect("one result per input")
    }

    fn plan_batch(&self, inputs: &[PlannerInput]) -> Vec<Result<Trajectory, PlanError>> {
        self.with_model(|m| {
            let prepared: Vec<Result<SceneInput, PlanError>> =
                inputs.iter().map(|i| model_input(i, m.config())).collect();
            let ok: Vec<(usize, &SceneInput)> =
                prepared.iter().enumerate().filter_map(|(i, r)| r.as_ref().ok().map(|s| (i, s))).collect();
            let mut out: Vec<Option<Result<Trajectory, PlanError>>> =
                prepared.iter().map(|r| r.as_ref().err().map(|e| Err(e.clone()))).collect();
            for chunk in ok.chunks(PLAN_BATCH) {
                let scenes: Vec<&SceneInput> = chunk.iter().map(|(_, s)| *s).collect();
                let rows = m.plan(&batch_of(&scenes));
                for ((i, _), row) in chunk.iter().zip(rows) {
                    out[*i] = Some(Ok(to_trajectory(&row)));
                }
            }
            out.into_iter().map(|r| r.expect("every input has a result")).collect()
        })
    }
}
