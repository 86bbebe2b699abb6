//! The model-level steps of `build`, each reading the raw entries of one part of the spec: states, inputs, outputs, actuators, mechanics tables.

use super::*;

/// The model-level steps of [`build`], each reading the raw entries of one part of the spec.
impl Builder<'_> {
    /// The states of a mechanics spec: the coordinates, then one velocity each (named by `[velocities]`, else `<coordinate>_dot`);
    /// also the key offsets of the coordinates.
    pub(super) fn mechanics_states(&mut self, raw: &RawSpec) -> (Vec<SymId>, Vec<usize>) {
        for (off, table) in [
            (raw.states_offset, "[states]"),
            (raw.dynamics_offset, "[dynamics]"),
        ] {
            if let Some(off) = off {
                self.errs.push(
                    self.src
                        .error(off, Problem::MechanicsWithDynamics { table })
                        .with_note("the states of a mechanics spec are its coordinates followed by their velocities"),
                );
            }
        }
        let coords = self.declare_all(&raw.coordinates, Kind::State);
        let offsets: Vec<usize> = raw
            .coordinates
            .iter()
            .filter(|e| coords.iter().any(|&k| self.syms[k].name == e.name))
            .map(|e| e.key_offset)
            .collect();
        for e in &raw.velocities {
            if !coords.iter().any(|&k| self.syms[k].name == e.name) {
                self.errs.push(self.src.error(
                    e.key_offset,
                    Problem::EntryForUnknownName {
                        what: "velocity".to_string(),
                        name: e.name.clone(),
                    },
                ));
            } else if !matches!(e.value, Value::Str(_)) {
                self.errs.push(self.src.error(
                    e.key_offset,
                    Problem::WrongType {
                        entry: e.name.clone(),
                        expected: "a string (the name of the coordinate's rate)",
                    },
                ));
            }
        }
        let mut states = coords.clone();
        for (i, &q) in coords.iter().enumerate() {
            let (qname, qdesc) = (self.syms[q].name.clone(), self.syms[q].desc.clone());
            let given = raw.velocities.iter().find(|e| e.name == qname);
            let name = match given.map(|e| &e.value) {
                Some(Value::Str(s)) => s.clone(),
                _ => format!("{qname}_dot"),
            };
            // "shoulder angle [rad]" -> "rate of shoulder angle [rad/s]"
            let desc = match (qdesc.rfind('['), qdesc.rfind(']')) {
                (Some(a), Some(z)) if a < z => {
                    format!("rate of {} [{}/s]", qdesc[..a].trim_end(), &qdesc[a + 1..z])
                }
                _ if qdesc.is_empty() => format!("rate of {qname}"),
                _ => format!("rate of {qdesc}"),
            };
            let e = Entry {
                name,
                key_offset: given.map_or(offsets[i], |e| e.value_offset),
                value: Value::Str(desc),
                value_offset: given.map_or(offsets[i], |e| e.value_offset),
                exact_offsets: false,
            };
            states.extend(self.declare(&e, Kind::State));
        }
        (states, offsets)
    }

    /// `mass_matrix`: n x n rows of expressions over parameters, states and definitions.
    pub(super) fn mass_matrix_entries(
        &mut self,
        lag: &crate::front::spec::RawLagrangian,
        n: usize,
    ) -> Option<Vec<Vec<Named>>> {
        use Kind::*;
        let energy = [Param, State, Def];
        match &lag.mass_matrix {
            Some((rows, off)) => {
                if rows.len() != n || rows.iter().any(|r| r.len() != n) {
                    self.errs
                        .push(self.src.error(*off, Problem::MassMatrixShape { n }));
                    None
                } else {
                    let parsed: Vec<Vec<Option<Named>>> = rows
                        .iter()
                        .map(|r| {
                            r.iter()
                                .map(|e| self.named(e, &energy, "mass matrix entry"))
                                .collect()
                        })
                        .collect();
                    parsed
                        .into_iter()
                        .map(|r| r.into_iter().collect::<Option<Vec<_>>>())
                        .collect::<Option<Vec<_>>>()
                }
            }
            None => None,
        }
    }

    /// `[lagrangian]` and `[forces]`, parsed: energies over parameters, states and definitions; forces also over inputs.
    pub(super) fn mechanics(
        &mut self,
        raw: &RawSpec,
        states: &[SymId],
        n: usize,
    ) -> Option<Mechanics> {
        use Kind::*;
        let before = self.errs.len();
        let Some(lag) = &raw.lagrangian else {
            let off = raw
                .coordinates
                .first()
                .or(raw.forces.first())
                .map_or(0, |e| e.key_offset);
            self.errs.push(self.src.error(off, Problem::MechanicsIncomplete { detail: "no [lagrangian] table".to_string() }).with_note("give `kinetic = \"...\"` (or `mass_matrix = [[...]]`) and optionally `potential` and `dissipation` under [lagrangian]"));
            return None;
        };
        if states.len() != 2 * n {
            return None;
        }
        let energy = [Param, State, Def];
        let kinetic = lag
            .kinetic
            .as_ref()
            .and_then(|e| self.named(e, &energy, "kinetic energy"));
        let potential = lag
            .potential
            .as_ref()
            .and_then(|e| self.named(e, &energy, "potential energy"));
        let dissipation = lag
            .dissipation
            .as_ref()
            .and_then(|e| self.named(e, &energy, "dissipation function"));
        let mass_matrix = self.mass_matrix_entries(lag, n);
        match (&lag.kinetic, &lag.mass_matrix) {
            (None, None) => self.errs.push(self.src.error(
                lag.offset,
                Problem::MechanicsIncomplete {
                    detail: "[lagrangian] has neither `kinetic` nor `mass_matrix`".to_string(),
                },
            )),
            (Some(_), Some((_, off))) => self.errs.push(self.src.error(
                *off,
                Problem::MechanicsIncomplete {
                    detail:
                        "[lagrangian] has both `kinetic` and `mass_matrix`; give one".to_string(),
                },
            )),
            _ => {}
        }
        let coords = &states[..n];
        let forces = self.forces(raw, coords);
        let implicit = match lag.inverse.as_ref().map(|e| (&e.value, e.key_offset)) {
            None => None,
            Some((Value::Str(s), _)) if s == "auto" => None,
            Some((Value::Str(s), _)) if s == "explicit" => Some(false),
            Some((Value::Str(s), _)) if s == "implicit" => Some(true),
            Some((_, off)) => {
                self.errs.push(self.src.error(
                    off,
                    Problem::WrongType {
                        entry: "inverse".to_string(),
                        expected: "one of \"auto\", \"explicit\", \"implicit\"",
                    },
                ));
                None
            }
        };
        (self.errs.len() == before).then(|| Mechanics {
            implicit,
            coordinates: coords.to_vec(),
            velocities: states[n..].to_vec(),
            kinetic,
            mass_matrix,
            potential,
            dissipation,
            forces,
            offset: lag.offset,
        })
    }

    /// `[forces]`: the generalised force on each coordinate (None where not given), each named once.
    fn forces(&mut self, raw: &RawSpec, coords: &[SymId]) -> Vec<Option<Named>> {
        use Kind::*;
        let n = coords.len();
        let mut forces: Vec<Option<Named>> = vec![None; n];
        for e in &raw.forces {
            match coords.iter().position(|&k| self.syms[k].name == e.name) {
                Some(i) if forces[i].is_none() => {
                    forces[i] = self.named(e, &[Param, State, Input, Def], "force")
                }
                Some(_) => self.errs.push(self.src.error(
                    e.key_offset,
                    Problem::DuplicateEntry {
                        what: "force".to_string(),
                        name: e.name.clone(),
                    },
                )),
                None => self.errs.push(
                    self.src
                        .error(
                            e.key_offset,
                            Problem::EntryForUnknownName {
                                what: "force".to_string(),
                                name: e.name.clone(),
                            },
                        )
                        .with_note(
                            "[forces] names a coordinate: the generalised force acting on it",
                        ),
                ),
            }
        }
        forces
    }

    pub(super) fn declare_all(&mut self, list: &[Entry], kind: Kind) -> Vec<SymId> {
        list.iter().filter_map(|e| self.declare(e, kind)).collect()
    }

    /// `[outputs]`: expressions over parameters, states and definitions, named apart from every symbol.
    pub(super) fn outputs(&mut self, raw: &[Entry]) -> Vec<Named> {
        use Kind::*;
        let mut outputs = Vec::new();
        for e in raw {
            if self.syms.iter().any(|s| s.name == e.name) {
                self.errs.push(
                    self.src
                        .error(e.key_offset, Problem::DuplicateName { name: e.name.clone() })
                        .with_note("output names must differ from parameters, states, inputs and definitions"),
                );
                continue;
            }
            if !self.valid_name(e) {
                continue;
            }
            if let Some(n) = self.named(e, &[Param, State, Def], "output") {
                outputs.push(n);
            }
        }
        outputs
    }

    /// Feedback linearisation needs as many outputs as inputs.
    pub(super) fn check_square(&mut self, outputs: &[Entry], inputs: usize) {
        if outputs.len() != inputs && inputs != 0 {
            let off = outputs.first().map_or(0, |e| e.key_offset);
            self.errs.push(
                self.src
                    .error(
                        off,
                        Problem::NonSquare {
                            outputs: outputs.len(),
                            inputs,
                        },
                    )
                    .with_note("feedback linearisation needs as many outputs as inputs"),
            );
        }
    }

    /// `[actuators]`: definitions, dynamics, drive map, outputs, reference map and limits.
    pub(super) fn actuators(
        &mut self,
        a: &RawActuators,
        raw: &RawSpec,
        inputs: &[SymId],
        act_states: &[SymId],
        act_inputs: &[SymId],
    ) -> Option<Actuators> {
        use Kind::*;
        let aoff = raw.actuators_offset;
        self.definitions(&a.definitions, ActDef, &[Param, ActState, ActInput]);
        if act_states.is_empty() {
            self.errs.push(self.src.error(
                aoff,
                Problem::NothingDeclared {
                    section: "[actuators] states",
                },
            ));
        }
        let dynamics = self.per_symbol(
            &a.dynamics,
            act_states,
            &[Param, ActState, ActInput, ActDef],
            "actuator dynamics",
            "no [actuators.dynamics] entry for actuator state",
            None,
        );
        let drive = self.per_symbol(
            &a.drive,
            inputs,
            &[Param, ActState, ActDef],
            "drive map",
            "no [actuators.drive] entry for plant input",
            a.drive_offset,
        );
        let outputs = self.actuator_outputs(a, aoff, act_states, act_inputs.len())?;
        if outputs.len() != act_inputs.len() {
            self.errs.push(self.src.error(
                aoff,
                Problem::NonSquareActuators {
                    outputs: outputs.len(),
                    inputs: act_inputs.len(),
                },
            ));
        }
        if act_inputs.len() != inputs.len() && !act_inputs.is_empty() {
            self.errs.push(
                self.src
                    .error(aoff, Problem::NonSquareWithActuators { outputs: raw.outputs.len(), inputs: act_inputs.len() })
                    .with_note("classical linearisation of plant plus actuators needs as many actuator inputs as outputs"),
            );
        }
        let reference = a
            .reference
            .as_ref()
            .map(|list| self.reference(list, &outputs, aoff));
        let rate_limits = limits(
            self.src,
            self.errs,
            &a.rate_limits,
            &self.syms,
            act_inputs,
            act_states,
        );
        let limits = limits(
            self.src, self.errs, &a.limits, &self.syms, act_inputs, act_states,
        );
        Some(Actuators {
            dynamics: dynamics?,
            drive: drive?,
            outputs,
            reference,
            offset: aoff,
            limits,
            rate_limits,
        })
    }

    /// `[actuators.outputs]`, or by default the actuator states themselves (one per actuator input).
    pub(super) fn actuator_outputs(
        &mut self,
        a: &RawActuators,
        aoff: usize,
        act_states: &[SymId],
        n_inputs: usize,
    ) -> Option<Vec<Named>> {
        use Kind::*;
        match &a.outputs {
            Some(list) => {
                let mut v = Vec::new();
                for e in list {
                    if self
                        .syms
                        .iter()
                        .any(|s| s.name == e.name && !matches!(s.kind, ActState))
                    {
                        self.errs.push(self.src.error(
                            e.key_offset,
                            Problem::DuplicateName {
                                name: e.name.clone(),
                            },
                        ));
                        continue;
                    }
                    if self.valid_name(e) {
                        v.extend(self.named(e, &[Param, ActState, ActDef], "actuator output"));
                    }
                }
                Some(v)
            }
            None if act_states.len() == n_inputs => Some(
                act_states
                    .iter()
                    .map(|&k| Named {
                        name: self.syms[k].name.clone(),
                        expr: Expr::Sym(k),
                        offset: aoff,
                        line: self.syms[k].line,
                        text: self.syms[k].name.clone(),
                    })
                    .collect(),
            ),
            None => {
                self.errs.push(
                    self.src
                        .error(aoff, Problem::NeedsActuatorOutputs { states: act_states.len(), inputs: n_inputs })
                        .with_note("by default the inner loop tracks the actuator states, which needs one state per actuator input"),
                );
                None
            }
        }
    }

    /// `[actuators.reference]`: one expression in the plant inputs per actuator output.
    pub(super) fn reference(
        &mut self,
        list: &[Entry],
        outputs: &[Named],
        aoff: usize,
    ) -> Vec<Named> {
        use Kind::*;
        let mut refs: Vec<Option<Named>> = vec![None; outputs.len()];
        for e in list {
            match outputs.iter().position(|o| o.name == e.name) {
                Some(i) => refs[i] = self.named(e, &[Param, Input], "reference"),
                None => self.errs.push(
                    self.src
                        .error(
                            e.key_offset,
                            Problem::ReferenceForUnknownOutput {
                                name: e.name.clone(),
                            },
                        )
                        .with_note(format!(
                            "actuator outputs: {}",
                            outputs
                                .iter()
                                .map(|o| o.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        )),
                ),
            }
        }
        for (i, r) in refs.iter().enumerate() {
            if r.is_none() && !list.iter().any(|e| e.name == outputs[i].name) {
                self.errs.push(self.src.error(
                    list.first().map_or(aoff, |e| e.key_offset),
                    Problem::MissingReference {
                        output: outputs[i].name.clone(),
                    },
                ));
            }
        }
        refs.into_iter().flatten().collect()
    }
}
