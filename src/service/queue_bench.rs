//! `reachsynth bench queue`: the job queue alone, on SQLite and on PostgreSQL. Jobs that end at
//! once (the runner fails them without computing) measure what the queue costs per job: a
//! claim (an `UPDATE … RETURNING` under a lease) and a finish (a guarded `UPDATE`). Also the
//! submit-to-start latency (a job submitted through this process wakes its workers; one
//! submitted by another process is found by the idle poll) and the cost of one heartbeat.

use std::collections::HashMap;
use std::fmt::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::jobs::{JobError, JobRunner, PoolSettings, WorkerPool};
use super::loadtest::percentile;
use super::scratch::ScratchDatabase;
use super::store::{JobKind, JobStatus, NewJob, Store};

/// Jobs per throughput row.
const JOBS: usize = 2000;
/// Worker threads of the throughput rows.
const THREADS: [usize; 3] = [1, 4, 16];
/// Samples of the latency rows.
const LATENCY_SAMPLES: usize = 50;
/// Leases held during the heartbeat row (a 16-thread worker, all busy).
const HELD_LEASES: usize = 16;

/// A fresh store of one backend (a temporary SQLite directory, or a scratch PostgreSQL
/// database on the server of `postgres`), kept alive with what it needs.
struct BenchStore {
    store: Store,
    _db: Option<ScratchDatabase>,
    dir: Option<std::path::PathBuf>,
}

