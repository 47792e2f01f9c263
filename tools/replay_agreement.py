#!/usr/bin/env python3
"""Differential replay at scale (issue 13): build candidate streams from real
trajectories (sequences x seeds x frames), replay each through the published
code (tools/published_replay.py) and through ours (`samosa replay`) for the
presets samosa_a, samosa_b and samurai, compare every decision and print the
agreement table.

    python3 tools/replay_agreement.py --work /tmp/rs \
        --samosa-src /tmp/samosa-src --samurai-src /tmp/samurai-src \
        --python /work/venv/sam2ref/bin/python --pythonpath /tmp/pydeps \
        [--frames 300] [--seeds 2] [--jobs 2] [--only NAME ...] [--compare-only]
        [--pack-fixtures ZIP --fixture-streams NAME ...]

Run from the repository root after `cargo build -p samosa-cli` (the binary is
`--samosa`, default target/debug/samosa). Work directory layout:
WORK/streams/NAME.jsonl, WORK/pub/NAME.PRESET.jsonl (+ .log),
WORK/ours/NAME.PRESET.jsonl, WORK/table.txt (per stream and preset),
WORK/summary.md (per preset). Existing stream and published files are reused,
so an interrupted run resumes (delete WORK/pub to rerun the published code);
our decisions are rerun unless newer than both the published file and the
binary.

Streams: NAME = SEQ_seedN_FRAMES, Anti-UAV410 sequences prefixed `uav_`
(image size 640x512; LaSOT's is the trajectory's extent), made with
`tools/make_stream.py --no-single-mask` (the published pipeline always decodes
3 candidates on tracked frames, see tools/README.md). Seeds: the k-th sequence
of the list gets seeds 100+k, 200+k, ... (--seeds of them). A sequence whose
stream has fewer than --frames frames (make_stream starts at the first visible
frame) is reported and left out; the default list holds only sequences with
at least 1,000 frames (LaSOT) or 300 (Anti-UAV410).

Decisions compared per frame (the tolerances of the issue and of
crates/samosa-tracker/tests/published_replay.rs): chosen candidate, MP / KF
box (both absent or within 1e-4 relative as a box, max |a-b| <= 1e-4 *
max(max |b|, 1) over the four coordinates), EDRM error flag, EDRM recovery, memory frames, presence, output
box (exact). Exit status 1 when any decision differs or a run failed.

--pack-fixtures ZIP writes the named streams and their published decisions
(all three presets) into a deflated zip, `streams/NAME.jsonl` and
`published/NAME.PRESET.jsonl`, read by the published_replay test.
"""

import argparse
import concurrent.futures as cf
import json
import os
import subprocess
import sys
import zipfile

PRESETS = ["samosa_a", "samosa_b", "samurai"]
KEYS = ["chosen", "mp_box", "edrm_error", "edrm_recovered", "memories", "present", "box"]
TRAJ = "../shared/data/trajectories"

# 20 LaSOT training sequences, one from each of every third class (second
# sequence of the class with >= 300 frames, none replayed before issue 13's
# first table), and 10 Anti-UAV410 sequences (6 train, 4 val) evenly spaced in
# the sorted lists of those with >= 300 frames.
LASOT = [
    "basketball-3", "bird-4", "bottle-3", "cat-4", "coin-2", "cup-3", "drone-3",
    "flag-4", "gametarget-4", "goldfish-2", "hand-4", "hippo-3", "kite-2",
    "lion-4", "monkey-2", "person-3", "rabbit-2", "rubicCube-3", "sheep-2",
    "squirrel-2",
]
ANTIUAV = [
    "train/20190925_130434_1_9", "train/20190925_152412_1_2",
    "train/20190925_213001_1_2", "train/20190926_141816_1_8",
    "train/20190926_193515_1_2", "train/3700000000003_153109_1",
    "val/20190925_141417_1_6", "val/20190925_222534_1_7",
    "val/20190926_183400_1_1", "val/3700000000002_105837_2",
]


