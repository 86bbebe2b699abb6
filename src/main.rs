//! The `feedlin` command: `models`, `eval`, `verify`, `simulate` (DESIGN.md section 4).

use feedlin::{eval, point::Point, verify};
use std::process::ExitCode;

const USAGE: &str = "usage:
  feedlin models
  feedlin eval MODEL --at POINT.json
  feedlin verify [MODEL]
  feedlin simulate MODEL (--case N | --all) --out DIR [--from-rest] [OPTIONS]
  feedlin sweep MODEL --out DIR [OPTIONS]
simulate/sweep options:
  --controller lsdp|lqr|place   outer loop (default lsdp)
  --wc W1,W2,...            crossover per output channel [rad/s]
  --c C                     inner backstepping gain, case 3 (default 150)
  --filter-tau T            command filter for actuator relative degree 2 (default 0.005 s)
  --dt DT                   RK4 step (default 1e-3 s)
  --integrator rk4|dp45     fixed-step RK4 (default) or adaptive Dormand-Prince 5(4), rtol 1e-8
  --t-end T                 end time (default 15 s)
  --param NAME=VALUE        set a parameter of plant and controller
  --model-error PCT         controller parameters = plant parameters * (1 + PCT/100)
  --reference step|smooth|circle|figure8|FILE.csv   output reference (default step)
  --integral                integral action in the outer loop
  --sample-rate HZ          sampled-data controller with zero-order hold
  --limits                  apply the spec's [actuators.limits] (cases 2-4)
  --flight                  (sweep) circle, integral-action, limit and sample-rate figures";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn model(name: &str) -> Result<&'static dyn feedlin::Model, String> {
    feedlin::find(name).ok_or_else(|| {
        let known: Vec<&str> = feedlin::MODELS.iter().map(|m| m.info().name).collect();
        format!(
            "unknown model `{name}` (compiled-in models: {})",
            known.join(", ")
        )
    })
}

fn run(args: &[String]) -> Result<ExitCode, String> {
    let Some(cmd) = args.first() else {
        eprintln!("{USAGE}");
        return Ok(ExitCode::from(2));
    };
    match cmd.as_str() {
        "models" => {
            for m in feedlin::MODELS {
                println!("{}", m.info().name);
            }
            Ok(ExitCode::SUCCESS)
        }
        "eval" => {
            let (name, rest) = args
                .get(1)
                .map(|n| (n, &args[2..]))
                .ok_or("eval needs MODEL")?;
            let path = match rest {
                [flag, p] if flag == "--at" => p,
                _ => return Err(format!("eval needs --at POINT.json\n{USAGE}")),
            };
            let m = model(name)?;
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("cannot read {path}: {e}"))?;
            let v: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| format!("{path}: invalid JSON: {e}"))?;
            let pt = Point::from_json(m, &v).map_err(|e| format!("{path}: {e}"))?;
            println!("{}", eval::eval_json(m, &pt)?);
            Ok(ExitCode::SUCCESS)
        }
        "verify" => {
            let models: Vec<&dyn feedlin::Model> = match args.get(1) {
                Some(n) => vec![model(n)?],
                None => feedlin::MODELS.to_vec(),
            };
            let mut failed = false;
            println!(
                "{:<16} {:<24} {:>7} {:>12}  against",
                "model", "function", "checks", "worst rel"
            );
            for m in models {
                let rows = verify::verify(m, 20, 0xFEED)?;
                for r in &rows {
                    failed |= !r.passed();
                    println!(
                        "{:<16} {:<24} {:>7} {:>12.3e}  {}{}",
                        m.info().name,
                        r.function,
                        r.checks,
                        r.worst,
                        r.against,
                        if r.passed() { "" } else { "  FAIL" }
                    );
                }
            }
            println!(
                "{}",
                if failed {
                    "verification FAILED"
                } else {
                    "all functions agree with finite differences (tolerance 1e-6)"
                }
            );
            Ok(if failed {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            })
        }
        "simulate" | "sweep" => simulate_cmd(cmd == "sweep", &args[1..]),
        "-h" | "--help" => {
            println!("{USAGE}");
            Ok(ExitCode::SUCCESS)
        }
        other => Err(format!("unknown command `{other}`\n{USAGE}")),
    }
}

