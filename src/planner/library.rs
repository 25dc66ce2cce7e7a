//! Primitive libraries (api/library.md): a template problem plus variations that generate the
//! member problems, the vehicle that occupies the plane, and the library document that holds
//! the synthesized members, their mirror images, their occupancies and the connectivity graph.
//!
//! A member problem is the template with *assignments* applied: `initial_center` moves the
//! initial set so that its centre takes the given values in the given state coordinates (and,
//! with `move_target`, shifts the target and the final set by the same amount); `target` sets
//! target coordinates and shifts the final set by the same amount. Members are the explicit
//! `list` (or the template alone) times the Cartesian product of the `grid` axes.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::automaton::{Automaton, Edge};
use super::occupancy::{Occupancy, Vehicle, occupancies};
use super::polygon::ConvexPolygon;
use crate::input::{InputError, from_value};
use crate::sets::SetError;
use crate::synth::mirror::mirrored_document;
use crate::synth::problem::{ControllerDocument, SynthError, SynthesisProblem, dry_run, prepare};

/// Most members of one library.
pub const MAX_MEMBERS: usize = 10_000;
/// Longest library name in bytes.
pub const MAX_LIBRARY_NAME_BYTES: usize = 200;
pub const LIBRARY_FORMAT: &str = "reachsynth-library";
pub const LIBRARY_FORMAT_VERSION: u32 = 1;

/// What an assignment changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Coordinate {
    /// The centre of the initial set.
    InitialCenter,
    /// The target (and the final set with it).
    Target,
}

/// Coordinates `states` of `of` take `value` (one entry per state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Assignment {
    pub of: Coordinate,
    pub states: Vec<usize>,
    pub value: Vec<f64>,
    /// `initial_center` only: shift the target and the final set by the same amount.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub move_target: bool,
}

/// One axis of the grid: the coordinates `states` of `of` run through `values`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridAxis {
    pub of: Coordinate,
    pub states: Vec<usize>,
    pub values: Vec<Vec<f64>>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub move_target: bool,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variations {
    /// Explicit members: each a list of assignments.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub list: Vec<Vec<Assignment>>,
    /// Axes whose Cartesian product is applied to every listed member.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grid: Vec<GridAxis>,
}

/// A library specification (api/library.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LibrarySpec {
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub template: SynthesisProblem,
    #[serde(default)]
    pub variations: Variations,
    /// The vehicle whose occupancy is computed for every primitive.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<Vehicle>,
    /// Also store the mirror image (`template.invariance.mirror`) of every valid member.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub mirror: bool,
}

/// A member problem and the assignments that made it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    pub index: usize,
    pub name: String,
    pub assignments: Vec<Assignment>,
    pub problem: SynthesisProblem,
}

/// A specification checked completely: every member problem prepared and dry-run.
#[derive(Debug, Clone)]
pub struct CheckedLibrary {
    pub spec: LibrarySpec,
    pub members: Vec<Member>,
    pub body: Option<ConvexPolygon>,
}

fn synth_field(prefix: &str, e: SynthError) -> InputError {
    match e {
        SynthError::Field { field, message } => {
            InputError::new(format!("{prefix}{field}"), message)
        }
        other => InputError::new(prefix.trim_end_matches('.'), other.to_string()),
    }
}

fn check_assignment(
    field: &str,
    of: Coordinate,
    states: &[usize],
    value_len: usize,
    move_target: bool,
    n: usize,
) -> Result<(), InputError> {
    if states.is_empty() {
        return Err(InputError::new(
            format!("{field}.states"),
            "needs at least one state index",
        ));
    }
    let mut seen = vec![false; n];
    for (i, &k) in states.iter().enumerate() {
        if k >= n || std::mem::replace(&mut seen[k], true) {
            return Err(InputError::new(
                format!("{field}.states[{i}]"),
                format!("state indices must be distinct and in 0..{n}"),
            ));
        }
    }
    if value_len != states.len() {
        return Err(InputError::new(
            field,
            format!("{value_len} values for {} states", states.len()),
        ));
    }
    if move_target && of != Coordinate::InitialCenter {
        return Err(InputError::new(
            format!("{field}.move_target"),
            "applies to initial_center assignments only",
        ));
    }
    Ok(())
}

