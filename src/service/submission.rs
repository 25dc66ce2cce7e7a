//! `POST /v1/jobs` bodies: a problem (api/problem.md or api/reach.md) plus the job's `name`,
//! `tags`, `priority` and `kind`, checked completely before anything is stored. Everything that
//! can fail from the problem alone fails here, with the JSON path of the member to change: the
//! same preparation the worker runs ([`crate::synth::problem::prepare`],
//! [`crate::reach::validate`]) plus the size of a reachability result.

use serde_json::{Map, Value};

use super::store::JobKind;
use crate::input::{InputError, from_value, parse_object};
use crate::reach::{ReachError, ReachProblem, validate as validate_reach};
use crate::synth::problem::{SynthError, SynthesisProblem, dry_run, prepare};

/// Most steps of a reachability job (`reachsynth reach` allows 10⁶; results are also bounded
/// in bytes, [`super::jobs::MAX_REACH_RESULT_BYTES`]).
pub const MAX_REACH_JOB_STEPS: usize = 100_000;

/// Longest job name in bytes.
pub const MAX_NAME_BYTES: usize = 200;
/// Most tags of a job, and longest tag in bytes.
pub const MAX_TAGS: usize = 32;
pub const MAX_TAG_BYTES: usize = 64;
/// Job priorities: higher runs first.
pub const PRIORITIES: std::ops::RangeInclusive<i64> = -1000..=1000;

/// A checked submission, ready to store.
#[derive(Debug, Clone, PartialEq)]
pub struct JobSubmission {
    pub kind: JobKind,
    pub name: Option<String>,
    pub tags: Vec<String>,
    pub priority: i64,
    /// The problem as submitted (the body without the job's keys), as stored and answered.
    pub problem_json: String,
}

/// Removes and checks the optional `tags` and `priority` keys of a job or library body.
fn take_tags_and_priority(m: &mut Map<String, Value>) -> Result<(Vec<String>, i64), InputError> {
    let tags = match m.remove("tags") {
        None | Some(Value::Null) => Vec::new(),
        Some(v) => serde_json::from_value::<Vec<String>>(v)
            .ok()
            .filter(|t| {
                t.len() <= MAX_TAGS && t.iter().all(|s| !s.is_empty() && s.len() <= MAX_TAG_BYTES)
            })
            .ok_or_else(|| {
                InputError::new(
                    "tags",
                    format!(
                        "must be an array of at most {MAX_TAGS} non-empty strings of at most \
                         {MAX_TAG_BYTES} bytes"
                    ),
                )
            })?,
    };
    let priority = match m.remove("priority") {
        None | Some(Value::Null) => 0,
        Some(v) => v
            .as_i64()
            .filter(|p| PRIORITIES.contains(p))
            .ok_or_else(|| InputError::new("priority", "must be an integer in -1000..=1000"))?,
    };
    Ok((tags, priority))
}

/// Parses and checks a job body; the error's `field` is a JSON path (`body` for the text).
pub fn parse_submission(body: &[u8]) -> Result<JobSubmission, InputError> {
    let mut m = parse_object(body)?;
    let name = match m.remove("name") {
        None | Some(Value::Null) => None,
        Some(Value::String(n)) if n.len() <= MAX_NAME_BYTES => Some(n),
        Some(_) => {
            return Err(InputError::new(
                "name",
                format!("must be a string of at most {MAX_NAME_BYTES} bytes"),
            ));
        }
    };
    let (tags, priority) = take_tags_and_priority(&mut m)?;
    let kind = match m.remove("kind") {
        None | Some(Value::Null) => JobKind::Synthesis,
        Some(Value::String(k)) if k == "synthesis" => JobKind::Synthesis,
        Some(Value::String(k)) if k == "reach" => JobKind::Reach,
        Some(_) => {
            return Err(InputError::new(
                "kind",
                "must be \"synthesis\" (the default) or \"reach\"",
            ));
        }
    };
    let problem_json = match kind {
        JobKind::Synthesis => check_synthesis(m)?,
        JobKind::Reach => check_reach(m)?,
    };
    Ok(JobSubmission {
        kind,
        name,
        tags,
        priority,
        problem_json,
    })
}

fn check_synthesis(m: Map<String, Value>) -> Result<String, InputError> {
    let text = Value::Object(m.clone()).to_string();
    let problem: SynthesisProblem = from_value(Value::Object(m), "")?;
    prepare(&problem)
        .and_then(|prepared| dry_run(&prepared))
        .map_err(|e| match e {
            SynthError::Field { field, message } => InputError::new(field, message),
            // `prepare` and `dry_run` name a field for everything they reject; a fallback.
            other => InputError::new("body", other.to_string()),
        })?;
    Ok(text)
}

fn check_reach(m: Map<String, Value>) -> Result<String, InputError> {
    let text = Value::Object(m.clone()).to_string();
    let problem: ReachProblem = from_value(Value::Object(m), "")?;
    let plan = validate_reach(&problem).map_err(|e| match e {
        ReachError::Field { field, message } => InputError::new(field, message),
        ReachError::Model(e) => InputError::new("model", e.to_string()),
        other => InputError::new("body", other.to_string()),
    })?;
    if plan.steps > MAX_REACH_JOB_STEPS {
        return Err(InputError::new(
            "options.time_step",
            format!(
                "gives {} steps; reachability jobs take at most {MAX_REACH_JOB_STEPS} \
                 (a larger time_step or a shorter time_horizon)",
                plan.steps
            ),
        ));
    }
    let bytes = super::jobs::estimated_result_bytes(&problem, &plan);
    if bytes > super::jobs::MAX_REACH_RESULT_BYTES as f64 {
        return Err(InputError::new(
            "options.time_step",
            format!(
                "the result would take about {:.0} MiB, more than the {} MiB a job may store; \
                 use a larger options.time_step or a smaller options.zonotope_order",
                bytes / (1 << 20) as f64,
                super::jobs::MAX_REACH_RESULT_BYTES >> 20
            ),
        ));
    }
    Ok(text)
}

/// A checked library submission, ready to store: the specification, one member job each.
#[derive(Debug, Clone)]
pub struct LibrarySubmission {
    pub name: String,
    pub model: String,
    pub spec_json: String,
    pub members: Vec<super::store::NewMember>,
    pub tags: Vec<String>,
    pub priority: i64,
}

/// Parses and checks a `POST /v1/libraries` body: a library specification (api/library.md)
/// plus optional `tags` and `priority` for its member jobs; every member problem is prepared
/// and dry-run like a job ([`crate::planner::library::check_library`]).
pub fn parse_library_submission(body: &[u8]) -> Result<LibrarySubmission, InputError> {
    let mut m = parse_object(body)?;
    let (tags, priority) = take_tags_and_priority(&mut m)?;
    let lib = crate::planner::library::check_library(Value::Object(m))?;
    let members = lib
        .members
        .iter()
        .map(|member| super::store::NewMember {
            job_id: super::jobs::new_id("j"),
            name: member.name.clone(),
            assignments_json: serde_json::to_string(&member.assignments).expect("serializes"),
            problem_json: serde_json::to_string(&member.problem).expect("serializes"),
        })
        .collect();
    Ok(LibrarySubmission {
        name: lib.spec.name.clone(),
        model: super::automaton::model_name(&lib.spec.template.model),
        spec_json: serde_json::to_string(&lib.spec).expect("specifications serialize"),
        members,
        tags,
        priority,
    })
}
