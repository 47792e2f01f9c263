//! Weights files: our `.safetensors` (tensors + metadata saying how to use
//! them) and the SAMOSA authors' PyTorch `.pth` state dict, loaded as published.
//!
//! Metadata keys: `format` (= `samosa-mp/1`), `kind`, `context`, `layers`,
//! `hidden`, `normalization`, and free-form provenance (`training_data`,
//! `commit`, `settings`, `validation`, ...).

use crate::config::{ModelConfig, ModelKind};
use crate::net::Net;
use crate::state::Normalization;
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The most bytes of a motion-predictor weights file (the LSTM's is 1.6 MB).
pub const MAX_WEIGHTS_BYTES: u64 = 64 << 20;

/// The `format` metadata value of our weights files.
pub const FORMAT: &str = "samosa-mp/1";

/// Why a weights file could not be read, used or written.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file cannot be read (or does not exist).
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The weights file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// Not a readable safetensors file or PyTorch checkpoint.
    #[error("{path}: not a valid weights file: {msg}")]
    Format {
        /// The weights file.
        path: PathBuf,
        /// The reader's error.
        msg: String,
    },
    /// A metadata key is missing or its value does not parse.
    #[error("{path}: metadata key '{key}': {msg}")]
    Metadata {
        /// The weights file.
        path: PathBuf,
        /// The metadata key (e.g. `kind`, `context`).
        key: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A tensor is missing or has the wrong shape for the configuration.
    #[error("{path}: tensors do not fit a {config}: {msg}")]
    Shape {
        /// The weights file.
        path: PathBuf,
        /// The configuration, described (kind, k, layers, hidden).
        config: String,
        /// Which tensor and how it differs.
        msg: String,
    },
    /// A tensor holds a NaN, an infinity or a value no trained predictor has.
    #[error("{path}: tensor '{tensor}' {msg}; the file is damaged")]
    Values {
        /// The weights file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
        /// The offending value and where it is.
        msg: String,
    },
    /// Writing (or renaming into place) the file failed.
    #[error("{path}: cannot write: {msg}")]
    Write {
        /// The weights file.
        path: PathBuf,
        /// The I/O or serialization error.
        msg: String,
    },
}

/// A learned predictor ready to run: its configuration, network and metadata.
#[derive(Debug, Clone)]
pub struct LearnedModel {
    /// How the network is shaped and how its inputs are normalized.
    pub config: ModelConfig,
    /// The network with its weights.
    pub net: Net,
    /// The file's metadata (format keys and free-form provenance).
    pub metadata: BTreeMap<String, String>,
}

fn describe(cfg: &ModelConfig) -> String {
    format!(
        "{} (k={}, layers={}, hidden={})",
        cfg.kind, cfg.context, cfg.layers, cfg.hidden
    )
}

/// Builds the network from named tensors, checking every shape.
pub fn net_from_tensors(
    path: &Path,
    config: &ModelConfig,
    tensors: HashMap<String, Tensor>,
) -> Result<Net, WeightsError> {
    let shape_err = |msg: String| WeightsError::Shape {
        path: path.into(),
        config: describe(config),
        msg,
    };
    let tensors: HashMap<String, Tensor> = tensors
        .into_iter()
        .map(|(k, t)| Ok((k, t.to_dtype(DType::F32)?)))
        .collect::<candle_core::Result<_>>()
        .map_err(|e| shape_err(e.to_string()))?;
    let mut names: Vec<String> = tensors.keys().cloned().collect();
    names.sort();
    for name in &names {
        check_values(path, name, &tensors[name])?;
    }
    let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
    let net = Net::new(config, vb).map_err(|e| shape_err(e.to_string()))?;
    let expected = expected_names(config);
    let extra: Vec<&String> = names.iter().filter(|n| !expected.contains(n)).collect();
    if !extra.is_empty() {
        return Err(shape_err(format!("unexpected tensors {extra:?}")));
    }
    Ok(net)
}

/// The largest weight magnitude accepted: trained predictors stay below 100;
/// beyond this the network's activations overflow f32.
pub const MAX_WEIGHT_MAGNITUDE: f32 = 1e4;

fn check_values(path: &Path, name: &str, t: &Tensor) -> Result<(), WeightsError> {
    let err = |msg: String| WeightsError::Values {
        path: path.into(),
        tensor: name.to_string(),
        msg,
    };
    let values = t
        .flatten_all()
        .and_then(|f| f.to_vec1::<f32>())
        .map_err(|e| err(e.to_string()))?;
    if let Some((i, v)) = values
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite() || v.abs() > MAX_WEIGHT_MAGNITUDE)
    {
        return Err(err(format!(
            "holds {v:e} at element {i} (weights must be finite and within ±{MAX_WEIGHT_MAGNITUDE:e})"
        )));
    }
    Ok(())
}

