//! `avatarback view` through the real binary on a tiny AvatarBack run: the server serves the page, the run
//! description and the run's files; refuses paths out of the run folder (`..`, encoded `%2e%2e`, absolute paths,
//! symlinks out), methods other than GET/HEAD, foreign `Host` names and a non-loopback `--bind` without
//! `--allow-remote`; its splat buffers decode to the avatar's posed Gaussians (checked against the library, with
//! the covariance rebuilt here from the quaternion and scales); and in headless chromium the page loads without
//! console errors, the toggle switches the buffer fetched, and the canvas matches the project's own renderer
//! seen from the camera the page reports.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use avatarback::animate::frame::{avatar_frames, pose_avatar};
use avatarback::avatar::Avatar;
use avatarback::export::posed::posed_cloud;
use avatarback::pipeline::run_avatar::{OpenRun, Variant};
use avatarback::splat::ply::GaussianCloud;
use avatarback::splat::{render, Camera, RenderOptions};
use burn::prelude::*;
use glam::{Mat3, Quat, Vec3};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");
const SECRET: &[u8] = b"top-secret-7f3a9c";
/// Headless window size; the page puts the canvas left of a 380-px panel, below a 48-px header.
const WINDOW: (u32, u32) = (1000, 700);
const HEADER: u32 = 48;
const PANEL: u32 = 380;

/// A finished tiny AvatarBack run (made once per test process), with a file and symlinks next to it.
fn run() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("avatarback-view-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let data = common::tiny_run::capture(&root);
        let cfg_path = root.join("ab.toml");
        std::fs::write(&cfg_path, common::tiny_run::config().to_toml()).unwrap();
        let out = Command::new(BIN)
            .args(["fit", "--quiet", "--config"])
            .arg(&cfg_path)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(root.join("runs"))
            .env_remove(avatarback::failpoint::KILL_AT_VAR)
            .output()
            .unwrap();
        assert!(out.status.success(), "fit: {}", String::from_utf8_lossy(&out.stderr));
        let run = root.join("runs/ab");
        std::fs::write(root.join("runs/secret.txt"), SECRET).unwrap();
        std::os::unix::fs::symlink(root.join("runs/secret.txt"), run.join("link_out.txt")).unwrap();
        std::os::unix::fs::symlink(run.join("comparison.png"), run.join("link_in.png")).unwrap();
        run
    })
}

/// A running `avatarback view`, killed on drop.
struct Server {
    child: Child,
    port: u16,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn serve(run: &Path) -> Server {
    let mut child = Command::new(BIN)
        .args(["view", "--quiet", "--port", "0", "--run"])
        .arg(run)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let port = line
        .split("http://127.0.0.1:")
        .nth(1)
        .and_then(|r| r.split('/').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no URL printed: {line:?}"));
    Server { child, port }
}

/// A raw HTTP/1.1 exchange: status, head (lower-cased) and body.
fn request(port: u16, method: &str, target: &str, host: &str) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(s, "{method} {target} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n").unwrap();
    let mut bytes = Vec::new();
    s.read_to_end(&mut bytes).unwrap();
    let split = bytes.windows(4).position(|w| w == b"\r\n\r\n").expect("a response head") + 4;
    let head = String::from_utf8_lossy(&bytes[..split]).to_ascii_lowercase();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    (status, head, bytes[split..].to_vec())
}

fn get(port: u16, target: &str) -> (u16, String, Vec<u8>) {
    request(port, "GET", target, &format!("127.0.0.1:{port}"))
}

fn avatars() -> Vec<(Variant, Avatar)> {
    let run = OpenRun::open(run()).unwrap();
    let head = run.head(&Device::flex()).unwrap();
    [Variant::Baseline, Variant::Final].into_iter().map(|v| (v, run.load_avatar(v, head.clone()).unwrap())).collect()
}

#[test]
fn serves_the_page_the_run_description_and_the_run_files() {
    let server = serve(run());
    let (status, head, body) = get(server.port, "/");
    assert_eq!(status, 200);
    assert!(head.contains("content-type: text/html"), "{head}");
    let page = String::from_utf8(body).unwrap();
    assert!(page.contains("<canvas id=\"canvas\"") && page.contains("src=\"/viewer.js\""), "{page}");
    for (path, ty) in
        [("/viewer.js", "text/javascript"), ("/style.css", "text/css"), ("/api/run.json", "application/json")]
    {
        let (status, head, _) = get(server.port, path);
        assert!(status == 200 && head.contains(&format!("content-type: {ty}")), "{path}: {head}");
    }
    let info: serde_json::Value = serde_json::from_slice(&get(server.port, "/api/run.json").2).unwrap();
    let keys: Vec<_> = info["variants"].as_array().unwrap().iter().map(|v| v["key"].as_str().unwrap()).collect();
    assert_eq!(keys, ["baseline", "final"]);
    assert_eq!(info["variants"][1]["label"], "AvatarBack");
    let avatars = avatars();
    assert_eq!(info["timesteps"].as_u64().unwrap() as usize, avatars[1].1.num_timesteps());
    assert_eq!(info["variants"][0]["gaussians"].as_u64().unwrap() as usize, avatars[0].1.len());
    let on_disk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run().join("metrics.json")).unwrap()).unwrap();
    assert_eq!(info["metrics"]["final"]["back"]["psnr"], on_disk["back"]["psnr"]);
    assert_eq!(info["files"]["comparison"], "/files/comparison.png");

    let png = std::fs::read(run().join("comparison.png")).unwrap();
    let (status, head, body) = get(server.port, "/files/comparison.png");
    assert!(status == 200 && head.contains("content-type: image/png") && body == png, "{head}");
    let (status, head, body) = request(server.port, "HEAD", "/files/comparison.png", "localhost");
    assert!(status == 200 && body.is_empty() && head.contains(&format!("content-length: {}", png.len())), "{head}");
    assert_eq!(get(server.port, "/files/link_in.png").2, png, "a symlink to a file inside is served");
    assert_eq!(get(server.port, "/files/comparison%2Epng").2, png, "percent-decoding");
    assert_eq!(get(server.port, "/files/nope.png").0, 404);
    assert_eq!(get(server.port, "/nope").0, 404);
}

