//! One entry of a model's function table as a Python callable (`m.law`, `m.det_beta`, ...), and the b/beta pairs (`m.b_beta`,
//! `m.full_b_beta`, `m.act_b_beta`): numpy in, numpy out, one point or one point per row, singular points raised or flagged.

use crate::args::{self, Operand};
use crate::batch::{self, Job, OnSingular, Views};
use crate::errors::law_error;
use feedlin::{Arg, FnInfo, Function, Model, System};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyTuple};

/// A generated function of a model, called with numpy arrays: `m.law(x, v, params=None)`.
///
/// Positional (or keyword) arguments in the table's order (`x`, `xa`, `u`, `xdot`, `v` as the function reads them), each one point
/// (1-D) or N points as the rows of a 2-D array (then every output gains a leading axis of N; 1-D arguments are shared by all rows).
/// `params`: None (the spec's defaults), a dict of overrides, or an array of every parameter in spec order (1-D, or one row per point).
/// `on_singular`: "raise" (default: `SingularError` with `margin` and `index`) or "nan" (the refused rows are NaN and the call returns
/// `(result, refused)`, `refused` a bool per point). `threads`: at most this many threads for a batch (default: all cores).
#[pyclass(name = "Function", module = "feedlin", frozen)]
pub struct PyFunction {
    model: &'static dyn Model,
    name: String,
    /// Table indices: one, or b and beta of a pair.
    fns: Vec<usize>,
    /// What the caller passes, in order (the table's arguments without the parameters).
    args: Vec<Arg>,
}

/// The systems that have a b/beta pair method, by prefix.
const PAIRS: [System; 3] = [System::Plant, System::Full, System::Actuator];

impl PyFunction {
    /// The table entry of this name, or the pair `<prefix>b_beta`; None when the model has neither.
    pub fn lookup(model: &'static dyn Model, name: &str) -> Option<PyFunction> {
        let info = model.info();
        let fns: Vec<usize> = match info.function(name) {
            Some(i) => vec![i],
            None => {
                let sys = PAIRS
                    .into_iter()
                    .find(|s| name.strip_prefix(s.prefix()) == Some("b_beta"))?;
                vec![
                    info.index(Function::B(sys))?,
                    info.index(Function::Beta(sys))?,
                ]
            }
        };
        let args = info.functions[fns[0]]
            .args
            .iter()
            .copied()
            .filter(|a| *a != Arg::P)
            .collect();
        Some(PyFunction {
            model,
            name: name.to_string(),
            fns,
            args,
        })
    }

    /// Every name [`PyFunction::lookup`] finds on a model: the table's, then the pairs.
    pub fn names(model: &dyn Model) -> Vec<String> {
        let info = model.info();
        let mut names: Vec<String> = info.functions.iter().map(|f| f.name.to_string()).collect();
        for sys in PAIRS {
            if info.index(Function::B(sys)).is_some() && info.index(Function::Beta(sys)).is_some() {
                names.push(format!("{}b_beta", sys.prefix()));
            }
        }
        names
    }

