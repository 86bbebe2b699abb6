//! Sixth pipeline stage: the Rust tokens of one model module, one function per item kind of the [`Plan`]: dimension consts and names,
//! `Params`, the matrix functions, `b_beta`, the laws, the determinants, and (unless standalone) the [`feedlin_model::Model`] table,
//! where each item, its dispatch arm and its table entry are produced from the same plan entry.
//!
//! [`Options`] select the float type, standalone output (everything the laws need inside the file, no feedlin crate) and `no_std` (libm).
//!
//! A model with the two-stage kernels also gets `pub mod lanes` (`lane_module`): the functions its kernels call, emitted again with
//! every value a `feedlin_model::F2` (two runs' values in one register, each lane the f64 function's bits), for campaigns that step
//! two runs at once.

pub mod estimation;
pub mod extension;
pub mod kernels;
pub mod lanes;
pub mod lu;
pub mod render;

use crate::analysis::zero_dynamics::{Analysis, ZeroDynamics};
use crate::expr::ident::{ident, printable};
use crate::expr::pretty;
use crate::expr::{Func, SymId};
use crate::front::model::{Kind, Model, Symbol};
use crate::lower::dag::{Dag, Id, Node};
use crate::lower::frame::system_args;
use crate::lower::plan::{describe, Arg, Check, FnDef, Function, Item, Plan, System};
use crate::lower::schedule::{schedule, LaneAngle, Name, Stmt, Target};
use crate::lower::{Lowered, LoweredPlan};
use proc_macro2::{Ident, Literal, TokenStream};
use quote::{format_ident, quote};
mod solves;
use solves::*;
mod info;
pub(crate) use info::*;
mod table;
use table::*;
mod items;
use items::*;
mod two_lanes;
use two_lanes::*;

/// The float type of the emitted laws.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Float {
    #[default]
    F64,
    /// Single precision, for microcontrollers with a single-precision FPU; implies standalone output.
    F32,
}

impl std::str::FromStr for Float {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f64" => Ok(Float::F64),
            "f32" => Ok(Float::F32),
            _ => Err(format!("unknown float type `{s}` (expected f64 or f32)")),
        }
    }
}

/// What kind of module to emit.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Options {
    pub float: Float,
    /// Everything the laws need (the error type, the guarded solve) inside the file; no feedlin crate and no `Model` table.
    pub standalone: bool,
    /// Only `core` and `libm` (no `std::` paths, no inherent float methods that need std).
    pub no_std: bool,
    /// Derive serde's Serialize/Deserialize on `Params`: `Some("")` always, `Some(feature)` behind `cfg_attr(feature = ...)`.
    pub serde: Option<String>,
}

impl Options {
    /// True when the module carries its own error type and solve.
    pub(crate) fn self_contained(&self) -> bool {
        self.standalone || self.float == Float::F32
    }

    /// True for output meant to be vendored (standalone, f32 or no_std): the file is a module of its own (`mod NAME;`), so it carries
    /// its documentation and lint allowances as inner attributes, and the include file declares it with `#[path]` (an `include!`d
    /// file cannot hold inner attributes).
    pub(crate) fn own_module(&self) -> bool {
        self.self_contained() || self.no_std
    }
}

/// Everything the emitter produces for one model.
pub struct Emitted {
    pub tokens: TokenStream,
    /// Documentation of the module (goes on its `mod` item, since an included file cannot hold inner attributes; an own module also
    /// carries it inside, see [`Options::own_module`]).
    pub module_doc: String,
    /// True when the module implements `feedlin_model::Model` (has `MODEL`).
    pub has_model: bool,
    /// True when the tokens start with the module's inner attributes ([`Options::own_module`]).
    pub own_module: bool,
}

