//! Backends: each turns the lowered functions of a model into something that runs: the Rust module ([`rust`]), the C99 header and
//! source ([`c`]), and the instruction program the run-time evaluator interprets ([`program`], for specs loaded without compiling).

pub mod c;
pub mod program;
pub mod rust;

use crate::lower::dag::{Dag, Id};
use crate::lower::schedule::{Body, Name, Stmt};

/// What a backend implements to print a function body of the lowered program ([`crate::lower::schedule`]): one method per kind of
/// thing in it. The statements, their order, the temporaries and the sine/cosine groups are the program's; a printer only spells them.
pub trait Printer {
    type Code: Clone;
    /// How a named value is written where it is used.
    fn name(&self, n: Name) -> Self::Code;
    /// One statement; `names` holds the name of every value that exists before it.
    fn stmt(&self, dag: &Dag, s: &Stmt, names: &[Option<Self::Code>]) -> Self::Code;
    /// A node's value: its name if it has one, else its operation over its operands' names and expressions.
    fn expr(&self, dag: &Dag, id: Id, names: &[Option<Self::Code>]) -> Self::Code;
}

/// A printed body: one entry per statement of the [`Body`], each root's expression, and each root's earliest position.
pub struct Printed<C> {
    pub stmts: Vec<C>,
    pub outs: Vec<C>,
    pub ready: Vec<usize>,
}

/// Prints a body statement by statement, naming each value after the statement that defines it.
pub fn print<P: Printer>(p: &P, dag: &Dag, body: &Body) -> Printed<P::Code> {
    let mut names: Vec<Option<P::Code>> = body
        .names
        .iter()
        .map(|n| match n {
            Some(n @ (Name::Input(_) | Name::Const(_))) => Some(p.name(*n)),
            _ => None,
        })
        .collect();
    let mut stmts = Vec::with_capacity(body.stmts.len());
    for s in &body.stmts {
        stmts.push(p.stmt(dag, s, &names));
        for (id, n) in s.defines() {
            names[id] = Some(p.name(n));
        }
    }
    let outs = body.roots.iter().map(|&r| p.expr(dag, r, &names)).collect();
    Printed {
        stmts,
        outs,
        ready: body.ready.clone(),
    }
}
