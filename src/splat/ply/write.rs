//! Writing a PLY: binary little endian, the properties of [`property_names`] in file order, atomically.

use std::path::Path;

use anyhow::Result;

use super::cloud::GaussianCloud;
use super::header::property_names;

/// Writes a binary little-endian PLY. The file is written to a temporary name and renamed, so a crash never
/// leaves a half-written file under `path`.
pub fn write_ply(path: &Path, cloud: &GaussianCloud) -> Result<()> {
    cloud.check_lengths().map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    let names = property_names(cloud.sh_degree, cloud.binding.is_some());
    let mut header = format!("ply\nformat binary_little_endian 1.0\nelement vertex {}\n", cloud.len());
    for name in &names {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str("end_header\n");
    let k = cloud.sh_coeffs();
    let mut body = Vec::with_capacity(cloud.len() * names.len() * 4);
    for i in 0..cloud.len() {
        let mut row: Vec<f32> = Vec::with_capacity(names.len());
        row.extend_from_slice(&cloud.means[3 * i..3 * i + 3]);
        row.extend_from_slice(&[0.0; 3]);
        let sh = &cloud.sh[i * k * 3..(i + 1) * k * 3];
        row.extend_from_slice(&sh[0..3]);
        for ch in 0..3 {
            for coeff in 1..k {
                row.push(sh[coeff * 3 + ch]);
            }
        }
        row.push(cloud.opacities[i]);
        row.extend_from_slice(&cloud.log_scales[3 * i..3 * i + 3]);
        row.extend_from_slice(&cloud.quats[4 * i..4 * i + 4]);
        if let Some(b) = &cloud.binding {
            row.push(b[i] as f32);
        }
        for v in row {
            body.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut bytes = header.into_bytes();
    bytes.extend_from_slice(&body);
    crate::files::write_atomically(path, &bytes)
}
