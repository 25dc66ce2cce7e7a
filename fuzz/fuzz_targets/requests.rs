//! Request bodies and query strings of every route, through the service's router in process
//! (an in-memory store, no workers, `auth = "none"` so that every route's own checks run).
//! The first byte picks the route, the rest is the body (POST) or the query string (GET and
//! DELETE). Invariants: no panic, no 5xx, no request over one second.
#![no_main]

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::Request;
use libfuzzer_sys::fuzz_target;
use reachsynth::service::{api, automaton, gate, http, jobs, metrics, store};

struct Fixture {
    rt: tokio::runtime::Runtime,
    app: axum::Router,
}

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
            let limits = http::HttpLimits::default();
            api::router(
                api::AppState {
                    store,
                    pool,
                    metrics,
                    caches: Default::default(),
                    automaton: registry,
                    gate: Arc::new(gate::Gate::open()),
                },
                &limits,
            )
        });
        Fixture { rt, app }
    })
}

/// (method, path) by the first byte.
const ROUTES: [(&str, &str); 20] = [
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

fuzz_target!(|data: &[u8]| {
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
        // The rest as a query string, percent-encoded where the URI grammar needs it.
        let mut uri = String::from(path);
        uri.push('?');
        for &b in rest {
            if b.is_ascii_alphanumeric() || b"=&,.-_~".contains(&b) {
                uri.push(b as char);
            } else {
                uri.push_str(&format!("%{b:02X}"));
            }
        }
        Request::builder().method(method).uri(uri).body(Body::empty())
    };
    let Ok(request) = request else {
        return;
    };
    let f = fixture();
    let start = Instant::now();
    let response = f
        .rt
        .block_on(tower::ServiceExt::oneshot(f.app.clone(), request))
        .unwrap();
    let elapsed = start.elapsed();
    assert!(
        !response.status().is_server_error(),
        "{method} {path}: {}",
        response.status()
    );
    assert!(
        elapsed < Duration::from_secs(1),
        "{method} {path}: {elapsed:?}"
    );
});
