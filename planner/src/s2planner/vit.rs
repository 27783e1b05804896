//! The DINOv3 ViT backbone (facebookresearch/dinov3 `DinoVisionTransformer`, ViT-S/16 and ViT-B/16 layouts).
//!
//! Patch embedding (16 × 16 conv) → [class, 4 registers, patches] → pre-norm blocks
//! `x += γ1 ⊙ Attn(LN1 x); x += γ2 ⊙ MLP(LN2 x)` → final LayerNorm. The attention's fused qkv bias is multiplied
//! by `bias_mask` (1 on q and v, 0 on k: DINOv3's `mask_k_bias`), and RoPE rotates q and k of the patch tokens only
//! (prefix tokens pass unrotated): 16 periods per head-quarter (`rope_embed.periods`, stored bf16 in the official
//! checkpoints and used as loaded), coordinates normalised per axis ("separate": y = 2(r + ½)/H_p − 1), angles
//! `[y-angles | x-angles]` tiled twice, channel j paired with j + head_dim/2. The training-time coordinate
//! rescale is a flag, off by default.
//!
//! Variable names equal the official `state_dict` keys (under the prefix the caller gives), so an official
//! checkpoint converted to safetensors loads one to one (`super::checkpoint`). `mask_token` exists for that layout
//! but plays no part in the forward pass; it, `rope_embed.periods` and every `bias_mask` are non-trainable.

use tch::{nn, Kind, Tensor};

use super::config::BackboneConfig;

struct Block {
    norm1: nn::LayerNorm,
    qkv_weight: Tensor,
    qkv_bias: Tensor,
    bias_mask: Tensor,
    proj: nn::Linear,
    ls1: Tensor,
    norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
    ls2: Tensor,
}

/// The ViT.
pub struct DinoV3Vit {
    cfg: BackboneConfig,
    patch: nn::Conv2D,
    cls_token: Tensor,
    storage_tokens: Tensor,
    _mask_token: Tensor,
    periods: Tensor,
    blocks: Vec<Block>,
    norm: nn::LayerNorm,
}

/// What the backbone returns.
pub struct VitOutput {
    /// One map per configured tap: the block's output after the final LayerNorm, prefix tokens dropped,
    /// `[B, D, H/16, W/16]`.
    pub taps: Vec<Tensor>,
    /// The final LayerNorm over all tokens of the last block, `[B, 1 + registers + patches, D]`.
    pub last_hidden_state: Tensor,
}

fn ln(p: nn::Path, d: usize, eps: f64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![d as i64], nn::LayerNormConfig { eps, ..Default::default() })
}

impl DinoV3Vit {
    /// A freshly initialised backbone under `p` (truncated-normal-like init std 0.02 for tokens and weights, as
    /// DINOv3 does; LayerScale at `layerscale_init`; periods computed as `base^(2i / (head_dim/2))`).
    pub fn new(p: &nn::Path, cfg: &BackboneConfig) -> Self {
        let d = cfg.embed_dim as i64;
        let hd = (cfg.embed_dim / cfg.heads) as i64;
        let std = nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        let patch = nn::conv2d(
            p / "patch_embed" / "proj",
            3,
            d,
            cfg.patch_size as i64,
            nn::ConvConfig { stride: cfg.patch_size as i64, ..Default::default() },
        );
        let cls_token = p.var("cls_token", &[1, 1, d], std);
        let storage_tokens = p.var("storage_tokens", &[1, cfg.registers as i64, d], std);
        let _mask_token = p.zeros_no_train("mask_token", &[1, d]);
        let periods = (p / "rope_embed").zeros_no_train("periods", &[hd / 4]);
        tch::no_grad(|| {
            let n = hd / 4;
            let exps = Tensor::arange(n, (Kind::Float, p.device())) * (2.0 / (hd as f64 / 2.0));
            let v = Tensor::from(cfg.rope_base).to_kind(Kind::Float).pow(&exps);
            periods.shallow_clone().copy_(&v);
        });
        let lin = |q: nn::Path, i: i64, o: i64| {
            nn::linear(q, i, o, nn::LinearConfig { ws_init: std, bs_init: Some(nn::Init::Const(0.0)), bias: true })
        };
        let blocks = (0..cfg.depth)
            .map(|i| {
                let b = p / "blocks" / i;
                let qkv = &b / "attn" / "qkv";
                let bias_mask = qkv.ones_no_train("bias_mask", &[3 * d]);
                let _ = tch::no_grad(|| bias_mask.narrow(0, d, d).shallow_clone().fill_(0.0));
                Block {
                    norm1: ln(&b / "norm1", cfg.embed_dim, cfg.layer_norm_eps),
                    qkv_weight: qkv.var("weight", &[3 * d, d], std),
                    qkv_bias: qkv.var("bias", &[3 * d], nn::Init::Const(0.0)),
                    bias_mask,
                    proj: lin(&b / "attn" / "proj", d, d),
                    ls1: (&b / "ls1").var("gamma", &[d], nn::Init::Const(cfg.layerscale_init)),
                    norm2: ln(&b / "norm2", cfg.embed_dim, cfg.layer_norm_eps),
                    fc1: lin(&b / "mlp" / "fc1", d, cfg.ffn_dim as i64),
                    fc2: lin(&b / "mlp" / "fc2", cfg.ffn_dim as i64, d),
                    ls2: (&b / "ls2").var("gamma", &[d], nn::Init::Const(cfg.layerscale_init)),
                }
            })
            .collect();
        let norm = ln(p / "norm", cfg.embed_dim, cfg.layer_norm_eps);
        DinoV3Vit { cfg: cfg.clone(), patch, cls_token, storage_tokens, _mask_token, periods, blocks, norm }
    }

