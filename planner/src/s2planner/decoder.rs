//! The coarse-to-fine trajectory decoder (paper §3.3, Algorithm 1).
//!
//! Initial trajectory encoding: learned tokens `Q_traj` (M·L × D) attend (cross-attention) to the ego history,
//! embedded per frame by an MLP from (x/10, y/10, ψ, t) plus a learned frame embedding; then a DiT-style block
//! modulates `LN(Q)` with (scale, shift) from the ego status (speed/10, longitudinal acceleration/3, the 4-way
//! command) — `LN(Q)·(1 + scale) + shift` — and applies self-attention with a residual; an FFN with a residual and
//! an MLP give the coarse waypoints `T_0`. Then K spatial-transformer blocks, each TSA → LN → SCA → LN →
//! FFN (residual) → LN, with its own waypoint MLP `T_k = MLP_k(Q_k)`; the references of block k are `T_{k−1}`,
//! detached. The score head max-pools each mode's L tokens of `Q_K` and maps them to one logit.
//! Waypoint heads predict (x/10 m, y/10 m, ψ) in the ego frame, scaled back to metres; with
//! `constant_velocity_prior` they are relative to the constant-velocity extrapolation of the current longitudinal
//! speed (x_l = v_x · 0.5 s · (l + 1)), so that at initialisation every mode starts on that line, in front of the
//! cameras. That is a fixed prior, not a trajectory vocabulary (the modes remain learned tokens); it is off by
//! default because the paper has none. Without it the untrained modes start at the ego, where most anchors sit
//! behind or below the cameras, and SCA gets image features as the waypoints learn to move ahead.
//!
//! The ego-state-only control (`backbone: none`) is this decoder without SCA and its LayerNorm: each block is
//! TSA → LN → FFN (residual) → LN.

use tch::{nn, Kind, Tensor};

use super::config::{DecoderConfig, VariantConfig};
use super::sca::{CameraFeatures, SpatialCrossAttention};
use super::tsa::TrajectorySelfAttention;

/// Ego features the decoder reads (those of [`crate::ego_mlp::features`]: 4 history poses, vx, vy, ax, ay, command).
pub const EGO_FEATURES: i64 = crate::ego_mlp::INPUT_DIM as i64;
const HISTORY_FRAMES: i64 = crate::ego_mlp::HISTORY_POSES as i64;

/// Multi-head attention with its own projections.
pub struct Mha {
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    o: nn::Linear,
    heads: i64,
}

impl Mha {
    pub fn new(p: &nn::Path, d: i64, heads: i64) -> Self {
        let l = |n: &str| super::deform::xavier_linear(p / n, d, d);
        Mha { q: l("q_proj"), k: l("k_proj"), v: l("v_proj"), o: l("o_proj"), heads }
    }

    pub fn forward(&self, x: &Tensor, kv: &Tensor) -> Tensor {
        self.forward_kv(x, kv, kv)
    }

    /// Queries `x` `[B, Q, D]`, keys from `k_in` and values from `v_in` (both `[B, N, D]`).
    pub fn forward_kv(&self, x: &Tensor, k_in: &Tensor, v_in: &Tensor) -> Tensor {
        let (b, nq, d) = x.size3().expect("3-D");
        let nk = k_in.size()[1];
        let hd = d / self.heads;
        let split = |t: Tensor, n: i64| t.view([b, n, self.heads, hd]).transpose(1, 2);
        let q = split(x.apply(&self.q), nq);
        let k = split(k_in.apply(&self.k), nk);
        let v = split(v_in.apply(&self.v), nk);
        let att = (q.matmul(&k.transpose(-2, -1)) * (1.0 / (hd as f64).sqrt())).softmax(-1, Kind::Float);
        att.matmul(&v).transpose(1, 2).reshape([b, nq, d]).apply(&self.o)
    }
}

