//! The whole model: backbone → adapter → decoder, its checkpoints.
//!
//! # Checkpoint format
//!
//! One `.safetensors` file with every variable of the model as float32 under its variable name
//! (`backbone.blocks.0.attn.qkv.weight`, `adapter.fuse.0.conv.weight`, `decoder.blocks.1.sca.attn.value_proj.weight`,
//! …; the backbone's names are the official DINOv3 keys under `backbone.`), batch-norm running statistics and the
//! non-trainable buffers included, and the header metadata key `s2sim` holding [`S2PlannerMeta`] as JSON (format,
//! the full configuration, the backbone's origin, the training summary). Loading builds the model from the stored
//! configuration and checks every tensor's presence and shape and that there are no others.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{nn, Device, Kind, Tensor};

use super::checkpoint::{self, CheckpointError, CheckpointLayout, LoadReport};
use super::config::{AdapterKind, BackboneKind, ConfigError, Precision, S2PlannerConfig};
use super::decoder::{Decoder, DecoderOutput};
use super::input::Batch;
use super::neck::Projection;
use super::resnet::ResNet34;
use super::sca::CameraFeatures;
use super::sta::SpatialTuningAdapter;
use super::vit::{BlockReplay, DinoV3Vit};

/// Registry name.
pub const NAME: &str = "s2planner";
/// `format` of the checkpoint metadata.
pub const CHECKPOINT_FORMAT: &str = "s2sim-s2planner/1";
/// Safetensors metadata key.
pub const META_KEY: &str = "s2sim";
/// Variable prefix of the backbone.
pub const BACKBONE_PREFIX: &str = "backbone.";

/// Checkpoint metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct S2PlannerMeta {
    pub format: String,
    /// The planner that wrote it ([`NAME`]); absent in checkpoints written before the field existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planner: Option<String>,
    pub version: String,
    pub config: S2PlannerConfig,
    /// `random init` or the backbone checkpoint it started from.
    pub backbone_init: String,
    #[serde(default)]
    pub training: Option<TrainingSummary>,
}

/// What training records.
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
    pub rendered_views: bool,
}

/// Errors of the model and its files.
#[derive(Debug, thiserror::Error)]
pub enum S2PlannerError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("{0}")]
    Backbone(#[from] CheckpointError),
    #[error("checkpoint {path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {path}: not a safetensors file: {message}")]
    NotSafetensors { path: PathBuf, message: String },
    #[error("checkpoint {path}: no `{META_KEY}` metadata; not an s2sim s2planner checkpoint")]
    NoMetadata { path: PathBuf },
    #[error("checkpoint {path}: bad `{META_KEY}` metadata: {message}")]
    BadMetadata { path: PathBuf, message: String },
    #[error("checkpoint {path}: {}", crate::checkpoint_owner::wrong_planner_message(.written_by, NAME))]
    WrongPlanner { path: PathBuf, written_by: String },
    #[error("checkpoint {path}: {problems}")]
    Tensors { path: PathBuf, problems: String },
    #[error("writing checkpoint {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("{0}")]
    Data(String),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("{0}")]
    Device(#[from] super::device::DeviceError),
}

/// Everything the model predicts for a batch.
pub struct ModelOutput {
    pub decoder: DecoderOutput,
    /// The adapter's maps (strides 8, 16, 32).
    pub features: Vec<Tensor>,
}

/// The image backbone of the configured variant.
enum Backbone {
    Vit(DinoV3Vit),
    ResNet(ResNet34),
}

/// How the backbone's maps become the three levels.
enum Adapter {
    Sta(Box<SpatialTuningAdapter>),
    Projection(Projection),
}

pub struct S2Planner {
    vs: nn::VarStore,
    meta: S2PlannerMeta,
    /// `None`: the ego-state-only control.
    images: Option<(Backbone, Adapter)>,
    decoder: Decoder,
}

impl std::fmt::Debug for S2Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("S2Planner").field("config", &self.meta.config.name).finish_non_exhaustive()
    }
}

impl S2Planner {
    /// A freshly initialised model on the CPU (libtorch's global seed decides the init).
    pub fn new(config: S2PlannerConfig) -> Result<Self, S2PlannerError> {
        Self::new_on(config, Device::Cpu)
    }

