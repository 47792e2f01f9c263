//! Fused attention on CPU (f32): `softmax(scale · q kᵀ) v` computed block by block
//! with an online softmax (Dao et al., "FlashAttention", 2022), never holding more
//! than one `[Q_BLOCK, K_BLOCK]` score block per thread.
//!
//! At a full SAM 2.1 memory bank the cross-attention has 4096 queries over 28,736
//! keys: the whole score matrix would be 470 MB per layer. Here the keys and values
//! are packed once into the microkernel's panels ([`super::microkernel`]); each rayon
//! task takes one block of queries and walks over all keys, the score block and the
//! key block staying in the core's L2 cache, with no allocation, synchronization or
//! tensor bookkeeping inside the loop. Many small groups (Hiera's windows) go several
//! to a task instead, each packed by the task that runs it.

use super::dense_f32;
use super::microkernel::Tile;
use super::round_slice;
use super::softmax::exp_nonpositive;
#[cfg(target_arch = "x86_64")]
use super::softmax::exp_nonpositive_fma_x8;
use crate::Precision;
use candle_core::{bail, Result, Tensor};
use rayon::prelude::*;

/// Queries per task: a multiple of every panel width (32, 16, 8); 4096 / 256 = 16
/// tasks balance two cores.
pub const Q_BLOCK: usize = 256;
/// Keys per block: a multiple of every tile height (12, 6, 4). The block's scores,
/// `[Q_BLOCK, K_BLOCK]` (252 KB), stay in L2.
pub const K_BLOCK: usize = 252;

/// Groups whose keys and values pack into at most this many elements (64 KB) are
/// small: tasks then take several whole groups (the windows of Hiera's first stages).
const SMALL_GROUP_ELEMS: usize = 1 << 14;
/// The work a task of small groups aims at, in FLOP.
const SMALL_TASK_FLOPS: usize = 8 << 20;

/// Shapes of one attention problem; all operands row-major and dense.
#[derive(Debug, Clone, Copy)]
pub struct AttentionDims {
    /// Independent (batch × head) problems.
    pub groups: usize,
    /// Queries per group.
    pub queries: usize,
    /// Keys (and values) per group.
    pub keys: usize,
    /// Query/key width.
    pub head_dim: usize,
    /// Value (and output) width.
    pub value_dim: usize,
}

/// Where one operand's rows lie in its slice: row `i` of group `g` (batch `g / heads`,
/// head `g % heads`, see [`AttentionLayout`]) starts at
/// `(g / heads) · batch_stride + (g % heads) · head_stride + i · row_stride`, its
/// values contiguous.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowLayout {
    /// Elements from one batch entry to the next.
    pub batch_stride: usize,
    /// Elements from one head to the next within a row.
    pub head_stride: usize,
    /// Elements from one row to the next.
    pub row_stride: usize,
}

impl RowLayout {
    /// Dense `[G, rows, width]`, one head.
    pub fn dense(rows: usize, width: usize) -> Self {
        Self {
            batch_stride: rows * width,
            head_stride: 0,
            row_stride: width,
        }
    }

    /// Heads side by side in each row, `[B, rows, heads · width]` with rows `row_stride`
    /// apart (a slice of a fused projection, e.g. the queries of `[B, N, 3 · C]`).
    pub fn heads(rows: usize, row_stride: usize, width: usize) -> Self {
        Self {
            batch_stride: rows * row_stride,
            head_stride: width,
            row_stride,
        }
    }

    fn start(&self, group: usize, heads: usize) -> usize {
        (group / heads) * self.batch_stride + (group % heads) * self.head_stride
    }

    /// One past the last element of `groups` groups of `rows` rows of `width`.
    fn extent(&self, groups: usize, heads: usize, rows: usize, width: usize) -> usize {
        if groups == 0 || rows == 0 || width == 0 {
            return 0;
        }
        self.start(groups - 1, heads) + (rows - 1) * self.row_stride + width
    }
}

/// The layouts of an attention's operands; groups are `batch × heads`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionLayout {
    /// Heads per batch entry (1 for dense operands).
    pub heads: usize,
    /// The queries `[Nq, d]` of each group.
    pub q: RowLayout,
    /// The keys `[Nk, d]`.
    pub k: RowLayout,
    /// The values `[Nk, dv]`.
    pub v: RowLayout,
    /// The output `[Nq, dv]`.
    pub out: RowLayout,
}

impl AttentionLayout {
    /// Every operand dense (`q [G, Nq, d]`, `k [G, Nk, d]`, `v [G, Nk, dv]`,
    /// `out [G, Nq, dv]`).
    pub fn dense(dims: AttentionDims) -> Self {
        Self {
            heads: 1,
            q: RowLayout::dense(dims.queries, dims.head_dim),
            k: RowLayout::dense(dims.keys, dims.head_dim),
            v: RowLayout::dense(dims.keys, dims.value_dim),
            out: RowLayout::dense(dims.queries, dims.value_dim),
        }
    }

    /// Panics unless every operand's slice holds its rows.
    pub(crate) fn check(&self, dims: AttentionDims, lens: [usize; 4]) {
        let (groups, nq, nk) = (dims.groups, dims.queries, dims.keys);
        let (d, dv) = (dims.head_dim, dims.value_dim);
        let h = self.heads.max(1);
        assert!(
            self.heads >= 1 && groups % h == 0,
            "groups {groups} for {} heads",
            self.heads
        );
        let needs = [
            ("q", self.q.extent(groups, h, nq, d)),
            ("k", self.k.extent(groups, h, nk, d)),
            ("v", self.v.extent(groups, h, nk, dv)),
            ("out", self.out.extent(groups, h, nq, dv)),
        ];
        for ((what, need), len) in needs.into_iter().zip(lens) {
            assert!(
                len >= need,
                "{what}: {len} elements, its layout needs {need}"
            );
        }
    }

