//! What an avatar poses into and how it is rendered: 3D Gaussians (GaussianAvatars) or 2D Gaussian surfels
//! (SurFhead), behind one type so that every consumer — training, evaluation, the AvatarBack stages, animation —
//! renders either kind through the same call.
//!
//! [`Posed::render`] gives the colour, alpha, depth and radii every consumer needs; [`Posed::render_surface`] also
//! gives a surfel render's geometric maps (normals, median depth, distortion) for SurFhead's geometry losses.
//! Surfels take the 3D renderer's near/far planes, alpha clamp and SH degree; their own settings (distortion form)
//! come from the caller when it needs them.

use burn::prelude::*;

use crate::splat::surfel::DistortionForm;
use crate::splat::{render, render_surfels, Camera, Gaussians, RenderOptions, RenderOutput, SurfelOptions};
use crate::splat::{SurfelOutput, Surfels};

/// An avatar posed at one timestep, in world space, ready for its renderer.
// The variants differ by one tensor handle (the Jacobians); boxing either would only add an allocation per pose.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Posed {
    /// 3D Gaussians (GaussianAvatars).
    Gaussians(Gaussians),
    /// 2D Gaussian surfels with per-surfel Jacobians (SurFhead).
    Surfels(Surfels),
}

impl Posed {
    /// Number of primitives.
    pub fn len(&self) -> usize {
        match self {
            Posed::Gaussians(g) => g.len(),
            Posed::Surfels(s) => s.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The 3D Gaussians, when these are Gaussians.
    pub fn gaussians(&self) -> Option<&Gaussians> {
        match self {
            Posed::Gaussians(g) => Some(g),
            Posed::Surfels(_) => None,
        }
    }

    /// World positions \[N,3\].
    pub fn means(&self) -> &Tensor<2> {
        match self {
            Posed::Gaussians(g) => &g.means,
            Posed::Surfels(s) => &s.means,
        }
    }

    /// Logit opacities \[N\].
    pub fn logit_opacities(&self) -> &Tensor<1> {
        match self {
            Posed::Gaussians(g) => &g.logit_opacities,
            Posed::Surfels(s) => &s.logit_opacities,
        }
    }

    /// Mean world position of the primitives (the centre orbit cameras look at).
    pub fn centre(&self) -> glam::Vec3 {
        let v = self.means().clone().mean_dim(0).try_into_vec_as::<f32>().expect("f32 means");
        glam::Vec3::new(v[0], v[1], v[2])
    }

    /// Renders from `camera` over `background` (\[3\]). `grad_probe` is the densification probe of
    /// [`crate::splat::render`] (for surfels, the screen-space translation of each footprint).
    pub fn render(
        &self,
        camera: &Camera,
        background: Tensor<1>,
        options: &RenderOptions,
        grad_probe: Option<Tensor<1>>,
    ) -> RenderOutput {
        match self {
            Posed::Gaussians(g) => render(g, camera, background, options, grad_probe),
            Posed::Surfels(s) => {
                let opts = surfel_options(options, DistortionForm::MappedDepth);
                colour_part(render_surfels(s, camera, background, &opts, grad_probe))
            }
        }
    }

    /// Like [`Posed::render`], and for surfels also the whole surfel render (normals, median depth, distortion
    /// in the form `distortion`).
    pub fn render_surface(
        &self,
        camera: &Camera,
        background: Tensor<1>,
        options: &RenderOptions,
        distortion: DistortionForm,
        grad_probe: Option<Tensor<1>>,
    ) -> (RenderOutput, Option<SurfelOutput>) {
        match self {
            Posed::Gaussians(g) => (render(g, camera, background, options, grad_probe), None),
            Posed::Surfels(s) => {
                let out = render_surfels(s, camera, background, &surfel_options(options, distortion), grad_probe);
                (colour_part(out.clone()), Some(out))
            }
        }
    }
}

/// Surfel renderer options matching the 3D renderer's `options` (planes, alpha clamp, SH degree, smooth cut-off).
pub fn surfel_options(options: &RenderOptions, distortion: DistortionForm) -> SurfelOptions {
    SurfelOptions {
        max_alpha: options.max_alpha,
        near: options.near,
        far: options.far,
        sh_degree: options.sh_degree,
        stop_rule: options.stop_rule,
        distortion,
        smooth_cutoff: options.smooth_cutoff,
        ..SurfelOptions::default()
    }
}

/// The outputs a 3D render also has.
fn colour_part(out: SurfelOutput) -> RenderOutput {
    RenderOutput { rgb: out.rgb, alpha: out.alpha, depth: out.depth, radii: out.radii }
}

/// A world-space PLY as fixed primitives, with its SH degree: a 3DGS file (three scales) as Gaussians, a 2DGS
/// file (two scales) as surfels.
pub fn read_posed_ply(path: &std::path::Path, device: &Device) -> anyhow::Result<(Posed, u32)> {
    if crate::splat::ply::ply_scale_count(path)? == 2 {
        let (cloud, _) = crate::splat::surfel::read_surfel_ply(path)?;
        return Ok((Posed::Surfels(cloud.to_surfels(device)), cloud.sh_degree));
    }
    let cloud = crate::splat::ply::read_ply(path)?;
    Ok((Posed::Gaussians(cloud.to_gaussians(device)), cloud.sh_degree))
}
