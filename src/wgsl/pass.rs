//! One WGSL pass: its source (prelude files + body), its cache key, and its launch over a one- or two-dimensional
//! grid of workgroups.

use burn::backend::wgpu::{KernelSource, SourceKernel, SourceTemplate};
use cubecl::{prelude::KernelId, server::Handle, server::KernelArguments, CubeCount, CubeDim};

use super::Client;

/// Threads per workgroup of the one-dimensional passes.
pub const WG: u32 = 256;

/// One WGSL pass: its name (for the kernel cache), full source and workgroup shape.
#[derive(Debug, Clone)]
pub struct WgslPass {
    /// Identifies the pass in the kernel cache, together with the workgroup shape.
    pub name: &'static str,
    /// Complete WGSL source: the prelude files, then the pass's own file.
    pub source: String,
    /// Workgroup shape.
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
pub fn launch(client: &Client, pass: WgslPass, count: CubeCount, buffers: Vec<Handle>) {
    let cube_dim = pass.cube_dim;
    client.launch(
        Box::new(SourceKernel::new(pass, cube_dim)),
        count,
        KernelArguments::new().with_buffers(buffers.into_iter().map(cubecl::server::Handle::binding).collect()),
    );
}

/// Workgroups for `n` threads of a one-dimensional pass, folded into two dimensions past the 65535 limit.
pub fn groups_1d(n: usize) -> CubeCount {
    let groups = (n as u32).div_ceil(WG).max(1);
    let x = groups.min(65535);
    CubeCount::Static(x, groups.div_ceil(x), 1)
}
