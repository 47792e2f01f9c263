"""Wall time of the reference memory attention and memory encoder (sam2 1.1.0, CPU),
SAM 2.1 tiny at 1024², seeded weights, 2 threads; the counterpart of
`cargo bench -p sam2-memory --bench memory` (run both in the same session).
    /work/venv/sam2ref/bin/python tools/bench_reference_memory.py [iters]
"""
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import seeded  # noqa: E402
from fixtures_memory import build, frame_output, prepare  # noqa: E402

torch.set_num_threads(2)
torch.set_grad_enabled(False)


def timed(label, iters, f):
    t = time.perf_counter()
    f()
    warm = time.perf_counter() - t
    times = []
    for _ in range(iters):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    times.sort()
    print(f"{label}: median {times[len(times) // 2]:.3f} s, min {times[0]:.3f} s, max {times[-1]:.3f} s "
          f"over {iters} runs (warm-up {warm:.3f} s)")


def main():
    iters = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    model = build()
    print(f"reference sam2 {__import__('sam2').__version__ if hasattr(__import__('sam2'), '__version__') else '1.1.0'}, "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    cond = {0: frame_output(model, 0)}
    non_cond = {t: frame_output(model, t, with_memory=t >= 14) for t in range(5, 20)}
    timed("memory attention, 1 memory + 1 pointer", iters, lambda: prepare(model, 1, False, cond, {}, 100))
    timed("memory attention, full bank 7 memories + 16 pointers", iters,
          lambda: prepare(model, 20, False, cond, non_cond, 100))
    pix = seeded.seeded_input(1, "feat", (1, 256, 64, 64))
    logits = seeded.seeded_input(1, "mask", (1, 1, 1024, 1024))
    timed("memory encoder (incl. mask preprocessing)", iters, lambda: model._encode_new_memory(
        current_vision_feats=[pix.flatten(2).permute(2, 0, 1)], feat_sizes=[(64, 64)],
        pred_masks_high_res=logits, object_score_logits=torch.tensor([[1.0]]), is_mask_from_pts=False))


if __name__ == "__main__":
    main()
