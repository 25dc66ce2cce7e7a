//! The HTTP API (`/v1`, JSON): thin handlers over the store and the worker pool. Errors are one
//! type, [`ApiError`], answered as `{"error": {"field": …, "message": …}}`.
//!
//! This module holds the state, the error type, the router with its OpenAPI description, the
//! operations routes and the helpers the handlers share; the answers' types are
//! [`super::answers`] (re-exported here); the handlers
//! are in one module per resource ([`super::job_api`], [`super::primitive_api`],
//! [`super::library_api`], [`super::plan_api`], [`super::plot_api`], [`super::token_api`]).

use std::collections::HashMap;
use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use serde_json::{Value, json};

pub use super::answers::*;
use super::jobs::{WorkerPool, new_id};
use super::queries::{Caches, QueryError, SetWindow};
use super::store::{JobStatus, Store};
use crate::synth::certified::ControlError;

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub pool: Arc<WorkerPool>,
    pub metrics: Arc<super::metrics::Metrics>,
    /// Parsed laws and initial sets of primitives (`queries`).
    pub caches: Arc<Caches>,
    /// The maneuver automaton of the stored primitives.
    pub automaton: Arc<super::automaton::Registry>,
    /// Authentication mode and in-flight limits (`gate`).
    pub gate: Arc<super::gate::Gate>,
}

/// An error answer: status, the offending field (if any), a message. Server errors carry
/// their `cause` for the log (the `observe` middleware writes it with the request's span); the
/// client sees only the message.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub field: Option<String>,
    pub message: String,
    pub cause: Option<String>,
    /// Seconds for a `Retry-After` header (429, 503).
    pub retry_after: Option<u64>,
}

impl ApiError {
    pub(crate) fn new(
        status: StatusCode,
        field: Option<&str>,
        message: impl Into<String>,
    ) -> ApiError {
        ApiError {
            status,
            field: field.map(str::to_string),
            message: message.into(),
            cause: None,
            retry_after: None,
        }
    }
    pub(super) fn invalid(field: &str, message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, Some(field), message)
    }
    /// 400: a query parameter that is unknown or ill-formed.
    pub(super) fn bad_parameter(field: &str, message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::BAD_REQUEST, Some(field), message)
    }
    pub(super) fn not_found(what: &str, id: &str) -> ApiError {
        ApiError::new(
            StatusCode::NOT_FOUND,
            None,
            format!("no {what} with id {id}"),
        )
    }
}

impl From<QueryError> for ApiError {
    fn from(e: QueryError) -> ApiError {
        match e {
            QueryError::NotFound { what, id } => ApiError::not_found(what, &id),
            QueryError::Conflict(m) => ApiError::new(StatusCode::CONFLICT, None, m),
            e @ QueryError::NotValid(_) => ApiError::new(StatusCode::CONFLICT, None, e.to_string()),
            QueryError::BadParameter { name, message } => ApiError::bad_parameter(name, message),
            QueryError::Store(e) => e.into(),
            QueryError::Corrupt(m) => internal(format!("stored data: {m}")),
        }
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> ApiError {
        ApiError {
            cause: Some(format!("store: {e}")),
            ..ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, None, "storage error")
        }
    }
}

impl IntoResponse for ApiError {
    /// The JSON body; the error itself rides along in the response's extensions for the
    /// logging middleware.
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: ErrorDetail {
                field: self.field.clone(),
                message: self.message.clone(),
            },
        };
        let mut response = (self.status, Json(body)).into_response();
        if let Some(seconds) = self.retry_after
            && let Ok(v) = axum::http::HeaderValue::from_str(&seconds.to_string())
        {
            response.headers_mut().insert(header::RETRY_AFTER, v);
        }
        response.extensions_mut().insert(self);
        response
    }
}

pub(super) type ApiResult<T> = Result<T, ApiError>;

