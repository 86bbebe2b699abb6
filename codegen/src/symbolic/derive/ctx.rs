//! The derivation context: symbolic operations on terms (derivatives, Lie derivatives, zero tests modulo probing, pruning of unused states) and the factoring of determinants.

use super::*;

impl<'a> Ctx<'a> {
    /// The implicit inverse mass matrix, for numeric evaluation.
    pub(super) fn w(&self) -> Option<&InverseMass> {
        self.inverse_mass.as_deref()
    }

    pub(super) fn new(cas: &'a Cas, p: &Plant) -> Ctx<'a> {
        let m = &p.model;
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
        let implicit_rates = implicit_rates::Rates::new(p.inverse_mass.clone());
        let mass_det = p
            .equations
            .as_ref()
            .map(|q| q.det.clone())
            .filter(|d| !matches!(d, Expr::Sym(_)));
        Ctx {
            cas,
            syms,
            points,
            implicit_rates,
            mass_det,
            inverse_mass: p.inverse_mass.clone(),
        }
    }

    /// True when the explicit det M divided by `e` does not depend on the states (the same value at every probe point with the states
    /// of any other probe point): `e` is det M or one of its factors, so it never vanishes (M is positive definite).
    pub(super) fn divides_mass_det(&self, e: &Expr) -> bool {
        let Some(d) = &self.mass_det else {
            return false;
        };
        let ratio = |p: &[f64]| d.eval(p, self.w()) / e.eval(p, self.w());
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
    pub(super) fn d(&self, a: &Sym, k: SymId) -> Sym {
        let mut r = self.cas.derivative(a, k);
        self.implicit_rates.chain(self.cas, a, k, &mut r);
        r
    }

    pub(super) fn term(&self, atom: Sym) -> Result<Term, Problem> {
        let expr = self.cas.expr(&atom)?;
        Ok(Term { atom, expr })
    }

    pub(crate) fn term_of(&self, e: &Expr) -> Result<Term, Problem> {
        let atom = self.cas.atom(e)?;
        self.term(atom)
    }

    /// Decides whether a term is identically zero: a nonzero value at a probe point proves it is not; otherwise symbolic expansion must agree.
    pub(super) fn is_zero(&self, t: &Term) -> Result<bool, Problem> {
        if t.atom.is_zero() {
            return Ok(true);
        }
        let mut finite = 0;
        for p in &self.points {
            let (v, s) = t.expr.eval_scaled(p, self.w());
            if v.is_finite() && s.is_finite() {
                finite += 1;
                if v.abs() > 1e-10 * s.max(f64::MIN_POSITIVE) {
                    return Ok(false);
                }
            }
        }
        // Expansion first; where the probes vanish but expansion does not, a trigonometric identity may be at work (crate::symbolic::zero).
        let symbolic = self.cas.expands_to_zero(&t.atom)
            || (finite > 0
                && crate::symbolic::zero::vanishes_by_trig(self.cas, &t.expr, self.syms.len() + 1));
        if !symbolic && finite > 0 {
            return Err(Problem::UndecidableZero {
                expr: crate::expr::pretty::pretty(&t.expr, &self.syms, 200),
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
    pub(super) fn without_unused_states(&self, t: &Term, states: &[SymId]) -> Term {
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
            .filter(|k| !crate::expr::tape::depends_on(&t.expr, *k, &self.points, self.w()))
            .collect();
        if candidates.is_empty() {
            return t.clone();
        }
        self.cas
            .tentatively(|| self.prune(t, &candidates))
            .unwrap_or_else(|| t.clone())
    }

    /// True when a central finite difference in symbol k is visibly nonzero at some probe point (false proves nothing).
    pub(super) fn moves_with(&self, e: &Expr, k: SymId) -> bool {
        self.points.iter().any(|p| {
            let h = 1e-4 * p[k.index()].abs().max(1.0);
            let (mut lo, mut hi) = (p.clone(), p.clone());
            lo[k.index()] -= h;
            hi[k.index()] += h;
            let ((a, sa), (b, sb)) = (e.eval_scaled(&lo, self.w()), e.eval_scaled(&hi, self.w()));
            a.is_finite() && b.is_finite() && (a - b).abs() > 1e-8 * sa.max(sb)
        })
    }

    /// The term with the `candidates` that are provably unused set to a constant; None where nothing is pruned or a step fails.
    pub(super) fn prune(&self, t: &Term, candidates: &[SymId]) -> Option<Term> {
        let mut unused = vec![];
        for &k in candidates {
            let d = self.term(self.d(&t.atom, k)).ok()?;
            // An optional refinement: a derivative too large to expand cheaply is undecided, not worth the memory its expansion takes
            // (the 24-link pendulum on a cart's b along a far link estimated under the budget and took 6 GB).
            if d.expr.expanded_terms() > PRUNE_MAX_EXPANDED_TERMS {
                continue;
            }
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
                let ((x, sx), (y, sy)) = (
                    t.expr.eval_scaled(p, self.w()),
                    cand.expr.eval_scaled(p, self.w()),
                );
                !(x.is_finite() && sx.is_finite())
                    || (y.is_finite() && (x - y).abs() <= 1e-9 * sx.max(sy).max(f64::MIN_POSITIVE))
            });
            agrees.then_some(cand)
        })
    }

    pub(super) fn zero_term(&self) -> Term {
        Term {
            atom: self.cas.int(0),
            expr: Expr::int(0),
        }
    }

    /// Derivative of a term along a vector field over `vars`: sum_k d t / d vars_k * field_k.
    pub(super) fn lie(&self, t: &Term, vars: &[SymId], field: &[Term]) -> Result<Term, Problem> {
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

    pub(crate) fn diff(&self, t: &Term, k: SymId) -> Result<Term, Problem> {
        self.term(self.d(&t.atom, k))
    }

    /// Substitutes symbols by atoms.
    pub(super) fn subst(&self, t: &Term, map: &[(SymId, &Sym)]) -> Result<Term, Problem> {
        let mut a = t.atom.clone();
        for (k, by) in map {
            a = self.cas.replace(&a, *k, by);
        }
        self.term(a)
    }

    pub(super) fn depends_on_state(&self, e: &Expr) -> bool {
        let mut s = vec![];
        e.symbols(&mut s);
        s.iter().any(|&k| self.syms[k].kind != Kind::Param)
    }

    /// Symbolic determinant by cofactor expansion over column subsets (memoised minors), then factored.
    /// A triangular matrix's determinant is the product of its diagonal, factored entry by entry: factoring the product as one polynomial
    /// needs its expansion, 3^32 terms for the scaling study's 32 motors with drive slopes km (1 + 3 e w^2), which the work budget refuses.
    pub(super) fn det(&self, m: &[Vec<Term>]) -> Result<Det, Problem> {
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
            det.expr = crate::expr::pretty::canonical(&self.cas.expr(&prod)?, &self.syms);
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
    pub(super) fn factored(&self, raw: &Sym) -> Result<Det, Problem> {
        let expr = self.cas.expr(raw)?;
        let f = self.cas.factor(raw);
        let fe = self.cas.expr(&f)?;
        let mut list = vec![];
        flatten(&fe, 1, &mut list);
        let expr = crate::expr::pretty::canonical(&expr, &self.syms);
        let mut coefficient = 1.0;
        let mut factors: Vec<Factor> = vec![];
        for (e, p) in list {
            match self.constant_value(&e) {
                Some(v) => coefficient *= v.powi(p as i32),
                None => {
                    let e = crate::expr::pretty::canonical(&e, &self.syms);
                    let depends_on_state = self.depends_on_state(&e);
                    if let Some(f) = factors.iter_mut().find(|f| f.expr == e) {
                        f.exponent += p;
                    } else {
                        let scale = self.typical_size(&e);
                        // Known positive: a factor of det M (explicit inverse), or det M's own symbol in a positive
                        // position (implicit inverse); the Det's singular sets are then decided without the inverse mass.
                        let positive = depends_on_state
                            && (self.divides_mass_det(&e)
                                || self.w().is_some() && never_zero(&e, self.w()));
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
    pub(super) fn det_mass_factors(&self, factors: &mut Vec<Factor>, coefficient: &mut f64) {
        let Some(inv) = self.w() else {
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
    pub(super) fn typical_size(&self, e: &Expr) -> f64 {
        let vals: Vec<f64> = self
            .points
            .iter()
            .map(|p| e.eval(p, self.w()))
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
    pub(super) fn constant_value(&self, e: &Expr) -> Option<f64> {
        let vals: Vec<f64> = self.points.iter().map(|p| e.eval(p, self.w())).collect();
        let v0 = vals[0];
        let same = vals
            .iter()
            .all(|v| v.is_finite() && (v - v0).abs() <= 1e-12 * v0.abs().max(1e-300));
        same.then_some(snap(v0))
    }
}