/// Doc attributes, one per line with a leading space, so they render as `/// line` comments.
pub fn docs(s: &str) -> TokenStream {
    let lines = doc_lines(s);
    quote!(#(#[doc = #lines])*)
}

/// The text of doc attributes: one per line, with a leading space.
fn doc_lines(s: &str) -> Vec<String> {
    // Control and bidi characters are escaped, so spec text cannot end a comment or reorder what a reviewer sees.
    printable(s, true)
        .lines()
        .map(|l| {
            if l.is_empty() {
                String::new()
            } else {
                format!(" {l}")
            }
        })
        .collect()
}

/// The inner attributes of a file that is a module of its own: its documentation (`//!`) and the lints that spec names and generated
/// bodies trip in a crate that vendors it as `mod NAME;` (under `-D warnings` too). Spec names keep their case (`Ix`, `M`), and a
/// firmware crate uses a few of the functions, so the rest must not be dead code to it; clippy's style lints do not fit generated code.
fn own_module_attributes(module_doc: &str) -> TokenStream {
    let lines = doc_lines(module_doc);
    quote! {
        #(#![doc = #lines])*
        #![allow(
            non_snake_case,
            dead_code,
            clippy::all,
            reason = "generated code: spec names keep their case, a crate uses some of the functions, long expressions"
        )]
    }
}

fn lit(v: f64) -> TokenStream {
    let l = Literal::f64_unsuffixed(v.abs());
    if v < 0.0 {
        quote!(-#l)
    } else {
        quote!(#l)
    }
}

/// The libm name of a function (f64; the f32 one adds `f`).
fn libm_base(f: Func) -> &'static str {
    match f {
        Func::Sin => "sin",
        Func::Cos => "cos",
        Func::Tan => "tan",
        Func::Exp => "exp",
        Func::Log => "log",
        Func::Sqrt => "sqrt",
        Func::Atan => "atan",
        Func::Sinh => "sinh",
        Func::Cosh => "cosh",
        Func::Tanh => "tanh",
    }
}

/// Emission context: the model's symbols and the options' tokens.
struct Cx<'a> {
    syms: &'a [Symbol],
    m: &'a Model,
    /// The state rates in `[states]` order (the symbols `b_dot` and `beta_dot` take x' through).
    xdot_syms: &'a [SymId],
    /// The functions' arguments, shapes and systems ([`crate::lower::frame`]) and the solves the laws call.
    frames: &'a crate::lower::frame::Frames,
    solves: &'a crate::lower::solve::Solves,
    /// `f64` or `f32`.
    ft: TokenStream,
    /// Path of nalgebra (the crate, or feedlin-model's re-export brought in by a `use`).
    na: TokenStream,
    /// Prefix of the error type and solve: `::feedlin_model::` or nothing (self-contained).
    iface: TokenStream,
    libm: bool,
    f32: bool,
    spec_path: &'a str,
    /// Set when a function calls `sincos_lanes`, so that the module gets the helper (codegen/src/backend/rust/lanes.rs).
    sincos_kernel_used: std::cell::Cell<bool>,
    /// Two-lane output (`pub mod lanes`, [`lane_module`]): every value an `F2`, vectors and matrices plain arrays, transcendental
    /// functions lane by lane with std's (so each lane has the f64 function's bits).
    two_lane: bool,
}

