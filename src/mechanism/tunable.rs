//! Tunable physics: the scene's `[fmu] parameters` as FMU parameters.
//!
//! ```toml
//! [fmu]
//! parameters = [
//!     "masses.tip.m",                                   # the [[masses]] entry at node `tip`: m [kg]
//!     "links.*.EI",                                     # EI [N m²] of every [[links]] entry
//!     { name = "links.*.damping", min = 0.0, max = 1e-3 },  # with an explicit range
//! ]
//! ```
//!
//! A name is `TABLE.ENTRY.KEY`: TABLE is `masses` (ENTRY = the entry's
//! `node`), `links` or `beams` (ENTRY = its `name`); `*` as ENTRY expands to
//! one parameter per entry of the table, named after it. KEY is a number of
//! that entry: masses `m` [kg] and (planar) `J` [kg m²]; links and beams `EA`
//! [N], `EI` (planar), `GJ`, `EIy`, `EIz` (spatial) [N m²], `rhoA` [kg/m],
//! `rhoI` (planar), `rhoJ`, `rhoIy`, `rhoIz` (spatial) [kg m], `damping` [s].
//!
//! Each becomes an FMU parameter of that name (causality parameter,
//! variability fixed, initial exact) with the unit of its key, the scene's
//! value as start (0 for an optional key the entry leaves out) and the range
//! [min, max]: by default [0, [`MAX_MAGNITUDE`]] (the scene's own bound;
//! `EA`, `EI`, `GJ`, `EIy`, `EIz` must moreover be > 0, as in the scene),
//! or the entry's `min`/`max` (within that range). The model is rebuilt
//! from the scene with the values ([`Physics::rebuilt_scene`]): the scene's
//! TOML with each named number replaced, read again by
//! [`crate::engine::scene::load`], so a rebuilt model is the model of the
//! edited scene file, bit for bit.

use serde::Deserialize;

use crate::engine::scene::MAX_MAGNITUDE;
use crate::scene::{Scene, SceneError};

/// One tunable physical parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicsParameter {
    /// FMI name, `TABLE.ENTRY.KEY` with the entry's name (no `*`).
    pub name: String,
    /// `masses`, `links` or `beams`.
    pub table: &'static str,
    /// Position of the entry in its array of tables.
    pub entry: usize,
    /// The number's key in the entry (`m`, `EI`, ...).
    pub key: &'static str,
    /// FMI unit symbol.
    pub unit: &'static str,
    /// The scene's value (the FMU's start value).
    pub start: f64,
    /// Declared range [unit].
    pub min: f64,
    pub max: f64,
    /// Strictly positive (a stiffness: the scene refuses 0).
    pub positive: bool,
    /// What it is, for the variable description and documentation.
    pub what: String,
}

/// The tunable parameters of a scene, in `[fmu] parameters` order (a `*`
/// expanded in file order of its table).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Physics {
    pub params: Vec<PhysicsParameter>,
}

#[derive(Deserialize)]
struct File {
    #[serde(default)]
    fmu: Option<FmuTable>,
}

