//! The procedural subject as a renderable scene: the built-in head with a hair shell appended, posed by the head
//! model's own LBS, and shaded by material with the mesh rasteriser.
//!
//! The hair shell has the skin's topology and copies the skin's blend data, so one forward pass of the head model
//! poses skin, eyes and hair together; hair faces sunk entirely under the skin are left out. Colours are evaluated at
//! the rest-pose position of each sample (solid textures stick to the skin), lighting is fixed in the head's frame.
//! The capture (`data::capture`) and the generator population (`data::population`) both render through this.

use burn::prelude::*;
use glam::Vec3;

use crate::data::appearance::{material_of, shade, Appearance, HairParams, Material};
use crate::data::hair::hair_shell;
use crate::data::raster;
use crate::data::torso::torso_mesh;
use crate::head::arrays::vertex_normals;
use crate::head::procedural::ProceduralHead;
use crate::head::{vertices_to_host, FlameParams, HeadModel, ModelArrays};
use crate::splat::Camera;

/// The head plus a hair shell, with a material per face.
#[derive(Debug, Clone)]
pub struct ProceduralScene {
    /// The combined mesh with the head model's blend data (hair vertices follow their skin vertices).
    pub arrays: ModelArrays,
    /// Material of every face of `arrays`.
    pub materials: Vec<Material>,
}

/// Posed vertex positions and normals of the scene at one timestep (head-model coordinates, metres).
#[derive(Debug, Clone)]
pub struct PosedScene {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Unit vertex normals.
    pub normals: Vec<Vec3>,
}

impl ProceduralScene {
    /// The scene of `head` with the hair shell of `hair_style`.
    pub fn new(head: &ProceduralHead, hair_style: &HairParams) -> Self {
        let a = &head.arrays;
        let v = a.num_vertices();
        let ns = head.num_skin_vertices;
        let hair = hair_shell(head, hair_style);
        let mut s = a.clone();
        s.name = format!("procedural + {} hair", hair_style.style.name());
        s.v_template.extend(hair.iter().map(glam::Vec3::to_array));
        let extend_rows = |data: &[f32], rows: usize, per_vertex: usize| -> Vec<f32> {
            let stride = v * per_vertex;
            let mut out = Vec::with_capacity(rows * (v + ns) * per_vertex);
            for k in 0..rows {
                let row = &data[k * stride..(k + 1) * stride];
                out.extend_from_slice(row);
                out.extend_from_slice(&row[..ns * per_vertex]);
            }
            out
        };
        s.shapedirs = extend_rows(&a.shapedirs, a.n_shape, 3);
        s.exprdirs = extend_rows(&a.exprdirs, a.n_expr, 3);
        s.posedirs = extend_rows(&a.posedirs, crate::head::lbs::POSE_FEATURES, 3);
        s.j_regressor =
            a.j_regressor.chunks(v).flat_map(|row| row.iter().copied().chain(std::iter::repeat_n(0.0, ns))).collect();
        s.weights.extend_from_slice(&a.weights[..ns * crate::head::NUM_JOINTS]);
        let origin = head.landmarks.ray_origin;
        let grows: Vec<bool> = (0..ns)
            .map(|i| (hair[i] - origin).length() - (Vec3::from(a.v_template[i]) - origin).length() > -0.001)
            .collect();
        let hair_faces: Vec<[u32; 3]> = a.faces[..head.num_skin_faces]
            .iter()
            .filter(|f| f.iter().any(|&i| grows[i as usize]))
            .map(|f| f.map(|i| i + v as u32))
            .collect();
        s.face_regions.extend(std::iter::repeat_n(crate::head::Region::Scalp, hair_faces.len()));
        s.faces.extend(hair_faces);
        let eye_of_face = |fi: usize| {
            let i = a.faces.get(fi)?[0] as usize;
            head.eye_vertex_ranges.iter().position(|r| r.contains(&i))
        };
        let materials = (0..s.num_faces())
            .map(|fi| {
                let is_hair = fi >= a.num_faces();
                material_of(s.face_regions[fi], is_hair, if is_hair { None } else { eye_of_face(fi) })
            })
            .collect();
        Self { arrays: s, materials }
    }

