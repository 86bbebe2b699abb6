//! The loaded plants' native code (feedlin-jit, Cranelift) computes exactly what feedlin-model's interpreter computes: every
//! op on random operands, and every table function and extra routine of every bundled model at random states, bit for bit,
//! with the same errors; a block it cannot compile is left to the interpreter, and `FEEDLIN_JIT=0` keeps the interpreter.
//! Run with `--test-threads=1` (the generator's symbolica runs unlicensed: one thread).

use feedlin::loaded;
use feedlin::verify::{Rng, Sample};
use feedlin::{Arg, Args, LawError, Model, MODELS};
use feedlin_model::program::{
    Block, Body, Instr, Load, NativeRoutine, Op, Program, Routine, Run, NATIVE_ARGS,
};
use std::path::Path;

/// Every op (the match fails to compile when an op is added, so that it is added here too).
const OPS: [Op; 24] = {
    const fn every(op: Op) -> Op {
        match op {
            Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Pow
            | Op::Sin
            | Op::Cos
            | Op::SinCos
            | Op::Tan
            | Op::Exp
            | Op::Log
            | Op::Sqrt
            | Op::Atan
            | Op::Sinh
            | Op::Cosh
            | Op::Tanh
            | Op::MulAdd
            | Op::MulSub
            | Op::MulRSub
            | Op::Mul3
            | Op::NegMul
            | Op::Dot
            | Op::DotSub => op,
        }
    }
    [
        every(Op::Add),
        Op::Sub,
        Op::Mul,
        Op::Div,
        Op::Neg,
        Op::Pow,
        Op::Sin,
        Op::Cos,
        Op::SinCos,
        Op::Tan,
        Op::Exp,
        Op::Log,
        Op::Sqrt,
        Op::Atan,
        Op::Sinh,
        Op::Cosh,
        Op::Tanh,
        Op::MulAdd,
        Op::MulSub,
        Op::MulRSub,
        Op::Mul3,
        Op::NegMul,
        Op::Dot,
        Op::DotSub,
    ]
};

/// A routine's result as comparable bits: the output's bits, or the error (Debug prints an f64's exact value). Every NaN is
/// one value here: which operand's NaN an IEEE operation on two NaNs returns (so its sign and payload) depends on the operand
/// order the compiler picked for a commutative op, which neither rustc nor Cranelift promises.
fn outcome(r: Result<(), LawError>, out: &[f64]) -> Result<Vec<u64>, String> {
    r.map(|()| {
        out.iter()
            .map(|v| if v.is_nan() { f64::NAN } else { *v }.to_bits())
            .collect()
    })
    .map_err(|e| format!("{e:?}"))
}

/// Runs routine `k` of [`Program::all_routines`] (the table's, then the extra ones).
fn call(p: &Program<'_>, k: usize, a: &Args<'_>, out: &mut [f64]) -> Result<(), LawError> {
    let mut regs = vec![f64::NAN; p.registers()];
    let table = p.routines().len();
    if k < table {
        p.call(k, a, out, &mut regs)
    } else {
        p.call_extra(k - table, a, out, &mut regs)
    }
}

/// Blocks a program has (one per Eval, one or two per solve).
fn blocks(p: &Program<'_>) -> usize {
    p.all_routines()
        .map(|r| match &r.body {
            Body::Eval(_) => 1,
            Body::Solve { factors, .. } => 1 + factors.is_some() as usize,
        })
        .sum()
}

