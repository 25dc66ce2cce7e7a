//! The SQLite database file of a data directory: its URL, backups and restores, and the lock
//! that keeps two servers off one directory.

use std::path::Path;

use serde::Serialize;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};

use super::*;

/// How long a SQLite statement waits for another connection's (or process's) write to end.
pub(super) const SQLITE_BUSY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// `sqlite:` and the absolute path, percent-encoded where a URL or sqlx's reading of it would
/// change the name (`%`, `?`, `#`, spaces, non-ASCII).
pub(super) fn sqlite_url(path: &Path) -> StoreResult<String> {
    let text = path.to_str().ok_or_else(|| {
        sqlx::Error::Configuration(
            format!("{}: the path is not valid UTF-8", path.display()).into(),
        )
    })?;
    let mut url = String::from("sqlite:");
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || b"/._-~".contains(&b) {
            url.push(b as char);
        } else {
            url.push_str(&format!("%{b:02X}"));
        }
    }
    Ok(url)
}

/// A database URL with its password replaced by `***` (for messages and logs).
pub fn redacted_url(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((user_info, host)) => {
            let user = user_info.split(':').next().unwrap_or("");
            let hidden = if user_info.contains(':') { ":***" } else { "" };
            format!("{scheme}://{user}{hidden}@{host}{path}")
        }
        None => url.to_string(),
    }
}

/// The database file in a data directory.
pub const DATABASE_FILE: &str = "reachsynth.db";

/// What a backup holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BackupSummary {
    pub jobs: i64,
    pub primitives: i64,
    pub reach_results: i64,
    /// The newest migration applied.
    pub schema_version: i64,
}

/// Opens `path` read-only, runs `PRAGMA integrity_check` and counts its rows; an error names
/// the path and what is wrong.
pub(super) async fn check_database(path: &Path) -> Result<BackupSummary, String> {
    if !path.is_file() {
        return Err(format!("{} is not a file", path.display()));
    }
    let options = SqliteConnectOptions::new().filename(path).read_only(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let bad = |e: sqlx::Error| format!("{} is not a reachsynth database ({e})", path.display());
    let report: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_all(&pool)
        .await
        .map_err(bad)?;
    if report != ["ok"] {
        return Err(format!(
            "{} is corrupt (PRAGMA integrity_check: {})",
            path.display(),
            report.join("; ")
        ));
    }
    let count = |sql: &'static str| {
        let pool = pool.clone();
        async move { sqlx::query_scalar::<_, i64>(sql).fetch_one(&pool).await }
    };
    let summary = BackupSummary {
        jobs: count("SELECT COUNT(*) FROM jobs").await.map_err(bad)?,
        primitives: count("SELECT COUNT(*) FROM primitives")
            .await
            .map_err(bad)?,
        reach_results: count("SELECT COUNT(*) FROM reach_results")
            .await
            .map_err(bad)?,
        schema_version: sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations")
            .fetch_one(&pool)
            .await
            .map_err(bad)?,
    };
    pool.close().await;
    let known = SQLITE_MIGRATIONS.len() as i64;
    if summary.schema_version > known {
        return Err(format!(
            "{} has schema version {}, newer than this reachsynth ({known})",
            path.display(),
            summary.schema_version
        ));
    }
    Ok(summary)
}

/// A process's hold on a data directory: an OS lock on `dir/reachsynth.lock` (released when
/// the process ends, also by `kill -9`). Processes that use the database (`serve`, `worker`)
/// share it; `restore`, which replaces the database file, needs it alone.
#[derive(Debug)]
pub struct DataDirLock {
    _file: std::fs::File,
    pub path: std::path::PathBuf,
}

