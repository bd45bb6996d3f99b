//! Checkpoints: atomic, checksummed, the last few kept, corrupted ones skipped.
//!
//! A checkpoint of step S is two files in the stage's checkpoint folder: `ckpt-S.safetensors` (every tensor: the
//! Gaussians with their bindings, Adam moments, densification statistics, per-timestep head parameters) and
//! `ckpt-S.json` (the header: step, trainer state such as the RNG and the camera queue, and the byte length and
//! CRC32 of the tensor file). Each is written to a temporary file, fsynced and renamed; the header goes last, so
//! a header on disk means its tensor file was complete. Loading walks the headers from the newest step down and
//! takes the first whose tensor file has the recorded length and checksum and parses; anything else is reported as
//! skipped and never loaded.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::*;
use safetensors::tensor::{Dtype, TensorView};

use crate::files::write_atomically;

/// Format tag written into every header.
pub const FORMAT: &str = "avatarback-checkpoint-1";

/// A tensor copied to the host, f32 or i32.
#[derive(Debug, Clone, PartialEq)]
pub enum HostTensor {
    /// 32-bit floats, row-major.
    F32 {
        /// Dimensions.
        shape: Vec<usize>,
        /// Values.
        data: Vec<f32>,
    },
    /// 32-bit integers, row-major.
    I32 {
        /// Dimensions.
        shape: Vec<usize>,
        /// Values.
        data: Vec<i32>,
    },
}

impl HostTensor {
    /// Copies a float tensor to the host.
    pub fn from_float<const D: usize>(t: &Tensor<D>) -> Self {
        let shape = t.dims().to_vec();
        let data = t.try_to_vec_as::<f32>().expect("f32 tensor data");
        HostTensor::F32 { shape, data }
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        match self {
            HostTensor::F32 { shape, .. } | HostTensor::I32 { shape, .. } => shape,
        }
    }

    /// Back to a float tensor of rank `D` on `device`; `None` if the rank or dtype differ.
    pub fn to_float<const D: usize>(&self, device: &Device) -> Option<Tensor<D>> {
        match self {
            HostTensor::F32 { shape, data } if shape.len() == D => {
                Some(Tensor::from_data(TensorData::new(data.clone(), shape.clone()), device))
            }
            _ => None,
        }
    }

    fn dtype_and_bytes(&self) -> (Dtype, &[u8]) {
        match self {
            HostTensor::F32 { data, .. } => (Dtype::F32, bytemuck::cast_slice(data)),
            HostTensor::I32 { data, .. } => (Dtype::I32, bytemuck::cast_slice(data)),
        }
    }
}

/// Everything a checkpoint holds: named tensors and a JSON state.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// Training step after which it was taken.
    pub step: u64,
    /// Tensors by name (sorted, so files are byte-identical for identical states).
    pub tensors: BTreeMap<String, HostTensor>,
    /// Trainer state that is not a tensor (RNG, queues, counters, curve history).
    pub state: serde_json::Value,
}

/// The JSON header beside each tensor file.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Header {
    format: String,
    step: u64,
    tensors_file: String,
    tensors_bytes: u64,
    tensors_crc32: u32,
    state: serde_json::Value,
}

/// A checkpoint that could not be used, and why.
#[derive(Debug, Clone)]
pub struct Skipped {
    /// The header or tensor file.
    pub path: PathBuf,
    /// What was wrong with it.
    pub reason: String,
}

/// Result of looking for the newest usable checkpoint.
#[derive(Debug)]
pub struct Loaded {
    /// The newest complete checkpoint, if any.
    pub checkpoint: Option<Checkpoint>,
    /// Newer checkpoints that were skipped (truncated, corrupted, unreadable).
    pub skipped: Vec<Skipped>,
}

fn header_name(step: u64) -> String {
    format!("ckpt-{step:08}.json")
}

fn tensors_name(step: u64) -> String {
    format!("ckpt-{step:08}.safetensors")
}

