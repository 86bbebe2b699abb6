//! Monte Carlo campaigns (issue 21): closed-loop runs of one case with dispersed parameters and initial states, each run drawn from a
//! generator seeded by the campaign seed and the run's index only, judged by one documented success criterion, and the statistics of
//! a campaign (success probability with its Wilson interval, quantiles, the most influential dispersions, the worst runs).
//!
//! - **Dispersions** ([`Draw`]): the spec's `[uncertainty]` ([`feedlin_model::Dispersion`]: a parameter as a factor of its nominal
//!   value, or a plant state's initial value in its own unit) and, for every parameter the spec does not disperse, an optional
//!   normal factor N(1, (PCT/100)^2) (`--disperse-params PCT`). A parameter's factor drawn from a normal distribution is redrawn while
//!   it is not positive (a truncated normal: a factor of zero or below would flip the sign of a mass or a time constant); after
//!   [`MAX_REDRAWS`] draws in a row that are not, the draw fails and so does the campaign ([`draw_values`] says which parameter and
//!   distribution), never a silent fallback. Whatever the distribution, a parameter whose nominal value is positive never runs with a
//!   drawn value that is not positive and finite: such a draw is an error too.
//!   A dispersed parameter changes the plant; the controller is given the drawn value only where the spec says `known = true`,
//!   otherwise it keeps its nominal value (the value after `--param` and `--model-error`). An initial value replaces the case's.
//! - **Seeding**: run i draws from [`run_rng`]`(seed, i)`, SplitMix64 started at mix(mix(seed) + i) (mix: SplitMix64's finaliser, a
//!   bijection), in the order of [`Draw`]s (spec entries in file order, then the `--disperse-params` ones in `[parameters]` order); a
//!   normal value takes two uniforms (Box-Muller, cosine branch). So run i is the same whatever the sharding or the thread count.
//! - **Success** ([`SUCCESS_CRITERION`]): not diverged, not singular, internally stable (every state within its bound and none still
//!   growing, [`super::internal`]), and the final error (largest output error at the end) below the tolerance.

use super::{simulate, Config};
use feedlin_model::{DispersionOn, Distribution, Model, Rng};

/// The success criterion in words (recorded in `summary.json`).
pub const SUCCESS_CRITERION: &str = "not diverged (no state above 1e4, no output error above 100 or ten times the largest |reference|, every state within its bound), not singular (the law could be evaluated everywhere), internally stable (no state that is not an output still growing at the end), and final error (largest |y - y_d| at the end) below tol";

/// The 97.5 % quantile of the standard normal distribution (two-sided 95 %).
pub const Z95: f64 = 1.959_963_984_540_054;

/// One dispersed quantity of a campaign.
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    /// Column name: the parameter's name, or `initial.STATE`.
    pub name: String,
    pub on: DispersionOn,
    /// Index in `[parameters]` or `[states]` order.
    pub index: usize,
    pub distribution: Distribution,
    /// The controller is given the drawn parameter value.
    pub known: bool,
    /// Where it comes from: `spec` (the spec's `[uncertainty]`) or `--disperse-params`.
    pub source: &'static str,
}

impl Draw {
    /// The distribution as text, e.g. `normal(1, 0.1) x nominal`.
    pub fn describe(&self) -> String {
        let d = match self.distribution {
            Distribution::Normal { mean, sd } => format!("normal(mean {mean}, sd {sd})"),
            Distribution::Uniform { lo, hi } => format!("uniform({lo}, {hi})"),
        };
        match self.on {
            DispersionOn::Param => format!("{d} x nominal"),
            DispersionOn::Initial => d,
        }
    }
}

