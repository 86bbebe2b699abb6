//! A model's functions as straight-line code over f64 registers, for plants loaded at run time (no rustc between a spec and its
//! first evaluation): one [`Routine`] per entry of the function table, each a [`Block`] of [`Instr`]s or a guarded solve over
//! one (`law`, `alpha`, `singularity_margin`, through this crate's [`solve`](crate::solve) and [`margin`](crate::margin)).
//!
//! The generator builds a [`Program`] once from the same lowered DAGs the Rust and C outputs print, so a routine computes what the
//! compiled function computes, in the same order (sums and products left to right), differing only in the last bits of the
//! transcendental functions (libm's here). A program borrows its arrays (no allocator needed in this crate); the caller gives
//! [`Program::call`] a register file of [`Program::registers`] entries, so a call allocates nothing.
//!
//! A caller that compiled the blocks to machine code (feedlin-jit, at load time) attaches it with the `unsafe`
//! [`Program::with_native`]; a block with native code runs it instead of being interpreted, and the solves around it stay here.

use crate::{check_out, Arg, Args, LawError, SINGULARITY_TOLERANCE};

/// What an instruction computes from its operand registers `a`, `b`, `c` (an op ignores those it does not name).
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
    /// sin(a) and cos(a) into two consecutive registers (one range reduction for both, where a DAG uses both).
    SinCos,
    Tan,
    Exp,
    Log,
    Sqrt,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    /// a * b + c: a sum's term that is a product used nowhere else (the same value as the product then the sum: `+` commutes
    /// exactly in IEEE arithmetic and Rust does not contract `a * b + c` into a fused multiply-add).
    MulAdd,
    /// c - a * b.
    MulSub,
    /// a * b - c.
    MulRSub,
    /// (a * b) * c: a product of three factors, or a product by a product used nowhere else.
    Mul3,
    /// -(a * b): a negated product, or a product of a negated factor (the same value: IEEE negation is exact).
    NegMul,
    /// a * b + c * d: a sum of two products used nowhere else.
    Dot,
    /// a * b - c * d.
    DotSub,
}

impl Op {
    /// Registers an instruction of this op writes.
    pub fn writes(self) -> u32 {
        if self == Op::SinCos {
            2
        } else {
            1
        }
    }
}

/// One instruction's operand registers; it writes the register after the one its predecessor wrote (see [`Block::first`]), so
/// the interpreter reads no destination and the values it writes lie in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instr {
    pub a: u32,
    pub b: u32,
    pub c: u32,
    pub d: u32,
}

/// Register `reg` gets entry `index` of argument `arg` at the start of a block.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Load {
    pub reg: u32,
    pub arg: Arg,
    pub index: u32,
}

/// `len` consecutive instructions of one op: the interpreter dispatches once per run, not once per instruction (a dispatch per
/// instruction mispredicted most of the time: 7.8 ns per instruction on the tri-rotor's b_beta, against 1-2 ns in runs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Run {
    pub op: Op,
    pub len: u32,
}

/// A block compiled to machine code: called with a pointer to the base pointers of the six argument slices in
/// [`NATIVE_ARGS`] order and a pointer to the register file, it writes each of the block's results to its register in
/// [`Block::outs`] (the same values the interpreter leaves there).
pub type NativeFn = unsafe extern "C" fn(args: *const *const f64, regs: *mut f64);

/// The order of the argument pointers a [`NativeFn`] is given.
pub const NATIVE_ARGS: [Arg; 6] = [Arg::X, Arg::Xa, Arg::U, Arg::Xdot, Arg::V, Arg::P];

/// Native code for one routine's blocks (see [`Program::with_native`]): `body` for its [`Body::Eval`] block or its solve's
/// `b_beta` block, `factors` for its solve's [`Factors::block`]; None runs that block on the interpreter.
#[derive(Clone, Copy, Debug, Default)]
pub struct NativeRoutine {
    pub body: Option<NativeFn>,
    pub factors: Option<NativeFn>,
}

