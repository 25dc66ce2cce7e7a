//! Routes of the maneuver automaton (api/library.md, api/service.md): libraries, their graph
//! and placements, and primitives' occupancy sets. Thin handlers: the checks are
//! `submission::parse_library_submission` and `automaton::import_library`, the geometry is
//! `planner`'s.

use std::collections::HashMap;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use super::api::{
    ApiError, ApiResult, AppState, ErrorBody, SelfLink, cursor_and_limit, internal,
    known_parameters, parse_vector,
};
use super::auth::Caller;
use super::http::{IdPath, JsonBody, QueryParams};
use super::store::{LibraryDeletion, LibraryMemberRecord, LibraryRecord, NewLibrary};
use crate::planner::{ConvexPolygon, Edge, Placement};

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct LibraryLinks {
    #[serde(rename = "self")]
    self_: String,
    graph: String,
    placements: String,
}

/// A library as answered: its record, links, and (single-library answers) a page of members.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct LibraryView {
    #[serde(flatten)]
    library: LibraryRecord,
    links: LibraryLinks,
    #[serde(skip_serializing_if = "Option::is_none")]
    member_list: Option<Vec<LibraryMemberRecord>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    next_members_cursor: Option<String>,
}

impl LibraryView {
    fn new(library: LibraryRecord) -> LibraryView {
        let id = &library.id;
        let links = LibraryLinks {
            self_: format!("/v1/libraries/{id}"),
            graph: format!("/v1/libraries/{id}/graph"),
            placements: format!("/v1/libraries/{id}/placements"),
        };
        LibraryView {
            library,
            links,
            member_list: None,
            next_members_cursor: None,
        }
    }
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct LibraryList {
    libraries: Vec<LibraryView>,
    next_cursor: Option<String>,
}

/// The graph of a library: its valid primitives and the edges among them.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct GraphView {
    library: String,
    nodes: Vec<String>,
    #[schema(value_type = Vec<Object>)]
    edges: Vec<Edge>,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PlacementView {
    primitive: String,
    /// The moved initial set is `M·Z + d`: `matrix` M (column-major, n×n), `offset` d.
    #[schema(value_type = Object)]
    placement: Placement,
    links: SelfLink,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct PlacementList {
    library: String,
    placements: Vec<PlacementView>,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct OccupancyView {
    t: [f64; 2],
    /// Counter-clockwise vertices `[x, y]`.
    #[schema(value_type = Vec<Vec<f64>>)]
    polygon: ConvexPolygon,
}

#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct OccupancyAnswer {
    primitive: String,
    /// The primitive whose occupancy is answered: `primitive`, or its mirror image.
    source: String,
    /// `[x, y, ψ]` of the frame the polygons are in (`[0, 0, 0]`: the primitive's own).
    pose: [f64; 3],
    mirror: bool,
    occupancy: Vec<OccupancyView>,
}

/// `POST /v1/libraries`: a library specification (api/library.md), checked completely; its
/// members are queued as jobs.
#[utoipa::path(post, path = "/v1/libraries", tag = "libraries",
    request_body(content = Object, content_type = "application/json",
        description = "A library specification (api/library.md) plus optional `tags` and `priority` for its member jobs"),
    responses(
        (status = 202, description = "Stored; one queued job per member", body = LibraryView),
        (status = 400, description = "Not a JSON object or duplicate keys", body = ErrorBody),
        (status = 413, description = "Body larger than max_body_bytes", body = ErrorBody),
        (status = 415, description = "Content-Type is not JSON", body = ErrorBody),
        (status = 422, description = "Invalid specification (`field` names it)", body = ErrorBody)))]
pub async fn submit_library(
    State(s): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody,
) -> ApiResult<Response> {
    let sub =
        tokio::task::spawn_blocking(move || super::submission::parse_library_submission(&body))
            .await
            .map_err(|e| internal(format!("library check: {e}")))??;
    s.gate
        .admit_jobs(&s.store, &caller, sub.members.len())
        .await?;
    let id = super::jobs::new_id("l");
    let record = s
        .store
        .insert_library(
            &NewLibrary {
                id: &id,
                name: &sub.name,
                model: &sub.model,
                spec_json: &sub.spec_json,
                members: &sub.members,
                owner: caller.owner.as_deref(),
            },
            &sub.tags,
            sub.priority,
        )
        .await?;
    s.pool.notify();
    tracing::info!(
        library = id.as_str(),
        members = sub.members.len(),
        "library queued"
    );
    let location = format!("/v1/libraries/{id}");
    Ok((
        StatusCode::ACCEPTED,
        [(axum::http::header::LOCATION, location)],
        Json(LibraryView::new(record)),
    )
        .into_response())
}

