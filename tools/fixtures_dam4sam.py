"""Reference values for the `dam4sam` method (SAM2.1++): the published
DAM4SAM tracker (github:jovanavidenovic/DAM4SAM, `dam4sam_tracker.py` on its
own `sam2` fork, config `sam21pp_hiera_t.yaml`), run on CPU with seeded
weights, hole filling off, on real frames with a box prompt:

  crossing: 24 frames of OTB Crossing (a pedestrian among others);
  couple:   24 frames of OTB Couple (two people walking side by side).

With seeded weights the object score sits near 0 and the predicted IoUs near
0.5, so no frame would ever pass DAM4SAM's IoU gate; both sides set the
object-score head's last bias to 3, the IoU head's last bias to 2 and the
hypernetworks' last biases to -0.1 (CONSTANTS; the same in Rust through
`seeded_var_builder_with`), so that the object is present, the IoU gate can
pass and the candidates differ: the distractor memory's rules are exercised.

The published tracker is used as it is, through its own methods; this script
only moves it to the CPU (`.cuda()` and `torch.device("cuda")` patched) and
builds its predictor from the seeded weights instead of a checkpoint. It
records per frame, from the tracker's state: the chosen low-res mask, the
candidates' predicted IoUs, the object score, the object pointer, the stored
memory (bf16), the frame-size mask's box, whether the frame entered the DRM,
and, for tracked frames, which stored frames the memory attention read (in
its order), the temporal-encoding index of each, and which frames' pointers.

PIL's JPEG decoder and ours differ, so the tracker is given the pixels our
decoder produces (`cargo run -p samosa-frames --example extract_frames`,
lossless PNG).

    DAM4SAM=/path/to/DAM4SAM /work/venv/sam2ref/bin/python tools/fixtures_dam4sam.py
(needs vot-toolkit 0.7.1 with attributee 0.1.8, and opencv-python-headless)
"""
import os
import subprocess
import sys
import tempfile
import types

import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
DAM4SAM = os.environ.get("DAM4SAM", "/work/ref/dam4sam/repo")
sys.path.insert(0, DAM4SAM)
sys.path.insert(1, HERE)
import seeded  # noqa: E402

SEED = 2031
FRAMES = 24
OBJ_BIAS = ("sam_mask_decoder.pred_obj_score_head.layers.2.bias", 3.0)
IOU_BIAS = ("sam_mask_decoder.iou_prediction_head.layers.2.bias", 2.0)
# without it every candidate covers the whole frame and no alternative differs
HYPER_BIAS = [(f"sam_mask_decoder.output_hypernetworks_mlps.{i}.layers.2.bias", -0.1) for i in range(4)]
CONSTANTS = [OBJ_BIAS, IOU_BIAS] + HYPER_BIAS
SEQUENCES = {
    "crossing": ("Crossing", (205.0, 151.0, 17.0, 50.0)),
    "couple": ("Couple", (51.0, 47.0, 25.0, 62.0)),
}
torch.set_grad_enabled(False)


class Log:
    """What the memory attention read while preparing one frame."""

    active = False
    memories = []
    tpos = []
    pointers = []


class Logged(dict):
    """A stored frame output that notes when its memory or pointer is read."""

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
    def __init__(self, p):
        self.p = p

    def __getitem__(self, i):
        if Log.active:
            Log.tpos.append(int(i))
        return self.p[i]


def build_tracker():
    # the published code on the CPU
    torch.Tensor.cuda = lambda self, *a, **k: self
    if not hasattr(torch.jit, "script"):
        # newer torch has no TorchScript; SAM2Transforms only scripts an nn.Sequential
        torch.jit.script = lambda m, *a, **k: m
    import dam4sam_tracker
    from sam2.build_sam import build_sam2_video_predictor

    cpu = types.ModuleType("torch_on_cpu")
    cpu.__dict__.update(torch.__dict__)
    cpu.device = lambda *a, **k: torch.device("cpu")
    dam4sam_tracker.torch = cpu

    predictor = build_sam2_video_predictor("sam21pp_hiera_t.yaml", ckpt_path=None, device="cpu")
    seeded.fill_seeded(predictor, SEED)
    sd = predictor.state_dict()
    for name, v in CONSTANTS:
        sd[name].fill_(v)
    predictor.eval()
    predictor.fill_hole_area = 0
    tpos = predictor.maskmem_tpos_enc
    del predictor._parameters["maskmem_tpos_enc"]
    predictor.maskmem_tpos_enc = TposLog(tpos)
    orig = predictor._prepare_memory_conditioned_features

    def prepare(*a, **k):
        output_dict = k["output_dict"] if "output_dict" in k else a[5]
        for key in ("cond_frame_outputs", "non_cond_frame_outputs"):
            d = output_dict[key]
            for t in list(d):
                if not isinstance(d[t], Logged):
                    d[t] = Logged(d[t], t)
        Log.active = True
        try:
            return orig(*a, **k)
        finally:
            Log.active = False

    predictor._prepare_memory_conditioned_features = prepare

    tracker = dam4sam_tracker.DAM4SAMTracker.__new__(dam4sam_tracker.DAM4SAMTracker)
    tracker.input_image_size = 1024
    tracker.img_mean = torch.tensor([0.485, 0.456, 0.406], dtype=torch.float32)[:, None, None]
    tracker.img_std = torch.tensor([0.229, 0.224, 0.225], dtype=torch.float32)[:, None, None]
    tracker.predictor = predictor
    tracker.tracking_times = []
    return tracker