    /// A freshly initialised model with its parameters on `device` (see [`super::device::resolve_device`]).
    pub fn new_on(config: S2PlannerConfig, device: Device) -> Result<Self, S2PlannerError> {
        config.validate()?;
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let variant = config.variant();
        let (bp, ap) = (&root / "backbone", &root / "adapter");
        let d = config.decoder.d_model;
        let adapter = |dims: [usize; 3]| match variant.adapter {
            AdapterKind::Sta => {
                Adapter::Sta(Box::new(SpatialTuningAdapter::new(&ap, dims, config.adapter.conv_inplane, d)))
            }
            AdapterKind::Projection => Adapter::Projection(Projection::new(&ap, dims, d)),
        };
        let images = match variant.backbone {
            BackboneKind::Dinov3Vit => {
                let e = config.backbone.embed_dim;
                Some((Backbone::Vit(DinoV3Vit::new(&bp, &config.backbone)), adapter([e; 3])))
            }
            BackboneKind::Resnet34 => {
                Some((Backbone::ResNet(ResNet34::new(&bp)), adapter(super::resnet::LEVEL_CHANNELS)))
            }
            BackboneKind::None => None,
        };
        let decoder = Decoder::new(&(&root / "decoder"), &config.decoder, 3, &variant);
        let meta = S2PlannerMeta {
            format: CHECKPOINT_FORMAT.into(),
            planner: Some(NAME.into()),
            version: env!("CARGO_PKG_VERSION").into(),
            config,
            backbone_init: "random init".into(),
            training: None,
        };
        Ok(S2Planner { vs, meta, images, decoder })
    }

    pub fn config(&self) -> &S2PlannerConfig {
        &self.meta.config
    }

    pub fn meta(&self) -> &S2PlannerMeta {
        &self.meta
    }

