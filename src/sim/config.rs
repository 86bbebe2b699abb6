//! What a run is: the paper's case ([`Case`]), the controller and integrator settings, the parameters of plant and controller and the optional flight-engineering features ([`Config`]).

use super::closed::Limits;
use super::command_filter::FilterSettings;
use super::outer::ControllerKind;
use super::reference::{ReferenceKind, Shape};
use feedlin_model::{Model, ModelInfo};
use std::fmt;

/// The paper's four cases (section V); numbered 1 to 4 on the command line and in the JSON summary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Case {
    /// 1: the plant alone, u = law(x, v).
    PlantOnly,
    /// 2: actuators simulated but ignored by the controller.
    ActuatorsIgnored,
    /// 3: two-stage, the plant's law plus inner backstepping on the actuators.
    TwoStage,
    /// 4: classical feedback linearisation of plant plus actuators.
    Classical,
}

impl Case {
    /// The four cases in the paper's order.
    pub const ALL: [Case; 4] = [
        Case::PlantOnly,
        Case::ActuatorsIgnored,
        Case::TwoStage,
        Case::Classical,
    ];

    /// The paper's number, 1 to 4.
    pub const fn number(self) -> u8 {
        match self {
            Case::PlantOnly => 1,
            Case::ActuatorsIgnored => 2,
            Case::TwoStage => 3,
            Case::Classical => 4,
        }
    }

    /// Whether the actuators are simulated (cases 2-4).
    pub const fn uses_actuators(self) -> bool {
        !matches!(self, Case::PlantOnly)
    }

    /// Why `info`'s model cannot run this case, if it cannot.
    pub fn unsupported(self, info: &ModelInfo) -> Option<String> {
        if self.uses_actuators() && !info.has_actuators {
            return Some(format!(
                "case {self} needs actuator dynamics; model {} has none",
                info.name
            ));
        }
        if self == Case::TwoStage && !info.has_reference {
            return Some(format!(
                "case 3 needs an [actuators.reference] map; model {} has none",
                info.name
            ));
        }
        if self == Case::TwoStage && info.actuator_relative_degrees.iter().any(|&r| r > 2) {
            return Some(format!(
                "case 3 supports actuator relative degree 1 or 2; model {} has {:?}",
                info.name, info.actuator_relative_degrees
            ));
        }
        None
    }
}

impl TryFrom<u8> for Case {
    type Error = String;
    fn try_from(n: u8) -> Result<Case, String> {
        Case::ALL
            .into_iter()
            .find(|c| c.number() == n)
            .ok_or_else(|| format!("case must be 1 to 4, not {n}"))
    }
}

impl fmt::Display for Case {
    /// The paper's number.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.number())
    }
}

