#!/usr/bin/env bash
# Build a release `samosa` with CUDA on a machine that has no CUDA toolkit (and
# needs no GPU): CUDA's compiler, headers and libraries come from NVIDIA's
# wheels on PyPI, laid out as a CUDA root outside the repository.
#
#   tools/build_cuda.sh                  # toolkit (once) + cargo build --release --features cuda -p samosa-cli
#   tools/build_cuda.sh --toolkit-only   # only lay out the CUDA root
#   eval "$(tools/build_cuda.sh --print-env)"   # that CUDA root's variables, for cargo check/clippy/test
#   tools/build_cuda.sh -- --bin samosa  # arguments after `--` go to cargo build
#
# Environment:
#   SAMOSA_CUDA_PREFIX  where the toolkit goes (default $HOME/.cache/samosa-cuda)
#   CUDA_COMPUTE_CAP    the GPU architecture candle's kernels are compiled for
#                       (default 90: H100/H200, PTX for sm_90a; 80 gives compute_80
#                       PTX that the driver JIT-compiles for any GPU from sm_80 on)
#   PYTHON              the Python whose pip downloads the wheels (default python3)
#
# Users with their own CUDA toolkit need none of this:
#   cargo build --release --features cuda -p samosa-cli
#
# Why these pins: CUDA 13.0 is what the driver of our GPU machines (580.x) and
# their PyTorch (cu130) carry; PTX made by a newer nvcc would not load on that
# driver, and cudarc 0.19 (candle 0.11's) knows CUDA up to 13.4. Linked
# dynamically (candle asks cudarc for `dynamic-linking`), the binary needs
# libcudart.so.13, libcublas(Lt).so.13, libcurand.so.10 and the driver's
# libcuda.so.1 at run time (nvrtc is linked as needed: not at all); only a
# link-time stub of libcuda is made here.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX="${SAMOSA_CUDA_PREFIX:-$HOME/.cache/samosa-cuda}"
PYTHON="${PYTHON:-python3}"
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"

CUDA_VERSION=13.0
CUDARC_VERSION=13000  # cudarc's spelling of it
WHEELS=(
  nvidia-cuda-nvcc==13.0.88
  nvidia-cuda-crt==13.0.88
  nvidia-nvvm==13.0.88
  nvidia-cuda-cccl==13.0.85
  nvidia-cuda-runtime==13.0.96
  nvidia-cuda-nvrtc==13.0.88
  nvidia-cublas==13.0.2.14
  nvidia-curand==10.4.0.35
)

SITE="$PREFIX/site"
ROOT="$PREFIX/root"

print_env() {
  cat <<EOF
export CUDA_ROOT="$ROOT"
export CUDA_PATH="$ROOT"
export CUDA_HOME="$ROOT"
export NVCC="$ROOT/bin/nvcc"
export CUDARC_CUDA_VERSION="$CUDARC_VERSION"
export CUDA_COMPUTE_CAP="$CUDA_COMPUTE_CAP"
export PATH="$ROOT/bin:\$PATH"
EOF
}

# The wheels, installed once into $SITE (a stamp records the pinned set).
install_wheels() {
  local stamp="$SITE/.samosa-wheels"
  local want="${WHEELS[*]}"
  if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
    return
  fi
  "$PYTHON" -m pip --version >/dev/null 2>&1 || {
    echo "build_cuda.sh: '$PYTHON -m pip' is needed to fetch CUDA's wheels" >&2
    exit 1
  }
  echo "build_cuda.sh: installing CUDA $CUDA_VERSION wheels into $SITE" >&2
  rm -rf "$SITE.new"
  "$PYTHON" -m pip install --quiet --disable-pip-version-check --no-deps --no-compile \
    --target "$SITE.new" "${WHEELS[@]}"
  rm -rf "$SITE"
  mv "$SITE.new" "$SITE"
  echo "$want" >"$stamp"
}

