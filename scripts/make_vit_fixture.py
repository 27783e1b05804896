"""Writes the DINOv3 ViT cross-check fixture of planner/tests/fixtures/ (run once; the files are committed).

The independent implementation is Hugging Face `transformers`' `DINOv3ViTModel` (5.27.1, torch 2.13.0), built from a
reduced configuration with random weights: no download, no real checkpoint. It needs a throw-away venv:

    python3 -m venv /tmp/fixvenv && /tmp/fixvenv/bin/pip install torch==2.13.0 transformers==5.27.1 safetensors numpy
    /tmp/fixvenv/bin/python scripts/make_vit_fixture.py planner/tests/fixtures

Files:
* dinov3_tiny_hf.safetensors: the model's state dict, keys verbatim (Hugging Face layout);
* dinov3_tiny_official.safetensors: the same weights in the official facebookresearch/dinov3 layout (fused qkv with
  a zero key bias and `bias_mask`, `storage_tokens`, `ls1.gamma`, `rope_embed.periods` as float32 = 1 / inv_freq);
* dinov3_tiny_io.safetensors: `pixel_values` [2, 3, 32, 144] (already normalised), `last_hidden_state`
  [2, 5 + 18, 32], and `tap.{i}` for blocks i = 0, 1, 2: the block output after the final LayerNorm, prefix tokens
  dropped, as [2, 32, 2, 9] (what DINOv3's get_intermediate_layers(norm=True, reshape=True) returns).
The header metadata `config` holds the configuration as JSON.
"""
import json
import sys

import torch
from safetensors.torch import save_file
from transformers import DINOv3ViTConfig, DINOv3ViTModel

out = sys.argv[1]
torch.manual_seed(20261213)
cfg = DINOv3ViTConfig(
    hidden_size=32,
    intermediate_size=64,
    num_hidden_layers=3,
    num_attention_heads=2,
    num_register_tokens=4,
    patch_size=16,
    layerscale_value=0.5,
    layer_norm_eps=1e-5,
    rope_theta=100.0,
    image_size=64,
)
model = DINOv3ViTModel(cfg).eval()
with torch.no_grad():
    for name, p in model.named_parameters():
        if name.endswith("norm1.weight") or name.endswith("norm2.weight") or name == "norm.weight":
            p.copy_(1.0 + 0.1 * torch.randn_like(p))
        else:
            p.copy_(0.2 * torch.randn_like(p))
sd = {k: v.contiguous() for k, v in model.state_dict().items()}
meta = {"config": json.dumps({
    "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 3, "num_attention_heads": 2,
    "num_register_tokens": 4, "patch_size": 16, "layer_norm_eps": 1e-5, "rope_theta": 100.0,
    "transformers": __import__("transformers").__version__, "torch": torch.__version__})}
save_file(sd, f"{out}/dinov3_tiny_hf.safetensors", metadata=meta)

# The official layout.
D = 32
off = {
    "cls_token": sd["embeddings.cls_token"],
    "storage_tokens": sd["embeddings.register_tokens"],
    "mask_token": sd["embeddings.mask_token"].reshape(1, D),
    "patch_embed.proj.weight": sd["embeddings.patch_embeddings.weight"],
    "patch_embed.proj.bias": sd["embeddings.patch_embeddings.bias"],
    "rope_embed.periods": (1.0 / model.rotary_emb.inv_freq).contiguous(),
    "norm.weight": sd["norm.weight"],
    "norm.bias": sd["norm.bias"],
}
for i in range(3):
    p = f"model.layer.{i}."
    q = f"blocks.{i}."
    off[q + "norm1.weight"] = sd[p + "norm1.weight"]
    off[q + "norm1.bias"] = sd[p + "norm1.bias"]
    off[q + "attn.qkv.weight"] = torch.cat([sd[p + "attention.q_proj.weight"], sd[p + "attention.k_proj.weight"],
                                            sd[p + "attention.v_proj.weight"]]).contiguous()
    # A non-zero stored key bias that bias_mask must cancel.
    off[q + "attn.qkv.bias"] = torch.cat([sd[p + "attention.q_proj.bias"], torch.full((D,), 0.7),
                                          sd[p + "attention.v_proj.bias"]]).contiguous()
    off[q + "attn.qkv.bias_mask"] = torch.cat([torch.ones(D), torch.zeros(D), torch.ones(D)])
    off[q + "attn.proj.weight"] = sd[p + "attention.o_proj.weight"]
    off[q + "attn.proj.bias"] = sd[p + "attention.o_proj.bias"]
    off[q + "ls1.gamma"] = sd[p + "layer_scale1.lambda1"]
    off[q + "norm2.weight"] = sd[p + "norm2.weight"]
    off[q + "norm2.bias"] = sd[p + "norm2.bias"]
    off[q + "mlp.fc1.weight"] = sd[p + "mlp.up_proj.weight"]
    off[q + "mlp.fc1.bias"] = sd[p + "mlp.up_proj.bias"]
    off[q + "mlp.fc2.weight"] = sd[p + "mlp.down_proj.weight"]
    off[q + "mlp.fc2.bias"] = sd[p + "mlp.down_proj.bias"]
    off[q + "ls2.gamma"] = sd[p + "layer_scale2.lambda1"]
save_file({k: v.contiguous() for k, v in off.items()}, f"{out}/dinov3_tiny_official.safetensors", metadata=meta)

x = torch.randn(2, 3, 32, 144)
with torch.no_grad():
    o = model(pixel_values=x, output_hidden_states=True)
io = {"pixel_values": x, "last_hidden_state": o.last_hidden_state.contiguous()}
hp, wp = 32 // 16, 144 // 16
for i in range(3):
    h = model.norm(o.hidden_states[i + 1])[:, 5:, :]
    io[f"tap.{i}"] = h.reshape(2, hp, wp, D).permute(0, 3, 1, 2).contiguous()
save_file(io, f"{out}/dinov3_tiny_io.safetensors", metadata=meta)
print("wrote", out, {k: tuple(v.shape) for k, v in io.items()})
