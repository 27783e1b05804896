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

use super::config::{BackboneConfig, Precision};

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
        self.forward_in(images, train, Precision::Fp32)
    }

    /// [`Self::forward`] with the matrix products in `precision` (see [`Precision`]).
    pub fn forward_in(&self, images: &Tensor, train: bool, precision: Precision) -> VitOutput {
        let e = self.embed(images, train, precision);
        let mut h = e.tokens.shallow_clone();
        let mut taps = Vec::new();
        for (i, blk) in self.blocks.iter().enumerate() {
            h = self.block(blk, &h, &e, precision);
            if self.cfg.taps.contains(&i) {
                taps.push(self.tap(&h, &e));
            }
        }
        VitOutput { taps, last_hidden_state: h.apply(&self.norm) }
    }

    /// The forward pass for gradient checkpointing: the blocks run without autograd, keeping only each block's
    /// input; the taps and the final state are built from leaves that require gradients, so the caller's
    /// backward pass stops there. [`BlockReplay::backward`] then recomputes one block at a time, with autograd,
    /// and carries the gradient down to the patch embedding. Same arithmetic as [`Self::forward_in`] (RoPE's
    /// cos/sin, and its random rescale in training, are computed once and reused by the replay).
    pub fn forward_checkpointed(&self, images: &Tensor, train: bool, precision: Precision) -> (VitOutput, BlockReplay) {
        let (e, inputs, h) = tch::no_grad(|| {
            let e = self.embed(images, train, precision);
            let mut inputs = Vec::with_capacity(self.blocks.len());
            let mut h = e.tokens.shallow_clone();
            for blk in &self.blocks {
                let next = self.block(blk, &h, &e, precision);
                inputs.push(std::mem::replace(&mut h, next));
            }
            (e, inputs, h)
        });
        let leaf = |t: &Tensor| t.detach().set_requires_grad(true);
        let mut leaves = Vec::new();
        let mut taps = Vec::new();
        for i in 0..self.blocks.len() {
            if self.cfg.taps.contains(&i) {
                let l = leaf(if i + 1 < self.blocks.len() { &inputs[i + 1] } else { &h });
                taps.push(self.tap(&l, &e));
                leaves.push((i + 1, l));
            }
        }
        let last = leaf(&h);
        let out = VitOutput { taps, last_hidden_state: last.apply(&self.norm) };
        leaves.push((self.blocks.len(), last));
        (out, BlockReplay { images: images.shallow_clone(), precision, embed: e, inputs, leaves })
    }

    /// Patch embedding, prefix tokens and RoPE's tables.
    fn embed(&self, images: &Tensor, train: bool, precision: Precision) -> Embedded {
        let (tokens, hp, wp) = self.tokens(images, precision);
        let (cos, sin) = self.rope(hp, wp, train);
        Embedded { tokens, cos, sin, prefix: 1 + self.cfg.registers as i64, hp, wp }
    }

    /// `[class, registers, patches]` `[B, 1 + registers + hp·wp, D]`, hp, wp.
    fn tokens(&self, images: &Tensor, precision: Precision) -> (Tensor, i64, i64) {
        let p = match precision.kind() {
            None => images.apply(&self.patch),
            Some(k) => images
                .to_kind(k)
                .conv2d(
                    &self.patch.ws.to_kind(k),
                    self.patch.bs.as_ref().map(|b| b.to_kind(k)),
                    [self.cfg.patch_size as i64; 2],
                    [0, 0],
                    [1, 1],
                    1,
                )
                .to_kind(Kind::Float),
        };
        let (b, d, hp, wp) = p.size4().expect("patch embedding is 4-D");
        let tokens = p.flatten(2, 3).transpose(1, 2);
        let tokens = Tensor::cat(
            &[
                self.cls_token.expand([b, 1, d], false),
                self.storage_tokens.expand([b, self.cfg.registers as i64, d], false),
                tokens,
            ],
            1,
        );
        (tokens, hp, wp)
    }

    /// A tap's map: the final LayerNorm of `h`, prefix tokens dropped, `[B, D, hp, wp]`.
    fn tap(&self, h: &Tensor, e: &Embedded) -> Tensor {
        let (b, _, d) = h.size3().expect("tokens are 3-D");
        let t = h.apply(&self.norm).narrow(1, e.prefix, e.hp * e.wp);
        t.transpose(1, 2).reshape([b, d, e.hp, e.wp])
    }

    fn block(&self, blk: &Block, h: &Tensor, e: &Embedded, precision: Precision) -> Tensor {
        let (b, n, d) = h.size3().expect("tokens are 3-D");
        let heads = self.cfg.heads as i64;
        let hd = d / heads;
        let mm = precision.kind();
        let y = h.apply(&blk.norm1);
        let bias = &blk.qkv_bias * &blk.bias_mask;
        let qkv = linear_in(&y, &blk.qkv_weight, Some(&bias), mm).view([b, n, 3, heads, hd]).permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let q = rope_patches(&q, &e.cos, &e.sin, e.prefix);
        let k = rope_patches(&k, &e.cos, &e.sin, e.prefix);
        let att = (matmul_in(&q, &k.transpose(-2, -1), mm) * (1.0 / (hd as f64).sqrt())).softmax(-1, Kind::Float);
        let o = matmul_in(&att, &v, mm).transpose(1, 2).reshape([b, n, d]);
        let o = linear_in(&o, &blk.proj.ws, blk.proj.bs.as_ref(), mm);
        let h = h + &blk.ls1 * o;
        let m = linear_in(&h.apply(&blk.norm2), &blk.fc1.ws, blk.fc1.bs.as_ref(), mm).gelu("none");
        let m = linear_in(&m, &blk.fc2.ws, blk.fc2.bs.as_ref(), mm);
        &h + &blk.ls2 * m
    }
}

