//! Writing rendered images: PNG (clamped to [0,1], 8-bit sRGB-agnostic) and raw float32 safetensors.
//!
//! Both are written to a temporary file and renamed, so an interrupted run never leaves a corrupted output.

use std::path::Path;

use anyhow::{Context, Result};

/// Writes an [H,W,3] float image as an 8-bit PNG, clamping to [0,1].
pub fn write_rgb_png(path: &Path, rgb: &[f32], width: u32, height: u32) -> Result<()> {
    let bytes: Vec<u8> = rgb.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8).collect();
    let img = image::RgbImage::from_raw(width, height, bytes).context("image size does not match its data")?;
    let tmp = tmp_path(path);
    img.save_with_format(&tmp, image::ImageFormat::Png).with_context(|| format!("cannot write {}", path.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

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
    let tmp = tmp_path(path);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

fn tmp_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}
