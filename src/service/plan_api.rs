//! Routes of planning (api/planner.md): `POST /v1/plan`, `GET /v1/plans/{id}`,
//! `POST /v1/plans/{id}/control`. Thin handlers: the search, the checker and the executor are
//! `planner::plan`'s; a plan its checker rejects is never answered (a 500, logged with the
//! defect).

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::api::{
    ApiError, ApiResult, AppState, ControlAnswers, ErrorBody, answer_control_body, internal,
};
use super::auth::Caller;
use super::http::{IdPath, JsonBody};
use super::store::PlanRecord;
use crate::planner::commonroad::{ScenarioPlanRequest, request_from_scenario};
use crate::planner::plan::execute::{PlanControlAnswer, PlanExecutor};
use crate::planner::plan::{PlanAnswer, PlanFailure, PlanStatus, parse_request, solve};
use crate::synth::certified::{ControlError, ControlRequest};

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PlanLinks {
    #[serde(rename = "self")]
    self_: String,
    control: String,
    library: String,
}

/// A stored plan: its record, links and the answer (api/planner.md).
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PlanView {
    #[serde(flatten)]
    record: PlanRecord,
    links: PlanLinks,
    #[schema(value_type = Object)]
    answer: Box<serde_json::value::RawValue>,
    /// The request as posted (`GET` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    request: Option<Box<serde_json::value::RawValue>>,
}

fn links(record: &PlanRecord) -> PlanLinks {
    PlanLinks {
        self_: format!("/v1/plans/{}", record.id),
        control: format!("/v1/plans/{}/control", record.id),
        library: format!("/v1/libraries/{}", record.library),
    }
}

fn raw(text: String) -> ApiResult<Box<serde_json::value::RawValue>> {
    serde_json::value::RawValue::from_string(text)
        .map_err(|e| internal(format!("stored plan: {e}")))
}

/// The API error of a planning failure: 422 for the request, 500 (logged) for the rest.
pub(super) fn failure_response(e: PlanFailure) -> ApiError {
    match e {
        PlanFailure::Input(e) => e.into(),
        PlanFailure::Rejected(defect) => {
            tracing::error!(
                step = ?defect.step,
                kind = ?defect.kind,
                message = defect.message.as_str(),
                "the plan checker rejected the search's plan; no plan is answered"
            );
            ApiError {
                cause: Some(format!("plan checker: {defect}")),
                ..ApiError::new(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    None,
                    "the planner produced a plan its checker rejects (a bug); no plan is answered",
                )
            }
        }
        PlanFailure::Search(e) => internal(format!("search: {e}")),
    }
}

/// A request as posted: a planning request, or a CommonRoad scenario.
enum Incoming {
    Plain(Box<crate::planner::plan::PlanRequest>),
    Scenario(ScenarioPlanRequest),
}

/// `POST /v1/plan`: a planning request over a stored library; the verified plan or the reason
/// there is none, stored for audit.
#[utoipa::path(post, path = "/v1/plan", tag = "plans",
    request_body(content = Object, content_type = "application/json",
        description = "A planning request (api/planner.md) with `library`, the library id; or `{\"library\", \"scenario\": {\"xml\", \"planning_problem\", \"velocity_state\", \"orientation_state\"}, \"limits\", \"search\"}` with a CommonRoad 2020a scenario"),
    responses(
        (status = 200, description = "Answered (a verified plan, or `no_plan` with the reason); stored", body = PlanView),
        (status = 400, description = "Not a JSON object or duplicate keys", body = ErrorBody),
        (status = 404, description = "No such library", body = ErrorBody),
        (status = 409, description = "The library cannot be planned over (no valid primitive)", body = ErrorBody),
        (status = 413, description = "Body larger than max_body_bytes", body = ErrorBody),
        (status = 415, description = "Content-Type is not JSON", body = ErrorBody),
        (status = 422, description = "Invalid request (`field` names it)", body = ErrorBody)))]
pub async fn plan(
    State(s): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody,
) -> ApiResult<Response> {
    let (incoming, text) = tokio::task::spawn_blocking(move || {
        let object = crate::input::parse_object(&body)?;
        let scenario = object.contains_key("scenario");
        let value = Value::Object(object);
        let text = value.to_string();
        let incoming = if scenario {
            Incoming::Scenario(crate::input::from_value(value, "")?)
        } else {
            Incoming::Plain(Box::new(parse_request(value)?))
        };
        Ok::<_, crate::input::InputError>((incoming, text))
    })
    .await
    .map_err(|e| internal(format!("plan request: {e}")))??;
    let library_id = match &incoming {
        Incoming::Plain(r) => r.library.clone(),
        Incoming::Scenario(r) => r.library.clone(),
    }
    .ok_or_else(|| ApiError::invalid("library", "the id of the library to plan over"))?;
    if s.store.library(&library_id).await?.is_none() {
        return Err(ApiError::not_found("library", &library_id));
    }
    let lib = super::queries::planning_library(&s.store, &s.caches, &library_id).await?;
    let answer = tokio::task::spawn_blocking(move || {
        let req = match incoming {
            Incoming::Plain(r) => *r,
            Incoming::Scenario(r) => request_from_scenario(&r, &lib).map_err(PlanFailure::Input)?,
        };
        solve(&lib, &req)
    })
    .await
    .map_err(|e| internal(format!("planner: {e}")))?
    .map_err(failure_response)?;
    let json = serde_json::to_string(&answer).map_err(|e| internal(e.to_string()))?;
    let id = super::jobs::new_id("p");
    let record = s
        .store
        .insert_plan(
            &id,
            &library_id,
            answer.status == PlanStatus::Found,
            &text,
            &json,
            caller.owner.as_deref(),
        )
        .await?;
    tracing::info!(
        plan = id.as_str(),
        library = library_id.as_str(),
        status = ?answer.status,
        steps = answer.steps.len(),
        expanded = answer.stats.expanded,
        "plan answered"
    );
    let location = format!("/v1/plans/{id}");
    Ok((
        StatusCode::OK,
        [(axum::http::header::LOCATION, location)],
        Json(PlanView {
            links: links(&record),
            record,
            answer: raw(json)?,
            request: None,
        }),
    )
        .into_response())
}

