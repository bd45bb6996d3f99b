//! The GaussianAvatars folder layout, both ways: [`write_gaussian_avatars`] writes a bound avatar as
//! `point_cloud.ply` + `flame_param.npz` (what GA's own training saves and its local viewer loads, see the module doc
//! of [`crate::export`] for the exact layout), and [`read_gaussian_avatars`] imports such a folder — ours or one
//! GaussianAvatars wrote — back into an [`Avatar`] on a given head model.

use std::path::Path;

use burn::prelude::*;
use rand::SeedableRng;

use super::resize_sh;
use crate::avatar::model::{group, sh_coeffs, Avatar, GAUSSIAN_GROUPS, HEAD_GROUPS};
use crate::avatar::optim::ParamGroup;
use crate::data::npy::{read_npz, write_npz, NpyArray, Npz};
use crate::error::input_error;
use crate::head::{FlameParams, HeadModel};
use crate::splat::ply::{read_ply, write_ply, GaussianCloud};

/// The point cloud's file name in the folder.
pub const POINT_CLOUD: &str = "point_cloud.ply";
/// The FLAME parameters' file name in the folder.
pub const FLAME_PARAM: &str = "flame_param.npz";

/// Writes `avatar` into the folder `dir` (created) in GaussianAvatars' layout with SH degree `sh_degree`.
pub fn write_gaussian_avatars(dir: &Path, avatar: &Avatar, sh_degree: u32) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| input_error(dir, format!("cannot create: {e}")))?;
    write_ply(&dir.join(POINT_CLOUD), &local_cloud(avatar, sh_degree))?;
    write_npz(&dir.join(FLAME_PARAM), &flame_param_npz(avatar))
}

/// The avatar's local Gaussian parameters as GaussianAvatars stores them (relative to their faces, with
/// `binding_0`), the SH coefficients zero-padded or truncated to `sh_degree`.
pub fn local_cloud(avatar: &Avatar, sh_degree: u32) -> GaussianCloud {
    let host = |g: usize| avatar.gaussians[g].value.clone().try_into_vec_as::<f32>().expect("f32 gaussians");
    let n = avatar.len();
    let k = sh_coeffs(avatar.sh_degree);
    let dc = host(group::SH_DC);
    let rest = host(group::SH_REST);
    let rest_cols = avatar.gaussians[group::SH_REST].cols();
    let mut sh = Vec::with_capacity(n * k * 3);
    for i in 0..n {
        sh.extend_from_slice(&dc[3 * i..3 * i + 3]);
        if k > 1 {
            sh.extend_from_slice(&rest[i * rest_cols..i * rest_cols + (k - 1) * 3]);
        }
    }
    GaussianCloud {
        means: host(group::MEANS),
        quats: host(group::ROTATIONS),
        log_scales: host(group::LOG_SCALES),
        opacities: host(group::OPACITY),
        sh: resize_sh(&sh, n, k, sh_coeffs(sh_degree)),
        sh_degree,
        binding: Some(avatar.binding().iter().map(|&b| b as i32).collect()),
    }
}

/// The avatar's head parameters with GaussianAvatars' keys and shapes (T timesteps, V vertices): `shape` (S,),
/// `expr` (T, E), `rotation`, `neck_pose`, `jaw_pose`, `translation` (T, 3), `eyes_pose` (T, 6), `static_offset`
/// (1, V, 3) and `dynamic_offset` (T, V, 3) zeros; all float32.
pub fn flame_param_npz(avatar: &Avatar) -> Npz {
    let mut npz = Npz::new();
    let t = avatar.num_timesteps();
    for (name, g) in HEAD_GROUPS.iter().zip(&avatar.head_params) {
        let values = g.value.clone().try_into_vec_as::<f32>().expect("f32 head parameters");
        npz.insert((*name).into(), NpyArray::f32(&[t, g.cols()], values));
    }
    let shape = avatar.shape.clone().try_into_vec_as::<f32>().expect("f32 shape");
    npz.insert("shape".into(), NpyArray::f32(&[shape.len()], shape));
    let v = avatar.head.num_vertices();
    let offset = avatar.static_offset.clone().try_into_vec_as::<f32>().expect("f32 offsets");
    npz.insert("static_offset".into(), NpyArray::f32(&[1, v, 3], offset));
    npz.insert("dynamic_offset".into(), NpyArray::f32(&[t, v, 3], vec![0.0; t * v * 3]));
    npz
}

/// Imports the GaussianAvatars folder `dir` onto `head` (the head model its binding refers to, on the device to
/// use). `dynamic_offset` is ignored, as GaussianAvatars' FLAME never adds it; a missing `static_offset` is zero.
pub fn read_gaussian_avatars(dir: &Path, head: HeadModel) -> anyhow::Result<Avatar> {
    let ply_path = dir.join(POINT_CLOUD);
    let npz_path = dir.join(FLAME_PARAM);
    for p in [&ply_path, &npz_path] {
        if !p.is_file() {
            return Err(input_error(p, "missing: not a GaussianAvatars folder (point_cloud.ply + flame_param.npz)"));
        }
    }
    let cloud = read_ply(&ply_path)?;
    let binding = cloud_binding(&cloud, head.num_faces()).map_err(|m| input_error(&ply_path, m))?;
    let npz = read_npz(&npz_path)?;
    let params = HeadTables::from_npz(&npz, &head).map_err(|m| input_error(&npz_path, m))?;
    let avatar = assemble(head, &cloud, binding, params).map_err(|m| input_error(dir, m))?;
    Ok(avatar)
}

