//! Multi-scale deformable attention (Deformable-DETR's `MSDeformAttn`, pure-PyTorch path), with several reference
//! points per query and an optional validity mask per reference.
//!
//! For query q with reference points r_a (normalised, x along the width) the module samples
//! `loc = r_a + Δ / (W_l, H_l)` at every level l, head h and point p (Δ from a Linear of the query, in feature pixels
//! of that level), bilinearly with `grid_sample` (g = 2·loc − 1, `align_corners = false`, zero padding), and sums
//! the samples with weights soft-maxed jointly over levels × references × points per head. A masked reference gets
//! weight 0 (its logits are lowered by 10⁴ before the softmax). Init: offset weights 0 with Deformable-DETR's
//! direction pattern in the bias, attention weights 0 (uniform), value projection Xavier-uniform.

use tch::{nn, Kind, Tensor};

pub struct DeformAttn {
    sampling_offsets: nn::Linear,
    attention_weights: nn::Linear,
    value_proj: nn::Linear,
    heads: i64,
    levels: i64,
    refs: i64,
    points: i64,
}

fn xavier(i: i64, o: i64) -> nn::Init {
    let b = (6.0 / (i + o) as f64).sqrt();
    nn::Init::Uniform { lo: -b, up: b }
}

/// A Linear with Xavier-uniform weights and zero bias.
pub fn xavier_linear(p: nn::Path, i: i64, o: i64) -> nn::Linear {
    nn::linear(p, i, o, nn::LinearConfig { ws_init: xavier(i, o), bs_init: Some(nn::Init::Const(0.0)), bias: true })
}

impl DeformAttn {
    pub fn new(p: &nn::Path, d: i64, heads: i64, levels: i64, refs: i64, points: i64) -> Self {
        let n_off = heads * levels * refs * points;
        let zero = nn::LinearConfig { ws_init: nn::Init::Const(0.0), bs_init: Some(nn::Init::Const(0.0)), bias: true };
        let sampling_offsets = nn::linear(p / "sampling_offsets", d, n_off * 2, zero);
        tch::no_grad(|| {
            let mut bias = Vec::with_capacity((n_off * 2) as usize);
            for h in 0..heads {
                let th = 2.0 * std::f64::consts::PI * h as f64 / heads as f64;
                let (c, s) = (th.cos(), th.sin());
                let m = c.abs().max(s.abs());
                for _ in 0..levels {
                    for _ in 0..refs {
                        for k in 0..points {
                            bias.push((c / m * (k + 1) as f64) as f32);
                            bias.push((s / m * (k + 1) as f64) as f32);
                        }
                    }
                }
            }
            if let Some(b) = &sampling_offsets.bs {
                b.shallow_clone().copy_(&Tensor::from_slice(&bias));
            }
        });
        DeformAttn {
            sampling_offsets,
            attention_weights: nn::linear(p / "attention_weights", d, n_off, zero),
            value_proj: xavier_linear(p / "value_proj", d, d),
            heads,
            levels,
            refs,
            points,
        }
    }

    /// `query` `[N, Lq, D]`; `values`: one raw map per level `[N, D, H_l, W_l]` (projected here); `refs`
    /// `[N, Lq, refs, 2]` normalised (x, y); `mask` `[N, Lq, refs]` (bool, true = usable) or none. Returns
    /// `[N, Lq, D]` (no output projection).
    pub fn forward(&self, query: &Tensor, values: &[Tensor], refs: &Tensor, mask: Option<&Tensor>) -> Tensor {
        let (n, lq, d) = query.size3().expect("query is 3-D");
        let (h, lv, a, p) = (self.heads, self.levels, self.refs, self.points);
        assert_eq!(values.len() as i64, lv, "one value map per level");
        let dh = d / h;
        let mut vals = Vec::with_capacity(values.len());
        let mut norm = Vec::with_capacity(values.len() * 2);
        for v in values {
            let (_, _, hl, wl) = v.size4().expect("value maps are 4-D");
            let x = v.permute([0, 2, 3, 1]).apply(&self.value_proj).view([n, hl, wl, h, dh]).permute([0, 3, 4, 1, 2]);
            vals.push(x.reshape([n * h, dh, hl, wl]));
            norm.push(wl as f32);
            norm.push(hl as f32);
        }
        let norm = Tensor::from_slice(&norm).to_device(query.device()).view([1i64, 1, 1, lv, 1, 1, 2].as_slice());
        let off = query.apply(&self.sampling_offsets).view([n, lq, h, lv, a, p, 2].as_slice()) / norm;
        let loc = (refs.view([n, lq, 1, 1, a, 1, 2].as_slice()) + off).view([n, lq, h, lv, a * p, 2]);
        let mut logits = query.apply(&self.attention_weights).view([n, lq, h, lv, a, p]);
        if let Some(m) = mask {
            let pen = (m.to_kind(Kind::Float) - 1.0) * 1e4;
            logits = logits + pen.view([n, lq, 1, 1, a, 1]);
        }
        let w = logits.view([n, lq, h, lv * a * p]).softmax(-1, Kind::Float).view([n, lq, h, lv, a * p]);
        sample(&vals, &loc, &w)
    }
}

/// The sampling core: `values` per level `[N·heads, dh, H_l, W_l]`, `loc` `[N, Lq, heads, levels, P, 2]` in
/// [0, 1], `weights` `[N, Lq, heads, levels, P]` → `[N, Lq, heads·dh]`.
pub fn sample(values: &[Tensor], loc: &Tensor, weights: &Tensor) -> Tensor {
    let s = loc.size();
    let (n, lq, h, lv, p) = (s[0], s[1], s[2], s[3], s[4]);
    let dh = values[0].size()[1];
    let grids = loc * 2.0 - 1.0;
    let sampled: Vec<Tensor> = values
        .iter()
        .enumerate()
        .map(|(l, v)| {
            let g = grids.select(3, l as i64).permute([0, 2, 1, 3, 4]).reshape([n * h, lq, p, 2]);
            v.grid_sampler(&g, 0, 0, false)
        })
        .collect();
    let stacked = Tensor::stack(&sampled, -2).view([n * h, dh, lq, lv * p]);
    let w = weights.permute([0, 2, 1, 3, 4]).reshape([n * h, 1, lq, lv * p]);
    (stacked * w).sum_dim_intlist([-1i64].as_slice(), false, Kind::Float).view([n, h * dh, lq]).transpose(1, 2)
}
