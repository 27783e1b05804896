//! Training on scenes with an `expert` candidate (`s2sim train --planner s2planner`).
//!
//! Views are prepared once per scene (rendered, or the scene's own images). Each epoch shuffles the training
//! scenes with [`SplitMix64`], runs AdamW with gradient clipping (and, when configured, polynomial learning-rate
//! decay) on the paper's objective ([`super::loss`]), and
//! evaluates the validation scenes in eval mode; the weights of the epoch with the lowest validation loss are kept
//! (selection on validation only). Deterministic for a seed and a libtorch thread count.

use std::collections::BTreeSet;

use tch::nn::OptimizerConfig;
use tch::{nn, Tensor};

use crate::ego_mlp::{Sample, Split, SplitMix64};

use super::input::{batch_of, SceneInput};
use super::loss::loss;
use super::model::{S2Planner, S2PlannerError, TrainingSummary};

/// One training scene: its sample (ego features, expert target) and its prepared views.
pub struct TrainScene {
    pub sample: Sample,
    pub input: SceneInput,
}

/// Settings (defaults from the configuration's `training` block).
#[derive(Clone, Debug)]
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
}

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
#[derive(Clone, Debug)]
pub struct EpochLog {
    pub epoch: usize,
    /// Mean total loss over the training batches (train mode).
    pub train_loss: f64,
    /// Total loss on validation (eval mode).
    pub val_loss: f64,
    /// L1 of the planned (best-scoring) trajectory to the expert on validation (m + rad per waypoint).
    pub val_pred_l1: f64,
    pub best: bool,
}

fn targets(scenes: &[&TrainScene]) -> Tensor {
    let y: Vec<f32> = scenes.iter().flat_map(|s| s.sample.target).collect();
    Tensor::from_slice(&y).view([scenes.len() as i64, 8, 3])
}

/// Loss of `model` on `scenes` in batches (eval mode, no autograd): (total, pred-best L1), scene-weighted means.
pub fn evaluate(model: &S2Planner, scenes: &[&TrainScene], batch_size: usize) -> (f64, f64) {
    let (mut total, mut pred, mut n) = (0.0, 0.0, 0usize);
    tch::no_grad(|| {
        for chunk in scenes.chunks(batch_size.max(1)) {
            let inputs: Vec<&SceneInput> = chunk.iter().map(|s| &s.input).collect();
            let b = batch_of(&inputs);
            let o = model.forward(&b, false).decoder;
            let l =
                loss(&model.config().loss, &o.coarse, &o.stages, &o.scores, &targets(chunk).to_device(model.device()));
            total += l.total.double_value(&[]) * chunk.len() as f64;
            pred += l.pred_gt.double_value(&[]) * chunk.len() as f64;
            n += chunk.len();
        }
    });
    (total / n.max(1) as f64, pred / n.max(1) as f64)
}

/// Trains `model` in place on the split's training scenes and keeps the best epoch on validation.
pub fn train(
    model: &mut S2Planner,
    scenes: &[TrainScene],
    split: &Split,
    opts: &TrainOptions,
    on_epoch: &mut dyn FnMut(&EpochLog),
) -> Result<Vec<EpochLog>, S2PlannerError> {
    let val_set: BTreeSet<&str> = split.val_tokens.iter().map(|s| s.as_str()).collect();
    let train_s: Vec<&TrainScene> = scenes.iter().filter(|s| !val_set.contains(s.sample.token.as_str())).collect();
    let val_s: Vec<&TrainScene> = scenes.iter().filter(|s| val_set.contains(s.sample.token.as_str())).collect();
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
    let mut opt =
        nn::AdamW { wd: opts.weight_decay, ..Default::default() }.build(model.var_store(), opts.learning_rate)?;
    let (initial_val_loss, _) = evaluate(model, &val_s, opts.batch_size);
    let mut best = (initial_val_loss, 0usize, model.snapshot());
    let mut rng = SplitMix64::new(opts.seed ^ 0x52_504C_414E);
    let mut order: Vec<usize> = (0..train_s.len()).collect();
    let mut history = Vec::with_capacity(opts.epochs);
    let total_steps = opts.epochs * train_s.len().div_ceil(opts.batch_size);
    let mut step = 0usize;
    for epoch in 1..=opts.epochs {
        rng.shuffle(&mut order);
        let mut sum = 0.0;
        for chunk in order.chunks(opts.batch_size) {
            let batch_scenes: Vec<&TrainScene> = chunk.iter().map(|&i| train_s[i]).collect();
            let inputs: Vec<&SceneInput> = batch_scenes.iter().map(|s| &s.input).collect();
            let b = batch_of(&inputs);
            let o = model.forward(&b, true).decoder;
            let gt = targets(&batch_scenes).to_device(model.device());
            let l = loss(&model.config().loss, &o.coarse, &o.stages, &o.scores, &gt);
            opt.set_lr(learning_rate_at(opts, step, total_steps));
            step += 1;
            opt.zero_grad();
            l.total.backward();
            opt.clip_grad_norm(opts.grad_clip_norm);
            opt.step();
            sum += l.total.double_value(&[]) * chunk.len() as f64;
        }
        let (val_loss, val_pred_l1) = evaluate(model, &val_s, opts.batch_size);
        let improved = val_loss < best.0;
        if improved {
            best = (val_loss, epoch, model.snapshot());
        }
        let log = EpochLog { epoch, train_loss: sum / train_s.len() as f64, val_loss, val_pred_l1, best: improved };
        on_epoch(&log);
        history.push(log);
    }
    model.restore(&best.2);
    model.set_training_summary(TrainingSummary {
        seed: opts.seed,
        epochs: opts.epochs,
        best_epoch: best.1,
        best_val_loss: best.0,
        initial_val_loss,
        train_scenes: train_s.len(),
        val_scenes: val_s.len(),
        train_logs: split.train_logs.clone(),
        val_logs: split.val_logs.clone(),
        rendered_views: scenes.iter().all(|s| s.input.rendered),
    });
    Ok(history)
}
