//! Where a run starts and what it tracks: the initial plant and actuator state and the output reference, from the spec's `[scenario]` ([`feedlin_model::Scenario`]) or the generic rule.
//!
//! With a `[scenario]` (the tri-rotor's: trirotor-reference.md section 6, reference eta = 0,
//! lambda = (0, 0, 5), initial eta = (0.2, -0.2, 0.3), lambda = (1, -1, 3), v = w = 0): its initial
//! state (other states 0), its reference (other outputs keep their initial value), and the
//! actuators at the trim of its trim state; the trim is computed, not typed in: the hover input
//! alpha(x_trim) (the law at v = 0) mapped through the reference map, then to actuator states.
//! Without one: the initial state is 0 (or 0.1 in every component where the law cannot be
//! evaluated at 0, e.g. a magnet gap of zero), moved by Newton's method on T(x) to rest at the
//! same outputs (all output derivatives zero: for maglev the current that holds the ball) where
//! T determines the state, else (zero dynamics) to the equilibrium nearest it at the same outputs
//! where it is not at rest already (the PMSM's current that holds its load torque); the reference is the initial outputs plus 0.2, and the actuators start
//! at the trim of alpha(x0). `--from-rest` starts all actuator states at zero.
//!
//! On top of either: [`Config::initial`] (`--initial NAME=VALUE`) sets plant states of the start and
//! [`Config::target`] (`--target NAME=VALUE`) outputs of the reference (unnamed outputs keep their
//! scenario value, or without a `[scenario]` their initial value). Every reference is checked for an
//! equilibrium ([`equilibrium::find`]): one that has none is run anyway with a warning and
//! [`Scenario::equilibrium`] `None`. The generic step is chosen so that it has one: every output
//! stepped by 0.2 if that is an equilibrium, else only the outputs whose step alone is, else the
//! initial outputs held, each with a note saying so.

use super::equilibrium::{self, Equilibrium};
use super::Config;
use crate::eval::call;
use crate::solve::{Newton, NewtonError};
use feedlin_model::{Args, Function, Model, System};

/// Initial plant and actuator state and output reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub x0: Vec<f64>,
    pub xa0: Vec<f64>,
    pub y_ref: Vec<f64>,
    /// A state and input that hold the outputs at `y_ref`; `None` when the search found none (not a proof that none exists).
    pub equilibrium: Option<Equilibrium>,
    /// The actuators' trim at the equilibrium's input (models with actuators).
    pub xa_eq: Option<Vec<f64>>,
    /// What the set-up decided or found that the user should be told (printed on stderr, kept in the run record).
    pub warnings: Vec<String>,
}

impl Scenario {
    /// Whether the reference is an equilibrium of the plant: true where one was found, None where the search found none (it may
    /// still exist: the search does not prove absence, so it never says false).
    pub fn reachable(&self) -> Option<bool> {
        self.equilibrium.is_some().then_some(true)
    }
}

/// Arguments with the plant state and parameters only.
fn at_x<'a>(x: &'a [f64], p: &'a [f64]) -> Args<'a> {
    Args {
        x,
        p,
        ..Default::default()
    }
}

/// The scenario of the module doc.
pub fn scenario(model: &dyn Model, cfg: &Config) -> Result<Scenario, String> {
    let info = model.info();
    let p = &cfg.plant_params[..];
    let spec_scenario = info
        .scenario
        .filter(|sc| !sc.initial.is_empty() || !sc.reference.is_empty());
    let Start {
        x0,
        y_ref,
        x_trim,
        equilibrium,
        warnings,
    } = match spec_scenario {
        Some(sc) => from_spec(model, p, &sc, cfg)?,
        None => generic(model, p, cfg)?,
    };
    let xa0 = if !info.has_actuators || cfg.from_rest {
        vec![0.0; info.actuator_state_names.len()]
    } else {
        let u = call(model, Function::Alpha(System::Plant), &at_x(&x_trim, p))
            .map_err(|e| format!("hover input: {e}"))?;
        trim(model, &u, p)?
    };
    let xa_eq = equilibrium
        .as_ref()
        .filter(|_| info.has_actuators)
        .and_then(|e| trim(model, &e.u, p).ok());
    Ok(Scenario {
        x0,
        xa0,
        y_ref,
        equilibrium,
        xa_eq,
        warnings,
    })
}

