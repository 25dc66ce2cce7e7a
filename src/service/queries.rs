//! Read queries of the API that do more than one store call: below the handlers (which parse
//! parameters and shape answers), above the store (which runs SQL). Errors are
//! [`QueryError`]s; the API maps them to statuses.

use crate::planner::plan::PlanningLibrary;
use std::collections::{BTreeSet, HashMap};
use std::sync::{Arc, Mutex};

use axum::body::Bytes;
use futures_util::Stream;
use nalgebra::DVector;

use super::store::{JobKind, PrimitiveFilter, PrimitiveRecord, Store, StoredSet};
use crate::sets::Set;
use crate::synth::certified::{CertifiedLaw, CertifiedLawError};
use crate::synth::problem::ControllerDocument;

/// Why a query has no answer.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    #[error("no {what} with id {id}")]
    NotFound { what: &'static str, id: String },
    /// The resource exists but cannot answer this (a synthesis job has no reach result).
    #[error("{0}")]
    Conflict(String),
    /// A query parameter that cannot apply to this resource (a projection index too large).
    #[error("{name}: {message}")]
    BadParameter { name: &'static str, message: String },
    /// A primitive whose controller failed its checks (stored by an earlier build): it is
    /// not served to planners.
    #[error("primitive {0} failed its checks (valid: false); it is not served to planners")]
    NotValid(String),
    #[error("store: {0}")]
    Store(#[from] sqlx::Error),
    /// Stored data that does not parse (a bug or a damaged database).
    #[error("stored data: {0}")]
    Corrupt(String),
}

/// A time window `[from, to]` with an optional projection onto state indices.
#[derive(Debug, Clone, PartialEq)]
pub struct SetWindow {
    pub from: f64,
    pub to: f64,
    pub dims: Option<Vec<usize>>,
}

/// `{"t", "set", "interval_hull"}` of a stored set as JSON text: the stored text itself
/// without a projection (sets are not re-parsed), else the projected set and its hull.
pub fn set_view_json(s: &StoredSet, dims: Option<&[usize]>) -> Result<String, QueryError> {
    let t = if s.kind == "point" {
        serde_json::to_string(&[s.t0])
    } else {
        serde_json::to_string(&[s.t0, s.t1])
    }
    .map_err(|e| QueryError::Corrupt(e.to_string()))?;
    let Some(dims) = dims else {
        return Ok(format!(
            "{{\"t\":{t},\"set\":{},\"interval_hull\":{}}}",
            s.set_json, s.hull_json
        ));
    };
    let set: Set =
        serde_json::from_str(&s.set_json).map_err(|e| QueryError::Corrupt(e.to_string()))?;
    let projected = set.project(dims).map_err(|e| QueryError::BadParameter {
        name: "dims",
        message: e.to_string(),
    })?;
    let hull = projected
        .interval_hull()
        .map_err(|e| QueryError::Corrupt(e.to_string()))?;
    Ok(format!(
        "{{\"t\":{t},\"set\":{},\"interval_hull\":{}}}",
        projected.to_json(),
        Set::Interval(hull).to_json()
    ))
}

/// Rows per store read of a streamed result: the memory a download holds at a time is one
/// page of sets, whatever the result's size.
const RESULT_PAGE_ROWS: i64 = 256;

/// Where a streamed result is.
enum Part {
    Head,
    Sets {
        kind: &'static str,
        after: i64,
        first: bool,
    },
    Done,
}

struct ResultCursor {
    store: Store,
    job_id: String,
    window: SetWindow,
    head: String,
    part: Part,
}

/// The result of a succeeded reachability job (api/reach.md) restricted to `window`, as a
/// stream of JSON text: `{"job_id", "stats", "options", "time_interval_sets": […],
/// "time_point_sets": […]}`, read from the store a page at a time. Checked before the first
/// byte: the job exists, is a reachability job with a stored result, and `dims` are state
/// indices.
pub async fn reach_result(
    store: &Store,
    job_id: &str,
    window: SetWindow,
) -> Result<impl Stream<Item = Result<Bytes, std::io::Error>> + use<>, QueryError> {
    let job = store
        .job(job_id)
        .await?
        .ok_or_else(|| QueryError::NotFound {
            what: "job",
            id: job_id.to_string(),
        })?;
    if job.kind != JobKind::Reach {
        return Err(QueryError::Conflict(format!(
            "job {job_id} is a synthesis job; its result is the primitive in links.primitive"
        )));
    }
    let Some((stats, options)) = store.reach_result(job_id).await? else {
        return Err(QueryError::Conflict(format!(
            "job {job_id} is {}; it has no stored result",
            job.status.as_str()
        )));
    };
    if let Some(dims) = &window.dims {
        let first = store
            .reach_sets(job_id, "point", (f64::NEG_INFINITY, f64::INFINITY), -1, 1)
            .await?;
        if let Some(s) = first.first() {
            let set: Set = serde_json::from_str(&s.set_json)
                .map_err(|e| QueryError::Corrupt(e.to_string()))?;
            if let Some(&d) = dims.iter().find(|&&d| d >= set.dim()) {
                return Err(QueryError::BadParameter {
                    name: "dims",
                    message: format!("index {d} is not a state (the sets have {})", set.dim()),
                });
            }
        }
    }
    let job_text = serde_json::to_string(job_id).map_err(|e| QueryError::Corrupt(e.to_string()))?;
    let cursor = ResultCursor {
        store: store.clone(),
        job_id: job_id.to_string(),
        window,
        head: format!(
            "{{\"job_id\":{job_text},\"stats\":{stats},\"options\":{options},\"time_interval_sets\":["
        ),
        part: Part::Head,
    };
    Ok(futures_util::stream::unfold(cursor, next_chunk))
}

/// The next piece of a streamed result; `None` at the end. A store error ends the stream with
/// an error (the client sees a truncated body, never a wrong one).
async fn next_chunk(mut c: ResultCursor) -> Option<(Result<Bytes, std::io::Error>, ResultCursor)> {
    match c.part {
        Part::Done => None,
        Part::Head => {
            let head = std::mem::take(&mut c.head);
            c.part = Part::Sets {
                kind: "interval",
                after: -1,
                first: true,
            };
            Some((Ok(Bytes::from(head)), c))
        }
        Part::Sets { kind, after, first } => {
            let page = match c
                .store
                .reach_sets(
                    &c.job_id,
                    kind,
                    (c.window.from, c.window.to),
                    after,
                    RESULT_PAGE_ROWS,
                )
                .await
            {
                Ok(p) => p,
                Err(e) => {
                    c.part = Part::Done;
                    return Some((Err(std::io::Error::other(e.to_string())), c));
                }
            };
            let mut out = String::new();
            let mut first = first;
            for s in &page {
                match set_view_json(s, c.window.dims.as_deref()) {
                    Ok(v) => {
                        if !first {
                            out.push(',');
                        }
                        first = false;
                        out.push_str(&v);
                    }
                    Err(e) => {
                        c.part = Part::Done;
                        return Some((Err(std::io::Error::other(e.to_string())), c));
                    }
                }
            }
            if (page.len() as i64) < RESULT_PAGE_ROWS {
                // This kind is exhausted: close its array, start the next or the document.
                if kind == "interval" {
                    out.push_str("],\"time_point_sets\":[");
                    c.part = Part::Sets {
                        kind: "point",
                        after: -1,
                        first: true,
                    };
                } else {
                    out.push_str("]}");
                    c.part = Part::Done;
                }
            } else {
                let last = page.last().map_or(after, |s| s.index as i64);
                c.part = Part::Sets {
                    kind,
                    after: last,
                    first,
                };
            }
            Some((Ok(Bytes::from(out)), c))
        }
    }
}

/// Parsed controller laws and initial sets of primitives (primitives never change once
/// stored; a deleted one is forgotten).
#[derive(Default)]
pub struct Caches {
    /// The store's change counter of primitives the caches were checked against: another
    /// process deleting a primitive moves it, and the laws are dropped.
    counter: std::sync::atomic::AtomicI64,
    laws: Mutex<HashMap<String, Arc<CertifiedLaw>>>,
    initial_sets: Mutex<HashMap<String, Arc<IndexedSet>>>,
    /// Planning libraries by library id, with the graph they were built from.
    planning: Mutex<HashMap<String, (GraphKey, Arc<PlanningLibrary>)>>,
}

/// What a cached planning library was built from: its valid primitives and edge count.
type GraphKey = (Vec<String>, usize);

/// Most planning libraries kept (each holds its primitives' documents).
const PLANNING_CACHE: usize = 16;

/// The planning library of a stored library (api/planner.md): its valid primitives with
/// their documents, occupancies and mirror origins, and the stored edges among them; rebuilt
/// when the library's graph changed since it was cached.
pub async fn planning_library(
    store: &Store,
    caches: &Caches,
    library_id: &str,
) -> Result<Arc<PlanningLibrary>, QueryError> {
    let (nodes, edges) = store.library_graph(library_id).await?;
    let key: GraphKey = (nodes.clone(), edges.len());
    if let Some((k, lib)) = lock(&caches.planning).get(library_id)
        && *k == key
    {
        return Ok(Arc::clone(lib));
    }
    let spec_text = store
        .library_spec(library_id)
        .await?
        .ok_or_else(|| QueryError::NotFound {
            what: "library",
            id: library_id.to_string(),
        })?;
    let spec: crate::planner::library::LibrarySpec = serde_json::from_str(&spec_text)
        .map_err(|e| QueryError::Corrupt(format!("library {library_id}: {e}")))?;
    let mut raw = Vec::with_capacity(nodes.len());
    for id in &nodes {
        let (_, doc) = document_text(store, id).await?;
        let occupancy = store
            .occupancy(id, f64::NEG_INFINITY, f64::INFINITY)
            .await?;
        raw.push((id.clone(), doc, occupancy));
    }
    let name = spec.name.clone();
    let vehicle = spec.vehicle.clone();
    let library = library_id.to_string();
    let lib = tokio::task::spawn_blocking(move || -> Result<PlanningLibrary, QueryError> {
        let corrupt = |id: &str, e: String| QueryError::Corrupt(format!("primitive {id}: {e}"));
        let inputs = raw
            .into_iter()
            .map(|(id, doc, occupancy)| {
                let document: crate::synth::problem::ControllerDocument =
                    serde_json::from_str(&doc).map_err(|e| corrupt(&id, e.to_string()))?;
                let occupancy = occupancy
                    .into_iter()
                    .map(|(t0, t1, polygon)| {
                        let v: Vec<[f64; 2]> = serde_json::from_str(&polygon)
                            .map_err(|e| corrupt(&id, e.to_string()))?;
                        Ok(crate::planner::Occupancy {
                            t: [t0, t1],
                            polygon: crate::planner::ConvexPolygon::from_vertices(v)
                                .map_err(|e| corrupt(&id, e.to_string()))?,
                        })
                    })
                    .collect::<Result<Vec<_>, QueryError>>()?;
                let mirror_of = match &document.derivation {
                    Some(d) if d.transform == crate::synth::problem::DerivationKind::Mirror => {
                        d.from.clone()
                    }
                    _ => None,
                };
                Ok(crate::planner::plan::PrimitiveInput {
                    id,
                    document: Arc::new(document),
                    occupancy,
                    mirror_of,
                })
            })
            .collect::<Result<Vec<_>, QueryError>>()?;
        PlanningLibrary::new(&name, vehicle, inputs, &edges).map_err(|e| {
            QueryError::Conflict(format!("library {library} cannot be planned over: {e}"))
        })
    })
    .await
    .map_err(|e| QueryError::Corrupt(format!("planning library: {e}")))??;
    let lib = Arc::new(lib);
    let mut cache = lock(&caches.planning);
    if cache.len() >= PLANNING_CACHE {
        cache.clear();
    }
    cache.insert(library_id.to_string(), (key, Arc::clone(&lib)));
    Ok(lib)
}

impl Caches {
    /// Drops the cached laws if the store's primitives changed since the last check (a
    /// primitive deleted through another process is then never served from the cache).
    pub async fn sync(&self, store: &Store) -> Result<(), QueryError> {
        use std::sync::atomic::Ordering;
        let now = store.change_counter("primitives").await?;
        if self.counter.swap(now, Ordering::SeqCst) != now {
            lock(&self.laws).clear();
        }
        Ok(())
    }

    /// Drops a deleted primitive.
    pub fn forget(&self, id: &str) {
        lock(&self.laws).remove(id);
        lock(&self.initial_sets).remove(id);
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A primitive's initial set with its interval hull: the hull rejects most states of a
/// `contains_state` query before the exact test.
struct IndexedSet {
    set: Set,
    /// Zonotopes: the cheap sufficient membership tests run before the exact LP.
    bound: Option<crate::sets::FactorNormBound>,
    /// The hull of what `Set::contains_point` tests (a PZ's zonotope enclosure), with a margin.
    hull: Option<(crate::sets::IntervalBox, f64)>,
}

impl IndexedSet {
    fn new(set: Set) -> IndexedSet {
        let hull = match &set {
            Set::PolyZonotope(p) => Ok(p.to_zonotope().interval_hull()),
            other => other.interval_hull(),
        }
        .ok()
        .map(|h| {
            // 1e-6 relative: far looser than the exact tests' tolerances (LP_TOL = 1e-8 on the
            // factor norm), so the hull never rejects a point they accept.
            let scale = 1.0 + h.lower().amax().max(h.upper().amax());
            (h, 1e-6 * scale)
        });
        let bound = match &set {
            Set::Zonotope(z) => Some(crate::sets::FactorNormBound::new(z)),
            _ => None,
        };
        IndexedSet { set, bound, hull }
    }

    /// Exact containment (the hull test only short-cuts a `false`).
    fn contains(&self, x: &DVector<f64>) -> bool {
        if self.set.dim() != x.len() {
            return false;
        }
        if let Some((h, margin)) = &self.hull
            && !h.contains_point_tol(x, *margin)
        {
            return false;
        }
        if let (Some(b), Set::Zonotope(z)) = (&self.bound, &self.set)
            && (b.upper(x).is_some_and(|u| u <= 1.0) || b.shows_inside(z, x, 50))
        {
            return true;
        }
        self.set.contains_point(x).unwrap_or(false)
    }
}

/// Most cached initial sets (beyond it, sets are parsed per query).
const INITIAL_SET_CACHE: usize = 100_000;

/// A page of `filter`'s primitives whose initial set contains `x`, from `cursor` on, and the
/// cursor of the next page. Scans `(seq, id, initial set)` pages until `limit` matches; pages
/// start at `limit` rows (dense matches need no more) and double up to 500 (sparse ones);
/// parsed sets are cached. A state whose length matches no scanned set's dimension (on a full
/// scan) is [`QueryError::BadParameter`].
pub async fn primitives_containing(
    store: &Store,
    caches: &Caches,
    filter: &PrimitiveFilter,
    x: &[f64],
    cursor: i64,
    limit: i64,
) -> Result<(Vec<PrimitiveRecord>, Option<String>), QueryError> {
    let x = DVector::from_column_slice(x);
    let mut ids = Vec::new();
    let mut next = cursor;
    let mut exhausted = false;
    let mut page_size = limit;
    let mut dimensions = BTreeSet::new();
    while ids.len() < limit as usize {
        let page = store.initial_sets(filter, next, page_size).await?;
        page_size = (page_size * 2).min(500);
        if page.is_empty() {
            exhausted = true;
            break;
        }
        for (seq, id, text) in page {
            next = seq;
            let cached = lock(&caches.initial_sets).get(&id).cloned();
            let indexed = match cached {
                Some(c) => c,
                None => {
                    let Ok(set) = serde_json::from_str::<Set>(&text) else {
                        continue;
                    };
                    let c = Arc::new(IndexedSet::new(set));
                    let mut cache = lock(&caches.initial_sets);
                    if cache.len() < INITIAL_SET_CACHE {
                        cache.insert(id.clone(), Arc::clone(&c));
                    }
                    c
                }
            };
            dimensions.insert(indexed.set.dim());
            if indexed.contains(&x) {
                ids.push(id);
                if ids.len() == limit as usize {
                    break;
                }
            }
        }
    }
    if ids.is_empty()
        && exhausted
        && cursor == 0
        && !dimensions.contains(&x.len())
        && !dimensions.is_empty()
    {
        let dims: Vec<String> = dimensions.iter().map(usize::to_string).collect();
        return Err(QueryError::BadParameter {
            name: "contains_state",
            message: format!(
                "has {} values, but the primitives matching the other filters have {}-dimensional initial sets",
                x.len(),
                dims.join(", ")
            ),
        });
    }
    let out = store.primitives_by_id(&ids).await?;
    let more = !exhausted && ids.len() == limit as usize;
    Ok((out, more.then(|| next.to_string())))
}

/// A page of `filter`'s valid primitives whose initial set contains `x`, from `cursor` on,
/// and the cursor of the next page: candidates from the in-memory automaton (its R-trees and
/// exact tests, [`crate::planner::Automaton::containing`]), then the filter on their records.
/// A state whose length matches no stored primitive's dimension is
/// [`QueryError::BadParameter`].
pub async fn valid_primitives_containing(
    store: &Store,
    registry: &Arc<crate::service::automaton::Registry>,
    filter: &PrimitiveFilter,
    x: &[f64],
    cursor: i64,
    limit: i64,
) -> Result<(Vec<PrimitiveRecord>, Option<String>), QueryError> {
    registry
        .refresh(store)
        .await
        .map_err(|e| QueryError::Corrupt(e.to_string()))?;
    if !registry.dims().contains(&x.len()) {
        // No valid primitive of this dimension: the scan says whether any matches the filter
        // (then the state's length is the mistake) or none does (an empty page).
        let caches = Caches::default();
        return primitives_containing(store, &caches, filter, x, cursor, limit).await;
    }
    let registry = Arc::clone(registry);
    let state = x.to_vec();
    let candidates = tokio::task::spawn_blocking(move || registry.containing(&state))
        .await
        .map_err(|e| QueryError::Corrupt(format!("containment search: {e}")))?
        .map_err(|e| QueryError::Corrupt(e.to_string()))?;
    let candidates: Vec<(i64, String)> = candidates
        .into_iter()
        .filter(|(seq, _)| *seq > cursor)
        .collect();
    let mut out = Vec::new();
    let chunk = (2 * limit).clamp(1, 500) as usize;
    for (k, page) in candidates.chunks(chunk).enumerate() {
        let ids: Vec<String> = page.iter().map(|(_, id)| id.clone()).collect();
        for r in store.primitives_by_id(&ids).await? {
            if filter.matches(&r) {
                out.push(r);
                if out.len() == limit as usize {
                    let last = out.last().map_or(0, |p| p.seq);
                    let more = candidates[k * chunk..].iter().any(|(seq, _)| *seq > last);
                    return Ok((out, more.then(|| last.to_string())));
                }
            }
        }
    }
    Ok((out, None))
}

/// A primitive's metadata and stored document (without its sets), or `NotFound`.
async fn stored_primitive(
    store: &Store,
    id: &str,
) -> Result<(PrimitiveRecord, String), QueryError> {
    store
        .primitive(id)
        .await?
        .ok_or_else(|| QueryError::NotFound {
            what: "primitive",
            id: id.to_string(),
        })
}

/// A primitive's metadata and its stored document text with the reachable sets spliced back
/// in (stored JSON is copied, not parsed and re-serialized: documents carry hundreds of sets).
pub async fn document_text(
    store: &Store,
    id: &str,
) -> Result<(PrimitiveRecord, String), QueryError> {
    let (meta, doc) = stored_primitive(store, id).await?;
    let sets = store
        .reachable_sets(id, f64::NEG_INFINITY, f64::INFINITY)
        .await?;
    let mut array = String::with_capacity(
        sets.iter()
            .map(|x| x.set_json.len() + x.hull_json.len() + 64)
            .sum(),
    );
    array.push('[');
    for (k, s) in sets.iter().enumerate() {
        if k > 0 {
            array.push(',');
        }
        array.push_str(&set_view_json(s, None)?);
    }
    array.push(']');
    // The stored document was written with an empty `time_interval_sets` (store.rs).
    const EMPTY: &str = "\"time_interval_sets\":[]";
    if doc.matches(EMPTY).count() != 1 {
        return Err(QueryError::Corrupt(format!(
            "the document of primitive {id} has no set placeholder"
        )));
    }
    let doc = doc.replacen(EMPTY, &format!("\"time_interval_sets\":{array}"), 1);
    Ok((meta, doc))
}

/// Most cached controller laws (the cache is emptied when full).
const LAW_CACHE: usize = 256;

/// The certified law of a valid primitive (the whole document: continuous laws check states
/// against the time-interval sets), cached.
pub async fn controller_law(
    store: &Store,
    caches: &Caches,
    id: &str,
) -> Result<Arc<CertifiedLaw>, QueryError> {
    caches.sync(store).await?;
    if let Some(d) = lock(&caches.laws).get(id) {
        return Ok(Arc::clone(d));
    }
    let (meta, doc) = document_text(store, id).await?;
    if !meta.valid {
        return Err(QueryError::NotValid(id.to_string()));
    }
    let doc: Arc<ControllerDocument> = Arc::new(
        serde_json::from_str(&doc)
            .map_err(|e| QueryError::Corrupt(format!("document of {id}: {e}")))?,
    );
    let law = Arc::new(CertifiedLaw::new(doc).map_err(|e| match e {
        CertifiedLawError::NotValid => QueryError::NotValid(id.to_string()),
        CertifiedLawError::Document(m) => QueryError::Corrupt(format!("document of {id}: {m}")),
    })?);
    let mut cache = lock(&caches.laws);
    if cache.len() >= LAW_CACHE {
        cache.clear();
    }
    cache.insert(id.to_string(), Arc::clone(&law));
    Ok(law)
}

/// The primitives that may follow primitive `id` with their margins, best first: the stored
/// edges of its class's graph ([`crate::planner::Automaton`] under the declared invariance).
pub async fn successors(store: &Store, id: &str) -> Result<Vec<crate::planner::Edge>, QueryError> {
    let (meta, _) = stored_primitive(store, id).await?;
    if !meta.valid {
        return Err(QueryError::NotValid(id.to_string()));
    }
    Ok(store.edges_from(id).await?)
}
