//! Reading a motion: the per-frame head parameters that drive an animation, from one of three sources.
//!
//! * a VHAP/GaussianAvatars **dataset folder**: every `flame_param/<timestep>.npz`, in timestep order (the file
//!   names are the timestep numbers);
//! * a single **`flame_param.npz`** with stacked per-frame arrays, GaussianAvatars' keys and shapes (what GA saves
//!   next to a trained `point_cloud.ply`, and what its viewers take as a motion): `expr` (T, E), `rotation`,
//!   `neck_pose`, `jaw_pose`, `translation` (T, 3), `eyes_pose` (T, 6), optionally `shape` (S,) — other keys
//!   (`static_offset`, `dynamic_offset`) are ignored;
//! * another **run folder** (it has `run.json`): the per-timestep head parameters of its final avatar.
//!
//! The identity coefficients of the source, when it has them, come along so that the caller can tell a
//! self-reenactment (same subject) from a cross-reenactment. Every defect is an input error naming the file.

use std::path::{Path, PathBuf};

use super::frame::MotionFrame;
use crate::avatar::checkpoint::HostTensor;
use crate::avatar::export::read_avatar_tensors;
use crate::data::flame_param::read_flame_params;
use crate::data::npy::{read_npz, Npz};
use crate::error::input_error;

/// Where a motion came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionKind {
    /// A dataset folder's `flame_param/` sequence.
    Dataset,
    /// A stacked `flame_param.npz`.
    Npz,
    /// Another run's avatar.
    Run,
}

/// A motion: frames of head parameters and the source's identity.
#[derive(Debug, Clone)]
pub struct Motion {
    /// The source as given.
    pub source: PathBuf,
    /// What kind of source it is.
    pub kind: MotionKind,
    /// The frames, in order (never empty).
    pub frames: Vec<MotionFrame>,
    /// The source subject's identity coefficients, when the source records them.
    pub shape: Option<Vec<f32>>,
}

impl Motion {
    /// Checks that every frame has `n_expr` expression coefficients (the driven avatar's head model).
    pub fn check_expression_size(&self, n_expr: usize) -> anyhow::Result<()> {
        match self.frames.iter().position(|f| f.expr.len() != n_expr) {
            None => Ok(()),
            Some(i) => Err(input_error(
                &self.source,
                format!(
                    "frame {i} has {} expression coefficients but the avatar's head model has {n_expr}",
                    self.frames[i].expr.len()
                ),
            )),
        }
    }
}

/// Reads the motion at `path` (a dataset folder, a run folder or a stacked `.npz`).
pub fn read_motion(path: &Path) -> anyhow::Result<Motion> {
    let (kind, frames, shape) = if path.is_dir() && path.join("run.json").is_file() {
        let (frames, shape) = run_motion(path)?;
        (MotionKind::Run, frames, Some(shape))
    } else if path.is_dir() && path.join("flame_param").is_dir() {
        let (frames, shape) = dataset_motion(path)?;
        (MotionKind::Dataset, frames, shape)
    } else if path.is_dir() {
        return Err(input_error(path, "not a motion: neither a dataset folder (flame_param/) nor a run (run.json)"));
    } else if path.is_file() {
        let npz = read_npz(path)?;
        let (frames, shape) = stacked_motion(&npz).map_err(|m| input_error(path, m))?;
        (MotionKind::Npz, frames, shape)
    } else {
        return Err(input_error(path, "no such motion file or folder"));
    };
    if frames.is_empty() {
        return Err(input_error(path, "the motion has no frames"));
    }
    if let Some(i) = frames.iter().position(|f| !f.is_finite()) {
        return Err(input_error(path, format!("frame {i} has non-finite values")));
    }
    Ok(Motion { source: path.to_path_buf(), kind, frames, shape })
}

/// The `flame_param/<timestep>.npz` files of a dataset, in timestep order, and the identity of the first.
fn dataset_motion(dir: &Path) -> anyhow::Result<(Vec<MotionFrame>, Option<Vec<f32>>)> {
    let folder = dir.join("flame_param");
    let entries = std::fs::read_dir(&folder).map_err(|e| input_error(&folder, format!("cannot list: {e}")))?;
    let mut files: Vec<(usize, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let path = e.path();
            let timestep = path.file_stem()?.to_str()?.parse::<usize>().ok()?;
            (path.extension()? == "npz").then_some((timestep, path))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(input_error(&folder, "no <timestep>.npz parameter files"));
    }
    let mut frames = Vec::with_capacity(files.len());
    let mut shape = None;
    for (_, path) in &files {
        let p = read_flame_params(path)?;
        if shape.is_none() {
            shape = Some(p.shape.clone());
        }
        frames.push(MotionFrame::from_flame(&p));
    }
    Ok((frames, shape))
}

