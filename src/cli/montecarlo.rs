//! `feedlin montecarlo MODEL --case N --runs K --seed S --out-dir DIR [--shard I/N]` and `feedlin montecarlo-merge DIR... --out-dir OUT` (issue 21).
//!
//! A campaign writes, into its folder: `runs.csv` (one row per run, in run order: result and drawn values), `summary.json` (success
//! probability with its Wilson 95 % interval, quantiles, failures by reason, the most influential dispersions, the worst runs with the
//! command that replays each, the configuration, the campaign's own command and the provenance), `run-NNNNNN.json` for each of the worst
//! runs (what `simulate --replay` reads) and two figures, `histogram.EXT` and `scatter.EXT`. Nothing in them depends on the thread
//! count, the sharding or the clock (times go to stderr), so `montecarlo-merge` of the shards of a campaign rebuilds these files from
//! the shards' `runs.csv` byte for byte: it re-reads the campaign's flags from the shards' `summary.json` (`command`), redraws every
//! run's values from the seed and checks them against the shards' rows, and writes the files as one unsharded run would.

use super::record::{self, Overrides};
use super::simulate::{config, RunOpts};
use super::staging::{self, Kind, Staging};
use super::values;
use super::{CliError, Models};
use crate::plot::{plot_histograms, plot_scatter, Histogram, Scatter};
use crate::sim::montecarlo::{
    self as mc, quantile, wilson, Draw, RunResult, REASONS, SUCCESS_CRITERION, Z95,
};
use crate::sim::{Case, Config};
use crate::Model;
use feedlin_model::DispersionOn;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Map, Value};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone, Debug)]
pub struct MontecarloArgs {
    /// Model name (see `models`)
    #[arg(value_name = "MODEL", required_unless_present = "spec")]
    pub model: Option<String>,
    /// A spec file to load and run in place of MODEL: generated in this process, no compiling (the same located errors as `feedlin-codegen check`, exit 2)
    #[arg(long, value_name = "PATH.toml", conflicts_with = "model")]
    pub spec: Option<std::path::PathBuf>,
    /// The paper's case: 1 plant alone, 2 actuators ignored, 3 two-stage, 4 classical
    #[arg(long, value_name = "N", value_parser = values::case)]
    pub case: Case,
    /// Number of runs of the whole campaign (run indices 0 to K-1), at most 1,000,000 (every row stays in memory for the summary's exact quantiles)
    #[arg(long, value_name = "K", default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=MAX_RUNS))]
    pub runs: u64,
    /// Campaign seed: run i draws from a generator seeded by (seed, i) only
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub seed: u64,
    /// Run only the runs i with i mod N = I (for a cluster; combine the shards with `montecarlo-merge`)
    #[arg(long, value_name = "I/N", value_parser = shard)]
    pub shard: Option<(u64, u64)>,
    /// Success needs a final error (largest |y - y_d| at the end, in the outputs' units) below TOL
    #[arg(long, value_name = "TOL", default_value_t = 0.1, value_parser = values::positive)]
    pub tol: f64,
    /// Also disperse every parameter the spec's [uncertainty] does not: a factor normal(1, PCT/100) of its nominal value, truncated at 0 (redrawn while not positive), PCT in (0, 50); the controller keeps the nominal value
    #[arg(long, value_name = "PCT", value_parser = values::disperse_pct)]
    pub disperse_params: Option<f64>,
    /// Ignore the spec's [uncertainty] table (then only --disperse-params disperses)
    #[arg(long)]
    pub no_spec_dispersions: bool,
    /// How many of the worst runs to list in summary.json and write as run-NNNNNN.json (replayable)
    #[arg(long, value_name = "W", default_value_t = 10)]
    pub worst: usize,
    /// Worker threads (default: every core); the results do not depend on it
    #[arg(long, value_name = "T", value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub threads: Option<u64>,
    /// Runs each thread steps together on the model's two-lane kernels: 2 (where the runs' configuration has them: Case 3 on the fused
    /// kernels, RK4, no limits) or 1; the results do not depend on it
    #[arg(long, value_name = "L", default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=2))]
    pub lanes: u64,
    #[command(flatten)]
    pub opts: RunOpts,
}

#[derive(clap::Args, Clone, Debug)]
pub struct MergeArgs {
    /// The shards' output folders (each with summary.json and runs.csv)
    #[arg(value_name = "DIR", required = true)]
    pub dirs: Vec<PathBuf>,
    /// Folder for the merged campaign (created if missing)
    #[arg(long, value_name = "DIR", value_parser = values::out_dir)]
    pub out_dir: PathBuf,
    /// Print the merged summary.json on stdout instead of its one-line digest
    #[arg(long)]
    pub json: bool,
}

/// Most runs a campaign may have: `montecarlo` and `montecarlo-merge` keep every row (about 200 bytes plus 8 per dispersion) for the
/// summary's exact quantiles, the worst-run ranking and the figures: 1e5 runs of cart_pole Case 1 peaked at 84 MB resident, so 1e6
/// runs need about 0.8 GB.
pub const MAX_RUNS: u64 = 1_000_000;

