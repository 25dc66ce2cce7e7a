//! The service's maneuver automaton: every valid stored primitive in an in-memory
//! [`Automaton`] of its class (model and invariance), kept coherent with the store as
//! primitives land and are deleted, and the landing of a synthesized primitive (its mirror
//! image, occupancy and edges stored with it in one transaction).
//!
//! Graph updates are serialized by a writer lock and computed against the primitives already
//! in the automaton (only the new node's edges, never all pairs); readers (`contains_state`,
//! placements) take a read lock that is held only while the in-memory index answers.
//!
//! Several processes may share one store. Each keeps its registry coherent with the store's
//! change counter of primitives: readers call [`Registry::refresh`] (one small query when
//! nothing changed), and a landing takes the store's change lock first
//! ([`Store::begin_graph_change`]), catches up with what other processes stored, and only then
//! computes the new primitive's edges, so that no edge between primitives landed by two
//! processes is missed.

use std::collections::HashMap;
use std::sync::{Mutex, RwLock};

use nalgebra::DVector;
use serde::Serialize;

use super::store::{ClaimedJob, NewLibrary, NewPrimitive, PrimitiveChanges, Store};
use crate::dynamics::Invariance;
use crate::planner::library::{LibrarySpec, document_occupancy};
use crate::planner::{Automaton, Edge, Placement};
use crate::sets::{Set, SetError};
use crate::synth::mirror::mirrored_document;
use crate::synth::problem::{ControllerDocument, SynthesisProblem};

/// The class of a problem: primitives of one class share a graph. The model reference and
/// the invariance as JSON (two custom models are one class only if their specifications are
/// equal).
#[derive(Debug, Clone, PartialEq, Serialize)]
struct ClassKey<'a> {
    model: &'a crate::dynamics::ModelRef,
    invariance: &'a Invariance,
    states: usize,
}

/// The class key (JSON) of a problem, its invariance and state dimension.
pub fn class_of(p: &SynthesisProblem) -> (String, Invariance, usize) {
    let invariance = p.invariance.clone().unwrap_or_default();
    let states = p.target.len();
    let key = serde_json::to_string(&ClassKey {
        model: &p.model,
        invariance: &invariance,
        states,
    })
    .expect("class keys serialize");
    (key, invariance, states)
}

#[derive(Default)]
struct State {
    classes: HashMap<String, Automaton>,
    /// id → (seq, class).
    members: HashMap<String, (i64, String)>,
    /// The store's change counter of primitives this state corresponds to.
    counter: i64,
    /// The largest sequence number of a stored primitive seen (the cursor of catching up).
    max_seq: i64,
}

/// The automata of all classes (module docs).
#[derive(Default)]
pub struct Registry {
    writer: Mutex<()>,
    state: RwLock<State>,
}

fn read<T>(l: &RwLock<T>) -> std::sync::RwLockReadGuard<'_, T> {
    l.read().unwrap_or_else(|e| e.into_inner())
}

fn write<T>(l: &RwLock<T>) -> std::sync::RwLockWriteGuard<'_, T> {
    l.write().unwrap_or_else(|e| e.into_inner())
}

/// A primitive entering the automaton.
pub struct Arrival<'a> {
    pub id: &'a str,
    pub seq: i64,
    pub class: &'a str,
    pub invariance: &'a Invariance,
    pub states: usize,
    pub initial_set: &'a Set,
    pub final_set: &'a Set,
}

