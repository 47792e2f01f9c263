//! The method configuration: which tracking method, its modules and every
//! threshold and weight, in one TOML document with the paper's defaults.
//!
//! A configuration starts from a preset (`sam2.1`, `samurai`, `samosa` — the
//! paper's formulation —, `samosa_a`, `samosa_b` — the published code's two
//! configurations), then a TOML file and `key=value` overrides are merged over
//! it. Unknown keys are errors. [`MethodConfig::to_toml`] gives the effective
//! configuration, which runs echo into their output.

use edrm::{Detection, EdrmConfig, Pooling, RecoveryPick};
use samosa_geometry::BBox;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tamb::TambConfig;

/// The most bytes of a configuration file (a full one is about 4 KB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// A tracking method: whose rules choose the mask and the memories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// SAM 2.1's own rules.
    #[serde(rename = "sam2.1")]
    Sam21,
    /// SAMURAI: Kalman-filter-weighted mask choice, gated memory.
    #[serde(rename = "samurai")]
    Samurai,
    /// SAMOSA: motion-predictor-guided mask choice, EDRM, TAMB.
    #[serde(rename = "samosa")]
    Samosa,
    /// SAM2.1++ (DAM4SAM): SAM 2.1's mask choice, a distractor-resolving memory
    /// of frames admitted by its rules beside a recent-appearance memory.
    #[serde(rename = "dam4sam")]
    Dam4Sam,
}

impl Method {
    /// The name `--method` takes.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Sam21 => "sam2.1",
            Method::Samurai => "samurai",
            Method::Samosa => "samosa",
            Method::Dam4Sam => "dam4sam",
        }
    }
}

/// The presets, by name.
pub const PRESETS: [&str; 6] = [
    "sam2.1", "samurai", "samosa", "samosa_a", "samosa_b", "dam4sam",
];

/// Which motion predictor guides SAMOSA's mask choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionBackend {
    /// The shipped 4-layer LSTM (`crates/samosa-mp/weights/samosa_mp_lstm.safetensors`).
    Lstm,
    /// The shipped 7.3K-parameter MLP (`crates/samosa-mp/weights/samosa_mp_mlp.safetensors`).
    Mlp,
    /// SAMURAI's Kalman filter.
    Kf,
    /// Extended Kalman filter with a turn-rate model.
    Ekf,
    /// Constant velocity.
    Cv,
    /// The SAMOSA authors' published 4-layer LSTM (`crates/samosa-mp/weights/samosa_mp_authors.pth`,
    /// Apache-2.0), translation-only normalization, as their code runs it.
    AuthorsLstm,
}

/// How the motion history (the MP's FIFO of chosen boxes) starts and is reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HistoryRule {
    /// The prompted frame's box starts it; every chosen box with S_IoU at or
    /// above `clear_below_iou` is pushed, any other (or an empty mask) clears it.
    Paper,
    /// The published code: the prompted frame is not pushed; into an empty
    /// history the chosen box goes whatever its S_IoU (an empty mask as a
    /// `0,0,0,0` box); while filling, S_IoU above the gate pushes and any other
    /// clears; once full, S_IoU below the gate clears and any other pushes.
    Published,
}

/// How a mask is boxed: the box's far edges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxConvention {
    /// Pixel edges: `x1 = last pixel + 1`, so `w = last − first + 1` (a
    /// one-pixel mask is 1×1).
    PixelEdges,
    /// The last pixel's index, as SAMOSA's and SAMURAI's code box masks:
    /// `w = last − first` (a one-pixel mask is 0×0, and one at the origin is the
    /// `0,0,0,0` "no target" box).
    LastPixel,
}

impl BoxConvention {
    /// A pixel-edge box (as [`samosa_geometry::mask_to_box`] gives) in this
    /// convention; `None` for the last-pixel `0,0,0,0` box, which the published
    /// code takes for an empty mask.
    pub fn convert(&self, b: BBox) -> Option<BBox> {
        match self {
            BoxConvention::PixelEdges => Some(b),
            BoxConvention::LastPixel => {
                let c = BBox::new(b.x, b.y, b.w - 1.0, b.h - 1.0);
                (c.xywh() != [0.0; 4]).then_some(c)
            }
        }
    }
}

