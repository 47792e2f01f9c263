#!/usr/bin/env python3
"""Times the reference sam2 1.1.0 image encoder (trunk + neck) on CPU, one 1024^2 frame,
seeded weights, torch.set_num_threads(2) by default. The Rust counterpart is
`RAYON_NUM_THREADS=2 cargo bench -p hiera --bench image_encoder`; run both on the same
machine in the same session."""
import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import seeded  # noqa: E402

CONFIGS = {
    "tiny": "configs/sam2.1/sam2.1_hiera_t.yaml",
    "small": "configs/sam2.1/sam2.1_hiera_s.yaml",
    "base_plus": "configs/sam2.1/sam2.1_hiera_b+.yaml",
    "large": "configs/sam2.1/sam2.1_hiera_l.yaml",
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="tiny", choices=sorted(CONFIGS))
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from sam2.build_sam import build_sam2

    model = build_sam2(CONFIGS[args.preset], ckpt_path=None, device="cpu")
    seeded.fill_seeded(model, 1)
    enc = model.image_encoder.eval()
    x = seeded.parity_input(seeded.crossing_frame_u8(), args.size)
    with torch.inference_mode():
        t0 = time.perf_counter()
        enc(x)
        print(f"reference {args.preset} {args.size}x{args.size}, {torch.get_num_threads()} threads: "
              f"warm-up {time.perf_counter() - t0:.3f} s")
        times = []
        for _ in range(args.iters):
            t = time.perf_counter()
            enc(x)
            times.append(time.perf_counter() - t)
    times.sort()
    print(f"trunk+neck: median {times[len(times) // 2]:.3f} s, min {times[0]:.3f} s, "
          f"max {times[-1]:.3f} s over {args.iters} runs")


if __name__ == "__main__":
    main()
