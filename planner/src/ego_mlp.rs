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

/// The checkpoint's metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoMlpMeta {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// The planner that wrote it ([`NAME`]); absent in checkpoints written before the field existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planner: Option<String>,
    /// The s2sim (planner crate) version that wrote it.
    pub version: String,
    pub input_dim: usize,
    pub hidden_dim: usize,
    pub hidden_layers: usize,
    pub output_dim: usize,
    pub input_features: Vec<String>,
    /// Standardisation of the inputs: `(x − mean) / std` (training set; a feature with std < 0.01 gets std 1).
    pub input_mean: Vec<f32>,
    pub input_std: Vec<f32>,
    /// De-standardisation of the outputs: `y = net · std + mean` (training set targets).
    pub output_mean: Vec<f32>,
    pub output_std: Vec<f32>,
    /// How it was trained (absent for an untrained model).
    #[serde(default)]
    pub training: Option<TrainingSummary>,
}

/// What `train` records in a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    pub seed: u64,
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_val_loss: f64,
    pub initial_val_loss: f64,
    pub train_scenes: usize,
    pub val_scenes: usize,
    pub train_logs: Vec<String>,
    pub val_logs: Vec<String>,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
}

// ---------------------------------------------------------------------------------------------------------------
// Features and samples
// ---------------------------------------------------------------------------------------------------------------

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

/// The sample of a scene: its agent-view features and its `expert` candidate (8 poses at 0.5 s). Errors name what
/// is missing.
pub fn sample_from(scenario: &Scenario) -> Result<Sample, String> {
    let expert = scenario
        .candidates
        .iter()
        .find(|c| c.name == crate::baselines::EXPERT_CANDIDATE)
        .ok_or_else(|| format!("scene `{}` has no `expert` candidate", scenario.token))?;
    let t = &expert.trajectory;
    if t.poses.len() != NUM_POSES || (t.interval_length_s - INTERVAL_LENGTH_S).abs() > 1e-9 {
        return Err(format!(
            "scene `{}`: expert has {} poses at {} s, need {NUM_POSES} at {INTERVAL_LENGTH_S} s",
            scenario.token,
            t.poses.len(),
            t.interval_length_s
        ));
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

// ---------------------------------------------------------------------------------------------------------------
// The model
// ---------------------------------------------------------------------------------------------------------------

/// The MLP with its normalisation.
pub struct EgoMlp {
    vs: nn::VarStore,
    layers: Vec<nn::Linear>,
    meta: EgoMlpMeta,
    in_mean: Tensor,
    in_std: Tensor,
    out_mean: Tensor,
    out_std: Tensor,
}

impl std::fmt::Debug for EgoMlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EgoMlp").field("meta", &self.meta).finish_non_exhaustive()
    }
}

/// Expected tensor names and shapes for the given dims, in layer order.
pub fn expected_tensors(
    input_dim: usize,
    hidden_dim: usize,
    hidden_layers: usize,
    output_dim: usize,
) -> Vec<(String, Vec<usize>)> {
    let mut dims = vec![input_dim];
    dims.extend(std::iter::repeat_n(hidden_dim, hidden_layers));
    dims.push(output_dim);
    let mut out = Vec::new();
    for i in 0..dims.len() - 1 {
        out.push((format!("fc{i}.weight"), vec![dims[i + 1], dims[i]]));
        out.push((format!("fc{i}.bias"), vec![dims[i + 1]]));
    }
    out
}

impl EgoMlp {
    /// A freshly initialised model (libtorch's default Linear init, from its global seed) with `meta`'s dims and
    /// normalisation.
    pub fn new(meta: EgoMlpMeta) -> Self {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut dims = vec![meta.input_dim];
        dims.extend(std::iter::repeat_n(meta.hidden_dim, meta.hidden_layers));
        dims.push(meta.output_dim);
        let root = vs.root();
        let layers = (0..dims.len() - 1)
            .map(|i| nn::linear(&root / format!("fc{i}"), dims[i] as i64, dims[i + 1] as i64, Default::default()))
            .collect();
        let t = |v: &[f32]| Tensor::from_slice(v).view([1, v.len() as i64]);
        EgoMlp {
            in_mean: t(&meta.input_mean),
            in_std: t(&meta.input_std),
            out_mean: t(&meta.output_mean),
            out_std: t(&meta.output_std),
            vs,
            layers,
            meta,
        }
    }

    pub fn meta(&self) -> &EgoMlpMeta {
        &self.meta
    }