/// The dispersions of a campaign: the spec's `[uncertainty]` unless `spec` is false, then a normal factor with sd `pct` % on every parameter not already dispersed.
pub fn draws(model: &dyn Model, spec: bool, pct: Option<f64>) -> Vec<Draw> {
    let info = model.info();
    let mut out: Vec<Draw> = Vec::new();
    if spec {
        for d in info.uncertainty {
            let name = match d.on {
                DispersionOn::Param => info.param_names[d.index].to_string(),
                DispersionOn::Initial => format!("initial.{}", info.state_names[d.index]),
            };
            out.push(Draw {
                name,
                on: d.on,
                index: d.index,
                distribution: d.distribution,
                known: d.known,
                source: "spec",
            });
        }
    }
    if let Some(pct) = pct.filter(|p| *p > 0.0) {
        for (i, n) in info.param_names.iter().enumerate() {
            if out
                .iter()
                .any(|d| d.on == DispersionOn::Param && d.index == i)
            {
                continue;
            }
            out.push(Draw {
                name: n.to_string(),
                on: DispersionOn::Param,
                index: i,
                distribution: Distribution::Normal {
                    mean: 1.0,
                    sd: pct / 100.0,
                },
                known: false,
                source: "--disperse-params",
            });
        }
    }
    out
}

/// SplitMix64's finaliser: a bijection of u64 that mixes every bit.
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of run `i` of a campaign with seed `seed`: depends on these two numbers only.
pub fn run_rng(seed: u64, i: u64) -> Rng {
    Rng(mix(mix(seed).wrapping_add(i)))
}

/// A standard normal value (Box-Muller, cosine branch: two uniforms per value).
pub fn normal(rng: &mut Rng) -> f64 {
    let u1 = 1.0 - rng.uniform(); // (0, 1]
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// How many draws in a row a parameter factor from a normal distribution may be non-positive before the draw fails.
pub const MAX_REDRAWS: usize = 1000;

/// A value of `d`; a parameter factor from a normal distribution is redrawn while it is not positive, at most [`MAX_REDRAWS`] times.
fn sample(rng: &mut Rng, d: &Draw) -> Result<f64, String> {
    match d.distribution {
        Distribution::Uniform { lo, hi } => Ok(rng.range(lo, hi)),
        Distribution::Normal { mean, sd } => {
            for _ in 0..MAX_REDRAWS {
                let v = mean + sd * normal(rng);
                if d.on == DispersionOn::Initial || v > 0.0 {
                    return Ok(v);
                }
            }
            Err(format!(
                "{MAX_REDRAWS} draws in a row of {} were not positive: this distribution leaves the parameter's domain; narrow it or move its mean away from 0",
                d.describe()
            ))
        }
    }
}

/// The drawn values of run `i`: per [`Draw`], the parameter's value (nominal times the drawn factor) or the initial state's value.
/// Fails, naming the run, the dispersion and its distribution, when a factor cannot be drawn or when a parameter whose nominal value is
/// positive would get a value that is not positive and finite (a uniform factor range reaching 0, an overflow).
pub fn draw_values(base: &Config, draws: &[Draw], seed: u64, i: u64) -> Result<Vec<f64>, String> {
    let mut rng = run_rng(seed, i);
    draws
        .iter()
        .map(|d| {
            let why = |e: String| format!("run {i}: {}: {e}", d.name);
            let v = sample(&mut rng, d).map_err(why)?;
            match d.on {
                DispersionOn::Param => {
                    let nominal = base.plant_params[d.index];
                    let value = nominal * v;
                    if nominal > 0.0 && !(value > 0.0 && value.is_finite()) {
                        return Err(why(format!(
                            "drew the factor {v:e} of {}, which makes the value {value:e} of a parameter whose nominal value {nominal:e} is positive",
                            d.describe()
                        )));
                    }
                    Ok(value)
                }
                DispersionOn::Initial if !v.is_finite() => Err(why(format!(
                    "drew {v} from {}",
                    d.describe()
                ))),
                DispersionOn::Initial => Ok(v),
            }
        })
        .collect()
}

/// The configuration of one run: `base` with the drawn values applied (plant parameters, the controller's where known, initial states over the case's).
pub fn apply(base: &Config, draws: &[Draw], values: &[f64]) -> Config {
    let mut cfg = base.clone();
    for (d, &v) in draws.iter().zip(values) {
        match d.on {
            DispersionOn::Param => {
                cfg.plant_params[d.index] = v;
                if d.known {
                    cfg.ctrl_params[d.index] = v;
                }
            }
            DispersionOn::Initial => cfg.initial.push((d.index, v)),
        }
    }
    cfg
}

/// Why a run is not a success (or `ok`).
pub const REASONS: [&str; 6] = [
    "ok",
    "diverged",
    "singular",
    "not_internally_stable",
    "final_error_above_tol",
    "setup_failed",
];

/// The result of one run: one row of `runs.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    pub run: u64,
    pub success: bool,
    /// One of [`REASONS`].
    pub reason: &'static str,
    pub diverged: bool,
    pub singular: bool,
    pub internal_stable: bool,
    pub t_diverged: Option<f64>,
    pub settling_time_s: Option<f64>,
    /// None when the run could not be set up.
    pub final_error: Option<f64>,
    /// The largest per-output tracking RMS.
    pub tracking_rms_max: Option<f64>,
    pub inner_error_max: Option<f64>,
    /// The drawn values, per [`Draw`].
    pub drawn: Vec<f64>,
    /// Runs on the estimate: the run's time-averaged NEES and NIS (None otherwise, or where the filter made no update).
    pub nees_mean: Option<f64>,
    pub nis_mean: Option<f64>,
    /// Runs on the estimate: the filter's measurement updates (None where it made none), and per state (in `[states]` order) the
    /// RMS of x_hat - x over them (None where not finite); empty for a campaign on the true state. A campaign pools these over its
    /// runs ([`pooled_rms`]), so runs.csv carries them and a merge recomputes the same value.
    pub updates: Option<u64>,
    pub rms_error: Vec<Option<f64>>,
}

