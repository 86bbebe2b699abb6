//! Estimation: the spec's `[measurements]` and `[process_noise]` (read, then resolved against the model), the extended Kalman
//! filter's generated functions (`meas` y_m = h_m(x), `meas_jacobian` H = dh_m/dx, `xdot_jacobian` A = d(f + G u)/dx, all
//! differentiated symbolically) and the report's local observability of the linearisation (A, H) at the operating point.
//!
//! Only models that declare `[measurements]` get any of this, so every other model's generated code is unchanged.

use crate::symbolic::derive::{Ctx, Derivation, Term};
use crate::error::{Diagnostic, Failure, Problem, SourceMap};
use crate::expr::{Expr, SymId};
use crate::symbolic::mechanics::Plant;
use crate::front::model::{Kind, Model};
use crate::lower::plan::{Along, Arg, Check, FnDef, Function, Wrt};
use crate::front::spec::{Entry, Value};
use serde_json::{json, Value as Json};
use toml_edit::Item;

/// `[measurements]` and `[process_noise]` as read (names resolved in the model stage).
#[derive(Clone, Debug, Default)]
pub struct RawEstimation {
    /// Offset of the `[measurements]` header, when the spec has one.
    pub measurements_offset: Option<usize>,
    pub measurements: Vec<RawMeasurement>,
    pub process_noise_offset: Option<usize>,
    /// STATE = Q, as entries (the value a number).
    pub process_noise: Vec<Entry>,
}

/// One `NAME = { expr = "EXPR", sd = SD }`.
#[derive(Clone, Debug)]
pub struct RawMeasurement {
    /// The expression as an entry named after the measurement (offsets point into the string, for parse errors).
    pub expr: Entry,
    pub sd: f64,
    pub sd_offset: usize,
}

/// Reads the top-level table `key` (`measurements` or `process_noise`) into `out`; shape errors are pushed to `errs`.
pub fn read(
    src: &SourceMap,
    key: &str,
    item: &Item,
    off: usize,
    errs: &mut Vec<Diagnostic>,
    out: &mut RawEstimation,
) {
    let Some(t) = item.as_table_like() else {
        errs.push(src.error(
            off,
            Problem::WrongType {
                entry: key.to_string(),
                expected: "a table",
            },
        ));
        return;
    };
    let measurements = key == "measurements";
    if measurements {
        out.measurements_offset = Some(off);
    } else {
        out.process_noise_offset = Some(off);
    }
    for (name, item) in t.iter() {
        let key_offset = t.key(name).and_then(|k| k.span()).map_or(off, |s| s.start);
        if !measurements {
            let v = item.as_value();
            let value_offset = v.and_then(|v| v.span()).map_or(key_offset, |s| s.start);
            let value = match v.and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64))) {
                Some(x) => Value::Num(x),
                None => Value::Other(v.map_or("a table", |v| v.type_name())),
            };
            out.process_noise.push(Entry {
                name: name.to_string(),
                key_offset,
                value,
                value_offset,
                exact_offsets: true,
            });
            continue;
        }
        match measurement(src, name, key_offset, item) {
            Some(m) => out.measurements.push(m),
            None => errs.push(
                src.error(key_offset, Problem::MeasurementShape { name: name.to_string() })
                    .with_note("for example `gyro_x = { expr = \"wx\", sd = 0.01 }` (sd in the expression's unit)"),
            ),
        }
    }
}

/// `{ expr = "EXPR", sd = SD }` (an inline table or a sub-table), or None for any other shape.
fn measurement(src: &SourceMap, name: &str, key_offset: usize, item: &Item) -> Option<RawMeasurement> {
    let t = item.as_table_like()?;
    if t.len() != 2 {
        return None;
    }
    let e = t.get("expr")?.as_value()?;
    let text = e.as_str()?;
    let span = e.span().unwrap_or(key_offset..key_offset);
    let raw = src.text.get(span.clone()).unwrap_or("");
    // A one-line basic or literal string whose content equals the source bytes: parse errors can point inside it.
    let quoted = raw.len() >= 2
        && (raw.starts_with('"') || raw.starts_with('\''))
        && !raw.starts_with("\"\"\"")
        && !raw.starts_with("'''");
    let exact = quoted && &raw[1..raw.len() - 1] == text;
    let sd = t.get("sd")?.as_value()?;
    let sd_offset = sd.span().map_or(key_offset, |s| s.start);
    let sd = sd.as_float().or_else(|| sd.as_integer().map(|i| i as f64))?;
    Some(RawMeasurement {
        expr: Entry {
            name: name.to_string(),
            key_offset,
            value: Value::Str(text.to_string()),
            value_offset: span.start + usize::from(quoted),
            exact_offsets: exact,
        },
        sd,
        sd_offset,
    })
}