    /// Start of group `g`'s rows of each operand: `(q, k, v, out)`.
    pub(crate) fn starts(&self, g: usize) -> (usize, usize, usize, usize) {
        let h = self.heads;
        (
            self.q.start(g, h),
            self.k.start(g, h),
            self.v.start(g, h),
            self.out.start(g, h),
        )
    }
}

/// `out[g] = softmax(scale · q[g] k[g]ᵀ) v[g]` for `q [G, Nq, d]`, `k [G, Nk, d]`,
/// `v [G, Nk, dv]`, `out [G, Nq, dv]`. Weights below `e^−60` of a row's maximum are
/// flushed to zero (as [`exp_nonpositive`]).
///
/// # Panics
/// If a slice length does not match `dims` (callers check shapes first).
pub fn attention_f32(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
    dims: AttentionDims,
    scale: f32,
) {
    attention_with(
        Tile::detect(),
        q,
        k,
        v,
        out,
        dims,
        AttentionLayout::dense(dims),
        scale,
        Precision::F32,
    )
}

/// One group's keys and values packed as the microkernel's broadcast tiles: keys in
/// tiles of `mr` keys over the `d` channels (`[tile][d][mr]`), values in tiles of
/// `mr` value channels over the keys (`[tile][nk][mr]`), zero past the end.
#[derive(Default)]
struct PackedKeys {
    keys: Vec<f32>,
    values: Vec<f32>,
}

impl PackedKeys {
    /// Packs one group's keys and values into these buffers (reusing their memory):
    /// `k` and `v` start at the group's first row; rows `k_ld` and `v_ld` apart.
    #[allow(clippy::too_many_arguments)]
    fn pack_into(
        &mut self,
        tile: Tile,
        k: &[f32],
        k_ld: usize,
        v: &[f32],
        v_ld: usize,
        (nk, d, dv): (usize, usize, usize),
        round: bool,
    ) {
        let mr = tile.mr();
        let keys = &mut self.keys;
        keys.clear();
        keys.resize(nk.div_ceil(mr) * d * mr, 0.0);
        let pack_keys = |(t, dst): (usize, &mut [f32])| {
            let rows = mr.min(nk - t * mr);
            tile.pack_tile(&k[t * mr * k_ld..], k_ld, rows, 0, d, dst, round);
        };
        let values = &mut self.values;
        values.clear();
        values.resize(dv.div_ceil(mr) * nk * mr, 0.0);
        let pack_values = |(t, dst): (usize, &mut [f32])| {
            let c0 = t * mr;
            let cols = mr.min(dv - c0);
            // copies of a width known to the compiler: a copy call per few values costs
            // more than the copy, an element loop a load and a store per value
            match (cols, mr) {
                // the whole value tiles of AVX2 and of AVX-512
                (6, 6) => copy_steps::<6>(dst, &v[c0..], v_ld),
                (12, 12) => copy_steps::<12>(dst, &v[c0..], v_ld),
                _ => {
                    for (j, step) in dst.chunks_exact_mut(mr).enumerate() {
                        for (d, &x) in step[..cols].iter_mut().zip(&v[j * v_ld + c0..][..cols]) {
                            *d = x;
                        }
                    }
                }
            }
            if round {
                round_slice(dst);
            }
        };
        if nk * (d + dv) >= 1 << 18 {
            keys.par_chunks_mut(d * mr).enumerate().for_each(pack_keys);
            values
                .par_chunks_mut(nk * mr)
                .enumerate()
                .for_each(pack_values);
        } else {
            keys.chunks_mut(d * mr).enumerate().for_each(pack_keys);
            values.chunks_mut(nk * mr).enumerate().for_each(pack_values);
        }
    }
}

/// `dst[j][..N] = src[j · ld..][..N]` for every whole step of `N` values of `dst`.
fn copy_steps<const N: usize>(dst: &mut [f32], src: &[f32], ld: usize) {
    let (steps, _) = dst.as_chunks_mut::<N>();
    for (j, step) in steps.iter_mut().enumerate() {
        *step = src[j * ld..][..N].try_into().expect("N values");
    }
}