/// Which box the first (prompted) frame's output line gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FirstFrameBox {
    /// The given box (the OTB/LaSOT convention for result files).
    Prompt,
    /// The predicted mask's box, as every other frame (the published scripts).
    Mask,
}

/// How the first frame is prompted.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PromptConfig {
    /// Add a positive click at the box centre, `(⌊x + w/2⌋, ⌊y + h/2⌋)`, to a
    /// box prompt (the published SAMOSA test scripts; one mask either way).
    pub center_click: bool,
    /// Turn a box prompt into the SAM heads' single mask for it (no memory, no
    /// object-score gate, upsampled to the frame and thresholded at 0) and
    /// prompt the frame with that mask instead (DAM4SAM's initialisation).
    pub mask_from_box: bool,
}

/// SAM2.1++ (DAM4SAM, `dam4sam_tracker.py` and `sam21pp_hiera_*.yaml`; the same
/// for every model size): when a tracked frame enters the distractor-resolving
/// memory (DRM), and how the memories are picked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Dam4SamConfig {
    /// A frame is admitted only if its chosen mask's predicted IoU exceeds this.
    pub min_iou: f64,
    /// ... and its mask's pixel count over the median of the last
    /// `size_median_of` non-empty sizes lies in `[size_ratio_min, size_ratio_max]`.
    pub size_ratio_min: f64,
    /// Upper end of the size ratio.
    pub size_ratio_max: f64,
    /// The sizes of how many latest tracked frames the median is taken among.
    pub size_window: usize,
    /// The median is of this many latest non-empty sizes among them.
    pub size_median_of: usize,
    /// ... and more than this many frames passed since the last admission.
    pub min_frames_between: usize,
    /// ... and some alternative candidate (outside the chosen mask, its largest
    /// 8-connected part, joined to the chosen mask) has a box overlapping the
    /// chosen mask's box by at most this (VOT overlap).
    pub max_alternative_overlap: f64,
    /// DRM frames attended to (`max_cond_frames_in_attn`), the first prompted
    /// frame and the latest one before the previous frame among them.
    pub max_drm_in_attn: usize,
    /// Stride of the recent-appearance memory's older frames
    /// (`memory_temporal_stride_for_eval`).
    pub ram_stride: usize,
}

impl Default for Dam4SamConfig {
    fn default() -> Self {
        Self {
            min_iou: 0.8,
            size_ratio_min: 0.8,
            size_ratio_max: 1.2,
            size_window: 300,
            size_median_of: 10,
            min_frames_between: 5,
            max_alternative_overlap: 0.7,
            max_drm_in_attn: 4,
            ram_stride: 5,
        }
    }
}

/// How the candidate masks are boxed for the policies (MP, Eq. 5, EDRM,
/// SAMURAI's filter), in the 1024² model space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CandidatesConfig {
    /// The boxes' far-edge convention.
    pub box_convention: BoxConvention,
}

impl Default for CandidatesConfig {
    fn default() -> Self {
        Self {
            box_convention: BoxConvention::PixelEdges,
        }
    }
}

/// What a run writes per frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// The output boxes' far-edge convention (frame pixels).
    pub box_convention: BoxConvention,
    /// The first frame's box.
    pub first_frame_box: FirstFrameBox,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            box_convention: BoxConvention::PixelEdges,
            first_frame_box: FirstFrameBox::Prompt,
        }
    }
}

/// SAMOSA's modules, each on or off (the module-wise ablation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Modules {
    /// Motion-predictor-guided mask selection (Eq. 5); off: highest S_IoU.
    pub mp: bool,
    /// Error detection and recovery (EDRM); off: no detection.
    pub edrm: bool,
    /// Target-aware memory selection; off: SAM 2.1's last frames.
    pub tamb: bool,
}

impl Default for Modules {
    fn default() -> Self {
        Self {
            mp: true,
            edrm: true,
            tamb: true,
        }
    }
}