fn mlp(p: &nn::Path, dims: &[i64]) -> nn::Sequential {
    let mut s = nn::seq();
    for i in 0..dims.len() - 1 {
        s = s.add(nn::linear(p / i, dims[i], dims[i + 1], Default::default()));
        if i + 2 < dims.len() {
            s = s.add_fn(|x| x.relu());
        }
    }
    s
}

/// A waypoint head: Linear, LayerNorm, ReLU, Linear → 3, the last one initialised small (std 1e-3) so that
/// every mode starts on the prior.
fn waypoint_head(p: &nn::Path, d: i64) -> nn::Sequential {
    let small = nn::LinearConfig {
        ws_init: nn::Init::Randn { mean: 0.0, stdev: 1e-3 },
        bs_init: Some(nn::Init::Const(0.0)),
        bias: true,
    };
    nn::seq()
        .add(nn::linear(p / 0, d, d, Default::default()))
        .add(nn::layer_norm(p / 1, vec![d], Default::default()))
        .add_fn(|x| x.relu())
        .add(nn::linear(p / 3, d, 3, small))
}

fn ln(p: nn::Path, d: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![d], Default::default())
}

struct SpatialBlock {
    tsa: TrajectorySelfAttention,
    norm1: nn::LayerNorm,
    /// SCA and its LayerNorm; `None` in the ego-state-only control.
    sca: Option<(SpatialCrossAttention, nn::LayerNorm)>,
    ffn: nn::Sequential,
    norm3: nn::LayerNorm,
    head: nn::Sequential,
}

pub struct Decoder {
    cfg: DecoderConfig,
    cv_prior: bool,
    traj_tokens: Tensor,
    hist_mlp: nn::Sequential,
    hist_frame: Tensor,
    hist_attn: Mha,
    hist_norm: nn::LayerNorm,
    cond_mlp: nn::Sequential,
    self_attn: Mha,
    ffn: nn::Sequential,
    coarse_head: nn::Sequential,
    blocks: Vec<SpatialBlock>,
    score_head: nn::Sequential,
}

/// Everything the decoder predicts.
pub struct DecoderOutput {
    /// `T_0` `[B, M, L, 3]`.
    pub coarse: Tensor,
    /// `T_1 … T_K`, each `[B, M, L, 3]`.
    pub stages: Vec<Tensor>,
    /// Score logits `[B, M]`.
    pub scores: Tensor,
    /// Camera hits of the last block's queries `[B, cams, M·L]`.
    pub last_hits: Tensor,
}

impl Decoder {
    pub fn new(p: &nn::Path, cfg: &DecoderConfig, levels: i64, variant: &VariantConfig) -> Self {
        let d = cfg.d_model as i64;
        let f = cfg.ffn_dim as i64;
        let ml = (cfg.modes * cfg.waypoints) as i64;
        let std = nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        let blocks = (0..cfg.blocks)
            .map(|k| {
                let b = p / "blocks" / k;
                SpatialBlock {
                    tsa: TrajectorySelfAttention::new(&(&b / "tsa"), cfg),
                    norm1: ln(&b / "norm1", d),
                    sca: variant.has_images().then(|| {
                        (
                            SpatialCrossAttention::new(&(&b / "sca"), cfg, levels, variant.cross_attention),
                            ln(&b / "norm2", d),
                        )
                    }),
                    ffn: mlp(&(&b / "ffn"), &[d, f, d]),
                    norm3: ln(&b / "norm3", d),
                    head: waypoint_head(&(&b / "head"), d),
                }
            })
            .collect();
        Decoder {
            cfg: cfg.clone(),
            cv_prior: variant.constant_velocity_prior,
            traj_tokens: p.var("traj_tokens", &[ml, d], std),
            hist_mlp: mlp(&(p / "hist_mlp"), &[4, d, d]),
            hist_frame: p.var("hist_frame", &[HISTORY_FRAMES, d], std),
            hist_attn: Mha::new(&(p / "hist_attn"), d, cfg.heads as i64),
            hist_norm: ln(p / "hist_norm", d),
            cond_mlp: mlp(&(p / "cond_mlp"), &[6, d, 2 * d]),
            self_attn: Mha::new(&(p / "self_attn"), d, cfg.heads as i64),
            ffn: mlp(&(p / "ffn"), &[d, f, d]),
            coarse_head: waypoint_head(&(p / "coarse_head"), d),
            blocks,
            score_head: mlp(&(p / "score_head"), &[d, d, 1]),
        }
    }

