#!/usr/bin/env bash
# The CUDA check of issue 15, on a GPU machine (NVIDIA driver, CUDA 13, PyTorch
# with CUDA; no Rust, no network), from the repository root, with .gpu/ carried
# (tools/gpu_pack.sh made it here):
#
#   bash tools/gpu_check.sh [OUT_DIR]      (default: $OUT, else /tmp/gpu_check)
#
# 1. parity: `samosa track --device cuda` (sam2.1, seeded tiny weights, f32, hole
#    filling off) on Crossing's first 12 frames, `--logits-out`, compared with the
#    reference's outputs in tests/fixtures/video_tiny_crossing12.safetensors by
#    tools/gpu_parity.py (mask logits' rel max err <= 1e-3 per frame, same choices,
#    ...); the same in bf16, reported against that f32 reference without a verdict;
# 2. end to end: `samosa track --device cuda` on a 200-frame clip (Crossing looped),
#    f32 and bf16: frames/s from the first frame read to the last file written;
# 3. track step and modules: `samosa bench --device cuda` (40 steps after 16, the
#    bank full) in f32 and bf16;
# 4. the reference on the same GPU: tools/bench_reference_track.py 200 --device cuda
#    (eager; f32 and bf16 autocast): per-frame step at a full bank, per module, and
#    propagate_in_video's frames/s on the same 200 frames.
# GPU_CHECK_CPU=1 also runs the parity on the CPU with the same binary (a check of
# the harness). Every step has a time limit; one that fails is reported and the
# others still run. For a dry run of the harness on a machine without a GPU (with a
# CPU build packed by gpu_pack.sh): GPU_CHECK_DEVICE=cpu GPU_CHECK_CLIP=24
# GPU_CHECK_STEPS=2 (the defaults: cuda, 200 frames, 40 timed steps).
#
# Writes to OUT_DIR (4 files): summary.md (the tables), parity.json (per-frame
# figures, f32), bench.txt (the raw outputs of 2-4), log.txt (everything).
# Exit status: 0 when the f32 parity passed, 1 otherwise.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$REPO"
OUT_DIR="${1:-${OUT:-/tmp/gpu_check}}"
mkdir -p "$OUT_DIR"
LOG="$OUT_DIR/log.txt"
BENCH="$OUT_DIR/bench.txt"
: >"$LOG"
: >"$BENCH"
WORK="${TMPDIR:-/tmp}/samosa-gpu-check"
rm -rf "$WORK"
mkdir -p "$WORK"
PY="${PYTHON:-python3}"
export PYTHONUNBUFFERED=1
DEV="${GPU_CHECK_DEVICE:-cuda}"
CLIP="${GPU_CHECK_CLIP:-200}"
STEPS="${GPU_CHECK_STEPS:-40}"
FIXTURE=tests/fixtures/video_tiny_crossing12.safetensors
BOX=205,151,17,50

say() { echo "== $*" | tee -a "$LOG"; }
# run LIMIT_S NAME CMD...: runs CMD with its output in the log, within LIMIT_S
run() {
  local limit="$1" name="$2"
  shift 2
  say "$name: $*"
  local t0 rc
  t0=$(date +%s%N)
  timeout "$limit" "$@" >>"$LOG" 2>&1
  rc=$?
  echo "   ($name: exit $rc after $((($(date +%s%N) - t0) / 1000000)) ms)" | tee -a "$LOG"
  return $rc
}

[[ -f .gpu/samosa.xz && -d .gpu/frames && -f .gpu/pylib.tar.gz ]] || {
  echo "gpu_check.sh: .gpu/ is missing or incomplete: run tools/gpu_pack.sh here and carry .gpu" | tee -a "$LOG" >&2
  exit 2
}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>&1 | tee -a "$LOG"

# the binary and the CUDA 13 libraries it links (PyTorch's wheels, or the toolkit's)
"$PY" -c "import lzma, shutil; shutil.copyfileobj(lzma.open('.gpu/samosa.xz'), open('$WORK/samosa', 'wb'))"
chmod +x "$WORK/samosa"
SAMOSA="$WORK/samosa"
LIBDIRS=$("$PY" - <<'EOF'
import glob, os, sys
cands = []
try:
    import nvidia
    for p in nvidia.__path__:
        cands += sorted(glob.glob(os.path.join(p, "*", "lib")))
except Exception:
    pass
try:
    import torch
    cands.append(os.path.join(os.path.dirname(torch.__file__), "lib"))
except Exception:
    pass
cands += ["/usr/local/cuda/lib64", "/usr/local/cuda/targets/x86_64-linux/lib"]
dirs = []
for lib in ["libcudart.so.13", "libcublas.so.13", "libcublasLt.so.13", "libcurand.so.10"]:
    hit = next((c for c in cands if os.path.exists(os.path.join(c, lib))), None)
    if hit is None:
        print(f"gpu_check.sh: {lib} not found in {cands}", file=sys.stderr)
    elif hit not in dirs:
        dirs.append(hit)
print(":".join(dirs))
EOF
)
export LD_LIBRARY_PATH="$LIBDIRS${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
say "LD_LIBRARY_PATH=$LD_LIBRARY_PATH"
ldd "$SAMOSA" | grep -E "not found|libcuda|cublas|curand|nvrtc|cudart" | tee -a "$LOG"