/// The motion predictor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionConfig {
    /// Which predictor.
    pub backend: MotionBackend,
    /// Weights for `lstm` / `mlp` (`samosa-mp` safetensors, or the authors' `.pth`);
    /// default: the shipped ones, built into the binary.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<PathBuf>,
    /// k: chosen boxes the history holds; the predictor guides the choice once
    /// it is full (until then the highest S_IoU is chosen). Learned predictors
    /// must have been trained with this context (the paper's context-length rows:
    /// `cargo run -p samosa-mp --bin train -- --context k`).
    pub context_len: usize,
    /// A chosen mask with S_IoU below this clears the history.
    pub clear_below_iou: f64,
    /// How the history starts and is reset.
    pub history: HistoryRule,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            backend: MotionBackend::Lstm,
            weights: None,
            context_len: 5,
            clear_below_iou: 0.3,
            history: HistoryRule::Paper,
        }
    }
}

/// Eq. 5: `α·S_IoU + β_AR·Sim(AR) + β_Area·Sim(Area) + γ·S_m`, each cue switchable
/// (the component-wise ablation of MP).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectionConfig {
    /// Use the predicted IoU term `α·S_IoU`.
    pub use_iou: bool,
    /// Use the aspect-ratio and area similarity terms.
    pub use_geometry: bool,
    /// Use the motion term `γ·S_m`.
    pub use_motion: bool,
    /// α, the weight of S_IoU.
    pub alpha: f64,
    /// β_AR, the weight of the aspect-ratio similarity.
    pub beta_ar: f64,
    /// β_Area, the weight of the area similarity.
    pub beta_area: f64,
    /// γ, the weight of S_m (IoU with the predicted box).
    pub gamma: f64,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        Self {
            use_iou: true,
            use_geometry: true,
            use_motion: true,
            alpha: 0.85,
            beta_ar: 0.15,
            beta_area: 0.10,
            gamma: 0.15,
        }
    }
}

/// SAMURAI's mask choice and memory gates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamuraiConfig {
    /// w in `w·IoU(KF box, candidate) + (1 − w)·S_IoU`; default 0.25, 0.15 for
    /// the large model (SAMURAI's configs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kf_score_weight: Option<f64>,
    /// Frames of stable tracking before the Kalman filter weighs in.
    pub stable_frames_threshold: usize,
    /// A frame is stable when the chosen S_IoU exceeds this.
    pub stable_ious_threshold: f64,
    /// Memory selection: the gates of SAMURAI's memory (`tamb` walk with gates only).
    pub memory: TambConfig,
}

impl Default for SamuraiConfig {
    fn default() -> Self {
        Self {
            kf_score_weight: None,
            stable_frames_threshold: 15,
            stable_ious_threshold: 0.3,
            memory: TambConfig::samurai(15, 6),
        }
    }
}

/// Everything a tracking method decides with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodConfig {
    /// The method the configuration is for.
    pub method: Method,
    /// The preset this configuration started from.
    pub preset: String,
    /// The object counts as present above this object-score logit (SAM 2.1: 0;
    /// SAMURAI and SAMOSA: −1).
    pub min_obj_score_logits: f64,
    /// SAMOSA's modules on or off.
    #[serde(default)]
    pub modules: Modules,
    /// The motion predictor.
    #[serde(default)]
    pub mp: MotionConfig,
    /// The mask score (Eq. 5).
    #[serde(default)]
    pub selection: SelectionConfig,
    /// Error detection and recovery.
    #[serde(default)]
    pub edrm: EdrmConfig,
    /// Target-aware memory selection.
    #[serde(default)]
    pub tamb: TambConfig,
    /// SAMURAI's Kalman-filter scoring.
    #[serde(default)]
    pub samurai: SamuraiConfig,
    /// SAM2.1++'s memory rules.
    #[serde(default)]
    pub dam4sam: Dam4SamConfig,
    /// How the first frame is prompted.
    #[serde(default)]
    pub prompt: PromptConfig,
    /// How frames are resized to the model's input (`pil_bicubic`: SAM 2's
    /// video loader; `bilinear_antialias`: DAM4SAM's tracker).
    #[serde(default)]
    pub frame_resize: sam2::FrameResize,
    /// How candidate masks are boxed for the policies.
    #[serde(default)]
    pub candidates: CandidatesConfig,
    /// What is written per frame.
    #[serde(default)]
    pub output: OutputConfig,
    /// The numerics of the model's products (`f32` or `bf16`), when fixed; the
    /// command line's `--precision` overrides it and writes the one that ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<sam2::Precision>,
}

