//! Spatial cross-attention: each trajectory query samples the camera features around the projections of its 3-D
//! anchors (5 ground points × pillar heights) with each camera's own calibration.
//!
//! For every camera c the stitched maps are cut into c's band (columns [c·W_s, (c+1)·W_s) at stride s) and the
//! deformable attention runs with the anchors' camera-local normalised coordinates as references; anchors that
//! are invalid in c (behind it or outside its image) are masked before the softmax. Camera c counts as hit by a
//! query when one of its anchors is valid there; the result is the mean over hit cameras, then an output
//! projection, added to the query. **No camera hit:** the query passes unchanged (the update is exactly 0) —
//! the paper leaves this case open; BEVFormer would add the projection's bias.
//!
//! Ablation A2 (`cross_attention: dense`) replaces the deformable sampling by plain multi-head cross-attention of
//! each query over every feature of camera c's band (the three levels' cells together, a 2-D sine encoding of the
//! cell's normalised position in the band added to the keys); hits, averaging and the output projection stay.

use tch::{nn, Kind, Tensor};

use super::config::{CrossAttentionKind, DecoderConfig};
use super::decoder::Mha;
use super::deform::{xavier_linear, DeformAttn};
use super::projection::{footprint_points, pillar_anchors, project};

enum Reader {
    Deformable(DeformAttn),
    Dense(Mha),
}

pub struct SpatialCrossAttention {
    attn: Reader,
    output_proj: nn::Linear,
    cfg: DecoderConfig,
}

/// DETR's 2-D sine position encoding of a `h × w` grid, `[h·w, d]` (d/2 channels for y, then d/2 for x; each
/// half sin and cos interleaved at frequencies 10000^(−2i/(d/2))), positions normalised to (0, 2π].
fn sine_positions(h: i64, w: i64, d: i64, device: tch::Device) -> Tensor {
    let half = (d / 2) as usize;
    let two_pi = 2.0 * std::f64::consts::PI;
    let channel = |pos: f64, i: usize| {
        let a = pos / 10000f64.powf((2 * (i / 2)) as f64 / half as f64);
        (if i % 2 == 0 { a.sin() } else { a.cos() }) as f32
    };
    let mut out = Vec::with_capacity((h * w * d) as usize);
    for y in 0..h {
        for x in 0..w {
            let (py, px) = ((y + 1) as f64 * two_pi / h as f64, (x + 1) as f64 * two_pi / w as f64);
            out.extend((0..half).map(|i| channel(py, i)));
            out.extend((0..half).map(|i| channel(px, i)));
            out.extend(std::iter::repeat_n(0f32, d as usize - 2 * half));
        }
    }
    Tensor::from_slice(&out).view([h * w, d]).to_device(device)
}

/// The feature levels and camera geometry SCA samples from.
pub struct CameraFeatures<'a> {
    /// Stitched maps `[B, D, H_s, cams·W_s]`, one per level.
    pub levels: &'a [Tensor],
    /// `[B, cams, 3, 4]`, each camera's img_from_ego for its resized `width × height` image.
    pub img_from_ego: &'a Tensor,
    pub width_px: f64,
    pub height_px: f64,
}

impl SpatialCrossAttention {
    pub fn new(p: &nn::Path, cfg: &DecoderConfig, levels: i64, kind: CrossAttentionKind) -> Self {
        let d = cfg.d_model as i64;
        let anchors = 5 * cfg.pillar_heights_m.len() as i64;
        let attn = match kind {
            CrossAttentionKind::Deformable => Reader::Deformable(DeformAttn::new(
                &(p / "attn"),
                d,
                cfg.heads as i64,
                levels,
                anchors,
                cfg.sca_points as i64,
            )),
            CrossAttentionKind::Dense => Reader::Dense(Mha::new(&(p / "dense_attn"), d, cfg.heads as i64)),
        };
        SpatialCrossAttention { attn, output_proj: xavier_linear(p / "output_proj", d, d), cfg: cfg.clone() }
    }

    /// `q` `[B, Q, D]`, `traj` `[B, M, L, 3]` (detached). Also returns the hit mask `[B, cams, Q]`.
    pub fn forward(&self, q: &Tensor, traj: &Tensor, cams: &CameraFeatures) -> (Tensor, Tensor) {
        let (b, nq, d) = q.size3().expect("tokens are 3-D");
        let c = cams.img_from_ego.size()[1];
        let [hl, hw, r] = self.cfg.footprint_m;
        let anchors = pillar_anchors(&footprint_points(traj, hl, hw, r), &self.cfg.pillar_heights_m);
        let a = anchors.size()[2];
        let (uv, valid) = project(&anchors, cams.img_from_ego, cams.width_px, cams.height_px);
        // Far-off projections (behind a camera) are masked; keep their coordinates finite for grid_sample.
        let uv = uv.clamp(-2.0, 3.0).reshape([b * c, nq, a, 2]);
        let valid_bc = valid.reshape([b * c, nq, a]);
        let bands: Vec<Tensor> = cams
            .levels
            .iter()
            .map(|f| {
                let (_, dd, hs, ws) = f.size4().expect("feature maps are 4-D");
                f.view([b, dd, hs, c, ws / c]).permute([0, 3, 1, 2, 4]).reshape([b * c, dd, hs, ws / c])
            })
            .collect();
        let q_rep = q.unsqueeze(1).expand([b, c, nq, d], false).reshape([b * c, nq, d]);
        let out = match &self.attn {
            Reader::Deformable(attn) => attn.forward(&q_rep, &bands, &uv, Some(&valid_bc)),
            Reader::Dense(mha) => {
                let (values, keys): (Vec<Tensor>, Vec<Tensor>) = bands
                    .iter()
                    .map(|f| {
                        let (_, dd, hs, wc) = f.size4().expect("bands are 4-D");
                        let v = f.flatten(2, 3).transpose(1, 2);
                        let k = &v + sine_positions(hs, wc, dd, f.device()).unsqueeze(0);
                        (v, k)
                    })
                    .unzip();
                mha.forward_kv(&q_rep, &Tensor::cat(&keys, 1), &Tensor::cat(&values, 1))
            }
        }
        .view([b, c, nq, d]);
        let hit = valid.any_dim(-1, false).to_kind(Kind::Float);
        let n_hit = hit.sum_dim_intlist([1i64].as_slice(), false, Kind::Float);
        let agg = (out * hit.unsqueeze(-1)).sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
            / n_hit.clamp_min(1.0).unsqueeze(-1);
        let any = n_hit.gt(0.0).to_kind(Kind::Float).unsqueeze(-1);
        (q + agg.apply(&self.output_proj) * any, hit)
    }
}
