//! `reachsynth bench synth`: the thesis' synthesis benchmarks (Tab. 5.1, 5.2, 6.1–6.4, the
//! problems of `examples/problems/`) run one after the other, each row beside the thesis' time
//! and csize.

use crate::synth::hooks::Progress;

/// The synthesis benchmark table: thesis Tab. 5.1, 5.2 and 6.1–6.4 (MATLAB on an i7-9700K;
/// ROC on 8 cores) beside reachsynth's wall time and csize (5.37). Tanks 16 and 32 have no
/// thesis numbers (the n-scaling series).
pub fn run(only: Option<&str>, progress: &dyn Progress) -> Result<String, String> {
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
    let mut out = String::from(
        "| case | algorithm | κ | seconds | csize | valid | thesis seconds | thesis csize | speed-up |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let shown = progress;
    let total = cases.len();
    for (k, (name, text, t_thesis, c_thesis)) in cases.into_iter().enumerate() {
        let p: crate::synth::problem::SynthesisProblem =
            serde_json::from_str(text).map_err(|e| format!("{name}: {e}"))?;
        if only.is_some_and(|o| !name.contains(o) && p.algorithm.name() != o) {
            continue;
        }
        {
            let mut r = crate::synth::hooks::ProgressReport::phase(name, k, total);
            r.phase = format!("{name} ({})", p.algorithm.name());
            shown.report(&r);
        }
        let doc = crate::synth::problem::synthesize(&p).map_err(|e| format!("{name}: {e}"))?;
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
    Ok(out.trim_end().to_string())
}
