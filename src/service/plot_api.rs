//! `GET /v1/primitives/{id}/plot`, `GET /v1/jobs/{id}/result/plot` and
//! `GET /v1/plans/{id}/plot`: the figures of `reachsynth plot` (api/plot.md) as SVG, for the
//! web console and for anyone with a browser. Thin handlers: the query is parsed here, the
//! drawing is `crate::plot` on a blocking thread.

use std::collections::HashMap;

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::api::{ApiError, ApiResult, AppState, ErrorBody, internal, known_parameters};
use super::http::{IdPath, QueryParams};
use crate::plot::{PlotDocument, PlotError, PlotSettings, View};

/// Most sampled closed-loop runs a plot request may ask for (each is a simulation on the
/// request's thread).
pub const MAX_PLOT_SAMPLES: usize = 50;

/// Most bytes of a reachability result's JSON one plot reads (a larger result is drawn a time
/// window at a time, with `from` and `to`).
pub const MAX_PLOT_RESULT_BYTES: usize = 64 << 20;

fn number<T: std::str::FromStr>(
    q: &HashMap<String, String>,
    field: &str,
    what: &str,
) -> ApiResult<Option<T>> {
    q.get(field)
        .map(|v| {
            v.trim()
                .parse::<T>()
                .map_err(|_| ApiError::bad_parameter(field, what.to_string()))
        })
        .transpose()
}

/// The settings a query asks for (`dims`, `over_time`, `input`, `samples`, `seed`, `splits`,
/// `width`, `height`, `time`), checked for form; what does not fit the document is refused
/// by the plot itself ([`plot_error`]).
fn settings_of(q: &HashMap<String, String>, allowed: &[&str]) -> ApiResult<PlotSettings> {
    known_parameters(q, allowed)?;
    let mut s = PlotSettings::default();
    let dims = match q.get("dims") {
        Some(t) => {
            let d: Vec<usize> = t
                .split(',')
                .map(|d| d.trim().parse::<usize>())
                .collect::<Result<_, _>>()
                .ok()
                .filter(|d: &Vec<usize>| d.len() == 2)
                .ok_or_else(|| ApiError::bad_parameter("dims", "two state indices i,j"))?;
            Some((d[0], d[1]))
        }
        None => None,
    };
    let over_time = number::<usize>(q, "over_time", "a state index")?;
    let input = number::<usize>(q, "input", "an input index")?;
    s.view = match (dims, over_time, input) {
        (Some(dims), None, None) => View::Plane { dims },
        (None, Some(dim), None) => View::OverTime { dim },
        (None, None, Some(input)) => View::Inputs { input },
        (None, None, None) => View::Plane { dims: (0, 1) },
        _ => {
            return Err(ApiError::bad_parameter(
                "dims",
                "one of dims, over_time and input",
            ));
        }
    };
    if let Some(n) = number::<usize>(q, "samples", "a count")? {
        if n > MAX_PLOT_SAMPLES {
            return Err(ApiError::bad_parameter(
                "samples",
                format!("at most {MAX_PLOT_SAMPLES}"),
            ));
        }
        s.samples = n;
    }
    if let Some(v) = number::<u64>(q, "seed", "an unsigned integer")? {
        s.seed = v;
    }
    if let Some(v) = number::<usize>(q, "splits", "a count")? {
        s.splits = v;
    }
    if let Some(v) = number::<u32>(q, "width", "pixels")? {
        s.width = v;
    }
    if let Some(v) = number::<u32>(q, "height", "pixels")? {
        s.height = v;
    }
    s.time = number::<f64>(q, "time", "a number")?.filter(|t| !t.is_nan());
    Ok(s)
}

/// A plot's refusal as an answer: settings that do not fit the document are the query's fault
/// (400 naming the parameter, which the message starts with); a document that cannot be drawn
/// is 422.
fn plot_error(e: PlotError) -> ApiError {
    match &e {
        PlotError::Settings(m) => {
            let field = m.split(':').next().unwrap_or("query").replace('-', "_");
            ApiError::bad_parameter(&field, m.clone())
        }
        PlotError::Empty(_) | PlotError::Document(_) | PlotError::Set { .. } => {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, None, e.to_string())
        }
        PlotError::Simulation(_) | PlotError::Render(_) => internal(e.to_string()),
    }
}