/// Straight-line code computing some values (the roots of one lowered DAG).
#[derive(Clone, Copy, Debug)]
pub struct Block<'a> {
    /// Registers it uses (every index below is smaller).
    pub registers: u32,
    /// Registers 0.. hold these constants.
    pub consts: &'a [f64],
    pub loads: &'a [Load],
    /// The register the first instruction writes; each instruction writes the next [`Op::writes`] registers.
    pub first: u32,
    /// Grouped in [`Run`]s of one op each.
    pub code: &'a [Instr],
    pub runs: &'a [Run],
    /// The register of each result, in root order (row-major for matrices).
    pub outs: &'a [u32],
}

impl Block<'_> {
    /// Runs the block on `regs` (at least [`Block::registers`] long), natively where `native` is given; the argument slices have
    /// been length-checked.
    fn run(&self, a: &Args<'_>, regs: &mut [f64], native: Option<NativeFn>) {
        let regs = &mut regs[..self.registers as usize];
        if let Some(f) = native {
            let args = NATIVE_ARGS.map(|arg| a.slice(arg).as_ptr());
            // SAFETY: whoever attached `f` (`Program::with_native`) promised that it computes this block, reading only the
            // entries its loads name (each below its argument's length, which `Program::run` has just checked) and writing only
            // registers below `registers` (the length of `regs` here).
            unsafe { f(args.as_ptr(), regs.as_mut_ptr()) };
            return;
        }
        self.interpret(a, regs);
    }

    /// The constants and the loads into `regs` (exactly [`Block::registers`] long).
    #[inline(always)]
    fn load(&self, a: &Args<'_>, regs: &mut [f64]) {
        regs[..self.consts.len()].copy_from_slice(self.consts);
        let p = regs.as_mut_ptr();
        // SAFETY: `Program::new` checked that every load's register is below `registers` (the length of `regs` here) and each
        // load's index below the length of its argument (which `Program::run` checked against `a` before running any block).
        // One argument lookup per run of loads from the same argument (the generator sorts them by argument).
        let mut loads = self.loads;
        while let Some(first) = loads.first() {
            let s = a.slice(first.arg);
            let same = loads.iter().take_while(|l| l.arg == first.arg).count();
            for l in &loads[..same] {
                unsafe { *p.add(l.reg as usize) = *s.get_unchecked(l.index as usize) };
            }
            loads = &loads[same..];
        }
    }

    /// [`Block::run`] on the interpreter.
    #[inline(always)]
    fn interpret(&self, a: &Args<'_>, regs: &mut [f64]) {
        self.load(a, regs);
        let p = regs.as_mut_ptr();
        // SAFETY (every pointer below): `Program::new` checked that every operand index is below `registers` (the length of
        // `regs` here), that `first` plus the registers all instructions write is at most `registers`, and that the runs cover
        // `code` exactly.
        let mut d = unsafe { p.add(self.first as usize) };
        let mut c = self.code.as_ptr();
        for run in self.runs {
            let end = unsafe { c.add(run.len as usize) };
            macro_rules! fours {
                (|$x:ident, $y:ident, $z:ident, $w:ident| $e:expr) => {{
                    // Four at a time, then the remaining zero to three one at a time.
                    let fours = unsafe { c.add(run.len as usize & !3) };
                    while c != fours {
                        unsafe {
                            for j in 0..4 {
                                let i = &*c.add(j);
                                let ($x, $y, $z, $w) = (
                                    *p.add(i.a as usize),
                                    *p.add(i.b as usize),
                                    *p.add(i.c as usize),
                                    *p.add(i.d as usize),
                                );
                                let _ = ($y, $z, $w);
                                *d.add(j) = $e;
                            }
                            c = c.add(4);
                            d = d.add(4);
                        }
                    }
                    while c != end {
                        unsafe {
                            let i = &*c;
                            let ($x, $y, $z, $w) = (
                                *p.add(i.a as usize),
                                *p.add(i.b as usize),
                                *p.add(i.c as usize),
                                *p.add(i.d as usize),
                            );
                            let _ = ($y, $z, $w);
                            *d = $e;
                            c = c.add(1);
                            d = d.add(1);
                        }
                    }
                }};
            }
            macro_rules! ones {
                (|$x:ident, $y:ident| $e:expr) => {
                    while c != end {
                        unsafe {
                            let i = &*c;
                            let ($x, $y) = (*p.add(i.a as usize), *p.add(i.b as usize));
                            let _ = $y;
                            *d = $e;
                            c = c.add(1);
                            d = d.add(1);
                        }
                    }
                };
            }
            match run.op {
                Op::Add => fours!(|x, y, _z, _w| x + y),
                Op::Sub => fours!(|x, y, _z, _w| x - y),
                Op::Mul => fours!(|x, y, _z, _w| x * y),
                Op::Div => fours!(|x, y, _z, _w| x / y),
                Op::Neg => fours!(|x, _y, _z, _w| -x),
                Op::MulAdd => fours!(|x, y, z, _w| x * y + z),
                Op::MulSub => fours!(|x, y, z, _w| z - x * y),
                Op::MulRSub => fours!(|x, y, z, _w| x * y - z),
                Op::Mul3 => fours!(|x, y, z, _w| x * y * z),
                Op::NegMul => fours!(|x, y, _z, _w| -(x * y)),
                Op::Dot => fours!(|x, y, z, w| x * y + z * w),
                Op::DotSub => fours!(|x, y, z, w| x * y - z * w),
                Op::Pow => ones!(|x, y| libm::pow(x, y)),
                Op::Sin => ones!(|x, _y| libm::sin(x)),
                Op::Cos => ones!(|x, _y| libm::cos(x)),
                Op::SinCos => {
                    while c != end {
                        unsafe {
                            let (s, co) = libm::sincos(*p.add((*c).a as usize));
                            *d = s;
                            *d.add(1) = co;
                            c = c.add(1);
                            d = d.add(2);
                        }
                    }
                }
                Op::Tan => ones!(|x, _y| libm::tan(x)),
                Op::Exp => ones!(|x, _y| libm::exp(x)),
                Op::Log => ones!(|x, _y| libm::log(x)),
                Op::Sqrt => ones!(|x, _y| libm::sqrt(x)),
                Op::Atan => ones!(|x, _y| libm::atan(x)),
                Op::Sinh => ones!(|x, _y| libm::sinh(x)),
                Op::Cosh => ones!(|x, _y| libm::cosh(x)),
                Op::Tanh => ones!(|x, _y| libm::tanh(x)),
            }
        }
    }

    /// Result `k`.
    ///
    /// # Safety
    /// `k` is below `outs.len()` and `regs` is a register file [`Block::run`] ran on (at least `registers` long).
    unsafe fn out(&self, regs: &[f64], k: usize) -> f64 {
        unsafe { *regs.get_unchecked(*self.outs.get_unchecked(k) as usize) }
    }

    /// Every operand and load register in range, the written registers too, runs covering the code exactly, every load within
    /// its argument's length.
    fn valid(&self, lens: &dyn Fn(Arg) -> usize) -> bool {
        let n = self.registers as u64;
        let r = |k: u32| (k as u64) < n;
        let written: u64 = self
            .runs
            .iter()
            .map(|run| run.len as u64 * run.op.writes() as u64)
            .sum();
        self.consts.len() as u64 <= n
            && self
                .loads
                .iter()
                .all(|l| r(l.reg) && (l.index as usize) < lens(l.arg))
            && self
                .code
                .iter()
                .all(|i| r(i.a) && r(i.b) && r(i.c) && r(i.d))
            && self.runs.iter().map(|run| run.len as u64).sum::<u64>() == self.code.len() as u64
            && self.first as u64 + written <= n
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
    /// In the order of the model's `ModelInfo::functions`. Private, as `extra` is: [`Program::call`] reads registers unchecked,
    /// which is sound only for a program [`Program::new`] validated.
    routines: &'a [Routine<'a>],
    /// Functions outside the table, by name (the typed-only `b_beta`, `full_b_beta`, `act_b_beta`: b then beta, row-major).
    extra: &'a [(&'a str, Routine<'a>)],
    /// Native code by routine: the table's, then the extra ones (empty: everything interpreted). Private: only
    /// [`Program::with_native`] sets it.
    native: &'a [NativeRoutine],
}

