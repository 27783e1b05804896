//! The model's configuration: one JSON file holds every size, count and loss weight
//! (`planner/configs/s2planner_{s16,b16,tiny}.json`).

use serde::{Deserialize, Serialize};

/// The switches [`S2PlannerConfig::builtin`] accepts after a base name, and what each sets in the variant.
pub const VARIANT_SWITCHES: [(&str, &str); 5] = [
    ("ego-only", "backbone: none (the ego-state-only control)"),
    ("resnet34", "backbone: resnet34 (ablation A0)"),
    ("no-sta", "adapter: projection (ablations A0, A1)"),
    ("dense", "cross_attention: dense (ablations A0–A2)"),
    ("cv-prior", "constant_velocity_prior: true"),
];

/// `format` of a configuration file: the current one, with the [`VariantConfig`] block.
pub const CONFIG_FORMAT: &str = "s2sim-s2planner-config/2";
/// The first format (no `variant` block; read as the paper's model with the constant-velocity prior on, which is
/// what it meant), still accepted so that older files and checkpoints load unchanged.
pub const CONFIG_FORMAT_V1: &str = "s2sim-s2planner-config/1";

/// The whole model and its training objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct S2PlannerConfig {
    /// [`CONFIG_FORMAT`].
    pub format: String,
    /// A label for reports (`s2planner-s16`, …).
    pub name: String,
    /// The model variant: the paper's model, its ablations, the ego-state-only control. Required in format `/2`,
    /// absent in format `/1` (see [`Self::variant`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<VariantConfig>,
    pub image: ImageConfig,
    pub backbone: BackboneConfig,
    pub adapter: AdapterConfig,
    pub decoder: DecoderConfig,
    pub loss: LossConfig,
    pub training: TrainingConfig,
}

/// Which image backbone (paper ablation A0; `none`: the ego-state-only control).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackboneKind {
    /// The DINOv3 ViT of `backbone` (the paper).
    Dinov3Vit,
    /// A ResNet-34 (torchvision's layout) whose stages 2–4 (strides 8, 16, 32) are the feature levels; the
    /// `backbone` block is then unused.
    Resnet34,
    /// No image branch at all: the same decoder and training without spatial cross-attention — the ego-state-only
    /// control the paper asks for.
    None,
}

/// How the backbone's maps become the three feature levels (paper ablation A1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdapterKind {
    /// DEIMv2's Spatial Tuning Adapter (its detail CNN fused with the backbone's maps).
    Sta,
    /// No adapter: the ViT's last tap resized to strides 8, 16 and 32 (the ResNet's stages as they are), each
    /// projected to the decoder's width by a 1 × 1 convolution and batch norm.
    Projection,
}

/// How the trajectory queries read the camera features (paper ablation A2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CrossAttentionKind {
    /// Multi-scale deformable attention around the projected anchors (the paper).
    Deformable,
    /// Plain multi-head cross-attention over every feature of each camera's band (all levels, 2-D sine position
    /// encoding on the keys), camera hits and averaging as in the deformable case.
    Dense,
}

/// The model variant (format `/2`). The paper's model is `dinov3_vit`, `sta`, `deformable`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    pub backbone: BackboneKind,
    pub adapter: AdapterKind,
    pub cross_attention: CrossAttentionKind,
    /// Waypoints predicted relative to the constant-velocity extrapolation of the current speed (`true`) or to the
    /// ego's current pose (`false`, the default: the paper has no such prior).
    pub constant_velocity_prior: bool,
}

impl VariantConfig {
    /// The paper's model, no prior.
    pub fn paper() -> Self {
        VariantConfig {
            backbone: BackboneKind::Dinov3Vit,
            adapter: AdapterKind::Sta,
            cross_attention: CrossAttentionKind::Deformable,
            constant_velocity_prior: false,
        }
    }

    /// What a format `/1` configuration meant: the paper's model with the constant-velocity prior.
    pub fn format_v1() -> Self {
        VariantConfig { constant_velocity_prior: true, ..Self::paper() }
    }

    /// Whether the model reads camera images.
    pub fn has_images(&self) -> bool {
        self.backbone != BackboneKind::None
    }
}

