//! Textured head scans for `avatarback capture --mesh`: loading (OBJ + MTL, binary glTF) and texture sampling.
//!
//! A scan is a triangle soup with per-vertex UVs and one base-colour texture (or a flat colour). OBJ files are read
//! with `tobj` (triangulated, single index so positions and UVs share indices; the `map_Kd` texture is resolved
//! next to the MTL), `.glb`/`.gltf` with `gltf` (every mesh primitive, node transforms ignored, the first
//! primitive's base-colour texture). Convention: metres or any unit, +y up, facing +z; the registration in
//! [`super::register`] finds the similarity transform into the head model's frame.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::error::input_error;

/// Why a scan's texture cannot be used (the loader adds the file name).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanError {
    /// A base-colour texture in a pixel format other than 8-bit grey, grey + alpha, RGB or RGBA.
    #[error("unsupported base-colour texture format {0:?}")]
    UnsupportedTextureFormat(gltf::image::Format),
}

/// An RGB texture in \[0,1\], row 0 at the top.
#[derive(Debug, Clone)]
pub struct Texture {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Texels [H·W·3], row-major: the file's values scaled to \[0,1\] (no sRGB decoding).
    pub rgb: Vec<f32>,
}

impl Texture {
    /// Bilinear sample at `uv` (u right, v up when `v_up`, else v down), wrapping.
    pub fn sample(&self, uv: [f32; 2], v_up: bool) -> Vec3 {
        let (w, h) = (self.width as f32, self.height as f32);
        let v = if v_up { 1.0 - uv[1] } else { uv[1] };
        let x = uv[0].rem_euclid(1.0) * w - 0.5;
        let y = v.rem_euclid(1.0) * h - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let texel = |xi: f32, yi: f32| {
            let xi = (xi as i64).rem_euclid(self.width as i64) as usize;
            let yi = (yi as i64).clamp(0, self.height as i64 - 1) as usize;
            let o = (yi * self.width as usize + xi) * 3;
            Vec3::new(self.rgb[o], self.rgb[o + 1], self.rgb[o + 2])
        };
        let top = texel(x0, y0).lerp(texel(x0 + 1.0, y0), fx);
        let bottom = texel(x0, y0 + 1.0).lerp(texel(x0 + 1.0, y0 + 1.0), fx);
        top.lerp(bottom, fy)
    }
}

/// A textured triangle mesh.
#[derive(Debug, Clone)]
pub struct Scan {
    /// Vertex positions in the file's units and frame (glTF node transforms ignored).
    pub positions: Vec<Vec3>,
    /// Triangles as indices into `positions` (and `uvs`).
    pub faces: Vec<[u32; 3]>,
    /// Per-vertex UVs (empty when the file has none).
    pub uvs: Vec<[f32; 2]>,
    /// Whether v grows upwards (OBJ) or downwards (glTF).
    pub v_up: bool,
    /// The base-colour texture, when the file names one.
    pub texture: Option<Texture>,
    /// Colour used without a texture.
    pub base_colour: Vec3,
}

impl Scan {
    /// The albedo at barycentric `bary` of face `face`.
    pub fn albedo(&self, face: usize, bary: [f32; 3]) -> Vec3 {
        match (&self.texture, self.uvs.is_empty()) {
            (Some(tex), false) => {
                let f = self.faces[face];
                let mut uv = [0.0f32; 2];
                for k in 0..3 {
                    let t = self.uvs[f[k] as usize];
                    uv[0] += t[0] * bary[k];
                    uv[1] += t[1] * bary[k];
                }
                tex.sample(uv, self.v_up) * self.base_colour
            }
            _ => self.base_colour,
        }
    }
}

/// How to colour a scan whose file does not carry (or mis-orients) its colour map. Many published head scans ship
/// the base-colour image separately from the mesh.
///
/// UV conventions: OBJ's v grows upwards (v = 0 is the image's bottom row), glTF's downwards (v = 0 is the top row);
/// each format is read in its own convention, and `flip_v` swaps it for maps authored the other way.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TextureOptions {
    /// A base-colour image used instead of the file's own; it is the albedo as is (no base-colour factor).
    pub texture: Option<PathBuf>,
    /// Read the UVs' v axis the other way round.
    pub flip_v: bool,
}

/// Applies `opts` to a loaded scan. Returns a warning when the scan has UVs but ends up without a colour map (it
/// then renders in its flat base colour).
pub fn apply_texture_options(scan: &mut Scan, mesh: &Path, opts: &TextureOptions) -> anyhow::Result<Option<String>> {
    if let Some(path) = &opts.texture {
        if scan.uvs.is_empty() {
            return Err(input_error(mesh, "has no UV coordinates, so --texture cannot be mapped onto it"));
        }
        scan.texture = Some(load_texture_image(path)?);
        scan.base_colour = Vec3::ONE;
    }
    if opts.flip_v {
        scan.v_up = !scan.v_up;
    }
    let untextured = !scan.uvs.is_empty() && scan.texture.is_none();
    Ok(untextured.then(|| {
        format!(
            "{}: the mesh has UVs but no base-colour texture; it renders in its flat base colour (pass --texture IMAGE)",
            mesh.display()
        )
    }))
}

/// Reads a PNG or JPEG colour map into a [`Texture`] (values scaled to [0, 1], no sRGB decoding).
pub fn load_texture_image(path: &Path) -> anyhow::Result<Texture> {
    let img = image::open(path).map_err(|e| input_error(path, format!("cannot read the texture: {e}")))?.to_rgb8();
    let (width, height) = img.dimensions();
    if width == 0 || height == 0 {
        return Err(input_error(path, "the texture is empty"));
    }
    Ok(Texture { width, height, rgb: img.as_raw().iter().map(|&v| v as f32 / 255.0).collect() })
}

