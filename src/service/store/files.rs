//! The SQLite database file of a data directory: its URL, backups and restores, and the lock
//! that keeps two servers off one directory.

use std::path::{Path, PathBuf};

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

/// What went wrong with a data directory, its lock, a database file, a backup or a restore.
/// Every message names the path.
#[derive(Debug, thiserror::Error)]
pub enum DataDirError {
    /// A file-system operation on `path` failed (`what`: "cannot create the data directory",
    /// "cannot open the lock file", "cannot lock", …).
    #[error("{what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    /// Moving or copying `from` to `to` failed.
    #[error("cannot {verb} {} to {}: {source}", from.display(), to.display())]
    Transfer {
        verb: &'static str,
        from: PathBuf,
        to: PathBuf,
        source: std::io::Error,
    },
    /// Another process holds the lock: `restore` restoring (for `serve`/`worker`) or a
    /// `serve`/`worker` using the directory (for `restore`).
    #[error("{}", busy_message(dir, lock, *restoring))]
    Busy {
        dir: PathBuf,
        lock: PathBuf,
        restoring: bool,
    },
    /// The path is not what it must be ("is not a file", "exists; a backup is written to a
    /// new file", "the path is not valid UTF-8", "there is no database at").
    #[error("{}", path_message(path, what))]
    Path { path: PathBuf, what: PathProblem },
    /// The database at `path` could not be opened, read or written.
    #[error("{context}: {source}")]
    Database {
        context: String,
        source: sqlx::Error,
    },
    /// `path` is a SQLite file without reachsynth's tables.
    #[error("{} is not a reachsynth database ({source})", path.display())]
    NotReachsynth { path: PathBuf, source: sqlx::Error },
    /// `PRAGMA integrity_check` reports problems.
    #[error("{} is corrupt (PRAGMA integrity_check: {report})", path.display())]
    Corrupt { path: PathBuf, report: String },
    /// The database was written by a newer reachsynth.
    #[error("{} has schema version {found}, newer than this reachsynth ({known})", path.display())]
    NewerSchema {
        path: PathBuf,
        found: i64,
        known: i64,
    },
}

/// What is wrong with a path of [`DataDirError::Path`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathProblem {
    NotAFile,
    Exists,
    NotUtf8,
    NoDatabase,
}

fn path_message(path: &Path, what: &PathProblem) -> String {
    let p = path.display();
    match what {
        PathProblem::NotAFile => format!("{p} is not a file"),
        PathProblem::Exists => format!("{p} exists; a backup is written to a new file"),
        PathProblem::NotUtf8 => format!("{p}: the path is not valid UTF-8"),
        PathProblem::NoDatabase => format!("there is no database at {p}"),
    }
}

fn busy_message(dir: &Path, lock: &Path, restoring: bool) -> String {
    if restoring {
        format!(
            "the data directory {} is being restored (lock file {}); try again when the \
             restore has ended",
            dir.display(),
            lock.display()
        )
    } else {
        format!(
            "the data directory {} is in use by a reachsynth process (serve or worker; lock \
             file {}); stop it or choose another --data-dir",
            dir.display(),
            lock.display()
        )
    }
}