# the reference's Python packages (PyTorch, numpy and safetensors are there)
mkdir -p "$WORK/pylib"
tar xzf .gpu/pylib.tar.gz -C "$WORK/pylib"
export PYTHONPATH="$WORK/pylib:$REPO/tools${PYTHONPATH:+:$PYTHONPATH}"

# the frames: the fixture's 12, and a $CLIP-frame clip (Crossing's 120, looped)
mkdir -p "$WORK/f12" "$WORK/clip"
n_frames=$(ls .gpu/frames/*.jpg | wc -l)
for i in $(seq 1 12); do ln -s "$REPO/.gpu/frames/$(printf %04d "$i").jpg" "$WORK/f12/$(printf %04d "$i").jpg"; done
for i in $(seq 0 $((CLIP - 1))); do
  ln -s "$REPO/.gpu/frames/$(printf %04d $((i % n_frames + 1))).jpg" "$WORK/clip/$(printf %05d "$i").jpg"
done

common=(--checkpoint seeded:tiny --method sam2.1 --no-fill-holes --init-box "$BOX")
# track DEVICE PRECISION FRAMES NAME [logits]: the `samosa track` command line, in TRACK
track() {
  local dir="$WORK/$4"
  mkdir -p "$dir"
  TRACK=("$SAMOSA" track --device "$1" --precision "$2" "${common[@]}" --frames "$3"
    --out "$dir/boxes.txt" --decisions "$dir/decisions.jsonl")
  [[ -n "${5:-}" ]] && TRACK+=(--logits-out "$dir/logits")
  return 0
}

# 1. parity
parity_rc=1
track "$DEV" f32 "$WORK/f12" dev_f32 logits
run 240 "track 12 frames, $DEV f32" "${TRACK[@]}" &&
  run 60 "parity $DEV f32" "$PY" tools/gpu_parity.py "$FIXTURE" "$WORK/dev_f32/logits" \
    "$WORK/dev_f32/decisions.jsonl" --json "$OUT_DIR/parity.json" && parity_rc=0
grep -E "^\|" "$LOG" | tail -14 >"$WORK/parity_f32.md"
grep -E "^parity:" "$LOG" | tail -1 >>"$WORK/parity_f32.md"
track "$DEV" bf16 "$WORK/f12" dev_bf16 logits
run 240 "track 12 frames, $DEV bf16" "${TRACK[@]}" &&
  run 60 "parity $DEV bf16 (reported, no verdict)" "$PY" tools/gpu_parity.py "$FIXTURE" \
    "$WORK/dev_bf16/logits" "$WORK/dev_bf16/decisions.jsonl" --report-only
grep -E "^parity:" "$LOG" | tail -1 | sed 's/^parity:/parity (bf16 vs the f32 reference):/' >"$WORK/parity_bf16.md"
if [[ "${GPU_CHECK_CPU:-0}" == 1 ]]; then
  track cpu f32 "$WORK/f12" cpu_f32 logits
  run 400 "track 12 frames, cpu f32" "${TRACK[@]}" &&
    run 60 "parity cpu f32" "$PY" tools/gpu_parity.py "$FIXTURE" "$WORK/cpu_f32/logits" "$WORK/cpu_f32/decisions.jsonl"
fi

# 2. end to end, 3. track step and modules (ours)
for p in f32 bf16; do
  track "$DEV" "$p" "$WORK/clip" "e2e_$p"
  run 300 "samosa track $CLIP frames, $DEV $p" "${TRACK[@]}"
  grep -E "frames tracked" "$LOG" | tail -1 | sed "s/^/ours $p e2e: /" >>"$BENCH"
  {
    echo "### samosa bench, $DEV, $p"
    timeout 300 "$SAMOSA" bench --device "$DEV" --precision "$p" "${common[@]}" --frames "$WORK/clip" \
      --steps "$STEPS" --warmup 16 --module-repeats 5 2>>"$LOG"
    echo
  } >>"$BENCH"
done

# 4. the reference on the same GPU
for p in f32 bf16; do
  flag=()
  [[ "$p" == bf16 ]] && flag=(--bf16)
  {
    echo "### reference SAM2VideoPredictor, $DEV, $p"
    timeout 300 "$PY" tools/bench_reference_track.py "$CLIP" --device "$DEV" --frames-dir "$WORK/clip" "${flag[@]}" \
      2>>"$LOG" | grep -v "^frame "
    echo
  } >>"$BENCH"
done
cat "$BENCH" >>"$LOG"

# the summary
"$PY" tools/gpu_summary.py "$BENCH" "$WORK/parity_f32.md" "$WORK/parity_bf16.md" "$DEV" "$CLIP" >"$OUT_DIR/summary.md"
cat "$OUT_DIR/summary.md"
exit $parity_rc
