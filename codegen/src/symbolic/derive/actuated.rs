//! The derivation of a model with actuators: the actuator subsystem, the full system (plant plus actuators) by the chain rule, N, C1 and C2, and the reference map with its check.

use super::*;

/// The actuator subsystem, the full system (plant plus actuators), N, C1 and C2, and the reference map of a model with actuators.
pub(super) fn derive_actuated(
    c: &Ctx,
    m: &Model,
    a: &crate::front::model::Actuators,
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
pub(super) fn full_linearisation(
    c: &Ctx,
    m: &Model,
    a: &crate::front::model::Actuators,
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
pub(super) fn terms_of(
    c: &Ctx,
    named: &[crate::front::model::Named],
) -> Result<Vec<Term>, Failure> {
    named
        .iter()
        .map(|o| c.term_of(&o.expr).map_err(|e| fail(o.offset, e)))
        .collect()
}

/// d rows_i / d vars_k, row by row.
pub(super) fn jacobian(c: &Ctx, rows: &[Term], vars: &[SymId]) -> Result<Vec<Vec<Term>>, Problem> {
    rows.iter()
        .map(|r| vars.iter().map(|&k| c.diff(r, k)).collect())
        .collect()
}

/// F = [f + G d(x_a); f_a] of the augmented state [x; x_a].
pub(super) fn augmented_drift(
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
pub(super) fn c1_c2(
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
pub(super) fn structured_full_det(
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
pub(super) fn reference_with_jacobian(
    c: &Ctx,
    m: &Model,
    refs: &[crate::front::model::Named],
    offset: usize,
) -> Result<(Vec<Term>, Vec<Vec<Term>>), Failure> {
    let rt = terms_of(c, refs)?;
    let jac = jacobian(c, &rt, &m.inputs).map_err(|e| fail(offset, e))?;
    Ok((rt, jac))
}

/// Warns when reference(drive(x_a)) differs from the actuator outputs at sample points (the reference should invert the drive).
pub(super) fn check_reference(
    c: &Ctx,
    m: &Model,
    drive: &[Term],
    ha: &[Term],
    refs: &[crate::front::model::Named],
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
            vals[u] = drive[j].expr.eval(&vals, c.w());
        }
        for (i, r) in refs.iter().enumerate() {
            let want = ha[i].expr.eval(&vals, c.w());
            let got = r.expr.eval(&vals, c.w());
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

// ---- Probe for dynamic extension (crate::symbolic::extend): relative degrees and beta without the rank test. ----
