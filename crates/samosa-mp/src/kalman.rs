//! Kalman filters: the constant-velocity one SAMURAI uses (DeepSORT's
//! `KalmanFilter`, as in `samurai/sam2/sam2/utils/kalman_filter.py`) and an
//! extended one with a constant turn-rate model of the centre.

use crate::linalg::{column, diag, Mat};
use crate::predictor::MotionPredictor;
use samosa_geometry::BBox;

/// Measurement `[cx, cy, aspect (w/h), h]` of a box; a box of zero height is
/// measured with height 1 (SAMURAI's `xyxy_to_xyah`, which also measures an
/// empty mask's `0,0,0,0` box as `[0, 0, 0, 1]`).
fn measure(b: &BBox) -> [f64; 4] {
    let (cx, cy) = b.center();
    let h = if b.h == 0.0 { 1.0 } else { b.h };
    [cx, cy, b.w / h, h]
}

fn to_box(cx: f64, cy: f64, a: f64, h: f64) -> BBox {
    let h = h.max(0.0);
    BBox::from_cxcywh(cx, cy, (a * h).max(0.0), h)
}

/// One Kalman update of `(mean, cov)` with a linear measurement `H`, noise `R`.
/// The covariance uses the Joseph form `(I − KH) P (I − KH)ᵀ + K R Kᵀ`, which
/// equals DeepSORT's `P − K S Kᵀ` in exact arithmetic but stays positive
/// semi-definite in floating point. `None` when the innovation covariance is
/// singular or the result is not finite.
fn update(mean: &Mat, cov: &Mat, hm: &Mat, r: &Mat, z: &[f64]) -> Option<(Mat, Mat)> {
    let s = &(&(hm * cov) * &hm.transpose()) + r;
    let k = &(cov * &hm.transpose()) * &s.clone().try_inverse()?;
    let innovation = &column(z) - &(hm * mean);
    let mean = mean + &(&k * &innovation);
    let i_kh = &Mat::identity(cov.nrows(), cov.nrows()) - &(&k * hm);
    let cov = &(&(&i_kh * cov) * &i_kh.transpose()) + &(&(&k * r) * &k.transpose());
    let finite = mean.iter().chain(cov.iter()).all(|v| v.is_finite());
    finite.then_some((mean, cov))
}

/// DeepSORT/SAMURAI Kalman filter: state `[cx, cy, a, h, vcx, vcy, va, vh]`,
/// constant velocity, noise standard deviations proportional to the height
/// (position weight 1/20, velocity weight 1/160).
#[derive(Debug, Clone)]
pub struct KalmanFilter {
    mean: Option<Mat>,
    cov: Mat,
    motion: Mat,
    update_mat: Mat,
}

const STD_POSITION: f64 = 1.0 / 20.0;
const STD_VELOCITY: f64 = 1.0 / 160.0;

impl Default for KalmanFilter {
    fn default() -> Self {
        let mut motion = Mat::identity(8, 8);
        for i in 0..4 {
            motion[(i, 4 + i)] = 1.0;
        }
        let mut update_mat = Mat::zeros(4, 8);
        for i in 0..4 {
            update_mat[(i, i)] = 1.0;
        }
        Self {
            mean: None,
            cov: Mat::zeros(8, 8),
            motion,
            update_mat,
        }
    }
}

impl KalmanFilter {
    /// The predicted box as SAMURAI's `xyah_to_xyxy` gives it, without clamping:
    /// after the `0,0,0,0` box of an empty mask has been measured, the aspect or
    /// height can turn negative, and so do the box's width and height
    /// (`w = a·h`). [`MotionPredictor::predict`] clamps them to 0.
    pub fn predict_signed(&self) -> Option<BBox> {
        let (m, _) = self.predicted(self.mean.as_ref()?);
        let (cx, cy, a, h) = (m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(3, 0)]);
        Some(BBox::from_cxcywh(cx, cy, a * h, h))
    }

    fn initiate(&mut self, z: [f64; 4]) {
        let h = z[3];
        let std = [
            2.0 * STD_POSITION * h,
            2.0 * STD_POSITION * h,
            1e-2,
            2.0 * STD_POSITION * h,
            10.0 * STD_VELOCITY * h,
            10.0 * STD_VELOCITY * h,
            1e-5,
            10.0 * STD_VELOCITY * h,
        ];
        self.mean = Some(column(&[z[0], z[1], z[2], z[3], 0.0, 0.0, 0.0, 0.0]));
        self.cov = diag(&std.map(|s| s * s));
    }

    fn predicted(&self, mean: &Mat) -> (Mat, Mat) {
        let h = mean[(3, 0)];
        let std = [
            STD_POSITION * h,
            STD_POSITION * h,
            1e-2,
            STD_POSITION * h,
            STD_VELOCITY * h,
            STD_VELOCITY * h,
            1e-5,
            STD_VELOCITY * h,
        ];
        let q = diag(&std.map(|s| s * s));
        let m = &self.motion * mean;
        let c = &(&(&self.motion * &self.cov) * &self.motion.transpose()) + &q;
        (m, c)
    }
}

