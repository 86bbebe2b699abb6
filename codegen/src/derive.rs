//! Third pipeline stage: symbolic derivation. Splits the dynamics into f and G, computes Lie derivatives, relative degrees, b, beta (with the states they provably do not depend on pruned), normal-form coordinates and det beta with its factors, for the plant, the actuators and the plant plus actuators (C1, C2, N, directional derivatives, reference Jacobian).

use crate::error::{Diagnostic, Problem};
use crate::expr::{Expr, Func, SymId};
use crate::model::{Kind, Model, Symbol};
use crate::sym::Cas;
use crate::sym::Sym;

/// An expression held both as a symbolic expression of [`crate::sym`] (for further differentiation) and as a tree (for probing and emission).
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
    pub fn singular_factors(&self) -> impl Iterator<Item = &Factor> {
        self.factors
            .iter()
            .filter(|f| f.exponent > 0 && f.depends_on_state && !f.positive && !never_zero(&f.expr))
    }

    /// The state-dependent factors with negative exponent that can vanish: where one is zero, det beta (and beta) is undefined, not singular.
    pub fn undefined_factors(&self) -> impl Iterator<Item = &Factor> {
        self.factors
            .iter()
            .filter(|f| f.exponent < 0 && f.depends_on_state && !f.positive && !never_zero(&f.expr))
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

/// dW/dq_k = -W (dM/dq_k) W and d det M / dq_k = det M tr(W dM/dq_k) for every coordinate q_k, as atoms over W's symbols.
fn implicit_rates(
    cas: &Cas,
    inv: &crate::implicit::InverseMass,
) -> Vec<(SymId, Vec<(SymId, Sym)>)> {
    let atoms: Vec<Vec<Option<Sym>>> = inv
        .mass
        .iter()
        .map(|r| r.iter().map(|e| cas.atom(e).ok()).collect())
        .collect();
    inv.coordinates
        .iter()
        .map(|&k| {
            let dm: Vec<Vec<Expr>> = atoms
                .iter()
                .map(|r| {
                    r.iter()
                        .map(|a| {
                            a.as_ref()
                                .and_then(|a| cas.expr(&cas.derivative(a, k)).ok())
                                .unwrap_or(Expr::int(0))
                        })
                        .collect()
                })
                .collect();
            let mut rates: Vec<(SymId, Sym)> = inv
                .symbols
                .iter()
                .zip(inv.rates(&dm))
                .filter_map(|(&w, e)| Some((w, cas.atom(&e).ok()?)))
                .collect();
            if let Ok(a) = cas.atom(&inv.det_rate(&dm)) {
                rates.push((inv.det, a));
            }
            (k, rates)
        })
        .collect()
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
fn mechanics_det(c: &Ctx, m: &Model, h: &[Term]) -> Result<Det, Problem> {
    let (Some(mech), Some(eq)) = (
        m.mechanics.as_ref(),
        m.mechanics.as_ref().and_then(|x| x.equations.as_ref()),
    ) else {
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
    let dm = match &m.implicit {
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
    det.expr = crate::pretty::canonical(&c.cas.expr(&quotient)?, &c.syms);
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
    /// Symbols standing for x' components in `b_dot` and `beta_dot` ([`crate::model::Kind::StateRate`], in `[states]` order).
    pub xdot_syms: Vec<SymId>,
    /// The symbol table the derived expressions refer to: the model's, followed by the state rates.
    pub syms: Vec<Symbol>,
    pub act: Option<ActDerivation>,
    /// Non-fatal findings (reference map mismatch, not minimum phase...).
    pub warnings: Vec<Diagnostic>,
    /// The zero dynamics at the output reference ([`crate::zero_dynamics`]).
    pub zero_dynamics: crate::zero_dynamics::Analysis,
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
    if m.implicit.is_some() || g.iter().flatten().any(|t| c.depends_on_state(&t.expr)) {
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
                let (want, scale) = plant.beta[i][j].expr.eval_scaled(p);
                let got: f64 = (0..nu)
                    .map(|k| l[i][k].expr.eval(p) * g[j][rows[k]].expr.eval(p))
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

/// Context of one derivation: the model's symbols plus auxiliary ones, the CAS token, and probe points.
pub struct Ctx<'a> {
    pub cas: &'a Cas,
    pub syms: Vec<Symbol>,
    points: Vec<Vec<f64>>,
    /// For an implicit M^-1 ([`crate::implicit`]): per coordinate, the derivative of each of W's symbols (and det M's) along it.
    implicit_rates: Vec<(SymId, Vec<(SymId, Sym)>)>,
    /// det M of a mechanics model with the explicit inverse (positive: M is positive definite), for [`Ctx::divides_mass_det`].
    mass_det: Option<Expr>,
}

impl<'a> Ctx<'a> {
    fn new(cas: &'a Cas, m: &Model) -> Ctx<'a> {
        let (syms, _) = m.with_state_rates();
        // The toolkit's one deterministic generator, so generated output never depends on a clock.
        let mut rng = feedlin_model::Rng(0x5EED_F00D);
        let points = (0..8)
            .map(|_| {
                syms.iter()
                    .map(|s| match s.kind {
                        // Parameters vary around their defaults, so a coincidence at the defaults (Ix = Iy) is not mistaken for a structural zero.
                        Kind::Param if s.default != 0.0 => s.default * (0.6 + 0.8 * rng.uniform()),
                        _ => {
                            0.3 + 1.2 * rng.uniform() * if rng.uniform() < 0.5 { -1.0 } else { 1.0 }
                        }
                    })
                    .collect()
            })
            .collect();
        let implicit_rates =
            crate::implicit::current().map_or(vec![], |inv| implicit_rates(cas, &inv));
        let mass_det = m
            .mechanics
            .as_ref()
            .and_then(|mech| mech.equations.as_ref())
            .map(|q| q.det.clone())
            .filter(|d| !matches!(d, Expr::Sym(_)));
        Ctx {
            cas,
            syms,
            points,
            implicit_rates,
            mass_det,
        }
    }

    /// True when the explicit det M divided by `e` does not depend on the states (the same value at every probe point with the states
    /// of any other probe point): `e` is det M or one of its factors, so it never vanishes (M is positive definite).
    fn divides_mass_det(&self, e: &Expr) -> bool {
        let Some(d) = &self.mass_det else {
            return false;
        };
        let ratio = |p: &[f64]| d.eval(p) / e.eval(p);
        self.points.iter().all(|p| {
            let r = ratio(p);
            r.is_finite()
                && r != 0.0
                && self.points.iter().all(|q| {
                    let mixed: Vec<f64> = p
                        .iter()
                        .zip(q)
                        .zip(&self.syms)
                        .map(|((a, b), s)| if s.kind == Kind::Param { *a } else { *b })
                        .collect();
                    let rm = ratio(&mixed);
                    (rm - r).abs() <= 1e-9 * r.abs()
                })
        })
    }

    /// The total derivative d a / d symbol k: with an implicit M^-1, W's dependence on the coordinates by the chain rule.
    fn d(&self, a: &Sym, k: SymId) -> Sym {
        let mut r = self.cas.derivative(a, k);
        if let Some((_, rates)) = self.implicit_rates.iter().find(|(q, _)| *q == k) {
            for (w, rate) in rates {
                let p = self.cas.derivative(a, *w);
                if !p.is_zero() {
                    r += p * rate;
                }
            }
        }
        r
    }

    fn term(&self, atom: Sym) -> Result<Term, Problem> {
        let expr = self.cas.expr(&atom)?;
        Ok(Term { atom, expr })
    }

    fn term_of(&self, e: &Expr) -> Result<Term, Problem> {
        let atom = self.cas.atom(e)?;
        self.term(atom)
    }

    /// Decides whether a term is identically zero: a nonzero value at a probe point proves it is not; otherwise symbolic expansion must agree.
    fn is_zero(&self, t: &Term) -> Result<bool, Problem> {
        if t.atom.is_zero() {
            return Ok(true);
        }
        let mut finite = 0;
        for p in &self.points {
            let (v, s) = t.expr.eval_scaled(p);
            if v.is_finite() && s.is_finite() {
                finite += 1;
                if v.abs() > 1e-10 * s.max(f64::MIN_POSITIVE) {
                    return Ok(false);
                }
            }
        }
        // Expansion first; where the probes vanish but expansion does not, a trigonometric identity may be at work (crate::zero).
        let symbolic = self.cas.expands_to_zero(&t.atom)
            || (finite > 0
                && crate::zero::vanishes_by_trig(self.cas, &t.expr, self.syms.len() + 1));
        if !symbolic && finite > 0 {
            return Err(Problem::UndecidableZero {
                expr: crate::pretty::pretty(&t.expr, &self.syms, 200),
                points: finite,
            });
        }
        Ok(symbolic)
    }

    /// The term with the states it provably does not depend on replaced by 0, or by 1 where 0 does not give the same values at the probe points:
    /// symbolica's expansion does not apply sin^2 + cos^2 = 1, so a b that is constant (the tri-rotor's position rows, -g e3 in disguise) stays a long
    /// expression in the angles and rates until they are set to a value. A state is a candidate when a finite difference at every probe point
    /// shows no dependence, and unused when its partial derivative passes [`Ctx::is_zero`] (a proof). An optimisation only: terms over
    /// [`PRUNE_MAX_NODES`] are left alone, and any failure keeps the term unchanged with the work budget as it was.
    fn without_unused_states(&self, t: &Term, states: &[SymId]) -> Term {
        if t.expr.node_count() > PRUNE_MAX_NODES {
            return t.clone();
        }
        let mut used = vec![];
        t.expr.symbols(&mut used);
        used.sort_unstable();
        used.dedup();
        let candidates: Vec<SymId> = used
            .into_iter()
            .filter(|k| states.contains(k) && !self.moves_with(&t.expr, *k))
            .collect();
        if candidates.is_empty() {
            return t.clone();
        }
        self.cas
            .tentatively(|| self.prune(t, &candidates))
            .unwrap_or_else(|| t.clone())
    }

    /// True when a central finite difference in symbol k is visibly nonzero at some probe point (false proves nothing).
    fn moves_with(&self, e: &Expr, k: SymId) -> bool {
        self.points.iter().any(|p| {
            let h = 1e-4 * p[k.index()].abs().max(1.0);
            let (mut lo, mut hi) = (p.clone(), p.clone());
            lo[k.index()] -= h;
            hi[k.index()] += h;
            let ((a, sa), (b, sb)) = (e.eval_scaled(&lo), e.eval_scaled(&hi));
            a.is_finite() && b.is_finite() && (a - b).abs() > 1e-8 * sa.max(sb)
        })
    }

    /// The term with the `candidates` that are provably unused set to a constant; None where nothing is pruned or a step fails.
    fn prune(&self, t: &Term, candidates: &[SymId]) -> Option<Term> {
        let mut unused = vec![];
        for &k in candidates {
            let d = self.term(self.d(&t.atom, k)).ok()?;
            // Undecided is not unused.
            if matches!(self.is_zero(&d), Ok(true)) {
                unused.push(k);
            }
        }
        if unused.is_empty() {
            return None;
        }
        [0, 1].into_iter().find_map(|value| {
            let mut a = t.atom.clone();
            for &k in &unused {
                a = self.cas.replace(&a, k, &self.cas.int(value));
            }
            let cand = self.term(a).ok()?;
            let agrees = self.points.iter().all(|p| {
                let ((x, sx), (y, sy)) = (t.expr.eval_scaled(p), cand.expr.eval_scaled(p));
                !(x.is_finite() && sx.is_finite())
                    || (y.is_finite() && (x - y).abs() <= 1e-9 * sx.max(sy).max(f64::MIN_POSITIVE))
            });
            agrees.then_some(cand)
        })
    }

    fn zero_term(&self) -> Term {
        Term {
            atom: self.cas.int(0),
            expr: Expr::int(0),
        }
    }

    /// Derivative of a term along a vector field over `vars`: sum_k d t / d vars_k * field_k.
    fn lie(&self, t: &Term, vars: &[SymId], field: &[Term]) -> Result<Term, Problem> {
        let mut acc = self.cas.int(0);
        for (k, fk) in vars.iter().zip(field) {
            if fk.atom.is_zero() {
                continue;
            }
            let d = self.d(&t.atom, *k);
            if d.is_zero() {
                continue;
            }
            acc += d * &fk.atom;
        }
        self.term(acc)
    }

    fn diff(&self, t: &Term, k: SymId) -> Result<Term, Problem> {
        self.term(self.d(&t.atom, k))
    }

    /// Substitutes symbols by atoms.
    fn subst(&self, t: &Term, map: &[(SymId, &Sym)]) -> Result<Term, Problem> {
        let mut a = t.atom.clone();
        for (k, by) in map {
            a = self.cas.replace(&a, *k, by);
        }
        self.term(a)
    }

    fn depends_on_state(&self, e: &Expr) -> bool {
        let mut s = vec![];
        e.symbols(&mut s);
        s.iter().any(|&k| self.syms[k].kind != Kind::Param)
    }

    /// Symbolic determinant by cofactor expansion over column subsets (memoised minors), then factored.
    /// A triangular matrix's determinant is the product of its diagonal, factored entry by entry: factoring the product as one polynomial
    /// needs its expansion, 3^32 terms for the scaling study's 32 motors with drive slopes km (1 + 3 e w^2), which the work budget refuses.
    fn det(&self, m: &[Vec<Term>]) -> Result<Det, Problem> {
        let n = m.len();
        let zero = |i: usize, j: usize| m[i][j].atom.is_zero();
        let lower = (0..n).all(|i| (i + 1..n).all(|j| zero(i, j)));
        let upper = (0..n).all(|i| (0..i).all(|j| zero(i, j)));
        if n > 1 && (lower || upper) {
            let mut det = self.factored(&m[0][0].atom)?;
            let mut exprs = vec![det.expr.clone()];
            for (i, row) in m.iter().enumerate().skip(1) {
                let d = self.factored(&row[i].atom)?;
                exprs.push(d.expr.clone());
                merge_det(&mut det, d);
            }
            let prod = self.cas.atom(&Expr::Mul(exprs))?;
            det.expr = crate::pretty::canonical(&self.cas.expr(&prod)?, &self.syms);
            sort_factors(&mut det.factors, &self.syms);
            return Ok(det);
        }
        // Column sets as a u128 bit mask: up to 128 columns (a u32 mask wrapped silently at 32 and blew the memo up).
        let mut memo: std::collections::HashMap<(usize, u128), Sym> = Default::default();
        fn minor(
            c: &Ctx,
            m: &[Vec<Term>],
            row: usize,
            cols: u128,
            memo: &mut std::collections::HashMap<(usize, u128), Sym>,
        ) -> Sym {
            let n = m.len();
            if row == n {
                return c.cas.int(1);
            }
            if let Some(a) = memo.get(&(row, cols)) {
                return a.clone();
            }
            let mut acc = c.cas.int(0);
            let mut sign = 1i64;
            for j in 0..n {
                if cols & (1 << j) != 0 {
                    continue;
                }
                let e = &m[row][j].atom;
                if !e.is_zero() {
                    let sub = minor(c, m, row + 1, cols | (1 << j), memo);
                    if !sub.is_zero() {
                        let t = e * &sub;
                        acc = if sign > 0 { acc + t } else { acc - t };
                    }
                }
                sign = -sign;
            }
            memo.insert((row, cols), acc.clone());
            acc
        }
        let raw = minor(self, m, 0, 0, &mut memo);
        self.factored(&raw)
    }

    /// Factors a determinant, folds factors that are numerically constant (such as sin^2 + cos^2) into the coefficient, and classifies the rest.
    fn factored(&self, raw: &Sym) -> Result<Det, Problem> {
        let expr = self.cas.expr(raw)?;
        let f = self.cas.factor(raw);
        let fe = self.cas.expr(&f)?;
        let mut list = vec![];
        flatten(&fe, 1, &mut list);
        let expr = crate::pretty::canonical(&expr, &self.syms);
        let mut coefficient = 1.0;
        let mut factors: Vec<Factor> = vec![];
        for (e, p) in list {
            match self.constant_value(&e) {
                Some(v) => coefficient *= v.powi(p as i32),
                None => {
                    let e = crate::pretty::canonical(&e, &self.syms);
                    let depends_on_state = self.depends_on_state(&e);
                    if let Some(f) = factors.iter_mut().find(|f| f.expr == e) {
                        f.exponent += p;
                    } else {
                        let scale = self.typical_size(&e);
                        let positive = depends_on_state && self.divides_mass_det(&e);
                        factors.push(Factor {
                            expr: e,
                            exponent: p,
                            depends_on_state,
                            scale,
                            positive,
                        });
                    }
                }
            }
        }
        self.det_mass_factors(&mut factors, &mut coefficient);
        factors.retain(|f| f.exponent != 0);
        sort_factors(&mut factors, &self.syms);
        Ok(Det {
            expr,
            coefficient,
            factors,
        })
    }

    /// With an implicit M^-1, a factor over W's entries alone that is c / det M at every probe point (det W, from a full system's beta) is
    /// replaced by det M to the opposite power: det M is positive, so that factor never vanishes, and the verdict says so.
    fn det_mass_factors(&self, factors: &mut Vec<Factor>, coefficient: &mut f64) {
        let Some(inv) = crate::implicit::current() else {
            return;
        };
        let det = Expr::Sym(inv.det);
        let mut extra: Vec<Factor> = vec![];
        for f in factors.iter_mut() {
            let mut used = vec![];
            f.expr.symbols(&mut used);
            let over_w = used
                .iter()
                .all(|k| inv.entry(*k).is_some() || self.syms[*k].kind == Kind::Param);
            if !over_w || !used.iter().any(|k| inv.entry(*k).is_some()) {
                continue;
            }
            if let Some(c) = self.constant_value(&Expr::Mul(vec![f.expr.clone(), det.clone()])) {
                *coefficient *= c.powi(f.exponent as i32);
                extra.push(Factor {
                    expr: det.clone(),
                    exponent: -f.exponent,
                    depends_on_state: true,
                    scale: self.typical_size(&det),
                    positive: true,
                });
                f.exponent = 0;
            }
        }
        // Factors over W that are c / det M only together (a block-diagonal M: det beta = W_11 W_22 = 1 / (M_11 M_22)).
        let over_w: Vec<usize> = (0..factors.len())
            .filter(|&i| {
                let f = &factors[i];
                let mut used = vec![];
                f.expr.symbols(&mut used);
                f.exponent != 0
                    && used.iter().any(|k| inv.entry(*k).is_some())
                    && used
                        .iter()
                        .all(|k| inv.entry(*k).is_some() || self.syms[*k].kind == Kind::Param)
            })
            .collect();
        if over_w.len() > 1 {
            let product = Expr::Mul(
                over_w
                    .iter()
                    .map(|&i| {
                        let f = &factors[i];
                        Expr::Pow(Box::new(f.expr.clone()), Box::new(Expr::int(f.exponent)))
                    })
                    .collect(),
            );
            for power in [1i64, -1] {
                let scaled = Expr::Mul(vec![
                    product.clone(),
                    Expr::Pow(Box::new(det.clone()), Box::new(Expr::int(power))),
                ]);
                if let Some(c) = self.constant_value(&scaled) {
                    *coefficient *= c;
                    for &i in &over_w {
                        factors[i].exponent = 0;
                    }
                    extra.push(Factor {
                        expr: det.clone(),
                        exponent: -power,
                        depends_on_state: true,
                        scale: self.typical_size(&det),
                        positive: true,
                    });
                    break;
                }
            }
        }
        for x in extra {
            match factors.iter_mut().find(|f| f.expr == x.expr) {
                Some(f) => f.exponent += x.exponent,
                None => factors.push(x),
            }
        }
    }

    /// Root mean square of an expression over the probe points (finite values only), 1 when none is finite and nonzero.
    fn typical_size(&self, e: &Expr) -> f64 {
        let vals: Vec<f64> = self
            .points
            .iter()
            .map(|p| e.eval(p))
            .filter(|v| v.is_finite())
            .collect();
        let rms = (vals.iter().map(|v| v * v).sum::<f64>() / vals.len().max(1) as f64).sqrt();
        if rms.is_finite() && rms > 0.0 {
            rms
        } else {
            1.0
        }
    }

    /// The value of an expression that is the same at every probe point, if it is.
    fn constant_value(&self, e: &Expr) -> Option<f64> {
        let vals: Vec<f64> = self.points.iter().map(|p| e.eval(p)).collect();
        let v0 = vals[0];
        let same = vals
            .iter()
            .all(|v| v.is_finite() && (v - v0).abs() <= 1e-12 * v0.abs().max(1e-300));
        same.then_some(snap(v0))
    }
}

/// A probed constant rounded to the nearest fraction with a denominator up to 1000 when it is that within 1e-12 (a factor sin^2 + cos^2 probes as 0.9999999999999999); other values unchanged.
fn snap(v: f64) -> f64 {
    (1..=1000)
        .map(|d| (v * d as f64).round() / d as f64)
        .find(|r| (r - v).abs() <= 1e-12 * v.abs())
        .unwrap_or(v)
}

/// True for expressions that provably never vanish for real arguments: exp and cosh of anything, nonzero constants, and sums of such positive terms with squares.
pub fn never_zero(e: &Expr) -> bool {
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
    fn positive(e: &Expr) -> bool {
        match e {
            Expr::Num(v, _) => *v > 0.0,
            Expr::Call(Func::Exp | Func::Cosh, _) => true,
            // det M of an implicit mechanics model: M is positive definite.
            Expr::Sym(k) => crate::implicit::current().is_some_and(|inv| inv.is_det(*k)),
            Expr::Mul(ts) => ts.iter().all(positive),
            Expr::Add(ts) => ts.iter().all(nonnegative) && ts.iter().any(positive),
            _ => false,
        }
    }
    match e {
        Expr::Num(v, _) => *v != 0.0,
        Expr::Neg(a) => never_zero(a),
        Expr::Pow(a, _) => never_zero(a),
        Expr::Mul(ts) => ts.iter().all(never_zero),
        other => positive(other),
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
        let s = crate::pretty::full(&x.expr, syms);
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

/// Why a derivation failed, with the spec offset to point at.
pub struct Failure {
    pub offset: usize,
    pub problem: Problem,
    pub notes: Vec<String>,
}

fn fail(offset: usize, problem: Problem) -> Failure {
    Failure {
        offset,
        problem,
        notes: vec![],
    }
}

/// Splits affine dynamics d(x, u) into f(x) = d(x, 0) and columns G_j = dd/du_j, checking that no G_j depends on an input.
fn split_affine(
    c: &Ctx,
    dynamics: &[crate::model::Named],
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
        let mut m =
            nalgebra::DMatrix::from_fn(beta.len(), beta.len(), |i, j| beta[i][j].expr.eval(p));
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
pub fn derive(cas: &Cas, m: &Model) -> Result<Derivation, Failure> {
    let c = Ctx::new(cas, m);
    let (f, g) = split_affine(&c, &m.dynamics, &m.inputs, "dynamics")?;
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
        plant.det = mechanics_det(&c, m, &h).map_err(|e| fail(out_off, e))?;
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
    // The emitted b_dot and beta_dot are forward mode on the DAG of b and beta (crate::chain::directional); these symbolic ones serve the
    // documentation and the "before" operation counts only. With an implicit M^-1 they would be the largest expressions of the
    // derivation (every W differentiated by the chain rule), so they are left as zero there and the documentation says so.
    let symbolic_rates = m.implicit.is_none();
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
    let mut d = Derivation {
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
        zero_dynamics: Default::default(),
    };
    let (zd, zd_warnings) = crate::zero_dynamics::of_model(m, &d);
    d.zero_dynamics = zd;
    d.warnings.extend(zd_warnings);
    Ok(d)
}

/// The actuator subsystem, the full system (plant plus actuators), N, C1 and C2, and the reference map of a model with actuators.
fn derive_actuated(
    c: &Ctx,
    m: &Model,
    a: &crate::model::Actuators,
    f: &[Term],
    g: &[Vec<Term>],
    plant: &Fl,
    warnings: &mut Vec<Diagnostic>,
) -> Result<ActDerivation, Failure> {
    let (fa, ga) = split_affine(c, &a.dynamics, &m.act_inputs, "actuator dynamics")?;
    let drive = terms_of(c, &a.drive)?;
    // Actuator subsystem with its own outputs.
    let ha = terms_of(c, &a.outputs)?;
    let aoffs: Vec<usize> = a.outputs.iter().map(|o| o.offset).collect();
    let anames: Vec<String> = a.outputs.iter().map(|o| o.name.clone()).collect();
    let act = linearise(
        c,
        &m.act_states,
        &fa,
        &ga,
        &ha,
        &anames,
        &aoffs,
        "actuator output",
        a.offset,
        None,
    )?;
    // Augmented system X = [x; x_a]: F = [f + G d; f_a], G_F = [0; G_a].
    let big_f = augmented_drift(c, f, g, &drive, &fa).map_err(|e| fail(a.offset, e))?;
    let mut full = full_linearisation(c, m, a, &big_f, &ga, &plant.r)?;
    // N = d drive / d x_a.
    let n = jacobian(c, &drive, &m.act_states).map_err(|e| fail(a.offset, e))?;
    let c1c2 = if full.r.iter().zip(&plant.r).all(|(rf, rp)| *rf == rp + 1) {
        let xdot = &big_f[..m.states.len()];
        let c1c2 = c1_c2(c, m, plant, f, g, xdot, &fa, &n).map_err(|e| fail(a.offset, e))?;
        // Here beta_f = beta N G_a, so det beta_f = det beta det N det G_a: factor the pieces instead of the large product.
        if m.inputs.len() == m.act_states.len() && m.inputs.len() == m.act_inputs.len() {
            full.det = structured_full_det(c, plant, &n, &ga).map_err(|e| fail(a.offset, e))?;
        }
        Some(c1c2)
    } else {
        None
    };
    let reference = match &a.reference {
        None => None,
        Some(refs) => {
            let r = reference_with_jacobian(c, m, refs, a.offset)?;
            check_reference(c, m, &drive, &ha, refs, warnings);
            Some(r)
        }
    };
    Ok(ActDerivation {
        fa,
        ga,
        drive,
        act,
        full,
        big_f,
        n,
        c1c2,
        reference,
    })
}

/// Linearisation of plant plus actuators: state [x; x_a], drift F, input matrix [0; G_a], the plant's outputs.
fn full_linearisation(
    c: &Ctx,
    m: &Model,
    a: &crate::model::Actuators,
    big_f: &[Term],
    ga: &[Vec<Term>],
    plant_degrees: &[usize],
) -> Result<Fl, Failure> {
    let vars: Vec<SymId> = m.states.iter().chain(&m.act_states).copied().collect();
    let gcols: Vec<Vec<Term>> = ga
        .iter()
        .map(|col| {
            std::iter::repeat_with(|| c.zero_term())
                .take(m.states.len())
                .chain(col.iter().cloned())
                .collect()
        })
        .collect();
    let h = terms_of(c, &m.outputs)?;
    let offs: Vec<usize> = m.outputs.iter().map(|o| o.offset).collect();
    let names: Vec<String> = m.outputs.iter().map(|o| o.name.clone()).collect();
    linearise(
        c,
        &vars,
        big_f,
        &gcols,
        &h,
        &names,
        &offs,
        "full-system output",
        a.offset,
        // The structured determinant (structured_full_det) needs square actuators, as there.
        (m.inputs.len() == m.act_states.len() && m.inputs.len() == m.act_inputs.len())
            .then_some(plant_degrees),
    )
}

/// The terms of named spec expressions, a failure located at the entry.
fn terms_of(c: &Ctx, named: &[crate::model::Named]) -> Result<Vec<Term>, Failure> {
    named
        .iter()
        .map(|o| c.term_of(&o.expr).map_err(|e| fail(o.offset, e)))
        .collect()
}

/// d rows_i / d vars_k, row by row.
fn jacobian(c: &Ctx, rows: &[Term], vars: &[SymId]) -> Result<Vec<Vec<Term>>, Problem> {
    rows.iter()
        .map(|r| vars.iter().map(|&k| c.diff(r, k)).collect())
        .collect()
}

/// F = [f + G d(x_a); f_a] of the augmented state [x; x_a].
fn augmented_drift(
    c: &Ctx,
    f: &[Term],
    g: &[Vec<Term>],
    drive: &[Term],
    fa: &[Term],
) -> Result<Vec<Term>, Problem> {
    let mut big_f = vec![];
    for (i, fi) in f.iter().enumerate() {
        let mut acc = fi.atom.clone();
        for (j, d) in drive.iter().enumerate() {
            if !g[j][i].atom.is_zero() {
                acc += &g[j][i].atom * &d.atom;
            }
        }
        big_f.push(c.term(acc)?);
    }
    big_f.extend(fa.iter().cloned());
    Ok(big_f)
}

/// C1 = (db/dx) G + sum_k (dbeta/dx_k) x'_k and C2 = (db/dx) f + beta N f_a with x' = f + G d(x_a) (the paper's eqs. 49-51), so that b_f = C1 u + C2.
#[allow(
    clippy::too_many_arguments,
    reason = "the plant and actuator pieces the formula combines"
)]
#[allow(
    clippy::needless_range_loop,
    reason = "C1 and C2 index several matrices by the same input"
)]
fn c1_c2(
    c: &Ctx,
    m: &Model,
    plant: &Fl,
    f: &[Term],
    g: &[Vec<Term>],
    xdot: &[Term],
    fa: &[Term],
    n: &[Vec<Term>],
) -> Result<(Vec<Vec<Term>>, Vec<Term>), Problem> {
    let mm = m.inputs.len();
    let mut c1 = vec![];
    let mut c2 = vec![];
    for i in 0..plant.b.len() {
        let mut row = vec![];
        for j in 0..mm {
            let t1 = c.lie(&plant.b[i], &m.states, &g[j])?;
            let t2 = c.lie(&plant.beta[i][j], &m.states, xdot)?;
            row.push(c.term(t1.atom + t2.atom)?);
        }
        c1.push(row);
        let mut acc = c.lie(&plant.b[i], &m.states, f)?.atom;
        for j in 0..mm {
            let mut nf = c.cas.int(0);
            for (k, fak) in fa.iter().enumerate() {
                nf += &n[j][k].atom * &fak.atom;
            }
            acc += &plant.beta[i][j].atom * nf;
        }
        c2.push(c.term(acc)?);
    }
    Ok((c1, c2))
}

/// det beta_f = det beta det N det G_a, factored piecewise (beta_f = beta N G_a when every full degree is the plant's plus one).
fn structured_full_det(
    c: &Ctx,
    plant: &Fl,
    n: &[Vec<Term>],
    ga: &[Vec<Term>],
) -> Result<Det, Problem> {
    // G_a is stored by columns (one per actuator input), each as long as the actuator state.
    let na = ga.first().map_or(0, Vec::len);
    let ga_rows: Vec<Vec<Term>> = (0..na)
        .map(|k| ga.iter().map(|col| col[k].clone()).collect())
        .collect();
    let dn = c.det(n)?;
    let dg = c.det(&ga_rows)?;
    let mut det = plant.det.clone();
    let prod = c.cas.atom(&Expr::Mul(vec![
        plant.det.expr.clone(),
        dn.expr.clone(),
        dg.expr.clone(),
    ]))?;
    det.expr = c.cas.expr(&prod)?;
    merge_det(&mut det, dn);
    merge_det(&mut det, dg);
    sort_factors(&mut det.factors, &c.syms);
    Ok(det)
}

/// The reference map's terms and its Jacobian with respect to the plant inputs.
fn reference_with_jacobian(
    c: &Ctx,
    m: &Model,
    refs: &[crate::model::Named],
    offset: usize,
) -> Result<(Vec<Term>, Vec<Vec<Term>>), Failure> {
    let rt = terms_of(c, refs)?;
    let jac = jacobian(c, &rt, &m.inputs).map_err(|e| fail(offset, e))?;
    Ok((rt, jac))
}

/// Warns when reference(drive(x_a)) differs from the actuator outputs at sample points (the reference should invert the drive).
fn check_reference(
    c: &Ctx,
    m: &Model,
    drive: &[Term],
    ha: &[Term],
    refs: &[crate::model::Named],
    warnings: &mut Vec<Diagnostic>,
) {
    let mut worst = (0.0f64, 0usize);
    for p in &c.points {
        let mut vals = p.clone();
        // Actuator states near a typical operating point: positive, so branch choices such as atan versus atan2 agree.
        for &k in &m.act_states {
            vals[k] = vals[k].abs();
        }
        for (j, &u) in m.inputs.iter().enumerate() {
            vals[u] = drive[j].expr.eval(&vals);
        }
        for (i, r) in refs.iter().enumerate() {
            let want = ha[i].expr.eval(&vals);
            let got = r.expr.eval(&vals);
            let err = (got - want).abs() / want.abs().max(1e-12);
            if err.is_finite() && err > worst.0 {
                worst = (err, i);
            } else if !err.is_finite() && got.is_finite() != want.is_finite() {
                worst = (f64::INFINITY, i);
            }
        }
    }
    if worst.0 > 1e-8 {
        let r = &refs[worst.1];
        let mut d = m
            .src
            .error(
                r.offset,
                Problem::ReferenceNotInverse {
                    worst: worst.0,
                    name: r.name.clone(),
                },
            )
            .as_warning();
        d.notes.push("checked reference(drive(x_a)) against the actuator outputs at positive sample actuator states".into());
        warnings.push(d);
    }
}

// ---- Probe for dynamic extension (crate::extend): relative degrees and beta without the rank test. ----

/// Relative degrees and decoupling matrix of a model's plant, with beta's values at the probe points.
pub struct Probe {
    pub r: Vec<usize>,
    /// beta_ij; entries decided identically zero are the literal 0.
    pub beta: Vec<Vec<Expr>>,
    /// beta at each probe point where every entry is finite.
    pub values: Vec<nalgebra::DMatrix<f64>>,
}

/// Computes the plant's relative degrees and beta; fails only where [`derive()`] fails before its rank test.
pub fn probe(cas: &Cas, m: &Model) -> Result<Probe, Failure> {
    let c = Ctx::new(cas, m);
    let (f, g) = split_affine(&c, &m.dynamics, &m.inputs, "dynamics")?;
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
        .map(|p| nalgebra::DMatrix::from_fn(beta.len(), m.inputs.len(), |i, j| beta[i][j].eval(p)))
        .filter(|v| v.iter().all(|x| x.is_finite()))
        .collect();
    Ok(Probe { r, beta, values })
}
