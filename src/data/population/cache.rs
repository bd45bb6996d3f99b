//! A rendered population: every view of a range of subjects as 8-bit images, masks and labels, rendered in
//! parallel once and cached on disk.
//!
//! A [`PopulationSpec`] names everything that decides the pixels (split, first seed, count, views, resolution,
//! supersampling, background, frame); its JSON is stored in the cache file's metadata, and a cache is reused only
//! when that JSON matches exactly, so a changed setting never trains on stale images. Images are kept as u8
//! (a 256-subject × 24-view set at 64² is 100 MB), planar RGB plus alpha.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use rayon::prelude::*;
use safetensors::tensor::{Dtype, TensorView};

use super::render::{SubjectRenderer, ViewImage};
use super::{check_seeds, GeneratorFrame, PopulationSubject, SeedSplit, ViewSpec};
use crate::error::input_error;
use crate::head::procedural::generated;

/// What to render.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PopulationSpec {
    /// Which seeds.
    pub split: SeedSplit,
    /// Index of the first subject within the split.
    pub first: u64,
    /// Number of subjects.
    pub subjects: usize,
    /// Cameras per subject.
    pub views: ViewSpec,
    /// Image side in pixels.
    pub resolution: usize,
    /// Samples per pixel along each axis.
    pub supersample: u32,
    /// Background colour, RGB in \[0, 1\].
    pub background: [f32; 3],
    /// Head-model → generator similarity.
    pub frame: GeneratorFrame,
}

impl Default for PopulationSpec {
    fn default() -> Self {
        Self {
            split: SeedSplit::Train,
            first: 0,
            subjects: 256,
            views: ViewSpec::default(),
            resolution: 64,
            supersample: 3,
            background: [1.0; 3],
            frame: GeneratorFrame::PROCEDURAL,
        }
    }
}

impl PopulationSpec {
    /// The subjects' seeds.
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.subjects as u64).map(|i| self.split.seed(self.first + i)).collect()
    }
}

/// Every view of a population.
#[derive(Debug, Clone)]
pub struct PopulationImages {
    /// What was rendered.
    pub spec: PopulationSpec,
    /// Per view: index of its subject in `spec.seeds()`.
    pub subject_of_view: Vec<u32>,
    /// Per view: yaw (radians, 0 = front).
    pub yaws: Vec<f32>,
    /// Per view: the 25-value label.
    pub labels: Vec<[f32; 25]>,
    /// \[views, 3, R, R\] planar RGB.
    pub rgb: Vec<u8>,
    /// \[views, R, R\] coverage.
    pub alpha: Vec<u8>,
    /// Seconds the render took (0 when loaded from a cache).
    pub render_seconds: f64,
}

impl PopulationImages {
    /// Renders `spec` (subjects in parallel); `on_subject` is called after each subject (progress).
    pub fn render(spec: &PopulationSpec, on_subject: &(dyn Fn() + Sync)) -> anyhow::Result<Self> {
        check_seeds(&spec.seeds(), spec.split)?;
        let start = Instant::now();
        let head = generated();
        let (n_shape, n_expr) = (head.arrays.n_shape, head.arrays.n_expr);
        let per_subject: Vec<(Vec<super::views::View>, Vec<ViewImage>)> = spec
            .seeds()
            .par_iter()
            .map(|&seed| {
                let renderer = SubjectRenderer::new(PopulationSubject::sample(seed, n_shape, n_expr))?;
                let views = spec.views.views(seed);
                let images = views
                    .iter()
                    .map(|v| renderer.render(&v.label, &spec.frame, spec.resolution, spec.supersample, spec.background))
                    .collect::<anyhow::Result<Vec<_>>>()?;
                on_subject();
                Ok((views, images))
            })
            .collect::<anyhow::Result<_>>()?;
        let mut out = Self::empty(spec.clone());
        for (s, (views, images)) in per_subject.into_iter().enumerate() {
            for (v, img) in views.iter().zip(images) {
                out.subject_of_view.push(s as u32);
                out.yaws.push(v.yaw);
                out.labels.push(v.label);
                out.rgb.extend(img.rgb.iter().map(|&x| to_u8(x)));
                out.alpha.extend(img.alpha.iter().map(|&x| to_u8(x)));
            }
        }
        out.render_seconds = start.elapsed().as_secs_f64();
        Ok(out)
    }