/// Each camera's image after resizing; the three front cameras are stitched side by side to `height × 3·width`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageConfig {
    /// Per camera, px; a multiple of 32 so that every feature level splits into whole camera bands.
    pub width_px: u32,
    /// px; a multiple of 32.
    pub height_px: u32,
}

/// The DINOv3 ViT (official hub configurations: ViT-S/16 = 384 × 12 × 6 heads, ViT-B/16 = 768 × 12 × 12 heads).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneConfig {
    pub embed_dim: usize,
    pub depth: usize,
    pub heads: usize,
    /// MLP hidden width (4 · embed_dim for S and B).
    pub ffn_dim: usize,
    pub patch_size: usize,
    /// Register ("storage") tokens.
    pub registers: usize,
    /// 0-based indices of the blocks whose outputs (after the final LayerNorm) feed the adapter (3 of them).
    pub taps: Vec<usize>,
    pub layer_norm_eps: f64,
    pub rope_base: f64,
    /// LayerScale init (DINOv3: 1e-5).
    pub layerscale_init: f64,
    /// DINOv3's training-time RoPE coordinate rescale (2.0 in pretraining); `null`: off (the default).
    #[serde(default)]
    pub rope_rescale_train: Option<f64>,
}

/// DEIMv2's Spatial Tuning Adapter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdapterConfig {
    /// Width C of the detail CNN (its maps have 2C, 4C, 4C channels at strides 8, 16, 32).
    pub conv_inplane: usize,
}

/// The coarse-to-fine trajectory decoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecoderConfig {
    /// Token width D (also the adapter's output width).
    pub d_model: usize,
    pub heads: usize,
    pub ffn_dim: usize,
    /// M: trajectory modes.
    pub modes: usize,
    /// L: waypoints per mode (8 at 0.5 s for NAVSIM).
    pub waypoints: usize,
    /// K: spatial-transformer blocks.
    pub blocks: usize,
    /// Sampling points per reference point in trajectory self-attention (5 references: waypoint + 4 corners).
    pub tsa_points: usize,
    /// Sampling points per 3-D anchor and level in spatial cross-attention.
    pub sca_points: usize,
    /// Pillar heights z_j of the 3-D anchors, m above the ground (ego frame).
    pub pillar_heights_m: Vec<f64>,
    /// TSA's reference region: x in [x_min, x_max] forward, y in [y_min, y_max] left (m), normalised to [0, 1].
    pub tsa_region_m: [f64; 4],
    /// Ego footprint for the corner references: half length, half width, rear axle → centre (m).
    pub footprint_m: [f64; 3],
}

/// The training objective (paper §3.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// α: stage k of K gets weight α^(K−k) in the intermediate min-over-modes loss.
    pub alpha: f64,
    /// λ: weight of the BCE score loss in the final-stage loss.
    pub lambda: f64,
}

/// The optimiser (paper: Adam with weight decay).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    /// Adam with L2 weight decay added to the gradient (`torch.optim.Adam(weight_decay=…)`; the paper).
    Adam,
    /// AdamW: decoupled weight decay (`torch.optim.AdamW`).
    Adamw,
}

/// Arithmetic of the ViT backbone's matrix products (patch embedding, qkv, attention, projections, MLP).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// float32 throughout.
    #[default]
    Fp32,
    /// Mixed precision as `torch.autocast(dtype=torch.bfloat16)` treats these operations: their inputs and
    /// weights cast to bfloat16, the products accumulated by the kernel and returned as float32; LayerNorm,
    /// softmax, RoPE, LayerScale and the residual stream stay float32, and so do the weights (the optimiser
    /// updates float32 masters; gradients flow back through the casts).
    Bf16,
}

impl Precision {
    /// The kind the products run in (`None`: float32 as they are).
    pub fn kind(self) -> Option<tch::Kind> {
        match self {
            Precision::Fp32 => None,
            Precision::Bf16 => Some(tch::Kind::BFloat16),
        }
    }
}