/// [`attention_f32`] on the microkernels of `tile` (which the CPU must support).
///
/// The products run transposed so that nothing is packed inside the key loop:
/// `sᵀ [keys, queries] = k · qᵀ` with the keys as broadcast tiles and the task's
/// queries as panels, the softmax down the columns of `sᵀ` (vectorized across the
/// queries), then `outᵀ [dv, queries] += vᵀ · sᵀ` with the values as broadcast tiles
/// and `sᵀ`, already in panel layout, as the panels.
///
/// In [`Precision::Bf16`] the queries, keys, values and softmax weights enter the
/// products rounded to bf16 (the weights after their f32 sum is taken), as
/// PyTorch's CPU flash attention does under autocast.
#[allow(clippy::too_many_arguments)]
fn attention_with(
    tile: Tile,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
    dims: AttentionDims,
    layout: AttentionLayout,
    scale: f32,
    precision: Precision,
) {
    let round = precision == Precision::Bf16;
    let AttentionDims {
        groups,
        queries: nq,
        keys: nk,
        head_dim: d,
        value_dim: dv,
    } = dims;
    layout.check(dims, [q.len(), k.len(), v.len(), out.len()]);
    if groups == 0 || nq == 0 || dv == 0 {
        return;
    }
    super::count_flops(2 * groups * nq * nk * (d + dv));
    let shape = (nk, d, dv);
    let pack_group = |g: usize, packed: &mut PackedKeys| {
        let (_, k0, v0, _) = layout.starts(g);
        packed.pack_into(
            tile,
            &k[k0..],
            layout.k.row_stride,
            &v[v0..],
            layout.v.row_stride,
            shape,
            round,
        )
    };
    let out_ptr = super::SendPtr(out.as_mut_ptr());
    // task `t` with the packed keys of groups `first..first + packed.len()`
    let run_task = |t: usize, packed: &[PackedKeys], first: usize, scratch: &mut Scratch| {
        // SAFETY: the layout was checked above; tasks write disjoint rows (or
        // disjoint heads of rows) of `out`.
        unsafe {
            let task = layout.query_task(t, nq, Q_BLOCK, out_ptr);
            query_block(
                tile,
                &q[task.q_start..],
                layout.q.row_stride,
                &packed[task.group - first],
                task.out,
                task.rows,
                shape,
                scale,
                round,
                scratch,
            )
        };
    };
    if groups > 1 && nq <= Q_BLOCK && nk * (d + dv) <= SMALL_GROUP_ELEMS {
        // many small groups (windows): each task packs and runs a run of whole
        // groups, its keys still in cache, instead of one task per group after a
        // pass that packs them all
        let per_group = 2 * nq * nk * (d + dv);
        let per_task = (SMALL_TASK_FLOPS / per_group.max(1))
            .clamp(1, groups.div_ceil(4 * rayon::current_num_threads()));
        super::for_each_task(
            groups.div_ceil(per_task),
            true,
            |t, (scratch, packed): &mut (Scratch, PackedKeys)| {
                for g in t * per_task..groups.min((t + 1) * per_task) {
                    pack_group(g, packed);
                    // one query block per group: task `g`
                    run_task(g, std::slice::from_ref(packed), g, scratch);
                }
            },
        );
        return;
    }
    let group = |g: usize| {
        let mut packed = PackedKeys::default();
        pack_group(g, &mut packed);
        packed
    };
    let packed: Vec<PackedKeys> = if groups > 1 {
        (0..groups).into_par_iter().map(group).collect()
    } else {
        vec![group(0)]
    };
    // one task per (group, query block); the last block of a group may be short
    super::for_each_task(groups * nq.div_ceil(Q_BLOCK), true, |t, scratch| {
        run_task(t, &packed, 0, scratch)
    });
}

/// Where a task writes its output rows: `dv` values at `first + i · ld` for row `i`.
#[derive(Clone, Copy)]
pub(crate) struct RowsOut {
    pub(crate) first: *mut f32,
    pub(crate) ld: usize,
}

/// One task of an attention: a block of queries of one group.
pub(crate) struct QueryTask {
    pub(crate) group: usize,
    /// Where its first query starts in the queries' slice.
    pub(crate) q_start: usize,
    pub(crate) rows: usize,
    pub(crate) out: RowsOut,
}

impl AttentionLayout {
    /// Task `t` of the attention when every group's `queries` run in blocks of
    /// `block` (the last one short), `out` the output's first element.
    ///
    /// # Safety
    /// [`Self::check`] has passed for the output slice at `out`.
    pub(crate) unsafe fn query_task(
        &self,
        t: usize,
        queries: usize,
        block: usize,
        out: super::SendPtr,
    ) -> QueryTask {
        let blocks = queries.div_ceil(block);
        let (g, start) = (t / blocks, t % blocks * block);
        let (q0, _, _, o0) = self.starts(g);
        QueryTask {
            group: g,
            q_start: q0 + start * self.q.row_stride,
            rows: block.min(queries - start),
            out: RowsOut {
                // SAFETY: the output layout was checked against the slice (caller).
                first: unsafe { out.get().add(o0 + start * self.out.row_stride) },
                ld: self.out.row_stride,
            },
        }
    }
}

impl RowsOut {
    /// Row `i`, `width` values.
    ///
    /// # Safety
    /// The row must be inside the output and written by this task only.
    pub(crate) unsafe fn row<'a>(self, i: usize, width: usize) -> &'a mut [f32] {
        // SAFETY: caller.
        unsafe { std::slice::from_raw_parts_mut(self.first.add(i * self.ld), width) }
    }
}

/// Per-thread buffers, reused across the tasks a thread runs.
#[derive(Default)]
struct Scratch {
    /// The query block as panels, `[panel][d][nr]`.
    queries: Vec<f32>,
    /// A key block's `sᵀ` as panels, `[panel][K_BLOCK][nr]`.
    scores: Vec<f32>,
    /// `outᵀ` as panels, `[panel][dv][nr]`.
    acc: Vec<f32>,
    max: Vec<f32>,
    sum: Vec<f32>,
}

