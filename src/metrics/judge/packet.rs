//! The judge packet: one self-contained folder per avatar that any OpenAI-compatible client can run.
//!
//! Layout (see [`write_packet`]): `front_ref.png`, `view_135.png`, `view_180.png`, `view_225.png`, `rubric.md`,
//! `schema.json`, `request_135.json`, `request_180.json`, `request_225.json`, `manifest.json` and a `README.md`.
//! Each view is judged in its own request that shows the frontal reference and that one render, so no answer can
//! lean on the other views and a retry or repeat redoes one view; the three answers are combined only when scoring.
//! The responses go to `responses/r<k>_view<θ>.json` (k = 0, 1, … for repeats). The folder is written under a
//! temporary name and renamed when complete, so it is whole or absent.

use std::path::{Path, PathBuf};

use image::RgbImage;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::request::view_request;
use super::rubric::rubric_markdown;
use super::schema::answer_schema_json;
use super::views::{view_weights, Views, VIEWS};
use super::JudgeError;

/// The manifest's `format` field.
pub const PACKET_FORMAT: &str = "avatarback-judge-packet/1";

/// Where the responses of a packet live, relative to it.
pub const RESPONSES_DIR: &str = "responses";

/// How the renders were made (recorded in the manifest so a score can be tied to its rendering).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderParams {
    /// Render width in pixels.
    pub width: u32,
    /// Render height in pixels.
    pub height: u32,
    /// Background colour, RGB in \[0, 1\].
    pub background: [f32; 3],
    /// Distance of the camera from the head's centre, in scene units.
    pub camera_distance: f32,
    /// Anything else worth recording (field of view, renderer, checkpoint).
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// Everything [`write_packet`] needs for one avatar.
#[derive(Debug, Clone)]
pub struct PacketInputs {
    /// The subject or avatar name.
    pub subject: String,
    /// The real frontal reference frame.
    pub front_ref: RgbImage,
    /// The renders at 135°, 180° and 225° (azimuth in degrees, 0° = facing the camera), in any order.
    pub views: Vec<(u32, RgbImage)>,
    /// How the renders were made; `width` and `height` must match them.
    pub render: RenderParams,
    /// The model to request, e.g. `gpt-4o-2024-08-06`.
    pub model: String,
    /// The sampling seed to request (e.g. [`super::request::DEFAULT_SEED`]).
    pub seed: u64,
    /// The code version that made the renders (crate version, commit).
    pub code_version: String,
}

/// One file of the packet and its SHA-256.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileRecord {
    /// File name inside the packet.
    pub file: String,
    /// Lower-case hex SHA-256 of its bytes.
    pub sha256: String,
    /// Image width, for images.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    /// Image height, for images.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
}

/// `manifest.json`: what the packet holds and how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PacketManifest {
    /// [`PACKET_FORMAT`].
    pub format: String,
    /// The subject or avatar name.
    pub subject: String,
    /// The model the requests name.
    pub model: String,
    /// The requested sampling seed.
    pub seed: u64,
    /// The requested temperature (0).
    pub temperature: f64,
    /// The code version that made the renders.
    pub code_version: String,
    /// How the renders were made.
    pub render: RenderParams,
    /// The view weights of S = Σ w_θ·S_θ.
    pub view_weights: Views<f64>,
    /// How the requests are split, in words.
    pub design: String,
    /// The frontal reference image.
    pub front_ref: FileRecord,
    /// The renders.
    pub views: Views<FileRecord>,
    /// The request bodies, one per view.
    pub requests: Views<FileRecord>,
    /// The prompt (the system message of every request).
    pub rubric: FileRecord,
    /// The answer schema.
    pub schema: FileRecord,
    /// Where responses go: `responses/r<k>_view<θ>.json`.
    pub responses: String,
}

/// A packet read back from disk, its images checked against the manifest.
#[derive(Debug, Clone)]
pub struct Packet {
    /// The packet folder.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: PacketManifest,
}

impl Packet {
    /// The request file of `azimuth`.
    pub fn request_path(&self, azimuth: u32) -> PathBuf {
        self.dir.join(request_name(azimuth))
    }

    /// The response file of repeat `k` for `azimuth`.
    pub fn response_path(&self, k: usize, azimuth: u32) -> PathBuf {
        self.dir.join(RESPONSES_DIR).join(response_name(k, azimuth))
    }
}

