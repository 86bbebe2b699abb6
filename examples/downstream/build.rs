fn main() {
    if let Err(e) = feedlin_codegen::Builder::new().compile() {
        eprintln!("{e}");
        std::process::exit(1);
    }
}
