//! A WGSL kernel from `shaders/`, its launch, and the buffers the splat passes share.
//!
//! Each pass is one `.wgsl` file; the projection and rasterisation passes get `splat_common.wgsl` (and the
//! projection passes `splat_trace.wgsl`) prepended, so the maths lives in one place on the GPU side too. Kernels are
//! compiled by wgpu from WGSL through burn's `template` feature (`SourceKernel`).

use burn::backend::wgpu::{KernelSource, SourceKernel, SourceTemplate};
use burn::tensor::DType;
use cubecl::{prelude::KernelId, server::Handle, server::KernelArguments, CubeCount, CubeDim};

use crate::splat::op::{RadiusRule, RenderSetup, StopRule};

pub const COMMON: &str = include_str!("../../../shaders/splat_common.wgsl");
pub const TRACE: &str = include_str!("../../../shaders/splat_trace.wgsl");

/// Threads per workgroup of the one-dimensional passes.
pub const WG: u32 = 256;

/// One WGSL pass: its name (for the kernel cache), full source and workgroup shape.
#[derive(Debug, Clone)]
pub struct WgslPass {
    pub name: &'static str,
    pub source: String,
    pub cube_dim: CubeDim,
}

impl WgslPass {
    /// A pass from its own source, with the given shared prelude files prepended.
    pub fn new(name: &'static str, body: &str, prelude: &[&str], cube_dim: CubeDim) -> Self {
        let mut source = String::new();
        for p in prelude {
            source.push_str(p);
            source.push('\n');
        }
        source.push_str(body);
        Self { name, source, cube_dim }
    }
}

impl KernelSource for WgslPass {
    fn source(&self) -> SourceTemplate {
        SourceTemplate::new(self.source.clone())
    }
    fn id(&self) -> KernelId {
        KernelId::new::<Self>().info((self.name, self.cube_dim))
    }
    fn lang(&self) -> &'static str {
        "wgsl"
    }
}

/// Launches `pass` with `count` workgroups over `buffers` (in binding order).
pub fn launch(client: &super::Client, pass: WgslPass, count: CubeCount, buffers: Vec<Handle>) {
    let cube_dim = pass.cube_dim;
    client.launch(
        Box::new(SourceKernel::new(pass, cube_dim)),
        count,
        KernelArguments::new().with_buffers(buffers.into_iter().map(|h| h.binding()).collect()),
    );
}

/// Workgroups for `n` threads of a one-dimensional pass, folded into two dimensions past the 65535 limit.
pub fn groups_1d(n: usize) -> CubeCount {
    let groups = (n as u32).div_ceil(WG).max(1);
    let x = groups.min(65535);
    CubeCount::Static(x, groups.div_ceil(x), 1)
}

/// The `cam` buffer (see splat_common.wgsl for the layout).
pub fn cam_params(setup: &RenderSetup) -> [f32; 24] {
    let c = &setup.camera;
    let r = c.rotation();
    let t = c.translation();
    let centre = c.center();
    let o = &setup.options;
    let row = |i: usize| [r.col(0)[i], r.col(1)[i], r.col(2)[i]];
    let [r0, r1, r2] = [row(0), row(1), row(2)];
    [
        r0[0],
        r0[1],
        r0[2],
        r1[0],
        r1[1],
        r1[2],
        r2[0],
        r2[1],
        r2[2],
        t.x,
        t.y,
        t.z,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        centre.x,
        centre.y,
        centre.z,
        o.near,
        o.far,
        o.eps2d,
        o.max_alpha,
        o.smooth_cutoff,
    ]
}

/// The `info` buffer (see splat_common.wgsl for the layout).
pub fn info_params(setup: &RenderSetup, n: usize, m: usize, sort_size: usize) -> [u32; 12] {
    let (gw, gh) = setup.tile_grid();
    let o = &setup.options;
    [
        n as u32,
        setup.sh_coeffs as u32,
        setup.sh_active as u32,
        m as u32,
        setup.camera.width,
        setup.camera.height,
        gw,
        gh,
        matches!(o.radius_rule, RadiusRule::GsplatOpacityAware) as u32,
        matches!(o.stop_rule, StopRule::LessEqual) as u32,
        o.antialiased as u32,
        sort_size as u32,
    ]
}

/// Uploads plain data; never a zero-sized buffer (wgpu rejects empty bindings).
pub fn upload<T: bytemuck::Pod>(client: &super::Client, data: &[T]) -> Handle {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    if bytes.is_empty() {
        client.create_from_slice(&[0u8; 16])
    } else {
        client.create_from_slice(bytes)
    }
}

/// An uninitialised buffer of `n` 4-byte elements (at least one).
pub fn scratch(client: &super::Client, n: usize) -> Handle {
    client.empty(n.max(4) * 4)
}

/// The dtype of our float buffers.
pub const F32: DType = DType::F32;
/// The dtype of our index buffers exposed as int tensors.
pub const I32: DType = DType::I32;
