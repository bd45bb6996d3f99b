//! Loading a real FLAME model converted by `scripts/convert_flame.py` (safetensors).
//!
//! The FLAME pickles are under a non-commercial licence and need chumpy to unpickle, so the user converts their own
//! copy once; this loader reads only the converted file. Tensors keep FLAME's pickle layout (`shapedirs` \[V,3,K\],
//! `posedirs` \[V,3,36\], dense `J_regressor` \[5,V\], `weights` \[V,5\], `f` \[F,3\]) and are rearranged here into the
//! component-major layout of [`ModelArrays`]. When the file carries the two 15-vertex lip rings
//! (`lip_ring_upper`, `lip_ring_lower`), the GaussianAvatars teeth are added (5023 → 5143 vertices,
//! 9976 → 10144 faces); a file that already has 5143 vertices (an export of GaussianAvatars' own model) is used as
//! is. Every error names the file and the tensor.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use super::arrays::ModelArrays;
use super::lbs::{NUM_JOINTS, PARENTS, POSE_FEATURES};
use super::region::Region;
use super::teeth;
use super::HeadError;
use crate::error::input_error;

/// FLAME's identity-space size; the remaining `shapedirs` components are expressions.
pub const FLAME_SHAPE_DIM: usize = 300;
/// Vertices of FLAME without teeth.
pub const FLAME_VERTICES: usize = 5023;
/// Vertices of the GaussianAvatars mesh (FLAME + teeth).
pub const GA_VERTICES: usize = FLAME_VERTICES + teeth::TEETH_VERTICES;

/// Reads and validates a converted FLAME file.
pub fn load(path: &Path) -> anyhow::Result<ModelArrays> {
    let bytes = std::fs::read(path).map_err(|e| input_error(path, format!("cannot read the FLAME file: {e}")))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| {
        input_error(
            path,
            format!("not a safetensors file ({e}); convert the FLAME pickle with scripts/convert_flame.py"),
        )
    })?;
    let (_, metadata) = SafeTensors::read_metadata(&bytes).map_err(|e| input_error(path, e.to_string()))?;
    let meta: HashMap<String, String> = metadata.metadata().clone().unwrap_or_default();
    let reader = Reader { path, st: &st };

    let (v_template, vshape) = reader.floats("v_template", 2)?;
    let v = vshape[0];
    reader.expect_dim("v_template", &vshape, 1, 3)?;
    let (faces_flat, fshape) = reader.ints("f", 2)?;
    reader.expect_dim("f", &fshape, 1, 3)?;
    let (shapedirs, sshape) = reader.floats("shapedirs", 3)?;
    reader.expect_dim("shapedirs", &sshape, 0, v)?;
    reader.expect_dim("shapedirs", &sshape, 1, 3)?;
    let (posedirs, pshape) = reader.floats("posedirs", 3)?;
    reader.expect_dim("posedirs", &pshape, 0, v)?;
    reader.expect_dim("posedirs", &pshape, 1, 3)?;
    reader.expect_dim("posedirs", &pshape, 2, POSE_FEATURES)?;
    let (j_regressor, jshape) = reader.floats("J_regressor", 2)?;
    reader.expect_dim("J_regressor", &jshape, 0, NUM_JOINTS)?;
    reader.expect_dim("J_regressor", &jshape, 1, v)?;
    let (weights, wshape) = reader.floats("weights", 2)?;
    reader.expect_dim("weights", &wshape, 0, v)?;
    reader.expect_dim("weights", &wshape, 1, NUM_JOINTS)?;
    reader.check_kintree()?;

    let k = sshape[2];
    let n_shape = meta.get("n_shape").and_then(|s| s.parse().ok()).unwrap_or(FLAME_SHAPE_DIM.min(k)).min(k);
    let n_expr = k - n_shape;
    let faces: Vec<[u32; 3]> = faces_flat.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect();
    let (shape_part, expr_part) = split_components(&to_component_major(&shapedirs, v, k), n_shape, v);
    let mut arrays = ModelArrays {
        name: meta.get("source").cloned().unwrap_or_else(|| "flame".into()),
        v_template: v_template.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        face_regions: vec![Region::Other; faces.len()],
        faces,
        n_shape,
        n_expr,
        shapedirs: shape_part,
        exprdirs: expr_part,
        posedirs: to_component_major(&posedirs, v, POSE_FEATURES),
        j_regressor,
        weights,
    };
    if let Some(labels) = reader.optional_ints("face_region")? {
        apply_region_labels(&mut arrays, &labels).map_err(|e| input_error(path, e.to_string()))?;
    }
    let rings = (reader.optional_ints("lip_ring_upper")?, reader.optional_ints("lip_ring_lower")?);
    match rings {
        (Some(up), Some(lo)) => {
            let ring = |r: &[i64], name: &str| -> anyhow::Result<[u32; teeth::RING]> {
                let vals: Vec<u32> = r.iter().map(|&x| x as u32).collect();
                vals.try_into().map_err(|_| input_error(path, format!("{name} must have {} entries", teeth::RING)))
            };
            let (up, lo) = (ring(&up, "lip_ring_upper")?, ring(&lo, "lip_ring_lower")?);
            teeth::add_teeth(&mut arrays, &up, &lo).map_err(|e| input_error(path, e.to_string()))?;
        }
        (None, None) if arrays.num_vertices() == FLAME_VERTICES => {
            eprintln!(
                "warning: {}: no lip rings, so the GaussianAvatars teeth are not added ({FLAME_VERTICES} vertices); \
                 GA/VHAP parameter files expect {GA_VERTICES} (see scripts/convert_flame.py --lip-rings)",
                path.display()
            );
        }
        (None, None) => {}
        _ => return Err(input_error(path, "lip_ring_upper and lip_ring_lower must be given together")),
    }
    arrays.validate().map_err(|e| input_error(path, e.to_string()))?;
    Ok(arrays)
}