/// Index and value pairs written over `v`.
fn apply(v: &mut [f64], overrides: &[(usize, f64)]) {
    for &(i, x) in overrides {
        v[i] = x;
    }
}

/// A value for messages: as typed where that is short (0.2, 40), else to 6 significant digits; rounding-level values as 0.
fn shown(v: f64) -> String {
    let plain = format!("{v}");
    if v.abs() < 1e-12 {
        "0".into()
    } else if plain.len() <= 10 {
        plain
    } else {
        format!("{v:.6e}")
    }
}

/// `name = value, ...` of the entries of `v`, for messages.
fn listed(names: &[&str], v: &[f64], which: impl Fn(usize) -> bool) -> String {
    let parts: Vec<String> = (0..v.len())
        .filter(|&i| which(i))
        .map(|i| format!("{} = {}", names[i], shown(v[i])))
        .collect();
    parts.join(", ")
}

/// The equilibrium for a reference the user (or the spec) chose, with a warning when there is none or when the law is singular there.
fn checked(
    model: &dyn Model,
    p: &[f64],
    x0: &[f64],
    y_ref: &[f64],
    trim: Option<&[f64]>,
) -> (Option<Equilibrium>, Vec<String>) {
    let info = model.info();
    let (eq, mut warnings) = match equilibrium::search_near(model, p, x0, y_ref, trim) {
        Ok(e) => (Some(e), vec![]),
        Err(none) => (
            None,
            vec![format!(
                "no equilibrium of the plant was found for the reference ({}): {} for f(x) + G(x) u = 0 with these outputs; \
                 if there is none, holding the outputs there drives the internal states away; running anyway",
                listed(info.output_names, y_ref, |_| true),
                none.describe()
            )],
        ),
    };
    warnings.extend(singular_warning(model, p, eq.as_ref()));
    (eq, warnings)
}

/// The warning for an equilibrium in the singular set, where there is one.
fn singular_warning(model: &dyn Model, p: &[f64], eq: Option<&Equilibrium>) -> Option<String> {
    let e = eq.filter(|e| equilibrium::singular_at(model, p, e))?;
    let info = model.info();
    Some(format!(
        "the law cannot be evaluated at the equilibrium that holds the reference ({}; singular set: {}), so it cannot hold the outputs there",
        listed(info.state_names, &e.x, |_| true),
        info.singular_set
    ))
}

/// The plant's side of a scenario: initial state, output reference, and the state whose trim the actuators start at.
struct Start {
    x0: Vec<f64>,
    y_ref: Vec<f64>,
    x_trim: Vec<f64>,
    equilibrium: Option<Equilibrium>,
    warnings: Vec<String>,
}

/// The spec's scenario with the command line's overrides: initial state, reference and trim state.
fn from_spec(
    model: &dyn Model,
    p: &[f64],
    sc: &feedlin_model::Scenario,
    cfg: &Config,
) -> Result<Start, String> {
    let n = model.info().state_names.len();
    let mut x0 = vec![0.0; n];
    apply(&mut x0, sc.initial);
    apply(&mut x0, &cfg.initial);
    let mut y_ref = call(model, Function::H, &at_x(&x0, p))?;
    apply(&mut y_ref, sc.reference);
    apply(&mut y_ref, &cfg.target);
    let mut trim = if sc.trim.is_empty() {
        x0.clone()
    } else {
        vec![0.0; n]
    };
    apply(&mut trim, sc.trim);
    // The declared operating point: the start with the trim's values, as the generator's zero-dynamics verdict takes it.
    let declared = (!sc.trim.is_empty()).then(|| {
        let mut t = x0.clone();
        apply(&mut t, sc.trim);
        t
    });
    let (equilibrium, warnings) = checked(model, p, &x0, &y_ref, declared.as_deref());
    Ok(Start {
        x0,
        y_ref,
        x_trim: trim,
        equilibrium,
        warnings,
    })
}

