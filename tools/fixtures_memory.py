"""Reference values for the SAM 2.1 memory path (sam2 1.1.0, CPU).

Builds the full sam2.1_hiera_t model from the official config with seeded weights
(tools/seeded.py), with `binarize_mask_from_pts_for_mem_enc` on as
`build_sam2_video_predictor` sets it, and records on seeded inputs of the real shapes:
  * `_encode_new_memory` (memory encoder + mask preprocessing + no-object embedding)
    for a prompted frame (binarized mask), a tracked frame (sigmoid) and an absent object;
  * the object pointer tail of `_forward_sam_heads`, `mask_downsample`, `get_1d_sine_pe`;
  * `_prepare_memory_conditioned_features` on the prompted frame, with one prompted
    memory and its pointer, and with a full bank (7 memories, 16 pointers), capturing the
    memory-attention inputs it builds; and the input assembly with a future prompted frame.
Writes tests/fixtures/memory_tiny.safetensors, and tests/fixtures/memory_state_dict_keys.json
(name -> shape of every parameter of the memory path). Run from the repo root:
    /work/venv/sam2ref/bin/python tools/fixtures_memory.py [--keys-only]
"""
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import seeded  # noqa: E402

SEED = 2025
SAMPLES = seeded.SAMPLES
torch.set_grad_enabled(False)


def build(config="configs/sam2.1/sam2.1_hiera_t.yaml"):
    from sam2.build_sam import build_sam2

    model = build_sam2(config, ckpt_path=None, device="cpu", mode="eval", apply_postprocessing=True)
    model.binarize_mask_from_pts_for_mem_enc = True  # as build_sam2_video_predictor
    seeded.fill_seeded(model, SEED)
    return model.eval()


def mask_logits():
    """A noisy box-shaped mask logit map, bit-identical on the Rust side:
    4 * seeded - 3 everywhere, + 9 inside rows 300..600, columns 400..700."""
    x = seeded.seeded_input(SEED, "input.mask_logits", (1, 1, 1024, 1024)) * 4.0 - 3.0
    x[:, :, 300:600, 400:700] += 9.0
    return x


def seq(x):
    """[B, C, H, W] -> [HW, B, C], the reference's layout of flattened features."""
    return x.flatten(2).permute(2, 0, 1)


class Capture:
    """Replaces model.memory_attention.forward to record the inputs it receives
    (and, unless run=False, to run it)."""

    def __init__(self, model, run=True):
        self.inner, self.run, self.kw = model.memory_attention.forward, run, None

    def __call__(self, **kw):
        self.kw = kw
        if self.run:
            return self.inner(**kw)
        return torch.zeros_like(kw["curr"][0])


def prepare(model, frame_idx, is_init, cond, non_cond, num_frames, run=True):
    feat = seeded.seeded_input(SEED, "input.vision_feat", (1, 256, 64, 64))
    pos = model.image_encoder.neck.position_encoding(feat)
    cap = Capture(model, run)
    model.memory_attention.forward = cap
    try:
        out = model._prepare_memory_conditioned_features(
            frame_idx=frame_idx,
            is_init_cond_frame=is_init,
            current_vision_feats=[seq(feat)],
            current_vision_pos_embeds=[seq(pos)],
            feat_sizes=[(64, 64)],
            output_dict={"cond_frame_outputs": cond, "non_cond_frame_outputs": non_cond},
            num_frames=num_frames,
        )
    finally:
        del model.memory_attention.forward
    return out, cap.kw


def frame_output(model, t, with_memory=True):
    out = {"obj_ptr": seeded.seeded_input(SEED, f"input.obj_ptr.{t}", (1, 256))}
    if with_memory:
        out["maskmem_features"] = seeded.seeded_input(SEED, f"input.maskmem.{t}", (1, 64, 64, 64))
        out["maskmem_pos_enc"] = [model.memory_encoder.position_encoding(out["maskmem_features"])]
    return out


def add_inputs(out, kw, tag):
    seeded.compact(out, f"{tag}.memory", kw["memory"].transpose(0, 1), SAMPLES)
    seeded.compact(out, f"{tag}.memory_pos", kw["memory_pos"].transpose(0, 1), SAMPLES)
    seeded.whole(out, f"{tag}.num_obj_ptr_tokens", torch.tensor([kw["num_obj_ptr_tokens"]], dtype=torch.int64))


