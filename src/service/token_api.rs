//! Routes of access control (api/service.md "Access control"): the admin's token routes and
//! `GET /v1/whoami`. Thin handlers over `auth` and the store.

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

use super::api::{ApiError, ApiResult, AppState, ErrorBody};
use super::auth::{Caller, check_quotas, check_token_name, issue_token, parse_expiry};
use super::http::{IdPath, JsonBody};
use super::store::{Role, TokenQuotas, TokenRecord};

/// The body of `POST /v1/tokens`.
#[derive(serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TokenRequest {
    /// The owner of what the token creates: 1 to 64 of `A-Z a-z 0-9 . _ @ -`.
    name: String,
    role: Role,
    /// A duration (`90d`, `12h`, `30m`, `45s`, `2w`) or a UTC date or time (`2027-01-31`,
    /// `2027-01-31T12:00:00Z`); absent: never expires.
    #[serde(default)]
    expires: Option<String>,
    /// Jobs of the owner that may wait in the queue at once (default `quota_max_queued_jobs`).
    #[serde(default)]
    max_queued_jobs: Option<i64>,
    /// Jobs of the owner that may run at once (default `quota_max_running_jobs`).
    #[serde(default)]
    max_running_jobs: Option<i64>,
    /// Requests per minute (default `quota_requests_per_minute`).
    #[serde(default)]
    requests_per_minute: Option<i64>,
}

/// A new token: the bearer string, shown only in this answer, and its record.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct IssuedToken {
    /// `rsk_<id>_<secret>`: send it as `Authorization: Bearer …`. Only its digest is stored.
    token: String,
    #[serde(flatten)]
    record: TokenRecord,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct TokenList {
    tokens: Vec<TokenRecord>,
}

/// The caller as the server sees it.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct Whoami {
    /// `tokens` or `none`.
    auth: String,
    /// The token's name (`None` with `auth = "none"`).
    owner: Option<String>,
    role: Role,
    token_id: Option<String>,
    #[serde(flatten)]
    quotas: TokenQuotas,
}

/// `POST /v1/tokens` (admin): makes a token; the answer is the only time its secret is shown.
#[utoipa::path(post, path = "/v1/tokens", tag = "access",
    request_body(content = TokenRequest, content_type = "application/json"),
    responses(
        (status = 201, description = "Made; `token` is shown only here", body = IssuedToken),
        (status = 400, description = "Not a JSON object or duplicate keys", body = ErrorBody),
        (status = 422, description = "Invalid request (`field` names it)", body = ErrorBody)))]
pub async fn create_token(
    State(s): State<AppState>,
    JsonBody(body): JsonBody,
) -> ApiResult<Response> {
    let value = crate::input::parse_object(&body)?;
    let req: TokenRequest = crate::input::from_value(serde_json::Value::Object(value), "")?;
    check_token_name(&req.name).map_err(|m| ApiError::invalid("name", m.to_string()))?;
    let quotas = TokenQuotas {
        max_queued_jobs: req.max_queued_jobs,
        max_running_jobs: req.max_running_jobs,
        requests_per_minute: req.requests_per_minute,
    };
    check_quotas(&quotas).map_err(|(f, m)| ApiError::invalid(f, m))?;
    let expires_at_ms = req
        .expires
        .as_deref()
        .map(|e| parse_expiry(e, super::store::now_ms()))
        .transpose()
        .map_err(|m| ApiError::invalid("expires", m.to_string()))?;
    let (record, token) = issue_token(&s.store, &req.name, req.role, expires_at_ms, quotas)
        .await
        .map_err(|e| super::api::internal(e.to_string()))?;
    tracing::info!(token = record.id.as_str(), name = record.name.as_str(), role = %record.role, "token created");
    Ok((StatusCode::CREATED, Json(IssuedToken { token, record })).into_response())
}

/// `GET /v1/tokens` (admin): every token, revoked and expired ones included (no secrets).
#[utoipa::path(get, path = "/v1/tokens", tag = "access",
    responses((status = 200, description = "The tokens, oldest first", body = TokenList)))]
pub async fn list_tokens(State(s): State<AppState>) -> ApiResult<Json<TokenList>> {
    Ok(Json(TokenList {
        tokens: s.store.tokens().await?,
    }))
}

/// `DELETE /v1/tokens/{id}` (admin): revokes a token; requests with it are refused from now
/// on, on every server of the store.
#[utoipa::path(delete, path = "/v1/tokens/{id}", tag = "access",
    params(("id" = String, Path, description = "Token id (the 16 hex digits after rsk_)")),
    responses((status = 200, description = "Revoked (or already revoked)", body = TokenRecord),
        (status = 404, description = "No such token", body = ErrorBody)))]
pub async fn revoke_token(
    State(s): State<AppState>,
    IdPath(id): IdPath,
) -> ApiResult<Json<TokenRecord>> {
    if s.store.token(&id).await?.is_none() {
        return Err(ApiError::not_found("token", &id));
    }
    let mut revoked = s.store.revoke_tokens(&id).await?;
    tracing::info!(token = id.as_str(), "token revoked");
    revoked
        .pop()
        .map(Json)
        .ok_or_else(|| ApiError::not_found("token", &id))
}

/// `GET /v1/whoami`: the caller's owner name, role and quotas.
#[utoipa::path(get, path = "/v1/whoami", tag = "access",
    responses((status = 200, description = "The caller", body = Whoami)))]
pub async fn whoami(State(s): State<AppState>, caller: Caller) -> Json<Whoami> {
    Json(Whoami {
        auth: s.gate.mode.as_str().into(),
        owner: caller.owner,
        role: caller.role,
        token_id: caller.token_id,
        quotas: caller.quotas,
    })
}
