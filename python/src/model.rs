//! A compiled-in model from Python (`feedlin.model("trirotor")`): its names, dimensions, parameter defaults, descriptions and
//! report as attributes, `params(**overrides)`, one method per entry of its function table (and the b/beta pairs), `simulate`.

use crate::args::param_vector;
use crate::simulate::{self, Options};
use crate::table::PyFunction;
use feedlin::sim::Case;
use feedlin::Model;
use numpy::PyArray1;
use pyo3::exceptions::PyAttributeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// A compiled-in model. Attributes: names and descriptions of states, inputs, outputs, actuator states and inputs, and parameters;
/// dimensions (`n_states`, ...); `param_defaults`; relative degrees; the factored det beta and singular sets; the generator's report.
/// Methods: `params(**overrides)`, `simulate(case, ...)`, and one per function of its table (`m.functions` lists them): `m.law(x, v)`,
/// `m.b_beta(x)` -> (b, beta), `m.det_beta(x)`, ..., each on one point or on N points as the rows of a 2-D array.
#[pyclass(name = "Model", module = "feedlin", frozen)]
pub struct PyModel {
    pub(crate) model: &'static dyn Model,
}

impl PyModel {
    pub fn new(model: &'static dyn Model) -> PyModel {
        PyModel { model }
    }
}

