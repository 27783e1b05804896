//! DEIMv2's Spatial Tuning Adapter: three ViT taps and a small detail CNN fused into maps at strides 8, 16, 32.
//!
//! Detail branch (`SpatialPriorModulev2`; 3 × 3 convs with stride 2, no bias): stem conv 3→C, BN, GELU, max-pool
//! (stride 4) → conv C→2C, BN (stride 8, no activation) → GELU, conv 2C→4C, BN (stride 16) → GELU, conv 4C→4C, BN
//! (stride 32). Semantic branch: each of the three backbone maps resized to its detail map's size (bilinear,
//! `align_corners = false`, no antialias): for the ViT's stride-16 taps, tap 0 ×2, tap 1 ×1, tap 2 ×½; a ResNet's
//! stages, already at strides 8, 16, 32, as they are. Fusion per scale: concat [semantic, detail] → 1 × 1 conv without bias → BN, no activation.

use tch::{nn, nn::ModuleT, Tensor};

pub struct SpatialTuningAdapter {
    stem_conv: nn::Conv2D,
    stem_bn: nn::BatchNorm,
    conv2: nn::Conv2D,
    bn2: nn::BatchNorm,
    conv3: nn::Conv2D,
    bn3: nn::BatchNorm,
    conv4: nn::Conv2D,
    bn4: nn::BatchNorm,
    fuse: Vec<(nn::Conv2D, nn::BatchNorm)>,
}

fn conv3x3(p: nn::Path, i: usize, o: usize) -> nn::Conv2D {
    nn::conv2d(p, i as i64, o as i64, 3, nn::ConvConfig { stride: 2, padding: 1, bias: false, ..Default::default() })
}

fn bn(p: nn::Path, c: usize) -> nn::BatchNorm {
    nn::batch_norm2d(p, c as i64, Default::default())
}

impl SpatialTuningAdapter {
    /// `semantic_dims`: the channels of the three backbone maps; `c`: the detail width; `hidden`: the output
    /// channels.
    pub fn new(p: &nn::Path, semantic_dims: [usize; 3], c: usize, hidden: usize) -> Self {
        let spm = p / "spm";
        let detail = [2 * c, 4 * c, 4 * c];
        let fuse = (0..3)
            .map(|l| {
                let f = p / "fuse" / l;
                let conv = nn::conv2d(
                    &f / "conv",
                    (semantic_dims[l] + detail[l]) as i64,
                    hidden as i64,
                    1,
                    nn::ConvConfig { bias: false, ..Default::default() },
                );
                (conv, bn(&f / "bn", hidden))
            })
            .collect();
        SpatialTuningAdapter {
            stem_conv: conv3x3(&spm / "stem_conv", 3, c),
            stem_bn: bn(&spm / "stem_bn", c),
            conv2: conv3x3(&spm / "conv2", c, 2 * c),
            bn2: bn(&spm / "bn2", 2 * c),
            conv3: conv3x3(&spm / "conv3", 2 * c, 4 * c),
            bn3: bn(&spm / "bn3", 4 * c),
            conv4: conv3x3(&spm / "conv4", 4 * c, 4 * c),
            bn4: bn(&spm / "bn4", 4 * c),
            fuse,
        }
    }

    /// `taps`: the three backbone maps (the ViT's `[B, D, H/16, W/16]`, or maps at strides 8, 16, 32);
    /// `images`: the normalised input `[B, 3, H, W]`. Returns the stride-8, 16 and 32 maps, `[B, hidden, H/s, W/s]`.
    pub fn forward(&self, taps: &[Tensor], images: &Tensor, train: bool) -> Vec<Tensor> {
        let s = self.stem_bn.forward_t(&images.apply(&self.stem_conv), train).gelu("none").max_pool2d(
            [3, 3],
            [2, 2],
            [1, 1],
            [1, 1],
            false,
        );
        let c8 = self.bn2.forward_t(&s.apply(&self.conv2), train);
        let c16 = self.bn3.forward_t(&c8.gelu("none").apply(&self.conv3), train);
        let c32 = self.bn4.forward_t(&c16.gelu("none").apply(&self.conv4), train);
        let detail = [c8, c16, c32];
        (0..3)
            .map(|l| {
                let sem = super::neck::resized(&taps[l], super::neck::spatial_size(&detail[l]));
                let (conv, norm) = &self.fuse[l];
                norm.forward_t(&Tensor::cat(&[sem, detail[l].shallow_clone()], 1).apply(conv), train)
            })
            .collect()
    }
}

/// FLOPs (×2 multiply-adds) of the adapter for an `h × w` input.
pub fn flops(semantic_dims: [usize; 3], c: usize, hidden: usize, h: usize, w: usize) -> u64 {
    let px = |s: usize| (h / s * (w / s)) as u64;
    let conv = |s: usize, i: usize, o: usize, k: usize| 2 * px(s) * (i * o * k * k) as u64;
    conv(2, 3, c, 3)
        + conv(8, c, 2 * c, 3)
        + conv(16, 2 * c, 4 * c, 3)
        + conv(32, 4 * c, 4 * c, 3)
        + conv(8, semantic_dims[0] + 2 * c, hidden, 1)
        + conv(16, semantic_dims[1] + 4 * c, hidden, 1)
        + conv(32, semantic_dims[2] + 4 * c, hidden, 1)
}
