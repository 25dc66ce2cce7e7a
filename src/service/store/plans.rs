//! Stored plans (migration 0006): each answered `POST /v1/plan` with its request.

use serde::Serialize;
use sqlx::Row;

use super::{Store, StoreResult, now_rfc3339};

/// A stored plan's metadata.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct PlanRecord {
    pub id: String,
    pub seq: i64,
    pub library: String,
    /// `found` or `no_plan`.
    pub status: String,
    pub created_at: String,
    /// The name of the token that asked for the plan.
    pub owner: Option<String>,
}

impl Store {
    /// Stores a plan: its request and answer (JSON text).
    pub async fn insert_plan(
        &self,
        id: &str,
        library_id: &str,
        found: bool,
        request: &str,
        answer: &str,
        owner: Option<&str>,
    ) -> StoreResult<PlanRecord> {
        self.query(
            "INSERT INTO plans (id, seq, library_id, status, request, answer, created_at, owner) \
             VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM plans), ?, ?, ?, ?, ?, ?)",
        )
        .bind(id)
        .bind(library_id)
        .bind(if found { "found" } else { "no_plan" })
        .bind(request)
        .bind(answer)
        .bind(now_rfc3339())
        .bind(owner)
        .execute(&self.pool)
        .await?;
        Ok(self.plan(id).await?.expect("the plan was just inserted").0)
    }

    /// A plan's record, request and answer (JSON text).
    pub async fn plan(&self, id: &str) -> StoreResult<Option<(PlanRecord, String, String)>> {
        let row = self.query(
            "SELECT id, seq, library_id, status, request, answer, created_at, owner FROM plans WHERE id = ?",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| {
            (
                PlanRecord {
                    id: r.get("id"),
                    seq: r.get("seq"),
                    library: r.get("library_id"),
                    status: r.get("status"),
                    created_at: r.get("created_at"),
                    owner: r.get("owner"),
                },
                r.get("request"),
                r.get("answer"),
            )
        }))
    }
}
