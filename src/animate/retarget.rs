//! Applying a motion to a subject: self- or cross-reenactment, the re-anchoring of the rigid head pose, and
//! resampling a motion to another number of frames.
//!
//! **Self-reenactment** (the source is the subject itself) uses every parameter as it is. **Cross-reenactment**
//! takes the source's expression, jaw, eyes and neck as they are — they are rotations of child joints relative to
//! their parents and expression coefficients, meaningful on any identity — and the driven avatar keeps its own shape
//! and static offsets. The rigid pose (FLAME's global rotation R about the root joint J, then the translation T:
//! x ↦ R(x − J) + J + T) is **re-anchored**: the source's motion relative to its first frame, expressed in the
//! source head's own frame at that first frame,
//!
//!   ΔR_t = R_s,0ᵀ · R_s,t,   Δt_t = R_s,0ᵀ · (T_s,t − T_s,0),
//!
//! is composed with the subject's first-frame pose (its timestep 0, R_0 and T_0):
//!
//!   R_t = R_0 · ΔR_t,   T_t = T_0 + R_0 · Δt_t.
//!
//! So frame 0 shows the subject exactly as at its own timestep 0, and every later frame moves the head as the
//! source moved relative to its start — nods stay nods and a step to the source's left stays a step to the
//! subject's left, whatever world frame either capture was tracked in (a rotation W of the source's world cancels
//! in ΔR and Δt). The derivation composes rigid maps about each subject's own root joint; it neglects the small
//! shift of the root joint with the expression.
//!
//! **Resampling** maps output frame i to the source time u = i·(T − 1)/(N − 1) and interpolates between the two
//! neighbouring frames: linearly for expression and translation, by quaternion slerp for every rotation. When N
//! equals the source length the frames pass through unchanged.

use glam::{Quat, Vec3};

use super::frame::MotionFrame;

/// How to apply a motion to a subject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Reenactment {
    /// Self when the source's identity coefficients equal the avatar's, cross otherwise.
    Auto,
    /// The subject's own motion: every parameter as it is.
    #[value(name = "self")]
    #[serde(rename = "self")]
    Own,
    /// Another subject's motion: re-anchored rigid pose (see the module doc).
    Cross,
}

impl Reenactment {
    /// Resolves `Auto` by comparing the source's identity (if known) with the avatar's.
    pub fn resolve(self, source_shape: Option<&[f32]>, avatar_shape: &[f32]) -> Self {
        match self {
            Reenactment::Auto if same_identity(source_shape, avatar_shape) => Reenactment::Own,
            Reenactment::Auto => Reenactment::Cross,
            other => other,
        }
    }

    /// "self" or "cross" (auto before resolving).
    pub fn name(self) -> &'static str {
        match self {
            Reenactment::Auto => "auto",
            Reenactment::Own => "self",
            Reenactment::Cross => "cross",
        }
    }
}

/// Whether a source identity matches the avatar's (same length, values within 1e-6).
fn same_identity(source: Option<&[f32]>, avatar: &[f32]) -> bool {
    source.is_some_and(|s| s.len() == avatar.len() && s.iter().zip(avatar).all(|(a, b)| (a - b).abs() <= 1e-6))
}

/// The frames of `source` as they drive a subject whose first-frame pose is `anchor`, per `mode` (resolved).
pub fn retarget(source: &[MotionFrame], anchor: &MotionFrame, mode: Reenactment) -> Vec<MotionFrame> {
    match mode {
        Reenactment::Cross => reanchor(source, anchor),
        Reenactment::Own | Reenactment::Auto => source.to_vec(),
    }
}

/// Cross-reenactment: the source's rigid motion relative to its first frame, composed with `anchor`'s pose.
pub fn reanchor(source: &[MotionFrame], anchor: &MotionFrame) -> Vec<MotionFrame> {
    let Some(first) = source.first() else { return Vec::new() };
    let source_start = Quat::from_scaled_axis(Vec3::from(first.rotation)).inverse();
    let start_translation = Vec3::from(first.translation);
    let anchor_rotation = Quat::from_scaled_axis(Vec3::from(anchor.rotation));
    let anchor_translation = Vec3::from(anchor.translation);
    source
        .iter()
        .map(|f| {
            let delta_r = source_start * Quat::from_scaled_axis(Vec3::from(f.rotation));
            let delta_t = source_start * (Vec3::from(f.translation) - start_translation);
            MotionFrame {
                rotation: (anchor_rotation * delta_r).normalize().to_scaled_axis().to_array(),
                translation: (anchor_translation + anchor_rotation * delta_t).to_array(),
                ..f.clone()
            }
        })
        .collect()
}

/// `frames` resampled to `n` frames over the same time span (see the module doc).
pub fn resample(frames: &[MotionFrame], n: usize) -> Vec<MotionFrame> {
    if frames.len() == n || frames.is_empty() {
        return frames.to_vec();
    }
    let last = frames.len() - 1;
    (0..n)
        .map(|i| {
            let u = if n > 1 { i as f64 * last as f64 / (n - 1) as f64 } else { 0.0 };
            let k = (u.floor() as usize).min(last);
            let w = (u - k as f64) as f32;
            if w <= 0.0 || k == last {
                frames[k].clone()
            } else {
                interpolate(&frames[k], &frames[k + 1], w)
            }
        })
        .collect()
}