/// Writes `ckpt` into `dir` atomically and deletes all but the newest `keep` checkpoints. Returns the header path.
pub fn write_checkpoint(dir: &Path, ckpt: &Checkpoint, keep: usize) -> anyhow::Result<PathBuf> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let bytes = serialize_tensors(&ckpt.tensors)?;
    let tensors_file = tensors_name(ckpt.step);
    write_atomically(&dir.join(&tensors_file), &bytes)?;
    let header = Header {
        format: FORMAT.to_string(),
        step: ckpt.step,
        tensors_file,
        tensors_bytes: bytes.len() as u64,
        tensors_crc32: crc32fast::hash(&bytes),
        state: ckpt.state.clone(),
    };
    let header_path = dir.join(header_name(ckpt.step));
    write_atomically(&header_path, &serde_json::to_vec_pretty(&header)?)?;
    sync_dir(dir);
    prune_old(dir, keep.max(1))?;
    Ok(header_path)
}

/// Makes renames durable where the platform allows it (best effort).
fn sync_dir(dir: &Path) {
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Steps with a header in `dir`, newest first.
pub fn checkpoint_steps(dir: &Path) -> Vec<u64> {
    let mut steps: Vec<u64> = fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix("ckpt-")?.strip_suffix(".json")?.parse().ok()
        })
        .collect();
    steps.sort_unstable_by(|a, b| b.cmp(a));
    steps
}

/// Deletes checkpoints beyond the newest `keep` (header first, so a half-deleted one is never taken as whole),
/// and stray temporary files.
fn prune_old(dir: &Path, keep: usize) -> anyhow::Result<()> {
    for step in checkpoint_steps(dir).into_iter().skip(keep) {
        let _ = fs::remove_file(dir.join(header_name(step)));
        let _ = fs::remove_file(dir.join(tensors_name(step)));
    }
    // Temporary files of writes that were killed half-way (other processes' live ones carry their own pid).
    let own = format!(".tmp-{}", std::process::id());
    for entry in fs::read_dir(dir)?.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with(".ckpt-") && name.contains(".tmp-") && !name.ends_with(&own) {
            let _ = fs::remove_file(entry.path());
        }
    }
    Ok(())
}

/// The newest checkpoint in `dir` that is complete and intact; newer broken ones are listed as skipped.
pub fn load_latest(dir: &Path) -> Loaded {
    let mut skipped = Vec::new();
    for step in checkpoint_steps(dir) {
        let path = dir.join(header_name(step));
        match load_checkpoint(dir, step) {
            Ok(ckpt) => return Loaded { checkpoint: Some(ckpt), skipped },
            Err(e) => skipped.push(Skipped { path, reason: format!("{e:#}") }),
        }
    }
    Loaded { checkpoint: None, skipped }
}

/// Loads and verifies the checkpoint of `step` in `dir`.
pub fn load_checkpoint(dir: &Path, step: u64) -> anyhow::Result<Checkpoint> {
    let header_path = dir.join(header_name(step));
    let raw = fs::read(&header_path).context("unreadable header")?;
    let header: Header = serde_json::from_slice(&raw).context("header is not valid JSON (truncated?)")?;
    anyhow::ensure!(header.format == FORMAT, "unknown format {:?}", header.format);
    anyhow::ensure!(header.step == step, "header says step {} but is named for step {step}", header.step);
    anyhow::ensure!(
        !header.tensors_file.contains(['/', '\\']),
        "tensor file name {:?} points outside the folder",
        header.tensors_file
    );
    let bytes = fs::read(dir.join(&header.tensors_file)).context("tensor file missing")?;
    anyhow::ensure!(
        bytes.len() as u64 == header.tensors_bytes,
        "tensor file has {} bytes, header expects {} (truncated)",
        bytes.len(),
        header.tensors_bytes
    );
    let crc = crc32fast::hash(&bytes);
    anyhow::ensure!(crc == header.tensors_crc32, "tensor file checksum {crc:08x} != {:08x}", header.tensors_crc32);
    let tensors = deserialize_tensors(&bytes)?;
    Ok(Checkpoint { step, tensors, state: header.state })
}

