//! The tracker options `samosa track` and `samosa eval run` share: the
//! checkpoint, the method and its configuration, the device.

use crate::device::DeviceArg;
use crate::stdout::out;
use anyhow::{Context, Result};
use sam2::{parse_variant, Sam2VideoModel};
use samosa_tracker::{Method, MethodConfig, Tracker, TrackerConfig};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// SAM 2.1: highest predicted IoU, the prompted frame + the last 6 memories.
    #[value(name = "sam2.1")]
    Sam21,
    /// SAMURAI: Kalman-filter-weighted mask choice, gated memory.
    Samurai,
    /// SAMOSA: motion-predictor-guided mask choice, EDRM, TAMB.
    Samosa,
    /// SAM2.1++ (DAM4SAM): SAM 2.1's mask choice, distractor-resolving memory.
    Dam4sam,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Sam21 => Method::Sam21,
            MethodArg::Samurai => Method::Samurai,
            MethodArg::Samosa => Method::Samosa,
            MethodArg::Dam4sam => Method::Dam4Sam,
        }
    }
}

/// The method and its configuration.
#[derive(clap::Args, Clone)]
pub struct MethodArgs {
    /// Tracking method [default: samosa, or the preset's].
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// A configuration preset: sam2.1, samurai, samosa (the paper), samosa_a
    /// (published code: LaSOT_ext, OTB, TrackingNet, Anti-UAV410), samosa_b
    /// (published code: Anti-UAV300/600, DUT Anti-UAV), dam4sam (SAM2.1++ as
    /// published).
    #[arg(long)]
    pub preset: Option<String>,
    /// A TOML file merged over the preset (`samosa config` prints every key).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one configuration key, e.g. `--set edrm.sigma_s=0.2 --set modules.tamb=false`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl MethodArgs {
    /// The effective method configuration.
    pub fn resolve(&self) -> Result<MethodConfig> {
        Ok(MethodConfig::resolve(
            self.method.map(Method::from),
            self.preset.as_deref(),
            self.config.as_deref(),
            &self.overrides,
        )?)
    }
}

/// `samosa config`: prints the effective configuration as TOML.
pub fn print_config(args: MethodArgs) -> Result<()> {
    out!("{}", args.resolve()?.to_toml());
    Ok(())
}

#[derive(clap::Args, Clone)]
pub struct TrackerArgs {
    /// Model checkpoint (SAM 2.1's `sam2.1_hiera_*.pt` or EdgeTAM's `edgetam.pt` as
    /// released, or `.safetensors`), or a model name (tiny, small, base_plus, large,
    /// edgetam) for `sam2.1_hiera_<name>.pt` / `edgetam.pt` in `./weights` or the user
    /// cache (`~/.cache/samosa`; `SAMOSA_WEIGHTS_DIR` overrides both), downloaded there
    /// and verified on first use (`samosa weights list` shows where each is).
    /// `seeded:<variant>[:<seed>]` builds the variant with the parity tests' seeded
    /// random weights instead (seed 2024 by default): no download, meaningless
    /// masks, for timing (`samosa bench`) and for checking a device against the
    /// reference's outputs at those weights (`tools/gpu_check.sh`).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The model the checkpoint must be (tiny, small, base_plus, large, edgetam): it is
    /// detected from the tensor names and shapes, and a checkpoint of another is refused.
    #[arg(long)]
    pub variant: Option<String>,
    #[command(flatten)]
    pub method: MethodArgs,
    /// Keep small holes in the masks (the reference fills up to 8 low-res pixels).
    #[arg(long)]
    pub no_fill_holes: bool,
    /// Where the model runs: `cpu`, `cuda` (`cuda:N` for the N-th GPU; a build
    /// with `--features cuda`) or `metal` (`metal:N`; `--features metal`).
    #[arg(long, default_value = "cpu", value_name = "cpu|cuda[:N]|metal[:N]")]
    pub device: DeviceArg,
    /// Numerics of the model's products: `f32` (the reference's), `bf16` (bf16
    /// operands, f32 sums: native on AMX / AVX512-BF16 CPUs, emulated elsewhere) or
    /// `auto` (bf16 where native, else f32; the default unless the configuration
    /// fixes `precision`). The one used is written into the echoed configuration.
    #[arg(long, value_parser = parse_precision_arg)]
    pub precision: Option<PrecisionArg>,
}

/// The reference's hole filling: holes of up to this many low-res pixels.
const FILL_HOLE_AREA: usize = 8;

/// FNV-1a, 64 bits: a checkpoint's identity, not a checksum against tampering.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The seed of `--checkpoint seeded:<variant>` (the parity tests' and fixtures' seed).
pub const DEFAULT_WEIGHT_SEED: u64 = 2024;

