//! The FMI 2.0 table rules (causality × variability × initial × start) and
//! `validate()`, which checks a [`ModelDescription`] against them.

use crate::{unit_definition, Causality, Initial, Kind, ModelDescription, Variability, Variable};
use std::fmt;

/// Every rule a description breaks, one message per problem, each naming the
/// variable and saying what was expected and what was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DescriptionError {
    pub problems: Vec<String>,
}

impl fmt::Display for DescriptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid model description: {}", self.problems.join("; "))
    }
}

impl std::error::Error for DescriptionError {}

/// The `initial` the standard assumes when the attribute is omitted
/// (FMI 2.0 §2.2.7 table); `None` for inputs (no `initial` allowed).
pub fn default_initial(causality: Causality, variability: Variability) -> Option<Initial> {
    use Causality::*;
    use Variability::*;
    match (causality, variability) {
        (Input, _) => None,
        // not a legal combination (validate() reports it)
        (Output, Fixed | Tunable) => None,
        (_, Constant) => Some(Initial::Exact),
        (Parameter, _) => Some(Initial::Exact),
        (CalculatedParameter, _) => Some(Initial::Calculated),
        (Local, Fixed | Tunable) => Some(Initial::Calculated),
        (Output | Local, Discrete | Continuous) => Some(Initial::Calculated),
    }
}

impl Variable {
    /// The `initial` in effect: the given one or the standard's default.
    pub fn effective_initial(&self) -> Option<Initial> {
        self.initial
            .or_else(|| default_initial(self.causality, self.variability))
    }
}

fn causality_variability_allowed(c: Causality, v: Variability) -> bool {
    use Causality::*;
    use Variability::*;
    match c {
        Parameter | CalculatedParameter => matches!(v, Fixed | Tunable),
        Input => matches!(v, Discrete | Continuous),
        Output => matches!(v, Constant | Discrete | Continuous),
        Local => true,
    }
}

/// Which explicit `initial` values the standard allows for a combination.
fn initial_allowed(c: Causality, v: Variability, i: Initial) -> bool {
    use Causality::*;
    use Initial::*;
    use Variability::*;
    match (c, v) {
        (Input, _) | (Output, Fixed | Tunable) => false,
        (_, Constant) => i == Exact,
        (Parameter, _) => i == Exact,
        (CalculatedParameter, _) | (Local, Fixed | Tunable) => matches!(i, Approx | Calculated),
        (Output | Local, Discrete | Continuous) => true,
    }
}

/// Structured-name syntax (FMI 2.0 §2.2.9, without quoted names and `der()`):
/// `name = B-name [indices] {"." B-name [indices]}`,
/// `B-name = (letter | "_") {letter | digit | "_"}`,
/// `indices = "[" unsigned {"," unsigned} "]"` (no spaces).
pub fn is_structured_name(name: &str) -> bool {
    let b = name.as_bytes();
    let mut i = 0;
    loop {
        // B-name
        match b.get(i) {
            Some(c) if c.is_ascii_alphabetic() || *c == b'_' => i += 1,
            _ => return false,
        }
        while matches!(b.get(i), Some(c) if c.is_ascii_alphanumeric() || *c == b'_') {
            i += 1;
        }
        // optional indices
        if b.get(i) == Some(&b'[') {
            i += 1;
            loop {
                let start = i;
                while matches!(b.get(i), Some(c) if c.is_ascii_digit()) {
                    i += 1;
                }
                if i == start {
                    return false;
                }
                match b.get(i) {
                    Some(b',') => i += 1,
                    Some(b']') => {
                        i += 1;
                        break;
                    }
                    _ => return false,
                }
            }
        }
        match b.get(i) {
            None => return true,
            Some(b'.') => i += 1,
            _ => return false,
        }
    }
}

