//! Second pipeline stage: resolves names, parses every expression and substitutes definitions, giving the validated model the derivation works on.

use crate::error::{Diagnostic, Problem, SourceMap};
use crate::expr::ident;
use crate::expr::{self, Expr, Metrics, ParseErrorKind, SymId};
use crate::front::spec::{Entry, RawActuators, RawSpec, Value};

pub use crate::expr::{Kind, Symbol};
mod dispersions;
mod steps;
use dispersions::*;

/// A named expression (output, drive, reference entry) with its source line.
#[derive(Clone, Debug)]
pub struct Named {
    pub name: String,
    pub expr: Expr,
    pub offset: usize,
    pub line: usize,
    /// The expression as written in the spec, for documentation.
    pub text: String,
}

/// The actuator part of a model.
#[derive(Clone, Debug)]
pub struct Actuators {
    /// Time derivative of each actuator state, in [actuators.states] order.
    pub dynamics: Vec<Named>,
    /// Plant input as a function of actuator states, in `[inputs]` order.
    pub drive: Vec<Named>,
    /// What the inner loop tracks, one per actuator input.
    pub outputs: Vec<Named>,
    /// Desired actuator output as a function of plant inputs, in `outputs` order.
    pub reference: Option<Vec<Named>>,
    pub offset: usize,
    /// `[actuators.limits]`, validated, in file order.
    pub limits: Vec<Limit>,
    /// `[actuators.rate_limits]` (rates in units per second), validated like the limits, in file order.
    pub rate_limits: Vec<Limit>,
}

/// A validated actuator limit: min <= max, both finite.
#[derive(Clone, Debug, PartialEq)]
pub struct Limit {
    /// True for an actuator input, false for an actuator state.
    pub input: bool,
    /// Index in [actuators.inputs] or [actuators.states] order.
    pub index: usize,
    pub min: f64,
    pub max: f64,
}

/// A validated model: every expression is in terms of parameters, states and inputs only.
#[derive(Clone, Debug)]
pub struct Model {
    pub name: String,
    pub src: SourceMap,
    pub doc: String,
    pub syms: Vec<Symbol>,
    pub params: Vec<SymId>,
    pub states: Vec<SymId>,
    pub inputs: Vec<SymId>,
    pub act_states: Vec<SymId>,
    pub act_inputs: Vec<SymId>,
    /// Time derivative of each state, in `[states]` order.
    pub dynamics: Vec<Named>,
    pub outputs: Vec<Named>,
    pub actuators: Option<Actuators>,
    /// The spec's `[scenario]`, validated.
    pub scenario: Option<Scenario>,
    /// The spec's `[uncertainty]`, validated, in file order.
    pub uncertainty: Vec<Dispersion>,
    /// A mechanics spec's energies and forces ([`crate::symbolic::mechanics`] turns them into the velocity rows of `dynamics`).
    pub mechanics: Option<Mechanics>,
    /// `[measurements]` and `[process_noise]`, when the spec declares measurements.
    pub estimation: Option<crate::front::measurements::Estimation>,
}

/// The mechanics part of a spec: `[coordinates]`, `[velocities]`, `[lagrangian]`, `[forces]`, validated.
#[derive(Clone, Debug)]
pub struct Mechanics {
    /// The generalised coordinates q (the first plant states) and their rates q' (the next ones), in `[coordinates]` order.
    pub coordinates: Vec<SymId>,
    pub velocities: Vec<SymId>,
    /// T(q, q'), unless the mass matrix is given.
    pub kinetic: Option<Named>,
    /// M(q), rows of entries, unless `kinetic` is given.
    pub mass_matrix: Option<Vec<Vec<Named>>>,
    pub potential: Option<Named>,
    pub dissipation: Option<Named>,
    /// The generalised force on each coordinate (`None`: zero).
    pub forces: Vec<Option<Named>>,
    /// Offset of the `[lagrangian]` header.
    pub offset: usize,
    /// `inverse = "explicit"` (Some(false)), `"implicit"` (Some(true)) or `"auto"`/absent (None: [`crate::symbolic::mechanics`] chooses).
    pub implicit: Option<bool>,
}

