//! Mechanics stage: the Euler-Lagrange equations M(q) q'' + h(q, q') = Q(q, q', u) of a `[lagrangian]` spec, solved for q'' as the velocity rows of the model's dynamics.
//!
//! M = d2T/dq'2 (or the spec's mass matrix), h_i = sum_jk (dM_ij/dq_k - dM_jk/dq_i / 2) q'_j q'_k + dV/dq_i + dD/dq'_i (Coriolis and
//! centrifugal terms from M alone, so both ways of giving T lead to the same h), Q the spec's generalised forces. q'' = M^-1 (Q - h) is
//! written with the adjugate over det M, one common denominator, so the derivation downstream sees an ordinary input-affine model.

use crate::error::{Failure, Problem};
use crate::expr::inverse_mass::InverseMass;
use crate::expr::{Expr, SymId};
use crate::front::model::{Kind, Model, Named};
use crate::symbolic::cas::{Cas, Sym};
use std::collections::HashMap;
use std::rc::Rc;

/// What the symbolic stages work on: the validated model with its dynamics complete (for a mechanics spec, the velocity rows
/// M^-1 (Q - h) filled in), its equations of motion, and the implicit inverse mass matrix those rows are written over, if any.
#[derive(Clone, Debug)]
pub struct Plant {
    pub model: Model,
    /// The Euler-Lagrange equations of a `[lagrangian]` spec.
    pub equations: Option<Equations>,
    /// W = M^-1 as symbols of the model, when the velocity rows are written with it ([`crate::expr::inverse_mass`]).
    pub inverse_mass: Option<Rc<InverseMass>>,
}

impl Plant {
    /// A plant whose dynamics the spec gives directly.
    pub fn of(model: Model) -> Plant {
        Plant {
            model,
            equations: None,
            inverse_mass: None,
        }
    }

    /// The same equations of motion under another model (the plant extended by integrators: its first states are the plant's).
    pub(crate) fn with_model(&self, model: Model) -> Plant {
        Plant {
            model,
            equations: self.equations.clone(),
            inverse_mass: self.inverse_mass.clone(),
        }
    }

    /// The implicit inverse mass matrix, for numeric evaluation ([`Expr::eval`]).
    pub fn w(&self) -> Option<&InverseMass> {
        self.inverse_mass.as_deref()
    }
}

/// The equations of motion of a mechanics spec, for the report.
#[derive(Clone, Debug)]
pub struct Equations {
    /// M(q), n x n.
    pub mass: Vec<Vec<Expr>>,
    /// h(q, q'): Coriolis, centrifugal, gravity and dissipation terms.
    pub h: Vec<Expr>,
    /// Q(q, q', u): the generalised forces.
    pub forces: Vec<Expr>,
    /// det M (the denominator of q'').
    pub det: Expr,
    /// Rank of dQ/du at a probed state, against the number of coordinates.
    pub actuated: usize,
    /// How q'' is formed from M, for the report.
    pub inverse: &'static str,
}

/// Probed configurations: parameters at their defaults (the physical machine), coordinates and velocities spread over [-3, 3].
fn probe_points(m: &Model) -> Vec<Vec<f64>> {
    let mut rng = feedlin_model::Rng(0x00E1_1A6A);
    (0..8)
        .map(|_| {
            m.syms
                .iter()
                .map(|s| match s.kind {
                    Kind::Param => s.default,
                    _ => 6.0 * rng.uniform() - 3.0,
                })
                .collect()
        })
        .collect()
}

/// True when `e` is zero at every probe point where it is finite, relative to its own magnitude scale, and finite somewhere.
fn vanishes(e: &Expr, points: &[Vec<f64>]) -> bool {
    let mut finite = 0;
    for p in points {
        let (v, s) = e.eval_scaled(p, None);
        if v.is_finite() && s.is_finite() {
            finite += 1;
            if v.abs() > 1e-9 * s.max(1e-300) {
                return false;
            }
        }
    }
    finite > 0
}

fn fail(offset: usize, problem: Problem) -> Failure {
    Failure {
        offset,
        problem,
        notes: vec![],
    }
}

/// Symbolic work of the stage: atoms in and out of symbolica, errors located at one offset.
struct Work<'a> {
    cas: &'a Cas,
    offset: usize,
}

impl Work<'_> {
    fn atom(&self, e: &Expr) -> Result<Sym, Failure> {
        self.cas.atom(e).map_err(|p| fail(self.offset, p))
    }
    fn expr(&self, a: &Sym) -> Result<Expr, Failure> {
        self.cas.expr(a).map_err(|p| fail(self.offset, p))
    }
    fn d(&self, a: &Sym, k: SymId) -> Sym {
        self.cas.derivative(a, k)
    }
}

