//! Native bf16 products and attention: bf16 operands, f32 accumulation, the numerics
//! of [`Precision::Bf16`](crate::Precision) (every product of two bf16 values is exact
//! in f32; only the order of the f32 sums differs from the emulated path).
//!
//! One block operation does all the work ([`Bf16Kernel::block`]): a `32 × 32` f32
//! block of `C` gets `Σ A_c · B_c` over chunks of 32 along `k`, `A` read from a
//! row-major bf16 matrix (32 rows), `B` from two VNNI panels
//! (`[panel of 16 columns][k / 2][16][2]`, 1 KB per chunk). Every operand is padded
//! with zeros to whole blocks, so the kernels never see a partial block.
//!
//! - **AMX** (`tdpbf16ps`): `C` in four accumulator tiles (`tmm0..3`, `16 × 16` each),
//!   `A` in two tiles of 16 rows × 32 bf16 (`tmm4, 5`), `B` in two tiles of 16 pairs ×
//!   16 columns (`tmm6, 7`). The instructions are written with `asm!` (AMX intrinsics
//!   are not stable Rust); the tile state is configured at the start of each task and
//!   released at its end, and nothing between those touches a tile.
//! - **AVX512-BF16** (`vdpbf16ps`, where AMX is missing): eight rows at a time, each
//!   row's pair of `A` values broadcast against one 64-byte row of each panel.

use super::cpu::{cpu_level, CpuLevel};
use super::flash::RowsOut;
use super::gemm::{Epilogue, Strides};
use super::softmax::exp_nonpositive;
use super::{AttentionDims, AttentionLayout, SendPtr};
use rayon::prelude::*;
use std::arch::asm;

/// Rows and columns of the block kernel's `C`; rows of the padded operands.
const BLOCK: usize = 32;
/// bf16 values per tile row (64 bytes): the chunk of `k` one tile instruction takes.
const CHUNK: usize = 32;
/// Queries per attention task: the keys and values stream from memory once per
/// block of this many queries.
const QUERY_BLOCK: usize = 256;
/// Keys per pass of the online softmax: the block's scores (`256 × 128` f32) and
/// weights stay in L2 with the accumulator.
const KEY_BLOCK: usize = 128;

#[repr(C, align(64))]
struct TileConfig([u8; 64]);

/// Palette 1, all eight tiles 16 rows × 64 bytes.
static CONFIG: TileConfig = {
    let mut c = [0u8; 64];
    c[0] = 1;
    let mut t = 0;
    while t < 8 {
        c[16 + 2 * t] = 64;
        c[48 + t] = 16;
        t += 1;
    }
    TileConfig(c)
};

/// The tiles configured on this thread while alive, released when dropped.
struct Tiles;

impl Tiles {
    /// # Safety
    /// The CPU must have AMX with tile data permitted to this process
    /// ([`super::cpu::CpuLevel::Amx`]).
    unsafe fn configure() -> Self {
        // SAFETY: `CONFIG` is a valid 64-byte tile configuration (caller: AMX present).
        unsafe { asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly)) };
        Tiles
    }
}

impl Drop for Tiles {
    fn drop(&mut self) {
        // SAFETY: only created by `configure`, so AMX is present.
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
    }
}

/// Which instructions run the bf16 blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Bf16Kernel {
    /// AMX tiles.
    Amx,
    /// AVX-512 BF16 dot products.
    Avx512Bf16,
}

impl Bf16Kernel {
    /// The kernel [`cpu_level`] allows, if any (bf16 is emulated without one).
    pub(crate) fn detect() -> Option<Self> {
        match cpu_level() {
            CpuLevel::Amx => Some(Bf16Kernel::Amx),
            CpuLevel::Avx512Bf16 => Some(Bf16Kernel::Avx512Bf16),
            _ => None,
        }
    }

    /// Every kernel this CPU can run (for tests of the fallback).
    #[cfg(test)]
    pub(crate) fn supported() -> Vec<Self> {
        match Self::detect() {
            Some(Bf16Kernel::Amx) => vec![Bf16Kernel::Amx, Bf16Kernel::Avx512Bf16],
            Some(Bf16Kernel::Avx512Bf16) => vec![Bf16Kernel::Avx512Bf16],
            None => vec![],
        }
    }

    /// Prepares this thread for a run of blocks (configures the tiles on AMX); the
    /// blocks may run while the returned guard lives.
    ///
    /// # Safety
    /// The CPU must support the kernel (as [`Bf16Kernel::detect`] guarantees).
    unsafe fn begin(self) -> Option<Tiles> {
        match self {
            // SAFETY: AMX present (caller).
            Bf16Kernel::Amx => Some(unsafe { Tiles::configure() }),
            Bf16Kernel::Avx512Bf16 => None,
        }
    }

    /// `C [32 × 32] = (C if accumulate, else 0) + Σ_{c < chunks} A_c · B_c`, with `C`
    /// at `c` (stride `ldc` floats), `A` 32 bf16 rows at `a` (stride `lda`), chunk `c`
    /// at column `32c`, `B` two VNNI panels at `b` and `b + b_panel`, chunk `c` at
    /// element `512c` of each.
    ///
    /// # Safety
    /// Inside [`Bf16Kernel::begin`]'s guard; `chunks ≥ 1`; the operands hold the block
    /// and the chunks.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    unsafe fn block(
        self,
        c: *mut f32,
        ldc: usize,
        accumulate: bool,
        a: *const u16,
        lda: usize,
        b: *const u16,
        b_panel: usize,
        chunks: usize,
    ) {
        // SAFETY: forwarded from the caller.
        unsafe {
            match self {
                Bf16Kernel::Amx => {
                    if accumulate {
                        load_block(c, ldc);
                    } else {
                        zero_block();
                    }
                    dot_block(a, lda, b, b_panel, chunks);
                    store_block(c, ldc);
                }
                Bf16Kernel::Avx512Bf16 => {
                    dpbf16_block(c, ldc, accumulate, a, lda, b, b_panel, chunks)
                }
            }
        }
    }
}

