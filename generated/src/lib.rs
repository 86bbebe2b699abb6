//! The compiled-in models: one module per `models/*.toml`, generated at build time by `feedlin-codegen` into OUT_DIR, plus the interface the runtime uses to drive any of them generically.
//!
//! Each model module has typed, allocation-free functions on fixed-size nalgebra types (`f`, `g`, `h`, `t`, `b`, `beta`, `law`, ...), a `Params` struct with the spec's defaults, and a registry entry `MODEL` implementing [`Model`], which evaluates the same functions through slices.

use nalgebra::SMatrix;

/// Laws refuse to evaluate when beta's LU pivot ratio (smallest over largest pivot magnitude) is below this.
pub const SINGULARITY_TOLERANCE: f64 = 1e-12;

/// Why a generated function could not be evaluated.
#[derive(Clone, Debug, PartialEq)]
pub enum LawError {
    /// The decoupling matrix is numerically singular here; `margin` is its pivot ratio.
    Singular { margin: f64 },
    /// Some entry of b or beta is not finite (the state is on the singular set of the expressions themselves).
    NonFinite,
    /// No function with this index.
    UnknownFunction(usize),
}

impl std::fmt::Display for LawError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LawError::Singular { margin } => write!(f, "decoupling matrix is singular here (pivot ratio {margin:.3e} < {SINGULARITY_TOLERANCE:e})"),
            LawError::NonFinite => write!(f, "b or beta is not finite here"),
            LawError::UnknownFunction(i) => write!(f, "no generated function with index {i}"),
        }
    }
}

impl std::error::Error for LawError {}

/// LU factorisation with partial pivoting of a row-equilibrated copy of `a`, on the stack; returns the factors, the row permutation and the pivot ratio.
/// Row equilibration makes the ratio scale-free, so rows with tiny physical scale (kf / M ~ 1e-5) do not count as near-singular.
fn lu<const N: usize>(a: &SMatrix<f64, N, N>) -> ([[f64; N]; N], [usize; N], [f64; N], f64) {
    let mut m = [[0.0; N]; N];
    let mut scale = [1.0; N];
    for i in 0..N {
        let amax = (0..N).map(|j| a[(i, j)].abs()).fold(0.0, f64::max);
        scale[i] = if amax > 0.0 { 1.0 / amax } else { 1.0 };
        for j in 0..N {
            m[i][j] = a[(i, j)] * scale[i];
        }
    }
    let mut perm = [0usize; N];
    for (i, p) in perm.iter_mut().enumerate() {
        *p = i;
    }
    let (mut pmin, mut pmax) = (f64::INFINITY, 0.0f64);
    for k in 0..N {
        let piv = (k..N)
            .max_by(|&i, &j| m[i][k].abs().total_cmp(&m[j][k].abs()))
            .unwrap_or(k);
        m.swap(k, piv);
        perm.swap(k, piv);
        let d = m[k][k];
        pmin = pmin.min(d.abs());
        pmax = pmax.max(d.abs());
        if d == 0.0 {
            continue;
        }
        for i in k + 1..N {
            let l = m[i][k] / d;
            m[i][k] = l;
            for j in k + 1..N {
                m[i][j] -= l * m[k][j];
            }
        }
    }
    let ratio = if pmax > 0.0 { pmin / pmax } else { 0.0 };
    (m, perm, scale, ratio)
}

/// Scale-free singularity measure of a square matrix: smallest over largest pivot magnitude of the LU factorisation (with partial pivoting) of its row-equilibrated copy; 0 when singular or not finite.
pub fn margin<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    if !a.iter().all(|v| v.is_finite()) {
        return 0.0;
    }
    lu(a).3
}

