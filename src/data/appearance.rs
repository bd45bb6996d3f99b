//! The procedural subject's appearance: skin, lips, brows, eyes and a hair shell, and the studio lighting.
//!
//! Colours are solid 3D textures evaluated per rasteriser sample at the *canonical* (rest-pose) position of the
//! surface point, so detail (pupils, brow hairs, hair strands, skin mottling) is independent of the mesh
//! resolution and sticks to the skin when the head moves and the face deforms. Hair is a second closed shell with
//! the skin's topology, pushed out along the construction rays by a style-dependent thickness where the hair
//! grows and sunk just below the skin elsewhere (so the z-buffer draws a natural hairline). Long styles add a
//! curtain that falls behind the neck. Lighting is fixed in world space: key, fill, rim and a sky-tinted ambient.

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::head::procedural::{smoothstep, Landmarks};
use crate::head::Region;

pub use crate::data::hair::{HairParams, Hairstyle};

/// Surface materials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Skin, with mottling, blush, brows, lash lines and nostrils painted in.
    Skin,
    /// The lip faces.
    Lips,
    /// The mouth interior: a flat dark red with a weak highlight.
    Mouth,
    /// An eyeball: index into `Landmarks::eye_centres` (0 = left, +x; 1 = right, −x).
    Eye(usize),
    /// The hair shell (and curtain).
    Hair,
    /// The torso's clothing (`capture --torso`).
    Cloth,
}

/// The colours and style of one subject (drawn from the seed).
#[derive(Debug, Clone, PartialEq)]
pub struct Appearance {
    /// The hairstyle and its parameters (drawn, or the override).
    pub hair_style: HairParams,
    /// Base skin albedo, RGB in [0, 1].
    pub skin: Vec3,
    /// Lip albedo, RGB in [0, 1] (derived from the skin tone).
    pub lips: Vec3,
    /// Hair albedo, RGB in [0, 1] (also tints the brows).
    pub hair: Vec3,
    /// Iris albedo, RGB in [0, 1].
    pub iris: Vec3,
    /// Offset of the noise lattice (varies the mottling per seed).
    pub noise_offset: Vec3,
    /// Stubble or beard density on the lower face, 0 (clean-shaven) to 1 (full beard).
    pub beard: f32,
    /// Width of the eyebrows relative to the template's (1 = the template).
    pub brow_scale: f32,
}

/// Skin tones from light to deep (a population interpolates between neighbours).
pub const SKIN_TONES: [[f32; 3]; 6] = [
    [0.93, 0.76, 0.65],
    [0.87, 0.67, 0.54],
    [0.78, 0.57, 0.44],
    [0.64, 0.45, 0.33],
    [0.47, 0.32, 0.23],
    [0.36, 0.24, 0.17],
];
/// Hair colours: black, dark brown, brown, auburn, blond, grey.
pub const HAIR_COLOURS: [[f32; 3]; 6] = [
    [0.09, 0.075, 0.07],
    [0.17, 0.11, 0.07],
    [0.33, 0.21, 0.12],
    [0.45, 0.22, 0.10],
    [0.70, 0.56, 0.34],
    [0.55, 0.53, 0.52],
];
/// Iris colours: brown, blue, green, hazel.
pub const IRIS_COLOURS: [[f32; 3]; 4] =
    [[0.30, 0.18, 0.09], [0.25, 0.42, 0.60], [0.30, 0.42, 0.25], [0.45, 0.33, 0.18]];

