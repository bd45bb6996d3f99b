//! The per-splat arrays a splat PLY stores, for any number of `scale_*` properties: three for 3DGS Gaussians, two
//! for 2DGS surfels. The reader and the writer work on these, so that [`super::GaussianCloud`] and the surfel cloud
//! share one implementation of the file format.

/// The owned arrays read from a PLY with `scales` log scales per splat.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct SplatColumns {
    /// N·3 positions.
    pub(crate) means: Vec<f32>,
    /// N·4 quaternions w, x, y, z.
    pub(crate) quats: Vec<f32>,
    /// N·`scales` log scales.
    pub(crate) log_scales: Vec<f32>,
    /// N logit opacities.
    pub(crate) opacities: Vec<f32>,
    /// N·K·3 SH coefficients, coefficient-major.
    pub(crate) sh: Vec<f32>,
    /// SH degree (K = (degree+1)²).
    pub(crate) sh_degree: u32,
    /// Face binding per splat, if the file has `binding_0`.
    pub(crate) binding: Option<Vec<i32>>,
}

/// The borrowed arrays of a splat PLY to write, with `scales` log scales per splat.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SplatArrays<'a> {
    /// N·3 positions.
    pub(crate) means: &'a [f32],
    /// N·4 quaternions w, x, y, z.
    pub(crate) quats: &'a [f32],
    /// N·`scales` log scales.
    pub(crate) log_scales: &'a [f32],
    /// N logit opacities.
    pub(crate) opacities: &'a [f32],
    /// N·K·3 SH coefficients, coefficient-major.
    pub(crate) sh: &'a [f32],
    /// SH degree (K = (degree+1)²).
    pub(crate) sh_degree: u32,
    /// Scale properties per splat (3 or 2).
    pub(crate) scales: usize,
    /// Face binding per splat, written as `binding_0`.
    pub(crate) binding: Option<&'a [i32]>,
}

impl SplatArrays<'_> {
    /// Number of splats.
    pub(crate) fn len(&self) -> usize {
        self.opacities.len()
    }

    /// SH coefficients per channel.
    pub(crate) fn sh_coeffs(&self) -> usize {
        ((self.sh_degree + 1) * (self.sh_degree + 1)) as usize
    }

    /// Checks that all arrays agree with `len()`.
    pub(crate) fn check_lengths(&self) -> Result<(), LengthMismatch> {
        let n = self.len();
        let checks = [
            ("means", self.means.len(), n * 3),
            ("quats", self.quats.len(), n * 4),
            ("log_scales", self.log_scales.len(), n * self.scales),
            ("sh", self.sh.len(), n * self.sh_coeffs() * 3),
            ("binding", self.binding.map_or(n, <[i32]>::len), n),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(LengthMismatch { name, got, want });
            }
        }
        Ok(())
    }
}

/// A property array whose length does not match the number of splats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{name} has {got} values, expected {want}")]
pub struct LengthMismatch {
    /// The property.
    pub name: &'static str,
    /// Values present.
    pub got: usize,
    /// Values expected.
    pub want: usize,
}
