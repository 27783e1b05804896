//! The 20 input numbers of a scene, training samples, and the split by log.

use super::*;

/// The 20 input numbers of one scene as the planner sees it.
pub fn features(input: &PlannerInput) -> [f32; INPUT_DIM] {
    let hist = input.ego_history_local();
    let mut poses: Vec<Pose2> = hist.iter().rev().take(HISTORY_POSES).rev().copied().collect();
    if poses.is_empty() {
        poses.push(Pose2::new(0.0, 0.0, 0.0));
    }
    while poses.len() < HISTORY_POSES {
        poses.insert(0, poses[0]);
    }
    let mut f = [0f32; INPUT_DIM];
    for (k, p) in poses.iter().enumerate() {
        f[3 * k] = p.x as f32;
        f[3 * k + 1] = p.y as f32;
        f[3 * k + 2] = p.heading as f32;
    }
    let e = input.ego();
    let o = 3 * HISTORY_POSES;
    f[o] = e.vx_mps as f32;
    f[o + 1] = e.vy_mps as f32;
    f[o + 2] = e.ax_mps2 as f32;
    f[o + 3] = e.ay_mps2 as f32;
    let cmd = match input.driving_command() {
        Some(DrivingCommand::Left) => 0,
        Some(DrivingCommand::Straight) => 1,
        Some(DrivingCommand::Right) => 2,
        Some(DrivingCommand::Unknown) | None => 3,
    };
    f[o + 4 + cmd] = 1.0;
    f
}

/// One training example: a scene's features and its expert trajectory.
#[derive(Clone, Debug)]
pub struct Sample {
    pub token: String,
    /// The split key: the scene's `log_id`, or `token:<token>` for a scene without one.
    pub log: String,
    pub features: [f32; INPUT_DIM],
    pub target: [f32; OUTPUT_DIM],
}

/// Why a scene gives no training sample.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SampleError {
    #[error("scene `{0}` has no `expert` candidate")]
    NoExpert(String),
    #[error("scene `{token}`: expert has {poses} poses at {interval_s} s, need {NUM_POSES} at {INTERVAL_LENGTH_S} s")]
    ExpertShape { token: String, poses: usize, interval_s: f64 },
}

/// The sample of a scene: its agent-view features and its `expert` candidate (8 poses at 0.5 s). Errors name what
/// is missing.
pub fn sample_from(scenario: &Scenario) -> Result<Sample, SampleError> {
    let expert = scenario
        .candidates
        .iter()
        .find(|c| c.name == crate::baselines::EXPERT_CANDIDATE)
        .ok_or_else(|| SampleError::NoExpert(scenario.token.clone()))?;
    let t = &expert.trajectory;
    if t.poses.len() != NUM_POSES || (t.interval_length_s - INTERVAL_LENGTH_S).abs() > 1e-9 {
        return Err(SampleError::ExpertShape {
            token: scenario.token.clone(),
            poses: t.poses.len(),
            interval_s: t.interval_length_s,
        });
    }
    let mut target = [0f32; OUTPUT_DIM];
    for (k, p) in t.poses.iter().enumerate() {
        target[3 * k] = p.x as f32;
        target[3 * k + 1] = p.y as f32;
        target[3 * k + 2] = p.heading as f32;
    }
    Ok(Sample {
        token: scenario.token.clone(),
        log: scenario.log_id.clone().unwrap_or_else(|| format!("token:{}", scenario.token)),
        features: features(&PlannerInput::agent_view(scenario)),
        target,
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Split
// ---------------------------------------------------------------------------------------------------------------

/// The seeded generator (shared with the rest of the project).
pub use sim::rng::SplitMix64;

/// A log-disjoint train/validation split (written next to the checkpoint as `*.split.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub schema: String,
    /// What the split is disjoint on.
    pub key: String,
    pub seed: u64,
    /// Requested fraction of scenes in validation; `val_scenes / (train + val)` is the achieved one.
    pub val_fraction: f64,
    pub train_logs: Vec<String>,
    pub val_logs: Vec<String>,
    pub train_tokens: Vec<String>,
    pub val_tokens: Vec<String>,
}

/// Splits samples by log: the distinct logs are shuffled with `seed`; in that order, a log goes to validation when
/// that brings the validation scene count closer to `val_fraction` of all scenes (the first log always goes; the
/// last one never, so both sides hold a log). Needs two logs or more.
pub fn split_by_log(samples: &[Sample], seed: u64, val_fraction: f64) -> Result<Split, EgoMlpError> {
    if !(val_fraction > 0.0 && val_fraction < 1.0) {
        return Err(EgoMlpError::Data(format!("--val-fraction must be in (0, 1), got {val_fraction}")));
    }
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for s in samples {
        *counts.entry(s.log.as_str()).or_default() += 1;
    }
    if counts.len() < 2 {
        return Err(EgoMlpError::Data(format!(
            "a log-disjoint split needs scenes from at least 2 logs, got {} ({} scenes)",
            counts.len(),
            samples.len()
        )));
    }
    let mut logs: Vec<&str> = counts.keys().copied().collect();
    SplitMix64::new(seed).shuffle(&mut logs);
    let want = val_fraction * samples.len() as f64;
    let mut val: BTreeSet<&str> = BTreeSet::new();
    let mut n_val = 0usize;
    for l in &logs[..logs.len() - 1] {
        let with = (n_val + counts[l]) as f64;
        if val.is_empty() || (with - want).abs() < (n_val as f64 - want).abs() {
            val.insert(l);
            n_val += counts[l];
        }
    }
    let mut split = Split {
        schema: "s2sim-split/1".into(),
        key: "log_id".into(),
        seed,
        val_fraction,
        train_logs: counts.keys().filter(|l| !val.contains(*l)).map(|l| l.to_string()).collect(),
        val_logs: val.iter().map(|l| l.to_string()).collect(),
        train_tokens: Vec::new(),
        val_tokens: Vec::new(),
    };
    for s in samples {
        if val.contains(s.log.as_str()) {
            split.val_tokens.push(s.token.clone());
        } else {
            split.train_tokens.push(s.token.clone());
        }
    }
    Ok(split)
}
