//! Box geometry, written once for the whole project.
//!
//! Boxes are axis-aligned, `x, y` is the top-left corner, `w, h` the size, in
//! pixels of whatever frame they belong to (frame pixels or the 1024² model
//! space). Everything is `f64`: metrics are compared with independent
//! implementations to 1e-6 and the cost is negligible next to the model.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

use std::fmt;
use std::str::FromStr;

use samosa_io::quoted;

/// An axis-aligned box `[x, y, w, h]` with top-left origin.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BBox {
    /// Left edge (pixels).
    pub x: f64,
    /// Top edge (pixels).
    pub y: f64,
    /// Width (pixels); may be negative or zero for degenerate boxes.
    pub w: f64,
    /// Height (pixels); may be negative or zero for degenerate boxes.
    pub h: f64,
}

impl BBox {
    /// The all-zero box, the "no target" marker (see [`BBox::is_empty_marker`]).
    pub const ZERO: BBox = BBox {
        x: 0.0,
        y: 0.0,
        w: 0.0,
        h: 0.0,
    };

    /// From top-left corner `x, y` and size `w, h`.
    pub fn new(x: f64, y: f64, w: f64, h: f64) -> Self {
        Self { x, y, w, h }
    }

    /// From corners `x0, y0, x1, y1`.
    pub fn from_xyxy(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Self {
            x: x0,
            y: y0,
            w: x1 - x0,
            h: y1 - y0,
        }
    }

    /// From centre and size.
    pub fn from_cxcywh(cx: f64, cy: f64, w: f64, h: f64) -> Self {
        Self {
            x: cx - w / 2.0,
            y: cy - h / 2.0,
            w,
            h,
        }
    }

    /// Right edge, `x + w`.
    pub fn x1(&self) -> f64 {
        self.x + self.w
    }
    /// Bottom edge, `y + h`.
    pub fn y1(&self) -> f64 {
        self.y + self.h
    }
    /// Corners `[x0, y0, x1, y1]`.
    pub fn xyxy(&self) -> [f64; 4] {
        [self.x, self.y, self.x1(), self.y1()]
    }
    /// `[x, y, w, h]`.
    pub fn xywh(&self) -> [f64; 4] {
        [self.x, self.y, self.w, self.h]
    }
    /// Centre `(cx, cy)`.
    pub fn center(&self) -> (f64, f64) {
        (self.x + self.w / 2.0, self.y + self.h / 2.0)
    }
    /// Area, 0 for degenerate (negative-size) boxes.
    pub fn area(&self) -> f64 {
        self.w.max(0.0) * self.h.max(0.0)
    }
    /// Width over height; 0 when the height is not positive.
    pub fn aspect_ratio(&self) -> f64 {
        if self.h > 0.0 {
            self.w / self.h
        } else {
            0.0
        }
    }
    /// A box with positive width and height and finite coordinates.
    pub fn is_valid(&self) -> bool {
        self.xywh().iter().all(|v| v.is_finite()) && self.w > 0.0 && self.h > 0.0
    }
    /// The `0,0,0,0` box used by trackers and datasets for "no target".
    pub fn is_empty_marker(&self) -> bool {
        self.x == 0.0 && self.y == 0.0 && self.w == 0.0 && self.h == 0.0
    }

    /// Scales coordinates and size by `sx` horizontally and `sy` vertically
    /// (e.g. frame pixels to the 1024² model space).
    pub fn scale(&self, sx: f64, sy: f64) -> Self {
        Self {
            x: self.x * sx,
            y: self.y * sy,
            w: self.w * sx,
            h: self.h * sy,
        }
    }

    /// Shifts the box by `(dx, dy)`, keeping its size.
    pub fn translate(&self, dx: f64, dy: f64) -> Self {
        Self {
            x: self.x + dx,
            y: self.y + dy,
            ..*self
        }
    }

