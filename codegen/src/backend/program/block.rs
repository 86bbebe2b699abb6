//! The evaluator's straight-line code of one lowered DAG: one register per node in evaluation order, products and negations
//! used once fused into their users, then reordered into runs of one op and laid out so each instruction writes the next register.

use super::{leak, Cx};
use crate::expr::Func;
use crate::lower::dag::{Dag, Id, Node};
use feedlin_model::program::{Block, Instr, Load, Op, Run};

impl Cx<'_> {
    /// The straight-line code of a DAG's roots: constants in the first registers, then the loads, then one register per computed node
    /// in evaluation order. Sums and products are evaluated left to right as the Rust output writes them (a negated term of a sum is
    /// subtracted), and the sine and cosine of one argument come from one `sincos`.
    pub(super) fn block(&self, dag: &Dag, roots: &[Id]) -> Result<Block<'static>, String> {
        let (order, _) = dag.evaluation_order(roots);
        let nodes = &dag.nodes;
        let needed = needed(dag, &order, roots);
        let mut reg: Vec<Option<u32>> = vec![None; nodes.len()];
        let mut consts = vec![];
        for &id in &order {
            if let (true, Node::Const(b)) = (needed[id], &nodes[id]) {
                reg[id] = Some(consts.len() as u32);
                consts.push(f64::from_bits(*b));
            }
        }
        // 1 and -0, through which `fuse` writes sums, differences, products and negations as its fused ops.
        let mut constant =
            |v: f64| match consts.iter().position(|c: &f64| c.to_bits() == v.to_bits()) {
                Some(k) => k as u32,
                None => {
                    consts.push(v);
                    consts.len() as u32 - 1
                }
            };
        let units = Units {
            one: constant(1.0),
            minus_zero: constant(-0.0),
        };
        let mut next = consts.len() as u32;
        let mut loads = vec![];
        for &id in &order {
            if let (true, Node::Var(k)) = (needed[id], &nodes[id]) {
                let (arg, index) = self.load_of(*k)?;
                reg[id] = Some(next);
                loads.push(Load {
                    reg: next,
                    arg,
                    index: index as u32,
                });
                next += 1;
            }
        }
        // By argument, so that the interpreter looks each argument up once.
        loads.sort_by_key(|l| l.arg);
        // Sine and cosine nodes by argument, where both are needed.
        let mut pair: std::collections::HashMap<Id, (Option<Id>, Option<Id>)> = Default::default();
        for &id in &order {
            if let (true, Node::Call(f @ (Func::Sin | Func::Cos), a)) = (needed[id], &nodes[id]) {
                let e = pair.entry(*a).or_default();
                if *f == Func::Sin {
                    e.0 = Some(id);
                } else {
                    e.1 = Some(id);
                }
            }
        }
        let first = next;
        let mut e = Emit {
            reg,
            next,
            code: vec![],
        };
        for &id in &order {
            if needed[id] && e.reg[id].is_none() {
                e.node(nodes, id, &pair);
            }
        }
        let Emit { reg, next, code } = e;
        let outs = roots
            .iter()
            .map(|&r| reg[r].ok_or_else(|| "internal: a root without a register".to_string()))
            .collect::<Result<Vec<u32>, String>>()?;
        let code = fuse(&code, next as usize, &outs, units);
        let (code, runs) = in_runs(&code, next as usize);
        let (code, outs, registers) = layout(&code, &runs, first, &outs, next);
        Ok(Block {
            registers,
            consts: leak(consts),
            loads: leak(loads),
            first,
            code: leak(code),
            runs: leak(runs),
            outs: leak(outs),
        })
    }
}

/// An instruction before [`layout`]: every register written once (`dst`, and `b` as well for [`Op::SinCos`], its cosine).
#[derive(Clone, Copy, Debug)]
struct Ssa {
    op: Op,
    dst: u32,
    a: u32,
    b: u32,
    c: u32,
    d: u32,
}

impl Ssa {
    /// The same destination with another op and operands (`d` unused).
    fn with(&self, op: Op, a: u32, b: u32, c: u32) -> Ssa {
        Ssa {
            op,
            a,
            b,
            c,
            d: 0,
            ..*self
        }
    }

    /// The registers it reads.
    fn reads(&self) -> &'static [usize] {
        match self.op {
            Op::Dot | Op::DotSub => &[0, 1, 2, 3],
            Op::MulAdd | Op::MulSub | Op::MulRSub | Op::Mul3 => &[0, 1, 2],
            Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow | Op::NegMul => &[0, 1],
            _ => &[0],
        }
    }

    fn operand(&self, k: usize) -> u32 {
        [self.a, self.b, self.c, self.d][k]
    }
}