/// A validated `[uncertainty]` entry.
#[derive(Clone, Debug, PartialEq)]
pub struct Dispersion {
    /// True: a plant state's initial value (index in `[states]` order, values absolute); false: a parameter (index in `[parameters]` order, values factors of its default).
    pub initial: bool,
    pub index: usize,
    /// True: normal with mean `a` and standard deviation `b`; false: uniform on [a, b].
    pub normal: bool,
    pub a: f64,
    pub b: f64,
    /// The controller is given the drawn value (parameters only).
    pub known: bool,
}

/// A simulation scenario from the spec: values by index (plant states for `initial` and `trim`, outputs for `reference` and `crossover`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scenario {
    pub initial: Vec<(usize, f64)>,
    pub reference: Vec<(usize, f64)>,
    pub trim: Vec<(usize, f64)>,
    pub crossover: Vec<(usize, f64)>,
    pub t_end: Option<f64>,
}

impl Model {
    /// The spec name of symbol k.
    pub fn sym_name(&self, k: SymId) -> &str {
        &self.syms[k].name
    }

    /// The symbol table extended by one [`Kind::StateRate`] symbol `{state}_dot` per plant state, with their ids in `[states]` order.
    pub(crate) fn with_state_rates(&self) -> (Vec<Symbol>, Vec<SymId>) {
        let mut syms = self.syms.clone();
        let mut rates = Vec::with_capacity(self.states.len());
        for &k in &self.states {
            rates.push(SymId::new(syms.len()));
            syms.push(Symbol {
                name: format!("{}_dot", self.sym_name(k)),
                kind: Kind::StateRate,
                desc: String::new(),
                default: 0.0,
                line: 0,
            });
        }
        (syms, rates)
    }

    /// Default values of all symbols (parameters at their defaults, everything else 0).
    pub fn default_values(&self) -> Vec<f64> {
        self.syms.iter().map(|s| s.default).collect()
    }
}

/// Most nodes an expression may have once definitions are substituted.
pub const MAX_NODES: usize = 20_000;
/// Deepest tree an expression may have once definitions are substituted.
pub const MAX_DEPTH: usize = 250;
/// Longest text an expression may give symbolica (tan and tanh are written with their argument twice).
pub const MAX_SYMBOLICA_LEN: usize = 1 << 20;
/// Largest magnitude of a constant exponent of a non-constant base: higher powers make expansion and factoring explode.
pub(crate) const MAX_EXPONENT: f64 = 100.0;

pub(crate) struct Builder<'a> {
    pub(crate) src: &'a SourceMap,
    pub(crate) errs: &'a mut Vec<Diagnostic>,
    pub(crate) syms: Vec<Symbol>,
    /// Expanded value of each definition symbol.
    defs: Vec<Option<Expr>>,
    /// Size measures of each expanded definition.
    metrics: Vec<Option<Metrics>>,
}

