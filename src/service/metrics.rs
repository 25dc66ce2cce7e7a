//! Prometheus histograms of request latencies (per route and method) and job durations (per
//! final status), rendered in the text exposition format by `GET /metrics`.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::Duration;

/// Upper bounds of the histogram buckets in seconds (`+Inf` implied).
const REQUEST_BUCKETS: [f64; 9] = [0.0005, 0.001, 0.005, 0.01, 0.05, 0.1, 0.5, 1.0, 5.0];
const JOB_BUCKETS: [f64; 8] = [0.1, 0.5, 1.0, 5.0, 10.0, 60.0, 300.0, 3600.0];

#[derive(Debug, Clone)]
struct Histogram {
    counts: Vec<u64>,
    sum: f64,
    count: u64,
}

impl Histogram {
    fn new(buckets: usize) -> Histogram {
        Histogram {
            counts: vec![0; buckets],
            sum: 0.0,
            count: 0,
        }
    }
    fn observe(&mut self, bounds: &[f64], v: f64) {
        for (c, b) in self.counts.iter_mut().zip(bounds) {
            if v <= *b {
                *c += 1;
            }
        }
        self.sum += v;
        self.count += 1;
    }
}

/// Shared by the API middleware and the workers.
#[derive(Debug, Default)]
pub struct Metrics {
    requests: Mutex<BTreeMap<(String, String), Histogram>>,
    jobs: Mutex<BTreeMap<String, Histogram>>,
}

impl Metrics {
    pub fn observe_request(&self, route: &str, method: &str, elapsed: Duration) {
        self.requests
            .lock()
            .expect("metrics lock")
            .entry((route.to_string(), method.to_string()))
            .or_insert_with(|| Histogram::new(REQUEST_BUCKETS.len()))
            .observe(&REQUEST_BUCKETS, elapsed.as_secs_f64());
    }

    pub fn observe_job(&self, status: &str, elapsed: Duration) {
        self.jobs
            .lock()
            .expect("metrics lock")
            .entry(status.to_string())
            .or_insert_with(|| Histogram::new(JOB_BUCKETS.len()))
            .observe(&JOB_BUCKETS, elapsed.as_secs_f64());
    }

    /// Both histogram families in the text format.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let write = |out: &mut String, name: &str, labels: &str, h: &Histogram, bounds: &[f64]| {
            for (c, b) in h.counts.iter().zip(bounds) {
                out.push_str(&format!("{name}_bucket{{{labels},le=\"{b}\"}} {c}\n"));
            }
            out.push_str(&format!(
                "{name}_bucket{{{labels},le=\"+Inf\"}} {}\n",
                h.count
            ));
            out.push_str(&format!("{name}_sum{{{labels}}} {}\n", h.sum));
            out.push_str(&format!("{name}_count{{{labels}}} {}\n", h.count));
        };
        out.push_str("# TYPE reachsynth_request_duration_seconds histogram\n");
        for ((route, method), h) in self.requests.lock().expect("metrics lock").iter() {
            let labels = format!("route=\"{route}\",method=\"{method}\"");
            write(
                &mut out,
                "reachsynth_request_duration_seconds",
                &labels,
                h,
                &REQUEST_BUCKETS,
            );
        }
        out.push_str("# TYPE reachsynth_job_duration_seconds histogram\n");
        for (status, h) in self.jobs.lock().expect("metrics lock").iter() {
            let labels = format!("status=\"{status}\"");
            write(
                &mut out,
                "reachsynth_job_duration_seconds",
                &labels,
                h,
                &JOB_BUCKETS,
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_are_cumulative() {
        let m = Metrics::default();
        for ms in [0.2, 3.0, 3.0, 700.0] {
            m.observe_request("/v1/jobs", "GET", Duration::from_secs_f64(ms / 1000.0));
        }
        let text = m.render();
        assert!(
            text.contains("route=\"/v1/jobs\",method=\"GET\",le=\"0.0005\"} 1\n"),
            "{text}"
        );
        assert!(text.contains("le=\"0.005\"} 3\n"));
        assert!(text.contains("le=\"1\"} 4\n"));
        assert!(text.contains("le=\"+Inf\"} 4\n"));
        assert!(text.contains(
            "reachsynth_request_duration_seconds_count{route=\"/v1/jobs\",method=\"GET\"} 4"
        ));
    }
}