/// Applies one assignment to a problem.
fn apply(p: &mut SynthesisProblem, a: &Assignment) -> Result<(), SetError> {
    let n = p.target.len();
    let center = p.initial_set.interval_hull()?.center();
    let mut delta = DVector::zeros(n);
    for (&k, &v) in a.states.iter().zip(&a.value) {
        delta[k] = match a.of {
            Coordinate::InitialCenter => v - center[k],
            Coordinate::Target => v - p.target[k],
        };
    }
    if a.of == Coordinate::InitialCenter {
        p.initial_set = p.initial_set.translate(&delta)?;
    }
    if a.of == Coordinate::Target || a.move_target {
        for k in 0..n {
            p.target[k] += delta[k];
        }
        if let Some(f) = &p.final_set {
            p.final_set = Some(f.translate(&delta)?);
        }
    }
    Ok(())
}

fn describe(a: &[Assignment]) -> String {
    a.iter()
        .map(|a| {
            let of = match a.of {
                Coordinate::InitialCenter => "x0",
                Coordinate::Target => "xf",
            };
            let parts: Vec<String> = a
                .states
                .iter()
                .zip(&a.value)
                .map(|(k, v)| format!("{of}[{k}]={v}"))
                .collect();
            parts.join(",")
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Parses and checks a library specification: every field, every member problem (the same
/// preparation and dry run as a job), at most [`MAX_MEMBERS`] members. Errors name the JSON
/// path (`template.time_horizon`, `variations.grid[1].values[2]`, `vehicle.body`); an error in a
/// generated member names `variations` and the member.
pub fn check_library(value: Value) -> Result<CheckedLibrary, InputError> {
    let spec: LibrarySpec = from_value(value, "")?;
    if spec.name.is_empty() || spec.name.len() > MAX_LIBRARY_NAME_BYTES {
        return Err(InputError::new(
            "name",
            format!("must be a non-empty string of at most {MAX_LIBRARY_NAME_BYTES} bytes"),
        ));
    }
    let prepared = prepare(&spec.template).map_err(|e| synth_field("template.", e))?;
    dry_run(&prepared).map_err(|e| synth_field("template.", e))?;
    let n = spec.template.target.len();
    let body = match &spec.vehicle {
        Some(v) => v.validate(n).map_err(|e| match e {
            super::occupancy::VehicleError::Field { field, message } => {
                InputError::new(format!("vehicle.{field}"), message)
            }
        })?,
        None => None,
    };
    if spec.mirror
        && spec
            .template
            .invariance
            .as_ref()
            .is_none_or(|i| i.mirror.is_none())
    {
        return Err(InputError::new(
            "mirror",
            "needs template.invariance.mirror (the reflection to apply)",
        ));
    }
    let v = &spec.variations;
    for (i, m) in v.list.iter().enumerate() {
        for (j, a) in m.iter().enumerate() {
            check_assignment(
                &format!("variations.list[{i}][{j}]"),
                a.of,
                &a.states,
                a.value.len(),
                a.move_target,
                n,
            )?;
            if let Some(q) = a.value.iter().position(|x| !x.is_finite()) {
                return Err(InputError::new(
                    format!("variations.list[{i}][{j}].value[{q}]"),
                    "must be finite",
                ));
            }
        }
    }
    let mut count: usize = v.list.len().max(1);
    for (i, axis) in v.grid.iter().enumerate() {
        let field = format!("variations.grid[{i}]");
        if axis.values.is_empty() {
            return Err(InputError::new(
                format!("{field}.values"),
                "needs at least one value",
            ));
        }
        for (q, value) in axis.values.iter().enumerate() {
            check_assignment(
                &format!("{field}.values[{q}]"),
                axis.of,
                &axis.states,
                value.len(),
                axis.move_target,
                n,
            )?;
            if value.iter().any(|x| !x.is_finite()) {
                return Err(InputError::new(
                    format!("{field}.values[{q}]"),
                    "must be finite",
                ));
            }
        }
        count = count.saturating_mul(axis.values.len());
    }
    if count > MAX_MEMBERS {
        return Err(InputError::new(
            "variations",
            format!("{count} members, more than {MAX_MEMBERS}"),
        ));
    }
    let base: Vec<Vec<Assignment>> = if v.list.is_empty() {
        vec![Vec::new()]
    } else {
        v.list.clone()
    };
    let mut members = Vec::with_capacity(count);
    for listed in &base {
        let mut combos: Vec<Vec<Assignment>> = vec![listed.clone()];
        for axis in &v.grid {
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    axis.values.iter().map(move |value| {
                        let mut c = c.clone();
                        c.push(Assignment {
                            of: axis.of,
                            states: axis.states.clone(),
                            value: value.clone(),
                            move_target: axis.move_target,
                        });
                        c
                    })
                })
                .collect();
        }
        for assignments in combos {
            let index = members.len();
            let label = describe(&assignments);
            let mut problem = spec.template.clone();
            for a in &assignments {
                apply(&mut problem, a).map_err(|e| {
                    InputError::new("variations", format!("member {index} ({label}): {e}"))
                })?;
            }
            let prepared = prepare(&problem).map_err(|e| {
                InputError::new("variations", format!("member {index} ({label}): {e}"))
            })?;
            dry_run(&prepared).map_err(|e| {
                InputError::new("variations", format!("member {index} ({label}): {e}"))
            })?;
            members.push(Member {
                index,
                name: if label.is_empty() {
                    format!("{}/{index}", spec.name)
                } else {
                    format!("{}/{index} {label}", spec.name)
                },
                assignments,
                problem,
            });
        }
    }
    Ok(CheckedLibrary {
        spec,
        members,
        body,
    })
}

/// How a member ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MemberStatus {
    /// Synthesized and every check holds.
    Valid,
    /// Synthesized, but a check fails: kept in the document, never in the graph.
    Invalid,
    /// Synthesis failed.
    Failed,
}

/// A member's outcome in the library document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemberRecord {
    pub index: usize,
    pub name: String,
    pub assignments: Vec<Assignment>,
    pub status: MemberStatus,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Ids (in this document) of the primitive and of its mirror image.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub primitives: Vec<String>,
}