impl Builder<'_> {
    fn declare(&mut self, e: &Entry, kind: Kind) -> Option<SymId> {
        if !self.valid_name(e) {
            return None;
        }
        self.declare_valid(e, kind)
    }

    /// Names follow the spec grammar ([`ident::is_name`]), which [`ident::ident`] maps injectively to Rust identifiers.
    fn valid_name(&mut self, e: &Entry) -> bool {
        if !ident::is_name(&e.name) {
            self.errs.push(
                self.src
                    .error(
                        e.key_offset,
                        Problem::InvalidName {
                            name: e.name.clone(),
                        },
                    )
                    .with_note(
                        "names are ASCII letters, digits and `_`, not starting with a digit",
                    ),
            );
            return false;
        }
        true
    }

    fn declare_valid(&mut self, e: &Entry, kind: Kind) -> Option<SymId> {
        if let Some(prev) = self.syms.iter().find(|s| s.name == e.name) {
            let d = self
                .src
                .error(
                    e.key_offset,
                    Problem::DuplicateName {
                        name: e.name.clone(),
                    },
                )
                .with_note(format!(
                    "already declared as a {} on line {}",
                    prev.kind.noun(),
                    prev.line
                ));
            self.errs.push(d);
            return None;
        }
        let (desc, default) = match (&e.value, kind) {
            (Value::Num(v), Kind::Param) if !v.is_finite() => {
                self.errs.push(
                    self.src
                        .error(
                            e.value_offset,
                            Problem::NonFiniteDefault {
                                param: e.name.clone(),
                                value: *v,
                            },
                        )
                        .with_note("parameter defaults must be finite f64 numbers"),
                );
                (String::new(), 0.0)
            }
            (Value::Num(v), Kind::Param) => (String::new(), *v),
            (Value::Str(s), Kind::Param) => {
                self.errs.push(self.src.error(
                    e.value_offset,
                    Problem::StringDefault {
                        param: e.name.clone(),
                        text: s.clone(),
                    },
                ));
                (String::new(), 0.0)
            }
            (Value::Str(s), _) => (s.clone(), 0.0),
            (v, _) => {
                let found = match v {
                    Value::Num(_) => "a number",
                    Value::Other(t) => t,
                    Value::Str(_) => "a string",
                };
                self.errs.push(self.src.error(
                    e.value_offset,
                    Problem::NeedsDescription {
                        name: e.name.clone(),
                        found,
                    },
                ));
                (String::new(), 0.0)
            }
        };
        let line = self.src.loc(e.key_offset).line;
        self.syms.push(Symbol {
            name: e.name.clone(),
            kind,
            desc,
            default,
            line,
        });
        self.defs.push(None);
        self.metrics.push(None);
        Some(SymId::new(self.syms.len() - 1))
    }

    /// Parses an entry's expression allowing symbols of the given kinds; definitions are expanded.
    fn parse(&mut self, e: &Entry, allowed: &[Kind], what: &str) -> Option<Expr> {
        let Value::Str(text) = &e.value else {
            self.errs.push(self.src.error(
                e.value_offset,
                Problem::NotAnExpression {
                    what: what.to_string(),
                    name: e.name.clone(),
                },
            ));
            return None;
        };
        let syms = &self.syms;
        let lookup = |name: &str| {
            syms.iter()
                .position(|s| s.name == name && allowed.contains(&s.kind))
                .map(SymId::new)
        };
        match expr::parse(text, &lookup, false) {
            Ok(x) => self.expand(e, &x, what),
            Err(pe) => {
                let off = if e.exact_offsets {
                    e.value_offset + pe.offset
                } else {
                    e.value_offset
                };
                let d = match pe.kind {
                    ParseErrorKind::Syntax(m) => self.src.error(
                        off,
                        Problem::Syntax {
                            what: what.to_string(),
                            name: e.name.clone(),
                            detail: m,
                        },
                    ),
                    ParseErrorKind::UnknownFunction(f) => self
                        .src
                        .error(off, Problem::NoDerivative { function: f })
                        .with_note(
                            "allowed functions: sin cos tan exp log sqrt atan sinh cosh tanh",
                        ),
                    ParseErrorKind::UnknownSymbol(s) => {
                        let mut d = self.src.error(
                            off,
                            Problem::UnknownSymbol {
                                symbol: s.clone(),
                                what: what.to_string(),
                                name: e.name.clone(),
                            },
                        );
                        if let Some(other) = self.syms.iter().find(|x| x.name == s) {
                            d = d.with_note(format!(
                                "`{s}` is a {} and cannot appear in a {what}",
                                other.kind.noun()
                            ));
                        }
                        d
                    }
                };
                self.errs.push(d);
                None
            }
        }
    }

    /// Substitutes definitions into a parsed expression after checking that the result stays within the size limits,
    /// and checks that every constant in it folds to a finite number, that no constant divisor is zero and that constant exponents stay moderate.
    fn expand(&mut self, e: &Entry, x: &Expr, what: &str) -> Option<Expr> {
        let m = x.metrics(&self.metrics);
        let over = [
            (m.nodes > MAX_NODES, format!("{} nodes (limit {MAX_NODES})", m.nodes)),
            (m.depth > MAX_DEPTH, format!("nesting depth {} (limit {MAX_DEPTH})", m.depth)),
            (m.symbolica_len > MAX_SYMBOLICA_LEN, format!("{} bytes for symbolica (limit {MAX_SYMBOLICA_LEN}; tan and tanh double their argument)", m.symbolica_len)),
        ];
        if let Some((_, why)) = over.iter().find(|(o, _)| *o) {
            self.errs.push(
                self.src
                    .error(
                        e.value_offset,
                        Problem::TooLarge {
                            what: what.to_string(),
                            name: e.name.clone(),
                            why: why.clone(),
                        },
                    )
                    .with_note("split the model or simplify the expression"),
            );
            return None;
        }
        let full = x.substitute(&self.defs);
        if let Err(msg) = self.check_constants(&full) {
            self.errs.push(
                self.src
                    .error(e.value_offset, Problem::BadConstant { what: what.to_string(), name: e.name.clone(), detail: msg })
                    .with_note("constants are folded in exact arithmetic and emitted as f64, so each must be a finite f64"),
            );
            return None;
        }
        Some(full)
    }

    /// Finds the first constant subexpression that is not finite (or a zero divisor, or a huge exponent); returns its value when constant.
    fn check_constants(&self, x: &Expr) -> Result<Option<f64>, String> {
        let show = |e: &Expr| crate::expr::pretty::pretty(e, &self.syms, 60);
        let kids = x
            .children()
            .into_iter()
            .map(|c| self.check_constants(c))
            .collect::<Result<Vec<_>, _>>()?;
        let value = match x {
            Expr::Num(v, _) => Some(*v),
            Expr::Sym(_) => None,
            _ if kids.iter().all(Option::is_some) => Some(x.eval(&[], None)),
            _ => None,
        };
        if let Some(v) = value.filter(|v| !v.is_finite()) {
            return Err(format!(
                "constant `{}` is not a finite number (it folds to {v})",
                show(x)
            ));
        }
        // Symbolica folds the constant terms of a sum and factors of a product together, even beside symbols.
        let folded = match x {
            Expr::Add(_) => Some(kids.iter().flatten().sum::<f64>()),
            Expr::Mul(_) => Some(kids.iter().flatten().product::<f64>()),
            _ => None,
        };
        if let Some(v) = folded.filter(|v| !v.is_finite()) {
            return Err(format!(
                "the constants in `{}` fold to {v}, which is not a finite number",
                show(x)
            ));
        }
        match (x, kids.as_slice()) {
            (Expr::Div(..), [_, Some(d)]) if *d == 0.0 => {
                Err(format!("division by the constant zero in `{}`", show(x)))
            }
            (Expr::Pow(..), [None, Some(p)]) if p.abs() > MAX_EXPONENT => Err(format!(
                "the constant exponent {p} in `{}` exceeds {MAX_EXPONENT} in magnitude",
                show(x)
            )),
            _ => Ok(value),
        }
    }

    pub(crate) fn named(&mut self, e: &Entry, allowed: &[Kind], what: &str) -> Option<Named> {
        let expr = self.parse(e, allowed, what)?;
        let text = match &e.value {
            Value::Str(s) => s.clone(),
            _ => String::new(),
        };
        Some(Named {
            name: e.name.clone(),
            expr,
            offset: e.key_offset,
            line: self.src.loc(e.key_offset).line,
            text,
        })
    }

    fn definitions(&mut self, list: &[Entry], kind: Kind, allowed: &[Kind]) {
        for e in list {
            let mut allowed = allowed.to_vec();
            allowed.push(kind);
            let x = self.parse(e, &allowed, "definition");
            if let Some(k) = self.declare(e, kind) {
                // A definition that failed to parse stands for itself, so later entries still resolve.
                self.metrics[k] = x.as_ref().map(|x| x.metrics(&[]));
                self.defs[k] = x;
            }
        }
    }

    /// One expression per declared symbol of `order`, matched by name; missing and unknown entries are errors.
    fn per_symbol(
        &mut self,
        entries: &[Entry],
        order: &[SymId],
        allowed: &[Kind],
        what: &str,
        missing: &str,
        missing_at: Option<usize>,
    ) -> Option<Vec<Named>> {
        let mut out: Vec<Option<Named>> = vec![None; order.len()];
        let mut ok = true;
        for e in entries {
            match order.iter().position(|&k| self.syms[k].name == e.name) {
                Some(i) if out[i].is_none() => match self.named(e, allowed, what) {
                    Some(n) => out[i] = Some(n),
                    None => ok = false,
                },
                Some(_) => {
                    self.errs.push(self.src.error(
                        e.key_offset,
                        Problem::DuplicateEntry {
                            what: what.to_string(),
                            name: e.name.clone(),
                        },
                    ));
                    ok = false;
                }
                None => {
                    self.errs.push(self.src.error(
                        e.key_offset,
                        Problem::EntryForUnknownName {
                            what: what.to_string(),
                            name: e.name.clone(),
                        },
                    ));
                    ok = false;
                }
            }
        }
        for (i, n) in out.iter().enumerate() {
            if n.is_none() && !entries.iter().any(|e| e.name == self.syms[order[i]].name) {
                let line = self.syms[order[i]].line;
                let name = &self.syms[order[i]].name;
                // Point at the table the entry belongs in when there is one, else at the declaration.
                let d = match missing_at {
                    Some(off) => self
                        .src
                        .error(off, missing_entry(missing, name))
                        .with_note(format!("`{name}` is declared on line {line}")),
                    None => self
                        .src
                        .error(self.src_line_offset(line), missing_entry(missing, name)),
                };
                self.errs.push(d);
                ok = false;
            }
        }
        if ok {
            Some(out.into_iter().flatten().collect())
        } else {
            None
        }
    }

    fn src_line_offset(&self, line: usize) -> usize {
        self.src
            .text
            .split_inclusive('\n')
            .take(line.saturating_sub(1))
            .map(str::len)
            .sum()
    }
}