/// Folds each product or negation used exactly once (and not a result) into the instruction that uses it: a sum or difference of
/// two such products becomes one instruction ([`Op::Dot`]), a sum's product term a multiply-add, a product of a product a three-factor product, a negated product one instruction, a negation in a sum
/// a subtraction. Every fold computes the same value as the pair it replaces (see [`Op::MulAdd`] and [`Op::NegMul`]); on the
/// tri-rotor's b_beta it removes 30% of the instructions, and with them their stores and loads.
///
/// What remains of the plain sums, differences, products and negations is then written as the fused op of the same kind, through
/// the constant registers `units` (x + y = x * 1 + y, x * y = x * y + (-0), x - y = x - y * 1, -x = -(x * 1): the same values, bit
/// for bit, signed zeros included): fewer kinds of op make fewer, longer runs (the full system's b_beta: 27 runs instead of 60).
fn fuse(code: &[Ssa], registers: usize, outs: &[u32], units: Units) -> Vec<Ssa> {
    let uses = read_counts(code, registers, outs);
    let mut producer: Vec<Option<usize>> = vec![None; registers];
    let mut out: Vec<Option<Ssa>> = Vec::with_capacity(code.len());
    for i in code {
        // The operands of the instruction writing `r`, when `r` is read only here and that instruction is a plain `op`.
        let single = |r: u32, op: Op, out: &[Option<Ssa>]| -> Option<(usize, Ssa)> {
            if uses[r as usize] != 1 {
                return None;
            }
            let k = producer[r as usize]?;
            out[k].filter(|p| p.op == op).map(|p| (k, p))
        };
        let with = |op: Op, a: u32, b: u32, c: u32| i.with(op, a, b, c);
        // Both operands products used only here: one instruction for the sum or difference of the two.
        let both = |op: Op, out: &[Option<Ssa>]| -> Option<(Ssa, usize, usize)> {
            let (k, p) = single(i.a, Op::Mul, out)?;
            let (l, q) = single(i.b, Op::Mul, out)?;
            (k != l).then_some((
                Ssa {
                    op,
                    dst: i.dst,
                    a: p.a,
                    b: p.b,
                    c: q.a,
                    d: q.b,
                },
                k,
                l,
            ))
        };
        let dot = match i.op {
            Op::Add => both(Op::Dot, &out),
            Op::Sub => both(Op::DotSub, &out),
            _ => None,
        };
        if let Some((dot, k, l)) = dot {
            out[k] = None;
            out[l] = None;
            producer[i.dst as usize] = Some(out.len());
            out.push(Some(dot));
            continue;
        }
        let (x, y) = (i.a, i.b);
        let (fused, absorbed) = match i.op {
            Op::Add => {
                if let Some((k, p)) = single(y, Op::Mul, &out) {
                    (with(Op::MulAdd, p.a, p.b, x), Some(k))
                } else if let Some((k, p)) = single(x, Op::Mul, &out) {
                    (with(Op::MulAdd, p.a, p.b, y), Some(k))
                } else if let Some((k, p)) = single(x, Op::Neg, &out) {
                    (with(Op::Sub, y, p.a, 0), Some(k))
                } else {
                    (*i, None)
                }
            }
            Op::Sub => {
                if let Some((k, p)) = single(y, Op::Mul, &out) {
                    (with(Op::MulSub, p.a, p.b, x), Some(k))
                } else if let Some((k, p)) = single(x, Op::Mul, &out) {
                    (with(Op::MulRSub, p.a, p.b, y), Some(k))
                } else if let Some((k, p)) = single(y, Op::Neg, &out) {
                    (with(Op::Add, x, p.a, 0), Some(k))
                } else {
                    (*i, None)
                }
            }
            Op::Mul => {
                if let Some((k, p)) = single(x, Op::Mul, &out) {
                    (with(Op::Mul3, p.a, p.b, y), Some(k))
                } else if let Some((k, p)) = single(y, Op::Mul, &out) {
                    (with(Op::Mul3, p.a, p.b, x), Some(k))
                } else if let Some((k, p)) = single(x, Op::Neg, &out) {
                    (with(Op::NegMul, p.a, y, 0), Some(k))
                } else if let Some((k, p)) = single(y, Op::Neg, &out) {
                    (with(Op::NegMul, p.a, x, 0), Some(k))
                } else {
                    (*i, None)
                }
            }
            Op::Neg => match single(x, Op::Mul, &out) {
                Some((k, p)) => (with(Op::NegMul, p.a, p.b, 0), Some(k)),
                None => (*i, None),
            },
            _ => (*i, None),
        };
        if let Some(k) = absorbed {
            out[k] = None;
        }
        producer[i.dst as usize] = Some(out.len());
        out.push(Some(fused));
    }
    through_units(out.into_iter().flatten(), units)
}

