"""Our track step and the reference's, frame by frame in alternation, so that the
machine's drift (other tenants of a shared host) falls on both alike: per module the
median of each side's times at a full bank and the median of the per-frame ratios.
    /work/venv/sam2ref/bin/python tools/bench_side_by_side.py TRACK_STEP_BINARY [frames]
        [--precision f32|bf16] [--threads N]

TRACK_STEP_BINARY is the bench executable `cargo bench -p samosa-tracker --bench
track_step --no-run` prints; it runs with `TRACK_BENCH_LOCKSTEP=1` (one frame per line
on its stdin). `--precision bf16` runs ours in bf16 and the reference under
`torch.autocast("cpu", dtype=torch.bfloat16)`. Both sides track the same Crossing
frames from the same box with seeded weights (values differ: the seeds are not the
same generator), 2 threads by default. The frames before the bank is full are run but
not counted.
"""
import contextlib
import os
import re
import statistics
import subprocess
import sys
import time

import numpy as np

os.environ.setdefault("TQDM_DISABLE", "1")  # the reference's progress bar

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_reference_track as ref  # noqa: E402  (sets the thread count from --threads)
import torch  # noqa: E402

FULL_BANK = 17
OURS = {
    "image encoder": r"image encoder ([0-9.]+)",
    "memory attention + decoder": r"memory attention \+ decoder ([0-9.]+)",
    "memory encoder": r"memory encoder ([0-9.]+)",
    "preprocess": r"preprocess ([0-9.]+)",
}


def ours_frame(proc, i):
    """Runs our frame `i`; its line's times by module, and the step's."""
    proc.stdin.write("go\n")
    proc.stdin.flush()
    for line in proc.stdout:
        if line.startswith(f"frame {i}:"):
            times = {k: float(re.search(v, line).group(1)) for k, v in OURS.items()}
            times["step"] = float(re.match(rf"frame {i}: ([0-9.]+) s", line).group(1))
            return times
    raise SystemExit(f"{sys.argv[1]} ended before frame {i}")


def main():
    binary = sys.argv[1]
    args = [a for i, a in enumerate(sys.argv[2:], 2) if not a.startswith("--") and sys.argv[i - 1] not in ("--precision", "--threads")]
    frames = int(args[0]) if args else 20
    precision = ref.option("--precision", "f32")
    # one frame more than run: after our last frame the bench still waits for a line,
    # and ends at end of input instead of timing its modules beside the reference
    env = dict(os.environ, TRACK_BENCH_LOCKSTEP="1", TRACK_BENCH_FRAMES=str(frames + 1),
               TRACK_BENCH_PRECISION=precision, RAYON_NUM_THREADS=str(ref.THREADS))
    proc = subprocess.Popen([binary, "--bench"], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("precision"):
            print("ours:", line.strip())
        if line.startswith("frame 0"):
            break
    p = ref.build_predictor()
    timings, _ = ref.instrument(p)
    autocast = torch.autocast("cpu", dtype=torch.bfloat16) if precision == "bf16" else contextlib.nullcontext()
    print(f"reference: torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"{'bf16 autocast' if precision == 'bf16' else 'f32'}, CPU capability {torch.backends.cpu.get_cpu_capability()}")
    rows = []
    with ref.frames_folder(frames) as d:
        state = p.init_state(video_path=d)
        x, y, w, h = ref.BOXES[0]
        p.add_new_points_or_box(state, frame_idx=0, obj_id=1, box=np.array([x, y, x + w, y + h], dtype=np.float32))
        with autocast:
            frames_ref = p.propagate_in_video(state)
            next(frames_ref)  # frame 0, the prompted one
            for i in range(1, frames):
                def theirs():
                    before = {k: len(v) for k, v in timings.items()}
                    t = time.perf_counter()
                    next(frames_ref)
                    out = {k: sum(v[before.get(k, 0):]) for k, v in timings.items()}
                    out["step"] = time.perf_counter() - t
                    out["memory attention + decoder"] = out.pop("memory attention") + out.pop("mask decoder")
                    return out
                # who goes first alternates, so that neither always follows the other
                if i % 2:
                    o, r = ours_frame(proc, i), theirs()
                else:
                    r, o = theirs(), ours_frame(proc, i)
                print(f"frame {i}: ours {o['step']:.3f} s, reference {r['step']:.3f} s")
                if i >= FULL_BANK:
                    rows.append((o, r))
    proc.stdin.close()
    proc.wait()
    if not rows:
        raise SystemExit(f"no frame at a full bank: run at least {FULL_BANK + 1} frames")
    print(f"\nat a full bank, {len(rows)} frame pairs (frames {FULL_BANK}-{frames - 1}); "
          "ours' step includes its preprocessing (the reference's is done in init_state)")
    print(f"{'module':>28} {'ours s':>8} {'ref s':>8} {'ours/ref':>9} (median of per-frame ratios, min-max)")
    for k in ("step", "image encoder", "memory attention + decoder", "memory encoder"):
        ratios = [o[k] / r[k] for o, r in rows]
        print(f"{k:>28} {statistics.median(o[k] for o, _ in rows):8.3f} {statistics.median(r[k] for _, r in rows):8.3f} "
              f"{statistics.median(ratios):9.2f} ({min(ratios):.2f}-{max(ratios):.2f})")
    no_pre = [(o["step"] - o["preprocess"]) / r["step"] for o, r in rows]
    print(f"{'step without preprocessing':>28} {statistics.median(o['step'] - o['preprocess'] for o, _ in rows):8.3f} "
          f"{'':>8} {statistics.median(no_pre):9.2f} ({min(no_pre):.2f}-{max(no_pre):.2f})")


if __name__ == "__main__":
    main()