/// [`Bf16Kernel::block`] on AVX512-BF16.
///
/// # Safety
/// As [`Bf16Kernel::block`]; the CPU must have AVX512-BF16.
#[target_feature(enable = "avx512f,avx512bf16")]
#[allow(clippy::too_many_arguments)]
unsafe fn dpbf16_block(
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
    a: *const u16,
    lda: usize,
    b: *const u16,
    b_panel: usize,
    chunks: usize,
) {
    use std::arch::x86_64::*;
    const ROWS: usize = 8;
    let pairs = chunks * 16;
    // SAFETY (whole body): the caller guarantees the extents of `a`, `b`, `c`.
    unsafe {
        for r0 in (0..BLOCK).step_by(ROWS) {
            let mut acc = [[_mm512_setzero_ps(); 2]; ROWS];
            if accumulate {
                for (r, acc) in acc.iter_mut().enumerate() {
                    let row = c.add((r0 + r) * ldc);
                    acc[0] = _mm512_loadu_ps(row);
                    acc[1] = _mm512_loadu_ps(row.add(16));
                }
            }
            let mut rows = [a as *const u32; ROWS];
            for (r, p) in rows.iter_mut().enumerate() {
                *p = a.add((r0 + r) * lda) as *const u32;
            }
            let (mut b0, mut b1) = (b, b.add(b_panel));
            for p in 0..pairs {
                let x0: __m512bh = std::mem::transmute(_mm512_loadu_si512(b0 as *const _));
                let x1: __m512bh = std::mem::transmute(_mm512_loadu_si512(b1 as *const _));
                for (acc, row) in acc.iter_mut().zip(&rows) {
                    let pair = row.add(p).read_unaligned() as i32;
                    let x: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                    acc[0] = _mm512_dpbf16_ps(acc[0], x, x0);
                    acc[1] = _mm512_dpbf16_ps(acc[1], x, x1);
                }
                b0 = b0.add(32);
                b1 = b1.add(32);
            }
            for (r, acc) in acc.iter().enumerate() {
                let row = c.add((r0 + r) * ldc);
                _mm512_storeu_ps(row, acc[0]);
                _mm512_storeu_ps(row.add(16), acc[1]);
            }
        }
    }
}

/// Zeroes the block accumulators.
///
/// # Safety
/// Tiles configured ([`Tiles`]).
#[inline(always)]
unsafe fn zero_block() {
    // SAFETY: caller.
    unsafe {
        asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            options(nostack, nomem)
        )
    };
}

/// Loads the block accumulators from the f32 rows at `c` (stride `ldc` floats).
///
/// # Safety
/// Tiles configured; `c` holds 32 rows of 32 floats at stride `ldc`.
#[inline(always)]
unsafe fn load_block(c: *const f32, ldc: usize) {
    // SAFETY: caller.
    unsafe {
        asm!(
            "tileloadd tmm0, [{c0} + {s}*1]",
            "tileloadd tmm1, [{c1} + {s}*1]",
            "tileloadd tmm2, [{c2} + {s}*1]",
            "tileloadd tmm3, [{c3} + {s}*1]",
            c0 = in(reg) c,
            c1 = in(reg) c.add(16),
            c2 = in(reg) c.add(16 * ldc),
            c3 = in(reg) c.add(16 * ldc + 16),
            s = in(reg) ldc * 4,
            options(nostack, readonly)
        )
    };
}

/// Stores the block accumulators to the f32 rows at `c` (stride `ldc` floats).
///
/// # Safety
/// Tiles configured; `c` holds 32 rows of 32 floats at stride `ldc`.
#[inline(always)]
unsafe fn store_block(c: *mut f32, ldc: usize) {
    // SAFETY: caller.
    unsafe {
        asm!(
            "tilestored [{c0} + {s}*1], tmm0",
            "tilestored [{c1} + {s}*1], tmm1",
            "tilestored [{c2} + {s}*1], tmm2",
            "tilestored [{c3} + {s}*1], tmm3",
            c0 = in(reg) c,
            c1 = in(reg) c.add(16),
            c2 = in(reg) c.add(16 * ldc),
            c3 = in(reg) c.add(16 * ldc + 16),
            s = in(reg) ldc * 4,
            options(nostack)
        )
    };
}

/// Block accumulators `+= Σ_{c < chunks} A_c · B_c`: `a` the first of 32 bf16 rows at
/// stride `lda` (elements), chunk `c` at column `32c`; `b` two VNNI panels (the second
/// `b_panel` elements after the first), chunk `c` at `512c` elements.
///
/// The panels usually come from L2 (the rows of `a` stay in L1 across a row of
/// blocks), and a tile load cannot start before the products reading its register
/// finish: the lines two chunks ahead of each panel (past its end: the next panels,
/// which the next block reads) are prefetched into L1.
///
/// # Safety
/// Tiles configured; `chunks ≥ 1`; the rows and panels hold `chunks` chunks.
#[inline(always)]
unsafe fn dot_block(a: *const u16, lda: usize, b: *const u16, b_panel: usize, chunks: usize) {
    debug_assert!(chunks > 0);
    // SAFETY: caller.
    unsafe {
        asm!(
            "2:",
            "tileloadd tmm4, [{a0} + {sa}*1]",
            "tileloadd tmm6, [{b0} + {sb}*1]",
            "prefetcht0 [{b0} + 2048]",
            "prefetcht0 [{b1} + 2048]",
            "prefetcht0 [{b0} + 2112]",
            "prefetcht0 [{b1} + 2112]",
            "prefetcht0 [{b0} + 2176]",
            "prefetcht0 [{b1} + 2176]",
            "prefetcht0 [{b0} + 2240]",
            "prefetcht0 [{b1} + 2240]",
            "prefetcht0 [{b0} + 2304]",
            "prefetcht0 [{b1} + 2304]",
            "prefetcht0 [{b0} + 2368]",
            "prefetcht0 [{b1} + 2368]",
            "prefetcht0 [{b0} + 2432]",
            "prefetcht0 [{b1} + 2432]",
            "prefetcht0 [{b0} + 2496]",
            "prefetcht0 [{b1} + 2496]",
            "prefetcht0 [{b0} + 2560]",
            "prefetcht0 [{b1} + 2560]",
            "prefetcht0 [{b0} + 2624]",
            "prefetcht0 [{b1} + 2624]",
            "prefetcht0 [{b0} + 2688]",
            "prefetcht0 [{b1} + 2688]",
            "prefetcht0 [{b0} + 2752]",
            "prefetcht0 [{b1} + 2752]",
            "prefetcht0 [{b0} + 2816]",
            "prefetcht0 [{b1} + 2816]",
            "prefetcht0 [{b0} + 2880]",
            "prefetcht0 [{b1} + 2880]",
            "prefetcht0 [{b0} + 2944]",
            "prefetcht0 [{b1} + 2944]",
            "prefetcht0 [{b0} + 3008]",
            "prefetcht0 [{b1} + 3008]",

            "tdpbf16ps tmm0, tmm4, tmm6",
            "tileloadd tmm7, [{b1} + {sb}*1]",
            "tdpbf16ps tmm1, tmm4, tmm7",
            "tileloadd tmm5, [{a1} + {sa}*1]",
            "tdpbf16ps tmm2, tmm5, tmm6",
            "tdpbf16ps tmm3, tmm5, tmm7",
            "add {a0}, 64",
            "add {a1}, 64",
            "add {b0}, 1024",
            "add {b1}, 1024",
            "dec {n}",
            "jnz 2b",
            a0 = inout(reg) a => _,
            a1 = inout(reg) a.add(16 * lda) => _,
            b0 = inout(reg) b => _,
            b1 = inout(reg) b.add(b_panel) => _,
            sa = in(reg) lda * 2,
            sb = in(reg) 64usize,
            n = inout(reg) chunks => _,
            options(nostack, readonly)
        )
    };
}

