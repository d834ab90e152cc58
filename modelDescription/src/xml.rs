//! `modelDescription.xml` (FMI 2.0, co-simulation) written with quick-xml, and
//! the content GUID.

use crate::{
    unit_definition, Causality, DescriptionError, Initial, Kind, ModelDescription, Variability,
};
use quick_xml::events::{BytesDecl, Event};
use quick_xml::Writer;
use std::io;

/// The `modelIdentifier` (and shared-library base name) of every flexplant FMU.
pub const MODEL_IDENTIFIER: &str = "flexplant";

/// The GUID written while hashing (see [`ModelDescription::guid`]).
const GUID_PLACEHOLDER: &str = "{00000000-0000-0000-0000-000000000000}";

/// FNV-1a, 128 bit (offset basis and prime from the FNV reference).
/// Contract: deterministic over the bytes, no other input.
pub fn fnv1a_128(bytes: &[u8]) -> u128 {
    const OFFSET: u128 = 0x6c62272e07bb014262b821756295c58d;
    const PRIME: u128 = 0x0000000001000000000000000000013B;
    bytes
        .iter()
        .fold(OFFSET, |h, &b| (h ^ b as u128).wrapping_mul(PRIME))
}

/// `{8-4-4-4-12}` lowercase hex of a 128-bit value.
pub fn format_guid(h: u128) -> String {
    let x = format!("{h:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &x[0..8],
        &x[8..12],
        &x[12..16],
        &x[16..20],
        &x[20..32]
    )
}

fn causality_str(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Local => "local",
    }
}

fn variability_str(v: Variability) -> &'static str {
    match v {
        Variability::Constant => "constant",
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

fn initial_str(i: Initial) -> &'static str {
    match i {
        Initial::Exact => "exact",
        Initial::Approx => "approx",
        Initial::Calculated => "calculated",
    }
}

/// Value references as the 1-based, space-separated `dependencies` list.
fn indices(vrs: &[usize]) -> String {
    let s: Vec<String> = vrs.iter().map(|i| (i + 1).to_string()).collect();
    s.join(" ")
}

/// A finite f64 as an `xs:double` that parses back to the same value.
fn real_str(x: f64) -> String {
    format!("{x:?}")
}

impl ModelDescription {
    /// The value reference (= position in [`ModelDescription::variables`]) of
    /// the variable called `name`, if there is one.
    pub fn value_reference(&self, name: &str) -> Option<usize> {
        self.variables.iter().position(|v| v.name == name)
    }

    /// The start value of every variable by value reference (0 where a
    /// variable has none): what an importer finds before setting anything.
    pub fn start_values(&self) -> Vec<f64> {
        self.variables
            .iter()
            .map(|v| v.start.unwrap_or(0.0))
            .collect()
    }

