//! Third pipeline stage: symbolic derivation. Splits the dynamics into f and G, computes Lie derivatives, relative degrees, b, beta (with the states they provably do not depend on pruned), normal-form coordinates and det beta with its factors, for the plant, the actuators and the plant plus actuators (C1, C2, N, directional derivatives, reference Jacobian).

use crate::error::{Diagnostic, Failure, Problem};
use crate::expr::inverse_mass::InverseMass;
use crate::expr::{Expr, Func, SymId};
use crate::front::model::{Kind, Model, Symbol};
use crate::symbolic::cas::{Cas, Sym};
use crate::symbolic::mechanics::Plant;
use std::rc::Rc;
mod actuated;
mod implicit_rates;
use actuated::*;
mod ctx;

/// An expression held both as a symbolic expression of [`crate::symbolic::cas`] (for further differentiation) and as a tree (for probing and emission).
#[derive(Clone, Debug)]
pub struct Term {
    pub atom: Sym,
    pub expr: Expr,
}

/// One factor of a determinant.
#[derive(Clone, Debug)]
pub struct Factor {
    pub expr: Expr,
    /// Power in the determinant; negative for factors of the denominator.
    pub exponent: i64,
    /// True when the factor depends on states (not only on parameters).
    pub depends_on_state: bool,
    /// Root mean square of the factor over the generator's probe points (states in +-[0.3, 1.5] in spec units, parameters within 40 % of their
    /// defaults): its typical size, which makes the laws' factor margin |factor| / scale scale-free. 1 where the probes give nothing finite.
    pub scale: f64,
    /// Known positive, so never zero: a factor of det M of a mechanics model (M is positive definite).
    pub positive: bool,
}

/// A factored determinant.
#[derive(Clone, Debug)]
pub struct Det {
    pub expr: Expr,
    pub coefficient: f64,
    pub factors: Vec<Factor>,
}

impl Det {
    /// The state-dependent factors with positive exponent that can vanish: the matrix is singular exactly where one of them is zero.
    pub(crate) fn singular_factors(&self) -> impl Iterator<Item = &Factor> {
        self.factors.iter().filter(|f| {
            f.exponent > 0 && f.depends_on_state && !f.positive && !never_zero(&f.expr, None)
        })
    }

    /// The state-dependent factors with negative exponent that can vanish: where one is zero, det beta (and beta) is undefined, not singular.
    pub(crate) fn undefined_factors(&self) -> impl Iterator<Item = &Factor> {
        self.factors.iter().filter(|f| {
            f.exponent < 0 && f.depends_on_state && !f.positive && !never_zero(&f.expr, None)
        })
    }
}

/// Input-output feedback linearisation of one input-affine system x' = F(x) + sum_j G_j(x) u_j, y = h(x).
#[derive(Clone, Debug)]
pub struct Fl {
    /// State symbols the vector fields act on.
    pub vars: Vec<SymId>,
    /// Relative degree of each output.
    pub r: Vec<usize>,
    /// `lie[i][k]` = L_F^k h_i for k = 0..r_i-1: the normal-form coordinates T(x).
    pub lie: Vec<Vec<Term>>,
    /// b_i = L_F^{r_i} h_i.
    pub b: Vec<Term>,
    /// beta_ij = L_{G_j} L_F^{r_i-1} h_i.
    pub beta: Vec<Vec<Term>>,
    pub det: Det,
}

impl Fl {
    /// Dimension of the internal (zero) dynamics, n - sum r_i.
    pub fn zero_dynamics_dim(&self) -> usize {
        self.vars.len().saturating_sub(self.r.iter().sum())
    }
}

/// For a square mechanics model (as many outputs and inputs as coordinates) whose outputs depend on coordinates and parameters only:
/// relative degree 1 per output as the "pieces" marker of [`linearise`], which then skips the determinant when every degree is 2.
fn mechanics_det_pieces(m: &Model) -> Option<Vec<usize>> {
    let mech = m.mechanics.as_ref()?;
    let n = mech.coordinates.len();
    let only_q = m.outputs.iter().all(|o| {
        let mut used = vec![];
        o.expr.symbols(&mut used);
        used.iter()
            .all(|k| m.syms[*k].kind == Kind::Param || mech.coordinates.contains(k))
    });
    (only_q && m.outputs.len() == n && m.inputs.len() == n).then(|| vec![1; n])
}

