//! What each fuzz target does with one input, shared by the targets (`fuzz_targets/`) and the
//! regression test that replays the committed inputs in CI (`tests/suite/fuzz_regressions.rs`).
//! Each function panics on a broken invariant: a panic inside the code under test, a server
//! error, or a request over one second.
#![allow(dead_code)]

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::Request;
use reachsynth::service::{api, automaton, gate, http, jobs, metrics, store};

/// The expression language (api/models.md): one dynamics expression of a two-state model,
/// compiled with its derivatives.
pub fn expression(data: &[u8]) {
    let Ok(expr) = std::str::from_utf8(data) else {
        return;
    };
    let spec = serde_json::json!({
        "name": "fuzz",
        "states": ["x1", "x2"],
        "inputs": ["u"],
        "disturbances": ["w"],
        "parameters": {"mu": 1.0},
        "dynamics": ["x2", expr],
    });
    let _ = reachsynth::dynamics::ExprModel::from_json(&spec.to_string());
}

/// The model format (api/models.md): any bytes as a model document.
pub fn model(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(model) = reachsynth::dynamics::ExprModel::from_json(text) {
        let _ = model.tape_stats();
    }
}

/// The set format (api/sets.md): any bytes as a set, and a parsed set's interval hull.
pub fn set(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(set) = reachsynth::sets::Set::from_json(text) {
        let _ = set.interval_hull();
        let _ = set.dim();
    }
}

/// The body of `POST /v1/jobs` (api/problem.md, api/reach.md): the complete check the server
/// runs before it stores a job, the dry run included.
pub fn problem(data: &[u8]) {
    let _ = reachsynth::service::submission::parse_submission(data);
}

struct Fixture {
    rt: tokio::runtime::Runtime,
    app: axum::Router,
}

/// The service's router in process: an in-memory store, no workers, `auth = "none"` (so that
/// every route's own checks run).
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let app = rt.block_on(async {
            let store = store::Store::in_memory().await.unwrap();
            let registry = Arc::new(automaton::Registry::load(&store).await.unwrap());
            let metrics = Arc::new(metrics::Metrics::default());
            let pool = jobs::WorkerPool::new(
                store.clone(),
                tokio::runtime::Handle::current(),
                jobs::PoolSettings::default(),
                Arc::clone(&metrics),
                Arc::clone(&registry),
            );
            api::router(
                api::AppState {
                    store,
                    pool,
                    metrics,
                    caches: Default::default(),
                    automaton: registry,
                    gate: Arc::new(gate::Gate::open()),
                },
                &http::HttpLimits::default(),
            )
        });
        Fixture { rt, app }
    })
}

/// (method, path) of [`requests`] by the input's first byte.
pub const ROUTES: [(&str, &str); 20] = [
    ("POST", "/v1/jobs"),
    ("POST", "/v1/libraries"),
    ("POST", "/v1/libraries/import"),
    ("POST", "/v1/plan"),
    ("POST", "/v1/tokens"),
    ("POST", "/v1/primitives/p-none/control"),
    ("POST", "/v1/plans/p-none/control"),
    ("GET", "/v1/jobs"),
    ("GET", "/v1/primitives"),
    ("GET", "/v1/libraries"),
    ("GET", "/v1/jobs/j-none/result"),
    ("GET", "/v1/primitives/p-none/reachable-sets"),
    ("GET", "/v1/primitives/p-none/occupancy"),
    ("GET", "/v1/libraries/l-none/placements"),
    ("GET", "/v1/libraries/l-none"),
    ("DELETE", "/v1/jobs/j-none"),
    ("GET", "/v1/tokens"),
    ("GET", "/v1/whoami"),
    ("GET", "/metrics"),
    ("GET", "/healthz"),
];

/// Request bodies and query strings of the routes: the first byte picks the route
/// ([`ROUTES`]), the rest is the body (POST) or the query string (GET, DELETE). Invariants:
/// no server error, no request over one second.
pub fn requests(data: &[u8]) {
    requests_within(data, Duration::from_secs(1));
}

/// [`requests`] with another time limit (the regression test's debug build is slower).
pub fn requests_within(data: &[u8], limit: Duration) {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let (method, path) = ROUTES[usize::from(pick) % ROUTES.len()];
    let request = if method == "POST" {
        Request::builder()
            .method(method)
            .uri(path)
            .header("content-type", "application/json")
            .body(Body::from(rest.to_vec()))
    } else {
        let mut uri = String::from(path);
        uri.push('?');
        for &b in rest {
            if b.is_ascii_alphanumeric() || b"=&,.-_~".contains(&b) {
                uri.push(b as char);
            } else {
                uri.push_str(&format!("%{b:02X}"));
            }
        }
        Request::builder()
            .method(method)
            .uri(uri)
            .body(Body::empty())
    };
    let Ok(request) = request else {
        return;
    };
    let f = fixture();
    let start = Instant::now();
    let response =
        f.rt.block_on(tower::ServiceExt::oneshot(f.app.clone(), request))
            .unwrap();
    let elapsed = start.elapsed();
    assert!(
        !response.status().is_server_error(),
        "{method} {path}: {}",
        response.status()
    );
    assert!(elapsed < limit, "{method} {path}: {elapsed:?}");
}