/// Checks `[scenario]`: state names in `initial` and `trim`, output names in `reference` and `crossover`, finite numbers, positive crossovers and horizon.
fn scenario(
    src: &SourceMap,
    errs: &mut Vec<Diagnostic>,
    raw: &crate::front::spec::RawScenario,
    states: &[&str],
    outputs: &[&str],
) -> Scenario {
    let mut table = |entries: &[Entry],
                     names: &[&str],
                     what: &'static str,
                     positive: bool|
     -> Vec<(usize, f64)> {
        let mut out = vec![];
        for e in entries {
            let Some(i) = names.iter().position(|n| *n == e.name) else {
                errs.push(
                    src.error(
                        e.key_offset,
                        Problem::ScenarioUnknownName {
                            name: e.name.clone(),
                            what,
                        },
                    )
                    .with_note(format!("{what}s: {}", names.join(", "))),
                );
                continue;
            };
            match e.value {
                crate::front::spec::Value::Num(v) if v.is_finite() && (!positive || v > 0.0) => {
                    out.push((i, v))
                }
                _ => errs.push(src.error(
                    e.value_offset,
                    Problem::ScenarioNotNumber {
                        name: e.name.clone(),
                        positive,
                    },
                )),
            }
        }
        out
    };
    let sc = Scenario {
        initial: table(&raw.initial, states, "plant state", false),
        reference: table(&raw.reference, outputs, "output", false),
        trim: table(&raw.trim, states, "plant state", false),
        crossover: table(&raw.crossover, outputs, "output", true),
        t_end: raw.t_end.map(|(t, _)| t),
    };
    if let Some((t, off)) = raw.t_end {
        if !(t.is_finite() && t > 0.0) {
            errs.push(src.error(off, Problem::ScenarioBadHorizon { t_end: t }));
        }
    }
    sc
}