    /// The part of the box inside `[0, width] × [0, height]` (possibly empty).
    pub fn clip(&self, width: f64, height: f64) -> Self {
        let x0 = self.x.clamp(0.0, width);
        let y0 = self.y.clamp(0.0, height);
        let x1 = self.x1().clamp(0.0, width);
        let y1 = self.y1().clamp(0.0, height);
        Self::from_xyxy(x0, y0, x1.max(x0), y1.max(y0))
    }

    /// Area of the intersection with `other`.
    pub fn intersection_area(&self, other: &BBox) -> f64 {
        let iw = (self.x1().min(other.x1()) - self.x.max(other.x)).max(0.0);
        let ih = (self.y1().min(other.y1()) - self.y.max(other.y)).max(0.0);
        iw * ih
    }

    /// Intersection over union; 0 when the union is empty.
    pub fn iou(&self, other: &BBox) -> f64 {
        let inter = self.intersection_area(other);
        let union = self.area() + other.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }

    /// Smallest box enclosing both.
    pub fn enclosing(&self, other: &BBox) -> BBox {
        BBox::from_xyxy(
            self.x.min(other.x),
            self.y.min(other.y),
            self.x1().max(other.x1()),
            self.y1().max(other.y1()),
        )
    }

    /// Generalized IoU (Rezatofighi et al. 2019).
    pub fn giou(&self, other: &BBox) -> f64 {
        let inter = self.intersection_area(other);
        let union = self.area() + other.area() - inter;
        let c = self.enclosing(other).area();
        let iou = if union > 0.0 { inter / union } else { 0.0 };
        if c > 0.0 {
            iou - (c - union) / c
        } else {
            iou
        }
    }

    /// Squared distance between the centres over the squared diagonal of the enclosing box.
    fn center_distance_term(&self, other: &BBox) -> f64 {
        let (ax, ay) = self.center();
        let (bx, by) = other.center();
        let c = self.enclosing(other);
        let diag2 = c.w * c.w + c.h * c.h;
        if diag2 > 0.0 {
            ((ax - bx).powi(2) + (ay - by).powi(2)) / diag2
        } else {
            0.0
        }
    }

    /// Distance IoU (Zheng et al. 2020): IoU − ρ²/c².
    pub fn diou(&self, other: &BBox) -> f64 {
        self.iou(other) - self.center_distance_term(other)
    }

    /// Complete IoU (Zheng et al. 2020): IoU − ρ²/c² − α·v with
    /// v = 4/π²·(atan(w_gt/h_gt) − atan(w/h))² and α = v / (1 − IoU + v).
    /// `self` is the prediction, `other` the target.
    pub fn ciou(&self, other: &BBox) -> f64 {
        let iou = self.iou(other);
        let v = aspect_consistency(self, other);
        let alpha = if v > 0.0 { v / (1.0 - iou + v) } else { 0.0 };
        iou - self.center_distance_term(other) - alpha * v
    }

    /// Euclidean distance between the centres.
    pub fn center_distance(&self, other: &BBox) -> f64 {
        let (ax, ay) = self.center();
        let (bx, by) = other.center();
        ((ax - bx).powi(2) + (ay - by).powi(2)).sqrt()
    }
}

/// CIoU's aspect-ratio consistency term v = 4/π²·(atan(w_b/h_b) − atan(w_a/h_a))².
pub fn aspect_consistency(a: &BBox, b: &BBox) -> f64 {
    let at = |bx: &BBox| {
        if bx.h > 0.0 {
            (bx.w / bx.h).atan()
        } else {
            std::f64::consts::FRAC_PI_2
        }
    };
    let d = at(b) - at(a);
    4.0 / (std::f64::consts::PI * std::f64::consts::PI) * d * d
}