def streams(frames, seeds):
    """(name, gt path, make_stream extra args, dataset) for every stream."""
    out = []
    seqs = [(s, f"{TRAJ}/lasot-train/{s}.txt", [], "LaSOT") for s in LASOT]
    seqs += [("uav_" + s.split("/")[1], f"{TRAJ}/antiuav410/{s}.txt",
              ["--image-size", "640x512"], "Anti-UAV410") for s in ANTIUAV]
    # seed-major, so that a partial run covers every sequence once first
    for j in range(seeds):
        for k, (seq, gt, extra, ds) in enumerate(seqs):
            seed = 100 * (j + 1) + k
            out.append((f"{seq}_seed{seed}_{frames}", gt, extra + ["--seed", str(seed)], ds))
    return out


def run(cmd, log=None, env=None):
    with open(log, "w") if log else open(os.devnull, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    return r.returncode


def read_jsonl(path):
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def close(a, b):
    """A box's relative error, max |a - b| / max(max |b|, 1): a width near 1 px is
    the difference of coordinates in the hundreds, whose float32 rounding alone is
    1e-4 px."""
    scale = max([1.0] + [abs(v) for v in b])
    return len(a) == len(b) and all(abs(x - y) <= 1e-4 * scale for x, y in zip(a, b))


def agrees(key, ours, theirs):
    if key == "mp_box":
        if ours is None or theirs is None:
            return ours is None and theirs is None
        return close(ours, theirs)
    return ours == theirs


def compare(ours, theirs):
    """{key: [frames that differ]}; 'frame' if the files do not line up."""
    bad = {k: [] for k in KEYS}
    if len(ours) != len(theirs):
        bad["length"] = [min(len(ours), len(theirs))]
    for o, t in zip(ours, theirs):
        if o["frame"] != t["frame"]:
            bad.setdefault("frame", []).append(t["frame"])
        for k in KEYS:
            if not agrees(k, o.get(k), t.get(k)):
                bad[k].append(t["frame"])
    return bad


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", required=True)
    ap.add_argument("--samosa-src", required=True)
    ap.add_argument("--samurai-src", required=True)
    ap.add_argument("--python", default="/work/venv/sam2ref/bin/python",
                    help="a python with torch for the published code")
    ap.add_argument("--pythonpath", default=None, help="extra PYTHONPATH for it (scipy, loguru)")
    ap.add_argument("--samosa", default="target/debug/samosa")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2, help="published-code runs at once (CPU-bound)")
    ap.add_argument("--only", nargs="*", help="only these stream names")
    ap.add_argument("--compare-only", action="store_true", help="do not run the published code")
    ap.add_argument("--pack-fixtures", metavar="ZIP")
    ap.add_argument("--fixture-streams", nargs="*", default=[])
    a = ap.parse_args()

    for d in ("streams", "pub", "ours"):
        os.makedirs(os.path.join(a.work, d), exist_ok=True)
    todo = streams(a.frames, a.seeds)
    if a.only:
        todo = [t for t in todo if t[0] in a.only]
    env = dict(os.environ)
    if a.pythonpath:
        env["PYTHONPATH"] = a.pythonpath + (":" + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("OMP_NUM_THREADS", "1")

    # 1. streams
    kept = []
    for name, gt, extra, ds in todo:
        path = os.path.join(a.work, "streams", name + ".jsonl")
        if not os.path.exists(path):
            rc = run([sys.executable, "tools/make_stream.py", "--gt", gt, "--frames", str(a.frames),
                      "--no-single-mask", "--out", path] + extra)
            if rc:
                print(f"{name}: make_stream failed ({rc})", file=sys.stderr)
                continue
        n = len(read_jsonl(path)) - 1
        if n < a.frames:
            print(f"{name}: only {n} frames, left out", file=sys.stderr)
            continue
        kept.append((name, ds))

    # 2. the published code
    failed = []
    if not a.compare_only:
        jobs = []
        for name, _ in kept:
            for p in PRESETS:
                out = os.path.join(a.work, "pub", f"{name}.{p}.jsonl")
                if not os.path.exists(out):
                    jobs.append((name, p, out))

        def published(job):
            name, p, out = job
            tmp = out + ".part"
            rc = run([a.python, "tools/published_replay.py", "--samosa-src", a.samosa_src,
                      "--samurai-src", a.samurai_src, "--stream",
                      os.path.join(a.work, "streams", name + ".jsonl"), "--config", p,
                      "--decisions", tmp], log=out[:-6] + ".log", env=env)
            if rc == 0:
                os.replace(tmp, out)
            return name, p, rc

        with cf.ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
            for i, (name, p, rc) in enumerate(ex.map(published, jobs)):
                print(f"[{i + 1}/{len(jobs)}] published {name} {p}" + (f" FAILED rc={rc}" if rc else ""),
                      file=sys.stderr, flush=True)
                if rc:
                    failed.append((name, p))

    # 3. ours, and the comparison
    rows = []
    for name, ds in kept:
        for p in PRESETS:
            pub = os.path.join(a.work, "pub", f"{name}.{p}.jsonl")
            if not os.path.exists(pub):
                continue
            ours = os.path.join(a.work, "ours", f"{name}.{p}.jsonl")
            fresh = os.path.exists(ours) and os.path.getmtime(ours) > max(
                os.path.getmtime(pub), os.path.getmtime(a.samosa))
            rc = 0 if fresh else run([a.samosa, "replay", "--stream", os.path.join(a.work, "streams", name + ".jsonl"),
                      "--preset", p, "--decisions", ours])
            if rc:
                failed.append((name, p + " (ours)"))
                continue
            theirs = read_jsonl(pub)
            rows.append((name, ds, p, theirs, compare(read_jsonl(ours), theirs)))

    lines = []
    for name, _, p, theirs, bad in rows:
        lines.append(f"{name:40s} {p:9s} {len(theirs):4d} " + " ".join(
            f"{k}:{len(v)}" + (f"@{v[0]}" if v else "") for k, v in bad.items()))
    with open(os.path.join(a.work, "table.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))

    # per preset summary
    summ = ["| preset | streams (LaSOT + Anti-UAV410) | sequences | frames | MP/KF box | EDRM err | recov "
            "| absent | differing frames (" + ", ".join(KEYS) + ") |", "|---" * 9 + "|"]
    for p in PRESETS:
        rs = [r for r in rows if r[2] == p]
        if not rs:
            continue
        nl = sum(1 for r in rs if r[1] == "LaSOT")
        seqs = {r[0].rsplit("_seed", 1)[0] for r in rs}
        fr = sum(len(r[3]) for r in rs)
        cnt = lambda f: sum(1 for r in rs for d in r[3] if f(d))
        diff = [sum(len(r[4].get(k, [])) for r in rs) for k in KEYS]
        extra = sum(len(v) for r in rs for k, v in r[4].items() if k not in KEYS)
        summ.append(f"| {p} | {nl} + {len(rs) - nl} | {len(seqs)} | {fr} | {cnt(lambda d: d['mp_box'] is not None)} "
                    f"| {cnt(lambda d: d['edrm_error'])} | {cnt(lambda d: d['edrm_recovered'])} "
                    f"| {cnt(lambda d: not d['present'])} | {','.join(map(str, diff))}"
                    + (f" (+{extra} misaligned)" if extra else "") + " |")
    if failed:
        summ.append("")
        summ.append("failed runs: " + ", ".join(f"{n} {p}" for n, p in failed))
    with open(os.path.join(a.work, "summary.md"), "w") as f:
        f.write("\n".join(summ) + "\n")
    print("\n".join(summ))

    if a.pack_fixtures:
        with zipfile.ZipFile(a.pack_fixtures, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
            for name in a.fixture_streams:
                z.write(os.path.join(a.work, "streams", name + ".jsonl"), f"streams/{name}.jsonl")
                for p in PRESETS:
                    z.write(os.path.join(a.work, "pub", f"{name}.{p}.jsonl"), f"published/{name}.{p}.jsonl")
        print(f"{len(a.fixture_streams)} streams -> {a.pack_fixtures} ({os.path.getsize(a.pack_fixtures)} bytes)",
              file=sys.stderr)

    differs = any(v for r in rows for v in r[4].values())
    return 1 if differs or failed else 0


if __name__ == "__main__":
    sys.exit(main())
