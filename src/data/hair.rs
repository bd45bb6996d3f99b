//! Hairstyles of the procedural subject: a style and its continuous parameters, turned into the radial thickness of
//! the hair shell.
//!
//! The hair is a second closed shell with the skin's topology: every skin vertex is pushed out along its
//! construction ray (from the head's ray origin) by a thickness that depends on the style, or sunk just under the
//! skin where no hair grows, so the z-buffer draws the hairline. Curtain styles (bob, long) also push the rays that
//! run behind the neck out to an elliptic cylinder down to the hair's length; bun and ponytail add a round cap or a
//! hanging ridge in direction space. Every style reads the same continuous parameters (length, volume, hairline,
//! part, curl phase), so a population can vary them smoothly; at [`HairParams::standard`] the four original styles
//! give exactly the shells they always gave (captures made before the parameters existed are unchanged).

use glam::Vec3;

use crate::data::appearance::fbm;
use crate::head::procedural::{smoothstep, Landmarks, ProceduralHead};

/// Hairstyles of the procedural subject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum Hairstyle {
    /// Short hair, a few millimetres over the scalp and the back of the head.
    Short,
    /// Very short clipped hair.
    Buzz,
    /// A chin-length bob with volume over the ears and the back.
    Bob,
    /// Long straight hair falling behind the neck.
    Long,
    /// No hair on top; a thin horseshoe fringe over the ears and the nape.
    Bald,
    /// Long on top, clipped almost to the skin on the sides and the back.
    Undercut,
    /// Medium length swept to one side from a visible parting.
    SidePart,
    /// Thick curly volume all round, bumpy at the scale of the curls.
    Curly,
    /// Hair pulled back into a round bun on the back of the head.
    Bun,
    /// Hair pulled back and tied, hanging as a tail behind the neck.
    Ponytail,
}

impl Hairstyle {
    /// The four styles of the original capture (what a seed draws when no style is given).
    pub const CAPTURE: [Hairstyle; 4] = [Hairstyle::Short, Hairstyle::Buzz, Hairstyle::Bob, Hairstyle::Long];

    /// Every style.
    pub const ALL: [Hairstyle; 10] = [
        Hairstyle::Short,
        Hairstyle::Buzz,
        Hairstyle::Bob,
        Hairstyle::Long,
        Hairstyle::Bald,
        Hairstyle::Undercut,
        Hairstyle::SidePart,
        Hairstyle::Curly,
        Hairstyle::Bun,
        Hairstyle::Ponytail,
    ];

    /// Lower-case name (as on the command line and in configs).
    pub fn name(self) -> &'static str {
        match self {
            Hairstyle::Short => "short",
            Hairstyle::Buzz => "buzz",
            Hairstyle::Bob => "bob",
            Hairstyle::Long => "long",
            Hairstyle::Bald => "bald",
            Hairstyle::Undercut => "undercut",
            Hairstyle::SidePart => "side_part",
            Hairstyle::Curly => "curly",
            Hairstyle::Bun => "bun",
            Hairstyle::Ponytail => "ponytail",
        }
    }

    /// Parses a style name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name().eq_ignore_ascii_case(name))
    }
}

/// A hairstyle with its continuous parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HairParams {
    /// The style.
    pub style: Hairstyle,
    /// Length in \[0, 1\]: where a curtain ends (bob, long), how low a bun sits, how long a ponytail hangs.
    pub length: f32,
    /// Thickness multiplier (1 = the style's own).
    pub volume: f32,
    /// Recession of the front hairline in metres (positive = higher forehead).
    pub hairline: f32,
    /// Side of the parting and of the swept volume, in \[−1, 1\] (side part only).
    pub part: f32,
    /// Phase of the curl pattern (curly only).
    pub curl_phase: f32,
}

impl HairParams {
    /// The style at its own parameters (length ½, volume 1, no recession, parting on the left).
    pub fn standard(style: Hairstyle) -> Self {
        Self { style, length: 0.5, volume: 1.0, hairline: 0.0, part: 1.0, curl_phase: 0.0 }
    }
}

/// The hairline heights and thicknesses of a style: nape line, line over the ears, thickness on top and at the sides.
fn base_lines(style: Hairstyle) -> (f32, f32, f32, f32) {
    match style {
        Hairstyle::Buzz => (-0.050, 0.032, 0.0025, 0.002),
        Hairstyle::Short | Hairstyle::Bald => (-0.060, 0.030, 0.010, 0.006),
        Hairstyle::Bob => (-0.085, -0.060, 0.016, 0.016),
        Hairstyle::Long => (-0.090, -0.070, 0.015, 0.014),
        Hairstyle::Undercut => (-0.060, 0.030, 0.022, 0.0015),
        Hairstyle::SidePart => (-0.065, 0.020, 0.014, 0.009),
        Hairstyle::Curly => (-0.075, -0.020, 0.030, 0.026),
        Hairstyle::Bun | Hairstyle::Ponytail => (-0.065, 0.025, 0.007, 0.005),
    }
}