/// `I/N` with I < N.
fn shard(s: &str) -> Result<(u64, u64), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}` is not I/N (for example 0/4)"))?;
    let i: u64 = i
        .trim()
        .parse()
        .map_err(|_| format!("`{i}` is not a whole number"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| format!("`{n}` is not a whole number"))?;
    if n == 0 || i >= n {
        return Err(format!(
            "`{s}`: the shard index I must be below the shard count N (0 <= I < N)"
        ));
    }
    Ok((i, n))
}

/// The campaign: model, base configuration, dispersions and the flags that define it.
struct Campaign<'a> {
    program: &'a str,
    model: &'static dyn Model,
    args: &'a MontecarloArgs,
    base: Config,
    ov: Overrides,
    draws: Vec<Draw>,
}

impl Campaign<'_> {
    fn new<'a>(
        program: &'a str,
        models: Models,
        a: &'a MontecarloArgs,
    ) -> Result<Campaign<'a>, CliError> {
        let model = super::target(models, a.model.as_deref(), a.spec.as_deref())?;
        if let Some(why) = a.case.unsupported(model.info()) {
            return Err(CliError::Usage(why));
        }
        let (mut base, ov) = config(model, &a.opts, a.case)?;
        // Campaign runs use the fused kernels unless told otherwise.
        base.fused = a.opts.kernels != Some(super::simulate::KernelsArg::Table);
        let draws = mc::draws(model, !a.no_spec_dispersions, a.disperse_params);
        Ok(Campaign {
            program,
            model,
            args: a,
            base,
            ov,
            draws,
        })
    }

    /// The campaign's flags as they repeat it (every value written out; no --shard, --out-dir, --threads or --json).
    fn command(&self) -> Vec<String> {
        let a = self.args;
        let mut c = record::command(
            "montecarlo",
            self.model,
            &self.base,
            &self.ov,
            Some(a.case),
            a.opts.format.ext(),
        );
        for (k, v) in [
            ("--runs", a.runs.to_string()),
            ("--seed", a.seed.to_string()),
            ("--tol", a.tol.to_string()),
            ("--worst", a.worst.to_string()),
        ] {
            c.push(k.into());
            c.push(v);
        }
        if let Some(p) = a.disperse_params {
            c.push("--disperse-params".into());
            c.push(p.to_string());
        }
        if a.no_spec_dispersions {
            c.push("--no-spec-dispersions".into());
        }
        if !self.base.fused {
            c.push("--kernels".into());
            c.push("table".into());
        }
        c
    }

    /// The command that replays run `i` alone (from inside the campaign's folder).
    fn replay(&self, i: u64) -> Vec<String> {
        let mut c = record::command(
            "simulate",
            self.model,
            &self.base,
            &self.ov,
            Some(self.args.case),
            self.args.opts.format.ext(),
        );
        c.push("--replay".into());
        c.push(run_file(i));
        c
    }
}

fn run_file(i: u64) -> String {
    format!("run-{i:06}.json")
}

/// A number, or null for None.
fn opt(v: Option<f64>) -> Value {
    v.map_or(Value::Null, |v| json!(v))
}

/// Count, mean and quantiles of the values (in run order; sorted here).
fn distribution(mut v: Vec<f64>) -> Value {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mean = (n > 0).then(|| v.iter().sum::<f64>() / n as f64);
    let q = |p: f64| opt(quantile(&v, p));
    json!({"count": n, "mean": opt(mean), "min": q(0.0), "p05": q(0.05), "p25": q(0.25), "p50": q(0.5),
           "p75": q(0.75), "p95": q(0.95), "p99": q(0.99), "max": q(1.0)})
}

const CSV_FIXED: [&str; 11] = [
    "run",
    "success",
    "reason",
    "diverged",
    "singular",
    "internal_stable",
    "t_diverged [s]",
    "settling_time [s]",
    "final_error",
    "tracking_rms_max",
    "inner_error_max",
];

/// The columns a campaign on the estimate (`--estimator`) has after [`CSV_FIXED`], then one `rms_error.STATE` per state
/// ([`estimation_columns`]).
const CSV_ESTIMATION: [&str; 3] = ["nees_mean", "nis_mean", "updates"];

/// The estimation columns of a campaign on the estimate with these states (none for `None`).
fn estimation_columns(est: Option<&[&str]>) -> Vec<String> {
    est.map_or_else(Vec::new, |states| {
        CSV_ESTIMATION
            .iter()
            .map(|s| s.to_string())
            .chain(states.iter().map(|s| format!("rms_error.{s}")))
            .collect()
    })
}

/// The state names a campaign's estimation columns are for (None: a campaign on the true state).
fn est_states(c: &Campaign<'_>) -> Option<&'static [&'static str]> {
    c.base
        .estimator
        .is_some()
        .then(|| c.model.info().state_names)
}

/// `runs.csv`: a header, then one row per run in run order; numbers in Rust's shortest round-trip form (so a merge reads back the same
/// bits), empty for none. Written row by row, so the file is never a second copy of the rows in memory.
fn write_csv(
    path: &Path,
    draws: &[Draw],
    rows: &[RunResult],
    est: Option<&[&str]>,
) -> Result<(), CliError> {
    use std::io::Write;
    let fail =
        |e: std::io::Error| CliError::Failed(format!("cannot write {}: {e}", path.display()));
    let file = std::fs::File::create(path).map_err(fail)?;
    let mut w = std::io::BufWriter::new(file);
    let mut header = CSV_FIXED.join(",");
    for col in estimation_columns(est) {
        header.push(',');
        header.push_str(&col);
    }
    for d in draws {
        header.push(',');
        header.push_str(&d.name);
    }
    writeln!(w, "{header}").map_err(fail)?;
    let o = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for r in rows {
        write!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{}",
            r.run,
            r.success,
            r.reason,
            r.diverged,
            r.singular,
            r.internal_stable,
            o(r.t_diverged),
            o(r.settling_time_s),
            o(r.final_error),
            o(r.tracking_rms_max),
            o(r.inner_error_max)
        )
        .map_err(fail)?;
        if let Some(states) = est {
            let u = r.updates.map_or(String::new(), |u| u.to_string());
            write!(w, ",{},{},{u}", o(r.nees_mean), o(r.nis_mean)).map_err(fail)?;
            for i in 0..states.len() {
                write!(w, ",{}", o(r.rms_error.get(i).copied().flatten())).map_err(fail)?;
            }
        }
        for v in &r.drawn {
            write!(w, ",{v}").map_err(fail)?;
        }
        writeln!(w).map_err(fail)?;
    }
    w.flush().map_err(fail)
}

/// The reason [`mc`]'s judge gives a run with these fields (the inverse check of a row read back).
fn reason_of(
    diverged: bool,
    singular: bool,
    internal_stable: bool,
    final_error: Option<f64>,
    tol: f64,
) -> &'static str {
    if diverged {
        "diverged"
    } else if singular {
        "singular"
    } else if !internal_stable {
        "not_internally_stable"
    } else if final_error.is_none_or(|e| e >= tol) {
        "final_error_above_tol"
    } else {
        "ok"
    }
}

/// Reads `runs.csv` back (the inverse of [`write_csv`]) and checks every row: each cell parses, the numbers are finite and not
/// negative where they must be, the flags agree with the reason as the campaign's judge gives it (with `tol`), and every run index is
/// one of `allowed` (the shard's runs). Returns each row with its line number; an error names `PATH:LINE`.
fn parse_csv(
    text: &str,
    draws: &[Draw],
    path: &Path,
    tol: f64,
    allowed: &dyn Fn(u64) -> Result<(), String>,
    est: Option<&[&str]>,
) -> Result<Vec<(usize, RunResult)>, CliError> {
    let bad = |line: usize, why: String| {
        CliError::Failed(format!("{}:{}: {why}", path.display(), line + 1))
    };
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let mut want: Vec<String> = CSV_FIXED.iter().map(|s| s.to_string()).collect();
    want.extend(estimation_columns(est));
    let first_drawn = want.len();
    want.extend(draws.iter().map(|d| d.name.clone()));
    if header != want.join(",") {
        return Err(bad(
            0,
            format!(
                "header `{}` is not this campaign's (`{}`)",
                values::clip(header),
                want.join(",")
            ),
        ));
    }
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let k = k + 1;
        let c: Vec<&str> = line.split(',').collect();
        if c.len() != want.len() {
            return Err(bad(
                k,
                format!("{} cells, the header has {}", c.len(), want.len()),
            ));
        }
        let b = |col: usize| -> Result<bool, CliError> {
            c[col].parse().map_err(|_| {
                bad(
                    k,
                    format!(
                        "{}: `{}` is not true or false",
                        CSV_FIXED[col],
                        values::clip(c[col])
                    ),
                )
            })
        };
        let f = |name: &str, s: &str| -> Result<f64, CliError> {
            let v: f64 = s
                .parse()
                .map_err(|_| bad(k, format!("{name}: `{}` is not a number", values::clip(s))))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(
                    k,
                    format!("{name}: `{}` is not finite", values::clip(s)),
                ))
            }
        };
        // A metric: empty for none, else finite and not negative.
        let o = |col: usize| -> Result<Option<f64>, CliError> {
            if c[col].is_empty() {
                return Ok(None);
            }
            let v = f(&want[col], c[col])?;
            if v < 0.0 {
                return Err(bad(k, format!("{}: {v} is negative", want[col])));
            }
            Ok(Some(v))
        };
        let reason = REASONS
            .iter()
            .copied()
            .find(|r| *r == c[2])
            .ok_or_else(|| {
                bad(
                    k,
                    format!("reason: unknown reason `{}`", values::clip(c[2])),
                )
            })?;
        let run: u64 = c[0].parse().map_err(|_| {
            bad(
                k,
                format!("run: `{}` is not a run index", values::clip(c[0])),
            )
        })?;
        allowed(run).map_err(|why| bad(k, format!("run {run}: {why}")))?;
        let r = RunResult {
            run,
            success: b(1)?,
            reason,
            diverged: b(3)?,
            singular: b(4)?,
            internal_stable: b(5)?,
            t_diverged: o(6)?,
            settling_time_s: o(7)?,
            final_error: o(8)?,
            tracking_rms_max: o(9)?,
            inner_error_max: o(10)?,
            nees_mean: if est.is_some() { o(11)? } else { None },
            nis_mean: if est.is_some() { o(12)? } else { None },
            updates: match est {
                Some(_) if !c[13].is_empty() => Some(c[13].parse().map_err(|_| {
                    bad(
                        k,
                        format!("updates: `{}` is not a whole number", values::clip(c[13])),
                    )
                })?),
                _ => None,
            },
            rms_error: (0..est.map_or(0, <[&str]>::len))
                .map(|i| o(14 + i))
                .collect::<Result<_, _>>()?,
            drawn: draws
                .iter()
                .zip(&c[first_drawn..])
                .map(|(d, s)| f(&d.name, s))
                .collect::<Result<_, _>>()?,
        };
        if r.success != (reason == "ok") {
            return Err(bad(
                k,
                format!("success is {} but the reason is `{reason}`", r.success),
            ));
        }
        let expected = if reason == "setup_failed" {
            let empty = !r.diverged
                && !r.singular
                && !r.internal_stable
                && [
                    r.t_diverged,
                    r.settling_time_s,
                    r.final_error,
                    r.tracking_rms_max,
                    r.inner_error_max,
                ]
                .iter()
                .all(Option::is_none);
            if empty {
                "setup_failed"
            } else {
                ""
            }
        } else {
            reason_of(
                r.diverged,
                r.singular,
                r.internal_stable,
                r.final_error,
                tol,
            )
        };
        if expected != reason {
            return Err(bad(
                k,
                format!(
                    "reason `{reason}` does not follow from the row (diverged {}, singular {}, internal_stable {}, final_error {} against tol {tol}): {}",
                    r.diverged,
                    r.singular,
                    r.internal_stable,
                    r.final_error.map_or("none".into(), |e| e.to_string()),
                    if expected.is_empty() { "a setup failure has no results".to_string() } else { format!("the judge gives `{expected}`") }
                ),
            ));
        }
        if !r.diverged && r.t_diverged.is_some() {
            return Err(bad(k, "t_diverged is set but diverged is false".into()));
        }
        rows.push((k + 1, r));
    }
    Ok(rows)
}

/// The drawn values of a run by name (parameters with their factor of the nominal value).
fn drawn_json(c: &Campaign<'_>, r: &RunResult) -> Value {
    let mut m = Map::new();
    for (d, &v) in c.draws.iter().zip(&r.drawn) {
        let entry = match d.on {
            DispersionOn::Param => {
                json!({"value": v, "factor": v / c.base.plant_params[d.index]})
            }
            DispersionOn::Initial => json!({"value": v}),
        };
        m.insert(d.name.clone(), entry);
    }
    Value::Object(m)
}

fn result_json(c: &Campaign<'_>, r: &RunResult) -> Value {
    let mut v = json!({"run": r.run, "success": r.success, "reason": r.reason, "diverged": r.diverged, "singular": r.singular,
           "internal_stable": r.internal_stable, "t_diverged": opt(r.t_diverged), "settling_time_s": opt(r.settling_time_s),
           "final_error": opt(r.final_error), "tracking_rms_max": opt(r.tracking_rms_max), "inner_error_max": opt(r.inner_error_max)});
    // A run on the estimate: its filter's numbers, as its replay's summary gives them.
    if let Some(states) = est_states(c) {
        v["estimation"] = json!({
            "rms_error": by_state(states, &r.rms_error),
            "nees_mean": opt(r.nees_mean),
            "nis_mean": opt(r.nis_mean),
            "updates": r.updates,
        });
    }
    v
}

/// Values per state as an object by state name (null for none).
fn by_state(states: &[&str], v: &[Option<f64>]) -> Value {
    Value::Object(
        states
            .iter()
            .enumerate()
            .map(|(i, s)| (s.to_string(), opt(v.get(i).copied().flatten())))
            .collect(),
    )
}

/// `run-NNNNNN.json`: everything `simulate --replay` needs (every plant and controller parameter, the drawn initial states, on the
/// estimate the run's own estimator settings: its noise seed and drawn initial estimate) and the run's result.
fn run_record(c: &Campaign<'_>, r: &RunResult) -> Value {
    let info = c.model.info();
    let cfg = mc::run_config(&c.base, &c.draws, &r.drawn, c.args.seed, r.run);
    let by_name = |v: &[f64]| -> Value {
        Value::Object(
            info.param_names
                .iter()
                .zip(v)
                .map(|(n, v)| (n.to_string(), json!(v)))
                .collect(),
        )
    };
    let initial: Map<String, Value> = c
        .draws
        .iter()
        .zip(&r.drawn)
        .filter(|(d, _)| d.on == DispersionOn::Initial)
        .map(|(d, v)| (info.state_names[d.index].to_string(), json!(v)))
        .collect();
    let mut v = json!({
        "replay": "montecarlo run",
        "model": info.name,
        "case": c.args.case.number(),
        "seed": c.args.seed,
        "run": r.run,
        "plant_parameters": by_name(&cfg.plant_params),
        "controller_parameters": by_name(&cfg.ctrl_params),
        "initial": initial,
        "drawn": drawn_json(c, r),
        "result": result_json(c, r),
        "command": c.replay(r.run),
    });
    if let Some(e) = &cfg.estimator {
        v["estimator"] = e.json(c.model);
    }
    v
}

/// The campaign's statistics over `rows` (which are in run order).
fn summary(c: &Campaign<'_>, rows: &[RunResult], shard: Option<(u64, u64)>) -> Value {
    let a = c.args;
    let n = rows.len() as u64;
    let ok = rows.iter().filter(|r| r.success).count() as u64;
    let (lo, hi) = wilson(ok, n, Z95);
    let mut reasons = Map::new();
    for reason in REASONS.iter().skip(1) {
        let k = rows.iter().filter(|r| r.reason == *reason).count();
        reasons.insert(reason.to_string(), json!(k));
    }
    let successes: Vec<&RunResult> = rows.iter().filter(|r| r.success).collect();
    let (infl, against) = mc::influence(rows, c.draws.len());
    let influence: Vec<Value> = infl
        .iter()
        .map(|&(k, r)| json!({"name": c.draws[k].name, "correlation": r}))
        .collect();
    let order = mc::worst_first(rows);
    let worst: Vec<Value> = order
        .iter()
        .take(a.worst)
        .map(|&k| {
            let r = &rows[k];
            let mut v = result_json(c, r);
            v["drawn"] = drawn_json(c, r);
            v["replay_file"] = json!(run_file(r.run));
            v["replay_command"] = json!(c.replay(r.run));
            v
        })
        .collect();
    let dispersions: Vec<Value> = c
        .draws
        .iter()
        .map(|d| {
            json!({"name": d.name, "on": match d.on { DispersionOn::Param => "parameter", DispersionOn::Initial => "initial state" },
                   "distribution": d.describe(), "known_to_controller": d.known, "source": d.source,
                   "nominal": match d.on { DispersionOn::Param => json!(c.base.plant_params[d.index]), DispersionOn::Initial => Value::Null }})
        })
        .collect();
    let note = if c.draws.is_empty() {
        "nothing is dispersed: the model's spec has no [uncertainty] table (or --no-spec-dispersions) and no --disperse-params was given, so every run is the nominal run".to_string()
    } else if c.model.info().uncertainty.is_empty() || a.no_spec_dispersions {
        "the spec's [uncertainty] table is not used (none, or --no-spec-dispersions): only the --disperse-params dispersions apply".to_string()
    } else {
        format!(
            "the spec's [uncertainty] table{}",
            if a.disperse_params.is_some() {
                " and --disperse-params on every other parameter"
            } else {
                ""
            }
        )
    };
    let info = c.model.info();
    let mut cfg = record::config_json(c.model, &c.base, &c.ov);
    if let Ok(sc) = crate::sim::scenario(c.model, &c.base) {
        for (k, v) in record::scenario_json(c.model, &sc) {
            cfg[k] = v;
        }
    }
    let mut v = json!({
        "campaign": "montecarlo",
        "model": info.name,
        "case": a.case.number(),
        "runs": a.runs,
        "seed": a.seed,
        "shard": shard.map(|(i, k)| json!([i, k])),
        "runs_here": n,
        "success_criterion": SUCCESS_CRITERION,
        "tol": a.tol,
        "success_count": ok,
        "success_probability": if n > 0 { json!(ok as f64 / n as f64) } else { Value::Null },
        "success_wilson95": [lo, hi],
        "failures": reasons,
        "settling_time_s": distribution(successes.iter().filter_map(|r| r.settling_time_s).collect()),
        "final_error": distribution(rows.iter().filter_map(|r| r.final_error).collect()),
        "final_error_successes": distribution(successes.iter().filter_map(|r| r.final_error).collect()),
        "tracking_rms_max": distribution(rows.iter().filter_map(|r| r.tracking_rms_max).collect()),
        "dispersions": dispersions,
        "dispersion_note": note,
        "influence": {"against": against, "ranking": influence},
        "worst": worst,
        "generator": "SplitMix64 per run, state mix(mix(seed) + run) with mix the SplitMix64 finaliser; normal values by Box-Muller (cosine branch), parameter factors from a normal redrawn while not positive",
        "config": cfg,
        "command": c.command(),
        "provenance": record::provenance(c.program, c.model),
        "files": {"runs": "runs.csv", "histogram": format!("histogram.{}", a.opts.format.ext()), "scatter": format!("scatter.{}", a.opts.format.ext()),
                  "worst_runs": order.iter().take(a.worst).map(|&k| run_file(rows[k].run)).collect::<Vec<_>>()},
    });
    // Only campaigns on the estimate carry it, so every other summary keeps its keys.
    if c.base.estimator.is_some() {
        v["estimation"] = estimation_json(c, rows);
    }
    v
}

/// A campaign's filter consistency: the run- and time-averaged NEES (each run's NEES averaged over its updates, then over the runs
/// that made any) against its 95 % chi-square band for that run count, the same average of the NIS, and per state the RMS error
/// over every update of every run ([`mc::pooled_rms`], from the rows' per-run RMS and update counts).
fn estimation_json(c: &Campaign<'_>, rows: &[RunResult]) -> Value {
    let states = c.model.info().state_names;
    let n = states.len();
    let m = c.model.estimation().map_or(0, |e| e.measurements.len());
    let nees: Vec<f64> = rows.iter().filter_map(|r| r.nees_mean).collect();
    let nis: Vec<f64> = rows.iter().filter_map(|r| r.nis_mean).collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let band = (!nees.is_empty()).then(|| mc::nees_band95(nees.len(), n));
    let consistent = match (mean(&nees), band) {
        (Some(x), Some((lo, hi))) => json!(x >= lo && x <= hi),
        _ => Value::Null,
    };
    json!({
        "rms_error": by_state(states, &mc::pooled_rms(rows, n)),
        "updates": rows.iter().filter_map(|r| r.updates).sum::<u64>(),
        "nees_mean": mean(&nees),
        "nis_mean": mean(&nis),
        "nees_band95": band.map(|(lo, hi)| json!([lo, hi])),
        "nees_consistent": consistent,
        "runs_with_estimate": nees.len(),
        "states": n,
        "measurements": m,
    })
}

/// The figures: histograms of settling time and log10 final error; scatter of the most influential dispersions against log10 final error, coloured by success.
fn figures(c: &Campaign<'_>, rows: &[RunResult], dir: &Path) -> Result<(), CliError> {
    let ext = c.args.opts.format.ext();
    let info = c.model.info();
    let title = format!(
        "{} case {}: {} runs, seed {}, success {} of {}",
        info.name,
        c.args.case.number(),
        c.args.runs,
        c.args.seed,
        rows.iter().filter(|r| r.success).count(),
        rows.len()
    );
    let settle: Vec<f64> = rows
        .iter()
        .filter(|r| r.success)
        .filter_map(|r| r.settling_time_s)
        .collect();
    let log_err = |r: &RunResult| r.final_error.filter(|e| *e > 0.0).map(f64::log10);
    let errs: Vec<f64> = rows.iter().filter_map(log_err).collect();
    let hist = [
        Histogram {
            title: "settling time of the successful runs".into(),
            x_label: "settling time [s]".into(),
            values: settle,
            bins: 30,
        },
        Histogram {
            title: format!("final error (tol {})", c.args.tol),
            x_label: "log10 final error".into(),
            values: errs,
            bins: 30,
        },
    ];
    let path = dir.join(format!("histogram.{ext}"));
    plot_histograms(&path, &title, &hist)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))?;
    let (infl, _) = mc::influence(rows, c.draws.len());
    let mut panels: Vec<Scatter> = infl
        .iter()
        .take(4)
        .map(|&(k, corr)| {
            let d = &c.draws[k];
            let x = |r: &RunResult| match d.on {
                DispersionOn::Param => r.drawn[k] / c.base.plant_params[d.index],
                DispersionOn::Initial => r.drawn[k],
            };
            let group = |ok: bool| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter(|r| r.success == ok)
                    .filter_map(|r| log_err(r).map(|e| (x(r), e)))
                    .collect()
            };
            Scatter {
                title: format!("{} (correlation {corr:.2})", d.name),
                x_label: match d.on {
                    DispersionOn::Param => format!("{} / nominal", d.name),
                    DispersionOn::Initial => d.name.clone(),
                },
                y_label: "log10 final error".into(),
                groups: vec![
                    ("success".into(), group(true)),
                    ("failure".into(), group(false)),
                ],
            }
        })
        .collect();
    if panels.is_empty() {
        // Nothing dispersed (or nothing varies): final error against the run index.
        let group = |ok: bool| -> Vec<(f64, f64)> {
            rows.iter()
                .filter(|r| r.success == ok)
                .filter_map(|r| log_err(r).map(|e| (r.run as f64, e)))
                .collect()
        };
        panels.push(Scatter {
            title: "final error per run (no dispersion varies)".into(),
            x_label: "run".into(),
            y_label: "log10 final error".into(),
            groups: vec![
                ("success".into(), group(true)),
                ("failure".into(), group(false)),
            ],
        });
    }
    let path = dir.join(format!("scatter.{ext}"));
    plot_scatter(&path, &title, &panels)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))
}

/// Writes every file of a campaign (or of one shard) from its rows into `dir` (a staging folder); returns the summary.
fn write_all(
    c: &Campaign<'_>,
    rows: &[RunResult],
    shard: Option<(u64, u64)>,
    dir: &Path,
) -> Result<Value, CliError> {
    write_csv(&dir.join("runs.csv"), &c.draws, rows, est_states(c))?;
    let s = summary(c, rows, shard);
    for &k in mc::worst_first(rows).iter().take(c.args.worst) {
        record::write(&dir.join(run_file(rows[k].run)), &run_record(c, &rows[k]))?;
    }
    figures(c, rows, dir)?;
    record::write(&dir.join("summary.json"), &s)?;
    Ok(s)
}

fn digest(s: &Value) -> Value {
    let mut d = json!({"campaign": "montecarlo", "model": s["model"], "case": s["case"], "runs": s["runs"], "shard": s["shard"],
           "runs_here": s["runs_here"], "success_probability": s["success_probability"], "success_wilson95": s["success_wilson95"],
           "failures": s["failures"]});
    if s.get("estimation").is_some() {
        d["estimation"] = s["estimation"].clone();
    }
    d
}

pub fn run(models: Models, program: &str, a: &MontecarloArgs) -> Result<(), CliError> {
    let c = Campaign::new(program, models, a)?;
    let (si, sn) = a.shard.unwrap_or((0, 1));
    let indices: Vec<u64> = mc::shard_runs(a.runs, si, sn).collect();
    // Refuse a folder in the way before the campaign runs, not after.
    let st = Staging::new(&a.opts.out_dir, Kind::Campaign)?;
    let threads = a.threads.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |t| t as usize,
    );
    if c.draws.is_empty() {
        eprintln!(
            "warning: nothing is dispersed ({} has no [uncertainty] table{}): every run is the nominal run; add --disperse-params PCT",
            c.model.info().name,
            if a.no_spec_dispersions { " in use" } else { "" }
        );
    }
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = ProgressBar::new(indices.len() as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "montecarlo [{bar:40}] {pos}/{len} runs, {elapsed} (eta {eta}, {per_sec})",
        ) {
            b.set_style(style.progress_chars("=> "));
        }
        b
    });
    let step = || {
        if let Some(b) = &bar {
            b.inc(1);
        }
    };
    let started = std::time::Instant::now();
    let cpu0 = cpu_seconds();
    let rows = mc::run_all(
        c.model,
        &c.base,
        &c.draws,
        a.seed,
        a.tol,
        &indices,
        threads,
        a.lanes as usize,
        &step,
    );
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let rows =
        rows.map_err(|e| CliError::Failed(format!("the campaign's values cannot be drawn: {e}")))?;
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
    let s = write_all(&c, &rows, a.shard, st.dir())?;
    st.commit()?;
    eprintln!(
        "{} runs in {wall:.2} s wall on {threads} threads ({}){}; wrote {}",
        rows.len(),
        rate(rows.len(), wall, "runs/s", "the clock"),
        cpu.map_or(String::new(), |t| format!(
            ", {t:.2} s CPU ({})",
            rate(rows.len(), t, "runs per CPU second", "the 10 ms CPU clock")
        )),
        a.opts.out_dir.display()
    );
    if let Some(w) = s["worst"].as_array().and_then(|w| w.first()) {
        if w["success"] == false {
            let cmd: Vec<String> = w["replay_command"]
                .as_array()
                .map(|v| {
                    v.iter()
                        .filter_map(|x| x.as_str().map(String::from))
                        .collect()
                })
                .unwrap_or_default();
            eprintln!(
                "worst run {} ({}): replay with `cd {} && {program} {} --out-dir replay/`",
                w["run"],
                w["reason"].as_str().unwrap_or(""),
                a.opts.out_dir.display(),
                cmd.join(" ")
            );
        }
    }
    if a.opts.json {
        println!("{s}");
    } else {
        println!("{}", digest(&s));
    }
    Ok(())
}

/// `n` per `t` seconds, or, when `t` is below what `clock` resolves, that the rate is beyond measurement (never NaN or inf).
fn rate(n: usize, t: f64, unit: &str, clock: &str) -> String {
    if t > 0.0 {
        format!("{:.1} {unit}", n as f64 / t)
    } else {
        format!("too fast for {clock} to time")
    }
}

/// CPU time of this process (user + system) in seconds, from /proc/self/stat; None elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    // USER_HZ is 100 on Linux.
    Some((u + s) / 100.0)
}

/// Reads a shard folder: its summary and rows.
fn read_shard(dir: &Path) -> Result<(Value, String), CliError> {
    let sp = dir.join("summary.json");
    let text = std::fs::read_to_string(&sp)
        .map_err(|e| CliError::Failed(format!("cannot read {}: {e}", sp.display())))?;
    let s: Value = serde_json::from_str(&text)
        .map_err(|e| CliError::Failed(format!("{}: not JSON: {e}", sp.display())))?;
    if s["campaign"] != "montecarlo" {
        return Err(CliError::Failed(format!(
            "{} is not a montecarlo summary",
            sp.display()
        )));
    }
    let cp = dir.join("runs.csv");
    let rows = std::fs::read_to_string(&cp)
        .map_err(|e| CliError::Failed(format!("cannot read {}: {e}", cp.display())))?;
    Ok((s, rows))
}

pub fn merge(models: Models, program: &str, a: &MergeArgs) -> Result<(), CliError> {
    staging::check(&a.out_dir, Kind::Campaign)?;
    let mut shards = Vec::new();
    for d in &a.dirs {
        shards.push((d, read_shard(d)?));
    }
    let first = &shards[0].1 .0;
    let command: Vec<String> = first["command"]
        .as_array()
        .map(|v| {
            v.iter()
                .filter_map(|x| x.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    for (d, (s, _)) in &shards {
        if s["command"] != first["command"] {
            return Err(CliError::Failed(format!(
                "{} is a shard of another campaign (its `command` differs from {}'s)",
                d.display(),
                shards[0].0.display()
            )));
        }
        if s["provenance"]["model_fingerprint"] != first["provenance"]["model_fingerprint"] {
            return Err(CliError::Failed(format!(
                "{} was run with another build of the model",
                d.display()
            )));
        }
    }
    // The campaign's flags, parsed as the unsharded run parsed them.
    let mut argv: Vec<String> = vec![program.to_string()];
    argv.extend(command.iter().cloned());
    argv.push("--out-dir".into());
    argv.push(a.out_dir.display().to_string());
    let ma = super::parse_montecarlo(models, program, &argv).map_err(|e| {
        CliError::Failed(format!(
            "{}: its `command` does not parse: {e}",
            shards[0].0.display()
        ))
    })?;
    let c = Campaign::new(program, models, &ma)?;
    let fp = record::fingerprint(c.model);
    if first["provenance"]["model_fingerprint"] != fp.as_str() {
        return Err(CliError::Failed(format!(
            "the shards were run with another build of {} (fingerprint {} here, {} there)",
            c.model.info().name,
            fp,
            first["provenance"]["model_fingerprint"]
        )));
    }
    let k = ma.runs;
    let mut rows: Vec<(PathBuf, usize, RunResult)> = Vec::new();
    for (d, (s, text)) in &shards {
        let path = d.join("runs.csv");
        let shard = match (s["shard"][0].as_u64(), s["shard"][1].as_u64()) {
            (Some(i), Some(n)) if i < n => Some((i, n)),
            _ if s["shard"].is_null() => None,
            _ => {
                return Err(CliError::Failed(format!(
                    "{}: `shard` is {}, not [I, N] with I < N or null",
                    d.join("summary.json").display(),
                    s["shard"]
                )))
            }
        };
        let allowed = |run: u64| -> Result<(), String> {
            if run >= k {
                return Err(format!(
                    "out of range: the campaign's runs are 0 to {}",
                    k - 1
                ));
            }
            match shard {
                Some((i, n)) if run % n != i => Err(format!(
                    "not a run of shard {i}/{n} (its runs are i with i mod {n} = {i})"
                )),
                _ => Ok(()),
            }
        };
        for (line, r) in parse_csv(text, &c.draws, &path, ma.tol, &allowed, est_states(&c))? {
            rows.push((path.clone(), line, r));
        }
    }
    rows.sort_by_key(|(_, _, r)| r.run);
    for w in rows.windows(2) {
        if w[0].2.run == w[1].2.run {
            return Err(CliError::Failed(format!(
                "{}:{}: run {} is a duplicate: it is also at {}:{}",
                w[1].0.display(),
                w[1].1,
                w[1].2.run,
                w[0].0.display(),
                w[0].1
            )));
        }
    }
    if rows.len() as u64 != k {
        // Every index is unique and in range, so some are missing: name the first few.
        let mut missing = Vec::new();
        let mut next = 0u64;
        for (_, _, r) in &rows {
            while next < r.run && missing.len() < 5 {
                missing.push(next);
                next += 1;
            }
            next = r.run + 1;
        }
        while next < k && missing.len() < 5 {
            missing.push(next);
            next += 1;
        }
        let list: Vec<String> = missing.iter().map(u64::to_string).collect();
        return Err(CliError::Failed(format!(
            "the shards hold {} runs, the campaign has {k}: {} missing (run{} {}{})",
            rows.len(),
            k - rows.len() as u64,
            if k - rows.len() as u64 == 1 { "" } else { "s" },
            list.join(", "),
            if (k - rows.len() as u64) > missing.len() as u64 {
                ", ..."
            } else {
                ""
            }
        )));
    }
    for (path, line, r) in &rows {
        let again = mc::draw_values(&c.base, &c.draws, ma.seed, r.run).map_err(|e| {
            CliError::Failed(format!(
                "{}:{line}: the campaign's values cannot be drawn: {e}",
                path.display()
            ))
        })?;
        if again
            .iter()
            .map(|v| v.to_bits())
            .ne(r.drawn.iter().map(|v| v.to_bits()))
        {
            return Err(CliError::Failed(format!(
                "{}:{line}: run {}: the drawn values differ from the seed's (another generator or build?)",
                path.display(),
                r.run
            )));
        }
    }
    let rows: Vec<RunResult> = rows.into_iter().map(|(_, _, r)| r).collect();
    let st = Staging::new(&a.out_dir, Kind::Campaign)?;
    let s = write_all(&c, &rows, None, st.dir())?;
    st.commit()?;
    if a.json {
        println!("{s}");
    } else {
        println!("{}", digest(&s));
    }
    Ok(())
}

/// Reads `simulate --replay FILE`: the model it is for, every plant and controller parameter, the initial states it sets.
pub struct Replay {
    pub plant: Vec<f64>,
    pub ctrl: Vec<f64>,
    pub initial: Vec<(String, f64)>,
    /// A run on the estimate: its estimator settings (the run's own noise seed, its drawn initial estimate error).
    pub estimator: Option<ReplayEstimator>,
}

/// The `"estimator"` of a run record ([`crate::sim::estimated::EstimatorConfig::json`]).
pub struct ReplayEstimator {
    pub rate: f64,
    pub noise_seed: u64,
    pub initial_estimate: Vec<(String, f64)>,
    pub draw_initial: bool,
}

/// Every field is checked (exit 2 naming the file and the key): the parameters are finite numbers, one per parameter of the model and
/// no other, and `initial` is an object of finite numbers by state name (a wrong type is refused, never ignored).
pub fn read_replay(model: &dyn Model, path: &Path) -> Result<Replay, CliError> {
    let at = |why: String| CliError::Usage(format!("--replay: {}: {why}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| at(format!("cannot read it: {e}")))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| at(format!("not JSON: {e}")))?;
    let info = model.info();
    if v["model"] != info.name {
        return Err(at(format!(
            "a run of model {}, not {}",
            v["model"], info.name
        )));
    }
    let number = |key: &str, x: &Value| -> Result<f64, CliError> {
        match x.as_f64() {
            Some(f) if x.is_number() && f.is_finite() => Ok(f),
            _ => Err(at(format!(
                "{key} is {}, not a finite number",
                values::clip(&x.to_string())
            ))),
        }
    };
    let params = |key: &str| -> Result<Vec<f64>, CliError> {
        let obj = v[key].as_object().ok_or_else(|| {
            at(format!(
                "{key} is {}, not an object of parameters by name",
                values::clip(&v[key].to_string())
            ))
        })?;
        if let Some(extra) = obj.keys().find(|k| !info.param_names.contains(&k.as_str())) {
            return Err(at(format!(
                "{key}.{extra}: model {} has no such parameter (parameters: {})",
                info.name,
                info.param_names.join(", ")
            )));
        }
        info.param_names
            .iter()
            .map(|n| match obj.get(*n) {
                Some(x) => number(&format!("{key}.{n}"), x),
                None => Err(at(format!("{key}.{n} is missing"))),
            })
            .collect()
    };
    let initial = match &v["initial"] {
        Value::Null if v.get("initial").is_none() => Vec::new(),
        Value::Object(m) => {
            let mut out = Vec::new();
            for (k, x) in m {
                let key = format!("initial.{k}");
                if !info.state_names.contains(&k.as_str()) {
                    return Err(at(format!(
                        "{key}: model {} has no such state (states: {})",
                        info.name,
                        info.state_names.join(", ")
                    )));
                }
                let f = number(&key, x)?;
                if f.abs() > values::STATE_LIMIT {
                    return Err(at(format!(
                        "{key} = {} is beyond the absolute state limit {:e}",
                        values::short(f),
                        values::STATE_LIMIT
                    )));
                }
                out.push((k.clone(), f));
            }
            out
        }
        other => {
            return Err(at(format!(
                "initial is {}, not an object of initial states by name",
                values::clip(&other.to_string())
            )))
        }
    };
    let estimator = match v.get("estimator") {
        None => None,
        Some(e) => Some(replay_estimator(model, e, &at, &number)?),
    };
    Ok(Replay {
        plant: params("plant_parameters")?,
        ctrl: params("controller_parameters")?,
        initial,
        estimator,
    })
}

/// A run record's `"estimator"`, every key checked (a wrong type or an unknown state is refused, never ignored).
fn replay_estimator(
    model: &dyn Model,
    e: &Value,
    at: &dyn Fn(String) -> CliError,
    number: &dyn Fn(&str, &Value) -> Result<f64, CliError>,
) -> Result<ReplayEstimator, CliError> {
    let shown = |x: &Value| values::clip(&x.to_string());
    if !e.is_object() {
        return Err(at(format!("estimator is {}, not an object", shown(e))));
    }
    if e["kind"] != "ekf" {
        return Err(at(format!(
            "estimator.kind is {}, not \"ekf\"",
            shown(&e["kind"])
        )));
    }
    let rate = number("estimator.measurement_rate_hz", &e["measurement_rate_hz"])?;
    let noise_seed = e["noise_seed"].as_u64().ok_or_else(|| {
        at(format!(
            "estimator.noise_seed is {}, not a whole number in [0, 2^64)",
            shown(&e["noise_seed"])
        ))
    })?;
    let draw_initial = e["draw_initial"].as_bool().ok_or_else(|| {
        at(format!(
            "estimator.draw_initial is {}, not true or false",
            shown(&e["draw_initial"])
        ))
    })?;
    let initial_estimate = match &e["initial_estimate"] {
        Value::Object(m) => {
            let names = model.info().state_names;
            let mut out = Vec::new();
            for (k, x) in m {
                if !names.contains(&k.as_str()) {
                    return Err(at(format!(
                        "estimator.initial_estimate.{k}: model {} has no such state (states: {})",
                        model.info().name,
                        names.join(", ")
                    )));
                }
                out.push((
                    k.clone(),
                    number(&format!("estimator.initial_estimate.{k}"), x)?,
                ));
            }
            out
        }
        other => {
            return Err(at(format!(
                "estimator.initial_estimate is {}, not an object of estimates by state name",
                shown(other)
            )))
        }
    };
    Ok(ReplayEstimator {
        rate,
        noise_seed,
        initial_estimate,
        draw_initial,
    })
}
