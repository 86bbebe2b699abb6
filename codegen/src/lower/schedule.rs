//! One function body as backend-neutral statements in evaluation order: the input loads, the lane sine/cosine group of the input
//! angles, sine/cosine pairs of computed arguments, and the shared values held in temporaries, with each output's earliest position.
//! Decided once here; each backend prints it ([`crate::backend::Printer`]), so the Rust and C outputs schedule alike by construction.

use crate::expr::{Func, SymId};
use crate::lower::dag::{Dag, Id, Node};

/// What a backend can execute, which decides the statements it is given.
#[derive(Clone, Copy)]
pub struct Target {
    /// The sines and cosines of the input angles from one call of the lane kernel (the f64 outputs: the kernel is f64).
    pub lane_sincos: bool,
    /// A sine and a cosine of one computed argument in one statement (Rust's `sin_cos`; C99 has no such function).
    pub sin_cos_pairs: bool,
}

/// How a value is referred to once it exists.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Name {
    /// An input symbol (a state, input, parameter, ...).
    Input(SymId),
    Const(f64),
    /// A shared value: `slot` counts every named value of the body (temporaries, sines and cosines), `nth` the temporaries alone.
    Temp {
        slot: usize,
        nth: usize,
    },
    /// The sine or cosine of a sine/cosine pair ([`Stmt::SinCos`]) or of a lane angle ([`Stmt::LaneSinCos`], its position `lane` in the call).
    Sin {
        slot: usize,
        lane: Option<usize>,
    },
    Cos {
        slot: usize,
        lane: Option<usize>,
    },
}

/// One input angle of the lane call: its node (an input), the sine and cosine nodes that use it (either may be unused), their slot.
#[derive(Clone, Debug)]
pub struct LaneAngle {
    pub arg: Id,
    pub input: SymId,
    pub sin: Option<Id>,
    pub cos: Option<Id>,
    pub slot: usize,
}

#[derive(Clone, Debug)]
pub enum Stmt {
    /// The body reads this input (in symbol order, before anything else).
    Load(SymId),
    /// The sines and cosines of these input angles, from one lane-kernel call (angles in order of first use, so that every function
    /// groups them alike and gets the same bits).
    LaneSinCos(Vec<LaneAngle>),
    /// The sine and cosine of one computed argument.
    SinCos {
        arg: Id,
        sin: Id,
        cos: Id,
        slot: usize,
    },
    /// A value used more than once, in a temporary.
    Let { node: Id, name: Name },
}

/// A body: its statements, the name of every node that has one once they ran, and for each root the number of statements after
/// which its operands exist (so a backend stores it there and temporaries die early).
pub struct Body {
    pub stmts: Vec<Stmt>,
    pub names: Vec<Option<Name>>,
    pub roots: Vec<Id>,
    pub ready: Vec<usize>,
}

impl Stmt {
    /// The nodes this statement names, and their names.
    pub(crate) fn defines(&self) -> Vec<(Id, Name)> {
        match self {
            Stmt::Load(_) => vec![],
            Stmt::LaneSinCos(angles) => angles
                .iter()
                .enumerate()
                .flat_map(|(i, a)| {
                    let s = a.sin.map(|s| {
                        (
                            s,
                            Name::Sin {
                                slot: a.slot,
                                lane: Some(i),
                            },
                        )
                    });
                    let c = a.cos.map(|c| {
                        (
                            c,
                            Name::Cos {
                                slot: a.slot,
                                lane: Some(i),
                            },
                        )
                    });
                    s.into_iter().chain(c)
                })
                .collect(),
            Stmt::SinCos { sin, cos, slot, .. } => vec![
                (
                    *sin,
                    Name::Sin {
                        slot: *slot,
                        lane: None,
                    },
                ),
                (
                    *cos,
                    Name::Cos {
                        slot: *slot,
                        lane: None,
                    },
                ),
            ],
            Stmt::Let { node, name } => vec![(*node, *name)],
        }
    }
}

/// The body computing `roots` for a backend that can execute `t`.
pub fn schedule(dag: &Dag, roots: &[Id], t: Target) -> Body {
    let (order, uses) = dag.evaluation_order(roots);
    let mut names: Vec<Option<Name>> = vec![None; dag.nodes.len()];
    let mut inputs: Vec<SymId> = vec![];
    for &id in &order {
        match dag.nodes[id] {
            Node::Var(k) => {
                names[id] = Some(Name::Input(k));
                inputs.push(k);
            }
            Node::Const(b) => names[id] = Some(Name::Const(f64::from_bits(b))),
            _ => {}
        }
    }
    inputs.sort_unstable();
    let mut stmts: Vec<Stmt> = inputs.into_iter().map(Stmt::Load).collect();
    let trig = trig_nodes(dag, &order);
    let mut slot = 0usize;
    if t.lane_sincos {
        if let Some(s) = lane_call(dag, &order, &trig, &mut slot) {
            name_all(&s, &mut names);
            stmts.push(s);
        }
    }
    let mut nth = 0usize;
    let mut done = vec![0usize; dag.nodes.len()];
    for (oi, &id) in order.iter().enumerate() {
        if oi > 0 {
            done[order[oi - 1]] = stmts.len();
        }
        if names[id].is_some() {
            continue;
        }
        if let (true, Node::Call(Func::Sin | Func::Cos, a)) = (t.sin_cos_pairs, &dag.nodes[id]) {
            if let Some(&(Some(sin), Some(cos))) = trig.get(a) {
                let s = Stmt::SinCos {
                    arg: *a,
                    sin,
                    cos,
                    slot,
                };
                slot += 1;
                name_all(&s, &mut names);
                stmts.push(s);
                continue;
            }
        }
        let shared = uses[id] > 1 || roots.iter().filter(|&&r| r == id).count() > 1;
        if shared {
            let s = Stmt::Let {
                node: id,
                name: Name::Temp { slot, nth },
            };
            slot += 1;
            nth += 1;
            name_all(&s, &mut names);
            stmts.push(s);
        }
    }
    if let Some(&last) = order.last() {
        done[last] = stmts.len();
    }
    let ready = roots.iter().map(|&r| done[r]).collect();
    Body {
        stmts,
        names,
        roots: roots.to_vec(),
        ready,
    }
}

