//! Range checks of a [`MethodConfig`]: one pass over every key, every bad
//! value reported at once (key, value, allowed range).
//!
//! | kind | keys | allowed |
//! |---|---|---|
//! | IoU / probability gates | `mp.clear_below_iou`, `tamb.mu_iou`, `tamb.mu_obj`, `tamb.mu_m`, `edrm.sigma_mask_iou` (0: off), `samurai.stable_ious_threshold`, `samurai.kf_score_weight` | [0, 1] |
//! | similarity thresholds | `edrm.sigma_ar`, `sigma_a`, `sigma_s`, `tau_ar`, `tau_a`, `tau_s` | (0, 1] (a cue is turned off with `edrm.use_geometry` / `use_semantics`) |
//! | weights | `selection.alpha`, `beta_ar`, `beta_area`, `gamma`, `tamb.delta`, `epsilon`, `zeta` | finite, ≥ 0 |
//! | bounds | `edrm.max_second_difference` | finite, > 0 |
//! | logits | `min_obj_score_logits` | finite |
//! | counts | `mp.context_len`, `edrm.prototype_len`, `tamb.candidates`, `num_memories` | 1 ..= 1000 (each is frames kept in memory) |
//! | frame offsets | `tamb.first_lag`, `tamb.min_frame`, `dam4sam.ram_stride` | 1 ..= 10,000,000 |
//! | DAM4SAM | `dam4sam.min_iou`, `max_alternative_overlap` in [0, 1]; `size_ratio_min` ≤ `size_ratio_max`, both ≥ 0; `size_window`, `size_median_of` 1 ..= 1000; `min_frames_between` 0 ..= 10,000,000; `max_drm_in_attn` 2 ..= 6 | |
//!
//! `samurai.memory.*` are checked as `tamb.*`; `samurai.stable_frames_threshold`
//! is a frame offset that may be 0 (the Kalman filter weighs in from the start).

use crate::config::{ConfigError, MethodConfig};
use tamb::TambConfig;

/// The most frames a count may keep (memories, candidates, history, prototype).
pub const MAX_KEPT: usize = 1000;
/// The largest frame offset (`first_lag`, `min_frame`).
pub const MAX_FRAME_OFFSET: usize = 10_000_000;
/// The most DRM frames attended to: SAM 2.1's `num_maskmem` (7) less one,
/// so that the recent-appearance memory keeps a slot.
pub const MAX_DRM_IN_ATTN: usize = 6;

struct Checker {
    problems: Vec<String>,
}

impl Checker {
    fn float(&mut self, key: &str, v: f64, lo: f64, lo_open: bool, hi: Option<f64>, what: &str) {
        let low_ok = if lo_open { v > lo } else { v >= lo };
        let ok = v.is_finite() && low_ok && hi.is_none_or(|h| v <= h);
        if !ok {
            self.problems.push(format!("{key} = {v}: {what}"));
        }
    }
    fn unit(&mut self, key: &str, v: f64) {
        self.float(key, v, 0.0, false, Some(1.0), "must be in [0, 1]");
    }
    fn similarity(&mut self, key: &str, v: f64) {
        self.float(
            key,
            v,
            0.0,
            true,
            Some(1.0),
            "must be in (0, 1] (turn the cue off with its use_* switch instead)",
        );
    }
    fn weight(&mut self, key: &str, v: f64) {
        self.float(key, v, 0.0, false, None, "must be a finite number >= 0");
    }
    fn finite(&mut self, key: &str, v: f64) {
        self.float(
            key,
            v,
            f64::NEG_INFINITY,
            true,
            None,
            "must be a finite number",
        );
    }
    fn count(&mut self, key: &str, v: usize, max: usize) {
        if !(1..=max).contains(&v) {
            self.problems
                .push(format!("{key} = {v}: must be in 1 ..= {max}"));
        }
    }
    fn tamb(&mut self, prefix: &str, t: &TambConfig) {
        self.unit(&format!("{prefix}.mu_iou"), t.mu_iou);
        self.unit(&format!("{prefix}.mu_obj"), t.mu_obj);
        self.unit(&format!("{prefix}.mu_m"), t.mu_m);
        self.weight(&format!("{prefix}.delta"), t.delta);
        self.weight(&format!("{prefix}.epsilon"), t.epsilon);
        self.weight(&format!("{prefix}.zeta"), t.zeta);
        self.count(&format!("{prefix}.candidates"), t.candidates, MAX_KEPT);
        self.count(&format!("{prefix}.num_memories"), t.num_memories, MAX_KEPT);
        self.count(
            &format!("{prefix}.first_lag"),
            t.first_lag,
            MAX_FRAME_OFFSET,
        );
        self.count(
            &format!("{prefix}.min_frame"),
            t.min_frame,
            MAX_FRAME_OFFSET,
        );
    }
}

