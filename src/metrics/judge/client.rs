//! The optional client: posts a packet's requests to an OpenAI-compatible `/chat/completions` endpoint, keeps the
//! raw responses in `responses/`, then scores them.
//!
//! Blocking `ureq` over rustls (ring provider; the proxy variables of the environment are honoured). Base URL from
//! the caller or `OPENAI_BASE_URL` (default `https://api.openai.com/v1`); key from `AVATARBACK_JUDGE_API_KEY` or
//! `OPENAI_API_KEY`. Without a key nothing is sent and no score exists ([`JudgeError::NoApiKey`]). Every answer is
//! validated as it arrives, so a bad one stops the run before more requests are paid for; `responses/` is replaced
//! only when all R × 3 answers are in and valid, so a failed run leaves the packet as it was.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use serde_json::Value;

use super::answer::parse_response;
use super::packet::{read_packet, response_name, Packet, RESPONSES_DIR};
use super::schema::truncate;
use super::score::{score_packet, PacketScore};
use super::views::{Views, VIEWS};
use super::JudgeError;

/// The base URL when neither the caller nor `OPENAI_BASE_URL` gives one.
pub const DEFAULT_BASE_URL: &str = "https://api.openai.com/v1";

/// Where and how to ask the judge.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// The API base, e.g. `https://api.openai.com/v1` or `http://localhost:8000/v1`; `/chat/completions` is appended.
    pub base_url: String,
    /// The bearer token.
    pub api_key: String,
    /// A model to request instead of the packet's.
    pub model: Option<String>,
    /// How many times each view is asked (R ≥ 1).
    pub repeats: usize,
    /// Limit for one request, connection to last byte.
    pub timeout: Duration,
}

impl ClientConfig {
    /// A configuration whose key and (unless `endpoint` is given) base URL come from the environment.
    pub fn from_env(
        endpoint: Option<&str>,
        model: Option<String>,
        repeats: usize,
        timeout: Duration,
    ) -> Result<Self, JudgeError> {
        let api_key = api_key_from_env().ok_or(JudgeError::NoApiKey)?;
        let base_url = match endpoint {
            Some(e) => e.to_string(),
            None => env_value("OPENAI_BASE_URL").unwrap_or_else(|| DEFAULT_BASE_URL.to_string()),
        };
        Ok(Self { base_url, api_key, model, repeats, timeout })
    }

    /// `{base}/chat/completions`.
    pub fn chat_url(&self) -> String {
        format!("{}/chat/completions", self.base_url.trim_end_matches('/'))
    }
}

/// The API key: `AVATARBACK_JUDGE_API_KEY` when set, else `OPENAI_API_KEY` (empty values count as unset).
pub fn api_key_from_env() -> Option<String> {
    env_value("AVATARBACK_JUDGE_API_KEY").or_else(|| env_value("OPENAI_API_KEY"))
}

/// A non-empty environment variable.
fn env_value(name: &str) -> Option<String> {
    std::env::var(name).ok().filter(|v| !v.trim().is_empty())
}

/// Asks the judge for every view of the packet in `dir`, `cfg.repeats` times, stores the responses and scores them.
pub fn send_packet(dir: &Path, cfg: &ClientConfig) -> Result<PacketScore, JudgeError> {
    check_config(cfg)?;
    let packet = read_packet(dir)?;
    let bodies = Views::try_from_fn(|az| request_body(&packet, az, cfg.model.as_deref()))?;
    let agent = make_agent(cfg.timeout);
    let url = cfg.chat_url();
    let mut responses = Vec::with_capacity(cfg.repeats * VIEWS.len());
    for k in 0..cfg.repeats {
        for (az, body) in bodies.iter() {
            let what = format!("{} view {az} repeat {k}", dir.display());
            let text = post(&agent, &url, &cfg.api_key, body, &what, cfg.timeout)?;
            parse_response(&text, az).map_err(|msg| JudgeError::Answer { what, url: url.clone(), msg })?;
            responses.push((response_name(k, az), text));
        }
    }
    let out = dir.join(RESPONSES_DIR);
    crate::files::write_dir_atomically(&out, |tmp| {
        responses.iter().try_for_each(|(name, text)| crate::files::write_atomically(&tmp.join(name), text.as_bytes()))
    })
    .map_err(|e| JudgeError::write(&out, e))?;
    score_packet(dir)
}

/// Rejects a configuration that cannot run.
fn check_config(cfg: &ClientConfig) -> Result<(), JudgeError> {
    if cfg.api_key.trim().is_empty() {
        return Err(JudgeError::NoApiKey);
    }
    if cfg.repeats == 0 {
        return Err(JudgeError::Inputs("repeats must be at least 1".into()));
    }
    if !(cfg.base_url.starts_with("http://") || cfg.base_url.starts_with("https://")) {
        return Err(JudgeError::Inputs(format!("endpoint {:?} is not an http:// or https:// URL", cfg.base_url)));
    }
    if cfg.timeout.is_zero() {
        return Err(JudgeError::Inputs("the timeout must be positive".into()));
    }
    Ok(())
}

