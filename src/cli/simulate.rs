//! `feedlin simulate MODEL (--case N | --all) --out-dir DIR`: the paper's cases, with the options shared by `sweep`, their validation, and the files of a run.
//!
//! Limits (usage errors, exit 2, before anything runs): every number finite and positive (`--model-error` above -100),
//! at most [`MAX_STEPS`] integration steps (t_end / dt) and [`MAX_SAMPLES`] output samples (t_end / output_dt),
//! since a run keeps its trajectory in memory.

use super::montecarlo::{read_replay, Replay};
use super::record::{self, Overrides};
use super::staging::{Kind, Staging};
use super::values::{self, Controller, Format, IntegratorArg};
use super::{CliError, Models};
use crate::sim::{report, simulate, Case, Config, Integrator, LimitsMethod, Run};
use crate::Model;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Most RK4 steps a run may take (t_end / dt): about a minute of the tri-rotor's Case 3 on one core.
pub const MAX_STEPS: f64 = 1e7;
/// Most output samples a run may keep (t_end / output_dt): 1000 s at the 10 ms grid, about 150 MB for the tri-rotor.
pub const MAX_SAMPLES: f64 = 1e5;

/// Options of `simulate` and `sweep`. Defaults come from [`Config::new`] for the model being run (its `[scenario]`), so the flags have no clap defaults.
#[derive(clap::Args, Clone, Debug)]
pub struct RunOpts {
    /// Folder for CSV, figures and summary.json (created if missing)
    #[arg(long, visible_alias = "out", value_name = "DIR", value_parser = values::out_dir)]
    pub out_dir: PathBuf,
    /// Start every actuator state at zero instead of the trim
    #[arg(long)]
    pub from_rest: bool,
    /// Outer-loop design
    #[arg(long, value_enum, default_value_t = Controller::Lsdp)]
    pub controller: Controller,
    /// Crossover per output channel [rad/s], each in (0, 1e6], comma-separated (default: from the model's [scenario.crossover], else 1 for every output; the tri-rotor's: 2 on attitude, 1 on position)
    #[arg(long, value_name = "W1,W2,...", value_delimiter = ',', value_parser = values::crossover)]
    pub wc: Option<Vec<f64>>,
    /// Inner backstepping gain c (Case 3) [1/s], in (0, 1e6] (default: 150)
    #[arg(long = "c", value_name = "C", value_parser = values::rate)]
    pub inner_gain: Option<f64>,
    /// Command-filter time constant for actuators of relative degree 2 (Case 3) [s], in [1e-6, 1e3] (default: 0.005)
    #[arg(long, value_name = "T", value_parser = values::time_constant)]
    pub filter_tau: Option<f64>,
    /// RK4 step [s], at most the 0.01 s output grid and at least t_end / 1e7 (default: 0.001)
    #[arg(long, value_name = "DT", value_parser = values::positive)]
    pub dt: Option<f64>,
    /// Integrator
    #[arg(long, value_enum, default_value_t = IntegratorArg::Rk4)]
    pub integrator: IntegratorArg,
    /// End time [s], at most 1000 (1e5 samples of the 0.01 s output grid) (default: from the model's [scenario] t_end, else 15)
    #[arg(long, value_name = "T", value_parser = values::positive)]
    pub t_end: Option<f64>,
    /// Set a plant state of the start over the scenario's, |VALUE| <= 1e4 (repeatable; default: the model's [scenario.initial], else at rest near 0)
    #[arg(long, value_name = "NAME=VALUE", value_parser = values::named_value)]
    pub initial: Vec<(String, f64)>,
    /// Set an output's reference over the scenario's, |VALUE| <= 1e4 (repeatable; default: the model's [scenario.reference], else a step of 0.2 on every output that has an equilibrium there)
    #[arg(long, value_name = "NAME=VALUE", value_parser = values::named_value)]
    pub target: Vec<(String, f64)>,
    /// Set a parameter of plant and controller, |VALUE| <= 1e12 (repeatable)
    #[arg(long, value_name = "NAME=VALUE", value_parser = values::param)]
    pub param: Vec<(String, f64)>,
    /// Controller parameters = plant parameters * (1 + PCT/100), after every --param; PCT in (-100, 1000]
    #[arg(long, value_name = "PCT", value_parser = values::percent, allow_negative_numbers = true)]
    pub model_error: Option<f64>,
    /// Output reference: step (the paper's), smooth (minimum snap), circle, figure8, or a CSV file of samples
    #[arg(long, value_name = "KIND", default_value = "step", value_parser = |s: &str| s.parse::<crate::sim::ReferenceKind>())]
    pub reference: crate::sim::ReferenceKind,
    /// Integral action in the outer loop (off by default, so the paper's figures reproduce)
    #[arg(long)]
    pub integral: bool,
    /// Run the controller sampled at HZ with a zero-order hold (the plant stays continuous); the sample period must be at most t_end, and t_end * HZ at most 1e7 control updates
    #[arg(long, value_name = "HZ", value_parser = values::positive)]
    pub sample_rate: Option<f64>,
    /// Apply the spec's [actuators.limits] and [actuators.rate_limits] (input saturation, state stops, slew rates) in cases 2-4
    #[arg(long)]
    pub limits: bool,
    /// How Case 3 meets the limits: filter (command-filtered backstepping with anti-windup) or saturate (commands clipped, the earlier law)
    #[arg(long, value_enum, default_value_t = LimitsMethodArg::Filter, requires = "limits")]
    pub limits_method: LimitsMethodArg,
    /// Natural frequency of Case 3's command filters under --limits [rad/s], in (0, 1e6] (default: 40)
    #[arg(long, value_name = "WN", value_parser = values::rate, requires = "limits")]
    pub filter_wn: Option<f64>,
    /// Damping ratio of Case 3's command filters under --limits, in (0, 1e3] (default: 1)
    #[arg(long, value_name = "ZETA", value_parser = values::damping, requires = "limits")]
    pub filter_zeta: Option<f64>,
    /// Function calls of Cases 1 and 3: table (the generated function table, one call per function; simulate's default) or fused (the typed two-stage kernels the generator emits for every model with an actuator subsystem and a reference map: b_beta once, b_beta_u_dot, reference_with_jacobian, act_b_beta and the unrolled solves, or the split beta = L K where G is constant; montecarlo's default). They agree to rounding, not bit for bit
    #[arg(long, value_enum, value_name = "KIND")]
    pub kernels: Option<KernelsArg>,
    /// Close the loop on a state estimate: ekf (an extended Kalman filter on the spec's [measurements], with its [process_noise] on the plant); the controller then runs at the measurement rate on the estimate
    #[arg(long, value_enum, value_name = "KIND")]
    pub estimator: Option<EstimatorArg>,
    /// Measurement (and controller) rate of --estimator [Hz], in (0, 1e5] (default: 200)
    #[arg(long, value_name = "HZ", value_parser = values::positive, requires = "estimator")]
    pub measurement_rate: Option<f64>,
    /// Seed of --estimator's process and measurement noise (default: 1; a campaign derives each run's from its --seed)
    #[arg(long, value_name = "N", requires = "estimator")]
    pub noise_seed: Option<u64>,
    /// Set a plant state of the filter's initial estimate over the true initial state, |VALUE| <= 1e4 (repeatable)
    #[arg(long, value_name = "STATE=VALUE", value_parser = values::named_value, requires = "estimator")]
    pub initial_estimate: Vec<(String, f64)>,
    /// Figure format
    #[arg(long, value_enum, default_value_t = Format::Svg)]
    pub format: Format,
    /// Print one JSON document on stdout (the run record: summary plus configuration) instead of the summary lines
    #[arg(long)]
    pub json: bool,
}

