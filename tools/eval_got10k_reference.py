"""GOT-10k metric fixtures from the official GOT-10k toolkit (`pip install got10k`,
version 0.1.3): AO, SR@0.5, SR@0.75 and the 101-point success curve, exactly as
`ExperimentGOT10k.report` computes them on the val split.

Builds a small GOT-10k val split on disk (list.txt, groundtruth.txt,
absence.label, cover.label, cut_by_image.label, meta_info.ini, empty .jpg
files because the toolkit counts images) and result folders of two trackers
in the toolkit's layout (`<tracker>/<seq>/<seq>_00r.txt`, one to three
repetitions, plus the `_time.txt` the report needs), runs the toolkit's report
and writes, without the images:

  crates/samosa-eval/tests/fixtures/got10k/val/...        the split
  crates/samosa-eval/tests/fixtures/got10k/results/...    the result folders
  crates/samosa-eval/tests/fixtures/got10k/expected.json  the toolkit's numbers

Cases covered: absent frames (cover 0) with boxes or empty predictions on
them, empty (0,0,0,0) predictions on visible frames, predictions and ground
truth partly outside the image (the toolkit clips both to the resolution),
a zero-size ground-truth box on a frame marked visible, IoU ties at 0.5 and
0.75 (strictly above counts), a wrong first-frame
prediction (frame 0 is not scored), several repetitions of one sequence.

SR@0.75 is the report's success curve at threshold index 75 (the toolkit
prints SR@0.5 only; its curve is `mean(iou > linspace(0, 1, 101))`).

Run: /work/venv/sam2ref/bin/pip install got10k
     /work/venv/sam2ref/bin/python tools/eval_got10k_reference.py
"""
import json
import os
import shutil
import tempfile

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from got10k.experiments.got10k import ExperimentGOT10k  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "crates", "samosa-eval", "tests", "fixtures", "got10k")


def walk(rng, n, w, h, size):
    c = np.cumsum(rng.normal(0, 4, (n, 2)), 0) + [w / 2, h / 2]
    wh = np.abs(size + rng.normal(0, 3, (n, 2)))
    return np.round(np.concatenate([c - wh / 2, wh], 1), 2)


def make():
    rng = np.random.default_rng(20261213)
    seqs = {}
    # name: (resolution, gt, cover, preds {tracker: [repetitions]})

    # 1. a random walk, some frames not visible, three repetitions for A
    n = 20
    gt = walk(rng, n, 640, 480, [60, 40])
    cover = rng.integers(1, 9, n)
    cover[[5, 6, 13]] = 0
    reps = []
    for _ in range(3):
        p = gt + rng.normal(0, 6, gt.shape)
        p[:, 2:] = np.abs(p[:, 2:])
        p[[3, 13]] = 0.0  # empty on a visible frame and on an absent one
        reps.append(p)
    b = gt + rng.normal(0, 15, gt.shape)
    b[:, 2:] = np.abs(b[:, 2:])
    b[0] = [1, 1, 5, 5]  # frame 0 is not scored
    seqs["GOT-10k_Val_000001"] = ((640, 480), gt, cover, {"A": reps, "B": [b]})

    # 2. at the image border: boxes partly outside, clipping moves x/y to 0
    #    without shrinking w/h, ties at IoU 0.5 and 0.75, zero-size gt visible
    gt = np.array([[100, 100, 20, 20], [-10, 50, 40, 30], [300, 200, 40, 60],
                   [100, 100, 20, 20], [100, 100, 20, 20], [5, -8, 30, 30],
                   [150, 120, 0, 0], [200, 100, 40, 40], [100, 100, 20, 20],
                   [310, 230, 30, 30]], float)
    cover = np.array([8, 8, 8, 8, 8, 8, 8, 0, 8, 4])
    a = np.array([[0, 0, 3, 3], [-5, 50, 40, 30], [305, 205, 40, 60],
                  [100, 100, 10, 20],       # IoU 0.5 exactly: not > 0.5
                  [100, 100, 15, 20],       # IoU 0.75 exactly
                  [0, 0, 30, 30], [150, 120, 10, 10], [200, 100, 40, 40],
                  [100, 100, 20, 20], [300, 220, 40, 40]], float)
    b = np.array([[0, 0, 3, 3], [0, 0, 0, 0], [280, 190, 60, 60], [110, 100, 20, 20],
                  [100, 105, 20, 20], [5, -8, 30, 30], [0, 0, 0, 0], [0, 0, 0, 0],
                  [90.5, 95.25, 30, 25.5], [305, 225, 50, 50]], float)
    seqs["GOT-10k_Val_000002"] = ((320, 240), gt, cover, {"A": [a], "B": [b]})

    # 3. short, exact predictions (IoU 1)
    gt = np.array([[10, 10, 30, 20], [12, 11, 30, 20], [14, 12, 31, 20],
                   [16, 13, 31, 21], [18, 14, 32, 21]], float)
    cover = np.array([0, 8, 8, 7, 8])
    seqs["GOT-10k_Val_000003"] = ((100, 80), gt, cover, {"A": [gt.copy()], "B": [gt + 2.0]})
    return seqs