#[test]
fn refuses_escapes_other_methods_and_foreign_hosts() {
    let server = serve(run());
    let escapes = [
        "/files/../secret.txt",
        "/files/%2e%2e/secret.txt",
        "/files/%2E%2E%2Fsecret.txt",
        "/files/baseline/../../secret.txt",
        "/files/baseline/%2e%2e%2f%2e%2e%2fsecret.txt",
        "/files//etc/passwd",
        "/files/%2Fetc%2Fpasswd",
        "/files/link_out.txt",
        "/files/..%5csecret.txt",
    ];
    for target in escapes {
        let (status, _, body) = get(server.port, target);
        assert_eq!(status, 403, "{target}");
        assert!(!body.windows(SECRET.len()).any(|w| w == SECRET), "{target} leaked the file");
    }
    for target in ["/files/%zz", "/files/a%00b", "http://127.0.0.1/files/comparison.png"] {
        assert_eq!(get(server.port, target).0, 400, "{target}");
    }
    for method in ["POST", "PUT", "DELETE", "OPTIONS"] {
        let (status, head, _) = request(server.port, method, "/api/run.json", "127.0.0.1");
        assert!(status == 405 && head.contains("allow: get, head"), "{method}: {head}");
    }
    assert_eq!(request(server.port, "GET", "/api/run.json", "evil.example:80").0, 403, "DNS rebinding");
    assert!(std::fs::read(run().join("comparison.png")).is_ok(), "nothing was removed");
}

#[test]
fn a_non_loopback_bind_needs_allow_remote_and_bad_input_exits_2() {
    let view = |args: &[&str]| Command::new(BIN).arg("view").args(args).output().unwrap();
    let run = run().to_str().unwrap();
    for (args, needle) in [
        (vec!["--run", run, "--bind", "0.0.0.0", "--port", "0"], "--allow-remote"),
        (vec!["--run", run, "--bind", "192.0.2.1"], "not a loopback address"),
        (vec!["--run", run, "--bind", "localhost:80"], "not an IP address"),
        (vec!["--run", "/nonexistent/run", "--port", "0"], "no such run folder"),
    ] {
        let out = view(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(needle) && !err.contains("panicked"), "{args:?}: {err}");
    }
    let mut child = Command::new(BIN)
        .args(["view", "--quiet", "--allow-remote", "--bind", "0.0.0.0", "--port", "0", "--run", run])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(line.contains("http://0.0.0.0:"), "{line}");
}

