//! The posed head-model mesh as Wavefront OBJ, its faces grouped by region.
//!
//! Layout: a comment line, every vertex as `v x y z` (world space, metres; f32 printed in the shortest form that
//! reads back to the same value), then one `g <region>` per region that has faces — in [`Region::ALL`] order, with
//! the names of [`Region::name`] (`face`, `scalp`, `back_of_head`, …) — each followed by its faces as `f a b c`
//! (1-based vertex indices, the head model's winding). Faces keep their relative order within a group.

use std::fmt::Write as _;
use std::path::Path;

use crate::head::Region;

/// The OBJ text of a mesh with per-face `regions`, headed by `comment`.
pub fn obj_text(vertices: &[[f32; 3]], faces: &[[u32; 3]], regions: &[Region], comment: &str) -> String {
    let mut out = String::with_capacity(vertices.len() * 40 + faces.len() * 24);
    let _ = writeln!(out, "# {comment}");
    let _ = writeln!(out, "# {} vertices, {} faces, grouped by region", vertices.len(), faces.len());
    for v in vertices {
        let _ = writeln!(out, "v {} {} {}", v[0], v[1], v[2]);
    }
    for region in Region::ALL {
        let mut members = faces.iter().zip(regions).filter(|(_, r)| **r == region).peekable();
        if members.peek().is_none() {
            continue;
        }
        let _ = writeln!(out, "g {}", region.name());
        for (f, _) in members {
            let _ = writeln!(out, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
        }
    }
    out
}

/// Writes [`obj_text`] to `path` atomically.
pub fn write_obj(
    path: &Path,
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    regions: &[Region],
    comment: &str,
) -> anyhow::Result<()> {
    crate::files::write_atomically(path, obj_text(vertices, faces, regions, comment).as_bytes())
}
