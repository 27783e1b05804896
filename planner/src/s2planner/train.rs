//! Training on scenes with an `expert` candidate (`s2sim train --planner s2planner`).
//!
//! Views come from a [`SceneSource`]: prepared once per scene and held (rendered, or the scene's own images), or
//! streamed — read and prepared per batch by a loader thread with prefetch, so memory stays flat whatever the
//! number of scenes. Each epoch shuffles the training
//! scenes with [`SplitMix64`], runs the optimiser ([`super::optim`]: Adam with weight decay as the paper, or AdamW;
//! no decay on norms, LayerScale and tokens; the backbone's learning-rate multiplier) with gradient clipping (and,
//! when configured, polynomial learning-rate decay) on the paper's objective ([`super::loss`]), and evaluates the
//! validation scenes in eval mode; the weights of the epoch with the lowest validation loss are kept (selection on
//! validation only). Deterministic for a seed and a libtorch thread count.
//!
//! # Checkpoints and resumption
//!
//! With [`EpochFiles`], after every epoch the weights are written to `epoch-NNN.safetensors` (a checkpoint like
//! the final one, whose training summary covers the epochs so far) and the whole state of the run to
//! `resume.safetensors`: weights, the best epoch's weights (`best.` prefix), the optimiser's moments (`m.`, `v.`),
//! and as metadata the step count, the batch-order generator's state and order, the epoch history and what
//! defines the run (configuration, options, split). Each file is written atomically, so a run killed at any
//! moment leaves the last complete epoch. Resuming checks that the run is the same one and continues after that
//! epoch; the result is bit-identical to an uninterrupted run (libtorch's generator, used only by the training-time
//! RoPE rescale, is reseeded from the seed at each epoch).

use std::borrow::Cow;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::ego_mlp::{Sample, Split, SplitMix64};

use super::config::{OptimizerKind, Precision, S2PlannerConfig, TrainingConfig};
use super::input::{batch_of, SceneInput};
use super::loss::loss;
use super::model::{read_tensor_file, write_tensor_file, S2Planner, S2PlannerError, TrainingSummary};
use super::optim::{Optimizer, OptimizerSettings};

/// One training scene: its sample (ego features, expert target) and its prepared views.
pub struct TrainScene {
    pub sample: Sample,
    pub input: SceneInput,
}

/// Where training reads its scenes from. Every scene's [`Sample`] (token, ego features, expert target: a few
/// hundred bytes) is held; its model input (the views) is either held too (`Vec<TrainScene>`) or prepared when a
/// batch needs it ([`SceneSource::prefetch`] > 0: by a loader thread, the batch's scenes in parallel, up to that
/// many batches ahead), so that memory does not grow with the dataset. Either way the batches, and so the
/// weights, are the same.
pub trait SceneSource: Sync {
    /// Number of scenes.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Scene `i`'s sample.
    fn sample(&self, i: usize) -> &Sample;
    /// Scene `i`'s model input (an error names the scene's file).
    fn input(&self, i: usize) -> Result<Cow<'_, SceneInput>, S2PlannerError>;
    /// Whether every scene's views are rendered (no real images).
    fn all_rendered(&self) -> bool;
    /// Batches prepared ahead by a loader thread (0: inputs are at hand, no thread).
    fn prefetch(&self) -> usize {
        0
    }
}

impl SceneSource for Vec<TrainScene> {
    fn len(&self) -> usize {
        Vec::len(self)
    }
    fn sample(&self, i: usize) -> &Sample {
        &self[i].sample
    }
    fn input(&self, i: usize) -> Result<Cow<'_, SceneInput>, S2PlannerError> {
        Ok(Cow::Borrowed(&self[i].input))
    }
    fn all_rendered(&self) -> bool {
        self.iter().all(|s| s.input.rendered)
    }
}

