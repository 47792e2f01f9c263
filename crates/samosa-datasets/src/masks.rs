//! Masks in the formats annotation tools read: COCO's compressed RLE
//! (`pycocotools` `rleToString`/`rleFrString`: run lengths of the column-major
//! mask, starting with background, each written as 5-bit groups offset by 48 and
//! delta-coded from the count two runs back) and DAVIS-style palette PNGs (one
//! byte per pixel, the object id, with the VOC colour map).

use crate::error::DatasetError;
use std::path::Path;

/// The COCO compressed RLE of a row-major `width × height` mask.
pub fn coco_rle_encode(mask: &[bool], width: usize, height: usize) -> String {
    assert_eq!(mask.len(), width * height, "mask of another size");
    let mut counts: Vec<i64> = Vec::new();
    let mut current = false;
    let mut run = 0i64;
    for x in 0..width {
        for y in 0..height {
            let v = mask[y * width + x];
            if v != current {
                counts.push(run);
                run = 0;
                current = v;
            }
            run += 1;
        }
    }
    counts.push(run);
    let mut s = String::new();
    for i in 0..counts.len() {
        let mut x = counts[i];
        if i > 2 {
            x -= counts[i - 2];
        }
        loop {
            let mut c = x & 0x1f;
            x >>= 5;
            let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
            if more {
                c |= 0x20;
            }
            s.push((c as u8 + 48) as char);
            if !more {
                break;
            }
        }
    }
    s
}

