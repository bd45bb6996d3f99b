//! The mesh topology of the procedural head: the skin's cube-sphere (its directions warped towards the face, so the
//! face gets more triangles than the back, with the grid cell of every front-face vertex for the mouth seam) and
//! the icospheres of the eyeballs. Both are closed and outward-oriented; the distance field only moves vertices.

use std::collections::HashMap;

use glam::Vec3;

use super::WARP;

/// A cube-sphere: unit directions, triangles and, for vertices on the front (+z) cube face, their grid cell.
pub(super) struct CubeSphere {
    pub(super) dirs: Vec<Vec3>,
    pub(super) faces: Vec<[u32; 3]>,
    /// (column, row) on the +z face, for the vertices that lie on it.
    pub(super) front: HashMap<(usize, usize), u32>,
}

/// Builds the cube-sphere with `n` cells per cube edge, warped towards +z.
pub(super) fn cube_sphere(n: usize) -> CubeSphere {
    let mut index: HashMap<(i32, i32, i32), u32> = HashMap::new();
    let mut dirs = Vec::new();
    let mut faces = Vec::new();
    let mut front = HashMap::new();
    let ni = n as i32;
    // (normal axis, sign): lattice point = axis·sign·n + u·e1 + v·e2 with u,v ∈ [−n, n] step 2.
    let cube_faces: [(Vec3, Vec3, Vec3); 6] = [
        (Vec3::X, Vec3::Z, Vec3::Y),
        (Vec3::NEG_X, Vec3::Z, Vec3::Y),
        (Vec3::Y, Vec3::X, Vec3::Z),
        (Vec3::NEG_Y, Vec3::X, Vec3::Z),
        (Vec3::Z, Vec3::X, Vec3::Y),
        (Vec3::NEG_Z, Vec3::X, Vec3::Y),
    ];
    for (fi, (normal, e1, e2)) in cube_faces.iter().enumerate() {
        let mut grid = vec![0u32; (n + 1) * (n + 1)];
        for j in 0..=n {
            for i in 0..=n {
                let (u, v) = (2 * i as i32 - ni, 2 * j as i32 - ni);
                let lattice = *normal * ni as f32 + *e1 * u as f32 + *e2 * v as f32;
                let key = (lattice.x.round() as i32, lattice.y.round() as i32, lattice.z.round() as i32);
                let id = *index.entry(key).or_insert_with(|| {
                    dirs.push(warp_to_front(lattice.normalize()));
                    (dirs.len() - 1) as u32
                });
                grid[j * (n + 1) + i] = id;
                if fi == 4 {
                    front.insert((i, j), id);
                }
            }
        }
        let lattice_of = |i: usize, j: usize| {
            *normal * ni as f32 + *e1 * (2 * i as i32 - ni) as f32 + *e2 * (2 * j as i32 - ni) as f32
        };
        for j in 0..n {
            for i in 0..n {
                let a = (i, j);
                let b = (i + 1, j);
                let c = (i + 1, j + 1);
                let d = (i, j + 1);
                // Alternate the diagonal by quadrant so the grid is mirror-symmetric in x.
                let flip = (2 * i + 1 < n) ^ (2 * j + 1 < n);
                let tris = if flip { [[a, b, c], [a, c, d]] } else { [[a, b, d], [b, c, d]] };
                for t in tris {
                    let p = t.map(|(x, y)| lattice_of(x, y));
                    let outward = (p[1] - p[0]).cross(p[2] - p[0]).dot(*normal) > 0.0;
                    let ids = t.map(|(x, y)| grid[y * (n + 1) + x]);
                    faces.push(if outward { ids } else { [ids[0], ids[2], ids[1]] });
                }
            }
        }
    }
    CubeSphere { dirs, faces, front }
}

/// Concentrates directions towards +z: stereographic projection from −z, scaled by [`WARP`], and back.
fn warp_to_front(d: Vec3) -> Vec3 {
    let denom = 1.0 + d.z;
    if denom < 1e-6 {
        return d;
    }
    let (px, py) = (d.x / denom * WARP, d.y / denom * WARP);
    let r2 = px * px + py * py;
    Vec3::new(2.0 * px, 2.0 * py, 1.0 - r2) / (1.0 + r2)
}

/// An icosphere of unit radius, outward-oriented.
pub(super) fn icosphere(level: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut verts: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(faces.len() * 4);
        let mut midpoint = |a: u32, b: u32, verts: &mut Vec<Vec3>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                verts.push(((verts[a as usize] + verts[b as usize]) * 0.5).normalize());
                (verts.len() - 1) as u32
            })
        };
        for [a, b, c] in faces {
            let ab = midpoint(a, b, &mut verts);
            let bc = midpoint(b, c, &mut verts);
            let ca = midpoint(c, a, &mut verts);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    (verts, faces)
}
