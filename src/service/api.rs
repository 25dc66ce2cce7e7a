//! The HTTP API (`/v1`, JSON): thin handlers over the store and the worker pool. Errors are one
//! type, [`ApiError`], answered as `{"error": {"field": …, "message": …}}`.

use std::collections::HashMap;
use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use serde_json::{Value, json};

use super::auth::Caller;
use super::gate::require_owner;
use super::http::{IdPath, JsonBody, QueryParams};
use super::jobs::{WorkerPool, new_id};
use super::queries::{Caches, QueryError, SetWindow};
use super::store::{JobKind, JobStatus, NewJob, PrimitiveFilter, Store, Submitted};
use crate::synth::certified::{ControlAnswer, ControlError, ControlRequest};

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

/// `{"error": {"field", "message"}}`: the body of every error answer.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    error: ErrorDetail,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// The offending member as a JSON path (`steps`, `options.controller_order`,
    /// `initial_set.generators`), query parameter, header, `id`, `body`, or null.
    field: Option<String>,
    message: String,
}

/// Links of a job: itself, its primitive once it succeeded, its result (reach jobs).
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct JobLinks {
    #[serde(rename = "self")]
    self_: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    primitive: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    result: Option<String>,
}

/// A job as answered: its record, links, and (from `GET /v1/jobs/{id}`) the problem as
/// submitted.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct JobView {
    #[serde(flatten)]
    job: super::store::JobRecord,
    links: JobLinks,
    /// The body as submitted without the job's keys (single-job answers only).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    problem: Option<Value>,
}

impl JobView {
    fn new(job: super::store::JobRecord) -> JobView {
        let links = JobLinks {
            self_: format!("/v1/jobs/{}", job.id),
            primitive: job
                .primitive_id
                .as_ref()
                .map(|p| format!("/v1/primitives/{p}")),
            result: (job.kind == JobKind::Reach && job.status == JobStatus::Succeeded)
                .then(|| format!("/v1/jobs/{}/result", job.id)),
        };
        JobView {
            job,
            links,
            problem: None,
        }
    }

    /// The view of a job in a list: its progress without the trust-region history (lists stay
    /// small; `GET /v1/jobs/{id}` has it).
    fn listed(mut job: super::store::JobRecord) -> JobView {
        if let Some(Value::Object(p)) = job.progress.as_mut() {
            p.remove("trust_region_history");
        }
        JobView::new(job)
    }
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct JobList {
    jobs: Vec<JobView>,
    /// Pass as `cursor` for the next page; null on the last page.
    next_cursor: Option<String>,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct SelfLink {
    #[serde(rename = "self")]
    pub(super) self_: String,
}

/// A primitive's metadata with its link.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveSummary {
    #[serde(flatten)]
    meta: super::store::PrimitiveRecord,
    links: SelfLink,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveList {
    primitives: Vec<PrimitiveSummary>,
    next_cursor: Option<String>,
}

/// Metadata (the fields of `PrimitiveRecord`) plus `document`, the controller document of
/// api/controller.md (stored JSON text, not re-serialized).
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveView {
    #[serde(flatten)]
    meta: super::store::PrimitiveRecord,
    #[schema(value_type = Object)]
    document: Box<serde_json::value::RawValue>,
}

/// `{"t", "set", "interval_hull"}`: a set of api/sets.md with its time (`[t0, t1]`, or `[t]`
/// for a time-point set) and box hull.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // written as text by `queries::set_view_json`; this is its schema
pub struct TimedSetView {
    t: Vec<f64>,
    #[schema(value_type = Object)]
    set: Value,
    #[schema(value_type = Object)]
    interval_hull: Value,
}

#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // written as text (stored sets are spliced, not re-serialized)
pub struct ReachableSets {
    time_interval_sets: Vec<TimedSetView>,
}

/// The result of a reachability job: the format of `reachsynth reach` (api/reach.md) with the
/// sets restricted to the requested window.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // streamed as text by `queries::reach_result`; this is its schema
pub struct ReachJobResult {
    job_id: String,
    time_interval_sets: Vec<TimedSetView>,
    /// `t` has one entry for these.
    time_point_sets: Vec<TimedSetView>,
    /// Algorithm, steps, time_step, seconds, max_generators.
    #[schema(value_type = Object)]
    stats: Value,
    /// The options of the run, defaults filled in.
    #[schema(value_type = Object)]
    options: Value,
}

/// `POST /v1/primitives/{id}/control` bodies: one request or a batch of up to 10,000.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // read by `ControlRequest::from_json` (member-naming errors); its shape
pub enum ControlBody {
    One(ControlRequest),
    Batch(Vec<ControlRequest>),
}

/// The answer to a control body, in its shape.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ControlResponse {
    One(ControlAnswer),
    Batch(Vec<ControlElement>),
}

/// One element of a batch answer: an answer, or why the request at this index got none.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ControlElement {
    Answer(ControlAnswer),
    Refused { error: ControlError },
}

