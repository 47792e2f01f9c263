//! `--device cpu|cuda|metal`.

use anyhow::Result;
use candle_core::Device;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceArg {
    Cpu,
    Cuda,
    Metal,
}

impl DeviceArg {
    pub fn device(self) -> Result<Device> {
        match self {
            DeviceArg::Cpu => Ok(Device::Cpu),
            DeviceArg::Cuda => {
                if !candle_core::utils::cuda_is_available() {
                    anyhow::bail!("--device cuda: this samosa was built without CUDA (rebuild with `--features cuda`)");
                }
                Ok(Device::new_cuda(0)?)
            }
            DeviceArg::Metal => {
                if !candle_core::utils::metal_is_available() {
                    anyhow::bail!("--device metal: this samosa was built without Metal (rebuild with `--features metal`)");
                }
                Ok(Device::new_metal(0)?)
            }
        }
    }
}
