//! Reading and writing VHAP/GaussianAvatars FLAME parameter files (`flame_param/NNNNN.npz`,
//! `canonical_flame_param.npz`).
//!
//! Keys and shapes follow docs/avatar.md §5.4: `translation`, `rotation`, `neck_pose`, `jaw_pose` (1,3),
//! `eyes_pose` (1,6), `shape` (S,), `expr` (1,E), `static_offset` (1,V,3), optionally `dynamic_offset` (1,V,3).
//! Reading accepts any shape with the right number of elements (a leading 1 or not), requires the pose and
//! coefficient keys, treats a missing `static_offset` as zero, and rejects NaN or infinite values.

use std::path::Path;

use super::npy::{read_npz, write_npz, NpyArray, Npz};
use super::DatasetError;
use crate::error::input_error;
use crate::head::FlameParams;

/// Reads one parameter file.
pub fn read_flame_params(path: &Path) -> anyhow::Result<FlameParams> {
    let npz = read_npz(path)?;
    flame_params_from_npz(&npz).map_err(|e| input_error(path, e.to_string()))
}

/// Builds [`FlameParams`] from the arrays of a parameter file.
pub fn flame_params_from_npz(npz: &Npz) -> Result<FlameParams, DatasetError> {
    let get = |key: &str| npz.get(key).ok_or_else(|| DatasetError::MissingKey(key.to_string()));
    let fixed = |key: &str, n: usize| -> Result<Vec<f32>, DatasetError> {
        let a = get(key)?;
        if a.len() != n {
            return Err(DatasetError::KeyLength { key: key.to_string(), shape: a.shape.clone(), n });
        }
        Ok(a.to_f32())
    };
    let arr3 = |key: &str| -> Result<[f32; 3], DatasetError> {
        let v = fixed(key, 3)?;
        Ok([v[0], v[1], v[2]])
    };
    let eyes = fixed("eyes_pose", 6)?;
    let offset = |key: &str| -> Result<Option<Vec<f32>>, DatasetError> {
        match npz.get(key) {
            None => Ok(None),
            Some(a) if a.len() % 3 == 0 && a.shape.last() == Some(&3) => Ok(Some(a.to_f32())),
            Some(a) => Err(DatasetError::OffsetShape { key: key.to_string(), shape: a.shape.clone() }),
        }
    };
    let params = FlameParams {
        shape: get("shape")?.to_f32(),
        expr: get("expr")?.to_f32(),
        rotation: arr3("rotation")?,
        neck_pose: arr3("neck_pose")?,
        jaw_pose: arr3("jaw_pose")?,
        eyes_pose: [eyes[0], eyes[1], eyes[2], eyes[3], eyes[4], eyes[5]],
        translation: arr3("translation")?,
        static_offset: offset("static_offset")?.unwrap_or_default(),
        dynamic_offset: offset("dynamic_offset")?,
    };
    if !params.is_finite() {
        return Err(DatasetError::NonFiniteParameters);
    }
    Ok(params)
}

/// The arrays of a parameter file, with VHAP's shapes. `num_vertices` sizes a zero `static_offset` when the
/// parameters carry none.
pub fn flame_params_to_npz(p: &FlameParams, num_vertices: usize) -> Npz {
    let mut npz = Npz::new();
    npz.insert("translation".into(), NpyArray::f32(&[1, 3], p.translation.to_vec()));
    npz.insert("rotation".into(), NpyArray::f32(&[1, 3], p.rotation.to_vec()));
    npz.insert("neck_pose".into(), NpyArray::f32(&[1, 3], p.neck_pose.to_vec()));
    npz.insert("jaw_pose".into(), NpyArray::f32(&[1, 3], p.jaw_pose.to_vec()));
    npz.insert("eyes_pose".into(), NpyArray::f32(&[1, 6], p.eyes_pose.to_vec()));
    npz.insert("shape".into(), NpyArray::f32(&[p.shape.len()], p.shape.clone()));
    npz.insert("expr".into(), NpyArray::f32(&[1, p.expr.len()], p.expr.clone()));
    let offset = if p.static_offset.is_empty() { vec![0.0; num_vertices * 3] } else { p.static_offset.clone() };
    npz.insert("static_offset".into(), NpyArray::f32(&[1, offset.len() / 3, 3], offset));
    if let Some(d) = &p.dynamic_offset {
        npz.insert("dynamic_offset".into(), NpyArray::f32(&[1, d.len() / 3, 3], d.clone()));
    }
    npz
}

/// Writes one parameter file.
pub fn write_flame_params(path: &Path, p: &FlameParams, num_vertices: usize) -> anyhow::Result<()> {
    write_npz(path, &flame_params_to_npz(p, num_vertices))
}
