//! `reachsynth synth` (a verified controller for a problem), `control` (its law evaluated from
//! stdin) and `verify` (its closed loop sampled against the verified sets).

use std::path::PathBuf;

use super::{CliError, Context, JOB_COMMANDS, read_input};

/// `reachsynth synth`: the controller document on stdout or in `out`; a controller that fails
/// its checks is written too, and the command fails.
pub(super) fn synth(
    ctx: &Context,
    problem: &PathBuf,
    out: Option<PathBuf>,
) -> Result<String, CliError> {
    let text = read_input(problem).map_err(|e| CliError::file(problem.as_path(), e))?;
    let p: crate::synth::problem::SynthesisProblem =
        crate::input::problem_document(text.as_bytes(), "synthesis", &JOB_COMMANDS)
            .map_err(|e| CliError::file(problem.as_path(), e))?;
    let shown = ctx.progress("synth");
    let cancel = crate::synth::hooks::Cancel::new();
    let hooks = crate::synth::hooks::Hooks {
        progress: &shown,
        cancel: &cancel,
    };
    let doc = crate::synth::problem::synthesize_with(&p, hooks).map_err(CliError::failed)?;
    shown.finish();
    let json = serde_json::to_string(&doc).expect("documents serialize");
    let summary = format!(
        "{} controller: valid {}, csize {:.4}, input margin {:.4}, {:.3} s",
        doc.controller.kind,
        doc.checks.valid,
        doc.metrics.csize,
        doc.checks.input.margin,
        doc.metrics.seconds_total
    );
    // The document is always written; a controller that fails a check exits non-zero.
    let written = match out {
        Some(path) => {
            std::fs::write(&path, json).map_err(|e| CliError::file(path.as_path(), e))?;
            format!("wrote {} ({summary})", path.display())
        }
        None => json,
    };
    if doc.checks.valid {
        Ok(written)
    } else {
        println!("{written}");
        Err(CliError::Unverified(format!(
            "the controller failed its checks: {}",
            serde_json::to_string(&doc.checks).expect("checks serialize")
        )))
    }
}

/// `reachsynth verify`: `samples` closed-loop runs of the document's law; fails on a violation.
pub(super) fn verify(controller: &PathBuf, samples: usize, seed: u64) -> Result<String, CliError> {
    if samples == 0 || samples > 1_000_000 {
        return Err(CliError::Usage("--samples must be in 1..=1000000".into()));
    }
    let doc = load_controller(controller)?;
    let report = crate::synth::problem::verify(&doc, samples, seed).map_err(CliError::failed)?;
    let json = serde_json::to_string_pretty(&report).expect("reports serialize");
    if report.violations.is_empty() {
        Ok(json)
    } else {
        println!("{json}");
        Err(CliError::Unverified(format!(
            "{} violation(s) found",
            report.violations.len()
        )))
    }
}

/// `reachsynth control`: one answer line per request line on stdin.
pub(super) fn control(controller: &PathBuf) -> Result<String, CliError> {
    let doc = load_controller(controller)?;
    control_loop(doc)
}

pub(super) fn load_controller(
    path: &PathBuf,
) -> Result<crate::synth::problem::ControllerDocument, CliError> {
    let text = read_input(path).map_err(|e| CliError::file(path.as_path(), e))?;
    let doc: crate::synth::problem::ControllerDocument =
        serde_json::from_str(&text).map_err(|e| CliError::file(path.as_path(), e))?;
    if doc.format != crate::synth::problem::CONTROLLER_FORMAT
        || doc.version != crate::synth::problem::CONTROLLER_FORMAT_VERSION
    {
        return Err(CliError::file(
            path,
            format!(
                "not a reachsynth controller document of version {}",
                crate::synth::problem::CONTROLLER_FORMAT_VERSION
            ),
        ));
    }
    Ok(doc)
}

/// One answer line of `reachsynth control`: the input with its certificate margins, or
/// `{"error": {"field", "message"}}` (api/controller.md).
pub(super) fn control_answer(
    law: &crate::synth::certified::CertifiedLaw,
    v: &serde_json::Value,
) -> serde_json::Value {
    use crate::synth::certified::ControlRequest;
    match ControlRequest::from_json(v).and_then(|r| law.answer(&r)) {
        Ok(a) => serde_json::to_value(a).expect("answers serialize"),
        Err(e) => serde_json::json!({ "error": e }),
    }
}

/// Streams answers: one line per request line, flushed, so a simulator can drive the law.
pub(super) fn control_loop(
    doc: crate::synth::problem::ControllerDocument,
) -> Result<String, CliError> {
    use std::io::{BufRead, Write};
    let law = crate::synth::certified::CertifiedLaw::new(std::sync::Arc::new(doc))
        .map_err(CliError::failed)?;
    let doc = &law;
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| CliError::Failed(format!("stdin: {e}")))?;
        if line.trim().is_empty() {
            continue;
        }
        if line.len() > 10_000_000 {
            writeln!(
                stdout,
                "{}",
                serde_json::json!({"error": {"field": "body", "message": "request longer than 10 MB"}})
            )
            .map_err(CliError::failed)?;
            continue;
        }
        let answer = match serde_json::from_str::<serde_json::Value>(&line) {
            Ok(serde_json::Value::Array(items)) => {
                serde_json::Value::Array(items.iter().map(|v| control_answer(doc, v)).collect())
            }
            Ok(v) => control_answer(doc, &v),
            Err(e) => {
                serde_json::json!({ "error": {"field": "body", "message": format!("invalid JSON: {e}")} })
            }
        };
        writeln!(stdout, "{answer}").map_err(CliError::failed)?;
        stdout.flush().map_err(CliError::failed)?;
    }
    Ok(String::new())
}
