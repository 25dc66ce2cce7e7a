//! `reachsynth bench service`: a loopback load test of a real `reachsynth serve` process with
//! stored primitives while its workers are busy; prints p50/p99 latency and throughput.

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};

use super::store::{ClaimedJob, Store};
use crate::synth::problem::{SynthesisProblem, synthesize};

/// Settings of the load test.
#[derive(Debug, Clone)]
pub struct LoadSettings {
    pub primitives: usize,
    pub requests: usize,
    pub concurrency: usize,
    /// Synthesis jobs submitted first so that every worker is busy during the measurement.
    pub busy_jobs: usize,
}

/// One HTTP/1.1 request over a fresh loopback connection; returns the status code.
async fn request(addr: &str, method: &str, path: &str, body: &str) -> Result<u16, String> {
    let mut s = tokio::net::TcpStream::connect(addr)
        .await
        .map_err(|e| e.to_string())?;
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    s.write_all(body.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&out);
    text.split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| "no status line".to_string())
}

/// The `q`-quantile of sorted samples (nearest rank); NaN for none.
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[k]
}

/// Fires `n` requests from `concurrency` tasks; (p50 ms, p99 ms, requests per second).
async fn measure(
    addr: &str,
    method: &str,
    paths: &[String],
    body: &str,
    n: usize,
    concurrency: usize,
) -> Result<(f64, f64, f64), String> {
    let start = Instant::now();
    let mut tasks = Vec::new();
    for c in 0..concurrency {
        let (addr, method, body) = (addr.to_string(), method.to_string(), body.to_string());
        let paths: Vec<String> = paths.to_vec();
        let count = n / concurrency + usize::from(c < n % concurrency);
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::with_capacity(count);
            for k in 0..count {
                let path = &paths[(c * 7919 + k) % paths.len()];
                let t = Instant::now();
                let code = request(&addr, &method, path, &body).await?;
                if code != 200 {
                    return Err(format!("{method} {path}: HTTP {code}"));
                }
                lat.push(t.elapsed().as_secs_f64() * 1e3);
            }
            Ok::<_, String>(lat)
        }));
    }
    let mut all = Vec::with_capacity(n);
    for t in tasks {
        all.extend(t.await.map_err(|e| e.to_string())??);
    }
    let seconds = start.elapsed().as_secs_f64();
    all.sort_by(f64::total_cmp);
    Ok((
        percentile(&all, 0.5),
        percentile(&all, 0.99),
        all.len() as f64 / seconds,
    ))
}

/// Stores `count` copies of the Van der Pol GSC primitive (each from its own finished job),
/// the `k`-th with its initial set's metadata moved by `1.3·(k mod 100)` in `x₁`, so a state
/// lies in the initial sets of 1 % of them (the planner's sparse `contains_state` case).
async fn seed(dir: &Path, count: usize) -> Result<Vec<String>, String> {
    let problem: SynthesisProblem =
        serde_json::from_str(include_str!("../../examples/problems/vanderpol_gsc.json"))
            .map_err(|e| e.to_string())?;
    let doc = synthesize(&problem).map_err(|e| e.to_string())?;
    let store = Store::open(dir).await.map_err(|e| e.to_string())?;
    let text = serde_json::to_string(&problem).map_err(|e| e.to_string())?;
    let mut ids = Vec::with_capacity(count);
    for k in 0..count {
        let job = format!("j-seed-{k}");
        store
            .insert_job(&super::store::NewJob {
                priority: -1000,
                ..super::store::NewJob::plain(&job, super::store::JobKind::Synthesis, &text)
            })
            .await
            .map_err(|e| e.to_string())?;
        let claimed = store
            .claim("loadtest", std::time::Duration::from_secs(3600), None)
            .await
            .map_err(|e| e.to_string())?;
        let claimed: ClaimedJob = claimed.ok_or("seed job not claimable")?;
        let id = format!("p-seed-{k}");
        let mut moved = doc.clone();
        let mut set =
            serde_json::to_value(&moved.problem.initial_set).map_err(|e| e.to_string())?;
        let c0 = set["center"][0].as_f64().ok_or("a zonotope initial set")?;
        set["center"][0] = serde_json::json!(c0 + 1.3 * (k % 100) as f64);
        moved.problem.initial_set = serde_json::from_value(set).map_err(|e| e.to_string())?;
        store
            .finish_with_primitive(&claimed, &id, &super::jobs::primitive_rows(&moved))
            .await
            .map_err(|e| e.to_string())?;
        ids.push(id);
    }
    Ok(ids)
}