fn floats(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn splat_buffers_decode_to_the_posed_gaussians() {
    let server = serve(run());
    let mut buffers = vec![];
    for (variant, avatar) in avatars() {
        for (t, frame) in avatar_frames(&avatar).iter().enumerate() {
            let (status, head, body) = get(server.port, &format!("/api/splats?variant={variant}&t={t}"));
            assert!(status == 200 && head.contains("application/octet-stream"), "{head}");
            assert_eq!(&body[..8], b"ABSPLAT1");
            let n = u32::from_le_bytes(body[8..12].try_into().unwrap()) as usize;
            assert_eq!((n, u32::from_le_bytes(body[12..16].try_into().unwrap())), (avatar.len(), 13));
            assert_eq!(body.len(), 16 + 52 * n);
            let f = floats(&body[16..]);
            let cloud = GaussianCloud::from_gaussians(
                pose_avatar(&avatar, frame).gaussians().expect("a GaussianAvatars avatar"),
            );
            let k = cloud.sh_coeffs();
            for i in (0..n).step_by((n / 97).max(1)) {
                let r = &f[13 * i..13 * i + 13];
                for a in 0..3 {
                    assert!(close(r[a], cloud.means[3 * i + a], 1e-6), "{variant} t{t} #{i} position");
                }
                let q = &cloud.quats[4 * i..4 * i + 4];
                let rot = Mat3::from_quat(Quat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
                let s = Vec3::from_slice(&cloud.log_scales[3 * i..3 * i + 3]).exp();
                let cov = rot * Mat3::from_diagonal(s * s) * rot.transpose();
                let want = [cov.x_axis.x, cov.y_axis.x, cov.z_axis.x, cov.y_axis.y, cov.z_axis.y, cov.z_axis.z];
                let size = want[0] + want[3] + want[5];
                for (a, w) in want.iter().enumerate() {
                    assert!((r[3 + a] - w).abs() <= 1e-4 * size, "{variant} t{t} #{i} Σ {:?} vs {want:?}", &r[3..9]);
                }
                for c in 0..3 {
                    let dc = cloud.sh[3 * k * i + c];
                    assert!(close(r[9 + c], (0.5 + 0.282_094_8 * dc).clamp(0.0, 1.0), 1e-5), "{variant} colour");
                }
                assert!(close(r[12], 1.0 / (1.0 + (-cloud.opacities[i]).exp()), 1e-5), "{variant} opacity");
            }
            buffers.push(body);
        }
        let past = avatar.num_timesteps();
        assert_eq!(get(server.port, &format!("/api/splats?variant={variant}&t={past}")).0, 404);
    }
    assert_ne!(buffers[0], buffers[buffers.len() / 2], "the baseline and the AvatarBack avatar differ");
    assert_ne!(buffers[0], buffers[1], "timesteps differ");
    assert_eq!(get(server.port, "/api/splats?variant=other&t=0").0, 400);
    assert_eq!(get(server.port, "/api/splats?variant=final&t=-1").0, 400);
}

fn browser() -> &'static str {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| Command::new(b).arg("--version").output().is_ok_and(|o| o.status.success()))
        .expect("a headless browser (Debian: apt-get install chromium) to check the viewer")
}

/// Runs headless chromium on `url` with `extra` flags, killed after 60 s; returns stdout.
fn chromium(url: &str, extra: &[String]) -> String {
    let mut child = Command::new(browser())
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--virtual-time-budget=20000"])
        .arg(format!("--window-size={},{}", WINDOW.0, WINDOW.1))
        .args(extra)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        stdout.read_to_string(&mut out).map(|_| out)
    });
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("chromium did not finish {url} in 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    reader.join().unwrap().unwrap()
}

/// The probe, placed before the page's own script: records errors and console errors, waits for the first
/// frame drawn, notes the camera and canvas, clicks the baseline button, waits for that frame, and writes it all
/// into the title.
const PROBE: &str = r#"<script>
const errors = [];
addEventListener('error', (e) => errors.push(e.message));
addEventListener('unhandledrejection', (e) => errors.push(String(e.reason)));
const consoleError = console.error.bind(console);
console.error = (...a) => { errors.push(a.join(' ')); consoleError(...a); };
function until(pred, then, n = 0) {
  if (pred()) then(); else if (n > 600) finish({ timeout: 1 }); else setTimeout(() => until(pred, then, n + 1), 25);
}
function finish(fields) {
  fields.errors = errors.length;
  document.title = 'probe ' + Object.entries(fields).map(([k, v]) => k + '=' + v).join(' ') + ' error=' + errors.join('|');
}
addEventListener('load', () => until(() => document.body.dataset.drawn, () => {
  const v = window.avatarbackViewer, c = document.getElementById('canvas');
  const first = v.drawn.replace(/&/g, ',');
  const eye = v.eye.map((x) => x.toPrecision(9)).join(','), target = v.target.map((x) => x.toPrecision(9)).join(',');
  const img = document.getElementById('comparison');
  const rows = document.querySelectorAll('#metrics tbody tr').length;
  document.querySelector('#toggle button[data-variant=baseline]').click();
  until(() => v.drawn !== first.replace(/,/g, '&'), () => finish({
    first, second: v.drawn.replace(/&/g, ','), count: v.count, eye, target, fovy: v.fovy,
    comparison: img.naturalWidth, rows,
  }));
}));
</script>"#;

fn field<'a>(title: &'a str, key: &str) -> &'a str {
    title.split(&format!(" {key}=")).nth(1).and_then(|r| r.split(' ').next()).unwrap_or_default()
}

fn numbers(text: &str) -> Vec<f32> {
    text.split(',').map(|v| v.parse().unwrap_or_else(|_| panic!("not a number list: {text}"))).collect()
}

