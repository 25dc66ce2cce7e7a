//! The web console (`GET /` for browsers, `/console/app.js`, `/console/app.css`): one page of
//! plain HTML, CSS and JavaScript embedded in the binary, drawing from the JSON API and the
//! SVG plots (`plot_api`). The files hold no data, so they are public; what the page shows is
//! fetched with the user's token (api/service.md "Web console").

use axum::http::{HeaderMap, header};
use axum::response::{IntoResponse, Response};

pub const INDEX_HTML: &str = include_str!("console/index.html");
pub const APP_JS: &str = include_str!("console/app.js");
pub const APP_CSS: &str = include_str!("console/app.css");

/// Whether a request prefers HTML (a browser's navigation sends `Accept: text/html,…`).
pub fn wants_html(headers: &HeaderMap) -> bool {
    headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim().starts_with("text/html")))
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

/// The console's page.
pub fn index() -> Response {
    asset("text/html; charset=utf-8", INDEX_HTML)
}

/// `GET /console/app.js`.
pub async fn app_js() -> Response {
    asset("text/javascript; charset=utf-8", APP_JS)
}

/// `GET /console/app.css`.
pub async fn app_css() -> Response {
    asset("text/css; charset=utf-8", APP_CSS)
}
