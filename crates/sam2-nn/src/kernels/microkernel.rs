//! The register-tiled f32 microkernels every product here runs on:
//! `C[rows × ncols] (+)= A[MR × kc] · B[kc × NR]` with `A` one packed tile of `MR`
//! rows (`[kc][MR]`, zero rows past `rows`), `B` one packed panel (`[kc][NR]`, zero
//! columns past `ncols`) and `C` row-major.
//!
//! AVX-512: `MR = 12`, `NR = 32` (two vectors per row, 24 accumulators); AVX2 + FMA:
//! `MR = 6`, `NR = 16` (12 accumulators); portable: `4 × 8`. Per step of `k` each
//! row's `A` element is broadcast and multiplied into both vectors of that row:
//! `2·MR` FMAs for `MR + 2` loads from consecutive addresses (packing `A` keeps the
//! address arithmetic off the ports the FMAs use; ~84% of the FMA peak on one
//! Skylake-SP core from L1, `microkernel_rate` below).

use super::cpu::{cpu_level, CpuLevel};

/// Floats of `b` in one panel's pass over `k` (16 KB): it stays in L1 with the tile of
/// `a` it runs against.
const PANEL_FLOATS: usize = 4096;

/// The microkernel family this process uses (a function of [`cpu_level`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Tile {
    /// 12 × 32 on AVX-512.
    Avx512,
    /// 6 × 16 on AVX2 + FMA.
    Avx2,
    /// Portable 4 × 8 loops.
    Portable,
}

impl Tile {
    pub(crate) fn detect() -> Self {
        match cpu_level() {
            CpuLevel::Generic => Tile::Portable,
            CpuLevel::Avx2 => Tile::Avx2,
            _ => Tile::Avx512,
        }
    }

    /// Every family this CPU can run, the detected one first (for tests of the
    /// fallbacks).
    #[cfg(test)]
    pub(crate) fn supported() -> Vec<Tile> {
        match Tile::detect() {
            Tile::Avx512 => vec![Tile::Avx512, Tile::Avx2, Tile::Portable],
            Tile::Avx2 => vec![Tile::Avx2, Tile::Portable],
            Tile::Portable => vec![Tile::Portable],
        }
    }

    /// Rows of a tile.
    pub(crate) fn mr(self) -> usize {
        match self {
            Tile::Avx512 => 12,
            Tile::Avx2 => 6,
            Tile::Portable => 4,
        }
    }

    /// Columns of a panel.
    pub(crate) fn nr(self) -> usize {
        match self {
            Tile::Avx512 => 32,
            Tile::Avx2 => 16,
            Tile::Portable => 8,
        }
    }

    /// The deepest pass over `k` a product makes: a panel's `kc × nr()` block (16 KB)
    /// stays in L1 while the row tiles run against it.
    pub(crate) fn kc(self) -> usize {
        PANEL_FLOATS / self.nr()
    }

    /// The depth of each pass of a product over `k` (`k ≥ 1`): as few passes as
    /// [`Self::kc`] allows, of equal depth, so that no pass is a short remainder
    /// (whose loads and stores of the output would cost as much as a full pass's).
    pub(crate) fn k_step(self, k: usize) -> usize {
        k.div_ceil(k.div_ceil(self.kc()).max(1)).max(1)
    }

