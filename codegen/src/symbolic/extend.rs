//! Dynamic extension, between the model and the derivation: when the plant's decoupling matrix is singular at every state, inputs are prolonged by integrators
//! (Descusse and Moog 1985; Isidori, Nonlinear Control Systems, 3rd ed., section 5.4) until beta of the extended system is nonsingular at generic states.
//! The result is an ordinary [`Model`] with states x_e = (x, zeta), so the rest of the pipeline derives and emits it like any other.
//!
//! One step of the algorithm: with beta of generic rank rho < m, take a maximal set of independent rows of beta (lowest relative degree first, then spec order);
//! the other (dependent) rows are combinations of them. Every input entering a dependent row is prolonged by one integrator: it becomes a compensator state,
//! and its derivative becomes the new input. That raises the relative degree of the outputs it reaches and lets the inputs that did not enter those rows
//! (the quadrotor's torques) appear at the higher derivative. When every input enters the dependent rows, a prolongation would only raise every degree by one
//! and leave beta as it is: no extension by integrators helps (the outputs are not independent, or an input transformation would be needed), and the spec is rejected.

use crate::error::{Failure, Problem};
use crate::expr::{Expr, SymId};
use crate::front::model::{Kind, Model, Named, Symbol};
use crate::front::spec::{RawSpec, Value};
use crate::symbolic::cas::Cas;
use crate::symbolic::derive::{self, Affine};
use crate::symbolic::mechanics::Plant;

/// One step of the extension algorithm, for the report.
#[derive(Clone, Debug)]
pub struct Step {
    /// Relative degrees of the outputs in this step's system.
    pub relative_degrees: Vec<usize>,
    /// Generic rank of its beta.
    pub rank: usize,
    /// Outputs whose beta rows were taken as independent, and the others.
    pub independent: Vec<String>,
    pub dependent: Vec<String>,
    /// Inputs (names in this step's system) prolonged by one integrator.
    pub prolonged: Vec<String>,
}

/// Where a plant input comes from in the extended system.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// Component k of the extended state x_e (a compensator state).
    State(usize),
    /// Component j of the new input w.
    Input(usize),
}

/// A dynamic extension x_e = (x, zeta), zeta' = A zeta + B w, u = plant_input(x_e, w).
#[derive(Clone, Debug)]
pub struct Extension {
    /// Plant input names in spec order with their number of integrators.
    pub integrators: Vec<(String, usize)>,
    pub plant_input_descriptions: Vec<String>,
    /// Number of plant states (the first components of x_e).
    pub plant_nx: usize,
    /// Compensator states: index in x_e and name, in x_e order.
    pub compensator: Vec<(usize, String)>,
    /// Names of the new inputs w, in input order.
    pub new_inputs: Vec<String>,
    /// For each plant input, where its value comes from.
    pub plant_input: Vec<Source>,
    /// For each compensator state, what its derivative is.
    pub compensator_rate: Vec<Source>,
    /// The plant's relative degrees and beta's generic rank.
    pub plant_relative_degrees: Vec<usize>,
    pub plant_rank: usize,
    /// Steps of the automatic algorithm (empty when it was not run or not needed).
    pub steps: Vec<Step>,
    /// True when the prolongation was stated in the spec's `[extension]` table.
    pub stated: bool,
}

impl Extension {
    /// A sentence such as "T prolonged by 2 integrators".
    pub fn summary(&self) -> String {
        let parts: Vec<String> = self
            .integrators
            .iter()
            .filter(|(_, k)| *k > 0)
            .map(|(n, k)| {
                format!(
                    "{n} prolonged by {k} integrator{}",
                    if *k == 1 { "" } else { "s" }
                )
            })
            .collect();
        parts.join(", ")
    }
}

/// Generic rank of beta: the largest numeric rank over the probe points, rows equilibrated (scale differences between outputs are not rank loss).
fn rank(values: &[nalgebra::DMatrix<f64>], rows: &[usize]) -> usize {
    values
        .iter()
        .map(|v| {
            let mut m = nalgebra::DMatrix::from_fn(rows.len(), v.ncols(), |i, j| v[(rows[i], j)]);
            for mut row in m.row_iter_mut() {
                let amax = row.amax();
                if amax > 0.0 {
                    row /= amax;
                }
            }
            let s = m.svd(false, false).singular_values;
            let smax = s.max();
            s.iter()
                .filter(|&&x| smax > 0.0 && x > 1e-10 * smax)
                .count()
        })
        .max()
        .unwrap_or(0)
}