/// Fills in the velocity rows of a mechanics model's dynamics (a model without `[lagrangian]` becomes a plant unchanged).
pub fn equations(cas: &Cas, mut m: Model) -> Result<Plant, Failure> {
    let Some(mech) = m.mechanics.clone() else {
        return Ok(Plant::of(m));
    };
    let (q, qd) = (&mech.coordinates, &mech.velocities);
    let n = q.len();
    let points = probe_points(&m);
    let zero = Expr::int(0);
    let energy_offset = match (&mech.kinetic, &mech.mass_matrix) {
        (Some(k), _) => k.offset,
        (None, Some(rows)) => rows[0][0].offset,
        _ => mech.offset,
    };
    let w = Work {
        cas,
        offset: energy_offset,
    };
    let mass: Vec<Vec<Expr>> = mass_matrix(&w, &m, &mech, &points)?
        .iter()
        .map(|r| {
            r.iter()
                .map(|e| w.expr(&cas.factor(&w.atom(&crate::expr::trig::arguments(e))?)))
                .collect()
        })
        .collect::<Result<_, _>>()?;
    positive_definite(&m, &mass, q, energy_offset, &points)?;
    let h = coriolis_gravity_dissipation(&w, &m, &mech, &mass)?;
    let forces: Vec<Expr> = mech
        .forces
        .iter()
        .map(|f| f.as_ref().map_or(zero.clone(), |f| f.expr.clone()))
        .collect();
    let actuated = affine_forces(&w, &m, &mech.forces, &points)?;
    let h_expr: Vec<Expr> = h.iter().map(|a| w.expr(a)).collect::<Result<_, _>>()?;
    let rhs: Vec<Expr> = (0..n)
        .map(|i| {
            let r = w.atom(&forces[i])? - h[i].clone();
            w.expr(&r)
        })
        .collect::<Result<_, _>>()?;
    let implicit = mech.implicit.unwrap_or(n > EXPLICIT_MAX);
    let mut inverse_mass = None;
    let (rows, det, inverse) = if implicit {
        let inv = implicit_inverse(&mut m, &mass, q);
        let rows = (0..n)
            .map(|i| {
                let terms: Vec<Expr> = rhs
                    .iter()
                    .enumerate()
                    .filter(|(_, r)| !r.is_zero_literal())
                    .filter_map(|(j, r)| {
                        Some(Expr::Mul(vec![Expr::Sym(inv.symbol(i, j)?), r.clone()]))
                    })
                    .collect();
                if terms.is_empty() {
                    Expr::int(0)
                } else {
                    Expr::Add(terms)
                }
            })
            .collect();
        let det = Expr::Sym(inv.det);
        inverse_mass = Some(Rc::new(inv));
        (rows, det, "implicit: M(q) evaluated and factored M = L D L^T in straight-line code, W = M^-1 from the factors, q'' = W (Q - h); derivatives by dW/dq = -W (dM/dq) W")
    } else {
        let (rows, det) = solve_explicit(&w, &mass, &rhs)?;
        (
            rows,
            det,
            "explicit: adjugate over det M, one common denominator",
        )
    };
    for (i, row) in rows.into_iter().enumerate() {
        let name = m.syms[qd[i]].name.clone();
        m.dynamics.push(Named {
            name: name.clone(),
            expr: row,
            offset: energy_offset,
            line: m.src.loc(energy_offset).line,
            text: format!("row {} of M^-1 (Q - h)", i + 1),
        });
    }
    Ok(Plant {
        model: m,
        equations: Some(Equations {
            mass,
            h: h_expr,
            forces,
            det,
            actuated,
            inverse,
        }),
        inverse_mass,
    })
}