/// One resolved sensor.
#[derive(Clone, Debug)]
pub struct Measurement {
    pub name: String,
    /// h_m with definitions substituted: states and parameters only.
    pub expr: Expr,
    pub sd: f64,
    /// The expression as written, for documentation and `feedlin_model::Measurement::expr`.
    pub text: String,
    pub offset: usize,
}

/// The resolved `[measurements]` and `[process_noise]` of a model.
#[derive(Clone, Debug)]
pub struct Estimation {
    pub measurements: Vec<Measurement>,
    /// (index in `[states]` order, q), in file order.
    pub process_noise: Vec<(usize, f64)>,
}

/// Resolves the raw tables against the model's symbols (the model stage); None without `[measurements]` or on an error (pushed to `b.errs`).
pub(crate) fn resolve(
    b: &mut crate::front::model::Builder<'_>,
    raw: &RawEstimation,
    states: &[SymId],
) -> Option<Estimation> {
    let Some(moff) = raw.measurements_offset else {
        if let Some(off) = raw.process_noise_offset {
            b.errs.push(b.src.error(
                off,
                Problem::EstimationIncomplete {
                    detail: "[process_noise] without [measurements]: the noise is for the estimator, which needs sensors".into(),
                },
            ));
        }
        return None;
    };
    if raw.measurements.is_empty() && raw.measurements_offset.is_some() {
        b.errs.push(b.src.error(
            moff,
            Problem::EstimationIncomplete {
                detail: "[measurements] declares no sensor".into(),
            },
        ));
    }
    let before = b.errs.len();
    let mut measurements = vec![];
    for rm in &raw.measurements {
        let e = &rm.expr;
        if !crate::expr::ident::is_name(&e.name) {
            b.errs.push(
                b.src
                    .error(e.key_offset, Problem::InvalidName { name: e.name.clone() })
                    .with_note("names are ASCII letters, digits and `_`, not starting with a digit"),
            );
            continue;
        }
        // Inputs parse, so that using one is the specific error below rather than an unknown symbol.
        let Some(n) = b.named(e, &[Kind::Param, Kind::State, Kind::Input, Kind::Def], "measurement") else {
            continue;
        };
        let mut used = vec![];
        n.expr.symbols(&mut used);
        if let Some(&u) = used.iter().find(|&&k| b.syms[k].kind == Kind::Input) {
            b.errs.push(
                b.src
                    .error(e.value_offset, Problem::MeasurementDependsOnInput { name: e.name.clone(), input: b.syms[u].name.clone() })
                    .with_note("the estimator predicts y from its state estimate alone (a feedthrough term would need the input at every update)"),
            );
            continue;
        }
        if !(rm.sd.is_finite() && rm.sd > 0.0) {
            b.errs.push(
                b.src
                    .error(rm.sd_offset, Problem::EstimationValue { name: e.name.clone(), what: "standard deviation", value: rm.sd })
                    .with_note("a sensor with zero noise makes the innovation covariance singular once the filter has converged on it"),
            );
            continue;
        }
        measurements.push(Measurement {
            name: n.name,
            expr: n.expr,
            sd: rm.sd,
            text: n.text,
            offset: e.key_offset,
        });
    }
    let mut process_noise = vec![];
    for e in &raw.process_noise {
        let Some(i) = states.iter().position(|&k| b.syms[k].name == e.name) else {
            let names: Vec<&str> = states.iter().map(|&k| b.syms[k].name.as_str()).collect();
            b.errs.push(
                b.src
                    .error(e.key_offset, Problem::ProcessNoiseNotState { name: e.name.clone() })
                    .with_note(format!("plant states: {}", names.join(", "))),
            );
            continue;
        };
        match e.value {
            Value::Num(q) if q.is_finite() && q >= 0.0 => process_noise.push((i, q)),
            Value::Num(q) => b.errs.push(b.src.error(
                e.value_offset,
                Problem::EstimationValue { name: e.name.clone(), what: "process-noise intensity", value: q },
            )),
            _ => b.errs.push(b.src.error(
                e.key_offset,
                Problem::WrongType { entry: format!("process_noise.{}", e.name), expected: "a number (intensity per sqrt(Hz))" },
            )),
        }
    }
    (b.errs.len() == before && !measurements.is_empty()).then_some(Estimation {
        measurements,
        process_noise,
    })
}

