//! `reachsynth plan` (a request or a CommonRoad scenario over a library document, searched and
//! checked offline) and `reachsynth plan-control` (a plan executed from stdin; api/planner.md).

use std::path::PathBuf;

use super::{CliError, Context, read_input};

pub(super) fn load_planning_library(
    path: &PathBuf,
) -> Result<crate::planner::plan::PlanningLibrary, CliError> {
    let text = read_input(path).map_err(|e| CliError::file(path.as_path(), e))?;
    let doc: crate::planner::library::LibraryDocument =
        serde_json::from_str(&text).map_err(|e| CliError::file(path.as_path(), e))?;
    crate::planner::plan::PlanningLibrary::from_document(&doc)
        .map_err(|e| CliError::file(path.as_path(), e))
}

/// What `reachsynth plan` plans: a request file or a CommonRoad scenario.
pub(super) enum PlanSource {
    Request(PathBuf),
    Scenario {
        path: PathBuf,
        planning_problem: Option<String>,
        velocity_state: Option<usize>,
        orientation_state: Option<usize>,
    },
}

/// `reachsynth plan`: the answer on stdout (or `--out`), a summary on stderr.
pub(super) fn plan_offline(
    ctx: &Context,
    source: &PlanSource,
    library: &PathBuf,
    out: Option<&PathBuf>,
) -> Result<String, CliError> {
    use crate::planner::commonroad::{ScenarioPlanRequest, ScenarioSource, request_from_scenario};
    use crate::planner::plan::{PlanStatus, parse_request, solve_reporting};
    let lib = load_planning_library(library)?;
    let (req, request) = match source {
        PlanSource::Request(request) => {
            let text = read_input(request).map_err(|e| CliError::file(request.as_path(), e))?;
            let value = crate::input::parse_object(text.as_bytes())
                .map_err(|e| CliError::file(request.as_path(), e))?;
            let req = parse_request(serde_json::Value::Object(value))
                .map_err(|e| CliError::file(request.as_path(), e))?;
            (req, request)
        }
        PlanSource::Scenario {
            path,
            planning_problem,
            velocity_state,
            orientation_state,
        } => {
            let xml = read_input(path).map_err(|e| CliError::file(path.as_path(), e))?;
            let s = ScenarioPlanRequest {
                library: None,
                scenario: ScenarioSource {
                    xml,
                    planning_problem: planning_problem.clone(),
                    velocity_state: *velocity_state,
                    orientation_state: *orientation_state,
                },
                limits: Default::default(),
                search: Default::default(),
            };
            let req = request_from_scenario(&s, &lib)
                .map_err(|e| CliError::Failed(format!("{}: {}", path.display(), e.message)))?;
            (req, path)
        }
    };
    let shown = ctx.progress("plan");
    {
        use crate::synth::hooks::Progress;
        shown.report(&crate::synth::hooks::ProgressReport::phase("search", 0, 1));
    }
    let answer =
        solve_reporting(&lib, &req, &shown).map_err(|e| CliError::file(request.as_path(), e))?;
    shown.finish();
    let json = serde_json::to_string(&answer).expect("answers serialize");
    let s = &answer.stats;
    let summary = match answer.status {
        PlanStatus::Found => format!(
            "verified plan of {} steps, {:.3} s long ({:?}); {} nodes expanded, {} generated, {:.1} ms",
            answer.steps.len(),
            answer.duration.unwrap_or(0.0),
            answer.stop,
            s.expanded,
            s.generated,
            s.seconds * 1e3
        ),
        PlanStatus::NoPlan => format!(
            "no plan: {:?}; {} nodes expanded, {} generated, {:.1} ms",
            answer.reason,
            s.expanded,
            s.generated,
            s.seconds * 1e3
        ),
    };
    eprintln!("{summary}");
    let written = match out {
        Some(path) => {
            std::fs::write(path, &json).map_err(|e| CliError::file(path.as_path(), e))?;
            format!("wrote {}", path.display())
        }
        None => json,
    };
    match answer.status {
        PlanStatus::Found => Ok(written),
        PlanStatus::NoPlan => {
            println!("{written}");
            Err(CliError::Unverified(summary))
        }
    }
}

/// `reachsynth plan-control`: world-frame control requests on stdin, one answer per line.
pub(super) fn plan_control(plan: &PathBuf, library: &PathBuf) -> Result<String, CliError> {
    use crate::planner::plan::execute::PlanExecutor;
    use std::io::{BufRead, Write};
    let lib = load_planning_library(library)?;
    let text = read_input(plan).map_err(|e| CliError::file(plan.as_path(), e))?;
    let answer: crate::planner::plan::PlanAnswer =
        serde_json::from_str(&text).map_err(|e| CliError::file(plan.as_path(), e))?;
    let exec =
        PlanExecutor::from_answer(&lib, &answer).map_err(|e| CliError::file(plan.as_path(), e))?;
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| CliError::Failed(format!("stdin: {e}")))?;
        if line.trim().is_empty() {
            continue;
        }
        let answer = match serde_json::from_str::<serde_json::Value>(&line) {
            Ok(v) => match crate::synth::certified::ControlRequest::from_json(&v)
                .and_then(|r| exec.control(&r))
            {
                Ok(a) => serde_json::to_value(a).expect("answers serialize"),
                Err(e) => serde_json::json!({ "error": e }),
            },
            Err(e) => {
                serde_json::json!({ "error": {"field": "body", "message": format!("invalid JSON: {e}")} })
            }
        };
        writeln!(stdout, "{answer}").map_err(CliError::failed)?;
        stdout.flush().map_err(CliError::failed)?;
    }
    Ok(String::new())
}
