//! Training: standardisation statistics, L1 loss, AdamW, best epoch on the validation logs.

use super::*;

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

pub(super) fn stack(samples: &[&Sample]) -> (Tensor, Tensor) {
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