/// Name of the l-th derivative of an input: `T_dot`, `T_ddot`, then `T_d3`, `T_d4`...
fn derivative_name(base: &str, l: usize) -> String {
    match l {
        0 => base.to_string(),
        1 => format!("{base}_dot"),
        2 => format!("{base}_ddot"),
        _ => format!("{base}_d{l}"),
    }
}

/// The unit of a description ("thrust [N]") divided by s^l.
fn derivative_desc(desc: &str, base: &str, l: usize) -> String {
    let (text, unit) = match (desc.rfind('['), desc.ends_with(']')) {
        (Some(i), true) => (desc[..i].trim_end(), Some(&desc[i + 1..desc.len() - 1])),
        _ => (desc.trim_end(), None),
    };
    let what = match l {
        0 => format!("{text} (compensator state)"),
        1 => format!("rate of {base} (compensator state)"),
        _ => format!("derivative {l} of {base}"),
    };
    match unit {
        Some(u) if l == 0 => format!("{what} [{u}]"),
        Some(u) if l == 1 => format!("{what} [{u}/s]"),
        Some(u) => format!("{what} [{u}/s^{l}]"),
        None => what,
    }
}

/// Offset of the key of plant input `name` in the spec.
fn input_offset(raw: &RawSpec, name: &str) -> usize {
    raw.inputs
        .iter()
        .find(|e| e.name == name)
        .map_or(0, |e| e.key_offset)
}

/// Prolongs plant input `u` of `m` by `k` integrators in `e`: `u` becomes a state, followed by `{u}_dot`, ... and the new input `{u}_d{k}`; returns the chain from `u` to the new input.
fn prolong(
    e: &mut Model,
    m: &Model,
    raw: &RawSpec,
    u: SymId,
    k: usize,
) -> Result<Vec<SymId>, Failure> {
    let base = m.syms[u].name.clone();
    let desc = m.syms[u].desc.clone();
    let offset = input_offset(raw, &base);
    e.syms[u].kind = Kind::State;
    e.syms[u].desc = derivative_desc(&desc, &base, 0);
    let mut chain = vec![u];
    for l in 1..=k {
        let name = derivative_name(&base, l);
        let taken =
            e.syms.iter().any(|s| s.name == name) || m.outputs.iter().any(|o| o.name == name);
        if taken {
            return Err(Failure {
                offset,
                problem: Problem::ExtensionNameTaken {
                    base: base.clone(),
                    name: name.clone(),
                },
                notes: vec![format!("the compensator states and the new input of a prolonged input `{base}` are named {base}, {base}_dot, {base}_ddot, {base}_d3, ...: rename the other `{name}`")],
            });
        }
        e.syms.push(Symbol {
            name,
            kind: if l == k { Kind::Input } else { Kind::State },
            desc: derivative_desc(&desc, &base, l),
            default: 0.0,
            line: m.syms[u].line,
        });
        chain.push(SymId::new(e.syms.len() - 1));
    }
    // Each link's derivative is the next: u' = u_dot, ..., the last one's is the new input.
    for w in chain.windows(2) {
        e.dynamics.push(Named {
            name: e.syms[w[0]].name.clone(),
            expr: Expr::Sym(w[1]),
            offset,
            line: m.syms[u].line,
            text: e.syms[w[1]].name.clone(),
        });
    }
    Ok(chain)
}