/// What `DELETE /v1/jobs/{id}?purge=true` deleted.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct DeletedJob {
    job: String,
    primitives: Vec<String>,
}

/// The answer of `DELETE /v1/jobs/{id}`: the job after a cancellation, or what a purge deleted.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum CancelAnswer {
    Job(Box<JobView>),
    Purged { deleted: DeletedJob },
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct DeletedPrimitive {
    primitive: String,
    reachable_sets: u64,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveDeletion {
    deleted: DeletedPrimitive,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct DeletedResult {
    result: String,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ResultDeletion {
    deleted: DeletedResult,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct SuccessorView {
    id: String,
    /// The containment margin `1 − s` of the edge (api/library.md): the final set still fits
    /// if the successor's initial set shrinks about its centre by this fraction.
    margin: f64,
    links: SelfLink,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct SuccessorList {
    successors: Vec<SuccessorView>,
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
        .routes(routes!(submit_job, list_jobs))
        .routes(routes!(get_job, cancel_job))
        .routes(routes!(list_primitives))
        .routes(routes!(get_primitive, delete_primitive))
        .routes(routes!(reachable_sets))
        .routes(routes!(super::plot_api::primitive_plot))
        .routes(routes!(job_result, delete_job_result))
        .routes(routes!(super::plot_api::job_result_plot))
        .routes(routes!(control))
        .routes(routes!(successors))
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
    status: String,
    #[serde(flatten)]
    workers: super::jobs::WorkerHealth,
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

/// `POST /v1/jobs`: a reach-avoid problem (api/problem.md) plus optional `name`, `tags`,
/// `priority`, `kind`; checked completely before it is stored (`submission`); 202 with the job
/// and its `Location`.
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    params(("Idempotency-Key" = Option<String>, Header,
        description = "A client token (1 to 200 printable ASCII characters): the same request with the same key returns the first job")),
    request_body(content = Object, content_type = "application/json",
        description = "A reach-avoid problem (api/problem.md) plus optional `name`, `tags`, `priority`, `kind`",
        example = json!({
            "name": "van der pol, thesis Ex. 5.1",
            "tags": ["example"],
            "model": "vanderpol",
            "initial_set": {"type": "zonotope", "center": [1.4, 2.4], "generators": [[0.6, 0], [0, 0.6]]},
            "input_set": {"type": "interval", "lower": [-2], "upper": [2]},
            "target": [1.93, -0.47],
            "time_horizon": 1.0,
            "steps": 2,
            "substeps": 4,
            "algorithm": "gsc"
        })),
    responses(
        (status = 202, description = "Stored and queued; `Location` is the job", body = JobView),
        (status = 200, description = "The same request with the same `Idempotency-Key` again: the first job", body = JobView),
        (status = 400, description = "Not a JSON object, duplicate keys, or a malformed `Idempotency-Key`", body = ErrorBody),
        (status = 413, description = "Body larger than max_body_bytes", body = ErrorBody),
        (status = 415, description = "Content-Type is not JSON", body = ErrorBody),
        (status = 422, description = "Invalid problem (`field` names it), or an `Idempotency-Key` used for a different request", body = ErrorBody)))]
async fn submit_job(
    State(s): State<AppState>,
    caller: Caller,
    headers: axum::http::HeaderMap,
    JsonBody(body): JsonBody,
) -> ApiResult<Response> {
    let key = idempotency_key(&headers)?;
    // A replay under a used key is answered with its job whatever the queue holds now.
    let replay = match &key {
        Some(k) => s.store.idempotency_key_used(k).await?,
        None => false,
    };
    if !replay {
        s.gate.admit_jobs(&s.store, &caller, 1).await?;
    }
    // Off the runtime's threads: the dry run simulates the nominal trajectory.
    let job = tokio::task::spawn_blocking(move || super::submission::parse_submission(&body))
        .await
        .map_err(|e| internal(format!("submission check: {e}")))??;
    let id = new_id("j");
    let new_job = NewJob {
        id: &id,
        kind: job.kind,
        name: job.name.as_deref(),
        tags: &job.tags,
        priority: job.priority,
        problem: &job.problem_json,
        owner: caller.owner.as_deref(),
    };
    let (code, record) = match key {
        None => (StatusCode::ACCEPTED, s.store.insert_job(&new_job).await?),
        Some(key) => match s.store.insert_job_once(&key, &new_job).await? {
            Submitted::New(record) => (StatusCode::ACCEPTED, record),
            Submitted::Replayed(record) => (StatusCode::OK, record),
            Submitted::KeyReused(record) => {
                return Err(ApiError::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    Some("Idempotency-Key"),
                    format!(
                        "this key was used for job {} with a different request; use a new key \
                         for a new job",
                        record.id
                    ),
                ));
            }
        },
    };
    if code == StatusCode::ACCEPTED {
        s.pool.notify();
        tracing::info!(job = record.id.as_str(), kind = job.kind.as_str(), "queued");
    }
    let location = format!("/v1/jobs/{}", record.id);
    Ok((
        code,
        [(header::LOCATION, location)],
        Json(JobView::new(record)),
    )
        .into_response())
}

/// Longest `Idempotency-Key`.
const MAX_IDEMPOTENCY_KEY_BYTES: usize = 200;

/// The `Idempotency-Key` header, if given: 1 to 200 printable ASCII characters.
fn idempotency_key(headers: &axum::http::HeaderMap) -> ApiResult<Option<String>> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    v.to_str()
        .ok()
        .filter(|k| {
            !k.is_empty()
                && k.len() <= MAX_IDEMPOTENCY_KEY_BYTES
                && k.bytes().all(|b| b.is_ascii_graphic())
        })
        .map(|k| Some(k.to_string()))
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::BAD_REQUEST,
                Some("Idempotency-Key"),
                format!(
                    "must be 1 to {MAX_IDEMPOTENCY_KEY_BYTES} printable ASCII characters without spaces"
                ),
            )
        })
}

