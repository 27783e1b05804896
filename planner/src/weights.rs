//! Copies of a model's weights in memory (feature `torch`): the best epoch's weights are kept aside during
//! training and put back at its end (checkpoint selection on validation, `ego_mlp` and `s2planner`).

use std::collections::HashMap;

use tch::{nn::VarStore, Tensor};

/// A detached copy of every variable (parameters and buffers) of `vs`, by name.
pub fn snapshot(vs: &VarStore) -> HashMap<String, Tensor> {
    vs.variables().into_iter().map(|(k, v)| (k, v.detach().copy())).collect()
}

/// Writes a [`snapshot`] of the same store back into its variables.
pub fn restore(vs: &VarStore, snap: &HashMap<String, Tensor>) {
    for (k, v) in vs.variables() {
        let mut v = v;
        tch::no_grad(|| v.copy_(&snap[&k]));
    }
}
