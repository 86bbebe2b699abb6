//! The interface that feedlin's generated models implement and its runtime drives: [`Model`], typed function ids ([`Function`]),
//! finite-difference relations ([`Check`]), the law error ([`LawError`]) and the guarded linear solve the laws use; the two-stage law's
//! kernels ([`TwoStageKernels`], and [`TwoStageKernels2`] for two runs at once on [`F2`] lanes); [`program`], the same functions as
//! an instruction list for plants loaded at run time.
//!
//! It is `#![no_std]` and depends on nalgebra and libm alone, so generated models can be used on a flight controller.
//! Generated code names this crate as `::feedlin_model`; use [`include_models!`] to include what `feedlin_codegen::Builder` wrote.

#![no_std]

pub use nalgebra;

mod function;
mod kernels;
mod lanes;
pub mod program;
mod rng;
mod solve;

pub use function::{Along, Arg, Check, Function, System, Wrt};
pub use kernels::{TwoStageKernels, TwoStageKernels2};
pub use lanes::{Mask2, F2};
pub use rng::Rng;
pub use solve::{margin, solve, SINGULARITY_TOLERANCE};

use core::fmt;

/// Why a generated function could not be evaluated.
#[derive(Clone, Debug, PartialEq)]
pub enum LawError {
    /// The decoupling matrix is numerically singular here; `margin` is the scale-free singularity margin that fell below the tolerance: beta's
    /// LU pivot ratio after row equilibration, or, where det beta has state-dependent factors, the smallest |factor| / its typical size.
    Singular { margin: f64 },
    /// Some entry of b or beta is not finite (the state is on the singular set of the expressions themselves).
    NonFinite,
    /// No function with this index.
    UnknownFunction(usize),
    /// This model has no such function (for example a full-system function of a model without actuators).
    Missing(Function),
    /// An argument slice of the slice-level [`Model::call`] has the wrong length.
    WrongLength {
        arg: Arg,
        expected: usize,
        got: usize,
    },
}

impl fmt::Display for LawError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LawError::Singular { margin } => write!(f, "decoupling matrix is singular here (singularity margin {margin:.3e} < {SINGULARITY_TOLERANCE:e})"),
            LawError::NonFinite => write!(f, "b or beta is not finite here"),
            LawError::UnknownFunction(i) => write!(f, "no generated function with index {i}"),
            LawError::Missing(id) => write!(f, "this model has no function `{}`", id.name()),
            LawError::WrongLength { arg, expected, got } => write!(f, "argument `{}` has {got} entries, expected {expected}", arg.name()),
        }
    }
}

impl core::error::Error for LawError {}

/// Arguments of a slice-level call; a function reads only the ones its [`FnInfo::args`] names, and checks their lengths.
#[derive(Clone, Copy, Debug, Default)]
pub struct Args<'a> {
    /// Plant state.
    pub x: &'a [f64],
    /// Actuator state.
    pub xa: &'a [f64],
    /// Plant input.
    pub u: &'a [f64],
    /// A plant-state velocity (for directional derivatives).
    pub xdot: &'a [f64],
    /// Virtual input of a law.
    pub v: &'a [f64],
    /// Parameters in spec order.
    pub p: &'a [f64],
}

impl<'a> Args<'a> {
    /// The slice of one argument kind.
    pub fn slice(&self, arg: Arg) -> &'a [f64] {
        match arg {
            Arg::X => self.x,
            Arg::Xa => self.xa,
            Arg::U => self.u,
            Arg::Xdot => self.xdot,
            Arg::V => self.v,
            Arg::P => self.p,
            Arg::Out => &[],
        }
    }

    /// One argument as a fixed-size vector, or [`LawError::WrongLength`] when its slice does not have exactly `N` entries.
    pub fn vector<const N: usize>(&self, arg: Arg) -> Result<nalgebra::SVector<f64, N>, LawError> {
        let s = self.slice(arg);
        if s.len() != N {
            return Err(LawError::WrongLength {
                arg,
                expected: N,
                got: s.len(),
            });
        }
        Ok(nalgebra::SVector::<f64, N>::from_column_slice(s))
    }
}

/// A generated function of a model.
#[derive(Clone, Copy, Debug)]
pub struct FnInfo {
    /// Which function this is.
    pub id: Function,
    /// Its name in the generated module (`full_b_beta`, ...), for people.
    pub name: &'static str,
    pub doc: &'static str,
    /// Output shape; matrices are written row-major.
    pub rows: usize,
    pub cols: usize,
    /// The arguments it reads, in call order.
    pub args: &'static [Arg],
}