impl DataDirLock {
    fn open(dir: &Path) -> Result<(std::fs::File, std::path::PathBuf), String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create the data directory {}: {e}", dir.display()))?;
        let path = dir.join("reachsynth.lock");
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open the lock file {}: {e}", path.display()))?;
        Ok((file, path))
    }

    /// A shared hold (several `serve` and `worker` processes on one database).
    pub fn acquire_shared(dir: &Path) -> Result<DataDirLock, String> {
        let (file, path) = Self::open(dir)?;
        match file.try_lock_shared() {
            Ok(()) => Ok(DataDirLock { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(format!(
                "the data directory {} is being restored (lock file {}); try again when the \
                 restore has ended",
                dir.display(),
                path.display()
            )),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(format!("cannot lock {}: {e}", path.display()))
            }
        }
    }

    /// The directory alone, or an error saying it is in use.
    pub fn acquire(dir: &Path) -> Result<DataDirLock, String> {
        let (file, path) = Self::open(dir)?;
        match file.try_lock() {
            Ok(()) => Ok(DataDirLock { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(format!(
                "the data directory {} is in use by a reachsynth process (serve or worker; lock \
                 file {}); stop it or choose another --data-dir",
                dir.display(),
                path.display()
            )),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(format!("cannot lock {}: {e}", path.display()))
            }
        }
    }
}

impl Store {
    /// Copies the database of `dir` to `dest` while it may be in use (`VACUUM INTO`: a
    /// consistent snapshot of the last committed state, compacted), then checks the copy
    /// (`PRAGMA integrity_check`) and counts what it holds. `dest` must not exist.
    pub async fn backup(dir: &Path, dest: &Path) -> Result<BackupSummary, String> {
        let db = dir.join(DATABASE_FILE);
        if !db.exists() {
            return Err(format!("there is no database at {}", db.display()));
        }
        if dest.exists() {
            return Err(format!(
                "{} exists; a backup is written to a new file",
                dest.display()
            ));
        }
        let source = SqliteConnectOptions::new()
            .filename(&db)
            .read_only(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(source)
            .await
            .map_err(|e| format!("{}: {e}", db.display()))?;
        let dest_text = dest
            .to_str()
            .ok_or_else(|| format!("{}: the path is not valid UTF-8", dest.display()))?;
        sqlx::query("VACUUM INTO ?")
            .bind(dest_text)
            .execute(&pool)
            .await
            .map_err(|e| format!("backup of {} to {}: {e}", db.display(), dest.display()))?;
        pool.close().await;
        check_database(dest).await
    }

    /// Puts the backup `src` in place as the database of `dir`, which no process may be using
    /// (its lock is taken). A database already there is kept beside it, renamed
    /// `reachsynth.db.before-restore-<time>` (with its `-wal`), never deleted.
    pub async fn restore(src: &Path, dir: &Path) -> Result<BackupSummary, String> {
        let summary = check_database(src).await?;
        let _lock = DataDirLock::acquire(dir)?;
        let db = dir.join(DATABASE_FILE);
        let stamp = now_rfc3339().replace([':', '.'], "-");
        for suffix in ["", "-wal", "-shm"] {
            let existing = dir.join(format!("{DATABASE_FILE}{suffix}"));
            if existing.exists() {
                let kept = dir.join(format!("{DATABASE_FILE}.before-restore-{stamp}{suffix}"));
                std::fs::rename(&existing, &kept).map_err(|e| {
                    format!(
                        "cannot move {} to {}: {e}",
                        existing.display(),
                        kept.display()
                    )
                })?;
            }
        }
        let partial = dir.join(format!("{DATABASE_FILE}.restoring"));
        std::fs::copy(src, &partial).map_err(|e| {
            format!(
                "cannot copy {} to {}: {e}",
                src.display(),
                partial.display()
            )
        })?;
        std::fs::File::open(&partial)
            .and_then(|f| f.sync_all())
            .map_err(|e| format!("{}: {e}", partial.display()))?;
        std::fs::rename(&partial, &db)
            .map_err(|e| format!("cannot move {} to {}: {e}", partial.display(), db.display()))?;
        Ok(summary)
    }
}
