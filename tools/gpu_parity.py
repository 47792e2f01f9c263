"""Compares a `samosa track --logits-out DIR --decisions FILE` run of the sam2.1
tracker (seeded tiny weights, 12 Crossing frames, hole filling off) with the
reference SAM2VideoPredictor's outputs in tests/fixtures/video_tiny_crossing12.safetensors
(tools/fixtures_video.py), with the checks and tolerances of
crates/samosa-tracker/tests/video_parity.rs:

  per frame: the chosen mask logits (`low_res`) within 1e-3 relative max error
  (compact samples; also the absmax and mean, as sam2_testkit's Parity::worst),
  the stored bf16 memories (`maskmem`) within one bf16 step (2^-8), the object
  pointer within 1e-3, the candidate IoUs within 1e-3 (relative, floor 1e-2), the
  same chosen candidate and presence decision, the object score within 1e-3, and the
  mask's box IoU >= 0.99.

    python3 tools/gpu_parity.py FIXTURE LOGITS_DIR DECISIONS.jsonl [--tol 1e-3] [--json OUT.json] [--report-only]

With the seeded weights the object score logits lie within 1e-5..6e-3 of 0 (frame 3:
+1.6e-5), so the presence check is as tight as the fixture makes it: the table shows
both scores, a flipped presence with scores within tolerance is a sign of that margin.

Prints one table row per frame and a verdict line `parity: PASS|FAIL (...)`; exits 1
on a failed check unless --report-only (used for bf16 runs, whose errors are reported
against the f32 reference but not held to the f32 tolerance). Needs numpy and
safetensors only.
"""
import json
import os
import sys

import numpy as np
from safetensors.numpy import load_file

BF16_STEP = 1.0 / 256.0


def option(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def compact(fx, name, ours):
    """sam2_testkit::Fixture::parity: (rel max err, rel absmax err, rel mean err)."""
    shape = tuple(int(d) for d in fx[f"{name}.shape"])
    if tuple(ours.shape) != shape:
        raise SystemExit(f"{name}: shape {ours.shape}, reference {shape}")
    flat = ours.astype(np.float64).ravel()
    idx = fx[f"{name}.idx"].astype(np.int64)
    ref = fx[f"{name}.val"].astype(np.float64)
    absmax = max(float(fx[f"{name}.absmax"].ravel()[0]), 1e-30)
    mean = float(fx[f"{name}.mean"].ravel()[0])
    return (
        float(np.abs(ref - flat[idx]).max()) / absmax,
        abs(float(np.abs(flat).max()) - absmax) / absmax,
        abs(float(flat.mean()) - mean) / absmax,
    )


def box_iou(a, b):
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    if aw * ah == 0 and bw * bh == 0:
        return 1.0
    iw = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return inter / union if union > 0 else 0.0


def main():
    pos = [a for i, a in enumerate(sys.argv[1:], 1) if not a.startswith("--") and sys.argv[i - 1] not in ("--tol", "--json")]
    if len(pos) != 3:
        raise SystemExit(__doc__)
    fixture, logits_dir, decisions_path = pos
    tol = float(option("--tol", 1e-3))
    report_only = "--report-only" in sys.argv
    fx = load_file(fixture)
    decisions = [json.loads(line) for line in open(decisions_path) if line.strip()]
    frames = sorted(int(k.split(".")[0][1:]) for k in fx if k.endswith(".chosen"))
    failures = []
    rows = []
    print("| frame | mask logits rel err | memory rel err | pointer rel err | chosen (ref) | object score (ref) | box IoU |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for t in frames:
        path = os.path.join(logits_dir, f"{t:05d}.safetensors")
        if not os.path.exists(path) or t >= len(decisions):
            failures.append(f"frame {t}: no output")
            continue
        ours = load_file(path)
        d = decisions[t]
        mask = max(compact(fx, f"f{t}.low_res", ours["low_res"]))
        mem = max(compact(fx, f"f{t}.maskmem", ours["maskmem"]))
        ref_ptr = fx[f"f{t}.obj_ptr"].astype(np.float64)
        ptr = float(np.abs(ours["obj_ptr"].astype(np.float64).reshape(ref_ptr.shape) - ref_ptr).max()) / max(
            float(np.abs(ref_ptr).max()), 1e-6)
        ref_iou = fx[f"f{t}.iou"].ravel()
        our_iou = np.asarray(d["candidate_iou"], dtype=np.float64)
        ref_chosen = int(fx[f"f{t}.chosen"].ravel()[0])
        ref_obj = float(fx[f"f{t}.obj"].ravel()[0])
        obj = float(d["object_score_logit"])
        ours_box = d["box"] or [0.0, 0.0, 0.0, 0.0]
        iou = box_iou(ours_box, [float(v) for v in fx[f"f{t}.box"]])
        checks = {
            "mask logits": mask <= tol,
            "memory": mem <= BF16_STEP,
            "pointer": ptr <= tol,
            "candidate count": len(our_iou) == len(ref_iou),
            "candidate IoUs": len(our_iou) == len(ref_iou)
            and bool(np.all(np.abs(our_iou - ref_iou) <= 1e-3 * np.maximum(np.abs(ref_iou), 1e-2))),
            "chosen": len(our_iou) <= 1 or int(d["chosen"]) == ref_chosen,
            "presence": bool(d["present"]) == (ref_obj > 0.0),
            "object score": abs(obj - ref_obj) <= 1e-3 * max(abs(ref_obj), 1.0),
            "box": iou >= 0.99,
        }
        failures += [f"frame {t}: {name}" for name, ok in checks.items() if not ok]
        rows.append({"frame": t, "mask_rel_err": mask, "memory_rel_err": mem, "pointer_rel_err": ptr,
                     "chosen": int(d["chosen"]), "ref_chosen": ref_chosen, "object_score": obj,
                     "ref_object_score": ref_obj, "box_iou": iou, "failed": [n for n, ok in checks.items() if not ok]})
        print(f"| {t} | {mask:.2e} | {mem:.2e} | {ptr:.2e} | {d['chosen']} ({ref_chosen}) | {obj:+.3e} ({ref_obj:+.3e}) | {iou:.4f} |")
    worst = max((r["mask_rel_err"] for r in rows), default=float("nan"))
    verdict = "PASS" if not failures else "FAIL"
    print(f"parity: {verdict} ({len(rows)} frames, worst mask logits rel err {worst:.2e}, tolerance {tol:g}"
          + (f"; {len(failures)} failed checks: {', '.join(failures[:8])}" if failures else "") + ")")
    if "--json" in sys.argv:
        with open(option("--json", None), "w") as f:
            json.dump({"verdict": verdict, "tolerance": tol, "worst_mask_rel_err": worst, "frames": rows,
                       "failures": failures}, f, indent=1)
    if failures and not report_only:
        sys.exit(1)


if __name__ == "__main__":
    main()