/// Where hair grows on the skin (0–1) for the given lines, keeping the face clear.
fn coverage(p: Vec3, nape: f32, over_ears: f32, hairline: f32) -> f32 {
    let ax = p.x.abs();
    let front_line = 0.072 - 0.026 * smoothstep(0.025, 0.062, ax) + hairline;
    let side_line = if ax > 0.055 { over_ears } else { front_line };
    let front_w = smoothstep(-0.015, 0.035, p.z);
    let line_front = front_line.min(side_line);
    let side_w = smoothstep(0.045, 0.065, ax) * (1.0 - smoothstep(0.02, 0.05, p.z));
    let mut line = nape + (line_front - nape) * front_w;
    line = line + (side_line.max(nape) - line) * side_w * (1.0 - front_w * 0.3);
    let face = smoothstep(0.030, 0.050, p.z) * (1.0 - smoothstep(0.058 + hairline, 0.074 + hairline, p.y));
    smoothstep(-0.004, 0.004, p.y - line) * (1.0 - face)
}

/// The style's thickness over covered skin (metres).
fn thickness(hair: &HairParams, p: Vec3, d: Vec3, top: f32, sides: f32) -> f32 {
    let base = sides + (top - sides) * smoothstep(0.0, 0.09, p.y);
    let t = match hair.style {
        Hairstyle::Undercut => sides + (top - sides) * smoothstep(0.045, 0.065, p.y),
        Hairstyle::SidePart => {
            let part_x = 0.028 * hair.part;
            let swept = 1.0 + 0.35 * hair.part.signum() * (-p.x / 0.07).clamp(-1.0, 1.0);
            let on_top = smoothstep(0.05, 0.07, p.y) * smoothstep(-0.04, 0.0, p.z);
            let groove = 1.0 - 0.75 * on_top * (-((p.x - part_x) / 0.004).powi(2)).exp();
            base * swept * groove
        }
        Hairstyle::Curly => {
            let curls = fbm(d * 14.0 + Vec3::splat(hair.curl_phase), 3);
            base * (0.7 + 0.6 * curls)
        }
        _ => base,
    };
    t * hair.volume
}

/// Extra thickness of a round bun or a ponytail's tie and tail, in direction space.
fn gathered_hair(hair: &HairParams, d: Vec3) -> f32 {
    let cap = |centre: Vec3, radius: f32, height: f32| {
        let ang = d.angle_between(centre.normalize());
        if ang < radius {
            height * (1.0 - (ang / radius).powi(2)).sqrt()
        } else {
            0.0
        }
    };
    match hair.style {
        Hairstyle::Bun => {
            let elevation = 0.75 - 0.7 * hair.length;
            let centre = Vec3::new(0.0, elevation.sin(), -elevation.cos());
            cap(centre, 0.40, 0.050 * hair.volume)
        }
        Hairstyle::Ponytail => {
            let tie = cap(Vec3::new(0.0, 0.15, -1.0), 0.22, 0.018 * hair.volume);
            // The tail: directions behind and below the tie, narrow across, thicker as it hangs away from the neck.
            let across = (d.x / 0.16).abs();
            let below = -d.y.atan2(-d.z) + 0.15;
            let reach = 0.5 + 0.9 * hair.length;
            let tail = if d.z < 0.0 && across < 1.0 && (0.0..reach).contains(&below) {
                let profile = (1.0 - across * across).sqrt() * (1.0 - smoothstep(reach - 0.15, reach, below));
                profile * (0.020 + 0.035 * below / reach) * hair.volume
            } else {
                0.0
            };
            tie.max(tail)
        }
        _ => 0.0,
    }
}

/// The curtain of a bob or long style: the distance along the ray to an elliptic cylinder behind the neck, weighted
/// by how far behind and how high the ray runs; `None` for other styles or rays the curtain does not cover.
fn curtain(hair: &HairParams, d: Vec3, r: f32, lm: &Landmarks) -> Option<(f32, f32)> {
    let (rx, rz, end) = match hair.style {
        Hairstyle::Long => (0.088, 0.104, -0.19 + (0.5 - hair.length) * 0.12),
        Hairstyle::Bob => (0.087, 0.100, -0.082 + (0.5 - hair.length) * 0.05),
        _ => return None,
    };
    let grow = 1.0 + 0.1 * (hair.volume - 1.0);
    let (rx, rz) = (rx * grow, rz * grow);
    let horiz = ((d.x / rx).powi(2) + (d.z / rz).powi(2)).sqrt();
    if horiz <= 1e-4 || d.y >= 0.2 {
        return None;
    }
    let t = 1.0 / horiz;
    let y = lm.ray_origin.y + d.y * t;
    let behind = 1.0 - smoothstep(-0.005, 0.03, lm.ray_origin.z + d.z * t);
    let length = smoothstep(end - 0.002, end + 0.012, y);
    let weight = behind * length;
    (weight > 0.0).then_some((weight, t - r))
}