/// The symbolic pieces of the filter's functions.
#[derive(Clone, Debug)]
pub struct Derived {
    /// h_m, one per measurement.
    pub meas: Vec<Term>,
    /// `meas_jacobian[i][k]` = d h_i / d x_k.
    pub meas_jacobian: Vec<Vec<Term>>,
    /// `xdot_jacobian[i][k]` = d (f + G u)_i / d x_k, with u the input symbols.
    pub xdot_jacobian: Vec<Vec<Term>>,
}

/// Differentiates the measurements and x' = f + G u by every plant state (with an implicit M^-1, through W's own derivative, as b and
/// beta are); None for a model without measurements.
pub(crate) fn derive(
    c: &Ctx,
    m: &Model,
    f: &[Term],
    g: &[Vec<Term>],
) -> Result<Option<Derived>, Failure> {
    let Some(est) = &m.estimation else {
        return Ok(None);
    };
    let at = |offset: usize| move |problem: Problem| Failure { offset, problem, notes: vec![] };
    let meas = est
        .measurements
        .iter()
        .map(|s| c.term_of(&s.expr).map_err(at(s.offset)))
        .collect::<Result<Vec<_>, _>>()?;
    let jac = |rows: &[Term], offsets: &[usize]| -> Result<Vec<Vec<Term>>, Failure> {
        rows.iter()
            .zip(offsets)
            .map(|(r, &o)| m.states.iter().map(|&k| c.diff(r, k).map_err(at(o))).collect())
            .collect()
    };
    let offsets: Vec<usize> = est.measurements.iter().map(|s| s.offset).collect();
    let meas_jacobian = jac(&meas, &offsets)?;
    let u: Vec<Term> = m
        .inputs
        .iter()
        .map(|&k| c.term_of(&Expr::Sym(k)).map_err(at(0)))
        .collect::<Result<_, _>>()?;
    let xdot: Vec<Term> = (0..m.states.len())
        .map(|i| {
            let mut acc = f[i].atom.clone();
            for (j, uj) in u.iter().enumerate() {
                if !g[j][i].atom.is_zero() {
                    acc += &g[j][i].atom * &uj.atom;
                }
            }
            c.term_of(&c.cas.expr(&acc)?)
        })
        .collect::<Result<_, _>>()
        .map_err(at(0))?;
    let row_offsets: Vec<usize> = m.dynamics.iter().map(|d| d.offset).collect();
    let xdot_jacobian = jac(&xdot, &row_offsets)?;
    Ok(Some(Derived {
        meas,
        meas_jacobian,
        xdot_jacobian,
    }))
}