impl<'a> Program<'a> {
    /// The table's routines, in the order of the model's `ModelInfo::functions`.
    pub fn routines(&self) -> &'a [Routine<'a>] {
        self.routines
    }

    /// The functions outside the table, by name.
    pub fn extra(&self) -> &'a [(&'a str, Routine<'a>)] {
        self.extra
    }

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
        Ok(Program {
            routines,
            extra,
            native: &[],
        })
    }

    /// Every routine in native-code order: the table's, then [`Program::extra`]'s (entry `k` of [`Program::with_native`]'s
    /// table is for routine `k` here).
    pub fn all_routines(&self) -> impl Iterator<Item = &'a Routine<'a>> + 'a {
        self.routines
            .iter()
            .chain(self.extra.iter().map(|(_, r)| r))
    }

    /// This program with native code for its blocks: entry `k` of `native` for routine `k` of [`Program::all_routines`]
    /// (routines past the end of `native`, and blocks whose entry is None, are interpreted).
    ///
    /// # Safety
    /// Each function given computes its block: called as [`NativeFn`] says, with argument slices of the lengths the routine's
    /// [`Routine::args`] name, it reads only the argument entries the block's loads name and writes only registers below the
    /// block's [`Block::registers`], leaving in each register of [`Block::outs`] the value the interpreter computes there. It
    /// stays callable (its code mapped) for `'a`, from any thread.
    pub unsafe fn with_native(self, native: &'a [NativeRoutine]) -> Program<'a> {
        Program { native, ..self }
    }

    /// This program with every block interpreted (its native code, if any, left unused).
    pub fn interpreted(self) -> Program<'a> {
        Program {
            native: &[],
            ..self
        }
    }

    /// How many blocks run native code.
    pub fn native_blocks(&self) -> usize {
        self.native
            .iter()
            .zip(self.all_routines())
            .map(|(n, r)| match &r.body {
                Body::Eval(_) => n.body.is_some() as usize,
                Body::Solve { factors, .. } => {
                    n.body.is_some() as usize + (factors.is_some() && n.factors.is_some()) as usize
                }
            })
            .sum()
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
        Self::run(
            r,
            self.native.get(f).copied().unwrap_or_default(),
            a,
            out,
            regs,
        )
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
        let native = self.native.get(self.routines.len() + k);
        Self::run(r, native.copied().unwrap_or_default(), a, out, regs)
    }

    fn run(
        r: &Routine<'_>,
        native: NativeRoutine,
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
                b.run(a, regs, native.body);
                // SAFETY: `Program::new` checked every result register below `registers`, and `Block::run` has just taken
                // the first `registers` entries of `regs` (so it is at least that long).
                for (o, &k) in out.iter_mut().zip(b.outs) {
                    *o = unsafe { *regs.get_unchecked(k as usize) };
                }
                Ok(())
            }
            Body::Solve {
                solved,
                n,
                b_beta,
                factors,
            } => solve_dispatch(
                *n as usize,
                *solved,
                b_beta,
                factors.as_ref(),
                native,
                a,
                out,
                regs,
            ),
        }
    }
}