/// What can go wrong building a method configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A preset name that is not one of [`PRESETS`].
    #[error("unknown preset '{0}' (expected one of: sam2.1, samurai, samosa, samosa_a, samosa_b, dam4sam)")]
    UnknownPreset(String),
    /// A configuration file, override or preset that does not parse or holds an
    /// invalid value.
    #[error("{source_name}: {msg}")]
    Invalid {
        /// The file, `--set` override or preset at fault.
        source_name: String,
        /// What is wrong.
        msg: String,
    },
    /// A configuration file cannot be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Values outside their ranges (every one found, see `MethodConfig::validate`).
    #[error("{source_name}: {} invalid value{}:\n  {}", problems.len(), if problems.len() == 1 { "" } else { "s" }, problems.join("\n  "))]
    OutOfRange {
        /// Where the configuration came from.
        source_name: String,
        /// One line per bad key: `key = value: allowed range`.
        problems: Vec<String>,
    },
    /// The method asked for (by `--method`, `--set method=…` or a file's
    /// `method`) and the preset's method differ.
    #[error("{asked_by} {method} does not match preset '{preset}' (a {preset_method} preset)")]
    MethodMismatch {
        /// Where the method was asked for: `--method`, `--set method=`, a file's `method =`.
        asked_by: String,
        /// The method asked for.
        method: String,
        /// The preset asked for.
        preset: String,
        /// The preset's own method.
        preset_method: String,
    },
}

