//! The primitive routes: lists with their filters, documents, reachable sets, the online
//! control law, successors, deletion.

use std::collections::HashMap;

use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::auth::Caller;
use super::gate::require_owner;
use super::http::{IdPath, JsonBody, QueryParams};
use super::store::PrimitiveFilter;
use crate::synth::certified::ControlRequest;

use super::api::*;

/// `DELETE /v1/primitives/{id}`: deletes a primitive with its reachable sets; planners no
/// longer see it (its job keeps `primitive_id` as history).
#[utoipa::path(delete, path = "/v1/primitives/{id}", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    responses((status = 200, description = "What was deleted", body = PrimitiveDeletion),
        (status = 404, description = "No such resource", body = ErrorBody)))]
pub(super) async fn delete_primitive(
    State(s): State<AppState>,
    caller: Caller,
    IdPath(id): IdPath,
) -> ApiResult<Json<PrimitiveDeletion>> {
    let (primitive, _) = s
        .store
        .primitive(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("primitive", &id))?;
    require_owner(&caller, "primitive", &id, primitive.owner.as_deref())?;
    let sets = s
        .store
        .delete_primitive(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("primitive", &id))?;
    s.caches.forget(&id);
    s.automaton.remove(std::slice::from_ref(&id));
    tracing::info!(primitive = id.as_str(), "deleted");
    Ok(Json(PrimitiveDeletion {
        deleted: DeletedPrimitive {
            primitive: id,
            reachable_sets: sets,
        },
    }))
}

/// An RFC 3339 UTC timestamp as stored (`YYYY-MM-DDTHH:MM:SS[.fff]Z`) or a date
/// (`YYYY-MM-DD`, its midnight), normalized so that stored timestamps compare as text.
fn parse_timestamp(field: &str, text: &str) -> ApiResult<String> {
    let b = text.as_bytes();
    let digits =
        |r: std::ops::Range<usize>| r.clone().all(|i| b.get(i).is_some_and(u8::is_ascii_digit));
    let date_ok = b.len() >= 10
        && digits(0..4)
        && b[4] == b'-'
        && digits(5..7)
        && b[7] == b'-'
        && digits(8..10);
    let bad = || {
        ApiError::bad_parameter(
            field,
            "an RFC 3339 UTC time (2026-12-20T14:00:00Z) or a date (2026-12-20)",
        )
    };
    if !date_ok {
        return Err(bad());
    }
    if b.len() == 10 {
        return Ok(format!("{text}T00:00:00.000Z"));
    }
    let time_ok = b.len() >= 20
        && b[10] == b'T'
        && digits(11..13)
        && b[13] == b':'
        && digits(14..16)
        && b[16] == b':'
        && digits(17..19)
        && b[b.len() - 1] == b'Z';
    if !time_ok {
        return Err(bad());
    }
    let fraction = &text[19..text.len() - 1];
    let millis = match fraction.strip_prefix('.') {
        None if fraction.is_empty() => "000".to_string(),
        Some(f) if !f.is_empty() && f.len() <= 9 && f.bytes().all(|c| c.is_ascii_digit()) => {
            format!("{:0<3}", &f[..f.len().min(3)])
        }
        _ => return Err(bad()),
    };
    Ok(format!("{}.{millis}Z", &text[..19]))
}

/// The filter of `GET /v1/primitives` (`valid` defaults to `true`: planners see only
/// verified controllers).
fn primitive_filter(q: &HashMap<String, String>) -> ApiResult<PrimitiveFilter> {
    let number = |f: &str| -> ApiResult<Option<f64>> {
        q.get(f)
            .map(|t| {
                t.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| ApiError::bad_parameter(f, "a finite number"))
            })
            .transpose()
    };
    let valid = match q.get("valid").map(String::as_str) {
        None | Some("true") => Some(true),
        Some("false") => Some(false),
        Some("any") => None,
        Some(_) => {
            return Err(ApiError::bad_parameter(
                "valid",
                "true (default), false or any",
            ));
        }
    };
    // The stored names are `SynthAlgorithm::name()`, its serde names.
    let algorithm = q
        .get("algorithm")
        .map(|a| {
            serde_json::from_value::<crate::synth::problem::SynthAlgorithm>(Value::String(
                a.clone(),
            ))
            .map(|alg| alg.name().to_string())
            .map_err(|_| {
                ApiError::bad_parameter("algorithm", "one of gsc, pgsc, ipgsc, roc, iproc")
            })
        })
        .transpose()?;
    if let Some(m) = q.get("model")
        && m != "custom"
        && !crate::dynamics::library::BUILTINS.contains(&m.as_str())
    {
        return Err(ApiError::bad_parameter(
            "model",
            format!(
                "a built-in model ({}) or custom",
                crate::dynamics::library::BUILTINS.join(", ")
            ),
        ));
    }
    let f = PrimitiveFilter {
        model: q.get("model").cloned(),
        tag: q.get("tag").cloned(),
        algorithm,
        valid,
        csize_min: number("csize_min")?,
        csize_max: number("csize_max")?,
        created_after: q
            .get("created_after")
            .map(|t| parse_timestamp("created_after", t))
            .transpose()?,
        created_before: q
            .get("created_before")
            .map(|t| parse_timestamp("created_before", t))
            .transpose()?,
    };
    Ok(f)
}