#[derive(Deserialize)]
struct FmuTable {
    #[serde(default)]
    parameters: Option<Vec<Entry>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Entry {
    Name(String),
    Ranged {
        name: String,
        min: Option<f64>,
        max: Option<f64>,
    },
}

/// (key, unit, positive, meaning, planar, spatial) of every tunable number.
const MASS_KEYS: &[(&str, &str, bool, &str, bool, bool)] = &[
    ("m", "kg", false, "point mass", true, true),
    ("J", "kg.m2", false, "rotary inertia", true, false),
];
const BEAM_KEYS: &[(&str, &str, bool, &str, bool, bool)] = &[
    ("EA", "N", true, "axial stiffness", true, true),
    ("EI", "N.m2", true, "bending stiffness", true, false),
    ("GJ", "N.m2", true, "torsional stiffness", false, true),
    (
        "EIy",
        "N.m2",
        true,
        "bending stiffness about y",
        false,
        true,
    ),
    (
        "EIz",
        "N.m2",
        true,
        "bending stiffness about z",
        false,
        true,
    ),
    ("rhoA", "kg/m", false, "mass per length", true, true),
    (
        "rhoI",
        "kg.m",
        false,
        "rotary inertia per length",
        true,
        false,
    ),
    (
        "rhoJ",
        "kg.m",
        false,
        "torsional inertia per length",
        false,
        true,
    ),
    (
        "rhoIy",
        "kg.m",
        false,
        "rotary inertia per length about y",
        false,
        true,
    ),
    (
        "rhoIz",
        "kg.m",
        false,
        "rotary inertia per length about z",
        false,
        true,
    ),
    (
        "damping",
        "s",
        false,
        "stiffness-proportional damping coefficient beta",
        true,
        true,
    ),
];

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

impl Physics {
    /// Read `[fmu] parameters` of a mechanism scene (none: empty). Errors
    /// (at the `fmu.parameters` line): an unknown table, entry or key, a key
    /// of the other space, an entry named twice, a name that is not an FMI
    /// structured name, a range outside [0, 1e15] or not containing the
    /// scene's value.
    pub fn from_scene(scene: &Scene) -> Result<Physics, SceneError> {
        let err = |m: String| SceneError::field(scene, "fmu.parameters", m);
        let file: File = toml::from_str(&scene.text).map_err(|e| SceneError {
            file: scene.path.clone(),
            line: e.span().map(|s| scene.line_of_offset(s.start)),
            field: Some("fmu.parameters".into()),
            message: e.message().to_string(),
        })?;
        let Some(entries) = file.fmu.and_then(|f| f.parameters) else {
            return Ok(Physics::default());
        };
        let doc: toml::Table = toml::from_str(&scene.text).map_err(|e| err(e.to_string()))?;
        let spatial = doc
            .get("model")
            .and_then(|m| m.get("space"))
            .and_then(|s| s.as_str())
            == Some("spatial");
        let mut params: Vec<PhysicsParameter> = Vec::new();
        for e in entries {
            let (name, min, max) = match e {
                Entry::Name(n) => (n, None, None),
                Entry::Ranged { name, min, max } => (name, min, max),
            };
            let parts: Vec<&str> = name.split('.').collect();
            let [table, entry, key] = parts[..] else {
                return Err(err(format!(
                    "`{name}`: expected TABLE.ENTRY.KEY (e.g. \"masses.tip.m\", \"links.*.EI\")"
                )));
            };
            let (table, id_key, keys): (&'static str, &str, _) = match table {
                "masses" => ("masses", "node", MASS_KEYS),
                "links" => ("links", "name", BEAM_KEYS),
                "beams" => ("beams", "name", BEAM_KEYS),
                t => {
                    return Err(err(format!(
                        "`{name}`: unknown table `{t}` (expected masses, links or beams)"
                    )))
                }
            };
            let Some(&(key, unit, positive, meaning, planar, in_spatial)) =
                keys.iter().find(|k| k.0 == key)
            else {
                return Err(err(format!(
                    "`{name}`: `{key}` is not a tunable number of [[{table}]] (expected one of {})",
                    keys.iter().map(|k| k.0).collect::<Vec<_>>().join(", ")
                )));
            };
            if !(if spatial { in_spatial } else { planar }) {
                return Err(err(format!(
                    "`{name}`: `{key}` is not a number of a {} scene's [[{table}]]",
                    if spatial { "spatial" } else { "planar" }
                )));
            }
            let rows: Vec<&toml::Table> = doc
                .get(table)
                .and_then(|t| t.as_array())
                .map(|a| a.iter().filter_map(|v| v.as_table()).collect())
                .unwrap_or_default();
            let id = |t: &toml::Table| t.get(id_key).and_then(|v| v.as_str()).map(str::to_string);
            let picked: Vec<usize> = if entry == "*" {
                (0..rows.len()).collect()
            } else {
                let found: Vec<usize> = (0..rows.len())
                    .filter(|&i| id(rows[i]).as_deref() == Some(entry))
                    .collect();
                if found.len() > 1 {
                    return Err(err(format!(
                        "`{name}`: {} [[{table}]] entries have {id_key} = \"{entry}\" (ambiguous)",
                        found.len()
                    )));
                }
                found
            };
            if picked.is_empty() {
                return Err(err(format!(
                    "`{name}`: no [[{table}]] entry with {id_key} = \"{entry}\""
                )));
            }
            for i in picked {
                let row = rows[i];
                let ename = id(row).unwrap_or_default();
                let pname = format!("{table}.{ename}.{key}");
                if !model_description::is_structured_name(&pname) {
                    return Err(err(format!(
                        "`{pname}` is not an FMI structured name (an entry's {id_key} must be a letter or _ followed by letters, digits or _)"
                    )));
                }
                if params.iter().any(|p| p.name == pname) {
                    return Err(err(format!("`{pname}` is named twice")));
                }
                let start = match row.get(key) {
                    Some(v) => number(v).ok_or_else(|| {
                        err(format!("`{pname}`: the scene's {key} is not a number"))
                    })?,
                    None => 0.0,
                };
                let (lo, hi) = (min.unwrap_or(0.0), max.unwrap_or(MAX_MAGNITUDE));
                if !(lo.is_finite()
                    && hi.is_finite()
                    && 0.0 <= lo
                    && lo <= hi
                    && hi <= MAX_MAGNITUDE)
                {
                    return Err(err(format!(
                        "`{pname}`: range [{lo}, {hi}] {unit} (expected 0 <= min <= max <= {MAX_MAGNITUDE:e})"
                    )));
                }
                if !(lo..=hi).contains(&start) || (positive && start <= 0.0) {
                    return Err(err(format!(
                        "`{pname}`: the scene's value {start} {unit} is outside the range [{lo}, {hi}]{}",
                        if positive { " or not positive" } else { "" }
                    )));
                }
                params.push(PhysicsParameter {
                    what: format!("{meaning} of the [[{table}]] entry {id_key} = `{ename}`"),
                    name: pname,
                    table,
                    entry: i,
                    key,
                    unit,
                    start,
                    min: lo,
                    max: hi,
                    positive,
                });
            }
        }
        Ok(Physics { params })
    }

