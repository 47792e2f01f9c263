#!/usr/bin/env python3
"""Parity fixtures for the `hiera` crate (SAM 2.1 image encoder: Hiera trunk + FPN neck).

For each official sam2.1 preset, builds the reference model from its config (`sam2==1.1.0`,
random init, no checkpoint), fills the WHOLE model with seeded weights (tools/seeded.py, so the
names are the full state-dict keys `image_encoder.trunk...`), runs `model.image_encoder` on the
parity input made from the Crossing frame, and writes compact expected values:

  tests/fixtures/hiera_<preset>.safetensors
      seed, input_size                  (whole, int64 scalars-as-1-vectors)
      trunk.{0..3}                      trunk stage outputs [1, C_i, H/4/2^i, W/4/2^i]
      backbone_fpn.{i}, vision_pos_enc.{i}  neck outputs after scalp
      vision_features
  tests/fixtures/hiera_units.safetensors    small cases for the unit tests
  tests/fixtures/hiera_state_dict_keys.json {preset: {keys: {key: shape}, blocks: [...]}} of
      model.image_encoder (keys without the `image_encoder.` prefix) and its block layout

Usage: /work/venv/sam2ref/bin/python tools/fixtures_hiera.py [--presets tiny,small,...]
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import seeded  # noqa: E402

FIXTURES = os.path.join(HERE, "../tests/fixtures")
SEED = 20250
# preset: (config, input size, samples kept per tensor)
PRESETS = {
    "tiny": ("configs/sam2.1/sam2.1_hiera_t.yaml", 1024, 2048),
    "small": ("configs/sam2.1/sam2.1_hiera_s.yaml", 256, 2048),
    "base_plus": ("configs/sam2.1/sam2.1_hiera_b+.yaml", 256, 2048),
    "large": ("configs/sam2.1/sam2.1_hiera_l.yaml", 256, 2048),
}


def build(config):
    from sam2.build_sam import build_sam2

    model = build_sam2(config, ckpt_path=None, device="cpu")
    seeded.fill_seeded(model, SEED)
    return model.eval()


def preset_fixture(name, keys_out):
    config, size, samples = PRESETS[name]
    model = build(config)
    enc = model.image_encoder
    keys_out[name] = {
        "keys": {k: list(v.shape) for k, v in enc.state_dict().items()},
        # per block: dim, dim_out, num_heads, pools queries (0/1), window_size (0 = global)
        "blocks": [
            [b.dim, b.dim_out, b.attn.num_heads, int(b.q_stride is not None), b.window_size]
            for b in enc.trunk.blocks
        ],
    }

    captured = {}
    enc.trunk.register_forward_hook(lambda m, i, o: captured.__setitem__("trunk", o))
    x = seeded.parity_input(seeded.crossing_frame_u8(), size)
    t0 = time.time()
    with torch.no_grad():
        out = enc(x)
    print(f"{name} @ {size}: image_encoder forward {time.time() - t0:.2f} s")

    fx = {}
    seeded.whole(fx, "seed", np.array([SEED], dtype=np.int64))
    seeded.whole(fx, "input_size", np.array([size], dtype=np.int64))
    for i, t in enumerate(captured["trunk"]):
        seeded.compact(fx, f"trunk.{i}", t, samples)
    for i, t in enumerate(out["backbone_fpn"]):
        seeded.compact(fx, f"backbone_fpn.{i}", t, samples)
    for i, t in enumerate(out["vision_pos_enc"]):
        seeded.compact(fx, f"vision_pos_enc.{i}", t, samples)
    seeded.compact(fx, "vision_features", out["vision_features"], samples)
    for k in sorted(fx):
        if k.endswith(".shape"):
            print(f"  {k[:-6]}: {fx[k].tolist()} absmax {float(fx[k[:-6] + '.absmax']):.4g}")
    seeded.save(fx, os.path.join(FIXTURES, f"hiera_{name}.safetensors"))


def units_fixture():
    """Small independent cases: bicubic interpolation, window partition, sine encoding, pos-embed."""
    from sam2.modeling.backbones.utils import window_partition
    from sam2.modeling.position_encoding import PositionEmbeddingSine

    fx = {}
    src = torch.from_numpy(seeded.seeded_values(SEED, "bicubic.src", (1, 3, 7, 7)))
    seeded.whole(fx, "bicubic.src", src)
    for h, w in [(16, 16), (32, 48), (5, 9)]:
        seeded.whole(fx, f"bicubic.out_{h}x{w}", F.interpolate(src, size=(h, w), mode="bicubic"))

    x = torch.from_numpy(seeded.seeded_values(SEED, "window.x", (2, 10, 13, 5)))
    windows, pad_hw = window_partition(x, 4)
    seeded.whole(fx, "window.x", x)
    seeded.whole(fx, "window.windows_4", windows)
    seeded.whole(fx, "window.pad_hw_4", np.array(pad_hw, dtype=np.int64))

    pe = PositionEmbeddingSine(num_pos_feats=64, normalize=True, temperature=10000)
    seeded.compact(fx, "sine64.12x20", pe(torch.zeros(2, 1, 12, 20)))

    # the trunk's background + window position embedding of the tiny preset, for a 64 x 96 patch grid
    model = build(PRESETS["tiny"][0])
    with torch.no_grad():
        pos = model.image_encoder.trunk._get_pos_embed((64, 96))
    seeded.compact(fx, "tiny.pos_embed_64x96", pos)
    seeded.save(fx, os.path.join(FIXTURES, "hiera_units.safetensors"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--no-units", action="store_true")
    args = ap.parse_args()
    torch.manual_seed(0)
    keys_path = os.path.join(FIXTURES, "hiera_state_dict_keys.json")
    keys = json.load(open(keys_path)) if os.path.exists(keys_path) else {}
    for name in args.presets.split(","):
        preset_fixture(name, keys)
    with open(keys_path, "w") as f:
        json.dump(keys, f, indent=0, sort_keys=True)
    if not args.no_units:
        units_fixture()


if __name__ == "__main__":
    main()
