//! The whole `feedlin` command line (models, eval, verify, simulate, sweep) over this crate's own models.

feedlin_model::include_models!();

fn main() -> std::process::ExitCode {
    feedlin::cli::main(MODELS)
}
