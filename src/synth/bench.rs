//! `reachsynth bench synth`: the thesis' synthesis benchmarks (Tab. 5.1, 5.2, 6.1–6.4, the
//! problems of `examples/problems/`) run one after the other, each row beside the thesis' time
//! and csize.

use crate::synth::hooks::Progress;

/// What [`run`] measured: the Markdown table (one row per case run, a failed case included)
/// and the cases that failed, as `name (algorithm): error`.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchTable {
    pub table: String,
    pub failures: Vec<String>,
}

/// Why [`run`] ran nothing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BenchError {
    /// `--only` names no case and no algorithm.
    #[error("--only {0:?} matches no case name and no algorithm")]
    NoCase(String),
}

/// A table cell holding `text` on one line (`|` escaped).
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}

/// The synthesis benchmark table: thesis Tab. 5.1, 5.2 and 6.1–6.4 (MATLAB on an i7-9700K;
/// ROC on 8 cores) beside reachsynth's wall time and csize (5.37). Tanks 16 and 32 have no
/// thesis numbers (the n-scaling series). A case whose synthesis fails is a row saying so
/// (and is listed in [`BenchTable::failures`]); the table is always complete.
pub fn run(only: Option<&str>, progress: &dyn Progress) -> Result<BenchTable, BenchError> {
    let cases = [
        (
            "bicycle",
            include_str!("../../examples/problems/bicycle_gsc.json"),
            27.5,
            0.92,
        ),
        (
            "bicycle",
            include_str!("../../examples/problems/bicycle_pgsc1.json"),
            36.9,
            0.65,
        ),
        (
            "vanderpol",
            include_str!("../../examples/problems/vanderpol_gsc.json"),
            15.50,
            1.22,
        ),
        (
            "vanderpol",
            include_str!("../../examples/problems/vanderpol_pgsc1.json"),
            20.44,
            1.09,
        ),
        (
            "vanderpol",
            include_str!("../../examples/problems/vanderpol_pgsc2.json"),
            18.52,
            0.79,
        ),
        (
            "bicycle (X_f)",
            include_str!("../../examples/problems/bicycle_ipgsc1.json"),
            196.0,
            0.17,
        ),
        (
            "vanderpol (X_f)",
            include_str!("../../examples/problems/vanderpol_ipgsc2.json"),
            146.66,
            0.67,
        ),
        (
            "space rendezvous",
            include_str!("../../examples/problems/space_rendezvous_roc.json"),
            553.0,
            0.19,
        ),
        (
            "kinematic car",
            include_str!("../../examples/problems/kinematic_car_roc.json"),
            487.0,
            0.39,
        ),
        (
            "tanks n=2",
            include_str!("../../examples/problems/tanks2_roc.json"),
            30.0,
            0.48,
        ),
        (
            "tanks n=4",
            include_str!("../../examples/problems/tanks4_roc.json"),
            102.0,
            2.00,
        ),
        (
            "tanks n=6",
            include_str!("../../examples/problems/tanks6_roc.json"),
            383.0,
            4.00,
        ),
        (
            "tanks n=8",
            include_str!("../../examples/problems/tanks8_roc.json"),
            1209.0,
            6.06,
        ),
        (
            "tanks n=16",
            include_str!("../../examples/problems/tanks16_roc.json"),
            f64::NAN,
            f64::NAN,
        ),
        (
            "tanks n=32",
            include_str!("../../examples/problems/tanks32_roc.json"),
            f64::NAN,
            f64::NAN,
        ),
        (
            "space rendezvous",
            include_str!("../../examples/problems/space_rendezvous_iproc.json"),
            732.0,
            0.15,
        ),
        (
            "kinematic car",
            include_str!("../../examples/problems/kinematic_car_iproc.json"),
            497.0,
            0.13,
        ),
        (
            "tanks n=2",
            include_str!("../../examples/problems/tanks2_iproc.json"),
            116.0,
            0.17,
        ),
        (
            "tanks n=4",
            include_str!("../../examples/problems/tanks4_iproc.json"),
            218.0,
            1.62,
        ),
        (
            "tanks n=6",
            include_str!("../../examples/problems/tanks6_iproc.json"),
            473.0,
            3.66,
        ),
        (
            "tanks n=8",
            include_str!("../../examples/problems/tanks8_iproc.json"),
            1056.0,
            5.77,
        ),
        (
            "tanks n=16",
            include_str!("../../examples/problems/tanks16_iproc.json"),
            f64::NAN,
            f64::NAN,
        ),
        (
            "tanks n=32",
            include_str!("../../examples/problems/tanks32_iproc.json"),
            f64::NAN,
            f64::NAN,
        ),
    ];
    let cases = cases.map(|(name, text, thesis_seconds, thesis_csize)| BenchCase {
        name,
        problem: serde_json::from_str(text).expect("the benchmark problems are examples/problems/"),
        thesis_seconds,
        thesis_csize,
    });
    run_cases(&cases, only, progress)
}

/// One row of the benchmark: a problem and the thesis' time and csize for it (NaN: none).
pub struct BenchCase {
    pub name: &'static str,
    pub problem: crate::synth::problem::SynthesisProblem,
    pub thesis_seconds: f64,
    pub thesis_csize: f64,
}