/// `min(a, b) / max(a, b)` for non-negative values: 1 when equal, 0 when one is 0
/// (the paper's Sim, used for aspect ratio and area similarity).
pub fn ratio_similarity(a: f64, b: f64) -> f64 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    if hi > 0.0 {
        (lo / hi).max(0.0)
    } else if lo == hi {
        1.0
    } else {
        0.0
    }
}

/// Aspect-ratio similarity of two boxes, `Sim(AR_a, AR_b)`. With a zero-height
/// box (a one-row mask boxed by its last pixel's index) the aspect ratio is
/// undefined: 1 when both heights are 0, else 0 (SAMOSA's `compute_shape_score`).
pub fn aspect_similarity(a: &BBox, b: &BBox) -> f64 {
    match (a.h == 0.0, b.h == 0.0) {
        (true, true) => 1.0,
        (true, false) | (false, true) => 0.0,
        (false, false) => ratio_similarity(a.aspect_ratio(), b.aspect_ratio()),
    }
}

/// Area similarity of two boxes, `Sim(Area_a, Area_b)`.
pub fn area_similarity(a: &BBox, b: &BBox) -> f64 {
    ratio_similarity(a.area(), b.area())
}

/// Tight box of the `true` pixels of a row-major `width × height` mask, in
/// pixel-edge coordinates (a single pixel at (3, 4) gives `[3, 4, 1, 1]`).
/// `None` when the mask is empty.
pub fn mask_to_box(mask: &[bool], width: usize, height: usize) -> Option<BBox> {
    assert_eq!(
        mask.len(),
        width * height,
        "mask length must be width*height"
    );
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for y in 0..height {
        let row = &mask[y * width..(y + 1) * width];
        if let Some(first) = row.iter().position(|&v| v) {
            let last = row.iter().rposition(|&v| v).unwrap_or(first);
            x0 = x0.min(first);
            x1 = x1.max(last);
            y0 = y0.min(y);
            y1 = y;
        }
    }
    if x0 == usize::MAX {
        return None;
    }
    Some(BBox::from_xyxy(
        x0 as f64,
        y0 as f64,
        (x1 + 1) as f64,
        (y1 + 1) as f64,
    ))
}