/// det beta = det(dh/dq) det(dQ/du) / det M.
fn mechanics_det(c: &Ctx, p: &Plant, h: &[Term]) -> Result<Det, Problem> {
    let m = &p.model;
    let (Some(mech), Some(eq)) = (m.mechanics.as_ref(), p.equations.as_ref()) else {
        return Err(Problem::Unreadable {
            detail: "mechanics determinant without equations".to_string(),
        });
    };
    let j = jacobian(c, h, &mech.coordinates)?;
    let q: Vec<Term> = eq
        .forces
        .iter()
        .map(|e| c.term_of(e))
        .collect::<Result<_, _>>()?;
    let b = jacobian(c, &q, &m.inputs)?;
    let mass: Vec<Vec<Term>> = eq
        .mass
        .iter()
        .map(|r| r.iter().map(|e| c.term_of(e)).collect())
        .collect::<Result<_, _>>()?;
    let (dj, db) = (c.det(&j)?, c.det(&b)?);
    // An implicit M^-1 has det M as a symbol of its own (positive); factoring the symbolic determinant is what it avoids.
    let dm = match p.w() {
        Some(inv) => Det {
            expr: Expr::Sym(inv.det),
            coefficient: 1.0,
            factors: vec![Factor {
                expr: Expr::Sym(inv.det),
                exponent: 1,
                depends_on_state: true,
                scale: c.typical_size(&Expr::Sym(inv.det)),
                positive: true,
            }],
        },
        None => c.det(&mass)?,
    };
    let quotient = c.cas.atom(&Expr::Div(
        Box::new(Expr::Mul(vec![dj.expr.clone(), db.expr.clone()])),
        Box::new(dm.expr.clone()),
    ))?;
    let mut det = dj;
    det.expr = crate::expr::pretty::canonical(&c.cas.expr(&quotient)?, &c.syms);
    merge_det(&mut det, db);
    let inverse = Det {
        expr: Expr::int(1),
        coefficient: 1.0 / dm.coefficient,
        factors: dm
            .factors
            .into_iter()
            .map(|f| Factor {
                exponent: -f.exponent,
                // A factor of det M: M is positive definite, so det M and (up to sign, which the coefficient carries) its factors do not vanish.
                positive: f.depends_on_state,
                ..f
            })
            .collect(),
    };
    merge_det(&mut det, inverse);
    sort_factors(&mut det.factors, &c.syms);
    Ok(det)
}

/// The actuator-related derivations.
#[derive(Clone, Debug)]
pub struct ActDerivation {
    /// f_a and the columns of G_a.
    pub fa: Vec<Term>,
    pub ga: Vec<Vec<Term>>,
    /// The drive map d(x_a) (plant inputs).
    pub drive: Vec<Term>,
    /// Linearisation of the actuator subsystem with its own outputs.
    pub act: Fl,
    /// Classical linearisation of plant plus actuators, states [x; x_a], inputs u_a.
    pub full: Fl,
    /// The augmented drift F = [f + G d; f_a].
    pub big_f: Vec<Term>,
    /// N = d drive / d x_a (m x n_a).
    pub n: Vec<Vec<Term>>,
    /// C1 and C2 where every full degree is the plant degree plus one.
    pub c1c2: Option<(Vec<Vec<Term>>, Vec<Term>)>,
    /// Reference map (inverse of the drive) and its Jacobian d ref / d u.
    pub reference: Option<(Vec<Term>, Vec<Vec<Term>>)>,
}