    /// Value references (0-based) of the `<InitialUnknowns>`: outputs with
    /// initial approx or calculated and every calculated parameter, sorted.
    pub fn initial_unknowns(&self) -> Vec<usize> {
        self.variables
            .iter()
            .enumerate()
            .filter(|(_, v)| match v.causality {
                Causality::Output => {
                    matches!(
                        v.effective_initial(),
                        Some(Initial::Approx | Initial::Calculated)
                    )
                }
                Causality::CalculatedParameter => true,
                _ => false,
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// The units used by the table, sorted and without duplicates.
    pub fn units_used(&self) -> Vec<&str> {
        let mut u: Vec<&str> = self
            .variables
            .iter()
            .filter_map(|v| v.unit.as_deref())
            .collect();
        u.sort_unstable();
        u.dedup();
        u
    }

    /// Write modelDescription.xml with `guid`, after [`ModelDescription::validate`].
    ///
    /// Element order follows the FMI 2.0 schema (CoSimulation, UnitDefinitions,
    /// TypeDefinitions, LogCategories, DefaultExperiment, ModelVariables,
    /// ModelStructure); empty lists are omitted. Outputs carry
    /// `dependencies` from [`crate::Variable::depends_on`] and InitialUnknowns
    /// from [`crate::Variable::initial_depends_on`] (1-based indices; the
    /// attribute is omitted for `None` = may depend on every known).
    pub fn to_xml(&self, guid: &str) -> Result<String, DescriptionError> {
        self.validate()?;
        self.write_xml(guid).map_err(|e| DescriptionError {
            problems: vec![format!("writing XML failed: {e}")],
        })
    }

    /// The GUID of this description: FNV-1a-128 of the XML written with a
    /// placeholder GUID, as `{8-4-4-4-12}`. Any change of content changes it.
    /// (= [`ModelDescription::guid_with_resources`] of no resources.)
    pub fn guid(&self) -> Result<String, DescriptionError> {
        self.guid_with_resources(&[])
    }

    /// The GUID of this description and the resources it was built from:
    /// FNV-1a-128 of the XML written with a placeholder GUID followed by
    /// `resources` (a fingerprint of the files the plant reads), as
    /// `{8-4-4-4-12}`. A change of either changes it; `generationDateAndTime`
    /// is left out (a rebuild from the same inputs at another time keeps it).
    pub fn guid_with_resources(&self, resources: &[u8]) -> Result<String, DescriptionError> {
        let mut bytes = self.to_xml_for_hash()?.into_bytes();
        bytes.extend_from_slice(resources);
        Ok(format_guid(fnv1a_128(&bytes)))
    }

    /// The XML the GUID hashes: placeholder GUID, no generationDateAndTime.
    fn to_xml_for_hash(&self) -> Result<String, DescriptionError> {
        if self.info.generation_date_and_time.is_none() {
            return self.to_xml(GUID_PLACEHOLDER);
        }
        let mut md = self.clone();
        md.info.generation_date_and_time = None;
        md.to_xml(GUID_PLACEHOLDER)
    }

    /// The XML with its own content GUID: `(guid, xml)`.
    pub fn to_xml_with_guid(&self) -> Result<(String, String), DescriptionError> {
        self.to_xml_with_resources(&[])
    }

    /// The XML with the GUID of [`ModelDescription::guid_with_resources`]:
    /// `(guid, xml)`.
    pub fn to_xml_with_resources(
        &self,
        resources: &[u8],
    ) -> Result<(String, String), DescriptionError> {
        let guid = self.guid_with_resources(resources)?;
        let xml = self.to_xml(&guid)?;
        Ok((guid, xml))
    }

    fn write_xml(&self, guid: &str) -> io::Result<String> {
        let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
        w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
        let mut root = w
            .create_element("fmiModelDescription")
            .with_attribute(("fmiVersion", "2.0"))
            .with_attribute(("modelName", self.model_name.as_str()))
            .with_attribute(("guid", guid))
            .with_attribute(("description", self.description.as_str()));
        let i = &self.info;
        for (k, v) in [
            ("author", &i.author),
            ("version", &i.version),
            ("copyright", &i.copyright),
            ("license", &i.license),
        ] {
            if let Some(v) = v {
                root = root.with_attribute((k, v.as_str()));
            }
        }
        root = root.with_attribute(("generationTool", "flexplant"));
        if let Some(d) = &i.generation_date_and_time {
            root = root.with_attribute(("generationDateAndTime", d.as_str()));
        }
        root.with_attribute(("variableNamingConvention", "structured"))
            .with_attribute(("numberOfEventIndicators", "0"))
            .write_inner_content(|w| self.write_body(w))?;
        let mut s = String::from_utf8(w.into_inner()).map_err(io::Error::other)?;
        s.push('\n');
        Ok(s)
    }

    fn write_body(&self, w: &mut Writer<Vec<u8>>) -> io::Result<()> {
        w.create_element("CoSimulation")
            .with_attribute(("modelIdentifier", MODEL_IDENTIFIER))
            .with_attribute(("canHandleVariableCommunicationStepSize", "true"))
            .with_attribute(("canGetAndSetFMUstate", "true"))
            .with_attribute(("canSerializeFMUstate", "true"))
            .with_attribute(("canNotUseMemoryManagementFunctions", "true"))
            .with_attribute(("canBeInstantiatedOnlyOncePerProcess", "false"))
            .write_empty()?;
        let units = self.units_used();
        if !units.is_empty() {
            w.create_element("UnitDefinitions")
                .write_inner_content(|w| {
                    for u in &units {
                        // validate() guarantees the unit is in the catalogue
                        let d = unit_definition(u)
                            .ok_or_else(|| io::Error::other(format!("unit {u}")))?;
                        w.create_element("Unit")
                            .with_attribute(("name", *u))
                            .write_inner_content(|w| {
                                let mut base = w.create_element("BaseUnit");
                                for (k, e) in [("kg", d.kg), ("m", d.m), ("s", d.s), ("rad", d.rad)]
                                {
                                    if e != 0 {
                                        base = base.with_attribute((k, e.to_string().as_str()));
                                    }
                                }
                                base.write_empty()?;
                                for &(name, factor) in d.display {
                                    w.create_element("DisplayUnit")
                                        .with_attribute(("name", name))
                                        .with_attribute(("factor", real_str(factor).as_str()))
                                        .write_empty()?;
                                }
                                Ok(())
                            })?;
                    }
                    Ok(())
                })?;
        }
        if !self.enumerations.is_empty() {
            w.create_element("TypeDefinitions")
                .write_inner_content(|w| {
                    for e in &self.enumerations {
                        w.create_element("SimpleType")
                            .with_attribute(("name", e.name.as_str()))
                            .write_inner_content(|w| {
                                w.create_element("Enumeration").write_inner_content(|w| {
                                    for (k, (name, desc)) in e.items.iter().enumerate() {
                                        w.create_element("Item")
                                            .with_attribute(("name", name.as_str()))
                                            .with_attribute(("value", (k + 1).to_string().as_str()))
                                            .with_attribute(("description", desc.as_str()))
                                            .write_empty()?;
                                    }
                                    Ok(())
                                })?;
                                Ok(())
                            })?;
                    }
                    Ok(())
                })?;
        }
        if !self.log_categories.is_empty() {
            w.create_element("LogCategories").write_inner_content(|w| {
                for (name, desc) in &self.log_categories {
                    w.create_element("Category")
                        .with_attribute(("name", name.as_str()))
                        .with_attribute(("description", desc.as_str()))
                        .write_empty()?;
                }
                Ok(())
            })?;
        }
        let de = &self.default_experiment;
        let mut e = w
            .create_element("DefaultExperiment")
            .with_attribute(("startTime", real_str(de.start_time).as_str()))
            .with_attribute(("stopTime", real_str(de.stop_time).as_str()));
        if let Some(h) = de.step_size {
            e = e.with_attribute(("stepSize", real_str(h).as_str()));
        }
        e.write_empty()?;
        w.create_element("ModelVariables")
            .write_inner_content(|w| {
                for (vr, v) in self.variables.iter().enumerate() {
                    let mut sv = w
                        .create_element("ScalarVariable")
                        .with_attribute(("name", v.name.as_str()))
                        .with_attribute(("valueReference", vr.to_string().as_str()))
                        .with_attribute(("description", v.description.as_str()))
                        .with_attribute(("causality", causality_str(v.causality)))
                        .with_attribute(("variability", variability_str(v.variability)));
                    if let Some(i) = v.initial {
                        sv = sv.with_attribute(("initial", initial_str(i)));
                    }
                    sv.write_inner_content(|w| {
                        let (tag, declared) = match &v.kind {
                            Kind::Real => ("Real", None),
                            Kind::Integer => ("Integer", None),
                            Kind::Boolean => ("Boolean", None),
                            Kind::Enumeration(t) => ("Enumeration", Some(t.as_str())),
                        };
                        let mut t = w.create_element(tag);
                        if let Some(d) = declared {
                            t = t.with_attribute(("declaredType", d));
                        }
                        if let Some(u) = &v.unit {
                            t = t.with_attribute(("unit", u.as_str()));
                            let first = unit_definition(u).and_then(|d| d.display.first());
                            if let Some(dn) = v.display_unit.as_deref().or(first.map(|d| d.0)) {
                                t = t.with_attribute(("displayUnit", dn));
                            }
                        }
                        let bound = |x: f64| match &v.kind {
                            Kind::Real => real_str(x),
                            _ => (x as i64).to_string(),
                        };
                        for (k, b) in [("min", v.min), ("max", v.max)] {
                            if let Some(b) = b {
                                t = t.with_attribute((k, bound(b).as_str()));
                            }
                        }
                        if let Some(s) = v.start {
                            let text = match &v.kind {
                                Kind::Real => real_str(s),
                                Kind::Boolean => (s != 0.0).to_string(),
                                _ => (s as i64).to_string(),
                            };
                            t = t.with_attribute(("start", text.as_str()));
                        }
                        t.write_empty()?;
                        Ok(())
                    })?;
                }
                Ok(())
            })?;
        let outputs: Vec<usize> = (0..self.variables.len())
            .filter(|&i| self.variables[i].causality == Causality::Output)
            .collect();
        let initial = self.initial_unknowns();
        w.create_element("ModelStructure")
            .write_inner_content(|w| {
                for (tag, list, step) in [
                    ("Outputs", &outputs, true),
                    ("InitialUnknowns", &initial, false),
                ] {
                    if list.is_empty() {
                        continue;
                    }
                    w.create_element(tag).write_inner_content(|w| {
                        for &i in list.iter() {
                            let v = &self.variables[i];
                            let deps = if step {
                                &v.depends_on
                            } else {
                                &v.initial_depends_on
                            };
                            let mut u = w
                                .create_element("Unknown")
                                .with_attribute(("index", (i + 1).to_string().as_str()));
                            let text;
                            if let Some(d) = deps {
                                text = indices(d);
                                u = u.with_attribute(("dependencies", text.as_str()));
                            }
                            u.write_empty()?;
                        }
                        Ok(())
                    })?;
                }
                Ok(())
            })?;
        Ok(())
    }
}