fn svg(text: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        text,
    )
        .into_response()
}

async fn draw(doc: PlotDocument, settings: PlotSettings) -> ApiResult<Response> {
    let text = tokio::task::spawn_blocking(move || {
        crate::plot::figure(&doc, &settings).map(|f| f.to_svg())
    })
    .await
    .map_err(|e| internal(format!("plot: {e}")))?
    .map_err(plot_error)?;
    Ok(svg(text))
}

/// `GET /v1/primitives/{id}/plot`: the primitive's verified sets as SVG.
#[utoipa::path(get, path = "/v1/primitives/{id}/plot", tag = "primitives",
    params(
        ("id" = String, Path, description = "Primitive id"),
        ("dims" = Option<String>, Query, pattern = r"^[0-9]{1,3},[0-9]{1,3}$", description = "Two state indices `i,j` for the plane view (default `0,1`); at most one of `dims`, `over_time`, `input`"),
        ("over_time" = Option<usize>, Query, description = "One state index over time instead"),
        ("input" = Option<usize>, Query, description = "One input over time instead"),
        ("samples" = Option<usize>, Query, description = "Sampled closed-loop runs drawn on top (at most 50)"),
        ("seed" = Option<u64>, Query, description = "Their random seed"),
        ("splits" = Option<usize>, Query, description = "Rounds of splitting polynomial zonotopes (at most 10)"),
        ("width" = Option<u32>, Query, description = "Pixels (100 to 8192)"),
        ("height" = Option<u32>, Query, description = "Pixels (100 to 8192)")),
    responses((status = 200, description = "The figure (api/plot.md)", body = String, content_type = "image/svg+xml"),
        (status = 404, description = "No such resource", body = ErrorBody),
        (status = 400, description = "An unknown or ill-formed query parameter, or one that does not fit the primitive (named in `field`)", body = ErrorBody)))]
pub async fn primitive_plot(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Response> {
    // An unknown primitive is 404 whatever the query says.
    let (_, text) = super::queries::document_text(&s.store, &id).await?;
    let settings = settings_of(
        &q,
        &[
            "dims",
            "over_time",
            "input",
            "samples",
            "seed",
            "splits",
            "width",
            "height",
        ],
    )?;
    let doc = tokio::task::spawn_blocking(move || PlotDocument::from_json(&text))
        .await
        .map_err(|e| internal(format!("plot: {e}")))?
        .map_err(|e| internal(format!("stored document: {e}")))?;
    draw(doc, settings).await
}

/// `GET /v1/jobs/{id}/result/plot`: the sets of a succeeded reachability job in a time window
/// as SVG.
#[utoipa::path(get, path = "/v1/jobs/{id}/result/plot", tag = "jobs",
    params(
        ("id" = String, Path, description = "Job id"),
        ("dims" = Option<String>, Query, pattern = r"^[0-9]{1,3},[0-9]{1,3}$", description = "Two state indices `i,j` for the plane view (default `0,1`); at most one of `dims` and `over_time`"),
        ("over_time" = Option<usize>, Query, description = "One state index over time instead"),
        ("from" = Option<f64>, Query, description = "Only the sets ending at or after this time (default −∞)"),
        ("to" = Option<f64>, Query, description = "Only the sets starting at or before this time (default +∞)"),
        ("splits" = Option<usize>, Query, description = "Rounds of splitting polynomial zonotopes (at most 10)"),
        ("width" = Option<u32>, Query, description = "Pixels (100 to 8192)"),
        ("height" = Option<u32>, Query, description = "Pixels (100 to 8192)")),
    responses((status = 200, description = "The figure (api/plot.md)", body = String, content_type = "image/svg+xml"),
        (status = 404, description = "No such resource", body = ErrorBody),
        (status = 409, description = "Not a succeeded reachability job", body = ErrorBody),
        (status = 422, description = "The window holds no set, or more than 64 MiB of sets", body = ErrorBody),
        (status = 400, description = "An unknown or ill-formed query parameter, or one that does not fit the result (named in `field`)", body = ErrorBody)))]
