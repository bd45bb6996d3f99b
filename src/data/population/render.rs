//! Rendering population subjects at generator cameras: RGB composited over a background, the coverage mask, at a
//! square resolution, with the mesh rasteriser.

use crate::data::population::{GeneratorFrame, PopulationSubject};
use crate::data::procedural_scene::{PosedScene, ProceduralScene};
use crate::head::procedural::generated;

/// One rendered view, channel-planar.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewImage {
    /// Side in pixels.
    pub resolution: usize,
    /// RGB in \[0, 1\], planar \[3, R, R\].
    pub rgb: Vec<f32>,
    /// Coverage in \[0, 1\], \[R, R\].
    pub alpha: Vec<f32>,
}

/// A subject ready to render: its scene, posed at rest.
pub struct SubjectRenderer {
    subject: PopulationSubject,
    scene: ProceduralScene,
    posed: PosedScene,
}

impl SubjectRenderer {
    /// Builds and poses the scene of `subject`.
    pub fn new(subject: PopulationSubject) -> anyhow::Result<Self> {
        let head = generated();
        let scene = ProceduralScene::new(head, &subject.appearance.hair_style);
        let posed = scene.pose(std::slice::from_ref(&subject.params))?.remove(0);
        Ok(Self { subject, scene, posed })
    }

    /// Renders the view of `label` at `resolution`² with `supersample`² samples per pixel.
    pub fn render(
        &self,
        label: &[f32; 25],
        frame: &GeneratorFrame,
        resolution: usize,
        supersample: u32,
        background: [f32; 3],
    ) -> anyhow::Result<ViewImage> {
        let camera = frame
            .camera_of_label(label, resolution as u32)
            .ok_or_else(|| anyhow::anyhow!("camera label has a singular pose"))?;
        let head = generated();
        let img = self.scene.render(&camera, &self.posed, &self.subject.appearance, head, supersample, background);
        let n = resolution * resolution;
        let mut rgb = vec![0.0; 3 * n];
        for (i, px) in img.rgb.chunks_exact(3).enumerate() {
            for c in 0..3 {
                rgb[c * n + i] = px[c];
            }
        }
        Ok(ViewImage { resolution, rgb, alpha: img.alpha })
    }
}
