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
    /// Bounds `min`/`max` (in `unit`); the FMI layer refuses values outside them.
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// Display unit, one of `unit`'s in [`unit_definition`]; `None`: its first.
    pub display_unit: Option<String>,
    /// `ModelStructure/Outputs` dependencies: value references of the inputs
    /// this output depends on directly at a communication point (`Some(vec![])`
    /// = no direct feedthrough, `dependencies=""`); `None` = attribute
    /// omitted (may depend on every input).
    pub depends_on: Option<Vec<usize>>,
    /// `ModelStructure/InitialUnknowns` dependencies: value references of the
    /// knowns in Initialization Mode (inputs, parameters with initial exact
    /// or approx) this initial value depends on; `None` = omitted (all).
    pub initial_depends_on: Option<Vec<usize>>,
}

impl Variable {
    /// With bounds `min..=max` (in the variable's unit).
    pub fn with_range(mut self, min: Option<f64>, max: Option<f64>) -> Self {
        self.min = min;
        self.max = max;
        self
    }

    /// With the display unit `name` (one of the unit's display units).
    pub fn with_display_unit(mut self, name: &str) -> Self {
        self.display_unit = Some(name.to_string());
        self
    }

    /// With the output dependencies: `step` at a communication point,
    /// `initial` in Initialization Mode (value references, see the fields).
    pub fn with_dependencies(mut self, step: Vec<usize>, initial: Vec<usize>) -> Self {
        self.depends_on = Some(step);
        self.initial_depends_on = Some(initial);
        self
    }
}

/// Header attributes of `fmiModelDescription` that are not part of the
/// variable table; `None` = attribute omitted.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Info {
    pub version: Option<String>,
    pub author: Option<String>,
    pub license: Option<String>,
    pub copyright: Option<String>,
    /// `generationDateAndTime` (xs:dateTime). Not part of the GUID
    /// ([`ModelDescription::guid`]), so an FMU rebuilt at another time from
    /// the same inputs keeps its GUID.
    pub generation_date_and_time: Option<String>,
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
    pub info: Info,
}

/// 1/(2 pi): the DisplayUnit factor of Hz for a value in rad/s.
const HZ_PER_RAD_S: f64 = 0.15915494309189535;

/// SI definition of a unit symbol used in the table: exponents (kg, m, s, rad)
/// and its display units (name, factor: display = factor * value). `None`
/// for an unknown symbol.
pub fn unit_definition(symbol: &str) -> Option<UnitDefinition> {
    let u = |kg, m, s, rad, display: &'static [(&'static str, f64)]| {
        Some(UnitDefinition {
            kg,
            m,
            s,
            rad,
            display,
        })
    };
    match symbol {
        "1" => u(0, 0, 0, 0, &[]),
        "s" => u(0, 0, 1, 0, &[]),
        "m" => u(0, 1, 0, 0, &[("mm", 1000.0)]),
        "rad" => u(0, 0, 0, 1, &[("deg", 57.29577951308232)]),
        "rad/s" => u(
            0,
            0,
            -1,
            1,
            &[("deg/s", 57.29577951308232), ("Hz", HZ_PER_RAD_S)],
        ),
        "m/s" => u(0, 1, -1, 0, &[]),
        "N" => u(1, 1, -2, 0, &[]),
        "N.m" => u(1, 2, -2, 0, &[]),
        "N.m/rad" => u(1, 2, -2, -1, &[]),
        "kg" => u(1, 0, 0, 0, &[]),
        "kg.m2" => u(1, 2, 0, 0, &[]),
        "N.m2" => u(1, 3, -2, 0, &[]),
        "kg/m" => u(1, -1, 0, 0, &[]),
        "kg.m" => u(1, 1, 0, 0, &[]),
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
    /// (name, factor); the first is the default display unit.
    pub display: &'static [(&'static str, f64)],
}

#[cfg(test)]
mod tests;
