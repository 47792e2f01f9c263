"""Reference values for the SAM 2.1 prompt encoder and mask decoder (sam2 1.1.0, CPU).

Builds the full sam2.1_hiera_t model from the official config with seeded weights
(tools/seeded.py), feeds the decoder seeded inputs of the real shapes, and writes
tests/fixtures/decoder_tiny.safetensors. Run from the repo root:
    /work/venv/sam2ref/bin/python tools/fixtures_decoder.py
"""
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import seeded  # noqa: E402

SEED = 2024
torch.set_grad_enabled(False)


def build(config="configs/sam2.1/sam2.1_hiera_t.yaml"):
    from sam2.build_sam import build_sam2

    model = build_sam2(config, ckpt_path=None, device="cpu", mode="eval", apply_postprocessing=True)
    seeded.fill_seeded(model, SEED)
    return model.eval()


def main():
    model = build()
    pe, dec = model.sam_prompt_encoder, model.sam_mask_decoder
    out = {}
    # Crossing frame 1 ground truth 205,151,17,50 (360x240) in 1024^2 model space
    sx, sy = 1024 / 360, 1024 / 240
    box = torch.tensor([[205 * sx, 151 * sy, (205 + 17) * sx, (151 + 50) * sy]], dtype=torch.float32)
    seeded.whole(out, "box_xyxy", box)
    corners = box.reshape(1, 2, 2)
    corner_labels = torch.tensor([[2, 3]], dtype=torch.int32)
    points = torch.tensor([[[600.0, 640.0], [120.5, 300.25]]], dtype=torch.float32)
    point_labels = torch.tensor([[1, 0]], dtype=torch.int32)
    seeded.whole(out, "points", points)

    sparse_vid, dense_none = pe(points=(corners, corner_labels), boxes=None, masks=None)
    seeded.compact(out, "pe.box_as_points.sparse", sparse_vid)
    seeded.compact(out, "pe.no_mask.dense", dense_none)
    sparse_box, _ = pe(points=None, boxes=box, masks=None)
    seeded.compact(out, "pe.box.sparse", sparse_box)
    sparse_pts, _ = pe(points=(points, point_labels), boxes=None, masks=None)
    seeded.compact(out, "pe.points.sparse", sparse_pts)
    mask_in = seeded.seeded_input(SEED, "input.mask_prompt", (1, 1, 256, 256))
    _, dense_mask = pe(points=None, boxes=None, masks=mask_in)
    seeded.compact(out, "pe.mask.dense", dense_mask)
    seeded.compact(out, "pe.dense_pe", pe.get_dense_pe())

    image = seeded.seeded_input(SEED, "input.image_embed", (1, 256, 64, 64))
    s0 = seeded.seeded_input(SEED, "input.feat_s0", (1, 32, 256, 256))
    s1 = seeded.seeded_input(SEED, "input.feat_s1", (1, 64, 128, 128))
    masks, iou, tokens, obj = dec.predict_masks(
        image_embeddings=image,
        image_pe=pe.get_dense_pe(),
        sparse_prompt_embeddings=sparse_vid,
        dense_prompt_embeddings=dense_none,
        repeat_image=False,
        high_res_features=[s0, s1],
    )
    seeded.compact(out, "dec.all.masks", masks)
    seeded.whole(out, "dec.all.iou", iou)
    seeded.compact(out, "dec.all.tokens", tokens)
    seeded.whole(out, "dec.all.obj", obj)
    for multimask in (True, False):
        m, i, t, o = dec(
            image_embeddings=image,
            image_pe=pe.get_dense_pe(),
            sparse_prompt_embeddings=sparse_vid,
            dense_prompt_embeddings=dense_none,
            multimask_output=multimask,
            repeat_image=False,
            high_res_features=[s0, s1],
        )
        tag = "multi" if multimask else "single"
        seeded.compact(out, f"dec.{tag}.masks", m)
        seeded.whole(out, f"dec.{tag}.iou", i)
        seeded.compact(out, f"dec.{tag}.tokens", t)
    stab = dec._get_stability_scores(masks)
    seeded.whole(out, "dec.all.stability", stab)
    print("iou", iou.numpy(), "obj", obj.numpy(), "stability", stab.numpy())
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../tests/fixtures/decoder_tiny.safetensors")
    seeded.save(out, path)
    print("wrote", path, os.path.getsize(path), "bytes")


if __name__ == "__main__":
    main()