/// The query parameters of `GET /v1/primitives`.
const PRIMITIVE_PARAMETERS: [&str; 11] = [
    "model",
    "tag",
    "algorithm",
    "valid",
    "csize_min",
    "csize_max",
    "created_after",
    "created_before",
    "contains_state",
    "limit",
    "cursor",
];

/// `GET /v1/primitives?model=&tag=&contains_state=x1,x2,…&limit=&cursor=`.
#[utoipa::path(get, path = "/v1/primitives", tag = "primitives",
    params(
        ("model" = Option<String>, Query, description = "Built-in model name or `custom` (the enum is filled in from the model library)"),
        ("tag" = Option<String>, Query, description = "Only primitives carrying this tag"),
        ("algorithm" = Option<String>, Query, pattern = "^(gsc|pgsc|ipgsc|roc|iproc)$", description = "Only primitives of this algorithm"),
        ("valid" = Option<String>, Query, pattern = "^(true|false|any)$", description = "`true` (default): verified controllers only; `false`: failed ones stored by earlier builds; `any`"),
        ("csize_min" = Option<f64>, Query, description = "Smallest csize (inclusive)"),
        ("csize_max" = Option<f64>, Query, description = "Largest csize (inclusive)"),
        ("created_after" = Option<String>, Query, pattern = r"^[0-9]{4}-[0-9]{2}-[0-9]{2}(T[0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?Z)?$", description = "RFC 3339 UTC time or date, inclusive"),
        ("created_before" = Option<String>, Query, pattern = r"^[0-9]{4}-[0-9]{2}-[0-9]{2}(T[0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?Z)?$", description = "RFC 3339 UTC time or date, exclusive"),
        ("contains_state" = Option<String>, Query, pattern = r"^-?(0|[1-9][0-9]{0,9})(\.[0-9]{1,12})?(,-?(0|[1-9][0-9]{0,9})(\.[0-9]{1,12})?){0,999}$", description = "Comma-separated state: only primitives whose initial set contains it (its length must be a stored primitive's dimension)"),
        ("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "Page size, default 50"),
        ("cursor" = Option<String>, Query, pattern = "^[0-9]{1,18}$", description = "`next_cursor` of the previous page")),
    responses((status = 200, description = "The answer", body = PrimitiveList), (status = 400, description = "An unknown or ill-formed query parameter (named in `field`)", body = ErrorBody)))]
pub(super) async fn list_primitives(
    State(s): State<AppState>,
    QueryParams(q): QueryParams,
) -> ApiResult<Json<PrimitiveList>> {
    known_parameters(&q, &PRIMITIVE_PARAMETERS)?;
    let (cursor, limit) = cursor_and_limit(&q)?;
    let state = q
        .get("contains_state")
        .map(|t| parse_vector("contains_state", t))
        .transpose()?;
    let filter = primitive_filter(&q)?;
    let Some(x) = state else {
        let out = s.store.primitives(&filter, cursor, limit).await?;
        let next = (out.len() == limit as usize).then(|| out.last().map(|p| p.seq.to_string()));
        return Ok(primitive_page(out, next.flatten()));
    };
    // Valid primitives (the default) are in the automaton's index; others are scanned.
    let (out, next) = if filter.valid == Some(true) {
        super::queries::valid_primitives_containing(
            &s.store,
            &s.automaton,
            &filter,
            &x,
            cursor,
            limit,
        )
        .await?
    } else {
        super::queries::primitives_containing(&s.store, &s.caches, &filter, &x, cursor, limit)
            .await?
    };
    Ok(primitive_page(out, next))
}

fn primitive_page(
    out: Vec<super::store::PrimitiveRecord>,
    next_cursor: Option<String>,
) -> Json<PrimitiveList> {
    let primitives = out
        .into_iter()
        .map(|meta| PrimitiveSummary {
            links: SelfLink {
                self_: format!("/v1/primitives/{}", meta.id),
            },
            meta,
        })
        .collect();
    Json(PrimitiveList {
        primitives,
        next_cursor,
    })
}

