//! The VLM judge without a network: judge packets written from synthetic images (checked against `sha256sum` and the
//! decoded data URLs), scores of hand-written responses against hand-computed numbers, schema validation errors
//! that name the file, and the real binary talking to a mock OpenAI-compatible server on 127.0.0.1 (request bodies,
//! the Authorization header, repeats, a timeout, HTTP errors, malformed answers, a missing key).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use avatarback::metrics::judge::{
    judge_label, score::is_gpt4o, score_packet, write_packet, JudgeError, PacketInputs, RenderParams,
};
use base64::Engine;
use image::{Rgb, RgbImage};
use serde_json::{json, Value};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");
const VIEWS: [u32; 3] = [135, 180, 225];

// ---------------------------------------------------------------------------------------------------------------
// Packets from synthetic images

/// A 64×64 gradient with a tint, so every image (and its PNG) differs.
fn gradient(tint: [u8; 3]) -> RgbImage {
    RgbImage::from_fn(64, 64, |x, y| {
        Rgb([tint[0].wrapping_add(x as u8 * 3), tint[1].wrapping_add(y as u8 * 2), tint[2]])
    })
}

fn inputs(model: &str) -> PacketInputs {
    PacketInputs {
        subject: "synthetic-subject".into(),
        front_ref: gradient([200, 150, 120]),
        views: vec![(225, gradient([10, 20, 30])), (135, gradient([40, 50, 60])), (180, gradient([70, 80, 90]))],
        render: RenderParams {
            width: 64,
            height: 64,
            background: [1.0, 1.0, 1.0],
            camera_distance: 2.7,
            extra: serde_json::Map::new(),
        },
        model: model.into(),
        seed: 7,
        code_version: "avatarback 0.1.0 test".into(),
    }
}