/// The frame a fraction `w` of the way from `a` to `b`.
fn interpolate(a: &MotionFrame, b: &MotionFrame, w: f32) -> MotionFrame {
    let lerp = |x: &[f32], y: &[f32]| -> Vec<f32> { x.iter().zip(y).map(|(p, q)| p + (q - p) * w).collect() };
    let slerp = |x: &[f32], y: &[f32]| -> [f32; 3] {
        let (p, q) = (Quat::from_scaled_axis(Vec3::from_slice(x)), Quat::from_scaled_axis(Vec3::from_slice(y)));
        p.slerp(q, w).normalize().to_scaled_axis().to_array()
    };
    let (left, right) = (slerp(&a.eyes_pose[..3], &b.eyes_pose[..3]), slerp(&a.eyes_pose[3..], &b.eyes_pose[3..]));
    MotionFrame {
        expr: lerp(&a.expr, &b.expr),
        rotation: slerp(&a.rotation, &b.rotation),
        neck_pose: slerp(&a.neck_pose, &b.neck_pose),
        jaw_pose: slerp(&a.jaw_pose, &b.jaw_pose),
        eyes_pose: [left[0], left[1], left[2], right[0], right[1], right[2]],
        translation: lerp(&a.translation, &b.translation).try_into().expect("three values"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(rotation: [f32; 3], translation: [f32; 3], expr: f32) -> MotionFrame {
        MotionFrame {
            expr: vec![expr, -expr],
            rotation,
            neck_pose: [0.1, 0.0, 0.0],
            jaw_pose: [expr, 0.0, 0.0],
            eyes_pose: [0.0; 6],
            translation,
        }
    }

    /// Posed point of FLAME's rigid part: R(x − J) + J + T.
    fn rigid(f: &MotionFrame, joint: Vec3, x: Vec3) -> Vec3 {
        Quat::from_scaled_axis(Vec3::from(f.rotation)) * (x - joint) + joint + Vec3::from(f.translation)
    }

    /// The re-anchored sequence starts at the anchor's pose, and each frame moves the subject's head relative to
    /// its start as the source's head moved relative to its own start (compared in each head's first-frame frame).
    #[test]
    fn reanchored_motion_starts_at_the_anchor_and_repeats_the_relative_motion() {
        let source = [
            frame([0.3, -0.5, 0.1], [0.4, 0.2, -0.1], 0.0),
            frame([0.1, 0.2, 0.0], [0.45, 0.1, 0.0], 0.5),
            frame([-0.4, 0.9, 0.3], [0.3, 0.25, -0.2], 1.0),
        ];
        let anchor = frame([0.0, 0.6, -0.2], [-0.02, 0.01, 0.03], 9.0);
        let out = reanchor(&source, &anchor);
        assert!((Vec3::from(out[0].rotation) - Vec3::from(anchor.rotation)).length() < 1e-6);
        assert!((Vec3::from(out[0].translation) - Vec3::from(anchor.translation)).length() < 1e-6);
        let (js, jt) = (Vec3::new(0.0, -0.05, 0.01), Vec3::new(0.01, -0.04, 0.0));
        for (s, o) in source.iter().zip(&out) {
            assert_eq!(o.expr, s.expr);
            assert_eq!(o.jaw_pose, s.jaw_pose);
            for x in [Vec3::new(0.1, 0.2, 0.3), Vec3::new(-0.1, 0.0, 0.05)] {
                // Relative motion in each head's first-frame coordinates: M_0⁻¹ ∘ M_t.
                let src_rel = {
                    let y = rigid(s, js, x + js);
                    let r0 = Quat::from_scaled_axis(Vec3::from(source[0].rotation));
                    r0.inverse() * (y - js - Vec3::from(source[0].translation))
                };
                let tgt_rel = {
                    let y = rigid(o, jt, x + jt);
                    let r0 = Quat::from_scaled_axis(Vec3::from(anchor.rotation));
                    r0.inverse() * (y - jt - Vec3::from(anchor.translation))
                };
                assert!((src_rel - tgt_rel).length() < 1e-5, "{src_rel} vs {tgt_rel}");
            }
        }
    }

    #[test]
    fn resampling_keeps_the_ends_and_interpolates_between() {
        let frames = [frame([0.0, 0.0, 0.0], [0.0; 3], 0.0), frame([0.0, 1.0, 0.0], [1.0, 0.0, 0.0], 1.0)];
        let out = resample(&frames, 5);
        assert_eq!(out.len(), 5);
        assert_eq!(out[0], frames[0]);
        assert_eq!(out[4], frames[1]);
        assert!((out[2].rotation[1] - 0.5).abs() < 1e-5 && (out[2].translation[0] - 0.5).abs() < 1e-6);
        assert!((out[1].expr[0] - 0.25).abs() < 1e-6);
        assert_eq!(resample(&frames, 2), frames.to_vec());
    }
}
