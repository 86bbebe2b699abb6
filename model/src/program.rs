//! A model's functions as straight-line code over f64 registers, for plants loaded at run time (no rustc between a spec and its
//! first evaluation): one [`Routine`] per entry of the function table, each a [`Block`] of [`Instr`]s or a guarded solve over
//! one (`law`, `alpha`, `singularity_margin`, through this crate's [`solve`](crate::solve) and [`margin`](crate::margin)).
//!
//! The generator builds a [`Program`] once from the same lowered DAGs the Rust and C outputs print, so a routine computes what the
//! compiled function computes, in the same order (sums and products left to right), differing only in the last bits of the
//! transcendental functions (libm's here). A program borrows its arrays (no allocator needed in this crate); the caller gives
//! [`Program::call`] a register file of [`Program::registers`] entries, so a call allocates nothing.

use crate::{check_out, Arg, Args, LawError, SINGULARITY_TOLERANCE};

/// What an instruction computes; operands are registers `a` (and `b`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    Add,
    /// a - b (a sum's negated term).
    Sub,
    Mul,
    Div,
    Neg,
    /// a ^ b.
    Pow,
    Sin,
    Cos,
    /// sin(a) into `dst` and cos(a) into register `b` (one range reduction for both, where a DAG uses both).
    SinCos,
    Tan,
    Exp,
    Log,
    Sqrt,
    Atan,
    Sinh,
    Cosh,
    Tanh,
}

/// One instruction: `dst = op(a, b)` (unary ops ignore `b`; see [`Op::SinCos`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instr {
    pub op: Op,
    pub dst: u32,
    pub a: u32,
    pub b: u32,
}

/// Register `reg` gets entry `index` of argument `arg` at the start of a block.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Load {
    pub reg: u32,
    pub arg: Arg,
    pub index: u32,
}

/// `len` consecutive instructions of one kind: the interpreter dispatches once per run, not once per instruction (a dispatch per
/// instruction mispredicted most of the time: 7.8 ns per instruction on the tri-rotor's b_beta, against 1-2 ns in runs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Run {
    pub op: Op,
    pub len: u32,
}

/// Straight-line code computing some values (the roots of one lowered DAG).
#[derive(Clone, Copy, Debug)]
pub struct Block<'a> {
    /// Registers it uses (every index below is smaller).
    pub registers: u32,
    /// Registers 0.. hold these constants.
    pub consts: &'a [f64],
    pub loads: &'a [Load],
    /// Grouped in [`Run`]s of one op each.
    pub code: &'a [Instr],
    pub runs: &'a [Run],
    /// The register of each result, in root order (row-major for matrices).
    pub outs: &'a [u32],
}

impl Block<'_> {
    /// Runs the block on `regs` (at least [`Block::registers`] long); the argument slices have been length-checked.
    fn run(&self, a: &Args<'_>, regs: &mut [f64]) {
        let regs = &mut regs[..self.registers as usize];
        regs[..self.consts.len()].copy_from_slice(self.consts);
        for l in self.loads {
            regs[l.reg as usize] = a.slice(l.arg)[l.index as usize];
        }
        let mut code = self.code;
        for run in self.runs {
            let (now, rest) = code.split_at(run.len as usize);
            code = rest;
            // SAFETY (every `get` and `set`): `Program::new` checked every register index of the block against `registers`, the
            // length of `regs` here.
            macro_rules! each {
                (|$x:ident, $y:ident| $e:expr) => {
                    for i in now {
                        let ($x, $y) = unsafe { (*regs.get_unchecked(i.a as usize), *regs.get_unchecked(i.b as usize)) };
                        let _ = $y;
                        unsafe { *regs.get_unchecked_mut(i.dst as usize) = $e };
                    }
                };
            }
            match run.op {
                Op::Add => each!(|x, y| x + y),
                Op::Sub => each!(|x, y| x - y),
                Op::Mul => each!(|x, y| x * y),
                Op::Div => each!(|x, y| x / y),
                Op::Neg => each!(|x, _y| -x),
                Op::Pow => each!(|x, y| libm::pow(x, y)),
                Op::Sin => each!(|x, _y| libm::sin(x)),
                Op::Cos => each!(|x, _y| libm::cos(x)),
                Op::SinCos => {
                    for i in now {
                        let (s, c) = libm::sincos(unsafe { *regs.get_unchecked(i.a as usize) });
                        unsafe {
                            *regs.get_unchecked_mut(i.dst as usize) = s;
                            *regs.get_unchecked_mut(i.b as usize) = c;
                        }
                    }
                }
                Op::Tan => each!(|x, _y| libm::tan(x)),
                Op::Exp => each!(|x, _y| libm::exp(x)),
                Op::Log => each!(|x, _y| libm::log(x)),
                Op::Sqrt => each!(|x, _y| libm::sqrt(x)),
                Op::Atan => each!(|x, _y| libm::atan(x)),
                Op::Sinh => each!(|x, _y| libm::sinh(x)),
                Op::Cosh => each!(|x, _y| libm::cosh(x)),
                Op::Tanh => each!(|x, _y| libm::tanh(x)),
            }
        }
    }

    fn out(&self, regs: &[f64], k: usize) -> f64 {
        regs[self.outs[k] as usize]
    }

    /// Every register index in range, every load within its argument's length.
    fn valid(&self, lens: &dyn Fn(Arg) -> usize) -> bool {
        let n = self.registers;
        let r = |k: u32| k < n;
        self.consts.len() <= n as usize
            && self
                .loads
                .iter()
                .all(|l| r(l.reg) && (l.index as usize) < lens(l.arg))
            && self.code.iter().all(|i| r(i.dst) && r(i.a) && r(i.b))
            && self.runs.iter().map(|run| run.len as usize).sum::<usize>() == self.code.len()
            && {
                let mut at = 0;
                self.runs.iter().all(|run| {
                    let same = self.code[at..at + run.len as usize]
                        .iter()
                        .all(|i| i.op == run.op);
                    at += run.len as usize;
                    same
                })
            }
            && self.outs.iter().all(|&o| r(o))
    }
}