/// The generic scenario: at rest near 0 (then the `--initial` overrides), the reference the `--target` overrides or a reachable step ([`default_step`]); the trim state is the initial state.
fn generic(model: &dyn Model, p: &[f64], cfg: &Config) -> Result<Start, String> {
    let n = model.info().state_names.len();
    let alpha_ok = |x: &[f64]| call(model, Function::Alpha(System::Plant), &at_x(x, p)).is_ok();
    let mut x0 = vec![0.0; n];
    if !alpha_ok(&x0) {
        x0 = vec![0.1; n];
    }
    // Start at rest: the same outputs with every output derivative zero (an equilibrium, e.g. the levitated ball's balancing current), where T(x) determines the state.
    if let Some(x) = rest_state(model, p, &x0).filter(|x| alpha_ok(x)) {
        x0 = x;
    } else if let Some(x) = rest_equilibrium(model, p, &x0).filter(|x| alpha_ok(x)) {
        // Zero dynamics: T does not fix the state, so rest is the equilibrium at the same outputs (the PMSM's load-holding current).
        x0 = x;
    }
    apply(&mut x0, &cfg.initial);
    let y0 = call(model, Function::H, &at_x(&x0, p))?;
    let (y_ref, equilibrium, warnings) = if cfg.target.is_empty() {
        default_step(model, p, &x0, &y0)
    } else {
        let mut y_ref = y0;
        apply(&mut y_ref, &cfg.target);
        let (eq, w) = checked(model, p, &x0, &y_ref, None);
        (y_ref, eq, w)
    };
    Ok(Start {
        x_trim: x0.clone(),
        x0,
        y_ref,
        equilibrium,
        warnings,
    })
}

/// The generic step, [`DEFAULT_STEP`] on every output, if it is an equilibrium; else the step on only those outputs whose own step is one; else the initial outputs held.
/// When none of these is an equilibrium, the full step with the warning of [`checked`].
fn default_step(
    model: &dyn Model,
    p: &[f64],
    x0: &[f64],
    y0: &[f64],
) -> (Vec<f64>, Option<Equilibrium>, Vec<String>) {
    let names = model.info().output_names;
    let step = |which: &dyn Fn(usize) -> bool| -> Vec<f64> {
        (0..y0.len())
            .map(|i| y0[i] + if which(i) { DEFAULT_STEP } else { 0.0 })
            .collect()
    };
    let full = step(&|_| true);
    if let Some(eq) = equilibrium::find(model, p, x0, &full) {
        let w = singular_warning(model, p, Some(&eq)).into_iter().collect();
        return (full, Some(eq), w);
    }
    let alone: Vec<bool> = (0..y0.len())
        .map(|i| equilibrium::find(model, p, x0, &step(&|j| j == i)).is_some())
        .collect();
    let partial = step(&|i| alone[i]);
    let why = format!(
        "no equilibrium of the plant was found for the default step of every output by {DEFAULT_STEP} ({})",
        listed(names, &full, |_| true)
    );
    let (y_ref, what) = if alone.iter().any(|&a| a) {
        let what = format!("stepping only {}", listed(names, &partial, |i| alone[i]));
        (partial, what)
    } else {
        (
            y0.to_vec(),
            format!(
                "holding the initial outputs ({})",
                listed(names, y0, |_| true)
            ),
        )
    };
    match equilibrium::find(model, p, x0, &y_ref) {
        Some(eq) => {
            let mut w = vec![format!("{why}; {what} instead")];
            w.extend(singular_warning(model, p, Some(&eq)));
            (y_ref, Some(eq), w)
        }
        None => {
            let (eq, w) = checked(model, p, x0, &full, None);
            (full, eq, w)
        }
    }
}

/// The generic reference step on each output, in the output's units.
pub const DEFAULT_STEP: f64 = 0.2;

/// The state with the outputs of `x0` and all their derivatives zero, found by Newton's method on the normal-form coordinates T(x);
/// `None` when T does not determine the state (zero dynamics) or Newton does not converge.
fn rest_state(model: &dyn Model, p: &[f64], x0: &[f64]) -> Option<Vec<f64>> {
    let n = x0.len();
    let id = Function::T(System::Plant);
    let mut target = call(model, id, &at_x(x0, p)).ok()?;
    if target.len() != n {
        return None;
    }
    let mut row = 0;
    for &r in model.info().relative_degrees {
        target[row + 1..row + r].fill(0.0);
        row += r;
    }
    let t = |x: &[f64], out: &mut [f64]| model.call_fn(id, &at_x(x, p), out);
    let mut x = x0.to_vec();
    Newton::new(n).solve(t, &target, &mut x).ok()?;
    Some(x)
}

