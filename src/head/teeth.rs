//! The GaussianAvatars teeth: 120 vertices and 168 faces appended to FLAME (docs/avatar.md §2).
//!
//! Built from the two ordered 15-vertex lip rings: eight rows of 15 vertices (upper/lower root, edge, and their
//! "back" copies), blend data copied from the lip rings (shape = mean of the paired ring vertices; expression,
//! pose correctives and regressor columns zero; upper rows skinned to the neck, lower rows to the jaw), and per jaw
//! three strips of 14 quads (front, back, biting edge) whose diagonal flips at the middle column. Implemented from
//! the description in the docs; the in-triangle vertex order is our reading of it and is not yet validated against
//! a GaussianAvatars export (see docs/avatar.md §11).

use super::arrays::ModelArrays;
use super::lbs::{NUM_JOINTS, POSE_FEATURES};
use super::region::Region;
use super::HeadError;

/// Vertices per lip ring / tooth row.
pub const RING: usize = 15;
/// Vertices the teeth add.
pub const TEETH_VERTICES: usize = 8 * RING;
/// Faces the teeth add.
pub const TEETH_FACES: usize = 2 * 3 * 2 * (RING - 1);

/// Row offsets (in units of [`RING`]) of the eight tooth rows.
mod row {
    pub const UPPER_ROOT: usize = 0;
    pub const LOWER_ROOT: usize = 1;
    pub const UPPER_EDGE: usize = 2;
    pub const LOWER_EDGE: usize = 3;
    pub const UPPER_ROOT_BACK: usize = 4;
    pub const UPPER_EDGE_BACK: usize = 5;
    pub const LOWER_ROOT_BACK: usize = 6;
    pub const LOWER_EDGE_BACK: usize = 7;
}

/// Appends the teeth to `a` in place. `upper`/`lower` are the ordered lip-ring vertex indices.
pub fn add_teeth(a: &mut ModelArrays, upper: &[u32; RING], lower: &[u32; RING]) -> Result<(), HeadError> {
    let v0 = a.num_vertices();
    if let Some(i) = upper.iter().chain(lower).find(|&&i| i as usize >= v0) {
        return Err(HeadError::LipRingVertex { index: *i, vertices: v0 });
    }
    let positions = tooth_positions(&a.v_template, upper, lower);
    let v1 = v0 + TEETH_VERTICES;

    a.shapedirs = extend_components(&a.shapedirs, a.n_shape, v0, |k, dirs| {
        (0..TEETH_VERTICES)
            .flat_map(|t| {
                let j = t % RING;
                let (u, l) = (upper[j] as usize, lower[j] as usize);
                (0..3).map(move |c| 0.5 * (dirs[k * v0 * 3 + u * 3 + c] + dirs[k * v0 * 3 + l * 3 + c]))
            })
            .collect()
    });
    a.exprdirs = extend_components(&a.exprdirs, a.n_expr, v0, |_, _| vec![0.0; TEETH_VERTICES * 3]);
    a.posedirs = extend_components(&a.posedirs, POSE_FEATURES, v0, |_, _| vec![0.0; TEETH_VERTICES * 3]);
    a.j_regressor = a
        .j_regressor
        .chunks(v0)
        .flat_map(|row| row.iter().copied().chain(std::iter::repeat_n(0.0, TEETH_VERTICES)))
        .collect();
    for t in 0..TEETH_VERTICES {
        let upper_row =
            matches!(t / RING, row::UPPER_ROOT | row::UPPER_EDGE | row::UPPER_ROOT_BACK | row::UPPER_EDGE_BACK);
        let mut w = [0.0f32; NUM_JOINTS];
        w[if upper_row { 1 } else { 2 }] = 1.0;
        a.weights.extend_from_slice(&w);
    }
    a.v_template.extend(positions);
    let base = v0 as u32;
    let new_faces = tooth_faces(base);
    a.face_regions.extend(std::iter::repeat_n(Region::Teeth, new_faces.len()));
    a.faces.extend(new_faces);
    debug_assert_eq!(a.num_vertices(), v1);
    if !a.name.contains("teeth") {
        a.name.push_str(" + teeth");
    }
    Ok(())
}

