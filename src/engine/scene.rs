//! Mechanism scenes (`[plant] kind = "mechanism"`): the TOML format and its
//! translation into a [`MechanismBuilder`].
//!
//! The format (every unknown key is an error; every error names the file,
//! the line and the field):
//!
//! ```toml
//! [plant]
//! kind = "mechanism"
//! name = "one_link"            # optional, default: the file stem
//! [model]                      # optional
//! gravity = [0.0, -9.81]       # [m/s²], default [0, 0]
//! mass = "consistent"          # "consistent" (default), "lumped" or "cubic"
//! [[nodes]]
//! name = "ground"
//! position = [0.0, 0.0]        # [m]
//! angle = 0.0                  # [rad], optional
//! fixed = ["x", "y", "phi"]    # optional, any of x, y, phi
//! [[hinges]]                   # planar hinge between two coincident nodes
//! name = "hub"
//! nodes = ["ground", "hub"]
//! class = "prescribed"         # rigid | joint | prescribed | flexible
//! motion = "spinup"            # prescribed: required; joint: nominal motion
//! stiffness = 0.0              # torsion spring [N m/rad], optional
//! damping = 0.0                # torsion damper [N m s/rad], optional
//! [[links]]                    # `elements` beams from node to node
//! name = "arm"                 # intermediate nodes "arm.1", ...; beams "arm/1", ...
//! nodes = ["hub", "tip"]
//! elements = 4                 # default 1; `--elements N` overrides
//! EA = 2.8e7                   # [N]
//! EI = 1.4e4                   # [N m²]
//! rhoA = 1.2                   # [kg/m]
//! rhoI = 6e-4                  # [kg m], optional
//! elongation = "flexible"      # "flexible" (default) or "rigid"
//! bending = "flexible"         # "flexible" (default) or "rigid"
//! damping = 0.0                # stiffness-proportional factor [s], optional
//! [[beams]]                    # one beam element: the keys of a link but `elements`
//! classes = ["rigid", "flexible", "rigid"]  # links and beams: instead of
//!                              # elongation/bending, classes of [ε1, ε2, ε3]
//! [[masses]]
//! node = "tip"
//! m = 1.0                      # [kg]
//! J = 0.0                      # [kg m²]
//! [[loads]]                    # constant nodal load
//! node = "tip"
//! force = [0.0, -10.0]         # [N]
//! moment = 0.0                 # [N m]
//! [[actuators]]                # actuator u[i] (in this order) on a joint hinge
//! hinge = "shoulder"
//! motion = "p2p"               # nominal motion (or give it on the hinge)
//! [[motions]]
//! name = "spinup"
//! kind = "spinup"              # spinup: omega [rad/s], T [s]
//!                              # poly: e0, e1, t0 [s], t1 [s] (quintic rest-to-rest)
//!                              # trapezoid: e0, e1, t0 (default 0), t_acc, t_dec,
//!                              #   duration [s], shape = "smooth" | "constant"
//!                              # table: file = "motion.csv" (columns t, e)
//!                              # line_ik: one joint angle of a two-link elbow-up
//!                              #   arm (equal links `link` [m], base at the origin,
//!                              #   z up) whose tip moves on the line `from` → `to`
//!                              #   [m] with a trapezoid arc length (t0, t_acc,
//!                              #   t_dec, duration, shape as above);
//!                              #   angle = "yaw" | "elevation" | "elbow"
//! [[outputs]]
//! name = "tip"
//! node = "tip"
//! [simulation]                 # optional
//! t_end = 30.0                 # [s], default 10
//! step = 0.01                  # [s], default 0.01
//! rho_inf = 0.9                # generalised-α spectral radius, default 0.9
//! max_step = 0.0025            # [s], default `step`: the FMU's default maxStep
//!                              #   (each communication step h is split into
//!                              #   ceil(h/maxStep) generalised-α steps)
//! start = "static"             # or "undeformed": initial state when the nominal
//!                              #   motion starts at rest under gravity or loads
//!                              #   (default static equilibrium with u = u0(t0))
//! ```
//!
//! Spatial scenes (`[model] space = "spatial"`; the default `"planar"` is the
//! format above) use spatial rigid nodes (x, y, z, Euler parameters λ0..λ3),
//! spatial beams (spatial.md §2–§4) and spatial hinges (§5). What differs:
//!
//! ```toml
//! [model]
//! space = "spatial"
//! gravity = [0.0, 0.0, -9.81]  # [m/s²], 3 components
//! [[nodes]]
//! name = "base"
//! position = [0.0, 0.0, 0.0]   # [m], 3 components
//! lambda = [1.0, 0.0, 0.0, 0.0]  # initial Euler parameters, optional (normalised)
//! fixed = ["x", "y", "z", "rotation"]  # any of x, y, z, rotation (all four λ)
//! [[hinges]]
//! axis = [0.0, 0.0, 1.0]       # required: rotation axis (global, initial)
//! initial_angle = 0.0          # [rad] e1 in the initial configuration, optional
//!                              # (e1 is then the joint angle, not the rotation
//!                              # since the start; a spring stays relaxed at 0)
//! [[links]]                    # and [[beams]]
//! EA = 2.8e7                   # [N]
//! GJ = 1.1e4                   # torsion [N m²]
//! EIy = 1.4e4                  # bending about local y (ε3, ε4) [N m²]
//! EIz = 1.4e4                  # bending about local z (ε5, ε6) [N m²]
//! rhoA = 1.2                   # [kg/m]
//! rhoJ = 1.2e-3                # polar rotary inertia per length [kg m], optional
//! rhoIy = 6e-4                 # rotary inertia about local y [kg m], optional
//! rhoIz = 6e-4                 # about local z (the planar rhoI) [kg m], optional
//! orien = [0.0, 1.0, 0.0]      # section local y axis (global), optional
//! torsion_correction = false   # second-order torsion ε2* (spatial.md §2.5)
//! elongation = "flexible"      # as planar; also torsion = "flexible" | "rigid"
//! classes = ["flexible", "rigid", "flexible", "flexible", "flexible", "flexible"]
//!                              # instead: classes of [ε1, …, ε6]
//! [[masses]]
//! J = [1e-3, 1e-3, 2e-3]       # principal moments (node frame) [kg m²], or a
//!                              # symmetric 3×3 array [[Jxx, Jxy, Jxz], …]
//! [[loads]]
//! force = [0.0, 0.0, -10.0]    # [N]
//! moment = [0.0, 0.0, 1.0]     # [N m], fixed in the global frame (a dead
//!                              #   moment: virtual work M·δθ, δθ = 2 E(λ) δλ,
//!                              #   generalised force 2 E(λ)ᵀM on the node's λ,
//!                              #   its load stiffness in the tangent and in G0)
//! ```
//!
//! A spatial scene with a planar-only key (`EI`, `rhoI`, `angle`, `fixed`
//! `phi`, a scalar `J` or `moment`, 2-component vectors) and a planar scene
//! with a spatial-only key (`GJ`, `EIy`, `EIz`, `rhoJ`, `rhoIy`, `rhoIz`,
//! `orien`, `torsion_correction`, `torsion`, `lambda`, `axis`, `initial_angle`, 3-component
//! vectors) are errors naming file, line and field. The spatial form of a
//! planar mechanism (spatial.md §7f) has orien = the in-plane normal of each
//! link, hinge axes along z and spatial rhoIz = planar rhoI.

use std::collections::HashMap;
use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

use serde::Deserialize;
use toml::Spanned;

