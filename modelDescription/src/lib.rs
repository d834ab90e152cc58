//! The variable table of a flexplant FMU.
//!
//! One [`ModelDescription`] drives three things that must agree: the value
//! references (a variable's value reference is its position in
//! [`ModelDescription::variables`]), the get/set dispatch of the FMI layer, and
//! the `modelDescription.xml` written by [`ModelDescription::to_xml`].

mod rules;
mod xml;

pub use rules::{default_initial, is_structured_name, DescriptionError};
pub use xml::{fnv1a_128, format_guid, MODEL_IDENTIFIER};

/// Who computes a variable (FMI 2.0 `causality`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    Local,
}

/// When a variable may change (FMI 2.0 `variability`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

/// How the start value is meant (FMI 2.0 `initial`); `None` in a
/// [`Variable`] means the attribute is omitted (the standard's default).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Initial {
    Exact,
    Approx,
    Calculated,
}

/// The FMI base type of a variable. All values are held as `f64` by the FMI
/// layer; Integer, Boolean (0/1) and Enumeration values are exact in `f64`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Kind {
    Real,
    Integer,
    Boolean,
    /// An enumeration declared in [`ModelDescription::enumerations`] by this name.
    Enumeration(String),
}

/// One row of the variable table.
#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    /// Structured name, e.g. `u[1]`, `tip.dx`.
    pub name: String,
    pub description: String,
    pub causality: Causality,
    pub variability: Variability,
    pub initial: Option<Initial>,
    pub kind: Kind,
    /// Unit symbol, one of the catalogue in [`unit_definition`] (e.g. `rad`, `m`, `N.m`).
    pub unit: Option<String>,
    /// Start value (required for parameters and inputs, forbidden for calculated).
    pub start: Option<f64>,
}

/// An enumeration type (`TypeDefinitions/SimpleType/Enumeration`); item values are 1, 2, ...
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Enumeration {
    pub name: String,
    /// (item name, description)
    pub items: Vec<(String, String)>,
}

/// `DefaultExperiment` attributes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DefaultExperiment {
    pub start_time: f64,
    pub stop_time: f64,
    pub step_size: Option<f64>,
}

/// Everything that goes into modelDescription.xml.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelDescription {
    pub model_name: String,
    pub description: String,
    /// Value reference of `variables[i]` is `i`.
    pub variables: Vec<Variable>,
    pub enumerations: Vec<Enumeration>,
    /// (name, description) of every log category.
    pub log_categories: Vec<(String, String)>,
    pub default_experiment: DefaultExperiment,
}

/// SI definition of a unit symbol used in the table: exponents (kg, m, s, rad)
/// and an optional display unit (name, factor). `None` for an unknown symbol.
pub fn unit_definition(symbol: &str) -> Option<UnitDefinition> {
    let u = |kg, m, s, rad, display: Option<(&'static str, f64)>| {
        Some(UnitDefinition {
            kg,
            m,
            s,
            rad,
            display,
        })
    };
    match symbol {
        "1" => u(0, 0, 0, 0, None),
        "s" => u(0, 0, 1, 0, None),
        "m" => u(0, 1, 0, 0, Some(("mm", 1000.0))),
        "rad" => u(0, 0, 0, 1, Some(("deg", 57.29577951308232))),
        "rad/s" => u(0, 0, -1, 1, Some(("deg/s", 57.29577951308232))),
        "m/s" => u(0, 1, -1, 0, None),
        "N" => u(1, 1, -2, 0, None),
        "N.m" => u(1, 2, -2, 0, None),
        "kg" => u(1, 0, 0, 0, None),
        "kg.m2" => u(1, 2, 0, 0, None),
        _ => None,
    }
}

/// Exponents of a unit in SI base units, plus an optional display unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitDefinition {
    pub kg: i32,
    pub m: i32,
    pub s: i32,
    pub rad: i32,
    pub display: Option<(&'static str, f64)>,
}

#[cfg(test)]
mod tests;