fn expected_names(cfg: &ModelConfig) -> Vec<String> {
    crate::net::parameter_specs(cfg)
        .into_iter()
        .map(|p| p.name)
        .collect()
}

/// Loads `.safetensors` (ours) or `.pth`/`.pt` (the authors' LSTM, with their
/// configuration: 4 layers, hidden 64, k = 5, translation-only normalization).
pub fn load(path: &Path) -> Result<LearnedModel, WeightsError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("pth") | Some("pt") => load_authors_pth(path),
        _ => load_safetensors(path),
    }
}

/// The authors' published state dict. Its 16 LSTM tensors are views into one
/// cuDNN flat storage at different offsets; candle's pickle reader applies each
/// view's storage offset (contiguous views only, which these are).
pub fn load_authors_pth(path: &Path) -> Result<LearnedModel, WeightsError> {
    if !path.is_file() {
        return Err(WeightsError::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let bytes = samosa_io::read_bytes(path, MAX_WEIGHTS_BYTES).map_err(|e| WeightsError::Io {
        path: path.into(),
        source: e,
    })?;
    load_authors_pth_bytes(&bytes, path)
}

/// [`load_authors_pth`] from the file's bytes (e.g. the published weights built
/// into a binary); `path` names them in errors.
pub fn load_authors_pth_bytes(bytes: &[u8], path: &Path) -> Result<LearnedModel, WeightsError> {
    let tensors = read_pth_bytes(bytes).map_err(|e| WeightsError::Format {
        path: path.into(),
        msg: format!("PyTorch checkpoint: {e}"),
    })?;
    let config = ModelConfig::authors_lstm();
    let net = net_from_tensors(path, &config, tensors)?;
    let mut metadata = BTreeMap::new();
    metadata.insert(
        "source".into(),
        "SAMOSA authors' published MP weights (PyTorch)".into(),
    );
    Ok(LearnedModel {
        config,
        net,
        metadata,
    })
}

/// The tensors of a PyTorch zip checkpoint holding a bare state dict, read from
/// memory (candle's reader takes a path). Each tensor honours its view's storage
/// offset; only contiguous views are read.
fn read_pth_bytes(bytes: &[u8]) -> candle_core::Result<HashMap<String, Tensor>> {
    use candle_core::pickle::{Object, Stack};
    use std::io::Read;
    let err = |e: String| candle_core::Error::Msg(e);
    let mut zip =
        zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| err(e.to_string()))?;
    let pkl = zip
        .file_names()
        .filter_map(|n| n.ok().map(|n| n.into_owned()))
        .find(|n| n.ends_with("data.pkl"))
        .ok_or_else(|| err("no data.pkl in the archive".into()))?;
    let dir = std::path::PathBuf::from(pkl.trim_end_matches(".pkl"));
    let mut stack = Stack::empty();
    {
        let file = zip.by_name(&pkl).map_err(|e| err(e.to_string()))?;
        stack.read_loop(&mut std::io::BufReader::new(file))?;
    }
    let Object::Dict(entries) = stack.finalize()? else {
        return Err(err("data.pkl does not hold a state dict".into()));
    };
    let mut out = HashMap::new();
    for (name, value) in entries {
        let Some(info) = value.into_tensor_info(name, &dir)? else {
            continue;
        };
        if !info.layout.is_contiguous() {
            return Err(err(format!("{}: a non-contiguous view", info.name)));
        }
        let mut file = zip.by_name(&info.path).map_err(|e| err(e.to_string()))?;
        let mut data = Vec::new();
        file.read_to_end(&mut data)?;
        // candle's layout offset is in bytes already
        let start = info.layout.start_offset();
        let len = info.layout.shape().elem_count() * info.dtype.size_in_bytes();
        let slice = data
            .get(start..start + len)
            .ok_or_else(|| err(format!("{}: storage too short", info.name)))?;
        let t = Tensor::from_raw_buffer(slice, info.dtype, info.layout.dims(), &Device::Cpu)?;
        out.insert(info.name, t);
    }
    Ok(out)
}

fn meta_value<'a>(
    path: &Path,
    meta: &'a HashMap<String, String>,
    key: &str,
) -> Result<&'a str, WeightsError> {
    meta.get(key)
        .map(|s| s.as_str())
        .ok_or_else(|| WeightsError::Metadata {
            path: path.into(),
            key: key.into(),
            msg: "missing (not a samosa-mp weights file?)".into(),
        })
}