/// The filter's three functions and their finite-difference relations (H against meas, A against xdot), appended to the plan's.
pub fn plan(m: &Model, d: &Derivation, fs: &mut Vec<FnDef>, ck: &mut Vec<Check>) {
    let (Some(est), Some(x)) = (&m.estimation, &d.estimation) else {
        return;
    };
    let states: Vec<String> = m.states.iter().map(|&k| m.sym_name(k).to_string()).collect();
    let names: Vec<String> = est.measurements.iter().map(|s| s.name.clone()).collect();
    let (nx, nm) = (states.len(), names.len());
    let flat = |rows: &[Vec<Term>]| -> Vec<Expr> { rows.iter().flatten().map(|t| t.expr.clone()).collect() };
    let def = |id, doc: &str, args: Vec<Arg>, rows, cols, exprs, row_names: &[String], col_names: &[String]| FnDef {
        id,
        doc: doc.to_string(),
        args,
        rows,
        cols,
        exprs,
        row_names: row_names.to_vec(),
        col_names: col_names.to_vec(),
    };
    fs.push(def(
        Function::Meas,
        "Measurements y_m = h_m(x) of the spec's [measurements] (noise-free).",
        vec![Arg::X, Arg::P],
        nm,
        1,
        x.meas.iter().map(|t| t.expr.clone()).collect(),
        &names,
        &[],
    ));
    fs.push(def(
        Function::MeasJacobian,
        "H = d h_m / dx, the measurement Jacobian (one row per measurement, one column per state).",
        vec![Arg::X, Arg::P],
        nm,
        nx,
        flat(&x.meas_jacobian),
        &names,
        &states,
    ));
    fs.push(def(
        Function::XdotJacobian,
        "A = d(f + G u)/dx, the state Jacobian of the dynamics at (x, u).",
        vec![Arg::X, Arg::U, Arg::P],
        nx,
        nx,
        flat(&x.xdot_jacobian),
        &states,
        &states,
    ));
    for (target, source, rows) in [(Function::MeasJacobian, Function::Meas, nm), (Function::XdotJacobian, Function::Xdot, nx)] {
        for i in 0..rows {
            for j in 0..nx {
                ck.push(Check {
                    target,
                    target_idx: i * nx + j,
                    source,
                    source_idx: i,
                    wrt: Wrt::X,
                    along: Along::Unit(j),
                });
            }
        }
    }
}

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
    pub fn of(p: &Plant, d: &Derivation, zd: &crate::analysis::zero_dynamics::Analysis) -> Option<Observability> {
        let m = &p.model;
        let (est, x) = (m.estimation.as_ref()?, d.estimation.as_ref()?);
        let names: Vec<String> = m.states.iter().map(|&k| m.sym_name(k).to_string()).collect();
        let (nx, nu) = (m.states.len(), m.inputs.len());
        let mut vals: Vec<f64> = d.syms.iter().map(|s| if s.kind == Kind::Param { s.default } else { 0.0 }).collect();
        let zd = &zd.plant;
        let chosen = zd.equilibrium.as_ref().and_then(|eq| {
            let v = zd.equilibria.iter().find(|e| &e.state == eq)?;
            Some((v.state.iter().map(|(_, x)| *x).collect::<Vec<_>>(), v.input.clone()))
        });
        let (xs, us, because) = match chosen {
            Some((xs, us)) if xs.len() == nx && us.len() == nu => {
                (xs, us, format!("the zero-dynamics analysis's equilibrium ({})", zd.chosen_because))
            }
            _ => {
                let sc = m.scenario.clone().unwrap_or_default();
                let mut xs = vec![0.0; nx];
                for &(i, v) in sc.initial.iter().chain(&sc.trim) {
                    xs[i] = v;
                }
                for (&k, &v) in m.states.iter().zip(&xs) {
                    vals[k.index()] = v;
                }
                let f = nalgebra::DVector::from_iterator(nx, d.f.iter().map(|t| t.expr.eval(&vals, p.w())));
                let g = nalgebra::DMatrix::from_fn(nx, nu, |i, j| d.g[j][i].expr.eval(&vals, p.w()));
                let us = g.clone().svd(true, true).solve(&(-&f), 1e-12).map(|u| u.iter().copied().collect()).unwrap_or(vec![0.0; nu]);
                let residual = (&f + &g * nalgebra::DVector::from_vec(us.clone())).norm();
                let what = if m.scenario.as_ref().is_some_and(|s| !s.trim.is_empty()) { "the scenario's trim" } else { "the scenario's initial state" };
                let rest = if residual <= 1e-9 * f.norm().max(1.0) { "an equilibrium" } else { "not an equilibrium: the linearisation is along the trajectory there" };
                (xs, us, format!("{what}, with the input closest to rest by least squares on f + G u (|f + G u| = {residual:.1e}, {rest})"))
            }
        };
        for (&k, &v) in m.states.iter().zip(&xs) {
            vals[k.index()] = v;
        }
        for (&k, &v) in m.inputs.iter().zip(&us) {
            vals[k.index()] = v;
        }
        let a = nalgebra::DMatrix::from_fn(nx, nx, |i, j| x.xdot_jacobian[i][j].expr.eval(&vals, p.w()));
        let h = nalgebra::DMatrix::from_fn(x.meas.len(), nx, |i, j| x.meas_jacobian[i][j].expr.eval(&vals, p.w()));
        let basis = unobservable_subspace(&a, &h);
        let unobservable = basis
            .iter()
            .map(|v| {
                let big = v.iter().fold(0.0f64, |s, c| s.max(c.abs()));
                // Sign fixed so the largest component is positive; components below 1 % of it are left out (rounding and near-zeros).
                let sign = v.iter().find(|c| c.abs() == big).map_or(1.0, |c| c.signum());
                names
                    .iter()
                    .zip(v.iter())
                    .filter(|(_, c)| c.abs() > 0.01 * big)
                    .map(|(n, c)| (n.clone(), round(sign * c)))
                    .collect()
            })
            .collect::<Vec<_>>();
        let finite = a.iter().chain(h.iter()).all(|v| v.is_finite());
        Some(Observability {
            measurements: est.measurements.iter().map(|s| (s.name.clone(), s.sd)).collect(),
            process_noise: est.process_noise.iter().map(|&(i, q)| (names[i].clone(), q)).collect(),
            state: names.iter().cloned().zip(xs.iter().map(|v| round(*v))).collect(),
            input: us.iter().map(|v| round(*v)).collect(),
            chosen_because: if finite { because } else { format!("{because}; A or H is not finite there, so the rank is not meaningful") },
            rank: nx - unobservable.len(),
            states: nx,
            unobservable,
        })
    }

    pub fn text(&self) -> String {
        let point: Vec<String> = self.state.iter().map(|(n, v)| format!("{n} = {v}")).collect();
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
        let map = |v: &[(String, f64)]| v.iter().map(|(n, x)| (n.clone(), json!(x))).collect::<serde_json::Map<_, _>>();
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
    if r == 0.0 { 0.0 } else { r }
}

