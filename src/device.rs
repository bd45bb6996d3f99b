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
///
/// Adapters are enumerated through wgpu itself first (Vulkan, Metal or DX12, the APIs CubeCL runs on), so a machine
/// without one gets an error instead of burn's panic, and no process-wide panic hook has to be swapped (which would
/// race with other threads). Then one tiny computation checks that the adapter really works.
pub fn open_wgpu() -> anyhow::Result<Device> {
    if !has_wgpu_adapter() {
        anyhow::bail!(
            "no wgpu adapter could be initialised (install a Vulkan driver, e.g. mesa-vulkan-drivers for lavapipe)"
        );
    }
    let device = Device::wgpu(DeviceKind::DefaultDevice);
    let t = Tensor::<1>::from_floats([1.0, 2.0], &device);
    match t.sum().into_scalar::<f32>() {
        3.0 => Ok(device),
        v => anyhow::bail!("the wgpu device computed 1 + 2 = {v}; the adapter is broken"),
    }
}

/// Whether wgpu sees at least one adapter of a primary API (probed once per process).
fn has_wgpu_adapter() -> bool {
    static FOUND: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FOUND.get_or_init(|| {
        use cubecl::wgpu::wgpu;
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        !block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY)).is_empty()
    })
}

/// Drives a future that native wgpu resolves without an event loop.
fn block_on<F: std::future::Future>(future: F) -> F::Output {
    let mut future = std::pin::pin!(future);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    loop {
        if let std::task::Poll::Ready(v) = future.as_mut().poll(&mut cx) {
            return v;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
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
