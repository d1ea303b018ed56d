//! Where the learned methods compute: burn's pure-Rust `flex` CPU backend by default, or a
//! GPU through wgpu (Vulkan, Metal or DX12: NVIDIA, AMD, Intel and Apple GPUs) when the crate
//! is built with the `wgpu` feature and the user asks for it. (burn's CUDA backend is not
//! offered: cubecl-cuda 0.11 downloads LLVM from the web while it builds, which failed on the
//! development machine, where only the crate registry is reachable.) One process-wide
//! choice, made once at start-up (like burn's `BURN_DEVICE`), so that training, inference,
//! benchmarks and the residual generators all agree.

use std::sync::OnceLock;

use burn::prelude::Device;

use crate::NnError;

/// A compute device the user can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ComputeDevice {
    /// burn's `flex` CPU backend (the default; the fused LSTM kernel runs here).
    Cpu,
    /// The default wgpu adapter: Vulkan, Metal or DX12 (needs the `wgpu` feature).
    Wgpu,
}

impl std::str::FromStr for ComputeDevice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s).map_err(|e| e.to_string())
    }
}

impl ComputeDevice {
    /// Parses `cpu` or `wgpu`.
    pub fn parse(name: &str) -> Result<Self, NnError> {
        match name {
            "cpu" => Ok(Self::Cpu),
            "wgpu" => Ok(Self::Wgpu),
            other => Err(NnError::Input(format!(
                "device `{other}` is not one of cpu, wgpu"
            ))),
        }
    }

    /// The name `parse` reads.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Wgpu => "wgpu",
        }
    }

    /// The burn device, or an error naming the cargo feature this build lacks.
    pub fn device(self) -> Result<Device, NnError> {
        match self {
            Self::Cpu => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(Default::default())),
            #[cfg(not(feature = "wgpu"))]
            Self::Wgpu => Err(NnError::Input(
                "device `wgpu` needs a build with the `wgpu` feature \
                 (cargo build --release -p aoifusion-cli --features wgpu)"
                    .into(),
            )),
        }
    }
}

static SELECTED: OnceLock<Device> = OnceLock::new();

/// Chooses the process's compute device; call it once, before any learned method runs.
/// A second call with another device is an error (the first choice stays).
pub fn select(kind: ComputeDevice) -> Result<(), NnError> {
    let device = kind.device()?;
    if kind != ComputeDevice::Cpu {
        probe(&device, kind)?;
    }
    let chosen = SELECTED.get_or_init(|| device.clone());
    if *chosen != device {
        return Err(NnError::Input(format!(
            "the compute device was already chosen ({chosen:?})"
        )));
    }
    Ok(())
}

/// Runs one tiny tensor operation on `device`: burn panics when a GPU backend finds no
/// adapter, which the user should see as an error, not a crash.
fn probe(device: &Device, kind: ComputeDevice) -> Result<(), NnError> {
    let device = device.clone();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let ran = std::panic::catch_unwind(move || {
        let t = burn::tensor::Tensor::<1>::from_floats([1.0f32, 2.0], &device);
        (t.clone() * t).sum().into_scalar::<f32>()
    });
    std::panic::set_hook(hook);
    match ran {
        Ok(v) if (v - 5.0).abs() < 1e-6 => Ok(()),
        Ok(v) => Err(NnError::Input(format!(
            "device `{}` computed 1*1 + 2*2 = {v}",
            kind.name()
        ))),
        Err(_) => Err(NnError::Input(format!(
            "device `{}`: no usable GPU adapter was found (a Vulkan, Metal or DX12 driver)",
            kind.name()
        ))),
    }
}

/// The process's compute device: the one [`select`]ed, else the `flex` CPU backend.
pub fn compute_device() -> Device {
    SELECTED.get_or_init(Device::flex).clone()
}

/// Whether `device` (with or without autodiff) is the `flex` CPU backend, where the fused
/// LSTM kernel is implemented.
pub fn is_flex(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_is_the_default_and_the_gpus_need_their_feature() {
        assert!(is_flex(&compute_device()));
        assert!(is_flex(&compute_device().autodiff()));
        assert_eq!(ComputeDevice::parse("cpu").unwrap(), ComputeDevice::Cpu);
        let err = ComputeDevice::parse("tpu").unwrap_err().to_string();
        assert!(
            err.contains("device `tpu` is not one of cpu, wgpu"),
            "{err}"
        );
        #[cfg(not(feature = "wgpu"))]
        assert!(ComputeDevice::Wgpu
            .device()
            .unwrap_err()
            .to_string()
            .contains("--features wgpu"));
        select(ComputeDevice::Cpu).unwrap();
    }
}
