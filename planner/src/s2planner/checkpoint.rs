//! Loading DINOv3 weights onto the backbone: the official `state_dict` layout (canonical) or Hugging Face's
//! `DINOv3ViTModel` layout, from a safetensors file.
//!
//! Official layout (facebookresearch/dinov3, 8 + 15 · depth keys: 188 for ViT-S/B): `cls_token`, `storage_tokens`,
//! `mask_token`, `patch_embed.proj.{weight,bias}`, `rope_embed.periods` (bf16), `blocks.i.{norm1, attn.qkv (+
//! bias_mask), attn.proj, ls1.gamma, norm2, mlp.fc1, mlp.fc2, ls2.gamma}`, `norm`. These are this module's variable
//! names, so the mapping is the identity. Convert a `.pth` once with `torch` + `safetensors`
//! (`safetensors.torch.save_file(torch.load(f), out)`).
//!
//! Hugging Face layout (`[model.]layer.i.attention.{q,k,v,o}_proj`, `layer_scale{1,2}.lambda1`,
//! `mlp.{up,down}_proj`, `embeddings.{cls_token, register_tokens, mask_token, patch_embeddings}`, no key bias, no
//! RoPE buffer): q, k and v are concatenated into `qkv` with a zero key bias, `bias_mask` is set to 1/0/1 and the
//! periods are computed as 1 / `inv_freq` from the configured base.
//!
//! Every key is accounted for: the [`LoadReport`] names missing, unexpected and mis-shaped keys, and loading is
//! refused (with the report in the error) unless all three lists are empty.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use tch::{Kind, Tensor};

/// The layouts the loader understands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CheckpointLayout {
    Official,
    HuggingFace,
}

/// What happened to every key of a checkpoint.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadReport {
    /// Backbone variables set from the file.
    pub loaded: Vec<String>,
    /// Backbone variables the file does not provide (official names).
    pub missing: Vec<String>,
    /// File keys that map to no backbone variable (file names).
    pub unexpected: Vec<String>,
    /// (name, expected shape, file shape).
    pub mis_shaped: Vec<(String, Vec<i64>, Vec<i64>)>,
}

impl LoadReport {
    pub fn is_complete(&self) -> bool {
        self.missing.is_empty() && self.unexpected.is_empty() && self.mis_shaped.is_empty()
    }

    /// One line per problem.
    pub fn problems(&self) -> String {
        let mut out = Vec::new();
        if !self.missing.is_empty() {
            out.push(format!("missing keys: {}", self.missing.join(", ")));
        }
        if !self.unexpected.is_empty() {
            out.push(format!("unexpected keys: {}", self.unexpected.join(", ")));
        }
        for (n, want, got) in &self.mis_shaped {
            out.push(format!("mis-shaped key {n}: expected {want:?}, file has {got:?}"));
        }
        out.join("; ")
    }
}

/// Why a backbone checkpoint was not loaded.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("backbone checkpoint {path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("backbone checkpoint {path}: not a safetensors file: {message}")]
    NotSafetensors { path: PathBuf, message: String },
    #[error("backbone checkpoint {path}: tensor `{name}` has dtype {dtype}; only F32, F16, BF16 and F64 are read")]
    Dtype { path: PathBuf, name: String, dtype: String },
    #[error("backbone checkpoint {path}: neither the official DINOv3 layout (`blocks.0.attn.qkv.weight`) nor the Hugging Face one (`layer.0.attention.q_proj.weight`)")]
    UnknownLayout { path: PathBuf },
    #[error("backbone checkpoint {path} ({layout:?} layout) does not fit this backbone: {problems}")]
    Incomplete { path: PathBuf, layout: CheckpointLayout, problems: String, report: Box<LoadReport> },
}

/// A float tensor read from a file.
#[derive(Clone, Debug)]
pub struct FileTensor {
    pub shape: Vec<i64>,
    pub data: Vec<f32>,
}

/// Reads every tensor of a safetensors file as f32 (bf16 and f16 widened exactly).
pub fn read_safetensors(path: &Path) -> Result<BTreeMap<String, FileTensor>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read { path: path.into(), source })?;
    parse_safetensors(&bytes, path)
}