/// [`run`] on given cases: those whose name contains `only` or whose algorithm is `only`.
pub fn run_cases(
    cases: &[BenchCase],
    only: Option<&str>,
    progress: &dyn Progress,
) -> Result<BenchTable, BenchError> {
    let mut out = String::from(
        "| case | algorithm | κ | seconds | csize | valid | thesis seconds | thesis csize | speed-up |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let shown = progress;
    let total = cases.len();
    let mut failures = Vec::new();
    let mut ran = 0;
    for (k, case) in cases.iter().enumerate() {
        let (name, p) = (case.name, &case.problem);
        let (t_thesis, c_thesis) = (case.thesis_seconds, case.thesis_csize);
        if only.is_some_and(|o| !name.contains(o) && p.algorithm.name() != o) {
            continue;
        }
        ran += 1;
        {
            let mut r = crate::synth::hooks::ProgressReport::phase(name, k, total);
            r.phase = format!("{name} ({})", p.algorithm.name());
            shown.report(&r);
        }
        let clock = std::time::Instant::now();
        let doc = match crate::synth::problem::synthesize(p) {
            Ok(doc) => doc,
            Err(e) => {
                let seconds = clock.elapsed().as_secs_f64();
                let failure = format!("{name} ({}): {e}", p.algorithm.name());
                shown.note(&format!("{failure} (after {seconds:.2} s)"));
                out.push_str(&format!(
                    "| {name} | {} | {} | failed after {seconds:.3}: {} | — | no | {t_thesis} | {c_thesis} | — |\n",
                    p.algorithm.name(),
                    p.options.controller_order,
                    cell(&e.to_string()),
                ));
                failures.push(failure);
                continue;
            }
        };
        shown.note(&format!(
            "{name} ({}): csize {:.4}, {:.2} s",
            p.algorithm.name(),
            doc.metrics.csize,
            doc.metrics.seconds_total
        ));
        let m = &doc.metrics;
        let phases = match (m.seconds_param_reach, m.seconds_nlp) {
            (Some(pr), Some(nlp)) => format!(
                "ref {:.3}, LP {:.3}, param. set {pr:.3}, NLP {nlp:.3} ({} it.), reach {:.3}{}",
                m.seconds_reference,
                m.seconds_lp,
                m.controller_nlp.iter().map(|c| c.iterations).sum::<usize>(),
                m.seconds_reach,
                if m.trust_region.is_empty() {
                    String::new()
                } else {
                    format!(
                        ", TR it. {} ({} accepted)",
                        m.trust_region
                            .iter()
                            .map(|s| s.iterations.len())
                            .sum::<usize>(),
                        m.trust_region
                            .iter()
                            .flat_map(|s| &s.iterations)
                            .filter(|i| i.accepted)
                            .count()
                    )
                }
            ),
            _ => match m.closed_loop_evaluations {
                Some(evaluations) => format!(
                    "ref {:.3}, LP {:.3}, weight search {:.3} ({evaluations} closed loops on {} threads)",
                    m.seconds_reference,
                    m.seconds_lp,
                    m.seconds_reach,
                    m.threads.unwrap_or(1)
                ),
                None => format!(
                    "ref {:.3}, LP {:.3}, reach {:.3}",
                    m.seconds_reference, m.seconds_lp, m.seconds_reach
                ),
            },
        };
        out.push_str(&format!(
            "| {name} | {} | {} | {:.3} ({phases}) | {:.4} | {} | {t_thesis} | {c_thesis} | {:.0}× |\n",
            p.algorithm.name(),
            p.options.controller_order,
            m.seconds_total,
            m.csize,
            doc.checks.valid,
            t_thesis / m.seconds_total
        ));
    }
    if ran == 0 {
        return Err(BenchError::NoCase(only.unwrap_or_default().to_string()));
    }
    Ok(BenchTable {
        table: out.trim_end().to_string(),
        failures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::hooks::Silent;

    /// A case whose synthesis fails is a row of the table (and a failure), the table keeps its
    /// header, and the other rows are still run.
    #[test]
    fn a_failing_case_is_a_row_and_the_table_is_complete() {
        let mut starved: crate::synth::problem::SynthesisProblem =
            serde_json::from_str(include_str!("../../examples/problems/tanks2_roc.json")).unwrap();
        // One reachability step per substep cannot cover a substep of the tank problem.
        starved.options.max_reach_steps_per_substep = Some(1);
        let cases = [
            BenchCase {
                name: "starved tanks",
                problem: starved.clone(),
                thesis_seconds: 1.0,
                thesis_csize: 0.5,
            },
            BenchCase {
                name: "starved again",
                problem: starved,
                thesis_seconds: f64::NAN,
                thesis_csize: f64::NAN,
            },
        ];
        let run = run_cases(&cases, None, &Silent).unwrap();
        let lines: Vec<&str> = run.table.lines().collect();
        assert_eq!(lines.len(), 4, "{}", run.table);
        assert!(lines[0].starts_with("| case | algorithm |"));
        for (line, name) in lines[2..].iter().zip(["starved tanks", "starved again"]) {
            assert!(line.starts_with(&format!("| {name} | roc | ")), "{line}");
            assert!(line.contains("failed after"), "{line}");
            assert!(line.contains("| — | no |"), "{line}");
            assert_eq!(line.matches(" | ").count(), 8, "nine cells: {line}");
        }
        assert_eq!(run.failures.len(), 2);
        assert!(run.failures[0].starts_with("starved tanks (roc): "));
        // `only` selects by name or algorithm; nothing selected is an error.
        let one = run_cases(&cases, Some("again"), &Silent).unwrap();
        assert_eq!(one.table.lines().count(), 3);
        assert_eq!(
            run_cases(&cases, Some("gsc"), &Silent),
            Err(BenchError::NoCase("gsc".into()))
        );
    }

    #[test]
    fn cells_stay_on_one_line() {
        assert_eq!(cell("a | b\nc"), "a \\| b c");
    }
}
