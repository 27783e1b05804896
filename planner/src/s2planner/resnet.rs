//! ResNet-34 (paper ablation A0: the backbone before DINOv3), torchvision's layout and variable names
//! (`conv1`, `bn1`, `layer{1..4}.{i}.conv{1,2}`/`bn{1,2}`, `layer{2..4}.0.downsample.{0,1}`), no classifier.
//!
//! Stem: 7 × 7 convolution with stride 2, batch norm, ReLU, 3 × 3 max-pool with stride 2; then four stages of
//! 3, 4, 6, 3 basic blocks (two 3 × 3 convolutions with batch norm, a residual, ReLU) with 64, 128, 256, 512
//! channels; stages 2–4 halve the resolution in their first block (1 × 1 convolution + batch norm on the
//! residual). The outputs of stages 2, 3, 4 (strides 8, 16, 32) are the three feature levels. Kaiming-normal
//! initialisation (fan-out) of the convolutions, batch norm at (1, 0), as torchvision does.

use tch::{nn, nn::ModuleT, Tensor};

/// Channels of stages 2, 3, 4: the feature levels at strides 8, 16, 32.
pub const LEVEL_CHANNELS: [usize; 3] = [128, 256, 512];
const BLOCKS: [usize; 4] = [3, 4, 6, 3];
const WIDTHS: [i64; 4] = [64, 128, 256, 512];

fn conv(p: nn::Path, i: i64, o: i64, k: i64, stride: i64) -> nn::Conv2D {
    // Kaiming normal, fan-out, ReLU gain: std = sqrt(2 / (o·k²)).
    let std = (2.0 / (o * k * k) as f64).sqrt();
    let cfg = nn::ConvConfig {
        stride,
        padding: k / 2,
        bias: false,
        ws_init: nn::Init::Randn { mean: 0.0, stdev: std },
        ..Default::default()
    };
    nn::conv2d(p, i, o, k, cfg)
}

fn bn(p: nn::Path, c: i64) -> nn::BatchNorm {
    nn::batch_norm2d(p, c, Default::default())
}

struct BasicBlock {
    conv1: nn::Conv2D,
    bn1: nn::BatchNorm,
    conv2: nn::Conv2D,
    bn2: nn::BatchNorm,
    downsample: Option<(nn::Conv2D, nn::BatchNorm)>,
}

impl BasicBlock {
    fn new(p: &nn::Path, i: i64, o: i64, stride: i64) -> Self {
        let downsample =
            (stride != 1 || i != o).then(|| (conv(p / "downsample" / 0, i, o, 1, stride), bn(p / "downsample" / 1, o)));
        BasicBlock {
            conv1: conv(p / "conv1", i, o, 3, stride),
            bn1: bn(p / "bn1", o),
            conv2: conv(p / "conv2", o, o, 3, 1),
            bn2: bn(p / "bn2", o),
            downsample,
        }
    }

    fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        let y = self.bn1.forward_t(&x.apply(&self.conv1), train).relu();
        let y = self.bn2.forward_t(&y.apply(&self.conv2), train);
        let skip = match &self.downsample {
            Some((c, b)) => b.forward_t(&x.apply(c), train),
            None => x.shallow_clone(),
        };
        (y + skip).relu()
    }
}

pub struct ResNet34 {
    conv1: nn::Conv2D,
    bn1: nn::BatchNorm,
    stages: Vec<Vec<BasicBlock>>,
}

impl ResNet34 {
    pub fn new(p: &nn::Path) -> Self {
        let mut inc = 64;
        let stages = (0..4)
            .map(|s| {
                let q = p / format!("layer{}", s + 1);
                (0..BLOCKS[s])
                    .map(|i| {
                        let stride = if s > 0 && i == 0 { 2 } else { 1 };
                        let b = BasicBlock::new(&(&q / i), inc, WIDTHS[s], stride);
                        inc = WIDTHS[s];
                        b
                    })
                    .collect()
            })
            .collect();
        ResNet34 { conv1: conv(p / "conv1", 3, 64, 7, 2), bn1: bn(p / "bn1", 64), stages }
    }

    /// Normalised images `[B, 3, H, W]` (H, W multiples of 32) → the stride-8, 16, 32 maps.
    pub fn forward(&self, images: &Tensor, train: bool) -> Vec<Tensor> {
        let mut x = self.bn1.forward_t(&images.apply(&self.conv1), train).relu().max_pool2d(
            [3, 3],
            [2, 2],
            [1, 1],
            [1, 1],
            false,
        );
        let mut levels = Vec::with_capacity(3);
        for (s, blocks) in self.stages.iter().enumerate() {
            for b in blocks {
                x = b.forward(&x, train);
            }
            if s > 0 {
                levels.push(x.shallow_clone());
            }
        }
        levels
    }
}

/// FLOPs (×2 multiply-adds) for an `h × w` input.
pub fn flops(h: usize, w: usize) -> u64 {
    let px = |s: usize| (h / s * (w / s)) as u64;
    let conv = |s: usize, i: i64, o: i64, k: u64| 2 * px(s) * (i * o) as u64 * k * k;
    let mut total = conv(2, 3, 64, 7);
    let mut inc = 64;
    for s in 0..4 {
        let stride = 4usize << s;
        for i in 0..BLOCKS[s] {
            total += conv(stride, inc, WIDTHS[s], 3) + conv(stride, WIDTHS[s], WIDTHS[s], 3);
            if s > 0 && i == 0 {
                total += conv(stride, inc, WIDTHS[s], 1);
            }
            inc = WIDTHS[s];
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torchvision_parameter_count_and_level_shapes() {
        let _rng = crate::torch_rng_lock();
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let r = ResNet34::new(&vs.root());
        let n: i64 = vs.trainable_variables().iter().map(|t| t.numel() as i64).sum();
        // torchvision resnet34: 21 797 672 parameters, of which the classifier 512·1000 + 1000.
        assert_eq!(n, 21_797_672 - 513_000);
        let vars = vs.variables();
        for k in ["conv1.weight", "layer1.2.bn2.running_var", "layer4.0.downsample.0.weight", "layer3.5.conv2.weight"] {
            assert!(vars.contains_key(k), "{k}");
        }
        let x = Tensor::zeros([2, 3, 64, 96], (tch::Kind::Float, tch::Device::Cpu));
        let l = r.forward(&x, false);
        let sizes: Vec<Vec<i64>> = l.iter().map(|t| t.size()).collect();
        assert_eq!(sizes, vec![vec![2, 128, 8, 12], vec![2, 256, 4, 6], vec![2, 512, 2, 3]]);
    }
}
