//! Access control against a real `reachsynth serve` with `auth = "tokens"` (api/service.md
//! "Access control"): every documented route × every kind of caller (none, a malformed or
//! unknown token, read, the owner's submit token, another submitter, admin) → status; revoked
//! and expired tokens refused at the next request; no secret or digest in answers or logs;
//! the secure default on a network address; the header and body timeouts, the connection cap.
#![cfg(feature = "service")]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::server;
use server::{Server, example, temp_dir};

fn reach_example(name: &str) -> Value {
    let path = format!("{}/examples/reach/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The callers of the table, in the order each row is tried (the owner's DELETE consumes the
/// resource, so it comes after the refusals; the admin's DELETE uses another resource).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Who {
    Nobody,
    Garbage,
    Unknown,
    Reader,
    Other,
    Owner,
    Admin,
}

const CALLERS: [Who; 7] = [
    Who::Nobody,
    Who::Garbage,
    Who::Unknown,
    Who::Reader,
    Who::Other,
    Who::Owner,
    Who::Admin,
];

/// What a route needs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Needs {
    Public,
    Read,
    Submit,
    /// `submit` and ownership (DELETE).
    Own,
    Admin,
}

struct Row {
    method: &'static str,
    /// The route's path template (as in api/openapi.json).
    route: &'static str,
    /// The request path for every caller but the admin.
    path: String,
    /// For [`Needs::Own`] rows: the admin's path (a resource of the other submitter).
    admin_path: Option<String>,
    body: Option<Value>,
    needs: Needs,
    /// The status of an allowed caller.
    ok: u16,
}

/// The expected status of `who` on a row.
fn expected(row: &Row, who: Who) -> u16 {
    if row.needs == Needs::Public {
        return row.ok;
    }
    let rank = |n: Needs| match n {
        Needs::Public => 0,
        Needs::Read => 1,
        Needs::Submit | Needs::Own => 2,
        Needs::Admin => 3,
    };
    let level = match who {
        Who::Nobody | Who::Garbage | Who::Unknown => return 401,
        Who::Reader => 1,
        Who::Other | Who::Owner => 2,
        Who::Admin => 3,
    };
    if level < rank(row.needs) {
        return 403;
    }
    if row.needs == Needs::Own && who == Who::Other {
        return 403;
    }
    row.ok
}

fn wait_done(server: &Server, token: &str, id: &str) -> Value {
    let start = Instant::now();
    loop {
        let (code, job) = server.request_as(Some(token), "GET", &format!("/v1/jobs/{id}"), None);
        assert_eq!(code, 200, "{job}");
        let status = job["status"].as_str().unwrap();
        if matches!(status, "succeeded" | "failed" | "cancelled") {
            assert_eq!(status, "succeeded", "{job}");
            return job;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "{job}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn submit(server: &Server, token: &str, body: &Value) -> String {
    let (code, job) = server.request_as(Some(token), "POST", "/v1/jobs", Some(&body.to_string()));
    assert_eq!(code, 202, "{job}");
    job["id"].as_str().unwrap().to_string()
}

/// A one-member library of the car example (queued; the test does not wait for it).
fn small_library(name: &str) -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/libraries/kinematic_car.json"
    ))
    .unwrap();
    let mut spec: Value = serde_json::from_str(&text).unwrap();
    let first = spec["variations"]["list"][0].clone();
    spec["variations"]["list"] = json!([first]);
    spec["template"]["options"] = json!({"reach_steps_per_substep": 2});
    spec["name"] = json!(name);
    spec["priority"] = json!(-10);
    spec
}