/// Per state, the RMS of the estimation error over every update of every run that has one: sqrt(sum_r k_r rms_r^2 / sum_r k_r) over
/// the runs with k_r updates and a finite rms_r for that state (the runs' samples pooled, as `simulate` pools one run's); None for a
/// state no run estimated finitely. `n` is the state count.
pub fn pooled_rms(rows: &[RunResult], n: usize) -> Vec<Option<f64>> {
    (0..n)
        .map(|i| {
            let (mut sq, mut k) = (0.0, 0u64);
            for r in rows {
                if let (Some(u), Some(Some(e))) = (r.updates, r.rms_error.get(i)) {
                    sq += u as f64 * e * e;
                    k += u;
                }
            }
            (k > 0).then(|| (sq / k as f64).sqrt())
        })
        .collect()
}

/// Runs run `i` (no file output) and judges it.
pub fn run_one(
    model: &dyn Model,
    base: &Config,
    draws: &[Draw],
    seed: u64,
    tol: f64,
    i: u64,
) -> Result<RunResult, String> {
    let drawn = draw_values(base, draws, seed, i)?;
    let cfg = run_config(base, draws, &drawn, seed, i);
    let n_est = if cfg.estimator.is_some() {
        model.info().state_names.len()
    } else {
        0
    };
    Ok(judge(i, drawn, simulate(model, &cfg), tol, n_est))
}

/// The configuration run `i` (with the drawn `values`) runs on: [`apply`], and on the estimate the run's own noise seed and a drawn
/// initial estimate error (what its run record carries, so `simulate --replay` runs the same).
pub fn run_config(base: &Config, draws: &[Draw], values: &[f64], seed: u64, i: u64) -> Config {
    let mut cfg = apply(base, draws, values);
    if let Some(e) = &mut cfg.estimator {
        // Each run its own noise and its own initial estimate error, from (noise seed, campaign seed, run) only.
        e.noise_seed = run_noise_seed(e.noise_seed, seed, i);
        e.draw_initial = true;
    }
    cfg
}

/// The noise seed of run `i` of a campaign on the estimate.
pub fn run_noise_seed(noise_seed: u64, seed: u64, i: u64) -> u64 {
    mix(mix(noise_seed ^ mix(seed)).wrapping_add(i))
}

