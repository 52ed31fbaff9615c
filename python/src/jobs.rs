//! Jobs: the run driver for executors written in Python (Ray), one unit's execution, a whole
//! run on the local executor, and stage `qa` over a prior dataset.

use crate::HoipriorError;
use crate::errors::{invalid, py_err};
use hoiprior_jobs::engine::Mode;
use hoiprior_jobs::job::RunOptions;
use hoiprior_jobs::spec::JobSpec;
use pyo3::prelude::*;
use std::path::PathBuf;

/// The engine mode: every stale task, or only the failed ones (`hoi retry --failed`).
fn mode(failed: bool) -> Mode {
    if failed { Mode::FailedOnly } else { Mode::All }
}

/// A job run's driver, for executors written in Python (`hoiprior.ray_executor`): it plans,
/// hands out units (JSON), records results (the catalog's one writer) and publishes the dataset.
#[pyclass(unsendable)]
struct JobDriver {
    spec: JobSpec,
    driver: Option<hoiprior_jobs::driver::Driver>,
}

#[pymethods]
impl JobDriver {
    /// Load the job file `job` and start a run on `executor` (plans it, opens the catalog).
    #[new]
    #[pyo3(signature = (job, failed=false, executor="ray", workers=0, progress=false))]
    fn new(py: Python<'_>, job: PathBuf, failed: bool, executor: &str, workers: usize, progress: bool) -> PyResult<Self> {
        let spec = JobSpec::load(&job).map_err(py_err)?;
        let o = RunOptions { mode: mode(failed), executor: executor.into(), workers, progress };
        let driver = py.detach(|| hoiprior_jobs::job::start(&spec, &o)).map_err(py_err)?;
        Ok(JobDriver { spec, driver: Some(driver) })
    }

    /// The resolved job spec as JSON (what `execute_unit` takes).
    #[getter]
    fn spec_json(&self) -> String {
        serde_json::to_string(&self.spec).expect("spec serializes")
    }

    /// The units with tasks to run, as JSON strings.
    fn pending(&self) -> PyResult<Vec<String>> {
        let d = self.driver.as_ref().ok_or_else(|| HoipriorError::new_err("the run is finished"))?;
        Ok(d.pending().iter().map(|u| serde_json::to_string(u).expect("unit serializes")).collect())
    }

    /// Record one unit's result (JSON from `execute_unit`).
    fn record(&mut self, py: Python<'_>, result_json: &str) -> PyResult<()> {
        let r: hoiprior_jobs::engine::UnitResult = serde_json::from_str(result_json).map_err(|e| invalid(format!("unit result: {e}")))?;
        let d = self.driver.as_mut().ok_or_else(|| HoipriorError::new_err("the run is finished"))?;
        py.detach(|| d.record(&r)).map_err(py_err)
    }

    /// Finish the run; the summary as JSON.
    fn finish(&mut self, py: Python<'_>) -> PyResult<String> {
        let d = self.driver.take().ok_or_else(|| HoipriorError::new_err("the run is finished"))?;
        let spec = &self.spec;
        let s = py.detach(|| hoiprior_jobs::job::finish(spec, d)).map_err(py_err)?;
        Ok(serde_json::to_string(&s).expect("summary serializes"))
    }
}

/// Execute one unit (JSON) of a job (its spec as JSON) against the job's store: what one Ray
/// task runs. Returns the unit's result as JSON.
#[pyfunction]
fn execute_unit(py: Python<'_>, spec_json: &str, unit_json: &str) -> PyResult<String> {
    py.detach(|| hoiprior_jobs::job::execute_json(spec_json, unit_json)).map_err(py_err)
}

/// Run a job on the local executor; the summary as JSON.
#[pyfunction]
#[pyo3(signature = (job, failed=false, workers=0))]
fn run_job(py: Python<'_>, job: PathBuf, failed: bool, workers: usize) -> PyResult<String> {
    let spec = JobSpec::load(&job).map_err(py_err)?;
    let o = RunOptions { mode: mode(failed), executor: "local".into(), workers, progress: false };
    let s = py.detach(|| hoiprior_jobs::job::run_local(&spec, &o)).map_err(py_err)?;
    Ok(serde_json::to_string(&s).expect("summary serializes"))
}

/// Stage `qa` on a prior dataset: writes the report folder; returns `report.json` as JSON.
#[pyfunction]
#[pyo3(signature = (dataset, out, config_json="{}", against=None, fail_on=vec![], model="open"))]
fn qa(
    py: Python<'_>,
    dataset: PathBuf,
    out: PathBuf,
    config_json: &str,
    against: Option<PathBuf>,
    fail_on: Vec<String>,
    model: &str,
) -> PyResult<String> {
    let mut cfg: hoiprior_qa::Config = serde_json::from_str(config_json).map_err(|e| invalid(format!("qa config: {e}")))?;
    cfg.model = model.to_string();
    let r = py
        .detach(|| {
            let mut rep = hoiprior_core::stage::Collect::default();
            hoiprior_qa::write_report(&dataset, &out, &cfg, against.as_deref(), &fail_on, &mut rep)
        })
        .map_err(py_err)?;
    Ok(serde_json::to_string(&r).expect("report serializes"))
}

/// Add this module's functions and classes to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(execute_unit, m)?)?;
    m.add_function(wrap_pyfunction!(run_job, m)?)?;
    m.add_function(wrap_pyfunction!(qa, m)?)?;
    m.add_class::<JobDriver>()?;
    Ok(())
}