/// [`read_safetensors`] of bytes already read from `path` (named in errors).
pub fn parse_safetensors(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, FileTensor>, CheckpointError> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| CheckpointError::NotSafetensors { path: path.into(), message: format!("{e:?}") })?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let raw = view.data();
        let data: Vec<f32> = match view.dtype() {
            safetensors::Dtype::F32 => {
                raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
            }
            safetensors::Dtype::F64 => {
                raw.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32).collect()
            }
            safetensors::Dtype::BF16 => {
                raw.chunks_exact(2).map(|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16)).collect()
            }
            safetensors::Dtype::F16 => {
                raw.chunks_exact(2).map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]]))).collect()
            }
            other => return Err(CheckpointError::Dtype { path: path.into(), name, dtype: format!("{other:?}") }),
        };
        out.insert(name, FileTensor { shape: view.shape().iter().map(|&d| d as i64).collect(), data });
    }
    Ok(out)
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) & 1) as u32;
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as u32;
    let v = if exp == 0 {
        (frac as f32) * 2f32.powi(-24)
    } else if exp == 31 {
        if frac == 0 {
            f32::INFINITY
        } else {
            f32::NAN
        }
    } else {
        f32::from_bits(((exp + 127 - 15) as u32) << 23 | frac << 13)
    };
    if sign == 1 {
        -v
    } else {
        v
    }
}

/// Recognises the layout from its keys.
pub fn detect_layout(keys: &[&str]) -> Option<CheckpointLayout> {
    if keys.contains(&"blocks.0.attn.qkv.weight") {
        Some(CheckpointLayout::Official)
    } else if keys.iter().any(|k| k.ends_with("layer.0.attention.q_proj.weight")) {
        Some(CheckpointLayout::HuggingFace)
    } else {
        None
    }
}

/// Rewrites a Hugging Face state dict into the official layout (see the module docs). Keys it does not know are
/// returned unchanged (and then reported as unexpected).
pub fn hf_to_official(
    mut t: BTreeMap<String, FileTensor>,
    rope_base: f64,
    head_dim: usize,
) -> BTreeMap<String, FileTensor> {
    let mut out = BTreeMap::new();
    // `model.layer.i` (transformers 5.x) or `layer.i`.
    let keys: Vec<String> = t.keys().cloned().collect();
    let layer_prefix = |k: &str| -> Option<(usize, String)> {
        let rest = k.strip_prefix("model.").unwrap_or(k).strip_prefix("layer.")?;
        let (i, tail) = rest.split_once('.')?;
        Some((i.parse().ok()?, tail.to_string()))
    };
    let mut layers: BTreeMap<usize, BTreeMap<String, FileTensor>> = BTreeMap::new();
    for k in keys {
        if let Some((i, tail)) = layer_prefix(&k) {
            let v = t.remove(&k).expect("key listed");
            layers.entry(i).or_default().insert(tail, v);
        }
    }
    let rename = [
        ("embeddings.cls_token", "cls_token"),
        ("embeddings.register_tokens", "storage_tokens"),
        ("embeddings.patch_embeddings.weight", "patch_embed.proj.weight"),
        ("embeddings.patch_embeddings.bias", "patch_embed.proj.bias"),
        ("norm.weight", "norm.weight"),
        ("norm.bias", "norm.bias"),
    ];
    for (from, to) in rename {
        if let Some(v) = t.remove(from) {
            out.insert(to.to_string(), v);
        }
    }
    if let Some(mut v) = t.remove("embeddings.mask_token") {
        let d = *v.shape.last().unwrap_or(&0);
        v.shape = vec![1, d];
        out.insert("mask_token".into(), v);
    }
    let n = head_dim / 4;
    let periods: Vec<f32> = (0..n).map(|i| (rope_base as f32).powf(i as f32 * 4.0 / head_dim as f32)).collect();
    out.insert("rope_embed.periods".into(), FileTensor { shape: vec![n as i64], data: periods });
    for (i, mut l) in layers {
        let b = format!("blocks.{i}.");
        let simple = [
            ("norm1.weight", "norm1.weight"),
            ("norm1.bias", "norm1.bias"),
            ("norm2.weight", "norm2.weight"),
            ("norm2.bias", "norm2.bias"),
            ("attention.o_proj.weight", "attn.proj.weight"),
            ("attention.o_proj.bias", "attn.proj.bias"),
            ("layer_scale1.lambda1", "ls1.gamma"),
            ("layer_scale2.lambda1", "ls2.gamma"),
            ("mlp.up_proj.weight", "mlp.fc1.weight"),
            ("mlp.up_proj.bias", "mlp.fc1.bias"),
            ("mlp.down_proj.weight", "mlp.fc2.weight"),
            ("mlp.down_proj.bias", "mlp.fc2.bias"),
        ];
        for (from, to) in simple {
            if let Some(v) = l.remove(from) {
                out.insert(format!("{b}{to}"), v);
            }
        }
        let (q, k, v) = (
            l.remove("attention.q_proj.weight"),
            l.remove("attention.k_proj.weight"),
            l.remove("attention.v_proj.weight"),
        );
        if let (Some(q), Some(k), Some(v)) = (q, k, v) {
            let d = q.shape[0];
            let mut data = q.data;
            data.extend(k.data);
            data.extend(v.data);
            out.insert(format!("{b}attn.qkv.weight"), FileTensor { shape: vec![3 * d, q.shape[1]], data });
            let zeros = vec![0f32; d as usize];
            let qb = l.remove("attention.q_proj.bias").map(|t| t.data).unwrap_or_else(|| zeros.clone());
            let vb = l.remove("attention.v_proj.bias").map(|t| t.data).unwrap_or_else(|| zeros.clone());
            let kb = l.remove("attention.k_proj.bias").map(|t| t.data).unwrap_or_else(|| zeros.clone());
            let mut bias = qb;
            bias.extend(kb);
            bias.extend(vb);
            out.insert(format!("{b}attn.qkv.bias"), FileTensor { shape: vec![3 * d], data: bias });
            let mut mask = vec![1f32; d as usize];
            mask.extend(vec![0f32; d as usize]);
            mask.extend(vec![1f32; d as usize]);
            out.insert(format!("{b}attn.qkv.bias_mask"), FileTensor { shape: vec![3 * d], data: mask });
        }
        for (tail, v) in l {
            out.insert(format!("model.layer.{i}.{tail}"), v);
        }
    }
    out.extend(t);
    out
}

