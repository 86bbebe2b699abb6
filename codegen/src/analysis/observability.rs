//! Local observability of the linearisation (A, H) at the operating point, for the report: the rank of the observable subspace and
//! the unobservable directions named by state.

use crate::analysis::zero_dynamics::Analysis;
use crate::front::model::Kind;
use crate::symbolic::derive::Derivation;
use crate::symbolic::mechanics::Plant;
use serde_json::{json, Value as Json};

/// Local observability of the linearisation at the operating point (the report's).
#[derive(Clone, Debug)]
pub struct Observability {
    pub measurements: Vec<(String, f64)>,
    pub process_noise: Vec<(String, f64)>,
    /// The operating point: state (name, value), input, and why it is this one.
    pub state: Vec<(String, f64)>,
    pub input: Vec<f64>,
    pub chosen_because: String,
    /// Rank of the observability matrix [H; H A; ...; H A^(n-1)] and n.
    pub rank: usize,
    pub states: usize,
    /// An orthonormal basis of the unobservable subspace, each direction as (state name, component) with the negligible components left out.
    pub unobservable: Vec<Vec<(String, f64)>>,
}

/// Relative size below which a singular value counts as zero.
const RANK_TOL: f64 = 1e-9;

impl Observability {
    /// Observability at the zero-dynamics analysis's equilibrium where it found one, else at the scenario's trim (its initial state with
    /// `[scenario.trim]` applied) with the input that comes closest to rest there (least squares on f + G u); None without measurements.
    pub fn of(p: &Plant, d: &Derivation, zd: &Analysis) -> Option<Observability> {
        let m = &p.model;
        let (est, x) = (m.estimation.as_ref()?, d.estimation.as_ref()?);
        let names: Vec<String> = m
            .states
            .iter()
            .map(|&k| m.sym_name(k).to_string())
            .collect();
        let nx = m.states.len();
        let mut vals: Vec<f64> = d
            .syms
            .iter()
            .map(|s| {
                if s.kind == Kind::Param {
                    s.default
                } else {
                    0.0
                }
            })
            .collect();
        let (xs, us, because) = operating_point(p, d, &zd.plant, &mut vals);
        for (&k, &v) in m.states.iter().zip(&xs) {
            vals[k.index()] = v;
        }
        for (&k, &v) in m.inputs.iter().zip(&us) {
            vals[k.index()] = v;
        }
        let a = nalgebra::DMatrix::from_fn(nx, nx, |i, j| {
            x.xdot_jacobian[i][j].expr.eval(&vals, p.w())
        });
        let h = nalgebra::DMatrix::from_fn(x.meas.len(), nx, |i, j| {
            x.meas_jacobian[i][j].expr.eval(&vals, p.w())
        });
        let basis = unobservable_subspace(&a, &h);
        let unobservable = named_directions(&basis, &names);
        let finite = a.iter().chain(h.iter()).all(|v| v.is_finite());
        Some(Observability {
            measurements: est
                .measurements
                .iter()
                .map(|s| (s.name.clone(), s.sd))
                .collect(),
            process_noise: est
                .process_noise
                .iter()
                .map(|&(i, q)| (names[i].clone(), q))
                .collect(),
            state: names
                .iter()
                .cloned()
                .zip(xs.iter().map(|v| round(*v)))
                .collect(),
            input: us.iter().map(|v| round(*v)).collect(),
            chosen_because: if finite {
                because
            } else {
                format!("{because}; A or H is not finite there, so the rank is not meaningful")
            },
            rank: nx - unobservable.len(),
            states: nx,
            unobservable,
        })
    }

