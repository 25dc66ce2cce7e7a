//! The types of the HTTP API's answers (their JSON shapes, with their OpenAPI schemas):
//! errors, jobs, primitives, reachability results, control answers, deletions, successors.

use serde_json::Value;

use super::store::{JobKind, JobStatus};
use crate::synth::certified::{ControlAnswer, ControlError, ControlRequest};

/// `{"error": {"field", "message"}}`: the body of every error answer.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    pub(super) error: ErrorDetail,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// The offending member as a JSON path (`steps`, `options.controller_order`,
    /// `initial_set.generators`), query parameter, header, `id`, `body`, or null.
    pub(super) field: Option<String>,
    pub(super) message: String,
}

/// Links of a job: itself, its primitive once it succeeded, its result (reach jobs).
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub(super) self_: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) primitive: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) result: Option<String>,
}

/// A job as answered: its record, links, and (from `GET /v1/jobs/{id}`) the problem as
/// submitted.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct JobView {
    #[serde(flatten)]
    pub(super) job: super::store::JobRecord,
    pub(super) links: JobLinks,
    /// The body as submitted without the job's keys (single-job answers only).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub(super) problem: Option<Value>,
}

impl JobView {
    pub(super) fn new(job: super::store::JobRecord) -> JobView {
        let links = JobLinks {
            self_: format!("/v1/jobs/{}", job.id),
            primitive: job
                .primitive_id
                .as_ref()
                .map(|p| format!("/v1/primitives/{p}")),
            result: (job.kind == JobKind::Reach && job.status == JobStatus::Succeeded)
                .then(|| format!("/v1/jobs/{}/result", job.id)),
        };
        JobView {
            job,
            links,
            problem: None,
        }
    }

    /// The view of a job in a list: its progress without the trust-region history (lists stay
    /// small; `GET /v1/jobs/{id}` has it).
    pub(super) fn listed(mut job: super::store::JobRecord) -> JobView {
        if let Some(Value::Object(p)) = job.progress.as_mut() {
            p.remove("trust_region_history");
        }
        JobView::new(job)
    }
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct JobList {
    pub(super) jobs: Vec<JobView>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub(super) next_cursor: Option<String>,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct SelfLink {
    #[serde(rename = "self")]
    pub(super) self_: String,
}

/// A primitive's metadata with its link.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveSummary {
    #[serde(flatten)]
    pub(super) meta: super::store::PrimitiveRecord,
    pub(super) links: SelfLink,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveList {
    pub(super) primitives: Vec<PrimitiveSummary>,
    pub(super) next_cursor: Option<String>,
}

/// Metadata (the fields of `PrimitiveRecord`) plus `document`, the controller document of
/// api/controller.md (stored JSON text, not re-serialized).
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveView {
    #[serde(flatten)]
    pub(super) meta: super::store::PrimitiveRecord,
    #[schema(value_type = Object)]
    pub(super) document: Box<serde_json::value::RawValue>,
}

/// `{"t", "set", "interval_hull"}`: a set of api/sets.md with its time (`[t0, t1]`, or `[t]`
/// for a time-point set) and box hull.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // written as text by `queries::set_view_json`; this is its schema
pub struct TimedSetView {
    pub(super) t: Vec<f64>,
    #[schema(value_type = Object)]
    pub(super) set: Value,
    #[schema(value_type = Object)]
    pub(super) interval_hull: Value,
}

#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // written as text (stored sets are spliced, not re-serialized)
pub struct ReachableSets {
    pub(super) time_interval_sets: Vec<TimedSetView>,
}

/// The result of a reachability job: the format of `reachsynth reach` (api/reach.md) with the
/// sets restricted to the requested window.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // streamed as text by `queries::reach_result`; this is its schema
pub struct ReachJobResult {
    pub(super) job_id: String,
    pub(super) time_interval_sets: Vec<TimedSetView>,
    /// `t` has one entry for these.
    pub(super) time_point_sets: Vec<TimedSetView>,
    /// Algorithm, steps, time_step, seconds, max_generators.
    #[schema(value_type = Object)]
    pub(super) stats: Value,
    /// The options of the run, defaults filled in.
    #[schema(value_type = Object)]
    pub(super) options: Value,
}

/// `POST /v1/primitives/{id}/control` bodies: one request or a batch of up to 10,000.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // read by `ControlRequest::from_json` (member-naming errors); its shape
pub enum ControlBody {
    One(ControlRequest),
    Batch(Vec<ControlRequest>),
}

/// The answer to a control body, in its shape.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ControlResponse {
    One(ControlAnswer),
    Batch(Vec<ControlElement>),
}

/// One element of a batch answer: an answer, or why the request at this index got none.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ControlElement {
    Answer(ControlAnswer),
    Refused { error: ControlError },
}

/// What `DELETE /v1/jobs/{id}?purge=true` deleted.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct DeletedJob {
    pub(super) job: String,
    pub(super) primitives: Vec<String>,
}

/// The answer of `DELETE /v1/jobs/{id}`: the job after a cancellation, or what a purge deleted.
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum CancelAnswer {
    Job(Box<JobView>),
    Purged { deleted: DeletedJob },
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct DeletedPrimitive {
    pub(super) primitive: String,
    pub(super) reachable_sets: u64,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PrimitiveDeletion {
    pub(super) deleted: DeletedPrimitive,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct DeletedResult {
    pub(super) result: String,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ResultDeletion {
    pub(super) deleted: DeletedResult,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct SuccessorView {
    pub(super) id: String,
    /// The containment margin `1 − s` of the edge (api/library.md): the final set still fits
    /// if the successor's initial set shrinks about its centre by this fraction.
    pub(super) margin: f64,
    pub(super) links: SelfLink,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct SuccessorList {
    pub(super) successors: Vec<SuccessorView>,
}
