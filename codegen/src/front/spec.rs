//! First pipeline stage: reads a model spec (TOML) into ordered tables of entries that remember where they stand in the file.

use crate::error::{Diagnostic, Problem, SourceMap};
use toml_edit::{ImDocument, Item, Table};

/// One `name = value` entry of a table.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: String,
    /// Byte offset of the key.
    pub key_offset: usize,
    pub value: Value,
    /// Byte offset of the first character inside the string value (after the quote), or of the value itself.
    pub value_offset: usize,
    /// False for strings whose text differs from the source bytes (escapes, multi-line), where offsets inside cannot be mapped.
    pub exact_offsets: bool,
}

/// The value of an entry.
#[derive(Clone, Debug)]
pub enum Value {
    Str(String),
    Num(f64),
    Other(&'static str),
}

/// The spec's tables, in file order.
#[derive(Clone, Debug, Default)]
pub struct RawSpec {
    pub doc: Option<String>,
    pub parameters: Vec<Entry>,
    pub states: Vec<Entry>,
    pub inputs: Vec<Entry>,
    pub definitions: Vec<Entry>,
    pub dynamics: Vec<Entry>,
    pub outputs: Vec<Entry>,
    pub actuators: Option<RawActuators>,
    /// Byte offset of the `[actuators]` header (for errors about the section as a whole).
    pub actuators_offset: usize,
    /// `[extension]`: plant input name = number of integrators of a stated dynamic extension, and the header's offset.
    pub extension: Option<(Vec<Entry>, usize)>,
    /// `[scenario]`: the simulation scenario the spec carries.
    pub scenario: Option<RawScenario>,
    /// `[uncertainty]`: dispersions for Monte Carlo campaigns, in file order.
    pub uncertainty: Vec<UncertaintyEntry>,
    /// `[coordinates]` of a mechanics spec: generalised coordinate = description.
    pub coordinates: Vec<Entry>,
    /// `[velocities]`: coordinate = name of its rate.
    pub velocities: Vec<Entry>,
    /// `[lagrangian]`: the energies (or the mass matrix) of a mechanics spec.
    pub lagrangian: Option<RawLagrangian>,
    /// `[forces]`: coordinate = generalised force.
    pub forces: Vec<Entry>,
    /// Offsets of the `[states]` and `[dynamics]` headers, for the error of a spec that has them beside `[lagrangian]`.
    pub states_offset: Option<usize>,
    pub dynamics_offset: Option<usize>,
    /// `[measurements]` and `[process_noise]` ([`crate::symbolic::measurements`]).
    pub estimation: crate::front::measurements::RawEstimation,
}

/// The `[lagrangian]` table: `kinetic` or `mass_matrix` (rows of strings), optional `potential` and `dissipation`.
#[derive(Clone, Debug, Default)]
pub struct RawLagrangian {
    pub offset: usize,
    pub kinetic: Option<Entry>,
    /// Rows of entries named `mass_matrix[i][j]`, and the offset of the key.
    pub mass_matrix: Option<(Vec<Vec<Entry>>, usize)>,
    pub potential: Option<Entry>,
    pub dissipation: Option<Entry>,
    /// `inverse = "auto" | "explicit" | "implicit"`: how q'' = M^-1 (Q - h) is formed.
    pub inverse: Option<Entry>,
}

/// One entry of `[uncertainty]`: `NAME = { normal = [a, b] }` or `{ uniform = [a, b] }`, optionally `known = true`;
/// `"initial.STATE"` (or a nested `initial` table) disperses a plant state's initial value. Names are resolved in the model stage.
#[derive(Clone, Debug)]
pub struct UncertaintyEntry {
    pub name: String,
    pub key_offset: usize,
    /// True for `initial.STATE` (absolute values in the state's unit), false for a parameter (factors of its nominal value).
    pub initial: bool,
    /// True for `normal = [mean, sd]`, false for `uniform = [lo, hi]`.
    pub normal: bool,
    pub a: f64,
    pub b: f64,
    /// `known = true`: the controller is given the drawn value (else it keeps the nominal one).
    pub known: bool,
}

/// The `[scenario]` table: `[scenario.initial]`, `[scenario.reference]`, `[scenario.trim]`, `[scenario.crossover]` (name = number) and `t_end`.
#[derive(Clone, Debug, Default)]
pub struct RawScenario {
    pub initial: Vec<Entry>,
    pub reference: Vec<Entry>,
    pub trim: Vec<Entry>,
    pub crossover: Vec<Entry>,
    /// `t_end = SECONDS` and its offset.
    pub t_end: Option<(f64, usize)>,
    pub offset: usize,
}

/// The `[actuators.*]` tables.
#[derive(Clone, Debug, Default)]
pub struct RawActuators {
    pub states: Vec<Entry>,
    pub inputs: Vec<Entry>,
    pub definitions: Vec<Entry>,
    pub dynamics: Vec<Entry>,
    pub drive: Vec<Entry>,
    /// Byte offset of the `[actuators.drive]` header, where a missing drive entry is reported.
    pub drive_offset: Option<usize>,
    pub outputs: Option<Vec<Entry>>,
    pub reference: Option<Vec<Entry>>,
    /// `[actuators.limits]`: `name = [min, max]` per actuator input or state.
    pub limits: Vec<LimitEntry>,
    /// `[actuators.rate_limits]`: `name = [min, max]` rates (units per second) per actuator input or state.
    pub rate_limits: Vec<LimitEntry>,
}

/// One `name = [min, max]` entry of `[actuators.limits]`; the bounds are checked in the model stage.
#[derive(Clone, Debug)]
pub struct LimitEntry {
    pub name: String,
    pub key_offset: usize,
    /// Byte offset of the array.
    pub value_offset: usize,
    pub min: f64,
    pub max: f64,
}

const TOP: &[&str] = &[
    "doc",
    "parameters",
    "states",
    "inputs",
    "definitions",
    "dynamics",
    "outputs",
    "actuators",
    "extension",
    "scenario",
    "uncertainty",
    "coordinates",
    "velocities",
    "lagrangian",
    "forces",
    "measurements",
    "process_noise",
];
const LAGRANGIAN: &[&str] = &[
    "kinetic",
    "mass_matrix",
    "potential",
    "dissipation",
    "inverse",
];
const SCENARIO: &[&str] = &["initial", "reference", "trim", "crossover", "t_end"];
const ACT: &[&str] = &[
    "states",
    "inputs",
    "definitions",
    "dynamics",
    "drive",
    "outputs",
    "reference",
    "limits",
    "rate_limits",
];

/// Reads the TOML structure; every problem found is pushed to `errs`.
pub fn read(src: &SourceMap, errs: &mut Vec<Diagnostic>) -> Option<RawSpec> {
    let doc = match ImDocument::parse(src.text.clone()) {
        Ok(d) => d,
        Err(e) => {
            let off = e.span().map_or(0, |s| s.start);
            let msg = e.message().trim().to_string();
            errs.push(src.error(off, Problem::InvalidToml { message: msg }));
            return None;
        }
    };
    let root = doc.as_table();
    let mut spec = RawSpec::default();
    for (key, item) in root.iter() {
        let off = key_offset(root, key);
        if !TOP.contains(&key) {
            errs.push(
                src.error(
                    off,
                    Problem::UnknownKey {
                        place: "top-level entry",
                        key: key.to_string(),
                    },
                )
                .with_note(format!("expected one of: {}", TOP.join(", "))),
            );
            continue;
        }
        if key == "doc" {
            match item.as_str() {
                Some(s) => {
                    let span = item.as_value().and_then(|v| v.span());
                    check_text(src, s, span, errs);
                    spec.doc = Some(s.to_string())
                }
                None => errs.push(src.error(off, wrong_type("doc", "a string"))),
            }
            continue;
        }
        if key == "actuators" {
            spec.actuators_offset = off;
            spec.actuators = actuators(src, item, off, errs);
            continue;
        }
        if key == "scenario" {
            spec.scenario = scenario(src, item, off, errs);
            continue;
        }
        if key == "measurements" || key == "process_noise" {
            crate::front::measurements::read(src, key, item, off, errs, &mut spec.estimation);
            continue;
        }
        if key == "uncertainty" {
            match item.as_table_like() {
                Some(t) => uncertainty(src, t, false, errs, &mut spec.uncertainty),
                None => errs.push(src.error(off, wrong_type(key, "a table"))),
            }
            continue;
        }
        let Some(t) = item.as_table() else {
            errs.push(src.error(off, wrong_type(key, "a table")));
            continue;
        };
        if key == "lagrangian" {
            spec.lagrangian = Some(lagrangian(src, t, off, errs));
            continue;
        }
        let es = entries(src, t, errs);
        match key {
            "coordinates" => spec.coordinates = es,
            "velocities" => spec.velocities = es,
            "forces" => spec.forces = es,
            "parameters" => spec.parameters = es,
            "states" => {
                spec.states_offset = Some(off);
                spec.states = es
            }
            "inputs" => spec.inputs = es,
            "definitions" => spec.definitions = es,
            "dynamics" => {
                spec.dynamics_offset = Some(off);
                spec.dynamics = es
            }
            "extension" => spec.extension = Some((es, off)),
            _ => spec.outputs = es,
        }
    }
    Some(spec)
}

/// Reads `[lagrangian]`: string entries, and `mass_matrix` as an array of rows of strings (each element an entry of its own, so errors point into it).
fn lagrangian(
    src: &SourceMap,
    t: &Table,
    offset: usize,
    errs: &mut Vec<Diagnostic>,
) -> RawLagrangian {
    let mut lag = RawLagrangian {
        offset,
        ..Default::default()
    };
    let strings = entries(src, t, errs);
    for (key, item) in t.iter() {
        let off = key_offset(t, key);
        if !LAGRANGIAN.contains(&key) {
            errs.push(
                src.error(
                    off,
                    Problem::UnknownKey {
                        place: "[lagrangian] entry",
                        key: key.to_string(),
                    },
                )
                .with_note(format!("expected one of: {}", LAGRANGIAN.join(", "))),
            );
            continue;
        }
        if key == "mass_matrix" {
            let rows = item.as_array().and_then(|rows| {
                rows.iter()
                    .enumerate()
                    .map(|(i, row)| {
                        row.as_array()?
                            .iter()
                            .enumerate()
                            .map(|(j, v)| {
                                let s = v.as_str()?;
                                let span = v.span().unwrap_or(off..off);
                                check_text(src, s, Some(span.clone()), errs);
                                let raw = &src.text[span.clone()];
                                let exact = raw.len() >= 2
                                    && raw.starts_with('"')
                                    && !raw.starts_with("\"\"\"")
                                    && &raw[1..raw.len() - 1] == s;
                                Some(Entry {
                                    name: format!("mass_matrix[{i}][{j}]"),
                                    key_offset: span.start,
                                    value: Value::Str(s.to_string()),
                                    value_offset: span.start + 1,
                                    exact_offsets: exact,
                                })
                            })
                            .collect::<Option<Vec<Entry>>>()
                    })
                    .collect::<Option<Vec<Vec<Entry>>>>()
            });
            match rows {
                Some(rows) => lag.mass_matrix = Some((rows, off)),
                None => errs.push(
                    src.error(off, wrong_type("mass_matrix", "an array of rows of strings"))
                        .with_note("for example `mass_matrix = [[\"m1 + m2\", \"m2*l*cos(q2)\"], [\"m2*l*cos(q2)\", \"m2*l^2\"]]`"),
                ),
            }
            continue;
        }
        match strings.iter().find(|e| e.name == key).cloned() {
            Some(e) if matches!(e.value, Value::Str(_)) => match key {
                "kinetic" => lag.kinetic = Some(e),
                "potential" => lag.potential = Some(e),
                "inverse" => lag.inverse = Some(e),
                _ => lag.dissipation = Some(e),
            },
            _ => errs.push(src.error(off, wrong_type(key, "a string (an expression)"))),
        }
    }
    lag
}

/// Reads `[actuators]`: its sub-tables (states, inputs, definitions, dynamics, drive, outputs, reference, limits).
fn actuators(
    src: &SourceMap,
    item: &Item,
    off: usize,
    errs: &mut Vec<Diagnostic>,
) -> Option<RawActuators> {
    let Some(t) = item.as_table() else {
        errs.push(src.error(off, wrong_type("actuators", "a table of tables")));
        return None;
    };
    let mut act = RawActuators::default();
    for (sub, subitem) in t.iter() {
        let soff = key_offset(t, sub);
        if !ACT.contains(&sub) {
            errs.push(
                src.error(
                    soff,
                    Problem::UnknownKey {
                        place: "table",
                        key: format!("actuators.{sub}"),
                    },
                )
                .with_note(format!("expected one of: {}", ACT.join(", "))),
            );
            continue;
        }
        let Some(st) = subitem.as_table() else {
            errs.push(src.error(soff, wrong_type(&format!("actuators.{sub}"), "a table")));
            continue;
        };
        if sub == "limits" {
            act.limits = limit_entries(src, st, errs);
            continue;
        }
        if sub == "rate_limits" {
            act.rate_limits = limit_entries(src, st, errs);
            continue;
        }
        let entries = entries(src, st, errs);
        match sub {
            "states" => act.states = entries,
            "inputs" => act.inputs = entries,
            "definitions" => act.definitions = entries,
            "dynamics" => act.dynamics = entries,
            "drive" => {
                act.drive = entries;
                act.drive_offset = Some(soff);
            }
            "outputs" => act.outputs = Some(entries),
            _ => act.reference = Some(entries),
        }
    }
    Some(act)
}

/// Reads `[scenario]`: its sub-tables of `name = number` and `t_end`; names and values are checked in the model stage.
fn scenario(
    src: &SourceMap,
    item: &Item,
    off: usize,
    errs: &mut Vec<Diagnostic>,
) -> Option<RawScenario> {
    let Some(t) = item.as_table() else {
        errs.push(src.error(off, wrong_type("scenario", "a table")));
        return None;
    };
    let mut sc = RawScenario {
        offset: off,
        ..Default::default()
    };
    for (sub, subitem) in t.iter() {
        let soff = key_offset(t, sub);
        if !SCENARIO.contains(&sub) {
            errs.push(
                src.error(
                    soff,
                    Problem::UnknownKey {
                        place: "entry",
                        key: format!("scenario.{sub}"),
                    },
                )
                .with_note(format!("expected one of: {}", SCENARIO.join(", "))),
            );
            continue;
        }
        if sub == "t_end" {
            let v = subitem.as_value();
            match v.and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64))) {
                Some(x) => sc.t_end = Some((x, v.and_then(|v| v.span()).map_or(soff, |s| s.start))),
                None => {
                    errs.push(src.error(soff, wrong_type("scenario.t_end", "a number of seconds")))
                }
            }
            continue;
        }
        let Some(st) = subitem.as_table() else {
            errs.push(src.error(
                soff,
                wrong_type(&format!("scenario.{sub}"), "a table of name = number"),
            ));
            continue;
        };
        let es = entries(src, st, errs);
        match sub {
            "initial" => sc.initial = es,
            "reference" => sc.reference = es,
            "trim" => sc.trim = es,
            _ => sc.crossover = es,
        }
    }
    Some(sc)
}