#[test]
fn every_route_answers_each_role_and_owner_as_documented() {
    let dir = temp_dir("access-table");
    let admin = Server::create_token(&dir, "root", "admin", &[]);
    let reader = Server::create_token(&dir, "reader", "read", &[]);
    let alice = Server::create_token(&dir, "alice", "submit", &["--expires", "30d"]);
    let bob = Server::create_token(&dir, "bob", "submit", &[]);
    let throwaway = Server::create_token(&dir, "throwaway", "read", &[]);
    let throwaway_id = throwaway[4..20].to_string();
    let server = Server::start_with(&dir, 1, &[("REACHSYNTH_AUTH", "tokens")]);

    // Fixtures: a synthesis and two reach jobs each for alice and bob, a library each.
    let vdp = example("vanderpol_gsc.json");
    let mut reach = reach_example("vanderpol_lin.json");
    reach["kind"] = json!("reach");
    let mut jobs = std::collections::HashMap::new();
    for (who, token) in [("alice", &alice), ("bob", &bob)] {
        let synth = submit(&server, token, &vdp);
        let reach_a = submit(&server, token, &reach);
        let reach_b = submit(&server, token, &reach);
        for id in [&synth, &reach_a, &reach_b] {
            wait_done(&server, token, id);
        }
        let (_, job) = server.request_as(Some(token), "GET", &format!("/v1/jobs/{synth}"), None);
        assert_eq!(job["owner"], who, "{job}");
        let primitive = job["primitive_id"].as_str().unwrap().to_string();
        let (_, p) = server.request_as(
            Some(token),
            "GET",
            &format!("/v1/primitives/{primitive}"),
            None,
        );
        assert_eq!(p["owner"], who, "{p}");
        let (code, lib) = server.request_as(
            Some(token),
            "POST",
            "/v1/libraries",
            Some(&small_library(&format!("lib-{who}")).to_string()),
        );
        assert_eq!(code, 202, "{lib}");
        assert_eq!(lib["owner"], who, "{lib}");
        jobs.insert(
            who,
            (
                synth,
                reach_a,
                reach_b,
                primitive,
                lib["id"].as_str().unwrap().to_string(),
            ),
        );
    }
    let (a_synth, a_reach, a_reach2, a_prim, a_lib) = jobs["alice"].clone();
    let (b_synth, b_reach, b_reach2, b_prim, b_lib) = jobs["bob"].clone();
    let x0 = vdp["initial_set"]["center"].clone();
    let control = json!({"t": 0.0, "x": x0, "x_step": x0});

    let row = |method, route, path: String, body: Option<Value>, needs, ok| Row {
        method,
        route,
        path,
        admin_path: None,
        body,
        needs,
        ok,
    };
    let own = |method, route, path: String, admin_path: String, ok| Row {
        method,
        route,
        path,
        admin_path: Some(admin_path),
        body: None,
        needs: Needs::Own,
        ok,
    };
    let rows = vec![
        row(
            "GET",
            "/healthz",
            "/healthz".into(),
            None,
            Needs::Public,
            200,
        ),
        row("GET", "/metrics", "/metrics".into(), None, Needs::Read, 200),
        row(
            "GET",
            "/v1/whoami",
            "/v1/whoami".into(),
            None,
            Needs::Read,
            200,
        ),
        row("GET", "/v1/jobs", "/v1/jobs".into(), None, Needs::Read, 200),
        row(
            "POST",
            "/v1/jobs",
            "/v1/jobs".into(),
            Some(reach.clone()),
            Needs::Submit,
            202,
        ),
        row(
            "GET",
            "/v1/jobs/{id}",
            format!("/v1/jobs/{a_synth}"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/jobs/{id}/result",
            format!("/v1/jobs/{a_reach}/result"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/jobs/{id}/result/plot",
            format!("/v1/jobs/{a_reach}/result/plot"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/primitives",
            "/v1/primitives".into(),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/primitives/{id}",
            format!("/v1/primitives/{a_prim}"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/primitives/{id}/reachable-sets",
            format!("/v1/primitives/{a_prim}/reachable-sets"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/primitives/{id}/plot",
            format!("/v1/primitives/{a_prim}/plot"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/primitives/{id}/successors",
            format!("/v1/primitives/{a_prim}/successors"),
            None,
            Needs::Read,
            200,
        ),
        // The Van der Pol oscillator has no position: no occupancy (409).
        row(
            "GET",
            "/v1/primitives/{id}/occupancy",
            format!("/v1/primitives/{a_prim}/occupancy"),
            None,
            Needs::Read,
            409,
        ),
        row(
            "POST",
            "/v1/primitives/{id}/control",
            format!("/v1/primitives/{a_prim}/control"),
            Some(control),
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/libraries",
            "/v1/libraries".into(),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/libraries/{id}",
            format!("/v1/libraries/{a_lib}"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/libraries/{id}/graph",
            format!("/v1/libraries/{a_lib}/graph"),
            None,
            Needs::Read,
            200,
        ),
        row(
            "GET",
            "/v1/libraries/{id}/placements",
            format!("/v1/libraries/{a_lib}/placements?state=0,0,0,8"),
            None,
            Needs::Read,
            200,
        ),
        // Bodies that pass the guard but not the checks: the guard answers first.
        row(
            "POST",
            "/v1/libraries",
            "/v1/libraries".into(),
            Some(json!({"name": 1})),
            Needs::Submit,
            422,
        ),
        row(
            "POST",
            "/v1/libraries/import",
            "/v1/libraries/import".into(),
            Some(json!({"format": "nope"})),
            Needs::Submit,
            422,
        ),
        row(
            "POST",
            "/v1/plan",
            "/v1/plan".into(),
            Some(json!({"library": "l-none"})),
            Needs::Submit,
            422,
        ),
        row(
            "GET",
            "/v1/plans/{id}",
            "/v1/plans/p-none".into(),
            None,
            Needs::Read,
            404,
        ),
        row(
            "GET",
            "/v1/plans/{id}/plot",
            "/v1/plans/p-none/plot".into(),
            None,
            Needs::Read,
            404,
        ),
        row(
            "POST",
            "/v1/plans/{id}/control",
            "/v1/plans/p-none/control".into(),
            Some(json!({"t": 0.0, "x": [0.0]})),
            Needs::Read,
            404,
        ),
        row(
            "GET",
            "/v1/tokens",
            "/v1/tokens".into(),
            None,
            Needs::Admin,
            200,
        ),
        row(
            "POST",
            "/v1/tokens",
            "/v1/tokens".into(),
            Some(json!({"name": "made", "role": "read", "expires": "1d"})),
            Needs::Admin,
            201,
        ),
        row(
            "DELETE",
            "/v1/tokens/{id}",
            format!("/v1/tokens/{throwaway_id}"),
            None,
            Needs::Admin,
            200,
        ),
        own(
            "DELETE",
            "/v1/jobs/{id}/result",
            format!("/v1/jobs/{a_reach2}/result"),
            format!("/v1/jobs/{b_reach2}/result"),
            200,
        ),
        own(
            "DELETE",
            "/v1/primitives/{id}",
            format!("/v1/primitives/{a_prim}"),
            format!("/v1/primitives/{b_prim}"),
            200,
        ),
        own(
            "DELETE",
            "/v1/jobs/{id}",
            format!("/v1/jobs/{a_reach}?purge=true"),
            format!("/v1/jobs/{b_reach}?purge=true"),
            200,
        ),
        own(
            "DELETE",
            "/v1/libraries/{id}",
            format!("/v1/libraries/{a_lib}"),
            format!("/v1/libraries/{b_lib}"),
            200,
        ),
    ];
    let _ = b_synth;

    // Every documented operation is in the table.
    let openapi: Value = serde_json::from_str(include_str!("../../api/openapi.json")).unwrap();
    for (route, item) in openapi["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            let method = method.to_uppercase();
            assert!(
                rows.iter().any(|r| r.route == route && r.method == method),
                "{method} {route} is not in the table"
            );
        }
    }

    let unknown = format!("rsk_0123456789abcdef_{}", "0".repeat(64));
    let mut failures = Vec::new();
    for r in &rows {
        for who in CALLERS {
            let token = match who {
                Who::Nobody => None,
                Who::Garbage => Some("not-a-token"),
                Who::Unknown => Some(unknown.as_str()),
                Who::Reader => Some(reader.as_str()),
                Who::Other => Some(bob.as_str()),
                Who::Owner => Some(alice.as_str()),
                Who::Admin => Some(admin.as_str()),
            };
            let path = match (&r.admin_path, who) {
                (Some(p), Who::Admin) => p,
                _ => &r.path,
            };
            let body = r.body.as_ref().map(Value::to_string);
            let (code, answer) = server.request_as(token, r.method, path, body.as_deref());
            let want = expected(r, who);
            if code != want {
                failures.push(format!(
                    "{} {path} as {who:?}: {code}, expected {want}: {answer}",
                    r.method
                ));
            }
            if code == 401 {
                assert_eq!(answer["error"]["field"], "Authorization", "{answer}");
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));

    // The head of a 401 carries the challenge.
    let head = server.head("/v1/jobs", "Authorization: Bearer rsk_nope\r\n");
    assert!(head.starts_with("http/1.1 401"), "{head}");
    assert!(
        head.contains("www-authenticate: bearer realm=\"reachsynth\", error=\"invalid_request\""),
        "{head}"
    );
    // Lists show owners; a library's member jobs belong to its owner.
    let (_, list) = server.request_as(Some(&reader), "GET", "/v1/jobs?limit=200", None);
    let owners: std::collections::BTreeSet<&str> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|j| j["owner"].as_str())
        .collect();
    assert_eq!(
        owners,
        ["alice", "bob", "root"].into_iter().collect(),
        "{list}"
    );
}

/// A token revoked through the API or the CLI, or one past its expiry, is refused at the
/// next request; secrets and their digests appear in no answer and no log line.
#[test]
fn revoked_and_expired_tokens_are_refused_at_once_and_secrets_never_leak() {
    let dir = temp_dir("access-revoke");
    let admin = Server::create_token(&dir, "root", "admin", &[]);
    let short = Server::create_token(&dir, "short", "read", &["--expires", "3s"]);
    let server = Server::start_with(
        &dir,
        0,
        &[
            ("REACHSYNTH_AUTH", "tokens"),
            ("REACHSYNTH_LOG_LEVEL", "debug"),
        ],
    );
    let mut seen = String::new();
    let mut call = |token: &str, method: &str, path: &str, body: Option<Value>| {
        let body = body.map(|b| b.to_string());
        let (code, answer) = server.request_as(Some(token), method, path, body.as_deref());
        // The answer that makes a token is the one that shows its secret.
        if (method, path) != ("POST", "/v1/tokens") {
            seen.push_str(&answer.to_string());
        }
        (code, answer)
    };
    let started = Instant::now();
    assert_eq!(call(&short, "GET", "/v1/jobs", None).0, 200);

    // Made through the API, used, revoked through the API: refused at once.
    let (code, made) = call(
        &admin,
        "POST",
        "/v1/tokens",
        Some(json!({"name": "carol", "role": "submit"})),
    );
    assert_eq!(code, 201, "{made}");
    let carol = made["token"].as_str().unwrap().to_string();
    let carol_id = made["id"].as_str().unwrap().to_string();
    assert!(carol.starts_with(&format!("rsk_{carol_id}_")));
    assert_eq!(call(&carol, "GET", "/v1/whoami", None).1["owner"], "carol");
    let (code, revoked) = call(&admin, "DELETE", &format!("/v1/tokens/{carol_id}"), None);
    assert_eq!(code, 200, "{revoked}");
    assert!(revoked["revoked_at"].is_string());
    let (code, e) = call(&carol, "GET", "/v1/whoami", None);
    assert_eq!(code, 401);
    assert_eq!(e["error"]["message"], "the token was revoked");

    // Made and revoked by the CLI while the server runs.
    let dave = Server::create_token(&dir, "dave", "read", &[]);
    assert_eq!(call(&dave, "GET", "/v1/whoami", None).0, 200);
    let mut revoke = std::process::Command::new(env!("CARGO_BIN_EXE_reachsynth"));
    revoke
        .args(["token", "revoke", "dave", "--data-dir"])
        .arg(&dir);
    if let Some(url) = server::database_url_for(&dir) {
        revoke.args(["--database-url", &url]);
    }
    assert!(revoke.output().unwrap().status.success());
    assert_eq!(call(&dave, "GET", "/v1/whoami", None).0, 401);

    // The short token expires 3 s after it was made.
    while started.elapsed() < Duration::from_millis(3500) {
        std::thread::sleep(Duration::from_millis(100));
    }
    let (code, e) = call(&short, "GET", "/v1/jobs", None);
    assert_eq!(code, 401, "{e}");
    assert_eq!(e["error"]["message"], "the token expired");

    // A flipped character of the secret is unknown.
    let mut forged = admin.clone().into_bytes();
    let last = forged.len() - 1;
    forged[last] = if forged[last] == b'0' { b'1' } else { b'0' };
    let (code, e) = call(
        std::str::from_utf8(&forged).unwrap(),
        "GET",
        "/v1/jobs",
        None,
    );
    assert_eq!(code, 401);
    assert_eq!(e["error"]["message"], "the token is not known");

    let (_, list) = call(&admin, "GET", "/v1/tokens", None);
    assert_eq!(list["tokens"].as_array().unwrap().len(), 4, "{list}");
    std::thread::sleep(Duration::from_millis(200));
    let log = server.log.lock().unwrap().join("\n");
    assert!(log.contains("token revoked"), "{log}");
    for bearer in [&admin, &short, &carol, &dave] {
        let secret = &bearer[21..];
        let digest = reachsynth::service::auth::sha256_hex(secret);
        for (what, text) in [("answers", &seen), ("log", &log)] {
            assert!(!text.contains(secret), "a secret in the {what}");
            assert!(!text.contains(&digest), "a digest in the {what}");
        }
    }
}

/// `auth = "auto"` on a network address means tokens; `auth = "none"` there runs open and
/// says so in one warning line.
#[test]
fn a_network_address_needs_tokens_unless_told_otherwise() {
    let dir = temp_dir("access-default");
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_reachsynth"));
    command.args([
        "serve",
        "--listen",
        "0.0.0.0:0",
        "--workers",
        "0",
        "--data-dir",
    ]);
    command.arg(&dir);
    let start = |command: &mut std::process::Command, auth: &str| {
        let mut child = command
            .env("REACHSYNTH_AUTH", auth)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines =
            std::io::BufRead::lines(std::io::BufReader::new(child.stderr.take().unwrap()));
        let mut before = Vec::new();
        let port = loop {
            let line = lines.next().unwrap().unwrap();
            if let Some(a) = line.strip_prefix("listening on ") {
                break a.rsplit(':').next().unwrap().trim().to_string();
            }
            before.push(line);
        };
        std::thread::spawn(move || for _ in lines {});
        (child, port, before)
    };
    if let Some(url) = server::database_url_for(&dir) {
        command.args(["--database-url", &url]);
    }
    let get = |port: &str, path: &str| {
        let mut s = TcpStream::connect(format!("127.0.0.1:{port}")).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        text[9..12].parse::<u16>().unwrap()
    };
    let (mut child, port, before) = start(&mut command, "auto");
    assert_eq!(get(&port, "/v1/jobs"), 401);
    assert_eq!(get(&port, "/healthz"), 200);
    assert!(
        before.iter().any(|l| l.contains("no usable token")),
        "{before:?}"
    );
    let _ = child.kill();
    let _ = child.wait();
    let (mut child, port, before) = start(&mut command, "none");
    assert_eq!(get(&port, "/v1/jobs"), 200);
    let warnings: Vec<_> = before
        .iter()
        .filter(|l| l.contains("auth = \"none\" on a network address"))
        .collect();
    assert_eq!(warnings.len(), 1, "{before:?}");
    let _ = child.kill();
    let _ = child.wait();
}

/// A client that trickles its request head is cut off by the header read timeout; a body that
/// does not arrive is answered 408; connections beyond the cap are answered 503.
#[test]
fn slow_clients_are_cut_off_and_connections_are_capped() {
    let dir = temp_dir("access-slow");
    let server = Server::start_with(
        &dir,
        0,
        &[
            ("REACHSYNTH_HEADER_READ_TIMEOUT_SECONDS", "1"),
            ("REACHSYNTH_BODY_READ_TIMEOUT_SECONDS", "1"),
            ("REACHSYNTH_MAX_CONNECTIONS", "3"),
            ("REACHSYNTH_MAX_IN_FLIGHT_CHANGES", "1"),
        ],
    );
    // Slow loris: one header byte every 200 ms never completes the head.
    let mut s = TcpStream::connect(&server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let start = Instant::now();
    s.write_all(b"GET /v1/jobs HTTP/1.1\r\nHost: x\r\n")
        .unwrap();
    let closed_after = loop {
        if s.write_all(b"X").is_err() {
            break start.elapsed();
        }
        let mut buf = [0u8; 64];
        match s.read(&mut buf) {
            Ok(0) => break start.elapsed(),
            Ok(_) => panic!("an answer to an incomplete head"),
            Err(_) => {}
        }
        assert!(start.elapsed() < Duration::from_secs(10), "never cut off");
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(
        closed_after >= Duration::from_millis(900) && closed_after < Duration::from_secs(4),
        "{closed_after:?}"
    );

    // A body announced and not sent: 408 after about a second. While it waits it holds the
    // one slot of max_in_flight_changes: another change is answered 503.
    let mut slow = TcpStream::connect(&server.addr).unwrap();
    slow.write_all(
        b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"mod",
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let busy = server
        .raw(b"DELETE /v1/jobs/j-none HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .unwrap();
    assert_eq!(busy.status, 503, "{}", busy.body);
    assert!(busy.head.contains("retry-after: 1"), "{}", busy.head);
    assert!(busy.body.contains("max_in_flight_changes"), "{}", busy.body);
    // Queries have their own slots.
    assert_eq!(server.get("/v1/jobs").0, 200);
    let answer = {
        let mut text = String::new();
        let _ = slow.read_to_string(&mut text);
        text
    };
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("body_read_timeout_seconds"), "{answer}");
    // The slot is free again.
    assert_eq!(server.request("DELETE", "/v1/jobs/j-none", None).0, 404);

    // Three open connections fill the cap; a fourth is answered 503 and closed; once one
    // closes, a new one is served.
    // The server counts a connection until it has seen it close, which for the earlier
    // requests' connections may happen a moment after their answers: a 503 for one of the
    // three is retried until those are gone.
    let hold: Vec<TcpStream> = (0..3)
        .map(|_| {
            let start = Instant::now();
            loop {
                let mut s = TcpStream::connect(&server.addr).unwrap();
                s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
                    .unwrap();
                let mut buf = [0u8; 512];
                let n = s.read(&mut buf).unwrap();
                if buf[..n].starts_with(b"HTTP/1.1 200") {
                    return s;
                }
                assert!(
                    buf[..n].starts_with(b"HTTP/1.1 503")
                        && start.elapsed() < Duration::from_secs(5),
                    "{}",
                    String::from_utf8_lossy(&buf[..n])
                );
                std::thread::sleep(Duration::from_millis(20));
            }
        })
        .collect();
    let refused = server
        .raw(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    assert_eq!(refused.status, 503, "{}", refused.body);
    assert!(refused.head.contains("retry-after: 1"), "{}", refused.head);
    let e: Value = serde_json::from_str(&refused.body).unwrap();
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains("max_connections")
    );
    drop(hold);
    let start = Instant::now();
    loop {
        let (code, _) = server.get("/healthz");
        if code == 200 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(5), "{code}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Security headers on every answer and on the HTML documentation; no CORS headers unless
/// origins are configured, and then only for those origins.
#[test]
fn security_headers_and_cors_policy() {
    let dir = temp_dir("access-headers");
    let server = Server::start(&dir, 0);
    let head = server.head("/v1/jobs", "Origin: https://evil.example\r\n");
    assert!(head.contains("x-content-type-options: nosniff"), "{head}");
    assert!(!head.contains("access-control-allow-origin"), "{head}");
    let head = server.head("/docs/", "");
    assert!(head.contains("content-type: text/html"), "{head}");
    assert!(head.contains("x-frame-options: deny"), "{head}");
    assert!(
        head.contains("content-security-policy: default-src 'self'"),
        "{head}"
    );
    drop(server);
    let server = Server::start_with(
        &dir,
        0,
        &[("REACHSYNTH_CORS_ALLOWED_ORIGINS", "https://console.example")],
    );
    let head = server.head("/v1/jobs", "Origin: https://console.example\r\n");
    assert!(
        head.contains("access-control-allow-origin: https://console.example"),
        "{head}"
    );
    let head = server.head("/v1/jobs", "Origin: https://evil.example\r\n");
    assert!(!head.contains("access-control-allow-origin"), "{head}");
}

/// Per-owner quotas: queued jobs (429 on the submission over it, a library counted by its
/// members), request rate (429 with Retry-After once the bucket is empty; others unaffected).
#[test]
fn quotas_answer_429_with_retry_after() {
    let dir = temp_dir("access-quotas");
    let small = Server::create_token(
        &dir,
        "small",
        "submit",
        &["--max-queued-jobs", "2", "--requests-per-minute", "12"],
    );
    let other = Server::create_token(&dir, "other", "submit", &[]);
    // No workers: submissions stay queued.
    let server = Server::start_with(&dir, 0, &[("REACHSYNTH_AUTH", "tokens")]);
    let mut reach = reach_example("vanderpol_lin.json");
    reach["kind"] = json!("reach");
    let body = reach.to_string();
    let keyed = |key: &str| {
        let mut s = TcpStream::connect(&server.addr).unwrap();
        write!(
            s,
            "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {small}\r\nIdempotency-Key: {key}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        text[9..12].parse::<u16>().unwrap()
    };
    let first = submit(&server, &small, &reach);
    assert_eq!(keyed("k-1"), 202);
    let (code, e) = server.request_as(Some(&small), "POST", "/v1/jobs", Some(&body));
    assert_eq!(code, 429, "{e}");
    let message = e["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("2 queued jobs") && message.contains("max_queued_jobs is 2"),
        "{message}"
    );
    // A replay under a used Idempotency-Key gets its job back even at the quota (200).
    assert_eq!(keyed("k-1"), 200);
    // Another owner's queue is its own.
    submit(&server, &other, &reach);
    // A cancelled job frees its place.
    let (code, _) = server.request_as(Some(&small), "DELETE", &format!("/v1/jobs/{first}"), None);
    assert_eq!(code, 200);
    submit(&server, &small, &reach);
    // 12 requests per minute, a minute's worth at once: 6 were made above, 6 more pass (7 if
    // the test was slow enough for one to come back), then 429.
    let mut passed = 0;
    let text = loop {
        let mut s = TcpStream::connect(&server.addr).unwrap();
        write!(
            s,
            "GET /v1/whoami HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {small}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        if !text.starts_with("HTTP/1.1 200") {
            break text;
        }
        passed += 1;
        assert!(passed <= 7, "the bucket never emptied");
    };
    assert!(text.starts_with("HTTP/1.1 429"), "{text}");
    assert!((6..=7).contains(&passed), "{passed}");
    // One request comes back every 5 s.
    let retry: u64 = text
        .to_ascii_lowercase()
        .lines()
        .find_map(|l| {
            l.strip_prefix("retry-after: ")
                .map(|v| v.trim().parse().unwrap())
        })
        .expect("Retry-After");
    assert!((1..=5).contains(&retry), "{retry}");
    assert_eq!(
        server.request_as(Some(&other), "GET", "/v1/whoami", None).0,
        200
    );
}

/// Fair scheduling: with one worker, an owner who floods the queue does not delay another
/// owner's job by more than the one job running when it was submitted; an owner's
/// `max_running_jobs` keeps its jobs from running side by side while another's run.
#[test]
fn the_queue_is_fair_between_owners() {
    let dir = temp_dir("access-fair");
    let flood = Server::create_token(&dir, "flood", "submit", &[]);
    let single = Server::create_token(&dir, "single", "submit", &["--max-running-jobs", "1"]);
    let late = Server::create_token(&dir, "late", "submit", &[]);
    let server = Server::start_with(&dir, 1, &[("REACHSYNTH_AUTH", "tokens")]);
    let mut reach = reach_example("vanderpol_lin.json");
    reach["kind"] = json!("reach");
    let flooded: Vec<String> = (0..8).map(|_| submit(&server, &flood, &reach)).collect();
    let mine = submit(&server, &late, &reach);
    // The job is claimable once its submission is answered: on SQLite the insert may wait
    // behind the busy worker's writes, so `created_at` (taken before it) can be earlier than
    // the moment other claims could see the job.
    let submitted = reachsynth::service::store::rfc3339_of_ms(reachsynth::service::store::now_ms());
    let mut all = flooded.clone();
    all.push(mine.clone());
    let jobs: Vec<Value> = all.iter().map(|id| wait_done(&server, &late, id)).collect();
    let mine = jobs.last().unwrap();
    let submitted = submitted.as_str();
    let started = mine["started_at"].as_str().unwrap();
    // Flood jobs that started after the late job's submission was answered and before it
    // started.
    let overtaking = jobs[..8]
        .iter()
        .filter(|j| {
            let s = j["started_at"].as_str().unwrap();
            s > submitted && s < started
        })
        .count();
    assert!(
        overtaking <= 1,
        "{overtaking} flood jobs started first: {jobs:?}"
    );
    drop(server);

    // Two workers; "single" may run one job at a time, "flood" takes the other worker.
    let server = Server::start_with(&dir, 2, &[("REACHSYNTH_AUTH", "tokens")]);
    let singles: Vec<String> = (0..3).map(|_| submit(&server, &single, &reach)).collect();
    let floods: Vec<String> = (0..3).map(|_| submit(&server, &flood, &reach)).collect();
    let interval = |id: &String, token: &str| {
        let j = wait_done(&server, token, id);
        (
            j["started_at"].as_str().unwrap().to_string(),
            j["finished_at"].as_str().unwrap().to_string(),
        )
    };
    let mut runs: Vec<(String, String)> = singles.iter().map(|id| interval(id, &single)).collect();
    runs.sort();
    for pair in runs.windows(2) {
        assert!(pair[0].1 <= pair[1].0, "single's jobs overlapped: {runs:?}");
    }
    for id in &floods {
        interval(id, &flood);
    }
}

/// The express lane: with the only regular worker busy on a long job (the 16-tank iPROC), a
/// Van der Pol job starts at once on the express worker and finishes while the long one runs;
/// a long job that lands on the express worker is handed back after express_time_limit, not
/// counted as an attempt, and waits for a regular worker, leaving the lane free.
#[test]
fn short_jobs_do_not_wait_behind_long_ones() {
    let dir = temp_dir("access-express");
    let server = Server::start_with(
        &dir,
        1,
        &[
            ("REACHSYNTH_EXPRESS_WORKERS", "1"),
            ("REACHSYNTH_EXPRESS_TIME_LIMIT_SECONDS", "4"),
        ],
    );
    let (_, health) = server.get("/healthz");
    assert_eq!(
        (&health["workers"], &health["express"]),
        (&json!(2), &json!(1)),
        "{health}"
    );
    let running = |id: &str| {
        let start = Instant::now();
        loop {
            let (_, job) = server.get(&format!("/v1/jobs/{id}"));
            if job["status"] == "running" {
                return job;
            }
            assert!(start.elapsed() < Duration::from_secs(30), "{job}");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let (_, long) = server.post("/v1/jobs", &example("tanks16_iproc.json"));
    let long = long["id"].as_str().unwrap().to_string();
    running(&long);
    let submitted = Instant::now();
    let (_, vdp) = server.post("/v1/jobs", &example("vanderpol_gsc.json"));
    let vdp = vdp["id"].as_str().unwrap().to_string();
    let done = server.wait_for(
        &vdp,
        |s| s != "queued" && s != "running",
        Duration::from_secs(30),
    );
    assert_eq!(done["status"], "succeeded", "{done}");
    let waited = submitted.elapsed();
    assert!(waited < Duration::from_secs(4), "{waited:?}");
    assert_eq!(
        server.get(&format!("/v1/jobs/{long}")).1["status"],
        "running"
    );

    // A second long job goes to the express worker (the regular one is busy), runs for 4 s and
    // comes back queued; the next short job gets the lane again.
    let (_, long2) = server.post("/v1/jobs", &example("tanks16_iproc.json"));
    let long2 = long2["id"].as_str().unwrap().to_string();
    running(&long2);
    let start = Instant::now();
    let back = loop {
        let (_, job) = server.get(&format!("/v1/jobs/{long2}"));
        if job["status"] == "queued" {
            break job;
        }
        assert!(start.elapsed() < Duration::from_secs(20), "{job}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(
        start.elapsed() >= Duration::from_secs(3),
        "{:?}",
        start.elapsed()
    );
    assert_eq!(back["attempts"], 0, "{back}");
    assert_eq!(back["started_at"], Value::Null, "{back}");
    let (_, vdp2) = server.post("/v1/jobs", &example("vanderpol_gsc.json"));
    let vdp2 = vdp2["id"].as_str().unwrap().to_string();
    let done = server.wait_for(
        &vdp2,
        |s| s != "queued" && s != "running",
        Duration::from_secs(30),
    );
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(
        server.get(&format!("/v1/jobs/{long2}")).1["status"],
        "queued"
    );
    // Running: 202 (stopping); queued: 200 (cancelled).
    assert_eq!(
        server
            .request("DELETE", &format!("/v1/jobs/{long}"), None)
            .0,
        202
    );
    assert_eq!(
        server
            .request("DELETE", &format!("/v1/jobs/{long2}"), None)
            .0,
        200
    );
}