    fn empty(spec: PopulationSpec) -> Self {
        Self {
            spec,
            subject_of_view: Vec::new(),
            yaws: Vec::new(),
            labels: Vec::new(),
            rgb: Vec::new(),
            alpha: Vec::new(),
            render_seconds: 0.0,
        }
    }

    /// Number of views.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether there are no views.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// View `i` as floats: planar RGB in \[0, 1\] and alpha.
    pub fn view(&self, i: usize) -> (Vec<f32>, Vec<f32>) {
        let n = self.spec.resolution * self.spec.resolution;
        let rgb = self.rgb[i * 3 * n..(i + 1) * 3 * n].iter().map(|&x| f32::from(x) / 255.0).collect();
        let alpha = self.alpha[i * n..(i + 1) * n].iter().map(|&x| f32::from(x) / 255.0).collect();
        (rgb, alpha)
    }

    /// The cached render of `spec` in `path` if it matches, else renders it and writes the cache.
    pub fn cached(path: &Path, spec: &PopulationSpec, on_subject: &(dyn Fn() + Sync)) -> anyhow::Result<Self> {
        if path.exists() {
            match Self::load(path) {
                Ok(images) if images.spec == *spec => return Ok(images),
                _ => {}
            }
        }
        let images = Self::render(spec, on_subject)?;
        images.save(path)?;
        Ok(images)
    }

    /// Writes the set as one safetensors file (atomically).
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let r = self.spec.resolution;
        let n = self.len();
        let labels: Vec<f32> = self.labels.iter().flatten().copied().collect();
        let views = vec![
            ("alpha".to_string(), TensorView::new(Dtype::U8, vec![n, r, r], &self.alpha)?),
            ("labels".to_string(), TensorView::new(Dtype::F32, vec![n, 25], bytemuck::cast_slice(&labels))?),
            ("rgb".to_string(), TensorView::new(Dtype::U8, vec![n, 3, r, r], &self.rgb)?),
            (
                "subject_of_view".to_string(),
                TensorView::new(Dtype::U32, vec![n], bytemuck::cast_slice(&self.subject_of_view))?,
            ),
            ("yaws".to_string(), TensorView::new(Dtype::F32, vec![n], bytemuck::cast_slice(&self.yaws))?),
        ];
        let meta = HashMap::from([("spec".to_string(), serde_json::to_string(&self.spec)?)]);
        let bytes = safetensors::serialize(views, Some(meta))?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        }
        crate::files::write_atomically(path, &bytes)
    }

    /// Reads a set written by [`PopulationImages::save`].
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| input_error(path, format!("not a safetensors file ({e})")))?;
        let spec_json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("spec").cloned())
            .ok_or_else(|| input_error(path, "no population spec in the metadata"))?;
        let spec: PopulationSpec =
            serde_json::from_str(&spec_json).map_err(|e| input_error(path, format!("bad population spec: {e}")))?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| input_error(path, format!("not a safetensors file ({e})")))?;
        let raw = |name: &str| -> anyhow::Result<Vec<u8>> {
            Ok(st.tensor(name).map_err(|_| input_error(path, format!("missing tensor {name}")))?.data().to_vec())
        };
        let labels: Vec<f32> = bytemuck::pod_collect_to_vec(&raw("labels")?);
        let mut out = Self::empty(spec);
        out.labels = labels.chunks_exact(25).map(|c| c.try_into().expect("25 values")).collect();
        out.subject_of_view = bytemuck::pod_collect_to_vec(&raw("subject_of_view")?);
        out.yaws = bytemuck::pod_collect_to_vec(&raw("yaws")?);
        out.rgb = raw("rgb")?;
        out.alpha = raw("alpha")?;
        let (n, r) = (out.len(), out.spec.resolution);
        if out.rgb.len() != n * 3 * r * r || out.alpha.len() != n * r * r || out.yaws.len() != n {
            return Err(input_error(path, "tensor sizes do not match the number of views"));
        }
        Ok(out)
    }
}

fn to_u8(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0).round() as u8
}
