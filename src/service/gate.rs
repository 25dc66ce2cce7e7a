//! The HTTP side of access control and load limits (api/service.md "Access control",
//! "Limits"): the middleware in front of every documented route that counts the request
//! against its route class's in-flight limit, authenticates its token and checks its role
//! ([`guard`]); the [`Caller`] extractor and the ownership check of the handlers
//! ([`require_owner`]); security headers on every answer; the CORS layer.

use std::sync::Arc;

use axum::extract::{FromRequestParts, MatchedPath, State};
use axum::http::request::Parts;
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use tokio::sync::Semaphore;

use super::api::{ApiError, ApiResult, AppState, internal};
use super::auth::{Access, AuthError, AuthMode, Caller, access_of, authenticate};
use super::http::HttpLimits;

/// The access-control state of a server: its mode and the in-flight limits per route class.
pub struct Gate {
    pub mode: AuthMode,
    queries: Arc<Semaphore>,
    changes: Arc<Semaphore>,
}

impl Gate {
    pub fn new(mode: AuthMode, limits: &HttpLimits) -> Gate {
        Gate {
            mode,
            queries: Arc::new(Semaphore::new(limits.max_in_flight_queries)),
            changes: Arc::new(Semaphore::new(limits.max_in_flight_changes)),
        }
    }

    /// The open gate of a server built without settings (tests): no tokens, default limits.
    pub fn open() -> Gate {
        Gate::new(AuthMode::None, &HttpLimits::default())
    }
}

/// The class of a request for the in-flight limits: queries (GET and the control queries)
/// or changes (everything else).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RouteClass {
    Queries,
    Changes,
}

impl RouteClass {
    pub fn of(method: &Method, route: &str) -> RouteClass {
        let query = method == Method::GET
            || method == Method::HEAD
            || (method == Method::POST && route.ends_with("/control"));
        if query {
            RouteClass::Queries
        } else {
            RouteClass::Changes
        }
    }

    fn setting(self) -> &'static str {
        match self {
            RouteClass::Queries => "max_in_flight_queries",
            RouteClass::Changes => "max_in_flight_changes",
        }
    }
}

/// 401 with `WWW-Authenticate: Bearer` (RFC 6750).
fn unauthorized(e: &AuthError) -> Response {
    let mut challenge = String::from("Bearer realm=\"reachsynth\"");
    if !e.code().is_empty() {
        challenge.push_str(&format!(", error=\"{}\"", e.code()));
    }
    let mut response = ApiError::new(
        StatusCode::UNAUTHORIZED,
        Some("Authorization"),
        e.to_string(),
    )
    .into_response();
    if let Ok(v) = HeaderValue::from_str(&challenge) {
        response.headers_mut().insert(header::WWW_AUTHENTICATE, v);
    }
    response
}

/// The middleware of the documented routes: in-flight limit of the route's class (503 with
/// `Retry-After` when full), then for non-public routes the caller (401 without a valid token
/// when `auth = "tokens"`) and its role (403 when too weak). The handler finds the
/// [`Caller`] in the request's extensions.
pub async fn guard(
    State(s): State<AppState>,
    mut req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_default();
    let method = req.method().clone();
    let class = RouteClass::of(&method, &route);
    let slots = match class {
        RouteClass::Queries => &s.gate.queries,
        RouteClass::Changes => &s.gate.changes,
    };
    let Ok(_slot) = Arc::clone(slots).try_acquire_owned() else {
        let mut response = ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            None,
            format!(
                "the server is handling {} such requests; retry shortly",
                class.setting()
            ),
        )
        .into_response();
        response
            .headers_mut()
            .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        return response;
    };
    let needed = match access_of(&method, &route) {
        Access::Public => return next.run(req).await,
        Access::Role(r) => r,
    };
    let caller = match s.gate.mode {
        AuthMode::None => Caller::open(),
        AuthMode::Tokens => {
            let authorization = req
                .headers()
                .get(header::AUTHORIZATION)
                .map(|v| v.as_bytes());
            match authenticate(&s.store, authorization, super::store::now_ms()).await {
                Ok(Ok(c)) => c,
                Ok(Err(e)) => return unauthorized(&e),
                Err(e) => return ApiError::from(e).into_response(),
            }
        }
    };
    if caller.role < needed {
        return ApiError::new(
            StatusCode::FORBIDDEN,
            None,
            format!(
                "{method} {route} needs a token of role {needed} or higher; this one is {}",
                caller.role
            ),
        )
        .into_response();
    }
    req.extensions_mut().insert(caller);
    next.run(req).await
}

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Caller, ApiError> {
        parts
            .extensions
            .get::<Caller>()
            .cloned()
            .ok_or_else(|| internal("the route has no access guard".to_string()))
    }
}

/// 403 unless `caller` may cancel or delete `what` `id` owned by `owner`.
pub fn require_owner(caller: &Caller, what: &str, id: &str, owner: Option<&str>) -> ApiResult<()> {
    if caller.may_change(owner) {
        return Ok(());
    }
    let whose = owner.map_or(
        "no token (it was made while auth was \"none\")".to_string(),
        |o| format!("{o:?}"),
    );
    Err(ApiError::new(
        StatusCode::FORBIDDEN,
        None,
        format!(
            "{what} {id} belongs to {whose}; a {} token may change only what it owns (an admin \
             token may change anything)",
            caller.role
        ),
    ))
}

/// Headers on every answer: `X-Content-Type-Options: nosniff` and `Referrer-Policy`; on HTML
/// (the documentation pages) also a content security policy that admits only the server's
/// own scripts, styles and images and no framing.
pub async fn security_headers(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let mut response = next.run(req).await;
    let html = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("text/html"));
    let h = response.headers_mut();
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    if html {
        h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
        h.insert(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CONTENT_SECURITY_POLICY),
        );
    }
    response
}

/// The policy of HTML answers. Swagger UI's page sets inline styles, hence `'unsafe-inline'`
/// for styles only.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; \
     style-src 'self' 'unsafe-inline'; img-src 'self' data:; connect-src 'self'; \
     frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

/// The CORS layer of `cors_allowed_origins`; `None` when empty (no CORS headers at all).
pub fn cors_layer(origins: &[String]) -> Option<tower_http::cors::CorsLayer> {
    use tower_http::cors::{AllowOrigin, CorsLayer};
    if origins.is_empty() {
        return None;
    }
    let allow = if origins.iter().any(|o| o == "*") {
        AllowOrigin::any()
    } else {
        AllowOrigin::list(
            origins
                .iter()
                .filter_map(|o| HeaderValue::from_str(o).ok())
                .collect::<Vec<_>>(),
        )
    };
    Some(
        CorsLayer::new()
            .allow_origin(allow)
            .allow_methods([Method::GET, Method::POST, Method::DELETE])
            .allow_headers([
                header::AUTHORIZATION,
                header::CONTENT_TYPE,
                header::HeaderName::from_static("idempotency-key"),
                header::HeaderName::from_static("x-request-id"),
            ])
            .expose_headers([
                header::LOCATION,
                header::RETRY_AFTER,
                header::HeaderName::from_static("x-request-id"),
            ])
            .max_age(std::time::Duration::from_secs(600)),
    )
}