/// The patch embedding's output and what every block needs beside it.
struct Embedded {
    /// `[B, 1 + registers + patches, D]`.
    tokens: Tensor,
    cos: Tensor,
    sin: Tensor,
    prefix: i64,
    hp: i64,
    wp: i64,
}

/// What [`DinoV3Vit::forward_checkpointed`] kept: each block's input (no autograd history) and the leaves its
/// outputs were given to the caller through.
pub struct BlockReplay {
    images: Tensor,
    precision: Precision,
    embed: Embedded,
    /// `inputs[i]`: the input of block `i`.
    inputs: Vec<Tensor>,
    /// (index `j` of the hidden state after `j` blocks, its leaf).
    leaves: Vec<(usize, Tensor)>,
}

impl BlockReplay {
    /// After the caller's `backward()` has filled the leaves' gradients: replays the blocks from the last to the
    /// first, each with autograd, back-propagating the gradient of its output (`(out · g).sum().backward()`,
    /// whose gradient with respect to `out` is exactly `g`), then the patch embedding and the prefix tokens.
    /// Parameter gradients accumulate as one backward pass would leave them.
    pub fn backward(self, vit: &DinoV3Vit) {
        let add = |a: Option<Tensor>, b: Option<Tensor>| match (a, b) {
            (Some(a), Some(b)) => Some(a + b),
            (a, b) => a.or(b),
        };
        // The gradient reaching the hidden state after `j` blocks through its leaves (the last state has two when
        // the last block is also a tap: its tap and the final state).
        let grad_of = |j: usize| -> Option<Tensor> {
            self.leaves
                .iter()
                .filter(|(k, _)| *k == j)
                .map(|(_, l)| l.grad())
                .filter(|g| g.defined())
                .fold(None, |acc, g| add(acc, Some(g)))
        };
        let mut g = grad_of(vit.blocks.len());
        for (i, blk) in vit.blocks.iter().enumerate().rev() {
            let Some(go) = g.take() else {
                // Nothing downstream of this block's output reached the loss.
                g = grad_of(i);
                continue;
            };
            let x = self.inputs[i].detach().set_requires_grad(true);
            let out = vit.block(blk, &x, &self.embed, self.precision);
            (out * go).sum(Kind::Float).backward();
            let gx = x.grad();
            g = add(gx.defined().then_some(gx), grad_of(i));
        }
        if let Some(go) = g {
            // The tokens alone: RoPE's tables (and their random rescale) are not drawn again.
            (vit.tokens(&self.images, self.precision).0 * go).sum(Kind::Float).backward();
        }
    }
}

/// `x · wᵀ + b`, in `kind` when given (the result back in float32).
fn linear_in(x: &Tensor, w: &Tensor, b: Option<&Tensor>, kind: Option<Kind>) -> Tensor {
    match kind {
        None => x.linear(w, b),
        Some(k) => x.to_kind(k).linear(&w.to_kind(k), b.map(|b| b.to_kind(k)).as_ref()).to_kind(Kind::Float),
    }
}

/// `a @ b`, in `kind` when given (the result back in float32).
fn matmul_in(a: &Tensor, b: &Tensor, kind: Option<Kind>) -> Tensor {
    match kind {
        None => a.matmul(b),
        Some(k) => a.to_kind(k).matmul(&b.to_kind(k)).to_kind(Kind::Float),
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