/// What is left of plain sums, differences, products and negations, written as fused ops through the constants 1 and -0
/// (a + b = a * 1 + b, a * b = a * b + -0: exact), so that runs are fewer and longer.
fn through_units(code: impl Iterator<Item = Ssa>, units: Units) -> Vec<Ssa> {
    let Units { one, minus_zero } = units;
    code.map(|i| {
        let (op, a, b, c) = match i.op {
            Op::Add => (Op::MulAdd, i.a, one, i.b),
            Op::Mul => (Op::MulAdd, i.a, i.b, minus_zero),
            Op::Sub => (Op::MulSub, i.b, one, i.a),
            Op::Neg => (Op::NegMul, i.a, one, 0),
            _ => return i,
        };
        Ssa { op, a, b, c, ..i }
    })
    .collect()
}

/// The registers of the constants 1 and -0 in a block.
#[derive(Clone, Copy, Debug)]
struct Units {
    one: u32,
    minus_zero: u32,
}

/// Reorders straight-line code (every register written once) into as few runs of one op as its dependencies allow: greedily, the
/// op with the most ready instructions runs next, with every instruction of that op that becomes ready meanwhile. Values do not
/// change (each instruction still reads what it read), only the order of independent instructions.
fn in_runs(code: &[Ssa], registers: usize) -> (Vec<Ssa>, Vec<Run>) {
    let mut writer = vec![usize::MAX; registers];
    for (k, i) in code.iter().enumerate() {
        writer[i.dst as usize] = k;
        if i.op == Op::SinCos {
            writer[i.b as usize] = k;
        }
    }
    let mut waiting = vec![0usize; code.len()];
    let mut users: Vec<Vec<usize>> = vec![vec![]; code.len()];
    for (k, i) in code.iter().enumerate() {
        for &r in i.reads() {
            let w = writer[i.operand(r) as usize];
            if w != usize::MAX {
                waiting[k] += 1;
                users[w].push(k);
            }
        }
    }
    let kinds: Vec<Op> = {
        let mut v: Vec<Op> = vec![];
        for i in code {
            if !v.contains(&i.op) {
                v.push(i.op);
            }
        }
        v
    };
    let kind = |op: Op| kinds.iter().position(|&o| o == op).expect("listed");
    let mut ready: Vec<std::collections::VecDeque<usize>> = vec![Default::default(); kinds.len()];
    for (k, i) in code.iter().enumerate() {
        if waiting[k] == 0 {
            ready[kind(i.op)].push_back(k);
        }
    }
    let (mut out, mut runs) = (Vec::with_capacity(code.len()), vec![]);
    while out.len() < code.len() {
        let q = (0..kinds.len())
            .max_by_key(|&q| (ready[q].len(), usize::MAX - q))
            .expect("some op is ready");
        let mut len = 0u32;
        while let Some(k) = ready[q].pop_front() {
            out.push(code[k]);
            len += 1;
            for &u in &users[k] {
                waiting[u] -= 1;
                if waiting[u] == 0 {
                    ready[kind(code[u].op)].push_back(u);
                }
            }
        }
        runs.push(Run { op: kinds[q], len });
    }
    (out, runs)
}

/// The interpreter's form of scheduled code: each instruction writes the next registers from `first` on (so no destination is
/// stored or read). Returns the code, the results' registers and the register count.
fn layout(
    code: &[Ssa],
    runs: &[Run],
    first: u32,
    outs: &[u32],
    registers: u32,
) -> (Vec<Instr>, Vec<u32>, u32) {
    let mut map: Vec<u32> = (0..registers).collect();
    let mut next = first;
    let mut out = Vec::with_capacity(code.len());
    let mut at = 0;
    for run in runs {
        for i in &code[at..at + run.len as usize] {
            let mut ops = [0u32; 4];
            for &k in i.reads() {
                ops[k] = map[i.operand(k) as usize];
            }
            out.push(Instr {
                a: ops[0],
                b: ops[1],
                c: ops[2],
                d: ops[3],
            });
            map[i.dst as usize] = next;
            next += 1;
            if i.op == Op::SinCos {
                map[i.b as usize] = next;
                next += 1;
            }
        }
        at += run.len as usize;
    }
    let outs = outs.iter().map(|&o| map[o as usize]).collect();
    (out, outs, next)
}

/// The instructions of a block as they are emitted, before fusion and layout: each node's register, the next free one, the code.
struct Emit {
    reg: Vec<Option<u32>>,
    next: u32,
    code: Vec<Ssa>,
}

