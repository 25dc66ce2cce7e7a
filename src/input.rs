//! Strict JSON input for untrusted documents (HTTP bodies, files given to the CLI).
//!
//! [`parse_value`] reads JSON text into a [`Value`], rejecting duplicate object keys (serde_json
//! keeps the last one silently, so `{"steps": 2, "steps": 2000}` would mean something the
//! author did not see); [`from_value`] turns a value into a typed document with errors that
//! name the offending member by its JSON path (`options.controller_order`,
//! `initial_set.generators`), never by its value, in words rather than Rust type names.

use std::collections::HashSet;
use std::fmt;

use serde::Serialize;
use serde::de::{self, DeserializeOwned, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

/// A rejected document: the JSON path of the offending member (`body` for the document as a
/// whole) and a sentence saying what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct InputError {
    pub field: String,
    pub message: String,
}

impl InputError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> InputError {
        InputError {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Parses JSON text; malformed text and duplicate keys are errors of field `body` (a
/// duplicate's message gives its path).
pub fn parse_value(text: &[u8]) -> Result<Value, InputError> {
    let mut de = serde_json::Deserializer::from_slice(text);
    let path = PathSeed {
        path: String::new(),
    };
    let value = path.deserialize(&mut de).map_err(body_error)?;
    de.end().map_err(body_error)?;
    Ok(value)
}

/// Parses JSON text that must be an object.
pub fn parse_object(text: &[u8]) -> Result<Map<String, Value>, InputError> {
    match parse_value(text)? {
        Value::Object(m) => Ok(m),
        other => Err(InputError::new(
            "body",
            format!("expected a JSON object, got {}", kind(&other)),
        )),
    }
}

/// A typed document from a value; the error names the member by its JSON path, prefixed by
/// `prefix` (e.g. `options` when `value` is the options object; empty at the top).
///
/// serde reads a struct from an array too, field by field in order (`"options": [1]` would
/// mean `controller_order = 1`); such a document is refused: where the value read back
/// (serialized) is an object, the input must be one.
pub fn from_value<T: DeserializeOwned + Serialize>(
    value: Value,
    prefix: &str,
) -> Result<T, InputError> {
    let positional = value.clone();
    let typed: T = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = clean_path(&e.path().to_string());
        let message = e.inner().to_string();
        let (field, message) = locate(&path, &message);
        InputError::new(join(prefix, &field), humanize(&message))
    })?;
    if let Ok(read) = serde_json::to_value(&typed)
        && let Some(path) = array_for_object(&positional, &read, "")
    {
        return Err(InputError::new(
            join(prefix, &path),
            "expected an object with named members, got an array",
        ));
    }
    Ok(typed)
}

/// The first path where `input` has an array and `read` (the document read back) an object.
fn array_for_object(input: &Value, read: &Value, path: &str) -> Option<String> {
    match (input, read) {
        (Value::Array(_), Value::Object(_)) => Some(path.to_string()),
        (Value::Object(a), Value::Object(b)) => a.iter().find_map(|(k, v)| {
            b.get(k)
                .and_then(|w| array_for_object(v, w, &join_key(path, k)))
        }),
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a
            .iter()
            .zip(b)
            .enumerate()
            .find_map(|(i, (v, w))| array_for_object(v, w, &format!("{path}[{i}]"))),
        _ => None,
    }
}

fn join_key(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// The keys a job body (`POST /v1/jobs`, api/service.md) adds to a problem.
pub const JOB_KEYS: [&str; 4] = ["name", "tags", "priority", "kind"];

/// A problem from a problem file or a job body: the job's keys ([`JOB_KEYS`]) are ignored,
/// except that a `kind` other than `kind` (`"synthesis"` is the default) is an error naming the
/// command to use (`commands`: kind → command).
pub fn problem_document<T: DeserializeOwned + Serialize>(
    text: &[u8],
    kind: &str,
    commands: &[(&str, &str)],
) -> Result<T, InputError> {
    let mut m = parse_object(text)?;
    match m.get("kind") {
        None | Some(Value::Null) => {}
        Some(Value::String(k)) if k == kind => {}
        Some(other) => {
            let given = other.as_str().unwrap_or("");
            let hint = commands
                .iter()
                .find(|(k, _)| *k == given)
                .map(|(_, c)| format!("; run it with `{c}`"))
                .unwrap_or_default();
            return Err(InputError::new(
                "kind",
                format!("this is a job of kind {other}, not a {kind} problem{hint}"),
            ));
        }
    }
    for k in JOB_KEYS {
        m.remove(k);
    }
    from_value(Value::Object(m), "")
}

fn body_error(e: serde_json::Error) -> InputError {
    let message = e.to_string();
    if let Some(rest) = message.strip_prefix(DUPLICATE) {
        // The path is carried in the message (serde errors are strings).
        let path = rest.split(" at line ").next().unwrap_or(rest);
        return InputError::new(
            "body",
            format!("the key {path} appears twice; each key may appear once per object"),
        );
    }
    InputError::new("body", format!("invalid JSON: {message}"))
}

const DUPLICATE: &str = "duplicate key ";

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// `a.b` from a prefix and a path (either may be empty).
fn join(prefix: &str, path: &str) -> String {
    match (prefix.is_empty(), path.is_empty()) {
        (true, true) => "body".into(),
        (true, false) => path.into(),
        (false, true) => prefix.into(),
        (false, false) if path.starts_with('[') => format!("{prefix}{path}"),
        (false, false) => format!("{prefix}.{path}"),
    }
}

/// serde_path_to_error's path with `.` (the root) removed and cut before the first segment it
/// could not name (`?`: inside untagged or internally tagged enums).
fn clean_path(path: &str) -> String {
    if path == "." {
        return String::new();
    }
    let mut out = String::new();
    for (k, segment) in path.split('.').enumerate() {
        if segment.starts_with('?') {
            break;
        }
        if k > 0 {
            out.push('.');
        }
        out.push_str(segment);
    }
    out
}

/// The member a message is about, below `path`: `missing field `x`` and `unknown field `x``
/// name a key (the path stops at the object), a set's validation names its own member
/// ([`crate::sets::json_member`]).
fn locate(path: &str, message: &str) -> (String, String) {
    for lead in ["missing field `", "unknown field `"] {
        if let Some(rest) = message.strip_prefix(lead)
            && let Some(end) = rest.find('`')
        {
            let key = &rest[..end];
            let unknown_at_path = lead.starts_with("unknown") && path.ends_with(key);
            let field = if unknown_at_path {
                path.to_string()
            } else {
                join(path, key)
            };
            return (field, message.to_string());
        }
    }
    // An array where a set (an internally tagged object) belongs: serde reads its first
    // element as the tag; the member is the set itself.
    if message.contains("expected variant identifier") {
        let path = path.strip_suffix("[0]").unwrap_or(path);
        return (
            path.to_string(),
            "expected a set: an object with a \"type\" member (api/sets.md)".to_string(),
        );
    }
    if let Some(member) = crate::sets::json_member(message) {
        return (join(path, member), message.to_string());
    }
    (path.to_string(), message.to_string())
}

/// serde's messages with Rust type names replaced by words and backtick quoting by plain
/// quotes (`invalid type: floating point `2.5`, expected usize` → `invalid type: floating
/// point 2.5, expected a non-negative integer`).
fn humanize(message: &str) -> String {
    const WORDS: [(&str, &str); 12] = [
        ("expected usize", "expected a non-negative integer"),
        ("expected u64", "expected a non-negative integer"),
        ("expected u32", "expected a non-negative integer"),
        ("expected u16", "expected a non-negative integer"),
        ("expected u8", "expected a non-negative integer"),
        ("expected i64", "expected an integer"),
        ("expected i32", "expected an integer"),
        ("expected f64", "expected a number"),
        ("expected f32", "expected a number"),
        ("expected a sequence", "expected an array"),
        ("expected a map", "expected an object"),
        ("expected a boolean", "expected true or false"),
    ];
    let mut out = message.to_string();
    // `expected struct SynthOptions` → `expected an object`.
    while let Some(at) = out.find("expected struct ") {
        let rest = &out[at + "expected struct ".len()..];
        let name_len = rest
            .find(|c: char| !c.is_alphanumeric() && c != '_')
            .unwrap_or(rest.len());
        out = format!("{}expected an object{}", &out[..at], &rest[name_len..]);
    }
    for (from, to) in WORDS {
        out = out.replace(from, to);
    }
    out = out.replace("invalid type: map", "invalid type: an object");
    out = out.replace("invalid type: sequence", "invalid type: an array");
    let out = out.replace('`', "");
    // serde lists every accepted key for an unknown one; keep it, it is the useful part.
    match out.split_once(" at line ") {
        Some((head, _)) => head.to_string(),
        None => out,
    }
}

/// Deserializes any JSON value, tracking the path so that a duplicate key can be named.
struct PathSeed {
    path: String,
}

impl<'de> DeserializeSeed<'de> for PathSeed {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for PathSeed {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Ok(Number::from_f64(v).map_or(Value::Null, Value::Number))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_some<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
        while let Some(v) = seq.next_element_seed(PathSeed {
            path: format!("{}[{}]", self.path, out.len()),
        })? {
            out.push(v);
        }
        Ok(Value::Array(out))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            let path = if self.path.is_empty() {
                key.clone()
            } else {
                format!("{}.{key}", self.path)
            };
            if !seen.insert(key.clone()) {
                return Err(de::Error::custom(format!("{DUPLICATE}{path}")));
            }
            let v = map.next_value_seed(PathSeed { path })?;
            out.insert(key, v);
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, serde::Serialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        order: usize,
    }

    #[derive(serde::Deserialize, serde::Serialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        steps: usize,
        #[serde(default)]
        options: Option<Inner>,
        list: Option<Vec<Inner>>,
    }

    fn outer(text: &str) -> Result<Outer, InputError> {
        from_value(parse_value(text.as_bytes())?, "")
    }

    #[test]
    fn duplicate_keys_are_named_by_path() {
        let e = parse_value(br#"{"a": {"b": 1, "b": 2}}"#).unwrap_err();
        assert_eq!(e.field, "body");
        assert!(e.message.contains("a.b appears twice"), "{}", e.message);
        let e = parse_value(br#"{"a": [{"c": 1}, {"c": 1, "c": 1}]}"#).unwrap_err();
        assert!(e.message.contains("a[1].c appears twice"), "{}", e.message);
        // The same key in different objects is fine.
        let v = parse_value(br#"{"a": {"c": 1}, "b": {"c": 2}}"#).unwrap();
        assert_eq!(v["b"]["c"], 2);
    }

    #[test]
    fn errors_name_paths_not_values() {
        let e = outer(r#"{"steps": 2.5}"#).unwrap_err();
        assert_eq!(e.field, "steps");
        assert_eq!(
            e.message,
            "invalid type: floating point 2.5, expected a non-negative integer"
        );
        let e = outer(r#"{"steps": 2, "options": {"order": "two"}}"#).unwrap_err();
        assert_eq!(e.field, "options.order");
        let e = outer(r#"{"steps": 2, "options": {"order": 1, "bogus": 1}}"#).unwrap_err();
        assert_eq!(e.field, "options.bogus");
        assert!(
            e.message.starts_with("unknown field bogus"),
            "{}",
            e.message
        );
        let e = outer(r#"{"steps": 2, "list": [{"order": 1}, {}]}"#).unwrap_err();
        assert_eq!(e.field, "list[1].order");
        assert_eq!(e.message, "missing field order");
        let e = outer(r#"{}"#).unwrap_err();
        assert_eq!(e.field, "steps");
        let e = from_value::<Outer>(Value::Null, "").unwrap_err();
        assert_eq!(e.field, "body");
        let e = from_value::<Inner>(serde_json::json!({"order": -1}), "options").unwrap_err();
        assert_eq!(e.field, "options.order");
    }

    #[test]
    fn job_bodies_are_problems_with_job_keys() {
        let commands = [
            ("reach", "reachsynth reach"),
            ("synthesis", "reachsynth synth"),
        ];
        let body =
            br#"{"steps": 3, "name": "n", "tags": ["a"], "priority": 5, "kind": "synthesis"}"#;
        let o: Outer = problem_document(body, "synthesis", &commands).unwrap();
        assert_eq!(o.steps, 3);
        let e =
            problem_document::<Outer>(br#"{"steps": 3, "kind": "reach"}"#, "synthesis", &commands)
                .unwrap_err();
        assert_eq!(e.field, "kind");
        assert!(e.message.contains("reachsynth reach"), "{}", e.message);
        // Other keys are still checked.
        let e = problem_document::<Outer>(br#"{"steps": 3, "x": 1}"#, "synthesis", &commands)
            .unwrap_err();
        assert_eq!(e.field, "x");
    }

    #[test]
    fn arrays_are_not_read_as_objects() {
        let e = outer(r#"{"steps": 2, "options": [1]}"#).unwrap_err();
        assert_eq!(e.field, "options");
        assert!(e.message.contains("got an array"), "{}", e.message);
        let e = outer(r#"{"steps": 2, "list": [{"order": 1}, [2]]}"#).unwrap_err();
        assert_eq!(e.field, "list[1]");
        let o = outer(r#"{"steps": 2, "options": {"order": 3}, "list": [{"order": 1}]}"#).unwrap();
        assert_eq!(o.options.unwrap().order, 3);
    }

    #[test]
    fn malformed_text_is_a_body_error() {
        for text in ["", "{", "[1,]", "{\"a\":1} x", "nul"] {
            let e = parse_value(text.as_bytes()).unwrap_err();
            assert_eq!(e.field, "body", "{text}");
            assert!(
                e.message.starts_with("invalid JSON"),
                "{text}: {}",
                e.message
            );
        }
        let e = parse_object(b"[1]").unwrap_err();
        assert_eq!(e.message, "expected a JSON object, got an array");
    }
}
