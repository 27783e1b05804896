//! The optimiser: Adam with L2 weight decay (the paper) or AdamW, parameter groups, gradient clipping — with its
//! state in plain tensors so that a training run can be checkpointed and resumed exactly.
//!
//! # Scheme
//!
//! Every trainable variable, in name order, is one parameter with its own first and second moments `m`, `v`.
//! Each step (β₁ = 0.9, β₂ = 0.999, ε = 1e-8, `t` = steps so far + 1), following `torch.optim.Adam` /
//! `torch.optim.AdamW` (`amsgrad = false`, non-fused) operation for operation:
//!
//! * Adam: `g ← g + λ·p`; AdamW: `p ← p·(1 − lr·λ)`;
//! * `m ← β₁·m + (1 − β₁)·g`, `v ← β₂·v + (1 − β₂)·g²`;
//! * `p ← p − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε)`.
//!
//! `lr` is the step's learning rate times the parameter's multiplier ([`ParamRule::lr_multiplier`]: the backbone's
//! `backbone_lr_multiplier`), `λ` the weight decay, or 0 for a parameter that takes none: normalisation weights
//! and biases (batch norm, layer norm), LayerScale gammas and learned tokens and embeddings ([`takes_no_decay`]).
//! Gradient clipping scales every gradient by `max / (‖g‖ + 1e-6)` when the global norm exceeds `max`
//! (`torch.nn.utils.clip_grad_norm_`).

use std::collections::{BTreeMap, HashMap};

use tch::{Kind, Tensor};

use super::config::OptimizerKind;

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// Whether the trainable variable `name` (shape `shape`) is exempt from weight decay, given every variable's
/// shape: a normalisation layer's `weight` and `bias` (1-D, beside a 1-D `weight`: a Linear's or convolution's
/// bias sits beside a weight of 2 or more dimensions), a LayerScale `gamma`, and learned tokens and embeddings
/// (`cls_token`, `storage_tokens`, `traj_tokens`, `hist_frame`).
/// (doc examples cannot run in this feature-gated module; `tests::no_decay_rule` shows it).
pub fn takes_no_decay(name: &str, shapes: &HashMap<String, Vec<i64>>) -> bool {
    let leaf = name.rsplit('.').next().unwrap_or(name);
    if leaf == "gamma" || leaf.ends_with("_token") || leaf.ends_with("_tokens") || leaf == "hist_frame" {
        return true;
    }
    let one_d = |n: &str| shapes.get(n).is_some_and(|s| s.len() == 1);
    let prefix = &name[..name.len() - leaf.len()];
    match leaf {
        "weight" => one_d(name),
        "bias" => one_d(name) && one_d(&format!("{prefix}weight")),
        _ => false,
    }
}

/// How one parameter is treated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamRule {
    pub decay: bool,
    pub lr_multiplier: f64,
}

/// The optimiser's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimizerSettings {
    pub kind: OptimizerKind,
    pub weight_decay: f64,
    /// Multiplier of the learning rate for variables whose name starts with `backbone.`.
    pub backbone_lr_multiplier: f64,
}

struct Param {
    name: String,
    p: Tensor,
    m: Tensor,
    v: Tensor,
    rule: ParamRule,
}

/// Adam / AdamW over the trainable variables of a model.
pub struct Optimizer {
    settings: OptimizerSettings,
    params: Vec<Param>,
    steps: u64,
}

impl Optimizer {
    /// Over the trainable `variables` (name → tensor), moments zero, on the variables' devices.
    pub fn new(variables: &HashMap<String, Tensor>, settings: OptimizerSettings) -> Self {
        let shapes: HashMap<String, Vec<i64>> = variables.iter().map(|(k, v)| (k.clone(), v.size())).collect();
        let sorted: BTreeMap<&String, &Tensor> = variables.iter().filter(|(_, v)| v.requires_grad()).collect();
        let params = sorted
            .into_iter()
            .map(|(name, p)| Param {
                name: name.clone(),
                p: p.shallow_clone(),
                m: p.zeros_like().detach(),
                v: p.zeros_like().detach(),
                rule: ParamRule {
                    decay: !takes_no_decay(name, &shapes),
                    lr_multiplier: if name.starts_with("backbone.") { settings.backbone_lr_multiplier } else { 1.0 },
                },
            })
            .collect();
        Optimizer { settings, params, steps: 0 }
    }

