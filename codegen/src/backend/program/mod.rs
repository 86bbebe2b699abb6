//! Evaluator backend: a spec turned, in-process and without rustc, into feedlin-model's [`Program`] (straight-line code over f64
//! registers, from the same lowered DAGs the Rust and C outputs print) and the [`ModelInfo`] the compiled module would carry, so the
//! runtime can drive a plant loaded at run time exactly as a compiled one.
//!
//! Everything a loaded model describes itself with must be `'static` (the [`feedlin_model::Model`] interface hands out
//! `&'static ModelInfo`), so each load leaks its strings, tables and code once: a few hundred kilobytes for the tri-rotor.

use crate::error::Diagnostic;
use crate::front::model::{Kind, Model};
use crate::lower::frame::{Frames, SystemFrame};
use crate::lower::plan::{Arg, Item, Plan, System};
use crate::lower::{Lowered, LoweredPlan};
use feedlin_model::program::{Body, Factors, Program, Routine, Solved};
use feedlin_model::{
    Dispersion, DispersionOn, Distribution, Estimation, FnInfo, Limit, LimitOn, Measurement,
    ModelInfo, Scenario,
};
mod block;

/// A spec loaded for evaluation.
pub struct Loaded {
    pub info: &'static ModelInfo,
    pub program: Program<'static>,
    /// The spec's `[measurements]` and `[process_noise]`, for models that have them.
    pub estimation: Option<&'static Estimation>,
    /// Non-fatal diagnostics of the generator (what `check` prints as warnings).
    pub warnings: Vec<Diagnostic>,
}

/// The evaluator's output for one spec: its program, its description and its estimator settings.
pub(crate) fn build(
    m: &Model,
    plan: &Plan,
    lowered: &LoweredPlan,
    report: &crate::analysis::report::Report,
    zero_dynamics: &crate::analysis::zero_dynamics::Analysis,
    (shown, hash): (&str, &str),
    warnings: Vec<Diagnostic>,
) -> Result<Loaded, String> {
    let cx = Cx {
        m,
        syms: &lowered.syms,
        xdot_syms: &lowered.xdot_syms,
    };
    let program = cx.program(lowered)?;
    let doc = crate::backend::rust::module_doc(m, &lowered.frames, &zero_dynamics.plant, shown);
    Ok(Loaded {
        info: cx.info(plan, lowered, report, doc, shown, hash),
        program,
        estimation: estimation(m),
        warnings,
    })
}

fn leak<T>(v: Vec<T>) -> &'static [T] {
    Vec::leak(v)
}

fn leak_str(s: impl Into<String>) -> &'static str {
    String::leak(s.into())
}

fn leak_strs<'a>(v: impl Iterator<Item = &'a str>) -> &'static [&'static str] {
    leak(v.map(leak_str).collect())
}

struct Cx<'a> {
    m: &'a Model,
    syms: &'a [crate::front::model::Symbol],
    xdot_syms: &'a [crate::expr::SymId],
}

