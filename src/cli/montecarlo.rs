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
use super::simulate::{config, make_dir, RunOpts};
use super::values;
use super::{find, CliError, Models};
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
    #[arg(value_name = "MODEL")]
    pub model: String,
    /// The paper's case: 1 plant alone, 2 actuators ignored, 3 two-stage, 4 classical
    #[arg(long, value_name = "N", value_parser = values::case)]
    pub case: Case,
    /// Number of runs of the whole campaign (run indices 0 to K-1)
    #[arg(long, value_name = "K", default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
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
    /// Also disperse every parameter the spec's [uncertainty] does not: a factor normal(1, PCT/100) of its nominal value, truncated at 0; the controller keeps the nominal value
    #[arg(long, value_name = "PCT", value_parser = values::positive)]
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
        let model = find(models, &a.model)?;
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

/// `runs.csv`: a header, then one row per run in run order; numbers in Rust's shortest round-trip form (so a merge reads back the same bits), empty for none.
fn csv(draws: &[Draw], rows: &[RunResult]) -> String {
    let mut s = CSV_FIXED.join(",");
    for d in draws {
        s.push(',');
        s.push_str(&d.name);
    }
    s.push('\n');
    let o = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for r in rows {
        let mut cells = vec![
            r.run.to_string(),
            r.success.to_string(),
            r.reason.clone(),
            r.diverged.to_string(),
            r.singular.to_string(),
            r.internal_stable.to_string(),
            o(r.t_diverged),
            o(r.settling_time_s),
            o(r.final_error),
            o(r.tracking_rms_max),
            o(r.inner_error_max),
        ];
        cells.extend(r.drawn.iter().map(|v| v.to_string()));
        s.push_str(&cells.join(","));
        s.push('\n');
    }
    s
}