/// Decodes a COCO compressed RLE string into a row-major `width × height`
/// mask. A character outside the format, a run that does not fit, a negative
/// run or runs that do not cover the mask exactly are errors naming `what`.
pub fn coco_rle_decode(
    counts: &str,
    width: usize,
    height: usize,
    what: &str,
) -> Result<Vec<bool>, DatasetError> {
    let bad = |msg: String| DatasetError::Json {
        path: what.into(),
        message: format!("COCO RLE: {msg}"),
    };
    let total = width
        .checked_mul(height)
        .ok_or_else(|| bad(format!("mask size {width} x {height} overflows")))?;
    let bytes = counts.as_bytes();
    let mut runs: Vec<i64> = Vec::new();
    let mut covered: i64 = 0;
    let mut p = 0;
    while p < bytes.len() {
        let mut x: i64 = 0;
        let mut k = 0;
        loop {
            let b = bytes[p];
            if !(48..48 + 64).contains(&b) {
                return Err(bad(format!(
                    "character {:?} at {p} is not COCO RLE",
                    b as char
                )));
            }
            if k >= 13 {
                return Err(bad(format!("run at {p} is longer than 64 bits")));
            }
            let c = (b - 48) as i64;
            x |= (c & 0x1f) << (5 * k);
            p += 1;
            k += 1;
            if c & 0x20 == 0 {
                if c & 0x10 != 0 && 5 * k < 64 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
            if p == bytes.len() {
                return Err(bad("the string ends inside a run".into()));
            }
        }
        if runs.len() > 2 {
            x = x
                .checked_add(runs[runs.len() - 2])
                .ok_or_else(|| bad("run length overflows".into()))?;
        }
        if x < 0 {
            return Err(bad(format!(
                "run {} has negative length {x}",
                runs.len() + 1
            )));
        }
        covered = covered
            .checked_add(x)
            .filter(|&c| c <= total as i64)
            .ok_or_else(|| bad(format!("runs cover more than the {width} x {height} mask")))?;
        runs.push(x);
    }
    if covered != total as i64 {
        return Err(bad(format!(
            "runs cover {covered} pixels, the {width} x {height} mask has {total}"
        )));
    }
    let mut mask = vec![false; total];
    let mut pos = 0usize;
    for (i, &r) in runs.iter().enumerate() {
        let fg = i % 2 == 1;
        for q in pos..pos + r as usize {
            if fg {
                // column-major position q -> row-major
                let (x, y) = (q / height, q % height);
                mask[y * width + x] = true;
            }
        }
        pos += r as usize;
    }
    Ok(mask)
}

/// The VOC / DAVIS colour map: entry `i` is the colour of object id `i` (0 black).
pub fn voc_palette() -> [[u8; 3]; 256] {
    let mut pal = [[0u8; 3]; 256];
    for (i, entry) in pal.iter_mut().enumerate() {
        let mut c = i;
        let (mut r, mut g, mut b) = (0u8, 0u8, 0u8);
        for j in 0..8 {
            r |= ((c & 1) as u8) << (7 - j);
            g |= (((c >> 1) & 1) as u8) << (7 - j);
            b |= (((c >> 2) & 1) as u8) << (7 - j);
            c >>= 3;
        }
        *entry = [r, g, b];
    }
    pal
}

/// Writes a palette PNG: `labels` row-major, one object id per pixel (0 background).
pub fn write_palette_png(
    path: &Path,
    width: u32,
    height: u32,
    labels: &[u8],
) -> std::io::Result<()> {
    assert_eq!(labels.len(), width as usize * height as usize);
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut enc = png::Encoder::new(file, width, height);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(voc_palette().concat());
    let mut w = enc.write_header().map_err(std::io::Error::other)?;
    w.write_image_data(labels).map_err(std::io::Error::other)?;
    w.finish().map_err(std::io::Error::other)
}

/// Reads a palette PNG back: `(width, height, object id per pixel)`.
pub fn read_palette_png(path: &Path) -> Result<(u32, u32, Vec<u8>), DatasetError> {
    let bad = |msg: String| DatasetError::Json {
        path: path.to_path_buf(),
        message: format!("palette PNG: {msg}"),
    };
    let file = std::fs::File::open(path).map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec.read_info().map_err(|e| bad(e.to_string()))?;
    let info = reader.info();
    if info.color_type != png::ColorType::Indexed || info.bit_depth != png::BitDepth::Eight {
        return Err(bad(format!(
            "expected an 8-bit palette PNG, found {:?} {:?}",
            info.color_type, info.bit_depth
        )));
    }
    let (w, h) = (info.width, info.height);
    let mut buf = vec![
        0u8;
        reader
            .output_buffer_size()
            .ok_or_else(|| bad("image too large".into()))?
    ];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(e.to_string()))?;
    buf.truncate(frame.buffer_size());
    Ok((w, h, buf))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_strings() {
        // rows [[0,1],[1,1],[0,0]] (h 3, w 2): column-major 0,1,0,1,1,0, runs
        // 1,1,1,2,1, written from the fourth on as the change from two runs back:
        // 1,1,1,1,0 -> "11110"
        let m = [false, true, true, true, false, false];
        let s = coco_rle_encode(&m, 2, 3);
        assert_eq!(s, "11110");
        assert_eq!(coco_rle_decode(&s, 2, 3, "t").unwrap(), m);
        // all background, all foreground
        assert_eq!(coco_rle_encode(&[false; 6], 3, 2), "6");
        assert_eq!(coco_rle_encode(&[true; 6], 3, 2), "06");
    }

    #[test]
    fn round_trip_of_large_runs_and_faults() {
        let (w, h) = (97, 61);
        let mask: Vec<bool> = (0..w * h)
            .map(|i| (i * 7919 % 13) < 5 || (i / w) % 17 == 3)
            .collect();
        let s = coco_rle_encode(&mask, w, h);
        assert_eq!(coco_rle_decode(&s, w, h, "t").unwrap(), mask);
        let big = vec![true; 2000 * 1000];
        let s = coco_rle_encode(&big, 2000, 1000);
        assert_eq!(coco_rle_decode(&s, 2000, 1000, "t").unwrap(), big);
        for (bad, want) in [
            ("11 10", "not COCO RLE"),
            ("1111", "cover 5"),
            ("1111000000", "cover more"),
            ("7", "cover more"),
        ] {
            let e = coco_rle_decode(bad, 2, 3, "x.json")
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && e.contains("x.json"), "{bad}: {e}");
        }
    }

    #[test]
    fn palette() {
        let p = voc_palette();
        assert_eq!(p[0], [0, 0, 0]);
        assert_eq!(p[1], [128, 0, 0]);
        assert_eq!(p[2], [0, 128, 0]);
        assert_eq!(p[3], [128, 128, 0]);
        assert_eq!(p[4], [0, 0, 128]);
        let dir = std::env::temp_dir().join(format!("samosa-palette-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.png");
        let labels: Vec<u8> = (0..35u32).map(|i| (i % 4) as u8).collect();
        write_palette_png(&path, 7, 5, &labels).unwrap();
        assert_eq!(read_palette_png(&path).unwrap(), (7, 5, labels));
        std::fs::remove_dir_all(&dir).ok();
    }
}