impl Cx<'_> {
    /// The routines of the table items, in table order.
    fn program(&self, lowered: &LoweredPlan) -> Result<Program<'static>, String> {
        let find = |want: &dyn Fn(&Item) -> bool| -> Option<&Lowered> {
            lowered
                .items
                .iter()
                .find(|(i, _)| want(i))
                .and_then(|(_, l)| l.as_ref())
        };
        let frames = &lowered.frames;
        let lens = |args: &[(Arg, usize)]| leak(args.iter().map(|&(a, n)| (a, n as u32)).collect());
        let (mut routines, mut extra) = (vec![], vec![]);
        for (item, l) in &lowered.items {
            if let (Item::BBeta(s), Some(l)) = (item, l) {
                let block = self.block(&l.dag, &l.roots)?;
                extra.push((
                    leak_str(format!("{}b_beta", s.prefix())),
                    Routine {
                        args: lens(&frames.system(*s).args),
                        len: block.outs.len() as u32,
                        body: Body::Eval(block),
                    },
                ));
            }
            let Some(id) = item.id() else { continue };
            let frame = frames
                .function(id)
                .ok_or_else(|| format!("{}: no frame was planned", id.name()))?;
            let body = match (item, l) {
                (Item::Matrix(_) | Item::Det(_), Some(l)) => {
                    Body::Eval(self.block(&l.dag, &l.roots)?)
                }
                (Item::Law(s) | Item::Alpha(s) | Item::Margin(s), _) => {
                    let s = *s;
                    let sys = frames.system(s);
                    let bb = find(&|i| matches!(i, Item::BBeta(t) if *t == s))
                        .ok_or_else(|| format!("{}: no b_beta was lowered", id.name()))?;
                    let factors = match find(&|i| matches!(i, Item::FactorMargin(t) if *t == s)) {
                        Some(l) => Some(Factors {
                            block: self.block(&l.dag, &l.roots)?,
                            inv_scale: leak(
                                sys.guard_factors.iter().map(|&(_, s)| 1.0 / s).collect(),
                            ),
                        }),
                        None => None,
                    };
                    let solved = match item {
                        Item::Law(_) => Solved::Law,
                        Item::Alpha(_) => Solved::Alpha,
                        _ => Solved::Margin,
                    };
                    Body::Solve {
                        solved,
                        n: sys.outputs as u32,
                        b_beta: self.block(&bb.dag, &bb.roots)?,
                        factors,
                    }
                }
                _ => return Err(format!("{}: nothing was lowered for it", id.name())),
            };
            routines.push(Routine {
                args: lens(&frame.args),
                len: frame.out_len() as u32,
                body,
            });
        }
        Program::new(leak(routines), leak(extra)).map_err(|e| match e {
            feedlin_model::program::Invalid::TooLarge(_) => format!(
                "the evaluator solves laws of at most {} inputs",
                feedlin_model::program::MAX_SOLVE
            ),
            other => format!("internal: the evaluator built an invalid program ({other:?})"),
        })
    }

    /// Where symbol k is read from.
    fn load_of(&self, k: crate::expr::SymId) -> Result<(Arg, usize), String> {
        let pos = |list: &[crate::expr::SymId]| list.iter().position(|&j| j == k);
        let s = &self.syms[k];
        let found = match s.kind {
            Kind::Param => pos(&self.m.params).map(|i| (Arg::P, i)),
            Kind::State => pos(&self.m.states).map(|i| (Arg::X, i)),
            Kind::Input => pos(&self.m.inputs).map(|i| (Arg::U, i)),
            Kind::ActState => pos(&self.m.act_states).map(|i| (Arg::Xa, i)),
            Kind::StateRate => pos(self.xdot_syms).map(|i| (Arg::Xdot, i)),
            _ => None,
        };
        found.ok_or_else(|| {
            format!(
                "internal: symbol `{}` is no argument of a generated function",
                s.name
            )
        })
    }

    /// The function table's entries, in table order.
    fn functions(frames: &Frames) -> Vec<FnInfo> {
        frames
            .table
            .iter()
            .map(|f| FnInfo {
                id: f.id,
                name: f.id.name(),
                doc: leak_str(f.doc.clone()),
                rows: f.rows,
                cols: f.cols,
                args: leak(f.arg_list()),
            })
            .collect()
    }

    /// The model's description, as the compiled module's `INFO` holds it.
    fn info(
        &self,
        plan: &Plan,
        lowered: &LoweredPlan,
        report: &crate::analysis::report::Report,
        doc: String,
        spec_path: &str,
        spec_hash: &str,
    ) -> &'static ModelInfo {
        let m = self.m;
        let names = |list: &[crate::expr::SymId]| leak_strs(list.iter().map(|&k| m.sym_name(k)));
        let descs =
            |list: &[crate::expr::SymId]| leak_strs(list.iter().map(|&k| m.syms[k].desc.as_str()));
        let frames = &lowered.frames;
        let degrees = |s: System| {
            leak(
                frames
                    .get(s)
                    .map(|f| f.relative_degrees.clone())
                    .unwrap_or_default(),
            )
        };
        let zd = |s: System| frames.get(s).map_or(0, |f| f.zero_dynamics_dim);
        let text = |s: System, f: fn(&SystemFrame) -> &String| {
            leak_str(frames.get(s).map(|sf| f(sf).clone()).unwrap_or_default())
        };
        let functions = Self::functions(frames);
        let acts = m.actuators.as_ref();
        let limits = |rates: bool| leak(limits(m, rates));
        let scenario = m.scenario.as_ref().map(|sc| Scenario {
            initial: leak(sc.initial.clone()),
            reference: leak(sc.reference.clone()),
            trim: leak(sc.trim.clone()),
            crossover: leak(sc.crossover.clone()),
            t_end: sc.t_end,
        });
        let uncertainty = dispersions(m);
        let info = ModelInfo {
            name: leak_str(m.name.clone()),
            doc: leak_str(doc),
            spec_path: leak_str(spec_path),
            spec_hash: leak_str(spec_hash),
            state_names: names(&m.states),
            state_descriptions: descs(&m.states),
            input_names: names(&m.inputs),
            input_descriptions: descs(&m.inputs),
            output_names: leak_strs(m.outputs.iter().map(|o| o.name.as_str())),
            actuator_state_names: names(&m.act_states),
            actuator_state_descriptions: descs(&m.act_states),
            actuator_input_names: names(&m.act_inputs),
            actuator_output_names: leak_strs(
                acts.iter()
                    .flat_map(|a| a.outputs.iter().map(|o| o.name.as_str())),
            ),
            param_names: names(&m.params),
            param_defaults: leak(m.params.iter().map(|&k| m.syms[k].default).collect()),
            relative_degrees: degrees(System::Plant),
            full_relative_degrees: degrees(System::Full),
            actuator_relative_degrees: degrees(System::Actuator),
            has_actuators: frames.get(System::Full).is_some(),
            has_c1c2: frames.has_c1c2,
            has_reference: frames.has_reference,
            zero_dynamics_dim: zd(System::Plant),
            full_zero_dynamics_dim: zd(System::Full),
            det_beta_factored: text(System::Plant, |f| &f.det),
            singular_set: text(System::Plant, |f| &f.singular_set),
            full_det_beta_factored: text(System::Full, |f| &f.det),
            full_singular_set: text(System::Full, |f| &f.singular_set),
            undefined_where: text(System::Plant, |f| &f.undefined_where),
            full_undefined_where: text(System::Full, |f| &f.undefined_where),
            report_text: leak_str(report.text()),
            report_json: leak_str(serde_json::to_string_pretty(&report.json()).unwrap_or_default()),
            functions: leak(functions),
            checks: leak(plan.checks.clone()),
            actuator_limits: limits(false),
            actuator_rate_limits: limits(true),
            scenario,
            uncertainty: leak(uncertainty),
        };
        Box::leak(Box::new(info))
    }
}