    pub fn text(&self) -> String {
        let point: Vec<String> = self
            .state
            .iter()
            .map(|(n, v)| format!("{n} = {v}"))
            .collect();
        let mut s = format!(
            "\nestimation ([measurements], extended Kalman filter)\n  measurements: {}\n  process noise: {}\n  local observability at {} (u = {:?}; {}):\n    rank of [H; H A; ...; H A^{}] = {} of {}",
            self.measurements.iter().map(|(n, sd)| format!("{n} (sd {sd})")).collect::<Vec<_>>().join(", "),
            if self.process_noise.is_empty() { "none".to_string() } else { self.process_noise.iter().map(|(n, q)| format!("{n} {q}")).collect::<Vec<_>>().join(", ") },
            point.join(", "),
            self.input,
            self.chosen_because,
            self.states.saturating_sub(1),
            self.rank,
            self.states
        );
        if self.unobservable.is_empty() {
            s.push_str(": locally observable\n");
        } else {
            s.push_str(": NOT locally observable; unobservable directions:\n");
            for dir in &self.unobservable {
                let parts: Vec<String> = dir.iter().map(|(n, c)| format!("{c} {n}")).collect();
                s.push_str(&format!("      {}\n", parts.join(" + ")));
            }
        }
        s
    }

    pub fn json(&self) -> Json {
        let map = |v: &[(String, f64)]| {
            v.iter()
                .map(|(n, x)| (n.clone(), json!(x)))
                .collect::<serde_json::Map<_, _>>()
        };
        json!({
            "measurements": self.measurements.iter().map(|(n, sd)| json!({"name": n, "sd": sd})).collect::<Vec<_>>(),
            "process_noise": map(&self.process_noise),
            "observability": {
                "rank": self.rank,
                "states": self.states,
                "observable": self.unobservable.is_empty(),
                "unobservable_directions": self.unobservable.iter().map(|d| map(d)).collect::<Vec<_>>(),
                "at": {"state": map(&self.state), "input": self.input, "chosen_because": self.chosen_because},
            },
        })
    }
}

/// Six significant digits, so the report does not carry rounding noise that differs between builds.
fn round(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { 0.0 } else { v };
    }
    let mag = 10f64.powi(5 - v.abs().log10().floor() as i32);
    let r = (v * mag).round() / mag;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// An orthonormal basis of the unobservable subspace of (A, H): the largest A-invariant subspace inside ker H, as the limit of
/// N_0 = ker H, N_(k+1) = {x in ker H : A x in N_k}. Each step stacks H with (I - V V^T) A (V a basis of N_k) and takes its kernel, so
/// no power of A is formed: [H; H A; ...; H A^(n-1)] would mix entries of sizes |A|^0 .. |A|^(n-1) and its numerical rank would depend
/// on units. Rows are scaled blockwise to unit norm before each kernel.
pub(crate) fn unobservable_subspace(
    a: &nalgebra::DMatrix<f64>,
    h: &nalgebra::DMatrix<f64>,
) -> Vec<nalgebra::DVector<f64>> {
    let n = a.nrows();
    let scaled = |m: nalgebra::DMatrix<f64>| {
        let s = m.norm();
        if s > 0.0 {
            m / s
        } else {
            m
        }
    };
    let hs = scaled(h.clone());
    let mut v = kernel(&hs, n);
    for _ in 0..n {
        if v.is_empty() {
            break;
        }
        let basis = nalgebra::DMatrix::from_columns(&v);
        let proj = nalgebra::DMatrix::identity(n, n) - &basis * basis.transpose();
        let stacked = {
            let pa = scaled(proj * a);
            let mut s = nalgebra::DMatrix::zeros(hs.nrows() + n, n);
            s.rows_mut(0, hs.nrows()).copy_from(&hs);
            s.rows_mut(hs.nrows(), n).copy_from(&pa);
            s
        };
        let next = kernel(&stacked, n);
        let done = next.len() == v.len();
        v = next;
        if done {
            break;
        }
    }
    v
}