impl Appearance {
    /// Draws a capture subject's appearance from `seed`; `hairstyle` overrides the drawn style. The draw covers the
    /// four original styles at their standard parameters, with no beard, so a seed gives the subject it always gave
    /// (the population sampler draws from every style and parameter).
    pub fn from_seed(seed: u64, hairstyle: Option<Hairstyle>) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_a11e);
        let pick = |rng: &mut ChaCha8Rng, n: usize| rng.random_range(0..n);
        let skin = Vec3::from(SKIN_TONES[pick(&mut rng, SKIN_TONES.len())]);
        let hair = Vec3::from(HAIR_COLOURS[pick(&mut rng, HAIR_COLOURS.len())]);
        let iris = Vec3::from(IRIS_COLOURS[pick(&mut rng, IRIS_COLOURS.len())]);
        let style = Hairstyle::CAPTURE[pick(&mut rng, Hairstyle::CAPTURE.len())];
        let lips = skin * Vec3::new(0.84, 0.60, 0.60) + Vec3::new(0.05, 0.0, 0.01);
        let noise_offset = Vec3::new(rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()) * 100.0;
        let hair_style = HairParams::standard(hairstyle.unwrap_or(style));
        Self { hair_style, skin, lips, hair, iris, noise_offset, beard: 0.0, brow_scale: 1.0 }
    }

    /// The albedo of `material` at the canonical (rest-pose) point `p`.
    pub fn albedo(&self, material: Material, p: Vec3, lm: &Landmarks) -> Vec3 {
        match material {
            Material::Skin => self.skin_albedo(p, lm),
            Material::Lips => self.lip_albedo(p, lm),
            Material::Mouth => Vec3::new(0.22, 0.06, 0.06),
            Material::Eye(k) => self.eye_albedo(p - lm.eye_centres[k], lm.eye_radius),
            Material::Hair => self.hair_albedo(p),
            Material::Cloth => self.cloth_albedo(p),
        }
    }

    /// A plain knit in one of a few garment colours, picked by the subject's noise offset (so adding the torso draws
    /// nothing from the seed's stream and leaves every other colour of the subject as it was).
    fn cloth_albedo(&self, p: Vec3) -> Vec3 {
        const GARMENTS: [[f32; 3]; 6] = [
            [0.16, 0.22, 0.38],
            [0.55, 0.56, 0.58],
            [0.12, 0.12, 0.13],
            [0.50, 0.14, 0.13],
            [0.78, 0.74, 0.66],
            [0.20, 0.36, 0.26],
        ];
        let pick = (self.noise_offset.x * 10.0) as usize % GARMENTS.len();
        let q = p + self.noise_offset;
        let knit = 0.08 * (fbm(q * 60.0, 3) - 0.5)
            + 0.03 * (value_noise(Vec3::new(p.x * 700.0, p.y * 250.0, p.z * 700.0)) - 0.5);
        (Vec3::from(GARMENTS[pick]) * (1.0 + knit)).clamp(Vec3::ZERO, Vec3::ONE)
    }

    fn skin_albedo(&self, p: Vec3, lm: &Landmarks) -> Vec3 {
        let q = p + self.noise_offset;
        let mottle = fbm(q * 90.0, 3) - 0.5;
        let fine = value_noise(q * 900.0) - 0.5;
        let mut c = self.skin * (1.0 + 0.10 * mottle + 0.04 * fine);
        let sx = p.x.signum();
        let blush = gauss(p, Vec3::new(0.040 * sx, -0.022, 0.068), 0.014) * 0.7 + gauss(p, lm.nose_tip, 0.010) * 0.5;
        c = c.lerp(c * Vec3::new(1.05, 0.78, 0.76), blush.min(1.0) * 0.45);
        // Lips blend in softly (the lip faces also use the lip material).
        let lip = lip_mask(p, lm);
        c = c.lerp(self.lips, lip);
        if self.beard > 0.0 {
            c = c.lerp(self.hair * 0.6, self.beard * beard_mask(p, lm) * (0.55 + 0.45 * fine.abs() * 2.0));
        }
        // Brows.
        let brow =
            brow_mask(p, lm, self.brow_scale) * (0.65 + 0.35 * value_noise(Vec3::new(p.x * 3000.0, p.y * 600.0, 0.0)));
        c = c.lerp(self.hair * 0.7, brow.clamp(0.0, 1.0));
        // Eyelid crease, lash lines and socket shading.
        for e in &lm.eye_centres {
            let d = (p - *e).length() - lm.eye_radius;
            let above = smoothstep(e.y - 0.002, e.y + 0.003, p.y);
            let lash = (1.0 - smoothstep(0.0008, 0.0028, d)) * (0.35 + 0.65 * above);
            c = c.lerp(Vec3::new(0.05, 0.04, 0.04), lash * 0.85);
            let socket = gauss(p, *e + Vec3::new(0.0, 0.008, 0.0), 0.012) * 0.18;
            c *= 1.0 - socket;
        }
        // Nostrils.
        for sx in [-1.0f32, 1.0] {
            let n = gauss(p, Vec3::new(0.0075 * sx, -0.025, 0.096), 0.0022);
            c = c.lerp(c * 0.35, (n * 0.9).min(0.7));
        }
        c
    }

    fn lip_albedo(&self, p: Vec3, lm: &Landmarks) -> Vec3 {
        let q = p + self.noise_offset;
        let lines = value_noise(Vec3::new(q.x * 1500.0, q.y * 120.0, 0.0)) - 0.5;
        let edge = lip_mask(p, lm);
        self.skin.lerp(self.lips * (1.0 + 0.08 * lines), edge.max(0.55))
    }

    fn eye_albedo(&self, q: Vec3, radius: f32) -> Vec3 {
        let d = q / radius;
        // The iris looks along +z in the eyeball's rest frame.
        let c = d.normalize_or_zero().z;
        let ang = c.clamp(-1.0, 1.0).acos().to_degrees();
        if ang < 13.0 {
            return Vec3::splat(0.03);
        }
        if ang < 32.0 {
            let t = (ang - 13.0) / 19.0;
            let phi = d.y.atan2(d.x);
            let fibres = value_noise(Vec3::new(phi * 18.0, t * 4.0, 0.0));
            let ring = smoothstep(0.75, 1.0, t);
            return (self.iris * (0.75 + 0.5 * fibres) * (1.0 - 0.6 * ring)).max(Vec3::splat(0.02));
        }
        let veins = smoothstep(60.0, 110.0, ang) * 0.15;
        Vec3::new(0.93, 0.90, 0.88).lerp(Vec3::new(0.85, 0.62, 0.58), veins)
    }

    fn hair_albedo(&self, p: Vec3) -> Vec3 {
        let q = p + self.noise_offset;
        let phi = p.x.atan2(p.z + 0.03);
        let strands = value_noise(Vec3::new(phi * 120.0, p.y * 14.0, q.z * 3.0));
        let fine = value_noise(Vec3::new(phi * 420.0, p.y * 40.0, 0.0));
        let clumps = fbm(q * 35.0, 2);
        self.hair * (0.62 + 0.35 * strands + 0.18 * fine + 0.25 * (clumps - 0.5))
    }
}

