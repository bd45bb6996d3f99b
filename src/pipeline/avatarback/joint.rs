//! The `joint` refinement mode: pseudo views generated live, inside the avatar's autodiff graph.
//!
//! Each iteration takes the next pseudo camera c_j (cycling, so it resumes exactly), renders `G(w, c_j)` through
//! the subject-specific generator and, when one is configured, the refiner (on the bicubic-enlarged raw image, as
//! the staged mode does, with the enlargement as a matrix product so it stays in the graph), renders the avatar
//! through ASA's similarity from the same camera, and returns the L1 between the two. One backward of the
//! trainer's loss then reaches the avatar's Gaussians and head parameters, s, r and t, and — each with its own
//! learning rate, 0 to freeze — w, every generator weight and every refiner weight, all held here as
//! [`TermParameter`]s so the trainer steps and checkpoints them like its own. While w or the generator train, an
//! anchor keeps the generator on the subject: the L1 of `G(w, c_k)` against the inversion's real view k (cycling),
//! weighted by `anchor_weight`.

use burn::prelude::*;

use super::config::JointConfig;
use super::module_params::{module_parameters, store_parameters, with_parameters, ModuleLayout};
use crate::asa::similarity::apply_similarity;
use crate::asa::term::{alignment_of, PARAMETER_NAMES};
use crate::avatar::optim::ParamGroup;
use crate::avatar::terms::{LossTerm, LrSchedule, StepContext, TermParameter};
use crate::metrics::l1_loss;
use crate::pipeline::artifacts::Alignment;
use crate::prior::Generator;
use crate::splat::Camera;
use crate::ssg::gcfsr::restore::{bicubic_tensor, restore_raw_in_graph};
use crate::ssg::gcfsr::Gcfsr;
use crate::ssg::invert::engine::render_views;
use crate::ssg::invert::InversionView;
use crate::tensor_ops::box_downsample;

/// A pseudo camera: the generator's label and the same camera in the avatar's world, at a timestep.
#[derive(Debug, Clone)]
pub struct PseudoCamera {
    /// PanoHead's 25-value label.
    pub label: [f32; 25],
    /// The camera in the capture's world.
    pub camera: Camera,
    /// Timestep whose pose the view shows.
    pub timestep: usize,
}

/// What the term trains and from where.
pub struct JointInputs {
    /// The subject-specific generator (on the autodiff device) and its latent `[1, rows, w_dim]`.
    pub generator: Generator,
    /// The inverted latent.
    pub ws: Tensor<3>,
    /// The refiner, if any (on the autodiff device).
    pub refiner: Option<Gcfsr>,
    /// The pseudo cameras.
    pub cameras: Vec<PseudoCamera>,
    /// The inversion's real views (the anchor).
    pub anchors: Vec<InversionView>,
    /// ASA's starting similarity.
    pub start: Alignment,
}

/// The joint pseudo-view term.
pub struct JointPseudoViewLoss {
    weight: f64,
    cfg: JointConfig,
    inputs: JointInputs,
    res: usize,
    /// The refiner's bicubic enlargement of the raw image (built once).
    enlarge: Tensor<2>,
    params: Vec<TermParameter>,
    w_index: Option<usize>,
    generator_layout: Option<ModuleLayout>,
    refiner_layout: Option<ModuleLayout>,
    supersample: usize,
}