    pub fn set_training_summary(&mut self, t: TrainingSummary) {
        self.meta.training = Some(t);
    }

    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// Trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.vs.trainable_variables().iter().map(|t| t.numel()).sum()
    }

    /// Trainable parameters by top-level part (backbone, adapter, decoder).
    pub fn parameters_by_part(&self) -> Vec<(String, usize)> {
        let mut parts: std::collections::BTreeMap<String, usize> = Default::default();
        for (name, t) in self.vs.variables() {
            if t.requires_grad() {
                let part = name.split('.').next().unwrap_or("").to_string();
                *parts.entry(part).or_default() += t.numel();
            }
        }
        parts.into_iter().collect()
    }

    /// The backbone's variables by official key.
    pub fn backbone_vars(&self) -> HashMap<String, Tensor> {
        self.vs
            .variables()
            .into_iter()
            .filter_map(|(k, v)| k.strip_prefix(BACKBONE_PREFIX).map(|s| (s.to_string(), v)))
            .collect()
    }

    /// Loads DINOv3 weights (official or Hugging Face layout) onto the backbone; nothing changes unless every key
    /// fits. An error for a variant without a DINOv3 backbone.
    pub fn load_backbone(&mut self, path: &Path) -> Result<(CheckpointLayout, LoadReport), S2PlannerError> {
        if self.backbone().is_none() {
            return Err(S2PlannerError::Data(format!(
                "{}: a DINOv3 backbone checkpoint needs `variant.backbone: dinov3_vit`; this configuration's is `{:?}`",
                path.display(),
                self.meta.config.variant().backbone
            )));
        }
        let b = &self.meta.config.backbone;
        let r = checkpoint::load_backbone(path, &self.backbone_vars(), b.rope_base, b.embed_dim / b.heads)?;
        self.meta.backbone_init = format!("{} ({:?} layout)", path.display(), r.0);
        Ok(r)
    }

    /// The DINOv3 backbone alone (for the fixture check): its taps and final hidden state. `None` for the ResNet
    /// and the ego-state-only variants.
    pub fn backbone(&self) -> Option<&DinoV3Vit> {
        match &self.images {
            Some((Backbone::Vit(v), _)) => Some(v),
            _ => None,
        }
    }

    /// Where the parameters live; [`Self::forward`] moves its batch there.
    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// Runs the model on its device (the batch is moved there). `train` switches batch-norm statistics and RoPE
    /// rescaling.
    pub fn forward(&self, batch: &Batch, train: bool) -> ModelOutput {
        self.forward_in(batch, train, Precision::Fp32)
    }

    /// [`Self::forward`] with the ViT's matrix products in `precision`.
    pub fn forward_in(&self, batch: &Batch, train: bool, precision: Precision) -> ModelOutput {
        self.forward_with(batch, train, &mut |vit, images| vit.forward_in(images, train, precision).taps)
    }

    /// [`Self::forward_in`] with gradient checkpointing of the ViT blocks: after the loss's `backward()`, call
    /// [`BlockReplay::backward`] on the replay to carry the gradients through the backbone
    /// ([`DinoV3Vit::forward_checkpointed`]). The replay is `None` without a ViT (nothing to checkpoint).
    pub fn forward_checkpointed(
        &self,
        batch: &Batch,
        train: bool,
        precision: Precision,
    ) -> (ModelOutput, Option<BlockReplay>) {
        let mut replay = None;
        let out = self.forward_with(batch, train, &mut |vit, images| {
            let (o, r) = vit.forward_checkpointed(images, train, precision);
            replay = Some(r);
            o.taps
        });
        (out, replay)
    }

    fn forward_with(
        &self,
        batch: &Batch,
        train: bool,
        vit_taps: &mut dyn FnMut(&DinoV3Vit, &Tensor) -> Vec<Tensor>,
    ) -> ModelOutput {
        let moved = batch.on(self.device());
        let batch = &moved;
        let Some((backbone, adapter)) = &self.images else {
            return ModelOutput { decoder: self.decoder.forward(&batch.ego, None), features: Vec::new() };
        };
        let maps = match backbone {
            Backbone::Vit(vit) => {
                let taps = vit_taps(vit, &batch.images);
                match adapter {
                    Adapter::Sta(_) => taps,
                    // Ablation A1: the last tap, at every level.
                    Adapter::Projection(_) => {
                        vec![taps[2].shallow_clone(), taps[2].shallow_clone(), taps[2].shallow_clone()]
                    }
                }
            }
            Backbone::ResNet(r) => r.forward(&batch.images, train),
        };
        let features = match adapter {
            Adapter::Sta(sta) => sta.forward(&maps, &batch.images, train),
            Adapter::Projection(p) => p.forward(&maps, &batch.images, train),
        };
        let cams = CameraFeatures {
            levels: &features,
            img_from_ego: &batch.img_from_ego,
            width_px: batch.width_px,
            height_px: batch.height_px,
        };
        let decoder = self.decoder.forward(&batch.ego, Some(&cams));
        ModelOutput { decoder, features }
    }

    /// The planned trajectory of each scene: the best-scoring mode of the last stage, `[B, L, 3]` as rows of 24.
    pub fn plan(&self, batch: &Batch) -> Vec<[f32; 24]> {
        let out = tch::no_grad(|| {
            let o = self.forward(batch, false).decoder;
            let last = o.stages.last().unwrap_or(&o.coarse).shallow_clone();
            let best = o.scores.argmax(1, false);
            let s = last.size();
            let ix = best.view([s[0], 1, 1, 1]).expand([s[0], 1, s[2], s[3]], false);
            last.gather(1, &ix, false).squeeze_dim(1).contiguous()
        });
        let b = out.size()[0] as usize;
        let mut flat = vec![0f32; b * 24];
        out.to_device(Device::Cpu).to_kind(Kind::Float).copy_data(&mut flat, b * 24);
        flat.chunks(24).map(|c| c.try_into().expect("chunk of 24")).collect()
    }

    pub(crate) fn snapshot(&self) -> HashMap<String, Tensor> {
        crate::weights::snapshot(&self.vs)
    }

    pub(crate) fn restore(&self, snap: &HashMap<String, Tensor>) {
        crate::weights::restore(&self.vs, snap)
    }

    /// Writes the checkpoint atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<(), S2PlannerError> {
        let json = serde_json::to_string(&self.meta)
            .map_err(|e| S2PlannerError::Write { path: path.into(), message: e.to_string() })?;
        write_tensor_file(path, self.vs.variables().into_iter().collect(), META_KEY, &json)
    }

    /// Reads and checks a checkpoint written by [`Self::save`], onto the CPU.
    pub fn load(path: &Path) -> Result<Self, S2PlannerError> {
        Self::load_on(path, Device::Cpu)
    }

    /// [`Self::load`] with the parameters on `device`.
    pub fn load_on(path: &Path, device: Device) -> Result<Self, S2PlannerError> {
        let bytes = std::fs::read(path).map_err(|source| S2PlannerError::Read { path: path.into(), source })?;
        let json =
            metadata_entry(&bytes, path, META_KEY)?.ok_or_else(|| S2PlannerError::NoMetadata { path: path.into() })?;
        if let Some(other) = crate::checkpoint_owner::written_by(&json).filter(|p| p != NAME) {
            return Err(S2PlannerError::WrongPlanner { path: path.into(), written_by: other });
        }
        let meta: S2PlannerMeta = serde_json::from_str(&json)
            .map_err(|e| S2PlannerError::BadMetadata { path: path.into(), message: e.to_string() })?;
        if meta.format != CHECKPOINT_FORMAT {
            return Err(S2PlannerError::BadMetadata {
                path: path.into(),
                message: format!("format is `{}`, this build reads `{CHECKPOINT_FORMAT}`", meta.format),
            });
        }
        meta.config
            .validate()
            .map_err(|e| S2PlannerError::BadMetadata { path: path.into(), message: e.to_string() })?;
        let mut model = S2Planner::new_on(meta.config.clone(), device)?;
        model.meta = meta;
        let file = checkpoint::parse_safetensors(&bytes, path)
            .map_err(|e| S2PlannerError::Tensors { path: path.into(), problems: e.to_string() })?;
        let vars: HashMap<String, Tensor> = model.vs.variables();
        let report = checkpoint::assign(&vars, &file);
        if !report.is_complete() {
            return Err(S2PlannerError::Tensors { path: path.into(), problems: report.problems() });
        }
        Ok(model)
    }
}