/// Reads `name = [min, max]` entries (numbers, integers allowed); a value of another shape is an error at its key.
fn limit_entries(src: &SourceMap, t: &Table, errs: &mut Vec<Diagnostic>) -> Vec<LimitEntry> {
    let mut out = Vec::new();
    for (name, item) in t.iter() {
        let key_offset = key_offset(t, name);
        let value = item.as_value();
        let value_offset = value.and_then(|v| v.span()).map_or(key_offset, |s| s.start);
        let num = |v: &toml_edit::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
        let pair = value.and_then(|v| v.as_array()).and_then(|a| {
            let v: Vec<f64> = a.iter().map_while(num).collect();
            (a.len() == 2 && v.len() == 2).then(|| (v[0], v[1]))
        });
        match pair {
            Some((min, max)) => out.push(LimitEntry {
                name: name.to_string(),
                key_offset,
                value_offset,
                min,
                max,
            }),
            None => errs.push(
                src.error(
                    key_offset,
                    Problem::LimitShape {
                        name: name.to_string(),
                    },
                )
                .with_note("for example `wm1 = [0, 1200]`"),
            ),
        }
    }
    out
}

/// Reads `[uncertainty]` entries (`initial` may be a nested table of state dispersions); a value of another shape is an error at its key.
fn uncertainty(
    src: &SourceMap,
    t: &dyn toml_edit::TableLike,
    initial: bool,
    errs: &mut Vec<Diagnostic>,
    out: &mut Vec<UncertaintyEntry>,
) {
    for (name, item) in t.iter() {
        let key_offset = t.key(name).and_then(|k| k.span()).map_or(0, |s| s.start);
        let dist = item
            .as_table_like()
            .filter(|d| d.contains_key("normal") || d.contains_key("uniform"));
        if !initial && name == "initial" && dist.is_none() {
            if let Some(inner) = item.as_table_like() {
                uncertainty(src, inner, true, errs, out);
                continue;
            }
        }
        let (initial, name) = match name.strip_prefix("initial.") {
            Some(state) if !initial => (true, state),
            _ => (initial, name),
        };
        let shape_error = || {
            src.error(key_offset, Problem::UncertaintyShape { name: name.to_string() })
                .with_note("for example `m = { normal = [1.0, 0.1] }` (factors of the nominal value) or `\"initial.x\" = { uniform = [-0.1, 0.1] }` (absolute); add `known = true` when the controller is given the drawn value")
        };
        let Some(d) = dist else {
            errs.push(shape_error());
            continue;
        };
        let num = |v: &toml_edit::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
        let pair = |key: &str| {
            d.get(key).and_then(|i| i.as_array()).and_then(|a| {
                let v: Vec<f64> = a.iter().map_while(num).collect();
                (a.len() == 2 && v.len() == 2).then(|| (v[0], v[1]))
            })
        };
        let known = d.get("known").map(|k| k.as_bool());
        let unknown_key = d
            .iter()
            .any(|(k, _)| !["normal", "uniform", "known"].contains(&k));
        let both = d.contains_key("normal") && d.contains_key("uniform");
        let ab = if d.contains_key("normal") {
            pair("normal")
        } else {
            pair("uniform")
        };
        match (ab, known) {
            (Some((a, b)), None | Some(Some(_))) if !both && !unknown_key => {
                out.push(UncertaintyEntry {
                    name: name.to_string(),
                    key_offset,
                    initial,
                    normal: d.contains_key("normal"),
                    a,
                    b,
                    known: known.flatten().unwrap_or(false),
                })
            }
            _ => errs.push(shape_error()),
        }
    }
}