use super::element::ElementSpec;
use super::model::{
    BeamProps, DefClass, ElementId, MassModel, Mechanism, MechanismBuilder, ModelError, NodeId,
};
use super::spatial::SpatialBeamProps;
use super::trajectory::{
    AccelShape, IkAngle, LineIk, Quintic, SpinUp, Table, Trajectory, Trapezoid,
};
use crate::scene::{PlantKind, Scene, SceneError};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSpec {
    plant: PlantSpec,
    #[serde(default)]
    model: ModelSpec,
    #[serde(default)]
    nodes: Vec<NodeSpec>,
    #[serde(default)]
    hinges: Vec<HingeSpec>,
    #[serde(default)]
    links: Vec<BeamSpec>,
    #[serde(default)]
    beams: Vec<BeamSpec>,
    #[serde(default)]
    masses: Vec<MassSpec>,
    #[serde(default)]
    loads: Vec<LoadSpec>,
    #[serde(default)]
    actuators: Vec<ActuatorSpec>,
    #[serde(default)]
    motions: Vec<MotionSpec>,
    #[serde(default)]
    outputs: Vec<OutputSpec>,
    #[serde(default)]
    simulation: SimulationSpec,
    /// `[perturbation]` settings, read by `crate::perturbation::Settings`.
    #[serde(default)]
    #[allow(dead_code)]
    perturbation: Option<toml::Table>,
    /// `[fmu]` settings, read by `crate::perturbation::Settings`.
    #[serde(default)]
    #[allow(dead_code)]
    fmu: Option<toml::Table>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantSpec {
    kind: Spanned<PlantKind>,
    name: Option<String>,
    description: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ModelSpec {
    #[serde(default)]
    space: Option<Spanned<Space>>,
    /// [m/s²], 2 components (planar) or 3 (spatial)
    gravity: Option<Spanned<Vec<f64>>>,
    #[serde(default)]
    mass: MassChoice,
}

/// `[model] space`: planar (x, y, φ nodes, planar elements) or spatial
/// (x, y, z, λ0..λ3 nodes, spatial elements).
#[derive(Deserialize, Default, Clone, Copy, PartialEq, Eq, Debug)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    #[default]
    Planar,
    Spatial,
}

impl Space {
    fn name(self) -> &'static str {
        match self {
            Space::Planar => "planar",
            Space::Spatial => "spatial",
        }
    }
    /// Components of a position, force or gravity vector.
    fn dim(self) -> usize {
        match self {
            Space::Planar => 2,
            Space::Spatial => 3,
        }
    }
}

#[derive(Deserialize, Default, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum MassChoice {
    #[default]
    Consistent,
    Lumped,
    Cubic,
}