/// All derived quantities of a model.
#[derive(Clone, Debug)]
pub struct Derivation {
    pub f: Vec<Term>,
    /// `g[j]` is column j of G(x).
    pub g: Vec<Vec<Term>>,
    pub h: Vec<Term>,
    pub plant: Fl,
    /// beta = L(x) K with K constant, where the plant's inputs enter through a constant G ([`InputSplit`]); None otherwise.
    pub plant_split: Option<InputSplit>,
    /// db/dx . xdot and dbeta/dx . xdot with `xdot` the auxiliary symbols (directional derivatives along x').
    pub b_dot: Vec<Term>,
    pub beta_dot: Vec<Vec<Term>>,
    /// Symbols standing for x' components in `b_dot` and `beta_dot` ([`crate::front::model::Kind::StateRate`], in `[states]` order).
    pub xdot_syms: Vec<SymId>,
    /// The symbol table the derived expressions refer to: the model's, followed by the state rates.
    pub syms: Vec<Symbol>,
    pub act: Option<ActDerivation>,
    /// Non-fatal findings (reference map mismatch...).
    pub warnings: Vec<Diagnostic>,
    /// The estimator's measurement and dynamics Jacobians ([`crate::symbolic::measurements`]); None without `[measurements]`.
    pub estimation: Option<crate::symbolic::measurements::Derived>,
}

/// The plant's beta split as beta(x) = L(x) K where the inputs enter through a constant G (a rigid body driven by body-frame forces and
/// torques: the tri-rotor): with S the `rows` of G that are not identically zero, one per input, K = G[S, :] holds only parameters and
/// L_ik = d phi_i / d x_{S_k} with phi_i = L_F^{r_i - 1} h_i, since beta_ij = sum_s (d phi_i / d x_s) G_sj. The two-stage kernels then factor
/// K once per parameter set and solve with L, which has the structural zeros beta lacks (the tri-rotor's L is two 3 x 3 blocks).
#[derive(Clone, Debug)]
pub struct InputSplit {
    /// The state indices S, in increasing order.
    pub rows: Vec<usize>,
    /// L, nu x nu.
    pub l: Vec<Vec<Term>>,
}

/// The plant's [`InputSplit`], where it exists and L K reproduces beta at every probe point; None otherwise (an optimisation only).
fn input_split(c: &Ctx, m: &Model, plant: &Fl, g: &[Vec<Term>]) -> Option<InputSplit> {
    let nu = g.len();
    if c.w().is_some() || g.iter().flatten().any(|t| c.depends_on_state(&t.expr)) {
        return None;
    }
    let rows: Vec<usize> = (0..m.states.len())
        .filter(|&k| g.iter().any(|col| !col[k].atom.is_zero()))
        .collect();
    if rows.len() != nu || plant.beta.len() != nu {
        return None;
    }
    let l = plant
        .lie
        .iter()
        .map(|levels| {
            let phi = levels.last()?;
            rows.iter()
                .map(|&k| {
                    let t = c.diff(phi, m.states[k]).ok()?;
                    Some(if c.is_zero(&t).ok()? {
                        c.zero_term()
                    } else {
                        c.without_unused_states(&t, &m.states)
                    })
                })
                .collect::<Option<Vec<Term>>>()
        })
        .collect::<Option<Vec<Vec<Term>>>>()?;
    let agrees = c.points.iter().all(|p| {
        (0..nu).all(|i| {
            (0..nu).all(|j| {
                let (want, scale) = plant.beta[i][j].expr.eval_scaled(p, c.w());
                let got: f64 = (0..nu)
                    .map(|k| l[i][k].expr.eval(p, c.w()) * g[j][rows[k]].expr.eval(p, c.w()))
                    .sum();
                !(want.is_finite() && scale.is_finite())
                    || (got - want).abs() <= 1e-9 * scale.max(want.abs()).max(f64::MIN_POSITIVE)
            })
        })
    });
    agrees.then_some(InputSplit { rows, l })
}

/// Largest expression (tree nodes) whose unused states [`Ctx::without_unused_states`] looks for: the tri-rotor's b entries have a few hundred.
const PRUNE_MAX_NODES: usize = 20_000;
/// Largest estimated expansion of a derivative the pruning decides by expansion.
const PRUNE_MAX_EXPANDED_TERMS: f64 = 200_000.0;