/// The largest 8-connected component of a row-major `width × height` mask
/// (the first one found in row order among equally large ones); an empty
/// mask stays empty.
pub fn largest_component(mask: &[bool], width: usize, height: usize) -> Vec<bool> {
    assert_eq!(
        mask.len(),
        width * height,
        "mask length must be width*height"
    );
    let mut label = vec![0u32; mask.len()];
    let mut stack = Vec::new();
    let (mut best, mut best_area, mut next) = (0u32, 0usize, 0u32);
    for start in 0..mask.len() {
        if !mask[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        let mut area = 0;
        while let Some(p) = stack.pop() {
            area += 1;
            let (px, py) = (p % width, p / width);
            for y in py.saturating_sub(1)..=(py + 1).min(height - 1) {
                for x in px.saturating_sub(1)..=(px + 1).min(width - 1) {
                    let q = y * width + x;
                    if mask[q] && label[q] == 0 {
                        label[q] = next;
                        stack.push(q);
                    }
                }
            }
        }
        if area > best_area {
            (best, best_area) = (next, area);
        }
    }
    label.iter().map(|&l| l != 0 && l == best).collect()
}

/// The foreground's extent as the VOT toolkit's `Mask.convert(RECTANGLE)`
/// gives it: `(left, top, right − left, bottom − top)` in whole pixels, where
/// `right`, `bottom` are the last foreground column and row (so the
/// rectangle is one pixel short of the mask on each axis; `(0, 0, 0, 0)` for
/// an empty mask).
pub fn vot_mask_rectangle(mask: &[bool], width: usize, height: usize) -> [i64; 4] {
    match mask_to_box(mask, width, height) {
        None => [0; 4],
        Some(b) => {
            let [x0, y0, x1, y1] = b.xyxy().map(|v| v as i64);
            [x0, y0, x1 - 1 - x0, y1 - 1 - y0]
        }
    }
}

/// The VOT toolkit's overlap of two whole-pixel rectangles `(x, y, w, h)`
/// (`calculate_overlaps` without bounds): each covers the pixels `x ..= x+w−1`,
/// `y ..= y+h−1`; 1 when the union of their extents is at most one pixel
/// wide or tall, else intersection over union of the pixels covered (0 when
/// neither covers any).
pub fn vot_rectangle_overlap(a: [i64; 4], b: [i64; 4]) -> f64 {
    let extent = |r: [i64; 4]| (r[0], r[1], r[0] + r[2] - 1, r[1] + r[3] - 1);
    let (a, b) = (extent(a), extent(b));
    let union = (a.0.min(b.0), a.1.min(b.1), a.2.max(b.2), a.3.max(b.3));
    if union.0 >= union.2 || union.1 >= union.3 {
        return 1.0;
    }
    let count = |r: (i64, i64, i64, i64)| ((r.2 - r.0 + 1).max(0) * (r.3 - r.1 + 1).max(0)) as f64;
    let inter = count((a.0.max(b.0), a.1.max(b.1), a.2.min(b.2), a.3.min(b.3)));
    let union_pixels = count(a) + count(b) - inter;
    if union_pixels > 0.0 {
        inter / union_pixels
    } else {
        0.0
    }
}

/// Error from parsing a box written as `x,y,w,h`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseBoxError(pub String);

impl fmt::Display for ParseBoxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for ParseBoxError {}

/// The largest magnitude [`BBox`]'s `FromStr` accepts for a coordinate or size:
/// ten million pixels, far beyond any frame, far below where `f64` loses whole pixels.
pub const MAX_PARSED_COORDINATE: f64 = 1e7;

/// Parses `x,y,w,h`; commas, tabs or spaces separate the numbers (OTB, LaSOT,
/// Anti-UAV and command-line forms). Non-finite numbers, and numbers beyond
/// ±[`MAX_PARSED_COORDINATE`], are rejected.
impl FromStr for BBox {
    type Err = ParseBoxError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s
            .split([',', '\t', ' ', ';'])
            .filter(|p| !p.is_empty())
            .collect();
        if parts.len() != 4 {
            return Err(ParseBoxError(format!(
                "expected 4 numbers x,y,w,h, found {} in {}",
                parts.len(),
                quoted(s)
            )));
        }
        let mut v = [0f64; 4];
        for (i, p) in parts.iter().enumerate() {
            let n: f64 = p.trim().parse().map_err(|_| {
                ParseBoxError(format!("{} is not a number (in {})", quoted(p), quoted(s)))
            })?;
            if !n.is_finite() {
                return Err(ParseBoxError(format!(
                    "{} is not a finite number (in {})",
                    quoted(p),
                    quoted(s)
                )));
            }
            if n.abs() > MAX_PARSED_COORDINATE {
                return Err(ParseBoxError(format!(
                    "{} is out of range: coordinates and sizes beyond ±1e7 pixels are refused \
                     (in {})",
                    quoted(p),
                    quoted(s)
                )));
            }
            v[i] = n;
        }
        Ok(BBox::new(v[0], v[1], v[2], v[3]))
    }
}

