//! Zero dynamics of a linearisation at the output reference, numerically: the equilibrium, complementary coordinates, the eigenvalues of the linearisation and the minimum-phase verdict.
//!
//! Where the relative degrees sum to less than the state dimension, y = y_ref held exactly leaves k = n - sum r states free: the zero dynamics
//! (Isidori, Nonlinear Control Systems, 3rd ed., section 4.3). Their stability decides whether the exact law is usable at all (a non-minimum-phase
//! plant tracks its outputs while an internal state runs away), so the generator analyses them for every spec:
//! 1. the equilibrium: (x*, u*) with F(x*) + G(x*) u* = 0 and h(x*) = y_ref, by Levenberg-Marquardt from the scenario's trim or initial state
//!    ("none found" is an answer: the cart-pole cannot hold its pole at a nonzero angle);
//! 2. coordinates eta that complete the normal form: the first states (in spec order) whose unit rows make [dT/dx; d eta/dx] nonsingular at x*
//!    (a local diffeomorphism there; reported when none exists);
//! 3. the linearisation of eta' = q(0, eta): the closed loop x' = F + G alpha (alpha = -beta^-1 b, so y^(r) = 0) restricted to the manifold
//!    T(x) = T(x*), whose tangent is d x / d eta = [dT/dx; P]^-1 [0; I]; Jacobians are exact (forward mode on the expressions), not finite
//!    differences, so a double zero eigenvalue does not split into a spurious pair;
//! 4. the verdict: minimum phase when every eigenvalue has real part below -tol, not minimum phase when one is above tol, otherwise marginal
//!    (null: decided by higher-order terms, not by the linearisation); tol = 1e-6 max(1, |A|_F).

use crate::expr::inverse_mass::InverseMass;
use crate::expr::{Expr, SymId};
use crate::symbolic::derive::{Derivation, Fl, Term};
use crate::symbolic::mechanics::Plant;
use nalgebra::{DMatrix, DVector};
use serde_json::{json, Value};
use std::rc::Rc;
mod search;
use search::*;

/// What the analysis found for one system.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ZeroDynamics {
    /// k = n - sum of the relative degrees.
    pub dimension: usize,
    /// The output reference the analysis holds (output name, value).
    pub reference: Vec<(String, f64)>,
    /// The equilibrium (state name, value), when one was found.
    pub equilibrium: Option<Vec<(String, f64)>>,
    /// The states chosen as the complementary coordinates eta.
    pub coordinates: Vec<String>,
    /// Eigenvalues (re, im) of the zero dynamics' linearisation at the equilibrium, sorted by real part.
    pub eigenvalues: Vec<(f64, f64)>,
    /// Minimum phase (true), not (false), or undecided by the linearisation (None).
    pub minimum_phase: Option<bool>,
    /// Why the verdict is undecided or what it rests on, for people.
    pub note: String,
    /// Every equilibrium the search found for the reference, each with its own verdict (the one above is among them).
    pub equilibria: Vec<EquilibriumVerdict>,
    /// Why the verdict is for [`ZeroDynamics::equilibrium`]: the scenario's trim, the nearest to the initial state, the only one.
    pub chosen_because: String,
    /// How many starts the equilibrium search ran from, and (where it found none) the smallest residual |f + G u|, |h - y_ref| it
    /// reached (NaN, JSON null, where it found one).
    pub starts: usize,
    pub best_residual: f64,
}

/// One equilibrium found for the reference, with the zero dynamics' linearisation there.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EquilibriumVerdict {
    /// The state (name, value).
    pub state: Vec<(String, f64)>,
    /// The input that holds it, in input order.
    pub input: Vec<f64>,
    /// The complementary coordinates eta chosen there.
    pub coordinates: Vec<String>,
    /// Eigenvalues (re, im) of the zero dynamics' linearisation there, sorted by real part.
    pub eigenvalues: Vec<(f64, f64)>,
    pub minimum_phase: Option<bool>,
    pub note: String,
}

