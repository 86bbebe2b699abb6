//! `feedlin-codegen new NAME`: writes a commented template spec (single-input, multi-input or with actuators) that builds as it is.

use clap::{ArgGroup, Args};
use std::path::PathBuf;

/// The three templates; each is a valid spec (tested: `new` then `check`).
const SISO: &str = include_str!("templates/siso.toml");
const MIMO: &str = include_str!("templates/mimo.toml");
const ACTUATORS: &str = include_str!("templates/actuators.toml");

#[derive(Args)]
#[command(group(ArgGroup::new("kind").args(["siso", "mimo", "actuators"])))]
pub struct NewArgs {
    /// Model name: a lowercase identifier (letters, digits, `_`), used as the file stem and the module name
    #[arg(value_name = "NAME")]
    pub name: String,
    /// One input, one output: a damped pendulum (the default)
    #[arg(long)]
    pub siso: bool,
    /// Two inputs, two outputs: a point mass with drag in the plane
    #[arg(long)]
    pub mimo: bool,
    /// A plant with actuator dynamics: a pendulum driven by a first-order motor
    #[arg(long)]
    pub actuators: bool,
    /// Folder to write NAME.toml into (created if missing)
    #[arg(long, value_name = "DIR", default_value = "models", value_parser = crate::non_empty_path)]
    pub dir: PathBuf,
}

/// Why nothing was written.
pub enum NewError {
    /// The request itself is wrong (exit 2).
    Usage(String),
    /// The file system refused (exit 1).
    Io(String),
}

/// Rust keywords (strict and reserved, 2021 edition): a model name becomes a module name, so these are refused.
const KEYWORDS: &[&str] = &[
    "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn", "for",
    "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return",
    "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use", "where",
    "while", "async", "await", "dyn", "abstract", "become", "box", "do", "final", "macro",
    "override", "priv", "typeof", "unsized", "virtual", "yield", "try", "gen", "union",
];

/// A model name the generator accepts as a file stem and that makes a plain module name.
pub fn validate_name(name: &str) -> Result<(), String> {
    if !feedlin_codegen::expr::ident::is_module_name(name) || name == "_" {
        return Err(format!(
            "invalid model name `{name}`: use a lowercase identifier such as `my_plant` (letters a-z, digits, `_`, not starting with a digit)"
        ));
    }
    if KEYWORDS.contains(&name) {
        return Err(format!(
            "invalid model name `{name}`: it is a Rust keyword and names the generated module; try `{name}_model`"
        ));
    }
    Ok(())
}

pub fn run(a: &NewArgs) -> Result<(), NewError> {
    validate_name(&a.name).map_err(NewError::Usage)?;
    let template = if a.mimo {
        MIMO
    } else if a.actuators {
        ACTUATORS
    } else {
        SISO
    };
    let path = a.dir.join(format!("{}.toml", a.name));
    std::fs::create_dir_all(&a.dir)
        .map_err(|e| NewError::Io(format!("cannot create {}: {e}", a.dir.display())))?;
    // create_new refuses an existing file atomically, so a spec is never overwritten.
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => NewError::Usage(format!(
                "{} already exists; choose another name or remove it first",
                path.display()
            )),
            _ => NewError::Io(format!("cannot create {}: {e}", path.display())),
        })?;
    use std::io::Write;
    f.write_all(template.as_bytes())
        .map_err(|e| NewError::Io(format!("cannot write {}: {e}", path.display())))?;
    eprintln!(
        "wrote {}; check it with `feedlin-codegen check {}`",
        path.display(),
        path.display()
    );
    Ok(())
}
