//! Mask-gated average pooling of a frame's feature (EDRM's compact semantic
//! representation of a mask, paper Eq. 6a).

use candle_core::{DType, Result, Tensor};

/// For each mask of `masks` (`[1, M, H, W]` logits, foreground > 0), the mean of
/// `feature` (`[1, C, h, w]`) over the mask resized to `h × w` (nearest, as
/// `F.interpolate`'s default: pixel `(⌊i·H/h⌋, ⌊j·W/w⌋)`; a mask too thin to
/// keep any pixel that way falls back to every cell it touches). `None` for an
/// empty mask.
pub fn pooled_features(feature: &Tensor, masks: &Tensor) -> Result<Vec<Option<Vec<f32>>>> {
    let (_, c, h, w) = feature.dims4()?;
    let (_, m, mh, mw) = masks.dims4()?;
    let logits = masks.flatten_all()?.to_vec1::<f32>()?;
    let mut gates = vec![0f32; m * h * w];
    let mut counts = vec![0usize; m];
    for k in 0..m {
        let mask = &logits[k * mh * mw..(k + 1) * mh * mw];
        let gate = &mut gates[k * h * w..(k + 1) * h * w];
        for i in 0..h {
            for j in 0..w {
                if mask[(i * mh / h) * mw + j * mw / w] > 0.0 {
                    gate[i * w + j] = 1.0;
                    counts[k] += 1;
                }
            }
        }
        if counts[k] == 0 {
            for (p, v) in mask.iter().enumerate() {
                if *v > 0.0 {
                    let cell = (p / mw) * h / mh * w + (p % mw) * w / mw;
                    if gate[cell] == 0.0 {
                        gate[cell] = 1.0;
                        counts[k] += 1;
                    }
                }
            }
        }
    }
    let gates = Tensor::from_vec(gates, (m, h * w), feature.device())?;
    let feat = feature.to_dtype(DType::F32)?.reshape((c, h * w))?;
    let sums = gates.matmul(&feat.t()?)?.to_vec2::<f32>()?;
    Ok(sums
        .into_iter()
        .zip(counts)
        .map(|(s, n)| (n > 0).then(|| s.iter().map(|v| v / n as f32).collect()))
        .collect())
}

/// The binarized masks (`[1, M, H, W]` logits > 0), row-major, one per candidate.
pub fn binary_masks(masks: &Tensor) -> Result<Vec<Vec<bool>>> {
    let (_, m, h, w) = masks.dims4()?;
    let v = masks.flatten_all()?.to_vec1::<f32>()?;
    Ok((0..m)
        .map(|k| {
            v[k * h * w..(k + 1) * h * w]
                .iter()
                .map(|x| *x > 0.0)
                .collect()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn pools_under_the_nearest_resized_mask() {
        let dev = Device::Cpu;
        // feature [1, 2, 2, 2]: channel 0 = 1,2,3,4 and channel 1 = 10,20,30,40
        let feature = Tensor::new(&[1f32, 2., 3., 4., 10., 20., 30., 40.], &dev)
            .unwrap()
            .reshape((1, 2, 2, 2))
            .unwrap();
        // masks [1, 3, 4, 4]: 0 covers the left column of cells, 1 only a pixel
        // nearest resizing drops (falls back to its cell), 2 is empty
        let mut m = vec![-1f32; 3 * 16];
        for r in 0..4 {
            m[r * 4] = 1.0;
            m[r * 4 + 1] = 1.0;
        }
        m[16 + 4 + 3] = 1.0; // row 1, col 3: cell (0, 1)
        let masks = Tensor::from_vec(m, (1, 3, 4, 4), &dev).unwrap();
        let p = pooled_features(&feature, &masks).unwrap();
        assert_eq!(p[0].as_deref(), Some(&[2.0f32, 20.0][..]));
        assert_eq!(p[1].as_deref(), Some(&[2.0f32, 20.0][..]));
        assert_eq!(p[2], None);
        let b = binary_masks(&masks).unwrap();
        assert_eq!(b[1].iter().filter(|v| **v).count(), 1);
    }
}