impl ModelDescription {
    /// Check the table rules of FMI 2.0: unique structured names, allowed
    /// causality/variability/initial combinations, start-value presence and
    /// type, units from the catalogue [`unit_definition`], declared
    /// enumerations, the default experiment and the log categories.
    /// Returns every problem found, not just the first.
    pub fn validate(&self) -> Result<(), DescriptionError> {
        let mut p = Vec::new();
        if self.model_name.trim().is_empty() {
            p.push("modelName: expected a non-empty name but was empty".to_string());
        }
        let mut names: Vec<&str> = self.variables.iter().map(|v| v.name.as_str()).collect();
        names.sort_unstable();
        for w in names.windows(2) {
            if w[0] == w[1] {
                p.push(format!(
                    "variable name `{}`: expected unique but it occurs more than once",
                    w[0]
                ));
            }
        }
        for (vr, v) in self.variables.iter().enumerate() {
            check_variable(self, vr, v, &mut p);
        }
        let mut enum_names: Vec<&str> = self.enumerations.iter().map(|e| e.name.as_str()).collect();
        enum_names.sort_unstable();
        for w in enum_names.windows(2) {
            if w[0] == w[1] {
                p.push(format!(
                    "enumeration `{}`: expected a unique type name but it is declared twice",
                    w[0]
                ));
            }
        }
        for e in &self.enumerations {
            if e.items.is_empty() {
                p.push(format!(
                    "enumeration `{}`: expected at least one item but has none",
                    e.name
                ));
            }
            if self.variables.iter().any(|v| v.name == e.name) {
                p.push(format!(
                    "enumeration `{}`: a type name must differ from every variable name",
                    e.name
                ));
            }
        }
        let mut cats: Vec<&str> = self.log_categories.iter().map(|c| c.0.as_str()).collect();
        cats.sort_unstable();
        for w in cats.windows(2) {
            if w[0] == w[1] {
                p.push(format!(
                    "log category `{}`: expected unique but it occurs twice",
                    w[0]
                ));
            }
        }
        let de = &self.default_experiment;
        if !(de.start_time.is_finite() && de.stop_time.is_finite() && de.start_time < de.stop_time)
        {
            p.push(format!(
                "DefaultExperiment: expected finite startTime < stopTime but was {} .. {}",
                de.start_time, de.stop_time
            ));
        }
        if let Some(h) = de.step_size {
            if !(h.is_finite() && h > 0.0) {
                p.push(format!(
                    "DefaultExperiment: expected stepSize > 0 but was {h}"
                ));
            }
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(DescriptionError { problems: p })
        }
    }
}

fn check_variable(md: &ModelDescription, vr: usize, v: &Variable, p: &mut Vec<String>) {
    let n = &v.name;
    if !is_structured_name(n) {
        p.push(format!(
            "variable {vr} `{n}`: expected a structured name like `a.b[1]` (no spaces, no round brackets)"
        ));
    }
    if !causality_variability_allowed(v.causality, v.variability) {
        p.push(format!(
            "variable `{n}`: causality {:?} does not allow variability {:?}",
            v.causality, v.variability
        ));
    }
    if v.kind != Kind::Real && v.variability == Variability::Continuous {
        p.push(format!(
            "variable `{n}`: a non-Real variable must be discrete, fixed, tunable or constant but was continuous"
        ));
    }
    if let Some(i) = v.initial {
        if !initial_allowed(v.causality, v.variability, i) {
            p.push(format!(
                "variable `{n}`: initial {:?} is not allowed for causality {:?} with variability {:?}",
                i, v.causality, v.variability
            ));
        }
    }
    let needs_start = v.causality == Causality::Input
        || v.variability == Variability::Constant
        || matches!(
            v.effective_initial(),
            Some(Initial::Exact | Initial::Approx)
        );
    let forbids_start = v.effective_initial() == Some(Initial::Calculated);
    match (v.start, needs_start, forbids_start) {
        (None, true, _) => p.push(format!(
            "variable `{n}`: expected a start value (causality {:?}, initial {:?}) but there is none",
            v.causality,
            v.effective_initial()
        )),
        (Some(s), _, true) => p.push(format!(
            "variable `{n}`: expected no start value (initial calculated) but start = {s}"
        )),
        _ => {}
    }
    if let Some(s) = v.start {
        match &v.kind {
            Kind::Real if !s.is_finite() => p.push(format!(
                "variable `{n}`: expected a finite start value but was {s}"
            )),
            Kind::Integer if s.fract() != 0.0 || s < i32::MIN as f64 || s > i32::MAX as f64 => p
                .push(format!(
                    "variable `{n}`: expected an Integer start value but was {s}"
                )),
            Kind::Boolean if s != 0.0 && s != 1.0 => p.push(format!(
                "variable `{n}`: expected a Boolean start (0 or 1) but was {s}"
            )),
            _ => {}
        }
    }
    if let Some(u) = &v.unit {
        if v.kind != Kind::Real {
            p.push(format!(
                "variable `{n}`: only Real variables may have a unit but it has `{u}`"
            ));
        } else if unit_definition(u).is_none() {
            p.push(format!(
                "variable `{n}`: unit `{u}` is not in the unit catalogue"
            ));
        }
    }
    check_range_and_dependencies(md, v, p);
    if let Kind::Enumeration(t) = &v.kind {
        match md.enumerations.iter().find(|e| &e.name == t) {
            None => p.push(format!(
                "variable `{n}`: enumeration type `{t}` is not declared"
            )),
            Some(e) => {
                if let Some(s) = v.start {
                    if s.fract() != 0.0 || s < 1.0 || s > e.items.len() as f64 {
                        p.push(format!(
                            "variable `{n}`: expected an item of `{t}` (1..={}) but start = {s}",
                            e.items.len()
                        ));
                    }
                }
            }
        }
    }
}

