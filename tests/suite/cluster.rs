//! Several processes on one store: API servers without workers (`serve --workers 0`) and
//! `reachsynth worker` processes, on PostgreSQL and on one SQLite file. Workers are killed
//! (`kill -9`) and stopped (SIGTERM) in the middle of jobs; in the end every job succeeded
//! exactly once, no primitive is duplicated or lost, and attempts are counted. A cancellation
//! through one API server stops a job running in a worker process.

use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::server::{Server, temp_dir};

/// Short leases so that a killed worker's job comes back within seconds. On SQLite a heartbeat
/// waits behind the write of a large result (one writer at a time), so its leases must outlast
/// the longest write; a killed process is noticed there by its process id anyway.
fn lease_settings(postgres: bool) -> [(&'static str, &'static str); 3] {
    [
        (
            "REACHSYNTH_LEASE_SECONDS",
            if postgres { "3" } else { "15" },
        ),
        ("REACHSYNTH_HEARTBEAT_SECONDS", "0.5"),
        ("REACHSYNTH_SHUTDOWN_GRACE_SECONDS", "0"),
    ]
}

/// Where the processes keep their data: one SQLite data directory, or a PostgreSQL database
/// (each process still gets the data directory, which it then does not use).
struct Store {
    dir: PathBuf,
    url: Option<String>,
    _db: Option<reachsynth::service::scratch::ScratchDatabase>,
}

impl Store {
    fn sqlite(name: &str) -> Store {
        Store {
            dir: temp_dir(name),
            url: None,
            _db: None,
        }
    }

