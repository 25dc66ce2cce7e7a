//! The HTTP side of access control and load limits (api/service.md "Access control",
//! "Limits"): the middleware in front of every documented route that counts the request
//! against its route class's in-flight limit, authenticates its token and checks its role
//! ([`guard`]) and its owner's request rate; the [`Caller`] extractor, the ownership check
//! ([`require_owner`]) and the queue quota ([`Gate::admit_jobs`]) of the handlers; security
//! headers on every answer; the CORS layer.

use std::collections::HashMap;
use std::num::NonZeroU32;
use std::sync::{Arc, Mutex};

use axum::extract::{FromRequestParts, MatchedPath, State};
use axum::http::request::Parts;
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use tokio::sync::Semaphore;

use super::api::{ApiError, ApiResult, AppState, internal};
use super::auth::{Access, AuthError, AuthMode, Caller, access_of, authenticate};
use super::http::HttpLimits;

/// The quotas of a token that sets none of its own (`quota_*` settings).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DefaultQuotas {
    pub max_queued_jobs: i64,
    pub requests_per_minute: i64,
}

impl Default for DefaultQuotas {
    /// The defaults of config/default.toml.
    fn default() -> DefaultQuotas {
        DefaultQuotas {
            max_queued_jobs: 1000,
            requests_per_minute: 6000,
        }
    }
}

type Bucket = governor::DefaultDirectRateLimiter;

/// The access-control state of a server: its mode, the in-flight limits per route class, the
/// default quotas and one request bucket per owner (this server's; each API server counts
/// its own requests).
pub struct Gate {
    pub mode: AuthMode,
    queries: Arc<Semaphore>,
    changes: Arc<Semaphore>,
    quotas: DefaultQuotas,
    /// Owner → (requests per minute the bucket was made for, the bucket).
    buckets: Mutex<HashMap<String, (i64, Arc<Bucket>)>>,
}

impl Gate {
    pub fn new(mode: AuthMode, limits: &HttpLimits, quotas: DefaultQuotas) -> Gate {
        Gate {
            mode,
            queries: Arc::new(Semaphore::new(limits.max_in_flight_queries)),
            changes: Arc::new(Semaphore::new(limits.max_in_flight_changes)),
            quotas,
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// The open gate of a server built without settings (tests): no tokens, default limits.
    pub fn open() -> Gate {
        Gate::new(
            AuthMode::None,
            &HttpLimits::default(),
            DefaultQuotas::default(),
        )
    }

    /// Takes one request from the owner's bucket (a minute's worth of its
    /// `requests_per_minute`, refilled continuously); `Err(seconds)` to wait when it is empty.
    /// Callers without an owner (`auth = "none"`) are not counted.
    fn take_request(&self, caller: &Caller) -> Result<(), u64> {
        let Some(owner) = &caller.owner else {
            return Ok(());
        };
        let rpm = caller
            .quotas
            .requests_per_minute
            .unwrap_or(self.quotas.requests_per_minute);
        let bucket = {
            let mut buckets = self.buckets.lock().unwrap_or_else(|e| e.into_inner());
            let entry = buckets
                .entry(owner.clone())
                .or_insert_with(|| (0, Arc::new(bucket(1))));
            if entry.0 != rpm {
                *entry = (rpm, Arc::new(bucket(rpm)));
            }
            Arc::clone(&entry.1)
        };
        bucket.check().map_err(|not_until| {
            use governor::clock::Clock;
            let wait = not_until.wait_time_from(governor::clock::DefaultClock::default().now());
            wait.as_secs() + u64::from(wait.subsec_nanos() > 0)
        })
    }

    /// 429 unless the caller's owner may queue `adding` more jobs (`max_queued_jobs`). Callers
    /// without an owner are not limited. Concurrent submissions of one owner are checked
    /// against the same count, so they may exceed the quota by the number in flight.
    pub async fn admit_jobs(
        &self,
        store: &super::store::Store,
        caller: &Caller,
        adding: usize,
    ) -> ApiResult<()> {
        let Some(owner) = &caller.owner else {
            return Ok(());
        };
        let cap = caller
            .quotas
            .max_queued_jobs
            .unwrap_or(self.quotas.max_queued_jobs);
        let queued = store.queued_jobs_of(owner).await?;
        if queued.saturating_add(adding as i64) <= cap {
            return Ok(());
        }
        Err(ApiError {
            retry_after: Some(QUEUE_RETRY_AFTER_SECONDS),
            ..ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                None,
                format!(
                    "{owner} has {queued} queued jobs and max_queued_jobs is {cap}; this \
                     submission adds {adding}"
                ),
            )
        })
    }
}

/// The `Retry-After` of a submission over the queue quota: a guess at when a slot frees (the
/// queue moves at the pace of the jobs, which the server cannot foresee).
const QUEUE_RETRY_AFTER_SECONDS: u64 = 10;

/// A bucket of `rpm` requests per minute holding a minute's worth.
fn bucket(rpm: i64) -> Bucket {
    let n = NonZeroU32::new(u32::try_from(rpm.clamp(1, i64::from(u32::MAX))).unwrap_or(1))
        .unwrap_or(NonZeroU32::MIN);
    governor::RateLimiter::direct(governor::Quota::per_minute(n))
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

/// The middleware of the documented routes: for non-public routes the caller (401 without a
/// valid token when `auth = "tokens"`), its owner's request rate (429), its role (403 when
/// too weak), then a slot of the route class's in-flight limit (503 with `Retry-After` when
/// full; taken after authentication, so that clients without a token cannot hold slots with
/// slow bodies). The handler finds the [`Caller`] in the request's extensions. Public routes
/// (`/healthz`) pass without any of these.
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
    if let Err(wait) = s.gate.take_request(&caller) {
        return ApiError {
            retry_after: Some(wait.max(1)),
            ..ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                None,
                format!(
                    "{} made more than requests_per_minute requests; retry in {} s",
                    caller.owner.as_deref().unwrap_or(""),
                    wait.max(1)
                ),
            )
        }
        .into_response();
    }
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
    let class = RouteClass::of(&method, &route);
    let slots = match class {
        RouteClass::Queries => &s.gate.queries,
        RouteClass::Changes => &s.gate.changes,
    };
    let Ok(slot) = Arc::clone(slots).try_acquire_owned() else {
        let mut response = ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            None,
            format!(
                "the server is handling as many requests of this kind at once as {} allows; \
                 retry shortly",
                class.setting()
            ),
        )
        .into_response();
        response
            .headers_mut()
            .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        return response;
    };
    let response = next.run(req).await;
    drop(slot);
    response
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
