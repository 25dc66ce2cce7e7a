//! `reachsynth bench automaton`: building a kinematic-car library, and the graph update and
//! `contains_state` query of the automaton at 100, 1,000 and 10,000 primitives (moved copies
//! of the synthesized ones) while every core also runs syntheses (busy workers).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use nalgebra::DVector;

use super::automaton::Automaton;
use super::library::{build_library, check_library};
use crate::rng::SplitMix64;
use crate::sets::Set;
use crate::synth::hooks::{Progress, ProgressReport};

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// `set` shifted by `dv` in the speed coordinate 0.
fn shifted(set: &Set, dv: f64) -> Set {
    let mut d = DVector::zeros(set.dim());
    d[0] = dv;
    set.translate(&d).expect("finite shift")
}

/// Runs the benchmark and returns the table; `progress` hears of each built member and each
/// automaton size.
pub fn run(progress: &dyn Progress) -> Result<String, String> {
    let spec: serde_json::Value =
        serde_json::from_str(include_str!("../../examples/libraries/kinematic_car.json"))
            .map_err(|e| e.to_string())?;
    let lib = check_library(spec).map_err(|e| e.to_string())?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let start = Instant::now();
    let doc = build_library(
        &lib,
        threads,
        &members_reporter(progress, lib.members.len()),
    )
    .map_err(|e| e.to_string())?;
    let wall = start.elapsed().as_secs_f64();
    let valid: Vec<(Set, Set)> = doc
        .primitives
        .iter()
        .filter(|p| p.valid)
        .map(|p| {
            (
                p.document.problem.initial_set.clone(),
                p.document.final_set.clone(),
            )
        })
        .collect();
    let mut out = format!(
        "kinematic-car library (examples/libraries/kinematic_car.json): {} members, {} primitives \
         ({} valid, mirrors included), {} edges; {threads} threads\n\n\
         | build | wall s | per primitive s | synthesis s | occupancy s | graph s |\n\
         |---|---|---|---|---|---|\n\
         | library build | {wall:.2} | {:.3} | {:.2} | {:.3} | {:.3} |\n\n",
        doc.members.len(),
        doc.primitives.len(),
        valid.len(),
        doc.graph.edges.len(),
        wall / doc.primitives.len().max(1) as f64,
        doc.metrics.seconds_synthesis,
        doc.metrics.seconds_occupancy,
        doc.metrics.seconds_graph,
    );
    // Busy workers: every core runs car syntheses while the automaton is measured.
    let stop = AtomicBool::new(false);
    let member = lib.members[0].problem.clone();
    let table = std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                while !stop.load(Ordering::Relaxed) {
                    let _ = crate::synth::problem::synthesize(&member);
                }
            });
        }
        let result = scale_table(
            &lib.spec.template.invariance.clone().unwrap_or_default(),
            &valid,
            progress,
        );
        stop.store(true, Ordering::Relaxed);
        result
    })?;
    out.push_str(&format!(
        "Moved copies (copy k shifted by 0.25·k m/s in speed), {threads} synthesis threads busy \
         during the measurement\n\n{table}"
    ));
    Ok(out.trim_end().to_string())
}

/// A [`build_library`] callback reporting `members` k of `total` as each member finishes.
pub(crate) fn members_reporter(
    progress: &dyn Progress,
    total: usize,
) -> impl Fn(&super::library::Member, &Result<crate::synth::problem::ControllerDocument, String>)
+ Sync
+ '_ {
    let done = std::sync::atomic::AtomicUsize::new(0);
    move |member, _| {
        let k = done.fetch_add(1, Ordering::Relaxed) + 1;
        progress.report(&ProgressReport::phase(
            &format!("library build: {}", member.name),
            k,
            total,
        ));
    }
}

fn scale_table(
    inv: &crate::dynamics::Invariance,
    base: &[(Set, Set)],
    progress: &dyn Progress,
) -> Result<String, String> {
    let mut table = String::from(
        "| primitives | edges | insert mean ms | insert p99 ms (last 100) | contains p50 ms | contains p99 ms | hits per query |\n\
         |---|---|---|---|---|---|---|\n",
    );
    let sizes = [100usize, 1_000, 10_000];
    for (step, n) in sizes.into_iter().enumerate() {
        progress.report(&ProgressReport::phase(
            &format!("automaton of {n} primitives"),
            step,
            sizes.len(),
        ));
        let mut a = Automaton::new(inv.clone(), 4);
        let mut times = Vec::with_capacity(n);
        let mut edges = 0;
        let mut centres = Vec::with_capacity(n);
        for k in 0..n {
            let (x0, xf) = &base[k % base.len()];
            let dv = 0.25 * (k / base.len()) as f64;
            let (x0, xf) = (shifted(x0, dv), shifted(xf, dv));
            centres.push(x0.interval_hull().map_err(|e| e.to_string())?);
            let t = Instant::now();
            edges += a
                .insert(&format!("c{k}"), &x0, &xf)
                .map_err(|e| e.to_string())?
                .len();
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let mean = times.iter().sum::<f64>() / n as f64;
        let mut last: Vec<f64> = times[n.saturating_sub(100)..].to_vec();
        last.sort_by(f64::total_cmp);
        let mut rng = SplitMix64::new(17);
        let mut lat = Vec::with_capacity(2000);
        let mut hits = 0usize;
        for q in 0..2000 {
            let b = &centres[rng.next_u64() as usize % n];
            let x = DVector::from_fn(4, |i, _| {
                let (lo, hi) = (b.lower()[i], b.upper()[i]);
                // Half the queries inside a primitive's box, half around it.
                let pad = if q % 2 == 0 { 0.0 } else { 0.5 * (hi - lo) };
                rng.uniform_in(lo - pad, hi + pad)
            });
            let t = Instant::now();
            hits += a.containing(&x).map_err(|e| e.to_string())?.len();
            lat.push(t.elapsed().as_secs_f64() * 1e3);
        }
        lat.sort_by(f64::total_cmp);
        table.push_str(&format!(
            "| {n} | {edges} | {mean:.2} | {:.2} | {:.3} | {:.3} | {:.1} |\n",
            percentile(&last, 0.99),
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            hits as f64 / lat.len() as f64
        ));
    }
    Ok(table)
}