/// `view_<θ>.png`.
pub fn view_name(azimuth: u32) -> String {
    format!("view_{azimuth}.png")
}

/// `request_<θ>.json`.
pub fn request_name(azimuth: u32) -> String {
    format!("request_{azimuth}.json")
}

/// `r<k>_view<θ>.json` (inside [`RESPONSES_DIR`]).
pub fn response_name(k: usize, azimuth: u32) -> String {
    format!("r{k}_view{azimuth}.json")
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    format!("{:x}", Sha256::digest(bytes))
}

/// Writes the judge packet of one avatar into `dir` (replacing a previous packet there, never another folder).
pub fn write_packet(dir: &Path, inputs: &PacketInputs) -> Result<PacketManifest, JudgeError> {
    check_inputs(inputs)?;
    refuse_foreign_folder(dir)?;
    let front_png = encode_png(&inputs.front_ref)?;
    let view_pngs = Views::try_from_fn(|az| encode_png(view_image(inputs, az)))?;
    let requests = view_pngs.map(|az, png| view_request(&inputs.model, inputs.seed, az, &front_png, png).into_bytes());
    let rubric = rubric_markdown().into_bytes();
    let schema = answer_schema_json().into_bytes();
    let image_record = |file: String, png: &[u8], img: &RgbImage| FileRecord {
        file,
        sha256: sha256_hex(png),
        width: Some(img.width()),
        height: Some(img.height()),
    };
    let plain_record =
        |file: String, bytes: &[u8]| FileRecord { file, sha256: sha256_hex(bytes), width: None, height: None };
    let manifest = PacketManifest {
        format: PACKET_FORMAT.into(),
        subject: inputs.subject.clone(),
        model: inputs.model.clone(),
        seed: inputs.seed,
        temperature: 0.0,
        code_version: inputs.code_version.clone(),
        render: inputs.render.clone(),
        view_weights: view_weights(),
        design: "one request per view: the frontal reference and one render, with rubric.md as the system message"
            .into(),
        front_ref: image_record("front_ref.png".into(), &front_png, &inputs.front_ref),
        views: view_pngs.map(|az, png| image_record(view_name(az), png, view_image(inputs, az))),
        requests: requests.map(|az, body| plain_record(request_name(az), body)),
        rubric: plain_record("rubric.md".into(), &rubric),
        schema: plain_record("schema.json".into(), &schema),
        responses: format!("{RESPONSES_DIR}/r<k>_view<θ>.json"),
    };
    let manifest_bytes = serde_json::to_vec_pretty(&manifest).expect("the manifest serialises");
    let readme = packet_readme(&manifest);
    crate::files::write_dir_atomically(dir, |tmp| {
        let put = |name: &str, bytes: &[u8]| crate::files::write_atomically(&tmp.join(name), bytes);
        put("front_ref.png", &front_png)?;
        for az in VIEWS {
            put(&view_name(az), view_pngs.get(az).expect("a judged view"))?;
            put(&request_name(az), requests.get(az).expect("a judged view"))?;
        }
        put("rubric.md", &rubric)?;
        put("schema.json", &schema)?;
        put("README.md", readme.as_bytes())?;
        put("manifest.json", &manifest_bytes)
    })
    .map_err(|e| JudgeError::write(dir, e))?;
    Ok(manifest)
}

/// Reads `dir/manifest.json` and checks the packet's images against their recorded SHA-256.
pub fn read_packet(dir: &Path) -> Result<Packet, JudgeError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|e| JudgeError::file(&path, format!("cannot read: {e}")))?;
    let manifest: PacketManifest = serde_json::from_str(&text)
        .map_err(|e| JudgeError::file(&path, format!("not a judge packet manifest: {e}")))?;
    if manifest.format != PACKET_FORMAT {
        return Err(JudgeError::file(&path, format!("format is {:?}, expected {PACKET_FORMAT:?}", manifest.format)));
    }
    for record in std::iter::once(&manifest.front_ref).chain(manifest.views.iter().map(|(_, r)| r)) {
        let image = dir.join(&record.file);
        let bytes = std::fs::read(&image).map_err(|e| JudgeError::file(&image, format!("cannot read: {e}")))?;
        if sha256_hex(&bytes) != record.sha256 {
            return Err(JudgeError::file(&image, "SHA-256 differs from manifest.json (the image was changed)"));
        }
    }
    Ok(Packet { dir: dir.to_path_buf(), manifest })
}

