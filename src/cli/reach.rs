//! `reachsynth reach`: the reachable sets of a problem (api/reach.md).

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use super::{CliError, Context, JOB_COMMANDS, read_input};
use crate::reach::ReachProblem;

/// `reachsynth reach`: the result on stdout or in `out`.
pub(super) fn reach(
    ctx: &Context,
    problem: &PathBuf,
    out: Option<PathBuf>,
) -> Result<String, CliError> {
    let text = read_input(problem).map_err(|e| CliError::file(problem.as_path(), e))?;
    let p: ReachProblem = crate::input::problem_document(text.as_bytes(), "reach", &JOB_COMMANDS)
        .map_err(|e| CliError::file(problem.as_path(), e))?;
    let shown = ctx.progress("reach");
    let result = crate::reach::reach_monitored(&p, |s: crate::monitor::Step| {
        use crate::synth::hooks::Progress;
        shown.report(&crate::synth::hooks::ProgressReport::phase(
            "reach",
            s.index,
            s.total.unwrap_or(0),
        ));
        crate::monitor::Flow::Continue
    })
    .map_err(CliError::failed)?;
    shown.finish();
    match out {
        Some(path) => {
            let file =
                std::fs::File::create(&path).map_err(|e| CliError::file(path.as_path(), e))?;
            write_result(&result, file).map_err(|e| CliError::file(path.as_path(), e))?;
            Ok(format!(
                "wrote {} ({} steps, {:.3} s)",
                path.display(),
                result.stats.steps,
                result.stats.seconds
            ))
        }
        None => {
            match write_result(&result, std::io::stdout().lock()) {
                // A reader that closed the pipe early (`| head`) has all it wanted.
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                    Err(CliError::failed(format!("writing the output: {e}")))
                }
                _ => Ok(String::new()),
            }
        }
    }
}

/// Writes the result's JSON and a newline through a buffer, the sets formatted on every core
/// (`ReachResult::write_json`; no copy of the document is built in memory).
fn write_result(result: &crate::reach::ReachResult, to: impl Write) -> std::io::Result<()> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut w = BufWriter::with_capacity(1 << 20, to);
    result.write_json(&mut w, threads)?;
    w.write_all(b"\n")?;
    w.flush()
}