/// `--estimator`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorArg {
    /// Continuous-discrete extended Kalman filter on the generated meas, meas_jacobian and xdot_jacobian
    Ekf,
}

/// `--kernels`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum KernelsArg {
    /// The generated function table (one call per function)
    Table,
    /// The typed fused kernels where the model has them (else the table)
    Fused,
}

/// `--limits-method`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LimitsMethodArg {
    /// Command-filtered backstepping: filtered actuator references within the magnitude and rate bounds, compensated outer errors (anti-windup)
    Filter,
    /// Clip the commands and nothing else (the law before issue 22)
    Saturate,
}

impl From<LimitsMethodArg> for LimitsMethod {
    fn from(m: LimitsMethodArg) -> LimitsMethod {
        match m {
            LimitsMethodArg::Filter => LimitsMethod::Filter,
            LimitsMethodArg::Saturate => LimitsMethod::Saturate,
        }
    }
}

#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Model name (see `models`)
    #[arg(value_name = "MODEL", required_unless_present = "spec")]
    model: Option<String>,
    /// A spec file to load and run in place of MODEL: generated in this process, no compiling (the same located errors as `feedlin-codegen check`, exit 2)
    #[arg(long, value_name = "PATH.toml", conflicts_with = "model")]
    spec: Option<std::path::PathBuf>,
    /// The paper's case: 1 plant alone, 2 actuators ignored, 3 two-stage, 4 classical
    #[arg(long, value_name = "N", value_parser = values::case, required_unless_present = "all", conflicts_with = "all")]
    case: Option<Case>,
    /// Every case the model supports, plus a comparison figure
    #[arg(long)]
    all: bool,
    /// Replay one run of a Monte Carlo campaign: its plant and controller parameters and initial states from FILE (a `run-NNNNNN.json` that `montecarlo` wrote), over every other flag
    #[arg(long, value_name = "FILE")]
    replay: Option<PathBuf>,
    #[command(flatten)]
    opts: RunOpts,
}

