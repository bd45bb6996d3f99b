//! The `/v1/chat/completions` body of one view's request: the rubric as the system message, then a user message
//! with the view's prompt and two images — the frontal reference and the render — as PNG base64 data URLs with
//! `"detail": "high"`; temperature 0, a fixed seed, and the answer schema as a strict `json_schema` response format.
//!
//! Only parameters of the public chat-completions API are used, so the same body works against OpenAI and against
//! OpenAI-compatible servers (vLLM, llama.cpp's server) that implement structured outputs.

use base64::Engine;
use serde::Serialize;

use super::rubric::{rubric_markdown, view_prompt};
use super::schema::{answer_schema, AnswerSchema, SCHEMA_NAME};

/// The seed the packets request unless told otherwise (arXiv 2508.20623, the paper's number).
pub const DEFAULT_SEED: u64 = 250_820_623;

/// An answer needs a few hundred tokens; this caps a runaway one.
pub const MAX_TOKENS: u32 = 600;

/// A chat-completions body. Typed, so it serialises in declaration order with the schema's property order intact.
#[derive(Debug, Serialize)]
struct ChatRequest<'a> {
    model: &'a str,
    temperature: u8,
    seed: u64,
    max_tokens: u32,
    messages: [Message; 2],
    response_format: ResponseFormat,
}

/// One message: the system's text or the user's parts.
#[derive(Debug, Serialize)]
struct Message {
    role: &'static str,
    content: Content,
}

/// A message's content.
#[derive(Debug, Serialize)]
#[serde(untagged)]
enum Content {
    Text(String),
    Parts(Vec<Part>),
}

/// A part of a user message.
#[derive(Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum Part {
    Text { text: String },
    ImageUrl { image_url: ImageUrl },
}

/// An image part's payload.
#[derive(Debug, Serialize)]
struct ImageUrl {
    url: String,
    detail: &'static str,
}

/// `response_format` with a strict JSON Schema.
#[derive(Debug, Serialize)]
struct ResponseFormat {
    #[serde(rename = "type")]
    kind: &'static str,
    json_schema: JsonSchemaFormat,
}

/// The named schema inside `response_format`.
#[derive(Debug, Serialize)]
struct JsonSchemaFormat {
    name: &'static str,
    strict: bool,
    schema: AnswerSchema,
}

/// `bytes` (a PNG file) as a `data:image/png;base64,…` URL.
pub fn png_data_url(bytes: &[u8]) -> String {
    format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes))
}

/// The request body (pretty JSON, `model` the first field) for the render at `azimuth`, given the two PNG files.
pub fn view_request(model: &str, seed: u64, azimuth: u32, front_png: &[u8], view_png: &[u8]) -> String {
    let image = |bytes: &[u8]| Part::ImageUrl { image_url: ImageUrl { url: png_data_url(bytes), detail: "high" } };
    let body = ChatRequest {
        model,
        temperature: 0,
        seed,
        max_tokens: MAX_TOKENS,
        messages: [
            Message { role: "system", content: Content::Text(rubric_markdown()) },
            Message {
                role: "user",
                content: Content::Parts(vec![
                    Part::Text { text: view_prompt(azimuth) },
                    image(front_png),
                    image(view_png),
                ]),
            },
        ],
        response_format: ResponseFormat {
            kind: "json_schema",
            json_schema: JsonSchemaFormat { name: SCHEMA_NAME, strict: true, schema: answer_schema() },
        },
    };
    serde_json::to_string_pretty(&body).expect("a request serialises")
}