/// Why the primitive graph could not be loaded, refreshed or changed.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// The store failed.
    #[error("{0}")]
    Store(#[from] sqlx::Error),
    /// A containment or placement query failed.
    #[error("{0}")]
    Set(#[from] SetError),
    /// A primitive's node or edges could not be computed.
    #[error("primitive {id}: {source}")]
    Primitive { id: String, source: SetError },
    /// A stored library specification does not parse.
    #[error("stored library specification: {0}")]
    LibrarySpec(serde_json::Error),
    /// The mirror image of a primitive could not be made.
    #[error("mirror image: {0}")]
    Mirror(crate::synth::mirror::MirrorError),
    /// The occupancy of a primitive could not be computed.
    #[error("occupancy of {id}: {source}")]
    Occupancy { id: String, source: SetError },
}

impl Registry {
    /// Loads every valid stored primitive; primitives stored before the graph existed
    /// (no class) get their class and edges now.
    pub async fn load(store: &Store) -> Result<Registry, GraphError> {
        let registry = Registry::default();
        // Read before the rows: a change made meanwhile is caught up with at the next refresh.
        let counter = store.change_counter("primitives").await?;
        let rows = store.graph_rows().await?;
        {
            let mut st = write(&registry.state);
            st.counter = counter;
            st.max_seq = rows.iter().map(|r| r.seq).max().unwrap_or(0);
        }
        let mut later = Vec::new();
        for row in rows.into_iter().filter(|r| r.valid) {
            let (Ok(initial), Ok(final_set)) = (
                serde_json::from_str::<Set>(&row.initial_set),
                serde_json::from_str::<Set>(&row.final_set),
            ) else {
                continue;
            };
            match row.class {
                Some(class) => {
                    let Ok(key) = serde_json::from_str::<serde_json::Value>(&class) else {
                        continue;
                    };
                    let invariance: Invariance =
                        serde_json::from_value(key["invariance"].clone()).unwrap_or_default();
                    let states = key["states"].as_u64().unwrap_or(0) as usize;
                    let mut st = write(&registry.state);
                    let a = st
                        .classes
                        .entry(class.clone())
                        .or_insert_with(|| Automaton::new(invariance, states));
                    if a.insert_without_edges(&row.id, &initial, &final_set)
                        .is_ok()
                    {
                        st.members.insert(row.id.clone(), (row.seq, class));
                    }
                }
                None => later.push((row, initial, final_set)),
            }
        }
        for (row, initial, final_set) in later {
            let Some(doc) = store.primitive_document(&row.id).await? else {
                continue;
            };
            let Ok(doc) = serde_json::from_str::<ControllerDocument>(&doc) else {
                continue;
            };
            let (class, invariance, states) = class_of(&doc.problem);
            let arrival = Arrival {
                id: &row.id,
                seq: row.seq,
                class: &class,
                invariance: &invariance,
                states,
                initial_set: &initial,
                final_set: &final_set,
            };
            // The graph is loaded before anything is served: store the edges after adding.
            let edges = registry.land(&[arrival], |_| Ok::<(), GraphError>(()))?;
            store.set_class_with_edges(&row.id, &class, &edges).await?;
        }
        Ok(registry)
    }

    /// Catches up with primitives stored or deleted by other processes, if the store's change
    /// counter moved since this registry last saw it.
    pub async fn refresh(&self, store: &Store) -> Result<(), GraphError> {
        let counter = store.change_counter("primitives").await?;
        if counter == self.counter() {
            return Ok(());
        }
        let max_seq = read(&self.state).max_seq;
        let changes = store.primitive_changes(max_seq).await?;
        self.catch_up(changes);
        Ok(())
    }

    /// The store's change counter this registry corresponds to.
    pub fn counter(&self) -> i64 {
        read(&self.state).counter
    }

    /// Applies what the store holds: primitives after the cursor enter (with their class;
    /// their edges are in the store), primitives no longer stored leave. A primitive landed
    /// by this process after `changes` was read is kept (its sequence number is above every one
    /// `changes` saw).
    fn catch_up(&self, changes: PrimitiveChanges) {
        let _writer = self.writer.lock().unwrap_or_else(|e| e.into_inner());
        let mut st = write(&self.state);
        let snapshot_seq = changes
            .rows
            .iter()
            .map(|r| r.seq)
            .max()
            .unwrap_or(st.max_seq)
            .max(st.max_seq);
        let stored: std::collections::HashSet<&String> = changes.ids.iter().collect();
        let gone: Vec<String> = st
            .members
            .iter()
            .filter(|(id, (seq, _))| *seq <= snapshot_seq && !stored.contains(id))
            .map(|(id, _)| id.clone())
            .collect();
        for id in gone {
            if let Some((_, class)) = st.members.remove(&id)
                && let Some(a) = st.classes.get_mut(&class)
            {
                a.remove(&id);
            }
        }
        for row in changes.rows.into_iter().filter(|r| r.valid) {
            if st.members.contains_key(&row.id) {
                continue;
            }
            let (Some(class), Ok(initial), Ok(final_set)) = (
                row.class,
                serde_json::from_str::<Set>(&row.initial_set),
                serde_json::from_str::<Set>(&row.final_set),
            ) else {
                continue;
            };
            let Ok(key) = serde_json::from_str::<serde_json::Value>(&class) else {
                continue;
            };
            let invariance: Invariance =
                serde_json::from_value(key["invariance"].clone()).unwrap_or_default();
            let states = key["states"].as_u64().unwrap_or(0) as usize;
            let a = st
                .classes
                .entry(class.clone())
                .or_insert_with(|| Automaton::new(invariance, states));
            if a.insert_without_edges(&row.id, &initial, &final_set)
                .is_ok()
            {
                st.members.insert(row.id.clone(), (row.seq, class));
            }
        }
        st.max_seq = snapshot_seq;
        st.counter = st.counter.max(changes.counter);
    }

    /// Takes the store's change lock for a landing and catches up with what other processes
    /// stored before it, so the new primitives' edges are computed against every stored one.
    fn begin_landing(
        &self,
        store: &Store,
        handle: &tokio::runtime::Handle,
    ) -> Result<super::store::GraphChange, GraphError> {
        let mut change = handle.block_on(store.begin_graph_change())?;
        if self.counter() != change.counter - 1 {
            let max_seq = read(&self.state).max_seq;
            let changes = handle.block_on(change.changes(max_seq))?;
            self.catch_up(changes);
        }
        Ok(change)
    }

    /// Records a change this process made under the change lock: the registry now corresponds
    /// to `counter`, and its cursor covers `seqs`.
    fn landed(&self, counter: i64, seqs: &[(String, i64)]) {
        let mut st = write(&self.state);
        for (id, seq) in seqs {
            if let Some(m) = st.members.get_mut(id) {
                m.0 = *seq;
            }
            st.max_seq = st.max_seq.max(*seq);
        }
        st.counter = st.counter.max(counter);
    }

    /// Adds primitives (in order, each getting its edges with those before it), then calls
    /// `commit` with all their edges; if `commit` fails, the primitives are taken out again.
    pub fn land<E>(
        &self,
        arrivals: &[Arrival<'_>],
        commit: impl FnOnce(&[Edge]) -> Result<(), E>,
    ) -> Result<Vec<Edge>, E>
    where
        E: From<GraphError>,
    {
        let _writer = self.writer.lock().unwrap_or_else(|e| e.into_inner());
        let mut edges = Vec::new();
        let mut added = Vec::new();
        let mut failure = None;
        for a in arrivals {
            let prepared = {
                let st = read(&self.state);
                match st.classes.get(a.class) {
                    Some(auto) => auto
                        .prepare(a.id, a.initial_set, a.final_set)
                        .and_then(|n| auto.edges_of(&n).map(|e| (n, e))),
                    None => {
                        let fresh = Automaton::new(a.invariance.clone(), a.states);
                        fresh
                            .prepare(a.id, a.initial_set, a.final_set)
                            .and_then(|n| fresh.edges_of(&n).map(|e| (n, e)))
                    }
                }
            };
            match prepared {
                Ok((node, e)) => {
                    let mut st = write(&self.state);
                    st.classes
                        .entry(a.class.to_string())
                        .or_insert_with(|| Automaton::new(a.invariance.clone(), a.states))
                        .add(node);
                    st.members
                        .insert(a.id.to_string(), (a.seq, a.class.to_string()));
                    added.push(a.id.to_string());
                    edges.extend(e);
                }
                Err(e) => {
                    failure = Some(GraphError::Primitive {
                        id: a.id.to_string(),
                        source: e,
                    });
                    break;
                }
            }
        }
        let result = match failure {
            Some(f) => Err(E::from(f)),
            None => commit(&edges),
        };
        if result.is_err() {
            self.remove(&added);
        }
        result.map(|()| edges)
    }

    /// Takes deleted primitives out.
    pub fn remove(&self, ids: &[String]) {
        let mut st = write(&self.state);
        for id in ids {
            if let Some((_, class)) = st.members.remove(id)
                && let Some(a) = st.classes.get_mut(&class)
            {
                a.remove(id);
            }
        }
    }

    pub fn len(&self) -> usize {
        read(&self.state).members.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `(seq, id)` of the primitives whose initial set contains `x`, over every class of
    /// `x`'s dimension, in storage order.
    pub fn containing(&self, x: &[f64]) -> Result<Vec<(i64, String)>, SetError> {
        let x = DVector::from_column_slice(x);
        let st = read(&self.state);
        let mut out = Vec::new();
        for a in st.classes.values().filter(|a| a.dim() == x.len()) {
            for id in a.containing(&x)? {
                if let Some((seq, _)) = st.members.get(&id) {
                    out.push((*seq, id));
                }
            }
        }
        out.sort();
        Ok(out)
    }

    /// The placements of the primitives of `ids` whose moved initial set contains `x`
    /// ([`Automaton::placements_containing`]).
    pub fn placements(&self, ids: &[String], x: &[f64]) -> Result<Vec<Placement>, SetError> {
        let x = DVector::from_column_slice(x);
        let st = read(&self.state);
        let mut classes: Vec<&String> = ids
            .iter()
            .filter_map(|id| st.members.get(id).map(|(_, c)| c))
            .collect();
        classes.sort();
        classes.dedup();
        let wanted: std::collections::HashSet<&String> = ids.iter().collect();
        let mut out = Vec::new();
        for c in classes {
            let a = &st.classes[c];
            if a.dim() != x.len() {
                continue;
            }
            out.extend(
                a.placements_containing(&x)?
                    .into_iter()
                    .filter(|p| wanted.contains(&p.id)),
            );
        }
        out.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(out)
    }

    /// The state dimensions of the stored primitives.
    pub fn dims(&self) -> std::collections::BTreeSet<usize> {
        read(&self.state)
            .classes
            .values()
            .filter(|a| !a.is_empty())
            .map(Automaton::dim)
            .collect()
    }

    /// The invariance of a primitive's class.
    pub fn invariance_of(&self, id: &str) -> Option<Invariance> {
        let st = read(&self.state);
        let (_, class) = st.members.get(id)?;
        Some(st.classes.get(class)?.invariance().clone())
    }
}

/// Why a primitive did not land.
enum LandError {
    /// The job's worker no longer holds its lease: nothing was stored.
    LeaseLost,
    Failed(GraphError),
}

impl From<GraphError> for LandError {
    fn from(e: GraphError) -> LandError {
        LandError::Failed(e)
    }
}

/// Stores a valid synthesized primitive as it lands: if its job is a library member, its
/// occupancy (with the library's vehicle) and, when the library asks for it, its mirror image;
/// the edges of each in the graph; all in one transaction with the job's status. `Ok(None)`,
/// with nothing stored, if the job's worker no longer holds its lease.
pub fn land_primitive(
    store: &Store,
    handle: &tokio::runtime::Handle,
    registry: &Registry,
    job: &ClaimedJob,
    primitive_id: &str,
    doc: &ControllerDocument,
) -> Result<Option<Vec<String>>, GraphError> {
    let library = handle.block_on(store.library_of_job(&job.id))?;
    let (library_id, spec) = match library {
        Some((id, spec)) => {
            let spec: LibrarySpec = serde_json::from_str(&spec).map_err(GraphError::LibrarySpec)?;
            (Some(id), Some(spec))
        }
        None => (None, None),
    };
    let mut docs = vec![(primitive_id.to_string(), doc.clone(), None)];
    if spec.as_ref().is_some_and(|s| s.mirror) {
        let mirrored =
            mirrored_document(doc, Some(primitive_id.to_string())).map_err(GraphError::Mirror)?;
        docs.push((
            super::jobs::new_id("p"),
            mirrored,
            Some(primitive_id.to_string()),
        ));
    }
    let vehicle = spec.as_ref().and_then(|s| s.vehicle.clone());
    let body = vehicle
        .as_ref()
        .and_then(|v| v.validate(doc.problem.target.len()).ok().flatten());
    let rows: Vec<_> = docs
        .iter()
        .map(|(_, d, _)| super::jobs::primitive_rows(d))
        .collect();
    let mut new = Vec::new();
    let mut classes = Vec::new();
    for ((id, d, origin), rows) in docs.iter().zip(&rows) {
        let occupancy =
            document_occupancy(d, vehicle.as_ref(), body.as_ref()).map_err(|source| {
                GraphError::Occupancy {
                    id: id.clone(),
                    source,
                }
            })?;
        let (class, invariance, states) = class_of(&d.problem);
        classes.push((class.clone(), invariance, states));
        new.push(NewPrimitive {
            id: id.clone(),
            rows,
            origin: origin.clone(),
            library_id: library_id.clone(),
            class,
            occupancy,
        });
    }
    let arrivals: Vec<Arrival<'_>> = docs
        .iter()
        .zip(&classes)
        .map(|((id, d, _), (class, invariance, states))| Arrival {
            id,
            seq: i64::MAX,
            class,
            invariance,
            states: *states,
            initial_set: &d.problem.initial_set,
            final_set: &d.final_set,
        })
        .collect();
    let change = registry.begin_landing(store, handle)?;
    let counter = change.counter;
    let landed = registry.land(&arrivals, |edges| {
        match handle.block_on(store.finish_with_primitives(change, job, &new, edges)) {
            Ok(true) => Ok(()),
            Ok(false) => Err(LandError::LeaseLost),
            Err(e) => Err(LandError::Failed(e.into())),
        }
    });
    match landed {
        Ok(_) => {}
        Err(LandError::LeaseLost) => return Ok(None),
        Err(LandError::Failed(e)) => return Err(e),
    }
    // Sequence numbers are assigned by the store: read them back for ordering.
    let ids: Vec<String> = docs.iter().map(|(id, _, _)| id.clone()).collect();
    let seqs = handle
        .block_on(store.primitive_seqs(&ids))
        .unwrap_or_default();
    registry.landed(counter, &seqs);
    Ok(Some(ids))
}

/// Why an import was refused.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The document is malformed or does not check out (the field named).
    #[error("{0}")]
    Input(#[from] crate::input::InputError),
    #[error("{0}")]
    Graph(#[from] GraphError),
    /// The store did not answer the library it stored.
    #[error("the library was not stored")]
    NotStored,
}

/// Samples of the closed-loop simulation every imported primitive must pass.
pub const IMPORT_VERIFY_SAMPLES: usize = 8;

/// Imports a library document (`reachsynth library build`): the specification is checked
/// again like a submission; every member's primitive must solve exactly that member's problem,
/// claim valid checks and pass [`crate::synth::problem::verify`] with
/// [`IMPORT_VERIFY_SAMPLES`] samples; mirror images, occupancies and edges are recomputed (the
/// document's are not trusted). The reachable sets themselves are taken from the document.
/// Everything is stored in one transaction under new ids.
pub fn import_library(
    store: &Store,
    handle: &tokio::runtime::Handle,
    registry: &Registry,
    value: serde_json::Value,
    owner: Option<&str>,
) -> Result<super::store::LibraryRecord, ImportError> {
    use crate::input::{InputError, from_value};
    use crate::planner::library::{
        LIBRARY_FORMAT, LIBRARY_FORMAT_VERSION, LibraryDocument, check_library,
    };
    let doc: LibraryDocument = from_value(value, "")?;
    if doc.format != LIBRARY_FORMAT || doc.version != LIBRARY_FORMAT_VERSION {
        return Err(InputError::new(
            "format",
            format!("expected \"{LIBRARY_FORMAT}\" version {LIBRARY_FORMAT_VERSION}"),
        )
        .into());
    }
    let spec_value = serde_json::to_value(&doc.spec).expect("specifications serialize");
    let lib = check_library(spec_value).map_err(|e| {
        InputError::new(
            if e.field.is_empty() {
                "spec".to_string()
            } else {
                format!("spec.{}", e.field)
            },
            e.message,
        )
    })?;
    if doc.members.len() != lib.members.len() {
        return Err(InputError::new(
            "members",
            format!(
                "{} members, the specification makes {}",
                doc.members.len(),
                lib.members.len()
            ),
        )
        .into());
    }
    // The synthesized primitives of valid members (mirrors are recomputed below).
    let mut originals: Vec<(usize, ControllerDocument)> = Vec::new();
    for (k, p) in doc.primitives.iter().enumerate() {
        let field = format!("primitives[{k}]");
        if !p.valid || p.document.derivation.is_some() {
            continue;
        }
        let Some(member) = lib.members.get(p.member) else {
            return Err(InputError::new(format!("{field}.member"), "no such member").into());
        };
        // The document echoes the options with their defaults filled in; options change how a
        // controller was found, not what it guarantees, so the comparison leaves them out.
        let without_options = |p: &SynthesisProblem| {
            let mut v = serde_json::to_value(p).ok();
            if let Some(serde_json::Value::Object(m)) = v.as_mut() {
                m.remove("options");
            }
            v
        };
        let same = without_options(&p.document.problem) == without_options(&member.problem);
        if !same {
            return Err(InputError::new(
                format!("{field}.document.problem"),
                format!("is not the problem of member {}", p.member),
            )
            .into());
        }
        if !p.document.checks.valid {
            return Err(InputError::new(
                format!("{field}.document.checks"),
                "the document's checks fail; only valid primitives are imported",
            )
            .into());
        }
        let report = crate::synth::problem::verify(&p.document, IMPORT_VERIFY_SAMPLES, 1)
            .map_err(|e| InputError::new(format!("{field}.document"), e.to_string()))?;
        if !report.violations.is_empty() {
            return Err(InputError::new(
                format!("{field}.document"),
                format!(
                    "closed-loop simulation contradicts the verified sets: {}",
                    report.violations.join("; ")
                ),
            )
            .into());
        }
        if originals.iter().any(|(m, _)| *m == p.member) {
            return Err(InputError::new(
                format!("{field}.member"),
                "a second primitive for this member",
            )
            .into());
        }
        originals.push((p.member, p.document.clone()));
    }
    let vehicle = lib.spec.vehicle.clone();
    let members: Vec<super::store::NewMember> = lib
        .members
        .iter()
        .map(|m| super::store::NewMember {
            job_id: super::jobs::new_id("j"),
            name: m.name.clone(),
            assignments_json: serde_json::to_string(&m.assignments).expect("serializes"),
            problem_json: serde_json::to_string(&m.problem).expect("serializes"),
        })
        .collect();
    // (member, id, document, origin)
    let mut docs: Vec<(usize, String, ControllerDocument, Option<String>)> = Vec::new();
    for (member, d) in originals {
        let id = super::jobs::new_id("p");
        if lib.spec.mirror {
            let m = mirrored_document(&d, Some(id.clone())).map_err(GraphError::Mirror)?;
            docs.push((member, id.clone(), d, None));
            docs.push((member, super::jobs::new_id("p"), m, Some(id)));
        } else {
            docs.push((member, id, d, None));
        }
    }
    let rows: Vec<_> = docs
        .iter()
        .map(|(_, _, d, _)| super::jobs::primitive_rows(d))
        .collect();
    let library_id = super::jobs::new_id("l");
    let mut new = Vec::new();
    let mut classes = Vec::new();
    for ((member, id, d, origin), rows) in docs.iter().zip(&rows) {
        let occupancy =
            document_occupancy(d, vehicle.as_ref(), lib.body.as_ref()).map_err(|source| {
                GraphError::Occupancy {
                    id: id.clone(),
                    source,
                }
            })?;
        let (class, invariance, states) = class_of(&d.problem);
        classes.push((class.clone(), invariance, states));
        new.push((
            *member,
            NewPrimitive {
                id: id.clone(),
                rows,
                origin: origin.clone(),
                library_id: Some(library_id.clone()),
                class,
                occupancy,
            },
        ));
    }
    let arrivals: Vec<Arrival<'_>> = docs
        .iter()
        .zip(&classes)
        .map(|((_, id, d, _), (class, invariance, states))| Arrival {
            id,
            seq: i64::MAX,
            class,
            invariance,
            states: *states,
            initial_set: &d.problem.initial_set,
            final_set: &d.final_set,
        })
        .collect();
    let model = model_name(&lib.spec.template.model);
    let spec_json = serde_json::to_string(&lib.spec).expect("specifications serialize");
    let mut record = None;
    let change = registry.begin_landing(store, handle)?;
    let counter = change.counter;
    registry.land(&arrivals, |edges| {
        record = Some(
            handle
                .block_on(store.insert_imported_library(
                    change,
                    &NewLibrary {
                        id: &library_id,
                        name: &lib.spec.name,
                        model: &model,
                        spec_json: &spec_json,
                        members: &members,
                        owner,
                    },
                    &new,
                    edges,
                ))
                .map_err(GraphError::Store)?,
        );
        Ok::<(), GraphError>(())
    })?;
    let ids: Vec<String> = docs.iter().map(|(_, id, _, _)| id.clone()).collect();
    let seqs = handle
        .block_on(store.primitive_seqs(&ids))
        .unwrap_or_default();
    registry.landed(counter, &seqs);
    record.ok_or(ImportError::NotStored)
}

/// The `model` column of a problem's model: a built-in's name or `custom`.
pub fn model_name(m: &crate::dynamics::ModelRef) -> String {
    match m {
        crate::dynamics::ModelRef::Name(n) => n.clone(),
        crate::dynamics::ModelRef::Builtin(b) => b.builtin.clone(),
        crate::dynamics::ModelRef::Spec(_) => "custom".into(),
    }
}

#[cfg(test)]
mod tests;