/// h_i = sum_jk (dM_ij/dq_k - dM_jk/dq_i / 2) q'_j q'_k + dV/dq_i + dD/dq'_i, as atoms.
fn coriolis_gravity_dissipation(
    w: &Work,
    m: &Model,
    mech: &crate::front::model::Mechanics,
    mass: &[Vec<Expr>],
) -> Result<Vec<Sym>, Failure> {
    let cas = w.cas;
    let (q, qd) = (&mech.coordinates, &mech.velocities);
    let n = q.len();
    let mass_atoms: Vec<Vec<Sym>> = mass
        .iter()
        .map(|r| r.iter().map(|e| w.atom(e)).collect())
        .collect::<Result<_, _>>()?;
    let half = w.atom(&Expr::Num(0.5, "1/2".to_string()))?;
    let vel: Vec<Sym> = qd
        .iter()
        .map(|&k| w.atom(&Expr::Sym(k)))
        .collect::<Result<_, _>>()?;
    let potential = match &mech.potential {
        Some(v) => {
            no_velocity(m, &v.expr, qd, "potential energy", v.offset)?;
            Some(w.atom(&v.expr)?)
        }
        None => None,
    };
    let dissipation = match &mech.dissipation {
        Some(d) => Some(w.atom(&d.expr)?),
        None => None,
    };
    // dM[i][j][k] = dM_ij / dq_k, each computed once.
    let dm: Vec<Vec<Vec<Sym>>> = mass_atoms
        .iter()
        .map(|r| {
            r.iter()
                .map(|a| q.iter().map(|&k| w.d(a, k)).collect())
                .collect()
        })
        .collect();
    let mut h = Vec::with_capacity(n);
    for i in 0..n {
        let mut acc = cas.int(0);
        for j in 0..n {
            for k in j..n {
                // The coefficient of q'_j q'_k, both orders at once and factored, so terms that cancel (dM_ij/dq_k against its mirror) do.
                let mut c = dm[i][j][k].clone() - &half * &dm[j][k][i];
                if k != j {
                    c += dm[i][k][j].clone() - &half * &dm[k][j][i];
                }
                let c = cas.factor(&cas.expand(&c));
                if !c.is_zero() {
                    acc += c * &vel[j] * &vel[k];
                }
            }
        }
        if let Some(v) = &potential {
            acc += w.d(v, q[i]);
        }
        if let Some(d) = &dissipation {
            acc += w.d(d, qd[i]);
        }
        h.push(acc);
    }
    Ok(h)
}

/// Most coordinates for which q'' is formed with the explicit adjugate by default (`inverse = "auto"`): the sizes measured in the
/// README ("Mechanical plants") make the implicit form the smaller one from four coordinates on.
pub(crate) const EXPLICIT_MAX: usize = 3;

/// W = M^-1 as symbols of the model (one per entry a <= b, and det M), appended to its symbol table.
fn implicit_inverse(m: &mut Model, mass: &[Vec<Expr>], q: &[SymId]) -> InverseMass {
    let n = mass.len();
    let mut symbols = vec![];
    let mut pairs = vec![];
    let add = |m: &mut Model, name: String, desc: String| {
        let k = SymId::new(m.syms.len());
        m.syms.push(crate::front::model::Symbol {
            name,
            kind: Kind::Implicit,
            desc,
            default: 0.0,
            line: 0,
        });
        k
    };
    let block = diagonal_blocks(mass);
    for a in 0..n {
        for b in a..n {
            if block[a] != block[b] {
                continue;
            }
            symbols.push(add(
                m,
                format!("Minv_{}_{}", a + 1, b + 1),
                format!("entry ({}, {}) of M(q)^-1", a + 1, b + 1),
            ));
            pairs.push((a, b));
        }
    }
    let det = add(
        m,
        "det_M".to_string(),
        "det M(q) (positive: M is positive definite)".to_string(),
    );
    InverseMass {
        mass: mass.to_vec(),
        symbols,
        pairs,
        coordinates: q.to_vec(),
        det,
        cache: Default::default(),
    }
}

