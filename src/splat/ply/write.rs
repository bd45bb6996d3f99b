//! Writing a PLY: binary little endian, the properties of [`property_names`](super::property_names) (or their two-scale surfel variant)
//! in file order, atomically.

use std::path::Path;

use anyhow::Result;

use super::cloud::GaussianCloud;
use super::columns::SplatArrays;
use super::header::splat_property_names;

/// Writes a binary little-endian 3DGS PLY. The file is written to a temporary name and renamed, so a crash never
/// leaves a half-written file under `path`.
pub fn write_ply(path: &Path, cloud: &GaussianCloud) -> Result<()> {
    write_splats(path, &cloud.arrays())
}

/// Writes the arrays as a binary little-endian PLY with `arrays.scales` scale properties, atomically.
pub(crate) fn write_splats(path: &Path, arrays: &SplatArrays) -> Result<()> {
    arrays.check_lengths().map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    let names = splat_property_names(arrays.sh_degree, arrays.scales, arrays.binding.is_some());
    let mut bytes = header_text(arrays.len(), &names).into_bytes();
    bytes.reserve(arrays.len() * names.len() * 4);
    let mut row: Vec<f32> = Vec::with_capacity(names.len());
    for i in 0..arrays.len() {
        row.clear();
        push_row(arrays, i, &mut row);
        for v in &row {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    crate::files::write_atomically(path, &bytes)
}

/// The header of a binary little-endian PLY of `count` vertices with float properties `names`.
fn header_text(count: usize, names: &[String]) -> String {
    let mut header = format!("ply\nformat binary_little_endian 1.0\nelement vertex {count}\n");
    for name in names {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str("end_header\n");
    header
}

/// Appends splat `i`'s values in file order (normals zero, `f_rest_*` channel-major).
fn push_row(a: &SplatArrays, i: usize, row: &mut Vec<f32>) {
    let k = a.sh_coeffs();
    row.extend_from_slice(&a.means[3 * i..3 * i + 3]);
    row.extend_from_slice(&[0.0; 3]);
    let sh = &a.sh[i * k * 3..(i + 1) * k * 3];
    row.extend_from_slice(&sh[0..3]);
    for ch in 0..3 {
        for coeff in 1..k {
            row.push(sh[coeff * 3 + ch]);
        }
    }
    row.push(a.opacities[i]);
    row.extend_from_slice(&a.log_scales[a.scales * i..a.scales * (i + 1)]);
    row.extend_from_slice(&a.quats[4 * i..4 * i + 4]);
    if let Some(b) = a.binding {
        row.push(b[i] as f32);
    }
}