impl Cx<'_> {
    /// The f64 function a two-lane value maps lane by lane: `f64::STD` with std, `libm::LIBM` for no_std output.
    fn lane_fn(&self, std: &str, libm: &str) -> TokenStream {
        if self.libm {
            let f = format_ident!("{}", libm);
            quote!(libm::#f)
        } else {
            let f = format_ident!("{}", std);
            quote!(f64::#f)
        }
    }

    fn libm_name(&self, base: &str) -> Ident {
        format_ident!("{}{}", base, if self.f32 { "f" } else { "" })
    }

    /// `let (s, c) = ...` for a shared sine and cosine of a computed argument (or of any argument in f32).
    fn sin_cos(
        &self,
        sn: &Ident,
        cn: &Ident,
        dag: &Dag,
        a: Id,
        names: &[Option<TokenStream>],
    ) -> TokenStream {
        if self.libm && !self.two_lane {
            let arg = self.expr_of(dag, a, names, 0);
            let f = self.libm_name("sincos");
            quote!(let (#sn, #cn) = libm::#f(#arg);)
        } else if self.two_lane {
            let arg = self.expr_of(dag, a, names, 4);
            let f = self.lane_fn("sin_cos", "sincos");
            quote!(let (#sn, #cn) = #arg.map_pair(#f);)
        } else {
            let arg = self.expr_of(dag, a, names, 4);
            quote!(let (#sn, #cn) = #arg.sin_cos();)
        }
    }

    fn vector(&self, n: TokenStream) -> TokenStream {
        let (na, ft) = (&self.na, &self.ft);
        if self.two_lane {
            return quote!([#ft; #n]);
        }
        quote!(#na::SVector<#ft, #n>)
    }

    fn matrix(&self, r: usize, c: usize) -> TokenStream {
        let (na, ft) = (&self.na, &self.ft);
        let (r, c) = (Literal::usize_unsuffixed(r), Literal::usize_unsuffixed(c));
        if self.two_lane {
            return quote!([[#ft; #c]; #r]);
        }
        quote!(#na::SMatrix<#ft, #r, #c>)
    }

    /// Statements that compute `roots` into zero-initialised matrices of the given (rows, cols), row-major in root order, assigning each entry as soon as it is computed
    /// (entries that are the constant 0 are not assigned); and the matrices' names, in order.
    fn fill(
        &self,
        dag: &Dag,
        roots: &[Id],
        shapes: &[(usize, usize)],
    ) -> (TokenStream, Vec<TokenStream>) {
        let (mut decls, mut names, mut targets) = (vec![], vec![], vec![]);
        let mut at = 0;
        for (k, &(r, c)) in shapes.iter().enumerate() {
            let m = format_ident!("m{}", k);
            let ty = self.matrix(r, c);
            // An all-zero matrix (a structurally zero b_dot, say) is never assigned.
            let assigned = roots[at..at + r * c]
                .iter()
                .any(|&x| dag.constant(x) != Some(0.0));
            at += r * c;
            let zeros = if self.two_lane {
                let (ft, rl, cl) = (
                    &self.ft,
                    Literal::usize_unsuffixed(r),
                    Literal::usize_unsuffixed(c),
                );
                quote!([[#ft::ZERO; #cl]; #rl])
            } else {
                quote!(<#ty>::zeros())
            };
            decls.push(if assigned {
                quote!(let mut #m = #zeros;)
            } else {
                quote!(let #m = #zeros;)
            });
            names.push(quote!(#m));
            for i in 0..r {
                for j in 0..c {
                    let (il, jl) = (Literal::usize_unsuffixed(i), Literal::usize_unsuffixed(j));
                    targets.push(if self.two_lane {
                        quote!(#m[#il][#jl])
                    } else {
                        quote!(#m[(#il, #jl)])
                    });
                }
            }
        }
        let targets: Vec<Option<TokenStream>> = targets
            .into_iter()
            .zip(roots)
            .map(|(t, &r)| (dag.constant(r) != Some(0.0)).then_some(t))
            .collect();
        let body = self.lower_into(dag, roots, &targets);
        (quote!(#(#decls)* #body), names)
    }

    /// Typed parameters of a signature; unused ones get a leading underscore.
    fn params(&self, args: &[Arg], used: &[bool; 7]) -> Vec<TokenStream> {
        args.iter()
            .map(|&a| {
                let ty = match a {
                    Arg::X | Arg::Xdot => self.vector(quote!(NX)),
                    Arg::Xa => self.vector(quote!(NA)),
                    Arg::U => self.vector(quote!(NU)),
                    Arg::V => self.vector(quote!(NU)),
                    Arg::P | Arg::Out => quote!(Params),
                };
                let id = if used[a as usize] {
                    format_ident!("{}", a.name())
                } else {
                    format_ident!("_{}", a.name())
                };
                quote!(#id: &#ty)
            })
            .collect()
    }

    /// Arguments of a typed call from the slice-level `a: &Args` (lengths checked).
    fn slice_args(&self, args: &[Arg]) -> Vec<TokenStream> {
        args.iter()
            .map(|&a| {
                let n = match a {
                    Arg::X | Arg::Xdot => quote!(NX),
                    Arg::Xa => quote!(NA),
                    Arg::U | Arg::V => quote!(NU),
                    Arg::P | Arg::Out => return quote!(&params_from(a.p)?),
                };
                let arg = arg_tokens(a);
                quote!(&a.vector::<#n>(#arg)?)
            })
            .collect()
    }
}

impl Cx<'_> {
    /// Local variable bound to symbol k.
    fn local(&self, k: SymId) -> Ident {
        let s = &self.syms[k];
        if s.kind == Kind::StateRate {
            return format_ident!("xd_{}", self.m.sym_name(self.m.states[self.rate_index(k)]));
        }
        let prefix = match s.kind {
            Kind::Param => "p",
            Kind::State => "x",
            Kind::Input => "u",
            Kind::ActState => "a",
            _ => "w",
        };
        format_ident!("{}_{}", prefix, s.name)
    }

    /// Position of a state-rate symbol in x'.
    fn rate_index(&self, k: SymId) -> usize {
        self.xdot_syms
            .iter()
            .position(|&j| j == k)
            .expect("a state rate of this derivation")
    }

    fn binding(&self, k: SymId) -> TokenStream {
        let l = self.local(k);
        let s = &self.syms[k];
        if s.kind == Kind::StateRate {
            let i = Literal::usize_unsuffixed(self.rate_index(k));
            return quote!(let #l = xdot[#i];);
        }
        let pos = |list: &[SymId]| {
            Literal::usize_unsuffixed(list.iter().position(|&j| j == k).unwrap_or(0))
        };
        match s.kind {
            Kind::Param => {
                let f = ident(&s.name);
                quote!(let #l = p.#f;)
            }
            Kind::State => {
                let i = pos(&self.m.states);
                quote!(let #l = x[#i];)
            }
            Kind::Input => {
                let i = pos(&self.m.inputs);
                quote!(let #l = u[#i];)
            }
            Kind::ActState => {
                let i = pos(&self.m.act_states);
                quote!(let #l = xa[#i];)
            }
            _ => {
                let i = pos(&self.m.act_inputs);
                quote!(let #l = ua[#i];)
            }
        }
    }

    /// Statements computing the roots, and the expression of each root; nodes used more than once become `let` temporaries; in f64 the sin and
    /// cos of every input angle come from one `sincos_lanes` call after the loads ([`Cx::lanes_call`]), and sin/cos of one computed argument use one `sin_cos`.
    fn lower(&self, dag: &Dag, roots: &[Id]) -> (TokenStream, Vec<TokenStream>) {
        let (stmts, outs, _) = self.lower_stmts(dag, roots);
        (quote!(#(#stmts)*), outs)
    }

    /// Statements that compute the roots and assign root k to `targets[k]` (skipped where None) as soon as its operands exist, so temporaries die early
    /// instead of all living until one final matrix literal (on the tri-rotor's full b_f, beta_f that literal kept hundreds of values live and the compiler spilled them).
    fn lower_into(&self, dag: &Dag, roots: &[Id], targets: &[Option<TokenStream>]) -> TokenStream {
        let (stmts, outs, ready) = self.lower_stmts(dag, roots);
        let mut after: Vec<Vec<TokenStream>> = vec![vec![]; stmts.len() + 1];
        for (((t, o), &r), &root) in targets.iter().zip(outs).zip(&ready).zip(roots) {
            if let Some(t) = t {
                // A constant entry is an f64 literal; a lane entry holds it in both lanes.
                let o = if self.two_lane && dag.constant(root).is_some() {
                    let ft = &self.ft;
                    quote!(#ft::splat(#o))
                } else {
                    o
                };
                after[r].push(quote!(#t = #o;));
            }
        }
        let mut out = vec![];
        out.append(&mut after[0]);
        for (k, st) in stmts.into_iter().enumerate() {
            out.push(st);
            out.append(&mut after[k + 1]);
        }
        quote!(#(#out)*)
    }

    /// The statements of [`Cx::lower`], the root expressions, and for each root the number of statements after which its expression can be evaluated.
    fn lower_stmts(
        &self,
        dag: &Dag,
        roots: &[Id],
    ) -> (Vec<TokenStream>, Vec<TokenStream>, Vec<usize>) {
        let target = Target {
            lane_sincos: !self.f32,
            sin_cos_pairs: true,
        };
        let printed = crate::backend::print(self, dag, &schedule(dag, roots, target));
        (printed.stmts, printed.outs, printed.ready)
    }

    /// The `sincos_lanes` statement of a body's lane angles, its unused halves `_`.
    fn lanes_call(&self, angles: &[LaneAngle]) -> TokenStream {
        let (mut ss, mut cs, mut args) = (vec![], vec![], vec![]);
        for a in angles {
            let (sn, cn) = (format_ident!("s{}", a.slot), format_ident!("c{}", a.slot));
            ss.push(a.sin.map_or(quote!(_), |_| quote!(#sn)));
            cs.push(a.cos.map_or(quote!(_), |_| quote!(#cn)));
            let l = self.local(a.input);
            args.push(quote!(#l));
        }
        self.sincos_kernel_used.set(true);
        if self.two_lane {
            return lanes_sincos_f2(&ss, &cs, &args, &self.ft);
        }
        quote!(let ([#(#ss),*], [#(#cs),*]) = sincos_lanes([#(#args),*]);)
    }

    /// Tokens of a node, parenthesised when its precedence is below `min` (1 sum, 2 product, 3 unary, 4 method receiver).
    fn expr_of(&self, dag: &Dag, id: Id, names: &[Option<TokenStream>], min: u8) -> TokenStream {
        if let Some(n) = &names[id] {
            let negative_const = matches!(dag.nodes[id], Node::Const(b) if f64::from_bits(b) < 0.0);
            return if negative_const && min >= 3 {
                quote!((#n))
            } else {
                n.clone()
            };
        }
        let (ts, prec) = match &dag.nodes[id] {
            Node::Add(v) => {
                let mut it = v.iter();
                let first = it
                    .next()
                    .map(|&c| self.expr_of(dag, c, names, 1))
                    .unwrap_or_default();
                let mut acc = first;
                for &c in it {
                    if let (Node::Neg(inner), None) = (&dag.nodes[c], &names[c]) {
                        let e = self.expr_of(dag, *inner, names, 2);
                        acc = quote!(#acc - #e);
                    } else if let Some(k) = dag.constant(c).filter(|k| *k < 0.0) {
                        let e = lit(-k);
                        acc = quote!(#acc - #e);
                    } else {
                        let e = self.expr_of(dag, c, names, 2);
                        acc = quote!(#acc + #e);
                    }
                }
                (acc, 1)
            }
            Node::Mul(_) => (TokenStream::new(), 2),
            Node::Neg(a) => {
                let e = self.expr_of(dag, *a, names, 3);
                (quote!(-#e), 3)
            }
            Node::Div(a, b) => {
                let x = self.expr_of(dag, *a, names, 2);
                let y = self.expr_of(dag, *b, names, 3);
                (quote!(#x / #y), 2)
            }
            // Two lanes: the f64 output's function lane by lane (std's, or the libm crate's for no_std output).
            Node::Powf(a, b) if self.two_lane => {
                let x = self.expr_of(dag, *a, names, 4);
                let y = self.expr_of(dag, *b, names, 0);
                let (ft, f) = (&self.ft, self.lane_fn("powf", "pow"));
                (quote!(#x.zip_map(#ft::from(#y), #f)), 4)
            }
            Node::Call(Func::Sqrt, a) if self.two_lane => {
                let x = self.expr_of(dag, *a, names, 4);
                (quote!(#x.sqrt()), 4)
            }
            Node::Call(f, a) if self.two_lane => {
                let x = self.expr_of(dag, *a, names, 4);
                let f = self.lane_fn(f.name(), libm_base(*f));
                (quote!(#x.map(#f)), 4)
            }
            Node::Powf(a, b) if self.libm => {
                let x = self.expr_of(dag, *a, names, 0);
                let y = self.expr_of(dag, *b, names, 0);
                let f = self.libm_name("pow");
                (quote!(libm::#f(#x, #y)), 4)
            }
            Node::Powf(a, b) => {
                let x = self.expr_of(dag, *a, names, 4);
                let y = self.expr_of(dag, *b, names, 0);
                (quote!(#x.powf(#y)), 4)
            }
            Node::Call(f, a) if self.libm => {
                let x = self.expr_of(dag, *a, names, 0);
                let m = self.libm_name(libm_base(*f));
                (quote!(libm::#m(#x)), 4)
            }
            Node::Call(f, a) => {
                let x = self.expr_of(dag, *a, names, 4);
                let m = format_ident!("{}", f.name());
                (quote!(#x.#m()), 4)
            }
            Node::Var(_) | Node::Const(_) => unreachable!("leaves are always named"),
        };
        // Products are emitted with `*` between factors.
        let ts = if let Node::Mul(v) = &dag.nodes[id] {
            let parts: Vec<TokenStream> =
                v.iter().map(|&c| self.expr_of(dag, c, names, 3)).collect();
            let mut it = parts.into_iter();
            let mut acc = it.next().unwrap_or_default();
            for p in it {
                acc = quote!(#acc * #p);
            }
            acc
        } else {
            ts
        };
        if prec < min {
            quote!((#ts))
        } else {
            ts
        }
    }
}

/// The Rust spelling of a body: inputs bound to locals, temporaries `t<k>`, sine/cosine pairs `s<k>`, `c<k>`.
impl crate::backend::Printer for Cx<'_> {
    type Code = TokenStream;

    fn name(&self, n: Name) -> TokenStream {
        match n {
            Name::Input(k) => {
                let l = self.local(k);
                quote!(#l)
            }
            Name::Const(v) => lit(v),
            Name::Temp { slot, .. } => {
                let t = format_ident!("t{}", slot);
                quote!(#t)
            }
            Name::Sin { slot, .. } => {
                let s = format_ident!("s{}", slot);
                quote!(#s)
            }
            Name::Cos { slot, .. } => {
                let c = format_ident!("c{}", slot);
                quote!(#c)
            }
        }
    }

    fn stmt(&self, dag: &Dag, s: &Stmt, names: &[Option<TokenStream>]) -> TokenStream {
        match s {
            Stmt::Load(k) => self.binding(*k),
            Stmt::LaneSinCos(angles) => self.lanes_call(angles),
            Stmt::SinCos { arg, slot, .. } => {
                let (sn, cn) = (format_ident!("s{}", slot), format_ident!("c{}", slot));
                self.sin_cos(&sn, &cn, dag, *arg, names)
            }
            Stmt::Let { node, name } => {
                let t = self.name(*name);
                let e = self.expr_of(dag, *node, names, 0);
                quote!(let #t = #e;)
            }
        }
    }

    fn expr(&self, dag: &Dag, id: Id, names: &[Option<TokenStream>]) -> TokenStream {
        self.expr_of(dag, id, names, 0)
    }
}

/// The tokens of one plan item, from its lowered DAG (the laws, alpha and margins have none: they call the solves).
fn plan_item(cx: &Cx, item: &Item, l: Option<&Lowered>) -> TokenStream {
    match (item, l) {
        (Item::Matrix(f), Some(l)) => matrix_item(cx, f, l),
        (Item::BBeta(s), Some(l)) => b_beta_item(cx, *s, l),
        (Item::BBetaUDot, Some(l)) => b_beta_u_dot_item(cx, l),
        (Item::BBetaRates, Some(l)) => b_beta_rates_item(cx, l),
        (Item::ReferenceWithJacobian, Some(l)) => reference_with_jacobian_item(cx, l),
        (Item::BBetaLeft, Some(l)) => b_beta_left_item(cx, l),
        (Item::BLeftWDot, Some(l)) => b_left_w_dot_item(cx, l),
        (Item::Det(s), Some(l)) => det_item(cx, *s, l),
        (Item::FactorMargin(s), Some(l)) => factor_margin_item(cx, *s, l),
        (law, _) => law_item(cx, law),
    }
}

impl<'a> Cx<'a> {
    /// The emission context of one module with the given options.
    fn new(m: &'a Model, lowered: &'a LoweredPlan, spec_path: &'a str, opts: &Options) -> Cx<'a> {
        Cx {
            syms: &lowered.syms,
            m,
            xdot_syms: &lowered.xdot_syms,
            frames: &lowered.frames,
            solves: &lowered.solves,
            ft: if opts.float == Float::F32 {
                quote!(f32)
            } else {
                quote!(f64)
            },
            na: quote!(nalgebra),
            iface: if opts.self_contained() {
                quote!()
            } else {
                quote!(::feedlin_model::)
            },
            libm: opts.no_std,
            f32: opts.float == Float::F32,
            spec_path,
            sincos_kernel_used: Default::default(),
            two_lane: false,
        }
    }
}

/// Emits one model module from its plan.
pub fn emit(
    m: &Model,
    plan: &Plan,
    lowered: &LoweredPlan,
    zero_dynamics: &Analysis,
    spec_path: &str,
    spec_hash: &str,
    opts: &Options,
) -> Emitted {
    let self_contained = opts.self_contained();
    let cx = Cx::new(m, lowered, spec_path, opts);
    // Through feedlin-model's re-export, so a user crate needs no nalgebra dependency of its own (and cannot get a mismatched one).
    let mut items = if self_contained {
        vec![]
    } else {
        vec![quote!(
            use ::feedlin_model::nalgebra;
        )]
    };
    items.push(header_items(&cx, opts));
    if self_contained {
        items.push(support_items(&cx));
    }
    items.extend(
        lowered
            .items
            .iter()
            .map(|(item, l)| plan_item(&cx, item, l.as_ref())),
    );
    items.extend(solve_items(&cx, &lowered.solves));
    let kernels = if self_contained {
        None
    } else {
        kernel_spec(&cx, plan, &lowered.solves)
    };
    // Two-lane kernels where every solve they call unrolls (the actuator law's too: beyond MAX_UNROLLED inputs it is the interface's
    // generic solve, which has no lane version); without them a campaign runs one run at a time.
    let lanes = kernels
        .as_ref()
        .filter(|_| lowered.solves.two_lane_kernels(plan));
    if let Some(k) = &kernels {
        items.push(crate::backend::rust::kernels::items(k));
    }
    if let Some(k) = lanes {
        items.push(lane_module(&cx, lowered, k));
    }
    items.push(zero_dynamics_items(&cx, &zero_dynamics.plant));
    // After every lowered function (the zero dynamics' too): one private helper per module that uses it.
    if cx.sincos_kernel_used.get() {
        items.push(crate::backend::rust::lanes::helper_tokens(cx.libm));
    }
    let module_doc = module_doc(m, &lowered.frames, &zero_dynamics.plant, spec_path);
    let has_model = !self_contained;
    if has_model {
        items.push(model_impl(
            &cx,
            plan,
            &module_doc,
            spec_hash,
            (kernels.is_some(), lanes.is_some()),
        ));
    }
    let own_module = opts.own_module();
    let inner = if own_module {
        own_module_attributes(&module_doc)
    } else {
        quote!()
    };
    Emitted {
        tokens: quote!(#inner #(#items)*),
        module_doc,
        has_model,
        own_module,
    }
}