/// The configuration the options describe, checked against the model and the limits; every refusal is a usage error.
pub fn config(model: &dyn Model, o: &RunOpts, case: Case) -> Result<(Config, Overrides), CliError> {
    let info = model.info();
    let mut cfg = Config::new(model, case);
    cfg.from_rest = o.from_rest;
    cfg.controller = o.controller.into();
    cfg.integrator = Integrator::from(o.integrator);
    if let Some(wc) = &o.wc {
        if wc.len() != info.output_names.len() {
            return Err(CliError::Usage(format!(
                "--wc needs one crossover per output: {} values for {} ({})",
                info.output_names.len(),
                info.name,
                info.output_names.join(", ")
            )));
        }
        cfg.wc = Some(wc.clone());
    }
    cfg.inner_gain = o.inner_gain.unwrap_or(cfg.inner_gain);
    cfg.filter_tau = o.filter_tau.unwrap_or(cfg.filter_tau);
    cfg.dt = o.dt.unwrap_or(cfg.dt);
    cfg.t_end = o.t_end.unwrap_or(cfg.t_end);
    for (n, v) in &o.param {
        cfg.set_param(model, n, *v).map_err(|_| {
            CliError::Usage(format!(
                "--param: model {} has no parameter `{n}` (parameters: {})",
                info.name,
                info.param_names.join(", ")
            ))
        })?;
    }
    if let Some(pct) = o.model_error {
        cfg.model_error(pct);
    }
    for (n, v) in &o.initial {
        cfg.set_initial(model, n, *v)
            .map_err(|e| CliError::Usage(format!("--initial: {e}")))?;
    }
    for (n, v) in &o.target {
        cfg.set_target(model, n, *v)
            .map_err(|e| CliError::Usage(format!("--target: {e}")))?;
    }
    cfg.reference = o.reference.clone();
    cfg.integral = o.integral;
    cfg.sample_rate = o.sample_rate;
    if o.limits {
        cfg.spec_limits(model);
    }
    cfg.limits_method = o.limits_method.into();
    cfg.fused = o.kernels == Some(KernelsArg::Fused);
    cfg.command_filter.wn = o.filter_wn.unwrap_or(cfg.command_filter.wn);
    cfg.command_filter.zeta = o.filter_zeta.unwrap_or(cfg.command_filter.zeta);
    if crate::sim::closed::Closed::filtered(&cfg) && cfg.sample_rate.is_some() {
        return Err(CliError::Usage(
            "--sample-rate: the command filter (Case 3 under --limits) runs in continuous time only; drop --sample-rate or add --limits-method saturate".into(),
        ));
    }
    if let Some(EstimatorArg::Ekf) = o.estimator {
        estimator_config(model, o, &mut cfg)?;
    }
    check_limits(&cfg)?;
    let ov = Overrides {
        params: o.param.clone(),
        model_error: o.model_error,
        replay: None,
    };
    Ok((cfg, ov))
}

/// `--estimator ekf` and its options ([`crate::sim::estimated::configure`]); every refusal is a usage error.
fn estimator_config(model: &dyn Model, o: &RunOpts, cfg: &mut Config) -> Result<(), CliError> {
    crate::sim::estimated::configure(
        model,
        cfg,
        o.sample_rate,
        o.measurement_rate,
        o.noise_seed,
        &o.initial_estimate,
    )
    .map_err(|e| CliError::Usage(format!("{}: {}", e.option.flag(), e.message)))
}