/// Writes `tensors` (as float32, sorted by name) and one metadata entry `key: json` to a safetensors file,
/// atomically (sim::output's writer: temporary file beside it, synced, renamed).
pub(crate) fn write_tensor_file(
    path: &Path,
    mut tensors: Vec<(String, Tensor)>,
    key: &str,
    json: &str,
) -> Result<(), S2PlannerError> {
    let werr = |message: String| S2PlannerError::Write { path: path.into(), message };
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let mut blobs = Vec::with_capacity(tensors.len());
    for (name, t) in &tensors {
        let t = t.detach().to_device(Device::Cpu).to_kind(Kind::Float).contiguous();
        let n = t.numel();
        let mut data = vec![0f32; n];
        t.copy_data(&mut data, n);
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        blobs.push((name.clone(), shape, data.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()));
    }
    let mut views = Vec::with_capacity(blobs.len());
    for (name, shape, bytes) in &blobs {
        let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
            .map_err(|e| werr(format!("{e:?}")))?;
        views.push((name.clone(), v));
    }
    let info = Some(HashMap::from([(key.to_string(), json.to_string())]));
    let bytes = safetensors::tensor::serialize(views, &info).map_err(|e| werr(format!("{e:?}")))?;
    sim::output::write_atomic(path, &bytes).map_err(|e| werr(e.to_string()))
}

fn not_safetensors(path: &Path, e: safetensors::SafeTensorError) -> S2PlannerError {
    S2PlannerError::NotSafetensors { path: path.into(), message: format!("{e:?}") }
}

/// The header metadata entry `key` of the safetensors bytes of `path` (`None` when absent).
fn metadata_entry(bytes: &[u8], path: &Path, key: &str) -> Result<Option<String>, S2PlannerError> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| not_safetensors(path, e))?;
    Ok(header.metadata().as_ref().and_then(|m| m.get(key)).cloned())
}

/// Reads a file written by [`write_tensor_file`]: every tensor (float32, on the CPU) and the metadata entry `key`.
pub(crate) fn read_tensor_file(path: &Path, key: &str) -> Result<(HashMap<String, Tensor>, String), S2PlannerError> {
    let bytes = std::fs::read(path).map_err(|source| S2PlannerError::Read { path: path.into(), source })?;
    let json = metadata_entry(&bytes, path, key)?
        .ok_or_else(|| S2PlannerError::BadMetadata { path: path.into(), message: format!("no `{key}` entry") })?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| not_safetensors(path, e))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(S2PlannerError::Tensors {
                path: path.into(),
                problems: format!("`{name}` is {:?}, expected F32", view.dtype()),
            });
        }
        let data: Vec<f32> =
            view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
        out.insert(name, Tensor::from_slice(&data).view(shape.as_slice()));
    }
    Ok((out, json))
}
