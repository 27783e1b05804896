//! The MLP and its input / output normalisation.

use super::*;

/// The MLP with its normalisation.
pub struct EgoMlp {
    pub(super) vs: nn::VarStore,
    pub(super) layers: Vec<nn::Linear>,
    pub(super) meta: EgoMlpMeta,
    pub(super) in_mean: Tensor,
    pub(super) in_std: Tensor,
    pub(super) out_mean: Tensor,
    pub(super) out_std: Tensor,
}

impl std::fmt::Debug for EgoMlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EgoMlp").field("meta", &self.meta).finish_non_exhaustive()
    }
}

/// Expected tensor names and shapes for the given dims, in layer order.
pub fn expected_tensors(
    input_dim: usize,
    hidden_dim: usize,
    hidden_layers: usize,
    output_dim: usize,
) -> Vec<(String, Vec<usize>)> {
    let mut dims = vec![input_dim];
    dims.extend(std::iter::repeat_n(hidden_dim, hidden_layers));
    dims.push(output_dim);
    let mut out = Vec::new();
    for i in 0..dims.len() - 1 {
        out.push((format!("fc{i}.weight"), vec![dims[i + 1], dims[i]]));
        out.push((format!("fc{i}.bias"), vec![dims[i + 1]]));
    }
    out
}

impl EgoMlp {
    /// A freshly initialised model (libtorch's default Linear init, from its global seed) with `meta`'s dims and
    /// normalisation.
    pub fn new(meta: EgoMlpMeta) -> Self {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut dims = vec![meta.input_dim];
        dims.extend(std::iter::repeat_n(meta.hidden_dim, meta.hidden_layers));
        dims.push(meta.output_dim);
        let root = vs.root();
        let layers = (0..dims.len() - 1)
            .map(|i| nn::linear(&root / format!("fc{i}"), dims[i] as i64, dims[i + 1] as i64, Default::default()))
            .collect();
        let t = |v: &[f32]| Tensor::from_slice(v).view([1, v.len() as i64]);
        EgoMlp {
            in_mean: t(&meta.input_mean),
            in_std: t(&meta.input_std),
            out_mean: t(&meta.output_mean),
            out_std: t(&meta.output_std),
            vs,
            layers,
            meta,
        }
    }

    pub fn meta(&self) -> &EgoMlpMeta {
        &self.meta
    }

    /// Number of trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.vs.trainable_variables().iter().map(|t| t.numel()).sum()
    }

    /// Raw features `[B, 20]` → raw poses `[B, 24]` (x0, y0, h0, x1, …).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = (x - &self.in_mean) / &self.in_std;
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h);
            if i + 1 < n {
                h = h.relu();
            }
        }
        h * &self.out_std + &self.out_mean
    }

    /// Predicts the poses of a batch of feature rows (no autograd).
    pub fn predict(&self, rows: &[[f32; INPUT_DIM]]) -> Vec<[f32; OUTPUT_DIM]> {
        if rows.is_empty() {
            return Vec::new();
        }
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let x = Tensor::from_slice(&flat).view([rows.len() as i64, INPUT_DIM as i64]);
        let y = tch::no_grad(|| self.forward(&x)).contiguous();
        let mut out = vec![0f32; rows.len() * OUTPUT_DIM];
        y.copy_data(&mut out, rows.len() * OUTPUT_DIM);
        out.chunks(OUTPUT_DIM).map(|c| c.try_into().expect("chunk of OUTPUT_DIM")).collect()
    }

    pub(super) fn snapshot(&self) -> HashMap<String, Tensor> {
        crate::weights::snapshot(&self.vs)
    }

    pub(super) fn restore(&self, snap: &HashMap<String, Tensor>) {
        crate::weights::restore(&self.vs, snap)
    }
}