/// `seeded:<variant>[:<seed>]` → the variant and the seed; `None` for any other
/// `--checkpoint`.
pub fn seeded_checkpoint(arg: &Path) -> Result<Option<(sam2::Variant, u64)>> {
    let Some(spec) = arg.to_str().and_then(|s| s.strip_prefix("seeded:")) else {
        return Ok(None);
    };
    let (variant, seed) = match spec.split_once(':') {
        Some((v, seed)) => (
            v,
            seed.parse::<u64>().with_context(|| {
                format!("--checkpoint seeded:{spec}: the seed must be an integer")
            })?,
        ),
        None => (spec, DEFAULT_WEIGHT_SEED),
    };
    let variant = parse_variant(variant)
        .with_context(|| format!("--checkpoint seeded:{spec}: unknown variant {variant:?}"))?;
    Ok(Some((variant, seed)))
}

/// `--precision`: a precision, or `auto`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PrecisionArg {
    /// The named precision.
    Fixed(sam2::Precision),
    /// [`sam2::Precision::auto`].
    Auto,
}

impl PrecisionArg {
    /// What it stands for on this machine.
    pub fn resolve(self) -> sam2::Precision {
        match self {
            PrecisionArg::Fixed(p) => p,
            PrecisionArg::Auto => sam2::Precision::auto(),
        }
    }
}

/// Tells the user (on stderr) when bf16 was asked for on a CPU that has no bf16
/// products ([`emulated_bf16_note`]).
pub fn note_emulated_bf16(precision: sam2::Precision, device: &candle_core::Device) {
    if let Some(note) = emulated_bf16_note(
        precision,
        device.is_cpu(),
        sam2::Precision::bf16_is_native(),
    ) {
        eprintln!("{note}");
    }
}

/// The note for bf16 on a CPU without native bf16 products (no AMX, no AVX512-BF16):
/// it is emulated there, so it gives bf16's numbers at f32's speed, and f32 would be
/// as fast with the reference's numbers. `None` for f32, a GPU, or a native CPU.
fn emulated_bf16_note(
    precision: sam2::Precision,
    on_cpu: bool,
    native: bool,
) -> Option<&'static str> {
    (precision == sam2::Precision::Bf16 && on_cpu && !native).then_some(
        "note: this CPU has no native bf16 products (AMX or AVX512-BF16): --precision bf16 \
         is emulated here, at about f32 speed; --precision f32 (what auto picks here) is as fast \
         and gives the reference's numbers",
    )
}

/// `f32`, `bf16` or `auto`.
pub fn parse_precision_arg(s: &str) -> std::result::Result<PrecisionArg, String> {
    if s.trim().eq_ignore_ascii_case("auto") {
        return Ok(PrecisionArg::Auto);
    }
    s.parse().map(PrecisionArg::Fixed)
}

impl TrackerArgs {
    /// The effective method configuration, with the precision that runs.
    pub fn method_config(&self) -> Result<MethodConfig> {
        let mut config = self.method.resolve()?;
        config.precision = Some(match (self.precision, config.precision) {
            (Some(arg), _) => arg.resolve(),
            (None, Some(fixed)) => fixed,
            (None, None) => sam2::Precision::auto(),
        });
        Ok(config)
    }

    /// The variant `--variant` asks for, if any.
    fn requested_variant(&self) -> Result<Option<sam2::Variant>> {
        self.variant
            .as_deref()
            .map(|v| parse_variant(v).with_context(|| format!("--variant {v:?}")))
            .transpose()
    }

    /// The checkpoint file `--checkpoint` names (a path, or a model name in
    /// the weights folders) and the variant it must be; not a `seeded:` one.
    fn checkpoint_file(&self) -> Result<(PathBuf, Option<sam2::Variant>)> {
        crate::weights::resolve_checkpoint(&self.checkpoint, self.requested_variant()?)
    }

    /// Makes sure the checkpoint can be loaded later without a download: a
    /// seeded one is parsed, a named one downloaded and verified if it is not
    /// there yet, a path must exist. Returns what will be loaded.
    pub fn ensure_checkpoint(&self) -> Result<String> {
        if let Some((variant, seed)) = seeded_checkpoint(&self.checkpoint)? {
            return Ok(format!("seeded {} weights (seed {seed})", variant.name()));
        }
        let (checkpoint, variant) = self.checkpoint_file()?;
        if !checkpoint.is_file() {
            // same message as `segment` and the loader
            crate::load_image_model(&checkpoint, variant, &candle_core::Device::Cpu)?;
        }
        Ok(checkpoint.display().to_string())
    }

