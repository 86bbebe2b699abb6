//! The symbol table's entries: every name a model's expressions refer to (a [`super::SymId`] indexes the table), with what it stands for.

/// What a named symbol stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Param,
    State,
    Input,
    ActState,
    ActInput,
    Def,
    ActDef,
    /// The time derivative of a plant state along which b' and beta' are taken (not in the spec: see `Model::with_state_rates`).
    StateRate,
    /// An entry of a mechanics model's implicit M(q)^-1 (not in the spec: see [`crate::expr::inverse_mass`]); a function of coordinates and parameters.
    Implicit,
}

impl Kind {
    /// The word for the kind in messages.
    pub(crate) fn noun(self) -> &'static str {
        match self {
            Kind::Param => "parameter",
            Kind::State => "state",
            Kind::Input => "input",
            Kind::ActState => "actuator state",
            Kind::ActInput => "actuator input",
            Kind::Def => "definition",
            Kind::ActDef => "actuator definition",
            Kind::StateRate => "state rate",
            Kind::Implicit => "entry of the inverse mass matrix",
        }
    }
}

/// A named symbol of the spec.
#[derive(Clone, Debug)]
pub struct Symbol {
    pub name: String,
    pub kind: Kind,
    /// Description with unit, as written in the spec (parameters: empty).
    pub desc: String,
    /// Default value (parameters only).
    pub default: f64,
    /// Line in the spec, for `Source:` documentation.
    pub line: usize,
}
