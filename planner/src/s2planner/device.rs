//! `--device cpu|cuda|cuda:N`: where the model's parameters and every tensor of a forward pass live.
//!
//! The spelling is libtorch's (`cuda` is `cuda:0`). A CUDA device is checked before anything is built: with a
//! CPU-only libtorch, or a CUDA one without a visible GPU, or an index past the last GPU, the error says which and
//! what there is, instead of a libtorch failure halfway through a run.

use tch::Device;

/// Why a `--device` string cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    #[error("--device {0:?}: expected cpu, cuda or cuda:N")]
    Unknown(String),
    #[error(
        "--device {0}: this build's libtorch has no CUDA backend (scripts/setup.sh installs a CPU-only one; scripts/setup_libtorch.sh --cuda assembles a CUDA one); use --device cpu"
    )]
    NoCuda(String),
    #[error(
        "--device {0}: this libtorch has CUDA, but no NVIDIA GPU is visible (no GPU, no driver, or CUDA_VISIBLE_DEVICES hides them); use --device cpu"
    )]
    NoGpu(String),
    #[error("--device {spec}: this machine has {count} CUDA device(s), numbered from 0")]
    NoSuchGpu { spec: String, count: usize },
}

/// Parses a device string without looking at the machine.
pub fn parse_device_name(spec: &str) -> Result<Device, DeviceError> {
    let unknown = || DeviceError::Unknown(spec.to_string());
    match spec.trim() {
        "cpu" => Ok(Device::Cpu),
        "cuda" => Ok(Device::Cuda(0)),
        s => {
            let index = s.strip_prefix("cuda:").ok_or_else(unknown)?;
            if index.is_empty() || !index.bytes().all(|b| b.is_ascii_digit()) {
                return Err(unknown());
            }
            index.parse::<usize>().map(Device::Cuda).map_err(|_| unknown())
        }
    }
}

/// Parses a device string and checks that this process can use it (`resolve_device("cpu")` is always
/// `Device::Cpu`; the unit tests below show the errors).
pub fn resolve_device(spec: &str) -> Result<Device, DeviceError> {
    let device = parse_device_name(spec)?;
    if let Device::Cuda(index) = device {
        if !tch::Cuda::is_available() {
            // `has_cudart`: libtorch_cuda.so's hooks are registered (a CUDA libtorch, loaded), whatever the driver.
            let spec = spec.trim().to_string();
            return Err(if tch::utils::has_cudart() { DeviceError::NoGpu(spec) } else { DeviceError::NoCuda(spec) });
        }
        let count = tch::Cuda::device_count().max(0) as usize;
        if index >= count {
            return Err(DeviceError::NoSuchGpu { spec: spec.trim().to_string(), count });
        }
    }
    Ok(device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_as_libtorch_spells_them() {
        assert_eq!(parse_device_name("cpu"), Ok(Device::Cpu));
        assert_eq!(parse_device_name("cuda"), Ok(Device::Cuda(0)));
        assert_eq!(parse_device_name("cuda:3"), Ok(Device::Cuda(3)));
        for bad in ["", "gpu", "cuda:", "cuda:-1", "cuda:1x", "CUDA", "cuda:99999999999999999999999"] {
            assert!(matches!(parse_device_name(bad), Err(DeviceError::Unknown(_))), "{bad:?}");
        }
    }

    #[test]
    fn an_unavailable_gpu_is_a_clear_error() {
        if tch::Cuda::is_available() {
            let n = tch::Cuda::device_count() as usize;
            let e = resolve_device(&format!("cuda:{n}")).unwrap_err();
            assert_eq!(e, DeviceError::NoSuchGpu { spec: format!("cuda:{n}"), count: n });
        } else {
            let e = resolve_device("cuda").unwrap_err();
            let want = if tch::utils::has_cudart() {
                DeviceError::NoGpu("cuda".into())
            } else {
                DeviceError::NoCuda("cuda".into())
            };
            assert_eq!(e, want);
            assert!(e.to_string().contains("use --device cpu"), "{e}");
        }
    }
}