impl MotionPredictor for KalmanFilter {
    fn name(&self) -> String {
        "Kalman filter".into()
    }
    fn reset(&mut self) {
        self.mean = None;
    }
    fn observe(&mut self, b: &BBox) {
        let z = measure(b);
        let Some(mean) = &self.mean else {
            self.initiate(z);
            return;
        };
        let (m, c) = self.predicted(mean);
        let h = m[(3, 0)];
        let std = [STD_POSITION * h, STD_POSITION * h, 1e-1, STD_POSITION * h];
        let r = diag(&std.map(|s| s * s));
        match update(&m, &c, &self.update_mat, &r, &z) {
            Some((m, c)) => {
                self.mean = Some(m);
                self.cov = c;
            }
            None => self.initiate(z),
        }
    }
    fn predict(&mut self) -> Option<BBox> {
        let (m, _) = self.predicted(self.mean.as_ref()?);
        Some(to_box(m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(3, 0)]))
    }
}

/// Extended Kalman filter with a coordinated-turn model of the centre:
/// state `[cx, cy, vx, vy, ω, a, h, va, vh]`; per frame the velocity turns by
/// ω and is added to the centre, ω is constant, aspect and height move with
/// constant velocity. Noise scales with the height as in [`KalmanFilter`];
/// the turn rate has process noise `turn_std` (radians per frame).
#[derive(Debug, Clone)]
pub struct ExtendedKalmanFilter {
    mean: Option<[f64; 9]>,
    cov: Mat,
    /// Process-noise standard deviation of the turn rate ω, in radians per
    /// frame (0.02 by default).
    pub turn_std: f64,
}

impl Default for ExtendedKalmanFilter {
    fn default() -> Self {
        Self {
            mean: None,
            cov: Mat::zeros(9, 9),
            turn_std: 0.02,
        }
    }
}

impl ExtendedKalmanFilter {
    /// The motion model `f(s)` and its Jacobian.
    fn transition(s: &[f64; 9]) -> ([f64; 9], Mat) {
        let (vx, vy, w) = (s[2], s[3], s[4]);
        let (sn, cs) = w.sin_cos();
        let vx1 = vx * cs - vy * sn;
        let vy1 = vx * sn + vy * cs;
        let next = [
            s[0] + vx1,
            s[1] + vy1,
            vx1,
            vy1,
            w,
            s[5] + s[7],
            s[6] + s[8],
            s[7],
            s[8],
        ];
        let mut j = Mat::identity(9, 9);
        // d(vx1, vy1)/d(vx, vy) = R(ω); d/dω = (−vy1, vx1).
        for (row, add_to_pos) in [(2usize, 0usize), (3, 1)] {
            let (a, b, dw) = if row == 2 {
                (cs, -sn, -vy1)
            } else {
                (sn, cs, vx1)
            };
            j[(row, 2)] = a;
            j[(row, 3)] = b;
            j[(row, 4)] = dw;
            j[(add_to_pos, 2)] = a;
            j[(add_to_pos, 3)] = b;
            j[(add_to_pos, 4)] = dw;
        }
        j[(5, 7)] = 1.0;
        j[(6, 8)] = 1.0;
        (next, j)
    }

    fn process_noise(h: f64, turn_std: f64) -> Mat {
        let (p, v) = (STD_POSITION * h, STD_VELOCITY * h);
        diag(&[
            p * p,
            p * p,
            v * v,
            v * v,
            turn_std * turn_std,
            1e-4,
            p * p,
            1e-10,
            v * v,
        ])
    }

