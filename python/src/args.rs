//! Arguments of a table function from Python: anything numpy turns into float64, one point as a 1-D array (or a float for a
//! one-entry argument) or N points as the rows of a 2-D array; and the parameters: the spec's defaults, a dict of overrides, or an array.

use feedlin::ModelInfo;
use numpy::{AllowTypeChange, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyKeyError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// One argument: its values, the entries per point, and the number of points when it is batched (2-D).
pub struct Operand<'py> {
    pub name: &'static str,
    array: Option<PyArrayLikeDyn<'py, f64, AllowTypeChange>>,
    /// The values when they do not live in a C-contiguous numpy array (a strided view copied once, or parameters built here).
    copy: Option<Vec<f64>>,
    pub width: usize,
    pub rows: Option<usize>,
}

impl<'py> Operand<'py> {
    /// Converts a Python object; 0-D (a float) counts as one point of one entry, 1-D as one point, 2-D as one point per row.
    pub fn from_py(name: &'static str, obj: &Bound<'py, PyAny>) -> PyResult<Self> {
        let array: PyArrayLikeDyn<'py, f64, AllowTypeChange> = obj.extract().map_err(|e| {
            PyTypeError::new_err(format!(
                "argument `{name}`: expected an array of numbers ({e})"
            ))
        })?;
        let (width, rows) = match *array.shape() {
            [] => (1, None),
            [w] => (w, None),
            [n, w] => (w, Some(n)),
            ref s => {
                return Err(PyValueError::new_err(format!(
                    "argument `{name}`: expected one point (1-D) or one point per row (2-D), got shape {s:?}"
                )))
            }
        };
        // Borrowed in place when C-contiguous (the usual case), so a large batch is not copied before the threads read it.
        let copy = match array.as_slice() {
            Ok(_) => None,
            Err(_) => Some(array.as_array().iter().copied().collect()),
        };
        Ok(Operand {
            name,
            array: Some(array),
            copy,
            width,
            rows,
        })
    }

    /// Values made here (the parameter defaults with overrides): one point.
    pub fn owned(name: &'static str, data: Vec<f64>) -> Self {
        Operand {
            name,
            width: data.len(),
            array: None,
            copy: Some(data),
            rows: None,
        }
    }

    /// Row-major values.
    pub fn data(&self) -> &[f64] {
        match (&self.copy, &self.array) {
            (Some(c), _) => c,
            // `copy` is None only when the array was contiguous, checked in `from_py`.
            (None, Some(a)) => a.as_slice().unwrap_or(&[]),
            (None, None) => &[],
        }
    }

    /// A view the worker threads read (plain slices: no Python object crosses into them).
    pub fn view(&self) -> View<'_> {
        View {
            data: self.data(),
            width: self.width,
            batched: self.rows.is_some(),
        }
    }
}

/// An argument's values as the threads see them: the same point for every row, or one row per point.
#[derive(Clone, Copy, Debug, Default)]
pub struct View<'a> {
    data: &'a [f64],
    width: usize,
    batched: bool,
}

impl<'a> View<'a> {
    /// The values of point `i`.
    pub fn row(&self, i: usize) -> &'a [f64] {
        if self.batched {
            &self.data[i * self.width..(i + 1) * self.width]
        } else {
            self.data
        }
    }
}

/// The parameter vector in spec order: the defaults with `overrides` applied; an unknown name is a `KeyError` listing the names.
pub fn param_vector(
    info: &ModelInfo,
    overrides: impl IntoIterator<Item = (String, f64)>,
) -> PyResult<Vec<f64>> {
    let mut p = info.param_defaults.to_vec();
    for (name, value) in overrides {
        let i = info
            .param_names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| {
                PyKeyError::new_err(format!(
                    "model {} has no parameter `{name}` (parameters: {})",
                    info.name,
                    info.param_names.join(", ")
                ))
            })?;
        p[i] = value;
    }
    Ok(p)
}

/// The entries of a dict as (name, float) pairs.
pub fn named_values(d: &Bound<'_, PyDict>, what: &str) -> PyResult<Vec<(String, f64)>> {
    d.iter()
        .map(|(k, v)| {
            let name: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!("{what}: names must be strings, got {k}"))
            })?;
            let value: f64 = v.extract().map_err(|_| {
                PyTypeError::new_err(format!("{what}: `{name}` must be a number, got {v}"))
            })?;
            Ok((name, value))
        })
        .collect()
}

/// The `params=` argument of a call: None (the spec's defaults), a dict of overrides, or an array of all parameters in spec
/// order (one vector, or one per row of a batch).
pub fn params<'py>(info: &ModelInfo, obj: Option<&Bound<'py, PyAny>>) -> PyResult<Operand<'py>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Operand::owned("params", info.param_defaults.to_vec()));
    };
    if let Ok(d) = obj.cast::<PyDict>() {
        let p = param_vector(info, named_values(d, "params")?)?;
        return Ok(Operand::owned("params", p));
    }
    let op = Operand::from_py("params", obj)?;
    if op.width != info.param_names.len() {
        return Err(PyValueError::new_err(format!(
            "params: model {} has {} parameters ({}), got {} values per point",
            info.name,
            info.param_names.len(),
            info.param_names.join(", "),
            op.width
        )));
    }
    Ok(op)
}
