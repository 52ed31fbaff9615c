//! # hoiprior-py (`hoiprior._native`)
//!
//! Thin PyO3 bindings over the hoiprior crates (datasets, stages, the job runner): each function
//! converts its arguments, releases the GIL, calls one Rust function, and maps errors in one
//! place ([`errors`]). The Python package `hoiprior` (python/hoiprior) wraps the results in
//! typed classes. Does not: hold state, cache episodes, or duplicate any logic of the Rust crates.
//!
//! This file declares the exception classes and registers the module; the bindings live in one
//! module per domain.

mod episodes;
mod errors;
mod eval;
mod generators;
mod hands;
mod jobs;
mod prior;
mod sim;
mod stages;

use pyo3::prelude::*;

pyo3::create_exception!(_native, HoipriorError, pyo3::exceptions::PyException, "Base class of hoiprior errors.");
pyo3::create_exception!(_native, InvalidInputError, HoipriorError, "A field is missing or has a wrong shape, type or value.");
pyo3::create_exception!(_native, CorruptFileError, HoipriorError, "A container is corrupt or truncated.");
pyo3::create_exception!(_native, UnknownSourceError, HoipriorError, "The path is not a supported episode source.");
pyo3::create_exception!(_native, NeedsInputError, HoipriorError, "The source needs a user-supplied file (e.g. MANO) or a conversion.");

/// The extension module `hoiprior._native`: constants, exception classes, every binding.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("SCHEMA_VERSION", hoiprior_schemas::SCHEMA_VERSION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("HoipriorError", py.get_type::<HoipriorError>())?;
    m.add("InvalidInputError", py.get_type::<InvalidInputError>())?;
    m.add("CorruptFileError", py.get_type::<CorruptFileError>())?;
    m.add("UnknownSourceError", py.get_type::<UnknownSourceError>())?;
    m.add("NeedsInputError", py.get_type::<NeedsInputError>())?;
    episodes::register(m)?;
    hands::register(m)?;
    stages::register(m)?;
    prior::register(m)?;
    jobs::register(m)?;
    generators::register(m)?;
    eval::register(m)?;
    sim::register(m)?;
    Ok(())
}
