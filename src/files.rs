//! Output files that are complete or absent: every file the program writes goes through a temporary file in the
//! same folder, is fsynced and renamed into place, so a crash, a full disk or a kill never leaves half a file under
//! the final name. PNG and JSON writers sit on top of it; failures name the file.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::error::input_error;

/// Writes `bytes` to `path` through `.<name>.tmp-<pid>` in the same folder: write, fsync, rename. The temporary
/// file is removed when anything fails.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = temporary_path(path);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let result = (|| -> std::io::Result<()> {
        let mut f = fs::File::create(&tmp)?;
        let half = bytes.len() / 2;
        f.write_all(&bytes[..half])?;
        crate::failpoint::reached_with(|| format!("write:{name}"));
        f.write_all(&bytes[half..])?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// The temporary name [`write_atomically`] uses for `path`.
pub fn temporary_path(path: &Path) -> PathBuf {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    dir.join(format!(".{name}.tmp-{}", std::process::id()))
}

/// Whether `name` is one of [`temporary_path`]'s names (left behind only by a killed process).
pub fn is_temporary_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

/// Deletes the temporaries that killed processes left anywhere under `dir`.
pub fn remove_stale_temporaries(dir: &Path) {
    for entry in fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        if path.is_dir() {
            remove_stale_temporaries(&path);
        } else if is_temporary_name(&entry.file_name().to_string_lossy()) {
            let _ = fs::remove_file(&path);
        }
    }
}

/// Fills the folder `out` through `make`, which writes into `.<name>.partial` beside it; the temporary folder is
/// renamed to `out` (replacing what was there) only when `make` succeeds, and removed when it fails, so `out` is
/// complete or untouched. Error messages name the files by their final paths. A `.partial` folder a killed process
/// left behind is cleared first.
pub fn write_dir_atomically<T>(out: &Path, make: impl FnOnce(&Path) -> anyhow::Result<T>) -> anyhow::Result<T> {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "output".into());
    let tmp = parent.join(format!(".{name}.partial"));
    let unwritable = |e: std::io::Error| input_error(&parent, format!("cannot write here: {e}"));
    fs::create_dir_all(&parent).map_err(unwritable)?;
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(unwritable)?;
    }
    fs::create_dir(&tmp).map_err(unwritable)?;
    let made = match make(&tmp) {
        Ok(v) => v,
        Err(e) => {
            let _ = fs::remove_dir_all(&tmp);
            let msg = format!("{e:#}").replace(&*tmp.to_string_lossy(), &out.to_string_lossy());
            let io = e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some());
            let user = e.chain().any(|c| c.downcast_ref::<crate::error::InputError>().is_some());
            return Err(if io || user { input_error(out, msg) } else { anyhow::anyhow!(msg) });
        }
    };
    if out.exists() {
        fs::remove_dir_all(out).map_err(|e| input_error(out, format!("cannot replace: {e}")))?;
    }
    fs::rename(&tmp, out).map_err(|e| input_error(out, format!("cannot move the finished folder here: {e}")))?;
    Ok(made)
}

/// Writes `value` as pretty JSON.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    write_atomically(path, &serde_json::to_vec_pretty(value)?)
}

/// Writes an RGB image as PNG.
pub fn write_png(path: &Path, img: &image::RgbImage) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .with_context(|| format!("cannot encode {}", path.display()))?;
    write_atomically(path, &bytes)
}

/// Writes an \[H,W,3\] float image as an 8-bit PNG, clamping to \[0,1\].
pub fn write_float_png(path: &Path, rgb: &[f32], width: u32, height: u32) -> anyhow::Result<()> {
    let bytes: Vec<u8> = rgb.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8).collect();
    let img = image::RgbImage::from_raw(width, height, bytes).context("image size does not match its data")?;
    write_png(path, &img)
}