    fn waypoints(&self, head: &nn::Sequential, q: &Tensor, prior: Option<&Tensor>) -> Tensor {
        let b = q.size()[0];
        let scale = Tensor::from_slice(&[10f32, 10.0, 1.0]).to_device(q.device());
        let t = (q.apply(head) * scale).view([b, self.cfg.modes as i64, self.cfg.waypoints as i64, 3]);
        match prior {
            Some(p) => t + p,
            None => t,
        }
    }

    /// The constant-velocity prior `[B, 1, L, 3]` from the raw ego features.
    fn cv_prior(&self, ego: &Tensor) -> Tensor {
        let b = ego.size()[0];
        let l = self.cfg.waypoints as i64;
        let vx = ego.select(1, 3 * HISTORY_FRAMES).view([b, 1, 1]);
        let t = ((Tensor::arange(l, (Kind::Float, ego.device())) + 1.0) * crate::interface::INTERVAL_LENGTH_S)
            .view([1, l, 1]);
        let x = vx * t;
        Tensor::cat(&[x.shallow_clone(), x.zeros_like(), x.zeros_like()], -1).view([b, 1, l, 3])
    }

    /// `ego` `[B, 20]` raw ego features; `cams` the camera features (`None` only for the ego-state-only control,
    /// which has no SCA).
    pub fn forward(&self, ego: &Tensor, cams: Option<&CameraFeatures>) -> DecoderOutput {
        let b = ego.size()[0];
        let d = self.cfg.d_model as i64;
        // Ego history: 4 frames of (x, y, ψ) at t = −1.5 … 0 s.
        let hist = ego.narrow(1, 0, 3 * HISTORY_FRAMES).view([b, HISTORY_FRAMES, 3]);
        let scale = Tensor::from_slice(&[0.1f32, 0.1, 1.0]).to_device(ego.device());
        let t = (Tensor::arange(HISTORY_FRAMES, (Kind::Float, ego.device())) * 0.5 - 0.5 * (HISTORY_FRAMES - 1) as f64)
            .view([1, HISTORY_FRAMES, 1])
            .expand([b, HISTORY_FRAMES, 1], false);
        let q_hist = Tensor::cat(&[hist * scale, t], -1).apply(&self.hist_mlp) + self.hist_frame.unsqueeze(0);
        let q0 = self.traj_tokens.unsqueeze(0).expand([b, -1, d], false);
        let q_coarse = (&q0 + self.hist_attn.forward(&q0, &q_hist)).apply(&self.hist_norm);
        // Status: speed, longitudinal acceleration, command.
        let o = 3 * HISTORY_FRAMES;
        let (vx, vy, ax) = (ego.select(1, o), ego.select(1, o + 1), ego.select(1, o + 2));
        let speed = (&vx * &vx + &vy * &vy).sqrt();
        let status = Tensor::cat(&[Tensor::stack(&[speed * 0.1, ax / 3.0], 1), ego.narrow(1, o + 4, 4)], 1);
        let mods = status.apply(&self.cond_mlp).unsqueeze(1);
        let (scale_m, shift_m) = (mods.narrow(2, 0, d), mods.narrow(2, d, d));
        let qn = q_coarse.layer_norm([d].as_slice(), None::<Tensor>, None::<Tensor>, 1e-6, false);
        let q_hat = qn * (scale_m + 1.0) + shift_m;
        let q_dit = &q_coarse + self.self_attn.forward(&q_hat, &q_hat);
        let mut q = &q_dit + q_dit.apply(&self.ffn);
        let prior = self.cv_prior.then(|| self.cv_prior(ego));
        let coarse = self.waypoints(&self.coarse_head, &q, prior.as_ref());
        let mut refs = coarse.detach();
        let mut stages = Vec::with_capacity(self.blocks.len());
        let mut last_hits = Tensor::zeros([b, 0, 0], (Kind::Float, ego.device()));
        for blk in &self.blocks {
            q = blk.tsa.forward(&q, &refs).apply(&blk.norm1);
            if let Some((sca, norm2)) = &blk.sca {
                let cams = cams.expect("a decoder with spatial cross-attention is given camera features");
                let (q2, hits) = sca.forward(&q, &refs, cams);
                q = q2.apply(norm2);
                last_hits = hits;
            }
            q = (&q + q.apply(&blk.ffn)).apply(&blk.norm3);
            let t = self.waypoints(&blk.head, &q, prior.as_ref());
            refs = t.detach();
            stages.push(t);
        }
        let (m, l) = (self.cfg.modes as i64, self.cfg.waypoints as i64);
        let pooled = q.view([b, m, l, d]).amax([2i64].as_slice(), false);
        let scores = pooled.apply(&self.score_head).view([b, m]);
        DecoderOutput { coarse, stages, scores, last_hits }
    }
}

