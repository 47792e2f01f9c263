//! Non-overlapping windows of channels-last f32 maps (Hiera's `window_partition` /
//! `window_unpartition`, `sam2/modeling/backbones/utils.py`), copied in parallel: a
//! window row is one contiguous run of `ws · C` values on both sides, so each task
//! moves whole runs.

use rayon::prelude::*;

/// `out [N · nH · nW, ws, ws, C]`: the `ws × ws` windows of `x [N, H, W, C]` in
/// row-major window order, zero where a window reaches past the map (`nH = ⌈H / ws⌉`,
/// `nW = ⌈W / ws⌉`).
///
/// # Panics
/// If `ws` is 0 or `x`'s length is not that of its shape.
pub fn window_partition_nhwc(
    x: &[f32],
    (n, h, w, c): (usize, usize, usize, usize),
    ws: usize,
) -> Vec<f32> {
    assert!(ws > 0, "window size 0");
    assert_eq!(x.len(), n * h * w * c, "window partition input length");
    let (nh, nw) = (h.div_ceil(ws), w.div_ceil(ws));
    let mut out = crate::kernels::output_buffer(n * nh * nw * ws * ws * c);
    if out.is_empty() {
        return out;
    }
    // every value of each window is written: copied, or zero past the map
    out.par_chunks_mut(ws * ws * c)
        .enumerate()
        .for_each(|(win, o)| {
            let (b, wy, wx) = (win / (nh * nw), win / nw % nh, win % nw);
            let x0 = wx * ws;
            let run = ws.min(w - x0) * c;
            for (i, row) in o.chunks_exact_mut(ws * c).enumerate() {
                let y = wy * ws + i;
                if y < h {
                    row[..run].copy_from_slice(&x[((b * h + y) * w + x0) * c..][..run]);
                    row[run..].fill(0.0);
                } else {
                    row.fill(0.0);
                }
            }
        });
    out
}

/// The inverse of [`window_partition_nhwc`]: `out [N, H, W, C]` from windows
/// `[N · nH · nW, ws, ws, C]` given as consecutive pieces (each a whole number of
/// windows, e.g. the outputs of windows processed in groups), the padding dropped.
///
/// # Panics
/// If `ws` is 0, a piece is not whole windows, or the pieces do not hold
/// `N · nH · nW` windows.
pub fn window_unpartition_nhwc(
    pieces: &[&[f32]],
    (n, h, w, c): (usize, usize, usize, usize),
    ws: usize,
) -> Vec<f32> {
    assert!(ws > 0, "window size 0");
    let win_len = ws * ws * c;
    let (nh, nw) = (h.div_ceil(ws), w.div_ceil(ws));
    // the first window of each piece
    let mut firsts = Vec::with_capacity(pieces.len());
    let mut total = 0;
    for p in pieces {
        assert!(
            win_len > 0 && p.len() % win_len == 0,
            "window piece of {} values",
            p.len()
        );
        firsts.push(total);
        total += p.len() / win_len;
    }
    assert_eq!(
        total,
        n * nh * nw,
        "windows for [{n}, {h}, {w}, {c}] at {ws}"
    );
    let window = |win: usize| -> &[f32] {
        let p = firsts.partition_point(|&f| f <= win) - 1;
        &pieces[p][(win - firsts[p]) * win_len..][..win_len]
    };
    let mut out = crate::kernels::output_buffer(n * h * w * c);
    if out.is_empty() {
        return out;
    }
    // one task per output row: every value of it is written
    out.par_chunks_mut(w * c).enumerate().for_each(|(row, o)| {
        let (b, y) = (row / h, row % h);
        let (wy, i) = (y / ws, y % ws);
        for wx in 0..nw {
            let x0 = wx * ws;
            let run = ws.min(w - x0) * c;
            let src = window((b * nh + wy) * nw + wx);
            o[x0 * c..x0 * c + run].copy_from_slice(&src[i * ws * c..][..run]);
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both directions against index arithmetic written out, padded and not, and the
    /// round trip through pieces of uneven sizes.
    #[test]
    fn windows_match_their_definition_and_invert() {
        for (n, h, w, c, ws) in [
            (1usize, 8usize, 8usize, 3usize, 4usize),
            (2, 7, 10, 2, 3),
            (1, 5, 5, 1, 7),
            (1, 1, 1, 4, 1),
        ] {
            let x: Vec<f32> = (0..n * h * w * c).map(|i| i as f32 + 0.5).collect();
            let (nh, nw) = (h.div_ceil(ws), w.div_ceil(ws));
            let wins = window_partition_nhwc(&x, (n, h, w, c), ws);
            assert_eq!(wins.len(), n * nh * nw * ws * ws * c);
            for b in 0..n {
                for yy in 0..nh * ws {
                    for xx in 0..nw * ws {
                        for ch in 0..c {
                            let win = (b * nh + yy / ws) * nw + xx / ws;
                            let got = wins[((win * ws + yy % ws) * ws + xx % ws) * c + ch];
                            let want = if yy < h && xx < w {
                                x[((b * h + yy) * w + xx) * c + ch]
                            } else {
                                0.0
                            };
                            assert_eq!(got, want, "n{n} h{h} w{w} ws{ws}");
                        }
                    }
                }
            }
            let per = ws * ws * c;
            let total = n * nh * nw;
            let cut = (total / 3).max(1).min(total);
            let pieces: Vec<&[f32]> = if total > 1 {
                vec![&wins[..cut * per], &wins[cut * per..]]
            } else {
                vec![&wins[..]]
            };
            assert_eq!(window_unpartition_nhwc(&pieces, (n, h, w, c), ws), x);
        }
    }
}
