//! Run-time choice of the compute backend.
//!
//! burn 0.22 picks the backend from the device a tensor lives on, so the whole program is written once against
//! `Tensor<D>` and the user chooses with `--device`: `cpu` (burn-flex, the default), `ndarray` (burn-ndarray, kept
//! selectable, slower) or `wgpu` (any Vulkan/Metal/DX12 adapter, Mesa's lavapipe included). A wgpu device is created
//! lazily by burn and would panic at first use without an adapter, so [`open`] probes it once and turns a missing
//! adapter into an error.

use burn::prelude::*;

/// The backends the user can select.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// burn-flex: pure-Rust CPU backend (default).
    Cpu,
    /// burn-ndarray: the older CPU backend (deprecated upstream, slower).
    Ndarray,
    /// burn-wgpu: our WGSL kernels on any wgpu adapter.
    Wgpu,
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Backend::Cpu => "cpu",
            Backend::Ndarray => "ndarray",
            Backend::Wgpu => "wgpu",
        })
    }
}

/// Opens the device for `backend`, checking that a wgpu adapter really exists.
pub fn open(backend: Backend) -> anyhow::Result<Device> {
    match backend {
        Backend::Cpu => Ok(Device::flex()),
        #[allow(deprecated)]
        Backend::Ndarray => Ok(Device::ndarray()),
        Backend::Wgpu => open_wgpu(),
    }
}

/// The wgpu device, or an error when no adapter can be initialised.
pub fn open_wgpu() -> anyhow::Result<Device> {
    let device = Device::wgpu(DeviceKind::DefaultDevice);
    let probe = device.clone();
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(move || {
        let t = Tensor::<1>::from_floats([1.0, 2.0], &probe);
        t.sum().into_scalar::<f32>()
    });
    std::panic::set_hook(previous_hook);
    match result {
        Ok(v) if v == 3.0 => Ok(device),
        Ok(v) => anyhow::bail!("the wgpu device computed 1 + 2 = {v}; the adapter is broken"),
        Err(_) => anyhow::bail!(
            "no wgpu adapter could be initialised (install a Vulkan driver, e.g. mesa-vulkan-drivers for lavapipe)"
        ),
    }
}

/// Whether the environment demands a working wgpu adapter (`AVATARBACK_REQUIRE_WGPU=1`), as CI does.
pub fn wgpu_required() -> bool {
    std::env::var("AVATARBACK_REQUIRE_WGPU").map(|v| v == "1").unwrap_or(false)
}

/// The wgpu device for a test: `None` (skip) when no adapter is found, unless `AVATARBACK_REQUIRE_WGPU=1`, in which
/// case a missing adapter is a test failure.
pub fn wgpu_for_tests() -> Option<Device> {
    match open_wgpu() {
        Ok(d) => Some(d),
        Err(e) if wgpu_required() => panic!("AVATARBACK_REQUIRE_WGPU=1 but {e}"),
        Err(e) => {
            eprintln!("skipping wgpu checks: {e}");
            None
        }
    }
}