/// Per-request span (method, route; the job handlers log the job id inside it) and latency
/// histogram.
async fn observe(
    State(s): State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    use tracing::Instrument;
    let route = req
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_else(|| "unmatched".into());
    let method = req.method().to_string();
    // The client's `x-request-id` if it is a short printable token, else a fresh one; echoed in
    // the response and carried by every log line of the request (including "queued <job>").
    let request_id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .filter(|v| !v.is_empty() && v.len() <= 64 && v.bytes().all(|b| b.is_ascii_graphic()))
        .map(str::to_string)
        .unwrap_or_else(|| new_id("r"));
    let span = tracing::info_span!(
        "request",
        id = request_id.as_str(),
        method = method.as_str(),
        route = route.as_str()
    );
    let start = std::time::Instant::now();
    let mut response = next.run(req).instrument(span.clone()).await;
    if let Ok(v) = axum::http::HeaderValue::from_str(&request_id) {
        response.headers_mut().insert("x-request-id", v);
    }
    s.metrics.observe_request(&route, &method, start.elapsed());
    if let Some(e) = response.extensions().get::<ApiError>() {
        span.in_scope(|| {
            if e.status.is_server_error() {
                tracing::error!(
                    status = e.status.as_u16(),
                    cause = e.cause.as_deref().unwrap_or(""),
                    "{}",
                    e.message
                );
            } else {
                tracing::debug!(
                    status = e.status.as_u16(),
                    field = e.field.as_deref(),
                    "{}",
                    e.message
                );
            }
        });
    }
    span.in_scope(|| {
        tracing::debug!(
            status = response.status().as_u16(),
            seconds = start.elapsed().as_secs_f64(),
            "answered"
        )
    });
    response
}

#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "reachsynth",
        description = "Synthesis of formally verified controllers for reach-avoid problems, served as motion primitives (api/service.md)."
    ),
    tags(
        (name = "jobs", description = "Synthesis and reachability jobs"),
        (name = "primitives", description = "Stored motion primitives"),
        (name = "libraries", description = "Primitive libraries of a maneuver automaton (api/library.md)"),
        (name = "operations", description = "Health and metrics")
    )
)]
struct ApiDoc;

/// The routes with their OpenAPI description.
fn documented_routes() -> (Router<AppState>, utoipa::openapi::OpenApi) {
    use utoipa::OpenApi;
    use utoipa_axum::router::OpenApiRouter;
    use utoipa_axum::routes;
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(healthz))
        .routes(routes!(metrics))
        .routes(routes!(
            super::job_api::submit_job,
            super::job_api::list_jobs
        ))
        .routes(routes!(super::job_api::get_job, super::job_api::cancel_job))
        .routes(routes!(super::primitive_api::list_primitives))
        .routes(routes!(
            super::primitive_api::get_primitive,
            super::primitive_api::delete_primitive
        ))
        .routes(routes!(super::primitive_api::reachable_sets))
        .routes(routes!(super::plot_api::primitive_plot))
        .routes(routes!(
            super::job_api::job_result,
            super::job_api::delete_job_result
        ))
        .routes(routes!(super::plot_api::job_result_plot))
        .routes(routes!(super::primitive_api::control))
        .routes(routes!(super::primitive_api::successors))
        .routes(routes!(super::library_api::occupancy))
        .routes(routes!(
            super::library_api::submit_library,
            super::library_api::list_libraries
        ))
        .routes(routes!(super::library_api::import_library))
        .routes(routes!(
            super::library_api::get_library,
            super::library_api::delete_library
        ))
        .routes(routes!(super::library_api::library_graph))
        .routes(routes!(super::library_api::library_placements))
        .routes(routes!(super::plan_api::plan))
        .routes(routes!(super::plan_api::get_plan))
        .routes(routes!(super::plot_api::plan_plot))
        .routes(routes!(super::plan_api::plan_control))
        .routes(routes!(
            super::token_api::create_token,
            super::token_api::list_tokens
        ))
        .routes(routes!(super::token_api::revoke_token))
        .routes(routes!(super::token_api::whoami))
        .split_for_parts()
}

/// The OpenAPI 3.1 document of the API (served at `/v1/openapi.json`; committed as
/// `api/openapi.json`).
pub fn openapi() -> utoipa::openapi::OpenApi {
    let mut api = documented_routes().1;
    with_model_names(&mut api);
    with_access_rules(&mut api);
    api
}