fn packet(root: &Path, name: &str, model: &str) -> PathBuf {
    let dir = root.join(name);
    write_packet(&dir, &inputs(model)).expect("write packet");
    dir
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// SHA-256 by the system's `sha256sum`, independent of the crate's hashing.
fn sha256sum(path: &Path) -> String {
    let out = Command::new("sha256sum").arg(path).output().expect("sha256sum");
    String::from_utf8(out.stdout).unwrap().split_whitespace().next().unwrap().to_string()
}

/// The bytes behind a `data:image/png;base64,` URL.
fn data_url_bytes(url: &str) -> Vec<u8> {
    let b64 = url.strip_prefix("data:image/png;base64,").unwrap_or_else(|| panic!("not a PNG data URL: {url:.40}"));
    base64::engine::general_purpose::STANDARD.decode(b64).unwrap()
}

/// Whether the keys first appear in `text` (as `"key":`) in this order: the order a strict-mode judge answers in.
fn keys_in_order(text: &str, keys: &[&str]) -> bool {
    let at: Vec<Option<usize>> = keys.iter().map(|k| text.find(&format!("\"{k}\":"))).collect();
    at.iter().all(Option::is_some) && at.windows(2).all(|w| w[0] < w[1])
}

const ANSWER_ORDER: [&str; 8] =
    ["view", "scores", "clarity", "structural_integrity", "texture_quality", "color_lighting", "overall", "rationale"];

/// Checks one request body against the packet's files: rubric, two images, schema, sampling settings.
fn check_request(dir: &Path, az: u32, body: &Value, model: &str) {
    assert_eq!(body["model"], model);
    assert_eq!(body["temperature"], 0);
    assert_eq!(body["seed"], 7);
    let messages = body["messages"].as_array().unwrap();
    assert_eq!(messages.len(), 2);
    assert_eq!(messages[0]["role"], "system");
    assert_eq!(messages[0]["content"].as_str().unwrap(), std::fs::read_to_string(dir.join("rubric.md")).unwrap());
    let parts = messages[1]["content"].as_array().unwrap();
    assert_eq!(parts.len(), 3, "text + front reference + one render");
    assert!(parts[0]["text"].as_str().unwrap().contains(&format!("azimuth {az}°")));
    let images: Vec<Vec<u8>> = parts[1..]
        .iter()
        .map(|p| {
            assert_eq!(p["type"], "image_url");
            assert_eq!(p["image_url"]["detail"], "high");
            data_url_bytes(p["image_url"]["url"].as_str().unwrap())
        })
        .collect();
    assert_eq!(images[0], std::fs::read(dir.join("front_ref.png")).unwrap());
    assert_eq!(images[1], std::fs::read(dir.join(format!("view_{az}.png"))).unwrap());
    let rf = &body["response_format"];
    assert_eq!(rf["type"], "json_schema");
    assert_eq!(rf["json_schema"]["strict"], true);
    assert_eq!(rf["json_schema"]["schema"], read_json(&dir.join("schema.json")));
}

#[test]
fn packet_holds_images_rubric_schema_requests_and_hashes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o-2024-08-06");
    let mut names: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let expected = [
        "README.md",
        "front_ref.png",
        "manifest.json",
        "request_135.json",
        "request_180.json",
        "request_225.json",
        "rubric.md",
        "schema.json",
        "view_135.png",
        "view_180.png",
        "view_225.png",
    ];
    assert_eq!(names, expected);
    let siblings: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(siblings, vec![std::ffi::OsString::from("p")], "no temporary folder left beside the packet");

    // The PNGs decode to the exact input pixels.
    let src = inputs("x");
    assert_eq!(image::open(dir.join("front_ref.png")).unwrap().to_rgb8(), src.front_ref);
    for (az, img) in &src.views {
        assert_eq!(&image::open(dir.join(format!("view_{az}.png"))).unwrap().to_rgb8(), img, "view {az}");
    }

    // The manifest: hashes agree with sha256sum, weights and parameters as given.
    let m = read_json(&dir.join("manifest.json"));
    assert_eq!(m["front_ref"]["sha256"], sha256sum(&dir.join("front_ref.png")));
    for az in VIEWS {
        let key = az.to_string();
        assert_eq!(m["views"][&key]["sha256"], sha256sum(&dir.join(format!("view_{az}.png"))));
        assert_eq!(m["requests"][&key]["sha256"], sha256sum(&dir.join(format!("request_{az}.json"))));
    }
    assert_eq!(m["rubric"]["sha256"], sha256sum(&dir.join("rubric.md")));
    assert_eq!(m["schema"]["sha256"], sha256sum(&dir.join("schema.json")));
    assert_eq!(m["view_weights"], json!({"135": 0.25, "180": 0.5, "225": 0.25}));
    assert_eq!(m["render"], json!({"width": 64, "height": 64, "background": [1.0, 1.0, 1.0], "camera_distance": 2.7}));
    assert_eq!(m["code_version"], "avatarback 0.1.0 test");
    assert_eq!(m["model"], "gpt-4o-2024-08-06");

    // The rubric: five criteria as questions, an integer 1-10 scale with anchors, JSON only.
    let rubric = std::fs::read_to_string(dir.join("rubric.md")).unwrap();
    for key in ["clarity", "structural_integrity", "texture_quality", "color_lighting", "overall"] {
        assert!(rubric.contains(&format!("`{key}`")), "rubric lacks {key}");
    }
    assert_eq!(rubric.matches('?').count(), 10, "two questions per criterion, as in Table S2");
    for band in ["1–2", "3–4", "5–6", "7–8", "9–10"] {
        assert!(rubric.contains(&format!("| {band} |")), "rubric lacks the {band} anchor");
    }
    assert!(rubric.contains("one JSON object and nothing else"));

    // The schema: all fields required, nothing else allowed, integer scores 1..10, the three views.
    let schema = read_json(&dir.join("schema.json"));
    assert_eq!(schema["required"], json!(["view", "scores", "rationale"]));
    assert_eq!(schema["additionalProperties"], false);
    assert_eq!(schema["properties"]["view"]["enum"], json!([135, 180, 225]));
    let scores = &schema["properties"]["scores"];
    assert_eq!(scores["additionalProperties"], false);
    assert_eq!(
        scores["required"],
        json!(["clarity", "structural_integrity", "texture_quality", "color_lighting", "overall"])
    );
    for (_, s) in scores["properties"].as_object().unwrap() {
        assert_eq!(s["type"], "integer");
        assert_eq!(s["enum"], json!([1, 2, 3, 4, 5, 6, 7, 8, 9, 10]));
    }
    assert_eq!(schema["properties"]["rationale"]["type"], "string");
    let schema_text = std::fs::read_to_string(dir.join("schema.json")).unwrap();
    assert!(keys_in_order(&schema_text, &ANSWER_ORDER), "schema properties out of order:\n{schema_text}");

    // One request per view: the reference and that view.
    for az in VIEWS {
        let path = dir.join(format!("request_{az}.json"));
        check_request(&dir, az, &read_json(&path), "gpt-4o-2024-08-06");
        assert!(std::fs::read_to_string(&path).unwrap().starts_with("{\n  \"model\": \"gpt-4o-2024-08-06\","));
        assert!(keys_in_order(&std::fs::read_to_string(&path).unwrap(), &ANSWER_ORDER), "{az}: schema out of order");
    }
}