    /// Packs rows `0..rows` (`rows ≤ mr()`), columns `k0..k0 + kc` of the row-major `a`
    /// (row stride `lda`) into `dst` as one tile, `[kc][mr()]`, zero past `rows`.
    ///
    /// # Panics
    /// If `a` does not hold `rows` rows of `k0 + kc` columns at stride `lda`, or `dst`
    /// is shorter than `kc · mr()`. With `round`, every value is rounded to bf16
    /// ([`crate::round_bf16`]).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn pack_tile(
        self,
        a: &[f32],
        lda: usize,
        rows: usize,
        k0: usize,
        kc: usize,
        dst: &mut [f32],
        round: bool,
    ) {
        match self {
            Tile::Avx512 => pack::<12>(a, lda, rows, k0, kc, dst),
            Tile::Avx2 => pack::<6>(a, lda, rows, k0, kc, dst),
            Tile::Portable => pack::<4>(a, lda, rows, k0, kc, dst),
        }
        if round {
            super::round_slice(&mut dst[..kc * self.mr()]);
        }
    }

    /// Packs rows `0..rows` (`rows ≤ nr()`), columns `0..kc` of the row-major `a` as
    /// one panel of their transpose (`dst [kc][nr]`, zero past `rows`): the panel
    /// layout of [`Self::pack_tile`] for `nr()` rows.
    ///
    /// # Panics
    /// As [`Self::pack_tile`].
    pub(crate) fn pack_transposed_panel(
        self,
        a: &[f32],
        lda: usize,
        rows: usize,
        kc: usize,
        dst: &mut [f32],
    ) {
        match self {
            Tile::Avx512 => pack::<32>(a, lda, rows, 0, kc, dst),
            Tile::Avx2 => pack::<16>(a, lda, rows, 0, kc, dst),
            Tile::Portable => pack::<8>(a, lda, rows, 0, kc, dst),
        }
    }

    /// `C[rows × ncols] (+)= tile · panel`: accumulates into `C` when `accumulate`,
    /// else overwrites it.
    ///
    /// # Safety
    /// `a` must cover one packed tile of `kc` steps (`kc · mr()` elements), `panel`
    /// `kc · nr()` elements, `c` `rows` rows of `ncols` elements at stride `ldc`;
    /// `rows ≤ mr()`, `ncols ≤ nr()`; the CPU must support the family's instructions
    /// (as [`Tile::detect`] guarantees).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) unsafe fn run(
        self,
        kc: usize,
        a: *const f32,
        panel: *const f32,
        c: *mut f32,
        ldc: usize,
        rows: usize,
        ncols: usize,
        accumulate: bool,
    ) {
        debug_assert!(rows <= self.mr() && ncols <= self.nr());
        // SAFETY: forwarded from the caller.
        unsafe {
            match self {
                #[cfg(target_arch = "x86_64")]
                Tile::Avx512 => avx512(kc, a, panel, c, ldc, rows, ncols, accumulate),
                #[cfg(target_arch = "x86_64")]
                Tile::Avx2 => avx2(kc, a, panel, c, ldc, rows, ncols, accumulate),
                _ => portable(kc, a, panel, c, ldc, rows, ncols, accumulate),
            }
        }
    }
}

/// [`Tile::pack_tile`] for tiles of `MR` rows: one pass over `k` writing each step's
/// `MR` values contiguously, every row read sequentially.
fn pack<const MR: usize>(
    a: &[f32],
    lda: usize,
    rows: usize,
    k0: usize,
    kc: usize,
    dst: &mut [f32],
) {
    assert!(
        rows <= MR && dst.len() >= kc * MR,
        "tile of {rows} rows into {MR}"
    );
    if rows < MR {
        dst[..kc * MR].fill(0.0);
    }
    if rows == 0 || kc == 0 {
        return;
    }
    assert!(
        a.len() >= (rows - 1) * lda + k0 + kc,
        "a too short for the tile"
    );
    if rows == MR {
        // SAFETY: `a` holds `MR` rows of `k0 + kc` columns at stride `lda` (checked
        // above) and `dst` `kc · MR` elements.
        unsafe { pack_full::<MR>(a.as_ptr().add(k0), lda, kc, dst.as_mut_ptr()) };
    } else {
        for r in 0..rows {
            let src = &a[r * lda + k0..r * lda + k0 + kc];
            for (k, &v) in src.iter().enumerate() {
                dst[k * MR + r] = v;
            }
        }
    }
}

/// The full-tile case of [`pack`].
///
/// # Safety
/// `a` must hold `MR` rows of `kc` elements at stride `lda`, `dst` `kc · MR`.
#[inline(always)]
unsafe fn pack_full<const MR: usize>(a: *const f32, lda: usize, kc: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if cpu_level() >= CpuLevel::Avx2 {
        // SAFETY: the caller's extents; the CPU has AVX2.
        return unsafe { pack_full_avx2::<MR>(a, lda, kc, dst) };
    }
    // SAFETY: the caller's extents.
    unsafe { pack_full_scalar::<MR>(a, lda, kc, dst) }
}