/// The spec's `[measurements]` and `[process_noise]` as the compiled module's `estimation()` returns them.
fn estimation(m: &Model) -> Option<&'static Estimation> {
    let est = m.estimation.as_ref()?;
    let measurements = est
        .measurements
        .iter()
        .map(|s| Measurement {
            name: leak_str(s.name.clone()),
            expr: leak_str(s.text.clone()),
            sd: s.sd,
        })
        .collect();
    Some(Box::leak(Box::new(Estimation {
        measurements: leak(measurements),
        process_noise: leak(est.process_noise.clone()),
    })))
}

/// The spec's `[uncertainty]` entries as the runtime's dispersions.
fn dispersions(m: &Model) -> Vec<Dispersion> {
    m.uncertainty
        .iter()
        .map(|u| Dispersion {
            on: if u.initial {
                DispersionOn::Initial
            } else {
                DispersionOn::Param
            },
            index: u.index,
            distribution: if u.normal {
                Distribution::Normal { mean: u.a, sd: u.b }
            } else {
                Distribution::Uniform { lo: u.a, hi: u.b }
            },
            known: u.known,
        })
        .collect()
}

/// The actuators' limits on their states or inputs (`rates`: their rate limits), as the runtime's.
fn limits(m: &Model, rates: bool) -> Vec<Limit> {
    m.actuators
        .iter()
        .flat_map(|a| if rates { &a.rate_limits } else { &a.limits })
        .map(|l| Limit {
            on: if l.input {
                LimitOn::Input
            } else {
                LimitOn::State
            },
            index: l.index,
            min: l.min,
            max: l.max,
        })
        .collect()
}
