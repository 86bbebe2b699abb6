//! Generates ../models/*.toml into OUT_DIR with the same Builder a user's build script calls; a spec error fails the build with the rendered message.

fn main() {
    let built = feedlin_codegen::Builder::new()
        .specs_dir("../models")
        .display_prefix("models")
        .serde("serde")
        .compile();
    if let Err(errs) = built {
        eprintln!("{errs}");
        eprintln!("run `cargo run -p feedlin-codegen -- check models/*.toml` for the same messages outside the build");
        std::process::exit(1);
    }
}