fn key_offset(t: &Table, key: &str) -> usize {
    t.key(key).and_then(|k| k.span()).map_or(0, |s| s.start)
}

fn entries(src: &SourceMap, t: &Table, errs: &mut Vec<Diagnostic>) -> Vec<Entry> {
    let mut out = Vec::new();
    for (name, item) in t.iter() {
        let key_offset = key_offset(t, name);
        let (value, value_offset, exact) = match item {
            Item::Value(v) => {
                let span = v.span().unwrap_or(key_offset..key_offset);
                if let Some(s) = v.as_str() {
                    let raw = &src.text[span.clone()];
                    // A basic or literal one-line string: the content starts right after the quote and equals the source bytes.
                    let quoted = raw.len() >= 2
                        && (raw.starts_with('"') || raw.starts_with('\''))
                        && !raw.starts_with("\"\"\"")
                        && !raw.starts_with("'''");
                    let exact = quoted && &raw[1..raw.len() - 1] == s;
                    check_text(src, s, Some(span.clone()), errs);
                    (
                        Value::Str(s.to_string()),
                        span.start + usize::from(quoted),
                        exact,
                    )
                } else if let Some(f) = v.as_float() {
                    (Value::Num(f), span.start, true)
                } else if let Some(i) = v.as_integer() {
                    (Value::Num(i as f64), span.start, true)
                } else {
                    (Value::Other(v.type_name()), span.start, true)
                }
            }
            Item::Table(_) | Item::ArrayOfTables(_) => {
                errs.push(src.error(
                    key_offset,
                    Problem::TableForValue {
                        name: name.to_string(),
                    },
                ));
                continue;
            }
            Item::None => continue,
        };
        out.push(Entry {
            name: name.to_string(),
            key_offset,
            value,
            value_offset,
            exact_offsets: exact,
        });
    }
    out
}