#[test]
fn packet_writer_rejects_bad_inputs_and_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let mut missing = inputs("m");
    missing.views.retain(|(az, _)| *az != 225);
    let mut resized = inputs("m");
    resized.views[0].1 = RgbImage::new(32, 64);
    let mut twice = inputs("m");
    twice.views[0].0 = 180;
    for (what, bad, says) in [
        ("missing view", missing, "135, 180 and 225"),
        ("wrong size", resized, "32x64"),
        ("twice", twice, "[135, 180, 180]"),
    ] {
        let err = write_packet(&tmp.path().join("p"), &bad).expect_err(what);
        assert!(matches!(err, JudgeError::Inputs(_)), "{what}: {err}");
        assert!(err.to_string().contains(says), "{what}: {err}");
    }
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0, "nothing written");

    // A folder that is not a packet is never replaced.
    let foreign = tmp.path().join("notes");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("keep.txt"), "mine").unwrap();
    let err = write_packet(&foreign, &inputs("m")).unwrap_err();
    assert!(err.to_string().contains("not a judge packet"), "{err}");
    assert_eq!(std::fs::read_to_string(foreign.join("keep.txt")).unwrap(), "mine");
}

// ---------------------------------------------------------------------------------------------------------------
// Responses written by hand

/// A raw chat-completions response whose content is `content`.
fn chat_response(model: &str, fingerprint: Option<&str>, content: &str) -> String {
    json!({
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": 1_700_000_000,
        "model": model,
        "system_fingerprint": fingerprint,
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content, "refusal": null},
                     "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 1000, "completion_tokens": 60, "total_tokens": 1060}
    })
    .to_string()
}

/// A valid answer for `view` with the five scores in Table S2 order.
fn answer(view: u32, s: [u8; 5]) -> String {
    json!({
        "view": view,
        "scores": {"clarity": s[0], "structural_integrity": s[1], "texture_quality": s[2], "color_lighting": s[3],
                   "overall": s[4]},
        "rationale": format!("test answer for {view}")
    })
    .to_string()
}

/// The scores of repeat `k` at `view` used by the arithmetic tests.
fn table(k: usize, view: u32) -> [u8; 5] {
    match (k, view) {
        (0, 180) => [8, 7, 6, 9, 8],
        (0, 135) => [6, 6, 5, 7, 6],
        (0, 225) => [7, 8, 7, 7, 7],
        (1, 180) => [9; 5],
        (1, 135) => [8; 5],
        (1, 225) => [7; 5],
        (2, 180) => [5; 5],
        (2, 135) => [6; 5],
        (2, 225) => [4; 5],
        _ => unreachable!(),
    }
}

fn drop_responses(dir: &Path, repeats: usize, model: &str) {
    let responses = dir.join("responses");
    std::fs::create_dir_all(&responses).unwrap();
    for k in 0..repeats {
        for az in VIEWS {
            let text = chat_response(model, Some(&format!("fp_{k}")), &answer(az, table(k, az)));
            std::fs::write(responses.join(format!("r{k}_view{az}.json")), text).unwrap();
        }
    }
}

fn close(got: f64, want: f64, what: &str) {
    assert!((got - want).abs() < 1e-9, "{what}: {got} vs {want}");
}