/// Checks `[actuators.limits]` (and `[actuators.rate_limits]`): each name an actuator input or state (once), bounds finite, min <= max.
fn limits(
    src: &SourceMap,
    errs: &mut Vec<Diagnostic>,
    raw: &[crate::front::spec::LimitEntry],
    syms: &[Symbol],
    act_inputs: &[SymId],
    act_states: &[SymId],
) -> Vec<Limit> {
    let mut out: Vec<Limit> = Vec::new();
    for e in raw {
        let find = |list: &[SymId]| list.iter().position(|&k| syms[k].name == e.name);
        let (input, index) = match (find(act_inputs), find(act_states)) {
            (Some(i), _) => (true, i),
            (None, Some(i)) => (false, i),
            (None, None) => {
                let names: Vec<&str> = act_inputs
                    .iter()
                    .chain(act_states)
                    .map(|&k| syms[k].name.as_str())
                    .collect();
                errs.push(
                    src.error(
                        e.key_offset,
                        Problem::LimitForUnknown {
                            name: e.name.clone(),
                        },
                    )
                    .with_note(format!("actuator inputs and states: {}", names.join(", "))),
                );
                continue;
            }
        };
        if !(e.min.is_finite() && e.max.is_finite()) {
            errs.push(src.error(
                e.value_offset,
                Problem::LimitNotFinite {
                    name: e.name.clone(),
                    min: e.min,
                    max: e.max,
                },
            ));
            continue;
        }
        if e.min > e.max {
            errs.push(src.error(
                e.value_offset,
                Problem::LimitInverted {
                    name: e.name.clone(),
                    min: e.min,
                    max: e.max,
                },
            ));
            continue;
        }
        if out.iter().any(|l| l.input == input && l.index == index) {
            errs.push(src.error(
                e.key_offset,
                Problem::DuplicateLimit {
                    name: e.name.clone(),
                },
            ));
            continue;
        }
        out.push(Limit {
            input,
            index,
            min: e.min,
            max: e.max,
        });
    }
    out
}

