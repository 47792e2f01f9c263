"""Decision fixture of the `dam4sam` method: the published DAM4SAM code
(github:jovanavidenovic/DAM4SAM) driven by constructed candidates instead of
a model, so that its memory rules meet every case at scale.

Each stream is 300 frames of 256x256 candidates made of rectangles (seeded
numpy): a target that drifts and changes size, frames where it is absent, a
distractor that some alternative candidates add, alternatives that only grow
the target, predicted IoUs around the 0.8 gate. For each frame:

- `DAM4SAMTracker.track` itself decides whether the frame enters the DRM (its
  size history, IoU gate, alternatives, connected components, VOT overlaps),
  its predictor replaced by a stand-in that yields the constructed masks;
- `SAM2Base._prepare_memory_conditioned_features` of its `sam2` fork itself
  picks, from the stand-in's stored outputs (the DRM frames moved into the
  conditioning outputs as its preflight does), which memories (in order, with
  their temporal-encoding index) and which pointers the frame reads.

Writes tests/fixtures/dam4sam_replay.zip (`dam4sam_replay.json`, deflated):
the rectangles, the IoUs and the decisions, which `crates/samosa-tracker/tests/dam4sam_replay.rs` replays.

    DAM4SAM=/path/to/DAM4SAM /work/venv/sam2ref/bin/python tools/dam4sam_replay.py
"""
import json
import os
import sys
import types

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
DAM4SAM = os.environ.get("DAM4SAM", "/work/ref/dam4sam/repo")
sys.path.insert(0, DAM4SAM)
SIZE = 256
STREAMS = 20
FRAMES = 300
torch.set_grad_enabled(False)
torch.Tensor.cuda = lambda self, *a, **k: self


class Log:
    active = False
    memories, tpos, pointers = [], [], []


class Logged(dict):
    def __init__(self, d, frame):
        super().__init__(d)
        self.frame = frame

    def __getitem__(self, k):
        if Log.active and k == "maskmem_features":
            Log.memories.append(self.frame)
        if Log.active and k == "obj_ptr":
            Log.pointers.append(self.frame)
        return super().__getitem__(k)


class TposLog:
    def __getitem__(self, i):
        Log.tpos.append(int(i))
        return torch.zeros(1, 1, 64)


def raster(rects):
    m = np.zeros((SIZE, SIZE), dtype=bool)
    for x0, y0, x1, y1 in rects:
        m[y0:y1, x0:x1] = True
    return m


def stored(frame, pixels):
    return Logged({
        "maskmem_features": torch.zeros(1, 64, 1, 1),
        "maskmem_pos_enc": [torch.zeros(1, 64, 1, 1)],
        "obj_ptr": torch.zeros(1, 256),
        "n_pixels_pos": pixels,
    }, frame)


class StandIn:
    """The predictor's interface that `DAM4SAMTracker.track` calls."""

    def __init__(self, frames, model_self):
        self.frames = frames
        self.model = model_self
        first = raster(frames[0]["cands"][0])
        self.output_dict = {"cond_frame_outputs": {0: stored(0, int(first.sum()))},
                            "non_cond_frame_outputs": {}}
        self.to_drm = []
        self.selections = {}

    def add_to_drm(self, inference_state, frame_idx, obj_id):
        self.to_drm.append(frame_idx)

    def propagate_in_video(self, state, start_frame_idx=None, max_frame_num_to_track=None,
                           return_all_masks=False):
        from sam2.modeling.sam2_base import SAM2Base

        t = start_frame_idx
        od = self.output_dict
        for f in self.to_drm:  # the preflight's consolidation
            od["cond_frame_outputs"][f] = stored(f, od["non_cond_frame_outputs"].pop(f)["n_pixels_pos"])
        self.to_drm = []
        Log.memories, Log.tpos, Log.pointers = [], [], []
        Log.active = True
        feat = torch.zeros(1, 1, 256)
        SAM2Base._prepare_memory_conditioned_features(
            self.model, frame_idx=t, is_init_cond_frame=False, current_vision_feats=[feat],
            current_vision_pos_embeds=[feat], feat_sizes=[(1, 1)], output_dict=od,
            num_frames=state["num_frames"])
        Log.active = False
        self.selections[t] = {"memories": list(Log.memories), "tpos": list(Log.tpos),
                              "pointers": list(Log.pointers)}
        fr = self.frames[t]
        masks = [raster(r) for r in fr["cands"]]
        chosen = int(np.argmax(np.array(fr["iou"], dtype=np.float32)))
        od["non_cond_frame_outputs"][t] = stored(t, int(masks[chosen].sum()))
        logits = [torch.from_numpy(np.where(m, 1.0, -1.0).astype(np.float32))[None, None] for m in masks]
        yield t, [0], logits[chosen], (logits, np.array(fr["iou"], dtype=np.float32))


