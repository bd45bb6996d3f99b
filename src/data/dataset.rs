//! Loading one split of a VHAP/GaussianAvatars dataset: frames with cameras, images, masks and FLAME parameters.
//!
//! [`Dataset::open`] reads `transforms_<split>.json`, resolves and checks every path (no absolute paths, nothing
//! that climbs out of the dataset folder — or, for a GaussianAvatars `UNION…` folder, out of the folder holding its
//! sequences), checks that every image and mask exists with the size the JSON states (reading only the PNG
//! headers), and reads the FLAME parameters of every timestep. [`Dataset::load`] additionally decodes all images.
//! Released GA images are RGB already composited on white; an RGBA image is composited over white with its alpha.
//! Every problem is an [`crate::error::InputError`] naming the file.

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

use burn::prelude::*;

use super::flame_param::read_flame_params;
use super::transforms::{FrameEntry, TransformsFile};
use super::DatasetError;
use crate::error::input_error;
use crate::head::FlameParams;
use crate::splat::Camera;

/// Which `transforms_*.json` to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training views (all cameras but 8, training timesteps).
    Train,
    /// Novel-view validation (camera 8, training timesteps).
    Val,
    /// Self-reenactment (all cameras, held-out timesteps).
    Test,
    /// Our held-out back views (azimuths 90°–270°); never read in training.
    Back,
}

impl Split {
    /// The JSON file name of the split.
    pub fn file_name(self) -> &'static str {
        match self {
            Split::Train => "transforms_train.json",
            Split::Val => "transforms_val.json",
            Split::Test => "transforms_test.json",
            Split::Back => "transforms_back.json",
        }
    }
}

/// One image of one camera at one timestep.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The camera (renderer convention, OpenCV axes).
    pub camera: Camera,
    /// Timestep index (row of the per-timestep FLAME parameters).
    pub timestep: usize,
    /// Camera index (0–15 for the NeRSemble rig, 16+ for our back views).
    pub camera_index: usize,
    /// The image file.
    pub image_path: PathBuf,
    /// The foreground mask file, when the JSON names one.
    pub mask_path: Option<PathBuf>,
}

/// A decoded frame image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameImage {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// RGB in \[0,1\] on a white background [H·W·3].
    pub rgb: Vec<f32>,
    /// Foreground mask in \[0,1\] [H·W] (all ones when the dataset has none).
    pub mask: Vec<f32>,
}

impl FrameImage {
    /// The image as a tensor \[H,W,3\].
    pub fn rgb_tensor(&self, device: &Device) -> Tensor<3> {
        let shape = [self.height as usize, self.width as usize, 3];
        Tensor::from_data(TensorData::new(self.rgb.clone(), shape), device)
    }

    /// RGB composited over white (as stored) or black: over black, rgb − (1 − α), since rgb = fg·α + (1 − α).
    pub fn rgb_over(&self, white: bool) -> Vec<f32> {
        if white {
            return self.rgb.clone();
        }
        self.rgb.iter().enumerate().map(|(k, &v)| v - (1.0 - self.mask[k / 3])).collect()
    }

    /// The mask as a tensor \[H,W\].
    pub fn mask_tensor(&self, device: &Device) -> Tensor<2> {
        let shape = [self.height as usize, self.width as usize];
        Tensor::from_data(TensorData::new(self.mask.clone(), shape), device)
    }
}

/// One split of a dataset.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder holding the transforms files.
    pub root: PathBuf,
    /// The split that was read.
    pub split: Split,
    /// The frames, in file order.
    pub frames: Vec<Frame>,
    /// FLAME parameters per timestep index (those this split refers to).
    pub flame_params: BTreeMap<usize, FlameParams>,
    /// `canonical_flame_param.npz`, when present.
    pub canonical: Option<FlameParams>,
    images: Vec<Option<Arc<FrameImage>>>,
}

