//! Reading one raw `/v1/chat/completions` response: the judge's returned model id, its `system_fingerprint`, and
//! the answer in `choices[0].message.content`, parsed as JSON and held to the schema ([`super::schema`]).
//!
//! A refusal, an answer cut off by the token limit, or content that is not the schema's JSON object is an error
//! that says which of these it is; the caller adds the file or request it came from.

use serde_json::Value;

use super::schema::{truncate, validate_answer, Answer};

/// One graded view as a response carried it.
#[derive(Debug, Clone, PartialEq)]
pub struct JudgedView {
    /// The validated answer.
    pub answer: Answer,
    /// The model id the server reports (`model`), e.g. `gpt-4o-2024-08-06`.
    pub model: String,
    /// The server's `system_fingerprint`, when it sends one.
    pub system_fingerprint: Option<String>,
}

/// Parses the raw response text of the request for `view`.
pub fn parse_response(text: &str, view: u32) -> Result<JudgedView, String> {
    let response: Value =
        serde_json::from_str(text).map_err(|e| format!("malformed JSON (not a chat-completions response): {e}"))?;
    if let Some(err) = response.get("error") {
        let msg = err.get("message").and_then(Value::as_str).unwrap_or("no message");
        return Err(format!("the server returned an error instead of an answer: {}", truncate(msg, 200)));
    }
    let model = match response.get("model") {
        Some(Value::String(m)) if !m.is_empty() => m.clone(),
        _ => return Err("missing field `model` (the judge's model id) in the response".into()),
    };
    let system_fingerprint = response.get("system_fingerprint").and_then(Value::as_str).map(str::to_string);
    let choice = response
        .get("choices")
        .and_then(Value::as_array)
        .and_then(|c| c.first())
        .ok_or("missing field `choices` (or it is empty) in the response")?;
    let message = choice.get("message").ok_or("missing field `choices[0].message` in the response")?;
    if let Some(refusal) = message.get("refusal").and_then(Value::as_str) {
        return Err(format!("the judge refused: {}", truncate(refusal, 200)));
    }
    if choice.get("finish_reason").and_then(Value::as_str) == Some("length") {
        return Err("the answer was cut off by the token limit (finish_reason \"length\")".into());
    }
    let Some(Value::String(content)) = message.get("content") else {
        return Err("missing field `choices[0].message.content` (the answer text) in the response".into());
    };
    let parsed: Value = serde_json::from_str(content.trim())
        .map_err(|e| format!("the answer is not JSON ({e}): {:?}", truncate(content, 80)))?;
    let answer = validate_answer(&parsed, view)?;
    Ok(JudgedView { answer, model, system_fingerprint })
}