/// Whether a value reference is a known of a dependency list.
type Known<'a> = &'a dyn Fn(&usize) -> bool;

/// Bounds (finite, min <= start <= max, Real or Integer), the display unit
/// (one of the unit's) and the ModelStructure dependencies (sorted, unique;
/// Outputs on inputs, InitialUnknowns on inputs and exact/approx parameters).
fn check_range_and_dependencies(md: &ModelDescription, v: &Variable, p: &mut Vec<String>) {
    let n = &v.name;
    if v.min.is_some() || v.max.is_some() {
        if !matches!(v.kind, Kind::Real | Kind::Integer) {
            p.push(format!(
                "variable `{n}`: only Real and Integer variables take min/max here"
            ));
        }
        let (lo, hi) = (v.min.unwrap_or(f64::MIN), v.max.unwrap_or(f64::MAX));
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            p.push(format!(
                "variable `{n}`: expected finite min <= max but was {lo} .. {hi}"
            ));
        } else if let Some(s) = v.start.filter(|s| !(lo..=hi).contains(s)) {
            p.push(format!(
                "variable `{n}`: start = {s} is outside min..max = {lo} .. {hi}"
            ));
        }
    }
    if let Some(d) = &v.display_unit {
        let ok = v
            .unit
            .as_deref()
            .and_then(unit_definition)
            .is_some_and(|u| u.display.iter().any(|x| x.0 == d));
        if !ok {
            p.push(format!(
                "variable `{n}`: display unit `{d}` is not a display unit of its unit {:?}",
                v.unit
            ));
        }
    }
    let known_step = |i: &usize| {
        md.variables
            .get(*i)
            .is_some_and(|k| k.causality == Causality::Input)
    };
    let known_init = |i: &usize| {
        md.variables.get(*i).is_some_and(|k| {
            k.causality == Causality::Input
                || (k.causality != Causality::CalculatedParameter
                    && matches!(
                        k.effective_initial(),
                        Some(Initial::Exact | Initial::Approx)
                    ))
        })
    };
    let lists: [(&Option<Vec<usize>>, &str, Known); 2] = [
        (&v.depends_on, "an input", &known_step),
        (
            &v.initial_depends_on,
            "an input or a parameter with initial exact/approx",
            &known_init,
        ),
    ];
    for (deps, what, known) in lists {
        let Some(d) = deps else { continue };
        if v.causality != Causality::Output {
            p.push(format!(
                "variable `{n}`: only outputs declare dependencies here"
            ));
        }
        if d.windows(2).any(|w| w[0] >= w[1]) {
            p.push(format!(
                "variable `{n}`: dependencies must be sorted and unique but were {d:?}"
            ));
        }
        for i in d.iter().filter(|i| !known(i)) {
            p.push(format!(
                "variable `{n}`: dependency on value reference {i}: expected {what}"
            ));
        }
    }
}