/// Refuses runs whose step count or trajectory size is beyond the documented limits.
fn check_limits(cfg: &Config) -> Result<(), CliError> {
    if cfg.integrator == Integrator::Rk4 && cfg.t_end / cfg.dt > MAX_STEPS {
        return Err(CliError::Usage(format!(
            "--t-end {} / --dt {} is {:.3e} steps, more than the limit of {MAX_STEPS:e}: raise --dt or lower --t-end",
            values::short(cfg.t_end),
            values::short(cfg.dt),
            cfg.t_end / cfg.dt
        )));
    }
    if cfg.integrator == Integrator::Rk4 && cfg.dt > cfg.output_dt {
        return Err(CliError::Usage(format!(
            "--dt {} is longer than the {} s output grid: the step must be at most {} s",
            values::short(cfg.dt),
            cfg.output_dt,
            cfg.output_dt
        )));
    }
    if let Some(rate) = cfg.sample_rate {
        // The sampled loop takes at least one RK4 step per control period, so its count is bounded like the step count.
        let updates = cfg.t_end * rate;
        if updates > MAX_STEPS {
            return Err(CliError::Usage(format!(
                "--sample-rate {} Hz over --t-end {} s is {updates:.3e} control updates, more than the limit of {MAX_STEPS:e}: at most {} Hz",
                values::short(rate),
                values::short(cfg.t_end),
                values::short(MAX_STEPS / cfg.t_end)
            )));
        }
        if 1.0 / rate > cfg.t_end {
            return Err(CliError::Usage(format!(
                "--sample-rate {} Hz: the sample period {} s is longer than the run (--t-end {} s): at least {} Hz",
                values::short(rate),
                values::short(1.0 / rate),
                values::short(cfg.t_end),
                values::short(1.0 / cfg.t_end)
            )));
        }
    }
    if cfg.t_end / cfg.output_dt > MAX_SAMPLES {
        return Err(CliError::Usage(format!(
            "--t-end {} s gives {:.3e} output samples (every {} s), more than the limit of {MAX_SAMPLES:e}: lower --t-end to at most {} s",
            values::short(cfg.t_end),
            cfg.t_end / cfg.output_dt,
            cfg.output_dt,
            MAX_SAMPLES * cfg.output_dt
        )));
    }
    Ok(())
}

/// Runs one case and writes its CSV, figure and record into `dir`; returns the run and its record.
fn run_case(
    program: &str,
    model: &dyn Model,
    o: &RunOpts,
    case: Case,
    replay: Option<(&Path, &Replay)>,
    dir: &Path,
) -> Result<(Run, Value), CliError> {
    let (mut cfg, mut ov) = config(model, o, case)?;
    if let Some((path, r)) = replay {
        apply_replay(model, &mut cfg, path, r)?;
        ov.replay = Some(path.display().to_string());
    }
    let mut run = simulate(model, &cfg).map_err(CliError::Failed)?;
    if run.summary.diverged && run.t.is_empty() {
        // Stopped before the first sample: the final error the summary holds is the start's, which is no measurement of the
        // run (and 0 when the start is non-finite); null says there is none.
        run.summary.final_error = f64::NAN;
    }
    let stem = format!(
        "case{case}{}",
        if cfg.from_rest { "_from_rest" } else { "" }
    );
    let csv = format!("{stem}.csv");
    write_file(&dir.join(&csv), &report::csv(model, &run))?;
    for w in &run.scenario.warnings {
        eprintln!("case {case}: warning: {w}");
    }
    if let Some(msg) = &run.summary.message {
        eprintln!("case {case}: {msg}");
    }
    let figure = if run.t.is_empty() {
        eprintln!("case {case}: no samples, so no figure");
        None
    } else {
        let title = format!(
            "{} case {case}{}",
            model.info().name,
            if cfg.from_rest { " (from rest)" } else { "" }
        );
        let name = format!("{stem}.{}", o.format.ext());
        let path = dir.join(&name);
        report::plot_run(model, &run, &path, &title)
            .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))?;
        Some(name)
    };
    let mut estimate_figures = vec![];
    if run.estimate.as_ref().is_some_and(|e| !e.x_hat.is_empty()) {
        for (suffix, error) in [("estimate", false), ("estimate_error", true)] {
            let name = format!("{stem}_{suffix}.{}", o.format.ext());
            let path = dir.join(&name);
            let title = format!("{} case {case} on the EKF's estimate", model.info().name);
            report::plot_estimate(model, &run, &path, &title, error)
                .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))?;
            estimate_figures.push(name);
        }
    }
    let mut rec = run.summary.json();
    rec["model"] = json!(model.info().name);
    rec["config"] = record::config_json(model, &cfg, &ov);

    let start = record::scenario_json(model, &run.scenario);
    // Also at the top level, where the summary's own `reference` is the reference's name.
    rec["initial_state"] = start["initial_state"].clone();
    rec["reference_values"] = start["reference"].clone();
    rec["warnings"] = start["warnings"].clone();
    for (k, v) in start {
        rec["config"][k] = v;
    }
    rec["command"] = json!(record::command(
        "simulate",
        model,
        &cfg,
        &ov,
        Some(case),
        o.format.ext()
    ));
    rec["provenance"] = record::provenance(program, model);
    rec["files"] = json!({"csv": csv, "figure": figure, "record": format!("{stem}.json")});
    if !estimate_figures.is_empty() {
        rec["files"]["estimate_figures"] = json!(estimate_figures);
    }
    record::write(&dir.join(format!("{stem}.json")), &rec)?;
    Ok((run, rec))
}

