//! Writing rendered images: PNG (clamped to \[0,1\], 8-bit sRGB-agnostic) and raw float32 safetensors.
//!
//! Both are written to a temporary file and renamed, so an interrupted run never leaves a corrupted output.

use std::path::Path;

use anyhow::Result;

/// Writes named float32 tensors to a safetensors file.
pub fn write_raw_safetensors(path: &Path, tensors: &[(&str, &[f32], Vec<usize>)]) -> Result<()> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(name, data, shape)| {
            let view = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                shape.clone(),
                bytemuck::cast_slice(data),
            )
            .map_err(|e| anyhow::anyhow!("tensor {name}: {e}"))?;
            Ok((name.to_string(), view))
        })
        .collect::<Result<_>>()?;
    let bytes = safetensors::serialize(views, None)?;
    crate::files::write_atomically(path, &bytes)
}
