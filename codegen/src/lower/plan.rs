//! Fourth pipeline stage: the plan of a model's generated code. It decides which functions a model gets (ids, arguments, shapes, docs,
//! expressions) and the finite-difference relations between them, as one typed list from which the emitter produces each item,
//! its dispatch arm and its table entry together.

use crate::expr::{Expr, SymId};
use crate::front::model::Model;
use crate::symbolic::derive::{Derivation, Det, Fl, Term};
pub use feedlin_model::{Along, Arg, Check, Function, System, Wrt};

/// One planned item of a model module.
pub enum Item {
    /// A function returning a matrix (row-major) of expressions.
    Matrix(FnDef),
    /// b and beta of one system evaluated together with shared subexpressions (typed only; the laws call it).
    BBeta(System),
    /// The plant's (b + beta u)' along a state velocity for a fixed u, b_dot + beta_dot u in one forward-mode pass (typed only; the two-stage law's u').
    BBetaUDot,
    /// The plant's b, beta, b' and beta' along x' = f + G d(x_a) in one function (models with actuators; typed only; the two-stage law).
    BBetaRates,
    /// The actuator reference map and its Jacobian in one function (models with a reference map; typed only).
    ReferenceWithJacobian,
    /// The plant's b and the left factor L of beta = L K where the inputs enter through a constant G ([`crate::symbolic::derive::InputSplit`]; models with
    /// the two-stage law; typed only: its kernels solve with L and K).
    BBetaLeft,
    /// (b + L w)' along a state velocity for a fixed w = K u (with [`Item::BBetaLeft`]; typed only: the kernels' u').
    BLeftWDot,
    /// The law u = beta^-1 (v - b) of one system.
    Law(System),
    /// alpha = -beta^-1 b of one system.
    Alpha(System),
    /// The singularity margin of one system's beta.
    Margin(System),
    /// det beta of one system from its factored form.
    Det(System),
    /// The smallest |factor| / scale over the state-dependent factors of det beta with positive exponent (typed only; systems that have such factors; the laws' guard).
    FactorMargin(System),
}

impl Item {
    /// The function id of an item that appears in the model's function table (all but the typed-only fused functions).
    pub fn id(&self) -> Option<Function> {
        Some(match self {
            Item::Matrix(f) => f.id,
            Item::BBeta(_)
            | Item::BBetaUDot
            | Item::BBetaRates
            | Item::ReferenceWithJacobian
            | Item::BBetaLeft
            | Item::BLeftWDot => return None,
            Item::FactorMargin(_) => return None,
            Item::Law(s) => Function::Law(*s),
            Item::Alpha(s) => Function::Alpha(*s),
            Item::Margin(s) => Function::SingularityMargin(*s),
            Item::Det(s) => Function::DetBeta(*s),
        })
    }
}

/// Everything a model module will contain, in order.
pub struct Plan {
    pub items: Vec<Item>,
    pub checks: Vec<Check>,
    /// The systems this model linearises (plant; full and actuator with actuators).
    pub systems: Vec<System>,
}

/// The linearisation of one system.
pub fn linearisation(d: &Derivation, s: System) -> Option<&Fl> {
    match s {
        System::Plant => Some(&d.plant),
        System::Full => d.act.as_ref().map(|a| &a.full),
        System::Actuator => d.act.as_ref().map(|a| &a.act),
    }
}

/// Words for a system in generated docs.
pub fn describe(s: System) -> &'static str {
    match s {
        System::Plant => "plant",
        System::Full => "full system (plant plus actuators)",
        System::Actuator => "actuator subsystem",
    }
}

/// The state arguments of a system's functions.
pub(crate) fn state_args(s: System) -> Vec<Arg> {
    match s {
        System::Plant => vec![Arg::X],
        System::Full => vec![Arg::X, Arg::Xa],
        System::Actuator => vec![Arg::Xa],
    }
}