/// What an actuator limit bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitOn {
    /// An actuator input (the command saturates).
    Input,
    /// An actuator state (a hard stop).
    State,
}

/// One entry of the spec's `[actuators.limits]`: min <= value <= max, both finite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limit {
    pub on: LimitOn,
    /// Index in [actuators.inputs] or [actuators.states] order.
    pub index: usize,
    pub min: f64,
    pub max: f64,
}

/// The simulation scenario a spec carries in `[scenario]`: values by index, every other entry at its generic default.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scenario {
    /// Plant state at t = 0 (index in `[states]` order, value); unnamed states start at 0.
    pub initial: &'static [(usize, f64)],
    /// Output reference (index in `[outputs]` order, value); unnamed outputs keep their initial value.
    pub reference: &'static [(usize, f64)],
    /// The plant state at which the actuators' steady state is computed for the start (a trim hint, e.g. hover); unnamed states 0.
    pub trim: &'static [(usize, f64)],
    /// Outer-loop crossover per output [rad/s]; unnamed outputs 1 rad/s.
    pub crossover: &'static [(usize, f64)],
    /// Simulation horizon in seconds, if the spec sets one.
    pub t_end: Option<f64>,
}

/// The law of one dispersed quantity in a Monte Carlo campaign.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distribution {
    Normal {
        mean: f64,
        sd: f64,
    },
    /// Uniform on [lo, hi].
    Uniform {
        lo: f64,
        hi: f64,
    },
}

/// What a dispersion draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DispersionOn {
    /// A parameter (index in `[parameters]` order); the distribution is of a factor of its nominal value.
    Param,
    /// A plant state's initial value (index in `[states]` order); the distribution is of the value itself, in the state's unit.
    Initial,
}

/// One entry of the spec's `[uncertainty]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dispersion {
    pub on: DispersionOn,
    pub index: usize,
    pub distribution: Distribution,
    /// The controller is given the drawn value (`known = true`); otherwise it keeps the nominal one.
    pub known: bool,
}

/// One sensor of the spec's `[measurements]`: y = expr(x) + v, v ~ N(0, sd^2) per sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    pub name: &'static str,
    /// The expression as written in the spec.
    pub expr: &'static str,
    /// Noise standard deviation, in the expression's unit (positive).
    pub sd: f64,
}

/// What an estimator of a model needs beyond its generated `meas`, `meas_jacobian` and `xdot_jacobian`: the spec's
/// `[measurements]` (in file order, the rows of `meas`) and `[process_noise]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimation {
    pub measurements: &'static [Measurement],
    /// (state index in `[states]` order, q): white noise of intensity q (the state's rate unit per sqrt(Hz)) on that state's rate,
    /// so the filter's spectral density is q^2; unnamed states have none.
    pub process_noise: &'static [(usize, f64)],
}

/// Static description of a model.
#[derive(Debug)]
pub struct ModelInfo {
    pub name: &'static str,
    pub doc: &'static str,
    /// The spec as the generator was given it (relative path).
    pub spec_path: &'static str,
    /// FNV-1a hash of the spec text (16 hex digits), so a run record names the exact spec.
    pub spec_hash: &'static str,
    pub state_names: &'static [&'static str],
    pub state_descriptions: &'static [&'static str],
    pub input_names: &'static [&'static str],
    pub input_descriptions: &'static [&'static str],
    pub output_names: &'static [&'static str],
    pub actuator_state_names: &'static [&'static str],
    pub actuator_state_descriptions: &'static [&'static str],
    pub actuator_input_names: &'static [&'static str],
    pub actuator_output_names: &'static [&'static str],
    pub param_names: &'static [&'static str],
    pub param_defaults: &'static [f64],
    pub relative_degrees: &'static [usize],
    pub full_relative_degrees: &'static [usize],
    pub actuator_relative_degrees: &'static [usize],
    pub has_actuators: bool,
    pub has_c1c2: bool,
    pub has_reference: bool,
    pub zero_dynamics_dim: usize,
    pub full_zero_dynamics_dim: usize,
    pub det_beta_factored: &'static str,
    pub singular_set: &'static str,
    pub full_det_beta_factored: &'static str,
    pub full_singular_set: &'static str,
    /// Where the plant's det beta is undefined (a factor of its denominator vanishes); empty when nowhere.
    pub undefined_where: &'static str,
    /// The same for the full system; empty without actuators.
    pub full_undefined_where: &'static str,
    /// The generator's report of this model (`feedlin-codegen report`), embedded at build time.
    pub report_text: &'static str,
    /// The same report as JSON (`report --json`).
    pub report_json: &'static str,
    pub functions: &'static [FnInfo],
    pub checks: &'static [Check],
    /// The spec's `[actuators.limits]`, in file order (empty without).
    pub actuator_limits: &'static [Limit],
    /// The spec's `[actuators.rate_limits]`: bounds on the rate (units per second) of actuator inputs or states, for command filters.
    pub actuator_rate_limits: &'static [Limit],
    /// The spec's `[scenario]`, if it has one.
    pub scenario: Option<Scenario>,
    /// The spec's `[uncertainty]`, in file order (empty without).
    pub uncertainty: &'static [Dispersion],
}