/// Loads an OBJ (+MTL) or a glTF/GLB scan; errors name the file.
pub fn load_scan(path: &Path) -> anyhow::Result<Scan> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let scan = match ext.as_str() {
        "obj" => load_obj(path)?,
        "glb" | "gltf" => load_gltf(path)?,
        _ => return Err(input_error(path, "unsupported scan format (expected .obj, .glb or .gltf)")),
    };
    if scan.faces.is_empty() {
        return Err(input_error(path, "the scan has no triangles"));
    }
    if scan.positions.iter().any(|p| !p.is_finite()) {
        return Err(input_error(path, "the scan has NaN or infinite vertex positions"));
    }
    if let Some(f) = scan.faces.iter().find(|f| f.iter().any(|&i| i as usize >= scan.positions.len())) {
        return Err(input_error(path, format!("face {f:?} indexes past the {} vertices", scan.positions.len())));
    }
    Ok(scan)
}

fn load_obj(path: &Path) -> anyhow::Result<Scan> {
    let opts = tobj::LoadOptions { triangulate: true, single_index: true, ..Default::default() };
    let (models, materials) =
        tobj::load_obj(path, &opts).map_err(|e| input_error(path, format!("cannot read the OBJ: {e}")))?;
    let materials = materials.unwrap_or_default();
    let mut scan = Scan {
        positions: Vec::new(),
        faces: Vec::new(),
        uvs: Vec::new(),
        v_up: true,
        texture: None,
        base_colour: Vec3::splat(0.8),
    };
    let mut all_uvs = true;
    for m in &models {
        let mesh = &m.mesh;
        let base = scan.positions.len() as u32;
        scan.positions.extend(mesh.positions.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])));
        let n = mesh.positions.len() / 3;
        if mesh.texcoords.len() == n * 2 {
            scan.uvs.extend(mesh.texcoords.chunks_exact(2).map(|c| [c[0], c[1]]));
        } else {
            all_uvs = false;
            scan.uvs.extend(std::iter::repeat_n([0.0, 0.0], n));
        }
        scan.faces.extend(mesh.indices.chunks_exact(3).map(|c| [base + c[0], base + c[1], base + c[2]]));
        if scan.texture.is_none() {
            if let Some(mat) = mesh.material_id.and_then(|i| materials.get(i)) {
                if let Some(tex) = &mat.diffuse_texture {
                    let tex_path = path.parent().unwrap_or(Path::new(".")).join(tex);
                    scan.texture = Some(load_texture(&tex_path)?);
                } else if let Some(d) = mat.diffuse {
                    scan.base_colour = Vec3::from(d);
                }
            }
        }
    }
    if !all_uvs {
        scan.uvs.clear();
    }
    if scan.texture.is_some() {
        scan.base_colour = Vec3::ONE;
    }
    Ok(scan)
}

fn load_texture(path: &Path) -> anyhow::Result<Texture> {
    let img = image::open(path).map_err(|e| input_error(path, format!("cannot read the scan texture: {e}")))?;
    let rgb = img.to_rgb32f();
    Ok(Texture { width: rgb.width(), height: rgb.height(), rgb: rgb.into_raw() })
}

fn load_gltf(path: &Path) -> anyhow::Result<Scan> {
    let (doc, buffers, images) =
        gltf::import(path).map_err(|e| input_error(path, format!("cannot read the glTF: {e}")))?;
    let mut scan = Scan {
        positions: Vec::new(),
        faces: Vec::new(),
        uvs: Vec::new(),
        v_up: false,
        texture: None,
        base_colour: Vec3::ONE,
    };
    let mut all_uvs = true;
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            let reader = prim.reader(|b| Some(&buffers[b.index()]));
            let Some(pos) = reader.read_positions() else { continue };
            let base = scan.positions.len() as u32;
            let pos: Vec<Vec3> = pos.map(Vec3::from).collect();
            let n = pos.len();
            scan.positions.extend(pos);
            match reader.read_tex_coords(0) {
                Some(tc) => scan.uvs.extend(tc.into_f32()),
                None => {
                    all_uvs = false;
                    scan.uvs.extend(std::iter::repeat_n([0.0, 0.0], n));
                }
            }
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            scan.faces.extend(indices.chunks_exact(3).map(|c| [base + c[0], base + c[1], base + c[2]]));
            let pbr = prim.material().pbr_metallic_roughness();
            if scan.texture.is_none() {
                let f = pbr.base_color_factor();
                scan.base_colour = Vec3::new(f[0], f[1], f[2]);
                if let Some(info) = pbr.base_color_texture() {
                    let data = &images[info.texture().source().index()];
                    scan.texture = Some(texture_from_gltf(data).map_err(|e| input_error(path, e.to_string()))?);
                }
            }
        }
    }
    if !all_uvs {
        scan.uvs.clear();
    }
    Ok(scan)
}

fn texture_from_gltf(data: &gltf::image::Data) -> Result<Texture, ScanError> {
    use gltf::image::Format;
    let channels = match data.format {
        Format::R8G8B8 => 3,
        Format::R8G8B8A8 => 4,
        Format::R8 => 1,
        Format::R8G8 => 2,
        other => return Err(ScanError::UnsupportedTextureFormat(other)),
    };
    let rgb = data
        .pixels
        .chunks_exact(channels)
        .flat_map(|px| {
            let g = |k: usize| px[k.min(channels - 1)] as f32 / 255.0;
            if channels < 3 {
                [g(0), g(0), g(0)]
            } else {
                [g(0), g(1), g(2)]
            }
        })
        .collect();
    Ok(Texture { width: data.width, height: data.height, rgb })
}