/// Plans a model module: the matrix functions, then b_beta, law, alpha and margin per system, then the determinants.
pub(crate) fn plan(m: &Model, d: &Derivation) -> Plan {
    let (mut fns, mut checks) = matrix_functions(m, d);
    estimation_fns(m, d, &mut fns, &mut checks);
    let systems: Vec<System> = [System::Plant, System::Full, System::Actuator]
        .into_iter()
        .filter(|&s| linearisation(d, s).is_some())
        .collect();
    let mut items: Vec<Item> = fns.into_iter().map(Item::Matrix).collect();
    for &s in &systems {
        items.push(Item::BBeta(s));
        if s == System::Plant {
            items.push(Item::BBetaUDot);
            if let Some(a) = &d.act {
                items.push(Item::BBetaRates);
                if a.reference.is_some() {
                    items.push(Item::ReferenceWithJacobian);
                    if d.plant_split.is_some() {
                        items.extend([Item::BBetaLeft, Item::BLeftWDot]);
                    }
                }
            }
        }
        if has_factor_margin(d, s) {
            items.push(Item::FactorMargin(s));
        }
        items.extend([Item::Law(s), Item::Alpha(s), Item::Margin(s)]);
    }
    items.extend(systems.iter().map(|&s| Item::Det(s)));
    Plan {
        items,
        checks,
        systems,
    }
}

/// One generated function: a matrix (row-major) of expressions.
pub struct FnDef {
    pub id: Function,
    pub doc: String,
    pub args: Vec<Arg>,
    pub rows: usize,
    pub cols: usize,
    pub exprs: Vec<Expr>,
    pub row_names: Vec<String>,
    pub col_names: Vec<String>,
}

/// One finite-difference relation: `target[ti] = sum_l d source[si] / d wrt_l * along_l`.
pub(crate) type CheckDef = Check;

/// The matrix-valued functions of a model and their finite-difference relations: the plant's, then (with actuators) the actuators' and the full system's.
fn matrix_functions(m: &Model, d: &Derivation) -> (Vec<FnDef>, Vec<CheckDef>) {
    let mut fs = vec![];
    let mut ck = vec![];
    let n = Names::of(m);
    plant_functions(&mut fs, &mut ck, m, d, &n);
    if let Some(a) = &d.act {
        actuator_functions(&mut fs, &mut ck, m, a, &n);
    }
    (fs, ck)
}

/// Row and column names of a model's vectors, for documentation and `FnInfo`.
struct Names {
    states: Vec<String>,
    inputs: Vec<String>,
    outputs: Vec<String>,
    act_states: Vec<String>,
    act_inputs: Vec<String>,
    act_outputs: Vec<String>,
}

impl Names {
    fn of(m: &Model) -> Names {
        let names = |list: &[SymId]| {
            list.iter()
                .map(|&k| m.sym_name(k).to_string())
                .collect::<Vec<_>>()
        };
        Names {
            states: names(&m.states),
            inputs: names(&m.inputs),
            outputs: m.outputs.iter().map(|o| o.name.clone()).collect(),
            act_states: names(&m.act_states),
            act_inputs: names(&m.act_inputs),
            act_outputs: m
                .actuators
                .as_ref()
                .map(|x| x.outputs.iter().map(|o| o.name.clone()).collect())
                .unwrap_or_default(),
        }
    }
}

/// A function definition; `shape` is (rows, cols), `names` the row and column names.
fn def(
    id: Function,
    doc: &str,
    args: Vec<Arg>,
    shape: (usize, usize),
    exprs: Vec<Expr>,
    names: (&[String], &[String]),
) -> FnDef {
    FnDef {
        id,
        doc: doc.to_string(),
        args,
        rows: shape.0,
        cols: shape.1,
        exprs,
        row_names: names.0.to_vec(),
        col_names: names.1.to_vec(),
    }
}

fn exprs(v: &[Term]) -> Vec<Expr> {
    v.iter().map(|t| t.expr.clone()).collect()
}

/// A matrix stored by rows.
fn row_major(rows: &[Vec<Term>]) -> Vec<Expr> {
    rows.iter()
        .flat_map(|r| r.iter().map(|t| t.expr.clone()))
        .collect()
}

/// A matrix stored by columns (`cols[j][i]`), flattened row-major.
fn row_major_of_columns(cols: &[Vec<Term>], rows: usize) -> Vec<Expr> {
    (0..rows)
        .flat_map(|i| cols.iter().map(move |c| c[i].expr.clone()))
        .collect()
}

/// The relations of a Jacobian stored row-major: target[i * cols + j] = d source[i] / d wrt_j.
fn jacobian_checks(
    ck: &mut Vec<CheckDef>,
    (target, source): (Function, Function),
    rows: usize,
    cols: usize,
    wrt: Wrt,
) {
    for i in 0..rows {
        for j in 0..cols {
            ck.push(Check {
                target,
                target_idx: i * cols + j,
                source,
                source_idx: i,
                wrt,
                along: Along::Unit(j),
            });
        }
    }
}

