//! `reachsynth library build`: a library specification synthesized member by member on all
//! cores into one library document (api/library.md).

use std::path::PathBuf;

use super::{CliError, Context, read_input};

/// `reachsynth library build`: members in parallel, one line per finished member on stderr.
pub(super) fn build(
    ctx: &Context,
    spec: &PathBuf,
    out: &PathBuf,
    threads: Option<usize>,
) -> Result<String, CliError> {
    use crate::planner::library::{build_library, check_library};
    let text = read_input(spec).map_err(|e| CliError::file(spec.as_path(), e))?;
    let value = crate::input::parse_value(text.as_bytes())
        .map_err(|e| CliError::file(spec.as_path(), e))?;
    let lib = check_library(value).map_err(|e| CliError::file(spec.as_path(), e))?;
    let threads = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let total = lib.members.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let shown = ctx.progress("library build");
    shown.note(&format!(
        "{}: {total} members on {threads} threads",
        lib.spec.name
    ));
    let doc = build_library(&lib, threads, &|member, result| {
        use crate::synth::hooks::Progress;
        let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        let what = match result {
            Ok(d) if d.checks.valid => format!(
                "valid, csize {:.4}, {:.1} s",
                d.metrics.csize, d.metrics.seconds_total
            ),
            Ok(d) => format!("invalid: {}", d.checks.failures()),
            Err(e) => format!("failed: {e}"),
        };
        shown.note(&format!("[{k}/{total}] {}: {what}", member.name));
        shown.report(&crate::synth::hooks::ProgressReport::phase(
            "members", k, total,
        ));
    })
    .map_err(CliError::failed)?;
    shown.finish();
    let json = serde_json::to_string(&doc).expect("library documents serialize");
    std::fs::write(out, json).map_err(|e| CliError::file(out.as_path(), e))?;
    let valid = doc.primitives.iter().filter(|p| p.valid).count();
    Ok(format!(
        "wrote {} ({} members, {} primitives of which {valid} valid, {} edges; {:.1} s)",
        out.display(),
        doc.members.len(),
        doc.primitives.len(),
        doc.graph.edges.len(),
        doc.metrics.seconds_total
    ))
}