    /// The scene with the torso of `data::torso` appended: skinned rigidly to the root joint, without
    /// correctives, skin above the neckline and cloth below.
    pub fn with_torso(mut self) -> Self {
        let torso = torso_mesh();
        let a = &mut self.arrays;
        let (v, nt) = (a.num_vertices(), torso.vertices.len());
        let widen = |data: &[f32], rows: usize, per_vertex: usize| -> Vec<f32> {
            data.chunks(v * per_vertex)
                .take(rows)
                .flat_map(|row| row.iter().copied().chain(std::iter::repeat_n(0.0, nt * per_vertex)))
                .collect()
        };
        a.shapedirs = widen(&a.shapedirs, a.n_shape, 3);
        a.exprdirs = widen(&a.exprdirs, a.n_expr, 3);
        a.posedirs = widen(&a.posedirs, crate::head::lbs::POSE_FEATURES, 3);
        a.j_regressor = widen(&a.j_regressor, crate::head::NUM_JOINTS, 1);
        for _ in 0..nt {
            a.weights.push(1.0);
            a.weights.extend(std::iter::repeat_n(0.0, crate::head::NUM_JOINTS - 1));
        }
        a.v_template.extend(torso.vertices.iter().map(Vec3::to_array));
        for (f, face) in torso.faces.iter().enumerate() {
            a.faces.push(face.map(|i| i + v as u32));
            a.face_regions.push(crate::head::Region::Other);
            self.materials.push(if torso.is_skin(f) { Material::Skin } else { Material::Cloth });
        }
        a.name = format!("{} + torso", a.name);
        self
    }

    /// Number of triangles.
    pub fn num_faces(&self) -> usize {
        self.arrays.num_faces()
    }

    /// Posed vertices and normals for every parameter set (one batched forward pass on the CPU).
    pub fn pose(&self, params: &[FlameParams]) -> anyhow::Result<Vec<PosedScene>> {
        let device = Device::flex();
        let model = HeadModel::from_arrays(self.arrays.clone(), &device)?;
        let refs: Vec<&FlameParams> = params.iter().collect();
        let hp = model.params_from_flame(&refs)?;
        let verts = model.forward(&hp);
        let v = model.num_vertices();
        let mut out = Vec::with_capacity(params.len());
        for t in 0..params.len() {
            let pos: Vec<[f32; 3]> = vertices_to_host(verts.clone().slice(s![t..t + 1, .., ..]).reshape([1, v, 3]));
            let normals = vertex_normals(&pos, &self.arrays.faces);
            out.push(PosedScene {
                positions: pos.into_iter().map(Vec3::from).collect(),
                normals: normals.into_iter().map(Vec3::from).collect(),
            });
        }
        Ok(out)
    }

    /// Renders one view of a posed scene over `background` with `supersample`² samples per pixel.
    pub fn render(
        &self,
        camera: &Camera,
        posed: &PosedScene,
        look: &Appearance,
        head: &ProceduralHead,
        supersample: u32,
        background: [f32; 3],
    ) -> raster::RasterImage {
        let eye = camera.center();
        let rest = &self.arrays.v_template;
        let (pos, normals) = (&posed.positions, &posed.normals);
        let shader = |f: raster::Fragment| {
            let tri = self.arrays.faces[f.face as usize];
            let mut p = Vec3::ZERO;
            let mut n = Vec3::ZERO;
            let mut c = Vec3::ZERO;
            for k in 0..3 {
                let i = tri[k] as usize;
                p += pos[i] * f.bary[k];
                n += normals[i] * f.bary[k];
                c += Vec3::from(rest[i]) * f.bary[k];
            }
            let material = self.materials[f.face as usize];
            let albedo = look.albedo(material, c, &head.landmarks);
            shade(albedo, n.normalize_or_zero(), (eye - p).normalize_or_zero(), material).to_array()
        };
        raster::render(camera, pos, &self.arrays.faces, supersample, background, &shader)
    }
}