    pub fn config(&self) -> &BackboneConfig {
        &self.cfg
    }

    /// RoPE's cos and sin for an `hp × wp` patch grid: `[hp·wp, head_dim]` each.
    fn rope(&self, hp: i64, wp: i64, train: bool) -> (Tensor, Tensor) {
        let dev = self.periods.device();
        let ys = (Tensor::arange(hp, (Kind::Float, dev)) + 0.5) * (2.0 / hp as f64) - 1.0;
        let xs = (Tensor::arange(wp, (Kind::Float, dev)) + 0.5) * (2.0 / wp as f64) - 1.0;
        let mut y = ys.view([hp, 1]).expand([hp, wp], false).reshape([hp * wp, 1]);
        let mut x = xs.view([1, wp]).expand([hp, wp], false).reshape([hp * wp, 1]);
        if let (true, Some(r)) = (train, self.cfg.rope_rescale_train) {
            let u = f64::try_from(Tensor::rand([1], (Kind::Double, tch::Device::Cpu))).unwrap_or(0.5);
            let s = ((2.0 * u - 1.0) * r.ln()).exp();
            y = y * s;
            x = x * s;
        }
        let inv = self.periods.to_kind(Kind::Float).reciprocal().view([1, -1]) * (2.0 * std::f64::consts::PI);
        let angles = Tensor::cat(&[&y * &inv, &x * &inv], 1);
        let angles = Tensor::cat(&[&angles, &angles], 1);
        (angles.cos(), angles.sin())
    }

    /// Runs the backbone on normalised images `[B, 3, H, W]` (H, W multiples of 16).
    pub fn forward(&self, images: &Tensor, train: bool) -> VitOutput {
        let p = images.apply(&self.patch);
        let (b, d, hp, wp) = p.size4().expect("patch embedding is 4-D");
        let tokens = p.flatten(2, 3).transpose(1, 2);
        let mut h = Tensor::cat(
            &[
                self.cls_token.expand([b, 1, d], false),
                self.storage_tokens.expand([b, self.cfg.registers as i64, d], false),
                tokens,
            ],
            1,
        );
        let (cos, sin) = self.rope(hp, wp, train);
        let prefix = 1 + self.cfg.registers as i64;
        let mut taps = Vec::new();
        for (i, blk) in self.blocks.iter().enumerate() {
            h = self.block(blk, &h, &cos, &sin, prefix);
            if self.cfg.taps.contains(&i) {
                let t = h.apply(&self.norm).narrow(1, prefix, hp * wp);
                taps.push(t.transpose(1, 2).reshape([b, d, hp, wp]));
            }
        }
        VitOutput { taps, last_hidden_state: h.apply(&self.norm) }
    }

    fn block(&self, blk: &Block, h: &Tensor, cos: &Tensor, sin: &Tensor, prefix: i64) -> Tensor {
        let (b, n, d) = h.size3().expect("tokens are 3-D");
        let heads = self.cfg.heads as i64;
        let hd = d / heads;
        let y = h.apply(&blk.norm1);
        let bias = &blk.qkv_bias * &blk.bias_mask;
        let qkv = y.linear(&blk.qkv_weight, Some(&bias)).view([b, n, 3, heads, hd]).permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let q = rope_patches(&q, cos, sin, prefix);
        let k = rope_patches(&k, cos, sin, prefix);
        let att = (q.matmul(&k.transpose(-2, -1)) * (1.0 / (hd as f64).sqrt())).softmax(-1, Kind::Float);
        let o = att.matmul(&v).transpose(1, 2).reshape([b, n, d]).apply(&blk.proj);
        let h = h + &blk.ls1 * o;
        let m = h.apply(&blk.norm2).apply(&blk.fc1).gelu("none").apply(&blk.fc2);
        &h + &blk.ls2 * m
    }
}

/// Rotates the patch tokens of `x` `[B, heads, N, hd]` (the first `prefix` tokens unrotated).
fn rope_patches(x: &Tensor, cos: &Tensor, sin: &Tensor, prefix: i64) -> Tensor {
    let n = x.size()[2];
    let hd = x.size()[3];
    let pre = x.narrow(2, 0, prefix);
    let pat = x.narrow(2, prefix, n - prefix);
    let rot = Tensor::cat(&[-pat.narrow(3, hd / 2, hd / 2), pat.narrow(3, 0, hd / 2)], 3);
    let pat = &pat * cos + rot * sin;
    Tensor::cat(&[pre, pat], 2)
}

/// Multiply-accumulate FLOPs (×2) of one forward pass for an `h × w` input.
pub fn flops(cfg: &BackboneConfig, h: usize, w: usize) -> u64 {
    let d = cfg.embed_dim as u64;
    let np = (h / cfg.patch_size * (w / cfg.patch_size)) as u64;
    let n = np + 1 + cfg.registers as u64;
    let patch = 2 * np * d * 3 * (cfg.patch_size as u64).pow(2);
    let per_block = 2 * n * d * 3 * d + 2 * 2 * n * n * d + 2 * n * d * d + 2 * 2 * n * d * cfg.ffn_dim as u64;
    patch + cfg.depth as u64 * per_block
}
