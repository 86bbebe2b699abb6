//! The equilibrium search of the zero-dynamics analysis (Levenberg-Marquardt from many starts, roots told apart by the null space of the Jacobian) and the verdict at each root: complementary coordinates, closed-loop eigenvalues.

use super::*;

/// What the equilibrium search found: the distinct equilibria (state, input), in the order found, and what it tried.
pub(super) struct Search {
    pub(super) found: Vec<(DVector<f64>, DVector<f64>)>,
    pub(super) starts: usize,
    pub(super) best_residual: f64,
}

/// Levenberg-Marquardt from the trim, the initial state and the probe starts, each with the input that best balances the drift there;
/// the roots deduplicated (equal where they differ by less than 1e-6 of the state's size, or only along directions the equations
/// leave free, such as a cart's position).
pub(super) fn search(pt: &mut Point, y_ref: &[f64], starts: &Starts) -> Search {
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
pub(super) fn same_root(x: &DVector<f64>, y: &DVector<f64>, jac: &DMatrix<f64>) -> bool {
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
pub(super) fn choose(
    found: &[(DVector<f64>, DVector<f64>)],
    starts: &Starts,
) -> Option<(usize, String)> {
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
pub(super) fn verdict_at(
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
pub(super) fn digits(v: f64, n: i32) -> f64 {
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
pub(super) fn same_state(a: &[(String, f64)], b: &[(String, f64)]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.0 == y.0 && x.1.to_bits() == y.1.to_bits())
}

/// A factor of det beta below this fraction of its typical size counts as zero at the equilibrium (found to rounding level where it is isolated,
/// to about 1e-9 where the search stalls).
pub(super) const SINGULAR_AT: f64 = 1e-8;

/// LU of a square matrix, unless it is numerically singular (reciprocal condition below 1e-12).
pub(super) fn invertible(
    a: &DMatrix<f64>,
) -> Option<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if !a.iter().all(|v| v.is_finite()) {
        return None;
    }
    let s = a.clone().svd(false, false).singular_values;
    let (smax, smin) = (s.max(), s.min());
    (smax > 0.0 && smin > 1e-12 * smax).then(|| a.clone().lu())
}

/// A root of the equilibrium equations: state, input, and the equations' Jacobian there (for telling families apart).
pub(super) type Root = (DVector<f64>, DVector<f64>, DMatrix<f64>);

/// Levenberg-Marquardt on R(x, u) = [F(x) + G(x) u; h(x) - y_ref], from `start` and the input that best balances the drift there
/// (least squares on F + G u = 0; 0 where G is not finite); the root when |R| falls to rounding level, and the smallest max |R| reached.
pub(super) fn equilibrium(
    pt: &mut Point,
    y_ref: &[f64],
    start: &[f64],
    budget: usize,
) -> (Option<Root>, f64) {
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

pub(super) fn lm(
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
pub(super) fn complement(jt: &DMatrix<f64>, n: usize) -> Option<(Vec<usize>, DMatrix<f64>)> {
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
pub(super) fn closed_loop_jacobian(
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
pub(super) fn eigenvalues(a: &DMatrix<f64>) -> Option<Vec<(f64, f64)>> {
    let schur = nalgebra::linalg::Schur::try_new(a.clone(), 1e-15, 10_000)?;
    let mut e: Vec<(f64, f64)> = schur
        .complex_eigenvalues()
        .iter()
        .map(|c| (c.re, c.im))
        .collect();
    e.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    Some(e)
}