/// Solves a u = rhs, refusing when a is numerically singular or not finite.
pub fn solve<const N: usize>(
    a: &SMatrix<f64, N, N>,
    rhs: &nalgebra::SVector<f64, N>,
) -> Result<nalgebra::SVector<f64, N>, LawError> {
    if !a.iter().chain(rhs.iter()).all(|v| v.is_finite()) {
        return Err(LawError::NonFinite);
    }
    let (m, perm, scale, ratio) = lu(a);
    if ratio < SINGULARITY_TOLERANCE {
        return Err(LawError::Singular { margin: ratio });
    }
    let mut y = [0.0; N];
    for i in 0..N {
        let mut s = rhs[perm[i]] * scale[perm[i]];
        for j in 0..i {
            s -= m[i][j] * y[j];
        }
        y[i] = s;
    }
    let mut u = nalgebra::SVector::<f64, N>::zeros();
    for i in (0..N).rev() {
        let mut s = y[i];
        for j in i + 1..N {
            s -= m[i][j] * u[j];
        }
        u[i] = s / m[i][i];
    }
    if u.iter().all(|v| v.is_finite()) {
        Ok(u)
    } else {
        Err(LawError::NonFinite)
    }
}

/// Arguments of a slice-based call; a function reads only the ones its [`FnInfo::args`] names.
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

/// A generated function of a model.
#[derive(Clone, Copy, Debug)]
pub struct FnInfo {
    pub name: &'static str,
    pub doc: &'static str,
    /// Output shape; matrices are written row-major.
    pub rows: usize,
    pub cols: usize,
    /// Which of x, xa, u, xdot, v, p it reads.
    pub args: &'static [&'static str],
}

/// A finite-difference relation between two generated functions: target[target_idx] = sum_l d source[source_idx] / d wrt_l * along_l.
/// `wrt` is "x", "xa", "xxa" (x then xa) or "u"; `along` is "unit" (the l = along_idx partial), "col:FN" (column along_idx of function FN) or "xdot".
#[derive(Clone, Copy, Debug)]
pub struct Check {
    pub target: &'static str,
    pub target_idx: usize,
    pub source: &'static str,
    pub source_idx: usize,
    pub wrt: &'static str,
    pub along: &'static str,
    pub along_idx: usize,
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

/// Static description of a model.
#[derive(Debug)]
pub struct ModelInfo {
    pub name: &'static str,
    pub doc: &'static str,
    pub spec_path: &'static str,
    pub state_names: &'static [&'static str],
    pub state_descriptions: &'static [&'static str],
    pub input_names: &'static [&'static str],
    pub input_descriptions: &'static [&'static str],
    pub output_names: &'static [&'static str],
    pub actuator_state_names: &'static [&'static str],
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
    pub functions: &'static [FnInfo],
    pub checks: &'static [Check],
    /// The spec's `[actuators.limits]`, in file order (empty without).
    pub actuator_limits: &'static [Limit],
}

impl ModelInfo {
    /// Index of a function by name.
    pub fn function(&self, name: &str) -> Option<usize> {
        self.functions.iter().position(|f| f.name == name)
    }
}

/// What every generated model implements.
pub trait Model: Sync {
    /// Names, dimensions, defaults, relative degrees, the function table and its finite-difference relations.
    fn info(&self) -> &'static ModelInfo;
    /// Evaluates function `f` (an index into `info().functions`) into `out` (row-major).
    fn call(&self, f: usize, a: &Args<'_>, out: &mut [f64]) -> Result<(), LawError>;
}

include!(concat!(env!("OUT_DIR"), "/registry.rs"));

/// A compiled-in model by name.
pub fn find(name: &str) -> Option<&'static dyn Model> {
    MODELS.iter().copied().find(|m| m.info().name == name)
}

/// The golden fixture of `codegen/tests/fixtures/ok/`, compiled against this interface with warnings denied: emitted code must build cleanly (STYLE.md level 2).
#[cfg(test)]
#[deny(warnings)]
#[allow(
    non_snake_case,
    clippy::all,
    reason = "generated code: spec names and long expressions"
)]
pub mod golden_pendulum {
    include!("../../codegen/tests/fixtures/ok/pendulum.rs");

    #[test]
    fn golden_fixture_compiles_without_warnings_and_its_law_linearises() {
        let p = Params::default();
        let x = nalgebra::SVector::<f64, NX>::new(0.3, -0.2);
        let v = nalgebra::SVector::<f64, 1>::new(0.7);
        let u = law(&x, &p, &v).unwrap();
        // theta'' = omega' from the dynamics must equal v.
        let xd = xdot(&x, &u, &p);
        assert!(
            (xd[1] - v[0]).abs() < 1e-12,
            "theta'' = {} but v = {}",
            xd[1],
            v[0]
        );
    }
}