impl JointPseudoViewLoss {
    /// The term: ASA's s, r, t on `asa`, and w, the generator and the refiner on their configured constant rates.
    pub fn new(weight: f64, cfg: JointConfig, mut inputs: JointInputs, asa: LrSchedule, res: usize) -> Self {
        let device = inputs.ws.device().inner();
        let row = |v: [f32; 3]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 3]), &device);
        let start = [inputs.start.scale, inputs.start.rotation, inputs.start.translation];
        let mut params: Vec<TermParameter> = PARAMETER_NAMES
            .iter()
            .zip(start)
            .map(|(name, v)| TermParameter { group: ParamGroup::new(*name, row(v)), schedule: asa })
            .collect();
        let w_index = (cfg.w_lr > 0.0).then(|| {
            let [_, rows, wd] = inputs.ws.dims();
            let value = inputs.ws.clone().inner().reshape([rows, wd]);
            let schedule = LrSchedule::Constant { lr: cfg.w_lr };
            params.push(TermParameter { group: ParamGroup::new("w", value), schedule });
            params.len() - 1
        });
        let generator_layout = (cfg.generator_lr > 0.0).then(|| {
            let schedule = LrSchedule::Constant { lr: cfg.generator_lr };
            let names = inputs.generator.parameter_names().into_iter().collect();
            module_parameters(&inputs.generator, "generator", &names, schedule, &mut params)
        });
        let refiner_layout = match (&inputs.refiner, cfg.refiner_lr > 0.0) {
            (Some(r), true) => {
                let schedule = LrSchedule::Constant { lr: cfg.refiner_lr };
                let names = r.named_params().into_iter().map(|p| (p.param.id(), p.name)).collect();
                Some(module_parameters(r, "refiner", &names, schedule, &mut params))
            }
            _ => None,
        };
        if generator_layout.is_none() {
            inputs.generator = inputs.generator.no_grad();
        }
        if refiner_layout.is_none() {
            inputs.refiner = inputs.refiner.map(Module::no_grad);
        }
        let raw = inputs.generator.settings.neural_rendering_resolution;
        let enlarge = bicubic_tensor(raw, res, &inputs.ws.device());
        Self { weight, cfg, inputs, res, enlarge, params, w_index, generator_layout, refiner_layout, supersample: 1 }
    }

    /// The same term rendering the avatar `k` times finer than the generated image and box-filtering it down to
    /// the image's pixels (`k` = 1: at the image's own resolution).
    pub fn with_supersample(mut self, k: usize) -> Self {
        self.supersample = k.max(1);
        self
    }

    /// The current similarity.
    pub fn alignment(&self) -> Alignment {
        alignment_of(&self.params[..3])
    }

    /// The generator and latent as trained so far (for writing them out).
    pub fn trained_generator(&self) -> (Generator, Tensor<3>) {
        let g = match &self.generator_layout {
            Some(layout) => store_parameters(&self.inputs.generator, layout, &self.params),
            None => self.inputs.generator.clone(),
        };
        let ws = match self.w_index {
            Some(i) => {
                let [_, rows, wd] = self.inputs.ws.dims();
                self.params[i].group.value.clone().autodiff().reshape([1, rows, wd])
            }
            None => self.inputs.ws.clone(),
        };
        (g, ws)
    }

    /// Whether the generator side (w or weights) trains, which is when the anchor applies.
    fn generator_trains(&self) -> bool {
        self.w_index.is_some() || self.generator_layout.is_some()
    }

    fn live_generator(&self, leaves: &[Tensor<2>]) -> (Generator, Tensor<3>) {
        let g = match &self.generator_layout {
            Some(layout) => with_parameters(&self.inputs.generator, layout, leaves),
            None => self.inputs.generator.clone(),
        };
        let ws = match self.w_index {
            Some(i) => {
                let [_, rows, wd] = self.inputs.ws.dims();
                leaves[i].clone().reshape([1, rows, wd])
            }
            None => self.inputs.ws.clone(),
        };
        (g, ws)
    }

    fn label_tensor(labels: &[[f32; 25]], device: &Device) -> Tensor<2> {
        let flat: Vec<f32> = labels.iter().flat_map(|l| l.iter().copied()).collect();
        Tensor::from_data(TensorData::new(flat, [labels.len(), 25]), device)
    }

    /// The pseudo image of camera `j` as `[res, res, 3]` in [0, 1], and the anchor loss when it applies.
    fn generate(&self, leaves: &[Tensor<2>], j: usize, step: u64) -> (Tensor<3>, Option<Tensor<1>>) {
        let (g, ws) = self.live_generator(leaves);
        let device = ws.device();
        let anchor = (self.generator_trains() && !self.inputs.anchors.is_empty())
            .then(|| &self.inputs.anchors[((step - 1) % self.inputs.anchors.len() as u64) as usize]);
        let mut labels = vec![self.inputs.cameras[j].label];
        labels.extend(anchor.map(|a| a.label));
        let out = render_views(&g, ws, Self::label_tensor(&labels, &device));
        let res = self.res;
        let pseudo = match (&self.inputs.refiner, &self.refiner_layout) {
            (Some(r), layout) => {
                let refiner = layout.as_ref().map_or_else(|| r.clone(), |l| with_parameters(r, l, leaves));
                let raw = out.image_raw.clone().narrow(0, 0, 1);
                restore_raw_in_graph(&refiner, raw, &self.enlarge).expect("refiner size checked when the stage starts")
            }
            (None, _) => out.image.clone().narrow(0, 0, 1),
        };
        let hwc = pseudo.reshape([3, res, res]).permute([1, 2, 0]).add_scalar(1.0).mul_scalar(0.5);
        let anchor_loss = anchor.map(|a| {
            let target = Tensor::<1>::from_data(TensorData::new(a.image.clone(), [3 * res * res]), &device);
            let image = out.image.narrow(0, 1, 1).reshape([3 * res * res]);
            (image - target).abs().mean()
        });
        (hwc, anchor_loss)
    }
}

impl LossTerm for JointPseudoViewLoss {
    fn name(&self) -> &str {
        "joint_pseudo_views"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn parameters(&self) -> &[TermParameter] {
        &self.params
    }

    fn parameters_mut(&mut self) -> &mut [TermParameter] {
        &mut self.params
    }

    fn loss(&mut self, ctx: &StepContext, params: &[Tensor<2>]) -> Option<Tensor<1>> {
        let j = ((ctx.step - 1) % self.inputs.cameras.len() as u64) as usize;
        let (pseudo, anchor) = self.generate(params, j, ctx.step);
        let (s, r, t) = (params[0].clone(), params[1].clone(), params[2].clone());
        let map = |v: Tensor<2>| apply_similarity(v, s.clone(), r.clone(), t.clone());
        let cam = &self.inputs.cameras[j];
        let k = self.supersample;
        let avatar = ctx.render_view_mapped(cam.timestep, &cam.camera.scaled(k as f32), &map);
        let loss = l1_loss(box_downsample(avatar.rgb, k), pseudo);
        Some(match anchor {
            Some(a) => loss + a.mul_scalar(self.cfg.anchor_weight),
            None => loss,
        })
    }
}
