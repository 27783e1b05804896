//! The planner registry: every planner by its CLI name (`--planner NAME`), with the options some need and the
//! feature a build must have for the learned ones.

use crate::baselines::{ConstantVelocity, LogReplay, PdmClosedPlanner};
use crate::interface::Planner;

/// The registry's names, in the order they are listed.
pub const PLANNER_NAMES: [&str; 3] = ["constant-velocity", "log-replay", "pdm-closed"];

/// Every name [`planner_with_options`] knows in this build: [`PLANNER_NAMES`], plus `ego-mlp` and `s2planner`
/// (which need a checkpoint) in a build with the `torch` feature.
pub fn planner_names() -> Vec<&'static str> {
    #[allow(unused_mut)]
    let mut names = PLANNER_NAMES.to_vec();
    #[cfg(feature = "torch")]
    names.extend([crate::ego_mlp::NAME, crate::s2planner::NAME]);
    names
}

/// An unknown planner name.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("unknown planner `{name}`; valid names: {}", planner_names().join(", "))]
pub struct UnknownPlanner {
    pub name: String,
}

/// What some planners need beyond their name: the learned planners' checkpoint, and where `s2planner` runs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlannerOptions {
    /// A model checkpoint (`--checkpoint FILE`).
    pub checkpoint: Option<std::path::PathBuf>,
    /// `--device cpu|cuda|cuda:N` for `s2planner` (default cpu); every other planner runs on the CPU.
    pub device: Option<String>,
}