impl Dataset {
    /// Opens and validates a split without decoding images.
    pub fn open(root: &Path, split: Split) -> anyhow::Result<Self> {
        let json_path = root.join(split.file_name());
        let text = std::fs::read_to_string(&json_path)
            .map_err(|e| input_error(&json_path, format!("cannot read the transforms file: {e}")))?;
        let file: TransformsFile = serde_json::from_str(&text)
            .map_err(|e| input_error(&json_path, format!("malformed transforms JSON: {e}")))?;
        let fence = containment_root(root);
        let mut frames = Vec::with_capacity(file.frames.len());
        let mut param_paths: BTreeMap<usize, PathBuf> = BTreeMap::new();
        for (i, entry) in file.frames.iter().enumerate() {
            let frame = resolve_frame(&file, entry, root, &fence)
                .map_err(|msg| input_error(&json_path, format!("frame {i}: {msg}")))?;
            if let Some(p) = &entry.flame_param_path {
                let path =
                    resolve_path(root, &fence, p).map_err(|m| input_error(&json_path, format!("frame {i}: {m}")))?;
                if let Some(prev) = param_paths.insert(entry.timestep_index, path.clone()) {
                    if prev != path {
                        return Err(input_error(
                            &json_path,
                            format!("timestep {} refers to two parameter files", entry.timestep_index),
                        ));
                    }
                }
            }
            check_frame_files(&frame)?;
            frames.push(frame);
        }
        let mut flame_params = BTreeMap::new();
        for (t, path) in &param_paths {
            flame_params.insert(*t, read_flame_params(path)?);
        }
        let canonical_path = root.join("canonical_flame_param.npz");
        let canonical = if canonical_path.exists() { Some(read_flame_params(&canonical_path)?) } else { None };
        let images = vec![None; frames.len()];
        Ok(Self { root: root.to_path_buf(), split, frames, flame_params, canonical, images })
    }

    /// Opens a split and decodes every image into memory.
    pub fn load(root: &Path, split: Split) -> anyhow::Result<Self> {
        let mut ds = Self::open(root, split)?;
        ds.preload()?;
        Ok(ds)
    }