/// Copies `file` (official names) onto `vars` (official names, without the model's prefix) and reports every key.
pub fn assign(vars: &HashMap<String, Tensor>, file: &BTreeMap<String, FileTensor>) -> LoadReport {
    let mut report = LoadReport::default();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    for name in names {
        let var = &vars[name];
        match file.get(name) {
            None => report.missing.push(name.clone()),
            Some(ft) if ft.shape != var.size() => report.mis_shaped.push((name.clone(), var.size(), ft.shape.clone())),
            Some(_) => report.loaded.push(name.clone()),
        }
    }
    report.unexpected = file.keys().filter(|k| !vars.contains_key(*k)).cloned().collect();
    if report.is_complete() {
        for name in &report.loaded {
            let ft = &file[name];
            let src = Tensor::from_slice(&ft.data).view(ft.shape.as_slice()).to_kind(Kind::Float);
            let mut dst = vars[name].shallow_clone();
            tch::no_grad(|| dst.copy_(&src));
        }
    }
    report
}

/// Loads a backbone checkpoint (either layout) onto `vars`: the backbone's variables by official name. Nothing is
/// changed unless every key fits.
pub fn load_backbone(
    path: &Path,
    vars: &HashMap<String, Tensor>,
    rope_base: f64,
    head_dim: usize,
) -> Result<(CheckpointLayout, LoadReport), CheckpointError> {
    let file = read_safetensors(path)?;
    let keys: Vec<&str> = file.keys().map(|s| s.as_str()).collect();
    let layout = detect_layout(&keys).ok_or_else(|| CheckpointError::UnknownLayout { path: path.into() })?;
    let file = match layout {
        CheckpointLayout::Official => file,
        CheckpointLayout::HuggingFace => hf_to_official(file, rope_base, head_dim),
    };
    let report = assign(vars, &file);
    if !report.is_complete() {
        return Err(CheckpointError::Incomplete {
            path: path.into(),
            layout,
            problems: report.problems(),
            report: Box::new(report),
        });
    }
    Ok((layout, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats_widen_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
    }
}