impl MethodConfig {
    /// Checks every value against its range (see the module docs of
    /// `validate.rs`): all out-of-range keys in one
    /// [`ConfigError::OutOfRange`]. [`MethodConfig::resolve`] calls it; call it
    /// for a configuration built in code.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_from("the configuration")
    }

    pub(crate) fn validate_from(&self, source_name: &str) -> Result<(), ConfigError> {
        let mut c = Checker {
            problems: Vec::new(),
        };
        c.finite("min_obj_score_logits", self.min_obj_score_logits);
        c.count("mp.context_len", self.mp.context_len, MAX_KEPT);
        c.unit("mp.clear_below_iou", self.mp.clear_below_iou);
        let s = &self.selection;
        c.weight("selection.alpha", s.alpha);
        c.weight("selection.beta_ar", s.beta_ar);
        c.weight("selection.beta_area", s.beta_area);
        c.weight("selection.gamma", s.gamma);
        let e = &self.edrm;
        c.count("edrm.prototype_len", e.prototype_len, MAX_KEPT);
        c.similarity("edrm.sigma_ar", e.sigma_ar);
        c.similarity("edrm.sigma_a", e.sigma_a);
        c.similarity("edrm.sigma_s", e.sigma_s);
        c.unit("edrm.sigma_mask_iou", e.sigma_mask_iou);
        c.float(
            "edrm.max_second_difference",
            e.max_second_difference,
            0.0,
            true,
            None,
            "must be a finite number > 0",
        );
        c.similarity("edrm.tau_ar", e.tau_ar);
        c.similarity("edrm.tau_a", e.tau_a);
        c.similarity("edrm.tau_s", e.tau_s);
        c.tamb("tamb", &self.tamb);
        let m = &self.samurai;
        if let Some(w) = m.kf_score_weight {
            c.unit("samurai.kf_score_weight", w);
        }
        c.unit("samurai.stable_ious_threshold", m.stable_ious_threshold);
        if m.stable_frames_threshold > MAX_FRAME_OFFSET {
            c.problems.push(format!(
                "samurai.stable_frames_threshold = {}: must be in 0 ..= {MAX_FRAME_OFFSET}",
                m.stable_frames_threshold
            ));
        }
        c.tamb("samurai.memory", &m.memory);
        let d = &self.dam4sam;
        c.unit("dam4sam.min_iou", d.min_iou);
        c.unit("dam4sam.max_alternative_overlap", d.max_alternative_overlap);
        c.weight("dam4sam.size_ratio_min", d.size_ratio_min);
        c.weight("dam4sam.size_ratio_max", d.size_ratio_max);
        if d.size_ratio_min > d.size_ratio_max {
            c.problems.push(format!(
                "dam4sam.size_ratio_min = {} > dam4sam.size_ratio_max = {}: the range is empty",
                d.size_ratio_min, d.size_ratio_max
            ));
        }
        c.count("dam4sam.size_window", d.size_window, MAX_KEPT);
        c.count("dam4sam.size_median_of", d.size_median_of, MAX_KEPT);
        if d.min_frames_between > MAX_FRAME_OFFSET {
            c.problems.push(format!(
                "dam4sam.min_frames_between = {}: must be in 0 ..= {MAX_FRAME_OFFSET}",
                d.min_frames_between
            ));
        }
        if !(2..=MAX_DRM_IN_ATTN).contains(&d.max_drm_in_attn) {
            c.problems.push(format!(
                "dam4sam.max_drm_in_attn = {}: must be in 2 ..= {MAX_DRM_IN_ATTN} (the first \
                 prompted frame and the latest admitted one, at most num_maskmem − 1)",
                d.max_drm_in_attn
            ));
        }
        c.count("dam4sam.ram_stride", d.ram_stride, MAX_FRAME_OFFSET);
        if c.problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::OutOfRange {
                source_name: source_name.to_string(),
                problems: c.problems,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_is_valid() {
        for p in crate::config::PRESETS {
            MethodConfig::preset(p).unwrap().validate().unwrap();
        }
    }

    #[test]
    fn every_bad_key_is_reported_at_once() {
        let mut c = MethodConfig::preset("samosa").unwrap();
        c.selection.alpha = -1.0;
        c.tamb.num_memories = 0;
        c.tamb.candidates = 0;
        c.edrm.prototype_len = 0;
        c.tamb.first_lag = 0;
        c.edrm.sigma_s = 0.0;
        c.edrm.tau_s = f64::NAN;
        let e = c.validate().unwrap_err();
        let ConfigError::OutOfRange { problems, .. } = &e else {
            panic!("{e}")
        };
        assert_eq!(problems.len(), 7, "{e}");
        let msg = e.to_string();
        for key in [
            "selection.alpha = -1",
            "tamb.num_memories = 0",
            "tamb.candidates = 0",
            "edrm.prototype_len = 0",
            "tamb.first_lag = 0",
            "edrm.sigma_s = 0",
            "edrm.tau_s = NaN",
        ] {
            assert!(msg.contains(key), "{key}: {msg}");
        }
    }
}