/// Radial hair thickness (metres, negative = sunk under the skin) at skin point `p` with ray direction `d` and ray
/// length `r`.
pub fn hair_offset(hair: &HairParams, p: Vec3, d: Vec3, r: f32, lm: &Landmarks) -> f32 {
    let (nape, over_ears, top, sides) = base_lines(hair.style);
    let mut c = coverage(p, nape, over_ears, hair.hairline);
    if hair.style == Hairstyle::Bald {
        c *= 1.0 - smoothstep(0.030, 0.045, p.y);
    }
    let mut h = c * thickness(hair, p, d, top, sides) - (1.0 - c) * 0.004;
    let gathered = gathered_hair(hair, d);
    if gathered > 0.0 {
        h = h.max(gathered);
    }
    if let Some((weight, reach)) = curtain(hair, d, r, lm) {
        h = h.max(weight * reach - (1.0 - weight) * 0.004);
    }
    h
}

/// Rest-pose hair-shell vertex positions, one per skin vertex.
pub fn hair_shell(head: &ProceduralHead, hair: &HairParams) -> Vec<Vec3> {
    let lm = &head.landmarks;
    (0..head.num_skin_vertices)
        .map(|i| {
            let p = Vec3::from(head.arrays.v_template[i]);
            let d = head.directions[i];
            let r = (p - lm.ray_origin).length();
            lm.ray_origin + d * (r + hair_offset(hair, p, d, r, lm))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::head::procedural::generated;

    fn shell_extent(hair: &HairParams) -> (f32, f32, f32) {
        let head = generated();
        let shell = hair_shell(head, hair);
        let origin = head.landmarks.ray_origin;
        let mut grown = 0.0f32;
        let mut lowest_back = 0.0f32;
        let mut count = 0usize;
        for (i, q) in shell.iter().enumerate() {
            let p = Vec3::from(head.arrays.v_template[i]);
            let extra = (*q - origin).length() - (p - origin).length();
            grown = grown.max(extra);
            if extra > 0.0 {
                count += 1;
                if q.z < -0.03 {
                    lowest_back = lowest_back.min(q.y);
                }
            }
        }
        (grown, lowest_back, count as f32 / shell.len() as f32)
    }

    #[test]
    fn every_style_makes_a_distinct_shell() {
        let extents: Vec<_> = Hairstyle::ALL.iter().map(|&s| shell_extent(&HairParams::standard(s))).collect();
        for (i, a) in extents.iter().enumerate() {
            for (j, b) in extents.iter().enumerate().skip(i + 1) {
                assert!(a != b, "{:?} and {:?} give the same shell", Hairstyle::ALL[i], Hairstyle::ALL[j]);
            }
        }
        let of = |s| extents[Hairstyle::ALL.iter().position(|&x| x == s).unwrap()];
        // Bald grows on far less skin than short hair; a bun and curls stand out further than short hair.
        assert!(of(Hairstyle::Bald).2 < 0.5 * of(Hairstyle::Short).2);
        assert!(of(Hairstyle::Bun).0 > of(Hairstyle::Short).0 + 0.03);
        assert!(of(Hairstyle::Curly).0 > of(Hairstyle::Short).0);
        // Long hair and a ponytail reach further down the back than short hair.
        assert!(of(Hairstyle::Long).1 < of(Hairstyle::Short).1 - 0.05);
        assert!(of(Hairstyle::Ponytail).1 < of(Hairstyle::Short).1 - 0.02);
    }

    #[test]
    fn length_and_volume_are_continuous_controls() {
        let long = |length: f32| shell_extent(&HairParams { length, ..HairParams::standard(Hairstyle::Long) }).1;
        assert!(long(0.9) < long(0.5) && long(0.5) < long(0.1), "{} {} {}", long(0.9), long(0.5), long(0.1));
        let curly = |volume: f32| shell_extent(&HairParams { volume, ..HairParams::standard(Hairstyle::Curly) }).0;
        assert!(curly(1.4) > curly(1.0) && curly(1.0) > curly(0.7));
        let receding =
            |hairline: f32| shell_extent(&HairParams { hairline, ..HairParams::standard(Hairstyle::Short) }).2;
        assert!(receding(0.02) < receding(0.0));
    }
}