/// `GET /v1/jobs/{id}/result?from=&to=&dims=`: the result of a succeeded reachability job
/// (api/reach.md), its sets restricted to a time window and optionally projected.
#[utoipa::path(get, path = "/v1/jobs/{id}/result", tag = "jobs",
    params(
        ("id" = String, Path, description = "Job id"),
        ("from" = Option<f64>, Query, description = "Window start (default −∞)"),
        ("to" = Option<f64>, Query, description = "Window end (default +∞); a window with `to` < `from` holds no set"),
        ("dims" = Option<String>, Query, pattern = r"^[0-9]{1,3}(,[0-9]{1,3}){0,63}$", description = "Comma-separated state indices to project onto (each below the state dimension)")),
    responses((status = 200, description = "The answer", body = ReachJobResult), (status = 404, description = "No such resource", body = ErrorBody),
        (status = 409, description = "Not a succeeded reachability job", body = ErrorBody),
        (status = 400, description = "An unknown or ill-formed query parameter (named in `field`)", body = ErrorBody)))]
async fn job_result(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Response> {
    let window = set_window(&q)?;
    let stream = super::queries::reach_result(&s.store, &id, window).await?;
    Ok((
        [(header::CONTENT_TYPE, "application/json")],
        axum::body::Body::from_stream(stream),
    )
        .into_response())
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

#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "The answer", body = JobView), (status = 404, description = "No such resource", body = ErrorBody)))]
async fn get_job(State(s): State<AppState>, IdPath(id): IdPath) -> ApiResult<Json<JobView>> {
    let job = s
        .store
        .job(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", &id))?;
    let mut view = JobView::new(job);
    if let Some(text) = s.store.job_problem(&id).await? {
        view.problem = Some(
            serde_json::from_str(&text).map_err(|e| internal(format!("stored problem: {e}")))?,
        );
    }
    Ok(Json(view))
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

/// `GET /v1/jobs?status=&limit=&cursor=`.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs",
    params(
        ("status" = Option<JobStatus>, Query, description = "Only jobs in this state"),
        ("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "Page size, default 50"),
        ("cursor" = Option<String>, Query, pattern = "^[0-9]{1,18}$", description = "`next_cursor` of the previous page")),
    responses((status = 200, description = "The answer", body = JobList), (status = 400, description = "An unknown or ill-formed query parameter (named in `field`)", body = ErrorBody)))]
async fn list_jobs(
    State(s): State<AppState>,
    QueryParams(q): QueryParams,
) -> ApiResult<Json<JobList>> {
    known_parameters(&q, &["status", "limit", "cursor"])?;
    let status = match q.get("status") {
        Some(st) => Some(JobStatus::parse(st).ok_or_else(|| {
            ApiError::bad_parameter(
                "status",
                "one of queued, running, succeeded, failed, cancelled",
            )
        })?),
        None => None,
    };
    let (cursor, limit) = cursor_and_limit(&q)?;
    let jobs = s.store.jobs(status, cursor, limit).await?;
    let next = (jobs.len() as i64 == limit).then(|| jobs.last().map(|j| j.seq.to_string()));
    Ok(Json(JobList {
        jobs: jobs.into_iter().map(JobView::listed).collect(),
        next_cursor: next.flatten(),
    }))
}

/// `DELETE /v1/jobs/{id}`: a queued job is cancelled (200); a running one is asked to stop and
/// answers `cancelling` (202; it becomes `cancelled` at its next check point); an ended job is
/// 409. With `?purge=true`, an ended job is deleted with what it produced (its primitive and
/// reachable sets, or its reachability result).
#[utoipa::path(delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id"),
        ("purge" = Option<bool>, Query, description = "`true`: delete an ended job with its primitive or result")),
    responses((status = 200, description = "The queued job, now cancelled; or, with purge, what was deleted", body = CancelAnswer),
        (status = 202, description = "The running job, now cancelling: it stops at its next check point", body = CancelAnswer),
        (status = 400, description = "An unknown or ill-formed query parameter, or a malformed body", body = ErrorBody),
        (status = 404, description = "No such resource", body = ErrorBody),
        (status = 409, description = "Without purge: the job has already ended; with purge: it has not", body = ErrorBody)))]
