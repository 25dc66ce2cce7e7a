//! Stored API tokens (migration 0008): name, role, expiry, revocation and quotas, and the
//! SHA-256 of the secret (never the secret; `service::auth` makes and checks them).

use serde::{Deserialize, Serialize};
use sqlx::Row;
use sqlx::any::AnyRow;

use super::{Store, StoreResult, now_rfc3339, rfc3339_of_ms};

/// What a token may do (api/service.md "Access control"). Ordered: each role may do what the
/// ones before it may.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Every GET, and the read-only POST queries (`…/control`).
    Read,
    /// Read, plus creating jobs, libraries and plans, and cancelling or deleting its own.
    Submit,
    /// Everything, including what others own and the tokens.
    Admin,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Read, Role::Submit, Role::Admin];

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Read => "read",
            Role::Submit => "submit",
            Role::Admin => "admin",
        }
    }

    pub fn parse(text: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.as_str() == text)
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Per-owner limits a token carries; `None`: the configured default (`quota_*` settings).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TokenQuotas {
    /// Jobs of the owner that may wait in the queue at once.
    pub max_queued_jobs: Option<i64>,
    /// Jobs of the owner that may run at once.
    pub max_running_jobs: Option<i64>,
    /// Requests per minute (a token bucket holding a minute's worth).
    pub requests_per_minute: Option<i64>,
}

/// A token as listed (no secret, no digest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TokenRecord {
    pub id: String,
    /// The owner of what the token creates; tokens with one name share an owner.
    pub name: String,
    pub role: Role,
    pub created_at: String,
    /// `None`: never expires.
    pub expires_at: Option<String>,
    pub revoked_at: Option<String>,
    #[serde(flatten)]
    pub quotas: TokenQuotas,
}

/// A token with what verifying it needs.
#[derive(Debug, Clone)]
pub struct StoredToken {
    pub record: TokenRecord,
    /// Lower-case hex SHA-256 of the secret.
    pub secret_sha256: String,
    /// Milliseconds since 1970-01-01 UTC; `None`: never.
    pub expires_at_ms: Option<i64>,
    pub revoked: bool,
}

/// A token to store.
#[derive(Debug, Clone)]
pub struct NewToken {
    pub id: String,
    pub name: String,
    pub role: Role,
    pub secret_sha256: String,
    pub expires_at_ms: Option<i64>,
    pub quotas: TokenQuotas,
}

macro_rules! token_columns {
    () => {
        "id, name, role, secret_sha256, created_at, expires_at_ms, revoked_at, \
         max_queued_jobs, max_running_jobs, requests_per_minute"
    };
}

fn token_from_row(r: &AnyRow) -> StoredToken {
    let expires_at_ms: Option<i64> = r.get("expires_at_ms");
    let revoked_at: Option<String> = r.get("revoked_at");
    StoredToken {
        record: TokenRecord {
            id: r.get("id"),
            name: r.get("name"),
            // The column's CHECK admits only the three roles; anything else reads as the
            // weakest.
            role: Role::parse(&r.get::<String, _>("role")).unwrap_or(Role::Read),
            created_at: r.get("created_at"),
            expires_at: expires_at_ms.map(rfc3339_of_ms),
            revoked_at: revoked_at.clone(),
            quotas: TokenQuotas {
                max_queued_jobs: r.get("max_queued_jobs"),
                max_running_jobs: r.get("max_running_jobs"),
                requests_per_minute: r.get("requests_per_minute"),
            },
        },
        secret_sha256: r.get("secret_sha256"),
        expires_at_ms,
        revoked: revoked_at.is_some(),
    }
}

impl Store {
    /// Stores a new token.
    pub async fn insert_token(&self, t: &NewToken) -> StoreResult<TokenRecord> {
        let row = self
            .query(concat!(
                "INSERT INTO tokens (",
                token_columns!(),
                ") VALUES (?, ?, ?, ?, ?, ?, NULL, ?, ?, ?) RETURNING ",
                token_columns!()
            ))
            .bind(&t.id)
            .bind(&t.name)
            .bind(t.role.as_str())
            .bind(&t.secret_sha256)
            .bind(now_rfc3339())
            .bind(t.expires_at_ms)
            .bind(t.quotas.max_queued_jobs)
            .bind(t.quotas.max_running_jobs)
            .bind(t.quotas.requests_per_minute)
            .fetch_one(&self.pool)
            .await?;
        Ok(token_from_row(&row).record)
    }

    /// The token with this id, revoked and expired ones included.
    pub async fn token(&self, id: &str) -> StoreResult<Option<StoredToken>> {
        let row = self
            .query(concat!(
                "SELECT ",
                token_columns!(),
                " FROM tokens WHERE id = ?"
            ))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.as_ref().map(token_from_row))
    }

    /// All tokens, oldest first.
    pub async fn tokens(&self) -> StoreResult<Vec<TokenRecord>> {
        let rows = self
            .query(concat!(
                "SELECT ",
                token_columns!(),
                " FROM tokens ORDER BY created_at, id"
            ))
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(|r| token_from_row(r).record).collect())
    }

    /// Revokes the token with id `id_or_name`, or, when no token has that id, every token of
    /// that name. Answers the tokens it names (already revoked ones unchanged); empty when
    /// none matches.
    pub async fn revoke_tokens(&self, id_or_name: &str) -> StoreResult<Vec<TokenRecord>> {
        let by_id = self.token(id_or_name).await?.is_some();
        let (update, select) = if by_id {
            (
                "UPDATE tokens SET revoked_at = ? WHERE id = ? AND revoked_at IS NULL",
                concat!("SELECT ", token_columns!(), " FROM tokens WHERE id = ?"),
            )
        } else {
            (
                "UPDATE tokens SET revoked_at = ? WHERE name = ? AND revoked_at IS NULL",
                concat!(
                    "SELECT ",
                    token_columns!(),
                    " FROM tokens WHERE name = ? ORDER BY created_at, id"
                ),
            )
        };
        self.query(update)
            .bind(now_rfc3339())
            .bind(id_or_name)
            .execute(&self.pool)
            .await?;
        let rows = self
            .query(select)
            .bind(id_or_name)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(|r| token_from_row(r).record).collect())
    }

    /// Whether any token is usable (not revoked, not expired at `now_ms`).
    pub async fn has_usable_token(&self, now_ms: i64) -> StoreResult<bool> {
        let n: i64 = self
            .query_scalar(
                "SELECT COUNT(*) FROM tokens WHERE revoked_at IS NULL \
                 AND (expires_at_ms IS NULL OR expires_at_ms > ?)",
            )
            .bind(now_ms)
            .fetch_one(&self.pool)
            .await?;
        Ok(n > 0)
    }
}
