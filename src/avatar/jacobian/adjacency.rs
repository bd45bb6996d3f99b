//! Edge adjacency of mesh triangles, the support of Jacobian blend skinning: each Gaussian blends the Jacobian of
//! its bound face with those of the face's three edge neighbours (docs/avatar.md §10 item 3).
//!
//! Neighbour k of face f is the face across its edge k — (v0,v1), (v1,v2), (v2,v0) — regardless of winding: the
//! lowest-numbered other face that has the same two vertices. A boundary edge has none and gives f itself (its
//! Jacobian then simply counts twice); on a non-manifold edge only that first other face is used. SurFhead fills
//! the three slots in the order the edges first occur in the whole mesh rather than in the face's edge order; the
//! slots only pair with per-Gaussian learned weights, so either order serves. Host-side and deterministic: a
//! topology property, computed once.

use std::collections::HashMap;

/// The undirected key of edge (a, b).
fn edge_key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// The three edges of a face, in the order (v0,v1), (v1,v2), (v2,v0).
fn face_edges(face: &[u32; 3]) -> [(u32, u32); 3] {
    [edge_key(face[0], face[1]), edge_key(face[1], face[2]), edge_key(face[2], face[0])]
}

/// For each face, its edge-adjacent faces across (v0,v1), (v1,v2), (v2,v0); a boundary edge gives the face itself
/// (see the module notes for non-manifold edges).
pub fn edge_neighbours(faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut faces_of_edge: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (f, face) in faces.iter().enumerate() {
        for edge in face_edges(face) {
            faces_of_edge.entry(edge).or_default().push(f as u32);
        }
    }
    let across = |f: u32, edge: (u32, u32)| faces_of_edge[&edge].iter().copied().find(|&g| g != f).unwrap_or(f);
    faces.iter().enumerate().map(|(f, face)| face_edges(face).map(|edge| across(f as u32, edge))).collect()
}

/// The blend support of each Gaussian \[bound face, its 3 edge neighbours\], from its bound face (`binding`) and the
/// table of [`edge_neighbours`]; the rows [`super::blend_jacobians`] takes as `skin_faces`.
pub fn skin_faces(binding: &[u32], neighbours: &[[u32; 3]]) -> Vec<[u32; 4]> {
    binding
        .iter()
        .map(|&f| {
            let [a, b, c] = neighbours[f as usize];
            [f, a, b, c]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two unit quads side by side in the plane, each split along a diagonal:
    ///
    /// ```text
    /// 3 --- 4 --- 5
    /// | 1 / | 3 / |
    /// | / 0 | / 2 |
    /// 0 --- 1 --- 2
    /// ```
    const STRIP: [[u32; 3]; 4] = [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]];

    #[test]
    fn neighbours_of_two_quads_follow_the_edge_order_and_boundaries_give_self() {
        // Face 0 (0,1,4): (0,1) boundary, (1,4) shared with 3, (4,0) shared with 1.
        // Face 1 (0,4,3): (0,4) → 0, (4,3) boundary, (3,0) boundary.
        // Face 2 (1,2,5): (1,2) boundary, (2,5) boundary, (5,1) → 3.
        // Face 3 (1,5,4): (1,5) → 2, (5,4) boundary, (4,1) → 0.
        let want = vec![[0, 3, 1], [0, 1, 1], [2, 2, 3], [2, 3, 0]];
        assert_eq!(edge_neighbours(&STRIP), want);
        // Reversing one face's winding changes nothing for the others.
        let mut flipped = STRIP;
        flipped[3] = [1, 4, 5];
        assert_eq!(edge_neighbours(&flipped)[..3], want[..3]);
        assert_eq!(edge_neighbours(&flipped)[3], [0, 3, 2]);
    }

    #[test]
    fn non_manifold_edge_uses_the_first_other_face() {
        // Three faces on edge (0,1).
        let faces = [[0, 1, 2], [1, 0, 3], [0, 1, 4]];
        assert_eq!(edge_neighbours(&faces), vec![[1, 0, 0], [0, 1, 1], [0, 2, 2]]);
    }

    #[test]
    fn skin_faces_prepend_the_bound_face() {
        let neighbours = edge_neighbours(&STRIP);
        assert_eq!(skin_faces(&[3, 0, 3], &neighbours), vec![[3, 2, 3, 0], [0, 0, 3, 1], [3, 2, 3, 0]]);
    }
}
