//! The README's "From Rust" example compiles and runs as written: the typed signatures are `b_beta(x, p)`, `law(x, p, v)`, `full_law(x, xa, p, v)`.

use feedlin_generated::trirotor::{self, Params};
use feedlin_model::nalgebra::SVector;

#[test]
fn readme_from_rust_example_runs_and_its_law_inverts_b_beta() {
    let p = Params::default();
    let x = SVector::<f64, { trirotor::NX }>::from([
        0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.2, -0.2, 0.3, 1.0, -1.0, 3.0,
    ]);
    let (b, beta) = trirotor::b_beta(&x, &p);
    let v = SVector::<f64, 6>::repeat(0.1);
    let u = trirotor::law(&x, &p, &v).expect("a regular state");
    assert!((beta * u + b - v).amax() <= 1e-9 * (b.amax() + v.amax() + beta.amax() * u.amax()));
    let xa = SVector::<f64, { trirotor::NA }>::from([614.7, 614.7, 614.7, 0.0538, 0.0538, 0.0538]);
    assert!(trirotor::full_law(&x, &xa, &p, &v).is_ok());
    assert!(trirotor::REPORT_TEXT.contains("model trirotor"));
}
