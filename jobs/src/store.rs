//! The content-addressed artifact store: one folder per task key under `objects/`, written in
//! `tmp/` and renamed into place (files fsynced first), so an artifact is either whole or absent.
//! A plain folder, so any path a cluster shares works.

use crate::JobError;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
}

fn io(path: &Path, what: &str, e: std::io::Error) -> JobError {
    JobError::Io { path: path.into(), reason: format!("{what}: {e}") }
}

/// fsync every file under `dir` and the folder itself.
fn sync_tree(dir: &Path) -> Result<u64, JobError> {
    let mut bytes = 0;
    for e in std::fs::read_dir(dir).map_err(|e| io(dir, "cannot list", e))? {
        let p = e.map_err(|e| io(dir, "cannot list", e))?.path();
        if p.is_dir() {
            bytes += sync_tree(&p)?;
        } else {
            let f = std::fs::File::open(&p).map_err(|e| io(&p, "cannot open", e))?;
            f.sync_all().map_err(|e| io(&p, "cannot sync", e))?;
            bytes += f.metadata().map(|m| m.len()).unwrap_or(0);
        }
    }
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(bytes)
}

impl Store {
    /// Open (creating) the store at `root`.
    pub fn open(root: &Path) -> Result<Store, JobError> {
        for sub in ["objects", "tmp"] {
            let d = root.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| io(&d, "cannot create the artifact store", e))?;
        }
        Ok(Store { root: root.to_path_buf() })
    }

    /// The store at `root` without creating anything (for read-only use).
    pub fn at(root: &Path) -> Store {
        Store { root: root.to_path_buf() }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Take the store's exclusive lock (`lock` beside the catalog; released when the file is
    /// dropped or the process dies); `busy` is the error's reason when another process holds it.
    pub fn lock(&self, busy: &str) -> Result<std::fs::File, JobError> {
        let path = self.root.join("lock");
        let f =
            std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path).map_err(|e| io(&path, "cannot open", e))?;
        f.try_lock().map_err(|_| JobError::Io { path: path.clone(), reason: busy.into() })?;
        Ok(f)
    }

    /// The folder of artifact `key` (present only when complete).
    pub fn path(&self, key: &str) -> PathBuf {
        self.root.join("objects").join(&key[..2.min(key.len())]).join(key)
    }

    pub fn has(&self, key: &str) -> bool {
        self.path(key).is_dir()
    }

    /// A fresh, empty staging folder for artifact `key`.
    pub fn staging(&self, key: &str) -> Result<PathBuf, JobError> {
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        let tmp = self.root.join("tmp").join(format!("{key}.{}.{nanos}", std::process::id()));
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, "cannot create a staging folder", e))?;
        Ok(tmp)
    }

    /// Move the staged folder `tmp` into place as artifact `key`; the artifact's size in bytes.
    /// When another worker committed the same key first, its copy is kept (same key, same bytes).
    pub fn commit(&self, tmp: &Path, key: &str) -> Result<u64, JobError> {
        let bytes = sync_tree(tmp)?;
        let dst = self.path(key);
        let parent = dst.parent().expect("objects/xx");
        std::fs::create_dir_all(parent).map_err(|e| io(parent, "cannot create", e))?;
        match std::fs::rename(tmp, &dst) {
            Ok(()) => {
                if let Ok(d) = std::fs::File::open(parent) {
                    let _ = d.sync_all();
                }
                Ok(bytes)
            }
            Err(_) if dst.is_dir() => {
                let _ = std::fs::remove_dir_all(tmp);
                Ok(bytes)
            }
            Err(e) => Err(io(&dst, "cannot move the artifact into place", e)),
        }
    }

    /// Drop a staging folder (a failed task's).
    pub fn discard(&self, tmp: &Path) {
        let _ = std::fs::remove_dir_all(tmp);
    }

    /// Every complete artifact key, sorted.
    pub fn keys(&self) -> Result<Vec<String>, JobError> {
        let objects = self.root.join("objects");
        let mut keys = Vec::new();
        for shard in std::fs::read_dir(&objects).map_err(|e| io(&objects, "cannot list", e))? {
            let shard = shard.map_err(|e| io(&objects, "cannot list", e))?.path();
            if !shard.is_dir() {
                continue;
            }
            for e in std::fs::read_dir(&shard).map_err(|e| io(&shard, "cannot list", e))? {
                if let Some(name) = e.map_err(|e| io(&shard, "cannot list", e))?.file_name().to_str() {
                    keys.push(name.to_string());
                }
            }
        }
        keys.sort();
        Ok(keys)
    }

    /// Remove artifact `key`; the bytes freed.
    pub fn remove(&self, key: &str) -> Result<u64, JobError> {
        let p = self.path(key);
        let bytes = dir_bytes(&p);
        std::fs::remove_dir_all(&p).map_err(|e| io(&p, "cannot remove", e))?;
        Ok(bytes)
    }

    /// Remove what killed runs left in `tmp/` (call only while holding the store's lock, before
    /// any worker starts); the number removed.
    pub fn clean_staging(&self) -> usize {
        let tmp = self.root.join("tmp");
        let mut n = 0;
        if let Ok(rd) = std::fs::read_dir(&tmp) {
            for e in rd.flatten() {
                if std::fs::remove_dir_all(e.path()).is_ok() || std::fs::remove_file(e.path()).is_ok() {
                    n += 1;
                }
            }
        }
        n
    }
}

/// Total size of the files under `p`.
pub fn dir_bytes(p: &Path) -> u64 {
    let Ok(rd) = std::fs::read_dir(p) else { return 0 };
    rd.flatten()
        .map(|e| {
            let p = e.path();
            if p.is_dir() { dir_bytes(&p) } else { e.metadata().map(|m| m.len()).unwrap_or(0) }
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commit_is_whole_or_absent() {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path()).unwrap();
        assert!(!s.has("abcd"));
        let t = s.staging("abcd").unwrap();
        std::fs::write(t.join("a.json"), b"{}").unwrap();
        assert!(!s.has("abcd"), "staged, not committed");
        assert_eq!(s.commit(&t, "abcd").unwrap(), 2);
        assert!(s.has("abcd"));
        assert_eq!(std::fs::read(s.path("abcd").join("a.json")).unwrap(), b"{}");
        // A second commit of the same key keeps the first.
        let t2 = s.staging("abcd").unwrap();
        std::fs::write(t2.join("a.json"), b"{}").unwrap();
        s.commit(&t2, "abcd").unwrap();
        assert!(!t2.exists());
        assert_eq!(s.keys().unwrap(), vec!["abcd".to_string()]);
        let t3 = s.staging("ef01").unwrap();
        assert_eq!(s.clean_staging(), 1);
        assert!(!t3.exists());
        assert_eq!(s.remove("abcd").unwrap(), 2);
        assert!(s.keys().unwrap().is_empty());
    }
}