impl fmt::Display for BBox {
    /// `x,y,w,h` with up to 4 decimals, trailing zeros trimmed; a value
    /// that would round to 0 but is not is written in full (`1e-300`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let g = |v: f64| {
            if v != 0.0 && v.abs() < 5e-5 {
                return format!("{v:?}");
            }
            let s = format!("{v:.4}");
            let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
            if s == "-0" {
                "0".to_string()
            } else {
                s
            }
        };
        write!(f, "{},{},{},{}", g(self.x), g(self.y), g(self.w), g(self.h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn iou_by_hand() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        let b = BBox::new(5.0, 5.0, 10.0, 10.0);
        // intersection 25, union 175
        assert!(close(a.iou(&b), 25.0 / 175.0));
        assert!(close(a.iou(&a), 1.0));
        assert_eq!(a.iou(&BBox::new(20.0, 20.0, 1.0, 1.0)), 0.0);
        assert_eq!(BBox::ZERO.iou(&BBox::ZERO), 0.0);
    }

    #[test]
    fn giou_diou_ciou_by_hand() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        let b = BBox::new(5.0, 5.0, 10.0, 10.0);
        let iou = 25.0 / 175.0;
        // enclosing 15x15 = 225
        assert!(close(a.giou(&b), iou - (225.0 - 175.0) / 225.0));
        // centres (5,5) and (10,10): rho² = 50, c² = 450
        assert!(close(a.diou(&b), iou - 50.0 / 450.0));
        // same aspect: v = 0, CIoU = DIoU
        assert!(close(a.ciou(&b), a.diou(&b)));
        let c = BBox::new(0.0, 0.0, 20.0, 10.0);
        let v = 4.0 / std::f64::consts::PI.powi(2) * (2f64.atan() - 1f64.atan()).powi(2);
        let iou_ac = 100.0 / 200.0;
        let alpha = v / (1.0 - iou_ac + v);
        // centres (5,5) vs (10,5): rho² = 25, enclosing 20x10: c² = 500
        assert!(close(a.ciou(&c), iou_ac - 25.0 / 500.0 - alpha * v));
    }

    #[test]
    fn similarities() {
        assert!(close(ratio_similarity(2.0, 4.0), 0.5));
        assert!(close(ratio_similarity(4.0, 2.0), 0.5));
        assert_eq!(ratio_similarity(0.0, 0.0), 1.0);
        assert_eq!(ratio_similarity(0.0, 3.0), 0.0);
        let a = BBox::new(0.0, 0.0, 10.0, 5.0);
        let b = BBox::new(3.0, 3.0, 5.0, 5.0);
        assert!(close(aspect_similarity(&a, &b), 0.5));
        assert!(close(area_similarity(&a, &b), 0.5));
    }

    #[test]
    fn mask_box() {
        let (w, h) = (6, 5);
        let mut m = vec![false; w * h];
        assert_eq!(mask_to_box(&m, w, h), None);
        m[4 * w + 3] = true;
        assert_eq!(mask_to_box(&m, w, h), Some(BBox::new(3.0, 4.0, 1.0, 1.0)));
        m[w + 1] = true;
        assert_eq!(mask_to_box(&m, w, h), Some(BBox::new(1.0, 1.0, 3.0, 4.0)));
    }

    #[test]
    fn parse_and_print() {
        assert_eq!(
            "1,2,3,4".parse::<BBox>().unwrap(),
            BBox::new(1.0, 2.0, 3.0, 4.0)
        );
        assert_eq!(
            "1\t2\t3.5\t4".parse::<BBox>().unwrap(),
            BBox::new(1.0, 2.0, 3.5, 4.0)
        );
        assert_eq!(
            "1 2  3 4".parse::<BBox>().unwrap(),
            BBox::new(1.0, 2.0, 3.0, 4.0)
        );
        assert!("1,2,3".parse::<BBox>().unwrap_err().0.contains("found 3"));
        assert!("1,2,x,4".parse::<BBox>().unwrap_err().0.contains("\"x\""));
        assert!("1,2,NaN,4".parse::<BBox>().is_err());
        let e = "0,0,1e300,1e300".parse::<BBox>().unwrap_err().0;
        assert!(e.contains("\"1e300\" is out of range"), "{e}");
        assert!("-1e7,0,1e7,1".parse::<BBox>().is_ok());
        assert_eq!(BBox::new(1.5, 2.0, 3.25, 0.0).to_string(), "1.5,2,3.25,0");
    }

    #[test]
    fn clip_and_validity() {
        let b = BBox::new(-5.0, 10.0, 20.0, 100.0).clip(10.0, 50.0);
        assert_eq!(b, BBox::new(0.0, 10.0, 10.0, 40.0));
        assert!(b.is_valid());
        assert!(!BBox::new(0.0, 0.0, 0.0, 3.0).is_valid());
        let outside = BBox::new(100.0, 100.0, 5.0, 5.0).clip(10.0, 10.0);
        assert_eq!(outside.area(), 0.0);
    }

    fn mask(w: usize, h: usize, rects: &[(usize, usize, usize, usize)]) -> Vec<bool> {
        let mut m = vec![false; w * h];
        for &(x0, y0, x1, y1) in rects {
            for y in y0..y1 {
                for x in x0..x1 {
                    m[y * w + x] = true;
                }
            }
        }
        m
    }

    /// Rectangles and overlaps as vot-toolkit 0.7.1 gives them
    /// (`Mask(m).convert(RegionType.RECTANGLE)`, `calculate_overlaps`).
    #[test]
    fn vot_rectangles_and_overlaps_match_the_toolkit() {
        type Rects = &'static [(usize, usize, usize, usize)];
        type Case = (Rects, Rects, [i64; 4], [i64; 4], f64);
        let cases: [Case; 5] = [
            (
                &[(3, 4, 10, 12)],
                &[(3, 4, 10, 12)],
                [3, 4, 6, 7],
                [3, 4, 6, 7],
                1.0,
            ),
            (
                &[(3, 4, 10, 12)],
                &[(3, 4, 10, 12), (12, 4, 20, 6)],
                [3, 4, 6, 7],
                [3, 4, 16, 7],
                0.375,
            ),
            (
                &[(5, 2, 6, 9)],
                &[(5, 2, 6, 9)],
                [5, 2, 0, 6],
                [5, 2, 0, 6],
                1.0,
            ),
            (
                &[(5, 2, 6, 9)],
                &[(5, 2, 6, 9), (7, 2, 9, 9)],
                [5, 2, 0, 6],
                [5, 2, 3, 6],
                0.0,
            ),
            (
                &[(5, 5, 6, 6)],
                &[(5, 5, 6, 6), (20, 15, 21, 16)],
                [5, 5, 0, 0],
                [5, 5, 15, 10],
                0.0,
            ),
        ];
        for (a, b, ra, rb, overlap) in cases {
            let (a, b) = (mask(30, 20, a), mask(30, 20, b));
            assert_eq!(vot_mask_rectangle(&a, 30, 20), ra);
            assert_eq!(vot_mask_rectangle(&b, 30, 20), rb);
            assert_eq!(vot_rectangle_overlap(ra, rb), overlap, "{ra:?} {rb:?}");
        }
        assert_eq!(vot_mask_rectangle(&[false; 6], 3, 2), [0; 4]);
    }

    /// OpenCV's `connectedComponentsWithStats(m, connectivity=8)` on this mask
    /// labels (0,5)+(1,6) as 1, (3,3) as 2, (4,0)+(4,1) as 3; the first of the
    /// two largest wins, as `argmax` picks it.
    #[test]
    fn largest_component_is_eight_connected_and_first_on_ties() {
        let (w, h) = (8, 6);
        let mut m = vec![false; w * h];
        for (x, y) in [(5, 0), (6, 1), (0, 4), (1, 4), (3, 3)] {
            m[y * w + x] = true;
        }
        let kept = largest_component(&m, w, h);
        let on: Vec<usize> = (0..w * h).filter(|&p| kept[p]).collect();
        assert_eq!(on, vec![5, w + 6]);
        assert!(largest_component(&[false; 4], 2, 2).iter().all(|&p| !p));
        let big = mask(8, 6, &[(0, 0, 2, 2), (4, 3, 8, 6)]);
        assert_eq!(largest_component(&big, 8, 6), mask(8, 6, &[(4, 3, 8, 6)]));
    }
}