/// One block of `rows` queries over all keys: `out [rows, dv]`.
#[allow(clippy::too_many_arguments)]
///
/// # Safety
/// `out`'s `rows` rows of `dv` are this task's (`q`'s rows are `q_ld` apart).
unsafe fn query_block(
    tile: Tile,
    q: &[f32],
    q_ld: usize,
    packed: &PackedKeys,
    out: RowsOut,
    rows: usize,
    (nk, d, dv): (usize, usize, usize),
    scale: f32,
    round: bool,
    s: &mut Scratch,
) {
    let (mr, nr) = (tile.mr(), tile.nr());
    let panels = rows.div_ceil(nr);
    let width = panels * nr;
    // qᵀ panels: element (channel c, query i) of panel p at [p][c][i - p·nr]
    s.queries.resize(panels * d * nr, 0.0);
    for (p, dst) in s.queries.chunks_exact_mut(d * nr).enumerate() {
        tile.pack_transposed_panel(&q[p * nr * q_ld..], q_ld, nr.min(rows - p * nr), d, dst);
    }
    if round {
        round_slice(&mut s.queries);
    }
    let kb_max = K_BLOCK.min(nk);
    s.scores.resize(panels * kb_max * nr, 0.0);
    s.acc.clear();
    s.acc.resize(panels * dv * nr, 0.0);
    s.max.clear();
    s.max.resize(width, f32::NEG_INFINITY);
    s.sum.clear();
    s.sum.resize(width, 0.0);
    let mut j = 0;
    while j < nk {
        let kl = K_BLOCK.min(nk - j);
        let key_tiles = kl.div_ceil(mr);
        // sᵀ [kl, queries] = k[j..j + kl] · qᵀ, panel by panel
        for (p, sp) in s.scores.chunks_exact_mut(kb_max * nr).enumerate() {
            // every lane of a panel is computed (past `rows` the queries are zero), so
            // that no lane holds stale values
            let ncols = nr;
            let qk_step = tile.k_step(d);
            for kb in (0..d).step_by(qk_step) {
                let kc = qk_step.min(d - kb);
                let panel = s.queries[(p * d + kb) * nr..].as_ptr();
                for t in 0..key_tiles {
                    let kt = j / mr + t;
                    let keys = mr.min(kl - t * mr);
                    // SAFETY: key tile `kt` holds `d` steps (`j` is a multiple of the
                    // tile height), the query panel `d` rows from `kb`, and
                    // `sp [kl, nr]` rows `t·mr..t·mr + keys`.
                    unsafe {
                        tile.run(
                            kc,
                            packed.keys[(kt * d + kb) * mr..].as_ptr(),
                            panel,
                            sp.as_mut_ptr().add(t * mr * nr),
                            nr,
                            keys,
                            ncols,
                            kb > 0,
                        );
                    }
                }
            }
            let acc = &mut s.acc[p * dv * nr..(p + 1) * dv * nr];
            let lanes = p * nr..(p + 1) * nr;
            online_softmax(
                tile,
                &mut sp[..kl * nr],
                nr,
                scale,
                &mut s.max[lanes.clone()],
                &mut s.sum[lanes],
                acc,
            );
            if round {
                round_slice(&mut sp[..kl * nr]);
            }
            // outᵀ [dv, queries] += vᵀ[:, j..j + kl] · sᵀ
            let value_tiles = dv.div_ceil(mr);
            let pv_step = tile.k_step(kl);
            for kb in (0..kl).step_by(pv_step) {
                let kc = pv_step.min(kl - kb);
                let panel = sp[kb * nr..].as_ptr();
                for u in 0..value_tiles {
                    let chans = mr.min(dv - u * mr);
                    // SAFETY: value tile `u` holds every key's step, the weights panel
                    // `kl` rows, `acc [dv, nr]` rows `u·mr..u·mr + chans`.
                    unsafe {
                        tile.run(
                            kc,
                            packed.values[(u * nk + j + kb) * mr..].as_ptr(),
                            panel,
                            acc.as_mut_ptr().add(u * mr * nr),
                            nr,
                            chans,
                            ncols,
                            true,
                        );
                    }
                }
            }
        }
        j += kl;
    }
    match tile {
        // SAFETY: these tiles run only where the CPU has AVX2; their panels are whole
        // vectors; the rows are this task's (caller).
        #[cfg(target_arch = "x86_64")]
        Tile::Avx2 | Tile::Avx512 => unsafe { write_rows_avx2(&s.acc, &s.sum, nr, dv, rows, out) },
        // SAFETY: as above.
        _ => unsafe { write_rows(&s.acc, &s.sum, nr, dv, rows, out) },
    }
}

/// Rows `0..rows` of the output from the panels `acc [panel][dv][nr]` (`outᵀ`), each
/// divided by its softmax sum.
///
/// # Safety
/// The rows of `out` must be this task's; `acc` and `sum` must cover their panels.
unsafe fn write_rows(acc: &[f32], sum: &[f32], nr: usize, dv: usize, rows: usize, out: RowsOut) {
    for (i, &total) in sum.iter().enumerate().take(rows) {
        // SAFETY: row `i` is this task's (caller).
        let o = unsafe { out.row(i, dv) };
        let (p, lane) = (i / nr, i % nr);
        let inv = 1.0 / total;
        let acc = &acc[p * dv * nr..(p + 1) * dv * nr];
        for (c, x) in o.iter_mut().enumerate() {
            *x = acc[c * nr + lane] * inv;
        }
    }
}

/// [`write_rows`] for rows `0..rows` in blocks of 8 rows × 8 channels transposed in
/// registers (the same values).
///
/// # Safety
/// As [`write_rows`]; the CPU must have AVX2 and `nr` be a multiple of 8.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn write_rows_avx2(
    acc: &[f32],
    sum: &[f32],
    nr: usize,
    dv: usize,
    rows: usize,
    out: RowsOut,
) {
    use super::transpose::transpose_8x8;
    use std::arch::x86_64::*;
    assert!(nr.is_multiple_of(8) && sum.len() >= rows.next_multiple_of(8));
    let whole = dv / 8 * 8;
    for i0 in (0..rows).step_by(8) {
        let n = 8.min(rows - i0);
        // the 8 rows are lanes `lane0..lane0 + 8` of one panel
        let (p, lane0) = (i0 / nr, i0 % nr);
        let panel = &acc[p * dv * nr..(p + 1) * dv * nr];
        let inv: [f32; 8] = std::array::from_fn(|t| 1.0 / sum[i0 + t]);
        for c0 in (0..whole).step_by(8) {
            let src: [__m256; 8] = std::array::from_fn(|j| {
                let at = &panel[(c0 + j) * nr + lane0..][..8];
                // SAFETY: `at` holds 8 values.
                unsafe { _mm256_loadu_ps(at.as_ptr()) }
            });
            for (t, row) in transpose_8x8(src).into_iter().take(n).enumerate() {
                // SAFETY: row `i0 + t < rows` is this task's (caller), `c0 + 8 ≤ dv`.
                unsafe {
                    let o = out.row(i0 + t, dv);
                    _mm256_storeu_ps(
                        o[c0..].as_mut_ptr(),
                        _mm256_mul_ps(row, _mm256_set1_ps(inv[t])),
                    );
                }
            }
        }
        if whole < dv {
            for (t, &inv) in inv.iter().enumerate().take(n) {
                // SAFETY: as above.
                let o = unsafe { out.row(i0 + t, dv) };
                for (c, x) in o.iter_mut().enumerate().skip(whole) {
                    *x = panel[c * nr + lane0 + t] * inv;
                }
            }
        }
    }
}