# A CUDA root as nvcc, cudaforge (candle-kernels) and cudarc look for it:
# bin/ include/ nvvm/ from the wheels, lib64/ with the unversioned names the
# linker wants, lib64/stubs/libcuda.so for the driver API.
layout_root() {
  local cu="$SITE/nvidia/cu13"
  [[ -x "$cu/bin/nvcc" ]] || { echo "build_cuda.sh: no nvcc in $cu/bin" >&2; exit 1; }
  mkdir -p "$ROOT/lib64/stubs"
  local d
  for d in bin include nvvm; do
    ln -sfn "$cu/$d" "$ROOT/$d"
  done
  local lib base
  for lib in "$cu"/lib/lib*.so.*; do
    base="$(basename "$lib")"
    ln -sfn "$lib" "$ROOT/lib64/$base"
    # libcublas.so.13 -> libcublas.so; libnvrtc-builtins.so.13.0 -> libnvrtc-builtins.so
    ln -sfn "$base" "$ROOT/lib64/${base%%.so.*}.so"
  done
  for lib in "$cu"/lib/lib*.a; do
    ln -sfn "$lib" "$ROOT/lib64/$(basename "$lib")"
  done

  # libcuda comes with the driver, not the toolkit's wheels: make the link-time
  # stub that the toolkit ships in lib64/stubs, one symbol per driver API
  # function that cuda.h declares, each returning CUDA_ERROR_STUB_LIBRARY (34).
  local stub="$ROOT/lib64/stubs/libcuda.so"
  if [[ ! -f "$stub" || "$ROOT/include/cuda.h" -nt "$stub" ]]; then
    local tmp
    tmp="$(mktemp -d)"
    ${CC:-cc} -E -P -I"$ROOT/include" -x c "$ROOT/include/cuda.h" \
      | grep -oE '\bcu[A-Z][A-Za-z0-9_]*[[:space:]]*\(' | tr -d '( \t' | sort -u \
      | awk '{ printf "int %s(void) { return 34; }\n", $1 }' >"$tmp/cuda_stub.c"
    [[ -s "$tmp/cuda_stub.c" ]] || { echo "build_cuda.sh: no driver API found in cuda.h" >&2; exit 1; }
    ${CC:-cc} -shared -fPIC -O1 -Wl,-soname,libcuda.so.1 -o "$stub" "$tmp/cuda_stub.c"
    ln -sfn libcuda.so "$ROOT/lib64/stubs/libcuda.so.1"
    rm -rf "$tmp"
  fi
  "$ROOT/bin/nvcc" --version | grep -q "release $CUDA_VERSION" || {
    echo "build_cuda.sh: $ROOT/bin/nvcc is not CUDA $CUDA_VERSION" >&2
    exit 1
  }
}

mode=build
cargo_args=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --toolkit-only) mode=toolkit ;;
    --print-env) mode=env ;;
    --) shift; cargo_args=("$@"); break ;;
    -h|--help) sed -n '2,27p' "$0"; exit 0 ;;
    *) echo "build_cuda.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done

if [[ "$mode" == env ]]; then
  print_env
  exit 0
fi

install_wheels
layout_root
eval "$(print_env)"
if [[ "$mode" == toolkit ]]; then
  echo "build_cuda.sh: CUDA root ready at $ROOT" >&2
  exit 0
fi

cd "$REPO"
echo "build_cuda.sh: cargo build --release --features cuda -p samosa-cli (sm_$CUDA_COMPUTE_CAP)" >&2
cargo build --release --features cuda -p samosa-cli "${cargo_args[@]}"

bin="${CARGO_TARGET_DIR:-$REPO/target}/release/samosa"
echo "build_cuda.sh: built $bin" >&2
# It runs here on the stub (no GPU): the libraries resolve and --help works.
LD_LIBRARY_PATH="$ROOT/lib64:$ROOT/lib64/stubs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ldd "$bin" \
  | grep -E 'cuda|cublas|curand|nvrtc|not found' >&2 || true
LD_LIBRARY_PATH="$ROOT/lib64:$ROOT/lib64/stubs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" "$bin" --help >/dev/null
echo "build_cuda.sh: at run time put the driver's libcuda.so.1 and $ROOT/lib64 (or any CUDA 13 libraries) on LD_LIBRARY_PATH" >&2