/// Context of one derivation: the model's symbols plus auxiliary ones, the CAS token, and probe points.
pub(crate) struct Ctx<'a> {
    pub cas: &'a Cas,
    pub syms: Vec<Symbol>,
    points: Vec<Vec<f64>>,
    /// For an implicit M^-1 ([`crate::expr::inverse_mass`]): per coordinate, the derivative of each of W's symbols (and det M's) along it.
    implicit_rates: implicit_rates::Rates,
    /// det M of a mechanics model with the explicit inverse (positive: M is positive definite), for [`Ctx::divides_mass_det`].
    mass_det: Option<Expr>,
    /// The implicit inverse mass matrix the model's expressions are written over, if any.
    inverse_mass: Option<Rc<InverseMass>>,
}

/// A probed constant rounded to the nearest fraction with a denominator up to 1000 when it is that within 1e-12 (a factor sin^2 + cos^2 probes as 0.9999999999999999); other values unchanged.
fn snap(v: f64) -> f64 {
    (1..=1000)
        .map(|d| (v * d as f64).round() / d as f64)
        .find(|r| (r - v).abs() <= 1e-12 * v.abs())
        .unwrap_or(v)
}

/// True for expressions that provably never vanish for real arguments: exp and cosh of anything, nonzero constants, and sums of such
/// positive terms with squares; with an implicit inverse mass `w`, also its det M symbol (M is positive definite).
pub(crate) fn never_zero(e: &Expr, w: Option<&InverseMass>) -> bool {
    fn nonnegative(e: &Expr) -> bool {
        match e {
            Expr::Num(v, _) => *v >= 0.0,
            Expr::Pow(_, b) => {
                matches!(**b, Expr::Num(n, _) if n == n.round() && (n as i64) % 2 == 0)
            }
            Expr::Mul(ts) => ts.iter().all(nonnegative),
            Expr::Call(Func::Exp | Func::Cosh, _) => true,
            Expr::Add(ts) => ts.iter().all(nonnegative),
            _ => false,
        }
    }
    fn positive(e: &Expr, w: Option<&InverseMass>) -> bool {
        match e {
            Expr::Num(v, _) => *v > 0.0,
            Expr::Call(Func::Exp | Func::Cosh, _) => true,
            Expr::Sym(k) => w.is_some_and(|inv| inv.is_det(*k)),
            Expr::Mul(ts) => ts.iter().all(|t| positive(t, w)),
            Expr::Add(ts) => ts.iter().all(nonnegative) && ts.iter().any(|t| positive(t, w)),
            _ => false,
        }
    }
    match e {
        Expr::Num(v, _) => *v != 0.0,
        Expr::Neg(a) => never_zero(a, w),
        Expr::Pow(a, _) => never_zero(a, w),
        Expr::Mul(ts) => ts.iter().all(|t| never_zero(t, w)),
        other => positive(other, w),
    }
}

/// Multiplies the coefficient and factor list of `d` into `det` (not its `expr`); factors whose exponents cancel are dropped.
fn merge_det(det: &mut Det, d: Det) {
    det.coefficient *= d.coefficient;
    for fct in d.factors {
        if let Some(existing) = det.factors.iter_mut().find(|x| x.expr == fct.expr) {
            existing.exponent += fct.exponent;
        } else {
            det.factors.push(fct);
        }
    }
    det.factors.retain(|f| f.exponent != 0);
}

/// Orders factors canonically: parameter factors first, then state factors, each alphabetically.
fn sort_factors(f: &mut [Factor], syms: &[Symbol]) {
    f.sort_by_key(|x| {
        let s = crate::expr::pretty::full(&x.expr, syms);
        (x.depends_on_state, s.to_lowercase(), s)
    });
}

/// Splits a product into (factor, power) pairs.
fn flatten(e: &Expr, p: i64, out: &mut Vec<(Expr, i64)>) {
    match e {
        Expr::Mul(ts) => ts.iter().for_each(|t| flatten(t, p, out)),
        Expr::Div(a, b) => {
            flatten(a, p, out);
            flatten(b, -p, out)
        }
        Expr::Neg(a) => {
            out.push((Expr::int(-1), p));
            flatten(a, p, out)
        }
        Expr::Pow(a, b) => match **b {
            Expr::Num(v, _) if v == v.round() => flatten(a, p * v as i64, out),
            Expr::Neg(ref inner) if matches!(**inner, Expr::Num(v, _) if v == v.round()) => {
                let Expr::Num(v, _) = **inner else {
                    unreachable!()
                };
                flatten(a, -p * v as i64, out)
            }
            _ => out.push((e.clone(), p)),
        },
        _ => out.push((e.clone(), p)),
    }
}