/// Runs `f` on the inputs of each of `batches` (scene indices of `source`), in order. With a prefetching source a
/// scoped loader thread prepares the batches (each batch's scenes in parallel on rayon's pool) and hands them over
/// through a channel of `prefetch` batches, so at most `prefetch + 2` batches are in memory; the first error, of
/// the loader or of `f`, ends the loop.
fn for_each_batch<'s>(
    source: &'s dyn SceneSource,
    batches: &[Vec<usize>],
    f: &mut dyn FnMut(&[usize], &[&SceneInput]) -> Result<(), S2PlannerError>,
) -> Result<(), S2PlannerError> {
    let load = |idx: &Vec<usize>| -> Result<Vec<Cow<'s, SceneInput>>, S2PlannerError> {
        idx.par_iter().map(|&i| source.input(i)).collect()
    };
    let depth = source.prefetch();
    if depth == 0 {
        for idx in batches {
            let inputs = load(idx)?;
            let refs: Vec<&SceneInput> = inputs.iter().map(|c| c.as_ref()).collect();
            f(idx, &refs)?;
        }
        return Ok(());
    }
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel(depth);
        scope.spawn(move || {
            for idx in batches {
                let batch = load(idx);
                let failed = batch.is_err();
                // A closed channel: the consumer stopped (an error); nothing more to prepare.
                if tx.send(batch).is_err() || failed {
                    break;
                }
            }
        });
        for idx in batches {
            // The loader sends one message per batch until its first error, which is returned here.
            let inputs = rx.recv().map_err(|_| S2PlannerError::Data("the scene loader thread stopped".into()))??;
            let refs: Vec<&SceneInput> = inputs.iter().map(|c| c.as_ref()).collect();
            f(idx, &refs)?;
        }
        Ok(())
    })
}

/// Settings (defaults from the configuration's `training` block: [`TrainOptions::from_config`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    pub epochs: usize,
    pub seed: u64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    pub grad_clip_norm: f64,
    /// Polynomial decay to this rate over all steps (`None`: constant).
    pub final_learning_rate: Option<f64>,
    pub decay_power: f64,
    pub optimizer: OptimizerKind,
    pub backbone_lr_multiplier: f64,
    /// The ViT's matrix products in training and validation ([`Precision`]).
    #[serde(default)]
    pub precision: Precision,
    /// Gradient checkpointing of the ViT blocks ([`S2Planner::forward_checkpointed`]); the same gradients.
    #[serde(default)]
    pub checkpoint_vit_blocks: bool,
}

impl TrainOptions {
    /// The configuration's training settings with `seed`.
    pub fn from_config(t: &TrainingConfig, seed: u64) -> Self {
        TrainOptions {
            epochs: t.epochs,
            seed,
            batch_size: t.batch_size,
            learning_rate: t.learning_rate,
            weight_decay: t.weight_decay,
            grad_clip_norm: t.grad_clip_norm,
            final_learning_rate: t.final_learning_rate,
            decay_power: t.decay_power,
            optimizer: t.optimizer,
            backbone_lr_multiplier: t.backbone_lr_multiplier,
            precision: t.precision,
            checkpoint_vit_blocks: t.checkpoint_vit_blocks,
        }
    }
}

/// Where the per-epoch checkpoints and the resume state go, and whether to continue from that state.
#[derive(Clone, Debug)]
pub struct EpochFiles {
    pub dir: PathBuf,
    /// Continue from `dir/resume.safetensors` (an error when it is missing or belongs to another run).
    pub resume: bool,
}

impl EpochFiles {
    /// `dir/epoch-NNN.safetensors`.
    pub fn epoch_path(&self, epoch: usize) -> PathBuf {
        self.dir.join(format!("epoch-{epoch:03}.safetensors"))
    }

    /// `dir/resume.safetensors`.
    pub fn resume_path(&self) -> PathBuf {
        self.dir.join(RESUME_FILE)
    }
}

/// The resume state's file name in [`EpochFiles::dir`].
pub const RESUME_FILE: &str = "resume.safetensors";
/// `format` of the resume state (metadata key [`RESUME_KEY`]).
pub const RESUME_FORMAT: &str = "s2sim-s2planner-resume/1";
/// Safetensors metadata key of the resume state.
pub const RESUME_KEY: &str = "s2sim-resume";

/// The learning rate at optimiser step `step` of `total`.
pub fn learning_rate_at(opts: &TrainOptions, step: usize, total: usize) -> f64 {
    match opts.final_learning_rate {
        None => opts.learning_rate,
        Some(end) => {
            let frac = 1.0 - (step as f64 / total.max(1) as f64).min(1.0);
            (opts.learning_rate - end) * frac.powf(opts.decay_power) + end
        }
    }
}

/// One epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    /// Mean total loss over the training batches (train mode).
    pub train_loss: f64,
    /// Total loss on validation (eval mode).
    pub val_loss: f64,
    /// L1 of the planned (best-scoring) trajectory to the expert on validation (m + rad per waypoint).
    pub val_pred_l1: f64,
    pub best: bool,
    /// Read back from the resume state rather than trained in this call.
    #[serde(skip)]
    pub restored: bool,
    /// Wall time of each optimiser step of this call (batch on the device to the loss read back, which waits for
    /// the device; the loader's waits excluded); empty for restored epochs.
    #[serde(skip)]
    pub step_times_s: Vec<f64>,
}

