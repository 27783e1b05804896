//! S²Planner (feature `torch`): a camera-and-ego-state planner — DINOv3 ViT over the three stitched front cameras,
//! DEIMv2's Spatial Tuning Adapter, and a coarse-to-fine trajectory decoder whose deformable attention samples the
//! camera features at the calibrated projections of its own waypoints.
//!
//! * [`config`]: every size, count and loss weight, from one JSON file (`planner/configs/`).
//! * [`vit`]: the DINOv3 ViT-S/16 or B/16 (RoPE, registers, LayerScale, masked key bias, taps);
//!   [`checkpoint`]: loading the official (or Hugging Face) DINOv3 weights, reporting every key.
//! * [`sta`]: strides 8/16/32 from the taps and the detail CNN; [`neck`]: the levels without it (ablations A0,
//!   A1); [`resnet`]: the ResNet-34 of ablation A0.
//! * [`deform`]: multi-scale deformable attention; [`projection`]: footprint references, pillar anchors,
//!   per-camera projection; [`tsa`]: trajectory self-attention; [`sca`]: spatial cross-attention.
//! * [`decoder`]: initial trajectory encoding (history cross-attention, scale-and-shift block, coarse
//!   waypoints), K spatial-transformer blocks with waypoint updates, the score head.
//! * [`loss`]: the paper's objective; [`optim`]: Adam / AdamW with parameter groups and checkpointable state;
//!   [`train`]: training with validation-based selection, per-epoch checkpoints and resumption.
//! * [`input`]: images (real, or rendered by [`crate::cameras::render`]) and ego features into batches;
//!   [`model`]: the whole network and its checkpoints; [`planner`]: the [`crate::Planner`].
//!
//! The paper leaves several choices open (listed in its §4.2); the ones made here are documented where they are
//! made and in `docs/s2planner.md`.

pub mod checkpoint;
pub mod config;
pub mod decoder;
pub mod deform;
pub mod device;
pub mod input;
pub mod loss;
pub mod model;
pub mod neck;
pub mod optim;
pub mod planner;
pub mod projection;
pub mod resnet;
pub mod sca;
pub mod sta;
pub mod train;
pub mod tsa;
pub mod vit;

pub use config::S2PlannerConfig;
pub use device::{resolve_device, DeviceError};
pub use model::{S2Planner, S2PlannerError, S2PlannerMeta, NAME};
pub use planner::S2PlannerPlanner;
