//! One subject of the population, drawn from its seed: identity, expression and appearance.
//!
//! Colour and style are what a prior can partly predict from the front (skin tone, hair colour, whether there is
//! hair), length and gathered hair (a bun, a ponytail, a long curtain) are what it cannot: both are drawn
//! independently, so the population holds fronts that look alike with backs that differ.

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::appearance::{Appearance, HAIR_COLOURS, IRIS_COLOURS, SKIN_TONES};
use crate::data::hair::{HairParams, Hairstyle};
use crate::head::FlameParams;
use crate::prior::weights::gaussian;

/// Hair colour families (indices into [`HAIR_COLOURS`]): black, brown (dark or mid), auburn, blond, grey.
const HAIR_FAMILIES: [&[usize]; 5] = [&[0], &[1, 2], &[3], &[4], &[5]];

/// A drawn subject.
#[derive(Debug, Clone, PartialEq)]
pub struct PopulationSubject {
    /// Its seed.
    pub seed: u64,
    /// Colours, hairstyle, beard, brows.
    pub appearance: Appearance,
    /// Head-model parameters at rest pose (identity and expression; no rotation or translation).
    pub params: FlameParams,
}

impl PopulationSubject {
    /// Draws the subject of `seed` for a head model with `n_shape` and `n_expr` components.
    pub fn sample(seed: u64, n_shape: usize, n_expr: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 0x9090_5eed);
        let params = sample_params(&mut rng, n_shape, n_expr);
        let appearance = sample_appearance(&mut rng);
        Self { seed, appearance, params }
    }
}

fn sample_params(rng: &mut ChaCha8Rng, n_shape: usize, n_expr: usize) -> FlameParams {
    let mut p = FlameParams::zeros(n_shape, n_expr);
    for s in &mut p.shape {
        *s = (0.7 * gaussian(rng)).clamp(-1.8, 1.8);
    }
    for e in &mut p.expr {
        *e = if rng.random::<f32>() < 0.5 { 0.0 } else { rng.random_range(0.0..0.35) };
    }
    p.jaw_pose[0] = rng.random_range(0.0..0.05);
    p
}

fn sample_appearance(rng: &mut ChaCha8Rng) -> Appearance {
    let skin = interpolate(&SKIN_TONES, rng.random_range(0.0..(SKIN_TONES.len() - 1) as f32));
    let family = HAIR_FAMILIES[rng.random_range(0..HAIR_FAMILIES.len())];
    let hair = Vec3::from(HAIR_COLOURS[family[rng.random_range(0..family.len())]]) * rng.random_range(0.85..1.15);
    let iris = Vec3::from(IRIS_COLOURS[rng.random_range(0..IRIS_COLOURS.len())]) * rng.random_range(0.85..1.15);
    let hair_style = sample_hair(rng);
    let beard = match rng.random::<f32>() {
        u if u < 0.6 => 0.0,
        u if u < 0.85 => rng.random_range(0.2..0.45),
        _ => rng.random_range(0.6..1.0),
    };
    let lips = skin * Vec3::new(0.84, 0.60, 0.60) + Vec3::new(0.05, 0.0, 0.01);
    let noise_offset = Vec3::new(rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()) * 100.0;
    let brow_scale = rng.random_range(0.75..1.3);
    Appearance {
        hair_style,
        skin,
        lips,
        hair: hair.min(Vec3::ONE),
        iris: iris.min(Vec3::ONE),
        noise_offset,
        beard,
        brow_scale,
    }
}

fn sample_hair(rng: &mut ChaCha8Rng) -> HairParams {
    let style = Hairstyle::ALL[rng.random_range(0..Hairstyle::ALL.len())];
    let hairline = if rng.random::<f32>() < 0.7 { 0.0 } else { rng.random_range(0.0..0.025) };
    let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
    HairParams {
        style,
        length: rng.random_range(0.0..1.0),
        volume: rng.random_range(0.75..1.35),
        hairline,
        part: side * rng.random_range(0.4..1.0),
        curl_phase: rng.random_range(0.0..100.0),
    }
}

/// Piecewise-linear interpolation in a colour table at fractional index `t`.
fn interpolate(table: &[[f32; 3]], t: f32) -> Vec3 {
    let i = (t.floor() as usize).min(table.len() - 2);
    Vec3::from(table[i]).lerp(Vec3::from(table[i + 1]), t - i as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_draw_varied_subjects_deterministically() {
        let subjects: Vec<_> = (0..200).map(|s| PopulationSubject::sample(s, 8, 8)).collect();
        assert_eq!(subjects[7], PopulationSubject::sample(7, 8, 8));
        let styles: std::collections::HashSet<_> = subjects.iter().map(|s| s.appearance.hair_style.style).collect();
        assert_eq!(styles.len(), Hairstyle::ALL.len(), "every style is drawn");
        let bearded = subjects.iter().filter(|s| s.appearance.beard > 0.0).count();
        assert!((40..120).contains(&bearded), "{bearded} of 200 have stubble or a beard");
        let lum = |s: &PopulationSubject| s.appearance.skin.dot(Vec3::ONE) / 3.0;
        let (lo, hi) = subjects.iter().fold((f32::MAX, 0.0f32), |(lo, hi), s| (lo.min(lum(s)), hi.max(lum(s))));
        assert!(lo < 0.35 && hi > 0.7, "skin tones span the range: {lo}..{hi}");
        assert!(subjects.iter().all(|s| s.params.shape.iter().all(|x| x.abs() <= 1.8)));
    }
}
