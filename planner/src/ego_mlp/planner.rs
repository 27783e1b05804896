//! `ego-mlp` as a [`Planner`]: a loaded checkpoint behind a lock, batched prediction.

use super::*;

/// `ego-mlp` as a [`Planner`]: agent input only (ego history, velocity, acceleration, command). libtorch tensors
/// are not `Sync`, so the model sits behind a mutex; [`Planner::plan_batch`] runs one batched forward.
pub struct EgoMlpPlanner {
    model: Mutex<EgoMlp>,
    checkpoint: PathBuf,
}

impl EgoMlpPlanner {
    pub fn load(checkpoint: &Path) -> Result<Self, EgoMlpError> {
        Ok(EgoMlpPlanner { model: Mutex::new(EgoMlp::load(checkpoint)?), checkpoint: checkpoint.into() })
    }
    pub fn from_model(model: EgoMlp) -> Self {
        EgoMlpPlanner { model: Mutex::new(model), checkpoint: PathBuf::new() }
    }
    pub fn checkpoint(&self) -> &Path {
        &self.checkpoint
    }
    /// Runs `f` on the model.
    pub fn with_model<T>(&self, f: impl FnOnce(&EgoMlp) -> T) -> T {
        f(&self.model.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

fn to_trajectory(row: &[f32; OUTPUT_DIM]) -> Trajectory {
    let poses = (0..NUM_POSES)
        .map(|k| {
            Pose2::new(row[3 * k] as f64, row[3 * k + 1] as f64, sim::angle::normalize_angle(row[3 * k + 2] as f64))
        })
        .collect();
    Trajectory { interval_length_s: INTERVAL_LENGTH_S, poses }
}

impl Planner for EgoMlpPlanner {
    fn name(&self) -> &str {
        NAME
    }

    fn plan(&self, input: &PlannerInput) -> Result<Trajectory, PlanError> {
        let row = self.with_model(|m| m.predict(&[features(input)]));
        Ok(to_trajectory(&row[0]))
    }

    fn plan_batch(&self, inputs: &[PlannerInput]) -> Vec<Result<Trajectory, PlanError>> {
        let rows: Vec<[f32; INPUT_DIM]> = inputs.iter().map(features).collect();
        self.with_model(|m| m.predict(&rows)).iter().map(|r| Ok(to_trajectory(r))).collect()
    }
}

/// The expert trajectory of a sample as poses (for tests and reports).
pub fn target_trajectory(s: &Sample) -> Trajectory {
    to_trajectory(&s.target)
}