/// Runs `i` and `i + 1` together on the model's two-lane kernels where the pair can run that way ([`super::simulate_pair`]: exactly the
/// results of two [`run_one`] calls), otherwise one after the other.
pub fn run_two(
    model: &dyn Model,
    base: &Config,
    draws: &[Draw],
    seed: u64,
    tol: f64,
    i: [u64; 2],
) -> Result<[RunResult; 2], String> {
    if base.estimator.is_some() {
        // The two-lane loop has no estimator.
        return Ok([
            run_one(model, base, draws, seed, tol, i[0])?,
            run_one(model, base, draws, seed, tol, i[1])?,
        ]);
    }
    let drawn = [
        draw_values(base, draws, seed, i[0])?,
        draw_values(base, draws, seed, i[1])?,
    ];
    let cfgs = [apply(base, draws, &drawn[0]), apply(base, draws, &drawn[1])];
    match super::simulate_pair(model, [&cfgs[0], &cfgs[1]]) {
        Some([a, b]) => {
            let [d0, d1] = drawn;
            Ok([judge(i[0], d0, a, tol, 0), judge(i[1], d1, b, tol, 0)])
        }
        None => Ok([
            run_one(model, base, draws, seed, tol, i[0])?,
            run_one(model, base, draws, seed, tol, i[1])?,
        ]),
    }
}

/// Judges run `i`'s simulation (`n_est`: the state count of a run on the estimate, 0 otherwise).
fn judge(
    i: u64,
    drawn: Vec<f64>,
    sim: Result<super::Run, String>,
    tol: f64,
    n_est: usize,
) -> RunResult {
    match sim {
        Err(_) => RunResult {
            run: i,
            success: false,
            reason: "setup_failed",
            diverged: false,
            singular: false,
            internal_stable: false,
            t_diverged: None,
            settling_time_s: None,
            final_error: None,
            tracking_rms_max: None,
            inner_error_max: None,
            drawn,
            nees_mean: None,
            nis_mean: None,
            updates: None,
            rms_error: vec![None; n_est],
        },
        Ok(r) => {
            let s = &r.summary;
            // A run stopped before its first sample has no final error of its own (the summary's is the start's).
            let fe = (s.final_error.is_finite() && !(s.diverged && r.t.is_empty()))
                .then_some(s.final_error);
            let reason = if s.diverged {
                "diverged"
            } else if s.singular {
                "singular"
            } else if !s.internal_stable {
                "not_internally_stable"
            } else if fe.is_none_or(|e| e >= tol) {
                "final_error_above_tol"
            } else {
                "ok"
            };
            let rms = s
                .tracking_rms
                .iter()
                .copied()
                .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
            RunResult {
                run: i,
                success: reason == "ok",
                reason,
                diverged: s.diverged,
                singular: s.singular,
                internal_stable: s.internal_stable,
                t_diverged: s.t_diverged,
                settling_time_s: s.settling_time_s,
                final_error: fe,
                tracking_rms_max: rms.filter(|v| v.is_finite()),
                inner_error_max: s.inner_error_max.filter(|v| v.is_finite()),
                drawn,
                nees_mean: s
                    .estimation
                    .as_ref()
                    .map(|e| e.nees_mean)
                    .filter(|v| v.is_finite()),
                nis_mean: s
                    .estimation
                    .as_ref()
                    .map(|e| e.nis_mean)
                    .filter(|v| v.is_finite()),
                updates: s.estimation.as_ref().map(|e| e.updates as u64),
                rms_error: match &s.estimation {
                    Some(e) => e
                        .rms_error
                        .iter()
                        .map(|(_, v)| Some(*v).filter(|v| v.is_finite()))
                        .collect(),
                    None => vec![None; n_est],
                },
            }
        }
    }
}

/// The run indices of shard `index` of `count` among `runs`: i with i mod count = index.
pub fn shard_runs(runs: u64, index: u64, count: u64) -> impl Iterator<Item = u64> {
    (index..runs).step_by(count.max(1) as usize)
}