/// The plant prolonged by `counts[j]` integrators on input j, with its extension description (steps left empty).
pub fn build(m: &Model, raw: &RawSpec, counts: &[usize]) -> Result<(Model, Extension), Failure> {
    let mut e = m.clone();
    let mut compensator = vec![];
    let mut chains: Vec<Vec<SymId>> = vec![];
    let mut new_inputs = vec![];
    for (j, &u) in m.inputs.iter().enumerate() {
        let k = counts[j];
        if k == 0 {
            new_inputs.push(u);
            continue;
        }
        let chain = prolong(&mut e, m, raw, u, k)?;
        new_inputs.push(*chain.last().expect("chain has k + 1 >= 2 entries"));
        chains.push(chain);
    }
    let nx = m.states.len();
    for chain in &chains {
        for &s in &chain[..chain.len() - 1] {
            compensator.push((nx + compensator.len(), e.syms[s].name.clone()));
            e.states.push(s);
        }
    }
    e.inputs = new_inputs;
    let pos = |k: SymId| {
        e.states
            .iter()
            .position(|&s| s == k)
            .expect("compensator state is a state")
    };
    let source = |k: SymId| match e.inputs.iter().position(|&w| w == k) {
        Some(j) => Source::Input(j),
        None => Source::State(pos(k)),
    };
    let plant_input = m.inputs.iter().map(|&u| source(u)).collect();
    let compensator_rate = chains
        .iter()
        .flat_map(|c| c[1..].iter().map(|&k| source(k)).collect::<Vec<_>>())
        .collect();
    let ext = Extension {
        integrators: m
            .inputs
            .iter()
            .zip(counts)
            .map(|(&u, &k)| (m.syms[u].name.clone(), k))
            .collect(),
        plant_input_descriptions: m.inputs.iter().map(|&u| m.syms[u].desc.clone()).collect(),
        plant_nx: nx,
        compensator,
        new_inputs: e.inputs.iter().map(|&w| e.syms[w].name.clone()).collect(),
        plant_input,
        compensator_rate,
        plant_relative_degrees: vec![],
        plant_rank: 0,
        steps: vec![],
        stated: false,
    };
    let sep = if e.doc.is_empty() || e.doc.ends_with('.') {
        ""
    } else {
        "."
    };
    e.doc = format!("{}{sep} Dynamically extended: {}.", e.doc, ext.summary())
        .trim_start()
        .to_string();
    Ok((e, ext))
}

/// What the rank analysis of one system found.
struct Analysis {
    r: Vec<usize>,
    rank: usize,
    independent: Vec<usize>,
    dependent: Vec<usize>,
    /// Inputs entering a dependent row.
    entering: Vec<usize>,
}

/// The relative degrees and beta's rank of `m`, a model with the inverse mass matrix (if any) of `plant`; `split` is m's dynamics
/// already split, where the caller has it.
fn analyse(
    cas: &Cas,
    plant: &Plant,
    m: &Model,
    split: Option<&Affine>,
) -> Result<Analysis, Failure> {
    let pm = plant.with_model(m.clone());
    let own;
    let split = match split {
        Some(s) => s,
        None => {
            own = derive::split(cas, &pm)?;
            &own
        }
    };
    let p = derive::probe(cas, &pm, split)?;
    let rows: Vec<usize> = (0..p.r.len()).collect();
    let full = rank(&p.values, &rows);
    let mut order = rows.clone();
    order.sort_by_key(|&i| (p.r[i], i));
    let mut independent: Vec<usize> = vec![];
    for i in order {
        let mut trial = independent.clone();
        trial.push(i);
        if rank(&p.values, &trial) > independent.len() {
            independent = trial;
        }
    }
    independent.sort_unstable();
    let dependent: Vec<usize> = rows
        .iter()
        .copied()
        .filter(|i| !independent.contains(i))
        .collect();
    let entering = (0..m.inputs.len())
        .filter(|&j| dependent.iter().any(|&i| !p.beta[i][j].is_zero_literal()))
        .collect();
    Ok(Analysis {
        r: p.r,
        rank: full,
        independent,
        dependent,
        entering,
    })
}

fn names(m: &Model, list: &[usize], of: impl Fn(&Model, usize) -> String) -> Vec<String> {
    list.iter().map(|&k| of(m, k)).collect()
}