/// `--replay FILE`: the run's every plant and controller parameter, its initial states over the case's and, for a run on the
/// estimate, its estimator settings over the flags' (the run's own noise seed and drawn initial estimate error: a campaign derives
/// them per run, so the campaign's `--noise-seed` alone would run other noise).
fn apply_replay(
    model: &dyn Model,
    cfg: &mut Config,
    path: &Path,
    r: &Replay,
) -> Result<(), CliError> {
    cfg.plant_params = r.plant.clone();
    cfg.ctrl_params = r.ctrl.clone();
    for (n, v) in &r.initial {
        cfg.set_initial(model, n, *v).map_err(|e| {
            CliError::Usage(format!("--replay: {}: initial.{n}: {e}", path.display()))
        })?;
    }
    if let Some(e) = &r.estimator {
        crate::sim::estimated::configure(
            model,
            cfg,
            None,
            Some(e.rate),
            Some(e.noise_seed),
            &e.initial_estimate,
        )
        .map_err(|why| {
            CliError::Usage(format!(
                "--replay: {}: estimator: {}",
                path.display(),
                why.message
            ))
        })?;
        if let Some(est) = &mut cfg.estimator {
            est.draw_initial = e.draw_initial;
        }
    }
    Ok(())
}

fn write_file(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))
}

pub fn run(models: Models, program: &str, a: &SimulateArgs) -> Result<(), CliError> {
    let m = super::target(models, a.model.as_deref(), a.spec.as_deref())?;
    let o = &a.opts;
    let cases: Vec<Case> = match a.case {
        Some(c) => {
            if let Some(why) = c.unsupported(m.info()) {
                let hint = if c.uses_actuators() && !m.info().has_actuators {
                    " (try --case 1)"
                } else {
                    ""
                };
                return Err(CliError::Usage(format!("{why}{hint}")));
            }
            vec![c]
        }
        None => Case::ALL
            .into_iter()
            .filter(|c| c.unsupported(m.info()).is_none())
            .collect(),
    };
    // Validate everything (flags, the replay file) before creating anything.
    let replay = match &a.replay {
        Some(p) => Some((p.as_path(), read_replay(m, p)?)),
        None => None,
    };
    for &c in &cases {
        let (mut cfg, _) = config(m, o, c)?;
        if let Some((p, r)) = &replay {
            apply_replay(m, &mut cfg, p, r)?;
        }
    }
    let st = Staging::new(&o.out_dir, Kind::Simulate)?;
    let dir = st.dir().to_path_buf();
    let mut runs = Vec::new();
    let mut recs = Vec::new();
    for &c in &cases {
        let (run, rec) = run_case(
            program,
            m,
            o,
            c,
            replay.as_ref().map(|(p, r)| (*p, r)),
            &dir,
        )?;
        runs.push(run);
        recs.push(rec);
    }
    if !a.all {
        let rec = recs.remove(0);
        record::write(&dir.join("summary.json"), &rec)?;
        st.commit()?;
        if o.json {
            println!("{rec}");
        } else {
            println!("{}", runs[0].summary.json());
        }
        return Ok(());
    }
    let suffix = if o.from_rest { "_from_rest" } else { "" };
    let comparison = format!("comparison{suffix}.{}", o.format.ext());
    let path = dir.join(&comparison);
    report::plot_comparison(m, &runs, &path)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))?;
    let all = json!({
        "case": "all",
        "cases": recs,
        "provenance": record::provenance(program, m),
        "files": {"comparison": comparison},
    });
    record::write(&dir.join("summary.json"), &all)?;
    st.commit()?;
    if o.json {
        println!("{all}");
    } else {
        let lines: Vec<Value> = runs.iter().map(|r| r.summary.json()).collect();
        for l in &lines {
            println!("{l}");
        }
        println!("{}", json!({"case": "all", "cases": lines}));
    }
    Ok(())
}