/// Where `x0` is not at rest under alpha(x0) (some rate is nonzero), the equilibrium nearest it with the same outputs; None where it
/// already is at rest (kept bit for bit) or no equilibrium is found.
fn rest_equilibrium(model: &dyn Model, p: &[f64], x0: &[f64]) -> Option<Vec<f64>> {
    let u = call(model, Function::Alpha(System::Plant), &at_x(x0, p)).ok()?;
    let a = Args {
        x: x0,
        u: &u,
        p,
        ..Default::default()
    };
    let xdot = call(model, Function::Xdot, &a).ok()?;
    let scale = 1.0 + x0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if xdot.iter().all(|v| v.abs() <= 1e-12 * scale) {
        return None;
    }
    let y0 = call(model, Function::H, &at_x(x0, p)).ok()?;
    equilibrium::find(model, p, x0, &y0).map(|e| e.x)
}

/// The actuator normal-form coordinates (y_a, 0, ..., 0) per channel, into `target`: the actuators at rest at outputs `ya`.
pub(crate) fn trim_target(ra: &[usize], ya: &[f64], target: &mut [f64]) {
    let mut row = 0;
    for (i, &r) in ra.iter().enumerate() {
        target[row] = ya[i];
        target[row + 1..row + r].fill(0.0);
        row += r;
    }
}

/// Actuator trim for plant input u: reference(u) turned into actuator states.
fn trim(model: &dyn Model, u: &[f64], p: &[f64]) -> Result<Vec<f64>, String> {
    let a = Args {
        u,
        p,
        ..Default::default()
    };
    let ya = call(model, Function::Reference, &a)?;
    actuator_state_for(model, &ya, p)
}

/// Actuator state whose actuator normal-form coordinates are (y_a, 0, ..., 0): Newton on act_t from 0 (act_t is the identity for the tri-rotor, so one step).
fn actuator_state_for(model: &dyn Model, ya: &[f64], p: &[f64]) -> Result<Vec<f64>, String> {
    let info = model.info();
    let na = info.actuator_state_names.len();
    let mut target = vec![0.0; na];
    trim_target(info.actuator_relative_degrees, ya, &mut target);
    let id = Function::T(System::Actuator);
    let at = |xa: &[f64], out: &mut [f64]| {
        let a = Args {
            xa,
            p,
            ..Default::default()
        };
        model
            .call_fn(id, &a, out)
            .map_err(|e| format!("{}: {e}", id.name()))
    };
    let mut xa = vec![0.0; na];
    Newton::new(na)
        .solve(at, &target, &mut xa)
        .map_err(|e| match e {
            NewtonError::Eval(m) => m,
            e => format!("actuator trim: Newton on act_t: {e}"),
        })?;
    Ok(xa)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Case;

    #[test]
    fn trirotor_trim_is_hover_equilibrium() {
        let m = crate::find("trirotor").unwrap();
        let cfg = Config::new(m, Case::ActuatorsIgnored);
        let sc = scenario(m, &cfg).unwrap();
        let p = &cfg.plant_params;
        let a = Args {
            xa: &sc.xa0,
            p,
            ..Default::default()
        };
        let u = call(m, Function::Drive, &a).unwrap();
        let mut hover = vec![0.0; 12];
        hover[11] = 5.0;
        let a = Args {
            x: &hover,
            u: &u,
            p,
            ..Default::default()
        };
        let xd = call(m, Function::Xdot, &a).unwrap();
        assert!(xd.iter().all(|v| v.abs() < 1e-9), "{xd:?}");
        // Reference section 1: w_m = sqrt(M g / (3 kf cos a_s0)), a_s0 = atan(kt / (l kf)).
        let get = |n: &str| p[m.info().param_names.iter().position(|s| *s == n).unwrap()];
        let a0 = (get("kt") / (get("l") * get("kf"))).atan();
        let w = (get("M") * get("g") / (3.0 * get("kf") * a0.cos())).sqrt();
        for i in 0..3 {
            assert!((sc.xa0[i] - w).abs() < 1e-9 * w, "{} vs {w}", sc.xa0[i]);
            assert!((sc.xa0[3 + i] - a0).abs() < 1e-12);
        }
    }
}