/// What makes two runs the same run (checked on resumption).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunKey {
    config: S2PlannerConfig,
    options: TrainOptions,
    train_tokens: Vec<String>,
    val_tokens: Vec<String>,
    backbone_init: String,
}

/// The resume state's metadata.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct ResumeMeta {
    format: String,
    run: RunKey,
    epochs_done: usize,
    steps: u64,
    rng_state: u64,
    order: Vec<usize>,
    best_epoch: usize,
    best_val_loss: f64,
    initial_val_loss: f64,
    history: Vec<EpochLog>,
}

fn targets(source: &dyn SceneSource, idx: &[usize]) -> Tensor {
    let y: Vec<f32> = idx.iter().flat_map(|&i| source.sample(i).target).collect();
    Tensor::from_slice(&y).view([idx.len() as i64, 8, 3])
}

/// Loss of `model` on the scenes `idx` of `source` in batches (eval mode, no autograd): (total, pred-best L1),
/// scene-weighted means.
pub fn evaluate(
    model: &S2Planner,
    source: &dyn SceneSource,
    idx: &[usize],
    batch_size: usize,
) -> Result<(f64, f64), S2PlannerError> {
    evaluate_in(model, source, idx, batch_size, Precision::Fp32)
}

/// [`evaluate`] with the ViT's products in `precision`.
pub fn evaluate_in(
    model: &S2Planner,
    source: &dyn SceneSource,
    idx: &[usize],
    batch_size: usize,
    precision: Precision,
) -> Result<(f64, f64), S2PlannerError> {
    let (mut total, mut pred, mut n) = (0.0, 0.0, 0usize);
    let batches: Vec<Vec<usize>> = idx.chunks(batch_size.max(1)).map(|c| c.to_vec()).collect();
    tch::no_grad(|| {
        for_each_batch(source, &batches, &mut |chunk, inputs| {
            let b = batch_of(inputs);
            let o = model.forward_in(&b, false, precision).decoder;
            let gt = targets(source, chunk).to_device(model.device());
            let l = loss(&model.config().loss, &o.coarse, &o.stages, &o.scores, &gt);
            total += l.total.double_value(&[]) * chunk.len() as f64;
            pred += l.pred_gt.double_value(&[]) * chunk.len() as f64;
            n += chunk.len();
            Ok(())
        })
    })?;
    Ok((total / n.max(1) as f64, pred / n.max(1) as f64))
}

