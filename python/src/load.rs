//! `feedlin.load(path)` and `feedlin.loads(text, name=...)`: a spec generated in this process (no rustc, no second crate) and
//! evaluated as machine code compiled at load time (feedlin-jit; the interpreter with `FEEDLIN_JIT=0`), as a `Model` with the
//! API of `feedlin.model(name)`.
//!
//! Each load keeps its model until the interpreter exits (the interface hands out `'static` descriptions): load a spec once per
//! edit, not once per evaluation.

use crate::PyModel;
use feedlin::loaded::{self, LoadError};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    feedlin,
    SpecError,
    PyValueError,
    "The generator refused a spec given to feedlin.load or feedlin.loads: the message is what `feedlin-codegen check` prints (PATH:LINE:COL and the reason)."
);

fn py_err(e: LoadError) -> PyErr {
    match e {
        LoadError::Io(m) => PyOSError::new_err(m),
        LoadError::Spec(m) => SpecError::new_err(m.trim_end().to_string()),
        LoadError::Environment(m) => PyValueError::new_err(m),
    }
}

/// Loads the spec file at `path`; its file stem is the model's name.
#[pyfunction]
pub fn load(path: std::path::PathBuf) -> PyResult<PyModel> {
    let l = loaded::load(&path).map_err(py_err)?;
    eprint!("{}", l.warnings);
    Ok(PyModel::new(l.model))
}

/// Loads spec text as the model `name` (messages name it `NAME.toml`).
#[pyfunction]
#[pyo3(signature = (text, name))]
pub fn loads(text: &str, name: &str) -> PyResult<PyModel> {
    let l = loaded::load_text(&format!("{name}.toml"), text).map_err(py_err)?;
    eprint!("{}", l.warnings);
    Ok(PyModel::new(l.model))
}
