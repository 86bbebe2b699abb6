//! Python bindings of feedlin (DESIGN.md 4c): `import feedlin; feedlin.models(); m = feedlin.model("trirotor")`, every function of a
//! model's table as a method on numpy arrays (one point, or N points as rows of a 2-D array, evaluated on all cores with the GIL released),
//! the b/beta pairs, the laws' singular points as `feedlin.SingularError`, and `m.simulate(...)`, the same run as `feedlin simulate`.
//!
//! The extension module `feedlin._feedlin` (feature `bundled`) serves the models of this repository's models/; a user's crate builds the
//! same module over its own models by calling [`module`] in its own `#[pymodule]` (see the README's "From Python").

mod args;
mod batch;
mod errors;
#[cfg(feature = "generator")]
mod load;
mod model;
mod simulate;
mod table;

pub use errors::{FeedlinError, NonFiniteError, SingularError};
pub use model::PyModel;
pub use table::PyFunction;

use feedlin::Model;
use pyo3::prelude::*;
use pyo3::types::PyList;

/// The models a module serves: what `models()` lists and `model(name)` finds.
#[pyclass(name = "Registry", module = "feedlin", frozen)]
struct Registry {
    models: &'static [&'static dyn Model],
}

#[pymethods]
impl Registry {
    /// The names of the compiled-in models, in the order of the crate's `MODELS`.
    fn models<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(py, self.models.iter().map(|m| m.info().name))
    }

    /// The model of this name; `KeyError` listing the names when there is none.
    fn model(&self, name: &str) -> PyResult<PyModel> {
        feedlin::find_in(self.models, name)
            .map(PyModel::new)
            .ok_or_else(|| {
                let known: Vec<&str> = self.models.iter().map(|m| m.info().name).collect();
                pyo3::exceptions::PyKeyError::new_err(format!(
                    "unknown model `{name}` (models: {})",
                    known.join(", ")
                ))
            })
    }
}

/// Fills a Python module with feedlin's API over `models`: `models()`, `model(name)`, the classes `Model` and `Function`, and the
/// exceptions `FeedlinError`, `SingularError`, `NonFiniteError`.
///
/// A downstream crate (its own models/ and build.rs, as examples/downstream) builds its own extension module with it:
/// ```ignore
/// feedlin_model::include_models!();
///
/// #[pyo3::pymodule]
/// fn my_plants(m: &pyo3::Bound<'_, pyo3::types::PyModule>) -> pyo3::PyResult<()> {
///     feedlin_python::module(m, MODELS)
/// }
/// ```
pub fn module(m: &Bound<'_, PyModule>, models: &'static [&'static dyn Model]) -> PyResult<()> {
    let py = m.py();
    // `models` and `model` are bound methods of one registry, so two modules in one interpreter (the bundled one and a user's) keep their own lists.
    let registry = Bound::new(py, Registry { models })?;
    m.add("models", registry.getattr("models")?)?;
    m.add("model", registry.getattr("model")?)?;
    m.add_class::<PyModel>()?;
    m.add_class::<PyFunction>()?;
    m.add("FeedlinError", py.get_type::<FeedlinError>())?;
    m.add("SingularError", py.get_type::<SingularError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add(
        "SINGULARITY_TOLERANCE",
        feedlin::model::SINGULARITY_TOLERANCE,
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    #[cfg(feature = "generator")]
    {
        m.add_function(wrap_pyfunction!(load::load, m)?)?;
        m.add_function(wrap_pyfunction!(load::loads, m)?)?;
        m.add("SpecError", py.get_type::<load::SpecError>())?;
    }
    Ok(())
}

/// The bundled models (this repository's models/) as `feedlin._feedlin`, which `feedlin/__init__.py` re-exports.
#[cfg(feature = "bundled")]
#[pymodule]
fn _feedlin(m: &Bound<'_, PyModule>) -> PyResult<()> {
    module(m, feedlin::MODELS)
}