/// Trains `model` in place on the split's training scenes and keeps the best epoch on validation; with `files`,
/// writes a checkpoint per epoch and the resume state, and (when asked) continues from it. `on_epoch` sees every
/// epoch, those restored from the resume state included.
pub fn train(
    model: &mut S2Planner,
    scenes: &dyn SceneSource,
    split: &Split,
    opts: &TrainOptions,
    files: Option<&EpochFiles>,
    on_epoch: &mut dyn FnMut(&EpochLog),
) -> Result<Vec<EpochLog>, S2PlannerError> {
    let val_set: BTreeSet<&str> = split.val_tokens.iter().map(|s| s.as_str()).collect();
    let is_val = |i: &usize| val_set.contains(scenes.sample(*i).token.as_str());
    let train_s: Vec<usize> = (0..scenes.len()).filter(|i| !is_val(i)).collect();
    let val_s: Vec<usize> = (0..scenes.len()).filter(is_val).collect();
    if train_s.is_empty() || val_s.is_empty() {
        return Err(S2PlannerError::Data(format!(
            "empty split: {} training, {} validation scenes",
            train_s.len(),
            val_s.len()
        )));
    }
    if opts.epochs == 0 || opts.batch_size == 0 {
        return Err(S2PlannerError::Data("epochs and batch size must be ≥ 1".into()));
    }
    if model.backbone().is_none() && (opts.checkpoint_vit_blocks || opts.precision != Precision::Fp32) {
        return Err(S2PlannerError::Data(format!(
            "gradient checkpointing of the ViT blocks and bf16 need the DINOv3 backbone; configuration `{}` has none",
            model.config().name,
        )));
    }
    let mut opt = Optimizer::new(
        &model.var_store().variables(),
        OptimizerSettings {
            kind: opts.optimizer,
            weight_decay: opts.weight_decay,
            backbone_lr_multiplier: opts.backbone_lr_multiplier,
        },
    );
    let run = RunKey {
        config: model.config().clone(),
        options: opts.clone(),
        train_tokens: train_s.iter().map(|&i| scenes.sample(i).token.clone()).collect(),
        val_tokens: val_s.iter().map(|&i| scenes.sample(i).token.clone()).collect(),
        backbone_init: model.meta().backbone_init.clone(),
    };
    let mut rng = SplitMix64::new(opts.seed ^ 0x52_504C_414E);
    let mut order: Vec<usize> = (0..train_s.len()).collect();
    let mut history = Vec::with_capacity(opts.epochs);
    let (initial_val_loss, mut best, first_epoch) = match files.filter(|f| f.resume) {
        Some(f) => {
            let r = resume(model, &mut opt, f, &run)?;
            rng = SplitMix64::new(r.rng_state);
            order = r.order;
            history = r.history;
            for e in &mut history {
                e.restored = true;
                on_epoch(e);
            }
            (r.initial_val_loss, (r.best_val_loss, r.best_epoch, r.best), r.epochs_done + 1)
        }
        None => {
            let (initial, _) = evaluate_in(model, scenes, &val_s, opts.batch_size, opts.precision)?;
            (initial, (initial, 0usize, model.snapshot()), 1)
        }
    };
    let total_steps = opts.epochs * train_s.len().div_ceil(opts.batch_size);
    let summary = |best_epoch: usize, best_val_loss: f64, epochs: usize| TrainingSummary {
        seed: opts.seed,
        epochs,
        best_epoch,
        best_val_loss,
        initial_val_loss,
        train_scenes: train_s.len(),
        val_scenes: val_s.len(),
        train_logs: split.train_logs.clone(),
        val_logs: split.val_logs.clone(),
        rendered_views: scenes.all_rendered(),
    };
    for epoch in first_epoch..=opts.epochs {
        // Reseeded per epoch so that a resumed run draws what the uninterrupted one would.
        tch::manual_seed((opts.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9)) as i64);
        rng.shuffle(&mut order);
        let mut sum = 0.0;
        let mut step_times_s = Vec::new();
        let batches: Vec<Vec<usize>> =
            order.chunks(opts.batch_size).map(|c| c.iter().map(|&k| train_s[k]).collect()).collect();
        for_each_batch(scenes, &batches, &mut |chunk, inputs| {
            let started = std::time::Instant::now();
            let b = batch_of(inputs);
            opt.zero_grad();
            let (o, replay) = if opts.checkpoint_vit_blocks {
                model.forward_checkpointed(&b, true, opts.precision)
            } else {
                (model.forward_in(&b, true, opts.precision), None)
            };
            let o = o.decoder;
            let gt = targets(scenes, chunk).to_device(model.device());
            let l = loss(&model.config().loss, &o.coarse, &o.stages, &o.scores, &gt);
            let lr = learning_rate_at(opts, opt.steps() as usize, total_steps);
            l.total.backward();
            if let Some(r) = replay {
                r.backward(model.backbone().expect("a replay comes from the ViT"));
            }
            opt.clip_grad_norm(opts.grad_clip_norm);
            opt.step(lr);
            sum += l.total.double_value(&[]) * chunk.len() as f64;
            step_times_s.push(started.elapsed().as_secs_f64());
            Ok(())
        })?;
        let (val_loss, val_pred_l1) = evaluate_in(model, scenes, &val_s, opts.batch_size, opts.precision)?;
        let improved = val_loss < best.0;
        if improved {
            best = (val_loss, epoch, model.snapshot());
        }
        let log = EpochLog {
            epoch,
            train_loss: sum / train_s.len() as f64,
            val_loss,
            val_pred_l1,
            best: improved,
            restored: false,
            step_times_s,
        };
        history.push(log.clone());
        if let Some(f) = files {
            model.set_training_summary(summary(best.1, best.0, epoch));
            model.save(&f.epoch_path(epoch))?;
            let meta = ResumeMeta {
                format: RESUME_FORMAT.into(),
                run: run.clone(),
                epochs_done: epoch,
                steps: opt.steps(),
                rng_state: rng.state(),
                order: order.clone(),
                best_epoch: best.1,
                best_val_loss: best.0,
                initial_val_loss,
                history: history.clone(),
            };
            save_resume(model, &opt, &best.2, &meta, &f.resume_path())?;
        }
        on_epoch(&log);
    }
    model.restore(&best.2);
    model.set_training_summary(summary(best.1, best.0, opts.epochs));
    Ok(history)
}