impl MethodConfig {
    /// A preset by name.
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let samosa = |preset: &str| Self {
            method: Method::Samosa,
            preset: preset.into(),
            min_obj_score_logits: -1.0,
            modules: Modules::default(),
            mp: MotionConfig::default(),
            selection: SelectionConfig::default(),
            edrm: EdrmConfig::default(),
            tamb: TambConfig::default(),
            samurai: SamuraiConfig::default(),
            dam4sam: Dam4SamConfig::default(),
            prompt: PromptConfig::default(),
            frame_resize: sam2::FrameResize::PilBicubic,
            candidates: CandidatesConfig::default(),
            output: OutputConfig::default(),
            precision: None,
        };
        // the published code's boxes and output files (SAMOSA's and SAMURAI's)
        let published_boxes = |c: &mut Self| {
            c.candidates.box_convention = BoxConvention::LastPixel;
            c.output = OutputConfig {
                box_convention: BoxConvention::LastPixel,
                first_frame_box: FirstFrameBox::Mask,
            };
        };
        // the published code (DurYi/SAMOSA; see the crate docs of edrm, tamb):
        // its test scripts' prompt and output, its MP, EDRM and TAMB
        let published = |preset: &str, mask_iou: f64, tau: (f64, f64, f64), pick| {
            let mut c = samosa(preset);
            c.prompt.center_click = true;
            published_boxes(&mut c);
            c.mp.backend = MotionBackend::AuthorsLstm;
            c.mp.history = HistoryRule::Published;
            c.edrm = EdrmConfig {
                detection: Detection::SecondDifference,
                sigma_mask_iou: mask_iou,
                sigma_s: 0.1,
                tau_a: tau.0,
                tau_ar: tau.1,
                tau_s: tau.2,
                recovery_pick: pick,
                clear_on_recovery: true,
                recovery_at_threshold: true,
                pooling: Pooling::Bilinear,
                include_prompted_frame: true,
                recover_without_prediction: false,
                ..EdrmConfig::default()
            };
            c.tamb = TambConfig::published();
            c
        };
        Ok(match name {
            "sam2.1" => Self {
                method: Method::Sam21,
                min_obj_score_logits: 0.0,
                ..samosa("sam2.1")
            },
            "samurai" => {
                let mut c = Self {
                    method: Method::Samurai,
                    ..samosa("samurai")
                };
                published_boxes(&mut c);
                c
            }
            "samosa" => samosa("samosa"),
            "dam4sam" => {
                let mut c = Self {
                    method: Method::Dam4Sam,
                    min_obj_score_logits: 0.0,
                    ..samosa("dam4sam")
                };
                c.prompt.mask_from_box = true;
                c.frame_resize = sam2::FrameResize::BilinearAntialias;
                c
            }
            "samosa_a" => published("samosa_a", 0.0, (0.1, 0.1, 0.4), RecoveryPick::First),
            "samosa_b" => published("samosa_b", 0.05, (0.4, 0.4, 0.6), RecoveryPick::BestScore),
            other => return Err(ConfigError::UnknownPreset(other.into())),
        })
    }

    /// The default preset of a method.
    pub fn for_method(method: Method) -> Self {
        Self::preset(method.name()).expect("method names are presets")
    }

    /// `--method`, `--preset`, `--config FILE` and `--set key=value` together: the
    /// preset (given, or named by the file's `preset` key, or the method's
    /// own, SAMOSA's when no method is given), then the file, then the
    /// overrides in order.
    pub fn resolve(
        method: Option<Method>,
        preset: Option<&str>,
        file: Option<&Path>,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        let text = match file {
            Some(p) => Some((
                p.display().to_string(),
                samosa_io::read_text(p, MAX_CONFIG_BYTES).map_err(|e| ConfigError::Io {
                    path: p.into(),
                    source: e,
                })?,
            )),
            None => None,
        };
        let text = text.as_ref().map(|(n, t)| (n.as_str(), t.as_str()));
        Self::resolve_text(method, preset, text, overrides)
    }

    /// [`MethodConfig::resolve`] with the configuration file given as
    /// `(name, TOML text)`; the name is used in messages.
    pub fn resolve_text(
        method: Option<Method>,
        preset: Option<&str>,
        file: Option<(&str, &str)>,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        let mut file_table = match file {
            Some((name, text)) => {
                let table: toml::Table =
                    toml::from_str(text).map_err(|e| ConfigError::Invalid {
                        source_name: name.to_string(),
                        msg: e.to_string(),
                    })?;
                Some((name.to_string(), table))
            }
            None => None,
        };
        // `preset` and `method` choose the base configuration; they are not
        // merged as values. The command line (`--preset`, `--method`, `--set`)
        // beats the file; two command-line choices must agree.
        let mut choice = BaseChoice::default();
        if let Some((name, table)) = &mut file_table {
            choice.take_file(name, table)?;
        }
        if let Some(p) = preset {
            choice.command_line_preset(p, "--preset")?;
        }
        if let Some(m) = method {
            choice.command_line_method(m, "--method")?;
        }
        let mut patches = Vec::new();
        for o in overrides {
            let patch = parse_override(o)?;
            let shown = format!("--set {}", shown_override(o));
            match patch {
                Override::Preset(p) => choice.command_line_preset(&p, &shown)?,
                Override::Method(m) => choice.command_line_method(m, &shown)?,
                Override::Value(v) => patches.push((shown, v)),
            }
        }
        let preset_name = choice.preset_name();
        let base = Self::preset(&preset_name)?;
        if let Some((m, asked_by)) = &choice.method {
            if *m != base.method {
                return Err(ConfigError::MethodMismatch {
                    asked_by: asked_by.clone(),
                    method: m.name().into(),
                    preset: preset_name,
                    preset_method: base.method.name().into(),
                });
            }
        }
        let mut value = toml::Value::try_from(&base).expect("configs serialize");
        if let Some((name, table)) = file_table {
            merge(&mut value, toml::Value::Table(table));
            check(&value, &name)?;
        }
        for (shown, patch) in patches {
            merge(&mut value, patch);
            check(&value, &shown)?;
        }
        let mut config: Self = check(&value, "the configuration")?;
        config.preset = preset_name;
        let mut sources = vec![format!("preset {}", config.preset)];
        sources.extend(file.map(|(name, _)| name.to_string()));
        sources.extend(
            overrides
                .iter()
                .map(|o| format!("--set {}", shown_override(o))),
        );
        config.validate_from(&format!("the configuration ({})", sources.join(", ")))?;
        Ok(config)
    }

    /// The sections this configuration's method does not read (given its
    /// modules): a SAM 2.1 run reads none of SAMOSA's or SAMURAI's, SAMOSA
    /// without EDRM reads no `edrm`, and so on.
    pub fn unused_sections(&self) -> Vec<&'static str> {
        match self.method {
            Method::Sam21 => vec![
                "modules",
                "mp",
                "selection",
                "edrm",
                "tamb",
                "samurai",
                "dam4sam",
                "candidates",
            ],
            Method::Samurai => vec!["modules", "mp", "selection", "edrm", "tamb", "dam4sam"],
            Method::Dam4Sam => vec![
                "modules",
                "mp",
                "selection",
                "edrm",
                "tamb",
                "samurai",
                "candidates",
            ],
            Method::Samosa => {
                let m = &self.modules;
                let mut unused = vec!["samurai", "dam4sam"];
                if !(m.mp || (m.tamb && self.tamb.use_motion)) {
                    unused.push("mp");
                }
                if !m.mp {
                    unused.push("selection");
                }
                if !m.edrm {
                    unused.push("edrm");
                }
                if !m.tamb {
                    unused.push("tamb");
                }
                unused
            }
        }
    }

    /// The effective configuration as TOML; each section the method does not
    /// read ([`Self::unused_sections`]) is headed by a comment saying so, so that
    /// `mp = true` under `[modules]` of a SAM 2.1 run is not read as SAMOSA on.
    pub fn to_toml(&self) -> String {
        let text = toml::to_string_pretty(self).expect("configs serialize");
        let unused = self.unused_sections();
        let mut out = String::with_capacity(text.len() + 256);
        for line in text.lines() {
            let section = line
                .strip_prefix('[')
                .and_then(|l| l.strip_suffix(']'))
                .and_then(|l| l.split('.').next());
            if let Some(name) = section.filter(|n| unused.contains(n)) {
                if line == format!("[{name}]") {
                    out.push_str(&format!(
                        "# not read by method {} (preset {}):\n",
                        self.method.name(),
                        self.preset
                    ));
                }
            }
            out.push_str(line);
            out.push('\n');
        }
        out
    }

    /// Writes [`Self::to_toml`] to `path` (whole or not at all).
    pub fn write_toml(&self, path: &Path) -> std::io::Result<()> {
        samosa_io::write_atomic(path, self.to_toml().as_bytes())
    }
}

