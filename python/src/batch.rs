//! Evaluation of one or two table functions over a batch of points: the rows are split into contiguous chunks, one scoped thread
//! per chunk (`std::thread::scope`; the caller has released the GIL), and row i is the very call a single point makes, so a batch
//! equals the loop over its rows bit for bit.

use crate::args::View;
use feedlin::{Args, LawError, Model};

/// What a law's refusal of a point (singular, or b and beta not finite) does to a call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnSingular {
    /// The call raises `SingularError` (or `NonFiniteError`) for the first such row.
    Raise,
    /// That row's outputs are NaN and its entry of the returned mask is true.
    Nan,
}

/// Fewer rows than this per thread are not worth a thread: spawning and joining one costs tens of microseconds, and with 1000
/// tri-rotor b, beta points (about 250 us) two threads only broke even with one (python/bench/vs_casadi.py).
pub const MIN_ROWS_PER_THREAD: usize = 1024;

/// The arguments of every row: each kind the same for all rows or one row per point.
#[derive(Clone, Copy, Debug, Default)]
pub struct Views<'a> {
    pub x: View<'a>,
    pub xa: View<'a>,
    pub u: View<'a>,
    pub xdot: View<'a>,
    pub v: View<'a>,
    pub p: View<'a>,
}

impl<'a> Views<'a> {
    fn args(&self, i: usize) -> Args<'a> {
        Args {
            x: self.x.row(i),
            xa: self.xa.row(i),
            u: self.u.row(i),
            xdot: self.xdot.row(i),
            v: self.v.row(i),
            p: self.p.row(i),
        }
    }
}

/// A batch to evaluate: which functions (table index, values per point), on which arguments.
pub struct Job<'a> {
    pub model: &'static dyn Model,
    pub fns: &'a [(usize, usize)],
    pub views: Views<'a>,
}

/// The first row (lowest index) a function refused, and why.
#[derive(Debug)]
pub struct Failure {
    pub row: usize,
    /// Position in [`Job::fns`].
    pub function: usize,
    pub error: LawError,
}

/// Evaluated batch: per function its values (row-major, `n` points), and per row whether a law refused it ([`OnSingular::Nan`]).
pub struct Output {
    pub values: Vec<Vec<f64>>,
    pub refused: Vec<bool>,
}

/// Evaluates `n` points on up to `threads` threads (at least [`MIN_ROWS_PER_THREAD`] rows each).
pub fn run(job: &Job<'_>, n: usize, mode: OnSingular, threads: usize) -> Result<Output, Failure> {
    let mut values: Vec<Vec<f64>> = job.fns.iter().map(|&(_, len)| vec![0.0; n * len]).collect();
    let mut refused = vec![false; n];
    let threads = threads.clamp(1, n.div_ceil(MIN_ROWS_PER_THREAD).max(1));
    if threads == 1 || n == 0 {
        let mut outs: Vec<&mut [f64]> = values.iter_mut().map(|v| v.as_mut_slice()).collect();
        rows(job, 0, &mut outs, &mut refused, mode)?;
        return Ok(Output { values, refused });
    }
    let per = n.div_ceil(threads);
    // Per chunk of rows, the matching chunk of every function's output.
    let mut chunks: Vec<Vec<&mut [f64]>> = (0..n.div_ceil(per)).map(|_| Vec::new()).collect();
    for (v, &(_, len)) in values.iter_mut().zip(job.fns) {
        for (c, part) in chunks.iter_mut().zip(v.chunks_mut(per * len.max(1))) {
            c.push(part);
        }
    }
    let results: Vec<Result<(), Failure>> = std::thread::scope(|s| {
        let handles: Vec<_> = chunks
            .into_iter()
            .zip(refused.chunks_mut(per))
            .enumerate()
            .map(|(t, (mut outs, flags))| {
                s.spawn(move || rows(job, t * per, &mut outs, flags, mode))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    // Chunks are in row order, so the first failing chunk holds the lowest failing row.
    if let Some(f) = results.into_iter().find_map(Result::err) {
        return Err(f);
    }
    Ok(Output { values, refused })
}

/// Rows `start..start + flags.len()` into `outs` (each function's slice for exactly those rows).
fn rows(
    job: &Job<'_>,
    start: usize,
    outs: &mut [&mut [f64]],
    flags: &mut [bool],
    mode: OnSingular,
) -> Result<(), Failure> {
    for (r, flag) in flags.iter_mut().enumerate() {
        let a = job.views.args(start + r);
        for (k, &(index, len)) in job.fns.iter().enumerate() {
            let out = &mut outs[k][r * len..(r + 1) * len];
            match job.model.call(index, &a, out) {
                Ok(()) => {}
                Err(LawError::Singular { .. } | LawError::NonFinite) if mode == OnSingular::Nan => {
                    out.fill(f64::NAN);
                    *flag = true;
                }
                Err(error) => {
                    return Err(Failure {
                        row: start + r,
                        function: k,
                        error,
                    })
                }
            }
        }
    }
    Ok(())
}