    /// The scene values (start values), in parameter order.
    pub fn starts(&self) -> Vec<f64> {
        self.params.iter().map(|p| p.start).collect()
    }

    /// Why `x` is not a value of parameter `k` beyond its declared range:
    /// a stiffness must be positive.
    pub fn check(&self, k: usize, x: f64) -> Result<(), String> {
        let p = &self.params[k];
        if p.positive && x <= 0.0 {
            Err(format!(
                "{} must be positive [{}] (a {} of 0 is refused by the scene too)",
                p.name, p.unit, p.key
            ))
        } else {
            Ok(())
        }
    }

    /// The scene with every parameter's number replaced by `values[k]`
    /// (same path, so relative data files resolve as before). Error: the
    /// scene text cannot be re-read (not expected: it was read before).
    pub fn rebuilt_scene(&self, scene: &Scene, values: &[f64]) -> Result<Scene, String> {
        let mut doc: toml::Table = toml::from_str(&scene.text).map_err(|e| e.to_string())?;
        for (p, &x) in self.params.iter().zip(values) {
            let row = doc
                .get_mut(p.table)
                .and_then(|t| t.as_array_mut())
                .and_then(|a| a.get_mut(p.entry))
                .and_then(|r| r.as_table_mut())
                .ok_or_else(|| format!("internal: no [[{}]] entry {}", p.table, p.entry))?;
            row.insert(p.key.to_string(), toml::Value::Float(x));
        }
        let text = toml::to_string(&doc).map_err(|e| e.to_string())?;
        Scene::from_text(&scene.path, text).map_err(|e| e.to_string())
    }

    /// The HTML list of the parameters for documentation/index.html (empty
    /// without parameters).
    pub fn documentation_html(&self) -> String {
        if self.params.is_empty() {
            return String::new();
        }
        let rows: String = self
            .params
            .iter()
            .map(|p| {
                format!(
                    "<tr><td><code>{}</code></td><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]{}</td></tr>\n",
                    p.name,
                    p.what,
                    p.unit,
                    p.start,
                    p.min,
                    p.max,
                    if p.positive { ", &gt; 0" } else { "" }
                )
            })
            .collect();
        format!(
            "<h3>Physical parameters</h3>\n<p>The scene's <code>[fmu] parameters</code>: fixed parameters \
             (set them before fmi2ExitInitializationMode; a set afterwards is refused). At \
             fmi2ExitInitializationMode the model is rebuilt from the scene with these values (nominal \
             motion, feedforward u0, linearisation tables, modes), exactly as if the scene file had been \
             edited. An FMU instance keeps the models it has built for the values it has seen (at most {}), \
             so fmi2Reset with the same values initialises without a rebuild; separate fmi2Instantiate \
             calls do not share models (that would need process-global state). An FMU state carries the \
             values.</p>\n\
             <table>\n<tr><th>name</th><th>what</th><th>unit</th><th>default</th><th>range</th></tr>\n{rows}</table>\n",
            MAX_VARIANTS
        )
    }
}

/// The most physics variants a model keeps built (the oldest unused one
/// is dropped beyond it).
pub const MAX_VARIANTS: usize = 8;