/// Optimiser defaults (the paper's manuscript: Adam, β = (0.9, 0.999), lr 1e-4 with polynomial decay to 1e-5,
/// weight decay 1e-2, gradient clipping at 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    /// `adam` (the paper; the default when absent) or `adamw`.
    #[serde(default = "adam")]
    pub optimizer: OptimizerKind,
    /// The backbone's learning rate is `learning_rate ×` this (1: the same as the rest).
    #[serde(default = "one")]
    pub backbone_lr_multiplier: f64,
    pub learning_rate: f64,
    /// Polynomial decay over all optimiser steps: `lr(t) = (lr − lr_end)·(1 − t/T)^power + lr_end`; `null`: constant.
    #[serde(default)]
    pub final_learning_rate: Option<f64>,
    /// The decay's power (1: linear).
    #[serde(default = "one")]
    pub decay_power: f64,
    pub weight_decay: f64,
    pub grad_clip_norm: f64,
    pub batch_size: usize,
    pub epochs: usize,
    /// The ViT's matrix products in training and validation: `fp32` (default) or `bf16` ([`Precision`]).
    #[serde(default)]
    pub precision: Precision,
    /// Gradient checkpointing of the ViT blocks: only each block's input is kept through the forward pass and
    /// the blocks are recomputed one at a time in the backward pass (activation memory of one block instead of
    /// all; about one more forward pass of the backbone). Needs the DINOv3 backbone. The gradients are those of
    /// the plain pass.
    #[serde(default)]
    pub checkpoint_vit_blocks: bool,
}

fn one() -> f64 {
    1.0
}

fn adam() -> OptimizerKind {
    OptimizerKind::Adam
}

/// A configuration that cannot be built, naming the field.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("config field `{field}`: {message}")]
pub struct ConfigError {
    pub field: String,
    pub message: String,
}

fn bad(field: &str, message: impl Into<String>) -> ConfigError {
    ConfigError { field: field.into(), message: message.into() }
}

impl S2PlannerConfig {
    /// Parses and validates a configuration file's text; errors name the field.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let cfg: S2PlannerConfig = serde_path_to_error_free(de)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The built-in configurations (the files in `planner/configs/`): `s16`, `b16`, `tiny`, each optionally
    /// followed by variant switches joined with `+` (see [`VARIANT_SWITCHES`]): `tiny+ego-only`,
    /// `s16+no-sta+dense` (ablation A1), `tiny+resnet34+no-sta+dense` (A0), `tiny+cv-prior`. The name becomes
    /// the configuration's `name`. `None` for an unknown base or switch.
    pub fn builtin(name: &str) -> Option<Self> {
        let mut parts = name.split('+');
        let text = match parts.next()? {
            "s16" | "s2planner-s16" => include_str!("../../configs/s2planner_s16.json"),
            "b16" | "s2planner-b16" => include_str!("../../configs/s2planner_b16.json"),
            "tiny" | "s2planner-tiny" => include_str!("../../configs/s2planner_tiny.json"),
            _ => return None,
        };
        let mut cfg = Self::from_json(text).expect("built-in configurations are valid (unit test)");
        let mut v = cfg.variant();
        let mut any = false;
        for switch in parts {
            any = true;
            match switch {
                "ego-only" => v.backbone = BackboneKind::None,
                "resnet34" => v.backbone = BackboneKind::Resnet34,
                "no-sta" => v.adapter = AdapterKind::Projection,
                "dense" => v.cross_attention = CrossAttentionKind::Dense,
                "cv-prior" => v.constant_velocity_prior = true,
                _ => return None,
            }
        }
        if any {
            cfg.variant = Some(v);
            cfg.name = format!("s2planner-{name}").replace("s2planner-s2planner-", "s2planner-");
        }
        Some(cfg)
    }

    /// The model variant (a format `/1` configuration: [`VariantConfig::format_v1`]).
    pub fn variant(&self) -> VariantConfig {
        self.variant.clone().unwrap_or_else(VariantConfig::format_v1)
    }