/// A primitive in the library document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LibraryPrimitive {
    pub id: String,
    pub member: usize,
    pub valid: bool,
    pub document: ControllerDocument,
    /// One polygon per time-interval set (empty without a vehicle).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub occupancy: Vec<Occupancy>,
}

/// The connectivity graph over the valid primitives.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Graph {
    pub nodes: Vec<String>,
    pub edges: Vec<Edge>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LibraryMetrics {
    pub seconds_total: f64,
    pub seconds_synthesis: f64,
    pub seconds_graph: f64,
    pub seconds_occupancy: f64,
    pub threads: usize,
}

/// A self-contained library: specification, members, primitives, occupancies, graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LibraryDocument {
    pub format: String,
    pub version: u32,
    pub reachsynth_version: String,
    pub spec: LibrarySpec,
    pub members: Vec<MemberRecord>,
    pub primitives: Vec<LibraryPrimitive>,
    pub graph: Graph,
    pub metrics: LibraryMetrics,
}

/// The occupancy of every time-interval set of a document (empty without a vehicle).
pub fn document_occupancy(
    doc: &ControllerDocument,
    vehicle: Option<&Vehicle>,
    body: Option<&ConvexPolygon>,
) -> Result<Vec<Occupancy>, SetError> {
    match vehicle {
        Some(v) => occupancies(
            doc.time_interval_sets
                .iter()
                .map(|s| (s.t.as_slice(), &s.set)),
            v,
            body,
        ),
        None => Ok(Vec::new()),
    }
}

