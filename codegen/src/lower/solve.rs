//! The guarded linear solves of the laws, decided once for every backend: which solve each system's law calls (pattern-specialised,
//! dense unrolled, or the generic loop), from beta's structural pattern, and the elimination schedule an unrolled solve performs
//! (row swaps, pivots, eliminations, with structural zeros skipped). The printers (backend/rust/lu.rs, backend/c/lu.rs) spell it.

use crate::lower::plan::{linearisation, Item, Plan, System};
use crate::symbolic::derive::Derivation;

/// Up to this size the solve is unrolled; beyond it the straight-line code (about n^3 / 3 statements) would cost more compile time than it saves.
pub(crate) const MAX_UNROLLED: usize = 8;

/// True when the unrolled solve of a matrix with this pattern is no larger than the dense one at [`MAX_UNROLLED`]: any size up to that,
/// and sparse matrices beyond it (the scaling study's diagonal 32 x 32 beta_f becomes 32 divisions instead of the generic O(n^3) loop).
pub(crate) fn worth_unrolling(pat: &[Vec<bool>]) -> bool {
    let n = pat.len();
    if n <= MAX_UNROLLED {
        return true;
    }
    let work = |steps: &[Step]| -> usize {
        steps
            .iter()
            .map(|s| match s {
                Step::Swap { cols, .. } => cols.len() + 1,
                Step::Pivot(_) => 1,
                Step::Elim { cols, .. } => cols.len() + 1,
            })
            .sum()
    };
    work(&schedule(pat).0) <= work(&schedule(&dense(MAX_UNROLLED)).0)
}

/// A dense pattern: every entry may be nonzero.
pub fn dense(n: usize) -> Vec<Vec<bool>> {
    vec![vec![true; n]; n]
}

/// True when some entry of the pattern is structurally zero.
pub(crate) fn has_zeros(pat: &[Vec<bool>]) -> bool {
    pat.iter().flatten().any(|&nz| !nz)
}

/// One step of the elimination schedule, decided at generation time from the pattern (both printers walk it: backend/rust/lu.rs and backend/c/lu.rs).
pub enum Step {
    /// Rows k and i exchange their entries in `cols` (from column k on, where either can be nonzero) and their right-hand sides: `cond` is false for a swap that always happens.
    Swap {
        k: usize,
        i: usize,
        cond: bool,
        cols: Vec<usize>,
    },
    /// Pivot k: its magnitude enters the margin and its reciprocal is taken.
    Pivot(usize),
    /// Row i loses `l_ik` times row k, in the listed columns (structurally nonzero in row k).
    Elim {
        i: usize,
        k: usize,
        cols: Vec<usize>,
    },
}

/// The elimination schedule of an n x n matrix with structural pattern `pat` (true: may be nonzero), and the final pattern of the working matrix (U above, L below the diagonal).
/// Also which entries the elimination ever touches (the others are never declared).
pub fn schedule(pat: &[Vec<bool>]) -> (Vec<Step>, Vec<Vec<bool>>, Vec<Vec<bool>>) {
    let n = pat.len();
    let mut p: Vec<Vec<bool>> = pat.to_vec();
    let mut touched: Vec<Vec<bool>> = pat.to_vec();
    let mut steps = vec![];
    for k in 0..n {
        // Partial pivoting among the rows that can be nonzero in column k, in order (the last of equal magnitudes wins, as in the generic solve).
        for i in k + 1..n {
            if !p[i][k] {
                continue;
            }
            let cond = p[k][k];
            let cols: Vec<usize> = (k..n).filter(|&j| p[k][j] || p[i][j]).collect();
            for &j in &cols {
                touched[k][j] = true;
                touched[i][j] = true;
            }
            steps.push(Step::Swap { k, i, cond, cols });
            let (top, bottom) = p.split_at_mut(i);
            for (x, y) in top[k][k..].iter_mut().zip(&mut bottom[0][k..]) {
                if cond {
                    let u = *x || *y;
                    (*x, *y) = (u, u);
                } else {
                    std::mem::swap(x, y);
                }
            }
        }
        steps.push(Step::Pivot(k));
        for i in k + 1..n {
            if !p[i][k] {
                continue;
            }
            let cols: Vec<usize> = (k + 1..n).filter(|&j| p[k][j]).collect();
            for &j in &cols {
                p[i][j] = true;
                touched[i][j] = true;
            }
            steps.push(Step::Elim { i, k, cols });
        }
    }
    (steps, p, touched)
}

/// The structural pattern of a system's beta (true: the entry may be nonzero; false: the literal 0).
pub(crate) fn beta_pattern(d: &Derivation, s: System) -> Vec<Vec<bool>> {
    let fl = linearisation(d, s).expect("planned systems exist");
    fl.beta
        .iter()
        .map(|r| r.iter().map(|t| !t.expr.is_zero_literal()).collect())
        .collect()
}