/// The bearer-token scheme, each operation's security requirement (none for public routes)
/// and its 401, 403 and 503 answers, from `auth::access_of`.
fn with_access_rules(api: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::security::{
        HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme,
    };
    use utoipa::openapi::{RefOr, ResponseBuilder};
    let components = api.components.get_or_insert_with(Default::default);
    components.security_schemes.insert(
        "bearer".into(),
        RefOr::T(SecurityScheme::Http(
            HttpBuilder::new()
                .scheme(HttpAuthScheme::Bearer)
                .bearer_format("rsk_<id>_<secret>")
                .description(Some(
                    "A token from `reachsynth token create` or `POST /v1/tokens` \
                     (api/service.md \"Access control\")",
                ))
                .build(),
        )),
    );
    let error = |description: &str| {
        RefOr::T(
            ResponseBuilder::new()
                .description(description)
                .content(
                    "application/json",
                    utoipa::openapi::ContentBuilder::new()
                        .schema(Some(RefOr::Ref(utoipa::openapi::Ref::from_schema_name(
                            "ErrorBody",
                        ))))
                        .build(),
                )
                .build(),
        )
    };
    for (path, item) in api.paths.paths.iter_mut() {
        let ops = [
            (axum::http::Method::GET, item.get.as_mut()),
            (axum::http::Method::POST, item.post.as_mut()),
            (axum::http::Method::DELETE, item.delete.as_mut()),
        ];
        for (method, op) in ops {
            let Some(op) = op else { continue };
            let responses = &mut op.responses.responses;
            responses.entry("503".into()).or_insert_with(|| {
                error("Too many requests of this class in flight (`Retry-After`)")
            });
            match super::auth::access_of(&method, path) {
                super::auth::Access::Public => op.security = Some(Vec::new()),
                super::auth::Access::Role(role) => {
                    op.security = Some(vec![SecurityRequirement::new(
                        "bearer",
                        Vec::<String>::new(),
                    )]);
                    responses
                        .entry("401".into())
                        .or_insert_with(|| error("No token, or one that is unknown, revoked or expired (`auth = \"tokens\"`)"));
                    responses.entry("403".into()).or_insert_with(|| {
                        error(&format!(
                            "The token's role is below {role}, or (DELETE) the resource belongs to another owner"
                        ))
                    });
                }
            }
        }
    }
}

/// The `model` filter's values from the model library (one list, `dynamics::library`).
fn with_model_names(api: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::{ObjectBuilder, RefOr, Schema, Type};
    let names: Vec<&str> = crate::dynamics::library::BUILTINS
        .iter()
        .copied()
        .chain(["custom"])
        .collect();
    let Some(op) = api
        .paths
        .paths
        .get_mut("/v1/primitives")
        .and_then(|item| item.get.as_mut())
    else {
        return;
    };
    for p in op.parameters.iter_mut().flatten() {
        if let RefOr::T(p) = p
            && p.name == "model"
        {
            p.schema = Some(RefOr::T(Schema::Object(
                ObjectBuilder::new()
                    .schema_type(Type::String)
                    .enum_values(Some(names.clone()))
                    .build(),
            )));
        }
    }
}

/// The router of `reachsynth serve`: the documented routes behind the access guard
/// (`gate::guard`), `/v1/openapi.json`, the Swagger UI at `/docs`, and a JSON 404 for
/// anything else; security headers on every answer, CORS when configured.
pub fn router(state: AppState, limits: &super::http::HttpLimits) -> Router {
    let (routes, mut api) = documented_routes();
    with_model_names(&mut api);
    with_access_rules(&mut api);
    let app = routes
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            super::gate::guard,
        ))
        .route_layer(axum::middleware::from_fn_with_state(state.clone(), observe))
        .merge(utoipa_swagger_ui::SwaggerUi::new("/docs").url("/v1/openapi.json", api))
        .route("/", axum::routing::get(index))
        .route(
            "/console/app.js",
            axum::routing::get(super::console::app_js),
        )
        .route(
            "/console/app.css",
            axum::routing::get(super::console::app_css),
        )
        .fallback(|| async {
            ApiError::new(
                StatusCode::NOT_FOUND,
                None,
                "no such route (see /v1/openapi.json)",
            )
        })
        .method_not_allowed_fallback(|method: axum::http::Method| async move {
            ApiError::new(
                StatusCode::METHOD_NOT_ALLOWED,
                None,
                format!("this route does not take {method} (see /v1/openapi.json)"),
            )
        })
        .layer(DefaultBodyLimit::max(limits.max_body_bytes))
        .layer(axum::middleware::from_fn(super::gate::security_headers))
        .layer(axum::Extension(limits.clone()))
        .with_state(state);
    match super::gate::cors_layer(&limits.cors_allowed_origins) {
        Some(cors) => app.layer(cors),
        None => app,
    }
}