/// f, G, x', h, the plant's T, b, beta, and b', beta' along a state velocity.
fn plant_functions(
    fs: &mut Vec<FnDef>,
    ck: &mut Vec<CheckDef>,
    m: &Model,
    d: &Derivation,
    n: &Names,
) {
    use Arg::*;
    let (nx, nu) = (m.states.len(), m.inputs.len());
    let none: &[String] = &[];
    fs.push(def(
        Function::F,
        "Drift f(x) of x' = f(x) + G(x) u.",
        vec![X, P],
        (nx, 1),
        exprs(&d.f),
        (&n.states, none),
    ));
    fs.push(def(
        Function::G,
        "Input matrix G(x) (column j multiplies input j).",
        vec![X, P],
        (nx, nu),
        row_major_of_columns(&d.g, nx),
        (&n.states, &n.inputs),
    ));
    let xdot: Vec<Expr> = (0..nx)
        .map(|i| {
            let mut ts = vec![d.f[i].expr.clone()];
            for (j, &u) in m.inputs.iter().enumerate() {
                if !d.g[j][i].expr.is_zero_literal() {
                    ts.push(Expr::Mul(vec![d.g[j][i].expr.clone(), Expr::Sym(u)]));
                }
            }
            Expr::Add(ts)
        })
        .collect();
    fs.push(def(
        Function::Xdot,
        "State derivative x' = f(x) + G(x) u.",
        vec![X, U, P],
        (nx, 1),
        xdot,
        (&n.states, none),
    ));
    jacobian_checks(ck, (Function::G, Function::Xdot), nx, nu, Wrt::U);
    fs.push(def(
        Function::H,
        "Outputs y = h(x).",
        vec![X, P],
        (nu, 1),
        exprs(&d.h),
        (&n.outputs, none),
    ));
    lin_fns(
        fs,
        ck,
        System::Plant,
        &d.plant,
        &n.outputs,
        &n.inputs,
        Wrt::X,
        [Function::F, Function::G],
        vec![X, P],
        "plant",
    );
    fs.push(def(Function::BDot, "Directional derivative of b along a state velocity: (db/dx) xdot. With xdot = x', this is b'.", vec![X, Xdot, P], (nu, 1), exprs(&d.b_dot), (&n.outputs, none)));
    fs.push(def(Function::BetaDot, "Directional derivative of beta along a state velocity: sum_k (dbeta/dx_k) xdot_k. With xdot = x', this is beta'.", vec![X, Xdot, P], (nu, nu), row_major(&d.beta_dot), (&n.outputs, &n.inputs)));
    // b' and beta' are checked as directional derivatives of b and beta along x'.
    for i in 0..nu {
        let along = |target, target_idx, source, source_idx| Check {
            target,
            target_idx,
            source,
            source_idx,
            wrt: Wrt::X,
            along: Along::Xdot,
        };
        ck.push(along(Function::BDot, i, Function::B(System::Plant), i));
        for j in 0..nu {
            ck.push(along(
                Function::BetaDot,
                i * nu + j,
                Function::Beta(System::Plant),
                i * nu + j,
            ));
        }
    }
}