fn io_error(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> DataDirError {
    let path = path.to_path_buf();
    move |source| DataDirError::Io { what, path, source }
}

fn transfer_error(
    verb: &'static str,
    from: &Path,
    to: &Path,
) -> impl FnOnce(std::io::Error) -> DataDirError {
    let (from, to) = (from.to_path_buf(), to.to_path_buf());
    move |source| DataDirError::Transfer {
        verb,
        from,
        to,
        source,
    }
}

fn database_error(context: String) -> impl FnOnce(sqlx::Error) -> DataDirError {
    move |source| DataDirError::Database { context, source }
}

/// Opens `path` read-only, runs `PRAGMA integrity_check` and counts its rows; an error names
/// the path and what is wrong.
pub(super) async fn check_database(path: &Path) -> Result<BackupSummary, DataDirError> {
    if !path.is_file() {
        return Err(DataDirError::Path {
            path: path.to_path_buf(),
            what: PathProblem::NotAFile,
        });
    }
    let options = SqliteConnectOptions::new().filename(path).read_only(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .map_err(database_error(path.display().to_string()))?;
    let bad = |source: sqlx::Error| DataDirError::NotReachsynth {
        path: path.to_path_buf(),
        source,
    };
    let report: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_all(&pool)
        .await
        .map_err(bad)?;
    if report != ["ok"] {
        return Err(DataDirError::Corrupt {
            path: path.to_path_buf(),
            report: report.join("; "),
        });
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
        return Err(DataDirError::NewerSchema {
            path: path.to_path_buf(),
            found: summary.schema_version,
            known,
        });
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
    fn open(dir: &Path) -> Result<(std::fs::File, std::path::PathBuf), DataDirError> {
        std::fs::create_dir_all(dir).map_err(io_error("cannot create the data directory", dir))?;
        let path = dir.join("reachsynth.lock");
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_error("cannot open the lock file", &path))?;
        Ok((file, path))
    }

    /// A shared hold (several `serve` and `worker` processes on one database).
    pub fn acquire_shared(dir: &Path) -> Result<DataDirLock, DataDirError> {
        let (file, path) = Self::open(dir)?;
        match file.try_lock_shared() {
            Ok(()) => Ok(DataDirLock { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(DataDirError::Busy {
                dir: dir.to_path_buf(),
                lock: path,
                restoring: true,
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io_error("cannot lock", &path)(e)),
        }
    }

    /// The directory alone, or an error saying it is in use.
    pub fn acquire(dir: &Path) -> Result<DataDirLock, DataDirError> {
        let (file, path) = Self::open(dir)?;
        match file.try_lock() {
            Ok(()) => Ok(DataDirLock { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(DataDirError::Busy {
                dir: dir.to_path_buf(),
                lock: path,
                restoring: false,
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io_error("cannot lock", &path)(e)),
        }
    }
}

impl Store {
    /// Copies the database of `dir` to `dest` while it may be in use (`VACUUM INTO`: a
    /// consistent snapshot of the last committed state, compacted), then checks the copy
    /// (`PRAGMA integrity_check`) and counts what it holds. `dest` must not exist.
    pub async fn backup(dir: &Path, dest: &Path) -> Result<BackupSummary, DataDirError> {
        let db = dir.join(DATABASE_FILE);
        if !db.exists() {
            return Err(DataDirError::Path {
                path: db,
                what: PathProblem::NoDatabase,
            });
        }
        if dest.exists() {
            return Err(DataDirError::Path {
                path: dest.to_path_buf(),
                what: PathProblem::Exists,
            });
        }
        let source = SqliteConnectOptions::new()
            .filename(&db)
            .read_only(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(source)
            .await
            .map_err(database_error(db.display().to_string()))?;
        let dest_text = dest.to_str().ok_or_else(|| DataDirError::Path {
            path: dest.to_path_buf(),
            what: PathProblem::NotUtf8,
        })?;
        sqlx::query("VACUUM INTO ?")
            .bind(dest_text)
            .execute(&pool)
            .await
            .map_err(database_error(format!(
                "backup of {} to {}",
                db.display(),
                dest.display()
            )))?;
        pool.close().await;
        check_database(dest).await
    }

    /// Puts the backup `src` in place as the database of `dir`, which no process may be using
    /// (its lock is taken). A database already there is kept beside it, renamed
    /// `reachsynth.db.before-restore-<time>` (with its `-wal`), never deleted.
    pub async fn restore(src: &Path, dir: &Path) -> Result<BackupSummary, DataDirError> {
        let summary = check_database(src).await?;
        let _lock = DataDirLock::acquire(dir)?;
        let db = dir.join(DATABASE_FILE);
        let stamp = now_rfc3339().replace([':', '.'], "-");
        for suffix in ["", "-wal", "-shm"] {
            let existing = dir.join(format!("{DATABASE_FILE}{suffix}"));
            if existing.exists() {
                let kept = dir.join(format!("{DATABASE_FILE}.before-restore-{stamp}{suffix}"));
                std::fs::rename(&existing, &kept)
                    .map_err(transfer_error("move", &existing, &kept))?;
            }
        }
        let partial = dir.join(format!("{DATABASE_FILE}.restoring"));
        std::fs::copy(src, &partial).map_err(transfer_error("copy", src, &partial))?;
        std::fs::File::open(&partial)
            .and_then(|f| f.sync_all())
            .map_err(io_error("cannot write", &partial))?;
        std::fs::rename(&partial, &db).map_err(transfer_error("move", &partial, &db))?;
        Ok(summary)
    }
}