impl ModelInfo {
    /// Index of a function in [`ModelInfo::functions`] (what [`Model::call`] takes), if the model has it.
    pub fn index(&self, id: Function) -> Option<usize> {
        self.functions.iter().position(|f| f.id == id)
    }

    /// The description of a function, if the model has it.
    pub fn get(&self, id: Function) -> Option<&'static FnInfo> {
        self.functions.iter().find(|f| f.id == id)
    }

    /// Index of a function by its generated name (for names typed by people, e.g. on a command line).
    pub fn function(&self, name: &str) -> Option<usize> {
        self.functions.iter().position(|f| f.name == name)
    }
}

/// What every generated model implements.
pub trait Model: Sync {
    /// Names, dimensions, defaults, relative degrees, the function table and its finite-difference relations.
    fn info(&self) -> &'static ModelInfo;

    /// Evaluates function `f` (an index into `info().functions`) into `out` (row-major, exactly rows x cols entries).
    /// Wrong slice lengths give [`LawError::WrongLength`], never a panic.
    fn call(&self, f: usize, a: &Args<'_>, out: &mut [f64]) -> Result<(), LawError>;

    /// The spec's `[measurements]` and `[process_noise]`, for models that declare measurements (they also have `meas`,
    /// `meas_jacobian` and `xdot_jacobian`). A method rather than a [`ModelInfo`] field, so the generated code of every model
    /// without measurements stays as it was.
    fn estimation(&self) -> Option<&'static Estimation> {
        None
    }

    /// Evaluates a function by id (one linear search of a short table: resolve [`ModelInfo::index`] once in hot loops).
    fn call_fn(&self, id: Function, a: &Args<'_>, out: &mut [f64]) -> Result<(), LawError> {
        let i = self.info().index(id).ok_or(LawError::Missing(id))?;
        self.call(i, a, out)
    }

    /// Calls `f` with this model's [`TwoStageKernels`] for these plant and controller parameters (each `info().param_names.len()` long) and
    /// returns true, or returns false without calling it where the generator emitted none (no actuator subsystem or reference map, or a
    /// plant beta too large to unroll). A callback rather than a returned box keeps this crate free of an allocator.
    fn with_two_stage_kernels(
        &self,
        plant: &[f64],
        ctrl: &[f64],
        f: &mut dyn FnMut(&mut dyn TwoStageKernels),
    ) -> bool {
        let _ = (plant, ctrl, f);
        false
    }

    /// [`Model::with_two_stage_kernels`] for two runs at once ([`TwoStageKernels2`]): run k's plant and controller parameters are
    /// `plant[k]` and `ctrl[k]`. False without calling `f` where the model has no such kernels.
    fn with_two_stage_kernels2(
        &self,
        plant: [&[f64]; 2],
        ctrl: [&[f64]; 2],
        f: &mut dyn FnMut(&mut dyn TwoStageKernels2),
    ) -> bool {
        let _ = (plant, ctrl, f);
        false
    }
}

/// Checks the length of a slice-level call's output buffer (used by generated dispatch code).
pub fn check_out(out: &[f64], expected: usize) -> Result<(), LawError> {
    if out.len() == expected {
        Ok(())
    } else {
        Err(LawError::WrongLength {
            arg: Arg::Out,
            expected,
            got: out.len(),
        })
    }
}

/// Includes the file `feedlin_codegen::Builder::compile` wrote into `OUT_DIR`: one module per spec and `MODELS`, the list of them.
///
/// ```ignore
/// feedlin_model::include_models!();
/// ```
#[macro_export]
macro_rules! include_models {
    () => {
        include!(concat!(env!("OUT_DIR"), "/feedlin_models.rs"));
    };
    ($file:literal) => {
        include!(concat!(env!("OUT_DIR"), "/", $file));
    };
}