impl Emit {
    /// The instructions of node `id` (its children have registers), in a register of its own; a sine and a cosine of one argument
    /// that are both needed (`pair`) come from one `SinCos`.
    fn node(
        &mut self,
        nodes: &[Node],
        id: Id,
        pair: &std::collections::HashMap<Id, (Option<Id>, Option<Id>)>,
    ) {
        let reg = &mut self.reg;
        let r = |c: Id| reg[c].expect("children come first");
        let dst = self.next;
        self.next += 1;
        let ins = |op, a, b| Ssa {
            op,
            dst,
            a,
            b,
            c: 0,
            d: 0,
        };
        match &nodes[id] {
            Node::Add(v) | Node::Mul(v) if v.len() == 1 => {
                // A sum or product of one term is that term.
                self.next -= 1;
                reg[id] = reg[v[0]];
                return;
            }
            Node::Add(v) | Node::Mul(v) => {
                // Left to right, as the Rust output writes it; each partial result in a register of its own, so that every
                // register is written once and the scheduler below may reorder freely.
                let add = matches!(nodes[id], Node::Add(_));
                let term = |i: usize, c: Id| match nodes[c] {
                    Node::Neg(inner) if add && i > 0 => (Op::Sub, r(inner)),
                    _ => (if add { Op::Add } else { Op::Mul }, r(c)),
                };
                let mut acc = r(v[0]);
                for (i, &c) in v.iter().enumerate().skip(1) {
                    let (op, b) = term(i, c);
                    let d = if i + 1 == v.len() { dst } else { self.next };
                    if d == self.next {
                        self.next += 1;
                    }
                    self.code.push(Ssa {
                        op,
                        dst: d,
                        a: acc,
                        b,
                        c: 0,
                        d: 0,
                    });
                    acc = d;
                }
            }
            Node::Neg(a) => self.code.push(ins(Op::Neg, r(*a), 0)),
            Node::Div(a, b) => self.code.push(ins(Op::Div, r(*a), r(*b))),
            Node::Powf(a, b) => self.code.push(ins(Op::Pow, r(*a), r(*b))),
            Node::Call(f @ (Func::Sin | Func::Cos), a) => {
                if let Some(&(Some(s), Some(c))) = pair.get(a) {
                    let (sr, cr) = (dst, self.next);
                    self.next += 1;
                    self.code.push(Ssa {
                        op: Op::SinCos,
                        dst: sr,
                        a: r(*a),
                        b: cr,
                        c: 0,
                        d: 0,
                    });
                    reg[s] = Some(sr);
                    reg[c] = Some(cr);
                    return;
                }
                let op = if *f == Func::Sin { Op::Sin } else { Op::Cos };
                self.code.push(ins(op, r(*a), 0));
            }
            Node::Call(f, a) => {
                let op = match f {
                    Func::Tan => Op::Tan,
                    Func::Exp => Op::Exp,
                    Func::Log => Op::Log,
                    Func::Sqrt => Op::Sqrt,
                    Func::Atan => Op::Atan,
                    Func::Sinh => Op::Sinh,
                    Func::Cosh => Op::Cosh,
                    Func::Tanh => Op::Tanh,
                    Func::Sin | Func::Cos => unreachable!("handled above"),
                };
                self.code.push(ins(op, r(*a), 0));
            }
            Node::Var(_) | Node::Const(_) => unreachable!("leaves have registers"),
        }
        reg[id] = Some(dst);
    }
}

/// Which nodes need a value: a sum's negated term needs only the term it negates.
fn needed(dag: &Dag, order: &[Id], roots: &[Id]) -> Vec<bool> {
    let nodes = &dag.nodes;
    let mut needed = vec![false; nodes.len()];
    for &r in roots {
        needed[r] = true;
    }
    for &id in order.iter().rev() {
        if !needed[id] {
            continue;
        }
        match &nodes[id] {
            Node::Add(v) => {
                for (i, &c) in v.iter().enumerate() {
                    match nodes[c] {
                        Node::Neg(inner) if i > 0 => needed[inner] = true,
                        _ => needed[c] = true,
                    }
                }
            }
            _ => {
                for c in dag.children(id) {
                    needed[c] = true;
                }
            }
        }
    }
    needed
}

/// How often each register is read (an output counts as read twice, so it is never folded into its user).
fn read_counts(code: &[Ssa], registers: usize, outs: &[u32]) -> Vec<u32> {
    let mut uses = vec![0u32; registers];
    for i in code {
        for &k in i.reads() {
            uses[i.operand(k) as usize] += 1;
        }
    }
    for &o in outs {
        uses[o as usize] += 2;
    }
    uses
}
