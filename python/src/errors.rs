//! The Python exceptions of the package and how a generated function's [`LawError`] becomes one: a singular point is
//! `SingularError` with its margin (and the row of a batch), never a silent value.

use feedlin::LawError;
use pyo3::exceptions::{PyAttributeError, PyException, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    feedlin,
    FeedlinError,
    PyException,
    "Base class of the errors a generated function reports."
);
pyo3::create_exception!(
    feedlin,
    SingularError,
    FeedlinError,
    "The decoupling matrix is numerically singular at this point: the law refuses it. Attributes: `margin` (the scale-free singularity margin that fell below feedlin.SINGULARITY_TOLERANCE), `index` (the row of a batched call, None for a single point), `function` (its name)."
);
pyo3::create_exception!(
    feedlin,
    NonFiniteError,
    FeedlinError,
    "Some entry of b or beta is not finite at this point (it lies on the singular set of the expressions themselves). Attributes: `index`, `function`."
);

/// The Python exception for a generated function's error at row `index` of a batch (None: a single point).
pub fn law_error(py: Python<'_>, function: &str, e: &LawError, index: Option<usize>) -> PyErr {
    let at = index.map_or(String::new(), |i| format!(" at row {i}"));
    let (err, margin) = match e {
        LawError::Singular { margin } => (
            SingularError::new_err(format!("{function}{at}: {e}")),
            Some(*margin),
        ),
        LawError::NonFinite => (
            NonFiniteError::new_err(format!("{function}{at}: {e}")),
            None,
        ),
        LawError::WrongLength { .. } => return PyValueError::new_err(format!("{function}: {e}")),
        LawError::UnknownFunction(_) | LawError::Missing(_) => {
            return PyAttributeError::new_err(format!("{function}: {e}"))
        }
    };
    let value = err.value(py);
    // Attributes on the instance: create_exception! types have no fields, and a caller wants the margin as a number, not parsed from text.
    let set = || -> PyResult<()> {
        if let Some(m) = margin {
            value.setattr("margin", m)?;
        }
        value.setattr("index", index)?;
        value.setattr("function", function)?;
        Ok(())
    };
    match set() {
        Ok(()) => err,
        Err(other) => other,
    }
}
