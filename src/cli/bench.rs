//! `reachsynth bench SUITE`: the release benchmarks, each printing a table (reach here; the
//! others live beside what they measure: `synth::bench`, `planner::bench`,
//! `planner::plan::bench`, `service::loadtest`, `service::queue_bench`).

use super::args::BenchSuite;
use super::{CliError, Context};
use crate::reach::{ReachProblem, reach as run_reach};
use crate::sets::Set;
use crate::synth::hooks::Progress;

/// Runs `suite` (`only` selects `synth` cases).
pub(super) fn bench(
    ctx: &Context,
    suite: BenchSuite,
    only: Option<&str>,
) -> Result<String, CliError> {
    match suite {
        BenchSuite::Reach => reach(ctx),
        BenchSuite::Synth => {
            let run = crate::synth::bench::run(only, &ctx.progress("bench synth"))
                .map_err(|e| CliError::Usage(e.to_string()))?;
            if run.failures.is_empty() {
                Ok(run.table)
            } else {
                Err(CliError::Incomplete {
                    message: format!(
                        "{} benchmark case(s) failed: {}",
                        run.failures.len(),
                        run.failures.join("; ")
                    ),
                    output: run.table,
                })
            }
        }
        BenchSuite::Automaton => Ok(crate::planner::bench::run(&ctx.progress("bench automaton"))
            .map_err(CliError::failed)?),
        BenchSuite::Planner => Ok(
            crate::planner::plan::bench::run(&ctx.progress("bench planner"))
                .map_err(CliError::failed)?,
        ),
        BenchSuite::Service => Ok(super::service::bench(ctx)?),
        BenchSuite::Queue => Ok(super::service::bench_queue(ctx)?),
    }
}

/// The reach benchmark table: case, algorithm, steps, seconds, max generators, final hull width.
pub(super) fn reach(ctx: &Context) -> Result<String, CliError> {
    let mut cases: Vec<(String, ReachProblem)> = [
        (
            "vanderpol_lin",
            include_str!("../../examples/reach/vanderpol_lin.json"),
        ),
        (
            "tank6_cora",
            include_str!("../../examples/reach/tank6_cora.json"),
        ),
        (
            "tank16_cora",
            include_str!("../../examples/reach/tank16_cora.json"),
        ),
        (
            "tank32_cora",
            include_str!("../../examples/reach/tank32_cora.json"),
        ),
        (
            "linear5d",
            include_str!("../../examples/reach/linear5d.json"),
        ),
        ("car_lin", include_str!("../../examples/reach/car_lin.json")),
        (
            "cart_lin",
            include_str!("../../examples/reach/cart_lin.json"),
        ),
        (
            "laub_loomis_poly",
            include_str!("../../examples/reach/laub_loomis_poly.json"),
        ),
    ]
    .iter()
    .map(|(n, t)| {
        (
            n.to_string(),
            serde_json::from_str(t).expect("example problems parse"),
        )
    })
    .collect();
    for n in [2usize, 4, 8, 16, 32] {
        let c = vec![10.0; n];
        let g: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| if i == j { 0.2 } else { 0.0 }).collect())
            .collect();
        let u_eq = 0.015 * (2.0f64 * 9.81 * 10.0).sqrt();
        let text = serde_json::json!({
            "model": {"builtin": "tanks", "n": n},
            "initial_set": {"type": "zonotope", "center": c, "generators": g},
            "input_set": {"type": "interval", "lower": [u_eq - 0.005], "upper": [u_eq + 0.005]},
            "disturbance_set": {"type": "interval", "lower": [-0.002], "upper": [0.002]},
            "time_horizon": 120.0,
            "options": {"algorithm": "lin", "time_step": 2.0, "zonotope_order": 20}
        });
        cases.push((
            format!("tanks{n}_lin"),
            serde_json::from_value(text).expect("tanks problem"),
        ));
    }
    for name in ["vanderpol_lin", "tank6_cora", "car_lin"] {
        let mut p = cases
            .iter()
            .find(|c| c.0 == name)
            .expect("case exists")
            .1
            .clone();
        p.options.algorithm = crate::reach::Algorithm::Poly;
        cases.push((format!("{}_poly", name.trim_end_matches("_lin")), p));
    }
    // The Laub–Loomis case with conservative linearization, for comparison.
    let mut p = cases
        .iter()
        .find(|c| c.0 == "laub_loomis_poly")
        .expect("case exists")
        .1
        .clone();
    p.options.algorithm = crate::reach::Algorithm::Lin;
    p.options.tensor_order = 2;
    cases.push(("laub_loomis_lin".into(), p));
    let mut out = String::from(
        "| case | algorithm | steps | seconds | max generators | final hull width (max over dims) | JSON MB | JSON seconds |\n|---|---|---|---|---|---|---|---|\n",
    );
    let shown = ctx.progress("bench reach");
    let total = cases.len();
    for (k, (name, p)) in cases.iter().enumerate() {
        {
            shown.report(&crate::synth::hooks::ProgressReport::phase(name, k, total));
        }
        let r = run_reach(p).map_err(|e| CliError::Failed(format!("{name}: {e}")))?;
        shown.note(&format!(
            "{name}: {} steps, {:.3} s",
            r.stats.steps, r.stats.seconds
        ));
        let width = match &r
            .time_interval_sets
            .last()
            .expect("at least one step")
            .interval_hull
        {
            Set::Interval(b) => b.width().max(),
            _ => f64::NAN,
        };
        let (json_bytes, json_seconds) = json_cost(&r);
        out.push_str(&format!(
            "| {name} | {:?} | {} | {:.4} | {} | {:.6} | {:.1} | {:.4} |\n",
            r.stats.algorithm,
            r.stats.steps,
            r.stats.seconds,
            r.stats.max_generators,
            width,
            json_bytes as f64 / 1e6,
            json_seconds
        ));
    }
    Ok(out.trim_end().to_string())
}

/// Size and seconds of writing a result's JSON as `reachsynth reach` does (every core), into a
/// counting sink: the formatting cost without the file system's.
fn json_cost(r: &crate::reach::ReachResult) -> (usize, f64) {
    struct Counter(usize);
    impl std::io::Write for Counter {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0 += buf.len();
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut sink = Counter(0);
    let start = std::time::Instant::now();
    r.write_json(&mut sink, threads)
        .expect("writing to a counter cannot fail");
    (sink.0, start.elapsed().as_secs_f64())
}
