//! Each function as its callers see it, decided once per plan for every backend: a table function's arguments with their lengths,
//! its output shape and its one-line description (the Rust `FnInfo`, the C `NAME_call` table, the evaluator's routines), and each
//! linearised system's sizes, guard, relative degrees and determinant texts (the law signatures, their docs and the model info).
//! Backends print frames; none works out a shape or a singular set from the derivation.

use crate::analysis::determinant::{det_text, singular_set, undefined_where};
use crate::front::model::Model;
use crate::lower::plan::{has_factor_margin, linearisation, state_args, Item, Plan};
use crate::symbolic::derive::Derivation;
use feedlin_model::{Arg, Function, System};

/// A function of the model's table.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub id: Function,
    /// The arguments in call order, each with the length it must have.
    pub args: Vec<(Arg, usize)>,
    /// Output shape (row-major in the table).
    pub rows: usize,
    pub cols: usize,
    /// What it computes, in one line (the table's `FnInfo::doc`).
    pub doc: String,
}

impl Frame {
    /// The arguments without their lengths.
    pub(crate) fn arg_list(&self) -> Vec<Arg> {
        self.args.iter().map(|&(a, _)| a).collect()
    }

    /// Output length.
    pub(crate) fn out_len(&self) -> usize {
        self.rows * self.cols
    }
}

/// One linearised system as its laws show it.
#[derive(Clone, Debug, PartialEq)]
pub struct SystemFrame {
    pub system: System,
    /// Rows of beta: entries of b and of the law's v.
    pub outputs: usize,
    /// Columns of beta: entries of u.
    pub inputs: usize,
    /// The arguments of its b_beta, alpha and margin (its states, then the parameters) with their lengths; the law also takes v.
    pub args: Vec<(Arg, usize)>,
    pub relative_degrees: Vec<usize>,
    pub zero_dynamics_dim: usize,
    /// Whether det beta has state-dependent factors with positive exponent, so the laws also check them ([`Item::FactorMargin`]).
    pub guarded: bool,
    /// Each factor the guard checks (printed 120 wide) with its typical size, in the order of the factor margin's results.
    pub guard_factors: Vec<(String, f64)>,
    /// det beta factored, where it is zero, and where beta is not finite, as the docs and the model info print them.
    pub det: String,
    pub singular_set: String,
    pub undefined_where: String,
}

/// The frames of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Frames {
    /// In table order (the plan's items that have an id).
    pub table: Vec<Frame>,
    /// In the plan's system order.
    pub systems: Vec<SystemFrame>,
    /// Whether the actuators have the classical law's c1 and c2, and a reference map (the two-stage law's).
    pub has_c1c2: bool,
    pub has_reference: bool,
    /// The states whose rates the plant's inputs enter, where beta = L K with K constant ([`crate::symbolic::derive::InputSplit`]).
    pub input_rows: Option<Vec<usize>>,
}

impl Frames {
    /// A planned system's frame.
    ///
    /// # Panics
    /// If the plan has no such system (backends only ask for the systems the plan lists).
    pub fn system(&self, s: System) -> &SystemFrame {
        self.systems
            .iter()
            .find(|f| f.system == s)
            .expect("frames exist for every planned system")
    }

    /// A system's frame, None where the model has no such system.
    pub fn get(&self, s: System) -> Option<&SystemFrame> {
        self.systems.iter().find(|f| f.system == s)
    }

    /// The table frame of a function.
    pub fn function(&self, id: Function) -> Option<&Frame> {
        self.table.iter().find(|f| f.id == id)
    }
}

/// The arguments of a system's b_beta, alpha and margin.
pub(crate) fn system_args(s: System) -> Vec<Arg> {
    let mut a = state_args(s);
    a.push(Arg::P);
    a
}

/// Every frame of a plan.
pub(crate) fn frames(m: &Model, d: &Derivation, plan: &Plan) -> Frames {
    let systems: Vec<SystemFrame> = plan
        .systems
        .iter()
        .map(|&s| system_frame(m, d, s))
        .collect();
    let table = plan
        .items
        .iter()
        .filter_map(|item| table_frame(m, &systems, item))
        .collect();
    let act = d.act.as_ref();
    Frames {
        table,
        systems,
        has_c1c2: act.is_some_and(|a| a.c1c2.is_some()),
        has_reference: act.is_some_and(|a| a.reference.is_some()),
        input_rows: d.plant_split.as_ref().map(|s| s.rows.clone()),
    }
}

fn system_frame(m: &Model, d: &Derivation, s: System) -> SystemFrame {
    let fl = linearisation(d, s).expect("planned systems exist");
    SystemFrame {
        system: s,
        outputs: fl.b.len(),
        inputs: fl.beta.first().map_or(0, |r| r.len()),
        args: system_args(s)
            .into_iter()
            .map(|a| (a, arg_len(m, a)))
            .collect(),
        relative_degrees: fl.r.clone(),
        zero_dynamics_dim: fl.zero_dynamics_dim(),
        guarded: has_factor_margin(d, s),
        guard_factors: fl
            .det
            .singular_factors()
            .map(|f| (crate::expr::pretty::pretty(&f.expr, &d.syms, 120), f.scale))
            .collect(),
        det: det_text(&fl.det, &d.syms),
        singular_set: singular_set(&fl.det, &d.syms),
        undefined_where: undefined_where(&fl.det, &d.syms),
    }
}

/// The length a model-sized argument must have (v's is its system's output count, [`SystemFrame::outputs`]).
pub(crate) fn arg_len(m: &Model, a: Arg) -> usize {
    match a {
        Arg::X | Arg::Xdot => m.states.len(),
        Arg::Xa => m.act_states.len(),
        Arg::U => m.inputs.len(),
        Arg::P => m.params.len(),
        Arg::V | Arg::Out => 0,
    }
}

/// A table item's frame; None for the typed-only fused functions.
fn table_frame(m: &Model, systems: &[SystemFrame], item: &Item) -> Option<Frame> {
    let id = item.id()?;
    let sys = |s: &System| {
        systems
            .iter()
            .find(|f| f.system == *s)
            .expect("laws exist for planned systems")
    };
    let (args, rows, cols, doc) = match item {
        Item::Matrix(f) => {
            let args = f.args.iter().map(|&a| (a, arg_len(m, a))).collect();
            (args, f.rows, f.cols, f.doc.clone())
        }
        Item::Law(s) => {
            let f = sys(s);
            let mut a = f.args.clone();
            a.push((Arg::V, f.outputs));
            let doc = "feedback-linearising law u = beta^-1 (v - b)".into();
            (a, f.inputs, 1, doc)
        }
        Item::Alpha(s) => {
            let f = sys(s);
            (f.args.clone(), f.inputs, 1, "alpha = -beta^-1 b".into())
        }
        Item::Margin(s) => {
            let doc = "scale-free singularity margin of beta".into();
            (sys(s).args.clone(), 1, 1, doc)
        }
        Item::Det(s) => {
            let what = match s {
                System::Plant => "plant",
                System::Full => "full system",
                System::Actuator => "actuator subsystem",
            };
            let doc = format!("determinant of the {what}'s decoupling matrix");
            (sys(s).args.clone(), 1, 1, doc)
        }
        _ => return None,
    };
    Some(Frame {
        id,
        args,
        rows,
        cols,
        doc,
    })
}