/// Which result of a guarded solve a routine returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solved {
    /// u with beta u = v - b.
    Law,
    /// u with beta u = -b.
    Alpha,
    /// The singularity margin of beta (the smaller of its pivot ratio and the factor margin).
    Margin,
}

/// The state-dependent factors of det beta (a block with one result each) and the reciprocals of their typical sizes: the laws' guard.
#[derive(Clone, Copy, Debug)]
pub struct Factors<'a> {
    pub block: Block<'a>,
    pub inv_scale: &'a [f64],
}

/// What a routine runs.
#[derive(Clone, Copy, Debug)]
pub enum Body<'a> {
    /// The block's results are the function's output.
    Eval(Block<'a>),
    /// A law, alpha or margin of an n x n system: the block gives b (n) then beta (n x n, row-major).
    Solve {
        solved: Solved,
        n: u32,
        b_beta: Block<'a>,
        factors: Option<Factors<'a>>,
    },
}

/// One entry of the function table.
#[derive(Clone, Copy, Debug)]
pub struct Routine<'a> {
    /// The arguments it reads, in call order (as the table's `FnInfo::args`), and the length each must have.
    pub args: &'a [(Arg, u32)],
    /// Output length.
    pub len: u32,
    pub body: Body<'a>,
}

/// Largest law a program can solve (the guarded LU is instantiated per size).
pub const MAX_SOLVE: usize = 12;

/// Why a program was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Invalid {
    /// A register or argument index out of range in this routine.
    Index(usize),
    /// A solve larger than [`MAX_SOLVE`] in this routine.
    TooLarge(usize),
}

/// A model's function table as code.
#[derive(Clone, Copy, Debug)]
pub struct Program<'a> {
    /// In the order of the model's `ModelInfo::functions`.
    pub routines: &'a [Routine<'a>],
    /// Functions outside the table, by name (the typed-only `b_beta`, `full_b_beta`, `act_b_beta`: b then beta, row-major).
    pub extra: &'a [(&'a str, Routine<'a>)],
}

