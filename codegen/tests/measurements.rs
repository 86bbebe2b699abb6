//! `[measurements]` and `[process_noise]` (issue 35): the estimator's functions appear only where a spec declares sensors, the
//! report's local observability counts the rank and names the unobservable directions, and spec errors are located.

use feedlin_codegen::{generate, symbolic::cas::Cas};

const PLANT: &str = r#"
[states]
x = "position [m]"
v = "velocity [m/s]"
th = "heading [rad]"
w = "turn rate [rad/s]"

[inputs]
f = "force [N]"
t = "torque [N m]"

[dynamics]
x = "v"
v = "f"
th = "w"
w = "t"

[outputs]
y_x = "x"
y_th = "th"
"#;

#[test]
fn an_unmeasured_heading_is_named_as_the_unobservable_direction() {
    let cas = Cas::acquire().unwrap();
    let text = format!(
        "{PLANT}\n[measurements]\npos = {{ expr = \"x\", sd = 0.1 }}\n\n[process_noise]\nv = 0.2\n"
    );
    let g = generate("unobservable.toml", &text, &cas).unwrap_or_else(|e| panic!("{e}"));
    let j = g.report.json();
    let o = &j["estimation"]["observability"];
    assert_eq!(o["rank"], 2, "{o}");
    assert_eq!(o["observable"], false);
    let dirs = o["unobservable_directions"].as_array().unwrap();
    assert_eq!(dirs.len(), 2, "{o}");
    for d in dirs {
        for k in d.as_object().unwrap().keys() {
            assert!(
                k == "th" || k == "w",
                "an observable state `{k}` in an unobservable direction: {o}"
            );
        }
    }
    assert!(g.report.text().contains("NOT locally observable"));
    assert!(g.code.contains("fn meas_jacobian") && g.code.contains("fn xdot_jacobian"));
}

#[test]
fn measuring_the_heading_too_makes_it_observable_and_without_sensors_there_are_no_estimator_functions(
) {
    let cas = Cas::acquire().unwrap();
    let text = format!("{PLANT}\n[measurements]\npos = {{ expr = \"x\", sd = 0.1 }}\ncompass = {{ expr = \"th\", sd = 0.01 }}\n");
    let g = generate("observable.toml", &text, &cas).unwrap_or_else(|e| panic!("{e}"));
    let o = &g.report.json()["estimation"]["observability"];
    assert_eq!(
        (o["rank"].as_u64(), o["observable"].as_bool()),
        (Some(4), Some(true)),
        "{o}"
    );
    let plain = generate("plain.toml", PLANT, &cas).unwrap_or_else(|e| panic!("{e}"));
    assert!(plain.report.json().get("estimation").is_none());
    assert!(!plain.code.contains("meas_jacobian") && !plain.code.contains("fn estimation"));
}

#[test]
fn a_measurement_of_an_input_is_refused_at_its_line_and_column() {
    let cas = Cas::acquire().unwrap();
    let text = format!("{PLANT}\n[measurements]\naccel = {{ expr = \"f + 0*x\", sd = 0.1 }}\n");
    let e = generate("bad.toml", &text, &cas).err().expect("refused");
    let line = text.lines().position(|l| l.starts_with("accel")).unwrap() + 1;
    let d = &e.0[0];
    assert_eq!(d.problem.code(), "measurement_depends_on_input", "{e}");
    assert_eq!((d.loc.line, d.loc.col), (line, 19), "{e}");
}
