//! What `eval` scores: the avatars of a run folder (the GaussianAvatars baseline and the AvatarBack avatar when the
//! run has both) or a 3DGS PLY made by another tool, each able to render any camera at any timestep.
//!
//! Run avatars are read from `avatar.safetensors` (and `baseline/avatar.safetensors`), so they are posed by the
//! head model at every timestep exactly as during training. An avatar made elsewhere is either a GaussianAvatars
//! export (local Gaussians with `binding_0` and `flame_param.npz`: posed per timestep like ours) or a plain 3DGS
//! PLY, one fixed pose rendered as it is for every view.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use glam::Vec3;

use super::scores::Rgb;
use crate::avatar::import::read_avatar;
use crate::avatar::{Avatar, FitConfig, Posed};
use crate::error::input_error;
use crate::head::HeadModel;
use crate::pipeline::run_avatar::{OpenRun, Variant as RunVariant};
use crate::splat::{Camera, RenderOptions};

/// A renderable avatar.
pub enum Model {
    /// Bound to the head model: posed per timestep.
    Bound(Box<Avatar>),
    /// A fixed cloud (a 3DGS or 2DGS PLY): the same primitives at every timestep.
    Fixed(Box<Posed>),
}

/// One avatar under evaluation.
pub struct Variant {
    /// Key in `metrics.json` (`baseline`, `avatarback`, `avatar` or `ply`).
    pub key: String,
    /// Name in tables and figures.
    pub label: String,
    /// The file it was read from.
    pub source: PathBuf,
    /// The avatar.
    pub model: Model,
    /// Renderer options (near/far planes and the SH degree it was trained to).
    pub options: RenderOptions,
}

impl Variant {
    /// The primitives at `timestep`.
    pub fn posed(&self, timestep: usize) -> Posed {
        match &self.model {
            Model::Bound(avatar) => avatar.pose_current(timestep.min(avatar.num_timesteps() - 1)),
            Model::Fixed(g) => (**g).clone(),
        }
    }

    /// Renders `camera` at `timestep` over `background`, clamped to \[0, 1\].
    pub fn render(&self, camera: &Camera, timestep: usize, background: &Tensor<1>) -> Rgb {
        let rgb = self.posed(timestep).render(camera, background.clone(), &self.options, None).rgb;
        let [h, w, _] = rgb.dims();
        Rgb { data: rgb.try_into_vec_as::<f32>().expect("f32 image"), height: h, width: w }.clamped()
    }

    /// Mean position of the Gaussians at `timestep` (the centre orbit cameras look at).
    pub fn centre(&self, timestep: usize) -> Vec3 {
        self.posed(timestep).centre()
    }
}

/// A run's avatars and the settings it was trained with.
pub struct RunInputs {
    /// The run's configuration.
    pub config: FitConfig,
    /// The dataset it trained on.
    pub data: PathBuf,
    /// Its avatars: the baseline first when the run kept one.
    pub variants: Vec<Variant>,
}

/// Reads the run folder at `run` (its dataset overridden by `data` when given).
pub fn load_run(run: &Path, data: Option<&Path>, device: &Device) -> anyhow::Result<RunInputs> {
    let open = OpenRun::open(run)?;
    let options = open.render_options();
    let avatar = |v: RunVariant| -> anyhow::Result<(PathBuf, Avatar)> {
        let path = open.avatar_path(v)?;
        Ok((path.clone(), read_avatar(&path, open.head(device)?)?))
    };
    let mut variants = Vec::new();
    if open.has_separate_baseline() {
        let (path, a) = avatar(RunVariant::Baseline)?;
        let label = format!("{} (baseline)", a.kind().label());
        variants.push(bound("baseline", &label, path, a, options));
        let (path, a) = avatar(RunVariant::Final)?;
        variants.push(bound("avatarback", "AvatarBack", path, a, options));
    } else {
        let (path, a) = avatar(RunVariant::Final)?;
        let label = if open.is_avatarback() { "AvatarBack" } else { a.kind().label() };
        variants.push(bound("avatar", label, path, a, options));
    }
    let data = data.map_or_else(|| open.data_dir.clone(), Path::to_path_buf);
    Ok(RunInputs { config: open.config, data, variants })
}

fn bound(key: &str, label: &str, source: PathBuf, avatar: Avatar, options: RenderOptions) -> Variant {
    Variant { key: key.into(), label: label.into(), source, model: Model::Bound(Box::new(avatar)), options }
}

/// An avatar made elsewhere: a GaussianAvatars folder (`point_cloud.ply` with `binding_0` beside
/// `flame_param.npz`, bound to `head`) is posed per timestep; any other 3DGS PLY is one fixed pose.
pub fn load_external(path: &Path, head: HeadModel) -> anyhow::Result<Variant> {
    let dir = if path.is_dir() { Some(path) } else { path.parent() };
    let ga = dir.filter(|d| d.join("flame_param.npz").is_file() && d.join("point_cloud.ply").is_file());
    let Some(dir) = ga else { return load_ply(path, head.device()) };
    let avatar = crate::export::read_gaussian_avatars(dir, head)?;
    let options = RenderOptions { sh_degree: avatar.sh_degree, ..RenderOptions::default() };
    let label = format!("GaussianAvatars export ({})", dir.display());
    Ok(bound("external", &label, dir.join("point_cloud.ply"), avatar, options))
}

/// A 3DGS or 2DGS PLY as a fixed avatar (rendered with all the SH bands it stores).
pub fn load_ply(path: &Path, device: &Device) -> anyhow::Result<Variant> {
    let (posed, sh_degree) = crate::avatar::posed::read_posed_ply(path, device)?;
    if posed.is_empty() {
        return Err(input_error(path, "the PLY has no Gaussians"));
    }
    let options = RenderOptions { sh_degree, ..RenderOptions::default() };
    Ok(Variant {
        key: "ply".into(),
        label: path.file_name().map_or_else(|| "PLY".into(), |n| n.to_string_lossy().into_owned()),
        source: path.to_path_buf(),
        model: Model::Fixed(Box::new(posed)),
        options,
    })
}