fn check(value: &toml::Value, source_name: &str) -> Result<MethodConfig, ConfigError> {
    value
        .clone()
        .try_into::<MethodConfig>()
        .map_err(|e| ConfigError::Invalid {
            source_name: source_name.into(),
            msg: e.to_string().trim().to_string(),
        })
}

/// Where the preset and the method come from, as the sources are read.
#[derive(Default)]
struct BaseChoice {
    /// (preset, where it was given); a command-line choice replaces a file's.
    preset: Option<(String, String)>,
    preset_from_command_line: bool,
    /// (method, where it was asked for).
    method: Option<(Method, String)>,
    method_from_command_line: bool,
}

impl BaseChoice {
    /// Takes `preset` and `method` out of a configuration file's table.
    fn take_file(&mut self, name: &str, table: &mut toml::Table) -> Result<(), ConfigError> {
        let invalid = |msg: String| ConfigError::Invalid {
            source_name: name.to_string(),
            msg,
        };
        if let Some(v) = table.remove("preset") {
            let p = v
                .as_str()
                .ok_or_else(|| invalid(format!("preset = {v}: must be a preset's name")))?;
            self.preset = Some((p.to_string(), name.to_string()));
        }
        if let Some(v) = table.remove("method") {
            let m = v
                .clone()
                .try_into::<Method>()
                .map_err(|_| invalid(format!("method = {v}: {}", method_names())))?;
            self.method = Some((m, format!("{name}: method =")));
        }
        Ok(())
    }

    fn command_line_preset(&mut self, preset: &str, given_by: &str) -> Result<(), ConfigError> {
        if let Some((earlier, by)) = self
            .preset
            .as_ref()
            .filter(|_| self.preset_from_command_line)
        {
            if earlier != preset {
                return Err(ConfigError::Invalid {
                    source_name: given_by.to_string(),
                    msg: format!("preset {preset} disagrees with {by} {earlier}"),
                });
            }
        }
        self.preset = Some((preset.to_string(), given_by.to_string()));
        self.preset_from_command_line = true;
        Ok(())
    }