/// `POST /v1/libraries/import`: a library document (`reachsynth library build`).
#[utoipa::path(post, path = "/v1/libraries/import", tag = "libraries",
    request_body(content = Object, content_type = "application/json",
        description = "A library document (api/library.md)"),
    responses(
        (status = 201, description = "Imported", body = LibraryView),
        (status = 400, description = "Not a JSON object or duplicate keys", body = ErrorBody),
        (status = 413, description = "Body larger than max_body_bytes (use `reachsynth serve --import`)", body = ErrorBody),
        (status = 415, description = "Content-Type is not JSON", body = ErrorBody),
        (status = 422, description = "Invalid document (`field` names it)", body = ErrorBody)))]
pub async fn import_library(
    State(s): State<AppState>,
    caller: Caller,
    JsonBody(body): JsonBody,
) -> ApiResult<Response> {
    let handle = tokio::runtime::Handle::current();
    let (store, registry) = (s.store.clone(), std::sync::Arc::clone(&s.automaton));
    let record = tokio::task::spawn_blocking(move || {
        let value = crate::input::parse_value(&body)?;
        let owner = caller.owner.as_deref();
        super::automaton::import_library(&store, &handle, &registry, value, owner).map_err(|e| {
            match e {
                super::automaton::ImportError::Input(e) => ApiError::from(e),
                e @ (super::automaton::ImportError::Graph(_)
                | super::automaton::ImportError::NotStored) => internal(format!("import: {e}")),
            }
        })
    })
    .await
    .map_err(|e| internal(format!("import: {e}")))??;
    tracing::info!(library = record.id.as_str(), "library imported");
    let location = format!("/v1/libraries/{}", record.id);
    Ok((
        StatusCode::CREATED,
        [(axum::http::header::LOCATION, location)],
        Json(LibraryView::new(record)),
    )
        .into_response())
}

/// `GET /v1/libraries?limit=&cursor=`.
#[utoipa::path(get, path = "/v1/libraries", tag = "libraries",
    params(
        ("limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "Page size, default 50"),
        ("cursor" = Option<String>, Query, pattern = "^[0-9]{1,18}$", description = "`next_cursor` of the previous page")),
    responses((status = 200, description = "The answer", body = LibraryList), (status = 400, description = "An unknown or ill-formed query parameter", body = ErrorBody)))]
pub async fn list_libraries(
    State(s): State<AppState>,
    QueryParams(q): QueryParams,
) -> ApiResult<Json<LibraryList>> {
    known_parameters(&q, &["limit", "cursor"])?;
    let (cursor, limit) = cursor_and_limit(&q)?;
    let out = s.store.libraries(cursor, limit).await?;
    let next = (out.len() == limit as usize)
        .then(|| out.last().map(|l| l.seq.to_string()))
        .flatten();
    Ok(Json(LibraryList {
        libraries: out.into_iter().map(LibraryView::new).collect(),
        next_cursor: next,
    }))
}

/// `GET /v1/libraries/{id}?members_limit=&members_cursor=`: counts, progress and a page of
/// members with their jobs' status and primitives.
#[utoipa::path(get, path = "/v1/libraries/{id}", tag = "libraries",
    params(("id" = String, Path, description = "Library id"),
        ("members_limit" = Option<i64>, Query, minimum = 1, maximum = 500, description = "Members per page, default 50"),
        ("members_cursor" = Option<String>, Query, pattern = "^[0-9]{1,18}$", description = "`next_members_cursor` of the previous page")),
    responses((status = 200, description = "The answer", body = LibraryView), (status = 400, description = "An unknown or ill-formed query parameter", body = ErrorBody), (status = 404, description = "No such resource", body = ErrorBody)))]
pub async fn get_library(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Json<LibraryView>> {
    known_parameters(&q, &["members_limit", "members_cursor"])?;
    let renamed: HashMap<String, String> = q
        .iter()
        .map(|(k, v)| (k.trim_start_matches("members_").to_string(), v.clone()))
        .collect();
    let (cursor, limit) = cursor_and_limit(&renamed).map_err(|mut e| {
        e.field = e.field.map(|f| format!("members_{f}"));
        e
    })?;
    let record = s
        .store
        .library(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("library", &id))?;
    let members = s.store.library_members(&id, cursor - 1, limit).await?;
    let next = (members.len() == limit as usize)
        .then(|| members.last().map(|m| (m.index + 1).to_string()))
        .flatten();
    let mut view = LibraryView::new(record);
    view.member_list = Some(members);
    view.next_members_cursor = next;
    Ok(Json(view))
}

/// `DELETE /v1/libraries/{id}`: cancels the members that have not finished and deletes the
/// library with its primitives (their sets, occupancies and edges); the jobs stay.
#[utoipa::path(delete, path = "/v1/libraries/{id}", tag = "libraries",
    params(("id" = String, Path, description = "Library id")),
    responses((status = 200, description = "Deleted", body = LibraryDeletion), (status = 404, description = "No such resource", body = ErrorBody)))]