/// The solve a system's law calls.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solve {
    /// Unrolled for this system's beta pattern (it has structural zeros and unrolling pays: [`worth_unrolling`]).
    Pattern,
    /// The dense unrolled solve of this size (up to [`MAX_UNROLLED`]).
    Dense(usize),
    /// The generic loop of this size (beyond [`MAX_UNROLLED`], a dense or not sparse enough beta).
    Generic(usize),
}

/// The solve of a system with beta pattern `pat`.
pub(crate) fn solve_for(pat: &[Vec<bool>]) -> Solve {
    let n = pat.len();
    if has_zeros(pat) && worth_unrolling(pat) {
        Solve::Pattern
    } else if n <= MAX_UNROLLED {
        Solve::Dense(n)
    } else {
        Solve::Generic(n)
    }
}

/// A matrix's structural pattern: true where an entry may be nonzero.
pub(crate) type Pattern = Vec<Vec<bool>>;

/// Every solve a plan's functions call, decided once for every backend: each printer prints these and no others.
pub struct Solves {
    /// Per planned system, the solve its law calls, its beta pattern, and whether the plan has a law for it (a backend that prints
    /// only what is called, such as C with its unused-function warnings, skips the others).
    pub systems: Vec<SystemSolve>,
    /// The two-stage law's factor-once solve of the plant's beta (u, then u' on the same factors), where the plan has the fused
    /// two-stage functions and the plant's solve unrolls: the plant beta's pattern.
    pub factor_once: Option<Pattern>,
    /// The split beta = L K's two factorisations (L's pattern, K's), where the plan has `b_beta_left` and both unroll.
    pub split: Option<(Pattern, Pattern)>,
}

/// One system's solve.
pub struct SystemSolve {
    pub system: System,
    pub solve: Solve,
    pub pattern: Pattern,
    pub has_law: bool,
}

impl Solves {
    /// The solve system `s`'s law calls.
    pub fn of(&self, s: System) -> Option<Solve> {
        self.systems.iter().find(|x| x.system == s).map(|x| x.solve)
    }

    /// True when the plan has everything the two-stage kernels call (the fused two-stage functions with the plant's beta factored
    /// once, the reference map with its Jacobian, the actuator subsystem's law): a backend that has kernels gives them to this model.
    pub(crate) fn two_stage_kernels(&self, plan: &Plan) -> bool {
        let has = |f: fn(&Item) -> bool| plan.items.iter().any(f);
        self.factor_once.is_some()
            && has(|i| matches!(i, Item::ReferenceWithJacobian))
            && plan.systems.contains(&System::Actuator)
    }

    /// True when the kernels can also run on two lanes: every solve they call unrolls (the actuator law's too; the generic solve
    /// has no lane version).
    pub(crate) fn two_lane_kernels(&self, plan: &Plan) -> bool {
        self.two_stage_kernels(plan)
            && !matches!(self.of(System::Actuator), Some(Solve::Generic(_)))
    }

    /// The sizes of the dense unrolled solves the systems call, once each, ascending.
    pub(crate) fn dense_sizes(&self) -> Vec<usize> {
        let sizes: std::collections::BTreeSet<usize> = self
            .systems
            .iter()
            .filter_map(|x| match x.solve {
                Solve::Dense(n) => Some(n),
                _ => None,
            })
            .collect();
        sizes.into_iter().collect()
    }
}

/// The solves of a plan.
pub fn solves(d: &Derivation, plan: &Plan) -> Solves {
    let has = |f: fn(&Item) -> bool| plan.items.iter().any(f);
    let systems = plan
        .systems
        .iter()
        .map(|&s| {
            let pattern = beta_pattern(d, s);
            SystemSolve {
                system: s,
                solve: solve_for(&pattern),
                has_law: plan
                    .items
                    .iter()
                    .any(|i| matches!(i, Item::Law(t) | Item::Alpha(t) if *t == s)),
                pattern,
            }
        })
        .collect();
    let plant = beta_pattern(d, System::Plant);
    let factor_once =
        (has(|i| matches!(i, Item::BBetaRates)) && worth_unrolling(&plant)).then_some(plant);
    Solves {
        systems,
        factor_once,
        split: split_patterns(d, plan),
    }
}

/// The structural patterns of L and K where the plan has the split beta = L K and both solves unroll.
fn split_patterns(d: &Derivation, plan: &Plan) -> Option<(Pattern, Pattern)> {
    if !plan.items.iter().any(|i| matches!(i, Item::BBetaLeft)) {
        return None;
    }
    let split = d.plant_split.as_ref()?;
    let lp: Pattern = split
        .l
        .iter()
        .map(|r| r.iter().map(|t| !t.expr.is_zero_literal()).collect())
        .collect();
    let kp: Pattern = split
        .rows
        .iter()
        .map(|&k| {
            d.g.iter()
                .map(|col| !col[k].expr.is_zero_literal())
                .collect()
        })
        .collect();
    (worth_unrolling(&lp) && worth_unrolling(&kp)).then_some((lp, kp))
}
