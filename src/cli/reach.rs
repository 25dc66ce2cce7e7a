//! `reachsynth reach`: the reachable sets of a problem (api/reach.md).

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
    let json = serde_json::to_string(&result).expect("results serialize");
    match out {
        Some(path) => {
            std::fs::write(&path, json).map_err(|e| CliError::file(path.as_path(), e))?;
            Ok(format!(
                "wrote {} ({} steps, {:.3} s)",
                path.display(),
                result.stats.steps,
                result.stats.seconds
            ))
        }
        None => Ok(json),
    }
}