#[test]
fn every_op_runs_natively_to_the_interpreters_bits() {
    // Registers 0-2 constants, 3-6 x[0..4], then runs of five of every op (twice over, in shuffled operand order), each
    // instruction reading random earlier registers, so results feed later ops; every register is a result.
    let mut rng = Rng(11);
    let consts = [0.25, -1.5, 2.0];
    let loads: Vec<Load> = (0..4)
        .map(|i| Load {
            reg: 3 + i,
            arg: Arg::X,
            index: i,
        })
        .collect();
    let (mut code, mut runs) = (vec![], vec![]);
    let mut next = 7u32;
    for op in OPS.iter().chain(OPS.iter().rev()) {
        for _ in 0..5 {
            let mut pick = || (rng.uniform() * next as f64) as u32;
            code.push(Instr {
                a: pick(),
                b: pick(),
                c: pick(),
                d: pick(),
            });
            next += op.writes();
        }
        runs.push(Run { op: *op, len: 5 });
    }
    let outs: Vec<u32> = (0..next).collect();
    let routine = [Routine {
        args: &[(Arg::X, 4)],
        len: next,
        body: Body::Eval(Block {
            registers: next,
            consts: &consts,
            loads: &loads,
            first: 7,
            code: &code,
            runs: &runs,
            outs: &outs,
        }),
    }];
    let interp = Program::new(&routine, &[]).expect("the block is in range");
    let c = feedlin_jit::compile(&interp).expect("this host has a Cranelift backend");
    assert_eq!((c.blocks, c.refused), (1, 0));
    // SAFETY: feedlin-jit compiled the table from this program's blocks; `c` outlives every call below.
    let native = unsafe { interp.with_native(&c.native) };
    assert_eq!(native.native_blocks(), 1);
    let (mut finite, mut total) = (0, 0);
    for _ in 0..300 {
        // Signed, some large: NaNs and infinities (log and sqrt of negatives, overflowing exp and pow) are compared too.
        let x: Vec<f64> = (0..4)
            .map(|_| rng.signed(0.05, 3.0) * if rng.uniform() < 0.2 { 40.0 } else { 1.0 })
            .collect();
        let a = Args {
            x: &x,
            ..Args::default()
        };
        let (mut want, mut got) = (vec![0.0; next as usize], vec![0.0; next as usize]);
        let rw = outcome(call(&interp, 0, &a, &mut want), &want);
        let rg = outcome(call(&native, 0, &a, &mut got), &got);
        assert_eq!(rg, rw, "x = {x:?}");
        finite += want.iter().filter(|v| v.is_finite()).count();
        total += want.len();
    }
    // Most values are numbers (the comparison is not of NaNs only).
    assert!(finite * 2 > total, "{finite} of {total} finite");
}

/// A sample's slice of `arg`, `n` long (the sample's entries, padded with random ones where it has fewer).
fn arg_of(s: &Sample, arg: Arg, n: usize, rng: &mut Rng) -> Vec<f64> {
    let mut v = s.args().slice(arg).to_vec();
    v.truncate(n);
    while v.len() < n {
        v.push(rng.signed(0.1, 1.0));
    }
    v
}

/// Arguments of the given values (the others empty).
fn args_with(vals: &[(Arg, Vec<f64>)]) -> Args<'_> {
    let mut a = Args::default();
    for (arg, v) in vals {
        let slot = match arg {
            Arg::X => &mut a.x,
            Arg::Xa => &mut a.xa,
            Arg::U => &mut a.u,
            Arg::Xdot => &mut a.xdot,
            Arg::V => &mut a.v,
            Arg::P => &mut a.p,
            Arg::Out => unreachable!("not an input"),
        };
        *slot = v.as_slice();
    }
    a
}

#[test]
fn every_routine_of_every_bundled_model_runs_natively_to_the_interpreters_bits() {
    let (mut oks, mut singular, mut other) = (0, 0, 0);
    for compiled in MODELS {
        let name = compiled.info().name;
        let l = loaded::load(&Path::new("models").join(format!("{name}.toml")))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .model;
        let native = *l.program();
        let interp = native.interpreted();
        assert_eq!(
            native.native_blocks(),
            blocks(&native),
            "{name}: every block compiled"
        );
        assert_eq!(interp.native_blocks(), 0);
        let mut rng = Rng(3);
        for trial in 0..30 {
            let mut s = Sample::random(*compiled, &mut rng);
            // A few states on the axes, where trigonometric plants' decoupling matrices tend to be singular.
            if trial % 10 == 9 {
                s.x.iter_mut().for_each(|v| *v = 0.0);
            }
            for (k, r) in native.all_routines().enumerate() {
                let vals: Vec<(Arg, Vec<f64>)> = r
                    .args
                    .iter()
                    .map(|&(arg, n)| (arg, arg_of(&s, arg, n as usize, &mut rng)))
                    .collect();
                let a = args_with(&vals);
                let n = r.len as usize;
                let (mut want, mut got) = (vec![0.0; n], vec![0.0; n]);
                let rw = outcome(call(&interp, k, &a, &mut want), &want);
                let rg = outcome(call(&native, k, &a, &mut got), &got);
                assert_eq!(rg, rw, "{name} routine {k}, state {:?}", s.x);
                match &rw {
                    Ok(_) => oks += 1,
                    Err(e) if e.starts_with("Singular") => singular += 1,
                    Err(_) => other += 1,
                }
                if trial == 0 {
                    // Refusals: each argument one entry too long, and a short output.
                    for j in 0..vals.len() {
                        let mut long = vals.clone();
                        long[j].1.push(0.5);
                        let a = args_with(&long);
                        let rw = outcome(call(&interp, k, &a, &mut want), &want);
                        let rg = outcome(call(&native, k, &a, &mut got), &got);
                        assert!(rw.is_err(), "{name} routine {k}: a long {:?}", vals[j].0);
                        assert_eq!(rg, rw);
                    }
                    let mut short = vec![0.0; n - 1];
                    let a = args_with(&vals);
                    assert_eq!(
                        outcome(call(&native, k, &a, &mut short), &[]),
                        outcome(call(&interp, k, &a, &mut short), &[])
                    );
                }
            }
        }
    }
    eprintln!("{oks} results, {singular} singular, {other} other errors: bit for bit");
    assert!(
        oks > 1000 && singular > 0,
        "{oks} results, {singular} singular"
    );
}

