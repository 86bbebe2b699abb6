//! Diagnostics: spec errors with a `PATH:LINE:COL` location, collected per file and rendered rustc-style.

use std::fmt;

/// A location in a spec file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Loc {
    /// Path as given to the generator (relative paths stay relative).
    pub path: String,
    pub line: usize,
    pub col: usize,
    /// The text of that line, for the rendered excerpt.
    pub line_text: String,
}

/// One spec error.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnostic {
    pub loc: Loc,
    /// What is wrong; its `Display` is the message.
    pub problem: Problem,
    /// Extra lines (`= note: ...`).
    pub notes: Vec<String>,
    /// Warnings do not fail generation.
    pub warning: bool,
}

/// Why a symbolic stage failed, with the spec offset to point at (the pipeline turns it into a located [`Diagnostic`]).
pub struct Failure {
    pub offset: usize,
    pub problem: Problem,
    pub notes: Vec<String>,
}

/// All diagnostics of one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Errors(pub Vec<Diagnostic>);

impl Errors {
    /// True when some diagnostic is an error (not a warning).
    pub fn has_errors(&self) -> bool {
        self.0.iter().any(|d| !d.warning)
    }
}

impl Diagnostic {
    /// The rendered message (the first line without `error: `).
    pub fn message(&self) -> String {
        self.problem.to_string()
    }

    /// Adds a `= note:` line.
    pub(crate) fn with_note(mut self, note: impl Into<String>) -> Diagnostic {
        self.notes.push(note.into());
        self
    }

    /// Marks the diagnostic as a warning, which does not fail generation.
    pub(crate) fn as_warning(mut self) -> Diagnostic {
        self.warning = true;
        self
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Spec text and paths are the user's: what could move the cursor, end a line or reorder text on a terminal is shown escaped.
        let safe = |s: &str| crate::expr::ident::printable(s, false).replace("\\u{9}", "\t");
        let kind = if self.warning { "warning" } else { "error" };
        writeln!(f, "{kind}: {}", safe(&self.message()))?;
        let l = &self.loc;
        let gutter = " ".repeat(l.line.to_string().len());
        writeln!(f, "{gutter}--> {}:{}:{}", safe(&l.path), l.line, l.col)?;
        writeln!(f, "{gutter} |")?;
        writeln!(f, "{} | {}", l.line, safe(&l.line_text))?;
        writeln!(f, "{gutter} | {}^", " ".repeat(l.col.saturating_sub(1)))?;
        for n in &self.notes {
            writeln!(f, "{gutter} = note: {}", safe(n))?;
        }
        Ok(())
    }
}

impl fmt::Display for Errors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for d in &self.0 {
            writeln!(f, "{d}")?;
        }
        let n = self.0.iter().filter(|d| !d.warning).count();
        if n > 0 {
            writeln!(
                f,
                "error: could not generate laws due to {n} previous error{}",
                if n == 1 { "" } else { "s" }
            )?;
        }
        Ok(())
    }
}

impl std::error::Error for Errors {}

