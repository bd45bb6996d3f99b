//! The host-side arrays of a FLAME-layout head model, and their validation.
//!
//! Both model sources — the procedural generator and a converted FLAME file — produce a [`ModelArrays`]; the
//! [`super::HeadModel`] uploads it to a device. Keeping a plain-`Vec` copy lets the capture rasteriser, the binding
//! code and the tests read the mesh without a device round trip. Blendshapes are stored component-major
//! (`[K][V·3]`), the layout the skinning matmuls want.

use super::lbs::{NUM_JOINTS, POSE_FEATURES};
use super::region::Region;
use super::HeadError;

/// The arrays of a head model (f32, row-major, component-major blendshapes).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelArrays {
    /// A short name for messages ("procedural", "flame2023 + teeth", …).
    pub name: String,
    /// Template vertices T̄ \[V\]\[3\], metres.
    pub v_template: Vec<[f32; 3]>,
    /// Triangles \[F\]\[3\], counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Number of identity (shape) components.
    pub n_shape: usize,
    /// Number of expression components.
    pub n_expr: usize,
    /// Shape blendshapes \[n_shape\]\[V·3\].
    pub shapedirs: Vec<f32>,
    /// Expression blendshapes \[n_expr\]\[V·3\].
    pub exprdirs: Vec<f32>,
    /// Pose-corrective blendshapes \[36\]\[V·3\].
    pub posedirs: Vec<f32>,
    /// Joint regressor \[5\]\[V\].
    pub j_regressor: Vec<f32>,
    /// Skinning weights \[V\]\[5\].
    pub weights: Vec<f32>,
    /// Region label of each face \[F\].
    pub face_regions: Vec<Region>,
}

impl ModelArrays {
    /// Number of vertices V.
    pub fn num_vertices(&self) -> usize {
        self.v_template.len()
    }

    /// Number of faces F.
    pub fn num_faces(&self) -> usize {
        self.faces.len()
    }

    /// Checks every array against V and F; returns a one-line description of the first problem.
    pub fn validate(&self) -> Result<(), HeadError> {
        let v = self.num_vertices();
        let f = self.num_faces();
        let expect = |name: &'static str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(HeadError::ArrayLength { name, got, want })
            }
        };
        if v == 0 || f == 0 {
            return Err(HeadError::Empty);
        }
        expect("shapedirs", self.shapedirs.len(), self.n_shape * v * 3)?;
        expect("exprdirs", self.exprdirs.len(), self.n_expr * v * 3)?;
        expect("posedirs", self.posedirs.len(), POSE_FEATURES * v * 3)?;
        expect("J_regressor", self.j_regressor.len(), NUM_JOINTS * v)?;
        expect("weights", self.weights.len(), v * NUM_JOINTS)?;
        expect("face_regions", self.face_regions.len(), f)?;
        if let Some(face) = self.faces.iter().find(|t| t.iter().any(|&i| i as usize >= v)) {
            return Err(HeadError::FaceIndex { face: *face, vertices: v });
        }
        let finite = self.v_template.iter().flatten().all(|x| x.is_finite())
            && [&self.shapedirs, &self.exprdirs, &self.posedirs, &self.j_regressor, &self.weights]
                .iter()
                .all(|a| a.iter().all(|x| x.is_finite()));
        if !finite {
            return Err(HeadError::NonFinite);
        }
        Ok(())
    }

    /// Area-weighted vertex normals of the template.
    pub fn template_normals(&self) -> Vec<[f32; 3]> {
        vertex_normals(&self.v_template, &self.faces)
    }

    /// Indices of the faces carrying `region`.
    pub fn faces_in(&self, region: Region) -> Vec<usize> {
        (0..self.num_faces()).filter(|&i| self.face_regions[i] == region).collect()
    }
}

/// Area-weighted vertex normals (unit length; zero for isolated vertices).
pub fn vertex_normals(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![[0.0f32; 3]; vertices.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| glam::Vec3::from(vertices[i as usize]));
        let n = (b - a).cross(c - a);
        for &i in f {
            let s = &mut acc[i as usize];
            s[0] += n.x;
            s[1] += n.y;
            s[2] += n.z;
        }
    }
    acc.iter().map(|n| glam::Vec3::from(*n).normalize_or_zero().to_array()).collect()
}

/// Edge-manifold check: every undirected edge is shared by exactly two faces, traversed once in each direction
/// (closed and consistently oriented). Returns the number of offending edges.
pub fn non_manifold_edges(faces: &[[u32; 3]]) -> usize {
    use std::collections::HashMap;
    let mut directed: HashMap<(u32, u32), i32> = HashMap::with_capacity(faces.len() * 3);
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *directed.entry((a, b)).or_default() += 1;
        }
    }
    let mut bad = 0;
    for (&(a, b), &n) in &directed {
        let back = directed.get(&(b, a)).copied().unwrap_or(0);
        if n != 1 || back != 1 {
            bad += 1;
        }
    }
    bad
}