#[test]
fn weighted_score_matches_hand_computed_numbers() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o-2024-08-06");
    drop_responses(&dir, 1, "gpt-4o-2024-08-06");
    let s = score_packet(&dir).unwrap();
    // S180 = 38/5 = 7.6, S135 = 30/5 = 6.0, S225 = 36/5 = 7.2; S = 0.5·7.6 + 0.25·6.0 + 0.25·7.2 = 7.1.
    close(s.per_view.v180.mean, 7.6, "S180");
    close(s.per_view.v135.mean, 6.0, "S135");
    close(s.per_view.v225.mean, 7.2, "S225");
    close(s.score.mean, 7.1, "S");
    assert_eq!(s.score.std, None, "no spread from one repeat");
    // Per criterion, 0.5·x180 + 0.25·x135 + 0.25·x225.
    close(s.per_criterion.clarity.mean, 7.25, "clarity");
    close(s.per_criterion.structural_integrity.mean, 7.0, "structure");
    close(s.per_criterion.texture_quality.mean, 6.0, "texture");
    close(s.per_criterion.color_lighting.mean, 8.0, "colour");
    close(s.per_criterion.overall.mean, 7.25, "overall");
    assert_eq!(s.label, "GPT-4o score");
    assert!(s.gpt4o);
    assert_eq!(s.judge_model, "gpt-4o-2024-08-06");
    assert_eq!(s.system_fingerprints, vec!["fp_0".to_string()]);

    let file = read_json(&dir.join("score.json"));
    assert_eq!(file["label"], "GPT-4o score");
    close(file["score"]["mean"].as_f64().unwrap(), 7.1, "score.json S");
    assert_eq!(file["runs"][0]["answers"]["180"]["scores"]["color_lighting"], 9);
    assert_eq!(file["runs"][0]["answers"]["180"]["file"], "responses/r0_view180.json");
}

#[test]
fn repeats_report_mean_and_sample_std() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o");
    drop_responses(&dir, 3, "gpt-4o-2024-08-06");
    let s = score_packet(&dir).unwrap();
    assert_eq!(s.repeats, 3);
    // Per repeat S = 7.1, 8.25, 5.0 (hand-computed); mean and n−1 standard deviation by Python's statistics module.
    close(s.runs[1].score, 8.25, "S of repeat 1");
    close(s.runs[2].score, 5.0, "S of repeat 2");
    close(s.score.mean, 6.783333333333333, "mean S");
    close(s.score.std.unwrap(), 1.6479785597310825, "std S");
    close(s.per_view.v180.mean, 7.2, "mean S180");
    close(s.per_view.v180.std.unwrap(), 2.029778313018444, "std S180");
    close(s.per_view.v135.std.unwrap(), 1.1547005383792515, "std S135");
    close(s.per_view.v225.mean, 6.066666666666666, "mean S225");
    close(s.per_criterion.clarity.mean, 6.833333333333333, "mean clarity");
    close(s.per_criterion.clarity.std.unwrap(), 1.6645820296198481, "std clarity");
    assert_eq!(s.system_fingerprints, vec!["fp_0", "fp_1", "fp_2"]);
}

#[test]
fn non_gpt4o_judges_are_named_for_what_they_are() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o-2024-08-06");
    drop_responses(&dir, 1, "Qwen/Qwen2.5-VL-7B-Instruct");
    let s = score_packet(&dir).unwrap();
    assert_eq!(s.label, "VLM-judge score (model Qwen/Qwen2.5-VL-7B-Instruct)");
    assert!(!s.gpt4o);
    assert_eq!(s.requested_model, "gpt-4o-2024-08-06", "what was asked for is kept apart from who answered");
    assert_eq!(read_json(&dir.join("score.json"))["label"], "VLM-judge score (model Qwen/Qwen2.5-VL-7B-Instruct)");
    for id in ["gpt-4o", "gpt-4o-2024-08-06", "gpt-4o-2024-11-20"] {
        assert!(is_gpt4o(id), "{id}");
        assert_eq!(judge_label(id), "GPT-4o score");
    }
    for id in ["gpt-4o-mini", "gpt-4o-mini-2024-07-18", "gpt-4", "chatgpt-4o-latest", "llava", "gpt-4o-2024-8-6"] {
        assert!(!is_gpt4o(id), "{id}");
        assert_eq!(judge_label(id), format!("VLM-judge score (model {id})"));
    }
}