impl<'a> Program<'a> {
    /// Checks every index once, so that [`Program::call`] cannot index out of range whatever it is given.
    pub fn new(
        routines: &'a [Routine<'a>],
        extra: &'a [(&'a str, Routine<'a>)],
    ) -> Result<Program<'a>, Invalid> {
        for (k, r) in routines
            .iter()
            .chain(extra.iter().map(|(_, r)| r))
            .enumerate()
        {
            let lens = |arg: Arg| {
                r.args
                    .iter()
                    .find(|(a, _)| *a == arg)
                    .map_or(0, |&(_, n)| n as usize)
            };
            let ok = match &r.body {
                Body::Eval(b) => b.valid(&lens) && b.outs.len() == r.len as usize,
                Body::Solve {
                    solved,
                    n,
                    b_beta,
                    factors,
                } => {
                    let n = *n as usize;
                    if n == 0 || n > MAX_SOLVE {
                        return Err(Invalid::TooLarge(k));
                    }
                    let len = if *solved == Solved::Margin { 1 } else { n };
                    b_beta.valid(&lens)
                        && b_beta.outs.len() == n + n * n
                        && r.len as usize == len
                        && (*solved != Solved::Law || lens(Arg::V) == n)
                        && factors.as_ref().is_none_or(|f| {
                            f.block.valid(&lens) && f.block.outs.len() == f.inv_scale.len()
                        })
                }
            };
            if !ok {
                return Err(Invalid::Index(k));
            }
        }
        Ok(Program { routines, extra })
    }

    /// The register file [`Program::call`] needs.
    pub fn registers(&self) -> usize {
        self.routines
            .iter()
            .chain(self.extra.iter().map(|(_, r)| r))
            .map(|r| match &r.body {
                Body::Eval(b) => b.registers,
                Body::Solve {
                    b_beta, factors, ..
                } => b_beta
                    .registers
                    .max(factors.as_ref().map_or(0, |f| f.block.registers)),
            } as usize)
            .max()
            .unwrap_or(0)
    }

    /// Evaluates routine `f` into `out`, as the compiled model's `Model::call` does (the same length checks and errors);
    /// `regs` must hold at least [`Program::registers`] entries.
    pub fn call(
        &self,
        f: usize,
        a: &Args<'_>,
        out: &mut [f64],
        regs: &mut [f64],
    ) -> Result<(), LawError> {
        let r = self.routines.get(f).ok_or(LawError::UnknownFunction(f))?;
        Self::run(r, a, out, regs)
    }

    /// Index of a function outside the table in [`Program::extra`].
    pub fn extra_index(&self, name: &str) -> Option<usize> {
        self.extra.iter().position(|(n, _)| *n == name)
    }

    /// [`Program::call`] for function `k` of [`Program::extra`].
    pub fn call_extra(
        &self,
        k: usize,
        a: &Args<'_>,
        out: &mut [f64],
        regs: &mut [f64],
    ) -> Result<(), LawError> {
        let (_, r) = self.extra.get(k).ok_or(LawError::UnknownFunction(k))?;
        Self::run(r, a, out, regs)
    }

    fn run(
        r: &Routine<'_>,
        a: &Args<'_>,
        out: &mut [f64],
        regs: &mut [f64],
    ) -> Result<(), LawError> {
        check_out(out, r.len as usize)?;
        for &(arg, n) in r.args {
            let got = a.slice(arg).len();
            if got != n as usize {
                return Err(LawError::WrongLength {
                    arg,
                    expected: n as usize,
                    got,
                });
            }
        }
        match &r.body {
            Body::Eval(b) => {
                b.run(a, regs);
                for (k, o) in out.iter_mut().enumerate() {
                    *o = b.out(regs, k);
                }
                Ok(())
            }
            Body::Solve {
                solved,
                n,
                b_beta,
                factors,
            } => solve_dispatch(*n as usize, *solved, b_beta, factors.as_ref(), a, out, regs),
        }
    }
}

/// The guard of the laws: min over the factors of |f_k| / s_k, capped at 1, a NaN factor counting as singular (0).
fn factor_margin(f: &Factors<'_>, a: &Args<'_>, regs: &mut [f64]) -> f64 {
    f.block.run(a, regs);
    let mut m = 1.0;
    for (k, inv) in f.inv_scale.iter().enumerate() {
        let v = f.block.out(regs, k);
        let v = if v < 0.0 { -v } else { v };
        let v = v * inv;
        if v < m || v.is_nan() {
            m = v;
        }
    }
    if m.is_nan() {
        0.0
    } else {
        m
    }
}

fn solve_dispatch(
    n: usize,
    solved: Solved,
    b_beta: &Block<'_>,
    factors: Option<&Factors<'_>>,
    a: &Args<'_>,
    out: &mut [f64],
    regs: &mut [f64],
) -> Result<(), LawError> {
    macro_rules! sizes {
        ($($k:literal)*) => {
            match n {
                $($k => solve_n::<$k>(solved, b_beta, factors, a, out, regs),)*
                _ => Err(LawError::UnknownFunction(usize::MAX)),
            }
        };
    }
    sizes!(1 2 3 4 5 6 7 8 9 10 11 12)
}