/// [`online_softmax_panel`] with the exponential of `tile`'s instruction set: fused
/// multiply-adds where the products have them (AVX2 and AVX-512 tiles).
fn online_softmax(
    tile: Tile,
    scores: &mut [f32],
    nr: usize,
    scale: f32,
    max: &mut [f32],
    sum: &mut [f32],
    acc: &mut [f32],
) {
    match tile {
        // SAFETY: these tiles run only where the CPU has AVX2 and FMA.
        #[cfg(target_arch = "x86_64")]
        Tile::Avx2 | Tile::Avx512 => unsafe {
            online_softmax_panel_fma(scores, nr, scale, max, sum, acc)
        },
        _ => online_softmax_panel(scores, nr, scale, max, sum, acc),
    }
}

/// [`online_softmax_panel`] on AVX2 with [`exp_nonpositive_fma_x8`].
///
/// # Safety
/// The CPU must have AVX2 and FMA; `nr` must be a multiple of 8, `scores` whole rows
/// of `nr`, `max` and `sum` `nr` long and `acc` whole rows of `nr`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn online_softmax_panel_fma(
    scores: &mut [f32],
    nr: usize,
    scale: f32,
    max: &mut [f32],
    sum: &mut [f32],
    acc: &mut [f32],
) {
    use std::arch::x86_64::*;
    assert!(nr.is_multiple_of(8) && max.len() >= nr && sum.len() >= nr);
    let minus_inf = _mm256_set1_ps(f32::NEG_INFINITY);
    let scale_v = _mm256_set1_ps(scale);
    // SAFETY (whole body): every access is to lanes `lane0..lane0 + 8 ≤ nr` of a row
    // of `nr` (the chunks) or of `max` / `sum`.
    unsafe {
        for lane0 in (0..nr).step_by(8) {
            let mut block = minus_inf;
            for row in scores.chunks_exact(nr) {
                block = _mm256_max_ps(block, _mm256_loadu_ps(row.as_ptr().add(lane0)));
            }
            let m_old = _mm256_loadu_ps(max.as_ptr().add(lane0));
            let m_new = _mm256_max_ps(_mm256_mul_ps(block, scale_v), m_old);
            _mm256_storeu_ps(max.as_mut_ptr().add(lane0), m_new);
            // lanes whose maximum rose from a finite one rescale by e^{m_old − m_new}
            let rose = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(m_new, m_old),
                _mm256_cmp_ps::<_CMP_NEQ_OQ>(m_old, minus_inf),
            );
            if _mm256_movemask_ps(rose) != 0 {
                let corr = _mm256_blendv_ps(
                    _mm256_set1_ps(1.0),
                    exp_nonpositive_fma_x8(_mm256_sub_ps(m_old, m_new)),
                    rose,
                );
                let s = sum.as_mut_ptr().add(lane0);
                _mm256_storeu_ps(s, _mm256_mul_ps(_mm256_loadu_ps(s), corr));
                for row in acc.chunks_exact_mut(nr) {
                    let x = row.as_mut_ptr().add(lane0);
                    _mm256_storeu_ps(x, _mm256_mul_ps(_mm256_loadu_ps(x), corr));
                }
            }
            // two running sums, so that the additions do not wait on each other
            let mut totals = [_mm256_setzero_ps(); 2];
            for (i, row) in scores.chunks_exact_mut(nr).enumerate() {
                let v = row.as_mut_ptr().add(lane0);
                let e = exp_nonpositive_fma_x8(_mm256_fmsub_ps(_mm256_loadu_ps(v), scale_v, m_new));
                _mm256_storeu_ps(v, e);
                totals[i % 2] = _mm256_add_ps(totals[i % 2], e);
            }
            let s = sum.as_mut_ptr().add(lane0);
            let total = _mm256_add_ps(totals[0], totals[1]);
            _mm256_storeu_ps(s, _mm256_add_ps(_mm256_loadu_ps(s), total));
        }
    }
}

crate::multiversion! {
    /// One key block of the online softmax on a panel of `nr` queries: `scores`
    /// `[kl, nr]` (a column per query). Per query, raises the running maximum `max`
    /// (in units of `scale · score`) to include this block, rescales the running sum
    /// and the query's column of the accumulator `acc [dv, nr]` by `e^{m_old − m_new}`,
    /// and overwrites the scores with `e^{scale · s − m_new}`, adding them to the sum.
    fn online_softmax_panel(
        scores: &mut [f32],
        nr: usize,
        scale: f32,
        max: &mut [f32],
        sum: &mut [f32],
        acc: &mut [f32],
    ) {
        // lanes of 8 queries, so that each loop is one vector operation wide
        for lane0 in (0..nr).step_by(8) {
            let mut m_new = [0f32; 8];
            let mut block = [f32::NEG_INFINITY; 8];
            for row in scores.chunks_exact(nr) {
                for (b, &v) in block.iter_mut().zip(&row[lane0..lane0 + 8]) {
                    *b = if v > *b { v } else { *b };
                }
            }
            let mut corr = [1f32; 8];
            let mut rescale = false;
            for i in 0..8 {
                let m = max[lane0 + i];
                m_new[i] = m.max(block[i] * scale);
                if m_new[i] > m && m != f32::NEG_INFINITY {
                    corr[i] = exp_nonpositive(m - m_new[i]);
                    rescale = true;
                }
                max[lane0 + i] = m_new[i];
            }
            if rescale {
                for i in 0..8 {
                    sum[lane0 + i] *= corr[i];
                }
                for row in acc.chunks_exact_mut(nr) {
                    for (x, c) in row[lane0..lane0 + 8].iter_mut().zip(&corr) {
                        *x *= c;
                    }
                }
            }
            let mut total = [0f32; 8];
            for row in scores.chunks_exact_mut(nr) {
                for ((v, t), m) in row[lane0..lane0 + 8].iter_mut().zip(&mut total).zip(&m_new) {
                    *v = exp_nonpositive(*v * scale - m);
                    *t += *v;
                }
            }
            for i in 0..8 {
                sum[lane0 + i] += total[i];
            }
        }
    }
}