/// The per-timestep head parameters of a run's final avatar, and its identity.
fn run_motion(dir: &Path) -> anyhow::Result<(Vec<MotionFrame>, Vec<f32>)> {
    let path = dir.join("avatar.safetensors");
    if !path.is_file() {
        return Err(input_error(&path, "the motion run has no avatar yet"));
    }
    let tensors = read_avatar_tensors(&path)?;
    let table = |name: &str| -> Result<(Vec<f32>, usize, usize), String> {
        match tensors.get(name) {
            Some(HostTensor::F32 { shape, data }) if shape.len() == 2 => Ok((data.clone(), shape[0], shape[1])),
            _ => Err(format!("missing the f32 table `{name}`")),
        }
    };
    let frames = (|| {
        let named = ["head/expr", "head/rotation", "head/neck_pose", "head/jaw_pose", "head/eyes_pose"];
        let [expr, rot, neck, jaw, eyes] = named.map(table);
        let columns = [
            ("expr", expr?),
            ("rotation", rot?),
            ("neck_pose", neck?),
            ("jaw_pose", jaw?),
            ("eyes_pose", eyes?),
            ("translation", table("head/translation")?),
        ];
        frames_from_columns(columns.map(|(n, (data, rows, _))| (n, data, rows)))
    })()
    .map_err(|m| input_error(&path, m))?;
    let shape = table("head/shape").map_err(|m| input_error(&path, m))?.0;
    Ok((frames, shape))
}

/// The frames of a stacked GaussianAvatars `flame_param.npz`.
fn stacked_motion(npz: &Npz) -> Result<(Vec<MotionFrame>, Option<Vec<f32>>), String> {
    let expr = npz.get("expr").ok_or("missing the key `expr`")?;
    let rows = if expr.shape.len() >= 2 { expr.shape[0] } else { 1 };
    let keys = ["expr", "rotation", "neck_pose", "jaw_pose", "eyes_pose", "translation"];
    let mut columns = Vec::with_capacity(keys.len());
    for key in keys {
        let a = npz.get(key).ok_or_else(|| format!("missing the key `{key}`"))?;
        columns.push((key, a.to_f32(), rows));
    }
    let columns: [(&str, Vec<f32>, usize); 6] = columns.try_into().expect("six keys");
    let frames = frames_from_columns(columns)?;
    let shape = npz.get("shape").map(|a| {
        let all = a.to_f32();
        let per_row = a.shape.last().copied().unwrap_or(all.len());
        all[..per_row.min(all.len())].to_vec()
    });
    Ok((frames, shape))
}

/// Frames from six `(name, values, rows)` columns in `expr, rotation, neck_pose, jaw_pose, eyes_pose, translation`
/// order; every column must hold `rows` rows of its width (expr: any width, the same for every row).
fn frames_from_columns(columns: [(&str, Vec<f32>, usize); 6]) -> Result<Vec<MotionFrame>, String> {
    let rows = columns[0].2;
    if rows == 0 {
        return Err("the motion has no frames".into());
    }
    let widths = [columns[0].1.len() / rows, 3, 3, 3, 6, 3];
    for ((name, values, _), width) in columns.iter().zip(widths) {
        if values.len() != rows * width {
            return Err(format!("`{name}` has {} values, expected {rows} frames of {width}", values.len()));
        }
    }
    let [(_, expr, _), (_, rot, _), (_, neck, _), (_, jaw, _), (_, eyes, _), (_, trans, _)] = columns;
    let e = widths[0];
    let three = |v: &[f32], t: usize| -> [f32; 3] { v[3 * t..3 * t + 3].try_into().unwrap() };
    Ok((0..rows)
        .map(|t| MotionFrame {
            expr: expr[t * e..(t + 1) * e].to_vec(),
            rotation: three(&rot, t),
            neck_pose: three(&neck, t),
            jaw_pose: three(&jaw, t),
            eyes_pose: eyes[6 * t..6 * t + 6].try_into().unwrap(),
            translation: three(&trans, t),
        })
        .collect())
}