/// Everything a run needs besides the model.
#[derive(Clone, Debug)]
pub struct Config {
    /// Which of the paper's four cases.
    pub case: Case,
    /// Start every actuator state at zero.
    pub from_rest: bool,
    pub controller: ControllerKind,
    /// Crossover per output channel; `None` picks the defaults (see [`default_wc`]).
    pub wc: Option<Vec<f64>>,
    /// Backstepping gain c_ik, the same for every channel and k (Case 3).
    pub inner_gain: f64,
    /// Time constant of the command filter for r_a = 2 (Case 3).
    pub filter_tau: f64,
    /// RK4 step.
    pub dt: f64,
    /// Fixed-step RK4 (with `dt`) or adaptive Dormand-Prince 5(4).
    pub integrator: Integrator,
    pub t_end: f64,
    /// Sample spacing of the CSV and of the metrics.
    pub output_dt: f64,
    /// Parameters of the simulated plant and actuators (spec order).
    pub plant_params: Vec<f64>,
    /// Parameters the controller believes (differ from the plant's under `--model-error`).
    pub ctrl_params: Vec<f64>,
    pub state_bound: f64,
    pub error_bound: f64,
    /// Output reference (`--reference`; default the paper's step).
    pub reference: ReferenceKind,
    /// Duration, period and radius of the shaped references.
    pub reference_shape: Shape,
    /// Integral action in the outer loop (`--integral`; off by default, as in the paper).
    pub integral: bool,
    /// Controller sample rate in Hz with zero-order hold (`--sample-rate`); None runs the controller in continuous time.
    pub sample_rate: Option<f64>,
    /// Actuator limits applied in cases 2-4 (default: none; [`Config::spec_limits`] takes the spec's `[actuators.limits]` and `[actuators.rate_limits]`, `--limits` on the command line).
    pub limits: Limits,
    /// How Case 3 meets the limits (`--limits-method`; default the command filter). Without limits it has no effect.
    pub limits_method: LimitsMethod,
    /// Natural frequency and damping of Case 3's command filters (`--filter-wn`, `--filter-zeta`).
    pub command_filter: FilterSettings,
    /// Plant states of the start set over the scenario's (`--initial NAME=VALUE`): (index in `[states]` order, value), in the order given.
    pub initial: Vec<(usize, f64)>,
    /// Outputs of the reference set over the scenario's (`--target NAME=VALUE`): (index in `[outputs]` order, value).
    pub target: Vec<(usize, f64)>,
    /// Case 3 with the generated typed kernels where the model has them ([`super::fused`], `--kernels fused`); off: the function table.
    pub fused: bool,
    /// Close the loop on an extended Kalman filter's estimate ([`super::estimated`], `--estimator ekf`); None: on the true state.
    /// The controller then runs sampled at the measurement rate, which [`Config::sample_rate`] holds.
    pub estimator: Option<super::estimated::EstimatorConfig>,
}

impl Config {
    /// End time of a model whose spec has no `[scenario] t_end` [s].
    pub const DEFAULT_T_END: f64 = 15.0;
    /// RK4 step [s] (no spec sets one).
    pub const DEFAULT_DT: f64 = 1e-3;
    /// Case 3's backstepping gain c [1/s].
    pub const DEFAULT_INNER_GAIN: f64 = 150.0;
    /// Case 3's command-filter time constant [s].
    pub const DEFAULT_FILTER_TAU: f64 = 0.005;

    /// The defaults of `feedlin simulate MODEL --case N`.
    pub fn new(model: &dyn Model, case: Case) -> Config {
        let p = model.info().param_defaults.to_vec();
        Config {
            case,
            from_rest: false,
            controller: ControllerKind::Lsdp,
            wc: None,
            inner_gain: Config::DEFAULT_INNER_GAIN,
            filter_tau: Config::DEFAULT_FILTER_TAU,
            dt: Config::DEFAULT_DT,
            integrator: Integrator::Rk4,
            t_end: model
                .info()
                .scenario
                .and_then(|sc| sc.t_end)
                .unwrap_or(Config::DEFAULT_T_END),
            output_dt: 0.01,
            plant_params: p.clone(),
            ctrl_params: p,
            state_bound: 1e4,
            error_bound: 100.0,
            reference: ReferenceKind::Step,
            reference_shape: Shape::default(),
            integral: false,
            sample_rate: None,
            limits: Limits::free(model.info()),
            limits_method: LimitsMethod::Filter,
            command_filter: FilterSettings::DEFAULT,
            initial: vec![],
            target: vec![],
            fused: false,
            estimator: None,
        }
    }

    /// Sets a plant state of the start by name (over the scenario's).
    pub fn set_initial(&mut self, model: &dyn Model, name: &str, value: f64) -> Result<(), String> {
        let info = model.info();
        let i = by_name(info.state_names, name, "state", info.name)?;
        self.initial.push((i, value));
        Ok(())
    }

    /// Sets an output's reference by name (over the scenario's).
    pub fn set_target(&mut self, model: &dyn Model, name: &str, value: f64) -> Result<(), String> {
        let info = model.info();
        let i = by_name(info.output_names, name, "output", info.name)?;
        self.target.push((i, value));
        Ok(())
    }

