//! The `feedlin` command: `models`, `eval`, `verify`, `simulate` (DESIGN.md section 4).

use feedlin::{eval, point::Point, verify};
use std::process::ExitCode;

const USAGE: &str = "usage:
  feedlin models
  feedlin eval MODEL --at POINT.json
  feedlin verify [MODEL]
  feedlin simulate MODEL --case N --out DIR [--from-rest]";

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
                "{:<16} {:<24} {:>7} {:>12}  {}",
                "model", "function", "checks", "worst rel", "against"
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
        "-h" | "--help" => {
            println!("{USAGE}");
            Ok(ExitCode::SUCCESS)
        }
        other => Err(format!("unknown command `{other}`\n{USAGE}")),
    }
}