impl EquilibriumVerdict {
    /// One entry of `"equilibria"` in `report --json` (DESIGN.md section 4d).
    pub fn json(&self) -> Value {
        json!({
            "state": self.state.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "input": self.input,
            "coordinates": self.coordinates,
            "eigenvalues": self.eigenvalues.iter().map(|&(re, im)| json!([re, im])).collect::<Vec<_>>(),
            "minimum_phase": self.minimum_phase,
            "note": self.note,
        })
    }

    /// The state as `name = value` pairs.
    fn state_text(&self) -> String {
        self.state
            .iter()
            .map(|(n, v)| format!("{n} = {v:.6}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A verdict as a word.
fn verdict_word(mp: Option<bool>) -> &'static str {
    match mp {
        Some(true) => "minimum phase",
        Some(false) => "NOT minimum phase",
        None => "undecided",
    }
}

fn eigen_text(eig: &[(f64, f64)]) -> String {
    eig.iter()
        .map(|&(re, im)| {
            if im == 0.0 {
                format!("{re:.4}")
            } else {
                format!("{re:.4}{:+.4}i", im)
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

impl ZeroDynamics {
    /// The `zero_dynamics` object of `report --json` (DESIGN.md section 4c).
    pub fn json(&self) -> Value {
        json!({
            "dimension": self.dimension,
            "reference": self.reference.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "equilibrium": self.equilibrium.as_ref().map(|e| e.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>()),
            "coordinates": self.coordinates,
            "eigenvalues": self.eigenvalues.iter().map(|&(re, im)| json!([re, im])).collect::<Vec<_>>(),
            "minimum_phase": self.minimum_phase,
            "note": self.note,
            "chosen_because": self.chosen_because,
            "search": {"starts": self.starts, "smallest_residual": if self.best_residual.is_finite() { json!(self.best_residual) } else { Value::Null }},
        })
    }

    /// The `equilibria` list of `report --json` (DESIGN.md section 4d).
    pub(crate) fn equilibria_json(&self) -> Value {
        Value::Array(
            self.equilibria
                .iter()
                .map(EquilibriumVerdict::json)
                .collect(),
        )
    }

    /// One line per equilibrium found, marking the one the verdict is for; empty for dimension 0.
    pub(crate) fn equilibria_text(&self) -> String {
        if self.dimension == 0 {
            return String::new();
        }
        let mut s = String::new();
        for e in &self.equilibria {
            let chosen = self
                .equilibrium
                .as_ref()
                .is_some_and(|c| same_state(c, &e.state));
            s.push_str(&format!(
                "    {} {}: {}; eigenvalues [{}]\n",
                if chosen { "*" } else { "-" },
                e.state_text(),
                verdict_word(e.minimum_phase),
                eigen_text(&e.eigenvalues)
            ));
        }
        s
    }

    /// True where the equilibria found do not all get the same verdict.
    pub(crate) fn verdicts_differ(&self) -> bool {
        self.equilibria
            .windows(2)
            .any(|w| w[0].minimum_phase != w[1].minimum_phase)
    }

    /// One line for people: the verdict and what it rests on.
    pub fn verdict(&self) -> String {
        let v = match self.minimum_phase {
            Some(true) if self.dimension == 0 => "none (the outputs account for every state)",
            Some(true) => "minimum phase",
            Some(false) => "NOT minimum phase",
            None => "undecided (marginal or not analysable)",
        };
        if self.dimension == 0 {
            return v.to_string();
        }
        let eq = match &self.equilibrium {
            Some(e) => e
                .iter()
                .map(|(n, v)| format!("{n} = {v:.6}"))
                .collect::<Vec<_>>()
                .join(", "),
            None => format!("none found from {} starts", self.starts),
        };
        let why = if self.chosen_because.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.chosen_because)
        };
        format!(
            "{v}; eta = ({}); equilibrium {eq}{why}; eigenvalues [{}]; {}",
            self.coordinates.join(", "),
            eigen_text(&self.eigenvalues),
            self.note
        )
    }
}

/// One input-affine system as numbers can see it: x' = F(x) + G(x) u, y = h(x), with its linearisation's T, b and beta.
pub struct System {
    pub vars: Vec<SymId>,
    pub drift: Vec<Expr>,
    /// `cols[j]` is column j of G.
    pub cols: Vec<Vec<Expr>>,
    pub outputs: Vec<Expr>,
    /// The normal-form coordinates T(x), output by output.
    pub t: Vec<Expr>,
    pub b: Vec<Expr>,
    pub beta: Vec<Vec<Expr>>,
    /// det beta's vanishing factors (positive exponent, state-dependent) with their typical sizes: a 1 x 1 or diagonal beta near its
    /// singular set is well conditioned as a matrix, so the factors decide whether a point is singular.
    pub factors: Vec<(Expr, f64)>,
    /// n - sum r.
    pub dim: usize,
    /// The implicit inverse mass matrix the expressions are written over, if any.
    pub inverse_mass: Option<Rc<InverseMass>>,
}

fn exprs(ts: &[Term]) -> Vec<Expr> {
    ts.iter().map(|t| t.expr.clone()).collect()
}

impl System {
    fn of(
        p: &Plant,
        vars: Vec<SymId>,
        drift: Vec<Expr>,
        cols: Vec<Vec<Expr>>,
        outputs: &[Term],
        fl: &Fl,
    ) -> System {
        System {
            vars,
            drift,
            cols,
            outputs: exprs(outputs),
            t: fl.lie.iter().flat_map(|r| exprs(r)).collect(),
            b: exprs(&fl.b),
            beta: fl.beta.iter().map(|r| exprs(r)).collect(),
            factors: fl
                .det
                .singular_factors()
                .map(|f| (f.expr.clone(), f.scale))
                .collect(),
            dim: fl.zero_dynamics_dim(),
            inverse_mass: p.inverse_mass.clone(),
        }
    }

    /// Every expression the analysis evaluates.
    fn expressions(&self) -> impl Iterator<Item = &Expr> {
        let beta = self.beta.iter().flatten();
        let factors = self.factors.iter().map(|f| &f.0);
        self.drift
            .iter()
            .chain(self.cols.iter().flatten())
            .chain(&self.outputs)
            .chain(&self.t)
            .chain(&self.b)
            .chain(beta)
            .chain(factors)
    }

    /// The plant of a derivation.
    pub fn plant(p: &Plant, d: &Derivation) -> System {
        let cols = d.g.iter().map(|c| exprs(c)).collect();
        System::of(p, p.model.states.clone(), exprs(&d.f), cols, &d.h, &d.plant)
    }

    /// The plant plus actuators (states [x; x_a], inputs u_a), for models with actuators.
    pub fn full(p: &Plant, d: &Derivation) -> Option<System> {
        let m = &p.model;
        let a = d.act.as_ref()?;
        let vars = m.states.iter().chain(&m.act_states).copied().collect();
        let cols =
            a.ga.iter()
                .map(|c| {
                    std::iter::repeat_n(Expr::int(0), m.states.len())
                        .chain(exprs(c))
                        .collect()
                })
                .collect();
        Some(System::of(p, vars, exprs(&a.big_f), cols, &d.h, &a.full))
    }
}

/// Symbol values for evaluating expressions at a state.
struct Point<'a> {
    sys: &'a System,
    vals: Vec<f64>,
    /// The system's expressions on one tape, evaluated once per point (issue 34: the search's cost was re-walking shared subtrees).
    tape: crate::expr::tape::Shared<'a>,
}

impl Point<'_> {
    fn set(&mut self, x: &DVector<f64>) {
        for (&k, &v) in self.sys.vars.iter().zip(x.iter()) {
            self.vals[k] = v;
        }
        self.tape.moved();
    }

    fn value(&self, e: &Expr) -> f64 {
        self.tape.value(
            e,
            &self.vals,
            &self.sys.vars,
            self.sys.inverse_mass.as_deref(),
        )
    }

    /// d e / d x_j, exact by forward mode.
    fn partial(&self, e: &Expr, j: usize) -> f64 {
        self.tape.partial(
            e,
            j,
            &self.vals,
            &self.sys.vars,
            self.sys.inverse_mass.as_deref(),
        )
    }

    fn jacobian(&self, es: &[Expr]) -> DMatrix<f64> {
        DMatrix::from_fn(es.len(), self.sys.vars.len(), |i, j| {
            self.partial(&es[i], j)
        })
    }

    fn vector(&self, es: &[Expr]) -> DVector<f64> {
        DVector::from_iterator(es.len(), es.iter().map(|e| self.value(e)))
    }

    fn g(&self) -> DMatrix<f64> {
        let (n, m) = (self.sys.drift.len(), self.sys.cols.len());
        DMatrix::from_fn(n, m, |i, j| self.value(&self.sys.cols[j][i]))
    }

    fn beta(&self) -> DMatrix<f64> {
        let m = self.sys.b.len();
        DMatrix::from_fn(m, m, |i, j| self.value(&self.sys.beta[i][j]))
    }
}

/// Where the equilibrium search starts, and which equilibrium the verdict is for.
pub(crate) struct Starts<'a> {
    /// The scenario's initial state (states of `sys.vars`).
    pub initial: &'a [f64],
    /// The scenario's trim (the initial state with `[scenario.trim]`'s values), when the spec gives one.
    pub trim: Option<&'a [f64]>,
}

/// Probe starts besides the scenario's: states within +-[0.3, 1.5] of the scenario's start (both signs, so that both sides of a
/// singular-set factor through the origin are tried), from a fixed seed so the report is deterministic.
const PROBE_STARTS: usize = 12;

/// Levenberg-Marquardt iterations from a declared start (trim, initial state, outputs at the reference) and from a probe.
const LM_ITERATIONS: usize = 400;
const PROBE_ITERATIONS: usize = 200;

/// Analyses the zero dynamics of one system at the reference `y_ref`: every equilibrium found from the scenario's trim, its initial state
/// and probe starts, each with its verdict; the verdict of the one the scenario declares (the trim's, else the nearest to the initial
/// state in scaled distance) is the system's.
pub(crate) fn analyse(
    sys: &System,
    names: &[String],
    out_names: &[String],
    params: &[f64],
    y_ref: &[f64],
    starts: &Starts,
) -> ZeroDynamics {
    let k = sys.dim;
    let reference: Vec<(String, f64)> = out_names
        .iter()
        .cloned()
        .zip(y_ref.iter().copied())
        .collect();
    let mut zd = ZeroDynamics {
        dimension: k,
        reference,
        minimum_phase: if k == 0 { Some(true) } else { None },
        best_residual: f64::NAN,
        ..Default::default()
    };
    if k == 0 {
        zd.note = "dimension 0: the normal form accounts for every state".into();
        return zd;
    }
    let mut pt = Point {
        sys,
        vals: params.to_vec(),
        tape: crate::expr::tape::Shared::of(sys.expressions()),
    };
    let search = search(&mut pt, y_ref, starts);
    zd.starts = search.starts;
    // The residual matters where nothing was found; where something was, it is rounding noise that would differ between processes.
    zd.best_residual = if search.found.is_empty() {
        digits(search.best_residual, 2)
    } else {
        f64::NAN
    };
    let verdicts: Vec<EquilibriumVerdict> = search
        .found
        .iter()
        .map(|(x, u)| verdict_at(&mut pt, names, x, u))
        .collect();
    let Some((chosen, because)) = choose(&search.found, starts) else {
        zd.note = format!(
            "no equilibrium with the outputs at the reference found from {} starts (smallest residual {:.1e}): holding y there may need the internal states to move (not shown to be impossible)",
            search.starts, search.best_residual
        );
        return zd;
    };
    let c = &verdicts[chosen];
    zd.equilibrium = Some(c.state.clone());
    zd.coordinates = c.coordinates.clone();
    zd.eigenvalues = c.eigenvalues.clone();
    zd.minimum_phase = c.minimum_phase;
    zd.note = c.note.clone();
    zd.chosen_because = because;
    zd.equilibria = verdicts;
    zd
}

/// The zero dynamics of a model's plant and (with actuators) full system, at the scenario's reference (else y = 0), with a warning for each
/// system that is not minimum phase.
pub fn of_model(p: &Plant, d: &Derivation) -> (Analysis, Vec<crate::error::Diagnostic>) {
    let m = &p.model;
    let vals: Vec<f64> = d
        .syms
        .iter()
        .map(|s| {
            if s.kind == crate::front::model::Kind::Param {
                s.default
            } else {
                0.0
            }
        })
        .collect();
    let nx = m.states.len();
    let sc = m.scenario.clone().unwrap_or_default();
    let mut x0 = vec![0.0; nx];
    for &(i, v) in &sc.initial {
        x0[i] = v;
    }
    let mut trim = x0.clone();
    for &(i, v) in &sc.trim {
        trim[i] = v;
    }
    let trim = (!sc.trim.is_empty()).then_some(trim);
    // Unnamed outputs keep their initial value, as in the simulation; without a scenario every output is held at 0.
    let mut at0 = vals.clone();
    for (&k, &v) in m.states.iter().zip(&x0) {
        at0[k] = v;
    }
    let mut y_ref: Vec<f64> = if m.scenario.is_some() {
        d.h.iter().map(|t| t.expr.eval(&at0, p.w())).collect()
    } else {
        vec![0.0; d.h.len()]
    };
    for &(i, v) in &sc.reference {
        y_ref[i] = v;
    }
    let names =
        |ks: &[SymId]| -> Vec<String> { ks.iter().map(|&k| m.sym_name(k).to_string()).collect() };
    let outs: Vec<String> = m.outputs.iter().map(|o| o.name.clone()).collect();
    let plant = analyse(
        &System::plant(p, d),
        &names(&m.states),
        &outs,
        &vals,
        &y_ref,
        &Starts {
            initial: &x0,
            trim: trim.as_deref(),
        },
    );
    let full = System::full(p, d).map(|sys| {
        let all: Vec<SymId> = m.states.iter().chain(&m.act_states).copied().collect();
        let widen = |v: &[f64]| {
            let mut w = v.to_vec();
            w.resize(all.len(), 0.0);
            w
        };
        let (x0f, trimf) = (widen(&x0), trim.as_deref().map(widen));
        let starts = Starts {
            initial: &x0f,
            trim: trimf.as_deref(),
        };
        analyse(&sys, &names(&all), &outs, &vals, &y_ref, &starts)
    });
    let at = m.outputs.first().map_or(0, |o| o.offset);
    let mut warnings = vec![];
    for (what, zd) in std::iter::once(("plant", &plant)).chain(
        full.iter()
            .map(|z| ("full system (plant plus actuators)", z)),
    ) {
        if zd.minimum_phase == Some(false) {
            let worst = zd
                .eigenvalues
                .iter()
                .map(|e| e.0)
                .fold(f64::NEG_INFINITY, f64::max);
            let mut diag = m
                .src
                .error(
                    at,
                    crate::error::Problem::NotMinimumPhase {
                        system: what.into(),
                        eigenvalue: worst,
                    },
                )
                .as_warning();
            diag.notes.push(format!("zero dynamics: {}", zd.verdict()));
            if zd.verdicts_differ() {
                diag.notes.push("the verdicts differ between the equilibria found for this reference (the verdict is for the one marked *):".into());
                diag.notes
                    .extend(zd.equilibria_text().lines().map(|l| l.trim().to_string()));
            }
            diag.notes.push("the exact law makes the outputs track while an internal state runs away: choose other outputs, or expect the simulation to report internal_stable = false".into());
            warnings.push(diag);
        }
    }
    (Analysis { plant, full }, warnings)
}

/// The zero dynamics of the plant and of the full system.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Analysis {
    pub plant: ZeroDynamics,
    pub full: Option<ZeroDynamics>,
}