def write_split(root, seqs):
    val = os.path.join(root, "val")
    os.makedirs(val)
    with open(os.path.join(val, "list.txt"), "w") as f:
        f.write("\n".join(seqs) + "\n")
    for name, ((w, h), gt, cover, _) in seqs.items():
        d = os.path.join(val, name)
        os.makedirs(d)
        np.savetxt(os.path.join(d, "groundtruth.txt"), gt, fmt="%.4f", delimiter=",")
        np.savetxt(os.path.join(d, "cover.label"), cover, fmt="%d")
        np.savetxt(os.path.join(d, "absence.label"), (cover == 0).astype(int), fmt="%d")
        np.savetxt(os.path.join(d, "cut_by_image.label"), np.zeros(len(gt), int), fmt="%d")
        with open(os.path.join(d, "meta_info.ini"), "w") as f:
            f.write("[METAINFO]\nurl: https://example.invalid/\nbegin: 00:00:01\n"
                    "end: 00:00:03\nanno_fps: 10Hz\nobject_class: test\n"
                    f"resolution: ({w}, {h})\n")


def write_results(root, seqs):
    for name, (_, gt, _, preds) in seqs.items():
        for tracker, reps in preds.items():
            d = os.path.join(root, "GOT-10k", tracker, name)
            os.makedirs(d, exist_ok=True)
            for r, p in enumerate(reps):
                np.savetxt(os.path.join(d, f"{name}_{r + 1:03d}.txt"), p, fmt="%.4f", delimiter=",")
            times = np.full((len(gt), len(reps)), 0.05)
            np.savetxt(os.path.join(d, f"{name}_time.txt"), times, fmt="%.8f", delimiter=",")


def main():
    seqs = make()
    tmp = tempfile.mkdtemp()
    try:
        data, results, reports = (os.path.join(tmp, x) for x in ("data", "results", "reports"))
        write_split(data, seqs)
        write_results(results, seqs)
        for name, (_, gt, _, _) in seqs.items():
            for i in range(len(gt)):
                open(os.path.join(data, "val", name, f"{i + 1:08d}.jpg"), "wb").close()

        # Record every call of the toolkit's _evaluate: per sequence, then overall.
        calls = []
        original = ExperimentGOT10k._evaluate

        def recording(self, ious, times):
            out = original(self, ious, times)
            calls.append((ious.copy(), out))
            return out

        ExperimentGOT10k._evaluate = recording
        exp = ExperimentGOT10k(data, subset="val", result_dir=results, report_dir=reports)
        trackers = ["A", "B"]
        perf = exp.report(trackers)

        expected = {"trackers": {}}
        k = 0
        for t in trackers:
            per_seq = {}
            for name in seqs:
                ious, (ao, sr, _, curve) = calls[k]
                k += 1
                assert abs(ao - perf[t]["seq_wise"][name]["ao"]) == 0
                per_seq[name] = {"ao": float(ao), "sr50": float(sr), "sr75": float(curve[75]),
                                 "frames": int(len(ious))}
            ious, (ao, sr, _, curve) = calls[k]
            k += 1
            assert ao == perf[t]["overall"]["ao"] and sr == perf[t]["overall"]["sr"]
            expected["trackers"][t] = {"ao": float(ao), "sr50": float(sr), "sr75": float(curve[75]),
                                       "frames": int(len(ious)), "success_curve": curve.tolist(),
                                       "per_sequence": per_seq}
            print(t, "AO %.6f SR50 %.6f SR75 %.6f over %d frames" % (ao, sr, curve[75], len(ious)))

        shutil.rmtree(OUT, ignore_errors=True)
        os.makedirs(OUT)
        shutil.copytree(os.path.join(data, "val"), os.path.join(OUT, "val"),
                        ignore=shutil.ignore_patterns("*.jpg"))
        shutil.copytree(os.path.join(results, "GOT-10k"), os.path.join(OUT, "results"))
        with open(os.path.join(OUT, "expected.json"), "w") as f:
            json.dump(expected, f, indent=1)
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
