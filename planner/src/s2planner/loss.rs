//! The training objective (paper §3.4).
//!
//! Distance between two trajectories: the mean over waypoints of |dx| + |dy| + |dψ| (iPad's L1; heading not
//! wrapped).
//! * Intermediate: `Σ_{k=0..K} α^(K−k) · mean_batch min_m L1(T_k^m, T_gt)`, with k = 0 the coarse prediction and
//!   k = K the last block (so the final stage is in this sum too, as the paper writes it).
//! * Final stage: m* = argmin_m L1(T_K^m, T_gt) (the label-best mode, one-hot label S_label); pred-best =
//!   argmax_m S_pred; `L_f = (L1(T_pred, T_gt) + L1(T_label, T_gt) + L1(T_pred, T_label)) / 3 + λ · BCE(σ(S_pred),
//!   S_label)` (BCE averaged over modes and batch).
//! * Total: `L_f + L_intermediate`.

use tch::{Kind, Reduction, Tensor};

use super::config::LossConfig;

/// `[B, M, L, 3]` vs `[B, L, 3]` → `[B, M]`.
pub fn mode_l1(traj: &Tensor, gt: &Tensor) -> Tensor {
    (traj - gt.unsqueeze(1)).abs().sum_dim_intlist([-1i64].as_slice(), false, Kind::Float).mean_dim(
        [-1i64].as_slice(),
        false,
        Kind::Float,
    )
}

/// `[B, L, 3]` vs `[B, L, 3]` → `[B]`.
fn pair_l1(a: &Tensor, b: &Tensor) -> Tensor {
    (a - b).abs().sum_dim_intlist([-1i64].as_slice(), false, Kind::Float).mean_dim(
        [-1i64].as_slice(),
        false,
        Kind::Float,
    )
}

fn pick(traj: &Tensor, idx: &Tensor) -> Tensor {
    let s = traj.size();
    let ix = idx.view([s[0], 1, 1, 1]).expand([s[0], 1, s[2], s[3]], false);
    traj.gather(1, &ix, false).squeeze_dim(1)
}

/// The loss terms of one batch (scalars).
pub struct LossTerms {
    pub total: Tensor,
    pub intermediate: Tensor,
    pub final_traj: Tensor,
    pub score_bce: Tensor,
    /// L1 of the pred-best trajectory to the expert (the planner's output).
    pub pred_gt: Tensor,
}

/// `coarse` and `stages`: the decoder's trajectories; `scores` `[B, M]` logits; `gt` `[B, L, 3]`.
pub fn loss(cfg: &LossConfig, coarse: &Tensor, stages: &[Tensor], scores: &Tensor, gt: &Tensor) -> LossTerms {
    let all: Vec<&Tensor> = std::iter::once(coarse).chain(stages.iter()).collect();
    let k_last = all.len() - 1;
    let mut intermediate = Tensor::zeros([], (Kind::Float, gt.device()));
    for (k, t) in all.iter().enumerate() {
        let w = cfg.alpha.powi((k_last - k) as i32);
        let min = mode_l1(t, gt).amin([1i64].as_slice(), false).mean(Kind::Float);
        intermediate = intermediate + min * w;
    }
    let last = all[k_last];
    let d = mode_l1(last, gt);
    let label_idx = d.argmin(1, false);
    let pred_idx = scores.argmax(1, false);
    let t_label = pick(last, &label_idx);
    let t_pred = pick(last, &pred_idx);
    let pred_gt = pair_l1(&t_pred, gt).mean(Kind::Float);
    let label_gt = pair_l1(&t_label, gt).mean(Kind::Float);
    let pred_label = pair_l1(&t_pred, &t_label).mean(Kind::Float);
    let m = scores.size()[1];
    let label = label_idx.one_hot(m).to_kind(Kind::Float);
    let score_bce = scores.binary_cross_entropy_with_logits(&label, None::<Tensor>, None::<Tensor>, Reduction::Mean);
    let final_traj = (&pred_gt + label_gt + pred_label) / 3.0;
    let total = &final_traj + &score_bce * cfg.lambda + &intermediate;
    LossTerms { total, intermediate, final_traj, score_bce, pred_gt }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_terms_by_hand() {
        // B = 1, M = 2, L = 1: mode 0 is 1 m off in x, mode 1 exact; scores favour mode 0.
        let gt = Tensor::from_slice(&[5f32, 0.0, 0.0]).view([1, 1, 3]);
        let t = Tensor::from_slice(&[6f32, 0.0, 0.0, 5.0, 0.0, 0.0]).view([1, 2, 1, 3]);
        let coarse = Tensor::from_slice(&[7f32, 0.0, 0.0, 8.0, 0.0, 0.0]).view([1, 2, 1, 3]);
        let scores = Tensor::from_slice(&[2f32, -1.0]).view([1, 2]);
        let cfg = LossConfig { alpha: 0.1, lambda: 1.0 };
        let l = loss(&cfg, &coarse, &[t], &scores, &gt);
        let f = |t: &Tensor| f64::try_from(t).unwrap();
        // intermediate: 0.1 · min(2, 3) + 1 · min(1, 0) = 0.2
        assert!((f(&l.intermediate) - 0.2).abs() < 1e-6);
        // pred = mode 0 (L1 1), label = mode 1 (0), pred-label 1 → (1 + 0 + 1) / 3
        assert!((f(&l.final_traj) - 2.0 / 3.0).abs() < 1e-6);
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        let bce = -((1.0 - sig(2.0)).ln() + sig(-1.0).ln()) / 2.0;
        assert!((f(&l.score_bce) - bce).abs() < 1e-6);
        assert!((f(&l.total) - (0.2 + 2.0 / 3.0 + bce)).abs() < 1e-5);
    }
}