fn fail(offset: usize, problem: Problem) -> Failure {
    Failure {
        offset,
        problem,
        notes: vec![],
    }
}

/// The plant's dynamics split into f and the columns of G ([`split_affine`]), computed once by [`split`] and handed to [`probe`] and
/// [`derive()`]: the extension stage's probe and the derivation split the same rows, the largest read-backs of a mechanics model (each
/// velocity row of M^-1 (Q - h) carries all of h).
pub struct Affine {
    f: Vec<Term>,
    g: Vec<Vec<Term>>,
}

/// The split of `p`'s dynamics.
pub fn split(cas: &Cas, p: &Plant) -> Result<Affine, Failure> {
    let c = Ctx::new(cas, p);
    let (f, g) = split_affine(&c, &p.model.dynamics, &p.model.inputs, "dynamics")?;
    Ok(Affine { f, g })
}

/// Splits affine dynamics d(x, u) into f(x) = d(x, 0) and columns G_j = dd/du_j, checking that no G_j depends on an input.
fn split_affine(
    c: &Ctx,
    dynamics: &[crate::front::model::Named],
    inputs: &[SymId],
    what: &str,
) -> Result<(Vec<Term>, Vec<Vec<Term>>), Failure> {
    let zero = c.cas.int(0);
    let mut f = vec![];
    let mut g = vec![vec![]; inputs.len()];
    for d in dynamics {
        let t = c.term_of(&d.expr).map_err(|e| fail(d.offset, e))?;
        for (j, &u) in inputs.iter().enumerate() {
            let gj = c.diff(&t, u).map_err(|e| fail(d.offset, e))?;
            for &u2 in inputs {
                let second = c.diff(&gj, u2).map_err(|e| fail(d.offset, e))?;
                if !c.is_zero(&second).map_err(|e| fail(d.offset, e))? {
                    let mut fl = fail(
                        d.offset,
                        Problem::NotAffine {
                            what: what.to_string(),
                            name: d.name.clone(),
                            input: c.syms[u].name.clone(),
                        },
                    );
                    fl.notes.push(format!("d/d{} of this entry still depends on `{}`; feedback linearisation needs x' = f(x) + G(x) u", c.syms[u].name, c.syms[u2].name));
                    return Err(fl);
                }
            }
            g[j].push(gj);
        }
        let map: Vec<(SymId, &Sym)> = inputs.iter().map(|&u| (u, &zero)).collect();
        f.push(c.subst(&t, &map).map_err(|e| fail(d.offset, e))?);
    }
    Ok((f, g))
}

/// Relative degrees, normal-form coordinates, b and beta of y = h over drift `field` and input columns `gcols` (no rank test).
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn degrees(
    c: &Ctx,
    vars: &[SymId],
    field: &[Term],
    gcols: &[Vec<Term>],
    h: &[Term],
    names: &[String],
    offsets: &[usize],
    what: &str,
) -> Result<(Vec<usize>, Vec<Vec<Term>>, Vec<Term>, Vec<Vec<Term>>), Failure> {
    let n = vars.len();
    let mut r = vec![];
    let mut lie = vec![];
    let mut b = vec![];
    let mut beta = vec![];
    for (i, hi) in h.iter().enumerate() {
        let mut levels = vec![hi.clone()];
        let mut found = None;
        for k in 1..=n {
            let phi = levels.last().cloned().unwrap_or_else(|| c.zero_term());
            let mut row = vec![];
            let mut any = false;
            for col in gcols {
                let t = c.lie(&phi, vars, col).map_err(|e| fail(offsets[i], e))?;
                let z = c.is_zero(&t).map_err(|e| fail(offsets[i], e))?;
                any |= !z;
                row.push(if z { c.zero_term() } else { t });
            }
            let next = c.lie(&phi, vars, field).map_err(|e| fail(offsets[i], e))?;
            if any {
                found = Some(k);
                b.push(next);
                beta.push(row);
                break;
            }
            levels.push(next);
        }
        match found {
            Some(k) => {
                r.push(k);
                lie.push(levels);
            }
            None => {
                let mut fl = fail(
                    offsets[i],
                    Problem::NoRelativeDegree {
                        what: what.to_string(),
                        name: names[i].clone(),
                    },
                );
                fl.notes.push(format!("L_g L_f^k h is identically zero for every k < {n} (the number of states): no input ever reaches this output"));
                return Err(fl);
            }
        }
    }
    Ok((r, lie, b, beta))
}

