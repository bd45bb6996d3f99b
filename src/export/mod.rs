//! `avatarback export`: a trained avatar handed to other tools — GaussianAvatars' own viewer, common 3DGS viewers
//! and engines, mesh tools. (The files `fit` itself writes are [`crate::avatar::export`]'s.)
//!
//! **`gaussian-avatars`** — a folder as GaussianAvatars (GA) saves a trained avatar and its local viewer loads it
//! (`local_viewer.py --point_path DIR/point_cloud.ply`), written by [`gaussian_avatars`]:
//!
//! * `point_cloud.ply`: binary little-endian, one `vertex` element of float32 properties in GA's order — `x y z`
//!   the **local** mean μ_local in its face's frame (GA stores the local parameters, not world positions: world
//!   μ = k_f·R_f·μ_local + T_f), `nx ny nz` zeros, `f_dc_0..2`, `f_rest_0..44` (degree 3 by default, which GA's
//!   loader requires; channel-major, index = channel·15 + basis − 1; bands the avatar lacks are zero), `opacity`
//!   (logit), `scale_0..2` the local log scale (world scale = k_f·exp), `rot_0..3` the local quaternion w x y z,
//!   unnormalised (world q = q_f ⊗ normalize(q_local)), and `binding_0` the face index, stored as float32 as GA
//!   writes it. Face frames, k_f and T_f are docs/avatar.md §3's.
//! * `flame_param.npz`: float32 arrays with GA's keys and shapes for T timesteps and V vertices — `shape` (S,),
//!   `expr` (T, E), `rotation`, `neck_pose`, `jaw_pose`, `translation` (T, 3), `eyes_pose` (T, 6) (left, right),
//!   `static_offset` (1, V, 3) and `dynamic_offset` (T, V, 3), zeros (GA keeps the key; its FLAME never adds it).
//!
//! The binding refers to the faces of the head model the run trained with: FLAME with GA's teeth (5143 vertices,
//! 10144 faces; S = 300, E = 100) for runs made with `--head-model`, which GA's viewer poses with its own FLAME;
//! the built-in procedural head otherwise (same layout, but only avatarback can pose it). [`read_gaussian_avatars`]
//! imports either kind of folder, including ones GaussianAvatars wrote, given the head model.
//!
//! **`ply`** — a standard INRIA 3DGS PLY of the avatar posed at a timestep (optionally with another expression),
//! world space, no binding ([`posed`]); `--sh-degree 3` writes the full 62-float (248-byte) vertex even when the
//! avatar has fewer bands (zero-padded).
//!
//! **`mesh`** — the posed head-model mesh as OBJ with one group per region ([`mesh`]).

pub mod gaussian_avatars;
pub mod mesh;
pub mod posed;
pub mod run;

pub use gaussian_avatars::{read_gaussian_avatars, write_gaussian_avatars};
pub use run::{export, ExportFormat, ExportOptions};

/// SH coefficients of `n` Gaussians (coefficient-major, `from` coefficients per channel) resized to `to`
/// coefficients: higher bands dropped or zero-filled.
pub fn resize_sh(sh: &[f32], n: usize, from: usize, to: usize) -> Vec<f32> {
    if from == to {
        return sh.to_vec();
    }
    let keep = from.min(to) * 3;
    let mut out = Vec::with_capacity(n * to * 3);
    for i in 0..n {
        out.extend_from_slice(&sh[i * from * 3..i * from * 3 + keep]);
        out.resize((i + 1) * to * 3, 0.0);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn sh_resizing_pads_and_truncates_per_gaussian() {
        let sh: Vec<f32> = (0..2 * 4 * 3).map(|i| i as f32).collect();
        let up = super::resize_sh(&sh, 2, 4, 9);
        assert_eq!(up.len(), 2 * 9 * 3);
        assert_eq!(&up[..12], &sh[..12]);
        assert!(up[12..27].iter().all(|&v| v == 0.0));
        assert_eq!(&up[27..39], &sh[12..24]);
        let down = super::resize_sh(&sh, 2, 4, 1);
        assert_eq!(down, vec![0.0, 1.0, 2.0, 12.0, 13.0, 14.0]);
    }
}