/// [`pack_full`] eight steps at a time: blocks of 8 rows × 8 steps transposed in
/// registers. From L1 (`pack_rate` below, Zen 3) 3-4x faster than the scalar loop
/// for 8 rows and more (the attention's query panels, AVX-512's tiles), 2x for 4,
/// as fast for AVX2's 6.
///
/// # Safety
/// As [`pack_full`]; the CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pack_full_avx2<const MR: usize>(a: *const f32, lda: usize, kc: usize, dst: *mut f32) {
    use super::transpose::{store_lanes, transpose_8x8};
    use std::arch::x86_64::_mm256_loadu_ps;
    let whole = kc / 8 * 8;
    // SAFETY (whole body): rows `r0..r0 + rows` and steps `< kc` are in `a`, steps
    // `< kc` of `dst` hold `MR` values (caller).
    unsafe {
        for r0 in (0..MR).step_by(8) {
            let rows = (MR - r0).min(8);
            // the lanes past the tile's rows repeat its last row and are not stored
            let src: [*const f32; 8] = std::array::from_fn(|i| a.add((r0 + i.min(rows - 1)) * lda));
            for k0 in (0..whole).step_by(8) {
                let steps = transpose_8x8(src.map(|row| _mm256_loadu_ps(row.add(k0))));
                for (j, step) in steps.into_iter().enumerate() {
                    store_lanes(dst.add((k0 + j) * MR + r0), step, rows);
                }
            }
        }
        pack_full_scalar::<MR>(a.add(whole), lda, kc - whole, dst.add(whole * MR));
    }
}