def box_of(mask):
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    return [float(xs.min()), float(ys.min()), float(xs.max() + 1 - xs.min()), float(ys.max() + 1 - ys.min())]


def run(name, frames_dir, prompt_box):
    tracker = build_tracker()
    out = {}
    drm_before = 0
    pending = None
    for t in range(FRAMES):
        img = Image.open(os.path.join(frames_dir, f"{t:05d}.png")).convert("RGB")
        Log.memories, Log.tpos, Log.pointers = [], [], []
        if t == 0:
            r = tracker.initialize(img, None, bbox=list(prompt_box))
        else:
            r = tracker.track(img)
        state = tracker.inference_state
        if pending is not None:
            # the frame admitted last time, its memory encoded again (binarized
            # mask) when this frame's propagation consolidated it into the DRM
            seeded.compact(out, f"{name}.f{pending}.drm_maskmem",
                           state["output_dict"]["cond_frame_outputs"][pending]["maskmem_features"].float())
            pending = None
        drm = state["adds_in_drm_per_obj"][0]
        admitted = len(drm) > drm_before
        drm_before = len(drm)
        if admitted:
            pending = t
        outs = state["output_dict"]
        if t == 0:
            # the prompt's output waits in the temporary outputs until the next
            # propagation consolidates it (and encodes its memory)
            o = dict(state["temp_output_dict_per_obj"][0]["cond_frame_outputs"][0])
            ious = torch.ones(1)
        else:
            o = outs["non_cond_frame_outputs"].get(t)
            if o is None:
                # admitted this frame: still the tracked output until the next
                # frame's preflight moves it to the DRM
                o = tracker.predictor.curr_out
            ious = torch.tensor(np.asarray(o["all_pred_masks"][1], dtype=np.float32))
        p = f"{name}.f{t}"
        seeded.compact(out, f"{p}.low_res", o["pred_masks"].float())
        seeded.whole(out, f"{p}.iou", ious.reshape(1, -1))
        seeded.whole(out, f"{p}.obj", o["object_score_logits"].float().reshape(1, 1))
        seeded.whole(out, f"{p}.obj_ptr", o["obj_ptr"].float())
        if t > 0:
            seeded.compact(out, f"{p}.maskmem", o["maskmem_features"].float())
        if t == 1:
            seeded.compact(out, f"{name}.f0.maskmem", outs["cond_frame_outputs"][0]["maskmem_features"].float())
        seeded.whole(out, f"{p}.box", torch.tensor(box_of(r["pred_mask"]), dtype=torch.float32))
        seeded.whole(out, f"{p}.admitted", torch.tensor([int(admitted)], dtype=torch.int64))
        if t > 0:
            seeded.whole(out, f"{p}.memories", torch.tensor(Log.memories, dtype=torch.int64))
            seeded.whole(out, f"{p}.tpos", torch.tensor(Log.tpos, dtype=torch.int64))
            seeded.whole(out, f"{p}.pointers", torch.tensor(Log.pointers, dtype=torch.int64))
        print(name, t, "iou", ious.numpy().round(3), "obj", round(float(o["object_score_logits"]), 3),
              "box", box_of(r["pred_mask"]), "DRM+" if admitted else "", "mem", Log.memories,
              "tpos", Log.tpos, "ptr", Log.pointers)
    # the DRM as it stands after the last frame (the next preflight would move
    # a frame admitted on it)
    seeded.whole(out, f"{name}.drm", torch.tensor(state["adds_in_drm_per_obj"][0] or [-1], dtype=torch.int64))
    return out


def main():
    out = {}
    for name, (seq, prompt_box) in SEQUENCES.items():
        src = os.path.join(HERE, f"../tests/data/sequences/otb/{seq}/img")
        with tempfile.TemporaryDirectory() as png:
            subprocess.run(["cargo", "run", "-q", "-p", "samosa-frames", "--example", "extract_frames", "--",
                            src, png, str(FRAMES)], check=True, cwd=os.path.join(HERE, ".."))
            out.update(run(name, png, prompt_box))
    path = os.path.join(HERE, "../tests/fixtures/dam4sam_otb24.safetensors")
    seeded.save(out, path)
    print("wrote", path, os.path.getsize(path))


if __name__ == "__main__":
    main()