async fn cancel_job(
    State(s): State<AppState>,
    caller: Caller,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Response> {
    known_parameters(&q, &["purge"])?;
    let purge = match q.get("purge").map(String::as_str) {
        None | Some("false") => false,
        Some("true") => true,
        Some(_) => return Err(ApiError::bad_parameter("purge", "true or false")),
    };
    let before = s
        .store
        .job(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", &id))?;
    require_owner(&caller, "job", &id, before.owner.as_deref())?;
    if purge {
        let Some(primitives) = s.store.purge_job(&id).await? else {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                None,
                format!(
                    "job {id} is {}; only an ended job is purged (DELETE without purge cancels it)",
                    before.status.as_str()
                ),
            ));
        };
        for p in &primitives {
            s.caches.forget(p);
        }
        s.automaton.remove(&primitives);
        tracing::info!(job = id.as_str(), primitives = primitives.len(), "purged");
        return Ok(Json(CancelAnswer::Purged {
            deleted: DeletedJob {
                job: id,
                primitives,
            },
        })
        .into_response());
    }
    if before.status.is_final() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            None,
            format!(
                "job {id} has already ended ({}); there is nothing to cancel (?purge=true deletes it)",
                before.status.as_str()
            ),
        ));
    }
    let job = s
        .store
        .cancel(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("job", &id))?;
    let code = match job.status {
        JobStatus::Cancelling => {
            s.pool.cancel_running(&id);
            StatusCode::ACCEPTED
        }
        _ => StatusCode::OK,
    };
    Ok((code, Json(CancelAnswer::Job(Box::new(JobView::new(job))))).into_response())
}

/// `DELETE /v1/jobs/{id}/result`: deletes the stored sets of a reachability job (the job
/// stays, as history).
#[utoipa::path(delete, path = "/v1/jobs/{id}/result", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "What was deleted", body = ResultDeletion),
        (status = 404, description = "No such job, or it has no result", body = ErrorBody)))]
async fn delete_job_result(
    State(s): State<AppState>,
    caller: Caller,
    IdPath(id): IdPath,
) -> ApiResult<Json<ResultDeletion>> {
    let Some(job) = s.store.job(&id).await? else {
        return Err(ApiError::not_found("job", &id));
    };
    require_owner(&caller, "job", &id, job.owner.as_deref())?;
    if !s.store.delete_reach_result(&id).await? {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            None,
            format!("job {id} has no stored result"),
        ));
    }
    Ok(Json(ResultDeletion {
        deleted: DeletedResult { result: id },
    }))
}

/// `DELETE /v1/primitives/{id}`: deletes a primitive with its reachable sets; planners no
/// longer see it (its job keeps `primitive_id` as history).
#[utoipa::path(delete, path = "/v1/primitives/{id}", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    responses((status = 200, description = "What was deleted", body = PrimitiveDeletion),
        (status = 404, description = "No such resource", body = ErrorBody)))]
async fn delete_primitive(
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
async fn list_primitives(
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

pub(super) fn internal(message: impl Into<String>) -> ApiError {
    let message = message.into();
    ApiError {
        cause: Some(message.clone()),
        ..ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, None, message)
    }
}

/// `GET /v1/primitives/{id}`: metadata plus the controller document (api/controller.md).
#[utoipa::path(get, path = "/v1/primitives/{id}", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    responses((status = 200, description = "The answer", body = PrimitiveView), (status = 404, description = "No such resource", body = ErrorBody)))]
async fn get_primitive(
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
async fn reachable_sets(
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
async fn control(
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

/// `GET /v1/primitives/{id}/successors`: primitives of the same model whose initial set, moved
/// along the declared invariance of this primitive's problem, contains its final set. Cached
/// until a primitive is added.
#[utoipa::path(get, path = "/v1/primitives/{id}/successors", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id")),
    responses((status = 200, description = "The answer", body = SuccessorList), (status = 404, description = "No such resource", body = ErrorBody)))]
async fn successors(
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