    /// Number of trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.vs.trainable_variables().iter().map(|t| t.numel()).sum()
    }

    /// Raw features `[B, 20]` → raw poses `[B, 24]` (x0, y0, h0, x1, …).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = (x - &self.in_mean) / &self.in_std;
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h);
            if i + 1 < n {
                h = h.relu();
            }
        }
        h * &self.out_std + &self.out_mean
    }

    /// Predicts the poses of a batch of feature rows (no autograd).
    pub fn predict(&self, rows: &[[f32; INPUT_DIM]]) -> Vec<[f32; OUTPUT_DIM]> {
        if rows.is_empty() {
            return Vec::new();
        }
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let x = Tensor::from_slice(&flat).view([rows.len() as i64, INPUT_DIM as i64]);
        let y = tch::no_grad(|| self.forward(&x)).contiguous();
        let mut out = vec![0f32; rows.len() * OUTPUT_DIM];
        y.copy_data(&mut out, rows.len() * OUTPUT_DIM);
        out.chunks(OUTPUT_DIM).map(|c| c.try_into().expect("chunk of OUTPUT_DIM")).collect()
    }

    /// Writes the checkpoint (atomically: a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> Result<(), EgoMlpError> {
        let vars = self.vs.variables();
        let mut tensors = Vec::new();
        for (name, shape) in
            expected_tensors(self.meta.input_dim, self.meta.hidden_dim, self.meta.hidden_layers, self.meta.output_dim)
        {
            let t = vars.get(&name).expect("model holds its own tensors").detach().contiguous();
            let mut data = vec![0f32; t.numel()];
            t.copy_data(&mut data, t.numel());
            tensors.push((name, shape, data));
        }
        write_checkpoint(path, &self.meta, &tensors)
    }

    /// Reads and checks a checkpoint (see the module docs for what is checked).
    pub fn load(path: &Path) -> Result<Self, EgoMlpError> {
        let bytes = std::fs::read(path).map_err(|source| EgoMlpError::Read { path: path.into(), source })?;
        let not_st = |e: safetensors::SafeTensorError| EgoMlpError::NotSafetensors {
            path: path.into(),
            message: format!("{e:?}"),
        };
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(not_st)?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(not_st)?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(META_KEY))
            .ok_or_else(|| EgoMlpError::NoMetadata { path: path.into() })?;
        if let Some(other) = crate::checkpoint_owner::written_by(json).filter(|p| p != NAME) {
            return Err(EgoMlpError::WrongPlanner { path: path.into(), written_by: other });
        }
        let meta: EgoMlpMeta = serde_json::from_str(json)
            .map_err(|e| EgoMlpError::BadMetadata { path: path.into(), message: e.to_string() })?;
        let mismatch = |what: &str, want: String, got: String| EgoMlpError::Mismatch {
            path: path.into(),
            what: what.into(),
            want,
            got,
        };
        if meta.format != CHECKPOINT_FORMAT {
            return Err(mismatch("format", CHECKPOINT_FORMAT.into(), meta.format.clone()));
        }
        if meta.input_dim != INPUT_DIM {
            return Err(mismatch("input_dim", INPUT_DIM.to_string(), meta.input_dim.to_string()));
        }
        if meta.output_dim != OUTPUT_DIM {
            return Err(mismatch("output_dim", OUTPUT_DIM.to_string(), meta.output_dim.to_string()));
        }
        if meta.input_features != input_feature_names() {
            return Err(mismatch("input_features", input_feature_names().join(","), meta.input_features.join(",")));
        }
        if meta.hidden_dim == 0 || meta.hidden_layers == 0 {
            return Err(mismatch(
                "hidden_dim × hidden_layers",
                "≥ 1 each".into(),
                format!("{} × {}", meta.hidden_dim, meta.hidden_layers),
            ));
        }
        for (what, v, n) in [
            ("input_mean length", &meta.input_mean, INPUT_DIM),
            ("input_std length", &meta.input_std, INPUT_DIM),
            ("output_mean length", &meta.output_mean, OUTPUT_DIM),
            ("output_std length", &meta.output_std, OUTPUT_DIM),
        ] {
            if v.len() != n {
                return Err(mismatch(what, n.to_string(), v.len().to_string()));
            }
        }
        let expected = expected_tensors(meta.input_dim, meta.hidden_dim, meta.hidden_layers, meta.output_dim);
        let mut available: Vec<String> = st.names().into_iter().cloned().collect();
        available.sort();
        let model = EgoMlp::new(meta);
        let vars = model.vs.variables();
        for (name, shape) in &expected {
            let view = st.tensor(name).map_err(|_| EgoMlpError::MissingTensor {
                path: path.into(),
                name: name.clone(),
                shape: shape.clone(),
                available: available.join(", "),
            })?;
            if view.dtype() != safetensors::Dtype::F32 || view.shape() != shape.as_slice() {
                return Err(EgoMlpError::TensorShape {
                    path: path.into(),
                    name: name.clone(),
                    want: shape.clone(),
                    got: view.shape().to_vec(),
                    dtype: format!("{:?}", view.dtype()),
                });
            }
            let data: Vec<f32> =
                view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            let src = Tensor::from_slice(&data).view(shape.iter().map(|&d| d as i64).collect::<Vec<_>>().as_slice());
            let mut dst = vars.get(name).expect("model tensor").shallow_clone();
            tch::no_grad(|| dst.copy_(&src));
        }
        let names: BTreeSet<&str> = expected.iter().map(|(n, _)| n.as_str()).collect();
        let extra: Vec<&str> = available.iter().map(|s| s.as_str()).filter(|n| !names.contains(n)).collect();
        if !extra.is_empty() {
            return Err(EgoMlpError::ExtraTensors { path: path.into(), names: extra.join(", ") });
        }
        Ok(model)
    }

    fn snapshot(&self) -> HashMap<String, Tensor> {
        crate::weights::snapshot(&self.vs)
    }

    fn restore(&self, snap: &HashMap<String, Tensor>) {
        crate::weights::restore(&self.vs, snap)
    }
}