/// The input image of `azimuth` (present: [`check_inputs`] ran).
fn view_image(inputs: &PacketInputs, azimuth: u32) -> &RgbImage {
    &inputs.views.iter().find(|(az, _)| *az == azimuth).expect("checked views").1
}

/// Rejects inputs that cannot make a packet.
fn check_inputs(inputs: &PacketInputs) -> Result<(), JudgeError> {
    let bad = |msg: String| Err(JudgeError::Inputs(msg));
    if inputs.subject.trim().is_empty() {
        return bad("the subject name is empty".into());
    }
    if inputs.model.trim().is_empty() {
        return bad("the model name is empty".into());
    }
    if inputs.front_ref.width() == 0 || inputs.front_ref.height() == 0 {
        return bad("the front reference image is empty".into());
    }
    let mut azimuths: Vec<u32> = inputs.views.iter().map(|(az, _)| *az).collect();
    azimuths.sort_unstable();
    if azimuths != VIEWS {
        return bad(format!("the renders are at {azimuths:?}°, expected exactly 135, 180 and 225"));
    }
    let r = &inputs.render;
    for (az, img) in &inputs.views {
        if img.dimensions() != (r.width, r.height) || r.width == 0 || r.height == 0 {
            let (w, h) = img.dimensions();
            return bad(format!("the render at {az}° is {w}x{h}, the render parameters say {}x{}", r.width, r.height));
        }
    }
    if !(r.camera_distance.is_finite() && r.camera_distance > 0.0) || r.background.iter().any(|c| !c.is_finite()) {
        return bad(format!(
            "render parameters out of range: distance {}, background {:?}",
            r.camera_distance, r.background
        ));
    }
    Ok(())
}

/// Refuses to replace a non-empty folder that is not a judge packet.
fn refuse_foreign_folder(dir: &Path) -> Result<(), JudgeError> {
    if dir.is_file() {
        return Err(JudgeError::file(dir, "is a file, not a folder for a judge packet"));
    }
    let non_empty = std::fs::read_dir(dir).map(|mut d| d.next().is_some()).unwrap_or(false);
    if non_empty && !dir.join("manifest.json").is_file() {
        return Err(JudgeError::file(dir, "is a non-empty folder that is not a judge packet; refusing to replace it"));
    }
    Ok(())
}

/// Encodes `img` as PNG bytes.
fn encode_png(img: &RgbImage) -> Result<Vec<u8>, JudgeError> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| JudgeError::Inputs(format!("cannot encode an image as PNG: {e}")))?;
    Ok(bytes)
}

/// The packet's `README.md`: what the files are and how to get a score.
fn packet_readme(m: &PacketManifest) -> String {
    format!(
        "# Judge packet: {subject}\n\n\
         Renders of the back of the head of `{subject}` for a VLM judge (AvatarBack's perceptual score), with \
         everything needed to ask the judge and score its answers.\n\n\
         | file | content |\n|---|---|\n\
         | `front_ref.png` | the real frontal reference |\n\
         | `view_135.png`, `view_180.png`, `view_225.png` | renders at those azimuths (0° = facing the camera), \
         {w}x{h} |\n\
         | `rubric.md` | the prompt: the system message of every request |\n\
         | `schema.json` | JSON Schema of an answer |\n\
         | `request_135.json`, `request_180.json`, `request_225.json` | ready `/v1/chat/completions` bodies, one per \
         view (model `{model}`, temperature 0, seed {seed}); each shows the frontal reference and one render |\n\
         | `manifest.json` | SHA-256 of every file, render parameters, code version, view weights |\n\n\
         To score: post each request (unchanged, or with another `model`) to an OpenAI-compatible server and save \
         the raw response body as `responses/r0_view135.json`, `responses/r0_view180.json`, \
         `responses/r0_view225.json` (`r1_…`, `r2_…` for repeats), then run `avatarback judge score --packets \
         <this folder>`; or let `avatarback judge send --packets <this folder>` do both. The score is \
         S = 0.5·S180 + 0.25·S135 + 0.25·S225, each S_θ the mean of the five criteria; it is called a GPT-4o score \
         only when the responses come from a gpt-4o model.\n",
        subject = m.subject,
        w = m.render.width,
        h = m.render.height,
        model = m.model,
        seed = m.seed,
    )
}