    fn predicted(&self, s: &[f64; 9]) -> ([f64; 9], Mat) {
        let (next, j) = Self::transition(s);
        let cov = &(&(&j * &self.cov) * &j.transpose()) + &Self::process_noise(s[6], self.turn_std);
        (next, cov)
    }
}

impl MotionPredictor for ExtendedKalmanFilter {
    fn name(&self) -> String {
        "EKF (turn rate)".into()
    }
    fn reset(&mut self) {
        self.mean = None;
    }
    fn observe(&mut self, b: &BBox) {
        let z = measure(b);
        let Some(mean) = self.mean else {
            let h = z[3];
            let (p, v) = (2.0 * STD_POSITION * h, 10.0 * STD_VELOCITY * h);
            self.mean = Some([z[0], z[1], 0.0, 0.0, 0.0, z[2], z[3], 0.0, 0.0]);
            self.cov = diag(&[p * p, p * p, v * v, v * v, 1e-2, 1e-4, p * p, 1e-10, v * v]);
            return;
        };
        let (m, c) = self.predicted(&mean);
        let h = m[6];
        let mut hm = Mat::zeros(4, 9);
        for (r, col) in [(0, 0), (1, 1), (2, 5), (3, 6)] {
            hm[(r, col)] = 1.0;
        }
        let std = [STD_POSITION * h, STD_POSITION * h, 1e-1, STD_POSITION * h];
        let r = diag(&std.map(|s| s * s));
        match update(&column(&m), &c, &hm, &r, &z) {
            Some((m, c)) => {
                let mut s = [0.0; 9];
                s.copy_from_slice(m.as_slice());
                // Keep the turn rate physical (at most a quarter turn per frame).
                s[4] = s[4].clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
                self.mean = Some(s);
                self.cov = c;
            }
            None => {
                self.mean = None;
                self.observe(b);
            }
        }
    }
    fn predict(&mut self) -> Option<BBox> {
        let (m, _) = Self::transition(self.mean.as_ref()?);
        Some(to_box(m[0], m[1], m[5], m[6]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(p: &mut dyn MotionPredictor, track: &[BBox], from: usize) -> f64 {
        let mut err = 0.0;
        for (t, b) in track.iter().enumerate() {
            if t >= from {
                err += p.predict().unwrap().center_distance(b);
            }
            p.observe(b);
        }
        err / (track.len() - from) as f64
    }

    #[test]
    fn kalman_converges_to_exact_on_constant_velocity() {
        let track: Vec<BBox> = (0..200)
            .map(|t| BBox::from_cxcywh(100.0 + 4.0 * t as f64, 300.0 - 2.0 * t as f64, 60.0, 40.0))
            .collect();
        let mut kf = KalmanFilter::default();
        for b in &track[..150] {
            kf.observe(b);
        }
        for b in &track[150..] {
            let p = kf.predict().unwrap();
            assert!(p.center_distance(b) < 1e-3, "{p} vs {b}");
            assert!((p.w - b.w).abs() < 1e-6 && (p.h - b.h).abs() < 1e-6);
            kf.observe(b);
        }
        let mut ekf = ExtendedKalmanFilter::default();
        assert!(run(&mut ekf, &track, 150) < 1e-2);
    }

    #[test]
    fn ekf_beats_kalman_on_a_turn() {
        // A circle of radius 150 px, 3° per frame: the chord turns at a constant rate.
        let w0 = 3f64.to_radians();
        let track: Vec<BBox> = (0..200)
            .map(|t| {
                let a = w0 * t as f64;
                BBox::from_cxcywh(500.0 + 150.0 * a.cos(), 400.0 + 150.0 * a.sin(), 50.0, 50.0)
            })
            .collect();
        let kf = run(&mut KalmanFilter::default(), &track, 100);
        let ekf = run(&mut ExtendedKalmanFilter::default(), &track, 100);
        // Constant velocity lags by about the chord's turn, 2·r·sin²(ω/2)·... ≈ 0.4 px per frame.
        assert!(kf > 0.2, "kf {kf}");
        assert!(ekf < 0.2 * kf, "ekf {ekf} vs kf {kf}");
    }
}