/// Synthesizes every member on `threads` threads (members in parallel; `on_done` is called
/// after each), then derives mirrors, occupancies and the graph.
pub fn build_library(
    lib: &CheckedLibrary,
    threads: usize,
    on_done: &(dyn Fn(&Member, &Result<ControllerDocument, String>) + Sync),
) -> Result<LibraryDocument, SetError> {
    let start = std::time::Instant::now();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<ControllerDocument, String>>>> =
        Mutex::new(vec![None; lib.members.len()]);
    let threads = threads.clamp(1, lib.members.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(member) = lib.members.get(i) else {
                        break;
                    };
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        crate::synth::problem::synthesize(&member.problem)
                            .map_err(|e| e.to_string())
                    }))
                    .unwrap_or_else(|_| Err("synthesis panicked".into()));
                    on_done(member, &r);
                    results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
                }
            });
        }
    });
    let seconds_synthesis = start.elapsed().as_secs_f64();
    let results: Vec<Result<ControllerDocument, String>> = results
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("not run".into())))
        .collect();
    let mut doc = assemble(lib, results)?;
    doc.metrics.seconds_synthesis = seconds_synthesis;
    doc.metrics.threads = threads;
    doc.metrics.seconds_total = start.elapsed().as_secs_f64();
    Ok(doc)
}

/// The library document from the members' synthesis results (mirrors, occupancy, graph).
pub fn assemble(
    lib: &CheckedLibrary,
    results: Vec<Result<ControllerDocument, String>>,
) -> Result<LibraryDocument, SetError> {
    let mut members = Vec::new();
    let mut primitives = Vec::new();
    for (member, result) in lib.members.iter().zip(results) {
        let mut record = MemberRecord {
            index: member.index,
            name: member.name.clone(),
            assignments: member.assignments.clone(),
            status: MemberStatus::Failed,
            error: None,
            primitives: Vec::new(),
        };
        match result {
            Err(e) => record.error = Some(e),
            Ok(doc) => {
                let valid = doc.checks.valid;
                record.status = if valid {
                    MemberStatus::Valid
                } else {
                    record.error = Some(doc.checks.failures());
                    MemberStatus::Invalid
                };
                let id = format!("m{}", member.index);
                let mut docs = vec![(id.clone(), doc)];
                if valid && lib.spec.mirror {
                    let m = mirrored_document(&docs[0].1, Some(id.clone()))
                        .map_err(|e| SetError::Invalid(format!("mirror of {id}: {e}")))?;
                    docs.push((format!("{id}-mirror"), m));
                }
                for (pid, d) in docs {
                    record.primitives.push(pid.clone());
                    primitives.push(LibraryPrimitive {
                        id: pid,
                        member: member.index,
                        valid,
                        document: d,
                        occupancy: Vec::new(),
                    });
                }
            }
        }
        members.push(record);
    }
    // Occupancies in parallel (each primitive's is independent of the others).
    let t = std::time::Instant::now();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let chunk = primitives.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = primitives
            .chunks_mut(chunk)
            .map(|part| {
                scope.spawn(move || {
                    for p in part {
                        p.occupancy = document_occupancy(
                            &p.document,
                            lib.spec.vehicle.as_ref(),
                            lib.body.as_ref(),
                        )?;
                    }
                    Ok::<(), SetError>(())
                })
            })
            .collect();
        handles.into_iter().try_for_each(|h| {
            h.join()
                .unwrap_or_else(|_| Err(SetError::Invalid("occupancy panicked".into())))
        })
    })?;
    let seconds_occupancy = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let graph = graph_of(lib, &primitives)?;
    Ok(LibraryDocument {
        format: LIBRARY_FORMAT.into(),
        version: LIBRARY_FORMAT_VERSION,
        reachsynth_version: env!("CARGO_PKG_VERSION").into(),
        spec: lib.spec.clone(),
        members,
        primitives,
        graph,
        metrics: LibraryMetrics {
            seconds_graph: t.elapsed().as_secs_f64(),
            seconds_occupancy,
            ..LibraryMetrics::default()
        },
    })
}

