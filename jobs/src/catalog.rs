//! The run catalog: an embedded SQLite database (`catalog.sqlite` in the store; WAL journal; the
//! driver is its one writer) of runs, tasks (status, timings, errors), the latest state of every
//! (job, episode, stage), artifacts, lineage, and a cache of input-file hashes.

use crate::JobError;
use crate::task::{Prev, Reason, Recorded, Status};
use hoiprior_schemas::stage::{Severity, StageWarning};
use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug)]
pub struct Catalog {
    conn: Connection,
    path: PathBuf,
}

/// One finished task as recorded.
#[derive(Debug, Clone, Serialize)]
pub struct TaskRow {
    pub episode: String,
    pub stage: String,
    pub key: String,
    pub reason: String,
    pub status: String,
    pub seconds: f64,
    pub error: Option<String>,
}

/// One run.
#[derive(Debug, Clone, Serialize)]
pub struct RunRow {
    pub run_id: String,
    pub job: String,
    pub job_path: String,
    pub mode: String,
    pub executor: String,
    pub started: f64,
    pub finished: Option<f64>,
    pub status: String,
    pub summary: Option<serde_json::Value>,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS runs(run_id TEXT PRIMARY KEY, job TEXT NOT NULL, job_path TEXT NOT NULL, mode TEXT NOT NULL,
    executor TEXT NOT NULL, started REAL NOT NULL, finished REAL, status TEXT NOT NULL, summary TEXT);
CREATE TABLE IF NOT EXISTS tasks(run_id TEXT NOT NULL, episode TEXT NOT NULL, stage TEXT NOT NULL, key TEXT NOT NULL,
    reason TEXT NOT NULL, status TEXT NOT NULL, seconds REAL NOT NULL, error TEXT, warnings TEXT, finished REAL NOT NULL,
    PRIMARY KEY(run_id, episode, stage));
CREATE TABLE IF NOT EXISTS state(job TEXT NOT NULL, episode TEXT NOT NULL, stage TEXT NOT NULL, key TEXT NOT NULL,
    status TEXT NOT NULL, error TEXT, version TEXT NOT NULL, config_hash TEXT NOT NULL, input_hash TEXT NOT NULL,
    upstream TEXT NOT NULL, run_id TEXT NOT NULL, PRIMARY KEY(job, episode, stage));
CREATE TABLE IF NOT EXISTS artifacts(key TEXT PRIMARY KEY, stage TEXT NOT NULL, episode TEXT NOT NULL, bytes INTEGER NOT NULL,
    created REAL NOT NULL, run_id TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS lineage(key TEXT NOT NULL, input TEXT NOT NULL, PRIMARY KEY(key, input));
CREATE TABLE IF NOT EXISTS file_hashes(path TEXT PRIMARY KEY, size INTEGER NOT NULL, mtime_ns INTEGER NOT NULL, sha256 TEXT NOT NULL);
";

/// The catalog's format (`PRAGMA user_version`). 2: task warnings are structured
/// ([`StageWarning`] JSON objects); 1 (or 0, before versioning): `"stage [code]: message"` strings,
/// migrated on open.
pub const CATALOG_VERSION: i64 = 2;

/// A version-1 warning string (`"align [code]: message"`) as a structured warning; text that does
/// not have that shape becomes the message of an `unknown` stage's `legacy` warning.
pub fn legacy_warning(text: &str) -> StageWarning {
    let parsed = text.split_once(" [").and_then(|(stage, rest)| {
        let (code, message) = rest.split_once("]: ")?;
        (!stage.contains(' ') && !code.contains(' ')).then(|| (stage.to_string(), code.to_string(), message.to_string()))
    });
    let (stage, code, message) = parsed.unwrap_or_else(|| ("unknown".into(), "legacy".into(), text.to_string()));
    StageWarning { stage, severity: Severity::Warning, code, message, hand: None, frame: None }
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl Catalog {
    /// Open (creating) the catalog at `path`.
    pub fn open(path: &Path) -> Result<Catalog, JobError> {
        let conn = Connection::open(path).map_err(|e| JobError::Catalog { path: path.into(), reason: e.to_string() })?;
        let c = Catalog { conn, path: path.into() };
        c.conn
            .pragma_update(None, "journal_mode", "WAL")
            .and_then(|_| c.conn.pragma_update(None, "synchronous", "NORMAL"))
            .and_then(|_| c.conn.busy_timeout(std::time::Duration::from_secs(30)))
            .and_then(|_| c.conn.execute_batch(SCHEMA))
            .map_err(|e| c.err(e))?;
        c.migrate()?;
        Ok(c)
    }

    /// Bring an older catalog to [`CATALOG_VERSION`] in one transaction; refuse a newer one.
    fn migrate(&self) -> Result<(), JobError> {
        let version: i64 = self.conn.pragma_query_value(None, "user_version", |r| r.get(0)).map_err(|e| self.err(e))?;
        if version > CATALOG_VERSION {
            return Err(JobError::Catalog {
                path: self.path.clone(),
                reason: format!("catalog format {version} is newer than this hoiprior reads ({CATALOG_VERSION}): use a newer hoiprior"),
            });
        }
        if version == CATALOG_VERSION {
            return Ok(());
        }
        let tx = self.conn.unchecked_transaction().map_err(|e| self.err(e))?;
        let rows: Vec<(String, String, String, String)> = {
            let mut st =
                tx.prepare("SELECT run_id, episode, stage, warnings FROM tasks WHERE warnings IS NOT NULL").map_err(|e| self.err(e))?;
            let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))).map_err(|e| self.err(e))?;
            rows.collect::<Result<_, _>>().map_err(|e| self.err(e))?
        };
        for (run_id, episode, stage, text) in rows {
            let Ok(old) = serde_json::from_str::<Vec<String>>(&text) else { continue };
            let new: Vec<StageWarning> = old.iter().map(|w| legacy_warning(w)).collect();
            tx.execute(
                "UPDATE tasks SET warnings = ?4 WHERE run_id = ?1 AND episode = ?2 AND stage = ?3",
                params![run_id, episode, stage, serde_json::to_string(&new).expect("warnings serialize")],
            )
            .map_err(|e| self.err(e))?;
        }
        tx.pragma_update(None, "user_version", CATALOG_VERSION).map_err(|e| self.err(e))?;
        tx.commit().map_err(|e| self.err(e))
    }

