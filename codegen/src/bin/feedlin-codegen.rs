//! Command-line front end of the generator: `check`, `emit` and `report` (DESIGN.md section 4).

use feedlin_codegen::{error::Errors, generate, sym::Cas, write_all, Generated};
use std::process::ExitCode;

const USAGE: &str = "usage:
  feedlin-codegen check SPEC...
  feedlin-codegen emit SPEC... --out-dir DIR
  feedlin-codegen report SPEC [--json]";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = args.first() else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    let mut specs = vec![];
    let mut out_dir = None;
    let mut json = false;
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out-dir" => match it.next() {
                Some(d) => out_dir = Some(std::path::PathBuf::from(d)),
                None => return usage("--out-dir needs a directory"),
            },
            "--json" => json = true,
            "-h" | "--help" => {
                println!("{USAGE}");
                return ExitCode::SUCCESS;
            }
            s if s.starts_with("--") => return usage(&format!("unknown option {s}")),
            s => specs.push(s.to_string()),
        }
    }
    if specs.is_empty() {
        return usage("no spec given");
    }
    match cmd.as_str() {
        "check" | "emit" | "report" => {}
        other => return usage(&format!("unknown command {other}")),
    }
    if cmd == "emit" && out_dir.is_none() {
        return usage("emit needs --out-dir DIR");
    }
    if cmd == "report" && specs.len() != 1 {
        return usage("report takes one spec");
    }
    let cas = match start_symbolica() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut models: Vec<Generated> = vec![];
    let mut errors = Errors::default();
    for s in &specs {
        match std::fs::read(s) {
            Ok(bytes) => match feedlin_codegen::decode(s, &bytes).and_then(|text| generate(s, &text, &cas)) {
                Ok(g) => {
                    for w in &g.warnings {
                        eprint!("{w}");
                    }
                    models.push(g)
                }
                Err(e) => errors.0.extend(e.0),
            },
            Err(e) => {
                eprintln!("error: cannot read {s}: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    if !errors.0.is_empty() {
        eprint!("{errors}");
        return ExitCode::FAILURE;
    }
    match cmd.as_str() {
        "check" => {
            for g in &models {
                println!(
                    "ok: {} (relative degrees {:?})",
                    g.name, g.report.plant.relative_degrees
                );
            }
        }
        "emit" => {
            let dir = out_dir.unwrap_or_default();
            let mut sorted: Vec<&Generated> = models.iter().collect();
            sorted.sort_by(|a, b| a.name.cmp(&b.name));
            if let Err(e) = write_all(&models, &dir) {
                eprintln!("error: cannot write into {}: {e}", dir.display());
                return ExitCode::FAILURE;
            }
            for g in sorted {
                println!("wrote {}", dir.join(format!("{}.rs", g.name)).display());
            }
        }
        _ => {
            let r = &models[0].report;
            if json {
                println!("{}", r.json());
            } else {
                print!("{}", r.text());
            }
        }
    }
    ExitCode::SUCCESS
}

/// Takes the symbolica lock and starts symbolica with stdout pointed at stderr.
/// Unlicensed symbolica prints its restricted-mode notice on stdout when it starts; on stderr the user still sees it, and stdout carries only this command's output (the JSON of `report --json`).
fn start_symbolica() -> Result<Cas, String> {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    // SAFETY: dup/dup2/close on the process's own standard descriptors; no Rust object owns fd 1 exclusively, and it is restored below.
    let saved = unsafe { libc::dup(1) };
    if saved >= 0 {
        unsafe { libc::dup2(2, 1) };
    }
    let cas = Cas::acquire().and_then(|c| c.atom(&feedlin_codegen::expr::Expr::int(1)).map(|_| c));
    let _ = std::io::stdout().flush();
    if saved >= 0 {
        unsafe {
            libc::dup2(saved, 1);
            libc::close(saved);
        }
    }
    cas
}

fn usage(msg: &str) -> ExitCode {
    eprintln!("error: {msg}\n{USAGE}");
    ExitCode::from(2)
}