    /// Decodes every image into memory (in parallel).
    pub fn preload(&mut self) -> anyhow::Result<()> {
        use rayon::prelude::*;
        let loaded: Vec<anyhow::Result<FrameImage>> = self.frames.par_iter().map(load_frame_image).collect();
        for (slot, img) in self.images.iter_mut().zip(loaded) {
            *slot = Some(Arc::new(img?));
        }
        Ok(())
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the split has no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The image of frame `i` (cached after [`Dataset::preload`], otherwise read from disk).
    pub fn image(&self, i: usize) -> anyhow::Result<Arc<FrameImage>> {
        match self.images.get(i) {
            Some(Some(img)) => Ok(img.clone()),
            Some(None) => Ok(Arc::new(load_frame_image(&self.frames[i])?)),
            None => anyhow::bail!("frame {i} is out of range ({} frames)", self.frames.len()),
        }
    }

    /// The sorted distinct timestep indices of the split.
    pub fn timesteps(&self) -> Vec<usize> {
        let mut t: Vec<usize> = self.frames.iter().map(|f| f.timestep).collect();
        t.sort_unstable();
        t.dedup();
        t
    }

    /// The sorted distinct camera indices of the split.
    pub fn camera_indices(&self) -> Vec<usize> {
        let mut c: Vec<usize> = self.frames.iter().map(|f| f.camera_index).collect();
        c.sort_unstable();
        c.dedup();
        c
    }

    /// GaussianAvatars' `cameras_extent`: 1.1 × the largest distance of a camera centre from their mean.
    pub fn cameras_extent(&self) -> f32 {
        if self.frames.is_empty() {
            return 1.0;
        }
        let centres: Vec<glam::Vec3> = self.frames.iter().map(|f| f.camera.center()).collect();
        let mean = centres.iter().copied().sum::<glam::Vec3>() / centres.len() as f32;
        1.1 * centres.iter().map(|c| (*c - mean).length()).fold(0.0, f32::max)
    }
}

/// The folder paths may not leave: the dataset folder, or for a GA union folder (it lists its sequences in
/// `sequences_trainval.txt` / `sequences_test.txt` and refers to them as `../<sequence>/…`), its parent.
fn containment_root(root: &Path) -> PathBuf {
    let root = normalize(root);
    let is_union = root.join("sequences_trainval.txt").exists() || root.join("sequences_test.txt").exists();
    match (is_union, root.parent()) {
        (true, Some(parent)) if !parent.as_os_str().is_empty() => parent.to_path_buf(),
        _ => root,
    }
}

/// Lexical normalisation: drops `.`, folds `..` into the preceding component.
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// Resolves a dataset-relative path and checks that it stays inside `fence`.
fn resolve_path(root: &Path, fence: &Path, rel: &str) -> Result<PathBuf, DatasetError> {
    let p = Path::new(rel);
    if p.is_absolute()
        || rel.starts_with('/')
        || rel.starts_with('\\')
        || p.components().any(|c| matches!(c, Component::Prefix(_)))
    {
        return Err(DatasetError::AbsolutePath(rel.to_string()));
    }
    let full = normalize(&root.join(p));
    if !full.starts_with(normalize(fence)) || full.components().any(|c| c == Component::ParentDir) {
        return Err(DatasetError::EscapingPath(rel.to_string()));
    }
    Ok(full)
}

/// Builds a [`Frame`] from a JSON entry.
fn resolve_frame(file: &TransformsFile, entry: &FrameEntry, root: &Path, fence: &Path) -> Result<Frame, DatasetError> {
    let image_path = resolve_path(root, fence, &entry.file_path)?;
    let mask_path = entry.fg_mask_path.as_deref().map(|m| resolve_path(root, fence, m)).transpose()?;
    if entry.transform_matrix.iter().flatten().any(|v| !v.is_finite()) {
        return Err(DatasetError::NonFiniteTransform);
    }
    let k = file.intrinsics(entry, None)?;
    let camera = Camera::from_c2w_opengl(entry.c2w(), k.width, k.height, k.fx, k.fy, k.cx, k.cy)
        .ok_or(DatasetError::SingularTransform)?;
    Ok(Frame {
        camera,
        timestep: entry.timestep_index,
        camera_index: entry.camera_index.unwrap_or(0),
        image_path,
        mask_path,
    })
}

/// Checks that the image and mask of a frame exist and have the frame's size (PNG/JPEG headers only).
fn check_frame_files(frame: &Frame) -> anyhow::Result<()> {
    let want = (frame.camera.width, frame.camera.height);
    let files = std::iter::once(&frame.image_path).chain(frame.mask_path.as_ref());
    for path in files {
        if !path.is_file() {
            return Err(input_error(path, "the file is missing"));
        }
        let got =
            image::image_dimensions(path).map_err(|e| input_error(path, format!("cannot read the image: {e}")))?;
        if got != want {
            return Err(input_error(
                path,
                format!("image is {}x{} but the transforms file says {}x{}", got.0, got.1, want.0, want.1),
            ));
        }
    }
    Ok(())
}

/// Decodes a frame's image (composited over white when it has alpha) and mask.
fn load_frame_image(frame: &Frame) -> anyhow::Result<FrameImage> {
    let path = &frame.image_path;
    let img = image::open(path).map_err(|e| input_error(path, format!("cannot decode the image: {e}")))?;
    let (width, height) = (img.width(), img.height());
    if (width, height) != (frame.camera.width, frame.camera.height) {
        return Err(input_error(
            path,
            format!("image is {width}x{height}, expected {}x{}", frame.camera.width, frame.camera.height),
        ));
    }
    let has_alpha = img.color().has_alpha();
    let rgba = img.to_rgba32f();
    let n = (width * height) as usize;
    let mut rgb = Vec::with_capacity(n * 3);
    let mut alpha = Vec::with_capacity(n);
    for px in rgba.pixels() {
        let a = if has_alpha { px.0[3] } else { 1.0 };
        for c in 0..3 {
            rgb.push(px.0[c] * a + (1.0 - a));
        }
        alpha.push(a);
    }
    let mask = match &frame.mask_path {
        Some(mp) => {
            let m = image::open(mp).map_err(|e| input_error(mp, format!("cannot decode the mask: {e}")))?;
            if (m.width(), m.height()) != (width, height) {
                return Err(input_error(
                    mp,
                    format!("mask is {}x{}, the image {width}x{height}", m.width(), m.height()),
                ));
            }
            m.to_luma32f().into_raw()
        }
        None => alpha,
    };
    Ok(FrameImage { width, height, rgb, mask })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_that_escape_are_rejected() {
        let root = Path::new("data/subject");
        let fence = containment_root(root);
        assert!(resolve_path(root, &fence, "images/00000_00.png").is_ok());
        assert!(resolve_path(root, &fence, "images/../images/a.png").is_ok());
        assert!(resolve_path(root, &fence, "../other/a.png").unwrap_err().to_string().contains("escapes"));
        assert!(resolve_path(root, &fence, "/etc/passwd").unwrap_err().to_string().contains("absolute"));
        assert!(resolve_path(root, &fence, "images/../../x.png").unwrap_err().to_string().contains("escapes"));
    }
}