/// The drive map, the actuators' f_a, G_a, N, the full system's F, G and linearisation, the actuator subsystem's, C1 and C2, and the reference map.
fn actuator_functions(
    fs: &mut Vec<FnDef>,
    ck: &mut Vec<CheckDef>,
    m: &Model,
    a: &crate::symbolic::derive::ActDerivation,
    n: &Names,
) {
    use Arg::*;
    let (nx, nu) = (m.states.len(), m.inputs.len());
    let (na, ma) = (m.act_states.len(), m.act_inputs.len());
    let none: &[String] = &[];
    fs.push(def(
        Function::Drive,
        "Drive map: plant inputs u = d(x_a) produced by the actuators.",
        vec![Xa, P],
        (nu, 1),
        exprs(&a.drive),
        (&n.inputs, none),
    ));
    fs.push(def(
        Function::Fa,
        "Actuator drift f_a(x_a) of x_a' = f_a(x_a) + G_a(x_a) u_a.",
        vec![Xa, P],
        (na, 1),
        exprs(&a.fa),
        (&n.act_states, none),
    ));
    fs.push(def(
        Function::Ga,
        "Actuator input matrix G_a(x_a).",
        vec![Xa, P],
        (na, ma),
        row_major_of_columns(&a.ga, na),
        (&n.act_states, &n.act_inputs),
    ));
    fs.push(def(
        Function::N,
        "N = d drive / d x_a (the paper's eq. 52 for the tri-rotor).",
        vec![Xa, P],
        (nu, na),
        row_major(&a.n),
        (&n.inputs, &n.act_states),
    ));
    jacobian_checks(ck, (Function::N, Function::Drive), nu, na, Wrt::Xa);
    let all_states: Vec<String> = n.states.iter().chain(&n.act_states).cloned().collect();
    fs.push(def(
        Function::BigF,
        "Drift of plant plus actuators, F(x, x_a) = [f(x) + G(x) d(x_a); f_a(x_a)].",
        vec![X, Xa, P],
        (nx + na, 1),
        exprs(&a.big_f),
        (&all_states, none),
    ));
    let big_g: Vec<Expr> = (0..nx + na)
        .flat_map(|i| (0..ma).map(move |j| (i, j)))
        .map(|(i, j)| {
            if i < nx {
                Expr::int(0)
            } else {
                a.ga[j][i - nx].expr.clone()
            }
        })
        .collect();
    fs.push(def(
        Function::BigG,
        "Input matrix of plant plus actuators, [0; G_a(x_a)].",
        vec![X, Xa, P],
        (nx + na, ma),
        big_g,
        (&all_states, &n.act_inputs),
    ));
    lin_fns(
        fs,
        ck,
        System::Full,
        &a.full,
        &n.outputs,
        &n.act_inputs,
        Wrt::XXa,
        [Function::BigF, Function::BigG],
        vec![X, Xa, P],
        "full system (plant plus actuators)",
    );
    lin_fns(
        fs,
        ck,
        System::Actuator,
        &a.act,
        &n.act_outputs,
        &n.act_inputs,
        Wrt::Xa,
        [Function::Fa, Function::Ga],
        vec![Xa, P],
        "actuator subsystem",
    );
    coupling_and_reference_functions(fs, ck, m, a, n);
}

/// C1 and C2 (when every full degree is the plant's plus one) and the reference map with its Jacobian (when the spec gives one).
fn coupling_and_reference_functions(
    fs: &mut Vec<FnDef>,
    ck: &mut Vec<CheckDef>,
    m: &Model,
    a: &crate::symbolic::derive::ActDerivation,
    n: &Names,
) {
    use Arg::*;
    let (nu, ma) = (m.inputs.len(), m.act_inputs.len());
    let none: &[String] = &[];
    if let Some((c1, c2)) = &a.c1c2 {
        fs.push(def(Function::C1, "C1(x, x_a) = (db/dx) G + sum_k (dbeta/dx_k) x'_k with x' = f + G d(x_a), so that b_f = C1 u + C2 (eqs. 49-51).", vec![X, Xa, P], (nu, nu), row_major(c1), (&n.outputs, &n.inputs)));
        fs.push(def(
            Function::C2,
            "C2(x, x_a) = (db/dx) f + beta N f_a (eqs. 49-51).",
            vec![X, Xa, P],
            (nu, 1),
            exprs(c2),
            (&n.outputs, none),
        ));
    }
    if let Some((r, j)) = &a.reference {
        fs.push(def(Function::Reference, "Reference map y_a,d = reference(u): the actuator outputs that produce plant input u (inverse of the drive map).", vec![U, P], (ma, 1), exprs(r), (&n.act_outputs, none)));
        fs.push(def(
            Function::ReferenceJacobian,
            "d reference / d u, for y_a,d' = (d reference / d u) u'.",
            vec![U, P],
            (ma, nu),
            row_major(j),
            (&n.act_outputs, &n.inputs),
        ));
        jacobian_checks(
            ck,
            (Function::ReferenceJacobian, Function::Reference),
            ma,
            nu,
            Wrt::U,
        );
    }
}