    /// Applies the actuator limits declared in the spec (no change for a spec without them).
    pub fn spec_limits(&mut self, model: &dyn Model) {
        self.limits = Limits::from_spec(model.info());
    }

    /// Sets a parameter by name in both the plant and the controller.
    pub fn set_param(&mut self, model: &dyn Model, name: &str, value: f64) -> Result<(), String> {
        let info = model.info();
        let i = info
            .param_names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| format!("model {} has no parameter `{name}`", info.name))?;
        self.plant_params[i] = value;
        self.ctrl_params[i] = value;
        Ok(())
    }

    /// The controller's parameters become the plant's scaled by (1 + pct/100): a uniform modelling error.
    pub fn model_error(&mut self, pct: f64) {
        self.ctrl_params = self
            .plant_params
            .iter()
            .map(|p| p * (1.0 + pct / 100.0))
            .collect();
    }
}

/// The index of `name` in `names`, or a message listing the valid names.
fn by_name(names: &[&str], name: &str, what: &str, model: &str) -> Result<usize, String> {
    names.iter().position(|n| *n == name).ok_or_else(|| {
        format!(
            "model {model} has no {what} `{name}` ({what}s: {})",
            names.join(", ")
        )
    })
}

/// How the two-stage law (Case 3) meets the actuator limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitsMethod {
    /// Command-filtered backstepping ([`super::command_filter`]): the actuator references are filtered with the limits' magnitude and rate bounds, the inner loop tracks the filtered references with their exact derivatives, and the outer loop runs on compensated errors (anti-windup).
    Filter,
    /// The commands saturate and nothing else changes (the law of the earlier rounds, kept for comparison).
    Saturate,
}

impl LimitsMethod {
    /// The name on the command line and in run records.
    pub const fn name(self) -> &'static str {
        match self {
            LimitsMethod::Filter => "filter",
            LimitsMethod::Saturate => "saturate",
        }
    }
}

/// Which integrator a run uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Integrator {
    /// Fixed-step classical Runge-Kutta with [`Config::dt`].
    Rk4,
    /// Adaptive Dormand-Prince 5(4) with this relative tolerance (absolute tolerance 1e-3 of it).
    Dp45 { rtol: f64 },
}

/// Default crossovers: the spec's `[scenario.crossover]` (the tri-rotor's: 2 rad/s on attitude, 1 rad/s on position, trirotor-reference.md
/// section 5), and for every output it does not name a rate from the plant's own ([`super::timescale`]: a decade below the spectral
/// radius of its linearisation at the default operating point, between 1 rad/s and 0.05 / dt, below a third of the actuators' slowest rate).
/// Computed once per model (the default scenario's equilibrium search is not repeated for every run of a campaign).
pub fn default_wc(model: &dyn Model) -> Vec<f64> {
    let info = model.info();
    let spec = info.scenario.map_or(&[][..], |sc| sc.crossover);
    let named = |i: usize| spec.iter().any(|&(j, _)| j == i);
    let fill = if (0..info.output_names.len()).all(named) {
        1.0
    } else {
        plant_crossover(model)
    };
    let mut wc = vec![fill; info.output_names.len()];
    for &(i, w) in spec {
        wc[i] = w;
    }
    wc
}

/// [`super::timescale::of_model`]'s crossover, cached by model name.
fn plant_crossover(model: &dyn Model) -> f64 {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static CACHE: OnceLock<Mutex<HashMap<String, f64>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    let name = model.info().name;
    if let Some(&w) = cache.lock().ok().as_ref().and_then(|c| c.get(name)) {
        return w;
    }
    let w = super::timescale::of_model(model).crossover;
    if let Ok(mut c) = cache.lock() {
        c.insert(name.to_string(), w);
    }
    w
}