    /// Checks every constraint the model relies on.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match (self.format.as_str(), &self.variant) {
            (CONFIG_FORMAT, Some(_)) | (CONFIG_FORMAT_V1, None) => {}
            (CONFIG_FORMAT, None) => return Err(bad("variant", "missing (required in format `/2`)")),
            (CONFIG_FORMAT_V1, Some(_)) => {
                return Err(bad("variant", format!("not part of format `{CONFIG_FORMAT_V1}`; use `{CONFIG_FORMAT}`")))
            }
            _ => {
                return Err(bad(
                    "format",
                    format!("must be `{CONFIG_FORMAT}` (or `{CONFIG_FORMAT_V1}`), got `{}`", self.format),
                ))
            }
        }
        let i = &self.image;
        if i.width_px == 0 || i.width_px % 32 != 0 {
            return Err(bad("image.width_px", format!("must be a positive multiple of 32, got {}", i.width_px)));
        }
        if i.height_px == 0 || i.height_px % 32 != 0 {
            return Err(bad("image.height_px", format!("must be a positive multiple of 32, got {}", i.height_px)));
        }
        let b = &self.backbone;
        if b.patch_size != 16 {
            return Err(bad("backbone.patch_size", format!("must be 16 (DINOv3 /16), got {}", b.patch_size)));
        }
        if b.heads == 0 || b.embed_dim % b.heads != 0 || (b.embed_dim / b.heads) % 4 != 0 {
            return Err(bad(
                "backbone.heads",
                format!("embed_dim / heads must be a multiple of 4 (RoPE), got {} / {}", b.embed_dim, b.heads),
            ));
        }
        if b.depth == 0 || b.ffn_dim == 0 {
            return Err(bad("backbone.depth", "depth and ffn_dim must be ≥ 1"));
        }
        if b.taps.len() != 3 || b.taps.iter().any(|&t| t >= b.depth) || b.taps.windows(2).any(|w| w[0] >= w[1]) {
            return Err(bad(
                "backbone.taps",
                format!("must be 3 increasing block indices below depth {}, got {:?}", b.depth, b.taps),
            ));
        }
        if !(b.layer_norm_eps > 0.0 && b.rope_base > 1.0) {
            return Err(bad("backbone.rope_base", "layer_norm_eps must be > 0 and rope_base > 1"));
        }
        if let Some(r) = b.rope_rescale_train {
            if !(r >= 1.0) {
                return Err(bad("backbone.rope_rescale_train", format!("must be ≥ 1 or null, got {r}")));
            }
        }
        if self.adapter.conv_inplane == 0 {
            return Err(bad("adapter.conv_inplane", "must be ≥ 1"));
        }
        let d = &self.decoder;
        if d.heads == 0 || d.d_model % d.heads != 0 || d.d_model % 2 != 0 {
            return Err(bad(
                "decoder.heads",
                format!("d_model ({}) must be even and divisible by heads ({})", d.d_model, d.heads),
            ));
        }
        if d.waypoints != crate::interface::NUM_POSES {
            return Err(bad(
                "decoder.waypoints",
                format!("must be {} (NAVSIM: 8 poses at 0.5 s), got {}", crate::interface::NUM_POSES, d.waypoints),
            ));
        }
        for (f, v) in [
            ("decoder.modes", d.modes),
            ("decoder.blocks", d.blocks),
            ("decoder.tsa_points", d.tsa_points),
            ("decoder.sca_points", d.sca_points),
            ("decoder.ffn_dim", d.ffn_dim),
        ] {
            if v == 0 {
                return Err(bad(f, "must be ≥ 1"));
            }
        }
        if d.pillar_heights_m.is_empty() || d.pillar_heights_m.iter().any(|z| !z.is_finite()) {
            return Err(bad("decoder.pillar_heights_m", "must hold at least one finite height"));
        }
        let r = d.tsa_region_m;
        if !(r.iter().all(|v| v.is_finite()) && r[1] > r[0] && r[3] > r[2]) {
            return Err(bad(
                "decoder.tsa_region_m",
                format!("must be [x_min, x_max, y_min, y_max] with max > min, got {r:?}"),
            ));
        }
        if !(d.footprint_m.iter().all(|v| v.is_finite()) && d.footprint_m[0] > 0.0 && d.footprint_m[1] > 0.0) {
            return Err(bad("decoder.footprint_m", "must be [half_length > 0, half_width > 0, rear_axle_to_centre]"));
        }
        if !(self.loss.alpha >= 0.0 && self.loss.lambda >= 0.0) {
            return Err(bad("loss.alpha", "alpha and lambda must be ≥ 0"));
        }
        let t = &self.training;
        if self.variant().backbone != BackboneKind::Dinov3Vit {
            if t.checkpoint_vit_blocks {
                return Err(bad("training.checkpoint_vit_blocks", "needs `variant.backbone: dinov3_vit`"));
            }
            if t.precision != Precision::Fp32 {
                return Err(bad(
                    "training.precision",
                    "bf16 applies to the DINOv3 backbone; `variant.backbone` is not",
                ));
            }
        }
        if !(t.learning_rate > 0.0 && t.weight_decay >= 0.0 && t.grad_clip_norm > 0.0 && t.batch_size > 0) {
            return Err(bad(
                "training.learning_rate",
                "learning_rate > 0, weight_decay ≥ 0, grad_clip_norm > 0, batch_size ≥ 1",
            ));
        }
        if !(t.backbone_lr_multiplier >= 0.0 && t.backbone_lr_multiplier.is_finite()) {
            return Err(bad(
                "training.backbone_lr_multiplier",
                format!("must be finite and ≥ 0, got {}", t.backbone_lr_multiplier),
            ));
        }
        if let Some(f) = t.final_learning_rate {
            if !(f >= 0.0 && f <= t.learning_rate) {
                return Err(bad("training.final_learning_rate", format!("must be in [0, learning_rate], got {f}")));
            }
        }
        if !(t.decay_power > 0.0 && t.decay_power.is_finite()) {
            return Err(bad("training.decay_power", format!("must be > 0, got {}", t.decay_power)));
        }
        Ok(())
    }

    /// 3-D anchors per waypoint query in SCA: (waypoint + 4 corners) × pillar heights.
    pub fn sca_anchors(&self) -> usize {
        5 * self.decoder.pillar_heights_m.len()
    }

    /// Stitched input: (height, 3 · width) px.
    pub fn stitched_size(&self) -> (i64, i64) {
        (self.image.height_px as i64, 3 * self.image.width_px as i64)
    }
}