def model_self():
    return types.SimpleNamespace(
        num_maskmem=7, hidden_dim=256, mem_dim=64, max_cond_frames_in_attn=4,
        memory_temporal_stride_for_eval=5, maskmem_tpos_enc=TposLog(),
        use_obj_ptrs_in_encoder=True, max_obj_ptrs_in_encoder=16, training=False,
        only_obj_ptrs_in_the_past_for_eval=True, add_tpos_enc_to_obj_ptrs=False,
        proj_tpos_enc_in_obj_ptrs=True, directly_add_no_mem_embed=True,
        memory_attention=lambda curr, curr_pos, memory, memory_pos, num_obj_ptr_tokens: curr[-1])


def clamp_rect(x, y, w, h):
    x0, y0 = int(np.clip(x, 0, SIZE - 2)), int(np.clip(y, 0, SIZE - 2))
    return [x0, y0, int(np.clip(x0 + max(w, 1), x0 + 1, SIZE)), int(np.clip(y0 + max(h, 1), y0 + 1, SIZE))]


def make_stream(seed):
    rng = np.random.default_rng(seed)
    cx, cy = rng.uniform(60, 196, size=2)
    w, h = rng.uniform(12, 48, size=2)
    frames = []
    for t in range(FRAMES):
        cx = float(np.clip(cx + rng.normal(0, 3), 20, 236))
        cy = float(np.clip(cy + rng.normal(0, 3), 20, 236))
        scale = rng.choice([1.0, rng.uniform(0.9, 1.1), rng.uniform(0.6, 1.6)], p=[0.5, 0.4, 0.1])
        tw, th = w * scale, h * scale
        target = [clamp_rect(cx - tw / 2, cy - th / 2, tw, th)]
        absent = t > 0 and rng.random() < 0.08
        chosen_rects = [] if absent else target
        cands = []
        for _ in range(2):
            kind = rng.choice(["distractor", "grown", "part", "same", "empty"], p=[0.35, 0.25, 0.15, 0.15, 0.1])
            if kind == "distractor":
                dx, dy = rng.uniform(-80, 80, size=2)
                dw, dh = tw * rng.uniform(0.5, 1.5), th * rng.uniform(0.5, 1.5)
                other = clamp_rect(cx + dx - dw / 2, cy + dy - dh / 2, dw, dh)
                # sometimes two pieces, so the largest component is the one kept
                extra = [clamp_rect(cx - dx - 3, cy - dy - 3, 4, 4)] if rng.random() < 0.3 else []
                cands.append(target + [other] + extra)
            elif kind == "grown":
                g = rng.uniform(1, 8)
                cands.append([clamp_rect(cx - tw / 2 - g, cy - th / 2 - g, tw + 2 * g, th + 2 * g)])
            elif kind == "part":
                cands.append([clamp_rect(cx - tw / 2, cy - th / 2, tw / 2, th)])
            elif kind == "same":
                cands.append(target)
            else:
                cands.append([])
        iou = [float(np.float32(v)) for v in rng.uniform(0.55, 0.9, size=3)]
        chosen = int(np.argmax(np.array(iou, dtype=np.float32)))
        cands.insert(chosen, chosen_rects if t > 0 else target)
        frames.append({"cands": cands, "iou": iou})
    return frames


def run_stream(frames):
    import dam4sam_tracker

    tracker = dam4sam_tracker.DAM4SAMTracker.__new__(dam4sam_tracker.DAM4SAMTracker)
    tracker.predictor = StandIn(frames, model_self())
    tracker._prepare_image = lambda image: torch.zeros(3, 1, 1)
    tracker.frame_index = 0
    tracker.object_sizes = []
    tracker.last_added = -1
    tracker.img_width = tracker.img_height = SIZE
    tracker.inference_state = {"images": {}, "num_frames": 1}
    decisions = []
    for t in range(1, FRAMES):
        tracker.track(None)
        admitted = tracker.last_added == t
        sel = tracker.predictor.selections[t]
        decisions.append({"frame": t, "admitted": admitted, **sel})
    return decisions


def main():
    streams = []
    admitted = 0
    for s in range(STREAMS):
        frames = make_stream(1000 + s)
        decisions = run_stream(frames)
        admitted += sum(d["admitted"] for d in decisions)
        streams.append({"seed": 1000 + s, "frames": frames, "decisions": decisions})
        print("stream", s, "admitted", [d["frame"] for d in decisions if d["admitted"]])
    import zipfile

    path = os.path.join(HERE, "../tests/fixtures/dam4sam_replay.zip")
    text = json.dumps({"size": SIZE, "streams": streams}, separators=(",", ":"))
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        z.writestr("dam4sam_replay.json", text)
    print("wrote", path, os.path.getsize(path), "bytes;", admitted, "admissions")


if __name__ == "__main__":
    main()