/// Reads `runs.csv` back (the inverse of [`csv`]).
fn parse_csv(text: &str, draws: &[Draw], path: &Path) -> Result<Vec<RunResult>, CliError> {
    let bad = |line: usize, why: String| {
        CliError::Failed(format!("{}:{}: {why}", path.display(), line + 1))
    };
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let mut want: Vec<String> = CSV_FIXED.iter().map(|s| s.to_string()).collect();
    want.extend(draws.iter().map(|d| d.name.clone()));
    if header != want.join(",") {
        return Err(bad(
            0,
            format!(
                "header `{header}` is not this campaign's (`{}`)",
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
                format!("{} cells, expected {}", c.len(), want.len()),
            ));
        }
        let b = |s: &str| -> Result<bool, CliError> {
            s.parse()
                .map_err(|_| bad(k, format!("`{s}` is not true or false")))
        };
        let f = |s: &str| -> Result<f64, CliError> {
            s.parse()
                .map_err(|_| bad(k, format!("`{s}` is not a number")))
        };
        let o = |s: &str| -> Result<Option<f64>, CliError> {
            if s.is_empty() {
                Ok(None)
            } else {
                f(s).map(Some)
            }
        };
        if !REASONS.contains(&c[2]) {
            return Err(bad(k, format!("unknown reason `{}`", c[2])));
        }
        rows.push(RunResult {
            run: c[0]
                .parse()
                .map_err(|_| bad(k, format!("`{}` is not a run index", c[0])))?,
            success: b(c[1])?,
            reason: c[2].to_string(),
            diverged: b(c[3])?,
            singular: b(c[4])?,
            internal_stable: b(c[5])?,
            t_diverged: o(c[6])?,
            settling_time_s: o(c[7])?,
            final_error: o(c[8])?,
            tracking_rms_max: o(c[9])?,
            inner_error_max: o(c[10])?,
            drawn: c[11..].iter().map(|s| f(s)).collect::<Result<_, _>>()?,
        });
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

fn result_json(r: &RunResult) -> Value {
    json!({"run": r.run, "success": r.success, "reason": r.reason, "diverged": r.diverged, "singular": r.singular,
           "internal_stable": r.internal_stable, "t_diverged": opt(r.t_diverged), "settling_time_s": opt(r.settling_time_s),
           "final_error": opt(r.final_error), "tracking_rms_max": opt(r.tracking_rms_max), "inner_error_max": opt(r.inner_error_max)})
}

/// `run-NNNNNN.json`: everything `simulate --replay` needs (every plant and controller parameter, the drawn initial states) and the run's result.
fn run_record(c: &Campaign<'_>, r: &RunResult) -> Value {
    let info = c.model.info();
    let cfg = mc::apply(&c.base, &c.draws, &r.drawn);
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
    json!({
        "replay": "montecarlo run",
        "model": info.name,
        "case": c.args.case.number(),
        "seed": c.args.seed,
        "run": r.run,
        "plant_parameters": by_name(&cfg.plant_params),
        "controller_parameters": by_name(&cfg.ctrl_params),
        "initial": initial,
        "drawn": drawn_json(c, r),
        "result": result_json(r),
        "command": c.replay(r.run),
    })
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
            let mut v = result_json(r);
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
    json!({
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
    plot_histograms(&dir.join(format!("histogram.{ext}")), &title, &hist)
        .map_err(|e| CliError::Failed(format!("histogram: {e}")))?;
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
    plot_scatter(&dir.join(format!("scatter.{ext}")), &title, &panels)
        .map_err(|e| CliError::Failed(format!("scatter: {e}")))
}

fn write_text(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))
}

/// Writes every file of a campaign (or of one shard) from its rows; returns the summary.
fn write_all(
    c: &Campaign<'_>,
    rows: &[RunResult],
    shard: Option<(u64, u64)>,
    dir: &Path,
) -> Result<Value, CliError> {
    make_dir(dir)?;
    write_text(&dir.join("runs.csv"), &csv(&c.draws, rows))?;
    let s = summary(c, rows, shard);
    for &k in mc::worst_first(rows).iter().take(c.args.worst) {
        record::write(&dir.join(run_file(rows[k].run)), &run_record(c, &rows[k]))?;
    }
    figures(c, rows, dir)?;
    record::write(&dir.join("summary.json"), &s)?;
    Ok(s)
}

fn digest(s: &Value) -> Value {
    json!({"campaign": "montecarlo", "model": s["model"], "case": s["case"], "runs": s["runs"], "shard": s["shard"],
           "runs_here": s["runs_here"], "success_probability": s["success_probability"], "success_wilson95": s["success_wilson95"],
           "failures": s["failures"]})
}

pub fn run(models: Models, program: &str, a: &MontecarloArgs) -> Result<(), CliError> {
    let c = Campaign::new(program, models, a)?;
    let (si, sn) = a.shard.unwrap_or((0, 1));
    let indices: Vec<u64> = mc::shard_runs(a.runs, si, sn).collect();
    let threads = a.threads.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |t| t as usize,
    );
    if c.draws.is_empty() {
        eprintln!(
            "warning: nothing is dispersed ({} has no [uncertainty] table{}): every run is the nominal run; add --disperse-params PCT",
            a.model,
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
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let s = write_all(&c, &rows, a.shard, &a.opts.out_dir)?;
    let per = |t: f64| {
        if t > 0.0 {
            rows.len() as f64 / t
        } else {
            f64::NAN
        }
    };
    eprintln!(
        "{} runs in {wall:.2} s wall on {threads} threads ({:.1} runs/s){}; wrote {}",
        rows.len(),
        per(wall),
        cpu.map_or(String::new(), |t| format!(
            ", {t:.2} s CPU ({:.1} runs per CPU second)",
            per(t)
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
    let mut rows: Vec<RunResult> = Vec::new();
    for (d, (_, text)) in &shards {
        rows.extend(parse_csv(text, &c.draws, &d.join("runs.csv"))?);
    }
    rows.sort_by_key(|r| r.run);
    let k = ma.runs;
    for (j, r) in rows.iter().enumerate() {
        if r.run != j as u64 {
            let why = if j > 0 && rows[j - 1].run == r.run {
                format!("run {} is in more than one shard", r.run)
            } else {
                format!("run {j} is in no shard")
            };
            return Err(CliError::Failed(why));
        }
    }
    if rows.len() as u64 != k {
        return Err(CliError::Failed(format!(
            "the shards hold {} runs, the campaign has {k} (runs {} to {} are missing)",
            rows.len(),
            rows.len(),
            k - 1
        )));
    }
    for r in &rows {
        let again = mc::draw_values(&c.base, &c.draws, ma.seed, r.run);
        if again
            .iter()
            .map(|v| v.to_bits())
            .ne(r.drawn.iter().map(|v| v.to_bits()))
        {
            return Err(CliError::Failed(format!(
                "run {}: the drawn values in the shard differ from the seed's (another generator or build?)",
                r.run
            )));
        }
    }
    let s = write_all(&c, &rows, None, &a.out_dir)?;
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
}

pub fn read_replay(model: &dyn Model, path: &Path) -> Result<Replay, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Usage(format!("--replay: cannot read {}: {e}", path.display())))?;
    let v: Value = serde_json::from_str(&text)
        .map_err(|e| CliError::Usage(format!("--replay: {} is not JSON: {e}", path.display())))?;
    let info = model.info();
    if v["model"] != info.name {
        return Err(CliError::Usage(format!(
            "--replay: {} is a run of model {}, not {}",
            path.display(),
            v["model"],
            info.name
        )));
    }
    let params = |key: &str| -> Result<Vec<f64>, CliError> {
        info.param_names
            .iter()
            .map(|n| {
                v[key][*n].as_f64().ok_or_else(|| {
                    CliError::Usage(format!("--replay: {} has no {key}.{n}", path.display()))
                })
            })
            .collect()
    };
    let initial = v["initial"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(k, x)| (k.clone(), x.as_f64().unwrap_or(f64::NAN)))
                .collect()
        })
        .unwrap_or_default();
    Ok(Replay {
        plant: params("plant_parameters")?,
        ctrl: params("controller_parameters")?,
        initial,
    })
}
