"""How EDRM's sigma_ar and sigma_a were chosen (the paper does not give them).

On ground-truth trajectories (real motion, no tracker error) compute, per
frame, the similarity of the box's aspect ratio and area to the mean of the
previous T=5 boxes, as EDRM's detection does, and print low quantiles. A
detection threshold should almost never fire on true motion: we take a value
near the 0.1% quantile, rounded down.

    python3 tools/edrm_sigma_from_gt.py ../shared/data/trajectories/lasot-train ../shared/data/trajectories/antiuav410/train
"""
import glob, os, sys

def boxes(path):
    out = []
    for line in open(path):
        v = [float(x) for x in line.replace(",", " ").replace("\t", " ").split()]
        if len(v) == 4:
            out.append(v)
    return out

def sim(a, b):
    lo, hi = min(a, b), max(a, b)
    return lo / hi if hi > 0 else (1.0 if lo == hi else 0.0)

def main():
    s_ar, s_a = [], []
    for root in sys.argv[1:]:
        for p in sorted(glob.glob(os.path.join(root, "**", "*.txt"), recursive=True)):
            if "absent" in p or "LICENSE" in p:
                continue
            bs = boxes(p)
            for t in range(5, len(bs)):
                w, h = bs[t][2], bs[t][3]
                prev = [b for b in bs[t - 5:t] if b[2] > 0 and b[3] > 0]
                if w <= 0 or h <= 0 or len(prev) < 5:
                    continue
                mw = sum(b[2] for b in prev) / 5
                mh = sum(b[3] for b in prev) / 5
                s_ar.append(sim(w / h, mw / mh))
                s_a.append(sim(w * h, mw * mh))
    for name, v in (("S_ar", s_ar), ("S_a", s_a)):
        v.sort()
        q = lambda f: v[int(f * (len(v) - 1))]
        print(f"{name}: {len(v)} frames; quantiles 0.01%={q(1e-4):.3f} 0.1%={q(1e-3):.3f} 1%={q(1e-2):.3f} 5%={q(5e-2):.3f}")

main()