fn name_all(s: &Stmt, names: &mut [Option<Name>]) {
    for (id, n) in s.defines() {
        names[id] = Some(n);
    }
}

/// The sine and cosine nodes of each argument.
fn trig_nodes(dag: &Dag, order: &[Id]) -> std::collections::HashMap<Id, (Option<Id>, Option<Id>)> {
    let mut trig: std::collections::HashMap<Id, (Option<Id>, Option<Id>)> = Default::default();
    for &id in order {
        if let Node::Call(f @ (Func::Sin | Func::Cos), a) = dag.nodes[id] {
            let e = trig.entry(a).or_default();
            if f == Func::Sin {
                e.0 = Some(id)
            } else {
                e.1 = Some(id)
            }
        }
    }
    trig
}

/// The lane call over the angles that are inputs, in order of first use (none without such angles); one slot per angle.
fn lane_call(
    dag: &Dag,
    order: &[Id],
    trig: &std::collections::HashMap<Id, (Option<Id>, Option<Id>)>,
    slot: &mut usize,
) -> Option<Stmt> {
    let mut angles: Vec<LaneAngle> = vec![];
    for &id in order {
        if let Node::Call(Func::Sin | Func::Cos, a) = dag.nodes[id] {
            if let Node::Var(k) = dag.nodes[a] {
                if !angles.iter().any(|x| x.arg == a) {
                    let (sin, cos) = trig[&a];
                    angles.push(LaneAngle {
                        arg: a,
                        input: k,
                        sin,
                        cos,
                        slot: 0,
                    });
                }
            }
        }
    }
    for a in &mut angles {
        a.slot = *slot;
        *slot += 1;
    }
    (!angles.is_empty()).then_some(Stmt::LaneSinCos(angles))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::parse;

    fn body(texts: &[&str], t: Target) -> (Dag, Body) {
        let lookup = |n: &str| ["x", "y", "k"].iter().position(|m| *m == n).map(SymId::new);
        let mut dag = Dag::default();
        let roots: Vec<Id> = texts
            .iter()
            .map(|s| dag.add_expr(&parse(s, &lookup, false).unwrap()))
            .collect();
        let b = schedule(&dag, &roots, t);
        (dag, b)
    }

    #[test]
    fn input_angles_share_one_lane_call_and_computed_ones_a_pair_after_the_loads() {
        let t = Target {
            lane_sincos: true,
            sin_cos_pairs: true,
        };
        let (dag, b) = body(&["sin(x)*cos(y) + cos(x)", "sin(x + y)*k + cos(x + y)"], t);
        // Loads first (in symbol order), then the one lane call over the input angles, in order of first use.
        assert!(
            matches!(b.stmts[..3], [Stmt::Load(a), Stmt::Load(c), Stmt::Load(d)] if (a.index(), c.index(), d.index()) == (0, 1, 2))
        );
        let Stmt::LaneSinCos(angles) = &b.stmts[3] else {
            panic!("{:?}", b.stmts[3])
        };
        assert_eq!(
            angles.iter().map(|a| a.input.index()).collect::<Vec<_>>(),
            [0, 1]
        );
        // y's sine is unused: its half of the lane is empty, not a value.
        assert!(angles[0].sin.is_some() && angles[0].cos.is_some() && angles[1].sin.is_none());
        // x + y is computed: its sine and cosine are one pair (the sum itself a temporary, as both read it).
        let pairs: Vec<&Stmt> = b
            .stmts
            .iter()
            .filter(|s| matches!(s, Stmt::SinCos { .. }))
            .collect();
        assert_eq!(pairs.len(), 1);
        let Stmt::SinCos { arg, .. } = pairs[0] else {
            unreachable!()
        };
        assert!(matches!(b.names[*arg], Some(Name::Temp { .. })));
        // Every node a statement defines is named, and each root is ready no earlier than the statements naming its operands.
        for (i, s) in b.stmts.iter().enumerate() {
            for (id, n) in s.defines() {
                assert_eq!(b.names[id], Some(n));
                for (r, &ready) in b.roots.iter().zip(&b.ready) {
                    if dag.evaluation_order(&[*r]).0.contains(&id) {
                        assert!(
                            ready > i,
                            "root {r} ready at {ready}, before statement {i} defining {id}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn without_lane_sincos_or_pairs_a_shared_sine_is_a_temporary() {
        let t = Target {
            lane_sincos: false,
            sin_cos_pairs: false,
        };
        let (_, b) = body(&["sin(x)*k + sin(x)", "cos(x)"], t);
        assert!(b
            .stmts
            .iter()
            .all(|s| !matches!(s, Stmt::LaneSinCos(_) | Stmt::SinCos { .. })));
        let lets: Vec<&Stmt> = b
            .stmts
            .iter()
            .filter(|s| matches!(s, Stmt::Let { .. }))
            .collect();
        assert_eq!(
            lets.len(),
            1,
            "sin(x) is used twice, everything else once: {:?}",
            b.stmts
        );
        assert!(matches!(
            lets[0],
            Stmt::Let {
                name: Name::Temp { nth: 0, .. },
                ..
            }
        ));
    }
}