#[allow(
    clippy::too_many_arguments,
    reason = "the campaign's settings, one call per campaign"
)]
/// Runs `indices` on `threads` threads (each pulls the next index, or with `lanes` = 2 the next two, from a shared counter and runs two
/// together with [`run_two`]) and returns the results in index order, whatever the thread count or lanes (a run's result does not depend
/// on either); `step` is called after each run. A run whose values cannot be drawn stops every thread and is the error (the earliest
/// such run among those the threads reached).
pub fn run_all(
    model: &dyn Model,
    base: &Config,
    draws: &[Draw],
    seed: u64,
    tol: f64,
    indices: &[u64],
    threads: usize,
    lanes: usize,
    step: &(dyn Fn() + Sync),
) -> Result<Vec<RunResult>, String> {
    let chunk = lanes.clamp(1, 2);
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let threads = threads.max(1).min(indices.len().max(1));
    type Mine = Result<Vec<(usize, RunResult)>, (usize, String)>;
    let parts: Vec<Mine> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| -> Mine {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(chunk, Ordering::Relaxed);
                        if k >= indices.len() || stop.load(Ordering::Relaxed) {
                            break Ok(mine);
                        }
                        let failed = |e: String| {
                            stop.store(true, Ordering::Relaxed);
                            (k, e)
                        };
                        if chunk == 2 && k + 1 < indices.len() {
                            let [a, b] = run_two(
                                model,
                                base,
                                draws,
                                seed,
                                tol,
                                [indices[k], indices[k + 1]],
                            )
                            .map_err(failed)?;
                            mine.push((k, a));
                            step();
                            mine.push((k + 1, b));
                        } else {
                            let r = run_one(model, base, draws, seed, tol, indices[k])
                                .map_err(failed)?;
                            mine.push((k, r));
                        }
                        step();
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let mut all = Vec::with_capacity(indices.len());
    let mut first_err: Option<(usize, String)> = None;
    for p in parts {
        match p {
            Ok(mut v) => all.append(&mut v),
            Err(e) => {
                if first_err.as_ref().is_none_or(|f| e.0 < f.0) {
                    first_err = Some(e);
                }
            }
        }
    }
    if let Some((_, e)) = first_err {
        return Err(e);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, r)| r).collect())
}

/// The Wilson score interval for `successes` out of `n` at normal quantile `z`: the p with (p_hat - p)^2 = z^2 p (1 - p) / n.
pub fn wilson(successes: u64, n: u64, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (s, n) = (successes as f64, n as f64);
    let p = s / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // The exact ends at 0 and n successes.
    let lo = if successes == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if successes as f64 == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (lo, hi)
}

/// The q-quantile (0 <= q <= 1) of sorted values, linear between order statistics (Hyndman and Fan type 7, numpy's default); None when empty.
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// Pearson's correlation of two series of equal length; None when either is constant or there are fewer than 3 points.
pub fn correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len();
    if n < 3 || b.len() != n {
        return None;
    }
    let ma = a.iter().sum::<f64>() / n as f64;
    let mb = b.iter().sum::<f64>() / n as f64;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// How strongly each dispersion goes with the outcome, strongest first: where some runs failed and some succeeded, the correlation of