/// Runs the load test and returns the table.
/// `progress` hears of the seeding and of each request kind before it is measured.
pub fn run(
    settings: &LoadSettings,
    progress: &dyn crate::synth::hooks::Progress,
) -> Result<String, String> {
    use crate::synth::hooks::ProgressReport;
    let rows = 5;
    progress.report(&ProgressReport::phase(
        &format!("storing {} primitives", settings.primitives),
        0,
        rows,
    ));
    let dir = std::env::temp_dir().join(format!("reachsynth-load-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let ids = runtime.block_on(seed(&dir, settings.primitives))?;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut child = Command::new(exe)
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(&dir)
        .env("REACHSYNTH_LOG_LEVEL", "error")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let mut lines = std::io::BufReader::new(child.stderr.take().ok_or("no stderr")?).lines();
    let addr = loop {
        let line = lines
            .next()
            .ok_or("server exited")?
            .map_err(|e| e.to_string())?;
        if let Some(a) = line.strip_prefix("listening on ") {
            break a.trim().to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let result = runtime.block_on(async {
        let busy = include_str!("../../examples/problems/bicycle_pgsc1.json");
        for _ in 0..settings.busy_jobs {
            let code = request(&addr, "POST", "/v1/jobs", busy).await?;
            if code != 202 {
                return Err(format!("submitting a busy job: HTTP {code}"));
            }
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        let one: Vec<String> = ids.iter().map(|i| format!("/v1/primitives/{i}")).collect();
        let contains = vec!["/v1/primitives?contains_state=1.4,2.4&limit=10".to_string()];
        let control: Vec<String> = ids.iter().map(|i| format!("/v1/primitives/{i}/control")).collect();
        let batch = serde_json::to_string(
            &(0..100)
                .map(|k| {
                    serde_json::json!({"t": 0.01 * k as f64, "x_step": [1.4, 2.4 - 0.001 * k as f64]})
                })
                .collect::<Vec<_>>(),
        )
        .map_err(|e| e.to_string())?;
        let (n, c) = (settings.requests, settings.concurrency);
        let mut table = format!(
            "{} primitives stored, {} synthesis jobs queued/running during the measurement, {c} concurrent clients, loopback\n\n| request | n | p50 ms | p99 ms | req/s |\n|---|---|---|---|---|\n",
            settings.primitives, settings.busy_jobs
        );
        for (k, (name, method, paths, body, count)) in [
            ("GET /v1/primitives/{id}", "GET", &one, "", n),
            ("GET /v1/primitives?contains_state (10 of 1000 match)", "GET", &contains, "", n / 4),
            ("POST /v1/primitives/{id}/control (batch of 100)", "POST", &control, batch.as_str(), n),
        ]
        .into_iter()
        .enumerate()
        {
            progress.report(&ProgressReport::phase(name, k + 1, rows));
            let (p50, p99, rps) = measure(&addr, method, paths, body, count.max(c), c).await?;
            table.push_str(&format!("| {name} | {} | {p50:.2} | {p99:.2} | {rps:.0} |\n", count.max(c)));
        }
        // A planner's own query, one client at a time (no queueing behind other clients).
        progress.report(&ProgressReport::phase(
            "GET /v1/primitives?contains_state, 1 client",
            4,
            rows,
        ));
        let (p50, p99, rps) = measure(&addr, "GET", &contains, "", n / 4, 1).await?;
        table.push_str(&format!(
            "| GET /v1/primitives?contains_state, 1 client | {} | {p50:.2} | {p99:.2} | {rps:.0} |\n",
            n / 4
        ));
        Ok(table)
    });
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_dir_all(&dir);
    result.map(|t| t.trim_end().to_string())
}