/// [`attention_f32`] on candle tensors: `q [..., Nq, d]`, `k [..., Nk, d]`,
/// `v [..., Nk, dv]` with the same leading (batch, head, window) dims, any layout
/// (copied to dense where needed) → `[..., Nq, dv]`. `None` unless all three are f32
/// on the CPU.
pub(crate) fn attention_cpu(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    scale: f64,
) -> Result<Option<Tensor>> {
    if !super::dispatch::uses_kernels(&[q, k, v]) {
        return Ok(None);
    }
    let rank = q.rank();
    let (Some((lead, nq, d)), Some((k_lead, nk, kd)), Some((v_lead, vn, dv))) =
        (split(q, rank), split(k, rank), split(v, rank))
    else {
        bail!(
            "attention: q, k, v of one rank >= 2 expected, found {:?}, {:?}, {:?}",
            q.dims(),
            k.dims(),
            v.dims()
        )
    };
    if k_lead != lead || v_lead != lead || kd != d || vn != nk || nk == 0 {
        bail!(
            "attention keys and values: expected k [{lead:?}, Nk > 0, {d}] and v [{lead:?}, Nk, dv], found {:?} and {:?}",
            k.dims(),
            v.dims()
        )
    }
    let dims = AttentionDims {
        groups: lead.iter().product(),
        queries: nq,
        keys: nk,
        head_dim: d,
        value_dim: dv,
    };
    let (q, k, v) = (q.contiguous()?, k.contiguous()?, v.contiguous()?);
    let mut out = crate::kernels::output_buffer(dims.groups * nq * dv);
    {
        let (qs, ql) = q.storage_and_layout();
        let (ks, kl) = k.storage_and_layout();
        let (vs, vl) = v.storage_and_layout();
        let (qd, kd, vd) = (
            dense_f32(&qs, ql)?,
            dense_f32(&ks, kl)?,
            dense_f32(&vs, vl)?,
        );
        attention_slices(
            qd,
            kd,
            vd,
            &mut out,
            dims,
            AttentionLayout::dense(dims),
            scale,
        );
    }
    finish(out, lead, nq, dv, q.device())
}

/// Multi-head attention on `q [B, Nq, heads · d]`, `k [B, Nk, heads · d]`,
/// `v [B, Nk, heads · dv]` (head `h` in columns `h·d..(h + 1)·d`), whose rows may lie
/// apart (a `narrow` of a fused projection): `out [B, Nq, heads · dv]`, no copy of the
/// operands into `[B, heads, N, d]`. `None` where the kernels do not run it.
pub(crate) fn attention_heads_cpu(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    scale: f64,
) -> Result<Option<Tensor>> {
    if !super::dispatch::uses_kernels(&[q, k, v]) {
        return Ok(None);
    }
    let (b, nq, cq) = q.dims3()?;
    let (kb, nk, ck) = k.dims3()?;
    let (vb, vn, cv) = v.dims3()?;
    if heads == 0
        || kb != b
        || vb != b
        || vn != nk
        || nk == 0
        || ck != cq
        || cq % heads != 0
        || cv % heads != 0
    {
        bail!(
            "attention over {heads} heads: expected q [B, Nq, heads·d], k [B, Nk > 0, heads·d], v [B, Nk, heads·dv], found {:?}, {:?}, {:?}",
            q.dims(),
            k.dims(),
            v.dims()
        )
    }
    let (d, dv) = (cq / heads, cv / heads);
    // rows may be strided, their values must be contiguous
    let rows_dense = |t: &Tensor| -> Result<Tensor> {
        if t.stride()[2] == 1 || t.dim(2)? == 1 {
            Ok(t.clone())
        } else {
            t.contiguous()
        }
    };
    let (q, k, v) = (rows_dense(q)?, rows_dense(k)?, rows_dense(v)?);
    let layout_of = |t: &Tensor, width: usize| RowLayout {
        batch_stride: t.stride()[0],
        head_stride: width,
        row_stride: t.stride()[1],
    };
    let dims = AttentionDims {
        groups: b * heads,
        queries: nq,
        keys: nk,
        head_dim: d,
        value_dim: dv,
    };
    let layout = AttentionLayout {
        heads,
        q: layout_of(&q, d),
        k: layout_of(&k, d),
        v: layout_of(&v, dv),
        out: RowLayout::heads(nq, cv, dv),
    };
    let mut out = crate::kernels::output_buffer(b * nq * cv);
    {
        let (qs, ql) = q.storage_and_layout();
        let (ks, kl) = k.storage_and_layout();
        let (vs, vl) = v.storage_and_layout();
        let (qd, kd, vd) = (
            host_f32_from(&qs, ql)?,
            host_f32_from(&ks, kl)?,
            host_f32_from(&vs, vl)?,
        );
        attention_slices(qd, kd, vd, &mut out, dims, layout, scale);
    }
    Ok(Some(Tensor::from_vec(out, (b, nq, cv), q.device())?))
}

/// A CPU f32 tensor's elements from its first one on (its layout says which are its).
fn host_f32_from<'a>(
    storage: &'a candle_core::Storage,
    layout: &candle_core::Layout,
) -> Result<&'a [f32]> {
    match storage {
        candle_core::Storage::Cpu(candle_core::CpuStorage::F32(data)) => {
            Ok(&data[layout.start_offset()..])
        }
        _ => bail!("attention operand: not an f32 CPU tensor"),
    }
}

