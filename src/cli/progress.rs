//! Progress of long commands on stderr (`synth`, `reach`, `library build`, `plan`, `bench`):
//! a bar when stderr is a terminal (indicatif), plain lines when it is not, one JSON object per
//! line with `--progress json`, nothing with `--quiet`. It receives the same
//! [`ProgressReport`]s the service stores as a job's progress ([`Progress`]).

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::synth::hooks::{Progress, ProgressReport};

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    /// A bar on a terminal, the notes as plain lines otherwise.
    Auto,
    /// One JSON object per report and per note on stderr.
    Json,
    /// Nothing.
    Quiet,
}

enum Sink {
    Bar(ProgressBar),
    Lines,
    Json(Mutex<std::io::Stderr>),
    Quiet,
}

/// A command's progress display.
pub struct CliProgress {
    sink: Sink,
    task: String,
    start: Instant,
}

/// `phase · step i/n · it k · J c`: one report as text.
pub fn describe(r: &ProgressReport) -> String {
    let mut parts = vec![r.phase.clone()];
    if let Some(k) = r.iteration {
        parts.push(format!("it {k}"));
    }
    if let Some(c) = r.cost {
        parts.push(format!("J {c:.5}"));
    }
    parts.join(" · ")
}

impl CliProgress {
    /// The display of `task` (`synth`, `reach`, …) in `mode`.
    pub fn new(mode: ProgressMode, task: &str) -> CliProgress {
        let sink = match mode {
            ProgressMode::Quiet => Sink::Quiet,
            ProgressMode::Json => Sink::Json(Mutex::new(std::io::stderr())),
            ProgressMode::Auto if std::io::stderr().is_terminal() => {
                let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
                bar.set_style(
                    ProgressStyle::with_template(
                        "{prefix:.bold} [{elapsed_precise}] {bar:28.cyan/blue} {pos}/{len} {wide_msg}",
                    )
                    .expect("a valid template")
                    .progress_chars("=> "),
                );
                bar.set_prefix(task.to_string());
                bar.enable_steady_tick(Duration::from_millis(200));
                Sink::Bar(bar)
            }
            ProgressMode::Auto => Sink::Lines,
        };
        CliProgress {
            sink,
            task: task.into(),
            start: Instant::now(),
        }
    }

    /// A line worth keeping (a finished library member, a benchmark case): printed above the
    /// bar, as a line, or as `{"task", "elapsed_seconds", "note"}`.
    pub fn note(&self, line: &str) {
        match &self.sink {
            Sink::Bar(bar) => bar.println(line),
            Sink::Lines => eprintln!("{line}"),
            Sink::Json(err) => self.json(err, serde_json::json!({ "note": line })),
            Sink::Quiet => {}
        }
    }

    fn json(&self, err: &Mutex<std::io::Stderr>, mut v: serde_json::Value) {
        if let Some(o) = v.as_object_mut() {
            o.insert("task".into(), self.task.clone().into());
            o.insert(
                "elapsed_seconds".into(),
                (self.start.elapsed().as_millis() as f64 / 1e3).into(),
            );
        }
        let mut e = err.lock().unwrap_or_else(|p| p.into_inner());
        let _ = writeln!(e, "{v}");
    }

    /// Clears the bar (the command prints its result after it).
    pub fn finish(&self) {
        if let Sink::Bar(bar) = &self.sink {
            bar.finish_and_clear();
        }
    }
}

impl Progress for CliProgress {
    fn note(&self, line: &str) {
        CliProgress::note(self, line)
    }

    fn report(&self, r: &ProgressReport) {
        match &self.sink {
            Sink::Bar(bar) => {
                bar.set_length(r.steps as u64);
                bar.set_position(r.step as u64);
                bar.set_message(describe(r));
            }
            Sink::Json(err) => {
                let v = serde_json::to_value(r).unwrap_or_default();
                self.json(err, v);
            }
            Sink::Lines | Sink::Quiet => {}
        }
    }
}

impl Drop for CliProgress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_reads_as_phase_iteration_and_cost() {
        let r = ProgressReport {
            phase: "trust_region".into(),
            step: 1,
            steps: 3,
            iteration: Some(4),
            cost: Some(0.123456),
            trust_region: None,
            feedback_trust_region: None,
        };
        assert_eq!(describe(&r), "trust_region · it 4 · J 0.12346");
    }
}