/// Functions of one linearisation: T, b, beta, and their finite-difference relations.
#[allow(
    clippy::too_many_arguments,
    reason = "one call per system, the pieces of that system"
)]
fn lin_fns(
    fs: &mut Vec<FnDef>,
    ck: &mut Vec<CheckDef>,
    system: System,
    fl: &crate::symbolic::derive::Fl,
    outn: &[String],
    inn: &[String],
    wrt: Wrt,
    fields: [Function; 2],
    args: Vec<Arg>,
    what: &str,
) {
    let mut t_exprs = vec![];
    let mut t_names = vec![];
    let mut row_of = vec![];
    for (i, levels) in fl.lie.iter().enumerate() {
        let mut rows = vec![];
        for (k, t) in levels.iter().enumerate() {
            rows.push(t_exprs.len());
            t_exprs.push(t.expr.clone());
            t_names.push(if k == 0 {
                outn[i].clone()
            } else {
                format!("L^{k} {}", outn[i])
            });
        }
        row_of.push(rows);
    }
    let m = fl.b.len();
    let (tname, bname, betaname) = (
        Function::T(system),
        Function::B(system),
        Function::Beta(system),
    );
    fs.push(FnDef {
        id: tname,
        doc: format!("Normal-form coordinates of the {what}: each output and its Lie derivatives L_F^k h_i, k < r_i (relative degrees {:?}).", fl.r),
        args: args.clone(),
        rows: t_exprs.len(),
        cols: 1,
        exprs: t_exprs,
        row_names: t_names,
        col_names: vec![],
    });
    fs.push(FnDef {
        id: bname,
        doc: format!("Drift b_i = L_F^(r_i) h_i of the {what}, so y^(r) = b + beta u."),
        args: args.clone(),
        rows: m,
        cols: 1,
        exprs: fl.b.iter().map(|t| t.expr.clone()).collect(),
        row_names: outn.to_vec(),
        col_names: vec![],
    });
    fs.push(FnDef {
        id: betaname,
        doc: format!("Decoupling matrix beta_ij = L_(G_j) L_F^(r_i - 1) h_i of the {what}."),
        args,
        rows: m,
        cols: inn.len(),
        exprs: fl
            .beta
            .iter()
            .flat_map(|r| r.iter().map(|t| t.expr.clone()))
            .collect(),
        row_names: outn.to_vec(),
        col_names: inn.to_vec(),
    });
    lie_checks(
        ck,
        [tname, bname, betaname],
        &row_of,
        inn.len(),
        wrt,
        fields,
    );
}

/// The finite-difference relations of one linearisation: each Lie derivative against the one before it along F, b against the
/// last coordinate along F, and beta's columns against it along G_j.
fn lie_checks(
    ck: &mut Vec<CheckDef>,
    [tname, bname, betaname]: [Function; 3],
    row_of: &[Vec<usize>],
    inputs: usize,
    wrt: Wrt,
    fields: [Function; 2],
) {
    for (i, rows) in row_of.iter().enumerate() {
        for w in rows.windows(2) {
            ck.push(Check {
                target: tname,
                target_idx: w[1],
                source: tname,
                source_idx: w[0],
                wrt,
                along: Along::Column(fields[0], 0),
            });
        }
        let last = *rows.last().unwrap_or(&0);
        ck.push(Check {
            target: bname,
            target_idx: i,
            source: tname,
            source_idx: last,
            wrt,
            along: Along::Column(fields[0], 0),
        });
        for j in 0..inputs {
            ck.push(Check {
                target: betaname,
                target_idx: i * inputs + j,
                source: tname,
                source_idx: last,
                wrt,
                along: Along::Column(fields[1], j),
            });
        }
    }
}

/// Product form of a factored determinant.
pub(crate) fn det_expr(det: &Det) -> Expr {
    let mut ts = vec![Expr::Num(det.coefficient, String::new())];
    for f in &det.factors {
        ts.push(Expr::Pow(
            Box::new(f.expr.clone()),
            Box::new(Expr::int(f.exponent)),
        ));
    }
    Expr::Mul(ts)
}

/// True when a system's det beta has a state-dependent factor with positive exponent, so its laws guard with [`Item::FactorMargin`].
pub(crate) fn has_factor_margin(d: &Derivation, s: System) -> bool {
    linearisation(d, s).is_some_and(|fl| fl.det.singular_factors().next().is_some())
}

/// The filter's three functions and their finite-difference relations (H against meas, A against xdot), appended to the plan's.
fn estimation_fns(m: &Model, d: &Derivation, fs: &mut Vec<FnDef>, ck: &mut Vec<Check>) {
    let (Some(est), Some(x)) = (&m.estimation, &d.estimation) else {
        return;
    };
    let states: Vec<String> = m
        .states
        .iter()
        .map(|&k| m.sym_name(k).to_string())
        .collect();
    let names: Vec<String> = est.measurements.iter().map(|s| s.name.clone()).collect();
    let (nx, nm) = (states.len(), names.len());
    let flat = |rows: &[Vec<Term>]| -> Vec<Expr> {
        rows.iter().flatten().map(|t| t.expr.clone()).collect()
    };
    let def = |id,
               doc: &str,
               args: Vec<Arg>,
               rows,
               cols,
               exprs,
               row_names: &[String],
               col_names: &[String]| FnDef {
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
    for (target, source, rows) in [
        (Function::MeasJacobian, Function::Meas, nm),
        (Function::XdotJacobian, Function::Xdot, nx),
    ] {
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
