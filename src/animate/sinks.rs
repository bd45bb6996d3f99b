//! Where animation frames go, one at a time: numbered PNGs, a streaming animated GIF and, when `ffmpeg` is on the
//! PATH, an MP4 fed raw frames through a pipe. Nothing keeps a frame after it is written, so memory does not grow
//! with the length of the sequence.
//!
//! The GIF is encoded by the `image` crate (NeuQuant palette per frame, speed 10, looping forever, a delay of
//! 100/fps centiseconds rounded). The MP4 is whatever `ffmpeg` picks for `.mp4` with `yuv420p` pixels, the frame
//! padded to even dimensions; when ffmpeg is missing or fails, the animation still completes and a note says why.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};

use anyhow::Context;
use image::codecs::gif::{GifEncoder, Repeat};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{Delay, ImageEncoder, RgbImage, RgbaImage};

/// File names inside the output folder.
pub mod names {
    /// The folder of numbered PNG frames.
    pub const FRAMES: &str = "frames";
    /// The animated GIF.
    pub const GIF: &str = "animation.gif";
    /// The MP4 (when ffmpeg is available).
    pub const MP4: &str = "animation.mp4";
    /// The summary written last.
    pub const SUMMARY: &str = "animation.json";
    /// ffmpeg's messages while it runs (removed when it ends).
    pub const FFMPEG_LOG: &str = ".ffmpeg.log";
}

/// Writes every frame to the PNG folder, the GIF and the MP4 pipe.
pub struct FrameWriter {
    dir: PathBuf,
    gif: Option<GifEncoder<SharedFile>>,
    gif_file: SharedFile,
    mp4: Option<Mp4Pipe>,
    notes: Vec<String>,
    frames: usize,
}

/// What the writer produced.
#[derive(Debug, Clone)]
pub struct WrittenFiles {
    /// Frames written.
    pub frames: usize,
    /// Whether an MP4 was written.
    pub mp4: bool,
    /// Why something was skipped.
    pub notes: Vec<String>,
}

impl FrameWriter {
    /// Opens the outputs in `dir` for frames of `width`×`height` at `fps`.
    pub fn create(dir: &Path, width: u32, height: u32, fps: u32) -> anyhow::Result<Self> {
        let frames = dir.join(names::FRAMES);
        std::fs::create_dir_all(&frames).with_context(|| format!("cannot create {}", frames.display()))?;
        let gif_path = dir.join(names::GIF);
        let file = File::create(&gif_path).with_context(|| format!("cannot create {}", gif_path.display()))?;
        let gif_file = SharedFile(Arc::new(Mutex::new(BufWriter::new(file))));
        let mut gif = GifEncoder::new_with_speed(gif_file.clone(), 10);
        gif.set_repeat(Repeat::Infinite).map_err(|e| write_error(e, &gif_path))?;
        let mut notes = Vec::new();
        let mp4 = match Mp4Pipe::spawn(dir, width, height, fps) {
            Ok(pipe) => Some(pipe),
            Err(note) => {
                notes.push(note);
                None
            }
        };
        Ok(Self { dir: dir.to_path_buf(), gif: Some(gif), gif_file, mp4, notes, frames: 0 })
    }

    /// Writes frame `index` (shown for 1/fps seconds).
    pub fn write(&mut self, index: usize, image: &RgbImage, fps: u32) -> anyhow::Result<()> {
        let path = self.dir.join(names::FRAMES).join(format!("{index:05}.png"));
        write_png_fast(&path, image)?;
        let delay = Delay::from_numer_denom_ms(1000, fps.max(1));
        let rgba: RgbaImage = image::DynamicImage::ImageRgb8(image.clone()).into_rgba8();
        if let Some(gif) = self.gif.as_mut() {
            gif.encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .map_err(|e| write_error(e, &self.dir.join(names::GIF)))?;
        }
        if let Some(note) = self.mp4.as_mut().and_then(|p| p.write(image.as_raw()).err()) {
            self.mp4 = None; // stops ffmpeg
            let _ = std::fs::remove_file(self.dir.join(names::MP4));
            let _ = std::fs::remove_file(self.dir.join(names::FFMPEG_LOG));
            self.notes.push(note);
        }
        self.frames += 1;
        Ok(())
    }