/// the drawn value with failure (point-biserial; positive: larger values fail more often), otherwise with log10 of the final error.
/// Returns (draw index, correlation, what it is correlated with).
pub fn influence(rows: &[RunResult], ndraws: usize) -> (Vec<(usize, f64)>, &'static str) {
    let failed = rows.iter().filter(|r| !r.success).count();
    let against_failure = failed > 0 && failed < rows.len();
    let (ys, pick): (Vec<f64>, Vec<&RunResult>) = if against_failure {
        (
            rows.iter()
                .map(|r| f64::from(u8::from(!r.success)))
                .collect(),
            rows.iter().collect(),
        )
    } else {
        let kept: Vec<&RunResult> = rows
            .iter()
            .filter(|r| r.final_error.is_some_and(|e| e > 0.0))
            .collect();
        (
            kept.iter()
                .map(|r| r.final_error.unwrap_or(1.0).log10())
                .collect(),
            kept,
        )
    };
    let mut out: Vec<(usize, f64)> = (0..ndraws)
        .filter_map(|k| {
            let xs: Vec<f64> = pick.iter().map(|r| r.drawn[k]).collect();
            correlation(&xs, &ys).map(|c| (k, c))
        })
        .collect();
    out.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()).then(a.0.cmp(&b.0)));
    (
        out,
        if against_failure {
            "failure"
        } else {
            "log10 final error"
        },
    )
}