pub async fn delete_library(
    State(s): State<AppState>,
    caller: Caller,
    IdPath(id): IdPath,
) -> ApiResult<Json<LibraryDeletion>> {
    let library = s
        .store
        .library(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("library", &id))?;
    super::gate::require_owner(&caller, "library", &id, library.owner.as_deref())?;
    let deletion = s
        .store
        .delete_library(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("library", &id))?;
    for job in &deletion.stopping_jobs {
        s.pool.cancel_running(job);
    }
    for p in &deletion.deleted_primitives {
        s.caches.forget(p);
    }
    s.automaton.remove(&deletion.deleted_primitives);
    tracing::info!(
        library = id.as_str(),
        primitives = deletion.deleted_primitives.len(),
        "library deleted"
    );
    Ok(Json(deletion))
}

/// `GET /v1/libraries/{id}/graph`: nodes (valid primitives) and edges with margins.
#[utoipa::path(get, path = "/v1/libraries/{id}/graph", tag = "libraries",
    params(("id" = String, Path, description = "Library id")),
    responses((status = 200, description = "The answer", body = GraphView), (status = 404, description = "No such resource", body = ErrorBody)))]
pub async fn library_graph(
    State(s): State<AppState>,
    IdPath(id): IdPath,
) -> ApiResult<Json<GraphView>> {
    if s.store.library(&id).await?.is_none() {
        return Err(ApiError::not_found("library", &id));
    }
    let (nodes, edges) = s.store.library_graph(&id).await?;
    Ok(Json(GraphView {
        library: id,
        nodes,
        edges,
    }))
}

/// `GET /v1/libraries/{id}/placements?state=…`: the library's primitives that can start
/// from a world state once placed with their initial centre at it (heading and position
/// moved along the invariance), with the placement.
#[utoipa::path(get, path = "/v1/libraries/{id}/placements", tag = "libraries",
    params(("id" = String, Path, description = "Library id"),
        ("state" = String, Query, pattern = r"^-?(0|[1-9][0-9]{0,9})(\.[0-9]{1,12})?(,-?(0|[1-9][0-9]{0,9})(\.[0-9]{1,12})?){0,999}$", description = "Comma-separated world state")),
    responses((status = 200, description = "The answer", body = PlacementList), (status = 400, description = "A missing, unknown or ill-formed query parameter", body = ErrorBody), (status = 404, description = "No such resource", body = ErrorBody)))]
pub async fn library_placements(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Json<PlacementList>> {
    known_parameters(&q, &["state"])?;
    let x = parse_vector(
        "state",
        q.get("state")
            .ok_or_else(|| ApiError::bad_parameter("state", "required: the world state"))?,
    )?;
    if s.store.library(&id).await?.is_none() {
        return Err(ApiError::not_found("library", &id));
    }
    let (nodes, _) = s.store.library_graph(&id).await?;
    s.automaton
        .refresh(&s.store)
        .await
        .map_err(|e| internal(format!("primitive graph: {e}")))?;
    let registry = std::sync::Arc::clone(&s.automaton);
    let placements = tokio::task::spawn_blocking(move || registry.placements(&nodes, &x))
        .await
        .map_err(|e| internal(format!("placements: {e}")))?
        .map_err(|e| ApiError::bad_parameter("state", e.to_string()))?;
    Ok(Json(PlacementList {
        library: id,
        placements: placements
            .into_iter()
            .map(|p| PlacementView {
                links: SelfLink {
                    self_: format!("/v1/primitives/{}", p.id),
                },
                primitive: p.id.clone(),
                placement: p,
            })
            .collect(),
    }))
}

fn parse_time(q: &HashMap<String, String>, name: &str, default: f64) -> ApiResult<f64> {
    match q.get(name) {
        None => Ok(default),
        Some(t) => t
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| ApiError::bad_parameter(name, "a finite number (model time)")),
    }
}