#[test]
fn bad_responses_are_rejected_naming_the_file_and_the_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let good = |az: u32| chat_response("gpt-4o", None, &answer(az, [7; 5]));
    let with_scores = |scores: Value| {
        let a = json!({"view": 180, "scores": scores, "rationale": "r"});
        chat_response("gpt-4o", None, &a.to_string())
    };
    let all = |v: Value| json!({"clarity": v, "structural_integrity": 7, "texture_quality": 7, "color_lighting": 7, "overall": 7});
    let cases: Vec<(&str, String, &str)> = vec![
        ("malformed JSON", "{\"model\": \"gpt-4o\", \"choices\": [".into(), "malformed JSON"),
        ("answer not JSON", chat_response("gpt-4o", None, "Sure! I'd give it a 7."), "not JSON"),
        ("missing field", chat_response("gpt-4o", None, r#"{"view": 180, "scores": {}}"#), "missing field `clarity`"),
        (
            "missing rationale",
            chat_response("gpt-4o", None, &json!({"view": 180, "scores": all(json!(7))}).to_string()),
            "missing field `rationale`",
        ),
        ("out of range", with_scores(all(json!(11))), "scores.clarity is 11, outside 1..10"),
        ("zero", with_scores(all(json!(0))), "scores.clarity is 0, outside 1..10"),
        ("fraction", with_scores(all(json!(7.5))), "scores.clarity is 7.5, not an integer"),
        ("string", with_scores(all(json!("7"))), "not an integer"),
        ("wrong view", chat_response("gpt-4o", None, &answer(135, [7; 5])), "wrong view: the answer says 135"),
        (
            "extra field",
            chat_response(
                "gpt-4o",
                None,
                &json!({"view": 180, "scores": all(json!(7)), "rationale": "r", "x": 1}).to_string(),
            ),
            "unexpected field `x`",
        ),
        ("no model", good(180).replace("\"model\":\"gpt-4o\",", ""), "missing field `model`"),
        (
            "refusal",
            json!({"model": "gpt-4o", "choices": [{"message": {"content": null, "refusal": "I can't"}}]}).to_string(),
            "refused",
        ),
        ("cut off", good(180).replace("\"stop\"", "\"length\""), "cut off"),
        ("mixed judges", chat_response("llava-1.6", None, &answer(180, [7; 5])), "one score, one judge"),
    ];
    for (i, (what, bad180, says)) in cases.into_iter().enumerate() {
        let dir = packet(tmp.path(), &format!("p{i}"), "gpt-4o");
        std::fs::create_dir(dir.join("responses")).unwrap();
        for az in VIEWS {
            let text = if az == 180 { bad180.clone() } else { good(az) };
            std::fs::write(dir.join(format!("responses/r0_view{az}.json")), text).unwrap();
        }
        std::fs::write(dir.join("score.json"), "{\"stale\": true}").unwrap();
        let err = score_packet(&dir).expect_err(what).to_string();
        assert!(err.contains("r0_view180.json"), "{what}: `{err}` does not name the file");
        assert!(err.contains(says), "{what}: `{err}` does not say `{says}`");
        assert!(!dir.join("score.json").exists(), "{what}: a stale score.json survived a failed scoring");
    }

    // An incomplete repeat, a stray file, and no responses at all.
    let dir = packet(tmp.path(), "incomplete", "gpt-4o");
    drop_responses(&dir, 2, "gpt-4o");
    std::fs::remove_file(dir.join("responses/r1_view225.json")).unwrap();
    let err = score_packet(&dir).unwrap_err().to_string();
    assert!(err.contains("r1_view225.json") && err.contains("missing"), "{err}");
    std::fs::write(dir.join("responses/r1_view225.json"), good(225)).unwrap();
    std::fs::write(dir.join("responses/response.json"), good(180)).unwrap();
    let err = score_packet(&dir).unwrap_err().to_string();
    assert!(err.contains("response.json") && err.contains("unexpected file"), "{err}");
    let err = score_packet(&packet(tmp.path(), "empty", "gpt-4o")).unwrap_err().to_string();
    assert!(err.contains("no responses"), "{err}");

    // A render changed after the packet was written.
    let dir = packet(tmp.path(), "tampered", "gpt-4o");
    drop_responses(&dir, 1, "gpt-4o");
    gradient([1, 2, 3]).save(dir.join("view_180.png")).unwrap();
    let err = score_packet(&dir).unwrap_err().to_string();
    assert!(err.contains("view_180.png") && err.contains("SHA-256"), "{err}");
}

// ---------------------------------------------------------------------------------------------------------------
// The binary against a mock OpenAI-compatible server

/// One request the mock received.
#[derive(Debug, Clone)]
struct Seen {
    request_line: String,
    headers: BTreeMap<String, String>,
    raw: String,
    body: Value,
}

/// How the mock answers a request for `view`, the `nth` time that view is asked: (HTTP status, body).
type Reply = Box<dyn Fn(u32, usize) -> (u16, String) + Send>;

/// A minimal HTTP/1.1 server on 127.0.0.1:0, one request per connection; `None` for `reply` never answers.
struct Mock {
    base: String,
    seen: Arc<Mutex<Vec<Seen>>>,
}

impl Mock {
    fn start(reply: Option<Reply>) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let base = format!("http://{}/v1", listener.local_addr().unwrap());
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = Arc::clone(&seen);
        std::thread::spawn(move || {
            let mut asked: BTreeMap<u32, usize> = BTreeMap::new();
            for stream in listener.incoming() {
                let Ok(mut stream) = stream else { continue };
                let Some(request) = read_request(&mut stream) else { continue };
                let view = view_of(&request.body);
                log.lock().unwrap().push(request);
                let Some(reply) = &reply else {
                    std::thread::sleep(Duration::from_secs(60));
                    continue;
                };
                let nth = asked.entry(view).or_default();
                let (status, body) = reply(view, *nth);
                *nth += 1;
                let head = format!(
                    "HTTP/1.1 {status} X\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                    body.len()
                );
                let _ = stream.write_all(head.as_bytes()).and_then(|_| stream.write_all(body.as_bytes()));
            }
        });
        Mock { base, seen }
    }

    fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }
}