/// Typed access to the tensors of one file, with errors naming the file and tensor.
struct Reader<'a> {
    path: &'a Path,
    st: &'a SafeTensors<'a>,
}

impl Reader<'_> {
    fn view(&self, name: &str) -> anyhow::Result<safetensors::tensor::TensorView<'_>> {
        self.st.tensor(name).map_err(|_| input_error(self.path, format!("tensor `{name}` is missing")))
    }

    fn floats(&self, name: &str, rank: usize) -> anyhow::Result<(Vec<f32>, Vec<usize>)> {
        let t = self.view(name)?;
        let shape = t.shape().to_vec();
        if shape.len() != rank {
            return Err(input_error(self.path, format!("tensor `{name}` has shape {shape:?}, expected rank {rank}")));
        }
        let data = t.data();
        let vals: Vec<f32> = match t.dtype() {
            Dtype::F32 => data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
            Dtype::F64 => {
                data.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f32).collect()
            }
            other => {
                return Err(input_error(self.path, format!("tensor `{name}` has dtype {other:?}, expected F32 or F64")))
            }
        };
        if vals.iter().any(|x| !x.is_finite()) {
            return Err(input_error(self.path, format!("tensor `{name}` contains NaN or infinite values")));
        }
        Ok((vals, shape))
    }

    fn ints(&self, name: &str, rank: usize) -> anyhow::Result<(Vec<i64>, Vec<usize>)> {
        let t = self.view(name)?;
        let shape = t.shape().to_vec();
        if shape.len() != rank {
            return Err(input_error(self.path, format!("tensor `{name}` has shape {shape:?}, expected rank {rank}")));
        }
        let d = t.data();
        let vals: Vec<i64> = match t.dtype() {
            Dtype::I32 => d.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64).collect(),
            Dtype::U32 => d.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64).collect(),
            Dtype::I64 => d.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().unwrap_or([0; 8]))).collect(),
            Dtype::U64 => {
                d.chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as i64).collect()
            }
            other => {
                return Err(input_error(
                    self.path,
                    format!("tensor `{name}` has dtype {other:?}, expected an integer type"),
                ))
            }
        };
        Ok((vals, shape))
    }

    fn optional_ints(&self, name: &str) -> anyhow::Result<Option<Vec<i64>>> {
        if self.st.tensor(name).is_err() {
            return Ok(None);
        }
        let t = self.view(name)?;
        let rank = t.shape().len();
        Ok(Some(self.ints(name, rank)?.0))
    }

    fn expect_dim(&self, name: &str, shape: &[usize], axis: usize, want: usize) -> anyhow::Result<()> {
        if shape[axis] == want {
            Ok(())
        } else {
            Err(input_error(
                self.path,
                format!("tensor `{name}` has shape {shape:?}; dimension {axis} should be {want}"),
            ))
        }
    }

    /// When present, the kinematic tree must be FLAME's (root stored as −1 or 2³²−1).
    fn check_kintree(&self) -> anyhow::Result<()> {
        let Some(tree) = self.optional_ints("kintree_table")? else { return Ok(()) };
        if tree.len() != 2 * NUM_JOINTS {
            return Err(input_error(self.path, "tensor `kintree_table` must have shape [2, 5]"));
        }
        let parents: Vec<i64> =
            tree[..NUM_JOINTS].iter().map(|&p| if p == u32::MAX as i64 || p < 0 { -1 } else { p }).collect();
        if parents.iter().zip(PARENTS).any(|(&a, b)| a != b as i64) {
            return Err(input_error(
                self.path,
                format!("tensor `kintree_table` has parents {parents:?}; FLAME's are {PARENTS:?}"),
            ));
        }
        Ok(())
    }
}

/// [V,3,K] (pickle layout) → [K][V·3].
fn to_component_major(data: &[f32], v: usize, k: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; data.len()];
    for vi in 0..v {
        for c in 0..3 {
            for ki in 0..k {
                out[ki * v * 3 + vi * 3 + c] = data[(vi * 3 + c) * k + ki];
            }
        }
    }
    out
}

/// Splits [K][V·3] into the first `n_shape` components and the rest.
fn split_components(data: &[f32], n_shape: usize, v: usize) -> (Vec<f32>, Vec<f32>) {
    let cut = n_shape * v * 3;
    (data[..cut].to_vec(), data[cut..].to_vec())
}

/// Applies per-face region codes (the index into [`Region::ALL`]) written by the converter.
fn apply_region_labels(arrays: &mut ModelArrays, labels: &[i64]) -> Result<(), HeadError> {
    if labels.len() != arrays.num_faces() {
        return Err(HeadError::RegionLabelCount { labels: labels.len(), faces: arrays.num_faces() });
    }
    for (r, &code) in arrays.face_regions.iter_mut().zip(labels) {
        *r = *Region::ALL.get(code as usize).ok_or(HeadError::UnknownRegionCode(code))?;
    }
    Ok(())
}
