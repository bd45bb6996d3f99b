//! The signed distance field of the head and the projection of the skin onto it.
//!
//! The field is a smooth union of ellipsoids and capsules (cranium, mid-face, jaw, chin, cheekbones, brow ridge,
//! nose, lips, eyelids, ears, neck) minus two eye sockets; every cube-sphere direction is pushed out from the ray
//! origin to the field's outermost zero crossing.

use glam::Vec3;

use super::shaping::smoothstep;
use super::{EYE_CENTRE, EYE_RADIUS, NECK_BOTTOM, RAY_ORIGIN};

/// Polynomial smooth minimum (k = blend width).
fn smin(a: f32, b: f32, k: f32) -> f32 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

/// Smooth maximum.
fn smax(a: f32, b: f32, k: f32) -> f32 {
    -smin(-a, -b, k)
}

/// Approximate signed distance to an axis-aligned ellipsoid.
fn sd_ellipsoid(p: Vec3, c: Vec3, r: Vec3) -> f32 {
    let q = (p - c) / r;
    let k0 = q.length();
    let k1 = (q / r).length();
    if k1 < 1e-12 {
        -r.min_element()
    } else {
        k0 * (k0 - 1.0) / k1
    }
}

/// Signed distance to a capsule with radii tapering from `ra` at `a` to `rb` at `b`.
fn sd_capsule(p: Vec3, a: Vec3, b: Vec3, ra: f32, rb: f32) -> f32 {
    let pa = p - a;
    let ba = b - a;
    let h = (pa.dot(ba) / ba.dot(ba)).clamp(0.0, 1.0);
    (pa - ba * h).length() - (ra + (rb - ra) * h)
}

/// Signed distance to a vertical capped cylinder with rounded edges.
fn sd_neck(p: Vec3) -> f32 {
    let radius = 0.052 + 0.006 * smoothstep(-0.12, -0.19, p.y);
    let axis_z = -0.022;
    let d_radial = Vec3::new(p.x, 0.0, (p.z - axis_z) * 1.08).length() - radius;
    let d_vertical = (p.y - (NECK_BOTTOM + (-0.03)) * 0.5).abs() - (-0.03 - NECK_BOTTOM) * 0.5;
    let round = 0.008;
    let (a, b) = (d_radial + round, d_vertical + round);
    a.max(b).min(0.0) + Vec3::new(a.max(0.0), b.max(0.0), 0.0).length() - round
}

/// Upper and lower eyelids: caps of spheres slightly larger than the eyeball, above and below an almond-shaped
/// opening (`m` is the mirrored point, |x|).
fn eyelids(m: Vec3) -> (f32, f32) {
    let e = EYE_CENTRE;
    let u = ((m.x - e.x) / 0.0135).clamp(-1.0, 1.0);
    let upper_edge = e.y + 0.0050 - 0.0058 * u * u;
    let lower_edge = e.y - 0.0056 + 0.0040 * u * u;
    let r = (m - e).length();
    let upper = smax(r - (EYE_RADIUS + 0.0016), upper_edge - m.y, 0.0012);
    let lower = smax(r - (EYE_RADIUS + 0.0012), m.y - lower_edge, 0.0012);
    (upper, lower)
}

/// The head's signed distance field (negative inside).
pub(super) struct HeadField {
    mouth_y: f32,
}

impl HeadField {
    pub(super) fn new(mouth_y: f32) -> Self {
        Self { mouth_y }
    }

    fn sdf(&self, p: Vec3) -> f32 {
        let m = Vec3::new(p.x.abs(), p.y, p.z); // mirror-symmetric features use |x|
        let cranium = sd_ellipsoid(p, Vec3::new(0.0, 0.030, -0.012), Vec3::new(0.074, 0.091, 0.099));
        let midface = sd_ellipsoid(p, Vec3::new(0.0, -0.010, 0.028), Vec3::new(0.059, 0.056, 0.060));
        let jaw = sd_ellipsoid(p, Vec3::new(0.0, -0.056, 0.020), Vec3::new(0.050, 0.042, 0.058));
        let chin = sd_ellipsoid(p, Vec3::new(0.0, -0.086, 0.060), Vec3::new(0.020, 0.016, 0.017));
        let cheekbone = sd_ellipsoid(m, Vec3::new(0.045, 0.006, 0.052), Vec3::new(0.019, 0.012, 0.017));
        let brow = sd_capsule(m, Vec3::new(0.0, 0.040, 0.080), Vec3::new(0.040, 0.042, 0.070), 0.011, 0.008);
        let nose_bridge = sd_capsule(p, Vec3::new(0.0, 0.030, 0.084), Vec3::new(0.0, -0.010, 0.105), 0.0065, 0.0085);
        let nose_tip = sd_ellipsoid(p, Vec3::new(0.0, -0.013, 0.104), Vec3::new(0.0105, 0.0095, 0.0105));
        let nose_ala = sd_ellipsoid(m, Vec3::new(0.0115, -0.020, 0.094), Vec3::new(0.0085, 0.0065, 0.008));
        let upper_lip =
            sd_ellipsoid(p, Vec3::new(0.0, self.mouth_y + 0.0052, 0.0775), Vec3::new(0.024, 0.0068, 0.0095));
        let lower_lip =
            sd_ellipsoid(p, Vec3::new(0.0, self.mouth_y - 0.0062, 0.0755), Vec3::new(0.0215, 0.0078, 0.0095));
        let philtrum =
            sd_capsule(p, Vec3::new(0.0, -0.024, 0.088), Vec3::new(0.0, self.mouth_y + 0.006, 0.0845), 0.006, 0.007);
        let ear = sd_ellipsoid(m, Vec3::new(0.074, 0.004, -0.012), Vec3::new(0.012, 0.030, 0.019));
        let (upper_lid, lower_lid) = eyelids(m);
        let socket = (m - EYE_CENTRE).length() - (EYE_RADIUS + 0.0012);

        let mut d = smin(cranium, midface, 0.03);
        d = smin(d, jaw, 0.03);
        d = smin(d, chin, 0.015);
        d = smin(d, cheekbone, 0.02);
        d = smin(d, brow, 0.014);
        d = smax(d, -socket, 0.003);
        d = smin(d, upper_lid, 0.004);
        d = smin(d, lower_lid, 0.004);
        d = smin(d, nose_bridge, 0.012);
        d = smin(d, nose_tip, 0.008);
        d = smin(d, nose_ala, 0.006);
        d = smin(d, philtrum, 0.008);
        d = smin(d, upper_lip, 0.006);
        d = smin(d, lower_lip, 0.006);
        d = smin(d, ear, 0.008);
        smin(d, sd_neck(p), 0.035)
    }
}

/// The outermost zero crossing of the field along the ray from [`RAY_ORIGIN`] in direction `d`.
pub(super) fn project_ray(field: &HeadField, d: Vec3) -> Vec3 {
    let step = 0.0015;
    let mut t_out = 0.34;
    let mut t = t_out;
    while t > 0.0 {
        if field.sdf(RAY_ORIGIN + d * t) < 0.0 {
            break;
        }
        t_out = t;
        t -= step;
    }
    let (mut lo, mut hi) = (t.max(0.0), t_out);
    for _ in 0..22 {
        let mid = 0.5 * (lo + hi);
        if field.sdf(RAY_ORIGIN + d * mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    RAY_ORIGIN + d * (0.5 * (lo + hi))
}
