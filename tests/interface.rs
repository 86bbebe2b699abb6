//! The slice-level interface of every bundled model: typed ids resolve, wrong slice lengths are errors (never panics), and the table is consistent.

use feedlin::{Arg, Args, Function, LawError, Model, System};

fn args(b: &[Vec<f64>]) -> Args<'_> {
    Args {
        x: &b[0],
        xa: &b[1],
        u: &b[2],
        xdot: &b[3],
        v: &b[4],
        p: &b[5],
    }
}

fn lengths(m: &dyn Model) -> [(Arg, usize); 6] {
    let i = m.info();
    [
        (Arg::X, i.state_names.len()),
        (Arg::Xa, i.actuator_state_names.len()),
        (Arg::U, i.input_names.len()),
        (Arg::Xdot, i.state_names.len()),
        (Arg::V, i.output_names.len()),
        (Arg::P, i.param_names.len()),
    ]
}

#[test]
fn every_function_is_found_by_its_id_and_a_wrong_slice_length_is_an_error() {
    for m in feedlin::MODELS {
        let info = m.info();
        for (k, f) in info.functions.iter().enumerate() {
            assert_eq!(
                info.index(f.id),
                Some(k),
                "{}: {} is not found by its id",
                info.name,
                f.name
            );
            assert_eq!(f.name, f.id.name());
            let mut buf: Vec<Vec<f64>> = lengths(*m).iter().map(|&(_, n)| vec![0.3; n]).collect();
            if f.id == Function::Law(System::Actuator) {
                buf[4] = vec![0.3; info.actuator_output_names.len()];
            }
            buf[5] = info.param_defaults.to_vec();
            let mut out = vec![0.0; f.rows * f.cols];
            match m.call(k, &args(&buf), &mut out) {
                Ok(()) | Err(LawError::Singular { .. } | LawError::NonFinite) => {}
                Err(e) => panic!("{}: {} with right lengths: {e}", info.name, f.name),
            }
            let mut short_out = vec![0.0; f.rows * f.cols + 1];
            assert!(
                matches!(
                    m.call(k, &args(&buf), &mut short_out),
                    Err(LawError::WrongLength { arg: Arg::Out, .. })
                ),
                "{}: {} accepts a wrong output length",
                info.name,
                f.name
            );
            for &arg in f.args {
                let slot = lengths(*m).iter().position(|&(a, _)| a == arg).unwrap();
                let mut bad = buf.clone();
                bad[slot].push(1.0);
                let e = m.call(k, &args(&bad), &mut out);
                assert!(
                    matches!(e, Err(LawError::WrongLength { arg: a, .. }) if a == arg),
                    "{}: {} with a long `{}`: {e:?}",
                    info.name,
                    f.name,
                    arg.name()
                );
            }
        }
        assert!(matches!(
            m.call(info.functions.len(), &Args::default(), &mut []),
            Err(LawError::UnknownFunction(_))
        ));
        assert!(matches!(
            m.call_fn(Function::C1, &Args::default(), &mut []),
            Err(LawError::Missing(_)) | Err(LawError::WrongLength { .. })
        ));
    }
}