    fn info(&self, k: usize) -> &'static FnInfo {
        &self.model.info().functions[self.fns[k]]
    }

    /// The entries per point of an array argument, and their names.
    fn width(&self, arg: Arg) -> (usize, &'static [&'static str]) {
        let info = self.model.info();
        match arg {
            Arg::X | Arg::Xdot => (info.state_names.len(), info.state_names),
            Arg::Xa => (info.actuator_state_names.len(), info.actuator_state_names),
            Arg::U => (info.input_names.len(), info.input_names),
            Arg::P | Arg::Out => (info.param_names.len(), info.param_names),
            // v of a law has one entry per output of its system: the rows of that system's beta (the generated law's `vector::<NR>`).
            Arg::V => {
                let f = self.info(0);
                let (rows, names) = match f.id {
                    Function::Law(System::Actuator) => (
                        info.get(Function::Beta(System::Actuator)).map(|b| b.rows),
                        info.actuator_output_names,
                    ),
                    Function::Law(s) => (
                        info.get(Function::Beta(s)).map(|b| b.rows),
                        info.output_names,
                    ),
                    _ => (None, info.output_names),
                };
                (rows.unwrap_or(f.rows * f.cols), names)
            }
        }
    }

    /// `law(x, v, params=None)`.
    fn signature(&self) -> String {
        let mut parts: Vec<&str> = self.args.iter().map(|a| a.name()).collect();
        parts.push("params=None");
        format!("{}({})", self.name, parts.join(", "))
    }

    /// The operands in `self.args` order from positional and keyword arguments.
    fn operands<'py>(
        &self,
        args: &Bound<'py, PyTuple>,
        kwargs: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Vec<Operand<'py>>> {
        if args.len() > self.args.len() {
            return Err(PyTypeError::new_err(format!(
                "{} takes {} array arguments, got {}",
                self.signature(),
                self.args.len(),
                args.len()
            )));
        }
        let mut given: Vec<Option<Bound<'py, PyAny>>> = args.iter().map(Some).collect();
        given.resize(self.args.len(), None);
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let key: String = k.extract()?;
                let pos = self
                    .args
                    .iter()
                    .position(|a| a.name() == key)
                    .ok_or_else(|| {
                        PyTypeError::new_err(format!(
                            "{} got an unexpected keyword argument `{key}`",
                            self.signature()
                        ))
                    })?;
                if given[pos].is_some() {
                    return Err(PyTypeError::new_err(format!(
                        "{} got multiple values for argument `{key}`",
                        self.signature()
                    )));
                }
                given[pos] = Some(v);
            }
        }
        self.args
            .iter()
            .zip(given)
            .map(|(a, g)| {
                let obj = g.ok_or_else(|| {
                    PyTypeError::new_err(format!(
                        "{} missing argument `{}`",
                        self.signature(),
                        a.name()
                    ))
                })?;
                Operand::from_py(a.name(), &obj)
            })
            .collect()
    }

    /// One function's values as Python: a float for a scalar of one point, else an array of the function's shape (N first for a batch).
    fn to_py<'py>(
        &self,
        py: Python<'py>,
        k: usize,
        values: Vec<f64>,
        n: Option<usize>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut shape: Vec<usize> = n.into_iter().collect();
        shape.extend(shape_of(self.info(k)));
        if shape.is_empty() {
            return Ok(PyFloat::new(py, values[0]).into_any());
        }
        let a = ArrayD::from_shape_vec(IxDyn(&shape), values)
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", self.name)))?;
        Ok(a.into_pyarray(py).into_any())
    }
}

/// The number of cores, asked once: `available_parallelism` reads the cgroup's CPU quota from files on Linux, which cost about as
/// much as a thousand points (measured by python/bench/vs_casadi.py at N = 1000).
fn cores() -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |t| t.get()))
}

/// The shape of one point's value: matrices 2-D, determinants and margins scalars, everything else a vector.
fn shape_of(f: &FnInfo) -> Vec<usize> {
    use Function::*;
    match f.id {
        G | Beta(_) | BetaDot | Ga | N | BigG | C1 | ReferenceJacobian => vec![f.rows, f.cols],
        DetBeta(_) | SingularityMargin(_) if f.rows * f.cols == 1 => vec![],
        _ => vec![f.rows * f.cols],
    }
}

