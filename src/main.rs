//! The `feedlin` binary: the generic command line of [`feedlin::cli`] over the compiled-in models.

fn main() -> std::process::ExitCode {
    feedlin::cli::main(feedlin::MODELS)
}
