//! The judge's answer: its JSON Schema (written as `schema.json` and sent as the strict `response_format`) and the
//! validator that holds every answer to it before it is scored.
//!
//! The schema is small and fixed, so the validator is written out for it rather than taken from a general JSON
//! Schema engine: an object with exactly `view` (135, 180 or 225), `scores` (exactly the five criteria, each an
//! integer 1–10) and `rationale` (a string). Integers follow JSON Schema's rule (a number with no fractional part,
//! so `7.0` passes and `7.5` or `"7"` do not). Beyond the schema, `view` must be the view the answer was asked for.

use serde::Serialize;
use serde_json::{Map, Value};

use super::rubric::{Criteria, CRITERIA};
use super::views::VIEWS;

/// The name of the schema in `response_format.json_schema.name`.
pub const SCHEMA_NAME: &str = "backhead_judgement";

/// Lowest and highest score of the scale.
pub const SCORE_RANGE: (i64, i64) = (1, 10);

/// A validated answer for one view.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Answer {
    /// The azimuth the judge says it graded.
    pub view: u32,
    /// The five integer scores.
    pub scores: Criteria<u8>,
    /// The judge's short justification.
    pub rationale: String,
}

/// The answer schema as typed structs: they serialise their properties in declaration order (`view`, `scores` in
/// Table S2 order, `rationale`), which is the order a strict-mode judge writes them in; a `serde_json::Value` would
/// sort them alphabetically.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ObjectSchema<P> {
    #[serde(rename = "type")]
    kind: &'static str,
    properties: P,
    required: Vec<&'static str>,
    #[serde(rename = "additionalProperties")]
    additional_properties: bool,
}

/// An integer property limited to a list of values.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct IntegerSchema {
    #[serde(rename = "type")]
    kind: &'static str,
    #[serde(rename = "enum")]
    values: Vec<i64>,
    description: String,
}

/// A string property.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct StringSchema {
    #[serde(rename = "type")]
    kind: &'static str,
    description: &'static str,
}

/// The properties of an answer.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct AnswerProperties {
    view: IntegerSchema,
    scores: ObjectSchema<Criteria<IntegerSchema>>,
    rationale: StringSchema,
}

/// The JSON Schema of an answer, typed (see [`answer_schema_json`]).
pub(crate) type AnswerSchema = ObjectSchema<AnswerProperties>;

/// The JSON Schema of an answer (strict mode: every property required, no others allowed).
pub(crate) fn answer_schema() -> AnswerSchema {
    let score = |i: usize| IntegerSchema {
        kind: "integer",
        values: (SCORE_RANGE.0..=SCORE_RANGE.1).collect(),
        description: format!("{}: {}", CRITERIA[i].title, CRITERIA[i].question),
    };
    ObjectSchema {
        kind: "object",
        properties: AnswerProperties {
            view: IntegerSchema {
                kind: "integer",
                values: VIEWS.iter().map(|&v| i64::from(v)).collect(),
                description: "azimuth of the graded render in degrees".into(),
            },
            scores: ObjectSchema {
                kind: "object",
                properties: Criteria::from_array(std::array::from_fn(score)),
                required: CRITERIA.iter().map(|c| c.key).collect(),
                additional_properties: false,
            },
            rationale: StringSchema {
                kind: "string",
                description: "one to three sentences on the main strengths and flaws",
            },
        },
        required: vec!["view", "scores", "rationale"],
        additional_properties: false,
    }
}

/// The answer schema as pretty JSON text (`schema.json`).
pub fn answer_schema_json() -> String {
    serde_json::to_string_pretty(&answer_schema()).expect("the schema serialises")
}

/// Checks `answer` against the schema of [`answer_schema_json`] and that it grades `expected_view`; the error says what is wrong.
pub fn validate_answer(answer: &Value, expected_view: u32) -> Result<Answer, String> {
    let obj = answer.as_object().ok_or_else(|| format!("the answer is {}, not a JSON object", kind(answer)))?;
    only_keys(obj, &["view", "scores", "rationale"], "the answer")?;
    let view = integer(required(obj, "view", "the answer")?, "view")?;
    if !VIEWS.iter().any(|&v| i64::from(v) == view) {
        return Err(format!("view is {view}, not one of 135, 180, 225"));
    }
    if view != i64::from(expected_view) {
        return Err(format!("wrong view: the answer says {view}, the request was for {expected_view}"));
    }
    let scores_value = required(obj, "scores", "the answer")?;
    let scores_obj =
        scores_value.as_object().ok_or_else(|| format!("scores is {}, not an object", kind(scores_value)))?;
    let keys: Vec<&str> = CRITERIA.iter().map(|c| c.key).collect();
    only_keys(scores_obj, &keys, "scores")?;
    let mut scores = [0u8; 5];
    for (slot, key) in scores.iter_mut().zip(&keys) {
        let name = format!("scores.{key}");
        let v = integer(required(scores_obj, key, "scores")?, &name)?;
        if !(SCORE_RANGE.0..=SCORE_RANGE.1).contains(&v) {
            return Err(format!("{name} is {v}, outside {}..{}", SCORE_RANGE.0, SCORE_RANGE.1));
        }
        *slot = v as u8;
    }
    let rationale = required(obj, "rationale", "the answer")?;
    let rationale = rationale.as_str().ok_or_else(|| format!("rationale is {}, not a string", kind(rationale)))?;
    Ok(Answer { view: expected_view, scores: Criteria::from_array(scores), rationale: rationale.to_string() })
}

/// The field `key` of `obj`, or an error naming it as missing from `what`.
fn required<'a>(obj: &'a Map<String, Value>, key: &str, what: &str) -> Result<&'a Value, String> {
    obj.get(key).ok_or_else(|| format!("missing field `{key}` in {what}"))
}

/// Rejects any key of `obj` outside `allowed` (the schema's `additionalProperties: false`).
fn only_keys(obj: &Map<String, Value>, allowed: &[&str], what: &str) -> Result<(), String> {
    match obj.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(extra) => Err(format!("unexpected field `{extra}` in {what} (allowed: {})", allowed.join(", "))),
        None => Ok(()),
    }
}

/// `v` as an integer in JSON Schema's sense, or an error naming `name`.
fn integer(v: &Value, name: &str) -> Result<i64, String> {
    if let Some(i) = v.as_i64() {
        return Ok(i);
    }
    match v.as_f64() {
        Some(f) if f.fract() == 0.0 && f.abs() < 1e15 => Ok(f as i64),
        Some(f) => Err(format!("{name} is {f}, not an integer")),
        None => Err(format!("{name} is {}, not an integer", kind(v))),
    }
}

/// A short description of a JSON value for error messages.
fn kind(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string {:?}", truncate(s, 40)),
        Value::Array(_) => "an array".into(),
        Value::Object(_) => "an object".into(),
    }
}

/// `s` cut to at most `n` characters (with an ellipsis when cut).
pub(crate) fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}