/// Reads one request: request line, headers (lower-cased names), a Content-Length body parsed as JSON.
fn read_request(stream: &mut std::net::TcpStream) -> Option<Seen> {
    let mut reader = BufReader::new(stream.try_clone().ok()?);
    let mut request_line = String::new();
    reader.read_line(&mut request_line).ok()?;
    let mut headers = BTreeMap::new();
    loop {
        let mut line = String::new();
        reader.read_line(&mut line).ok()?;
        let line = line.trim_end();
        if line.is_empty() {
            break;
        }
        let (k, v) = line.split_once(':')?;
        headers.insert(k.trim().to_lowercase(), v.trim().to_string());
    }
    let len: usize = headers.get("content-length")?.parse().ok()?;
    let mut body = vec![0; len];
    reader.read_exact(&mut body).ok()?;
    let raw = String::from_utf8(body).ok()?;
    Some(Seen { request_line: request_line.trim_end().into(), headers, body: serde_json::from_str(&raw).ok()?, raw })
}

/// The view a request asks about, from its prompt text.
fn view_of(body: &Value) -> u32 {
    let text = body["messages"][1]["content"][0]["text"].as_str().unwrap_or_default();
    VIEWS.into_iter().find(|az| text.contains(&format!("azimuth {az}°"))).unwrap_or(0)
}