/// The graph over the valid primitives, built incrementally.
fn graph_of(lib: &CheckedLibrary, primitives: &[LibraryPrimitive]) -> Result<Graph, SetError> {
    let inv = lib.spec.template.invariance.clone().unwrap_or_default();
    let mut automaton = Automaton::new(inv, lib.spec.template.target.len());
    let mut graph = Graph::default();
    for p in primitives.iter().filter(|p| p.valid) {
        graph.edges.extend(automaton.insert(
            &p.id,
            &p.document.problem.initial_set,
            &p.document.final_set,
        )?);
        graph.nodes.push(p.id.clone());
    }
    graph
        .edges
        .sort_by(|a, b| (&a.from, &a.to).cmp(&(&b.from, &b.to)));
    Ok(graph)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn spec() -> Value {
        json!({
            "name": "car",
            "template": {
                "model": "kinematic_car",
                "initial_set": {"type": "interval", "lower": [9.8, -0.02, -0.2, -0.2],
                                                    "upper": [10.2, 0.02, 0.2, 0.2]},
                "input_set": {"type": "interval", "lower": [-9.81, -0.8], "upper": [9.81, 0.8]},
                "target": [10.0, 0.0, 10.0, 0.0],
                "time_horizon": 1.0, "steps": 2, "substeps": 4,
                "algorithm": "gsc",
                "invariance": {"translation": [2, 3], "rotation": {"angle": 1, "position": [2, 3]},
                               "mirror": {"states": [1, 3], "inputs": [1], "disturbances": [1]}}
            },
            "variations": {
                "list": [
                    [{"of": "target", "states": [1, 2, 3], "value": [0.0, 10.0, 0.0]}],
                    [{"of": "target", "states": [1, 2, 3], "value": [-0.3, 9.85, -1.49]}]
                ],
                "grid": [{"of": "initial_center", "states": [0], "values": [[9.0], [10.0], [11.0]],
                          "move_target": true}]
            },
            "vehicle": {"position": [2, 3], "heading": 1,
                        "body": [[-1.0, -0.9], [3.5, -0.9], [3.5, 0.9], [-1.0, 0.9]]},
            "mirror": true
        })
    }

    #[test]
    fn members_are_the_list_times_the_grid() {
        let lib = check_library(spec()).unwrap();
        assert_eq!(lib.members.len(), 6);
        let m = &lib.members[4]; // second listed member, speed 10 → 10 + 0 (index 1 of grid)
        assert_eq!(m.problem.target, vec![10.0, -0.3, 9.85, -1.49]);
        let m = &lib.members[5];
        assert_eq!(m.problem.target, vec![11.0, -0.3, 9.85, -1.49]);
        let h = m.problem.initial_set.interval_hull().unwrap();
        assert!((h.lower()[0] - 10.8).abs() < 1e-12 && (h.upper()[0] - 11.2).abs() < 1e-12);
        assert!(
            m.name.contains("xf[1]=-0.3") && m.name.contains("x0[0]=11"),
            "{}",
            m.name
        );
    }

    #[test]
    fn bad_libraries_name_the_field() {
        let field = |v: Value| check_library(v).unwrap_err().field;
        let mut v = spec();
        v["variations"]["grid"][0]["states"] = json!([4]);
        assert_eq!(field(v), "variations.grid[0].values[0].states[0]");
        let mut v = spec();
        v["vehicle"]["body"] = json!([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]);
        assert_eq!(field(v), "vehicle.body");
        let mut v = spec();
        v["template"]["time_horizon"] = json!(-1);
        assert_eq!(field(v), "template.time_horizon");
        let mut v = spec();
        v["variations"]["grid"] = json!([
            {"of": "target", "states": [0], "values": (0..101).map(|i| vec![i as f64]).collect::<Vec<_>>()},
            {"of": "target", "states": [1], "values": (0..100).map(|i| vec![i as f64 * 1e-3]).collect::<Vec<_>>()}
        ]);
        let e = check_library(v).unwrap_err();
        assert_eq!(e.field, "variations");
        assert!(e.message.contains("20200 members"), "{}", e.message);
        let mut v = spec();
        v["template"]["invariance"]["mirror"] = Value::Null;
        assert_eq!(field(v), "mirror");
        let mut v = spec();
        v["variations"]["list"][0][0]["move_target"] = json!(true);
        assert_eq!(field(v), "variations.list[0][0].move_target");
        let mut v = spec();
        v["variations"]["bogus"] = json!(1);
        assert_eq!(field(v), "variations.bogus");
    }
}
