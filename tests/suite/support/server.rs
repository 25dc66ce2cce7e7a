//! A `reachsynth serve` process on an ephemeral port with its own data directory, and a
//! minimal HTTP/1.1 client for it (one connection per request, `Connection: close`).
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub struct Server {
    pub child: Child,
    pub addr: String,
    /// Every line the server wrote to stderr so far.
    pub log: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
}

/// Whether the suite runs its servers on PostgreSQL (`REACHSYNTH_TEST_DATABASE=postgres`, the
/// server named by `REACHSYNTH_TEST_POSTGRES`) instead of SQLite files.
pub fn postgres_mode() -> bool {
    std::env::var("REACHSYNTH_TEST_DATABASE").is_ok_and(|v| v == "postgres")
}

/// In [`postgres_mode`], the database standing for the data directory `dir`: created at its
/// first use and reused by every server started on `dir` (restarts see the same data).
pub fn database_url_for(dir: &Path) -> Option<String> {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static DATABASES: OnceLock<Mutex<HashMap<PathBuf, String>>> = OnceLock::new();
    if !postgres_mode() {
        return None;
    }
    let mut map = DATABASES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(url) = map.get(dir) {
        return Some(url.clone());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let label = format!(
        "suite_{}",
        dir.file_name().and_then(|n| n.to_str()).unwrap_or("dir")
    );
    let db = rt
        .block_on(reachsynth::service::scratch::ScratchDatabase::for_test(
            &label,
        ))
        .expect("REACHSYNTH_TEST_DATABASE=postgres needs a PostgreSQL server");
    let url = db.url.clone();
    // Kept for the life of the test process (`.ci/run` drops what is left).
    std::mem::forget(db);
    map.insert(dir.to_path_buf(), url.clone());
    Some(url)
}

impl Server {
    pub fn start(dir: &Path, workers: usize) -> Server {
        Server::start_with(dir, workers, &[])
    }

    pub fn start_with(dir: &Path, workers: usize, env: &[(&str, &str)]) -> Server {
        let mut command = Command::new(env!("CARGO_BIN_EXE_reachsynth"));
        command.arg("serve");
        // `workers` is the number of worker threads the tests count on: no express lane unless
        // a test asks for one.
        command.env("REACHSYNTH_EXPRESS_WORKERS", "0");
        for (k, v) in env {
            command.env(k, v);
        }
        if let Some(url) = database_url_for(dir) {
            command.args(["--database-url", &url]);
        }
        let mut child = command
            .args(["--listen", "127.0.0.1:0", "--workers"])
            .arg(workers.to_string())
            .arg("--data-dir")
            .arg(dir)
            .env(
                "REACHSYNTH_LOG_LEVEL",
                env.iter()
                    .find(|(k, _)| *k == "REACHSYNTH_LOG_LEVEL")
                    .map_or("warn", |(_, v)| v),
            )
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let addr = loop {
            let line = lines.next().expect("server output").unwrap();
            log.lock().unwrap().push(line.clone());
            if let Some(a) = line.strip_prefix("listening on ") {
                break a.trim().to_string();
            }
        };
        // Keep draining stderr so the server never blocks on a full pipe.
        let sink = std::sync::Arc::clone(&log);
        std::thread::spawn(move || {
            for line in lines.map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        Server { child, addr, log }
    }

    /// Makes a token with `reachsynth token create` against the store of `dir` (before or
    /// while a server runs on it); answers the bearer string.
    pub fn create_token(dir: &Path, name: &str, role: &str, extra: &[&str]) -> String {
        let mut command = Command::new(env!("CARGO_BIN_EXE_reachsynth"));
        command.args(["token", "create", "--name", name, "--role", role]);
        command.args(extra).arg("--data-dir").arg(dir);
        if let Some(url) = database_url_for(dir) {
            command.args(["--database-url", &url]);
        }
        let out = command.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap().trim().to_string()
    }

    /// A request with `Authorization: Bearer <token>` when `token` is given.
    pub fn request_as(
        &self,
        token: Option<&str>,
        method: &str,
        path: &str,
        body: Option<&str>,
    ) -> (u16, Value) {
        let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
        self.exchange(method, path, body, &auth).unwrap()
    }

    pub fn request(&self, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
        self.try_request(method, path, body).unwrap()
    }

    /// A request whose connection may be closed by the server before the whole body is sent
    /// (it rejects oversized bodies with 413 and closes): then the error, if no answer arrived.
    pub fn try_request(
        &self,
        method: &str,
        path: &str,
        body: Option<&str>,
    ) -> std::io::Result<(u16, Value)> {
        self.exchange(method, path, body, "")
    }

    /// One request with extra header lines (each ending in CRLF).
    fn exchange(
        &self,
        method: &str,
        path: &str,
        body: Option<&str>,
        headers: &str,
    ) -> std::io::Result<(u16, Value)> {
        let mut s = TcpStream::connect(&self.addr)?;
        let body = body.unwrap_or("");
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: {}\r\n{headers}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            self.addr,
            body.len()
        )?;
        let write = s.write_all(body.as_bytes());
        let mut raw = Vec::new();
        let read = s.read_to_end(&mut raw);
        if raw.is_empty() {
            write?;
            read?;
        }
        let text = String::from_utf8(raw).unwrap();
        let (head, rest) = text.split_once("\r\n\r\n").unwrap();
        let status: u16 = head.split(' ').nth(1).unwrap().parse().unwrap();
        let body = if head
            .to_ascii_lowercase()
            .contains("transfer-encoding: chunked")
        {
            dechunk(rest)
        } else {
            rest.to_string()
        };
        Ok((
            status,
            serde_json::from_str(&body).unwrap_or(Value::String(body)),
        ))
    }

    /// The response head of a GET with extra header lines.
    pub fn head(&self, path: &str, headers: &str) -> String {
        let mut s = TcpStream::connect(&self.addr).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: {}\r\n{headers}Connection: close\r\n\r\n",
            self.addr
        )
        .unwrap();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).unwrap();
        let text = String::from_utf8(raw).unwrap();
        text.split_once("\r\n\r\n").unwrap().0.to_ascii_lowercase()
    }

    pub fn get(&self, path: &str) -> (u16, Value) {
        self.request("GET", path, None)
    }

    pub fn post(&self, path: &str, body: &Value) -> (u16, Value) {
        self.request("POST", path, Some(&body.to_string()))
    }

    /// Polls a job until `done(status)` or the timeout.
    pub fn wait_for(&self, id: &str, done: impl Fn(&str) -> bool, timeout: Duration) -> Value {
        let start = Instant::now();
        loop {
            let (code, job) = self.get(&format!("/v1/jobs/{id}"));
            assert_eq!(code, 200, "{job}");
            if done(job["status"].as_str().unwrap()) {
                return job;
            }
            assert!(start.elapsed() < timeout, "job {id} stuck: {job}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn dechunk(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some((size, tail)) = rest.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.push_str(&tail[..n]);
        rest = &tail[n + 2..];
    }
    out
}

pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("reachsynth-service-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn example(name: &str) -> Value {
    let path = format!("{}/examples/problems/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A raw exchange: the request bytes as given, the status, lower-cased head and body text.
pub struct RawAnswer {
    pub status: u16,
    pub head: String,
    pub body: String,
}

impl Server {
    /// Sends `request` as is (the caller writes the request line and headers) and reads the
    /// answer; `None` when the server closed the connection without one.
    pub fn raw(&self, request: &[u8]) -> Option<RawAnswer> {
        let mut s = TcpStream::connect(&self.addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        let _ = s.write_all(request);
        let mut raw = Vec::new();
        let _ = s.read_to_end(&mut raw);
        if raw.is_empty() {
            return None;
        }
        let text = String::from_utf8_lossy(&raw).to_string();
        let (head, rest) = text.split_once("\r\n\r\n")?;
        let status: u16 = head.split(' ').nth(1)?.parse().ok()?;
        let head = head.to_ascii_lowercase();
        let body = if head.contains("transfer-encoding: chunked") {
            dechunk(rest)
        } else {
            rest.to_string()
        };
        Some(RawAnswer { status, head, body })
    }
}
