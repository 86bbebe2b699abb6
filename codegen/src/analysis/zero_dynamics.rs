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

use crate::symbolic::derive::{Derivation, Fl, Term};
use crate::expr::{Expr, SymId};
use crate::expr::inverse_mass::InverseMass;
use crate::symbolic::mechanics::Plant;
use std::rc::Rc;
use nalgebra::{DMatrix, DVector};
use serde_json::{json, Value};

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
    pub fn equilibria_json(&self) -> Value {
        Value::Array(
            self.equilibria
                .iter()
                .map(EquilibriumVerdict::json)
                .collect(),
        )
    }

    /// One line per equilibrium found, marking the one the verdict is for; empty for dimension 0.
    pub fn equilibria_text(&self) -> String {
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
    pub fn verdicts_differ(&self) -> bool {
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
}

impl Point<'_> {
    fn set(&mut self, x: &DVector<f64>) {
        for (&k, &v) in self.sys.vars.iter().zip(x.iter()) {
            self.vals[k] = v;
        }
    }

    fn value(&self, e: &Expr) -> f64 {
        e.eval(&self.vals, self.sys.inverse_mass.as_deref())
    }

    /// d e / d x_j, exact by forward mode.
    fn partial(&self, e: &Expr, j: usize) -> f64 {
        let mut dv = vec![0.0; self.vals.len()];
        dv[self.sys.vars[j]] = 1.0;
        e.eval_tangent(&self.vals, &dv, self.sys.inverse_mass.as_deref()).1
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
pub struct Starts<'a> {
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
pub fn analyse(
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

/// What the equilibrium search found: the distinct equilibria (state, input), in the order found, and what it tried.
struct Search {
    found: Vec<(DVector<f64>, DVector<f64>)>,
    starts: usize,
    best_residual: f64,
}

/// Levenberg-Marquardt from the trim, the initial state and the probe starts, each with the input that best balances the drift there;
/// the roots deduplicated (equal where they differ by less than 1e-6 of the state's size, or only along directions the equations
/// leave free, such as a cart's position).
fn search(pt: &mut Point, y_ref: &[f64], starts: &Starts) -> Search {
    let n = pt.sys.vars.len();
    let mut list: Vec<Vec<f64>> = vec![];
    if let Some(t) = starts.trim {
        list.push(t.to_vec());
    }
    list.push(starts.initial.to_vec());
    let mut base = starts.trim.unwrap_or(starts.initial).to_vec();
    // Outputs that are states are put at their reference: the search then starts on the output's side of a singular set.
    for (e, &y) in pt.sys.outputs.iter().zip(y_ref) {
        if let Expr::Sym(k) = e {
            if let Some(i) = pt.sys.vars.iter().position(|v| v == k) {
                base[i] = y;
            }
        }
    }
    list.push(base.clone());
    let mut rng = feedlin_model::Rng(0x0E9A_11B1);
    for _ in 0..PROBE_STARTS {
        list.push(
            (0..n)
                .map(|i| base[i] + rng.signed(0.3, 1.5) * base[i].abs().max(1.0))
                .collect(),
        );
    }
    let mut out = Search {
        found: vec![],
        starts: list.len(),
        best_residual: f64::INFINITY,
    };
    let declared = list.len() - PROBE_STARTS;
    for (k, x0) in list.iter().enumerate() {
        // A probe gets fewer iterations: near a root Levenberg-Marquardt converges in a few, and a probe far from every root
        // must not cost a large plant (tens of states) what the declared starts do.
        let budget = if k < declared {
            LM_ITERATIONS
        } else {
            PROBE_ITERATIONS
        };
        let (root, residual) = equilibrium(pt, y_ref, x0, budget);
        out.best_residual = out.best_residual.min(residual);
        let Some((x, u, jac)) = root else { continue };
        let dup = out.found.iter().any(|(y, _)| same_root(&x, y, &jac));
        if !dup {
            out.found.push((x, u));
        }
    }
    out
}

/// Two roots are one where they differ by less than 1e-6 of their size, or only along the null space of the equations' Jacobian at
/// `x` (a family of equilibria, such as a cart at any position: the search keeps the start's value of such a coordinate).
fn same_root(x: &DVector<f64>, y: &DVector<f64>, jac: &DMatrix<f64>) -> bool {
    let n = x.len();
    let d = x - y;
    let size = 1.0 + x.amax().max(y.amax());
    if d.amax() <= 1e-6 * size {
        return true;
    }
    // The state block of the Jacobian's row space: a difference it does not see is a free direction.
    let jx = jac.columns(0, n).into_owned();
    let svd = jx.clone().svd(false, true);
    let Some(vt) = svd.v_t else { return false };
    let smax = svd.singular_values.max().max(1e-300);
    let mut seen = 0.0f64;
    for (r, &sv) in svd.singular_values.iter().enumerate() {
        if sv > 1e-9 * smax {
            seen = seen.max((vt.row(r) * &d)[0].abs());
        }
    }
    seen <= 1e-6 * size
}

/// The equilibrium the verdict is for, and why: the trim (the found one nearest it) when the spec gives one, else the nearest to the
/// initial state in scaled distance (each state's difference over 1 + |its initial value|), else the only one.
fn choose(found: &[(DVector<f64>, DVector<f64>)], starts: &Starts) -> Option<(usize, String)> {
    let nearest = |to: &[f64]| {
        let dist = |x: &DVector<f64>| {
            x.iter()
                .zip(to)
                .map(|(a, b)| ((a - b) / (1.0 + b.abs())).powi(2))
                .sum::<f64>()
        };
        (0..found.len()).min_by(|&a, &b| dist(&found[a].0).total_cmp(&dist(&found[b].0)))
    };
    let i = nearest(starts.trim.unwrap_or(starts.initial))?;
    let because = match (found.len(), starts.trim) {
        (1, _) => "the only equilibrium found".to_string(),
        (k, Some(_)) => format!("the nearest of the {k} equilibria found to the scenario's trim"),
        (k, None) => {
            format!("the nearest of the {k} equilibria found to the scenario's initial state")
        }
    };
    Some((i, because))
}

/// The zero dynamics' linearisation and verdict at one equilibrium.
fn verdict_at(
    pt: &mut Point,
    names: &[String],
    x: &DVector<f64>,
    u: &DVector<f64>,
) -> EquilibriumVerdict {
    let sys = pt.sys;
    let (n, k) = (sys.vars.len(), sys.dim);
    // The search stops at about 1e-10 of the state's size: what is below that is rounding, shown as the zero it is.
    // Shown to 12 significant digits: the last bits depend on the order of terms symbolica printed, which depends on what the process
    // derived before (a build script derives every model, `feedlin-codegen report` one), and the report must not.
    let floor = 1e-9 * x.amax().max(1.0);
    let shown = |v: f64| if v.abs() < floor { 0.0 } else { digits(v, 12) };
    let ufloor = 1e-9 * u.amax().max(1.0);
    let mut v = EquilibriumVerdict {
        state: names
            .iter()
            .cloned()
            .zip(x.iter().map(|&v| shown(v)))
            .collect(),
        input: u
            .iter()
            .map(|&v| if v.abs() < ufloor { 0.0 } else { digits(v, 12) })
            .collect(),
        ..Default::default()
    };
    pt.set(x);
    let (b, beta) = (pt.vector(&sys.b), pt.beta());
    let near_factor = sys.factors.iter().any(|(e, scale)| {
        let m = pt.value(e).abs() / scale;
        m.is_nan() || m <= SINGULAR_AT
    });
    let Some(beta_lu) = invertible(&beta).filter(|_| !near_factor) else {
        v.note = "the equilibrium lies in the singular set (beta is singular there): the relative degree, and so the zero dynamics, are not defined at it".into();
        return v;
    };
    let alpha = -beta_lu.solve(&b).unwrap_or_else(|| DVector::zeros(b.len()));
    let jt = pt.jacobian(&sys.t);
    let Some((chosen, jphi)) = complement(&jt, n) else {
        v.note = "dT/dx does not have full rank at the equilibrium: the normal-form coordinates are not a local diffeomorphism there".into();
        return v;
    };
    v.coordinates = chosen.iter().map(|&j| names[j].clone()).collect();
    let Some(jphi_inv) = jphi.try_inverse() else {
        v.note =
            "the completed normal-form coordinates are not invertible at the equilibrium".into();
        return v;
    };
    let tangent = jphi_inv.columns(n - k, k).into_owned();
    let jcl = closed_loop_jacobian(pt, &alpha, &beta_lu);
    let p = DMatrix::from_fn(k, n, |i, j| if chosen[i] == j { 1.0 } else { 0.0 });
    let a = &p * jcl * tangent;
    let Some(eig) = eigenvalues(&a) else {
        v.note = "the eigenvalue computation did not converge".into();
        return v;
    };
    let tol = 1e-6 * a.norm().max(1.0);
    v.minimum_phase = if eig.iter().any(|e| e.0 > tol) {
        Some(false)
    } else if eig.iter().all(|e| e.0 < -tol) {
        Some(true)
    } else {
        None
    };
    v.note = match v.minimum_phase {
        Some(true) => "every eigenvalue has negative real part: locally exponentially stable".into(),
        Some(false) => "an eigenvalue has positive real part: an internal state runs away while the outputs track".into(),
        None => format!("eigenvalues on the imaginary axis (|re| <= {tol:.1e}): the linearisation does not decide; simulate and watch the internal states"),
    };
    v.eigenvalues = eig
        .iter()
        .map(|&(re, im)| (digits(re, 12), digits(im, 12)))
        .collect();
    v
}

/// `v` rounded to `n` significant decimal digits (0 and non-finite values unchanged).
fn digits(v: f64, n: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let e = n - 1 - v.abs().log10().floor() as i32;
    if e >= 0 {
        let s = 10f64.powi(e);
        (v * s).round() / s
    } else {
        let s = 10f64.powi(-e);
        (v / s).round() * s
    }
}

/// True when two named states are the same point (the chosen equilibrium among the list).
fn same_state(a: &[(String, f64)], b: &[(String, f64)]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.0 == y.0 && x.1.to_bits() == y.1.to_bits())
}

/// A factor of det beta below this fraction of its typical size counts as zero at the equilibrium (found to rounding level where it is isolated,
/// to about 1e-9 where the search stalls).
const SINGULAR_AT: f64 = 1e-8;

/// LU of a square matrix, unless it is numerically singular (reciprocal condition below 1e-12).
fn invertible(a: &DMatrix<f64>) -> Option<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if !a.iter().all(|v| v.is_finite()) {
        return None;
    }
    let s = a.clone().svd(false, false).singular_values;
    let (smax, smin) = (s.max(), s.min());
    (smax > 0.0 && smin > 1e-12 * smax).then(|| a.clone().lu())
}

/// A root of the equilibrium equations: state, input, and the equations' Jacobian there (for telling families apart).
type Root = (DVector<f64>, DVector<f64>, DMatrix<f64>);

/// Levenberg-Marquardt on R(x, u) = [F(x) + G(x) u; h(x) - y_ref], from `start` and the input that best balances the drift there
/// (least squares on F + G u = 0; 0 where G is not finite); the root when |R| falls to rounding level, and the smallest max |R| reached.
fn equilibrium(pt: &mut Point, y_ref: &[f64], start: &[f64], budget: usize) -> (Option<Root>, f64) {
    let (n, m) = (pt.sys.vars.len(), pt.sys.cols.len());
    let mut z = DVector::zeros(n + m);
    for (i, &s) in start.iter().enumerate().take(n) {
        z[i] = s;
    }
    pt.set(&z.rows(0, n).into_owned());
    let (g, f0) = (pt.g(), pt.vector(&pt.sys.drift));
    if g.iter().chain(f0.iter()).all(|v| v.is_finite()) {
        if let Ok(u0) = g.clone().svd(true, true).solve(&(-f0), 1e-12) {
            if u0.iter().all(|v| v.is_finite()) {
                z.rows_mut(n, m).copy_from(&u0);
            }
        }
    }
    let mut best = f64::INFINITY;
    let root = lm(pt, y_ref, &mut z, &mut best, budget);
    (root, best)
}

fn lm(
    pt: &mut Point,
    y_ref: &[f64],
    z: &mut DVector<f64>,
    best: &mut f64,
    budget: usize,
) -> Option<Root> {
    let (n, m) = (pt.sys.vars.len(), pt.sys.cols.len());
    let done = |z: &DVector<f64>, j: DMatrix<f64>| {
        Some((z.rows(0, n).into_owned(), z.rows(n, m).into_owned(), j))
    };
    let residual = |pt: &mut Point, z: &DVector<f64>| -> (DVector<f64>, DMatrix<f64>) {
        let u = z.rows(n, m).into_owned();
        pt.set(&z.rows(0, n).into_owned());
        let (sys, g) = (pt.sys, pt.g());
        let mut r = DVector::zeros(n + m);
        r.rows_mut(0, n)
            .copy_from(&(pt.vector(&sys.drift) + &g * &u));
        r.rows_mut(n, m)
            .copy_from(&(pt.vector(&sys.outputs) - DVector::from_column_slice(y_ref)));
        let mut jx = pt.jacobian(&sys.drift);
        for (c, col) in sys.cols.iter().enumerate() {
            jx += pt.jacobian(col) * u[c];
        }
        let mut j = DMatrix::zeros(n + m, n + m);
        j.view_mut((0, 0), (n, n)).copy_from(&jx);
        j.view_mut((0, n), (n, m)).copy_from(&g);
        j.view_mut((n, 0), (m, n))
            .copy_from(&pt.jacobian(&sys.outputs));
        (r, j)
    };
    let (mut r, mut j) = residual(pt, z);
    let mut mu = 1e-3;
    for _ in 0..budget {
        let cost = r.norm_squared();
        // Newton's last steps are quadratic: iterate to rounding level, and accept a stall there.
        let tol = 1e-14 * (1.0 + z.amax());
        if !cost.is_finite() {
            return None;
        }
        *best = best.min(r.amax());
        if r.amax() <= tol {
            return done(z, j);
        }
        let jtj = j.transpose() * &j;
        let scale = jtj.diagonal().map(|d| d.max(1e-12));
        let step = (jtj + DMatrix::from_diagonal(&scale) * mu)
            .lu()
            .solve(&(-(j.transpose() * &r)))?;
        let trial = &*z + &step;
        let (rt, jt) = residual(pt, &trial);
        if rt.norm_squared().is_finite() && rt.norm_squared() < cost {
            (*z, r, j) = (trial, rt, jt);
            mu = (mu / 3.0).max(1e-12);
        } else {
            mu *= 4.0;
            if mu > 1e12 || step.amax() <= 1e-15 * (1.0 + z.amax()) {
                let stalled_at_rounding = r.amax() <= 1e-9 * (1.0 + z.amax());
                return if stalled_at_rounding {
                    done(z, j)
                } else {
                    None
                };
            }
        }
    }
    None
}

/// The states completing dT/dx to a nonsingular matrix at the point, chosen in spec order, with the completed Jacobian [dT/dx; P].
fn complement(jt: &DMatrix<f64>, n: usize) -> Option<(Vec<usize>, DMatrix<f64>)> {
    let rank = |a: &DMatrix<f64>| {
        let s = a.clone().svd(false, false).singular_values;
        let smax = s.max();
        s.iter().filter(|&&v| v > 1e-9 * smax.max(1e-300)).count()
    };
    if rank(jt) < jt.nrows() {
        return None;
    }
    let mut rows = jt.clone();
    let mut chosen = vec![];
    for j in 0..n {
        if rows.nrows() == n {
            break;
        }
        let mut trial = rows.clone().insert_row(rows.nrows(), 0.0);
        let last = trial.nrows() - 1;
        trial[(last, j)] = 1.0;
        if rank(&trial) == trial.nrows() {
            rows = trial;
            chosen.push(j);
        }
    }
    (rows.nrows() == n).then_some((chosen, rows))
}

/// Jacobian of the closed loop F + G alpha(x) at the point, alpha = -beta^-1 b: d alpha = -beta^-1 (db + dbeta alpha).
fn closed_loop_jacobian(
    pt: &Point,
    alpha: &DVector<f64>,
    beta_lu: &nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>,
) -> DMatrix<f64> {
    let sys = pt.sys;
    let (n, m) = (sys.vars.len(), sys.cols.len());
    let g = pt.g();
    let mut jcl = DMatrix::zeros(n, n);
    for j in 0..n {
        let db = DVector::from_iterator(m, sys.b.iter().map(|e| pt.partial(e, j)));
        let dbeta = DMatrix::from_fn(m, m, |r, c| pt.partial(&sys.beta[r][c], j));
        let dalpha = -beta_lu
            .solve(&(db + dbeta * alpha))
            .unwrap_or_else(|| DVector::zeros(m));
        let df = DVector::from_iterator(n, sys.drift.iter().map(|e| pt.partial(e, j)));
        let dg = DMatrix::from_fn(n, m, |r, c| pt.partial(&sys.cols[c][r], j));
        let col = df + dg * alpha + &g * dalpha;
        jcl.set_column(j, &col);
    }
    jcl
}

/// Eigenvalues (re, im) sorted by real part, then imaginary part.
fn eigenvalues(a: &DMatrix<f64>) -> Option<Vec<(f64, f64)>> {
    let schur = nalgebra::linalg::Schur::try_new(a.clone(), 1e-15, 10_000)?;
    let mut e: Vec<(f64, f64)> = schur
        .complex_eigenvalues()
        .iter()
        .map(|c| (c.re, c.im))
        .collect();
    e.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    Some(e)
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