/// Writes a checkpoint file from raw parts: `tensors` are (name, shape, row-major float32 data). [`EgoMlp::save`]
/// uses it; tests use it to write deliberately broken checkpoints.
pub fn write_checkpoint(
    path: &Path,
    meta: &EgoMlpMeta,
    tensors: &[(String, Vec<usize>, Vec<f32>)],
) -> Result<(), EgoMlpError> {
    let werr = |message: String| EgoMlpError::Write { path: path.into(), message };
    let bytes: Vec<Vec<u8>> =
        tensors.iter().map(|(_, _, d)| d.iter().flat_map(|x| x.to_le_bytes()).collect()).collect();
    let mut views = Vec::new();
    for ((name, shape, _), b) in tensors.iter().zip(&bytes) {
        let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
            .map_err(|e| werr(format!("{e:?}")))?;
        views.push((name.clone(), v));
    }
    let json = serde_json::to_string(meta).map_err(|e| werr(e.to_string()))?;
    let info = Some(HashMap::from([(META_KEY.to_string(), json)]));
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::tensor::serialize_to_file(views, &info, &tmp).map_err(|e| werr(format!("{e:?}")))?;
    std::fs::rename(&tmp, path).map_err(|e| werr(e.to_string()))
}

// ---------------------------------------------------------------------------------------------------------------
// Training
// ---------------------------------------------------------------------------------------------------------------

/// Training settings (`s2sim train` flags).
#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub epochs: usize,
    pub seed: u64,
    pub val_fraction: f64,
    pub hidden_dim: usize,
    pub hidden_layers: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 200,
            seed: 0,
            val_fraction: 0.2,
            hidden_dim: 128,
            hidden_layers: 1,
            batch_size: 64,
            learning_rate: 1e-3,
            weight_decay: 1e-4,
        }
    }
}

/// One epoch's losses (mean L1 over the 24 outputs, metres / radians).
#[derive(Clone, Debug)]
pub struct EpochLog {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    /// Whether this epoch is the best on validation so far (the one kept).
    pub best: bool,
}

/// The trained model (the epoch with the lowest validation loss) and the loss history.
#[derive(Debug)]
pub struct Trained {
    pub model: EgoMlp,
    pub history: Vec<EpochLog>,
}

fn mean_std(rows: &[&[f32]], dim: usize, floor: f32) -> (Vec<f32>, Vec<f32>) {
    let n = rows.len().max(1) as f64;
    let mut mean = vec![0f64; dim];
    for r in rows {
        for (m, x) in mean.iter_mut().zip(r.iter()) {
            *m += *x as f64 / n;
        }
    }
    let mut var = vec![0f64; dim];
    for r in rows {
        for ((v, m), x) in var.iter_mut().zip(&mean).zip(r.iter()) {
            *v += (*x as f64 - m).powi(2) / n;
        }
    }
    // A (nearly) constant feature is not scaled (std 1): a floor would blow up values that only appear later,
    // e.g. a driving command absent from the training logs.
    (
        mean.iter().map(|m| *m as f32).collect(),
        var.iter().map(|v| if (v.sqrt() as f32) < floor { 1.0 } else { v.sqrt() as f32 }).collect(),
    )
}

fn stack(samples: &[&Sample]) -> (Tensor, Tensor) {
    let x: Vec<f32> = samples.iter().flat_map(|s| s.features).collect();
    let y: Vec<f32> = samples.iter().flat_map(|s| s.target).collect();
    let n = samples.len() as i64;
    (Tensor::from_slice(&x).view([n, INPUT_DIM as i64]), Tensor::from_slice(&y).view([n, OUTPUT_DIM as i64]))
}

