//! The job routes: submission (with idempotency keys), status, lists, cancellation, results.

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::auth::Caller;
use super::gate::require_owner;
use super::http::{IdPath, JsonBody, QueryParams};
use super::jobs::new_id;
use super::store::{JobStatus, NewJob, Submitted};

use super::api::*;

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
pub(super) async fn submit_job(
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
pub(super) async fn job_result(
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

#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "The answer", body = JobView), (status = 404, description = "No such resource", body = ErrorBody)))]
pub(super) async fn get_job(
    State(s): State<AppState>,
    IdPath(id): IdPath,
) -> ApiResult<Json<JobView>> {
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

/// `GET /v1/jobs?status=&limit=&cursor=`.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs",
    params(
        ("status" = Option<JobStatus>, Query, description = "Only jobs in this state"),
        ("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "Page size, default 50"),
        ("cursor" = Option<String>, Query, pattern = "^[0-9]{1,18}$", description = "`next_cursor` of the previous page")),
    responses((status = 200, description = "The answer", body = JobList), (status = 400, description = "An unknown or ill-formed query parameter (named in `field`)", body = ErrorBody)))]
pub(super) async fn list_jobs(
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
pub(super) async fn cancel_job(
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
pub(super) async fn delete_job_result(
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