/// The compiled law's steps: the factor guard, b and beta, then the guarded LU of [`crate::solve`].
fn solve_n<const N: usize>(
    solved: Solved,
    b_beta: &Block<'_>,
    factors: Option<&Factors<'_>>,
    a: &Args<'_>,
    out: &mut [f64],
    regs: &mut [f64],
) -> Result<(), LawError> {
    let fm = match factors {
        Some(f) => factor_margin(f, a, regs),
        None => 1.0,
    };
    if solved != Solved::Margin && factors.is_some() && fm < SINGULARITY_TOLERANCE {
        return Err(LawError::Singular { margin: fm });
    }
    b_beta.run(a, regs);
    let b = nalgebra::SVector::<f64, N>::from_fn(|i, _| b_beta.out(regs, i));
    let beta = nalgebra::SMatrix::<f64, N, N>::from_fn(|i, j| b_beta.out(regs, N + i * N + j));
    match solved {
        Solved::Margin => {
            let pivot = crate::margin(&beta);
            out[0] = if factors.is_some() && fm < pivot {
                fm
            } else {
                pivot
            };
            Ok(())
        }
        Solved::Law | Solved::Alpha => {
            let rhs = if solved == Solved::Law {
                nalgebra::SVector::<f64, N>::from_column_slice(a.v) - b
            } else {
                -b
            };
            let u = crate::solve(&beta, &rhs)?;
            out.copy_from_slice(u.as_slice());
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn add_then_sincos() -> [Instr; 3] {
        [
            Instr {
                op: Op::Add,
                dst: 3,
                a: 1,
                b: 2,
            },
            Instr {
                op: Op::SinCos,
                dst: 4,
                a: 3,
                b: 5,
            },
            Instr {
                op: Op::Sub,
                dst: 6,
                a: 4,
                b: 0,
            },
        ]
    }

    #[test]
    fn a_block_computes_its_instructions_in_order() {
        let code = add_then_sincos();
        let loads = [
            Load {
                reg: 1,
                arg: Arg::X,
                index: 0,
            },
            Load {
                reg: 2,
                arg: Arg::P,
                index: 1,
            },
        ];
        let runs = [
            Run {
                op: Op::Add,
                len: 1,
            },
            Run {
                op: Op::SinCos,
                len: 1,
            },
            Run {
                op: Op::Sub,
                len: 1,
            },
        ];
        let block = Block {
            registers: 7,
            consts: &[0.25],
            loads: &loads,
            code: &code,
            runs: &runs,
            outs: &[6, 5],
        };
        let args = [(Arg::X, 1), (Arg::P, 2)];
        let routines = [Routine {
            args: &args,
            len: 2,
            body: Body::Eval(block),
        }];
        let p = Program::new(&routines, &[]).unwrap();
        let mut regs = [0.0; 7];
        let mut out = [0.0; 2];
        let a = Args {
            x: &[0.5],
            p: &[9.0, 0.7],
            ..Args::default()
        };
        p.call(0, &a, &mut out, &mut regs).unwrap();
        assert_eq!(out, [libm::sin(1.2) - 0.25, libm::cos(1.2)]);
        let short = Args { x: &[], ..a };
        assert_eq!(
            p.call(0, &short, &mut out, &mut regs),
            Err(LawError::WrongLength {
                arg: Arg::X,
                expected: 1,
                got: 0
            })
        );
        assert_eq!(
            p.call(1, &a, &mut out, &mut regs),
            Err(LawError::UnknownFunction(1))
        );
    }

    #[test]
    fn an_out_of_range_register_is_refused_when_the_program_is_built() {
        let code = add_then_sincos();
        let runs = [
            Run {
                op: Op::Add,
                len: 1,
            },
            Run {
                op: Op::SinCos,
                len: 1,
            },
            Run {
                op: Op::Sub,
                len: 1,
            },
        ];
        let block = Block {
            registers: 6,
            consts: &[0.25],
            loads: &[],
            code: &code,
            runs: &runs,
            outs: &[5],
        };
        let routines = [Routine {
            args: &[],
            len: 1,
            body: Body::Eval(block),
        }];
        assert_eq!(Program::new(&routines, &[]).err(), Some(Invalid::Index(0)));
        // Runs that do not match the instructions' ops are refused as well.
        let wrong = [Run {
            op: Op::Add,
            len: 3,
        }];
        let block = Block {
            registers: 7,
            consts: &[0.25],
            loads: &[],
            code: &code,
            runs: &wrong,
            outs: &[5],
        };
        let routines = [Routine {
            args: &[],
            len: 1,
            body: Body::Eval(block),
        }];
        assert_eq!(Program::new(&routines, &[]).err(), Some(Invalid::Index(0)));
    }
}
