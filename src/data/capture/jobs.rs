//! The views of a capture: one job per timestep and camera (front rig, then back views), and their split into the
//! transforms files — `train` = front cameras other than the validation camera on the training timesteps, `val` =
//! the validation camera on them, `test` = every front camera on the held-out timesteps, `back` = the back views,
//! and `transforms.json` = every front view.

use crate::data::rig;
use crate::splat::Camera;

/// One view to render.
pub(super) struct Job {
    pub(super) timestep: usize,
    pub(super) camera_index: usize,
    pub(super) camera: Camera,
}

/// The jobs of each transforms file.
pub(super) struct Splits<'a> {
    pub(super) train: Vec<&'a Job>,
    pub(super) val: Vec<&'a Job>,
    pub(super) test: Vec<&'a Job>,
    pub(super) back: Vec<&'a Job>,
    /// Every front view (`transforms.json`).
    pub(super) all_front: Vec<&'a Job>,
}

pub(super) fn make_jobs(timesteps: usize, front: &[Camera], back: &[Camera]) -> Vec<Job> {
    let mut jobs = Vec::new();
    for t in 0..timesteps {
        let cams = front.iter().chain(back).enumerate();
        jobs.extend(cams.map(|(c, cam)| Job { timestep: t, camera_index: c, camera: *cam }));
    }
    jobs
}

/// Splits `jobs` into the transforms files; timesteps below `n_train` are training timesteps.
pub(super) fn split_jobs(jobs: &[Job], n_train: usize) -> Splits<'_> {
    let split = |filter: &dyn Fn(&Job) -> bool| jobs.iter().filter(|j| filter(j)).collect::<Vec<_>>();
    let is_front = |j: &Job| j.camera_index < rig::FRONT_CAMERAS;
    Splits {
        train: split(&|j| is_front(j) && j.timestep < n_train && j.camera_index != rig::VALIDATION_CAMERA),
        val: split(&|j| is_front(j) && j.timestep < n_train && j.camera_index == rig::VALIDATION_CAMERA),
        test: split(&|j| is_front(j) && j.timestep >= n_train),
        back: split(&|j| !is_front(j)),
        all_front: split(&is_front),
    }
}