/// How much `p` lies on the lips (0–1).
fn lip_mask(p: Vec3, lm: &Landmarks) -> f32 {
    let dx = p.x / (lm.mouth_half_width + 0.0015);
    let up = (p.y - (lm.mouth_y + 0.0005)) / 0.0105;
    let down = (lm.mouth_y - p.y) / 0.0115;
    let dy = if p.y > lm.mouth_y { up * (1.0 + 0.35 * (1.0 - dx.abs())) } else { down };
    let r = (dx * dx + dy * dy).sqrt();
    (1.0 - smoothstep(0.82, 1.0, r)) * smoothstep(0.05, 0.07, p.z)
}

/// How much `p` lies in the beard area (0–1): jaw, chin, upper lip and the lower cheeks, clear of the lips.
fn beard_mask(p: Vec3, lm: &Landmarks) -> f32 {
    let below_cheeks = 1.0 - smoothstep(lm.mouth_y + 0.012, lm.mouth_y + 0.03, p.y);
    let above_neck = smoothstep(lm.chin.y - 0.035, lm.chin.y - 0.01, p.y);
    let front = smoothstep(-0.01, 0.03, p.z);
    below_cheeks * above_neck * front * (1.0 - lip_mask(p, lm))
}

/// How much `p` lies on an eyebrow (0–1); `scale` widens or narrows the brow.
fn brow_mask(p: Vec3, lm: &Landmarks, scale: f32) -> f32 {
    let e = lm.eye_centres[0];
    let u = (p.x.abs() - (e.x - 0.020)) / 0.040; // 0 at the inner end, 1 at the tail
    if !(0.0..=1.0).contains(&u) || p.z < 0.055 {
        return 0.0;
    }
    let centre = e.y + 0.0165 + 0.006 * (u * std::f32::consts::PI * 0.85).sin();
    let half = (0.0038 * (1.0 - 0.6 * u) + 0.001) * scale;
    let across = (p.y - centre).abs() / half;
    (1.0 - smoothstep(0.6, 1.0, across)) * smoothstep(0.0, 0.08, u) * (1.0 - smoothstep(0.85, 1.0, u))
}