fn quoted(v: &[String]) -> String {
    v.iter()
        .map(|s| format!("`{s}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Runs the automatic algorithm: integrators per plant input and the steps taken, or the located reason no extension helps.
pub fn automatic(
    cas: &Cas,
    plant: &Plant,
    raw: &RawSpec,
) -> Result<(Vec<usize>, Vec<Step>), Failure> {
    let m = &plant.model;
    let mu = m.inputs.len();
    let mut counts = vec![0; mu];
    let mut steps: Vec<Step> = vec![];
    let mut cur = m.clone();
    let out_name = |m: &Model, i: usize| m.outputs[i].name.clone();
    let in_name = |m: &Model, j: usize| m.sym_name(m.inputs[j]).to_string();
    // Each step adds at least one compensator state; the Descusse-Moog algorithm needs at most n steps, so n integrators in all bound it.
    let bound = m.states.len();
    loop {
        let a = analyse(cas, plant, &cur, None)?;
        if a.rank == mu {
            return Ok((counts, steps));
        }
        let dependent = names(&cur, &a.dependent, out_name);
        let independent = names(&cur, &a.independent, out_name);
        let entering = names(&cur, &a.entering, in_name);
        let stuck = a.entering.len() == mu;
        let over = counts.iter().sum::<usize>() + a.entering.len() > bound;
        if stuck || over {
            let offset = m.outputs[a.dependent[0]].offset;
            let mut notes = vec![];
            if steps.is_empty() {
                notes.push(format!("relative degrees {:?}; beta has rank {} < {mu} at every probed state, so u = beta^-1 (v - b) does not exist", a.r, a.rank));
            } else {
                let done: Vec<String> = m
                    .inputs
                    .iter()
                    .zip(&counts)
                    .filter(|(_, k)| **k > 0)
                    .map(|(&u, k)| format!("`{}` by {k}", m.sym_name(u)))
                    .collect();
                notes.push(format!("plant relative degrees {:?}, beta of rank {} < {mu}; dynamic extension prolonged {} (integrators), after which the relative degrees are {:?} and beta still has rank {}", steps[0].relative_degrees, steps[0].rank, done.join(", "), a.r, a.rank));
            }
            notes.push(format!(
                "the beta rows of output(s) {} depend on those of {}, and {}",
                quoted(&dependent),
                quoted(&independent),
                if stuck {
                    format!("every input ({}) enters them: prolonging inputs by integrators only raises every relative degree and leaves the rank as it is, so no dynamic extension makes beta nonsingular", quoted(&entering))
                } else {
                    format!("prolonging {} would exceed the bound of {bound} integrators (the number of plant states)", quoted(&entering))
                }
            ));
            notes.push("such outputs are not independent (the plant is not right-invertible for them), or would need an input transformation before prolonging, which this generator does not search for: choose other outputs".into());
            return Err(Failure {
                offset,
                problem: Problem::SingularEverywhere {
                    of: "outputs".into(),
                },
                notes,
            });
        }
        steps.push(Step {
            relative_degrees: a.r.clone(),
            rank: a.rank,
            independent,
            dependent,
            prolonged: entering,
        });
        for &j in &a.entering {
            counts[j] += 1;
        }
        cur = build(m, raw, &counts)?.0;
    }
}

/// Reads `[extension]`: integrators per plant input (0 where not named).
fn stated(m: &Model, raw: &RawSpec) -> Result<Option<(Vec<usize>, usize)>, Failure> {
    let Some((entries, header)) = &raw.extension else {
        return Ok(None);
    };
    let mut counts = vec![0; m.inputs.len()];
    for e in entries {
        let Some(j) = m.inputs.iter().position(|&u| m.sym_name(u) == e.name) else {
            return Err(Failure {
                offset: e.key_offset,
                problem: Problem::ExtensionUnknownInput {
                    name: e.name.clone(),
                },
                notes: vec![format!(
                    "plant inputs: {}",
                    quoted(
                        &m.inputs
                            .iter()
                            .map(|&u| m.sym_name(u).to_string())
                            .collect::<Vec<_>>()
                    )
                )],
            });
        };
        match e.value {
            Value::Num(v) if v >= 0.0 && v == v.round() && v <= m.states.len() as f64 => {
                counts[j] = v as usize
            }
            _ => {
                return Err(Failure {
                    offset: e.value_offset,
                    problem: Problem::ExtensionBadCount {
                        name: e.name.clone(),
                        max: m.states.len(),
                    },
                    notes: vec![],
                })
            }
        }
    }
    Ok(Some((counts, *header)))
}

/// Applies the dynamic extension the model needs (or states): the model unchanged when its beta is nonsingular somewhere and no `[extension]` is given,
/// else the extended model with its description, plus warnings (a stated extension that differs from the automatic one).
pub fn apply(
    cas: &Cas,
    p: Plant,
    raw: &RawSpec,
    split: &Affine,
) -> Result<(Plant, Option<Extension>, Vec<crate::error::Diagnostic>), Failure> {
    let m = &p.model;
    let stated = stated(m, raw)?;
    let plant = analyse(cas, &p, m, Some(split))?;
    let mu = m.inputs.len();
    if plant.rank == mu && stated.is_none() {
        return Ok((p, None, vec![]));
    }
    if m.actuators.is_some() {
        return Err(Failure {
            offset: raw.actuators_offset,
            problem: Problem::ExtensionWithActuators,
            notes: vec![format!("the plant's beta has rank {} < {mu} at every probed state; remove [actuators] to extend the plant alone", plant.rank)],
        });
    }
    let auto = if plant.rank == mu {
        Some(Ok((vec![0; mu], vec![])))
    } else {
        Some(automatic(cas, &p, raw))
    };
    let mut warnings = vec![];
    let (counts, steps, was_stated) = match (stated, auto) {
        (None, Some(a)) => {
            let (c, s) = a?;
            (c, s, false)
        }
        (Some((c, header)), a) => {
            match &a {
                Some(Ok((ac, _))) if *ac != c => {
                    let mut d = m.src.error(header, Problem::ExtensionDiffers).as_warning();
                    d.notes.push(format!("automatic: {}", describe(m, ac)));
                    warnings.push(d);
                }
                Some(Err(f)) => {
                    let mut d = m
                        .src
                        .error(header, Problem::ExtensionAutomaticFails)
                        .as_warning();
                    d.notes.push(f.notes.last().cloned().unwrap_or_default());
                    warnings.push(d);
                }
                _ => {}
            }
            let steps = a.and_then(|r| r.ok()).map(|(_, s)| s).unwrap_or_default();
            check_stated(cas, &p, raw, &c, header)?;
            (c, steps, true)
        }
        (None, None) => unreachable!("auto is always computed"),
    };
    let (e, mut ext) = build(m, raw, &counts)?;
    ext.plant_relative_degrees = plant.r;
    ext.plant_rank = plant.rank;
    ext.steps = steps;
    ext.stated = was_stated;
    Ok((p.with_model(e), Some(ext), warnings))
}

fn describe(m: &Model, counts: &[usize]) -> String {
    let v: Vec<String> = m
        .inputs
        .iter()
        .zip(counts)
        .filter(|(_, k)| **k > 0)
        .map(|(&u, k)| format!("{} = {k}", m.sym_name(u)))
        .collect();
    if v.is_empty() {
        "no extension".into()
    } else {
        v.join(", ")
    }
}

/// A stated extension must make beta nonsingular at generic states.
fn check_stated(
    cas: &Cas,
    plant: &Plant,
    raw: &RawSpec,
    counts: &[usize],
    header: usize,
) -> Result<(), Failure> {
    let m = &plant.model;
    let (e, _) = build(m, raw, counts)?;
    let a = analyse(cas, plant, &e, None).map_err(|mut f| {
        f.notes.push(format!(
            "while deriving the system extended as stated in [extension] ({})",
            describe(m, counts)
        ));
        f
    })?;
    if a.rank < m.inputs.len() {
        let dep = names(&e, &a.dependent, |m, i| m.outputs[i].name.clone());
        return Err(Failure {
            offset: header,
            problem: Problem::ExtendedSingularEverywhere,
            notes: vec![
                format!(
                    "extension: {}; relative degrees {:?}; beta has rank {} < {}",
                    describe(m, counts),
                    a.r,
                    a.rank,
                    m.inputs.len()
                ),
                format!(
                    "the beta rows of output(s) {} depend on the others; inputs entering them: {}",
                    quoted(&dep),
                    quoted(&names(&e, &a.entering, |m, j| m
                        .sym_name(m.inputs[j])
                        .to_string()))
                ),
            ],
        });
    }
    Ok(())
}