/// `feedlin simulate` and `feedlin sweep`: options, runs, files, and the JSON summary as the last stdout line.
fn simulate_cmd(sweep: bool, args: &[String]) -> Result<ExitCode, String> {
    use feedlin::sim::{report, simulate, sweep::sweep as run_sweep, Config};
    use std::path::PathBuf;
    let name = args
        .first()
        .ok_or(format!("simulate needs MODEL\n{USAGE}"))?;
    let m = model(name)?;
    let mut cfg = Config::new(m, 1);
    let (mut case, mut all, mut out): (Option<u8>, bool, Option<PathBuf>) = (None, false, None);
    let mut model_error = None;
    let mut flight = false;
    let mut it = args[1..].iter();
    let num = |flag: &str, v: Option<&String>| -> Result<f64, String> {
        let v = v.ok_or(format!("{flag} needs a value"))?;
        v.parse::<f64>()
            .map_err(|_| format!("{flag}: `{v}` is not a number"))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--case" => {
                let v = num("--case", it.next())?;
                if ![1.0, 2.0, 3.0, 4.0].contains(&v) {
                    return Err(format!("--case must be 1, 2, 3 or 4, not {v}"));
                }
                case = Some(v as u8);
            }
            "--all" => all = true,
            "--out" => out = Some(PathBuf::from(it.next().ok_or("--out needs DIR")?)),
            "--from-rest" => cfg.from_rest = true,
            "--controller" => {
                cfg.controller = it.next().ok_or("--controller needs a value")?.parse()?
            }
            "--wc" => {
                let v = it.next().ok_or("--wc needs a list")?;
                let w: Result<Vec<f64>, _> = v.split(',').map(|s| s.trim().parse()).collect();
                cfg.wc = Some(w.map_err(|_| format!("--wc: bad list `{v}`"))?);
            }
            "--c" => cfg.inner_gain = num("--c", it.next())?,
            "--filter-tau" => cfg.filter_tau = num("--filter-tau", it.next())?,
            "--dt" => cfg.dt = num("--dt", it.next())?,
            "--integrator" => {
                cfg.integrator = it.next().ok_or("--integrator needs rk4 or dp45")?.parse()?
            }
            "--t-end" => cfg.t_end = num("--t-end", it.next())?,
            "--model-error" => model_error = Some(num("--model-error", it.next())?),
            "--reference" => {
                cfg.reference = it.next().ok_or("--reference needs a value")?.parse()?
            }
            "--integral" => cfg.integral = true,
            "--sample-rate" => cfg.sample_rate = Some(num("--sample-rate", it.next())?),
            "--limits" => cfg.spec_limits(m),
            "--flight" => flight = true,
            "--param" => {
                let v = it.next().ok_or("--param needs NAME=VALUE")?;
                let (n, x) = v
                    .split_once('=')
                    .ok_or(format!("--param: `{v}` is not NAME=VALUE"))?;
                let x = x
                    .parse()
                    .map_err(|_| format!("--param: `{x}` is not a number"))?;
                cfg.set_param(m, n, x)?;
            }
            other => return Err(format!("unknown option `{other}`\n{USAGE}")),
        }
    }
    if let Some(pct) = model_error {
        cfg.model_error(pct);
    }
    let out = out.ok_or(format!("--out DIR is required\n{USAGE}"))?;
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    if sweep {
        if flight {
            feedlin::sim::flight::figures(m, &out, &cfg)?;
        } else {
            run_sweep(m, &out, &cfg)?;
        }
        println!(
            "{}",
            serde_json::json!({"sweep": m.info().name, "out": out.display().to_string()})
        );
        return Ok(ExitCode::SUCCESS);
    }
    let cases: Vec<u8> = match (case, all) {
        (Some(_), true) => return Err("give either --case N or --all".into()),
        (Some(c), false) => vec![c],
        (None, true) => vec![1, 2, 3, 4],
        (None, false) => return Err(format!("simulate needs --case N or --all\n{USAGE}")),
    };
    let suffix = if cfg.from_rest { "_from_rest" } else { "" };
    let mut runs = Vec::new();
    for c in cases {
        let mut cc = cfg.clone();
        cc.case = c;
        let run = simulate(m, &cc)?;
        let stem = format!("case{c}{suffix}");
        let csv = out.join(format!("{stem}.csv"));
        std::fs::write(&csv, report::csv(m, &run))
            .map_err(|e| format!("{}: {e}", csv.display()))?;
        if let Some(msg) = &run.summary.message {
            eprintln!("case {c}: {msg}");
        }
        if run.t.is_empty() {
            eprintln!("case {c}: no samples, so no plot");
        } else {
            let title = format!(
                "{} case {c}{}",
                m.info().name,
                if cfg.from_rest { " (from rest)" } else { "" }
            );
            report::plot_run(m, &run, &out.join(format!("{stem}.svg")), &title)?;
        }
        runs.push(run);
    }
    if all {
        report::plot_comparison(m, &runs, &out.join(format!("comparison{suffix}.svg")))?;
        for r in &runs {
            println!("{}", r.summary.json());
        }
        let cases: Vec<_> = runs.iter().map(|r| r.summary.json()).collect();
        println!("{}", serde_json::json!({"case": "all", "cases": cases}));
    } else {
        println!("{}", runs[0].summary.json());
    }
    Ok(ExitCode::SUCCESS)
}