impl Drop for BenchStore {
    fn drop(&mut self) {
        if let Some(d) = &self.dir {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

async fn fresh(postgres: Option<&str>, label: &str) -> Result<BenchStore, String> {
    match postgres {
        Some(admin) => {
            let db = ScratchDatabase::create(admin, label).await?;
            let store = Store::open_postgres(&db.url, 24)
                .await
                .map_err(|e| e.to_string())?;
            Ok(BenchStore {
                store,
                _db: Some(db),
                dir: None,
            })
        }
        None => {
            let dir = std::env::temp_dir().join(format!(
                "reachsynth-bench-queue-{label}-{}",
                std::process::id()
            ));
            let _ = std::fs::remove_dir_all(&dir);
            let store = Store::open(&dir).await.map_err(|e| e.to_string())?;
            Ok(BenchStore {
                store,
                _db: None,
                dir: Some(dir),
            })
        }
    }
}

/// A pool whose runner records when each job started and fails it at once.
fn pool(
    store: &Store,
    handle: &tokio::runtime::Handle,
    started: Arc<Mutex<HashMap<String, Instant>>>,
) -> Arc<WorkerPool> {
    let runner: Arc<JobRunner> = Arc::new(move |job, _, _| {
        started
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(job.id.clone(), Instant::now());
        Err(JobError::Failed("bench".into()))
    });
    WorkerPool::with_runner(
        store.clone(),
        handle.clone(),
        PoolSettings::default(),
        Arc::default(),
        Arc::default(),
        runner,
    )
}

async fn wait_all_ended(store: &Store, n: i64) -> Result<(), String> {
    loop {
        let done = store
            .count_jobs(Some(JobStatus::Failed))
            .await
            .map_err(|e| e.to_string())?;
        if done >= n {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// Runs every row on SQLite and, when `postgres` names a server (an admin URL), on
/// PostgreSQL; answers the tables.
/// `progress` hears of each row before it runs.
pub fn run(
    postgres: Option<&str>,
    progress: &dyn crate::synth::hooks::Progress,
) -> Result<String, String> {
    use crate::synth::hooks::ProgressReport;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let handle = rt.handle().clone();
    let mut backends: Vec<(&str, Option<&str>)> = vec![("sqlite", None)];
    if let Some(p) = postgres {
        backends.push(("postgres", Some(p)));
    }
    let mut out = String::new();
    writeln!(
        out,
        "claim-to-finish throughput ({JOBS} jobs that end at once; a claim and a finish each)"
    )
    .ok();
    writeln!(
        out,
        "| backend | worker threads | seconds | jobs/s | statements/s |\n|---|---|---|---|---|"
    )
    .ok();
    let rows = backends.len() * (THREADS.len() + 1);
    let mut row = 0;
    for (name, pg) in &backends {
        for threads in THREADS {
            progress.report(&ProgressReport::phase(
                &format!("{name}: throughput, {threads} worker threads"),
                row,
                rows,
            ));
            row += 1;
            let b = rt.block_on(fresh(*pg, &format!("tp{threads}")))?;
            for k in 0..JOBS {
                rt.block_on(b.store.insert_job(&NewJob::plain(
                    &format!("j{k:06}"),
                    JobKind::Reach,
                    "{}",
                )))
                .map_err(|e| e.to_string())?;
            }
            let p = pool(&b.store, &handle, Arc::default());
            let t = Instant::now();
            let joins = p.start(threads, 0);
            rt.block_on(wait_all_ended(&b.store, JOBS as i64))?;
            let seconds = t.elapsed().as_secs_f64();
            p.stop();
            for j in joins {
                let _ = j.join();
            }
            let rate = JOBS as f64 / seconds;
            writeln!(
                out,
                "| {name} | {threads} | {seconds:.2} | {rate:.0} | {:.0} |",
                2.0 * rate
            )
            .ok();
        }
    }
    writeln!(
        out,
        "\nsubmit-to-start latency ({LATENCY_SAMPLES} jobs, 4 idle worker threads), ms"
    )
    .ok();
    writeln!(
        out,
        "| backend | submitted through | p50 | p99 | max |\n|---|---|---|---|---|"
    )
    .ok();
    for (name, pg) in &backends {
        progress.report(&ProgressReport::phase(
            &format!("{name}: submit-to-start latency"),
            row,
            rows,
        ));
        row += 1;
        let b = rt.block_on(fresh(*pg, "latency"))?;
        let started: Arc<Mutex<HashMap<String, Instant>>> = Arc::default();
        let p = pool(&b.store, &handle, Arc::clone(&started));
        let joins = p.start(4, 0);
        std::thread::sleep(Duration::from_millis(300));
        for (via, wake) in [
            ("this process (wakes the workers)", true),
            (
                "another process (PostgreSQL: its notification; SQLite: the idle poll)",
                false,
            ),
        ] {
            let mut ms = Vec::new();
            for k in 0..LATENCY_SAMPLES {
                let id = format!("{}{k:04}", if wake { "w" } else { "p" });
                let t = Instant::now();
                rt.block_on(
                    b.store
                        .insert_job(&NewJob::plain(&id, JobKind::Reach, "{}")),
                )
                .map_err(|e| e.to_string())?;
                if wake {
                    p.notify();
                }
                let start = loop {
                    if let Some(s) = started.lock().unwrap_or_else(|e| e.into_inner()).get(&id) {
                        break *s;
                    }
                    std::thread::sleep(Duration::from_micros(200));
                };
                ms.push((start - t).as_secs_f64() * 1e3);
                // Spread the submissions over the idle poll's period.
                std::thread::sleep(Duration::from_millis(if wake { 5 } else { 37 }));
            }
            ms.sort_by(f64::total_cmp);
            writeln!(
                out,
                "| {name} | {via} | {:.2} | {:.2} | {:.2} |",
                percentile(&ms, 0.5),
                percentile(&ms, 0.99),
                ms.last().copied().unwrap_or(f64::NAN)
            )
            .ok();
        }
        p.stop();
        for j in joins {
            let _ = j.join();
        }
    }
    writeln!(
        out,
        "\nheartbeat: one statement per worker process extends all its leases ({HELD_LEASES} held), µs"
    )
    .ok();
    writeln!(out, "| backend | p50 | p99 |\n|---|---|---|").ok();
    for (name, pg) in &backends {
        let b = rt.block_on(fresh(*pg, "heartbeat"))?;
        let lease = Duration::from_secs(30);
        for k in 0..HELD_LEASES {
            rt.block_on(b.store.insert_job(&NewJob::plain(
                &format!("h{k:03}"),
                JobKind::Reach,
                "{}",
            )))
            .map_err(|e| e.to_string())?;
            rt.block_on(b.store.claim("w-bench", lease, None))
                .map_err(|e| e.to_string())?;
        }
        let mut us = Vec::new();
        for _ in 0..500 {
            let t = Instant::now();
            let held = rt
                .block_on(b.store.heartbeat("w-bench", lease))
                .map_err(|e| e.to_string())?;
            us.push(t.elapsed().as_secs_f64() * 1e6);
            if held.len() != HELD_LEASES {
                return Err(format!("heartbeat held {} leases", held.len()));
            }
        }
        us.sort_by(f64::total_cmp);
        writeln!(
            out,
            "| {name} | {:.0} | {:.0} |",
            percentile(&us, 0.5),
            percentile(&us, 0.99)
        )
        .ok();
    }
    Ok(out)
}
