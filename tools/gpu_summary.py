"""The summary of tools/gpu_check.sh: the f32 parity table and verdicts, then per
precision the per-module table (ours vs the reference on the same device) and the
end-to-end frames/s, from the raw outputs gpu_check.sh collected.

    python3 tools/gpu_summary.py BENCH_TXT PARITY_F32_MD PARITY_BF16_MD DEVICE CLIP_FRAMES
"""
import re, sys
bench = open(sys.argv[1]).read()
dev, clip = sys.argv[4], sys.argv[5]
print(f"## parity ({dev}, f32; tools/gpu_parity.py)\n")
print(open(sys.argv[2]).read())
print(open(sys.argv[3]).read())
sections = dict((m.group(1), m.group(2)) for m in re.finditer(r"### (.+?)\n(.*?)(?=\n### |\Z)", bench, re.S))
def ours(p):
    s = sections.get(f"samosa bench, {dev}, {p}", "")
    mods = {m.group(1): float(m.group(2)) for m in re.finditer(r"^\| (image encoder|memory attention|mask decoder|memory encoder) \| ([\d.]+) \|", s, re.M)}
    step = re.search(r"^\| whole step \| ([\d.]+) \|", s, re.M)
    return mods, float(step.group(1)) if step else None
def ref(p):
    s = sections.get(f"reference SAM2VideoPredictor, {dev}, {p}", "")
    mods = {m.group(1): 1e3 * float(m.group(2)) for m in re.finditer(r"^(image encoder|memory attention|mask decoder|memory encoder): median of the last 3 calls ([\d.]+) s", s, re.M)}
    step = re.search(r"track step at a full bank: median ([\d.]+) s", s)
    fps = re.search(r"propagate_in_video end to end: .*?([\d.]+) frames/s", s)
    return mods, 1e3 * float(step.group(1)) if step else None, float(fps.group(1)) if fps else None
def e2e(p):
    m = re.search(rf"ours {p} e2e: .*?([\d.]+) frames/s", bench)
    return float(m.group(1)) if m else None
fmt = lambda v, f="{:.1f}": "n/a" if v is None else f.format(v)
for p in ["f32", "bf16"]:
    (om, ostep), (rm, rstep, rfps), ofps = ours(p), ref(p), e2e(p)
    print(f"## {p} (reference: {'bf16 autocast' if p == 'bf16' else 'f32'}, eager)\n")
    print("| module | ours ms | reference ms | ours / reference |\n|---|---:|---:|---:|")
    for name in ["image encoder", "memory attention", "mask decoder", "memory encoder"]:
        o, r = om.get(name), rm.get(name)
        print(f"| {name} | {fmt(o)} | {fmt(r)} | {fmt(o / r if o and r else None, '{:.2f}')} |")
    print(f"| track step at a full bank | {fmt(ostep)} | {fmt(rstep)} | {fmt(ostep / rstep if ostep and rstep else None, '{:.2f}')} (target <= 1) |")
    print(f"\nend to end, {clip} frames: ours {fmt(ofps, '{:.2f}')} frames/s (decode + model + outputs), reference "
          f"propagate_in_video {fmt(rfps, '{:.2f}')} frames/s, ratio {fmt(ofps / rfps if ofps and rfps else None, '{:.2f}')} (target >= 0.8)\n")