/// Linearises y = h over a system with drift `field` and input columns `gcols`, for any relative degree.
#[allow(
    clippy::too_many_arguments,
    reason = "the pieces of one system, passed once"
)]
fn linearise(
    c: &Ctx,
    vars: &[SymId],
    field: &[Term],
    gcols: &[Vec<Term>],
    h: &[Term],
    names: &[String],
    offsets: &[usize],
    what: &str,
    det_offset: usize,
    det_from_pieces: Option<&[usize]>,
) -> Result<Fl, Failure> {
    let n = vars.len();
    let (r, lie, b, beta) = degrees(c, vars, field, gcols, h, names, offsets, what)?;
    let total: usize = r.iter().sum();
    if total > n {
        return Err(fail(
            det_offset,
            Problem::DegreesExceedStates {
                what: what.to_string(),
                degrees: r.clone(),
                total,
                states: n,
            },
        ));
    }
    // The determinant of an all-zero-probe matrix is decided numerically first: a singular-everywhere beta fails before factoring.
    let mut singular_everywhere = true;
    for p in &c.points {
        let mut m = nalgebra::DMatrix::from_fn(beta.len(), beta.len(), |i, j| {
            beta[i][j].expr.eval(p, c.w())
        });
        // Rows are equilibrated first, so physical scale differences between outputs (kf / M ~ 1e-5 beside 1) do not look like rank loss.
        for mut row in m.row_iter_mut() {
            let amax = row.amax();
            if amax > 0.0 {
                row /= amax;
            }
        }
        if m.iter().all(|v| v.is_finite()) {
            let svd = m.clone().svd(false, false);
            let smax = svd.singular_values.max();
            let smin = svd.singular_values.min();
            if smax > 0.0 && smin > 1e-10 * smax {
                singular_everywhere = false;
                break;
            }
        }
    }
    if singular_everywhere {
        let mut fl = fail(
            det_offset,
            Problem::SingularEverywhere {
                of: format!("{what}s"),
            },
        );
        fl.notes.push(format!("relative degrees {r:?}; beta has rank < {} at every probed state, so u = beta^-1 (v - b) does not exist", beta.len()));
        return Err(fl);
    }
    // With degrees one above the plant's (`det_from_pieces`) the caller sets det beta_f = det beta det N det G_a from factored pieces; expanding the
    // full product here first made the generator run out of memory on large models (a diagonal beta_f of n sums expands to 2^n terms).
    let det = match det_from_pieces {
        Some(rp) if rp.len() == r.len() && r.iter().zip(rp).all(|(rf, rp)| *rf == rp + 1) => Det {
            expr: Expr::int(0),
            coefficient: 0.0,
            factors: vec![],
        },
        _ => c.det(&beta).map_err(|e| fail(det_offset, e))?,
    };
    Ok(Fl {
        vars: vars.to_vec(),
        r,
        lie,
        b,
        beta,
        det,
    })
}

