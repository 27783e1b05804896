//! The feature levels without the adapter (paper ablations A0 and A1): each backbone map resized to its level's
//! size (strides 8, 16, 32 of the input; bilinear, `align_corners = false`) and projected to the decoder's width
//! by a 1 × 1 convolution without bias and batch norm. For the ViT the three maps are its last tap, three times;
//! for the ResNet its stages 2–4, which already have those sizes.

use tch::{nn, nn::ModuleT, Tensor};

/// `map` `[B, C, h, w]` bilinearly resized to `size` (itself when the sizes agree).
pub fn resized(map: &Tensor, size: [i64; 2]) -> Tensor {
    let s = map.size();
    if s[2..] == size {
        map.shallow_clone()
    } else {
        map.upsample_bilinear2d(size, false, None::<f64>, None::<f64>)
    }
}

/// The spatial size `[h, w]` of a `[B, C, h, w]` map.
pub fn spatial_size(map: &Tensor) -> [i64; 2] {
    let s = map.size();
    [s[2], s[3]]
}

pub struct Projection {
    levels: Vec<(nn::Conv2D, nn::BatchNorm)>,
}

impl Projection {
    /// `in_dims`: the channels of the three maps; `hidden`: the output channels.
    pub fn new(p: &nn::Path, in_dims: [usize; 3], hidden: usize) -> Self {
        let levels = (0..3)
            .map(|l| {
                let q = p / "proj" / l;
                let conv = nn::conv2d(
                    &q / "conv",
                    in_dims[l] as i64,
                    hidden as i64,
                    1,
                    nn::ConvConfig { bias: false, ..Default::default() },
                );
                (conv, nn::batch_norm2d(&q / "bn", hidden as i64, Default::default()))
            })
            .collect();
        Projection { levels }
    }

    /// `maps`: three backbone maps; `images` `[B, 3, H, W]` gives the level sizes H/s × W/s, s = 8, 16, 32.
    pub fn forward(&self, maps: &[Tensor], images: &Tensor, train: bool) -> Vec<Tensor> {
        let (_, _, h, w) = images.size4().expect("images are 4-D");
        (0..3)
            .map(|l| {
                let s = 8i64 << l;
                let x = resized(&maps[l], [h / s, w / s]);
                let (conv, bn) = &self.levels[l];
                bn.forward_t(&x.apply(conv), train)
            })
            .collect()
    }
}

/// FLOPs (×2 multiply-adds) for an `h × w` input.
pub fn flops(in_dims: [usize; 3], hidden: usize, h: usize, w: usize) -> u64 {
    (0..3).map(|l| 2 * (h / (8 << l) * (w / (8 << l))) as u64 * (in_dims[l] * hidden) as u64).sum()
}