/// The attention of `dims` on slices laid out as `layout`, in the current precision:
/// bf16 on AMX / AVX512-BF16 where the CPU has them, the f32 microkernels otherwise.
fn attention_slices(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
    dims: AttentionDims,
    layout: AttentionLayout,
    scale: f64,
) {
    let precision = crate::current_precision();
    #[cfg(target_arch = "x86_64")]
    if let (Precision::Bf16, Some(kernel)) = (precision, super::bf16::Bf16Kernel::detect()) {
        if dims.head_dim * dims.queries * dims.value_dim * dims.groups > 0 {
            super::count_flops(
                2 * dims.groups * dims.queries * dims.keys * (dims.head_dim + dims.value_dim),
            );
            // SAFETY: `detect` names a kernel the CPU supports; the callers checked the
            // shapes (`keys > 0`) and the kernel checks the slices against the layout.
            unsafe { super::bf16::attention(kernel, q, k, v, out, dims, layout, scale as f32) };
            return;
        }
    }
    attention_with(
        Tile::detect(),
        q,
        k,
        v,
        out,
        dims,
        layout,
        scale as f32,
        precision,
    );
}

/// The output `[lead.., nq, dv]` as a tensor.
fn finish(
    out: Vec<f32>,
    lead: &[usize],
    nq: usize,
    dv: usize,
    device: &candle_core::Device,
) -> Result<Option<Tensor>> {
    let mut shape = lead.to_vec();
    shape.extend([nq, dv]);
    Ok(Some(Tensor::from_vec(out, shape, device)?))
}