/// `GET /v1/plans/{id}`: a stored plan with its request.
#[utoipa::path(get, path = "/v1/plans/{id}", tag = "plans",
    params(("id" = String, Path, description = "Plan id")),
    responses((status = 200, description = "The plan", body = PlanView), (status = 404, description = "No such resource", body = ErrorBody)))]
pub async fn get_plan(State(s): State<AppState>, IdPath(id): IdPath) -> ApiResult<Json<PlanView>> {
    let (record, request, answer) = s
        .store
        .plan(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("plan", &id))?;
    Ok(Json(PlanView {
        links: links(&record),
        record,
        answer: raw(answer)?,
        request: Some(raw(request)?),
    }))
}

/// One answer of `/v1/plans/{id}/control`.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum PlanControlElement {
    Answer(PlanControlAnswer),
    Refused { error: ControlError },
}

/// A single answer or a batch, in the request's shape.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum PlanControlResponse {
    One(PlanControlAnswer),
    Batch(Vec<PlanControlElement>),
}

/// `POST /v1/plans/{id}/control`: the input of the plan's active step at a world-frame state
/// and world time (`{"t", "x_step", "x"}` or an array of them; api/planner.md).
#[utoipa::path(post, path = "/v1/plans/{id}/control", tag = "plans",
    params(("id" = String, Path, description = "Plan id")),
    request_body(content = Object, content_type = "application/json",
        description = "`{\"t\", \"x_step\", \"x\"}` in the world frame and clock, or an array of up to 10000 of them"),
    responses((status = 200, description = "An answer, or for a batch an answer or `{\"error\"}` per request", body = PlanControlResponse),
        (status = 400, description = "A malformed body", body = ErrorBody),
        (status = 404, description = "No such resource", body = ErrorBody),
        (status = 409, description = "The plan has no steps (no plan was found) or its library was deleted", body = ErrorBody),
        (status = 413, description = "Body larger than max_body_bytes", body = ErrorBody),
        (status = 415, description = "Content-Type is not JSON", body = ErrorBody),
        (status = 422, description = "A single request outside the plan's span or its verified sets, or malformed (`field` names the member)", body = ErrorBody)))]
pub async fn plan_control(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    JsonBody(body): JsonBody,
) -> ApiResult<Json<PlanControlResponse>> {
    let request: Value = crate::input::parse_value(&body)?;
    let (record, _, answer) = s
        .store
        .plan(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("plan", &id))?;
    if record.status != "found" {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            None,
            format!("plan {id} found no plan; there is nothing to execute"),
        ));
    }
    if s.store.library(&record.library).await?.is_none() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            None,
            format!(
                "the library {} of plan {id} was deleted; the plan cannot be executed",
                record.library
            ),
        ));
    }
    let lib = super::queries::planning_library(&s.store, &s.caches, &record.library).await?;
    let answer: PlanAnswer =
        serde_json::from_str(&answer).map_err(|e| internal(format!("stored plan {id}: {e}")))?;
    let exec = PlanExecutor::from_answer(&lib, &answer).map_err(|e| {
        ApiError::new(
            StatusCode::CONFLICT,
            None,
            format!("plan {id} cannot be executed over its library now: {e}"),
        )
    })?;
    let exec = Arc::new(exec);
    let answer_one = |r: &Value| ControlRequest::from_json(r).and_then(|r| exec.control(&r));
    Ok(Json(match answer_control_body(&request, answer_one)? {
        ControlAnswers::One(a) => PlanControlResponse::One(a),
        ControlAnswers::Batch(answers) => PlanControlResponse::Batch(
            answers
                .into_iter()
                .map(|a| match a {
                    Ok(a) => PlanControlElement::Answer(a),
                    Err(error) => PlanControlElement::Refused { error },
                })
                .collect(),
        ),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::plan::check::{DefectKind, PlanDefect};

    #[test]
    fn a_rejected_plan_is_a_logged_server_error() {
        let e = failure_response(PlanFailure::Rejected(PlanDefect {
            step: Some(2),
            kind: DefectKind::Collision,
            message: "touches obstacle 0".into(),
        }));
        assert_eq!(e.status, StatusCode::INTERNAL_SERVER_ERROR);
        assert!(e.cause.as_deref().unwrap().contains("touches obstacle 0"));
        assert!(
            !e.message.contains("obstacle"),
            "the client sees no internals"
        );
        let e = failure_response(PlanFailure::Input(crate::input::InputError::new(
            "goal.set", "bad",
        )));
        assert_eq!(
            (e.status, e.field.as_deref()),
            (StatusCode::UNPROCESSABLE_ENTITY, Some("goal.set"))
        );
    }
}