/// Tensors to safetensors bytes.
pub fn serialize_tensors(tensors: &BTreeMap<String, HostTensor>) -> anyhow::Result<Vec<u8>> {
    let mut views = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let (dtype, bytes) = t.dtype_and_bytes();
        views.push((name.clone(), TensorView::new(dtype, t.shape().to_vec(), bytes)?));
    }
    Ok(safetensors::serialize(views, None)?)
}

/// Safetensors bytes to tensors (f32 and i32 only).
pub fn deserialize_tensors(bytes: &[u8]) -> anyhow::Result<BTreeMap<String, HostTensor>> {
    let st = safetensors::SafeTensors::deserialize(bytes).context("not a safetensors file")?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let shape = view.shape().to_vec();
        let data = view.data();
        let t = match view.dtype() {
            Dtype::F32 => HostTensor::F32 { shape, data: bytemuck::pod_collect_to_vec(data) },
            Dtype::I32 => HostTensor::I32 { shape, data: bytemuck::pod_collect_to_vec(data) },
            other => anyhow::bail!("tensor {name} has unsupported dtype {other:?}"),
        };
        out.insert(name, t);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(step: u64) -> Checkpoint {
        let mut tensors = BTreeMap::new();
        tensors.insert("a".into(), HostTensor::F32 { shape: vec![2, 2], data: vec![1.0, 2.0, 3.0, step as f32] });
        tensors.insert("b".into(), HostTensor::I32 { shape: vec![3], data: vec![7, 8, 9] });
        Checkpoint { step, tensors, state: serde_json::json!({ "rng": [1, 2, 3], "step": step }) }
    }

    #[test]
    fn round_trip_and_keep_last() {
        let dir = tempfile::tempdir().unwrap();
        for step in [10, 20, 30, 40] {
            write_checkpoint(dir.path(), &sample(step), 2).unwrap();
        }
        assert_eq!(checkpoint_steps(dir.path()), vec![40, 30]);
        let loaded = load_latest(dir.path());
        assert!(loaded.skipped.is_empty());
        assert_eq!(loaded.checkpoint.unwrap(), sample(40));
    }

    #[test]
    fn truncated_and_corrupted_checkpoints_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        for step in [1, 2, 3] {
            write_checkpoint(dir.path(), &sample(step), 5).unwrap();
        }
        // Step 3: truncated tensor file. Step 2: one flipped byte.
        let p3 = dir.path().join(tensors_name(3));
        let b3 = fs::read(&p3).unwrap();
        fs::write(&p3, &b3[..b3.len() / 2]).unwrap();
        let p2 = dir.path().join(tensors_name(2));
        let mut b2 = fs::read(&p2).unwrap();
        let last = b2.len() - 1;
        b2[last] ^= 0x40;
        fs::write(&p2, &b2).unwrap();
        let loaded = load_latest(dir.path());
        assert_eq!(loaded.checkpoint.unwrap().step, 1);
        assert_eq!(loaded.skipped.len(), 2);
        assert!(loaded.skipped[0].reason.contains("truncated"), "{:?}", loaded.skipped);
        assert!(loaded.skipped[1].reason.contains("checksum"), "{:?}", loaded.skipped);
    }

    #[test]
    fn a_half_written_header_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        write_checkpoint(dir.path(), &sample(5), 5).unwrap();
        write_checkpoint(dir.path(), &sample(6), 5).unwrap();
        let h = dir.path().join(header_name(6));
        let raw = fs::read(&h).unwrap();
        fs::write(&h, &raw[..raw.len() / 3]).unwrap();
        let loaded = load_latest(dir.path());
        assert_eq!(loaded.checkpoint.unwrap().step, 5);
        assert_eq!(loaded.skipped.len(), 1);
    }
}
