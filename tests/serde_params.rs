//! With feedlin-generated's `serde` feature, every emitted `Params` serialises under its spec names and round-trips.

use feedlin_generated::{arm_servo, trirotor};

#[test]
fn params_serialise_by_spec_name_and_round_trip() {
    let mut p = trirotor::Params::default();
    p.kf *= 1.5;
    let json = serde_json::to_value(p).unwrap();
    let keys: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    let mut names = trirotor::PARAM_NAMES.to_vec();
    names.sort_unstable();
    let mut sorted = keys.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, names, "keys are the spec's parameter names");
    let back: trirotor::Params = serde_json::from_value(json).unwrap();
    assert_eq!(back, p);
    let a = arm_servo::Params::default();
    let back: arm_servo::Params =
        serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
    assert_eq!(back, a);
}