/// `GET /v1/primitives/{id}/occupancy?from=&to=&pose=x,y,psi&mirror=true`: the occupancy
/// polygons of the time intervals meeting `[from, to]` (none when `from > to`), in the primitive's frame or moved to a
/// pose (rotated by ψ about the frame origin, then shifted), optionally of the mirror image.
#[utoipa::path(get, path = "/v1/primitives/{id}/occupancy", tag = "primitives",
    params(("id" = String, Path, description = "Primitive id"),
        ("from" = Option<f64>, Query, description = "Start of the time window (default −∞)"),
        ("to" = Option<f64>, Query, description = "End of the time window (default +∞)"),
        ("pose" = Option<String>, Query, pattern = r"^-?(0|[1-9][0-9]{0,9})(\.[0-9]{1,12})?(,-?(0|[1-9][0-9]{0,9})(\.[0-9]{1,12})?){2}$", description = "`x,y,psi`: the pose of the primitive's frame in the world"),
        ("mirror" = Option<bool>, Query, description = "The occupancy of the primitive's mirror image")),
    responses((status = 200, description = "The answer", body = OccupancyAnswer), (status = 400, description = "An unknown or ill-formed query parameter", body = ErrorBody), (status = 404, description = "No such resource", body = ErrorBody), (status = 409, description = "The primitive has no occupancy (no vehicle) or no mirror image", body = ErrorBody)))]
pub async fn occupancy(
    State(s): State<AppState>,
    IdPath(id): IdPath,
    QueryParams(q): QueryParams,
) -> ApiResult<Json<OccupancyAnswer>> {
    known_parameters(&q, &["from", "to", "pose", "mirror"])?;
    let from = parse_time(&q, "from", f64::NEG_INFINITY)?;
    let to = parse_time(&q, "to", f64::INFINITY)?;
    let pose = match q.get("pose") {
        None => [0.0, 0.0, 0.0],
        Some(t) => {
            let v = parse_vector("pose", t)?;
            <[f64; 3]>::try_from(v.as_slice())
                .map_err(|_| ApiError::bad_parameter("pose", "three numbers: x,y,psi"))?
        }
    };
    let mirror = match q.get("mirror").map(String::as_str) {
        None | Some("false") => false,
        Some("true") => true,
        Some(_) => return Err(ApiError::bad_parameter("mirror", "true or false")),
    };
    let Some((library, origin)) = s.store.primitive_automaton(&id).await? else {
        return Err(ApiError::not_found("primitive", &id));
    };
    let source = if mirror {
        match origin {
            Some(o) => o,
            None => s.store.mirror_of(&id).await?.ok_or_else(|| {
                ApiError::new(
                    StatusCode::CONFLICT,
                    Some("mirror"),
                    format!("primitive {id} has no stored mirror image"),
                )
            })?,
        }
    } else {
        id.clone()
    };
    let no_occupancy = || {
        ApiError::new(
            StatusCode::CONFLICT,
            None,
            format!(
                "primitive {id} has no occupancy: only primitives of a library with a vehicle have one"
            ),
        )
    };
    let library = library.ok_or_else(no_occupancy)?;
    if pose != [0.0, 0.0, 0.0] {
        // The pose moves the plane of the occupancy: the invariance must move it too.
        let spec = s.store.library_spec(&library).await?.unwrap_or_default();
        let spec: Value = serde_json::from_str(&spec).unwrap_or_default();
        let position = &spec["vehicle"]["position"];
        s.automaton
            .refresh(&s.store)
            .await
            .map_err(|e| internal(format!("primitive graph: {e}")))?;
        let inv = s.automaton.invariance_of(&source).unwrap_or_default();
        let rotates = inv
            .rotation
            .as_ref()
            .is_some_and(|r| serde_json::json!(r.position) == *position);
        let shifts = position.as_array().is_some_and(|p| {
            p.iter().all(|k| {
                k.as_u64()
                    .is_some_and(|k| inv.translation.contains(&(k as usize)))
            })
        });
        if !shifts || (pose[2] != 0.0 && !rotates) {
            return Err(ApiError::bad_parameter(
                "pose",
                "this primitive's invariance does not move its position (and heading) that way",
            ));
        }
    }
    // An empty window (from > to) answers no polygons, as the set windows do.
    let rows = if from <= to {
        s.store.occupancy(&source, from, to).await?
    } else {
        Vec::new()
    };
    if rows.is_empty()
        && s.store
            .occupancy(&source, f64::NEG_INFINITY, f64::INFINITY)
            .await?
            .is_empty()
    {
        return Err(no_occupancy());
    }
    let mut occupancy = Vec::with_capacity(rows.len());
    for (t0, t1, text) in rows {
        let polygon: ConvexPolygon = serde_json::from_str(&text)
            .map_err(|e| internal(format!("stored occupancy of {source}: {e}")))?;
        let polygon = if pose == [0.0, 0.0, 0.0] {
            polygon
        } else {
            polygon.moved(pose[2], [pose[0], pose[1]], [false, false])
        };
        occupancy.push(OccupancyView {
            t: [t0, t1],
            polygon,
        });
    }
    Ok(Json(OccupancyAnswer {
        primitive: id,
        source,
        pose,
        mirror,
        occupancy,
    }))
}