/// Approximate FLOPs (×2 multiply-adds) of the decoder, dominated by its Linears and attention; `level_px`: the
/// stitched cells of each feature level (empty for the ego-state-only control).
pub fn flops(cfg: &DecoderConfig, level_px: &[u64], cross_attention: super::config::CrossAttentionKind) -> u64 {
    let d = cfg.d_model as u64;
    let f = cfg.ffn_dim as u64;
    let q = (cfg.modes * cfg.waypoints) as u64;
    let heads = cfg.heads as u64;
    let a = 5 * cfg.pillar_heights_m.len() as u64;
    let lv = level_px.len() as u64;
    let cams = 3u64;
    let lin = |n: u64, i: u64, o: u64| 2 * n * i * o;
    let mut total = 0;
    // init: cross-attention (4 keys), self-attention, FFN, head
    total += lin(q, d, d) * 2 + lin(4, d, d) * 2 + 2 * 2 * q * 4 * d;
    total += lin(q, d, d) * 4 + 2 * 2 * q * q * d;
    total += lin(q, d, f) + lin(q, f, d) + lin(q, d, d) + lin(q, d, 3);
    let value_px: u64 = level_px.iter().sum();
    for _ in 0..cfg.blocks {
        let tsa_p = 5 * cfg.tsa_points as u64;
        total += lin(q, d, heads * tsa_p * 3) + lin(q, d, d) * 2 + 2 * q * heads * tsa_p * (d / heads) * 4;
        let sca_p = a * cfg.sca_points as u64 * lv;
        if level_px.is_empty() {
            // The ego-state-only control has no SCA.
        } else if cross_attention == super::config::CrossAttentionKind::Dense {
            // Per camera: query and output projections of its copy of the queries, keys and values of its band,
            // the score and weighted-sum products over every cell; then the output projection.
            total +=
                cams * (lin(q, d, d) * 2 + 2 * 2 * q * (value_px / cams) * d) + lin(value_px, d, d) * 2 + lin(q, d, d);
        } else {
            total += lin(q, d, heads * sca_p * 3)
                + lin(value_px, d, d)
                + cams * 2 * q * heads * sca_p * (d / heads) * 4
                + lin(q, d, d);
        }
        total += lin(q, d, f) + lin(q, f, d) + lin(q, d, d) + lin(q, d, 3);
    }
    total + lin(cfg.modes as u64, d, d) + lin(cfg.modes as u64, d, 1)
}