/// The guard of the laws: min over the factors of |f_k| / s_k, capped at 1, a NaN factor counting as singular (0).
fn factor_margin(f: &Factors<'_>, native: Option<NativeFn>, a: &Args<'_>, regs: &mut [f64]) -> f64 {
    f.block.run(a, regs, native);
    let mut m = 1.0;
    for (k, inv) in f.inv_scale.iter().enumerate() {
        // SAFETY: `Program::new` checked one result per scale; the block has just run on `regs`.
        let v = unsafe { f.block.out(regs, k) };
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
    native: NativeRoutine,
    a: &Args<'_>,
    out: &mut [f64],
    regs: &mut [f64],
) -> Result<(), LawError> {
    macro_rules! sizes {
        ($($k:literal)*) => {
            match n {
                $($k => solve_n::<$k>(solved, b_beta, factors, native, a, out, regs),)*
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
    native: NativeRoutine,
    a: &Args<'_>,
    out: &mut [f64],
    regs: &mut [f64],
) -> Result<(), LawError> {
    let fm = match factors {
        Some(f) => factor_margin(f, native.factors, a, regs),
        None => 1.0,
    };
    if solved != Solved::Margin && factors.is_some() && fm < SINGULARITY_TOLERANCE {
        return Err(LawError::Singular { margin: fm });
    }
    b_beta.run(a, regs, native.body);
    // SAFETY: `Program::new` checked that the block has N + N * N results; it has just run on `regs`.
    let b = nalgebra::SVector::<f64, N>::from_fn(|i, _| unsafe { b_beta.out(regs, i) });
    let beta =
        nalgebra::SMatrix::<f64, N, N>::from_fn(|i, j| unsafe { b_beta.out(regs, N + i * N + j) });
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

    fn i(a: u32, b: u32, c: u32) -> Instr {
        Instr { a, b, c, d: 1 }
    }

    /// Registers: 0 the constant 0.25, 1 x[0], 2 p[1], 3 p[0]; then the instructions' results from register 4 on.
    fn routine<'a>(
        code: &'a [Instr],
        runs: &'a [Run],
        registers: u32,
        outs: &'a [u32],
    ) -> [Routine<'a>; 1] {
        const LOADS: [Load; 3] = [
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
            Load {
                reg: 3,
                arg: Arg::P,
                index: 0,
            },
        ];
        const ARGS: [(Arg, u32); 2] = [(Arg::X, 1), (Arg::P, 2)];
        [Routine {
            args: &ARGS,
            len: outs.len() as u32,
            body: Body::Eval(Block {
                registers,
                consts: &[0.25],
                loads: &LOADS,
                first: 4,
                code,
                runs,
                outs,
            }),
        }]
    }

    #[test]
    fn a_block_computes_every_op_in_order_with_implicit_destinations() {
        // Registers 4-7: x + p1 and three padding adds; 8, 9: sin and cos of register 4; 10-13: x * p1 + p0; 14-17: p0 - x * p1;
        // 18-21: register 8 - 0.25 and padding.
        let pad = i(0, 0, 0);
        let code = [
            i(1, 2, 0),
            pad,
            pad,
            pad,
            i(4, 0, 0),
            i(1, 2, 3),
            i(1, 2, 3),
            i(1, 2, 3),
            i(1, 2, 3),
            i(1, 2, 3),
            i(1, 2, 3),
            i(1, 2, 3),
            i(1, 2, 3),
            i(8, 0, 0),
            pad,
            pad,
            pad,
        ];
        let fused = [
            Run {
                op: Op::Add,
                len: 4,
            },
            Run {
                op: Op::SinCos,
                len: 1,
            },
            Run {
                op: Op::MulAdd,
                len: 4,
            },
            Run {
                op: Op::MulSub,
                len: 4,
            },
            Run {
                op: Op::Sub,
                len: 4,
            },
        ];
        let outs = [4, 8, 9, 10, 14, 18];
        let r = routine(&code, &fused, 22, &outs);
        let p = Program::new(&r, &[]).unwrap();
        let mut regs = [0.0; 22];
        let mut out = [0.0; 6];
        let a = Args {
            x: &[0.5],
            p: &[3.0, 0.7],
            ..Args::default()
        };
        p.call(0, &a, &mut out, &mut regs).unwrap();
        let s = 0.5 + 0.7;
        assert_eq!(
            out,
            [
                s,
                libm::sin(s),
                libm::cos(s),
                0.5 * 0.7 + 3.0,
                3.0 - 0.5 * 0.7,
                libm::sin(s) - 0.25
            ]
        );
        // Runs of any length: the four-at-a-time ops' remainders run one at a time (here MulSub's run of 4 as 1 + 1 + 2).
        let split = [
            Run {
                op: Op::Add,
                len: 4,
            },
            Run {
                op: Op::SinCos,
                len: 1,
            },
            Run {
                op: Op::MulAdd,
                len: 4,
            },
            Run {
                op: Op::MulSub,
                len: 1,
            },
            Run {
                op: Op::MulSub,
                len: 1,
            },
            Run {
                op: Op::MulSub,
                len: 2,
            },
            Run {
                op: Op::Sub,
                len: 4,
            },
        ];
        let r = routine(&code, &split, 22, &outs);
        let mut again = [0.0; 6];
        Program::new(&r, &[])
            .unwrap()
            .call(0, &a, &mut again, &mut regs)
            .unwrap();
        assert_eq!(again, out);
        // The remaining ops, each in a run of four and in a run of three.
        for (op, want) in [
            (Op::MulRSub, 0.5 * 0.7 - 3.0),
            (Op::Mul3, 0.5 * 0.7 * 3.0),
            (Op::NegMul, -(0.5 * 0.7)),
            (Op::Mul, 0.5 * 0.7),
            (Op::Div, 0.5 / 0.7),
            (Op::Neg, -0.5),
            (Op::Dot, 0.5 * 0.7 + 3.0 * 0.5),
            (Op::DotSub, 0.5 * 0.7 - 3.0 * 0.5),
        ] {
            for len in [4, 3] {
                let code = [i(1, 2, 3); 4];
                let runs = [Run { op, len }];
                let outs = [4, 3 + len];
                let r = routine(&code[..len as usize], &runs, 8, &outs);
                let p = Program::new(&r, &[]).unwrap();
                p.call(0, &a, &mut out[..2], &mut regs).unwrap();
                assert_eq!(out[..2], [want, want], "{op:?} in a run of {len}");
            }
        }
        let short = Args { x: &[], ..a };
        let r = routine(&code, &fused, 22, &outs);
        let p = Program::new(&r, &[]).unwrap();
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
        let code = [i(1, 2, 0), i(0, 0, 0), i(0, 0, 0), i(0, 0, 0)];
        let add = [Run {
            op: Op::Add,
            len: 4,
        }];
        // Fits: writes 4..8.
        assert!(Program::new(&routine(&code, &add, 8, &[4]), &[]).is_ok());
        // The four results would be written past the register file.
        assert_eq!(
            Program::new(&routine(&code, &add, 7, &[4]), &[]).err(),
            Some(Invalid::Index(0))
        );
        // An operand out of range.
        let bad = [i(1, 8, 0), i(0, 0, 0), i(0, 0, 0), i(0, 0, 0)];
        assert_eq!(
            Program::new(&routine(&bad, &add, 8, &[4]), &[]).err(),
            Some(Invalid::Index(0))
        );
        // A fourth operand out of range.
        let bad = [
            Instr {
                a: 1,
                b: 2,
                c: 0,
                d: 8,
            },
            i(0, 0, 0),
            i(0, 0, 0),
            i(0, 0, 0),
        ];
        assert_eq!(
            Program::new(&routine(&bad, &add, 8, &[4]), &[]).err(),
            Some(Invalid::Index(0))
        );
        // An output out of range.
        assert_eq!(
            Program::new(&routine(&code, &add, 8, &[8]), &[]).err(),
            Some(Invalid::Index(0))
        );
        // Runs that do not cover the code.
        let long = [Run {
            op: Op::Add,
            len: 8,
        }];
        assert_eq!(
            Program::new(&routine(&code, &long, 12, &[4]), &[]).err(),
            Some(Invalid::Index(0))
        );
        // SinCos writes two registers each: four of them need 8.
        let sc = [Run {
            op: Op::SinCos,
            len: 4,
        }];
        assert_eq!(
            Program::new(&routine(&code, &sc, 11, &[4]), &[]).err(),
            Some(Invalid::Index(0))
        );
        assert!(Program::new(&routine(&code, &sc, 12, &[4]), &[]).is_ok());
    }
}