/// [`pack_full`] one value at a time.
///
/// # Safety
/// As [`pack_full`].
#[inline(always)]
unsafe fn pack_full_scalar<const MR: usize>(a: *const f32, lda: usize, kc: usize, dst: *mut f32) {
    let mut rows = [a; MR];
    for (r, p) in rows.iter_mut().enumerate() {
        // SAFETY: row `r` is in bounds (caller).
        *p = unsafe { a.add(r * lda) };
    }
    for k in 0..kc {
        for (r, p) in rows.iter().enumerate() {
            // SAFETY: `k < kc` of row `r`, and step `k` of `dst` (caller).
            unsafe { *dst.add(k * MR + r) = *p.add(k) };
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn avx512(
    kc: usize,
    a: *const f32,
    panel: *const f32,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    ncols: usize,
    accumulate: bool,
) {
    use std::arch::x86_64::*;
    const MR: usize = 12;
    const NR: usize = 32;
    // SAFETY (whole body): the caller guarantees the extents of `a`, `panel`, `c`.
    unsafe {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        let mut b = panel;
        let mut ap = a;
        for _ in 0..kc {
            let b0 = _mm512_loadu_ps(b);
            let b1 = _mm512_loadu_ps(b.add(16));
            for (r, acc) in acc.iter_mut().enumerate() {
                let x = _mm512_set1_ps(*ap.add(r));
                acc[0] = _mm512_fmadd_ps(x, b0, acc[0]);
                acc[1] = _mm512_fmadd_ps(x, b1, acc[1]);
            }
            b = b.add(NR);
            ap = ap.add(MR);
        }
        let m0: __mmask16 = if ncols >= 16 {
            0xffff
        } else {
            ((1u32 << ncols) - 1) as u16
        };
        let m1: __mmask16 = if ncols >= 32 {
            0xffff
        } else if ncols > 16 {
            ((1u32 << (ncols - 16)) - 1) as u16
        } else {
            0
        };
        for (r, acc) in acc.iter().enumerate().take(rows) {
            let row = c.add(r * ldc);
            let (mut v0, mut v1) = (acc[0], acc[1]);
            if accumulate {
                v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, row));
                v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, row.add(16)));
            }
            _mm512_mask_storeu_ps(row, m0, v0);
            _mm512_mask_storeu_ps(row.add(16), m1, v1);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn avx2(
    kc: usize,
    a: *const f32,
    panel: *const f32,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    ncols: usize,
    accumulate: bool,
) {
    use std::arch::x86_64::*;
    const MR: usize = 6;
    const NR: usize = 16;
    // SAFETY (whole body): the caller guarantees the extents of `a`, `panel`, `c`.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); 2]; MR];
        let mut b = panel;
        let mut ap = a;
        for _ in 0..kc {
            let b0 = _mm256_loadu_ps(b);
            let b1 = _mm256_loadu_ps(b.add(8));
            for (r, acc) in acc.iter_mut().enumerate() {
                let x = _mm256_set1_ps(*ap.add(r));
                acc[0] = _mm256_fmadd_ps(x, b0, acc[0]);
                acc[1] = _mm256_fmadd_ps(x, b1, acc[1]);
            }
            b = b.add(NR);
            ap = ap.add(MR);
        }
        for (r, acc) in acc.iter().enumerate().take(rows) {
            let row = c.add(r * ldc);
            if ncols == NR {
                let (mut v0, mut v1) = (acc[0], acc[1]);
                if accumulate {
                    v0 = _mm256_add_ps(v0, _mm256_loadu_ps(row));
                    v1 = _mm256_add_ps(v1, _mm256_loadu_ps(row.add(8)));
                }
                _mm256_storeu_ps(row, v0);
                _mm256_storeu_ps(row.add(8), v1);
            } else {
                let mut tmp = [0f32; NR];
                _mm256_storeu_ps(tmp.as_mut_ptr(), acc[0]);
                _mm256_storeu_ps(tmp.as_mut_ptr().add(8), acc[1]);
                for (j, v) in tmp.iter().take(ncols).enumerate() {
                    let dst = row.add(j);
                    *dst = if accumulate { *dst + v } else { *v };
                }
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
unsafe fn portable(
    kc: usize,
    a: *const f32,
    panel: *const f32,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    ncols: usize,
    accumulate: bool,
) {
    const MR: usize = 4;
    const NR: usize = 8;
    let mut acc = [[0f32; NR]; MR];
    // SAFETY (whole body): the caller guarantees the extents of `a`, `panel`, `c`.
    unsafe {
        for k in 0..kc {
            let b = std::slice::from_raw_parts(panel.add(k * NR), NR);
            let x = std::slice::from_raw_parts(a.add(k * MR), MR);
            for (acc, &x) in acc.iter_mut().zip(x) {
                for (o, &bv) in acc.iter_mut().zip(b) {
                    *o += x * bv;
                }
            }
        }
        for (r, acc) in acc.iter().enumerate().take(rows) {
            for (j, v) in acc.iter().take(ncols).enumerate() {
                let dst = c.add(r * ldc + j);
                *dst = if accumulate { *dst + v } else { *v };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The passes over `k` are as few as the deepest pass allows and differ in depth
    /// by less than one step per pass (no short remainder).
    #[test]
    fn passes_over_k_are_few_and_even() {
        for tile in [Tile::Avx512, Tile::Avx2, Tile::Portable] {
            assert_eq!(tile.kc() * tile.nr(), PANEL_FLOATS);
            for k in 1..3000 {
                let step = tile.k_step(k);
                let passes = k.div_ceil(step);
                assert!(step <= tile.kc(), "{tile:?} k {k}: step {step}");
                assert_eq!(passes, k.div_ceil(tile.kc()), "{tile:?} k {k}");
                let last = k - (passes - 1) * step;
                assert!(
                    last + passes > step,
                    "{tile:?} k {k}: last pass {last} of {step}"
                );
            }
        }
        assert_eq!(Tile::Avx2.k_step(576), 192);
        assert_eq!(Tile::Avx512.k_step(144), 72);
    }

    /// Every family packs every tile shape (full, partial, empty; steps not a multiple
    /// of 8; an offset into the rows) as the definition says.
    #[test]
    fn tiles_pack_as_defined() {
        let (lda, m) = (45, 13);
        let a: Vec<f32> = (0..m * lda).map(|i| i as f32 * 0.5 - 7.0).collect();
        for tile in Tile::supported() {
            let mr = tile.mr();
            for (rows, k0, kc) in [
                (mr, 0, 40),
                (mr, 3, 29),
                (mr, 0, 7),
                (mr, 44, 1),
                (mr - 1, 5, 17),
                (1, 0, 9),
                (0, 2, 4),
                (mr, 0, 0),
            ] {
                let mut dst = vec![f32::NAN; kc * mr + 3];
                tile.pack_tile(&a, lda, rows, k0, kc, &mut dst, false);
                for k in 0..kc {
                    for r in 0..mr {
                        let want = if r < rows { a[r * lda + k0 + k] } else { 0.0 };
                        assert_eq!(
                            dst[k * mr + r],
                            want,
                            "{tile:?} {rows}x[{k0}..+{kc}] at k {k} row {r}"
                        );
                    }
                }
                assert!(
                    dst[kc * mr..].iter().all(|v| v.is_nan()),
                    "{tile:?} wrote past the tile"
                );
            }
        }
    }

    /// `f::<MR>()` for every tile and panel width of the families (4, 6, 8, 12, 16, 32).
    macro_rules! every_width {
        ($f:ident) => {
            $f::<4>();
            $f::<6>();
            $f::<8>();
            $f::<12>();
            $f::<16>();
            $f::<32>();
        };
    }

    /// [`pack_full`]'s two ways, the vector one where the CPU has it.
    type PackFull = unsafe fn(*const f32, usize, usize, *mut f32);
    fn full_pack_paths<const MR: usize>() -> Vec<(&'static str, PackFull)> {
        let scalar: (&str, PackFull) = ("scalar", pack_full_scalar::<MR>);
        #[cfg(target_arch = "x86_64")]
        if cpu_level() >= CpuLevel::Avx2 {
            return vec![scalar, ("avx2", pack_full_avx2::<MR>)];
        }
        vec![scalar]
    }

    /// Full tiles of every width the families use, on the vector path where the CPU
    /// has it and on the scalar one, step counts around multiples of 8.
    #[test]
    fn full_tiles_pack_on_both_paths() {
        fn check<const MR: usize>() {
            let lda = 75;
            let a: Vec<f32> = (0..MR * lda).map(|i| i as f32 * 0.25 - 3.0).collect();
            for (k0, kc) in [(0, 64), (3, 17), (0, 8), (10, 7), (0, 1), (1, 72)] {
                for (name, pack) in full_pack_paths::<MR>() {
                    let mut dst = vec![f32::NAN; kc * MR + 5];
                    // SAFETY: `a` holds MR rows of k0 + kc values at lda, `dst` kc · MR;
                    // the AVX2 path only where the CPU has it.
                    unsafe { pack(a[k0..].as_ptr(), lda, kc, dst.as_mut_ptr()) };
                    for k in 0..kc {
                        for r in 0..MR {
                            assert_eq!(
                                dst[k * MR + r],
                                a[r * lda + k0 + k],
                                "{name} {MR} rows, {kc} steps from {k0}: step {k} row {r}"
                            );
                        }
                    }
                    assert!(
                        dst[kc * MR..].iter().all(|v| v.is_nan()),
                        "{name} {MR}: past the tile"
                    );
                }
            }
        }
        every_width!(check);
    }

    /// Single-thread time of packing one full tile of every width, on both paths, from
    /// L1: `cargo test --release -p sam2-nn pack_rate -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn pack_rate() {
        fn run<const MR: usize>() {
            let (lda, kc, reps) = (288, 96, 200_000);
            let a = vec![1.0f32; MR * lda];
            let mut dst = vec![0f32; MR * kc];
            for (name, pack) in full_pack_paths::<MR>() {
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    // SAFETY: the buffers cover the tile; AVX2 only where the CPU has it.
                    unsafe { pack(a.as_ptr(), lda, kc, dst.as_mut_ptr()) };
                    std::hint::black_box(&mut dst);
                }
                let ns = t.elapsed().as_secs_f64() * 1e9 / reps as f64;
                println!("{MR} rows x {kc} steps, {name}: {ns:.1} ns per tile");
            }
        }
        every_width!(run);
    }

    /// Single-thread throughput of a full tile on L1-resident data:
    /// `cargo test --release -p sam2-nn microkernel_rate -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn microkernel_rate() {
        for tile in Tile::supported() {
            let (mr, nr, kc) = (tile.mr(), tile.nr(), 128);
            let a = vec![1.0001f32; mr * kc];
            let b = vec![0.9999f32; kc * nr];
            let mut c = vec![0f32; mr * nr];
            let reps = 200_000;
            let t = std::time::Instant::now();
            for _ in 0..reps {
                // SAFETY: the buffers cover the tile.
                unsafe { tile.run(kc, a.as_ptr(), b.as_ptr(), c.as_mut_ptr(), nr, mr, nr, true) };
            }
            let s = t.elapsed().as_secs_f64();
            let gflops = 2.0 * (mr * nr * kc * reps) as f64 / s / 1e9;
            println!("{tile:?} {mr}x{nr}, kc {kc}: {gflops:.1} GFLOP/s on one thread");
            assert!(c[0].is_finite());
        }
    }
}
