//! Arguments of a table function from Python: real numbers (float or integer dtypes, converted to float64; bool, complex, object
//! and string arrays and None are refused), one point as a 1-D array (or a float for a one-entry argument) or N points as the rows
//! of a 2-D array, in any memory layout (Fortran order, negative or non-unit strides are copied into C order first); every entry
//! finite; and the parameters: the spec's defaults, a dict of overrides, or an array.

use feedlin::ModelInfo;
use numpy::{
    PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyKeyError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

/// One argument: its values, the entries per point, and the number of points when it is batched (2-D).
pub struct Operand<'py> {
    pub name: &'static str,
    /// The float64 array, read in place when it is C-contiguous (`copy` is None then).
    array: Option<PyReadonlyArrayDyn<'py, f64>>,
    /// The values in row-major order when they do not lie C-contiguous in `array` (Fortran order, strided or reversed views,
    /// copied once), or parameters built here.
    copy: Option<Vec<f64>>,
    pub width: usize,
    pub rows: Option<usize>,
}

/// `obj` as a float64 numpy array, or the error a caller can act on: which argument, and what it was instead of real numbers.
fn float_array<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let py = obj.py();
    if obj.is_none() {
        return Err(PyTypeError::new_err(format!(
            "argument `{name}`: expected an array of numbers, got None"
        )));
    }
    let np = py.import("numpy")?;
    // A masked array's masked entries are still values underneath: asarray would read them as if they were data.
    if obj.is_instance(&np.getattr("ma")?.getattr("MaskedArray")?)? {
        return Err(PyTypeError::new_err(format!(
            "argument `{name}`: masked arrays are not accepted (fill or drop the masked entries first)"
        )));
    }
    let arr = np.call_method1("asarray", (obj,)).map_err(|e| {
        PyTypeError::new_err(format!(
            "argument `{name}`: expected an array of numbers ({e})"
        ))
    })?;
    let untyped = arr.cast::<PyUntypedArray>()?;
    let dtype = untyped.dtype();
    // Integers convert exactly (up to 2^53); bools, complex numbers (whose imaginary part a cast would drop), objects, strings,
    // dates are refused rather than guessed at.
    if !matches!(dtype.kind(), b'f' | b'i' | b'u') {
        return Err(PyTypeError::new_err(format!(
            "argument `{name}`: expected real numbers (a float or integer array), got an array of dtype {}",
            dtype.str()?
        )));
    }
    let arr = if dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
        arr
    } else {
        arr.call_method1("astype", (numpy::dtype::<f64>(py),))?
    };
    Ok(arr.cast_into::<PyArrayDyn<f64>>()?)
}

impl<'py> Operand<'py> {
    /// Converts a Python object; 0-D (a float) counts as one point of one entry, 1-D as one point, 2-D as one point per row.
    pub fn from_py(name: &'static str, obj: &Bound<'py, PyAny>) -> PyResult<Self> {
        let array = float_array(name, obj)?
            .try_readonly()
            .map_err(|e| PyValueError::new_err(format!("argument `{name}`: {e}")))?;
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
        // Borrowed in place only when C-contiguous (the usual case), so a large batch is not copied before the threads read it.
        // numpy's as_slice also accepts Fortran order, whose memory is column-major: reading it as rows gave wrong values.
        let copy = match array.as_slice() {
            Ok(_) if array.is_c_contiguous() => None,
            // Logical (row-major) order whatever the strides.
            _ => Some(array.as_array().iter().copied().collect()),
        };
        let op = Operand {
            name,
            array: Some(array),
            copy,
            width,
            rows,
        };
        op.check_finite()?;
        Ok(op)
    }

    /// NaN or infinity in an argument is the caller's error, reported as such (not as the plant's b or beta being non-finite).
    fn check_finite(&self) -> PyResult<()> {
        let data = self.data();
        let Some(k) = data.iter().position(|v| !v.is_finite()) else {
            return Ok(());
        };
        let at = match self.rows {
            Some(_) => format!(
                "row {}, entry {}",
                k / self.width.max(1),
                k % self.width.max(1)
            ),
            None => format!("entry {k}"),
        };
        Err(PyValueError::new_err(format!(
            "argument `{}` is not finite: {} at {at}",
            self.name, data[k]
        )))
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
            // `copy` is None only when the array was C-contiguous and sliceable, checked in `from_py`.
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

/// The entries of a dict as (name, float) pairs: names are strings, values real finite numbers (a bool is refused, not read as 0 or 1).
pub fn named_values(d: &Bound<'_, PyDict>, what: &str) -> PyResult<Vec<(String, f64)>> {
    d.iter()
        .map(|(k, v)| {
            let name: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!("{what}: names must be strings, got {k}"))
            })?;
            let numpy_bool = v.py().import("numpy")?.getattr("bool_")?;
            if v.is_instance_of::<PyBool>() || v.is_instance(&numpy_bool)? {
                return Err(PyTypeError::new_err(format!(
                    "{what}: `{name}` must be a number, got {v}"
                )));
            }
            let value: f64 = v.extract().map_err(|_| {
                PyTypeError::new_err(format!("{what}: `{name}` must be a number, got {v}"))
            })?;
            if !value.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "{what}: `{name}` = {value} is not finite"
                )));
            }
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