/// The state [`resume`] reads back.
struct Resumed {
    initial_val_loss: f64,
    best_val_loss: f64,
    best_epoch: usize,
    best: HashMap<String, Tensor>,
    epochs_done: usize,
    rng_state: u64,
    order: Vec<usize>,
    history: Vec<EpochLog>,
}

fn save_resume(
    model: &S2Planner,
    opt: &Optimizer,
    best: &HashMap<String, Tensor>,
    meta: &ResumeMeta,
    path: &Path,
) -> Result<(), S2PlannerError> {
    let mut tensors: Vec<(String, Tensor)> =
        model.var_store().variables().into_iter().map(|(k, v)| (format!("model.{k}"), v)).collect();
    tensors.extend(best.iter().map(|(k, v)| (format!("best.{k}"), v.shallow_clone())));
    tensors.extend(opt.state().0);
    let json =
        serde_json::to_string(meta).map_err(|e| S2PlannerError::Write { path: path.into(), message: e.to_string() })?;
    write_tensor_file(path, tensors, RESUME_KEY, &json)
}

fn resume(model: &S2Planner, opt: &mut Optimizer, f: &EpochFiles, run: &RunKey) -> Result<Resumed, S2PlannerError> {
    let path = f.resume_path();
    let bad = |message: String| S2PlannerError::BadMetadata { path: path.clone(), message };
    if !path.exists() {
        return Err(S2PlannerError::Data(format!(
            "--resume: {} does not exist (no epoch of this run was finished)",
            path.display()
        )));
    }
    let (mut tensors, json) = read_tensor_file(&path, RESUME_KEY)?;
    let meta: ResumeMeta = serde_json::from_str(&json).map_err(|e| bad(e.to_string()))?;
    if meta.format != RESUME_FORMAT {
        return Err(bad(format!("format is `{}`, this build reads `{RESUME_FORMAT}`", meta.format)));
    }
    if meta.run != *run {
        let differs = [
            (meta.run.config != run.config, "the configuration"),
            (meta.run.options != run.options, "the training options (epochs, seed, batch size, rates, optimiser)"),
            (meta.run.train_tokens != run.train_tokens || meta.run.val_tokens != run.val_tokens, "the split"),
            (meta.run.backbone_init != run.backbone_init, "the backbone initialisation"),
        ];
        let what: Vec<&str> = differs.iter().filter(|d| d.0).map(|d| d.1).collect();
        return Err(S2PlannerError::Data(format!(
            "--resume: {} belongs to another run: {} differ(s)",
            path.display(),
            what.join(", ")
        )));
    }
    if meta.epochs_done >= run.options.epochs || meta.order.len() != run.train_tokens.len() {
        return Err(bad(format!(
            "{} of {} epochs done, order of {} scenes for {}",
            meta.epochs_done,
            run.options.epochs,
            meta.order.len(),
            run.train_tokens.len()
        )));
    }
    let mut take = |prefix: &str| -> HashMap<String, Tensor> {
        let keys: Vec<String> = tensors.keys().filter(|k| k.starts_with(prefix)).cloned().collect();
        keys.into_iter().filter_map(|k| tensors.remove(&k).map(|t| (k[prefix.len()..].to_string(), t))).collect()
    };
    let weights = take("model.");
    let best = take("best.");
    let vars = model.var_store().variables();
    for (what, set) in [("model.", &weights), ("best.", &best)] {
        let mut problems: Vec<String> = vars
            .iter()
            .filter(|(k, v)| set.get(*k).map(|t| t.size()) != Some(v.size()))
            .map(|(k, _)| format!("`{what}{k}` missing or mis-shaped"))
            .collect();
        problems.extend(set.keys().filter(|k| !vars.contains_key(*k)).map(|k| format!("`{what}{k}` unexpected")));
        if !problems.is_empty() {
            problems.sort();
            return Err(S2PlannerError::Tensors { path: path.clone(), problems: problems.join("; ") });
        }
    }
    opt.load_state(&tensors, meta.steps)
        .map_err(|problems| S2PlannerError::Tensors { path: path.clone(), problems })?;
    model.restore(&weights);
    let best = best.into_iter().map(|(k, t)| (k.clone(), t.to_device(vars[&k].device()))).collect();
    Ok(Resumed {
        initial_val_loss: meta.initial_val_loss,
        best_val_loss: meta.best_val_loss,
        best_epoch: meta.best_epoch,
        best,
        epochs_done: meta.epochs_done,
        rng_state: meta.rng_state,
        order: meta.order,
        history: meta.history,
    })
}