/// Appends per-component columns for the new vertices to a component-major [K][V·3] array.
fn extend_components(data: &[f32], count: usize, v0: usize, new_cols: impl Fn(usize, &[f32]) -> Vec<f32>) -> Vec<f32> {
    if data.is_empty() || count == 0 {
        return data.to_vec();
    }
    let stride = data.len() / count;
    let mut out = Vec::with_capacity(data.len() + count * TEETH_VERTICES * 3);
    for k in 0..count {
        out.extend_from_slice(&data[k * stride..(k + 1) * stride]);
        let cols = new_cols(k, data);
        if stride == v0 * 3 {
            out.extend(cols);
        }
    }
    out
}

/// The 120 tooth vertex positions (docs/avatar.md §2 table).
fn tooth_positions(v: &[[f32; 3]], upper: &[u32; RING], lower: &[u32; RING]) -> Vec<[f32; 3]> {
    let up: Vec<glam::Vec3> = upper.iter().map(|&i| glam::Vec3::from(v[i as usize])).collect();
    let lo: Vec<glam::Vec3> = lower.iter().map(|&i| glam::Vec3::from(v[i as usize])).collect();
    let d = up.iter().zip(&lo).map(|(a, b)| (*a - *b).length()).sum::<f32>() / RING as f32;
    let mids: Vec<glam::Vec3> = up.iter().zip(&lo).map(|(a, b)| (*a + *b) * 0.5).collect();
    let mean_y = mids.iter().map(|m| m.y).sum::<f32>() / RING as f32;
    let m: Vec<glam::Vec3> = mids.iter().map(|p| glam::Vec3::new(p.x, mean_y, p.z - 1.5 * d)).collect();
    let dy = glam::Vec3::Y * d;
    let dz = glam::Vec3::Z * d;
    let upper_root: Vec<_> = up.iter().map(|p| *p + dy * 2.0).collect();
    let lower_root: Vec<_> = lo.iter().map(|p| *p - dy * 2.0).collect();
    let upper_edge: Vec<_> = m.iter().map(|p| *p + dy * 0.1).collect();
    let lower_edge: Vec<_> = m.iter().map(|p| *p - dy * 0.1 - dz * 0.4).collect();
    let back = |row: &[glam::Vec3]| row.iter().map(|p| *p - dz).collect::<Vec<_>>();
    let rows = [
        upper_root.clone(),
        lower_root.clone(),
        upper_edge.clone(),
        lower_edge.clone(),
        back(&upper_root),
        back(&upper_edge),
        back(&lower_root),
        back(&lower_edge),
    ];
    rows.iter().flatten().map(glam::Vec3::to_array).collect()
}

/// The 168 tooth faces: upper jaw then lower jaw, each front, back and biting-edge strips.
fn tooth_faces(base: u32) -> Vec<[u32; 3]> {
    let idx = |r: usize, k: usize| base + (r * RING + k) as u32;
    let strips = [
        (row::UPPER_ROOT, row::UPPER_EDGE),
        (row::UPPER_ROOT_BACK, row::UPPER_EDGE_BACK),
        (row::UPPER_EDGE, row::UPPER_EDGE_BACK),
        (row::LOWER_ROOT, row::LOWER_EDGE),
        (row::LOWER_ROOT_BACK, row::LOWER_EDGE_BACK),
        (row::LOWER_EDGE, row::LOWER_EDGE_BACK),
    ];
    let mut faces = Vec::with_capacity(TEETH_FACES);
    for (ra, rb) in strips {
        for k in 0..RING - 1 {
            let (a0, a1, b0, b1) = (idx(ra, k), idx(ra, k + 1), idx(rb, k), idx(rb, k + 1));
            if k < (RING - 1) / 2 {
                faces.push([a0, b0, a1]);
                faces.push([a1, b0, b1]);
            } else {
                faces.push([a0, b0, b1]);
                faces.push([a0, b1, a1]);
            }
        }
    }
    faces
}