/// Why [`planner_with_options`] gave no planner.
#[derive(Debug, thiserror::Error)]
pub enum PlannerLookupError {
    #[error(transparent)]
    Unknown(#[from] UnknownPlanner),
    #[error("planner `{0}` needs a checkpoint: pass --checkpoint FILE (written by `s2sim train`)")]
    NeedsCheckpoint(String),
    #[error("planner `{0}` takes no checkpoint (--checkpoint is for learned planners: ego-mlp, s2planner)")]
    TakesNoCheckpoint(String),
    #[error("planner `{planner}`: {message}")]
    Checkpoint { planner: String, message: String },
    #[error("{}", needs_feature_message(.planner, .feature))]
    NeedsFeature { planner: String, feature: &'static str },
    #[error("planner `{planner}` runs on the CPU (--device {device} applies to s2planner only)")]
    CpuOnly { planner: String, device: String },
    #[error("planner `{planner}`: {message}")]
    Device { planner: String, message: String },
}

/// The planners that exist only in a build with a cargo feature: `(name, feature)`. In a build without it, asking
/// for one is [`PlannerLookupError::NeedsFeature`], which says how to rebuild, not "unknown planner".
pub const FEATURE_GATED_PLANNERS: [(&str, &str); 2] = [("ego-mlp", "torch"), ("s2planner", "torch")];

/// The error text for a planner (or command) that needs the cargo feature `feature`, which this build lacks.
pub fn needs_feature_message(what: &str, feature: &str) -> String {
    let setup = match feature {
        "torch" => "run `bash scripts/setup.sh && source scripts/env.sh` (libtorch), then ",
        "reactive" => "run `bash scripts/setup.sh` (highway-env), then ",
        _ => "",
    };
    format!(
        "planner `{what}` needs a build with the `{feature}` feature, which this s2sim lacks: {setup}rebuild with \
         `cargo build --release --features {feature}` (or `cargo install --path . --features {feature}`)"
    )
}

/// The planner registered under `name`, built with `options`: [`planner_by_name`]'s planners (no options), and in a
/// build with the `torch` feature `ego-mlp` and `s2planner` loaded from `options.checkpoint`.
pub fn planner_with_options(name: &str, options: &PlannerOptions) -> Result<Box<dyn Planner>, PlannerLookupError> {
    // Only s2planner runs elsewhere than on the CPU; asking another known planner for a device is an error.
    if let Some(device) = options.device.as_deref().filter(|d| d.trim() != "cpu") {
        if name != "s2planner" && planner_names().contains(&name) {
            return Err(PlannerLookupError::CpuOnly { planner: name.into(), device: device.into() });
        }
    }
    #[cfg(feature = "torch")]
    if name == crate::ego_mlp::NAME {
        let path = options.checkpoint.as_ref().ok_or_else(|| PlannerLookupError::NeedsCheckpoint(name.into()))?;
        return crate::ego_mlp::EgoMlpPlanner::load(path)
            .map(|p| Box::new(p) as Box<dyn Planner>)
            .map_err(|e| PlannerLookupError::Checkpoint { planner: name.into(), message: e.to_string() });
    }
    #[cfg(feature = "torch")]
    if name == crate::s2planner::NAME {
        let device = crate::s2planner::resolve_device(options.device.as_deref().unwrap_or("cpu"))
            .map_err(|e| PlannerLookupError::Device { planner: name.into(), message: e.to_string() })?;
        let path = options.checkpoint.as_ref().ok_or_else(|| PlannerLookupError::NeedsCheckpoint(name.into()))?;
        return crate::s2planner::S2PlannerPlanner::load_on(path, device)
            .map(|p| Box::new(p) as Box<dyn Planner>)
            .map_err(|e| PlannerLookupError::Checkpoint { planner: name.into(), message: e.to_string() });
    }
    if let Some((_, feature)) = FEATURE_GATED_PLANNERS.iter().find(|(n, _)| *n == name) {
        // Reached only without the feature: with it, the learned planners returned above.
        return Err(PlannerLookupError::NeedsFeature { planner: name.into(), feature });
    }
    let planner = planner_by_name(name)?;
    if options.checkpoint.is_some() {
        return Err(PlannerLookupError::TakesNoCheckpoint(name.into()));
    }
    Ok(planner)
}

/// The planner registered under `name`, for the planners that need no options ([`PLANNER_NAMES`]); learned
/// planners come from [`planner_with_options`].
pub fn planner_by_name(name: &str) -> Result<Box<dyn Planner>, UnknownPlanner> {
    match name {
        "constant-velocity" => Ok(Box::new(ConstantVelocity)),
        "log-replay" => Ok(Box::new(LogReplay)),
        "pdm-closed" => Ok(Box::new(PdmClosedPlanner)),
        other => Err(UnknownPlanner { name: other.to_string() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_names_and_unknown_name() {
        for name in PLANNER_NAMES {
            assert_eq!(planner_by_name(name).unwrap().name(), name);
        }
        let e = planner_by_name("no-such-planner").err().unwrap();
        let valid = if cfg!(feature = "torch") {
            "constant-velocity, log-replay, pdm-closed, ego-mlp, s2planner"
        } else {
            "constant-velocity, log-replay, pdm-closed"
        };
        assert_eq!(e.to_string(), format!("unknown planner `no-such-planner`; valid names: {valid}"));
        // Options: a checkpoint is refused by planners that take none; ego-mlp needs one (torch builds) or is
        // unknown (default build).
        let ckpt = PlannerOptions { checkpoint: Some("m.safetensors".into()), ..Default::default() };
        let gpu = PlannerOptions { device: Some("cuda".into()), ..Default::default() };
        let e = planner_with_options("pdm-closed", &gpu).err().unwrap();
        assert!(matches!(e, PlannerLookupError::CpuOnly { .. }), "{e}");
        assert_eq!(e.to_string(), "planner `pdm-closed` runs on the CPU (--device cuda applies to s2planner only)");
        let cpu = PlannerOptions { device: Some("cpu".into()), ..Default::default() };
        assert!(planner_with_options("pdm-closed", &cpu).is_ok());
        let e = planner_with_options("constant-velocity", &ckpt).err().unwrap();
        assert!(matches!(e, PlannerLookupError::TakesNoCheckpoint(_)), "{e}");
        assert_eq!(planner_with_options("log-replay", &PlannerOptions::default()).unwrap().name(), "log-replay");
        let e = planner_with_options("ego-mlp", &PlannerOptions::default()).err().unwrap();
        if cfg!(feature = "torch") {
            assert_eq!(
                e.to_string(),
                "planner `ego-mlp` needs a checkpoint: pass --checkpoint FILE (written by `s2sim train`)"
            );
            let e = planner_with_options("ego-mlp", &ckpt).err().unwrap().to_string();
            assert!(e.starts_with("planner `ego-mlp`: checkpoint m.safetensors: cannot read"), "{e}");
            let e = planner_with_options("s2planner", &PlannerOptions::default()).err().unwrap().to_string();
            assert_eq!(e, "planner `s2planner` needs a checkpoint: pass --checkpoint FILE (written by `s2sim train`)");
            let e = planner_with_options("s2planner", &ckpt).err().unwrap().to_string();
            assert!(e.starts_with("planner `s2planner`: checkpoint m.safetensors: cannot read"), "{e}");
        } else {
            // A default build names the feature to rebuild with instead of "unknown planner".
            for name in ["ego-mlp", "s2planner"] {
                let e = planner_with_options(name, &PlannerOptions::default()).err().unwrap();
                assert!(matches!(e, PlannerLookupError::NeedsFeature { feature: "torch", .. }), "{e}");
                assert!(e.to_string().contains("--features torch"), "{e}");
            }
        }
    }

    #[test]
    fn a_feature_gated_planner_names_the_feature() {
        // Whatever this build's features: the message of the error a build without `torch` gives.
        let e = PlannerLookupError::NeedsFeature { planner: "s2planner".into(), feature: "torch" }.to_string();
        assert!(e.starts_with("planner `s2planner` needs a build with the `torch` feature"), "{e}");
        assert!(e.contains("cargo build --release --features torch") && e.contains("scripts/setup.sh"), "{e}");
        assert!(!e.contains("unknown planner"), "{e}");
        let names: Vec<&str> = FEATURE_GATED_PLANNERS.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["ego-mlp", "s2planner"]);
        #[cfg(feature = "torch")]
        assert_eq!(names, [crate::ego_mlp::NAME, crate::s2planner::NAME]);
    }
}