#[test]
fn feedlin_jit_0_in_the_environment_selects_the_interpreter() {
    let text = std::fs::read_to_string("models/maglev.toml").unwrap();
    // The tests of this file run on one thread (`--test-threads=1`), so no other test reads the variable meanwhile.
    std::env::set_var("FEEDLIN_JIT", "0");
    let off = loaded::load_text("maglev.toml", &text).map(|l| l.model);
    std::env::remove_var("FEEDLIN_JIT");
    let on = loaded::load_text("maglev.toml", &text).unwrap().model;
    let off = off.unwrap();
    assert_eq!(off.program().native_blocks(), 0);
    assert_eq!(on.program().native_blocks(), blocks(on.program()));
    // The same answers either way.
    let mut rng = Rng(9);
    let s = Sample::random(on, &mut rng);
    for k in 0..on.info().functions.len() {
        let f = &on.info().functions[k];
        let v = if f.args.contains(&Arg::V) {
            &s.v[..f.rows]
        } else {
            &s.v[..]
        };
        let a = Args { v, ..s.args() };
        let n = f.rows * f.cols;
        let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
        assert_eq!(
            outcome(on.call(k, &a, &mut x), &x),
            outcome(off.call(k, &a, &mut y), &y)
        );
    }
}

#[test]
fn a_feedlin_jit_value_other_than_0_or_1_is_refused_naming_it() {
    let text = std::fs::read_to_string("models/maglev.toml").unwrap();
    // One thread (`--test-threads=1`): no other test reads the variable meanwhile.
    std::env::set_var("FEEDLIN_JIT", "off");
    let refused = loaded::load_text("maglev.toml", &text).map(|l| l.model);
    std::env::set_var("FEEDLIN_JIT", "1");
    let on = loaded::load_text("maglev.toml", &text).map(|l| l.model);
    std::env::remove_var("FEEDLIN_JIT");
    match refused {
        Err(loaded::LoadError::Environment(m)) => {
            assert!(
                m.contains("FEEDLIN_JIT=off") && m.contains("0") && m.contains("1"),
                "{m}"
            )
        }
        Err(e) => panic!("refused for another reason: {e}"),
        Ok(_) => panic!("FEEDLIN_JIT=off was taken as a setting"),
    }
    let on = on.unwrap();
    assert_eq!(on.program().native_blocks(), blocks(on.program()));
}

/// Native code that is not its block's: register 4 gets 1000 + x[0] + p[1] (read through the pointer table in
/// `NATIVE_ARGS` order: x first, p last) and register 5 gets 2, so a result shows which code ran.
unsafe extern "C" fn marker(args: *const *const f64, regs: *mut f64) {
    unsafe {
        let (x, p) = (*args, *args.add(NATIVE_ARGS.len() - 1));
        *regs.add(4) = 1000.0 + *x + *p.add(1);
        *regs.add(5) = 2.0;
    }
}

/// Native factors of zero (the law's guard then refuses).
unsafe extern "C" fn zero(_: *const *const f64, regs: *mut f64) {
    unsafe { *regs.add(4) = 0.0 };
}