/// Validates a raw spec; `name` is the model name (the file stem). Every problem is pushed to `errs` (in spec order, as far as one pass allows); `None` when there was one.
pub fn build(
    name: &str,
    src: &SourceMap,
    raw: &RawSpec,
    errs: &mut Vec<Diagnostic>,
) -> Option<Model> {
    use Kind::*;
    let before = errs.len();
    let mut b = Builder {
        src,
        errs,
        syms: vec![],
        defs: vec![],
        metrics: vec![],
    };
    let params = b.declare_all(&raw.parameters, Param);
    let mech = raw.lagrangian.is_some() || !raw.coordinates.is_empty() || !raw.forces.is_empty();
    let (states, coords) = if mech {
        b.mechanics_states(raw)
    } else {
        (b.declare_all(&raw.states, State), vec![])
    };
    let inputs = b.declare_all(&raw.inputs, Input);
    let states_section = if mech { "[coordinates]" } else { "[states]" };
    for (list, section) in [(&states, states_section), (&inputs, "[inputs]")] {
        if list.is_empty() {
            b.errs
                .push(src.error(0, Problem::NothingDeclared { section }));
        }
    }
    let (act_states, act_inputs) = match &raw.actuators {
        Some(a) => (
            b.declare_all(&a.states, ActState),
            b.declare_all(&a.inputs, ActInput),
        ),
        None => (vec![], vec![]),
    };
    b.definitions(&raw.definitions, Def, &[Param, State, Input]);
    let (dynamics, mechanics) = b.dynamics(raw, mech, &states, &coords);
    let outputs = b.outputs(&raw.outputs);
    let estimation = crate::front::measurements::resolve(&mut b, &raw.estimation, &states);
    b.check_square(&raw.outputs, inputs.len());
    let actuators = raw
        .actuators
        .as_ref()
        .and_then(|a| b.actuators(a, raw, &inputs, &act_states, &act_inputs));
    let dynamics = dynamics?;
    if b.errs.len() > before {
        return None;
    }
    let scenario = raw.scenario.as_ref().map(|sc| {
        let st: Vec<&str> = states.iter().map(|&k| b.syms[k].name.as_str()).collect();
        let outs: Vec<&str> = outputs.iter().map(|o| o.name.as_str()).collect();
        scenario(src, b.errs, sc, &st, &outs)
    });
    let uncertainty = dispersions(src, b.errs, &raw.uncertainty, &b.syms, &params, &states);
    if b.errs.len() > before || (raw.actuators.is_some() && actuators.is_none()) {
        return None;
    }
    Some(Model {
        name: name.to_string(),
        src: src.clone(),
        doc: raw.doc.clone().unwrap_or_default(),
        syms: b.syms,
        params,
        states,
        inputs,
        act_states,
        act_inputs,
        dynamics,
        outputs,
        actuators,
        scenario,
        uncertainty,
        mechanics,
        estimation,
    })
}

impl Builder<'_> {
    /// The dynamics rows a spec gives directly, or for a mechanics spec the coordinate rows q' = q_dot (the velocity rows come from the
    /// Euler-Lagrange equations, crate::symbolic::mechanics) with its mechanics tables.
    fn dynamics(
        &mut self,
        raw: &RawSpec,
        mech: bool,
        states: &[SymId],
        coords: &[usize],
    ) -> (Option<Vec<Named>>, Option<Mechanics>) {
        use Kind::*;
        if !mech {
            let d = self.per_symbol(
                &raw.dynamics,
                states,
                &[Param, State, Input, Def],
                "dynamics",
                "no [dynamics] entry for state",
                None,
            );
            return (d, None);
        }
        let m = self.mechanics(raw, states, coords.len());
        let n = if m.is_some() { coords.len() } else { 0 };
        let rows = (0..n)
            .map(|i| Named {
                name: self.syms[states[i]].name.clone(),
                expr: Expr::Sym(states[coords.len() + i]),
                offset: coords[i],
                line: self.src.loc(coords[i]).line,
                text: self.syms[states[coords.len() + i]].name.clone(),
            })
            .collect();
        (m.is_some().then_some(rows), m)
    }
}

fn missing_entry(missing: &str, name: &str) -> Problem {
    Problem::MissingEntry {
        missing: missing.to_string(),
        name: name.to_string(),
    }
}