#[test]
fn the_page_draws_the_avatar_in_headless_chromium() {
    let run = run();
    let server = serve(run);
    let page = String::from_utf8(get(server.port, "/").2).unwrap();
    std::fs::write(run.join("probe.html"), page.replacen("<head>", &format!("<head>{PROBE}"), 1)).unwrap();
    let dom = chromium(&format!("http://127.0.0.1:{}/files/probe.html", server.port), &["--dump-dom".into()]);
    let title = dom.split("<title>").nth(1).and_then(|t| t.split("</title>").next()).unwrap_or_default();
    assert!(title.starts_with("probe ") && !title.contains("timeout"), "the page did not draw: {title}");
    assert_eq!(field(title, "errors"), "0", "console errors: {title}");
    assert_eq!(field(title, "first"), "/api/splats?variant=final,t=0", "{title}");
    assert_eq!(field(title, "second"), "/api/splats?variant=baseline,t=0", "the toggle: {title}");
    let avatars = avatars();
    assert_eq!(field(title, "count"), avatars[0].1.len().to_string());
    assert!(field(title, "comparison").parse::<u32>().unwrap() > 0, "comparison.png shown: {title}");
    assert!(field(title, "rows").parse::<u32>().unwrap() >= 7, "metrics table: {title}");

    let shot = run.with_file_name("view.png");
    chromium(&format!("http://127.0.0.1:{}/", server.port), &[format!("--screenshot={}", shot.display())]);
    let shot = image::open(&shot).expect("a screenshot").to_rgb8();
    // The layout of style.css: a 48-px header, the canvas, a 380-px panel with a 1-px border on the right.
    let (x0, y0, w, h) = (0, HEADER, WINDOW.0 - PANEL, WINDOW.1 - HEADER);
    assert_eq!((shot.width(), shot.height()), WINDOW);
    let near = |p: [u8; 3], q: [u8; 3]| (0..3).all(|k| p[k].abs_diff(q[k]) <= 2);
    assert!(near(shot.get_pixel(w / 2, HEADER - 1).0, [0x1d, 0x23, 0x29]), "the header ends above the canvas");
    assert!(near(shot.get_pixel(w, WINDOW.1 / 2).0, [0xd0, 0xd5, 0xda]), "the panel's border right of the canvas");
    // The hint line at the canvas's foot is text, not avatar.
    let h_compared = h - 24;
    // The project's renderer, from the page's camera, on the DC colours the page draws.
    let final_avatar = &avatars[1].1;
    let frame = &avatar_frames(final_avatar)[0];
    let g = posed_cloud(final_avatar, frame, 0).into_gaussian_cloud().to_gaussians(&Device::flex());
    let v = |s: &str| Vec3::from_slice(&numbers(field(title, s)));
    let fovy: f32 = field(title, "fovy").parse().unwrap();
    let f = h as f32 / 2.0 / (fovy / 2.0).tan();
    let cam = Camera::look_at(v("eye"), v("target"), Vec3::Y, w, h, f, f);
    let run_info = OpenRun::open(run).unwrap();
    let bg = run_info.background();
    let opts = RenderOptions { sh_degree: 0, ..run_info.render_options() };
    let ours = render(&g, &cam, Tensor::<1>::from_floats(bg, &Device::flex()), &opts, None);
    let ours = ours.rgb.try_into_vec_as::<f32>().unwrap();
    let (mut both, mut either, mut abs_diff) = (0usize, 0usize, 0.0f64);
    for y in 0..h_compared {
        for x in 0..w {
            let p = shot.get_pixel(x0 + x, y0 + y).0.map(|c| c as f32 / 255.0);
            let o = &ours[3 * (y * w + x) as usize..][..3];
            let differs = |c: &[f32]| (0..3).any(|k| (c[k] - bg[k]).abs() > 0.1);
            let (a, b) = (differs(&p), differs(o));
            both += (a && b) as usize;
            either += (a || b) as usize;
            abs_diff += (0..3).map(|k| (p[k] - o[k].clamp(0.0, 1.0)).abs() as f64).sum::<f64>();
        }
    }
    let area = (w * h_compared) as usize;
    let iou = both as f64 / either.max(1) as f64;
    let mean_diff = abs_diff / (3 * area) as f64;
    eprintln!(
        "canvas {w}x{h}: avatar on {:.1} % of it, IoU {iou:.3} with our renderer, mean |Δ| {mean_diff:.4}",
        100.0 * either as f64 / area as f64
    );
    assert!(either as f64 > 0.02 * area as f64, "the canvas shows (almost) nothing");
    assert!(iou > 0.85, "the canvas's silhouette differs from the renderer's: IoU {iou}");
    assert!(mean_diff < 0.03, "the canvas's colours differ from the renderer's: {mean_diff}");
}