TOP_LEVEL = ("maskmem_tpos_enc", "no_mem_embed", "no_mem_pos_enc", "no_obj_ptr", "no_obj_embed_spatial",
             "obj_ptr_proj", "obj_ptr_tpos_proj", "mask_downsample", "memory_encoder", "memory_attention")


def write_keys(model, fixtures):
    keys = {k: list(v.shape) for k, v in model.state_dict().items() if k.split(".")[0] in TOP_LEVEL}
    path = os.path.join(fixtures, "memory_state_dict_keys.json")
    with open(path, "w") as f:
        f.write("{\n" + ",\n".join(f"{json.dumps(k)}: {json.dumps(keys[k])}" for k in sorted(keys)) + "\n}\n")
    print("wrote", path, len(keys), "keys")


def main():
    import time

    model = build()
    fixtures = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../tests/fixtures")
    write_keys(model, fixtures)
    if "--keys-only" in sys.argv:
        return
    out = {}

    # --- memory encoder through _encode_new_memory
    pix = seeded.seeded_input(SEED, "input.pix_feat", (1, 256, 64, 64))
    logits = mask_logits()
    for tag, from_pts, score in (("prompted", True, 1.0), ("tracked", False, 1.0), ("absent", False, -1.0)):
        feats, pos = model._encode_new_memory(
            current_vision_feats=[seq(pix)],
            feat_sizes=[(64, 64)],
            pred_masks_high_res=logits,
            object_score_logits=torch.tensor([[score]]),
            is_mask_from_pts=from_pts,
        )
        seeded.compact(out, f"enc.{tag}.features", feats, SAMPLES)
    seeded.compact(out, "enc.pos_enc", pos[-1], SAMPLES)
    raw = model.memory_encoder(pix, logits, skip_mask_sigmoid=False)
    seeded.compact(out, "enc.raw.features", raw["vision_features"], SAMPLES)

    # --- object pointer (tail of _forward_sam_heads, fixed_no_obj_ptr), mask_downsample, 1-D sine PE
    token = seeded.seeded_input(SEED, "input.sam_token", (2, 256))
    score = torch.tensor([[2.0], [-1.0]])
    lam = (score > 0).float()
    ptr = lam * model.obj_ptr_proj(token)
    ptr = ptr + (1 - lam) * model.no_obj_ptr
    seeded.whole(out, "obj_ptr", ptr)
    binary = (mask_logits() > 0).float()
    seeded.compact(out, "mask_downsample", model.mask_downsample(binary), SAMPLES)
    from sam2.modeling.sam2_utils import get_1d_sine_pe

    dist = torch.tensor([20, 1, 2, 15, -3]) / 15
    seeded.whole(out, "sine_pe_1d", get_1d_sine_pe(dist, dim=256))

    # --- prompted frame: no_mem_embed added directly
    init, _ = prepare(model, 0, True, {}, {}, 100)
    seeded.compact(out, "ma.init.out", init, SAMPLES)

    # --- one prompted memory and its pointer (frame 1 of a 50-frame video)
    cond = {0: frame_output(model, 0)}
    one, kw = prepare(model, 1, False, cond, {}, 50)
    add_inputs(out, kw, "ma.one")
    seeded.compact(out, "ma.one.out", one, SAMPLES)

    # --- a future prompted frame: both memories, only the past pointer (inputs only)
    cond2 = {0: frame_output(model, 0), 3: frame_output(model, 3)}
    _, kw = prepare(model, 1, False, cond2, {}, 50, run=False)
    add_inputs(out, kw, "ma.future")

    # --- full bank at frame 20 of 100: prompted frame 0, memories of 14..19, pointers of 5..19
    non_cond = {t: frame_output(model, t, with_memory=t >= 14) for t in range(5, 20)}
    t0 = time.time()
    full, kw = prepare(model, 20, False, cond, non_cond, 100)
    print(f"full bank: {kw['memory'].shape[0]} memory tokens, {kw['num_obj_ptr_tokens']} pointer tokens, "
          f"{time.time() - t0:.2f} s")
    add_inputs(out, kw, "ma.full")
    seeded.compact(out, "ma.full.out", full, SAMPLES)

    path = os.path.join(fixtures, "memory_tiny.safetensors")
    seeded.save(out, path)
    print("wrote", path, os.path.getsize(path), "bytes")


if __name__ == "__main__":
    main()