/// `GET /`: the web console for a browser (`Accept: text/html`), else where to go from here.
async fn index(headers: axum::http::HeaderMap) -> Response {
    if super::console::wants_html(&headers) {
        return super::console::index();
    }
    Json(json!({
        "service": "reachsynth",
        "version": env!("CARGO_PKG_VERSION"),
        "links": {
            "documentation": "/docs",
            "openapi": "/v1/openapi.json",
            "jobs": "/v1/jobs",
            "primitives": "/v1/primitives",
            "health": "/healthz",
            "metrics": "/metrics",
            "console": "/ (with Accept: text/html)"
        }
    }))
    .into_response()
}

/// `/healthz`: `status` and the workers' state.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct Health {
    /// `ok`, or `unavailable` when workers were started and none is alive (an API-only server,
    /// `--workers 0`, is `ok` with none).
    pub(super) status: String,
    #[serde(flatten)]
    pub(super) workers: super::jobs::WorkerHealth,
}

#[utoipa::path(get, path = "/healthz", tag = "operations",
    responses((status = 200, description = "The service is up and at least one worker is alive (or it runs none)", body = Health),
        (status = 503, description = "Workers were started and none is alive", body = Health)))]
async fn healthz(State(s): State<AppState>) -> Response {
    let workers = s.pool.health();
    let up = workers.alive > 0 || workers.workers == 0;
    let body = Health {
        status: if up { "ok" } else { "unavailable" }.into(),
        workers,
    };
    let code = if up {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (code, Json(body)).into_response()
}

/// Prometheus text format: jobs by status, queue depth, busy workers, stored primitives.
#[utoipa::path(get, path = "/metrics", tag = "operations",
    responses((status = 200, description = "Prometheus text format", body = String, content_type = "text/plain")))]
async fn metrics(State(s): State<AppState>) -> ApiResult<Response> {
    let mut out = String::from("# TYPE reachsynth_jobs gauge\n");
    let mut queued = 0;
    for status in JobStatus::ALL {
        let n = s.store.count_jobs(Some(status)).await?;
        if status == JobStatus::Queued {
            queued = n;
        }
        let status = status.as_str();
        out.push_str(&format!("reachsynth_jobs{{status=\"{status}\"}} {n}\n"));
    }
    out.push_str(&format!(
        "# TYPE reachsynth_queue_depth gauge\nreachsynth_queue_depth {queued}\n"
    ));
    out.push_str(&format!(
        "# TYPE reachsynth_workers_busy gauge\nreachsynth_workers_busy {}\n",
        s.pool.running_count()
    ));
    let prims = s.store.count_primitives().await?;
    out.push_str(&format!(
        "# TYPE reachsynth_primitives gauge\nreachsynth_primitives {prims}\n"
    ));
    out.push_str(&s.metrics.render());
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out).into_response())
}

impl From<crate::input::InputError> for ApiError {
    /// 400 for the body as a whole (not JSON, duplicate keys, not an object), 422 for a member.
    fn from(e: crate::input::InputError) -> ApiError {
        let status = if e.field == "body" {
            StatusCode::BAD_REQUEST
        } else {
            StatusCode::UNPROCESSABLE_ENTITY
        };
        ApiError {
            field: Some(e.field),
            ..ApiError::new(status, None, e.message)
        }
    }
}