/// Refuses a string with characters that would break or disguise generated code (see [`crate::expr::ident::is_unsafe_char`]);
/// points at the character itself where the string is a one-line literal equal to its source bytes, else at the string.
fn check_text(
    src: &SourceMap,
    s: &str,
    span: Option<std::ops::Range<usize>>,
    errs: &mut Vec<Diagnostic>,
) {
    let Some((i, c)) = crate::expr::ident::first_unsafe_char(s) else {
        return;
    };
    let span = span.unwrap_or(0..0);
    let raw = src.text.get(span.clone()).unwrap_or("");
    let quoted = raw.len() >= 2
        && (raw.starts_with('"') || raw.starts_with('\''))
        && !raw.starts_with("\"\"\"")
        && !raw.starts_with("\'\'\'");
    let at = if quoted && &raw[1..raw.len() - 1] == s {
        span.start + 1 + i
    } else {
        span.start
    };
    errs.push(
        src.error(at, Problem::DisallowedChar { code_point: c as u32 })
            .with_note("control characters (other than tab and newline), bidirectional overrides and invisible marks would reach the generated code's documentation"),
    );
}

/// "`{entry}` must be {expected}".
fn wrong_type(entry: &str, expected: &'static str) -> Problem {
    Problem::WrongType {
        entry: entry.to_string(),
        expected,
    }
}