/// What is wrong with a spec (or, for [`Problem::Environment`], around it): one variant per kind of problem, carrying what the message names.
/// `Display` renders the message; [`Problem::code`] is a stable name for tools (`report --json`).
#[derive(Clone, Debug, PartialEq)]
pub enum Problem {
    /// The file stem, which names the generated module, is not a lowercase identifier.
    BadFileStem { stem: String },
    /// A byte that cannot start or continue a UTF-8 character.
    NotUtf8 { byte: u8 },
    /// The TOML parser's message.
    InvalidToml { message: String },
    /// A key the format does not have; `place` is "top-level entry", "table" (under `actuators`) or "entry" (under `scenario`), `key` its dotted path.
    UnknownKey { place: &'static str, key: String },
    /// An entry of the wrong TOML type: "`{entry}` must be {expected}".
    WrongType {
        entry: String,
        expected: &'static str,
    },
    /// A table where a value is expected.
    TableForValue { name: String },
    /// A character that would reach generated documentation unescaped.
    DisallowedChar { code_point: u32 },
    /// A name outside the spec grammar.
    InvalidName { name: String },
    /// A name declared twice (or an output named like a symbol).
    DuplicateName { name: String },
    /// A parameter default that is not a finite f64.
    NonFiniteDefault { param: String, value: f64 },
    /// A parameter given a string instead of a number.
    StringDefault { param: String, text: String },
    /// A state, input or definition declared with something other than its description string.
    NeedsDescription { name: String, found: &'static str },
    /// An expression entry that is not a string.
    NotAnExpression { what: String, name: String },
    /// An expression that does not parse.
    Syntax {
        what: String,
        name: String,
        detail: String,
    },
    /// A function without a known derivative (not in the allowed list, or symbolica could not differentiate it).
    NoDerivative { function: String },
    /// A symbol that is not declared, or not allowed in this kind of entry.
    UnknownSymbol {
        symbol: String,
        what: String,
        name: String,
    },
    /// An expression over the size limits once definitions are substituted.
    TooLarge {
        what: String,
        name: String,
        why: String,
    },
    /// A constant subexpression that does not fold to a finite f64 (or divides by zero, or has a huge exponent).
    BadConstant {
        what: String,
        name: String,
        detail: String,
    },
    /// Two entries for the same name in a per-symbol table.
    DuplicateEntry { what: String, name: String },
    /// An entry for a name that is not in the table's list.
    EntryForUnknownName { what: String, name: String },
    /// A per-symbol entry that is missing: a state without dynamics, an input without a drive map.
    MissingEntry { missing: String, name: String },
    /// A section the spec must have is empty or absent (`[states]`, `[inputs]`, the states of `[actuators]`).
    NothingDeclared { section: &'static str },
    /// Outputs and inputs differ in number.
    NonSquare { outputs: usize, inputs: usize },
    /// More actuator states than inputs and no `[actuators.outputs]`.
    NeedsActuatorOutputs { states: usize, inputs: usize },
    /// Actuator outputs and actuator inputs differ in number.
    NonSquareActuators { outputs: usize, inputs: usize },
    /// Plant outputs and actuator inputs differ in number.
    NonSquareWithActuators { outputs: usize, inputs: usize },
    /// A reference entry for an actuator output that does not exist.
    ReferenceForUnknownOutput { name: String },
    /// An actuator output without a reference entry.
    MissingReference { output: String },
    /// A `[scenario]` entry naming something that is not a plant state or output.
    ScenarioUnknownName { name: String, what: &'static str },
    /// A `[scenario]` value that is not a (positive) finite number.
    ScenarioNotNumber { name: String, positive: bool },
    /// A scenario horizon that is not a positive number of seconds.
    ScenarioBadHorizon { t_end: f64 },
    /// A limit that is not `[min, max]`.
    LimitShape { name: String },
    /// An `[uncertainty]` entry that is not `{ normal = [a, b] }` or `{ uniform = [a, b] }` (with an optional `known = true`).
    UncertaintyShape { name: String },
    /// An `[uncertainty]` entry for a name that is not a parameter (or, after `initial.`, a plant state).
    UncertaintyForUnknown { name: String, what: &'static str },
    /// A dispersion with a non-finite number, a negative standard deviation or lo above hi.
    UncertaintyInvalid { name: String, detail: String },
    /// A `[measurements]` entry that is not `{ expr = "EXPR", sd = SD }`.
    MeasurementShape { name: String },
    /// A measurement whose expression (definitions substituted) depends on an input.
    MeasurementDependsOnInput { name: String, input: String },
    /// A measurement's sd or a process-noise intensity that is not a finite number in range.
    EstimationValue {
        name: String,
        what: &'static str,
        value: f64,
    },
    /// A `[process_noise]` key that is not a plant state.
    ProcessNoiseNotState { name: String },
    /// `[process_noise]` without `[measurements]`, or a `[measurements]` table without entries.
    EstimationIncomplete { detail: String },
    /// A spec with `[lagrangian]` (or `[coordinates]`) that also has `[states]` or `[dynamics]`.
    MechanicsWithDynamics { table: &'static str },
    /// `[coordinates]` or `[forces]` without `[lagrangian]`, or a `[lagrangian]` with neither or both of `kinetic` and `mass_matrix`.
    MechanicsIncomplete { detail: String },
    /// A kinetic energy that is not a quadratic form in the velocities.
    KineticNotQuadratic,
    /// A mass matrix that is not n x n for n coordinates.
    MassMatrixShape { n: usize },
    /// A mass matrix with M[i][j] != M[j][i].
    MassMatrixNotSymmetric { i: usize, j: usize },
    /// A mass matrix or potential that depends on a velocity.
    DependsOnVelocity {
        what: &'static str,
        velocity: String,
    },
    /// A mass matrix that is not positive definite at a probed configuration.
    MassMatrixNotPositive { at: String },
    /// The mass matrix is not finite at any probed configuration (its expressions leave their domain there).
    MassMatrixNotFinite { probes: usize },
    /// Two `[uncertainty]` entries for one name.
    DuplicateUncertainty { name: String },
    /// A limit for a name that is not an actuator input or state.
    LimitForUnknown { name: String },
    /// A limit with a non-finite bound.
    LimitNotFinite { name: String, min: f64, max: f64 },
    /// A limit whose min exceeds its max.
    LimitInverted { name: String, min: f64, max: f64 },
    /// Two limits for the same name.
    DuplicateLimit { name: String },
    /// The dynamics depend on an input other than affinely.
    NotAffine {
        what: String,
        name: String,
        input: String,
    },
    /// No input ever reaches an output.
    NoRelativeDegree { what: String, name: String },
    /// The relative degrees sum to more than the number of states.
    DegreesExceedStates {
        what: String,
        degrees: Vec<usize>,
        total: usize,
        states: usize,
    },
    /// The decoupling matrix has rank below the number of inputs at every probed state; `of` is e.g. "outputs", "actuator outputs".
    SingularEverywhere { of: String },
    /// The model extended as `[extension]` states still has a singular decoupling matrix.
    ExtendedSingularEverywhere,
    /// The dynamic extension needs a name the spec already uses.
    ExtensionNameTaken { base: String, name: String },
    /// An `[extension]` entry for a name that is not a plant input.
    ExtensionUnknownInput { name: String },
    /// An `[extension]` value that is not an integer count of integrators in range.
    ExtensionBadCount { name: String, max: usize },
    /// Dynamic extension asked for (or needed) on a plant with actuators.
    ExtensionWithActuators,
    /// Warning: the stated `[extension]` differs from the automatic one.
    ExtensionDiffers,
    /// Warning: the automatic extension fails and the stated one is used.
    ExtensionAutomaticFails,
    /// Warning: reference(drive(x_a)) differs from the actuator outputs.
    ReferenceNotInverse { worst: f64, name: String },
    /// Warning: the zero dynamics at the reference have an eigenvalue with positive real part.
    NotMinimumPhase { system: String, eigenvalue: f64 },
    /// A derived quantity vanishes at every probe point but does not simplify to zero.
    UndecidableZero { expr: String, points: usize },
    /// The symbolic work (nodes, printed size or expansion terms) exceeds the budget.
    WorkBudget { detail: String },
    /// A derived constant does not fit an f64.
    ConstantOverflow { value: f64 },
    /// symbolica's output could not be read back, or our input could not be read by symbolica.
    Unreadable { detail: String },
    /// A failure the spec did not cause (a panic contained at the symbolica boundary).
    Internal { during: String, detail: String },
    /// Outside the spec: file system, lock, build environment.
    Environment { detail: String },
}

impl Problem {
    /// A stable snake_case name of the kind, for machine-readable output.
    pub fn code(&self) -> &'static str {
        use Problem::*;
        match self {
            BadFileStem { .. } => "bad_file_stem",
            NotUtf8 { .. } => "not_utf8",
            InvalidToml { .. } => "invalid_toml",
            UnknownKey { .. } => "unknown_key",
            WrongType { .. } => "wrong_type",
            TableForValue { .. } => "table_for_value",
            DisallowedChar { .. } => "disallowed_char",
            InvalidName { .. } => "invalid_name",
            DuplicateName { .. } => "duplicate_name",
            NonFiniteDefault { .. } => "non_finite_default",
            StringDefault { .. } => "string_default",
            NeedsDescription { .. } => "needs_description",
            NotAnExpression { .. } => "not_an_expression",
            Syntax { .. } => "syntax",
            NoDerivative { .. } => "no_derivative",
            UnknownSymbol { .. } => "unknown_symbol",
            TooLarge { .. } => "too_large",
            BadConstant { .. } => "bad_constant",
            DuplicateEntry { .. } => "duplicate_entry",
            EntryForUnknownName { .. } => "entry_for_unknown_name",
            MissingEntry { .. } => "missing_entry",
            NothingDeclared { .. } => "nothing_declared",
            NonSquare { .. } => "non_square",
            NeedsActuatorOutputs { .. } => "needs_actuator_outputs",
            NonSquareActuators { .. } => "non_square_actuators",
            NonSquareWithActuators { .. } => "non_square_with_actuators",
            ReferenceForUnknownOutput { .. } => "reference_for_unknown_output",
            MissingReference { .. } => "missing_reference",
            ScenarioUnknownName { .. } => "scenario_unknown_name",
            ScenarioNotNumber { .. } => "scenario_not_number",
            ScenarioBadHorizon { .. } => "scenario_bad_horizon",
            LimitShape { .. } => "limit_shape",
            UncertaintyShape { .. } => "uncertainty_shape",
            UncertaintyForUnknown { .. } => "uncertainty_for_unknown",
            UncertaintyInvalid { .. } => "uncertainty_invalid",
            DuplicateUncertainty { .. } => "duplicate_uncertainty",
            MeasurementShape { .. } => "measurement_shape",
            MeasurementDependsOnInput { .. } => "measurement_depends_on_input",
            EstimationValue { .. } => "estimation_value",
            ProcessNoiseNotState { .. } => "process_noise_not_state",
            EstimationIncomplete { .. } => "estimation_incomplete",
            MechanicsWithDynamics { .. } => "mechanics_with_dynamics",
            MechanicsIncomplete { .. } => "mechanics_incomplete",
            KineticNotQuadratic => "kinetic_not_quadratic",
            MassMatrixShape { .. } => "mass_matrix_shape",
            MassMatrixNotSymmetric { .. } => "mass_matrix_not_symmetric",
            DependsOnVelocity { .. } => "depends_on_velocity",
            MassMatrixNotPositive { .. } => "mass_matrix_not_positive",
            MassMatrixNotFinite { .. } => "mass_matrix_not_finite",
            LimitForUnknown { .. } => "limit_for_unknown",
            LimitNotFinite { .. } => "limit_not_finite",
            LimitInverted { .. } => "limit_inverted",
            DuplicateLimit { .. } => "duplicate_limit",
            NotAffine { .. } => "not_affine",
            NoRelativeDegree { .. } => "no_relative_degree",
            DegreesExceedStates { .. } => "degrees_exceed_states",
            SingularEverywhere { .. } => "singular_everywhere",
            ExtendedSingularEverywhere => "extended_singular_everywhere",
            ExtensionNameTaken { .. } => "extension_name_taken",
            ExtensionUnknownInput { .. } => "extension_unknown_input",
            ExtensionBadCount { .. } => "extension_bad_count",
            ExtensionWithActuators => "extension_with_actuators",
            ExtensionDiffers => "extension_differs",
            ExtensionAutomaticFails => "extension_automatic_fails",
            ReferenceNotInverse { .. } => "reference_not_inverse",
            NotMinimumPhase { .. } => "not_minimum_phase",
            UndecidableZero { .. } => "undecidable_zero",
            WorkBudget { .. } => "work_budget",
            ConstantOverflow { .. } => "constant_overflow",
            Unreadable { .. } => "unreadable",
            Internal { .. } => "internal",
            Environment { .. } => "environment",
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Problem::*;
        match self {
            BadFileStem { stem } => write!(f, "model file name `{stem}` must be a lowercase identifier (letters, digits, `_`): it names the generated module"),
            NotUtf8 { byte } => write!(f, "the spec is not valid UTF-8: byte 0x{byte:02X} cannot start or continue a character"),
            InvalidToml { message } => write!(f, "invalid TOML: {message}"),
            UnknownKey { place, key } => write!(f, "unknown {place} `{key}`"),
            WrongType { entry, expected } => write!(f, "`{entry}` must be {expected}"),
            TableForValue { name } => write!(f, "`{name}` is a table; expected a value"),
            DisallowedChar { code_point } => write!(f, "the character U+{code_point:04X} is not allowed in a spec string"),
            InvalidName { name } => write!(f, "invalid name `{name}`"),
            DuplicateName { name } => write!(f, "duplicate name `{name}`"),
            NonFiniteDefault { param, value } => write!(f, "parameter `{param}` has the non-finite default {value}"),
            StringDefault { param, text } => write!(f, "parameter `{param}` needs a numeric default, found the string \"{text}\""),
            NeedsDescription { name, found } => write!(f, "`{name}` needs a description string, found {found}"),
            NotAnExpression { what, name } => write!(f, "{what} `{name}` must be an expression string"),
            Syntax { what, name, detail } => write!(f, "syntax error in {what} `{name}`: {detail}"),
            NoDerivative { function } => write!(f, "function `{function}` has no known derivative"),
            UnknownSymbol { symbol, what, name } => write!(f, "unknown symbol `{symbol}` in {what} `{name}`"),
            TooLarge { what, name, why } => write!(f, "{what} `{name}` is too large once definitions are substituted: {why}"),
            BadConstant { what, name, detail } => write!(f, "{what} `{name}`: {detail}"),
            DuplicateEntry { what, name } => write!(f, "duplicate {what} for `{name}`"),
            EntryForUnknownName { what, name } => write!(f, "{what} for unknown name `{name}`"),
            MissingEntry { missing, name } => write!(f, "{missing} `{name}`"),
            NothingDeclared { section: "[actuators] states" } => write!(f, "[actuators] declares no states"),
            NothingDeclared { section } => write!(f, "the spec declares no {section}"),
            NonSquare { outputs, inputs } => write!(f, "non-square system: {outputs} output(s) for {inputs} input(s)"),
            NeedsActuatorOutputs { states, inputs } => write!(f, "[actuators.outputs] is needed: {states} actuator states but {inputs} actuator inputs"),
            NonSquareActuators { outputs, inputs } => write!(f, "non-square actuator system: {outputs} actuator output(s) for {inputs} actuator input(s)"),
            NonSquareWithActuators { outputs, inputs } => write!(f, "non-square system with actuators: {outputs} output(s) for {inputs} actuator input(s)"),
            ReferenceForUnknownOutput { name } => write!(f, "reference for unknown actuator output `{name}`"),
            MissingReference { output } => write!(f, "no [actuators.reference] entry for actuator output `{output}`"),
            ScenarioUnknownName { name, what } => write!(f, "scenario: `{name}` is not {} {what}", if what.starts_with('o') { "an" } else { "a" }),
            ScenarioNotNumber { name, positive } => write!(f, "scenario: `{name}` must be a {}finite number", if *positive { "positive " } else { "" }),
            ScenarioBadHorizon { t_end } => write!(f, "scenario: t_end must be a positive number of seconds, not {t_end}"),
            LimitShape { name } => write!(f, "limit `{name}` must be an array [min, max] of two numbers"),
            UncertaintyShape { name } => write!(f, "dispersion `{name}` must be {{ normal = [mean, sd] }} or {{ uniform = [lo, hi] }}"),
            UncertaintyForUnknown { name, what } => write!(f, "dispersion for unknown {what} `{name}`"),
            UncertaintyInvalid { name, detail } => write!(f, "dispersion `{name}`: {detail}"),
            DuplicateUncertainty { name } => write!(f, "duplicate dispersion `{name}`"),
            MeasurementShape { name } => write!(f, "measurement `{name}` must be {{ expr = \"EXPR\", sd = SD }}"),
            MeasurementDependsOnInput { name, input } => write!(f, "measurement `{name}` depends on the input `{input}`; a measurement is a function of states and parameters only"),
            EstimationValue { name, what, value } => write!(f, "`{name}`: {what} {value} {}", if what.starts_with('s') { "must be a finite positive number" } else { "must be a finite number >= 0" }),
            ProcessNoiseNotState { name } => write!(f, "process noise for `{name}`, which is not a plant state"),
            EstimationIncomplete { detail } => write!(f, "incomplete estimation spec: {detail}"),
            MechanicsWithDynamics { table } => write!(f, "a spec with [lagrangian] derives its dynamics: it cannot also have {table}"),
            MechanicsIncomplete { detail } => write!(f, "incomplete mechanics spec: {detail}"),
            KineticNotQuadratic => write!(f, "the kinetic energy is not a quadratic form in the velocities (T = q'^T M(q) q' / 2)"),
            MassMatrixShape { n } => write!(f, "the mass matrix must be {n} x {n}, one row and one column per coordinate"),
            MassMatrixNotSymmetric { i, j } => write!(f, "the mass matrix is not symmetric: mass_matrix[{i}][{j}] differs from mass_matrix[{j}][{i}]"),
            DependsOnVelocity { what, velocity } => write!(f, "the {what} depends on the velocity `{velocity}`; it may depend on coordinates and parameters only"),
            MassMatrixNotPositive { at } => write!(f, "the mass matrix is not positive definite at {at}"),
            MassMatrixNotFinite { probes } => write!(f, "the mass matrix is not finite at any of the {probes} probed configurations"),
            LimitForUnknown { name } => write!(f, "limit for unknown actuator input or state `{name}`"),
            LimitNotFinite { name, min, max } => write!(f, "limit `{name}` must be finite, not [{min}, {max}]"),
            LimitInverted { name, min, max } => write!(f, "limit `{name}` has min {min} above max {max}"),
            DuplicateLimit { name } => write!(f, "duplicate limit `{name}`"),
            NotAffine { what, name, input } => write!(f, "{what} of `{name}` is not affine in input `{input}`"),
            NoRelativeDegree { what, name } => write!(f, "{what} `{name}` has no relative degree"),
            DegreesExceedStates { what, degrees, total, states } => write!(f, "{what}s: relative degrees {degrees:?} sum to {total}, more than the {states} states"),
            SingularEverywhere { of } => write!(f, "decoupling matrix of the {of} is singular for every state"),
            ExtendedSingularEverywhere => write!(f, "decoupling matrix of the system extended as stated in [extension] is singular for every state"),
            ExtensionNameTaken { base, name } => write!(f, "dynamic extension of `{base}` needs the name `{name}`, which the spec already uses"),
            ExtensionUnknownInput { name } => write!(f, "[extension] entry for `{name}`, which is not a plant input"),
            ExtensionBadCount { name, max } => write!(f, "[extension] entry `{name}` must be a number of integrators (an integer from 0 to {max})"),
            ExtensionWithActuators => write!(f, "dynamic extension of a plant with [actuators] is not supported"),
            ExtensionDiffers => write!(f, "the stated [extension] differs from the automatic dynamic extension"),
            ExtensionAutomaticFails => write!(f, "the automatic dynamic extension does not succeed on this plant; the stated [extension] is used"),
            ReferenceNotInverse { worst, name } => write!(f, "reference map is not the inverse of the drive map: worst relative mismatch {worst:.3e} in `{name}`"),
            NotMinimumPhase { system, eigenvalue } => write!(f, "the {system} is not minimum phase: its zero dynamics at the reference have an eigenvalue with real part {eigenvalue:.4}"),
            UndecidableZero { expr, points } => write!(f, "cannot decide whether `{expr}` is identically zero: it vanishes at {points} random points but does not simplify to 0"),
            WorkBudget { detail } => write!(f, "the symbolic derivation of this entry exceeds the work budget: {detail}"),
            ConstantOverflow { value } => write!(f, "a constant of the derivation does not fit an f64 ({value}): the spec's numbers are too large or too small"),
            Unreadable { detail } => f.write_str(detail),
            Internal { during, detail } => write!(f, "internal error while {during}: {detail}"),
            Environment { detail } => f.write_str(detail),
        }
    }
}

/// Maps byte offsets of one file to line and column (1-based, columns in characters).
#[derive(Clone, Debug)]
pub struct SourceMap {
    pub path: String,
    pub text: String,
    line_starts: Vec<usize>,
}

impl SourceMap {
    /// Indexes a file's text.
    pub fn new(path: &str, text: &str) -> SourceMap {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        SourceMap {
            path: path.to_string(),
            text: text.to_string(),
            line_starts,
        }
    }

    /// The location of a byte offset.
    pub fn loc(&self, offset: usize) -> Loc {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&s| s <= offset).max(1);
        let start = self.line_starts[line - 1];
        let end = self
            .line_starts
            .get(line)
            .map_or(self.text.len(), |&e| e.saturating_sub(1));
        let line_text = self.text[start..end.max(start)]
            .trim_end_matches('\r')
            .to_string();
        let col = self.text[start..offset].chars().count() + 1;
        Loc {
            path: self.path.clone(),
            line,
            col,
            line_text,
        }
    }

    /// An error at a byte offset.
    pub fn error(&self, offset: usize, problem: Problem) -> Diagnostic {
        Diagnostic {
            loc: self.loc(offset),
            problem,
            notes: vec![],
            warning: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_map_to_one_based_lines_and_columns() {
        let m = SourceMap::new("a.toml", "ab\ncdé f\n");
        let l = m.loc(7);
        assert_eq!((l.line, l.col, l.line_text.as_str()), (2, 4, "cdé f"));
        assert_eq!(m.loc(0).line, 1);
    }
}