/// The request body of `azimuth` as stored, or with `model` swapped in when given.
///
/// The bytes go out as the file has them: re-serialising through `serde_json::Value` would sort the schema's
/// properties alphabetically, and a strict-mode judge writes its answer in schema order. A new model replaces the
/// leading `"model"` field that [`super::request::view_request`] writes; a hand-edited body without it is
/// re-serialised (same content, keys sorted).
fn request_body(packet: &Packet, azimuth: u32, model: Option<&str>) -> Result<Vec<u8>, JudgeError> {
    let path = packet.request_path(azimuth);
    let text = std::fs::read_to_string(&path).map_err(|e| JudgeError::file(&path, format!("cannot read: {e}")))?;
    let mut body: Value =
        serde_json::from_str(&text).map_err(|e| JudgeError::file(&path, format!("malformed JSON: {e}")))?;
    let Some(obj) = body.as_object_mut().filter(|o| o.get("messages").is_some_and(Value::is_array)) else {
        return Err(JudgeError::file(&path, "not a chat-completions body (no `messages` array)"));
    };
    let Some(model) = model else { return Ok(text.into_bytes()) };
    let quoted = |m: &str| serde_json::to_string(m).expect("a string serialises");
    if let Some(Value::String(old)) = obj.get("model") {
        let prefix = format!("{{\n  \"model\": {},", quoted(old));
        if let Some(rest) = text.strip_prefix(&prefix) {
            return Ok(format!("{{\n  \"model\": {},{rest}", quoted(model)).into_bytes());
        }
    }
    obj.insert("model".into(), Value::String(model.to_string()));
    Ok(serde_json::to_vec(&body).expect("a JSON value serialises"))
}

/// A blocking agent with the global `timeout`, rustls on ring, and HTTP error statuses returned as responses.
///
/// rustls 0.23.48 deprecates ring's provider because it lacks post-quantum key exchange; the alternative,
/// aws-lc-rs, needs a long C build on every machine, and classical TLS 1.2/1.3 is enough to post renders to a judge.
#[allow(deprecated)]
fn make_agent(timeout: Duration) -> ureq::Agent {
    let tls = ureq::tls::TlsConfig::builder()
        .provider(ureq::tls::TlsProvider::Rustls)
        .unversioned_rustls_crypto_provider(Arc::new(rustls::crypto::ring::default_provider()))
        .build();
    ureq::Agent::config_builder()
        .timeout_global(Some(timeout))
        .http_status_as_error(false)
        .tls_config(tls)
        .build()
        .new_agent()
}

/// Posts `body` and returns the response text of a 2xx answer.
fn post(
    agent: &ureq::Agent,
    url: &str,
    key: &str,
    body: &[u8],
    what: &str,
    timeout: Duration,
) -> Result<String, JudgeError> {
    let fail = |e: ureq::Error| transport_error(e, what, url, timeout);
    let mut response = agent
        .post(url)
        .header("Authorization", format!("Bearer {key}"))
        .header("Content-Type", "application/json")
        .send(body)
        .map_err(fail)?;
    let status = response.status();
    let text = response.body_mut().read_to_string().map_err(fail)?;
    if !status.is_success() {
        let msg = format!("HTTP {}: {}", status.as_u16(), server_message(&text));
        return Err(JudgeError::Http { what: what.into(), url: url.into(), msg });
    }
    Ok(text)
}

/// A transport failure as a timeout or an HTTP error.
fn transport_error(e: ureq::Error, what: &str, url: &str, timeout: Duration) -> JudgeError {
    let timed_out = match &e {
        ureq::Error::Timeout(_) => true,
        ureq::Error::Io(io) => io.kind() == std::io::ErrorKind::TimedOut,
        _ => false,
    };
    if timed_out {
        JudgeError::Timeout { what: what.into(), url: url.into(), seconds: timeout.as_secs_f64() }
    } else {
        JudgeError::Http { what: what.into(), url: url.into(), msg: crate::error::one_line(&e.to_string()) }
    }
}

/// The server's error message: OpenAI's `{"error": {"message": …}}`, else the start of the body.
fn server_message(text: &str) -> String {
    let parsed: Option<Value> = serde_json::from_str(text).ok();
    let message = parsed.as_ref().and_then(|v| v.pointer("/error/message")).and_then(Value::as_str);
    let raw = match message {
        Some(m) => m.to_string(),
        None if text.trim().is_empty() => "empty body".to_string(),
        None => text.to_string(),
    };
    truncate(&crate::error::one_line(&raw), 200)
}