/// The diagonal block of each coordinate: the connected components of M's structural nonzeros (coordinates a and b are coupled when
/// M_ab is not the literal 0). W = M^-1 has the same blocks, so its entries between two blocks are exactly zero.
fn diagonal_blocks(mass: &[Vec<Expr>]) -> Vec<usize> {
    let n = mass.len();
    let mut block: Vec<usize> = (0..n).collect();
    fn root(block: &mut [usize], mut i: usize) -> usize {
        while block[i] != i {
            block[i] = block[block[i]];
            i = block[i];
        }
        i
    }
    for a in 0..n {
        for b in a + 1..n {
            if !(mass[a][b].is_zero_literal() && mass[b][a].is_zero_literal()) {
                let (ra, rb) = (root(&mut block, a), root(&mut block, b));
                block[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    (0..n).map(|i| root(&mut block, i)).collect()
}

/// M from `mass_matrix` (checked symmetric and free of velocities) or as d2T/dq'2 of `kinetic` (checked to be a quadratic form).
fn mass_matrix(
    w: &Work,
    m: &Model,
    mech: &crate::front::model::Mechanics,
    points: &[Vec<f64>],
) -> Result<Vec<Vec<Expr>>, Failure> {
    let (q, qd) = (&mech.coordinates, &mech.velocities);
    let n = q.len();
    if let Some(rows) = &mech.mass_matrix {
        for (i, row) in rows.iter().enumerate() {
            for (j, e) in row.iter().enumerate() {
                no_velocity(m, &e.expr, qd, "mass matrix", e.offset)?;
                if j > i {
                    let diff = Expr::Add(vec![
                        e.expr.clone(),
                        Expr::Neg(Box::new(rows[j][i].expr.clone())),
                    ]);
                    if !vanishes(&diff, points) {
                        return Err(fail(e.offset, Problem::MassMatrixNotSymmetric { i, j }));
                    }
                }
            }
        }
        return Ok(rows
            .iter()
            .map(|r| r.iter().map(|e| e.expr.clone()).collect())
            .collect());
    }
    let Some(t) = &mech.kinetic else {
        return Err(fail(
            mech.offset,
            Problem::MechanicsIncomplete {
                detail: "no kinetic energy".to_string(),
            },
        ));
    };
    // T written from velocity components holds products of sines and cosines: its trigonometric normal form gives M with the identities
    // applied, as if written by hand (issue 34); T without such products is differentiated as written.
    let mass = match crate::expr::trig::mass_matrix(&t.expr, qd) {
        Some(mass) => mass,
        None => {
            let ta = w.atom(&t.expr)?;
            let grad: Vec<Sym> = qd.iter().map(|&k| w.d(&ta, k)).collect();
            let mut mass = vec![vec![Expr::int(0); n]; n];
            for i in 0..n {
                for j in i..n {
                    let e = w.expr(&w.d(&grad[i], qd[j]))?;
                    mass[i][j] = e.clone();
                    mass[j][i] = e;
                }
            }
            mass
        }
    };
    // T - q'^T M q' / 2 must vanish: no term of degree 0, 1 or 3 and more in the velocities.
    let mut terms = vec![t.expr.clone()];
    for i in 0..n {
        for j in 0..n {
            terms.push(Expr::Mul(vec![
                Expr::Num(-0.5, "-1/2".to_string()),
                mass[i][j].clone(),
                Expr::Sym(qd[i]),
                Expr::Sym(qd[j]),
            ]));
        }
    }
    let quadratic = vanishes(&Expr::Add(terms), points)
        && mass
            .iter()
            .flatten()
            .all(|e| no_velocity(m, e, qd, "", 0).is_ok());
    if !quadratic {
        let mut f = fail(t.offset, Problem::KineticNotQuadratic);
        f.notes.push("a mechanics spec needs T = q'^T M(q) q' / 2 with M free of velocities; give `mass_matrix` where T has other terms".to_string());
        return Err(f);
    }
    Ok(mass)
}

/// Refuses an expression that depends on a velocity.
fn no_velocity(
    m: &Model,
    e: &Expr,
    qd: &[SymId],
    what: &'static str,
    offset: usize,
) -> Result<(), Failure> {
    let mut used = vec![];
    e.symbols(&mut used);
    match qd.iter().find(|k| used.contains(k)) {
        Some(&k) => Err(fail(
            offset,
            Problem::DependsOnVelocity {
                what,
                velocity: m.sym_name(k).to_string(),
            },
        )),
        None => Ok(()),
    }
}

/// M must be positive definite at every probed configuration (a Cholesky factorisation exists).
fn positive_definite(
    m: &Model,
    mass: &[Vec<Expr>],
    q: &[SymId],
    offset: usize,
    points: &[Vec<f64>],
) -> Result<(), Failure> {
    let n = mass.len();
    let finite = |p: &Vec<f64>| mass.iter().flatten().all(|e| e.eval(p, None).is_finite());
    if !points.iter().any(finite) {
        let mut f = fail(
            offset,
            Problem::MassMatrixNotFinite {
                probes: points.len(),
            },
        );
        f.notes.push("the mechanics front end probes every coordinate and velocity uniformly in [-3, 3] with every parameter at its default; an expression such as sqrt(q - 5) is undefined at all of those points".to_string());
        return Err(f);
    }
    for p in points {
        let mm = nalgebra::DMatrix::from_fn(n, n, |i, j| mass[i][j].eval(p, None));
        if mm.iter().all(|v| v.is_finite()) && mm.clone().cholesky().is_none() {
            let at: Vec<String> = q
                .iter()
                .map(|&k| format!("{} = {:.3}", m.sym_name(k), p[k.index()]))
                .collect();
            let mut f = fail(offset, Problem::MassMatrixNotPositive { at: at.join(", ") });
            f.notes.push("with every parameter at its default; a kinetic energy is positive for every nonzero velocity".to_string());
            return Err(f);
        }
    }
    Ok(())
}

/// Every force affine in the inputs (d2Q/du2 = 0); returns the rank of dQ/du at a probed state.
fn affine_forces(
    w: &Work,
    m: &Model,
    forces: &[Option<Named>],
    points: &[Vec<f64>],
) -> Result<usize, Failure> {
    let mut b = nalgebra::DMatrix::zeros(forces.len(), m.inputs.len());
    for (i, f) in forces.iter().enumerate() {
        let Some(f) = f else { continue };
        let w = Work {
            cas: w.cas,
            offset: f.offset,
        };
        let a = w.atom(&f.expr)?;
        for (j, &u) in m.inputs.iter().enumerate() {
            let du = w.d(&a, u);
            let due = w.expr(&du)?;
            b[(i, j)] = due.eval(&points[0], None);
            for &u2 in &m.inputs {
                let second = w.expr(&w.d(&du, u2))?;
                if !second.is_zero_literal() && !vanishes(&second, points) {
                    return Err(fail(
                        f.offset,
                        Problem::NotAffine {
                            what: "force".to_string(),
                            name: f.name.clone(),
                            input: m.sym_name(u).to_string(),
                        },
                    ));
                }
            }
        }
    }
    Ok(b.rank(1e-9 * b.amax().max(f64::MIN_POSITIVE)))
}

/// q'' = adj(M) (Q - h) / det M, every row over the one determinant; also det M.
fn solve_explicit(
    w: &Work,
    mass: &[Vec<Expr>],
    rhs: &[Expr],
) -> Result<(Vec<Expr>, Expr), Failure> {
    let n = mass.len();
    let all: Vec<usize> = (0..n).collect();
    let mut memo = HashMap::new();
    let det = minor(mass, &all, &all, &mut memo);
    let det = w.expr(&w.atom(&det)?)?;
    let mut rows = Vec::with_capacity(n);
    for i in 0..n {
        let mut terms = vec![];
        for (j, r) in rhs.iter().enumerate() {
            if r.is_zero_literal() {
                continue;
            }
            // adj(M)_ij = (-1)^(i+j) det of M without row j and column i.
            let cof = if n == 1 {
                Expr::int(1)
            } else {
                let rows_k: Vec<usize> = all.iter().copied().filter(|&k| k != j).collect();
                let cols_k: Vec<usize> = all.iter().copied().filter(|&k| k != i).collect();
                minor(mass, &rows_k, &cols_k, &mut memo)
            };
            let term = Expr::Mul(vec![cof, r.clone()]);
            terms.push(if (i + j) % 2 == 1 {
                Expr::Neg(Box::new(term))
            } else {
                term
            });
        }
        let num = w.expr(&w.atom(&Expr::Add(terms))?)?;
        rows.push(if num.is_zero_literal() {
            num
        } else {
            Expr::Div(Box::new(num), Box::new(det.clone()))
        });
    }
    Ok((rows, det))
}

/// The determinant of M restricted to `rows` x `cols`, by expansion along the first row, each sub-minor computed once.
fn minor(
    mass: &[Vec<Expr>],
    rows: &[usize],
    cols: &[usize],
    memo: &mut HashMap<(Vec<usize>, Vec<usize>), Expr>,
) -> Expr {
    if rows.len() == 1 {
        return mass[rows[0]][cols[0]].clone();
    }
    let key = (rows.to_vec(), cols.to_vec());
    if let Some(e) = memo.get(&key) {
        return e.clone();
    }
    let mut terms = vec![];
    for (c, &col) in cols.iter().enumerate() {
        let a = &mass[rows[0]][col];
        if a.is_zero_literal() {
            continue;
        }
        let rest: Vec<usize> = cols.iter().copied().filter(|&k| k != col).collect();
        let t = Expr::Mul(vec![a.clone(), minor(mass, &rows[1..], &rest, memo)]);
        terms.push(if c % 2 == 1 {
            Expr::Neg(Box::new(t))
        } else {
            t
        });
    }
    let e = if terms.is_empty() {
        Expr::int(0)
    } else {
        Expr::Add(terms)
    };
    memo.insert(key, e.clone());
    e
}