fn strings(v: &[&'static str]) -> Vec<&'static str> {
    v.to_vec()
}

#[pymethods]
impl PyModel {
    /// The model's name (its spec's file stem).
    #[getter]
    fn name(&self) -> &'static str {
        self.model.info().name
    }
    /// The spec's `doc` line.
    #[getter]
    fn doc(&self) -> &'static str {
        self.model.info().doc
    }
    /// The spec the generator read (relative path).
    #[getter]
    fn spec_path(&self) -> &'static str {
        self.model.info().spec_path
    }
    /// FNV-1a hash of the spec text.
    #[getter]
    fn spec_hash(&self) -> &'static str {
        self.model.info().spec_hash
    }
    /// Plant state names in spec order (the entries of `x`).
    #[getter]
    fn state_names(&self) -> Vec<&'static str> {
        strings(self.model.info().state_names)
    }
    /// Descriptions of the states, with units (`"roll [rad]"`).
    #[getter]
    fn state_descriptions(&self) -> Vec<&'static str> {
        strings(self.model.info().state_descriptions)
    }
    /// Plant input names (the entries of `u`).
    #[getter]
    fn input_names(&self) -> Vec<&'static str> {
        strings(self.model.info().input_names)
    }
    /// Descriptions of the plant inputs.
    #[getter]
    fn input_descriptions(&self) -> Vec<&'static str> {
        strings(self.model.info().input_descriptions)
    }
    /// Output names (the entries of `v` and of the rows of b and beta).
    #[getter]
    fn output_names(&self) -> Vec<&'static str> {
        strings(self.model.info().output_names)
    }
    /// Actuator state names (the entries of `xa`; empty without actuators).
    #[getter]
    fn actuator_state_names(&self) -> Vec<&'static str> {
        strings(self.model.info().actuator_state_names)
    }
    /// Descriptions of the actuator states.
    #[getter]
    fn actuator_state_descriptions(&self) -> Vec<&'static str> {
        strings(self.model.info().actuator_state_descriptions)
    }
    /// Actuator input names (the columns of the full system's beta).
    #[getter]
    fn actuator_input_names(&self) -> Vec<&'static str> {
        strings(self.model.info().actuator_input_names)
    }
    /// What the inner loop tracks, per actuator channel.
    #[getter]
    fn actuator_output_names(&self) -> Vec<&'static str> {
        strings(self.model.info().actuator_output_names)
    }
    /// Parameter names in spec order (the entries of `params` arrays).
    #[getter]
    fn param_names(&self) -> Vec<&'static str> {
        strings(self.model.info().param_names)
    }
    /// The spec's parameter values, by name.
    #[getter]
    fn param_defaults<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = self.model.info();
        let d = PyDict::new(py);
        for (n, v) in info.param_names.iter().zip(info.param_defaults) {
            d.set_item(n, v)?;
        }
        Ok(d)
    }
    #[getter]
    fn n_states(&self) -> usize {
        self.model.info().state_names.len()
    }
    #[getter]
    fn n_inputs(&self) -> usize {
        self.model.info().input_names.len()
    }
    #[getter]
    fn n_outputs(&self) -> usize {
        self.model.info().output_names.len()
    }
    #[getter]
    fn n_actuator_states(&self) -> usize {
        self.model.info().actuator_state_names.len()
    }
    #[getter]
    fn n_actuator_inputs(&self) -> usize {
        self.model.info().actuator_input_names.len()
    }
    #[getter]
    fn n_params(&self) -> usize {
        self.model.info().param_names.len()
    }
    /// Vector relative degree of the plant.
    #[getter]
    fn relative_degrees(&self) -> Vec<usize> {
        self.model.info().relative_degrees.to_vec()
    }
    /// Vector relative degree of plant plus actuators (empty without actuators).
    #[getter]
    fn full_relative_degrees(&self) -> Vec<usize> {
        self.model.info().full_relative_degrees.to_vec()
    }
    /// Relative degree of each actuator channel.
    #[getter]
    fn actuator_relative_degrees(&self) -> Vec<usize> {
        self.model.info().actuator_relative_degrees.to_vec()
    }
    #[getter]
    fn has_actuators(&self) -> bool {
        self.model.info().has_actuators
    }
    /// Dimension of the plant's zero dynamics (n - sum of the relative degrees).
    #[getter]
    fn zero_dynamics_dim(&self) -> usize {
        self.model.info().zero_dynamics_dim
    }
    /// det beta of the plant, factored.
    #[getter]
    fn det_beta_factored(&self) -> &'static str {
        self.model.info().det_beta_factored
    }
    /// Where the plant's law is singular (`"cos(theta) = 0"`).
    #[getter]
    fn singular_set(&self) -> &'static str {
        self.model.info().singular_set
    }
    /// Where the plant's det beta is undefined (a denominator vanishes); empty when nowhere.
    #[getter]
    fn undefined_where(&self) -> &'static str {
        self.model.info().undefined_where
    }
    /// det beta of plant plus actuators, factored (empty without actuators).
    #[getter]
    fn full_det_beta_factored(&self) -> &'static str {
        self.model.info().full_det_beta_factored
    }
    /// Where the classical (full-system) law is singular.
    #[getter]
    fn full_singular_set(&self) -> &'static str {
        self.model.info().full_singular_set
    }
    /// The generator's report (`feedlin report MODEL`).
    #[getter]
    fn report(&self) -> &'static str {
        self.model.info().report_text
    }
    /// The same report as a dict (`feedlin report MODEL --json`).
    #[getter]
    fn report_data<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        simulate::json_to_py(py, self.model.info().report_json)
    }
    /// The names of the function methods: the table's entries, then the b/beta pairs.
    #[getter]
    fn functions(&self) -> Vec<String> {
        PyFunction::names(self.model)
    }
    /// The paper's cases (1-4) this model can simulate.
    #[getter]
    fn cases(&self) -> Vec<u8> {
        Case::ALL
            .into_iter()
            .filter(|c| c.unsupported(self.model.info()).is_none())
            .map(Case::number)
            .collect()
    }

    /// The parameter vector in spec order: the spec's defaults with `overrides` by name (`KeyError` for an unknown name).
    #[pyo3(signature = (**overrides))]
    fn params<'py>(
        &self,
        py: Python<'py>,
        overrides: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let pairs = match overrides {
            Some(d) => crate::args::named_values(d, "params")?,
            None => vec![],
        };
        Ok(PyArray1::from_vec(
            py,
            param_vector(self.model.info(), pairs)?,
        ))
    }

    /// Simulates one of the paper's cases as `feedlin simulate MODEL --case N` does (the same library calls, so the same numbers)
    /// and returns the trajectory as numpy arrays with the summary dict; see the stubs for the keys and the options.
    #[pyo3(signature = (case, *, reference = "step", integral = false, from_rest = false, controller = "lsdp",
        wc = None, c = None, filter_tau = None, dt = None, integrator = "rk4", t_end = None, initial = None, target = None,
        params = None, model_error = None, sample_rate = None, limits = false, limits_method = "filter", filter_wn = None,
        filter_zeta = None, kernels = "table", estimator = None, measurement_rate = None, noise_seed = None,
        initial_estimate = None))]
    #[allow(clippy::too_many_arguments)]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        case: u8,
        reference: &str,
        integral: bool,
        from_rest: bool,
        controller: &str,
        wc: Option<Vec<f64>>,
        c: Option<f64>,
        filter_tau: Option<f64>,
        dt: Option<f64>,
        integrator: &str,
        t_end: Option<f64>,
        initial: Option<&Bound<'py, PyDict>>,
        target: Option<&Bound<'py, PyDict>>,
        params: Option<&Bound<'py, PyDict>>,
        model_error: Option<f64>,
        sample_rate: Option<f64>,
        limits: bool,
        limits_method: &str,
        filter_wn: Option<f64>,
        filter_zeta: Option<f64>,
        kernels: &str,
        estimator: Option<&str>,
        measurement_rate: Option<f64>,
        noise_seed: Option<u64>,
        initial_estimate: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let named = |d: Option<&Bound<'py, PyDict>>, what| {
            d.map_or(Ok(vec![]), |d| crate::args::named_values(d, what))
        };
        let o = Options {
            case,
            reference: reference.to_string(),
            integral,
            from_rest,
            controller: controller.to_string(),
            wc,
            inner_gain: c,
            filter_tau,
            dt,
            integrator: integrator.to_string(),
            t_end,
            initial: named(initial, "initial")?,
            target: named(target, "target")?,
            params: named(params, "params")?,
            model_error,
            sample_rate,
            limits,
            limits_method: limits_method.to_string(),
            filter_wn,
            filter_zeta,
            kernels: kernels.to_string(),
            estimator: estimator.map(str::to_string),
            measurement_rate,
            noise_seed,
            initial_estimate: named(initial_estimate, "initial_estimate")?,
        };
        simulate::run(py, self.model, &o)
    }

    /// A table function (or b/beta pair) by name, as a callable: `m.law`, `m.full_b_beta`, ...
    fn __getattr__(&self, name: &str) -> PyResult<PyFunction> {
        PyFunction::lookup(self.model, name).ok_or_else(|| {
            PyAttributeError::new_err(format!(
                "model {} has no attribute or function `{name}` (functions: {})",
                self.model.info().name,
                PyFunction::names(self.model).join(", ")
            ))
        })
    }

    /// The attributes and, so that completion finds them, every function method of this model.
    fn __dir__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyList>> {
        let py = slf.py();
        let object = py.import("builtins")?.getattr("object")?;
        let list = object
            .call_method1("__dir__", (slf,))?
            .cast_into::<PyList>()?;
        for n in PyFunction::names(slf.get().model) {
            list.append(n)?;
        }
        Ok(list)
    }

    fn __repr__(&self) -> String {
        let info = self.model.info();
        format!(
            "<feedlin model {}: {} states, {} inputs, {} outputs{}>",
            info.name,
            info.state_names.len(),
            info.input_names.len(),
            info.output_names.len(),
            if info.has_actuators {
                format!(", {} actuator states", info.actuator_state_names.len())
            } else {
                String::new()
            }
        )
    }
}