    /// Each parameter's name and rule, in name order.
    pub fn rules(&self) -> Vec<(String, ParamRule)> {
        self.params.iter().map(|p| (p.name.clone(), p.rule)).collect()
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Clears every gradient.
    pub fn zero_grad(&mut self) {
        for p in &mut self.params {
            p.p.zero_grad();
        }
    }

    /// Scales the gradients so that their global L2 norm is at most `max`; returns the norm before.
    pub fn clip_grad_norm(&mut self, max: f64) -> f64 {
        tch::no_grad(|| {
            let norms: Vec<Tensor> =
                self.params.iter().map(|p| p.p.grad()).filter(|g| g.defined()).map(|g| g.norm()).collect();
            if norms.is_empty() {
                return 0.0;
            }
            let total = Tensor::stack(&norms, 0).norm().double_value(&[]);
            let coef = max / (total + 1e-6);
            if coef < 1.0 {
                for p in &self.params {
                    let mut g = p.p.grad();
                    if g.defined() {
                        let _ = g.g_mul_scalar_(coef);
                    }
                }
            }
            total
        })
    }

    /// One step at learning rate `lr` (parameters without a gradient are left alone, as torch does).
    pub fn step(&mut self, lr: f64) {
        self.steps += 1;
        let t = self.steps as i32;
        let bc1 = 1.0 - BETA1.powi(t);
        let bc2_sqrt = (1.0 - BETA2.powi(t)).sqrt();
        let wd = self.settings.weight_decay;
        let kind = self.settings.kind;
        tch::no_grad(|| {
            for prm in &mut self.params {
                let g = prm.p.grad();
                if !g.defined() {
                    continue;
                }
                let lr_p = lr * prm.rule.lr_multiplier;
                let decay = if prm.rule.decay { wd } else { 0.0 };
                let g = match kind {
                    OptimizerKind::Adam if decay != 0.0 => &g + &prm.p * decay,
                    _ => g,
                };
                if kind == OptimizerKind::Adamw && decay != 0.0 {
                    let _ = prm.p.g_mul_scalar_(1.0 - lr_p * decay);
                }
                let _ = prm.m.g_mul_scalar_(BETA1);
                let _ = prm.m.g_add_(&(&g * (1.0 - BETA1)));
                let _ = prm.v.g_mul_scalar_(BETA2);
                let _ = prm.v.g_add_(&(&g * &g * (1.0 - BETA2)));
                let denom = prm.v.sqrt() / bc2_sqrt + EPS;
                let _ = prm.p.g_sub_(&(&prm.m / denom * (lr_p / bc1)));
            }
        });
    }

    /// The state to checkpoint: `m.<name>` and `v.<name>` for every parameter (detached copies on the CPU, as
    /// float32) and the step count.
    pub fn state(&self) -> (Vec<(String, Tensor)>, u64) {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for p in &self.params {
            let cpu = |t: &Tensor| t.detach().to_device(tch::Device::Cpu).to_kind(Kind::Float).copy();
            out.push((format!("m.{}", p.name), cpu(&p.m)));
            out.push((format!("v.{}", p.name), cpu(&p.v)));
        }
        (out, self.steps)
    }

    /// Restores [`Self::state`]; every moment must be present with its parameter's shape.
    pub fn load_state(&mut self, tensors: &HashMap<String, Tensor>, steps: u64) -> Result<(), String> {
        let mut problems = Vec::new();
        for p in &self.params {
            for (key, dst) in [(format!("m.{}", p.name), &p.m), (format!("v.{}", p.name), &p.v)] {
                match tensors.get(&key) {
                    Some(t) if t.size() == dst.size() => {
                        let mut d = dst.shallow_clone();
                        tch::no_grad(|| d.copy_(t));
                    }
                    Some(t) => problems.push(format!("`{key}` has shape {:?}, expected {:?}", t.size(), dst.size())),
                    None => problems.push(format!("`{key}` is missing")),
                }
            }
        }
        if !problems.is_empty() {
            return Err(problems.join("; "));
        }
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::{self, OptimizerConfig};

    /// Two stores with the same weights (copied: libtorch's global seed is shared with tests running beside),
    /// inputs and targets.
    fn problem(seed: i64) -> (nn::VarStore, nn::VarStore, Tensor, Tensor) {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(seed);
        let store = || {
            let vs = nn::VarStore::new(tch::Device::Cpu);
            let _ = nn::linear(vs.root() / "fc", 4, 3, Default::default());
            vs
        };
        let (ours, mut theirs) = (store(), store());
        theirs.copy(&ours).expect("same layout");
        let x = Tensor::randn([16, 4], (Kind::Float, tch::Device::Cpu));
        let y = Tensor::randn([16, 3], (Kind::Float, tch::Device::Cpu));
        (ours, theirs, x, y)
    }

    fn loss(vs: &nn::VarStore, x: &Tensor, y: &Tensor) -> Tensor {
        let v = vs.variables();
        (x.matmul(&v["fc.weight"].tr()) + &v["fc.bias"] - y).square().mean(Kind::Float)
    }

    fn max_diff(a: &nn::VarStore, b: &nn::VarStore) -> f64 {
        let (va, vb) = (a.variables(), b.variables());
        va.iter().map(|(k, t)| (t - &vb[k]).abs().max().double_value(&[])).fold(0.0, f64::max)
    }

    /// Our AdamW and libtorch's `torch::optim::AdamW` (through tch) take the same steps, and so does our Adam with
    /// libtorch's Adam, within float32 rounding (1e-6 after 20 steps).
    #[test]
    fn matches_libtorch_adam_and_adamw() {
        for (kind, wd) in [(OptimizerKind::Adamw, 0.05), (OptimizerKind::Adam, 0.05), (OptimizerKind::Adam, 0.0)] {
            let (ours, theirs, x, y) = problem(3);
            let mut a = Optimizer::new(
                &ours.variables(),
                OptimizerSettings { kind, weight_decay: wd, backbone_lr_multiplier: 1.0 },
            );
            // Every parameter decays here (the bias too) so that the comparison covers the decay path.
            for p in &mut a.params {
                p.rule.decay = true;
            }
            let mut b = match kind {
                OptimizerKind::Adamw => nn::AdamW { wd, ..Default::default() }.build(&theirs, 1e-2).unwrap(),
                OptimizerKind::Adam => nn::Adam { wd, ..Default::default() }.build(&theirs, 1e-2).unwrap(),
            };
            let before = loss(&ours, &x, &y).double_value(&[]);
            for _ in 0..20 {
                a.zero_grad();
                loss(&ours, &x, &y).backward();
                a.step(1e-2);
                b.zero_grad();
                loss(&theirs, &x, &y).backward();
                b.step();
            }
            let d = max_diff(&ours, &theirs);
            assert!(d < 1e-6, "{kind:?} wd {wd}: max difference {d}");
            assert!(loss(&ours, &x, &y).double_value(&[]) < before);
        }
    }

    #[test]
    fn clipping_matches_libtorch_and_state_round_trips() {
        let (ours, theirs, x, y) = problem(4);
        let mut a = Optimizer::new(
            &ours.variables(),
            OptimizerSettings { kind: OptimizerKind::Adamw, weight_decay: 0.0, backbone_lr_multiplier: 1.0 },
        );
        let b = nn::AdamW { wd: 0.0, ..Default::default() }.build(&theirs, 1e-2).unwrap();
        loss(&ours, &x, &y).backward();
        loss(&theirs, &x, &y).backward();
        let norm = a.clip_grad_norm(0.1);
        b.clip_grad_norm(0.1);
        assert!(norm > 0.1);
        for (k, t) in ours.variables() {
            let d = (t.grad() - theirs.variables()[&k].grad()).abs().max().double_value(&[]);
            assert!(d < 1e-7, "{k}: {d}");
        }
        a.step(1e-2);
        let (state, steps) = a.state();
        let mut fresh = Optimizer::new(&ours.variables(), a.settings.clone());
        let map: HashMap<String, Tensor> = state.into_iter().collect();
        fresh.load_state(&map, steps).unwrap();
        for (p, q) in a.params.iter().zip(&fresh.params) {
            assert_eq!((&p.m - &q.m).abs().max().double_value(&[]), 0.0);
            assert_eq!((&p.v - &q.v).abs().max().double_value(&[]), 0.0);
        }
        let mut short: HashMap<String, Tensor> = map.iter().map(|(k, v)| (k.clone(), v.shallow_clone())).collect();
        short.remove("m.fc.bias");
        assert!(fresh.load_state(&short, steps).unwrap_err().contains("`m.fc.bias` is missing"));
    }

    #[test]
    fn no_decay_rule() {
        let shapes: HashMap<String, Vec<i64>> = [
            ("a.norm1.weight", vec![8]),
            ("a.norm1.bias", vec![8]),
            ("a.fc1.weight", vec![8, 8]),
            ("a.fc1.bias", vec![8]),
            ("a.ls1.gamma", vec![8]),
            ("a.cls_token", vec![1, 1, 8]),
            ("d.traj_tokens", vec![64, 8]),
            ("d.hist_frame", vec![4, 8]),
            ("c.conv.weight", vec![8, 3, 3, 3]),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let exempt = |n: &str| takes_no_decay(n, &shapes);
        for n in ["a.norm1.weight", "a.norm1.bias", "a.ls1.gamma", "a.cls_token", "d.traj_tokens", "d.hist_frame"] {
            assert!(exempt(n), "{n}");
        }
        for n in ["a.fc1.weight", "a.fc1.bias", "c.conv.weight"] {
            assert!(!exempt(n), "{n}");
        }
    }

    #[test]
    fn backbone_gets_its_multiplier_and_norms_no_decay() {
        let _rng = crate::torch_rng_lock();
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let _ = nn::linear(vs.root() / "backbone" / "fc", 2, 2, Default::default());
        let _ = nn::layer_norm(vs.root() / "decoder" / "norm1", vec![2], Default::default());
        let o = Optimizer::new(
            &vs.variables(),
            OptimizerSettings { kind: OptimizerKind::Adam, weight_decay: 0.01, backbone_lr_multiplier: 0.1 },
        );
        let rules: HashMap<String, ParamRule> = o.rules().into_iter().collect();
        assert_eq!(rules["backbone.fc.weight"], ParamRule { decay: true, lr_multiplier: 0.1 });
        assert_eq!(rules["backbone.fc.bias"], ParamRule { decay: true, lr_multiplier: 0.1 });
        assert_eq!(rules["decoder.norm1.weight"], ParamRule { decay: false, lr_multiplier: 1.0 });
        assert_eq!(rules["decoder.norm1.bias"], ParamRule { decay: false, lr_multiplier: 1.0 });
    }
}