/// `x` as bf16 bits, rounded to nearest even (as [`crate::round_bf16`]).
#[inline(always)]
fn bf16_bits(x: f32) -> u16 {
    (crate::round_bf16(x).to_bits() >> 16) as u16
}

crate::multiversion! {
    /// `dst[i] = bf16(src[i])`, zero past `src.len()`.
    fn convert_row(src: &[f32], dst: &mut [u16]) {
        let (head, tail) = dst.split_at_mut(src.len());
        head.iter_mut().zip(src).for_each(|(d, &s)| *d = bf16_bits(s));
        tail.fill(0);
    }
}

/// `rows` rows of `src` (each `cols` floats at stride `ld`) as bf16 rows of `width`
/// (≥ `cols`) elements in `dst`, which must hold `rows · width`.
fn pack_rows(src: &[f32], ld: usize, rows: usize, cols: usize, width: usize, dst: &mut [u16]) {
    for (r, d) in dst.chunks_exact_mut(width).take(rows).enumerate() {
        convert_row(&src[r * ld..r * ld + cols], d);
    }
}

/// The bits of 16 floats rounded to bf16 as [`crate::round_bf16`] does (NaN stays a
/// quiet NaN), the bf16 in the high half of each lane.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn rounded_bits_x16(x: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512i {
    use std::arch::x86_64::*;
    let bits = _mm512_castps_si512(x);
    let odd = _mm512_and_si512(_mm512_srli_epi32::<16>(bits), _mm512_set1_epi32(1));
    let rounded = _mm512_add_epi32(bits, _mm512_add_epi32(odd, _mm512_set1_epi32(0x7fff)));
    let nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(x, x);
    _mm512_mask_mov_epi32(
        rounded,
        nan,
        _mm512_or_si512(bits, _mm512_set1_epi32(0x0040_0000)),
    )
}

/// One pair of `k` rows into a VNNI panel row: `dst[2j] = bf16(even[j])`,
/// `dst[2j + 1] = bf16(odd[j])` for the `even.len() ≤ 16` columns (`odd` as long).
///
/// # Safety
/// The CPU must have AVX-512 F; `dst` holds `2 · even.len()` values.
#[target_feature(enable = "avx512f")]
unsafe fn interleave_pair(even: &[f32], odd: &[f32], dst: &mut [u16]) {
    use std::arch::x86_64::*;
    debug_assert!(even.len() <= 16 && odd.len() == even.len() && dst.len() >= 2 * even.len());
    let lanes = ((1u32 << even.len()) - 1) as __mmask16;
    // SAFETY: masked to the columns given; `dst` holds their pairs (caller).
    unsafe {
        let e = rounded_bits_x16(_mm512_maskz_loadu_ps(lanes, even.as_ptr()));
        let o = rounded_bits_x16(_mm512_maskz_loadu_ps(lanes, odd.as_ptr()));
        // low half: bf16(even), high half: bf16(odd)
        let pair = _mm512_or_si512(
            _mm512_srli_epi32::<16>(e),
            _mm512_and_si512(o, _mm512_set1_epi32(0xffff_0000u32 as i32)),
        );
        _mm512_mask_storeu_epi32(dst.as_mut_ptr() as *mut i32, lanes, pair);
    }
}