/// serde_json with the failing field's path in the message.
fn serde_path_to_error_free<'de, T: Deserialize<'de>>(
    de: &mut serde_json::Deserializer<serde_json::de::StrRead<'de>>,
) -> Result<T, ConfigError> {
    let v: T =
        serde_path_to_error::deserialize(&mut *de).map_err(|e| bad(&e.path().to_string(), e.inner().to_string()))?;
    de.end().map_err(|e| bad(".", format!("trailing characters: {e}")))?;
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_configs_are_valid_and_official_sizes() {
        let s = S2PlannerConfig::builtin("s16").unwrap();
        assert_eq!((s.backbone.embed_dim, s.backbone.depth, s.backbone.heads, s.backbone.ffn_dim), (384, 12, 6, 1536));
        let b = S2PlannerConfig::builtin("b16").unwrap();
        assert_eq!((b.backbone.embed_dim, b.backbone.depth, b.backbone.heads, b.backbone.ffn_dim), (768, 12, 12, 3072));
        assert!(S2PlannerConfig::builtin("tiny").is_some());
        assert!(S2PlannerConfig::builtin("nope").is_none());
    }

    #[test]
    fn errors_name_the_field() {
        let mut v: serde_json::Value = serde_json::from_str(include_str!("../../configs/s2planner_tiny.json")).unwrap();
        v["image"]["width_px"] = 100.into();
        let e = S2PlannerConfig::from_json(&v.to_string()).unwrap_err();
        assert_eq!(e.field, "image.width_px");
        v["image"]["width_px"] = "wide".into();
        let e = S2PlannerConfig::from_json(&v.to_string()).unwrap_err();
        assert_eq!(e.field, "image.width_px", "{e}");
        let mut v: serde_json::Value = serde_json::from_str(include_str!("../../configs/s2planner_tiny.json")).unwrap();
        v["decoder"]["waypoints"] = 6.into();
        assert_eq!(S2PlannerConfig::from_json(&v.to_string()).unwrap_err().field, "decoder.waypoints");
        v["decoder"]["surprise"] = 1.into();
        assert!(S2PlannerConfig::from_json(&v.to_string()).unwrap_err().message.contains("unknown field"));
    }
}