/// `GET /v1/primitives/{id}`: metadata plus the controller document (api/controller.md).
#[utoipa::path(get, path = "/v1/primitives/{id}", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    responses((status = 200, description = "The answer", body = PrimitiveView), (status = 404, description = "No such resource", body = ErrorBody)))]
pub(super) async fn get_primitive(
    State(s): State<AppState>,
    IdPath(id): IdPath,
) -> ApiResult<Json<PrimitiveView>> {
    let (meta, doc) = super::queries::document_text(&s.store, &id).await?;
    let document = serde_json::value::RawValue::from_string(doc)
        .map_err(|e| internal(format!("stored document: {e}")))?;
    Ok(Json(PrimitiveView { meta, document }))
}

/// `GET /v1/primitives/{id}/reachable-sets?from=&to=&dims=i,j`.
#[utoipa::path(get, path = "/v1/primitives/{id}/reachable-sets", tag = "primitives",
    params(
        ("id" = String, Path, description = "Primitive id"),
        ("from" = Option<f64>, Query, description = "Window start (default −∞)"),
        ("to" = Option<f64>, Query, description = "Window end (default +∞); a window with `to` < `from` holds no set"),
        ("dims" = Option<String>, Query, pattern = r"^[0-9]{1,3}(,[0-9]{1,3}){0,63}$", description = "Comma-separated state indices to project onto (each below the state dimension)")),
    responses((status = 200, description = "The answer", body = ReachableSets), (status = 404, description = "No such resource", body = ErrorBody), (status = 400, description = "An unknown or ill-formed query parameter (named in `field`)", body = ErrorBody)))]
pub(super) async fn reachable_sets(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Response> {
    let window = set_window(&q)?;
    if s.store.primitive(&id).await?.is_none() {
        return Err(ApiError::not_found("primitive", &id));
    }
    let sets = s.store.reachable_sets(&id, window.from, window.to).await?;
    let mut body = String::from("{\"time_interval_sets\":[");
    for (k, set) in sets.iter().enumerate() {
        if k > 0 {
            body.push(',');
        }
        body.push_str(&super::queries::set_view_json(set, window.dims.as_deref())?);
    }
    body.push_str("]}");
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

/// `POST /v1/primitives/{id}/control`: `{"t", "x_step", "x"}` or an array of them (at most
/// 10,000); answers `{"u"}` / `{"error"}` in the same shape (api/controller.md).
#[utoipa::path(post, path = "/v1/primitives/{id}/control", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    request_body(content = ControlBody, content_type = "application/json",
        description = "`{\"t\", \"x_step\", \"x\"}` or an array of up to 10000 of them"),
    responses((status = 200, description = "An answer, or for a batch an answer or `{\"error\"}` per request, in the request's shape", body = ControlResponse),
        (status = 400, description = "A malformed body", body = ErrorBody),
        (status = 404, description = "No such resource", body = ErrorBody),
        (status = 409, description = "The primitive failed its checks; it is not served", body = ErrorBody),
        (status = 413, description = "Body larger than max_body_bytes", body = ErrorBody),
        (status = 415, description = "Content-Type is not JSON", body = ErrorBody),
        (status = 422, description = "A single request outside the certificate or malformed (`field` names the member), or a batch over 10,000", body = ErrorBody)))]
pub(super) async fn control(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    JsonBody(body): JsonBody,
) -> ApiResult<Json<ControlResponse>> {
    let request: Value = crate::input::parse_value(&body)?;
    let law = super::queries::controller_law(&s.store, &s.caches, &id).await?;
    let answer = |r: &Value| ControlRequest::from_json(r).and_then(|r| law.answer(&r));
    Ok(Json(match answer_control_body(&request, answer)? {
        ControlAnswers::One(a) => ControlResponse::One(a),
        ControlAnswers::Batch(answers) => ControlResponse::Batch(
            answers
                .into_iter()
                .map(|a| match a {
                    Ok(a) => ControlElement::Answer(a),
                    Err(error) => ControlElement::Refused { error },
                })
                .collect(),
        ),
    }))
}

/// `GET /v1/primitives/{id}/successors`: primitives of the same model whose initial set, moved
/// along the declared invariance of this primitive's problem, contains its final set. Cached
/// until a primitive is added.
#[utoipa::path(get, path = "/v1/primitives/{id}/successors", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    responses((status = 200, description = "The answer", body = SuccessorList), (status = 404, description = "No such resource", body = ErrorBody)))]
pub(super) async fn successors(
    State(s): State<AppState>,
    IdPath(id): IdPath,
) -> ApiResult<Json<SuccessorList>> {
    let edges = super::queries::successors(&s.store, &id).await?;
    let successors = edges
        .into_iter()
        .map(|e| SuccessorView {
            links: SelfLink {
                self_: format!("/v1/primitives/{}", e.to),
            },
            id: e.to,
            margin: e.margin,
        })
        .collect();
    Ok(Json(SuccessorList { successors }))
}