#[pymethods]
impl PyFunction {
    #[pyo3(signature = (*args, params = None, on_singular = "raise", threads = None, **kwargs))]
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        args: &Bound<'py, PyTuple>,
        params: Option<&Bound<'py, PyAny>>,
        on_singular: &str,
        threads: Option<usize>,
        kwargs: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mode = match on_singular {
            "raise" => OnSingular::Raise,
            "nan" => OnSingular::Nan,
            other => {
                return Err(PyValueError::new_err(format!(
                    "on_singular must be \"raise\" or \"nan\", not {other:?}"
                )))
            }
        };
        let info = self.model.info();
        // `m.b_beta(x, p)`: one positional argument beyond the arrays is the parameters, as in the typed signature `b_beta(x, &Params)`.
        let (args, params) = match params {
            None if args.len() == self.args.len() + 1 => {
                let last = args.get_item(self.args.len())?;
                (args.get_slice(0, self.args.len()), Some(last))
            }
            _ => (args.clone(), params.cloned()),
        };
        if threads == Some(0) {
            return Err(PyValueError::new_err(format!(
                "{}: threads must be at least 1",
                self.name
            )));
        }
        let mut ops = self.operands(&args, kwargs)?;
        ops.push(args::params(info, params.as_ref())?);
        // Checked here, not only by the generated function: an empty batch calls it on no row, and must still refuse a wrong width.
        for (op, arg) in ops.iter().zip(&self.args) {
            let (want, names) = self.width(*arg);
            if op.width != want {
                return Err(PyValueError::new_err(format!(
                    "{}: argument `{}` has {} entries per point, expected {want} ({})",
                    self.name,
                    op.name,
                    op.width,
                    names.join(", ")
                )));
            }
        }
        // A batch is any 2-D argument; every 2-D argument must have the same number of rows.
        let mut n: Option<usize> = None;
        for op in &ops {
            if let Some(r) = op.rows {
                match n {
                    Some(m) if m != r => {
                        return Err(PyValueError::new_err(format!(
                            "{}: `{}` has {r} rows, another argument {m}",
                            self.name, op.name
                        )))
                    }
                    _ => n = Some(r),
                }
            }
        }
        let mut views = Views::default();
        for (op, arg) in ops.iter().zip(self.args.iter().copied().chain([Arg::P])) {
            let slot = match arg {
                Arg::X => &mut views.x,
                Arg::Xa => &mut views.xa,
                Arg::U => &mut views.u,
                Arg::Xdot => &mut views.xdot,
                Arg::V => &mut views.v,
                Arg::P | Arg::Out => &mut views.p,
            };
            *slot = op.view();
        }
        let fns: Vec<(usize, usize)> = self
            .fns
            .iter()
            .map(|&i| (i, info.functions[i].rows * info.functions[i].cols))
            .collect();
        let job = Job {
            model: self.model,
            fns: &fns,
            views,
        };
        let threads = threads.unwrap_or_else(cores);
        let points = n.unwrap_or(1);
        let out = py
            .detach(|| batch::run(&job, points, mode, threads))
            .map_err(|f| {
                law_error(
                    py,
                    info.functions[self.fns[f.function]].name,
                    &f.error,
                    n.map(|_| f.row),
                )
            })?;
        let mut results = Vec::with_capacity(out.values.len());
        for (k, v) in out.values.into_iter().enumerate() {
            results.push(self.to_py(py, k, v, n)?);
        }
        let value = if results.len() == 1 {
            results.remove(0)
        } else {
            PyTuple::new(py, results)?.into_any()
        };
        if mode == OnSingular::Raise {
            return Ok(value);
        }
        let refused = match n {
            Some(_) => PyArray1::from_vec(py, out.refused).into_any(),
            None => pyo3::types::PyBool::new(py, out.refused[0])
                .to_owned()
                .into_any(),
        };
        Ok(PyTuple::new(py, [value, refused])?.into_any())
    }

    /// The function's name (`law`, `full_b_beta`, ...).
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// What it computes (the generated function's documentation).
    #[getter]
    fn doc(&self) -> String {
        if self.fns.len() == 2 {
            format!(
                "b and beta in one call, returned as (b, beta): {} {}",
                self.info(0).doc,
                self.info(1).doc
            )
        } else {
            self.info(0).doc.to_string()
        }
    }

    /// The array arguments it takes, in order.
    #[getter]
    fn args(&self) -> Vec<&'static str> {
        self.args.iter().map(|a| a.name()).collect()
    }

    /// The shape of one point's value (per output of a pair).
    #[getter]
    fn shape<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let shapes: Vec<Bound<'py, PyTuple>> = (0..self.fns.len())
            .map(|k| PyTuple::new(py, shape_of(self.info(k))))
            .collect::<PyResult<_>>()?;
        if shapes.len() == 1 {
            Ok(shapes[0].clone().into_any())
        } else {
            Ok(PyTuple::new(py, shapes)?.into_any())
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "<feedlin function {}.{}>",
            self.model.info().name,
            self.signature()
        )
    }
}