/// An orthonormal basis of the kernel of `m` (n columns), from its SVD: right singular vectors whose singular value is below RANK_TOL
/// times the largest.
fn kernel(m: &nalgebra::DMatrix<f64>, n: usize) -> Vec<nalgebra::DVector<f64>> {
    if m.nrows() == 0 {
        return (0..n)
            .map(|i| nalgebra::DVector::from_fn(n, |k, _| f64::from(u8::from(k == i))))
            .collect();
    }
    // Pad to at least n rows so the SVD yields all n right singular vectors.
    let mut padded = nalgebra::DMatrix::zeros(m.nrows().max(n), n);
    padded.rows_mut(0, m.nrows()).copy_from(m);
    let svd = padded.svd(false, true);
    let vt = svd.v_t.expect("requested");
    let top = svd.singular_values.iter().fold(0.0f64, |s, &x| s.max(x));
    (0..n)
        .filter(|&i| svd.singular_values[i] <= RANK_TOL * top.max(f64::MIN_POSITIVE))
        .map(|i| vt.row(i).transpose())
        .collect()
}

/// Where observability is judged: the zero-dynamics analysis's equilibrium where it found one, else the scenario's trim with the input
/// closest to rest by least squares; the state, the input and why. `vals` holds the parameters on entry (states set on return).
fn operating_point(
    p: &Plant,
    d: &Derivation,
    zd: &crate::analysis::zero_dynamics::ZeroDynamics,
    vals: &mut [f64],
) -> (Vec<f64>, Vec<f64>, String) {
    let m = &p.model;
    let (nx, nu) = (m.states.len(), m.inputs.len());
    let chosen = zd.equilibrium.as_ref().and_then(|eq| {
        let v = zd.equilibria.iter().find(|e| &e.state == eq)?;
        Some((
            v.state.iter().map(|(_, x)| *x).collect::<Vec<_>>(),
            v.input.clone(),
        ))
    });
    match chosen {
        Some((xs, us)) if xs.len() == nx && us.len() == nu => (
            xs,
            us,
            format!(
                "the zero-dynamics analysis's equilibrium ({})",
                zd.chosen_because
            ),
        ),
        _ => {
            let sc = m.scenario.clone().unwrap_or_default();
            let mut xs = vec![0.0; nx];
            for &(i, v) in sc.initial.iter().chain(&sc.trim) {
                xs[i] = v;
            }
            for (&k, &v) in m.states.iter().zip(&xs) {
                vals[k.index()] = v;
            }
            let f =
                nalgebra::DVector::from_iterator(nx, d.f.iter().map(|t| t.expr.eval(&vals, p.w())));
            let g = nalgebra::DMatrix::from_fn(nx, nu, |i, j| d.g[j][i].expr.eval(&vals, p.w()));
            let us = g
                .clone()
                .svd(true, true)
                .solve(&(-&f), 1e-12)
                .map(|u| u.iter().copied().collect())
                .unwrap_or(vec![0.0; nu]);
            let residual = (&f + &g * nalgebra::DVector::from_vec(us.clone())).norm();
            let what = if m.scenario.as_ref().is_some_and(|s| !s.trim.is_empty()) {
                "the scenario's trim"
            } else {
                "the scenario's initial state"
            };
            let rest = if residual <= 1e-9 * f.norm().max(1.0) {
                "an equilibrium"
            } else {
                "not an equilibrium: the linearisation is along the trajectory there"
            };
            (xs, us, format!("{what}, with the input closest to rest by least squares on f + G u (|f + G u| = {residual:.1e}, {rest})"))
        }
    }
}

/// Each unobservable direction by state name, its sign fixed so the largest component is positive, components below 1 % of it left out
/// (rounding and near-zeros).
fn named_directions(basis: &[nalgebra::DVector<f64>], names: &[String]) -> Vec<Vec<(String, f64)>> {
    basis
        .iter()
        .map(|v| {
            let big = v.iter().fold(0.0f64, |s, c| s.max(c.abs()));
            let sign = v
                .iter()
                .find(|c| c.abs() == big)
                .map_or(1.0, |c| c.signum());
            names
                .iter()
                .zip(v.iter())
                .filter(|(_, c)| c.abs() > 0.01 * big)
                .map(|(n, c)| (n.clone(), round(sign * c)))
                .collect()
        })
        .collect()
}