    fn err(&self, e: rusqlite::Error) -> JobError {
        JobError::Catalog { path: self.path.clone(), reason: e.to_string() }
    }

    /// Mark runs that never finished (their driver was killed) as `interrupted`; how many.
    pub fn close_interrupted(&self) -> Result<usize, JobError> {
        self.conn.execute("UPDATE runs SET status = 'interrupted' WHERE status = 'running'", []).map_err(|e| self.err(e))
    }

    pub fn begin_run(&self, run_id: &str, job: &str, job_path: &Path, mode: &str, executor: &str) -> Result<(), JobError> {
        self.conn
            .execute(
                "INSERT INTO runs(run_id, job, job_path, mode, executor, started, status) VALUES (?1, ?2, ?3, ?4, ?5, ?6, 'running')",
                params![run_id, job, job_path.display().to_string(), mode, executor, now()],
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    pub fn finish_run(&self, run_id: &str, status: &str, summary: &serde_json::Value) -> Result<(), JobError> {
        self.conn
            .execute(
                "UPDATE runs SET finished = ?2, status = ?3, summary = ?4 WHERE run_id = ?1",
                params![run_id, now(), status, summary.to_string()],
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// The last state of every (episode, stage) of `job`.
    pub fn states(&self, job: &str) -> Result<BTreeMap<(String, String), Prev>, JobError> {
        let mut st = self
            .conn
            .prepare("SELECT episode, stage, key, status, version, config_hash, input_hash, upstream FROM state WHERE job = ?1")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([job], |r| {
                let upstream: String = r.get(7)?;
                Ok((
                    (r.get::<_, String>(0)?, r.get::<_, String>(1)?),
                    Prev {
                        key: r.get(2)?,
                        status: r.get(3)?,
                        version: r.get(4)?,
                        config_hash: r.get(5)?,
                        input_hash: r.get(6)?,
                        upstream: serde_json::from_str(&upstream).unwrap_or_default(),
                    },
                ))
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// Record one episode's finished tasks in one transaction: task rows, the new state, the
    /// artifacts and their lineage.
    pub fn record(&mut self, run_id: &str, job: &str, tasks: &[Recorded<'_>]) -> Result<(), JobError> {
        let path = self.path.clone();
        let err = |e: rusqlite::Error| JobError::Catalog { path: path.clone(), reason: e.to_string() };
        let tx = self.conn.transaction().map_err(err)?;
        let t = now();
        for r in tasks {
            tx.execute(
                "INSERT OR REPLACE INTO tasks(run_id, episode, stage, key, reason, status, seconds, error, warnings, finished)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
                params![
                    run_id,
                    r.episode,
                    r.task.stage,
                    r.task.key,
                    r.task.reason.as_str(),
                    r.result.status.as_str(),
                    r.result.seconds,
                    r.result.error,
                    serde_json::to_string(&r.result.warnings).expect("warnings serialize"),
                    t
                ],
            )
            .map_err(err)?;
            if r.result.status == Status::Skipped && r.task.reason == Reason::NotRequested {
                continue;
            }
            tx.execute(
                "INSERT OR REPLACE INTO state(job, episode, stage, key, status, error, version, config_hash, input_hash, upstream, run_id)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                params![
                    job,
                    r.episode,
                    r.task.stage,
                    r.task.key,
                    if r.result.status == Status::Skipped { "ok" } else { r.result.status.as_str() },
                    r.result.error,
                    r.task.version,
                    r.task.config_hash,
                    r.input_hash,
                    serde_json::to_string(&r.task.upstream).expect("map serializes"),
                    run_id
                ],
            )
            .map_err(err)?;
            if r.result.status == Status::Ok {
                tx.execute(
                    "INSERT OR REPLACE INTO artifacts(key, stage, episode, bytes, created, run_id) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                    params![r.task.key, r.task.stage, r.episode, r.result.bytes as i64, t, run_id],
                )
                .map_err(err)?;
                for k in r.task.upstream.values() {
                    tx.execute("INSERT OR IGNORE INTO lineage(key, input) VALUES (?1, ?2)", params![r.task.key, k]).map_err(err)?;
                }
                tx.execute(
                    "INSERT OR IGNORE INTO lineage(key, input) VALUES (?1, ?2)",
                    params![r.task.key, format!("source:{}", r.input_hash)],
                )
                .map_err(err)?;
            }
        }
        tx.commit().map_err(err)
    }

    /// The cached SHA-256 of `path` when its size and modification time are unchanged.
    pub fn cached_hash(&self, path: &Path, size: u64, mtime_ns: i64) -> Result<Option<String>, JobError> {
        self.conn
            .query_row(
                "SELECT sha256 FROM file_hashes WHERE path = ?1 AND size = ?2 AND mtime_ns = ?3",
                params![path.display().to_string(), size as i64, mtime_ns],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    pub fn store_hash(&self, path: &Path, size: u64, mtime_ns: i64, sha: &str) -> Result<(), JobError> {
        self.conn
            .execute(
                "INSERT OR REPLACE INTO file_hashes(path, size, mtime_ns, sha256) VALUES (?1, ?2, ?3, ?4)",
                params![path.display().to_string(), size as i64, mtime_ns, sha],
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// A run by id, or the latest run when `run_id` is `None`.
    pub fn run(&self, run_id: Option<&str>) -> Result<Option<RunRow>, JobError> {
        let sql = "SELECT run_id, job, job_path, mode, executor, started, finished, status, summary FROM runs";
        let map = |r: &rusqlite::Row<'_>| {
            let summary: Option<String> = r.get(8)?;
            Ok(RunRow {
                run_id: r.get(0)?,
                job: r.get(1)?,
                job_path: r.get(2)?,
                mode: r.get(3)?,
                executor: r.get(4)?,
                started: r.get(5)?,
                finished: r.get(6)?,
                status: r.get(7)?,
                summary: summary.and_then(|s| serde_json::from_str(&s).ok()),
            })
        };
        match run_id {
            Some(id) => self.conn.query_row(&format!("{sql} WHERE run_id = ?1"), [id], map),
            None => self.conn.query_row(&format!("{sql} ORDER BY started DESC, rowid DESC LIMIT 1"), [], map),
        }
        .optional()
        .map_err(|e| self.err(e))
    }

    /// The tasks of a run, sorted by episode and stage.
    pub fn tasks(&self, run_id: &str) -> Result<Vec<TaskRow>, JobError> {
        let mut st = self
            .conn
            .prepare("SELECT episode, stage, key, reason, status, seconds, error FROM tasks WHERE run_id = ?1 ORDER BY episode, stage")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([run_id], |r| {
                Ok(TaskRow {
                    episode: r.get(0)?,
                    stage: r.get(1)?,
                    key: r.get(2)?,
                    reason: r.get(3)?,
                    status: r.get(4)?,
                    seconds: r.get(5)?,
                    error: r.get(6)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// Keys of the artifacts the latest state of any job still points to.
    pub fn referenced(&self) -> Result<std::collections::BTreeSet<String>, JobError> {
        let mut st = self.conn.prepare("SELECT key FROM state WHERE status = 'ok'").map_err(|e| self.err(e))?;
        let rows = st.query_map([], |r| r.get::<_, String>(0)).map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    pub fn forget_artifact(&self, key: &str) -> Result<(), JobError> {
        self.conn.execute("DELETE FROM artifacts WHERE key = ?1", [key]).map(|_| ()).map_err(|e| self.err(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_version_1_catalog_is_migrated_and_a_newer_one_refused() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("catalog.sqlite");
        {
            let conn = Connection::open(&path).unwrap();
            conn.execute_batch(SCHEMA).unwrap();
            conn.execute(
                "INSERT INTO tasks(run_id, episode, stage, key, reason, status, seconds, error, warnings, finished)
                 VALUES ('r', 'e', 'align', 'k', 'new', 'ok', 1.0, NULL, ?1, 0.0)",
                [r#"["align [no_contact_possible]: the right hand is far", "free text"]"#],
            )
            .unwrap();
        }
        let c = Catalog::open(&path).unwrap();
        let text: String = c.conn.query_row("SELECT warnings FROM tasks", [], |r| r.get(0)).unwrap();
        let w: Vec<StageWarning> = serde_json::from_str(&text).unwrap();
        assert_eq!(
            (w[0].stage.as_str(), w[0].code.as_str(), w[0].message.as_str()),
            ("align", "no_contact_possible", "the right hand is far")
        );
        assert_eq!((w[1].stage.as_str(), w[1].code.as_str(), w[1].message.as_str()), ("unknown", "legacy", "free text"));
        let v: i64 = c.conn.pragma_query_value(None, "user_version", |r| r.get(0)).unwrap();
        assert_eq!(v, CATALOG_VERSION);
        drop(c);
        // Opening again changes nothing; a newer format is refused with a message naming the file.
        Catalog::open(&path).unwrap();
        Connection::open(&path).unwrap().pragma_update(None, "user_version", CATALOG_VERSION + 1).unwrap();
        let e = Catalog::open(&path).unwrap_err().to_string();
        assert!(e.contains("catalog.sqlite") && e.contains("newer"), "{e}");
    }
}