thread_local! {
    /// A panel's columns as bf16 rows while they are transposed.
    static COLUMNS: std::cell::RefCell<Vec<u16>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Up to 16 columns of `b`, each `k` values contiguous (`b[j · ld ..]`), into one
/// VNNI panel (`dst`, `k_pad · 16` values): the columns are converted as bf16 rows,
/// then each pair of rows of the panel is gathered from them.
///
/// # Safety
/// The CPU must have AVX-512 F; `b` holds the columns, `dst` the panel.
#[target_feature(enable = "avx512f")]
unsafe fn transpose_columns(
    b: &[f32],
    ld: usize,
    cols: usize,
    k: usize,
    k_pad: usize,
    dst: &mut [u16],
) {
    use std::arch::x86_64::*;
    debug_assert!(cols <= 16 && dst.len() >= k_pad * 16 && k_pad.is_multiple_of(2));
    COLUMNS.with_borrow_mut(|rows| {
        rows.clear();
        rows.resize(16 * k_pad, 0);
        for (j, row) in rows.chunks_exact_mut(k_pad).take(cols).enumerate() {
            convert_row(&b[j * ld..j * ld + k], row);
        }
        let pairs = k_pad / 2;
        let index = _mm512_mullo_epi32(
            _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
            _mm512_set1_epi32(pairs as i32),
        );
        let src = rows.as_ptr() as *const i32;
        let out = dst.as_mut_ptr() as *mut i32;
        for r in 0..pairs {
            // SAFETY: lane j reads pair r of column row j (16 rows of `pairs` pairs);
            // the panel holds `pairs` rows of 16 pairs.
            unsafe {
                let v = _mm512_i32gather_epi32::<4>(index, src.add(r));
                _mm512_storeu_si512(out.add(16 * r) as *mut _, v);
            }
        }
    })
}

/// `b` (`k × n` at `strides`) as VNNI panels of 16 columns, `k` padded to
/// `k_pad` and `n` to `n_pad` (multiples of 32) with zeros:
/// element `(k, n)` at `((n / 16) · k_pad / 2 + k / 2) · 32 + (n % 16) · 2 + k % 2`.
fn pack_vnni(
    b: &[f32],
    strides: Strides,
    k: usize,
    n: usize,
    k_pad: usize,
    n_pad: usize,
) -> Vec<u16> {
    let panel_len = k_pad * 16;
    // every panel is written whole: by the transpose, or zeroed first
    let mut data = super::output_buffer(n_pad / 16 * panel_len);
    let pack_panel = |(p, dst): (usize, &mut [u16])| {
        let c0 = p * 16;
        if c0 >= n {
            dst.fill(0);
            return;
        }
        let cols = 16.min(n - c0);
        if strides.k_stride != 1 {
            dst.fill(0);
        }
        if strides.k_stride == 1 {
            // columns of `b` are contiguous along `k` (a linear layer's weight, keys)
            let first = c0 * strides.n_stride;
            let last = (c0 + cols - 1) * strides.n_stride + k;
            // SAFETY: the CPU has AVX-512 (bf16 kernels run only where it does); the
            // columns lie in `b[first..last]`, the panel is `k_pad · 16` long.
            unsafe { transpose_columns(&b[first..last], strides.n_stride, cols, k, k_pad, dst) };
        } else if strides.n_stride == 1 {
            // rows of `b` are contiguous along `n` (values)
            let mut zero = [0f32; 16];
            zero[..cols].fill(0.0);
            for (r, d) in dst.chunks_exact_mut(32).take(k.div_ceil(2)).enumerate() {
                let even = &b[2 * r * strides.k_stride + c0..][..cols];
                let odd = if 2 * r + 1 < k {
                    &b[(2 * r + 1) * strides.k_stride + c0..][..cols]
                } else {
                    &zero[..cols]
                };
                // SAFETY: the CPU has AVX-512 (as above); `d` holds 16 pairs.
                unsafe { interleave_pair(even, odd, d) };
            }
        } else {
            for kk in 0..k {
                for j in 0..cols {
                    dst[(kk / 2) * 32 + j * 2 + kk % 2] =
                        bf16_bits(b[kk * strides.k_stride + (c0 + j) * strides.n_stride]);
                }
            }
        }
    };
    if k * n >= 1 << 16 {
        data.par_chunks_mut(panel_len)
            .enumerate()
            .for_each(pack_panel);
    } else {
        data.chunks_mut(panel_len).enumerate().for_each(pack_panel);
    }
    data
}

/// Work (multiply-adds) below which a product runs on the calling thread.
const SERIAL_WORK: usize = 1 << 21;

/// `out [m, n] = a [m, k] · b` in bf16 on `kernel`, then the epilogue per row;
/// shapes checked by the caller, `m, n, k ≥ 1`.
///
/// # Safety
/// The CPU must support `kernel` (as [`Bf16Kernel::detect`] guarantees).
pub(crate) unsafe fn matmul(
    kernel: Bf16Kernel,
    a: &[f32],
    b: &[f32],
    strides: Strides,
    out: &mut [f32],
    (m, k, n): (usize, usize, usize),
    epilogue: Epilogue,
) {
    let k_pad = k.next_multiple_of(CHUNK);
    let n_pad = n.next_multiple_of(BLOCK);
    let packed = pack_vnni(b, strides, k, n, k_pad, n_pad);
    // a task's panels of `b` stay in L2: 512 KB of them at most
    let task_cols = ((256 << 10) / k_pad)
        .max(BLOCK)
        .next_multiple_of(BLOCK)
        .min(n_pad);
    let threads = rayon::current_num_threads().max(1);
    let col_split = n_pad.div_ceil(task_cols);
    let row_blocks = m.div_ceil(BLOCK);
    let want = 4 * threads;
    let task_rows = if row_blocks * col_split >= want {
        (row_blocks * col_split).div_ceil(want).min(8) * BLOCK
    } else {
        BLOCK
    };
    let row_split = m.div_ceil(task_rows);
    let out_ptr = SendPtr(out.as_mut_ptr());
    // Where several tasks share rows of `a`, they are converted once beforehand
    // (rows padded to whole blocks); otherwise each task converts its own rows, which
    // then stay in its cache.
    let a_bf16: Option<Vec<u16>> = (col_split > 1).then(|| {
        let mut converted = super::output_buffer(row_split * task_rows * k_pad);
        converted
            .par_chunks_mut(task_rows * k_pad)
            .enumerate()
            .for_each(|(i, dst)| {
                let r0 = i * task_rows;
                let rows = task_rows.min(m - r0);
                pack_rows(&a[r0 * k..(r0 + rows) * k], k, rows, k, k_pad, dst);
                dst[rows * k_pad..].fill(0);
            });
        converted
    });
    let run = |t: usize| {
        let (i, j) = (t / col_split, t % col_split);
        let r0 = i * task_rows;
        let rows = task_rows.min(m - r0);
        let c0 = j * task_cols;
        let cols = task_cols.min(n - c0.min(n));
        if cols == 0 {
            return;
        }
        // SAFETY: tasks write disjoint blocks of `out [m, n]`; the CPU supports the
        // kernel (caller); the converted rows are padded to whole blocks with zeros.
        unsafe {
            match &a_bf16 {
                Some(converted) => matmul_rows(
                    kernel,
                    &converted[r0 * k_pad..(r0 + task_rows) * k_pad],
                    &packed,
                    k_pad,
                    out_ptr.get().add(r0 * n),
                    n,
                    (r0, rows),
                    (c0, cols),
                    epilogue,
                ),
                None => matmul_block(
                    kernel,
                    &a[r0 * k..(r0 + rows) * k],
                    k,
                    &packed,
                    k_pad,
                    out_ptr.get().add(r0 * n),
                    n,
                    (r0, rows),
                    (c0, cols),
                    epilogue,
                ),
            }
        };
    };
    if threads == 1 || m * n * k < SERIAL_WORK {
        (0..row_split * col_split).for_each(run);
    } else {
        (0..row_split * col_split).into_par_iter().for_each(run);
    }
}

/// Rows `r0..r0 + rows` (given as `a`, and `out` from that row) × columns
/// `c0..c0 + cols` of the product, then the epilogue.
///
/// # Safety
/// The CPU supports `kernel`; `out` holds `rows` rows of `ldc ≥ c0 + cols` floats,
/// touched by no other thread in these columns.
#[allow(clippy::too_many_arguments)]
unsafe fn matmul_block(
    kernel: Bf16Kernel,
    a: &[f32],
    k: usize,
    packed: &[u16],
    k_pad: usize,
    out: *mut f32,
    ldc: usize,
    (r0, rows): (usize, usize),
    (c0, cols): (usize, usize),
    epilogue: Epilogue,
) {
    let rows_pad = rows.next_multiple_of(BLOCK);
    A_ROWS.with_borrow_mut(|a_bf16| {
        a_bf16.resize(rows_pad * k_pad, 0);
        pack_rows(a, k, rows, k, k_pad, a_bf16);
        a_bf16[rows * k_pad..].fill(0);
        // SAFETY: forwarded from the caller.
        unsafe {
            matmul_rows(
                kernel,
                a_bf16,
                packed,
                k_pad,
                out,
                ldc,
                (r0, rows),
                (c0, cols),
                epilogue,
            )
        }
    })
}

thread_local! {
    /// A task's rows of `a` in bf16, reused by the tasks a thread runs.
    static A_ROWS: std::cell::RefCell<Vec<u16>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`matmul_block`] on the rows already in bf16 (`a_bf16`, rows of `k_pad`, padded
/// with zero rows to whole blocks).
///
/// # Safety
/// As [`matmul_block`].
#[allow(clippy::too_many_arguments)]
unsafe fn matmul_rows(
    kernel: Bf16Kernel,
    a_bf16: &[u16],
    packed: &[u16],
    k_pad: usize,
    out: *mut f32,
    ldc: usize,
    (r0, rows): (usize, usize),
    (c0, cols): (usize, usize),
    epilogue: Epilogue,
) {
    let mut edge = [0f32; BLOCK * BLOCK];
    let panel = k_pad * 16;
    let chunks = k_pad / CHUNK;
    // SAFETY: the CPU supports the kernel (caller).
    let _guard = unsafe { kernel.begin() };
    for rb in (0..rows).step_by(BLOCK) {
        let block_rows = BLOCK.min(rows - rb);
        for cb in (c0..c0 + cols).step_by(BLOCK) {
            let block_cols = BLOCK.min(c0 + cols - cb);
            // SAFETY: the packed rows and panels are padded to whole blocks; `out`
            // holds the block when it is whole, `edge` otherwise.
            unsafe {
                let whole = block_rows == BLOCK && block_cols == BLOCK;
                let (c, stride) = if whole {
                    (out.add(rb * ldc + cb), ldc)
                } else {
                    (edge.as_mut_ptr(), BLOCK)
                };
                kernel.block(
                    c,
                    stride,
                    false,
                    a_bf16[rb * k_pad..].as_ptr(),
                    k_pad,
                    packed[cb / 16 * panel..].as_ptr(),
                    panel,
                    chunks,
                );
                if !whole {
                    for r in 0..block_rows {
                        let dst = std::slice::from_raw_parts_mut(
                            out.add((rb + r) * ldc + cb),
                            block_cols,
                        );
                        dst.copy_from_slice(&edge[r * BLOCK..r * BLOCK + block_cols]);
                    }
                }
            }
        }
        for r in rb..rb + block_rows {
            // SAFETY: row `r`'s columns `c0..c0 + cols` are this task's.
            let row = unsafe { std::slice::from_raw_parts_mut(out.add(r * ldc + c0), cols) };
            epilogue.apply(row, r0 + r, c0);
        }
    }
}

/// Rows per task of [`mlp2`]: the task's hidden activations (`rows × hidden` bf16, up
/// to 768 KB at a hidden width of 3,072) stay in L2 between the two products.
const MLP_ROWS: usize = 128;

/// Two linear layers with an activation between them, `out [m, n] = act(x · w1ᵀ + b1)
/// · w2ᵀ + b2` for `x [m, k]`, `w1 [h, k]`, `w2 [n, h]`, in bf16 on `kernel`, fused:
/// each task's hidden activations go from the first product's accumulators through
/// the bias and activation straight into bf16 rows that the second product reads, so
/// the `[m, h]` hidden layer is never written out in f32 (the values are those of the
/// two products run apart: the hidden activations are rounded to bf16 as the second
/// product's operand either way). Shapes checked by the caller, all ≥ 1.
///
/// # Safety
/// The CPU must support `kernel` (as [`Bf16Kernel::detect`] guarantees).
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn mlp2(
    kernel: Bf16Kernel,
    x: &[f32],
    (m, k): (usize, usize),
    w1: &[f32],
    first: Epilogue,
    w2: &[f32],
    second: Epilogue,
    (h, n): (usize, usize),
    out: &mut [f32],
) {
    assert!(x.len() >= m * k && w1.len() >= h * k && w2.len() >= n * h && out.len() >= m * n);
    super::count_flops(2 * m * h * (k + n));
    let (k_pad, h_pad, n_pad) = (
        k.next_multiple_of(CHUNK),
        h.next_multiple_of(BLOCK),
        n.next_multiple_of(BLOCK),
    );
    let (p1, p2) = rayon::join(
        || pack_vnni(w1, Strides::transposed(k), k, h, k_pad, h_pad),
        || pack_vnni(w2, Strides::transposed(h), h, n, h_pad, n_pad),
    );
    let out_ptr = SendPtr(out.as_mut_ptr());
    (0..m.div_ceil(MLP_ROWS))
        .into_par_iter()
        .for_each_init(MlpScratch::default, |s, t| {
            let r0 = t * MLP_ROWS;
            let rows = MLP_ROWS.min(m - r0);
            let rows_pad = rows.next_multiple_of(BLOCK);
            s.input.resize(rows_pad * k_pad, 0);
            pack_rows(&x[r0 * k..(r0 + rows) * k], k, rows, k, k_pad, &mut s.input);
            s.input[rows * k_pad..].fill(0);
            s.hidden.resize(rows_pad * h_pad, 0);
            let mut block = [0f32; BLOCK * BLOCK];
            // SAFETY: the CPU supports the kernel (caller); the operands are padded to
            // whole blocks; this task alone writes rows `r0..r0 + rows` of `out`.
            unsafe {
                let _guard = kernel.begin();
                for rb in (0..rows_pad).step_by(BLOCK) {
                    for cb in (0..h_pad).step_by(BLOCK) {
                        kernel.block(
                            block.as_mut_ptr(),
                            BLOCK,
                            false,
                            s.input[rb * k_pad..].as_ptr(),
                            k_pad,
                            p1[cb / 16 * k_pad * 16..].as_ptr(),
                            k_pad * 16,
                            k_pad / CHUNK,
                        );
                        let cols = BLOCK.min(h - cb.min(h));
                        for (i, acc) in block.chunks_exact_mut(BLOCK).enumerate() {
                            first.apply(&mut acc[..cols], r0 + rb + i, cb);
                            let dst = &mut s.hidden[(rb + i) * h_pad + cb..][..BLOCK];
                            convert_row(&acc[..cols], dst);
                        }
                    }
                }
                drop(_guard);
                matmul_rows(
                    kernel,
                    &s.hidden,
                    &p2,
                    h_pad,
                    out_ptr.get().add(r0 * n),
                    n,
                    (r0, rows),
                    (0, n),
                    second,
                );
            }
        });
}

/// Per-thread buffers of [`mlp2`].
#[derive(Default)]
struct MlpScratch {
    input: Vec<u16>,
    hidden: Vec<u16>,
}

/// One group's keys and values as VNNI panels: `keys` is `kᵀ` (`k` = channel, `n` =
/// key), `values` is `v` (`k` = key, `n` = channel).
struct PackedKeys {
    keys: Vec<u16>,
    values: Vec<u16>,
}

/// `out[g] = softmax(scale · q[g] k[g]ᵀ) v[g]` in bf16 on `kernel`: the two products
/// as bf16 blocks, the online softmax in f32 (weights rounded to bf16 after their sum is
/// taken, as the emulated path and PyTorch's CPU flash attention under autocast).
/// Shapes checked by the caller; `queries, keys, value_dim ≥ 1`.
///
/// # Safety
/// The CPU must support `kernel` (as [`Bf16Kernel::detect`] guarantees).
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn attention(
    kernel: Bf16Kernel,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
    dims: AttentionDims,
    layout: AttentionLayout,
    scale: f32,
) {
    let AttentionDims {
        groups,
        queries: nq,
        keys: nk,
        head_dim: d,
        value_dim: dv,
    } = dims;
    layout.check(dims, [q.len(), k.len(), v.len(), out.len()]);
    let (d_pad, nk_pad, dv_pad) = (
        d.next_multiple_of(CHUNK),
        nk.next_multiple_of(BLOCK),
        dv.next_multiple_of(BLOCK),
    );
    let group = |g: usize| {
        let (_, k0, v0, _) = layout.starts(g);
        PackedKeys {
            keys: pack_vnni(
                &k[k0..],
                Strides {
                    k_stride: 1,
                    n_stride: layout.k.row_stride,
                },
                d,
                nk,
                d_pad,
                nk_pad,
            ),
            values: pack_vnni(
                &v[v0..],
                Strides::row_major(layout.v.row_stride),
                nk,
                dv,
                nk_pad,
                dv_pad,
            ),
        }
    };
    let packed: Vec<PackedKeys> = if groups > 1 {
        (0..groups).into_par_iter().map(group).collect()
    } else {
        vec![group(0)]
    };
    let shape = AttentionShape {
        d,
        dv,
        nk,
        d_pad,
        nk_pad,
        dv_pad,
    };
    let out_ptr = SendPtr(out.as_mut_ptr());
    (0..groups * nq.div_ceil(QUERY_BLOCK))
        .into_par_iter()
        .for_each_init(AttentionScratch::default, |scratch, t| {
            // SAFETY: the CPU supports the kernel (caller); the layout was checked
            // above; tasks write disjoint rows (or heads of rows) of `out`.
            unsafe {
                let task = layout.query_task(t, nq, QUERY_BLOCK, out_ptr);
                query_block(
                    kernel,
                    &q[task.q_start..],
                    layout.q.row_stride,
                    &packed[task.group],
                    task.out,
                    task.rows,
                    shape,
                    scale,
                    scratch,
                )
            };
        });
}

#[derive(Clone, Copy)]
struct AttentionShape {
    d: usize,
    dv: usize,
    nk: usize,
    d_pad: usize,
    nk_pad: usize,
    dv_pad: usize,
}

/// Per-thread buffers, reused across the tasks a thread runs.
#[derive(Default)]
struct AttentionScratch {
    /// The query block, bf16 rows of `d_pad`.
    queries: Vec<u16>,
    /// A key block's scores, `[rows_pad][KEY_BLOCK]` f32.
    scores: Vec<f32>,
    /// Its softmax weights, `[rows_pad][KEY_BLOCK]` bf16.
    weights: Vec<u16>,
    /// The unnormalized output, `[rows_pad][dv_pad]` f32.
    acc: Vec<f32>,
    max: Vec<f32>,
    sum: Vec<f32>,
}

/// One block of `rows` queries over all keys: `out [rows, dv]`.
///
/// # Safety
/// The CPU supports `kernel`.
#[allow(clippy::too_many_arguments)]
unsafe fn query_block(
    kernel: Bf16Kernel,
    q: &[f32],
    q_ld: usize,
    packed: &PackedKeys,
    out: RowsOut,
    rows: usize,
    shape: AttentionShape,
    scale: f32,
    s: &mut AttentionScratch,
) {
    let AttentionShape {
        d,
        dv,
        nk,
        d_pad,
        nk_pad,
        dv_pad,
    } = shape;
    let rows_pad = rows.next_multiple_of(BLOCK);
    // rows past `rows` stay zero; the others are written whole
    s.queries.resize(rows_pad * d_pad, 0);
    pack_rows(q, q_ld, rows, d, d_pad, &mut s.queries);
    s.queries[rows * d_pad..].fill(0);
    s.scores.resize(rows_pad * KEY_BLOCK, 0.0);
    s.weights.resize(rows_pad * KEY_BLOCK, 0);
    s.weights[rows * KEY_BLOCK..].fill(0);
    s.acc.clear();
    s.acc.resize(rows_pad * dv_pad, 0.0);
    s.max.clear();
    s.max.resize(rows, f32::NEG_INFINITY);
    s.sum.clear();
    s.sum.resize(rows, 0.0);
    let key_panel = d_pad * 16;
    let value_panel = nk_pad * 16;
    // SAFETY: the CPU supports the kernel (caller).
    let _guard = unsafe { kernel.begin() };
    for j0 in (0..nk).step_by(KEY_BLOCK) {
        let kl = KEY_BLOCK.min(nk - j0);
        let kl_pad = kl.next_multiple_of(BLOCK);
        // one block of 32 queries at a time, so that its scores and weights stay in L1
        // between the two products
        for rb in (0..rows_pad).step_by(BLOCK) {
            let scores = &mut s.scores[rb * KEY_BLOCK..(rb + BLOCK) * KEY_BLOCK];
            let weights = &mut s.weights[rb * KEY_BLOCK..(rb + BLOCK) * KEY_BLOCK];
            // scores [32, kl_pad] = q · kᵀ
            for cb in (0..kl_pad).step_by(BLOCK) {
                // SAFETY: the queries hold `rows_pad` rows of `d_pad`, the key panels
                // `nk_pad` keys of `d_pad` channels, the scores 32 rows of
                // `KEY_BLOCK ≥ cb + 32`.
                unsafe {
                    kernel.block(
                        scores[cb..].as_mut_ptr(),
                        KEY_BLOCK,
                        false,
                        s.queries[rb * d_pad..].as_ptr(),
                        d_pad,
                        packed.keys[(j0 + cb) / 16 * key_panel..].as_ptr(),
                        key_panel,
                        d_pad / CHUNK,
                    );
                }
            }
            for r in rb..rows.min(rb + BLOCK) {
                let i = (r - rb) * KEY_BLOCK;
                // SAFETY: the CPU has AVX512-BF16 (it supports `kernel`).
                unsafe {
                    online_softmax_row(
                        &scores[i..i + kl],
                        scale,
                        &mut s.max[r],
                        &mut s.sum[r],
                        &mut s.acc[r * dv_pad..(r + 1) * dv_pad],
                        &mut weights[i..i + kl_pad],
                    )
                };
            }
            // acc [32, dv_pad] += weights · v[j0..j0 + kl]
            for cb in (0..dv_pad).step_by(BLOCK) {
                // SAFETY: the weights hold 32 rows of `kl_pad ≤ KEY_BLOCK`, the
                // value panels every key to `nk_pad`, the accumulator `dv_pad` columns.
                unsafe {
                    kernel.block(
                        s.acc[rb * dv_pad + cb..].as_mut_ptr(),
                        dv_pad,
                        true,
                        weights.as_ptr(),
                        KEY_BLOCK,
                        packed.values[cb / 16 * value_panel + j0 * 16..].as_ptr(),
                        value_panel,
                        kl_pad / CHUNK,
                    );
                }
            }
        }
    }
    for r in 0..rows {
        // SAFETY: row `r` is this task's (caller).
        let o = unsafe { out.row(r, dv) };
        let inv = 1.0 / s.sum[r];
        let acc = &s.acc[r * dv_pad..r * dv_pad + dv];
        o.iter_mut().zip(acc).for_each(|(x, &a)| *x = a * inv);
    }
}

/// One key block of the online softmax for one query: `scores` (this block's,
/// unscaled) raise the running maximum `max` (in units of `scale · score`); the
/// running `sum` and the query's accumulator row `acc` are rescaled by
/// `e^{m_old − m_new}`; `weights` (a multiple of 16 long, at least `scores`) get
/// `bf16(e^{scale · s − m_new})`, zero past the scores, and their f32 values are added
/// to the sum.
///
/// # Safety
/// The CPU must have AVX-512 F and BF16.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn online_softmax_row(
    scores: &[f32],
    scale: f32,
    max: &mut f32,
    sum: &mut f32,
    acc: &mut [f32],
    weights: &mut [u16],
) {
    use super::softmax::exp_nonpositive_fma_x16;
    use std::arch::x86_64::*;
    const LANES: usize = 16;
    debug_assert!(weights.len().is_multiple_of(LANES) && weights.len() >= scores.len());
    let n = scores.len();
    let lanes = |i: usize| -> __mmask16 {
        let left = n.saturating_sub(i).min(LANES);
        ((1u32 << left) - 1) as __mmask16
    };
    let minus_inf = _mm512_set1_ps(f32::NEG_INFINITY);
    // SAFETY (whole body): masked loads read only `scores[..n]`; stores write whole
    // chunks of 16 inside `weights`.
    unsafe {
        let mut top = minus_inf;
        for i in (0..n).step_by(LANES) {
            let v = _mm512_mask_loadu_ps(minus_inf, lanes(i), scores.as_ptr().add(i));
            top = _mm512_max_ps(top, v);
        }
        let m_old = *max;
        let m_new = m_old.max(_mm512_reduce_max_ps(top) * scale);
        if m_new > m_old && m_old != f32::NEG_INFINITY {
            let corr = exp_nonpositive(m_old - m_new);
            *sum *= corr;
            acc.iter_mut().for_each(|x| *x *= corr);
        }
        *max = m_new;
        let (scale_v, m_v) = (_mm512_set1_ps(scale), _mm512_set1_ps(m_new));
        let mut total = _mm512_setzero_ps();
        for i in (0..weights.len()).step_by(LANES) {
            let v = _mm512_mask_loadu_ps(minus_inf, lanes(i), scores.as_ptr().add(i));
            // e^{-inf} = 0 past the scores
            let e = exp_nonpositive_fma_x16(_mm512_fmsub_ps(v, scale_v, m_v));
            total = _mm512_add_ps(total, e);
            // the weights are 0 or normal floats, which the conversion rounds to
            // nearest even as `bf16_bits` does
            let w: __m256i = std::mem::transmute(_mm512_cvtneps_pbh(e));
            _mm256_storeu_si256(weights.as_mut_ptr().add(i) as *mut __m256i, w);
        }
        *sum += _mm512_reduce_add_ps(total);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::gemm::tests::data;

    fn rounded(x: &[f32]) -> Vec<f32> {
        x.iter().map(|&v| crate::round_bf16(v)).collect()
    }

    /// f64 products of `a` and `b` as given (callers round them first).
    fn naive(a: &[f32], b: &[f32], s: Strides, (m, k, n): (usize, usize, usize)) -> Vec<f64> {
        let mut out = vec![0f64; m * n];
        for r in 0..m {
            for c in 0..n {
                out[r * n + c] = (0..k)
                    .map(|i| a[r * k + i] as f64 * b[i * s.k_stride + c * s.n_stride] as f64)
                    .sum();
            }
        }
        out
    }

    /// Native bf16 products (AMX, AVX512-BF16) equal f64 products of the bf16-rounded operands up to the f32 sums:
    /// odd shapes (rows, columns and `k` not multiples of 16 or 32, one row, one column),
    /// both layouts of `b`, several tasks, the epilogue.
    #[test]
    fn native_bf16_products_are_products_of_rounded_operands() {
        for (m, k, n) in [
            (1, 1, 1),
            (1, 40, 3),
            (13, 257, 33),
            (300, 96, 70),
            (517, 33, 95),
            (2000, 96, 37),
            (7, 3072, 768),
            (64, 31, 1),
        ] {
            let a = data(m * k, 5);
            let b = data(k * n, 6);
            let bias = data(n, 7);
            for strides in [Strides::row_major(n), Strides::transposed(k)] {
                let want = naive(&rounded(&a), &rounded(&b), strides, (m, k, n));
                for kernel in Bf16Kernel::supported() {
                    let mut out = vec![f32::NAN; m * n];
                    let ep = Epilogue {
                        bias: Some(&bias),
                        ..Epilogue::NONE
                    };
                    // SAFETY: the CPU supports the kernel.
                    unsafe { matmul(kernel, &a, &b, strides, &mut out, (m, k, n), ep) };
                    let tol = 1e-5 * (k as f64).sqrt().max(1.0);
                    for (i, (&x, &y)) in out.iter().zip(&want).enumerate() {
                        let y = y + bias[i % n] as f64;
                        assert!(
                            (x as f64 - y).abs() < tol,
                            "{kernel:?} {m}x{k}x{n} {strides:?} [{i}]: {x} vs {y}"
                        );
                    }
                }
            }
        }
    }

    /// Plain softmax attention in f64 (callers round the operands first).
    use super::super::flash::tests::naive as naive_attention;

    /// Native bf16 attention within bf16 rounding of the weights of plain attention on the
    /// rounded operands: several query and key blocks with short last ones, head and
    /// value widths that are not multiples of 32, one query, one key, growing keys so
    /// that the running maximum moves.
    #[test]
    fn native_bf16_attention_is_attention_on_rounded_operands() {
        for (groups, nq, nk, d, dv) in [
            (2, QUERY_BLOCK + 37, 2 * KEY_BLOCK + 100, 24, 8),
            (1, 1, 1, 32, 16),
            (3, 64, 64, 96, 96),
            (1, 5, 300, 600, 40),
            (1, 300, 1000, 256, 256),
        ] {
            let dims = AttentionDims {
                groups,
                queries: nq,
                keys: nk,
                head_dim: d,
                value_dim: dv,
            };
            let q: Vec<f32> = data(groups * nq * d, 1).iter().map(|x| x * 12.0).collect();
            let mut k: Vec<f32> = data(groups * nk * d, 2).iter().map(|x| x * 4.0).collect();
            for (i, x) in k.iter_mut().enumerate() {
                *x *= 1.0 + ((i / d) % nk) as f32 / 400.0;
            }
            let v = data(groups * nk * dv, 3);
            let scale = 1.0 / (d as f64).sqrt();
            let want = naive_attention(&rounded(&q), &rounded(&k), &rounded(&v), dims, scale);
            for kernel in Bf16Kernel::supported() {
                let mut out = vec![f32::NAN; groups * nq * dv];
                // SAFETY: the CPU supports the kernel.
                unsafe {
                    attention(
                        kernel,
                        &q,
                        &k,
                        &v,
                        &mut out,
                        dims,
                        AttentionLayout::dense(dims),
                        scale as f32,
                    )
                };
                let err = out
                    .iter()
                    .zip(&want)
                    .map(|(&a, &b)| (a as f64 - b).abs())
                    .fold(0f64, f64::max);
                // weights rounded to bf16: 2^-9 relative each, values below 0.5
                assert!(err < 4e-3, "{kernel:?} {dims:?}: max abs err {err:e}");
            }
        }
    }

    /// The real shapes of a tiny frame, checked on sampled rows against f64 on the
    /// rounded operands: the trunk's first-stage qkv (65,536 × 96 · 96 × 288) and MLP
    /// output (65,536 × 384 · 384 × 96), the neck's 1 × 1 convolution (768 → 256 over
    /// 32²), the memory attention's key projection (28,736 × 64 · 64 × 256), a
    /// decoder token MLP (7 × 256 · 256 × 2048); then the memory attention's
    /// cross-attention itself (4,096 queries over 28,736 keys, head dim 256).
    #[test]
    fn native_bf16_real_shapes() {
        for (m, k, n) in [
            (65536, 96, 288),
            (65536, 384, 96),
            (1024, 768, 256),
            (28736, 64, 256),
            (7, 256, 2048),
        ] {
            let a = data(m * k, 11);
            let b = data(k * n, 12);
            let strides = Strides::transposed(k);
            let rows: Vec<usize> = (0..m).step_by((m / 7).max(1)).chain([m - 1]).collect();
            let (ra, rb) = (rounded(&a), rounded(&b));
            for kernel in Bf16Kernel::supported() {
                let mut out = vec![f32::NAN; m * n];
                // SAFETY: the CPU supports the kernel.
                unsafe { matmul(kernel, &a, &b, strides, &mut out, (m, k, n), Epilogue::NONE) };
                for &r in &rows {
                    let want = naive(&ra[r * k..(r + 1) * k], &rb, strides, (1, k, n));
                    for (c, (&x, &y)) in out[r * n..(r + 1) * n].iter().zip(&want).enumerate() {
                        assert!(
                            (x as f64 - y).abs() < 1e-5 * (k as f64).sqrt(),
                            "{kernel:?} {m}x{k}x{n} [{r}, {c}]: {x} vs {y}"
                        );
                    }
                }
            }
        }
        let dims = AttentionDims {
            groups: 1,
            queries: 4096,
            keys: 28736,
            head_dim: 256,
            value_dim: 256,
        };
        let q: Vec<f32> = data(4096 * 256, 21).iter().map(|x| x * 8.0).collect();
        let k: Vec<f32> = data(28736 * 256, 22).iter().map(|x| x * 4.0).collect();
        let v = data(28736 * 256, 23);
        let scale = 1.0 / 16.0;
        let (rq, rk, rv) = (rounded(&q), rounded(&k), rounded(&v));
        for kernel in Bf16Kernel::supported() {
            let mut out = vec![f32::NAN; 4096 * 256];
            // SAFETY: the CPU supports the kernel.
            unsafe {
                attention(
                    kernel,
                    &q,
                    &k,
                    &v,
                    &mut out,
                    dims,
                    AttentionLayout::dense(dims),
                    scale as f32,
                )
            };
            for i in [0, 1, 255, 256, 2049, 4095] {
                let one = AttentionDims { queries: 1, ..dims };
                let want = naive_attention(&rq[i * 256..(i + 1) * 256], &rk, &rv, one, scale);
                let err = out[i * 256..(i + 1) * 256]
                    .iter()
                    .zip(&want)
                    .map(|(&a, &b)| (a as f64 - b).abs())
                    .fold(0f64, f64::max);
                assert!(err < 4e-3, "{kernel:?} query {i}: max abs err {err:e}");
            }
        }
    }

    /// Seconds of CPU time this process has used (the machine is shared).
    fn cpu_seconds() -> f64 {
        #[repr(C)]
        struct Timespec {
            sec: i64,
            nsec: i64,
        }
        extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        let mut ts = Timespec { sec: 0, nsec: 0 };
        // SAFETY: `ts` is a valid `struct timespec` to fill.
        unsafe { clock_gettime(2, &mut ts) };
        ts.sec as f64 + ts.nsec as f64 * 1e-9
    }

    /// Best CPU time of three runs of `f`.
    fn best_of_three(mut f: impl FnMut()) -> f64 {
        (0..3)
            .map(|_| {
                let t = cpu_seconds();
                f();
                cpu_seconds() - t
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Single-thread rates of the native kernels on real shapes:
    /// `cargo test -p sam2-nn native_bf16_rate -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn native_bf16_rate() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            for kernel in Bf16Kernel::supported() {
                for (m, k, n) in [(65536, 96, 288), (16384, 192, 768), (4096, 256, 256)] {
                    let a = data(m * k, 1);
                    let b = data(k * n, 2);
                    let mut out = vec![0f32; m * n];
                    // SAFETY: the CPU supports the kernel.
                    let s = best_of_three(|| unsafe {
                        matmul(
                            kernel,
                            &a,
                            &b,
                            Strides::transposed(k),
                            &mut out,
                            (m, k, n),
                            Epilogue::NONE,
                        )
                    });
                    let p = best_of_three(|| {
                        let mut dst = vec![0u16; m * k.next_multiple_of(32)];
                        pack_rows(&a, k, m, k, k.next_multiple_of(32), &mut dst);
                    });
                    println!("  packing a: {:.1} ms", p * 1e3);
                    println!(
                        "{kernel:?} matmul {m}x{k}x{n}: {:.1} ms, {:.0} GFLOP/s",
                        s * 1e3,
                        2.0 * (m * k * n) as f64 / s / 1e9
                    );
                }
                let (nq, nk, d) = (1024, 28736, 256);
                let dims = AttentionDims {
                    groups: 1,
                    queries: nq,
                    keys: nk,
                    head_dim: d,
                    value_dim: d,
                };
                let q = data(nq * d, 1);
                let kk = data(nk * d, 2);
                let v = data(nk * d, 3);
                let mut out = vec![0f32; nq * d];
                // SAFETY: the CPU supports the kernel.
                let s = best_of_three(|| unsafe {
                    attention(
                        kernel,
                        &q,
                        &kk,
                        &v,
                        &mut out,
                        dims,
                        AttentionLayout::dense(dims),
                        0.0625,
                    )
                });
                let p = best_of_three(|| {
                    pack_vnni(
                        &kk,
                        Strides::transposed(d),
                        d,
                        nk,
                        d,
                        nk.next_multiple_of(32),
                    );
                    pack_vnni(&v, Strides::row_major(d), nk, d, nk.next_multiple_of(32), d);
                });
                println!("  packing k, v: {:.1} ms", p * 1e3);
                println!(
                    "{kernel:?} attention {nq}x{nk}x{d}: {:.1} ms, {:.0} GFLOP/s",
                    s * 1e3,
                    4.0 * (nq * nk * d) as f64 / s / 1e9
                );
            }
        });
    }
}