/// An orthonormal basis of the unobservable subspace of (A, H): the largest A-invariant subspace inside ker H, as the limit of
/// N_0 = ker H, N_(k+1) = {x in ker H : A x in N_k}. Each step stacks H with (I - V V^T) A (V a basis of N_k) and takes its kernel, so
/// no power of A is formed: [H; H A; ...; H A^(n-1)] would mix entries of sizes |A|^0 .. |A|^(n-1) and its numerical rank would depend
/// on units. Rows are scaled blockwise to unit norm before each kernel.
pub fn unobservable_subspace(a: &nalgebra::DMatrix<f64>, h: &nalgebra::DMatrix<f64>) -> Vec<nalgebra::DVector<f64>> {
    let n = a.nrows();
    let scaled = |m: nalgebra::DMatrix<f64>| {
        let s = m.norm();
        if s > 0.0 { m / s } else { m }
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
        return (0..n).map(|i| nalgebra::DVector::from_fn(n, |k, _| f64::from(u8::from(k == i)))).collect();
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

/// The `feedlin_model::Model::estimation` method of a model with measurements (nothing for the others, whose code stays as it was).
pub fn model_method(m: &Model) -> proc_macro2::TokenStream {
    use proc_macro2::Literal;
    use quote::quote;
    let Some(est) = &m.estimation else {
        return quote!();
    };
    let sensors = est.measurements.iter().map(|s| {
        let (name, expr, sd) = (&s.name, &s.text, Literal::f64_suffixed(s.sd));
        quote!(::feedlin_model::Measurement { name: #name, expr: #expr, sd: #sd })
    });
    let noise = est.process_noise.iter().map(|&(i, q)| {
        let (i, q) = (Literal::usize_unsuffixed(i), Literal::f64_suffixed(q));
        quote!((#i, #q))
    });
    quote! {
        fn estimation(&self) -> Option<&'static ::feedlin_model::Estimation> {
            static ESTIMATION: ::feedlin_model::Estimation = ::feedlin_model::Estimation {
                measurements: &[#(#sensors),*],
                process_noise: &[#(#noise),*],
            };
            Some(&ESTIMATION)
        }
    }
}
