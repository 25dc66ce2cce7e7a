//! Store of the maneuver automaton's graph: primitives with their mirror images and occupancy
//! polygons, the edges among them, and the changes a cache catches up with (migration 0005).

use sqlx::any::AnyRow;
use sqlx::{AnyConnection, Row};

use super::{
    Backend, ClaimedJob, PrimitiveRows, Store, StoreResult, bump_change, insert_primitive,
    mark_succeeded,
};
use crate::planner::{Edge, Occupancy};

/// A primitive to store with its place in the automaton.
#[derive(Debug, Clone)]
pub struct NewPrimitive<'a> {
    pub id: String,
    pub rows: &'a PrimitiveRows,
    /// Mirror images: the primitive they mirror.
    pub origin: Option<String>,
    pub library_id: Option<String>,
    /// Model and invariance (the graph the primitive belongs to).
    pub class: String,
    pub occupancy: Vec<Occupancy>,
}

/// A primitive as the automaton loads it at start-up.
#[derive(Debug, Clone)]
pub struct GraphRow {
    pub id: String,
    pub seq: i64,
    pub valid: bool,
    /// `None`: stored before the graph existed (the class comes from the document).
    pub class: Option<String>,
    pub initial_set: String,
    pub final_set: String,
}

/// Inserts primitives (with occupancy and automaton columns) and the edges among stored
/// primitives (edges naming a primitive that is not stored are skipped).
pub(super) async fn insert_primitives_and_edges(
    b: Backend,
    tx: &mut AnyConnection,
    job: &ClaimedJob,
    primitives: &[NewPrimitive<'_>],
    edges: &[Edge],
) -> StoreResult<()> {
    for p in primitives {
        insert_primitive(b, &mut *tx, job, &p.id, p.rows).await?;
        b.query("UPDATE primitives SET library_id = ?, origin = ?, class = ? WHERE id = ?")
            .bind(&p.library_id)
            .bind(&p.origin)
            .bind(&p.class)
            .bind(&p.id)
            .execute(&mut *tx)
            .await?;
        for (idx, o) in p.occupancy.iter().enumerate() {
            b.query(
                "INSERT INTO occupancies (primitive_id, idx, t0, t1, polygon) VALUES (?, ?, ?, ?, ?)",
            )
            .bind(&p.id)
            .bind(idx as i64)
            .bind(o.t[0])
            .bind(o.t[1])
            .bind(serde_json::to_string(&o.polygon).expect("polygons serialize"))
            .execute(&mut *tx)
            .await?;
        }
    }
    insert_edges(b, tx, edges).await
}

pub(super) async fn insert_edges(
    b: Backend,
    tx: &mut AnyConnection,
    edges: &[Edge],
) -> StoreResult<()> {
    for e in edges {
        b.query(
            "INSERT INTO edges (from_id, to_id, margin) SELECT ?, ?, ? \
             WHERE EXISTS (SELECT 1 FROM primitives WHERE id = ?) \
             AND EXISTS (SELECT 1 FROM primitives WHERE id = ?) \
             ON CONFLICT (from_id, to_id) DO UPDATE SET margin = excluded.margin",
        )
        .bind(&e.from)
        .bind(&e.to)
        .bind(e.margin)
        .bind(&e.from)
        .bind(&e.to)
        .execute(&mut *tx)
        .await?;
    }
    Ok(())
}

impl Store {
    /// Stores a job's primitives (a member and its mirror image) with their occupancies and
    /// the edges, and marks the job succeeded, in one transaction. The job's `primitive_id`
    /// is the first primitive. `false`, with nothing stored, if the job's worker no longer holds
    /// its lease.
    pub async fn finish_with_primitives(
        &self,
        change: GraphChange,
        job: &ClaimedJob,
        primitives: &[NewPrimitive<'_>],
        edges: &[Edge],
    ) -> StoreResult<bool> {
        let mut tx = change.tx;
        let first = primitives.first().map(|p| p.id.as_str());
        if !mark_succeeded(self.backend, &mut tx, job, first).await? {
            tx.rollback().await?;
            return Ok(false);
        }
        insert_primitives_and_edges(self.backend, &mut tx, job, primitives, edges).await?;
        tx.commit().await?;
        Ok(true)
    }

    /// Every primitive with what the automaton needs to load it, in storage order.
    pub async fn graph_rows(&self) -> StoreResult<Vec<GraphRow>> {
        let mut conn = self.pool.acquire().await?;
        graph_rows_after(self.backend, &mut conn, i64::MIN).await
    }

    /// Begins a change of the primitives (their graph): a transaction that holds the change
    /// lock ([`bump_change`]) until [`Store::finish_with_primitives`] or
    /// [`Store::insert_imported_library`] commits it (or it is dropped, which rolls it back).
    pub async fn begin_graph_change(&self) -> StoreResult<GraphChange> {
        let mut tx = self.pool.begin().await?;
        let counter = bump_change(self.backend, &mut tx, "primitives").await?;
        Ok(GraphChange {
            tx,
            backend: self.backend,
            counter,
        })
    }

    /// What changed among the primitives since the cursor, without a lock: the change counter,
    /// the primitives stored after `after_seq` and the ids of all stored primitives (read in
    /// one transaction).
    pub async fn primitive_changes(&self, after_seq: i64) -> StoreResult<PrimitiveChanges> {
        let mut tx = self.pool.begin().await?;
        let counter = self
            .query_scalar::<i64>("SELECT counter FROM changes WHERE name = 'primitives'")
            .fetch_one(&mut *tx)
            .await?;
        let rows = graph_rows_after(self.backend, &mut tx, after_seq).await?;
        let ids = primitive_ids(self.backend, &mut tx).await?;
        tx.commit().await?;
        Ok(PrimitiveChanges { counter, rows, ids })
    }

    /// Puts a primitive stored before the graph existed into its class, with its edges.
    pub async fn set_class_with_edges(
        &self,
        id: &str,
        class: &str,
        edges: &[Edge],
    ) -> StoreResult<()> {
        let mut tx = self.pool.begin().await?;
        // First: the counter's row lock orders primitive changes ([`bump_change`]).
        bump_change(self.backend, &mut tx, "primitives").await?;
        self.query("UPDATE primitives SET class = ? WHERE id = ?")
            .bind(class)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        insert_edges(self.backend, &mut tx, edges).await?;
        tx.commit().await
    }

    /// The stored document text of a primitive (without its sets).
    pub async fn primitive_document(&self, id: &str) -> StoreResult<Option<String>> {
        self.query_scalar("SELECT document FROM primitives WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// Edges leaving a primitive, best margin first.
    pub async fn edges_from(&self, id: &str) -> StoreResult<Vec<Edge>> {
        let rows = self.query(
            "SELECT from_id, to_id, margin FROM edges WHERE from_id = ? ORDER BY margin DESC, to_id",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(edge_from_row).collect())
    }

    /// The graph of a library: its primitives (in storage order) and the edges among them.
    pub async fn library_graph(&self, id: &str) -> StoreResult<(Vec<String>, Vec<Edge>)> {
        let nodes: Vec<String> = self
            .query_scalar(
                "SELECT id FROM primitives WHERE library_id = ? AND valid = 1 ORDER BY seq",
            )
            .bind(id)
            .fetch_all(&self.pool)
            .await?;
        let rows = self
            .query(
                "SELECT e.from_id, e.to_id, e.margin FROM edges e \
             JOIN primitives a ON a.id = e.from_id JOIN primitives b ON b.id = e.to_id \
             WHERE a.library_id = ? AND b.library_id = ? ORDER BY e.from_id, e.to_id",
            )
            .bind(id)
            .bind(id)
            .fetch_all(&self.pool)
            .await?;
        Ok((nodes, rows.iter().map(edge_from_row).collect()))
    }

    /// The occupancy polygons (JSON) of a primitive whose intervals meet `[from, to]`.
    pub async fn occupancy(
        &self,
        id: &str,
        from: f64,
        to: f64,
    ) -> StoreResult<Vec<(f64, f64, String)>> {
        let rows = self.query(
            "SELECT t0, t1, polygon FROM occupancies WHERE primitive_id = ? AND t1 >= ? AND t0 <= ? \
             ORDER BY idx",
        )
        .bind(id)
        .bind(from)
        .bind(to)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .iter()
            .map(|r| (r.get("t0"), r.get("t1"), r.get("polygon")))
            .collect())
    }

    /// The library a primitive belongs to and the primitive it mirrors.
    pub async fn primitive_automaton(
        &self,
        id: &str,
    ) -> StoreResult<Option<(Option<String>, Option<String>)>> {
        let row = self
            .query("SELECT library_id, origin FROM primitives WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| (r.get("library_id"), r.get("origin"))))
    }

    /// Ids and sequence numbers of primitives among `ids` (unknown ids are skipped).
    pub async fn primitive_seqs(&self, ids: &[String]) -> StoreResult<Vec<(String, i64)>> {
        let mut out = Vec::new();
        for chunk in ids.chunks(500) {
            let placeholders = vec!["?"; chunk.len()].join(",");
            let sql = format!("SELECT id, seq FROM primitives WHERE id IN ({placeholders})");
            let mut q = self.backend.dynamic_query(&sql);
            for id in chunk {
                q = q.bind(id);
            }
            for r in q.fetch_all(&self.pool).await? {
                out.push((r.get("id"), r.get("seq")));
            }
        }
        Ok(out)
    }
}

/// A change of the primitives in progress ([`Store::begin_graph_change`]).
pub struct GraphChange {
    pub(super) tx: sqlx::Transaction<'static, sqlx::Any>,
    backend: Backend,
    /// The change counter with this change counted: the store held `counter − 1` changes when
    /// the lock was taken.
    pub counter: i64,
}

impl GraphChange {
    /// What other processes changed before this one took the lock ([`Store::primitive_changes`]).
    pub async fn changes(&mut self, after_seq: i64) -> StoreResult<PrimitiveChanges> {
        let rows = graph_rows_after(self.backend, &mut self.tx, after_seq).await?;
        let ids = primitive_ids(self.backend, &mut self.tx).await?;
        Ok(PrimitiveChanges {
            counter: self.counter - 1,
            rows,
            ids,
        })
    }
}

/// The primitives' state as a cache needs it to catch up ([`Store::primitive_changes`]).
#[derive(Debug, Clone)]
pub struct PrimitiveChanges {
    /// The change counter this state corresponds to.
    pub counter: i64,
    /// Primitives stored after the cursor, in storage order.
    pub rows: Vec<GraphRow>,
    /// Every stored primitive.
    pub ids: Vec<String>,
}

async fn graph_rows_after(
    b: Backend,
    conn: &mut AnyConnection,
    after_seq: i64,
) -> StoreResult<Vec<GraphRow>> {
    let rows = b
        .query(
            "SELECT id, seq, valid, class, initial_set, final_set FROM primitives WHERE seq > ? \
             ORDER BY seq",
        )
        .bind(after_seq)
        .fetch_all(&mut *conn)
        .await?;
    Ok(rows
        .iter()
        .map(|r| GraphRow {
            id: r.get("id"),
            seq: r.get("seq"),
            valid: r.get::<i64, _>("valid") != 0,
            class: r.get("class"),
            initial_set: r.get("initial_set"),
            final_set: r.get("final_set"),
        })
        .collect())
}

async fn primitive_ids(b: Backend, conn: &mut AnyConnection) -> StoreResult<Vec<String>> {
    b.query_scalar("SELECT id FROM primitives ORDER BY seq")
        .fetch_all(&mut *conn)
        .await
}

fn edge_from_row(r: &AnyRow) -> Edge {
    Edge {
        from: r.get("from_id"),
        to: r.get("to_id"),
        margin: r.get("margin"),
    }
}

impl Store {
    /// The stored mirror image of a primitive, if any.
    pub async fn mirror_of(&self, id: &str) -> StoreResult<Option<String>> {
        self.query_scalar("SELECT id FROM primitives WHERE origin = ? ORDER BY seq LIMIT 1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }
}