/// Orders runs worst first: failures before successes (in [`REASONS`] order reversed: setup failures, then final error, internal
/// stability, singular, diverged, earliest divergence first), then by final error, largest first; ties by run index.
pub fn worst_first(rows: &[RunResult]) -> Vec<usize> {
    let rank = |r: &RunResult| -> u8 {
        match r.reason {
            "setup_failed" => 0,
            "diverged" => 1,
            "singular" => 2,
            "not_internally_stable" => 3,
            "final_error_above_tol" => 4,
            _ => 5,
        }
    };
    let mut idx: Vec<usize> = (0..rows.len()).collect();
    idx.sort_by(|&a, &b| {
        let (ra, rb) = (&rows[a], &rows[b]);
        rank(ra)
            .cmp(&rank(rb))
            .then_with(|| {
                let ta = ra.t_diverged.unwrap_or(f64::INFINITY);
                let tb = rb.t_diverged.unwrap_or(f64::INFINITY);
                ta.total_cmp(&tb)
            })
            .then_with(|| {
                let ea = ra.final_error.unwrap_or(f64::INFINITY);
                let eb = rb.final_error.unwrap_or(f64::INFINITY);
                eb.total_cmp(&ea)
            })
            .then(ra.run.cmp(&rb.run))
    });
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_bounds_solve_the_score_equation_and_contain_the_estimate() {
        for &(s, n) in &[
            (1u64, 10u64),
            (5, 10),
            (9, 10),
            (37, 40),
            (9_500, 10_000),
            (3, 1000),
        ] {
            let (lo, hi) = wilson(s, n, Z95);
            let p = s as f64 / n as f64;
            assert!(lo < p && p < hi, "{s}/{n}: [{lo}, {hi}]");
            for b in [lo, hi] {
                let lhs = (p - b).powi(2);
                let rhs = Z95 * Z95 * b * (1.0 - b) / n as f64;
                assert!(
                    (lhs - rhs).abs() <= 1e-12 * rhs.max(1e-300),
                    "{s}/{n} bound {b}: {lhs} vs {rhs}"
                );
            }
            // Symmetry: failures have the mirrored interval.
            let (lo2, hi2) = wilson(n - s, n, Z95);
            assert!((lo2 - (1.0 - hi)).abs() < 1e-12 && (hi2 - (1.0 - lo)).abs() < 1e-12);
        }
        let (lo, hi) = wilson(0, 20, Z95);
        assert_eq!(lo, 0.0);
        assert!(hi > 0.0 && hi < 1.0);
        assert_eq!(wilson(20, 20, Z95).1, 1.0);
    }

    #[test]
    fn run_streams_depend_on_seed_and_index_only_and_differ_between_runs() {
        let a: Vec<f64> = (0..4).map(|_| run_rng(7, 123).uniform()).collect();
        assert!(
            a.windows(2).all(|w| w[0] == w[1]),
            "same (seed, i), same first draw"
        );
        let firsts: Vec<u64> = (0..1000)
            .map(|i| run_rng(7, i).uniform().to_bits())
            .collect();
        let mut sorted = firsts.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(
            sorted.len(),
            firsts.len(),
            "distinct runs start differently"
        );
        assert_ne!(run_rng(7, 5).uniform(), run_rng(8, 5).uniform());
    }

    #[test]
    fn normal_draws_have_the_moments_of_a_standard_normal() {
        let n = 200_000;
        let mut rng = run_rng(1, 0);
        let v: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let kurt = v.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64 / (var * var);
        // Standard errors: mean 1/sqrt(n) = 0.0022, variance sqrt(2/n) = 0.0032, kurtosis sqrt(24/n) = 0.011.
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.015, "{var}");
        assert!((kurt - 3.0).abs() < 0.06, "{kurt}");
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&v, 1.0), Some(5.0));
        assert_eq!(quantile(&v, 0.5), Some(3.0));
        assert_eq!(quantile(&v, 0.125), Some(1.5));
        assert_eq!(quantile(&[], 0.5), None);
    }

    fn draw(distribution: Distribution) -> (Config, Draw) {
        let m = crate::find("cart_pole").unwrap();
        let base = Config::new(m, super::super::Case::PlantOnly);
        let index = (0..base.plant_params.len())
            .find(|&k| base.plant_params[k] > 0.0)
            .unwrap();
        let d = Draw {
            name: m.info().param_names[index].to_string(),
            on: DispersionOn::Param,
            index,
            distribution,
            known: false,
            source: "spec",
        };
        (base, d)
    }

    #[test]
    fn a_factor_that_cannot_be_drawn_positive_is_an_error_naming_the_parameter_and_distribution() {
        // A normal far below 0: every one of the 1000 redraws is negative, so the draw must fail (it used to fall back to the mean).
        let (base, d) = draw(Distribution::Normal {
            mean: -1.0,
            sd: 0.1,
        });
        let e = draw_values(&base, std::slice::from_ref(&d), 1, 7).unwrap_err();
        assert!(e.starts_with(&format!("run 7: {}: ", d.name)), "{e}");
        assert!(
            e.contains("normal(mean -1, sd 0.1)") && e.contains("1000 draws"),
            "{e}"
        );
        // A uniform factor range reaching below 0 would give a non-positive value: an error, not a run.
        let (base, d) = draw(Distribution::Uniform { lo: -2.0, hi: -1.0 });
        let e = draw_values(&base, std::slice::from_ref(&d), 1, 0).unwrap_err();
        assert!(
            e.contains("uniform(-2, -1)") && e.contains("is positive"),
            "{e}"
        );
    }

    #[test]
    fn a_truncated_normal_factor_never_gives_a_non_positive_parameter() {
        // sd 0.45: about 1.3 % of the raw draws are not positive, every one of them must be redrawn.
        let (base, d) = draw(Distribution::Normal {
            mean: 1.0,
            sd: 0.45,
        });
        let nominal = base.plant_params[d.index];
        let mut min = f64::INFINITY;
        for i in 0..20_000 {
            let v = draw_values(&base, std::slice::from_ref(&d), 3, i).unwrap()[0];
            min = min.min(v / nominal);
        }
        assert!(
            min > 0.0 && min < 0.05,
            "smallest factor {min}: the tail near 0 is drawn, never crossed"
        );
    }

    #[test]
    fn shards_partition_the_runs() {
        let runs = 23;
        let mut all: Vec<u64> = (0..4).flat_map(|i| shard_runs(runs, i, 4)).collect();
        all.sort_unstable();
        assert_eq!(all, (0..runs).collect::<Vec<_>>());
    }
}

/// The 95 % two-sided band of the run-averaged NEES of `runs` runs of an n-state filter: chi-square(runs n) / runs at 2.5 % and
/// 97.5 % (Bar-Shalom, Li and Kirubarajan, Estimation with Applications to Tracking and Navigation, 2001, section 5.4.2), by the
/// Wilson-Hilferty approximation chi2_p(k) = k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3 (relative error below 1e-3 from k = 10 on).
pub fn nees_band95(runs: usize, n: usize) -> (f64, f64) {
    let k = (runs * n) as f64;
    let q = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
    (q(-Z95) / runs as f64, q(Z95) / runs as f64)
}
