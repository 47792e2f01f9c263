//! `--device cpu|cuda[:N]|metal[:N]`.

use anyhow::{Context, Result};
use candle_core::Device;

/// Where the model runs: the CPU, or the `N`-th CUDA / Metal device (0 when no
/// `:N` is given).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceArg {
    Cpu,
    Cuda(usize),
    Metal(usize),
}

impl std::str::FromStr for DeviceArg {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let s = s.trim().to_ascii_lowercase();
        let (kind, ordinal) = match s.split_once(':') {
            Some((kind, n)) => {
                let n = n
                    .parse::<usize>()
                    .map_err(|_| format!("{s:?}: the device number after ':' must be 0, 1, ..."))?;
                (kind, Some(n))
            }
            None => (s.as_str(), None),
        };
        match (kind, ordinal) {
            ("cpu", None) => Ok(DeviceArg::Cpu),
            ("cuda", n) => Ok(DeviceArg::Cuda(n.unwrap_or(0))),
            ("metal", n) => Ok(DeviceArg::Metal(n.unwrap_or(0))),
            _ => Err(format!(
                "unknown device {s:?} (expected cpu, cuda, cuda:N, metal or metal:N)"
            )),
        }
    }
}

impl std::fmt::Display for DeviceArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DeviceArg::Cpu => write!(f, "cpu"),
            DeviceArg::Cuda(n) => write!(f, "cuda:{n}"),
            DeviceArg::Metal(n) => write!(f, "metal:{n}"),
        }
    }
}

impl DeviceArg {
    pub fn device(self) -> Result<Device> {
        match self {
            DeviceArg::Cpu => Ok(Device::Cpu),
            DeviceArg::Cuda(n) => {
                if !candle_core::utils::cuda_is_available() {
                    anyhow::bail!("--device {self}: this samosa was built without CUDA (rebuild with `--features cuda`)");
                }
                Device::new_cuda(n).with_context(|| {
                    format!("--device {self}: no usable CUDA device {n} (is the NVIDIA driver installed and a GPU visible?)")
                })
            }
            DeviceArg::Metal(n) => {
                if !candle_core::utils::metal_is_available() {
                    anyhow::bail!("--device {self}: this samosa was built without Metal (rebuild with `--features metal`)");
                }
                Device::new_metal(n)
                    .with_context(|| format!("--device {self}: no usable Metal device {n}"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_devices_with_and_without_ordinals() {
        assert_eq!("cpu".parse(), Ok(DeviceArg::Cpu));
        assert_eq!("CUDA".parse(), Ok(DeviceArg::Cuda(0)));
        assert_eq!("cuda:1".parse(), Ok(DeviceArg::Cuda(1)));
        assert_eq!("metal:0".parse(), Ok(DeviceArg::Metal(0)));
        assert!("cpu:1".parse::<DeviceArg>().is_err());
        assert!("cuda:x".parse::<DeviceArg>().is_err());
        assert!("tpu".parse::<DeviceArg>().unwrap_err().contains("cuda:N"));
        assert_eq!(DeviceArg::Cuda(2).to_string(), "cuda:2");
    }

    #[test]
    fn a_cuda_request_without_cuda_is_an_error_not_a_panic() {
        if candle_core::utils::cuda_is_available() {
            return;
        }
        let err = DeviceArg::Cuda(0).device().unwrap_err().to_string();
        assert!(err.contains("--features cuda"), "{err}");
    }
}
