//! `reachsynth set` (a set file checked and summarized), `model` (a built-in model printed)
//! and `simulate` (a trajectory of a model).

use std::path::PathBuf;

use super::args::{OutputFormat, SimulateArgs};
use super::{CliError, read_input};
use crate::dynamics::{BUILTINS, ExprModel, ModelRef, Signal, SimulationRequest, builtin_spec};
use crate::sets::Set;

/// `reachsynth set FILE`: the set's type, dimension and box hull as JSON.
pub(super) fn set(file: &PathBuf) -> Result<String, CliError> {
    let text = read_input(file).map_err(|e| CliError::file(file.as_path(), e))?;
    let set = Set::from_json(&text).map_err(|e| CliError::file(file.as_path(), e))?;
    let hull = set.interval_hull().map_err(CliError::failed)?;
    let info = serde_json::json!({
        "type": set.type_name(),
        "dim": set.dim(),
        "interval_hull": Set::Interval(hull),
    });
    Ok(serde_json::to_string_pretty(&info).expect("json value serializes"))
}

/// `reachsynth model`: the built-in names, or one built-in's spec (or its tape statistics).
pub(super) fn model(
    list: bool,
    name: Option<String>,
    n: Option<usize>,
    stats: bool,
) -> Result<String, CliError> {
    if list {
        return Ok(BUILTINS.join("\n"));
    }
    let Some(name) = name else {
        return Err(CliError::Usage("give a model name or --list".into()));
    };
    let spec = builtin_spec(&name, n).map_err(CliError::failed)?;
    // Compile once so a printed model is known to be valid.
    let model = ExprModel::from_spec(spec.clone()).map_err(CliError::failed)?;
    Ok(if stats {
        serde_json::to_string_pretty(&model.tape_stats()).expect("stats serialize")
    } else {
        serde_json::to_string_pretty(&spec).expect("specs serialize")
    })
}

/// `reachsynth simulate`: the trajectory as CSV or JSON.
pub(super) fn simulate(a: SimulateArgs) -> Result<String, CliError> {
    let SimulateArgs {
        model,
        request,
        x0,
        input,
        disturbance,
        t0,
        t_final,
        dt,
        format,
    } = a;
    let req = match (request, model) {
        (Some(path), _) => {
            let text = read_input(&path).map_err(|e| CliError::file(path.as_path(), e))?;
            serde_json::from_str::<SimulationRequest>(&text)
                .map_err(|e| CliError::file(path.as_path(), e))?
        }
        (None, Some(m)) => {
            let model = if std::path::Path::new(&m).is_file() {
                let text = std::fs::read_to_string(&m)
                    .map_err(|e| CliError::Failed(format!("{m}: {e}")))?;
                ModelRef::Spec(
                    serde_json::from_str(&text)
                        .map_err(|e| CliError::Failed(format!("{m}: {e}")))?,
                )
            } else {
                ModelRef::Name(m)
            };
            SimulationRequest {
                model,
                x0,
                t0,
                t_final: t_final.ok_or_else(|| CliError::Usage("--t-final is required".into()))?,
                input: (!input.is_empty()).then_some(Signal::Constant(input)),
                disturbance: (!disturbance.is_empty()).then_some(Signal::Constant(disturbance)),
                dt,
                integrator: Default::default(),
            }
        }
        (None, None) => return Err(CliError::Usage("give a model or --request".into())),
    };
    let result = req.run().map_err(CliError::failed)?;
    Ok(match format {
        OutputFormat::Csv => result.to_csv().trim_end().to_string(),
        OutputFormat::Json => serde_json::to_string(&result).expect("results serialize"),
    })
}