/// Runs every derivation of a model.
pub fn derive(cas: &Cas, p: &Plant, split: Affine) -> Result<Derivation, Failure> {
    let m = &p.model;
    let c = Ctx::new(cas, p);
    let Affine { f, g } = split;
    let h = terms_of(&c, &m.outputs)?;
    let offs: Vec<usize> = m.outputs.iter().map(|o| o.offset).collect();
    let out_off = offs.first().copied().unwrap_or(0);
    let names: Vec<String> = m.outputs.iter().map(|o| o.name.clone()).collect();
    // A mechanical plant whose outputs are functions of the coordinates has beta = (dh/dq) M^-1 (dQ/du) at relative degree 2: its determinant
    // comes from the three small ones, where factoring det(M^-1 ...) expanded would exceed the budget from three coordinates on.
    let pieces = mechanics_det_pieces(m);
    let mut plant = linearise(
        &c,
        &m.states,
        &f,
        &g,
        &h,
        &names,
        &offs,
        "output",
        out_off,
        pieces.as_deref(),
    )?;
    if pieces.is_some() && plant.det.coefficient == 0.0 && plant.det.factors.is_empty() {
        plant.det = mechanics_det(&c, p, &h).map_err(|e| fail(out_off, e))?;
    }
    for t in plant.b.iter_mut().chain(plant.beta.iter_mut().flatten()) {
        *t = c.without_unused_states(t, &m.states);
    }
    let (syms, xdot_syms) = m.with_state_rates();
    let xdot_terms: Vec<Term> = xdot_syms
        .iter()
        .map(|&k| c.term_of(&Expr::Sym(k)))
        .collect::<Result<_, _>>()
        .map_err(|e| fail(0, e))?;
    // The emitted b_dot and beta_dot are forward mode on the DAG of b and beta (crate::lower::chain::directional); these symbolic ones serve the
    // documentation and the "before" operation counts only. With an implicit M^-1 they would be the largest expressions of the
    // derivation (every W differentiated by the chain rule), so they are left as zero there and the documentation says so.
    let symbolic_rates = p.inverse_mass.is_none();
    let lie_or_zero = |t: &Term| {
        if symbolic_rates {
            c.lie(t, &m.states, &xdot_terms)
        } else {
            Ok(c.zero_term())
        }
    };
    let b_dot = plant
        .b
        .iter()
        .map(lie_or_zero)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(out_off, e))?;
    let beta_dot = plant
        .beta
        .iter()
        .map(|row| row.iter().map(lie_or_zero).collect::<Result<Vec<_>, _>>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(out_off, e))?;
    let plant_split = input_split(&c, m, &plant, &g);
    let mut warnings = vec![];
    let act = match &m.actuators {
        None => None,
        Some(a) => Some(derive_actuated(&c, m, a, &f, &g, &plant, &mut warnings)?),
    };
    let estimation = crate::symbolic::measurements::derive(&c, m, &f, &g)?;
    let d = Derivation {
        f,
        g,
        h,
        plant,
        plant_split,
        b_dot,
        beta_dot,
        xdot_syms,
        syms,
        act,
        warnings,
        estimation,
    };
    Ok(d)
}

/// Relative degrees and decoupling matrix of a model's plant, with beta's values at the probe points.
pub struct Probe {
    pub r: Vec<usize>,
    /// beta_ij; entries decided identically zero are the literal 0.
    pub beta: Vec<Vec<Expr>>,
    /// beta at each probe point where every entry is finite.
    pub values: Vec<nalgebra::DMatrix<f64>>,
}

/// Computes the plant's relative degrees and beta; fails only where [`derive()`] fails before its rank test.
pub fn probe(cas: &Cas, p: &Plant, split: &Affine) -> Result<Probe, Failure> {
    let m = &p.model;
    let c = Ctx::new(cas, p);
    let Affine { f, g } = split;
    let h = terms_of(&c, &m.outputs)?;
    let offs: Vec<usize> = m.outputs.iter().map(|o| o.offset).collect();
    let names: Vec<String> = m.outputs.iter().map(|o| o.name.clone()).collect();
    let (r, _, _, beta) = degrees(&c, &m.states, &f, &g, &h, &names, &offs, "output")?;
    let beta: Vec<Vec<Expr>> = beta
        .into_iter()
        .map(|row| row.into_iter().map(|t| t.expr).collect())
        .collect();
    let values = c
        .points
        .iter()
        .map(|pt| {
            nalgebra::DMatrix::from_fn(beta.len(), m.inputs.len(), |i, j| {
                beta[i][j].eval(pt, c.w())
            })
        })
        .filter(|v| v.iter().all(|x| x.is_finite()))
        .collect();
    Ok(Probe { r, beta, values })
}