    /// Finishes the GIF (trailer, flush) and the MP4 (waits for ffmpeg).
    pub fn finish(mut self) -> anyhow::Result<WrittenFiles> {
        drop(self.gif.take()); // writes the GIF trailer into the buffer
        let gif_path = self.dir.join(names::GIF);
        let mut buffered = self.gif_file.0.lock().map_err(|_| anyhow::anyhow!("the GIF writer panicked"))?;
        buffered
            .flush()
            .and_then(|()| buffered.get_ref().sync_all())
            .with_context(|| format!("cannot write {}", gif_path.display()))?;
        drop(buffered);
        let mp4 = match self.mp4.take().map(|p| p.finish(&self.dir)) {
            Some(Ok(())) => true,
            Some(Err(note)) => {
                self.notes.push(note);
                false
            }
            None => false,
        };
        Ok(WrittenFiles { frames: self.frames, mp4, notes: self.notes })
    }
}

/// A PNG with fast compression (frames are many; size matters less than time).
fn write_png_fast(path: &Path, image: &RgbImage) -> anyhow::Result<()> {
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut out = BufWriter::new(file);
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(image.as_raw(), image.width(), image.height(), image::ExtendedColorType::Rgb8)
        .map_err(|e| write_error(e, path))?;
    out.flush().with_context(|| format!("cannot write {}", path.display()))
}

/// An encoder's error on `path`; an I/O failure (a full disk, an unwritable folder) stays an `io::Error` in the
/// chain, so the binary reports it as bad input (exit code 2).
fn write_error(e: image::ImageError, path: &Path) -> anyhow::Error {
    let what = format!("cannot write {}", path.display());
    match e {
        image::ImageError::IoError(io) => anyhow::Error::new(io).context(what),
        other => anyhow::anyhow!("{what}: {other}"),
    }
}

/// A buffered file the GIF encoder owns a handle to while the writer keeps another, so that the final flush — after
/// the encoder is dropped — can still report an error.
#[derive(Clone)]
struct SharedFile(Arc<Mutex<BufWriter<File>>>);

impl Write for SharedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().map_err(|_| std::io::Error::other("poisoned"))?.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.lock().map_err(|_| std::io::Error::other("poisoned"))?.flush()
    }
}

/// `ffmpeg` reading raw RGB frames on its standard input.
struct Mp4Pipe {
    child: Child,
    log: PathBuf,
}

impl Mp4Pipe {
    /// Starts ffmpeg, or says why there will be no MP4.
    fn spawn(dir: &Path, width: u32, height: u32, fps: u32) -> Result<Self, String> {
        let log = dir.join(names::FFMPEG_LOG);
        let log_file = File::create(&log).map_err(|e| format!("no MP4: cannot create the ffmpeg log: {e}"))?;
        let spawned = Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}"), "-r", &fps.to_string(), "-i", "-", "-an"])
            .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-movflags", "+faststart"])
            .arg(dir.join(names::MP4))
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::from(log_file))
            .spawn();
        match spawned {
            Ok(child) => Ok(Self { child, log }),
            Err(e) => {
                let _ = std::fs::remove_file(&log);
                if e.kind() == std::io::ErrorKind::NotFound {
                    Err("ffmpeg is not on the PATH; no MP4 written".into())
                } else {
                    Err(format!("no MP4: cannot start ffmpeg: {e}"))
                }
            }
        }
    }

    /// Sends one frame; an error means ffmpeg stopped (the note says why).
    fn write(&mut self, rgb: &[u8]) -> Result<(), String> {
        let stdin = self.child.stdin.as_mut().ok_or("no MP4: ffmpeg's input is closed")?;
        stdin.write_all(rgb).map_err(|e| format!("no MP4: ffmpeg stopped reading ({e}): {}", self.last_log_line()))
    }

    /// Closes the input and waits; on failure removes the partial MP4 and returns the note.
    fn finish(mut self, dir: &Path) -> Result<(), String> {
        drop(self.child.stdin.take());
        let status = self.child.wait().map_err(|e| format!("no MP4: {e}"));
        let result = match status {
            Ok(s) if s.success() => Ok(()),
            Ok(s) => Err(format!("no MP4: ffmpeg exited with {s}: {}", self.last_log_line())),
            Err(e) => Err(e),
        };
        let _ = std::fs::remove_file(&self.log);
        if result.is_err() {
            let _ = std::fs::remove_file(dir.join(names::MP4));
        }
        result
    }

    fn last_log_line(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        text.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message").trim().to_string()
    }
}

impl Drop for Mp4Pipe {
    fn drop(&mut self) {
        // An abandoned pipe (an error elsewhere) must not leave ffmpeg running.
        if self.child.try_wait().ok().flatten().is_none() {
            drop(self.child.stdin.take());
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