    fn command_line_method(&mut self, method: Method, asked_by: &str) -> Result<(), ConfigError> {
        if let Some((earlier, by)) = self
            .method
            .as_ref()
            .filter(|_| self.method_from_command_line)
        {
            if *earlier != method {
                return Err(ConfigError::Invalid {
                    source_name: asked_by.to_string(),
                    msg: format!(
                        "method {} disagrees with {by} {}",
                        method.name(),
                        earlier.name()
                    ),
                });
            }
        }
        self.method = Some((method, asked_by.to_string()));
        self.method_from_command_line = true;
        Ok(())
    }

    /// The preset given, else the method's own preset, else SAMOSA's.
    fn preset_name(&self) -> String {
        match (&self.preset, &self.method) {
            (Some((p, _)), _) => p.clone(),
            (None, Some((m, _))) => m.name().to_string(),
            (None, None) => Method::Samosa.name().to_string(),
        }
    }
}

fn method_names() -> String {
    format!(
        "must be one of {}",
        [
            Method::Sam21,
            Method::Samurai,
            Method::Samosa,
            Method::Dam4Sam
        ]
        .map(|m| format!("\"{}\"", m.name()))
        .join(", ")
    )
}

/// An override as a user wrote it, cut for messages when it is long.
fn shown_override(o: &str) -> String {
    if o.chars().count() <= samosa_io::MAX_SHOWN_CHARS {
        o.to_string()
    } else {
        samosa_io::quoted(o)
    }
}

/// One `--set`: the preset, the method, or a value merged over the configuration.
enum Override {
    Preset(String),
    Method(Method),
    Value(toml::Value),
}

/// `a.b.c=value` as the table `{a = {b = {c = value}}}`; the value is TOML (a
/// bare word that is not TOML is taken as a string, a number TOML cannot hold
/// is an error). `preset=…` and `method=…` choose the base configuration.
fn parse_override(o: &str) -> Result<Override, ConfigError> {
    let invalid = |msg: String| ConfigError::Invalid {
        source_name: format!("--set {}", shown_override(o)),
        msg,
    };
    let (key, raw) = o
        .split_once('=')
        .ok_or_else(|| invalid("expected key=value, e.g. edrm.sigma_s=0.2".into()))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(invalid("empty key".into()));
    }
    if key.split('.').count() > 8 {
        return Err(invalid(format!(
            "no configuration key has {} levels",
            key.split('.').count()
        )));
    }
    let raw = raw.trim();
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").expect("parsed"),
        Err(_) if looks_numeric(raw) => {
            return Err(invalid(format!(
                "{} is not a number a configuration can hold (integers are at most {}, \
                 every count has a range: see `samosa config`)",
                samosa_io::quoted(raw),
                i64::MAX
            )))
        }
        Err(_) => toml::Value::String(raw.to_string()),
    };
    match key {
        "preset" => {
            let p = value
                .as_str()
                .ok_or_else(|| invalid("must be a preset's name".into()))?;
            return Ok(Override::Preset(p.to_string()));
        }
        "method" => {
            let m = value
                .try_into::<Method>()
                .map_err(|_| invalid(method_names()))?;
            return Ok(Override::Method(m));
        }
        _ => {}
    }
    Ok(Override::Value(key.rsplit('.').fold(value, |inner, k| {
        let mut t = toml::Table::new();
        t.insert(k.to_string(), inner);
        toml::Value::Table(t)
    })))
}

/// Digits with an optional sign, point and exponent: a number, not a word.
fn looks_numeric(raw: &str) -> bool {
    let body = raw.trim_start_matches(['-', '+']);
    body.starts_with(|c: char| c.is_ascii_digit())
        && body
            .chars()
            .all(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '-' | '+' | '_'))
}

fn merge(base: &mut toml::Value, patch: toml::Value) {
    match (base, patch) {
        (toml::Value::Table(b), toml::Value::Table(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(existing) => merge(existing, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, p) => *b = p,
    }
}