/// `(leading dims, rows, columns)` of a tensor of rank `rank` (≥ 2).
fn split(t: &Tensor, rank: usize) -> Option<(&[usize], usize, usize)> {
    let dims = t.dims();
    (dims.len() == rank && rank >= 2).then(|| (&dims[..rank - 2], dims[rank - 2], dims[rank - 1]))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use candle_core::Device;
    use sam2_testkit::max_abs_diff;

    /// Whole steps at both widths the value tiles use (12 is AVX-512's, which the
    /// attention tests reach only on such a CPU), a partial step left alone.
    #[test]
    fn value_steps_copy_whole_rows_of_the_width() {
        fn check<const N: usize>() {
            let ld = N + 5;
            let src: Vec<f32> = (0..4 * ld).map(|i| i as f32).collect();
            let mut dst = vec![f32::NAN; 3 * N + 2];
            copy_steps::<N>(&mut dst, &src, ld);
            for j in 0..3 {
                assert_eq!(
                    &dst[j * N..(j + 1) * N],
                    &src[j * ld..j * ld + N],
                    "{N}: step {j}"
                );
            }
            assert!(
                dst[3 * N..].iter().all(|v| v.is_nan()),
                "{N}: past the whole steps"
            );
        }
        check::<6>();
        check::<12>();
    }

    /// Plain softmax attention in f64, one group at a time.
    pub(crate) fn naive(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        dims: AttentionDims,
        scale: f64,
    ) -> Vec<f64> {
        let AttentionDims {
            groups,
            queries: nq,
            keys: nk,
            head_dim: d,
            value_dim: dv,
        } = dims;
        let mut out = vec![0f64; groups * nq * dv];
        for g in 0..groups {
            for i in 0..nq {
                let qi = &q[(g * nq + i) * d..][..d];
                let s: Vec<f64> = (0..nk)
                    .map(|j| {
                        let kj = &k[(g * nk + j) * d..][..d];
                        scale
                            * qi.iter()
                                .zip(kj)
                                .map(|(&a, &b)| a as f64 * b as f64)
                                .sum::<f64>()
                    })
                    .collect();
                let m = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let w: Vec<f64> = s.iter().map(|x| (x - m).exp()).collect();
                let total: f64 = w.iter().sum();
                for (j, wj) in w.iter().enumerate() {
                    for c in 0..dv {
                        out[(g * nq + i) * dv + c] += wj / total * v[(g * nk + j) * dv + c] as f64;
                    }
                }
            }
        }
        out
    }

    /// Several query and key blocks with short last blocks, two groups, scores large
    /// enough that the running maximum moves between key blocks.
    #[test]
    fn matches_plain_softmax_attention() {
        // narrow heads; a head wider than several passes over `k` (600 > 2 · 256, AVX2's
        // deepest) and values spanning several panels with a partial one; values short
        // of a tile and of a vector
        for (head_dim, value_dim) in [(24, 8), (600, 40), (40, 13)] {
            matches_plain_softmax_attention_at(head_dim, value_dim);
        }
    }

    fn matches_plain_softmax_attention_at(head_dim: usize, value_dim: usize) {
        let dev = Device::Cpu;
        let dims = AttentionDims {
            groups: 2,
            queries: Q_BLOCK + 37,
            keys: 2 * K_BLOCK + 100,
            head_dim,
            value_dim,
        };
        let data = |tag: &str, n: usize, dim: usize, amp: f64| -> Vec<f32> {
            let t = sam2_testkit::seeded_input(9, tag, &[dims.groups, n, dim], &dev).unwrap();
            (t * amp)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let q = data("q", dims.queries, dims.head_dim, 6.0);
        // keys grow along the sequence, so later blocks hold larger scores
        let mut k = data("k", dims.keys, dims.head_dim, 2.0);
        for (i, x) in k.iter_mut().enumerate() {
            *x *= 1.0 + ((i / dims.head_dim) % dims.keys) as f32 / 400.0;
        }
        let v = data("v", dims.keys, dims.value_dim, 1.0);
        let scale = 1.0 / (dims.head_dim as f64).sqrt();
        let want = naive(&q, &k, &v, dims, scale);
        for tile in Tile::supported() {
            let err = f32_error(tile, (&q, &k, &v), dims, scale, &want);
            assert!(err < 2e-5, "{tile:?}: max abs err {err:e}");
        }
    }

    /// The largest difference from `want` of [`attention_with`] in f32 on `tile`, dense
    /// operands; NaN if an output was not written.
    fn f32_error(
        tile: Tile,
        (q, k, v): (&[f32], &[f32], &[f32]),
        dims: AttentionDims,
        scale: f64,
        want: &[f64],
    ) -> f64 {
        let mut out = vec![f32::NAN; dims.groups * dims.queries * dims.value_dim];
        attention_with(
            tile,
            q,
            k,
            v,
            &mut out,
            dims,
            AttentionLayout::dense(dims),
            scale as f32,
            Precision::F32,
        );
        out.iter()
            .zip(want)
            .map(|(&a, &b)| (a as f64 - b).abs())
            .fold(0f64, |m, d| if d.is_nan() || d > m { d } else { m })
    }

    /// Many small groups (windows), which tasks take several at a time: runs of
    /// groups with a short last one, queries and keys short of a panel or a tile.
    #[test]
    fn small_groups_match_plain_softmax_attention() {
        let dev = Device::Cpu;
        let dims = AttentionDims {
            groups: 45,
            queries: 19,
            keys: 33,
            head_dim: 24,
            value_dim: 8,
        };
        assert!(dims.keys * (dims.head_dim + dims.value_dim) <= SMALL_GROUP_ELEMS);
        let data = |tag: &str, n: usize, dim: usize| -> Vec<f32> {
            let t = sam2_testkit::seeded_input(5, tag, &[dims.groups, n, dim], &dev).unwrap();
            (t * 4.0)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let q = data("q", dims.queries, dims.head_dim);
        let k = data("k", dims.keys, dims.head_dim);
        let v = data("v", dims.keys, dims.value_dim);
        let scale = 1.0 / (dims.head_dim as f64).sqrt();
        let want = naive(&q, &k, &v, dims, scale);
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for tile in Tile::supported() {
                let err = pool.install(|| f32_error(tile, (&q, &k, &v), dims, scale, &want));
                assert!(
                    err < 2e-5,
                    "{tile:?}, {threads} threads: max abs err {err:e}"
                );
            }
        }
    }

    /// bf16 attention (operands and weights rounded) stays within bf16 rounding of a
    /// plain f64 attention on the rounded operands, and differs from the f32 kernel.
    #[test]
    fn bf16_attention_is_attention_on_rounded_operands() {
        let dev = Device::Cpu;
        let dims = AttentionDims {
            groups: 1,
            queries: Q_BLOCK + 5,
            keys: 2 * K_BLOCK + 50,
            head_dim: 64,
            value_dim: 24,
        };
        let data = |tag: &str, n: usize, dim: usize| -> Vec<f32> {
            let t = sam2_testkit::seeded_input(11, tag, &[1, n, dim], &dev).unwrap();
            (t * 3.0)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let (q, k, v) = (
            data("q", dims.queries, dims.head_dim),
            data("k", dims.keys, dims.head_dim),
            data("v", dims.keys, dims.value_dim),
        );
        let round = |x: &[f32]| x.iter().map(|&v| crate::round_bf16(v)).collect::<Vec<_>>();
        let scale = 1.0 / (dims.head_dim as f64).sqrt();
        let want = naive(&round(&q), &round(&k), &round(&v), dims, scale);
        let absmax = want.iter().fold(0f64, |m, x| m.max(x.abs()));
        for tile in Tile::supported() {
            let mut bf16 = vec![0f32; dims.queries * dims.value_dim];
            attention_with(
                tile,
                &q,
                &k,
                &v,
                &mut bf16,
                dims,
                AttentionLayout::dense(dims),
                scale as f32,
                Precision::Bf16,
            );
            let mut f32_out = vec![0f32; bf16.len()];
            attention_with(
                tile,
                &q,
                &k,
                &v,
                &mut f32_out,
                dims,
                AttentionLayout::dense(dims),
                scale as f32,
                Precision::F32,
            );
            let err = bf16
                .iter()
                .zip(&want)
                .map(|(&a, &b)| (a as f64 - b).abs())
                .fold(0f64, f64::max);
            assert!(
                err < 1e-2 * absmax,
                "{tile:?}: max abs err {err:e} of {absmax:e}"
            );
            let moved = bf16
                .iter()
                .zip(&f32_out)
                .map(|(&a, &b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(moved > 0.0, "{tile:?}: bf16 equals f32");
        }
    }

    #[test]
    fn tensor_entry_checks_shapes_and_layouts() {
        let dev = Device::Cpu;
        let q = sam2_testkit::seeded_input(3, "q", &[1, 2, 5, 8], &dev).unwrap();
        let k = sam2_testkit::seeded_input(3, "k", &[1, 2, 7, 8], &dev).unwrap();
        let v = sam2_testkit::seeded_input(3, "v", &[1, 2, 7, 4], &dev).unwrap();
        let want =
            candle_nn::ops::softmax_last_dim(&(q.matmul(&k.t().unwrap()).unwrap() * 0.5).unwrap())
                .unwrap()
                .matmul(&v)
                .unwrap();
        // a non-contiguous query view goes through a dense copy
        let qt = q
            .transpose(2, 3)
            .unwrap()
            .contiguous()
            .unwrap()
            .transpose(2, 3)
            .unwrap();
        let ours = attention_cpu(&qt, &k, &v, 0.5).unwrap().expect("CPU f32");
        let err = max_abs_diff(&ours, &want);
        assert!(err < 1e-6, "max abs err {err}");
        let bad = attention_cpu(&q, &k, &v.narrow(2, 0, 6).unwrap(), 0.5)
            .unwrap_err()
            .to_string();
        assert!(bad.contains("attention keys and values"), "{bad}");
        let f64q = q.to_dtype(candle_core::DType::F64).unwrap();
        assert!(attention_cpu(&f64q, &k, &v, 0.5).unwrap().is_none());
    }
}
