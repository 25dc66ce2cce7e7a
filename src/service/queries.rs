//! Read queries of the API that do more than one store call: below the handlers (which parse
//! parameters and shape answers), above the store (which runs SQL). Errors are
//! [`QueryError`]s; the API maps them to statuses.

use axum::body::Bytes;
use futures_util::Stream;

use super::store::{JobKind, Store, StoredSet};
use crate::sets::Set;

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