/// The binary with a clean environment: no key, no base URL, no proxy (plus `env`).
fn judge(args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String, String) {
    let mut cmd = Command::new(BIN);
    cmd.arg("judge").args(args);
    for var in ["OPENAI_API_KEY", "AVATARBACK_JUDGE_API_KEY", "OPENAI_BASE_URL", "NO_PROXY", "no_proxy"] {
        cmd.env_remove(var);
    }
    for var in ["http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"] {
        cmd.env_remove(var);
    }
    cmd.envs(env.iter().copied());
    let out = cmd.output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

/// Asserts a failed run: non-zero exit, one `error:` line saying `says`, no panic.
fn fails(what: &str, (code, _, err): &(Option<i32>, String, String), says: &[&str]) {
    assert!(matches!(code, Some(c) if *c != 0), "{what}: exit {code:?}, stderr {err}");
    assert!(!err.contains("panicked"), "{what}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: not one line:\n{err}");
    assert!(err.starts_with("error: "), "{what}: {err}");
    for s in says {
        assert!(err.contains(s), "{what}: `{err}` does not say `{s}`");
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn send_posts_one_request_per_view_and_scores_the_repeats() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o-2024-08-06");
    let mock = Mock::start(Some(Box::new(|view, nth| {
        (200, chat_response("gpt-4o-2024-08-06", Some("fp_mock"), &answer(view, table(nth, view))))
    })));
    let out = judge(
        &["send", "--packets", s(&dir), "--endpoint", &mock.base, "--repeats", "2"],
        &[("OPENAI_API_KEY", "sk-test")],
    );
    assert_eq!(out.0, Some(0), "stderr: {}", out.2);
    assert!(out.1.contains("GPT-4o score S = 7.675 ± 0.813 (R = 2"), "stdout: {}", out.1);

    let seen = mock.seen();
    assert_eq!(seen.len(), 6, "3 views × 2 repeats");
    for (i, req) in seen.iter().enumerate() {
        let az = VIEWS[i % 3];
        assert_eq!(req.request_line, "POST /v1/chat/completions HTTP/1.1");
        assert_eq!(req.headers["authorization"], "Bearer sk-test");
        assert!(req.headers["content-type"].starts_with("application/json"));
        check_request(&dir, az, &req.body, "gpt-4o-2024-08-06");
        let stored = std::fs::read_to_string(dir.join(format!("request_{az}.json"))).unwrap();
        assert_eq!(req.raw, stored, "the stored body goes out byte for byte");
    }
    for k in 0..2 {
        for az in VIEWS {
            let r = read_json(&dir.join(format!("responses/r{k}_view{az}.json")));
            assert_eq!(r["system_fingerprint"], "fp_mock");
        }
    }
    // Repeat S = 7.1 and 8.25 (hand-computed); mean 7.675, n−1 std 1.15/√2.
    let score = read_json(&dir.join("score.json"));
    close(score["score"]["mean"].as_f64().unwrap(), 7.675, "mean S");
    close(score["score"]["std"].as_f64().unwrap(), 0.8131727983645299, "std S");
    assert_eq!(score["system_fingerprints"], json!(["fp_mock"]));
    assert_eq!(score["label"], "GPT-4o score");

    // Another model on a local server: the body names it, the score is labelled with what answered.
    let local = Mock::start(Some(Box::new(|view, _| {
        (200, chat_response("llava-hf/llava-1.5-7b-hf", None, &answer(view, [6; 5])))
    })));
    let args = ["send", "--packets", s(&dir), "--model", "llava-hf/llava-1.5-7b-hf", "--timeout-s", "30"];
    let out = judge(&args, &[("AVATARBACK_JUDGE_API_KEY", "local"), ("OPENAI_BASE_URL", &local.base)]);
    assert_eq!(out.0, Some(0), "stderr: {}", out.2);
    assert!(out.1.contains("VLM-judge score (model llava-hf/llava-1.5-7b-hf) S = 6.000 (R = 1"), "stdout: {}", out.1);
    let seen = local.seen();
    assert_eq!(seen.len(), 3);
    for (req, az) in seen.iter().zip(VIEWS) {
        check_request(&dir, az, &req.body, "llava-hf/llava-1.5-7b-hf");
        assert!(keys_in_order(&req.raw, &ANSWER_ORDER), "the model override kept the schema's order");
        assert_eq!(req.headers["authorization"], "Bearer local");
    }
    assert!(!dir.join("responses/r1_view180.json").exists(), "the old repeats were replaced, not mixed in");
    assert_eq!(read_json(&dir.join("score.json"))["gpt4o"], false);

    // `judge score` rescores offline and agrees.
    let out = judge(&["score", "--packets", s(&dir)], &[]);
    assert_eq!(out.0, Some(0), "stderr: {}", out.2);
    assert!(out.1.contains("VLM-judge score (model llava-hf/llava-1.5-7b-hf) S = 6.000"), "stdout: {}", out.1);
}

#[test]
fn send_without_a_key_does_not_run_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o");
    let mock = Mock::start(Some(Box::new(|view, _| (200, chat_response("gpt-4o", None, &answer(view, [9; 5]))))));
    for empty in [None, Some("")] {
        let env: Vec<(&str, &str)> = empty.map(|e| vec![("OPENAI_API_KEY", e)]).unwrap_or_default();
        let out = judge(&["send", "--packets", s(&dir), "--endpoint", &mock.base], &env);
        fails("no key", &out, &["judge not run: no API key", "OPENAI_API_KEY"]);
    }
    assert!(mock.seen().is_empty(), "nothing was sent");
    assert!(!dir.join("score.json").exists() && !dir.join("responses").exists(), "no score without a judge");
}

#[test]
fn send_times_out_with_one_clear_line() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o");
    let mock = Mock::start(None);
    let start = Instant::now();
    let out = judge(
        &["send", "--packets", s(&dir), "--endpoint", &mock.base, "--timeout-s", "1"],
        &[("OPENAI_API_KEY", "k")],
    );
    let took = start.elapsed();
    fails("timeout", &out, &["timed out after 1 s", "view 135 repeat 0"]);
    assert!(took < Duration::from_secs(15), "the timeout took {took:?}");
    assert_eq!(mock.seen().len(), 1, "the request reached the server");
    assert!(!dir.join("score.json").exists() && !dir.join("responses").exists());
}