impl From<MassChoice> for MassModel {
    fn from(m: MassChoice) -> MassModel {
        match m {
            MassChoice::Consistent => MassModel::Consistent,
            MassChoice::Lumped => MassModel::Lumped,
            MassChoice::Cubic => MassModel::Cubic,
        }
    }
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum Coord {
    X,
    Y,
    Z,
    Phi,
    Rotation,
}

impl Coord {
    fn name(self) -> &'static str {
        match self {
            Coord::X => "x",
            Coord::Y => "y",
            Coord::Z => "z",
            Coord::Phi => "phi",
            Coord::Rotation => "rotation",
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NodeSpec {
    name: Spanned<String>,
    position: Spanned<Vec<f64>>,
    angle: Option<Spanned<f64>>,
    /// Spatial: initial Euler parameters λ0..λ3 (default (1, 0, 0, 0)).
    lambda: Option<Spanned<Vec<f64>>>,
    fixed: Option<Spanned<Vec<Coord>>>,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum HingeClass {
    Rigid,
    Joint,
    Prescribed,
    Flexible,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HingeSpec {
    name: Spanned<String>,
    nodes: [Spanned<String>; 2],
    class: Spanned<HingeClass>,
    motion: Option<Spanned<String>>,
    stiffness: Option<Spanned<f64>>,
    damping: Option<Spanned<f64>>,
    /// Spatial: the rotation axis (global, initial configuration).
    axis: Option<Spanned<Vec<f64>>>,
    /// Spatial: e1 in the initial configuration [rad].
    initial_angle: Option<Spanned<f64>>,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
enum BeamClass {
    Rigid,
    #[default]
    Flexible,
}

impl BeamClass {
    fn class(self) -> DefClass {
        match self {
            BeamClass::Rigid => DefClass::Rigid,
            BeamClass::Flexible => DefClass::Flexible,
        }
    }
}

/// A `[[links]]` entry (a chain of `elements` beams) or a `[[beams]]` entry
/// (one beam; `elements` is not allowed there).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BeamSpec {
    name: Spanned<String>,
    nodes: [Spanned<String>; 2],
    elements: Option<Spanned<i64>>,
    #[serde(rename = "EA")]
    ea: Spanned<f64>,
    #[serde(rename = "EI")]
    ei: Option<Spanned<f64>>,
    #[serde(rename = "rhoA")]
    rho_a: Spanned<f64>,
    #[serde(rename = "rhoI")]
    rho_i: Option<Spanned<f64>>,
    #[serde(rename = "GJ")]
    gj: Option<Spanned<f64>>,
    #[serde(rename = "EIy")]
    ei_y: Option<Spanned<f64>>,
    #[serde(rename = "EIz")]
    ei_z: Option<Spanned<f64>>,
    #[serde(rename = "rhoJ")]
    rho_j: Option<Spanned<f64>>,
    #[serde(rename = "rhoIy")]
    rho_iy: Option<Spanned<f64>>,
    #[serde(rename = "rhoIz")]
    rho_iz: Option<Spanned<f64>>,
    /// Spatial: the cross-section's local y axis (global).
    orien: Option<Spanned<Vec<f64>>>,
    /// Spatial: the second-order torsion correction ε2* (default false).
    torsion_correction: Option<Spanned<bool>>,
    damping: Option<Spanned<f64>>,
    elongation: Option<BeamClass>,
    torsion: Option<Spanned<BeamClass>>,
    bending: Option<BeamClass>,
    /// Classes of [ε1, ε2, ε3] (planar) or [ε1, …, ε6] (spatial), instead of
    /// `elongation`/`torsion`/`bending`.
    classes: Option<Spanned<Vec<BeamClass>>>,
}

impl BeamSpec {
    /// Deformation classes of every element of the entry: [ε1, ε2, ε3]
    /// (planar) or [ε1, …, ε6] (spatial: elongation, torsion, bending ×4).
    fn classes(&self, ctx: &Ctx, path: &str) -> Result<Vec<DefClass>, SceneError> {
        let n = match ctx.space {
            Space::Planar => 3,
            Space::Spatial => 6,
        };
        if let (Space::Planar, Some(t)) = (ctx.space, &self.torsion) {
            return Err(ctx.spatial_only(t.span(), &format!("{path}.torsion")));
        }
        match (&self.classes, self.elongation, self.bending, &self.torsion) {
            (Some(c), None, None, None) => {
                if c.get_ref().len() != n {
                    return Err(ctx.err(
                        c.span(),
                        &format!("{path}.classes"),
                        format!(
                            "{} classes (expected {n} in a {} scene)",
                            c.get_ref().len(),
                            ctx.space.name()
                        ),
                    ));
                }
                Ok(c.get_ref().iter().map(|c| c.class()).collect())
            }
            (Some(c), _, _, _) => Err(ctx.err(
                c.span(),
                &format!("{path}.classes"),
                "give either `classes` or `elongation`/`torsion`/`bending`, not both",
            )),
            (None, e, bend, t) => {
                let bend = bend.unwrap_or_default().class();
                let mut v = vec![e.unwrap_or_default().class()];
                if ctx.space == Space::Spatial {
                    v.push(t.as_ref().map(|t| *t.get_ref()).unwrap_or_default().class());
                }
                while v.len() < n {
                    v.push(bend.clone());
                }
                Ok(v)
            }
        }
    }

    /// Keys of the other space, present: the first one's name and span.
    fn foreign_key(&self, space: Space) -> Option<(&'static str, Range<usize>)> {
        let f = |k: &'static str, v: &Option<Spanned<f64>>| v.as_ref().map(|v| (k, v.span()));
        match space {
            Space::Spatial => f("EI", &self.ei).or_else(|| f("rhoI", &self.rho_i)),
            Space::Planar => f("GJ", &self.gj)
                .or_else(|| f("EIy", &self.ei_y))
                .or_else(|| f("EIz", &self.ei_z))
                .or_else(|| f("rhoJ", &self.rho_j))
                .or_else(|| f("rhoIy", &self.rho_iy))
                .or_else(|| f("rhoIz", &self.rho_iz))
                .or_else(|| self.orien.as_ref().map(|v| ("orien", v.span())))
                .or_else(|| {
                    self.torsion_correction
                        .as_ref()
                        .map(|v| ("torsion_correction", v.span()))
                }),
        }
    }

    /// The element of the entry, checked: a planar beam or a spatial beam.
    fn spec(&self, ctx: &Ctx, path: &str) -> Result<ElementSpec, SceneError> {
        if let Some((k, span)) = self.foreign_key(ctx.space) {
            let field = format!("{path}.{k}");
            return Err(match ctx.space {
                Space::Planar => ctx.spatial_only(span, &field),
                Space::Spatial => ctx.planar_only(span, &field),
            });
        }
        let need = |v: &Option<Spanned<f64>>, k: &str, unit: &str| match v {
            Some(v) => ctx.number(v, &format!("{path}.{k}"), true, unit),
            None => Err(ctx.err(
                self.name.span(),
                &format!("{path}.{k}"),
                format!(
                    "missing field `{k}` (a {} beam needs {k} [{unit}])",
                    ctx.space.name()
                ),
            )),
        };
        let opt = |v: &Option<Spanned<f64>>, k: &str, unit: &str| {
            ctx.optional(v, &format!("{path}.{k}"), unit)
        };
        match ctx.space {
            Space::Planar => Ok(ElementSpec::PlanarBeam(BeamProps {
                ea: ctx.number(&self.ea, &format!("{path}.EA"), true, "N")?,
                ei: need(&self.ei, "EI", "N m²")?,
                rho_a: ctx.number(&self.rho_a, &format!("{path}.rhoA"), false, "kg/m")?,
                rho_i: opt(&self.rho_i, "rhoI", "kg m")?,
                damping: opt(&self.damping, "damping", "s")?,
            })),
            Space::Spatial => {
                let orien = match &self.orien {
                    Some(v) => Some(ctx.vector3(v, &format!("{path}.orien"), "")?),
                    None => None,
                };
                Ok(ElementSpec::SpatialBeam {
                    props: SpatialBeamProps {
                        ea: ctx.number(&self.ea, &format!("{path}.EA"), true, "N")?,
                        gj: need(&self.gj, "GJ", "N m²")?,
                        ei_y: need(&self.ei_y, "EIy", "N m²")?,
                        ei_z: need(&self.ei_z, "EIz", "N m²")?,
                        rho_a: ctx.number(&self.rho_a, &format!("{path}.rhoA"), false, "kg/m")?,
                        rho_j: opt(&self.rho_j, "rhoJ", "kg m")?,
                        rho_iy: opt(&self.rho_iy, "rhoIy", "kg m")?,
                        rho_iz: opt(&self.rho_iz, "rhoIz", "kg m")?,
                        damping: opt(&self.damping, "damping", "s")?,
                    },
                    orien,
                    torsion_correction: self
                        .torsion_correction
                        .as_ref()
                        .is_some_and(|v| *v.get_ref()),
                })
            }
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MassSpec {
    node: Spanned<String>,
    m: Option<Spanned<f64>>,
    /// Planar: a number [kg m²]; spatial: principal moments [Jx, Jy, Jz] or
    /// a 3×3 tensor (node body frame).
    #[serde(rename = "J")]
    j: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LoadSpec {
    node: Spanned<String>,
    force: Option<Spanned<Vec<f64>>>,
    /// Planar: mz [N m]; spatial: [mx, my, mz].
    moment: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ActuatorSpec {
    hinge: Spanned<String>,
    motion: Option<Spanned<String>>,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum MotionKind {
    Spinup,
    Poly,
    Trapezoid,
    Table,
    #[serde(rename = "line_ik")]
    LineIk,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum AngleChoice {
    Yaw,
    Elevation,
    Elbow,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum ShapeChoice {
    Smooth,
    Constant,
}

/// All motion parameters; which ones are required depends on `kind`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MotionSpec {
    name: Spanned<String>,
    kind: Spanned<MotionKind>,
    omega: Option<Spanned<f64>>,
    #[serde(rename = "T")]
    t_ramp: Option<Spanned<f64>>,
    e0: Option<Spanned<f64>>,
    e1: Option<Spanned<f64>>,
    t0: Option<Spanned<f64>>,
    t1: Option<Spanned<f64>>,
    t_acc: Option<Spanned<f64>>,
    t_dec: Option<Spanned<f64>>,
    duration: Option<Spanned<f64>>,
    shape: Option<Spanned<ShapeChoice>>,
    file: Option<Spanned<String>>,
    from: Option<Spanned<Vec<f64>>>,
    to: Option<Spanned<Vec<f64>>>,
    link: Option<Spanned<f64>>,
    angle: Option<Spanned<AngleChoice>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputSpec {
    name: Spanned<String>,
    node: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulationSpec {
    #[serde(default = "default_t_end")]
    t_end: Spanned<f64>,
    #[serde(default = "default_step")]
    step: Spanned<f64>,
    #[serde(default = "default_rho_inf")]
    rho_inf: Spanned<f64>,
    #[serde(default)]
    max_step: Option<Spanned<f64>>,
    #[serde(default)]
    start: Option<Spanned<String>>,
}

fn default_t_end() -> Spanned<f64> {
    Spanned::new(0..0, 10.0)
}
fn default_step() -> Spanned<f64> {
    Spanned::new(0..0, 0.01)
}
fn default_rho_inf() -> Spanned<f64> {
    Spanned::new(0..0, 0.9)
}

impl Default for SimulationSpec {
    fn default() -> Self {
        SimulationSpec {
            t_end: default_t_end(),
            step: default_step(),
            rho_inf: default_rho_inf(),
            max_step: None,
            start: None,
        }
    }
}

/// The constrained application (slide 6, case 1) of a scene: every
/// actuated hinge (an `[[actuators]]` entry) becomes `class = "prescribed"`
/// following its nominal motion (the actuator's `motion`, else the
/// hinge's), and the `[[actuators]]` are dropped. Works on the TOML text
/// (comments are not kept, so error lines refer to the rewritten text);
/// errors: a TOML syntax error, an actuator naming no hinge or without a
/// nominal motion.
pub fn prescribe_actuated_joints(text: &str) -> Result<String, String> {
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
    let actuators = match doc.remove("actuators") {
        Some(toml::Value::Array(a)) => a,
        Some(_) => return Err("`actuators` must be an array of tables".into()),
        None => Vec::new(),
    };
    let hinges = match doc.get_mut("hinges") {
        Some(toml::Value::Array(h)) => h,
        _ if actuators.is_empty() => return toml::to_string(&doc).map_err(|e| e.to_string()),
        _ => return Err("actuators without [[hinges]]".into()),
    };
    for (i, a) in actuators.iter().enumerate() {
        let name = a
            .get("hinge")
            .and_then(toml::Value::as_str)
            .ok_or_else(|| format!("actuators[{i}].hinge: missing"))?;
        let h = hinges
            .iter_mut()
            .filter_map(toml::Value::as_table_mut)
            .find(|h| h.get("name").and_then(toml::Value::as_str) == Some(name))
            .ok_or_else(|| format!("actuators[{i}].hinge: no hinge `{name}`"))?;
        if let Some(m) = a.get("motion") {
            h.insert("motion".into(), m.clone());
        }
        if !h.contains_key("motion") {
            return Err(format!(
                "actuators[{i}]: hinge `{name}` has no nominal motion to prescribe"
            ));
        }
        h.insert("class".into(), toml::Value::String("prescribed".into()));
    }
    toml::to_string(&doc).map_err(|e| e.to_string())
}

/// Settings of a simulation run (scene `[simulation]`, possibly overridden).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Simulation {
    /// End time [s] (the run starts at 0).
    pub t_end: f64,
    /// Integrator step h [s].
    pub step: f64,
    /// Generalised-α spectral radius at infinite frequency ρ∞ ∈ [0, 1].
    pub rho_inf: f64,
    /// Default largest internal step of the FMU (`maxStep`) [s]; `step`
    /// unless `[simulation] max_step` says otherwise. Each communication
    /// step h is split into ceil(h/max_step) equal generalised-α steps.
    pub max_step: f64,
    /// The initial state when the nominal motion starts at rest.
    pub start: Start,
}

/// `[simulation] start`: the initial state of every fidelity when the
/// nominal motion is at rest at the start time t0 (ė0 = ë0 = 0) and the
/// mechanism carries gravity or constant loads
/// ([`crate::perturbation::statics`]); otherwise the start is always the
/// undeformed nominal configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Start {
    /// `"static"` (default): static equilibrium under the loads with every
    /// actuated joint held at its nominal angle e0(t0) (δe = 0).
    #[default]
    Static,
    /// `"static_free"`: static equilibrium under the loads with the
    /// actuated joints free, driven by u0(t0) (and the plant's Kp springs
    /// towards e0(t0)).
    StaticFree,
    /// The undeformed nominal configuration q0(t0) at rest.
    Undeformed,
}

/// How a joint hinge is driven.
#[derive(Clone, Debug)]
pub enum JointDrive {
    /// Rotation prescribed by a motion; its torque is the reaction.
    Prescribed(Arc<Trajectory>),
    /// A DOF driven by actuator `u[actuator]` (index into the actuator list),
    /// with an optional nominal motion (for the perturbation method).
    Actuated {
        actuator: usize,
        nominal: Option<Arc<Trajectory>>,
    },
    /// A free (passive) joint DOF.
    Passive,
}

/// A joint hinge of the scene (class `joint` or `prescribed`), in file order:
/// the columns `e[i]`, `tau[i]` of results.
#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub element: ElementId,
    pub drive: JointDrive,
}

/// Changes applied when the scene is turned into a builder.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Overrides {
    /// Number of elements of every `[[links]]` entry.
    pub elements: Option<usize>,
    /// Mass model instead of `[model] mass`.
    pub mass: Option<MassModel>,
}

/// Most degrees of freedom of a mechanism (a documented limit: the
/// linearisation, the modes and the nonlinear iteration are dense n×n).
pub const MAX_DOFS: usize = 500;

/// Most beam elements of a mechanism (a documented limit).
pub const MAX_ELEMENTS: usize = 10_000;

/// Largest magnitude accepted for a physical number of a scene (masses
/// [kg], inertias [kg m²], section properties, loads [N, N m], gravity
/// [m/s²], spring and damper constants): finite values beyond it are
/// refused as unphysical (the iteration tolerances are relative to them).
pub const MAX_MAGNITUDE: f64 = 1e15;

/// Largest accepted magnitude of a motion parameter (angles [rad], rates
/// [rad/s], times [s]).
pub const MAX_MOTION_VALUE: f64 = 1e9;

/// Largest accepted |coordinate| of a node [m].
pub const MAX_POSITION: f64 = 1e6;

/// The scene/CLI name of a mass model (`consistent`, `lumped`, `cubic`).
pub fn mass_model_name(m: MassModel) -> &'static str {
    match m {
        MassModel::Consistent => "consistent",
        MassModel::Lumped => "lumped",
        MassModel::Cubic => "cubic",
    }
}

/// The mass model called `name` (see [`mass_model_name`]).
pub fn mass_model_named(name: &str) -> Option<MassModel> {
    [MassModel::Consistent, MassModel::Lumped, MassModel::Cubic]
        .into_iter()
        .find(|&m| mass_model_name(m) == name)
}

/// A checked mechanism scene.
#[derive(Clone, Debug)]
pub struct MechanismScene {
    pub name: String,
    pub description: String,
    pub mechanism: Mechanism,
    pub simulation: Simulation,
    /// Joint hinges (prescribed or DOF) in file order.
    pub joints: Vec<Joint>,
    /// Named motions of the scene.
    pub motions: Vec<(String, Arc<Trajectory>)>,
}

/// An `[[actuators]]` entry: actuator index, nominal motion, span of `hinge`.
type Actuation = (usize, Option<Arc<Trajectory>>, Range<usize>);

/// Translation state: the scene (for errors) and the name tables.
struct Ctx<'a> {
    scene: &'a Scene,
    space: Space,
    /// Node name → (id, position [m], planar angle φ [rad] or Euler
    /// parameters λ).
    nodes: HashMap<String, (NodeId, [f64; 3], NodeOrientation)>,
    motions: HashMap<String, Arc<Trajectory>>,
    /// Element name → (field path, span) for errors reported by the builder.
    origin: HashMap<String, (String, Range<usize>)>,
}

/// The initial orientation of a scene node.
#[derive(Clone, Copy)]
enum NodeOrientation {
    Angle(f64),
    Euler([f64; 4]),
}

impl Ctx<'_> {
    fn spatial_only(&self, span: Range<usize>, field: &str) -> SceneError {
        self.err(
            span,
            field,
            "a spatial-only key in a planar scene (set `[model] space = \"spatial\"`)",
        )
    }

    fn planar_only(&self, span: Range<usize>, field: &str) -> SceneError {
        self.err(
            span,
            field,
            "a planar-only key in a spatial scene (spatial scenes use GJ, EIy, EIz, \
             rhoJ, rhoIy, rhoIz, 3-vectors and fixed = x, y, z, rotation)",
        )
    }

    /// A vector of finite numbers with as many components as the space has
    /// (2 planar, 3 spatial), each of magnitude at most `max` (MAX_POSITION
    /// for positions, MAX_MAGNITUDE for forces and accelerations).
    fn vector(
        &self,
        v: &Spanned<Vec<f64>>,
        field: &str,
        max: f64,
        unit: &str,
    ) -> Result<[f64; 3], SceneError> {
        let d = self.space.dim();
        let x = v.get_ref();
        if x.len() != d || x.iter().any(|c| !c.is_finite() || c.abs() > max) {
            let extra = if self.space == Space::Planar && x.len() == 3 {
                " (3 components need `[model] space = \"spatial\"`)"
            } else {
                ""
            };
            return Err(self.err(
                v.span(),
                field,
                format!(
                    "{x:?} (expected {d} finite components of at most {max:e}{} in a {} scene){extra}",
                    if unit.is_empty() {
                        String::new()
                    } else {
                        format!(" [{unit}]")
                    },
                    self.space.name()
                ),
            ));
        }
        Ok([x[0], x[1], if d == 3 { x[2] } else { 0.0 }])
    }

    /// A 3-vector of finite numbers (any space).
    fn vector3(
        &self,
        v: &Spanned<Vec<f64>>,
        field: &str,
        unit: &str,
    ) -> Result<[f64; 3], SceneError> {
        match v.get_ref().as_slice() {
            &[a, b, c] if a.is_finite() && b.is_finite() && c.is_finite() => Ok([a, b, c]),
            x => Err(self.err(
                v.span(),
                field,
                format!("{x:?} (expected 3 finite components{unit})"),
            )),
        }
    }

    /// An error at `span`; without one (a missing entry or key, a default)
    /// at the field's table or key if it is in the file, else at line 1.
    fn err(&self, span: Range<usize>, field: &str, message: impl Into<String>) -> SceneError {
        let line = if span.end > 0 {
            self.scene.line_of_offset(span.start)
        } else {
            self.scene.line_of_key(field).unwrap_or(1)
        };
        SceneError {
            file: self.scene.path.clone(),
            line: Some(line),
            field: Some(field.to_string()),
            message: message.into(),
        }
    }

    fn node(&self, name: &Spanned<String>, field: &str) -> Result<NodeId, SceneError> {
        self.nodes
            .get(name.get_ref().as_str())
            .map(|n| n.0)
            .ok_or_else(|| {
                let mut known: Vec<&str> = self.nodes.keys().map(String::as_str).collect();
                known.sort();
                self.err(
                    name.span(),
                    field,
                    format!(
                        "unknown node `{}` (expected one of: {})",
                        name.get_ref(),
                        known.join(", ")
                    ),
                )
            })
    }

    fn motion(&self, name: &Spanned<String>, field: &str) -> Result<Arc<Trajectory>, SceneError> {
        self.motions
            .get(name.get_ref().as_str())
            .cloned()
            .ok_or_else(|| {
                let mut known: Vec<&str> = self.motions.keys().map(String::as_str).collect();
                known.sort();
                self.err(
                    name.span(),
                    field,
                    format!(
                        "unknown motion `{}` (expected one of the [[motions]] names: {})",
                        name.get_ref(),
                        if known.is_empty() {
                            "none defined".to_string()
                        } else {
                            known.join(", ")
                        }
                    ),
                )
            })
    }

    /// A finite non-negative (or positive, if `positive`) number.
    fn number(
        &self,
        v: &Spanned<f64>,
        field: &str,
        positive: bool,
        unit: &str,
    ) -> Result<f64, SceneError> {
        let x = *v.get_ref();
        let ok = x.is_finite() && x <= MAX_MAGNITUDE && if positive { x > 0.0 } else { x >= 0.0 };
        if ok {
            Ok(x)
        } else {
            let what = if positive { "positive" } else { "non-negative" };
            Err(self.err(
                v.span(),
                field,
                format!(
                    "{x} {unit} (expected a finite, {what} value of at most {MAX_MAGNITUDE:e})"
                ),
            ))
        }
    }

    /// A finite number of magnitude at most `max` (0 if absent).
    fn finite(
        &self,
        v: &Option<Spanned<f64>>,
        field: &str,
        max: f64,
        unit: &str,
    ) -> Result<f64, SceneError> {
        match v {
            None => Ok(0.0),
            Some(v) => {
                let x = *v.get_ref();
                if x.is_finite() && x.abs() <= max {
                    Ok(x)
                } else {
                    Err(self.err(
                        v.span(),
                        field,
                        format!(
                            "{x} {unit} (expected a finite value of magnitude at most {max:e})"
                        ),
                    ))
                }
            }
        }
    }

    fn optional(
        &self,
        v: &Option<Spanned<f64>>,
        field: &str,
        unit: &str,
    ) -> Result<f64, SceneError> {
        v.as_ref()
            .map(|v| self.number(v, field, false, unit))
            .unwrap_or(Ok(0.0))
    }
}

/// Read a motion; `path` is e.g. `motions[0]`.
fn motion(ctx: &Ctx, path: &str, m: &MotionSpec) -> Result<Trajectory, SceneError> {
    let kind = *m.kind.get_ref();
    let kname = match kind {
        MotionKind::Spinup => "spinup",
        MotionKind::Poly => "poly",
        MotionKind::Trapezoid => "trapezoid",
        MotionKind::Table => "table",
        MotionKind::LineIk => "line_ik",
    };
    let allowed: &[&str] = match kind {
        MotionKind::Spinup => &["omega", "T"],
        MotionKind::Poly => &["e0", "e1", "t0", "t1"],
        MotionKind::Trapezoid => &["e0", "e1", "t0", "t_acc", "t_dec", "duration", "shape"],
        MotionKind::Table => &["file"],
        MotionKind::LineIk => &[
            "from", "to", "link", "angle", "t0", "t_acc", "t_dec", "duration", "shape",
        ],
    };
    let numbers = [
        ("omega", &m.omega),
        ("T", &m.t_ramp),
        ("e0", &m.e0),
        ("e1", &m.e1),
        ("t0", &m.t0),
        ("t1", &m.t1),
        ("t_acc", &m.t_acc),
        ("t_dec", &m.t_dec),
        ("duration", &m.duration),
    ];
    let mut present: Vec<(&str, Range<usize>)> = numbers
        .iter()
        .filter_map(|(k, v)| v.as_ref().map(|v| (*k, v.span())))
        .collect();
    if let Some(s) = &m.shape {
        present.push(("shape", s.span()));
    }
    if let Some(f) = &m.file {
        present.push(("file", f.span()));
    }
    for (k, v) in [("from", &m.from), ("to", &m.to)] {
        if let Some(v) = v {
            present.push((k, v.span()));
        }
    }
    if let Some(v) = &m.link {
        present.push(("link", v.span()));
    }
    if let Some(v) = &m.angle {
        present.push(("angle", v.span()));
    }
    for (k, span) in &present {
        if !allowed.contains(k) {
            return Err(ctx.err(
                span.clone(),
                &format!("{path}.{k}"),
                format!(
                    "not a parameter of kind \"{kname}\" (expected: {})",
                    allowed.join(", ")
                ),
            ));
        }
    }
    let need = |v: &Option<Spanned<f64>>, k: &str| -> Result<f64, SceneError> {
        match v {
            Some(v) if v.get_ref().is_finite() && v.get_ref().abs() <= MAX_MOTION_VALUE => {
                Ok(*v.get_ref())
            }
            Some(v) => Err(ctx.err(
                v.span(),
                &format!("{path}.{k}"),
                format!(
                    "{} (expected a finite number of magnitude at most {MAX_MOTION_VALUE:e})",
                    v.get_ref()
                ),
            )),
            None => Err(ctx.err(
                m.kind.span(),
                &format!("{path}.{k}"),
                format!("missing (kind \"{kname}\" needs: {})", allowed.join(", ")),
            )),
        }
    };
    let positive = |v: &Option<Spanned<f64>>, k: &str| -> Result<f64, SceneError> {
        let x = need(v, k)?;
        if x > 0.0 {
            Ok(x)
        } else {
            let span = v.as_ref().map(Spanned::span).unwrap_or(0..0);
            Err(ctx.err(
                span,
                &format!("{path}.{k}"),
                format!("{x} s (expected a positive duration)"),
            ))
        }
    };
    // The accelerate–cruise–decelerate timing of kinds trapezoid and line_ik.
    let trapezoid = |e0: f64, e1: f64| -> Result<Trapezoid, SceneError> {
        let t0 = match &m.t0 {
            Some(_) => need(&m.t0, "t0")?,
            None => 0.0,
        };
        let t_acc = positive(&m.t_acc, "t_acc")?;
        let t_dec = positive(&m.t_dec, "t_dec")?;
        let duration = positive(&m.duration, "duration")?;
        if t_acc + t_dec > duration * (1.0 + 1e-12) {
            let span = m.duration.as_ref().map(Spanned::span).unwrap_or(0..0);
            return Err(ctx.err(
                span,
                &format!("{path}.duration"),
                format!(
                    "{duration} s (expected ≥ t_acc + t_dec = {} s)",
                    t_acc + t_dec
                ),
            ));
        }
        let shape = match m.shape.as_ref().map(|s| *s.get_ref()) {
            Some(ShapeChoice::Constant) => AccelShape::Constant,
            _ => AccelShape::Smooth,
        };
        Ok(Trapezoid {
            e0,
            e1,
            t0,
            t_acc,
            t_dec,
            duration,
            shape,
        })
    };
    Ok(match kind {
        MotionKind::Spinup => Trajectory::SpinUp(SpinUp {
            omega: need(&m.omega, "omega")?,
            t_ramp: positive(&m.t_ramp, "T")?,
        }),
        MotionKind::Poly => {
            let (t0, t1) = (need(&m.t0, "t0")?, need(&m.t1, "t1")?);
            if t1 <= t0 {
                let span = m.t1.as_ref().map(Spanned::span).unwrap_or(0..0);
                return Err(ctx.err(
                    span,
                    &format!("{path}.t1"),
                    format!("t1 = {t1} s (expected t1 > t0 = {t0} s)"),
                ));
            }
            Trajectory::Quintic(Quintic {
                e0: need(&m.e0, "e0")?,
                e1: need(&m.e1, "e1")?,
                t0,
                t1,
            })
        }
        MotionKind::Trapezoid => {
            Trajectory::Trapezoid(trapezoid(need(&m.e0, "e0")?, need(&m.e1, "e1")?)?)
        }
        MotionKind::LineIk => {
            let point = |v: &Option<Spanned<Vec<f64>>>, k: &str| -> Result<[f64; 3], SceneError> {
                match v {
                    Some(v) => match v.get_ref().as_slice() {
                        &[x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => {
                            Ok([x, y, z])
                        }
                        other => Err(ctx.err(
                            v.span(),
                            &format!("{path}.{k}"),
                            format!("{other:?} (expected a point [x, y, z] [m] of finite numbers)"),
                        )),
                    },
                    None => Err(ctx.err(
                        m.kind.span(),
                        &format!("{path}.{k}"),
                        format!("missing (kind \"{kname}\" needs: {})", allowed.join(", ")),
                    )),
                }
            };
            let (from, to) = (point(&m.from, "from")?, point(&m.to, "to")?);
            let link = need(&m.link, "link")?;
            let span = |v: &Option<Spanned<f64>>| v.as_ref().map(Spanned::span).unwrap_or(0..0);
            if link <= 0.0 {
                return Err(ctx.err(
                    span(&m.link),
                    &format!("{path}.link"),
                    format!("{link} m (expected a positive link length)"),
                ));
            }
            let Some(angle) = &m.angle else {
                return Err(ctx.err(
                    m.kind.span(),
                    &format!("{path}.angle"),
                    "missing (expected \"yaw\", \"elevation\" or \"elbow\")",
                ));
            };
            let angle = match angle.get_ref() {
                AngleChoice::Yaw => IkAngle::Yaw,
                AngleChoice::Elevation => IkAngle::Elevation,
                AngleChoice::Elbow => IkAngle::Elbow,
            };
            let len = (0..3)
                .map(|i| (to[i] - from[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            let ik = LineIk {
                from,
                to,
                link,
                angle,
                path: trapezoid(0.0, len)?,
            };
            ik.check_reachable().map_err(|e| {
                ctx.err(
                    m.to.as_ref().map(Spanned::span).unwrap_or(0..0),
                    &format!("{path}.to"),
                    e,
                )
            })?;
            Trajectory::LineIk(ik)
        }
        MotionKind::Table => {
            let Some(file) = &m.file else {
                return Err(ctx.err(
                    m.kind.span(),
                    &format!("{path}.file"),
                    "missing (kind \"table\" needs: file, a CSV with columns t, e)",
                ));
            };
            let full = ctx.scene.resolve(file.get_ref());
            let table = Table::from_csv(&full)
                .map_err(|e| ctx.err(file.span(), &format!("{path}.file"), e.to_string()))?;
            Trajectory::Table(table)
        }
    })
}

/// Deserialize the scene; a TOML/serde error gets the full path of its field
/// (`links[0].EI`), found from the error's line and the table headers above it.
fn parse(scene: &Scene) -> Result<FileSpec, SceneError> {
    scene.parse::<FileSpec>().map_err(|mut e| {
        if let Some(line) = e.line {
            let (table, key) = locate(&scene.text, line);
            let named = e.field.clone();
            let leaf = if e.message.starts_with("unknown field")
                || e.message.starts_with("missing field")
            {
                named.or(key)
            } else {
                key.or(named)
            };
            e.field = match (table, leaf) {
                (Some(t), Some(k)) => Some(format!("{t}.{k}")),
                (Some(t), None) => Some(t),
                (None, k) => k,
            };
        }
        e
    })
}

/// The table path (`links[0]`, `simulation`) in force at 1-based `line` of
/// `text` and the key assigned on that line, if any.
fn locate(text: &str, line: usize) -> (Option<String>, Option<String>) {
    let mut counts: HashMap<String, usize> = HashMap::new();
    let mut table = None;
    let mut key = None;
    for (i, raw) in text.lines().enumerate().take(line) {
        let l = raw.trim();
        if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
            let name = name.trim().to_string();
            let c = counts.entry(name.clone()).or_insert(0);
            table = Some(format!("{name}[{c}]"));
            *c += 1;
        } else if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
            table = Some(name.trim().to_string());
        } else if i + 1 == line {
            key = l
                .split_once('=')
                .map(|(k, _)| k.trim().trim_matches('"').to_string())
                .filter(|k| !k.is_empty() && !k.starts_with('#'));
        }
    }
    (table, key)
}

/// Files (relative to the scene's directory) a mechanism scene reads: the
/// tables of `kind = "table"` motions.
pub fn resource_files(scene: &Scene) -> Result<Vec<String>, SceneError> {
    let spec = parse(scene)?;
    Ok(spec
        .motions
        .iter()
        .filter_map(|m| m.file.as_ref().map(|f| f.get_ref().clone()))
        .collect())
}

/// Read a mechanism scene and build its [`Mechanism`], applying `overrides`.
///
/// Contract: every error names the scene file, the line (when the offending
/// text can be located) and the field (e.g. `hinges[0].nodes`).
pub fn load(scene: &Scene, overrides: &Overrides) -> Result<MechanismScene, SceneError> {
    let spec = parse(scene)?;
    let space = spec
        .model
        .space
        .as_ref()
        .map(|s| *s.get_ref())
        .unwrap_or_default();
    let mut ctx = Ctx {
        scene,
        space,
        nodes: HashMap::new(),
        motions: HashMap::new(),
        origin: HashMap::new(),
    };
    if *spec.plant.kind.get_ref() != PlantKind::Mechanism {
        return Err(ctx.err(
            spec.plant.kind.span(),
            "plant.kind",
            "expected \"mechanism\"",
        ));
    }
    let name = spec.plant.name.clone().unwrap_or_else(|| {
        Path::new(&scene.path)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "mechanism".to_string())
    });

    // Motions.
    let mut motions = Vec::new();
    for (i, m) in spec.motions.iter().enumerate() {
        let path = format!("motions[{i}]");
        let t = Arc::new(motion(&ctx, &path, m)?);
        let key = m.name.get_ref().clone();
        if ctx.motions.insert(key.clone(), t.clone()).is_some() {
            return Err(ctx.err(
                m.name.span(),
                &format!("{path}.name"),
                format!("motion `{key}` is defined twice (expected unique names)"),
            ));
        }
        motions.push((key, t));
    }

    let mut b = MechanismBuilder::new();
    if let Some(g) = &spec.model.gravity {
        b.gravity_3d(ctx.vector(g, "model.gravity", MAX_MAGNITUDE, "m/s²")?);
    }
    b.mass_model(overrides.mass.unwrap_or(spec.model.mass.into()));

    // Nodes.
    if spec.nodes.is_empty() {
        return Err(ctx.err(0..0, "nodes", "no [[nodes]] (expected at least one)"));
    }
    for (i, n) in spec.nodes.iter().enumerate() {
        let path = format!("nodes[{i}]");
        let key = n.name.get_ref().clone();
        let position = ctx.vector(&n.position, &format!("{path}.position"), MAX_POSITION, "m")?;
        let orientation = match space {
            Space::Planar => {
                if let Some(l) = &n.lambda {
                    return Err(ctx.spatial_only(l.span(), &format!("{path}.lambda")));
                }
                NodeOrientation::Angle(ctx.finite(
                    &n.angle,
                    &format!("{path}.angle"),
                    1e3,
                    "rad",
                )?)
            }
            Space::Spatial => {
                if let Some(a) = &n.angle {
                    return Err(ctx.planar_only(a.span(), &format!("{path}.angle")));
                }
                match &n.lambda {
                    None => NodeOrientation::Euler([1.0, 0.0, 0.0, 0.0]),
                    Some(l) => match l.get_ref().as_slice() {
                        &[a, b, c, d]
                            if [a, b, c, d].iter().all(|v| v.is_finite())
                                && a * a + b * b + c * c + d * d > 0.0 =>
                        {
                            NodeOrientation::Euler([a, b, c, d])
                        }
                        x => {
                            return Err(ctx.err(
                                l.span(),
                                &format!("{path}.lambda"),
                                format!("{x:?} (expected 4 finite Euler parameters, not all 0)"),
                            ))
                        }
                    },
                }
            }
        };
        let no_fix: &[Coord] = &[];
        let fixed: &[Coord] = n
            .fixed
            .as_ref()
            .map(|f| f.get_ref().as_slice())
            .unwrap_or(no_fix);
        for c in fixed {
            let ok = match space {
                Space::Planar => matches!(c, Coord::X | Coord::Y | Coord::Phi),
                Space::Spatial => matches!(c, Coord::X | Coord::Y | Coord::Z | Coord::Rotation),
            };
            if !ok {
                let field = format!("{path}.fixed");
                let span = n.fixed.as_ref().map(Spanned::span).unwrap_or(0..0);
                return Err(match space {
                    Space::Planar => ctx.spatial_only(span, &field),
                    Space::Spatial => ctx.err(
                        span,
                        &field,
                        format!(
                            "`{}` is planar-only (a spatial node fixes x, y, z and rotation)",
                            c.name()
                        ),
                    ),
                });
            }
        }
        if ctx.nodes.contains_key(&key) {
            return Err(ctx.err(
                n.name.span(),
                &format!("{path}.name"),
                format!("node `{key}` is defined twice (expected unique names)"),
            ));
        }
        let id = add_node(&mut b, &key, position, orientation);
        if !fixed.is_empty() {
            let has = |c| fixed.contains(&c);
            match space {
                Space::Planar => b.fix(id, has(Coord::X), has(Coord::Y), has(Coord::Phi)),
                Space::Spatial => {
                    let r = has(Coord::Rotation);
                    b.fix_coords(
                        id,
                        &[has(Coord::X), has(Coord::Y), has(Coord::Z), r, r, r, r],
                    )
                }
            }
        }
        ctx.nodes.insert(key, (id, position, orientation));
    }

    // Actuators: hinge name → (index, nominal motion).
    let mut actuated: HashMap<String, Actuation> = HashMap::new();
    for (i, a) in spec.actuators.iter().enumerate() {
        let path = format!("actuators[{i}]");
        let nominal = match &a.motion {
            Some(m) => Some(ctx.motion(m, &format!("{path}.motion"))?),
            None => None,
        };
        let key = a.hinge.get_ref().clone();
        if actuated
            .insert(key.clone(), (i, nominal, a.hinge.span()))
            .is_some()
        {
            return Err(ctx.err(
                a.hinge.span(),
                &format!("{path}.hinge"),
                format!("hinge `{key}` has two actuators (expected one)"),
            ));
        }
    }

    // Links: chains of beams with generated intermediate nodes; the DOF
    // count (flexible deformations and joint hinges) is checked before the
    // mechanism is built.
    let (mut elements, mut dofs) = (0usize, 0usize);
    for h in &spec.hinges {
        if matches!(h.class.get_ref(), HingeClass::Joint | HingeClass::Flexible) {
            dofs += 1;
        }
    }
    for (i, l) in spec.links.iter().enumerate() {
        let path = format!("links[{i}]");
        let lname = l.name.get_ref().clone();
        let p = ctx.node(&l.nodes[0], &format!("{path}.nodes"))?;
        let q = ctx.node(&l.nodes[1], &format!("{path}.nodes"))?;
        let (_, xp, orient_p) = ctx.nodes[l.nodes[0].get_ref().as_str()];
        let (_, xq, _) = ctx.nodes[l.nodes[1].get_ref().as_str()];
        let n = match (overrides.elements, &l.elements) {
            (Some(n), _) => n as i64,
            (None, Some(e)) => *e.get_ref(),
            (None, None) => 1,
        };
        if n < 1 {
            let span = l.elements.as_ref().map(Spanned::span).unwrap_or(0..0);
            return Err(ctx.err(
                span,
                &format!("{path}.elements"),
                format!("{n} (expected at least 1 element)"),
            ));
        }
        let span = l.elements.as_ref().map_or(l.name.span(), Spanned::span);
        let via = if overrides.elements.is_some() {
            " (set by --elements)"
        } else {
            ""
        };
        if n as u64 > (MAX_ELEMENTS - elements) as u64 {
            return Err(ctx.err(
                span,
                &format!("{path}.elements"),
                format!(
                    "{n}{via}: more than {MAX_ELEMENTS} beam elements in the scene (the limit)"
                ),
            ));
        }
        let n = n as usize;
        let element = l.spec(&ctx, &path)?;
        let classes = l.classes(&ctx, &path)?;
        elements += n;
        dofs += n * flexible_count(&classes);
        if dofs > MAX_DOFS {
            return Err(ctx.err(
                span,
                &format!("{path}.elements"),
                format!(
                    "{n}{via}: the mechanism would have {dofs} or more degrees of freedom, more than the limit of {MAX_DOFS} (dense linear algebra)"
                ),
            ));
        }
        let mut prev = p;
        for k in 1..=n {
            let next = if k == n {
                q
            } else {
                let s = k as f64 / n as f64;
                let nname = format!("{lname}.{k}");
                if ctx.nodes.contains_key(&nname) {
                    return Err(ctx.err(
                        l.name.span(),
                        &format!("{path}.name"),
                        format!("generated node `{nname}` clashes with a [[nodes]] name"),
                    ));
                }
                let pos: [f64; 3] = std::array::from_fn(|c| xp[c] + s * (xq[c] - xp[c]));
                let id = add_node(&mut b, &nname, pos, orient_p);
                ctx.nodes.insert(nname, (id, pos, orient_p));
                id
            };
            let ename = format!("{lname}/{k}");
            ctx.origin
                .insert(ename.clone(), (path.clone(), l.name.span()));
            b.element(&ename, element.clone(), &[prev, next], classes.clone());
            prev = next;
        }
    }

    // Single beams.
    for (i, bs) in spec.beams.iter().enumerate() {
        let path = format!("beams[{i}]");
        let p = ctx.node(&bs.nodes[0], &format!("{path}.nodes"))?;
        let q = ctx.node(&bs.nodes[1], &format!("{path}.nodes"))?;
        if let Some(e) = &bs.elements {
            return Err(ctx.err(
                e.span(),
                &format!("{path}.elements"),
                "a [[beams]] entry is one element (use [[links]] for a chain)",
            ));
        }
        let element = bs.spec(&ctx, &path)?;
        let classes = bs.classes(&ctx, &path)?;
        elements += 1;
        dofs += flexible_count(&classes);
        if elements > MAX_ELEMENTS || dofs > MAX_DOFS {
            return Err(ctx.err(
                bs.name.span(),
                &path,
                format!("the mechanism would have {elements} beam elements and {dofs} or more degrees of freedom, more than the limits {MAX_ELEMENTS} and {MAX_DOFS}"),
            ));
        }
        let ename = bs.name.get_ref().clone();
        ctx.origin
            .insert(ename.clone(), (path.clone(), bs.name.span()));
        b.element(&ename, element, &[p, q], classes);
    }

    // Hinges.
    let mut joints = Vec::new();
    for (i, h) in spec.hinges.iter().enumerate() {
        let path = format!("hinges[{i}]");
        let hname = h.name.get_ref().clone();
        let p = ctx.node(&h.nodes[0], &format!("{path}.nodes"))?;
        let q = ctx.node(&h.nodes[1], &format!("{path}.nodes"))?;
        if p == q {
            return Err(ctx.err(
                h.nodes[1].span(),
                &format!("{path}.nodes"),
                format!(
                    "hinge `{hname}` joins node `{}` to itself (expected two different, coincident nodes)",
                    h.nodes[0].get_ref()
                ),
            ));
        }
        let class = *h.class.get_ref();
        let motion = match &h.motion {
            Some(m) => Some(ctx.motion(m, &format!("{path}.motion"))?),
            None => None,
        };
        let act = actuated.remove(&hname);
        if act.is_some() && class != HingeClass::Joint {
            return Err(ctx.err(
                h.class.span(),
                &format!("{path}.class"),
                "an actuated hinge must have class = \"joint\"",
            ));
        }
        let (def, drive) = match class {
            HingeClass::Rigid | HingeClass::Flexible => {
                if let Some(m) = &h.motion {
                    return Err(ctx.err(
                        m.span(),
                        &format!("{path}.motion"),
                        "only prescribed and joint hinges take a motion",
                    ));
                }
                let def = if class == HingeClass::Rigid {
                    DefClass::Rigid
                } else {
                    DefClass::Flexible
                };
                (def, None)
            }
            HingeClass::Prescribed => {
                let Some(m) = motion else {
                    return Err(ctx.err(
                        h.class.span(),
                        &format!("{path}.motion"),
                        "missing: a prescribed hinge needs `motion` (a [[motions]] name)",
                    ));
                };
                (
                    DefClass::Prescribed(m.clone() as Arc<dyn super::model::Motion>),
                    Some(JointDrive::Prescribed(m)),
                )
            }
            HingeClass::Joint => match act {
                Some((a, nominal, span)) => {
                    if nominal.is_some() && motion.is_some() {
                        return Err(ctx.err(
                            span,
                            &format!("actuators[{a}].motion"),
                            format!("hinge `{hname}` already has a motion"),
                        ));
                    }
                    (
                        DefClass::Joint { actuator: Some(a) },
                        Some(JointDrive::Actuated {
                            actuator: a,
                            nominal: nominal.or(motion),
                        }),
                    )
                }
                None => (
                    DefClass::Joint { actuator: None },
                    Some(JointDrive::Passive),
                ),
            },
        };
        ctx.origin
            .insert(hname.clone(), (path.clone(), h.name.span()));
        let id = match (space, &h.axis) {
            (Space::Planar, None) => b.hinge(&hname, p, q, def),
            (Space::Planar, Some(a)) => {
                return Err(ctx.spatial_only(a.span(), &format!("{path}.axis")))
            }
            (Space::Spatial, Some(a)) => {
                let axis = ctx.vector3(a, &format!("{path}.axis"), "")?;
                if axis.iter().map(|v| v * v).sum::<f64>() == 0.0 {
                    return Err(ctx.err(
                        a.span(),
                        &format!("{path}.axis"),
                        "a zero axis (expected a direction)",
                    ));
                }
                b.spatial_hinge(&hname, p, q, axis, def)
            }
            (Space::Spatial, None) => {
                return Err(ctx.err(
                    h.name.span(),
                    &format!("{path}.axis"),
                    "missing (a spatial hinge needs its rotation axis [x, y, z])",
                ))
            }
        };
        let k = match &h.stiffness {
            Some(v) => ctx.number(v, &format!("{path}.stiffness"), false, "N m/rad")?,
            None => 0.0,
        };
        let c = match &h.damping {
            Some(v) => ctx.number(v, &format!("{path}.damping"), false, "N m s/rad")?,
            None => 0.0,
        };
        if class == HingeClass::Flexible && k == 0.0 {
            return Err(ctx.err(
                h.class.span(),
                &format!("{path}.stiffness"),
                "missing: a flexible hinge needs a positive `stiffness` [N m/rad]",
            ));
        }
        if k > 0.0 || c > 0.0 {
            b.hinge_spring(id, k, c);
        }
        if let Some(a) = &h.initial_angle {
            if space == Space::Planar {
                return Err(ctx.spatial_only(a.span(), &format!("{path}.initial_angle")));
            }
            let field = format!("{path}.initial_angle");
            b.hinge_initial_angle(id, ctx.finite(&h.initial_angle, &field, 1e3, "rad")?);
        }
        if let Some(drive) = drive {
            joints.push(Joint {
                name: hname,
                element: id,
                drive,
            });
        }
    }
    if let Some((hinge, (a, _, span))) = actuated.into_iter().next() {
        return Err(ctx.err(
            span,
            &format!("actuators[{a}].hinge"),
            format!("unknown hinge `{hinge}` (expected a [[hinges]] name)"),
        ));
    }

    for (i, m) in spec.masses.iter().enumerate() {
        let path = format!("masses[{i}]");
        let n = ctx.node(&m.node, &format!("{path}.node"))?;
        let mass = ctx.optional(&m.m, &format!("{path}.m"), "kg")?;
        ctx.origin.insert(
            format!("point mass at node `{}`", m.node.get_ref()),
            (path.clone(), m.node.span()),
        );
        let field = format!("{path}.J");
        match (space, &m.j) {
            (_, None) => b.point_mass(n, mass, 0.0),
            (Space::Planar, Some(j)) => match j.get_ref() {
                toml::Value::Float(x) => b.point_mass(
                    n,
                    mass,
                    ctx.number(&Spanned::new(j.span(), *x), &field, false, "kg m²")?,
                ),
                toml::Value::Integer(x) => b.point_mass(
                    n,
                    mass,
                    ctx.number(&Spanned::new(j.span(), *x as f64), &field, false, "kg m²")?,
                ),
                _ => return Err(ctx.spatial_only(j.span(), &field)),
            },
            (Space::Spatial, Some(j)) => {
                let t = inertia_tensor(j.get_ref())
                    .filter(|t| t.iter().flatten().all(|v| v.abs() <= MAX_MAGNITUDE))
                    .ok_or_else(|| {
                        ctx.err(
                            j.span(),
                            &field,
                            "expected principal moments [Jx, Jy, Jz] or a symmetric 3×3 tensor \
                         [kg m²] (a number is the planar form)",
                        )
                    })?;
                b.point_mass(n, mass, 0.0);
                b.point_inertia(n, t);
            }
        }
    }
    for (i, l) in spec.loads.iter().enumerate() {
        let path = format!("loads[{i}]");
        let n = ctx.node(&l.node, &format!("{path}.node"))?;
        let force = match &l.force {
            Some(f) => ctx.vector(f, &format!("{path}.force"), MAX_MAGNITUDE, "N")?,
            None => [0.0; 3],
        };
        let moment = match (space, &l.moment) {
            (_, None) => [0.0; 3],
            (Space::Planar, Some(m)) => {
                match number_value(m.get_ref()).filter(|v| v.abs() <= MAX_MAGNITUDE) {
                    Some(mz) => [0.0, 0.0, mz],
                    None => {
                        return Err(ctx.err(
                            m.span(),
                            &format!("{path}.moment"),
                            "expected a number mz [N m]",
                        ))
                    }
                }
            }
            (Space::Spatial, Some(m)) => match vector_value(m.get_ref())
                .filter(|v| v.iter().all(|c| c.abs() <= MAX_MAGNITUDE))
            {
                Some(v) => v,
                None => {
                    return Err(ctx.err(
                        m.span(),
                        &format!("{path}.moment"),
                        "expected a moment [mx, my, mz] [N m] (a number is the planar form)",
                    ))
                }
            },
        };
        ctx.origin.insert(
            format!("load on node `{}`", l.node.get_ref()),
            (path, l.node.span()),
        );
        b.load_3d(n, force, moment);
    }
    for (i, o) in spec.outputs.iter().enumerate() {
        let n = ctx.node(&o.node, &format!("outputs[{i}].node"))?;
        // (not in `origin`: an output may share its name with a hinge or a
        // beam, whose errors must stay at their own entries)
        b.output(o.name.get_ref(), n);
    }

    let sim = &spec.simulation;
    let simulation = Simulation {
        t_end: ctx.number(&sim.t_end, "simulation.t_end", true, "s")?,
        step: ctx.number(&sim.step, "simulation.step", true, "s")?,
        rho_inf: ctx.number(&sim.rho_inf, "simulation.rho_inf", false, "")?,
        max_step: match &sim.max_step {
            Some(m) => ctx.number(m, "simulation.max_step", true, "s")?,
            None => ctx.number(&sim.step, "simulation.step", true, "s")?,
        },
        start: match &sim.start {
            None => Start::Static,
            Some(s) => match s.get_ref().as_str() {
                "static" => Start::Static,
                "static_free" => Start::StaticFree,
                "undeformed" => Start::Undeformed,
                other => {
                    return Err(ctx.err(
                        s.span(),
                        "simulation.start",
                        format!(
                            "`{other}` (expected \"static\", \"static_free\" or \"undeformed\")"
                        ),
                    ))
                }
            },
        },
    };
    if simulation.rho_inf > 1.0 {
        return Err(ctx.err(
            sim.rho_inf.span(),
            "simulation.rho_inf",
            format!("{} (expected 0 ≤ rho_inf ≤ 1)", simulation.rho_inf),
        ));
    }

    let mechanism = b.build().map_err(|e| model_error(&ctx, e))?;
    Ok(MechanismScene {
        name,
        description: spec.plant.description.clone().unwrap_or_default(),
        mechanism,
        simulation,
        joints,
        motions,
    })
}

/// A scene node of the scene's space: planar (angle) or spatial rigid (λ).
fn add_node(b: &mut MechanismBuilder, name: &str, r: [f64; 3], o: NodeOrientation) -> NodeId {
    match o {
        NodeOrientation::Angle(phi) => b.node(name, r[0], r[1], phi),
        NodeOrientation::Euler(l) => b.rigid_node(name, r, l),
    }
}

/// A finite TOML number (integer or float).
fn number_value(v: &toml::Value) -> Option<f64> {
    let x = match v {
        toml::Value::Float(x) => *x,
        toml::Value::Integer(i) => *i as f64,
        _ => return None,
    };
    x.is_finite().then_some(x)
}

/// A TOML array of three finite numbers.
fn vector_value(v: &toml::Value) -> Option<[f64; 3]> {
    match v.as_array()?.as_slice() {
        [a, b, c] => Some([number_value(a)?, number_value(b)?, number_value(c)?]),
        _ => None,
    }
}

/// An inertia tensor from principal moments [Jx, Jy, Jz] or a symmetric
/// 3×3 array, all finite.
fn inertia_tensor(v: &toml::Value) -> Option<[[f64; 3]; 3]> {
    if let Some(d) = vector_value(v) {
        return Some([[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]]);
    }
    let rows = v.as_array()?;
    if rows.len() != 3 {
        return None;
    }
    let mut j = [[0.0; 3]; 3];
    for (r, row) in rows.iter().enumerate() {
        j[r] = vector_value(row)?;
    }
    let symmetric = (0..3).all(|r| (0..3).all(|c| j[r][c] == j[c][r]));
    symmetric.then_some(j)
}

/// Number of flexible deformations among a beam's classes.
fn flexible_count(classes: &[DefClass]) -> usize {
    classes
        .iter()
        .filter(|c| matches!(c, DefClass::Flexible))
        .count()
}

/// A builder error as a scene error, located at the entry it came from.
fn model_error(ctx: &Ctx, e: ModelError) -> SceneError {
    let message = e.to_string();
    let element = match &e {
        ModelError::ZeroLength { element, .. }
        | ModelError::HingeNotCoincident { element, .. }
        | ModelError::BadProperty { element, .. }
        | ModelError::NodeKind { element, .. } => Some(element.clone()),
        ModelError::DuplicateName { name, .. } => Some(name.clone()),
        _ => None,
    };
    if let Some((path, span)) = element.and_then(|el| ctx.origin.get(&el).cloned()) {
        return ctx.err(span, &path, message);
    }
    let field = match e {
        ModelError::CountMismatch { .. } => "nodes.fixed",
        ModelError::Actuators { .. } => "actuators",
        _ => "nodes",
    };
    ctx.err(0..0, field, message)
}
