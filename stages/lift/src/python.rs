//! Python providers (`python:module:function`): the callable runs in a worker process
//! (`python3 -c <worker.py> module:function`), so an exception, a crash, or a GPU model's
//! memory stays out of the pipeline. Requests and replies are JSON lines on the worker's
//! stdin/stdout; arrays travel as `.npy` files in a private temporary folder. A worker that
//! dies fails only the episode in hand, with its stderr in the error.

use crate::LiftError;
use npyz::WriterBuilder;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

const WORKER: &str = include_str!("worker.py");

/// An array for a request.
#[derive(Debug, Clone)]
pub enum Array {
    U8(Vec<u64>, Vec<u8>),
    F32(Vec<u64>, Vec<f32>),
    F64(Vec<u64>, Vec<f64>),
}

/// A reply array (any numeric dtype, read as f64).
#[derive(Debug, Clone)]
pub struct Reply {
    pub shape: Vec<u64>,
    pub data: Vec<f64>,
}

/// A running worker for one provider.
#[derive(Debug)]
pub struct Worker {
    spec: String,
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    dir: tempfile::TempDir,
    calls: usize,
}

fn err(spec: &str, reason: impl Into<String>) -> LiftError {
    LiftError::Provider { provider: format!("python:{spec}"), reason: reason.into() }
}

impl Worker {
    /// Start `python` on `module:function` and wait until it has imported it.
    pub fn start(python: &str, spec: &str) -> Result<Self, LiftError> {
        if !spec.contains(':') {
            return Err(err(spec, "expected `python:module:function`"));
        }
        let mut child = Command::new(python)
            .arg("-c")
            .arg(WORKER)
            .arg(spec)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| err(spec, format!("cannot start `{python}`: {e}")))?;
        let stdin = child.stdin.take().ok_or_else(|| err(spec, "no stdin"))?;
        let stdout = BufReader::new(child.stdout.take().ok_or_else(|| err(spec, "no stdout"))?);
        let dir = tempfile::tempdir().map_err(|e| err(spec, format!("temporary folder: {e}")))?;
        let mut w = Worker { spec: spec.to_string(), child, stdin, stdout, dir, calls: 0 };
        w.read_reply()?;
        Ok(w)
    }

    fn read_reply(&mut self) -> Result<serde_json::Value, LiftError> {
        let mut line = String::new();
        let n = self.stdout.read_line(&mut line).map_err(|e| err(&self.spec, format!("reading the worker: {e}")))?;
        if n == 0 {
            let status = self.child.wait().map(|s| s.to_string()).unwrap_or_else(|e| e.to_string());
            return Err(err(&self.spec, format!("worker exited ({status}); its stderr is above")));
        }
        let v: serde_json::Value = serde_json::from_str(&line).map_err(|e| err(&self.spec, format!("bad reply {line:?}: {e}")))?;
        if v["ok"] != serde_json::Value::Bool(true) {
            return Err(err(&self.spec, v["error"].as_str().unwrap_or("failed").trim().to_string()));
        }
        Ok(v)
    }

    fn write_npy(path: &Path, a: &Array) -> std::io::Result<()> {
        let file = std::io::BufWriter::new(std::fs::File::create(path)?);
        match a {
            Array::U8(shape, d) => {
                let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(file).begin_nd()?;
                w.extend(d.iter().copied())?;
                w.finish()
            }
            Array::F32(shape, d) => {
                let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(file).begin_nd()?;
                w.extend(d.iter().copied())?;
                w.finish()
            }
            Array::F64(shape, d) => {
                let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(file).begin_nd()?;
                w.extend(d.iter().copied())?;
                w.finish()
            }
        }
    }

    fn read_npy(path: &Path) -> Result<Reply, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| format!("{}: {e}", path.display()))?;
        let shape = npy.shape().to_vec();
        let npyz::DType::Plain(ts) = npy.dtype() else { return Err(format!("{}: structured arrays are not supported", path.display())) };
        let bad = |e: std::io::Error| format!("{}: {e}", path.display());
        let data: Vec<f64> = match (ts.type_char(), ts.size_field()) {
            (npyz::TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(bad)?,
            (npyz::TypeChar::Float, 4) => npy.into_vec::<f32>().map_err(bad)?.into_iter().map(f64::from).collect(),
            (npyz::TypeChar::Uint, 1) | (npyz::TypeChar::Bool, 1) => {
                npy.into_vec::<u8>().map_err(bad)?.into_iter().map(f64::from).collect()
            }
            (npyz::TypeChar::Int, 8) => npy.into_vec::<i64>().map_err(bad)?.into_iter().map(|v| v as f64).collect(),
            (npyz::TypeChar::Int, 4) => npy.into_vec::<i32>().map_err(bad)?.into_iter().map(f64::from).collect(),
            (npyz::TypeChar::Uint, 4) => npy.into_vec::<u32>().map_err(bad)?.into_iter().map(f64::from).collect(),
            (c, s) => return Err(format!("{}: unsupported dtype {c:?}{s}", path.display())),
        };
        Ok(Reply { shape, data })
    }

    /// Call the provider with `arrays` and plain `values`; returns its output arrays by name
    /// (`result` for a single array).
    pub fn call(&mut self, arrays: &BTreeMap<&str, Array>, values: serde_json::Value) -> Result<BTreeMap<String, Reply>, LiftError> {
        self.calls += 1;
        let base: PathBuf = self.dir.path().join(format!("call{}", self.calls));
        let mut names = serde_json::Map::new();
        for (k, a) in arrays {
            let p = self.dir.path().join(format!("call{}_in_{k}.npy", self.calls));
            Self::write_npy(&p, a).map_err(|e| err(&self.spec, format!("writing {}: {e}", p.display())))?;
            names.insert(k.to_string(), serde_json::Value::String(p.to_string_lossy().into_owned()));
        }
        let req = serde_json::json!({ "arrays": names, "values": values, "out": base.to_string_lossy() });
        writeln!(self.stdin, "{req}").and_then(|_| self.stdin.flush()).map_err(|e| err(&self.spec, format!("worker is gone: {e}")))?;
        let v = self.read_reply()?;
        let mut out = BTreeMap::new();
        if let Some(map) = v["arrays"].as_object() {
            for (k, p) in map {
                let path = PathBuf::from(p.as_str().unwrap_or_default());
                out.insert(k.clone(), Self::read_npy(&path).map_err(|e| err(&self.spec, e))?);
            }
        }
        Ok(out)
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