    fn postgres(name: &str) -> Option<Store> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let db = rt.block_on(reachsynth::service::scratch::ScratchDatabase::for_test(
            name,
        ))?;
        Some(Store {
            dir: temp_dir(name),
            url: Some(db.url.clone()),
            _db: Some(db),
        })
    }

    fn env(&self) -> Vec<(&'static str, String)> {
        let mut env: Vec<(&'static str, String)> = lease_settings(self.url.is_some())
            .iter()
            .map(|(k, v)| (*k, v.to_string()))
            .collect();
        if let Some(url) = &self.url {
            env.push(("REACHSYNTH_DATABASE_URL", url.clone()));
        }
        // The worker counts of these tests are regular workers.
        env.push(("REACHSYNTH_EXPRESS_WORKERS", "0".into()));
        env
    }

    fn api_server(&self) -> Server {
        let env = self.env();
        let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
        Server::start_with(&self.dir, 0, &env)
    }

    fn worker(&self, threads: usize) -> Worker {
        let mut command = Command::new(env!("CARGO_BIN_EXE_reachsynth"));
        command
            .args(["worker", "--workers", &threads.to_string(), "--data-dir"])
            .arg(&self.dir)
            .env("REACHSYNTH_LOG_LEVEL", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        for (k, v) in self.env() {
            command.env(k, v);
        }
        let mut child = command.spawn().unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let id = loop {
            let line = lines.next().expect("worker output").unwrap();
            if let Some(rest) = line.strip_prefix("worker ") {
                break rest.trim_end_matches(" started").trim().to_string();
            }
        };
        std::thread::spawn(move || for _ in lines {});
        Worker { child, id }
    }
}

impl Drop for Store {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

struct Worker {
    child: Child,
    id: String,
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn reach_job(time_step: f64, horizon: f64, priority: i64, name: &str) -> Value {
    let path = format!(
        "{}/examples/reach/vanderpol_lin.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut job: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    job["kind"] = json!("reach");
    job["name"] = json!(name);
    job["priority"] = json!(priority);
    job["time_horizon"] = json!(horizon);
    job["options"]["time_step"] = json!(time_step);
    job["options"]["zonotope_order"] = json!(2);
    job
}

fn synthesis_job(name: &str) -> Value {
    let path = format!(
        "{}/examples/problems/vanderpol_gsc.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut job: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    job["name"] = json!(name);
    job
}

/// Polls `server` until `done(jobs)` holds for the jobs `ids`, or panics after `timeout`.
fn wait_jobs(
    server: &Server,
    ids: &[String],
    timeout: Duration,
    what: &str,
    done: impl Fn(&HashMap<String, Value>) -> bool,
) -> HashMap<String, Value> {
    let start = Instant::now();
    loop {
        let jobs: HashMap<String, Value> = ids
            .iter()
            .map(|id| {
                let (code, job) = server.get(&format!("/v1/jobs/{id}"));
                assert_eq!(code, 200, "{job}");
                (id.clone(), job)
            })
            .collect();
        if done(&jobs) {
            return jobs;
        }
        assert!(
            start.elapsed() < timeout,
            "{what} not reached in {timeout:?}: {:?}",
            jobs.values()
                .map(|j| (j["name"].clone(), j["status"].clone(), j["worker"].clone()))
                .collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The fault scenario on one store (module docs).
fn faults_leave_every_job_done_once(store: &Store) {
    let apis = [store.api_server(), store.api_server()];
    // (A third API server joins while jobs run, below.) An API server without workers is
    // healthy.
    let (code, health) = apis[0].get("/healthz");
    assert_eq!((code, &health["workers"]), (200, &json!(0)), "{health}");
    let mut workers: Vec<Option<Worker>> = (0..3).map(|_| Some(store.worker(1))).collect();
    // Long reachability jobs first (priority), then short ones and synthesis jobs, submitted
    // through both API servers.
    let mut ids = Vec::new();
    let mut long = Vec::new();
    for k in 0..60 {
        let body = match k {
            0..=2 => reach_job(2e-5, 0.6, 10, &format!("long-{k}")),
            3..=5 => synthesis_job(&format!("synth-{k}")),
            _ => reach_job(0.01, 1.0, 0, &format!("short-{k}")),
        };
        let (code, job) = apis[k % 2].post("/v1/jobs", &body);
        assert_eq!(code, 202, "{job}");
        let id = job["id"].as_str().unwrap().to_string();
        if k <= 2 {
            long.push(id.clone());
        }
        ids.push(id);
    }
    let worker_of = |jobs: &HashMap<String, Value>, id: &str| -> Option<String> {
        let j = &jobs[id];
        (j["status"] == "running")
            .then(|| j["worker"].as_str().map(str::to_string))
            .flatten()
    };
    // kill -9 of the worker running a long job.
    let jobs = wait_jobs(
        &apis[0],
        &long,
        Duration::from_secs(60),
        "a long job running",
        |j| long.iter().any(|id| worker_of(j, id).is_some()),
    );
    let killed_job = long
        .iter()
        .find(|id| worker_of(&jobs, id).is_some())
        .unwrap()
        .clone();
    let killed_worker = worker_of(&jobs, &killed_job).unwrap();
    // A process starting while jobs run leaves them alone (start-up recovery used to re-queue
    // every running job): the attempts checked at the end stay 1.
    let late_api = store.api_server();
    let (code, job) = late_api.get(&format!("/v1/jobs/{killed_job}"));
    assert_eq!((code, &job["attempts"]), (200, &json!(1)), "{job}");
    let k = workers
        .iter()
        .position(|w| w.as_ref().is_some_and(|w| w.id == killed_worker))
        .expect("the job runs in one of the workers");
    let mut w = workers[k].take().unwrap();
    w.child.kill().unwrap();
    w.child.wait().unwrap();
    // SIGTERM of another worker while it runs a job: it hands the job back and exits 0.
    let others: Vec<String> = ids
        .iter()
        .filter(|id| **id != killed_job)
        .cloned()
        .collect();
    let jobs = wait_jobs(
        &apis[1],
        &others,
        Duration::from_secs(60),
        "another job running",
        |j| {
            others
                .iter()
                .any(|id| worker_of(j, id).is_some_and(|w| w != killed_worker))
        },
    );
    let (stopped_job, stopped_worker) = others
        .iter()
        .find_map(|id| {
            worker_of(&jobs, id)
                .filter(|w| *w != killed_worker)
                .map(|w| (id.clone(), w))
        })
        .unwrap();
    let t = workers
        .iter()
        .position(|w| w.as_ref().is_some_and(|w| w.id == stopped_worker))
        .unwrap();
    let mut w = workers[t].take().unwrap();
    let term = Command::new("kill")
        .args(["-TERM", &w.child.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let exit = w.child.wait().unwrap();
    assert!(
        exit.success(),
        "a worker stopped by SIGTERM exits cleanly: {exit:?}"
    );
    // A fresh worker joins the one left; everything ends.
    workers.push(Some(store.worker(1)));
    let jobs = wait_jobs(
        &apis[0],
        &ids,
        Duration::from_secs(600),
        "all jobs ended",
        |j| {
            j.values().all(|job| {
                matches!(
                    job["status"].as_str(),
                    Some("succeeded" | "failed" | "cancelled")
                )
            })
        },
    );
    for (id, job) in &jobs {
        assert_eq!(job["status"], "succeeded", "{id}: {job}");
    }
    // The killed job ran again after its lease ended; the stopped one was handed back without
    // counting; the others ran once.
    assert_eq!(jobs[&killed_job]["attempts"], 2, "{}", jobs[&killed_job]);
    assert_ne!(jobs[&killed_job]["worker"], killed_worker);
    for (id, job) in &jobs {
        if *id != killed_job {
            assert_eq!(job["attempts"], 1, "{id}: {job}");
        }
    }
    assert_ne!(jobs[&stopped_job]["worker"], stopped_worker);
    // One primitive per synthesis job, none lost or duplicated, seen by both API servers; one
    // reach result per reach job.
    let synth: Vec<&Value> = jobs.values().filter(|j| j["kind"] == "synthesis").collect();
    assert_eq!(synth.len(), 3);
    let primitive_ids: HashSet<&str> = synth
        .iter()
        .map(|j| j["primitive_id"].as_str().unwrap())
        .collect();
    assert_eq!(primitive_ids.len(), 3);
    for api in &apis {
        let (code, list) = api.get("/v1/primitives?limit=100");
        assert_eq!(code, 200, "{list}");
        let listed: HashSet<&str> = list["primitives"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["id"].as_str().unwrap())
            .collect();
        assert_eq!(listed, primitive_ids);
    }
    for (id, job) in &jobs {
        if job["kind"] == "reach" {
            let (code, result) = apis[1].get(&format!("/v1/jobs/{id}/result?from=0&to=0"));
            assert_eq!(code, 200, "{id}: {result}");
        }
    }
    // Cancelling through one API server stops a job running in a worker process.
    let (_, job) = apis[0].post("/v1/jobs", &reach_job(1e-5, 1.0, 0, "to-cancel"));
    let id = job["id"].as_str().unwrap().to_string();
    apis[1].wait_for(&id, |s| s == "running", Duration::from_secs(60));
    let asked = Instant::now();
    let (code, job) = apis[1].request("DELETE", &format!("/v1/jobs/{id}"), None);
    assert_eq!(code, 202, "{job}");
    let job = apis[0].wait_for(
        &id,
        |s| s != "running" && s != "cancelling",
        Duration::from_secs(30),
    );
    assert_eq!(job["status"], "cancelled", "{job}");
    assert!(
        asked.elapsed() < Duration::from_secs(10),
        "cancelled after {:?}",
        asked.elapsed()
    );
}

#[test]
fn postgres_api_servers_and_workers_survive_worker_faults() {
    let Some(store) = Store::postgres("cluster") else {
        return;
    };
    faults_leave_every_job_done_once(&store);
}

#[test]
fn sqlite_serve_and_workers_share_one_file() {
    let store = Store::sqlite("cluster-sqlite");
    faults_leave_every_job_done_once(&store);
}
