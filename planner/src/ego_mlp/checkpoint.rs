//! Checkpoints: one `.safetensors` file, tensors `fc{i}.weight` / `fc{i}.bias` and the [`EgoMlpMeta`] JSON under
//! [`META_KEY`] (see the module documentation of [`crate::ego_mlp`]).

use super::*;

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

impl EgoMlp {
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
}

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
    // One atomic writer for the project (sim::output): temp file beside it, synced, renamed.
    let bytes = safetensors::tensor::serialize(views, &info).map_err(|e| werr(format!("{e:?}")))?;
    sim::output::write_atomic(path, &bytes).map_err(|e| werr(e.to_string()))
}