pub(super) fn parse_vector(field: &str, text: &str) -> ApiResult<Vec<f64>> {
    let v: Result<Vec<f64>, _> = text.split(',').map(|x| x.trim().parse::<f64>()).collect();
    v.ok()
        .filter(|v| !v.is_empty() && v.len() <= 1000 && v.iter().all(|x| x.is_finite()))
        .ok_or_else(|| {
            ApiError::bad_parameter(field, "comma-separated finite numbers (at most 1000)")
        })
}

/// 400 naming the first query parameter not in `known`.
pub(super) fn known_parameters(q: &HashMap<String, String>, known: &[&str]) -> ApiResult<()> {
    let mut unknown: Vec<&String> = q.keys().filter(|k| !known.contains(&k.as_str())).collect();
    unknown.sort();
    match unknown.first() {
        Some(k) => Err(ApiError::bad_parameter(
            k,
            format!(
                "unknown query parameter; this route takes {}",
                known.join(", ")
            ),
        )),
        None => Ok(()),
    }
}

pub(super) fn internal(message: impl Into<String>) -> ApiError {
    let message = message.into();
    ApiError {
        cause: Some(message.clone()),
        ..ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, None, message)
    }
}

/// Most requests of one control batch.
pub(super) const MAX_CONTROL_BATCH: usize = 10_000;

/// A control body answered in its shape.
pub(super) enum ControlAnswers<A> {
    One(A),
    /// One result per request, in order.
    Batch(Vec<Result<A, ControlError>>),
}

/// Answers a control body: a request object (a refused request is a 422 naming its field)
/// or an array of at most [`MAX_CONTROL_BATCH`] of them (each answered or refused on its
/// own); anything else is a 400.
pub(super) fn answer_control_body<A>(
    request: &Value,
    answer: impl Fn(&Value) -> Result<A, ControlError>,
) -> ApiResult<ControlAnswers<A>> {
    match request {
        Value::Array(rs) if rs.len() <= MAX_CONTROL_BATCH => {
            Ok(ControlAnswers::Batch(rs.iter().map(answer).collect()))
        }
        Value::Array(_) => Err(ApiError::invalid(
            "body",
            format!("at most {MAX_CONTROL_BATCH} requests per batch"),
        )),
        Value::Object(_) => match answer(request) {
            Ok(a) => Ok(ControlAnswers::One(a)),
            Err(e) => Err(ApiError {
                field: e.field,
                ..ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, None, e.message)
            }),
        },
        _ => Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            Some("body"),
            "a request object or an array of them",
        )),
    }
}

pub(super) fn cursor_and_limit(q: &HashMap<String, String>) -> ApiResult<(i64, i64)> {
    let cursor = match q.get("cursor") {
        Some(c) => c.parse::<i64>().ok().filter(|c| *c >= 0).ok_or_else(|| {
            ApiError::bad_parameter("cursor", "the `next_cursor` of a previous page")
        })?,
        None => 0,
    };
    let limit = match q.get("limit") {
        Some(l) => l
            .parse::<i64>()
            .ok()
            .filter(|l| (1..=500).contains(l))
            .ok_or_else(|| ApiError::bad_parameter("limit", "an integer in 1..=500"))?,
        None => 50,
    };
    Ok((cursor, limit))
}

/// The `from`, `to` and `dims` query parameters of the set endpoints.
pub(super) fn set_window(q: &HashMap<String, String>) -> ApiResult<SetWindow> {
    known_parameters(q, &["from", "to", "dims"])?;
    let num = |f: &str, default: f64| -> ApiResult<f64> {
        match q.get(f) {
            Some(t) => t
                .parse::<f64>()
                .ok()
                .filter(|v| !v.is_nan())
                .ok_or_else(|| ApiError::bad_parameter(f, "a number")),
            None => Ok(default),
        }
    };
    let (from, to) = (num("from", f64::NEG_INFINITY)?, num("to", f64::INFINITY)?);
    let dims = match q.get("dims") {
        Some(t) => Some(
            t.split(',')
                .map(|d| d.trim().parse::<usize>())
                .collect::<Result<Vec<_>, _>>()
                .ok()
                .filter(|d| !d.is_empty() && d.len() <= 64)
                .ok_or_else(|| ApiError::bad_parameter("dims", "comma-separated state indices"))?,
        ),
        None => None,
    };
    Ok(SetWindow { from, to, dims })
}
