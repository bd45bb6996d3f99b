//! Frames of the AvatarBack stages: where the avatar's head is at a timestep, and the cameras of generator labels
//! in the capture's world.
//!
//! The generator frame is attached to the head, not to the world: the fixed similarity of the config maps the
//! head model's canonical coordinates into it, and the head's rigid pose at a timestep (FLAME's root rotation, then
//! the neck rotation, about their rest joints, then the translation) maps canonical coordinates into the world. So
//! a generator camera placed around the head follows the head wherever it turned, and a real camera of the capture
//! is expressed in the generator frame by undoing that pose.

use burn::prelude::*;
use glam::{Mat3, Mat4, Vec3};

use crate::avatar::model::head_group;
use crate::avatar::Avatar;
use crate::data::population::GeneratorFrame;
use crate::splat::Camera;

fn row3(t: &Tensor<2>, timestep: usize) -> Vec3 {
    let v = t.clone().slice(s![timestep..timestep + 1, 0..3]).try_into_vec_as::<f32>().expect("f32 row");
    Vec3::new(v[0], v[1], v[2])
}

fn axis_angle(r: Vec3) -> Mat3 {
    let angle = r.length();
    if angle < 1e-12 {
        Mat3::IDENTITY
    } else {
        Mat3::from_axis_angle(r / angle, angle)
    }
}

/// Canonical head-model coordinates → world at `timestep`: x ↦ R₀R₁(x − j₁) + R₀(j₁ − j₀) + j₀ + T, with R₀, R₁ the
/// root and neck rotations and j₀, j₁ their rest joints.
pub fn head_pose(avatar: &Avatar, timestep: usize) -> Mat4 {
    let head = avatar.head_values();
    let mut rest = avatar.head_params_at(&head, timestep);
    for p in [&mut rest.rotation, &mut rest.neck_pose, &mut rest.jaw_pose, &mut rest.translation] {
        *p = p.zeros_like();
    }
    rest.eyes_pose = rest.eyes_pose.zeros_like();
    let joints = avatar.head.forward_full(&rest).joints.try_into_vec_as::<f32>().expect("f32 joints");
    let (j0, j1) = (Vec3::new(joints[0], joints[1], joints[2]), Vec3::new(joints[3], joints[4], joints[5]));
    let r0 = axis_angle(row3(&head[head_group::ROTATION], timestep));
    let r1 = axis_angle(row3(&head[head_group::NECK], timestep));
    let t = row3(&head[head_group::TRANSLATION], timestep);
    let linear = r0 * r1;
    let offset = -(linear * j1) + r0 * (j1 - j0) + j0 + t;
    Mat4::from_cols(linear.x_axis.extend(0.0), linear.y_axis.extend(0.0), linear.z_axis.extend(0.0), offset.extend(1.0))
}

/// World → generator frame at `timestep`.
pub fn world_to_generator(avatar: &Avatar, frame: &GeneratorFrame, timestep: usize) -> Mat4 {
    frame.matrix() * head_pose(avatar, timestep).inverse()
}

/// The world camera of a generator label at `timestep`, at `resolution`².
pub fn label_camera(
    avatar: &Avatar,
    frame: &GeneratorFrame,
    timestep: usize,
    label: &[f32; 25],
    resolution: u32,
) -> Option<Camera> {
    let mut camera = frame.camera_of_label(label, resolution)?;
    camera.world_to_camera *= head_pose(avatar, timestep).inverse();
    Some(camera)
}

/// A camera placed around the head at timestep `from`, moved with the head to timestep `to` (the same camera in the
/// head's frame): w2c · P(from) · P(to)⁻¹ with P the head pose.
pub fn follow_head(avatar: &Avatar, camera: &Camera, from: usize, to: usize) -> Camera {
    let mut moved = *camera;
    moved.world_to_camera = camera.world_to_camera * head_pose(avatar, from) * head_pose(avatar, to).inverse();
    moved
}

/// Every training timestep of `views` (sorted, unique).
pub fn timesteps_of(views: &[crate::avatar::train::View]) -> Vec<usize> {
    let mut t: Vec<usize> = views.iter().map(|v| v.timestep).collect();
    t.sort_unstable();
    t.dedup();
    t
}