pub async fn job_result_plot(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Response> {
    use futures_util::StreamExt;
    let plot_keys = ["dims", "over_time", "splits", "width", "height"];
    let window_keys = ["from", "to"];
    let all: Vec<&str> = plot_keys.iter().chain(&window_keys).copied().collect();
    known_parameters(&q, &all)?;
    let (plot_q, window_q): (HashMap<String, String>, HashMap<String, String>) = q
        .into_iter()
        .partition(|(k, _)| plot_keys.contains(&k.as_str()));
    let window = super::api::set_window(&window_q)?;
    // The job is looked up (404, 409) before the plot settings are read: an unknown job is
    // 404 whatever they say. The stream reads nothing until it is polled.
    let mut stream = Box::pin(super::queries::reach_result(&s.store, &id, window).await?);
    let settings = settings_of(&plot_q, &plot_keys)?;
    let mut text = Vec::new();
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| internal(format!("reading the result: {e}")))?;
        if text.len() + chunk.len() > MAX_PLOT_RESULT_BYTES {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                Some("to"),
                format!(
                    "the result holds more than {} MiB of sets in this window: draw a shorter \
                     one (from, to)",
                    MAX_PLOT_RESULT_BYTES >> 20
                ),
            ));
        }
        text.extend_from_slice(&chunk);
    }
    let doc = tokio::task::spawn_blocking(move || {
        let text = String::from_utf8(text).map_err(|e| e.to_string())?;
        PlotDocument::from_json(&text).map_err(|e| e.to_string())
    })
    .await
    .map_err(|e| internal(format!("plot: {e}")))?
    .map_err(|e| internal(format!("stored result: {e}")))?;
    draw(doc, settings).await
}

/// `GET /v1/plans/{id}/plot`: the stored plan in the world plane as SVG.
#[utoipa::path(get, path = "/v1/plans/{id}/plot", tag = "plans",
    params(
        ("id" = String, Path, description = "Plan id"),
        ("time" = Option<f64>, Query, description = "Draw the obstacles at this world time and emphasise the occupancy covering it (default: all times)"),
        ("width" = Option<u32>, Query, description = "Pixels (100 to 8192)"),
        ("height" = Option<u32>, Query, description = "Pixels (100 to 8192)")),
    responses((status = 200, description = "The figure (api/plot.md)", body = String, content_type = "image/svg+xml"),
        (status = 404, description = "No such resource", body = ErrorBody),
        (status = 400, description = "An unknown or ill-formed query parameter (named in `field`)", body = ErrorBody)))]
pub async fn plan_plot(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Response> {
    let (record, request, answer) = s
        .store
        .plan(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("plan", &id))?;
    let mut settings = settings_of(&q, &["time", "width", "height"])?;
    if !q.contains_key("width") {
        settings.width = 1200;
    }
    if !q.contains_key("height") {
        settings.height = 480;
    }
    // The library's vehicle says which states are the world position (for the goal and the
    // steps' final sets); a plan whose library is gone is drawn without them.
    let positions = match s.store.library(&record.library).await? {
        Some(_) => super::queries::planning_library(&s.store, &s.caches, &record.library)
            .await
            .ok()
            .and_then(|lib| lib.vehicle.as_ref().map(|v| v.position)),
        None => None,
    };
    let doc = tokio::task::spawn_blocking(move || {
        let mut doc = PlotDocument::plan_from_json(&answer, &request, None)?;
        if let PlotDocument::Plan { positions: p, .. } = &mut doc {
            *p = positions;
        }
        Ok::<_, PlotError>(doc)
    })
    .await
    .map_err(|e| internal(format!("plot: {e}")))?
    .map_err(|e| internal(format!("stored plan: {e}")))?;
    draw(doc, settings).await
}