#[test]
fn a_block_with_native_code_runs_it_in_place_of_the_interpreter() {
    assert_eq!(NATIVE_ARGS[0], Arg::X);
    assert_eq!(NATIVE_ARGS[NATIVE_ARGS.len() - 1], Arg::P);
    // Registers: 0 the constant 0.25, 1 x[0], 2 p[1], 3 p[0]; 4 = x + p1, 5 = x * p1.
    let loads = [(1, Arg::X, 0), (2, Arg::P, 1), (3, Arg::P, 0)].map(|(reg, arg, index)| Load {
        reg,
        arg,
        index,
    });
    let code = [Instr {
        a: 1,
        b: 2,
        c: 0,
        d: 0,
    }; 2];
    let runs = [
        Run {
            op: Op::Add,
            len: 1,
        },
        Run {
            op: Op::Mul,
            len: 1,
        },
    ];
    let block = Block {
        registers: 6,
        consts: &[0.25],
        loads: &loads,
        first: 4,
        code: &code,
        runs: &runs,
        outs: &[4, 5],
    };
    let args = [(Arg::X, 1), (Arg::P, 2), (Arg::V, 1)];
    let routines = [
        Routine {
            args: &args,
            len: 2,
            body: Body::Eval(block),
        },
        Routine {
            args: &args,
            len: 1,
            body: Body::Solve {
                solved: feedlin_model::program::Solved::Law,
                n: 1,
                b_beta: block,
                factors: Some(feedlin_model::program::Factors {
                    // One factor: x + p1.
                    block: Block {
                        outs: &[4],
                        ..block
                    },
                    inv_scale: &[1.0],
                }),
            },
        },
    ];
    let extra = [("law_again", routines[1])];
    let interp = Program::new(&routines, &extra).unwrap();
    let (x, p, v) = ([0.5], [3.0, 0.7], [0.2]);
    let a = Args {
        x: &x,
        p: &p,
        v: &v,
        ..Args::default()
    };
    let mut out = [0.0; 2];
    call(&interp, 0, &a, &mut out).unwrap();
    assert_eq!(out, [0.5 + 0.7, 0.5 * 0.7]);
    call(&interp, 1, &a, &mut out[..1]).unwrap();
    assert_eq!(out[0], (0.2 - (0.5 + 0.7)) / (0.5 * 0.7));
    let native = [
        NativeRoutine {
            body: Some(marker),
            factors: None,
        },
        NativeRoutine {
            body: Some(marker),
            factors: None,
        },
        NativeRoutine {
            body: Some(marker),
            factors: Some(zero),
        },
    ];
    // SAFETY: the markers read x[0] and p[1] (in range: the routines take one x and two p) and write registers 4 and 5 of 6.
    // They do not compute their blocks: that is what this test detects.
    let marked = unsafe { interp.with_native(&native) };
    assert_eq!(marked.native_blocks(), 4);
    call(&marked, 0, &a, &mut out).unwrap();
    assert_eq!(out, [1000.0 + 0.5 + 0.7, 2.0]);
    // The solve's b and beta come from the native body, its guard from the (here absent) factors: interpreted, not singular.
    call(&marked, 1, &a, &mut out[..1]).unwrap();
    assert_eq!(out[0], (0.2 - (1000.0 + 0.5 + 0.7)) / 2.0);
    // The extra routine's native factors are zero: the guard refuses.
    assert_eq!(
        call(&marked, 2, &a, &mut out[..1]),
        Err(LawError::Singular { margin: 0.0 })
    );
    // Dropping the native code restores the interpreter.
    call(&marked.interpreted(), 0, &a, &mut out).unwrap();
    assert_eq!(out, [0.5 + 0.7, 0.5 * 0.7]);
}

#[test]
fn a_block_the_jit_cannot_compile_is_left_to_the_interpreter() {
    // Register 3 is read but nothing writes it (the interpreter would read whatever the register file holds): the JIT refuses
    // that block alone, and the program still runs, interpreted.
    let loads = [Load {
        reg: 1,
        arg: Arg::X,
        index: 0,
    }];
    let good = [Instr {
        a: 1,
        b: 0,
        c: 0,
        d: 0,
    }];
    let bad = [Instr {
        a: 1,
        b: 3,
        c: 0,
        d: 0,
    }];
    let runs = [Run {
        op: Op::Add,
        len: 1,
    }];
    let block = |code| Block {
        registers: 5,
        consts: &[0.25],
        loads: &loads,
        first: 4,
        code,
        runs: &runs,
        outs: &[4],
    };
    let routines = [&good, &bad].map(|code| Routine {
        args: &[(Arg::X, 1)],
        len: 1,
        body: Body::Eval(block(&code[..])),
    });
    let interp = Program::new(&routines, &[]).unwrap();
    let c = feedlin_jit::compile(&interp).expect("this host has a Cranelift backend");
    assert_eq!((c.blocks, c.refused), (1, 1));
    assert!(c.native[0].body.is_some() && c.native[1].body.is_none());
    // SAFETY: feedlin-jit compiled the table from this program's blocks; `c` outlives every call below.
    let native = unsafe { interp.with_native(&c.native) };
    assert_eq!(native.native_blocks(), 1);
    let a = Args {
        x: &[0.5],
        ..Args::default()
    };
    let mut out = [0.0];
    call(&native, 0, &a, &mut out).unwrap();
    assert_eq!(out, [0.75]);
    // The refused block runs on the interpreter: its unwritten register is what the register file held (NaN here).
    call(&native, 1, &a, &mut out).unwrap();
    assert!(out[0].is_nan());
}