    pub fn load_model(&self) -> Result<Sam2VideoModel> {
        let device = self.device.device()?;
        if let Some((variant, seed)) = seeded_checkpoint(&self.checkpoint)? {
            if let Some(v) = self.requested_variant()? {
                anyhow::ensure!(
                    v == variant,
                    "--checkpoint {} names the {} variant but --variant asks for {}",
                    self.checkpoint.display(),
                    variant.name(),
                    v.name()
                );
            }
            let spinner = crate::progress::Spinner::start(format!(
                "building the {} model with seeded weights (seed {seed})",
                variant.name()
            ));
            let model = Sam2VideoModel::seeded(&sam2::Sam2Config::official(variant), seed, &device);
            spinner.done();
            let mut model = model?;
            self.apply_precision(&mut model, &device)?;
            return Ok(model);
        }
        let (checkpoint, variant) = self.checkpoint_file()?;
        if !checkpoint.exists() {
            // same message as `segment`
            crate::load_image_model(&checkpoint, variant, &device)?;
        }
        let spinner = crate::progress::Spinner::start(format!("loading {}", checkpoint.display()));
        let model = Sam2VideoModel::from_checkpoint(&checkpoint, variant, &device);
        spinner.done();
        let mut model = model?;
        self.apply_precision(&mut model, &device)?;
        Ok(model)
    }

    fn apply_precision(
        &self,
        model: &mut Sam2VideoModel,
        device: &candle_core::Device,
    ) -> Result<()> {
        if let Some(precision) = self.method_config()?.precision {
            note_emulated_bf16(precision, device);
            model.set_precision(precision);
        }
        Ok(())
    }

    /// A tracker for one video (`num_frames`: its length when known).
    pub fn build<'m>(
        &self,
        model: &'m Sam2VideoModel,
        num_frames: Option<usize>,
    ) -> Result<Tracker<'m>> {
        self.build_method(model, num_frames, &self.method_config()?)
    }

    /// [`Self::build`] with another method configuration (the rest of the
    /// run's settings kept): `bench`'s SAM 2.1 baseline.
    pub fn build_method<'m>(
        &self,
        model: &'m Sam2VideoModel,
        num_frames: Option<usize>,
        method: &samosa_tracker::MethodConfig,
    ) -> Result<Tracker<'m>> {
        let config = TrackerConfig {
            fill_hole_area: if self.no_fill_holes {
                0
            } else {
                FILL_HOLE_AREA
            },
            num_frames,
            ..TrackerConfig::default()
        };
        Ok(Tracker::from_config(model, config, method)?)
    }

    /// Writes the effective configuration to `dir/config.toml`.
    pub fn echo_config(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        self.write_config(&dir.join("config.toml"))
    }

    /// Writes [`Self::config_text`] to `path` (whole or not at all).
    pub fn write_config(&self, path: &Path) -> Result<()> {
        samosa_io::write_atomic(path, self.config_text()?.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }

    /// The echoed configuration: what else changes the results, as comment
    /// lines (the checkpoint's identity, hole filling), then the method
    /// configuration with its precision. Still a configuration file for
    /// `--config`; a results folder's must equal a resumed run's.
    pub fn config_text(&self) -> Result<String> {
        Ok(format!(
            "# checkpoint: {}\n# mask holes filled: {}\n{}",
            self.checkpoint_identity()?,
            if self.no_fill_holes {
                "no (--no-fill-holes)".to_string()
            } else {
                format!("up to {FILL_HOLE_AREA} low-res pixels")
            },
            self.method_config()?.to_toml()
        ))
    }

    /// The checkpoint as results depend on it: `seeded:<variant>:<seed>`, or
    /// the file's name, size and a hash of its first 4 MiB (enough to tell
    /// two checkpoints apart without reading a gigabyte).
    pub fn checkpoint_identity(&self) -> Result<String> {
        if let Some((variant, seed)) = seeded_checkpoint(&self.checkpoint)? {
            return Ok(format!("seeded:{}:{seed}", variant.name()));
        }
        let (path, _) = self.checkpoint_file()?;
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into(),
        );
        let Ok(file) = std::fs::File::open(&path) else {
            return Ok(format!("{name} (not there yet)"));
        };
        let size = file.metadata().map(|m| m.len()).unwrap_or(0);
        let mut head = Vec::new();
        std::io::Read::read_to_end(&mut std::io::Read::take(file, 4 << 20), &mut head)
            .with_context(|| format!("reading {}", path.display()))?;
        Ok(format!(
            "{name}, {size} bytes, fnv1a-64 of the first 4 MiB {:016x}",
            fnv1a64(&head)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sam2::Precision;

    #[test]
    fn bf16_is_flagged_only_where_it_is_emulated() {
        let note = emulated_bf16_note(Precision::Bf16, true, false).expect("a note");
        assert!(note.contains("emulated") && note.contains("--precision f32"));
        assert_eq!(emulated_bf16_note(Precision::Bf16, true, true), None);
        assert_eq!(emulated_bf16_note(Precision::Bf16, false, false), None);
        assert_eq!(emulated_bf16_note(Precision::F32, true, false), None);
    }
}