/// The material of a face of the combined capture mesh.
pub fn material_of(region: Region, hair: bool, eye: Option<usize>) -> Material {
    if hair {
        return Material::Hair;
    }
    if let Some(k) = eye {
        return Material::Eye(k);
    }
    match region {
        Region::Lips => Material::Lips,
        Region::MouthInterior => Material::Mouth,
        _ => Material::Skin,
    }
}

/// Fixed studio lighting of a surface point: albedo, unit normal, unit direction to the eye.
pub fn shade(albedo: Vec3, n: Vec3, to_eye: Vec3, material: Material) -> Vec3 {
    const LIGHTS: [([f32; 3], f32); 3] =
        [([0.45, 0.55, 0.80], 0.78), ([-0.75, 0.15, 0.55], 0.32), ([0.0, 0.45, -1.0], 0.30)];
    let (spec_k, shininess) = match material {
        Material::Skin => (0.10, 24.0),
        Material::Lips => (0.18, 40.0),
        Material::Mouth => (0.02, 8.0),
        Material::Eye(_) => (0.55, 160.0),
        Material::Hair => (0.10, 14.0),
        Material::Cloth => (0.03, 8.0),
    };
    let sky = 0.26 + 0.10 * n.y;
    let mut diffuse = Vec3::splat(sky) * Vec3::new(0.98, 1.0, 1.04);
    let mut spec = 0.0;
    for (dir, intensity) in LIGHTS {
        let l = Vec3::from(dir).normalize();
        let ndl = n.dot(l).max(0.0);
        diffuse += Vec3::new(1.0, 0.97, 0.92) * (ndl * intensity);
        let half = (l + to_eye).normalize_or_zero();
        spec += intensity * n.dot(half).max(0.0).powf(shininess) * (ndl > 0.0) as u8 as f32;
    }
    (albedo * diffuse + Vec3::splat(spec_k * spec)).clamp(Vec3::ZERO, Vec3::ONE)
}

fn gauss(p: Vec3, c: Vec3, sigma: f32) -> f32 {
    (-(p - c).length_squared() / (2.0 * sigma * sigma)).exp()
}

fn hash3(x: i32, y: i32, z: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0x00ff_ffff) as f32 / 16_777_215.0
}

/// Trilinear value noise in \[0,1\].
pub fn value_noise(p: Vec3) -> f32 {
    let f = p.floor();
    let t = p - f;
    let s = t * t * (Vec3::splat(3.0) - 2.0 * t);
    let (x, y, z) = (f.x as i32, f.y as i32, f.z as i32);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let c = |dx, dy, dz| hash3(x + dx, y + dy, z + dz);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), s.x);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), s.x);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), s.x);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// Fractal value noise in \[0,1\].
pub fn fbm(p: Vec3, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut norm, mut q) = (0.0, 0.5, 0.0, p);
    for _ in 0..octaves {
        sum += amp * value_noise(q);
        norm += amp;
        amp *= 0.5;
        q = q * 2.03 + Vec3::splat(17.1);
    }
    sum / norm
}