/// Mean L1 loss of `model` on (x, y).
pub fn l1_loss(model: &EgoMlp, x: &Tensor, y: &Tensor) -> f64 {
    tch::no_grad(|| (model.forward(x) - y).abs().mean(Kind::Float).double_value(&[]))
}

/// Trains on the split's training scenes; after every epoch the validation loss decides whether the weights are
/// kept (checkpoint selection on validation only: the training loss is never used to select). Deterministic for a
/// seed and a thread count (libtorch's init from `seed`, batch order from [`SplitMix64`]).
pub fn train(
    samples: &[Sample],
    split: &Split,
    opts: &TrainOptions,
    on_epoch: &mut dyn FnMut(&EpochLog),
) -> Result<Trained, EgoMlpError> {
    let val_set: BTreeSet<&str> = split.val_tokens.iter().map(|s| s.as_str()).collect();
    let train_s: Vec<&Sample> = samples.iter().filter(|s| !val_set.contains(s.token.as_str())).collect();
    let val_s: Vec<&Sample> = samples.iter().filter(|s| val_set.contains(s.token.as_str())).collect();
    if train_s.is_empty() || val_s.is_empty() {
        return Err(EgoMlpError::Data(format!(
            "empty split: {} training, {} validation scenes",
            train_s.len(),
            val_s.len()
        )));
    }
    if opts.epochs == 0 || opts.batch_size == 0 || opts.hidden_dim == 0 || opts.hidden_layers == 0 {
        return Err(EgoMlpError::Data("epochs, batch size, hidden dim and hidden layers must be ≥ 1".into()));
    }
    let (in_mean, in_std) = mean_std(&train_s.iter().map(|s| &s.features[..]).collect::<Vec<_>>(), INPUT_DIM, 1e-2);
    let (out_mean, out_std) = mean_std(&train_s.iter().map(|s| &s.target[..]).collect::<Vec<_>>(), OUTPUT_DIM, 1e-2);
    let meta = EgoMlpMeta {
        format: CHECKPOINT_FORMAT.into(),
        planner: Some(NAME.into()),
        version: env!("CARGO_PKG_VERSION").into(),
        input_dim: INPUT_DIM,
        hidden_dim: opts.hidden_dim,
        hidden_layers: opts.hidden_layers,
        output_dim: OUTPUT_DIM,
        input_features: input_feature_names(),
        input_mean: in_mean,
        input_std: in_std,
        output_mean: out_mean,
        output_std: out_std,
        training: None,
    };
    tch::manual_seed(opts.seed as i64);
    let mut model = EgoMlp::new(meta);
    let mut opt = nn::AdamW { wd: opts.weight_decay, ..Default::default() }.build(&model.vs, opts.learning_rate)?;
    let (xt, yt) = stack(&train_s);
    let (xv, yv) = stack(&val_s);
    let initial_val_loss = l1_loss(&model, &xv, &yv);
    let mut rng = SplitMix64::new(opts.seed ^ 0x5EED_BA7C);
    let mut best = (initial_val_loss, 0usize, model.snapshot());
    let mut history = Vec::with_capacity(opts.epochs);
    let n = train_s.len();
    let mut order: Vec<i64> = (0..n as i64).collect();
    for epoch in 1..=opts.epochs {
        rng.shuffle(&mut order);
        let mut sum = 0.0;
        for chunk in order.chunks(opts.batch_size) {
            let idx = Tensor::from_slice(chunk);
            let (xb, yb) = (xt.index_select(0, &idx), yt.index_select(0, &idx));
            let loss = (model.forward(&xb) - yb).abs().mean(Kind::Float);
            opt.backward_step(&loss);
            sum += loss.double_value(&[]) * chunk.len() as f64;
        }
        let val_loss = l1_loss(&model, &xv, &yv);
        let improved = val_loss < best.0;
        if improved {
            best = (val_loss, epoch, model.snapshot());
        }
        let log = EpochLog { epoch, train_loss: sum / n as f64, val_loss, best: improved };
        on_epoch(&log);
        history.push(log);
    }
    model.restore(&best.2);
    model.meta.training = Some(TrainingSummary {
        seed: opts.seed,
        epochs: opts.epochs,
        best_epoch: best.1,
        best_val_loss: best.0,
        initial_val_loss,
        train_scenes: train_s.len(),
        val_scenes: val_s.len(),
        train_logs: split.train_logs.clone(),
        val_logs: split.val_logs.clone(),
        batch_size: opts.batch_size,
        learning_rate: opts.learning_rate,
        weight_decay: opts.weight_decay,
    });
    Ok(Trained { model, history })
}

// ---------------------------------------------------------------------------------------------------------------
// The planner
// ---------------------------------------------------------------------------------------------------------------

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

#[cfg(test)]
mod tests;