#[test]
fn send_reports_http_errors_and_malformed_answers() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o");
    let key = [("OPENAI_API_KEY", "sk-wrong")];

    let denied = Mock::start(Some(Box::new(|_, _| {
        (401, json!({"error": {"message": "Incorrect API key provided", "type": "invalid_request_error"}}).to_string())
    })));
    let out = judge(&["send", "--packets", s(&dir), "--endpoint", &denied.base], &key);
    fails("401", &out, &["HTTP 401", "Incorrect API key provided", "view 135"]);

    // The second view's answer is prose, not the schema's JSON: the run stops there and keeps nothing.
    let chatty = Mock::start(Some(Box::new(|view, _| {
        let content =
            if view == 180 { "The back of the head looks great, 8/10.".to_string() } else { answer(view, [7; 5]) };
        (200, chat_response("gpt-4o", None, &content))
    })));
    let out = judge(&["send", "--packets", s(&dir), "--endpoint", &chatty.base], &key);
    fails("malformed", &out, &["malformed", "view 180 repeat 0", "not JSON"]);
    assert_eq!(chatty.seen().len(), 2, "no request after the bad answer");

    // Nothing listens: a connection error.
    let closed = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let out = judge(&["send", "--packets", s(&dir), "--endpoint", &format!("http://{closed}/v1")], &key);
    fails("refused", &out, &["failed"]);

    assert!(!dir.join("score.json").exists() && !dir.join("responses").exists(), "no partial responses, no score");
    let out = judge(&["send", "--packets", s(&dir), "--repeats", "0"], &key);
    assert_eq!(out.0, Some(2), "{}", out.2);
}

#[test]
fn score_rejects_a_bad_response_file_with_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = packet(tmp.path(), "p", "gpt-4o");
    drop_responses(&dir, 1, "gpt-4o-2024-05-13");
    let out = judge(&["score", "--packets", s(&dir)], &[]);
    assert_eq!(out.0, Some(0), "stderr: {}", out.2);
    assert!(out.1.contains("GPT-4o score S = 7.100 (R = 1, judge gpt-4o-2024-05-13)"), "stdout: {}", out.1);

    std::fs::write(
        dir.join("responses/r0_view225.json"),
        chat_response("gpt-4o", None, &answer(225, [7, 7, 12, 7, 7])),
    )
    .unwrap();
    let out = judge(&["score", "--packets", s(&dir)], &[]);
    fails("out of range", &out, &["r0_view225.json", "scores.texture_quality is 12, outside 1..10"]);
    assert_eq!(out.0, Some(2));
    assert!(!dir.join("score.json").exists(), "the earlier score went with the responses it came from");
}