fn meta_parse<T: std::str::FromStr>(
    path: &Path,
    meta: &HashMap<String, String>,
    key: &str,
) -> Result<T, WeightsError>
where
    T::Err: std::fmt::Display,
{
    let v = meta_value(path, meta, key)?;
    v.parse::<T>().map_err(|e| WeightsError::Metadata {
        path: path.into(),
        key: key.into(),
        msg: format!("cannot parse '{v}': {e}"),
    })
}

/// Loads one of our `.safetensors` files, configured from its metadata.
pub fn load_safetensors(path: &Path) -> Result<LearnedModel, WeightsError> {
    let bytes = samosa_io::read_bytes(path, MAX_WEIGHTS_BYTES).map_err(|e| WeightsError::Io {
        path: path.into(),
        source: e,
    })?;
    load_safetensors_bytes(&bytes, path)
}

/// [`load_safetensors`] from bytes in memory (e.g. weights built into a binary);
/// `path` names them in errors.
pub fn load_safetensors_bytes(bytes: &[u8], path: &Path) -> Result<LearnedModel, WeightsError> {
    let (_, header) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| WeightsError::Format {
            path: path.into(),
            msg: format!("safetensors header: {e}"),
        })?;
    let meta = header.metadata().clone().unwrap_or_default();
    let format = meta_value(path, &meta, "format")?;
    if format != FORMAT {
        return Err(WeightsError::Metadata {
            path: path.into(),
            key: "format".into(),
            msg: format!("expected '{FORMAT}', found '{format}'"),
        });
    }
    let config = ModelConfig {
        kind: meta_parse(path, &meta, "kind")?,
        context: meta_parse(path, &meta, "context")?,
        layers: meta_parse(path, &meta, "layers")?,
        hidden: meta_parse(path, &meta, "hidden")?,
        normalization: meta_parse::<Normalization>(path, &meta, "normalization")?,
    };
    if config.context == 0
        || config.hidden == 0
        || (config.kind == ModelKind::Lstm && config.layers == 0)
    {
        return Err(WeightsError::Metadata {
            path: path.into(),
            key: "context/layers/hidden".into(),
            msg: "must be positive".into(),
        });
    }
    let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| {
        WeightsError::Format {
            path: path.into(),
            msg: e.to_string(),
        }
    })?;
    let net = net_from_tensors(path, &config, tensors)?;
    Ok(LearnedModel {
        config,
        net,
        metadata: meta.into_iter().collect(),
    })
}

/// Writes tensors with the configuration and `extra` metadata.
pub fn save_safetensors(
    path: &Path,
    config: &ModelConfig,
    tensors: &BTreeMap<String, Tensor>,
    extra: &BTreeMap<String, String>,
) -> Result<(), WeightsError> {
    let mut meta: HashMap<String, String> =
        extra.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    meta.insert("format".into(), FORMAT.into());
    meta.insert("kind".into(), config.kind.to_string());
    meta.insert("context".into(), config.context.to_string());
    meta.insert("layers".into(), config.layers.to_string());
    meta.insert("hidden".into(), config.hidden.to_string());
    meta.insert("normalization".into(), config.normalization.to_string());
    let tensors: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(k, t)| Ok((k.clone(), t.to_dtype(DType::F32)?.contiguous()?)))
        .collect::<candle_core::Result<_>>()
        .map_err(|e| WeightsError::Write {
            path: path.into(),
            msg: e.to_string(),
        })?;
    // Write to a temporary name and rename, so an interrupted run never leaves a torn file.
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::serialize_to_file(tensors, Some(meta), &tmp).map_err(|e| WeightsError::Write {
        path: path.into(),
        msg: e.to_string(),
    })?;
    std::fs::rename(&tmp, path).map_err(|e| WeightsError::Write {
        path: path.into(),
        msg: e.to_string(),
    })
}

#[cfg(feature = "train")]
/// The tensors of a `.safetensors` file, by name.
pub fn load_tensors(path: &Path) -> Result<HashMap<String, Tensor>, WeightsError> {
    let bytes = samosa_io::read_bytes(path, MAX_WEIGHTS_BYTES).map_err(|e| WeightsError::Io {
        path: path.into(),
        source: e,
    })?;
    candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| WeightsError::Format {
        path: path.into(),
        msg: e.to_string(),
    })
}
