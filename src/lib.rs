//! avatarback: complete 3D Gaussian head avatars from front-view captures.
//!
//! A GaussianAvatars-style avatar (3D Gaussians bound to the triangles of a FLAME-layout head mesh) is reconstructed
//! from multi-view frontal video; a PanoHead-style tri-plane generator, inverted on the subject, supplies pseudo back
//! views; an adaptive spatial alignment ties the two frames together. Everything is written against burn's
//! run-time-dispatched `Tensor<D>`, so the same code runs on the CPU (burn-flex, burn-ndarray) and on wgpu with our
//! own WGSL kernels, inside one autodiff graph.
//!
//! Modules follow the architecture: [`splat`] renders Gaussians, [`head`] is the parametric head model, [`avatar`]
//! binds and trains Gaussians on it, [`pipeline`] runs the stages of a fit, [`prior`] is the tri-plane generator,
//! [`ssg`] turns it into the subject's generator (inversion and the GCFSR refiner), [`asa`] aligns the avatar with it,
//! [`data`] reads and writes datasets, [`metrics`] scores images, [`eval`] scores a run and writes its report, [`animate`] drives a trained avatar with
//! motion from elsewhere and [`export`] hands it to other tools, [`view`] serves a run to a browser, [`cli`] is the command line; [`files`] writes
//! outputs atomically, [`progress`] draws progress bars, [`run_folder`] keeps a training command's run folder, [`error`] classifies errors for exit codes and
//! [`failpoint`] lets tests crash the process. [`batch`] runs many subjects' fits on Slurm or a local process pool, and
//! [`preempt`] turns a cluster's SIGUSR1 into a checkpoint.
//! [`wgsl`] launches the hand-written WGSL passes of the renderer and the generator, and [`bench_util`] holds what
//! the two benchmarks share; [`workers`] runs a command on a worker of a rayon pool.

pub mod animate;
pub mod asa;
pub mod avatar;
pub mod batch;
pub mod bench_util;
pub mod cli;
pub mod data;
pub mod device;
pub mod error;
pub mod eval;
pub mod export;
pub mod failpoint;
pub mod files;
pub mod head;
pub mod metrics;
pub mod pipeline;
pub mod preempt;
pub mod prior;
pub mod progress;
pub mod run_folder;
pub mod splat;
pub mod ssg;
pub mod tensor_ops;
pub mod view;
pub mod wgsl;
pub mod workers;
