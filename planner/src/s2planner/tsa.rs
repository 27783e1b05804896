//! Trajectory self-attention: deformable attention over the M × L grid of trajectory tokens.
//!
//! The value is the token grid itself, laid out as a one-level map of height M (modes) and width L (waypoints),
//! as iPad does. Each query's 5 reference points (its waypoint and the 4 footprint corners at that pose) are
//! normalised over the paper's region, x ∈ [0, 32] m forward → the waypoint (width) axis and y ∈ [−32, 32] m →
//! the mode (height) axis (the paper leaves the grid semantics open; iPad normalises both axes over ±32 m).
//! Offsets and weights come from the query plus a learned positional encoding ([waypoint row | mode row], D/2
//! each); the output is projected and added to the query.

use tch::{nn, Tensor};

use super::config::DecoderConfig;
use super::deform::{xavier_linear, DeformAttn};
use super::projection::{footprint_points, POINTS_PER_WAYPOINT};

pub struct TrajectorySelfAttention {
    attn: DeformAttn,
    output_proj: nn::Linear,
    mode_pos: Tensor,
    waypoint_pos: Tensor,
    cfg: DecoderConfig,
}

impl TrajectorySelfAttention {
    pub fn new(p: &nn::Path, cfg: &DecoderConfig) -> Self {
        let d = cfg.d_model as i64;
        let std = nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        TrajectorySelfAttention {
            attn: DeformAttn::new(&(p / "attn"), d, cfg.heads as i64, 1, POINTS_PER_WAYPOINT, cfg.tsa_points as i64),
            output_proj: xavier_linear(p / "output_proj", d, d),
            mode_pos: p.var("mode_pos", &[cfg.modes as i64, d / 2], std),
            waypoint_pos: p.var("waypoint_pos", &[cfg.waypoints as i64, d - d / 2], std),
            cfg: cfg.clone(),
        }
    }

    /// `q` `[B, M·L, D]` (query index m·L + l), `traj` `[B, M, L, 3]` (detached reference waypoints).
    pub fn forward(&self, q: &Tensor, traj: &Tensor) -> Tensor {
        let (b, n, d) = q.size3().expect("tokens are 3-D");
        let (m, l) = (self.cfg.modes as i64, self.cfg.waypoints as i64);
        let pos = Tensor::cat(
            &[
                self.waypoint_pos.unsqueeze(0).expand([m, l, d - d / 2], false),
                self.mode_pos.unsqueeze(1).expand([m, l, d / 2], false),
            ],
            -1,
        )
        .view([1, m * l, d]);
        let [hl, hw, r] = self.cfg.footprint_m;
        let pts = footprint_points(traj, hl, hw, r);
        let [x0, x1, y0, y1] = self.cfg.tsa_region_m;
        let lo = Tensor::from_slice(&[x0 as f32, y0 as f32]).to_device(q.device());
        let span = Tensor::from_slice(&[(x1 - x0) as f32, (y1 - y0) as f32]).to_device(q.device());
        let refs = (pts - lo) / span;
        let value = q.transpose(1, 2).reshape([b, d, m, l]);
        let out = self.attn.forward(&(q + pos), &[value], &refs, None);
        debug_assert_eq!(out.size(), vec![b, n, d]);
        q + out.apply(&self.output_proj)
    }
}