/// The cloud's binding, checked against the head model's faces.
fn cloud_binding(cloud: &GaussianCloud, faces: usize) -> Result<Vec<u32>, String> {
    let b = cloud.binding.as_ref().ok_or("no `binding_0` property: not a GaussianAvatars point cloud")?;
    match b.iter().find(|&&f| f < 0 || f as usize >= faces) {
        Some(f) => Err(format!("binding_0 refers to face {f} but the head model has {faces} faces")),
        None => Ok(b.iter().map(|&f| f as u32).collect()),
    }
}

/// The head parameters of a GaussianAvatars `flame_param.npz`, checked against the head model.
struct HeadTables {
    timesteps: usize,
    /// Per-timestep tables in [`HEAD_GROUPS`] order, row-major, with their widths.
    per_timestep: Vec<(Vec<f32>, usize)>,
    shape: Vec<f32>,
    static_offset: Vec<f32>,
}

impl HeadTables {
    fn from_npz(npz: &Npz, head: &HeadModel) -> Result<Self, String> {
        let get = |key: &str| npz.get(key).ok_or_else(|| format!("missing the key `{key}`"));
        let expr = get("expr")?;
        let timesteps = if expr.shape.len() == 2 { expr.shape[0] } else { 0 };
        if timesteps == 0 {
            return Err(format!("`expr` has shape {:?}, expected (T, {}) with T > 0", expr.shape, head.n_expr()));
        }
        let widths = [head.n_expr(), 3, 3, 3, 6, 3];
        let mut per_timestep = Vec::with_capacity(widths.len());
        for (name, width) in HEAD_GROUPS.iter().zip(widths) {
            let a = get(name)?;
            if a.shape != [timesteps, width] {
                return Err(format!("`{name}` has shape {:?}, expected ({timesteps}, {width})", a.shape));
            }
            per_timestep.push((a.to_f32(), width));
        }
        let shape = get("shape")?.to_f32();
        if shape.len() != head.n_shape() {
            return Err(format!("`shape` has {} coefficients, the head model {}", shape.len(), head.n_shape()));
        }
        let v = head.num_vertices();
        let static_offset = match npz.get("static_offset") {
            None => vec![0.0; v * 3],
            Some(a) if a.len() == v * 3 && a.shape.last() == Some(&3) => a.to_f32(),
            Some(a) => return Err(format!("`static_offset` has shape {:?}, expected (1, {v}, 3)", a.shape)),
        };
        let all = per_timestep.iter().flat_map(|(t, _)| t).chain(&shape).chain(&static_offset);
        if !all.into_iter().all(|x| x.is_finite()) {
            return Err("non-finite head parameters".into());
        }
        Ok(Self { timesteps, per_timestep, shape, static_offset })
    }
}

/// The avatar of a cloud of local Gaussians and its head parameters.
fn assemble(head: HeadModel, cloud: &GaussianCloud, binding: Vec<u32>, p: HeadTables) -> Result<Avatar, String> {
    let device = head.device().clone();
    let n = cloud.len();
    let k = cloud.sh_coeffs();
    let table = |data: Vec<f32>, cols: usize| Tensor::<2>::from_data(TensorData::new(data, [n, cols]), &device);
    let zeros = vec![FlameParams::zeros(head.n_shape(), head.n_expr()); p.timesteps];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut avatar = Avatar::new(head, &zeros, cloud.sh_degree, &mut rng).map_err(|e| e.to_string())?;
    let dc: Vec<f32> = (0..n).flat_map(|i| cloud.sh[i * k * 3..i * k * 3 + 3].to_vec()).collect();
    let rest = if k > 1 {
        table((0..n).flat_map(|i| cloud.sh[i * k * 3 + 3..(i + 1) * k * 3].to_vec()).collect(), (k - 1) * 3)
    } else {
        Tensor::<2>::zeros([n, 1], &device)
    };
    let values = [
        table(cloud.means.clone(), 3),
        table(cloud.quats.clone(), 4),
        table(cloud.log_scales.clone(), 3),
        table(cloud.opacities.clone(), 1),
        table(dc, 3),
        rest,
    ];
    avatar.gaussians = GAUSSIAN_GROUPS.iter().zip(values).map(|(name, v)| ParamGroup::new(*name, v)).collect();
    avatar.head_params = HEAD_GROUPS
        .iter()
        .zip(p.per_timestep)
        .map(|(name, (data, cols))| {
            ParamGroup::new(*name, Tensor::from_data(TensorData::new(data, [p.timesteps, cols]), &device))
        })
        .collect();
    let s = p.shape.len();
    avatar.shape = Tensor::from_data(TensorData::new(p.shape, [1, s]), &device);
    let v = avatar.head.num_vertices();
    avatar.static_offset = Tensor::from_data(TensorData::new(p.static_offset, [1, v, 3]), &device);
    avatar.set_binding(binding);
    Ok(avatar)
}
