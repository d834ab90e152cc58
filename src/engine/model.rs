//! The immutable mechanism model and its builder.
//!
//! Nodes carry three coordinates (x [m], y [m], φ [rad]); the global
//! coordinate vector concatenates them node by node (node k: `3k..3k+3`).
//! Every coordinate is fixed or free. Elements see only their `coords` index
//! list. Every element deformation has a class ([`DefClass`]); the DOFs q are
//! the `Joint` deformations (first, in element order) followed by the
//! `Flexible` ones (in element order).
//!
//! [`MechanismBuilder::build`] checks the SPACAR minimal-coordinate condition:
//! the number of free coordinates equals the number of deformations (rigid +
//! prescribed + DOF), so the kinematics x = F(q, e_p) is a square Newton solve.

use std::fmt;
use std::sync::Arc;

use super::element::{ElementKind, ElementModel, PlanarBeam, PlanarHinge, MAX_COORDS};

/// A prescribed or nominal joint motion: value, rate, acceleration at t.
pub trait Motion: Send + Sync {
    fn eval(&self, t: f64) -> [f64; 3];
}

/// A node, by index in creation order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(pub usize);

/// An element, by index in creation order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ElementId(pub usize);

/// Cross-section properties of a planar beam.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamProps {
    /// Axial stiffness EA [N].
    pub ea: f64,
    /// Bending stiffness EI [N m²].
    pub ei: f64,
    /// Mass per length ρA [kg/m].
    pub rho_a: f64,
    /// Rotary inertia per length ρI [kg m] (0: none).
    pub rho_i: f64,
    /// Stiffness-proportional deformation damping β_d [s]: S_d = β_d S.
    pub damping: f64,
}

impl BeamProps {
    /// EA [N], EI [N m²], ρA [kg/m]; no rotary inertia, no damping.
    pub fn new(ea: f64, ei: f64, rho_a: f64) -> Self {
        BeamProps {
            ea,
            ei,
            rho_a,
            rho_i: 0.0,
            damping: 0.0,
        }
    }
}

/// The class of one deformation.
#[derive(Clone)]
pub enum DefClass {
    /// A constraint: the deformation is held at 0.
    Rigid,
    /// A small elastic DOF with stress σ = S ε + S_d ε̇.
    Flexible,
    /// A large DOF; actuator `u[i]` does positive work u·ė.
    Joint { actuator: Option<usize> },
    /// The value e(t) is prescribed by a [`Motion`].
    Prescribed(Arc<dyn Motion>),
}

impl fmt::Debug for DefClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DefClass::Rigid => f.write_str("Rigid"),
            DefClass::Flexible => f.write_str("Flexible"),
            DefClass::Joint { actuator } => write!(f, "Joint {{ actuator: {actuator:?} }}"),
            DefClass::Prescribed(_) => f.write_str("Prescribed(..)"),
        }
    }
}

/// How beam mass is distributed on the nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MassModel {
    /// Linear-consistent translational mass (ρA l0/6)[[2I, I],[I, 2I]]; it
    /// converges to the same answers as the cubic consistent mass of
    /// method.md §3.4 (spin-up: 4/8/16 elements 0.5782/0.5749/0.5741 m).
    #[default]
    Consistent,
    /// ρA l0/2 per node (spin-up: 0.6010/0.5807/0.5755 m).
    Lumped,
    /// Configuration-dependent consistent mass of method.md §3.4: centre
    /// line r(ξ) = x_p + ξ**l** − (g_p N1(ξ) + g_q N2(ξ)) **l**⊥ with the cubic
    /// Hermite shapes N1 = ξ − 2ξ² + ξ³, N2 = −ξ² + ξ³ and g = **e**_y·**l**/l
    /// (so g_p = ε2/l0, g_q = −ε3/l0), integrated by 4-point Gauss (exact);
    /// inertia forces ρA l0 Σ w Jᵀ r̈ including convective terms. Needed for
    /// accurate higher bending frequencies on coarse meshes.
    Cubic,
}

/// The stored class of a deformation (prescribed motions by index).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DefKind {
    Rigid,
    Flexible,
    Joint { actuator: Option<usize> },
    Prescribed { motion: usize },
}

/// One deformation of the mechanism.
#[derive(Clone, Debug, PartialEq)]
pub struct Deformation {
    pub element: ElementId,
    /// Index within the element (0-based).
    pub local: usize,
    pub kind: DefKind,
    /// Position in q if a DOF.
    pub dof: Option<usize>,
}

/// What kind of DOF a q entry is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DofKind {
    Joint { actuator: Option<usize> },
    Flexible,
}

/// One generalised coordinate (DOF) q_k.
#[derive(Clone, Debug, PartialEq)]
pub struct Dof {
    /// `e[j]` for the j-th joint (1-based), `eps[k]` for the k-th flexible DOF.
    pub name: String,
    pub kind: DofKind,
    pub element: ElementId,
    pub local: usize,
    /// Global deformation index.
    pub deformation: usize,
}

/// An element of a built mechanism.
#[derive(Clone, Debug, PartialEq)]
pub struct ElementData {
    pub name: String,
    pub kind: ElementKind,
    /// Global coordinate indices of the element coordinates.
    pub coords: Vec<usize>,
    /// First global deformation index (its deformations are contiguous).
    pub def_start: usize,
    /// S (n_def² row-major) and S_d.
    pub stiffness: Vec<f64>,
    pub damping: Vec<f64>,
}

/// A named output point.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputPoint {
    pub name: String,
    pub node: NodeId,
}

/// The first joint (hinge whose rotation is a joint DOF or prescribed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointInfo {
    pub element: ElementId,
    pub p: NodeId,
    pub q: NodeId,
    pub deformation: usize,
    pub dof: Option<usize>,
    /// Index into the prescribed list if prescribed.
    pub prescribed: Option<usize>,
}

/// A model error: what was expected and what was found.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelError {
    UnknownNode {
        context: String,
        node: usize,
        nodes: usize,
    },
    DuplicateName {
        what: &'static str,
        name: String,
    },
    ZeroLength {
        element: String,
        length: f64,
    },
    HingeNotCoincident {
        element: String,
        distance: f64,
    },
    BadProperty {
        element: String,
        property: &'static str,
        value: f64,
    },
    CountMismatch {
        free: usize,
        rigid: usize,
        prescribed: usize,
        dofs: usize,
    },
    Actuators {
        message: String,
    },
    Empty,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::UnknownNode {
                context,
                node,
                nodes,
            } => write!(
                f,
                "{context}: node index {node} does not exist (expected < {nodes})"
            ),
            ModelError::DuplicateName { what, name } => {
                write!(
                    f,
                    "{what} name `{name}` is used twice (expected unique names)"
                )
            }
            ModelError::ZeroLength { element, length } => write!(
                f,
                "beam `{element}`: length {length:e} m (expected a positive length)"
            ),
            ModelError::HingeNotCoincident { element, distance } => write!(
                f,
                "hinge `{element}`: nodes are {distance:e} m apart (expected coincident nodes)"
            ),
            ModelError::BadProperty {
                element,
                property,
                value,
            } => write!(
                f,
                "element `{element}`: {property} = {value} (expected a finite, non-negative value)"
            ),
            ModelError::CountMismatch {
                free,
                rigid,
                prescribed,
                dofs,
            } => write!(
                f,
                "{free} free coordinates but {rigid} rigid + {prescribed} prescribed + {dofs} DOF \
                 deformations = {} (expected equal: a statically determinate tree; fix or free \
                 coordinates, or change deformation classes)",
                rigid + prescribed + dofs
            ),
            ModelError::Actuators { message } => write!(f, "actuators: {message}"),
            ModelError::Empty => f.write_str("the mechanism has no nodes (expected at least one)"),
        }
    }
}

impl std::error::Error for ModelError {}

struct PendingElement {
    name: String,
    beam: Option<BeamProps>,
    p: NodeId,
    q: NodeId,
    classes: [DefClass; 3],
    spring: f64,
    spring_damping: f64,
}

/// Builds a [`Mechanism`]; every misuse is reported by [`MechanismBuilder::build`].
pub struct MechanismBuilder {
    names: Vec<String>,
    x0: Vec<f64>,
    fixed: Vec<bool>,
    elements: Vec<PendingElement>,
    point_masses: Vec<(NodeId, f64, f64)>,
    loads: Vec<(NodeId, [f64; 3])>,
    fix_calls: Vec<(NodeId, [bool; 3])>,
    gravity: [f64; 3],
    mass_model: MassModel,
    outputs: Vec<OutputPoint>,
}

impl Default for MechanismBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl MechanismBuilder {
    pub fn new() -> Self {
        MechanismBuilder {
            names: Vec::new(),
            x0: Vec::new(),
            fixed: Vec::new(),
            elements: Vec::new(),
            point_masses: Vec::new(),
            loads: Vec::new(),
            fix_calls: Vec::new(),
            gravity: [0.0, 0.0, 0.0],
            mass_model: MassModel::Consistent,
            outputs: Vec::new(),
        }
    }

    /// A node at (x [m], y [m]) with angle φ [rad]; all coordinates free.
    pub fn node(&mut self, name: &str, x: f64, y: f64, phi: f64) -> NodeId {
        self.names.push(name.to_string());
        self.x0.extend_from_slice(&[x, y, phi]);
        self.fixed.extend_from_slice(&[false; 3]);
        NodeId(self.names.len() - 1)
    }

    /// Fix the chosen coordinates of a node (true = fixed).
    pub fn fix(&mut self, node: NodeId, x: bool, y: bool, phi: bool) {
        self.fix_calls.push((node, [x, y, phi]));
    }

    /// A planar beam from p to q with the classes of [ε1, ε2, ε3].
    pub fn beam(
        &mut self,
        name: &str,
        p: NodeId,
        q: NodeId,
        props: BeamProps,
        classes: [DefClass; 3],
    ) -> ElementId {
        self.elements.push(PendingElement {
            name: name.to_string(),
            beam: Some(props),
            p,
            q,
            classes,
            spring: 0.0,
            spring_damping: 0.0,
        });
        ElementId(self.elements.len() - 1)
    }

    /// A planar hinge between coincident nodes p and q; `class` is that of the
    /// relative rotation (the two positional deformations are rigid).
    pub fn hinge(&mut self, name: &str, p: NodeId, q: NodeId, class: DefClass) -> ElementId {
        self.elements.push(PendingElement {
            name: name.to_string(),
            beam: None,
            p,
            q,
            classes: [class, DefClass::Rigid, DefClass::Rigid],
            spring: 0.0,
            spring_damping: 0.0,
        });
        ElementId(self.elements.len() - 1)
    }

    /// Torsion spring k [N m/rad] and damper c [N m s/rad] on a hinge's
    /// relative rotation (ignored for beams).
    pub fn hinge_spring(&mut self, hinge: ElementId, k: f64, c: f64) {
        if let Some(e) = self.elements.get_mut(hinge.0) {
            e.spring = k;
            e.spring_damping = c;
        }
    }

    /// Point mass m [kg] and rotational inertia j [kg m²] at a node.
    pub fn point_mass(&mut self, node: NodeId, m: f64, j: f64) {
        self.point_masses.push((node, m, j));
    }

    /// Constant nodal load: force (fx, fy) [N], moment mz [N m].
    pub fn load(&mut self, node: NodeId, fx: f64, fy: f64, mz: f64) {
        self.loads.push((node, [fx, fy, mz]));
    }

    /// Gravity acceleration vector [m/s²], e.g. [0, −9.81].
    pub fn gravity(&mut self, g: [f64; 2]) {
        self.gravity = [g[0], g[1], 0.0];
    }

    pub fn mass_model(&mut self, m: MassModel) {
        self.mass_model = m;
    }

    /// A named output point at a node.
    pub fn output(&mut self, name: &str, node: NodeId) {
        self.outputs.push(OutputPoint {
            name: name.to_string(),
            node,
        });
    }

    fn check_node(&self, context: &str, n: NodeId) -> Result<(), ModelError> {
        if n.0 < self.names.len() {
            Ok(())
        } else {
            Err(ModelError::UnknownNode {
                context: context.to_string(),
                node: n.0,
                nodes: self.names.len(),
            })
        }
    }

    /// Check and freeze the model.
    pub fn build(self) -> Result<Mechanism, ModelError> {
        let nn = self.names.len();
        if nn == 0 {
            return Err(ModelError::Empty);
        }
        unique("node", &self.names)?;
        unique(
            "element",
            &self
                .elements
                .iter()
                .map(|e| e.name.clone())
                .collect::<Vec<_>>(),
        )?;
        unique(
            "output",
            &self
                .outputs
                .iter()
                .map(|o| o.name.clone())
                .collect::<Vec<_>>(),
        )?;
        let mut fixed = self.fixed.clone();
        for (n, f) in &self.fix_calls {
            self.check_node("fix", *n)?;
            for k in 0..3 {
                fixed[3 * n.0 + k] |= f[k];
            }
        }
        let nc = 3 * nn;
        let scale = self
            .x0
            .chunks(3)
            .map(|c| c[0].abs().max(c[1].abs()))
            .fold(1.0, f64::max);

        let mut elements = Vec::new();
        let mut defs = Vec::new();
        let mut motions: Vec<Arc<dyn Motion>> = Vec::new();
        let mut mass = vec![0.0; nc * nc];
        let mut force = vec![0.0; nc];
        let mut me = [0.0; MAX_COORDS * MAX_COORDS];
        let mut fe = [0.0; MAX_COORDS];
        for (ei, pe) in self.elements.iter().enumerate() {
            self.check_node(&format!("element `{}`", pe.name), pe.p)?;
            self.check_node(&format!("element `{}`", pe.name), pe.q)?;
            let xp = &self.x0[3 * pe.p.0..3 * pe.p.0 + 3];
            let xq = &self.x0[3 * pe.q.0..3 * pe.q.0 + 3];
            let dx = xq[0] - xp[0];
            let dy = xq[1] - xp[1];
            let len = (dx * dx + dy * dy).sqrt();
            let kind = match pe.beam {
                Some(props) => {
                    if len.is_nan() || len <= 1e-9 * scale {
                        return Err(ModelError::ZeroLength {
                            element: pe.name.clone(),
                            length: len,
                        });
                    }
                    for (name, v) in [
                        ("EA", props.ea),
                        ("EI", props.ei),
                        ("rhoA", props.rho_a),
                        ("rhoI", props.rho_i),
                        ("damping", props.damping),
                    ] {
                        if !(v.is_finite() && v >= 0.0) {
                            return Err(ModelError::BadProperty {
                                element: pe.name.clone(),
                                property: name,
                                value: v,
                            });
                        }
                    }
                    let alpha = dy.atan2(dx);
                    ElementKind::PlanarBeam(PlanarBeam {
                        l0: len,
                        psi_p: alpha - xp[2],
                        psi_q: alpha - xq[2],
                        props,
                    })
                }
                None => {
                    if len > 1e-9 * scale {
                        return Err(ModelError::HingeNotCoincident {
                            element: pe.name.clone(),
                            distance: len,
                        });
                    }
                    for (name, v) in [("spring", pe.spring), ("damping", pe.spring_damping)] {
                        if !(v.is_finite() && v >= 0.0) {
                            return Err(ModelError::BadProperty {
                                element: pe.name.clone(),
                                property: name,
                                value: v,
                            });
                        }
                    }
                    ElementKind::PlanarHinge(PlanarHinge {
                        dphi0: xq[2] - xp[2],
                        spring: pe.spring,
                        damping: pe.spring_damping,
                    })
                }
            };
            let coords: Vec<usize> = [pe.p, pe.q]
                .iter()
                .flat_map(|n| (0..3).map(move |k| 3 * n.0 + k))
                .collect();
            let nd = kind.n_defs();
            let ncl = kind.n_coords();
            let mut s = vec![0.0; nd * nd];
            let mut sd = vec![0.0; nd * nd];
            kind.stiffness(&mut s);
            kind.damping(&mut sd);
            kind.mass(self.mass_model, &mut me);
            if self.mass_model == MassModel::Cubic && matches!(kind, ElementKind::PlanarBeam(_)) {
                fe.fill(0.0);
            } else {
                kind.gravity_load(self.gravity, &mut fe);
            }
            for a in 0..ncl {
                force[coords[a]] += fe[a];
                for b in 0..ncl {
                    mass[coords[a] * nc + coords[b]] += me[a * ncl + b];
                }
            }
            let def_start = defs.len();
            for (local, class) in pe.classes.iter().enumerate().take(nd) {
                let kind = match class {
                    DefClass::Rigid => DefKind::Rigid,
                    DefClass::Flexible => DefKind::Flexible,
                    DefClass::Joint { actuator } => DefKind::Joint {
                        actuator: *actuator,
                    },
                    DefClass::Prescribed(m) => {
                        motions.push(m.clone());
                        DefKind::Prescribed {
                            motion: motions.len() - 1,
                        }
                    }
                };
                defs.push(Deformation {
                    element: ElementId(ei),
                    local,
                    kind,
                    dof: None,
                });
            }
            elements.push(ElementData {
                name: pe.name.clone(),
                kind,
                coords,
                def_start,
                stiffness: s,
                damping: sd,
            });
        }
        for (n, m, j) in &self.point_masses {
            self.check_node("point mass", *n)?;
            for (k, v) in [*m, *m, *j].iter().enumerate() {
                if !(v.is_finite() && *v >= 0.0) {
                    return Err(ModelError::BadProperty {
                        element: format!("point mass at node `{}`", self.names[n.0]),
                        property: if k < 2 { "m" } else { "j" },
                        value: *v,
                    });
                }
                let c = 3 * n.0 + k;
                mass[c * nc + c] += v;
            }
            force[3 * n.0] += m * self.gravity[0];
            force[3 * n.0 + 1] += m * self.gravity[1];
        }
        for (n, f) in &self.loads {
            self.check_node("load", *n)?;
            for k in 0..3 {
                force[3 * n.0 + k] += f[k];
            }
        }
        for o in &self.outputs {
            self.check_node(&format!("output `{}`", o.name), o.node)?;
        }

        // DOFs: joints first, then flexible deformations.
        let mut dofs = Vec::new();
        let (mut nj, mut nf) = (0, 0);
        for pass in 0..2 {
            for (di, d) in defs.iter_mut().enumerate() {
                let dk = match (pass, d.kind) {
                    (0, DefKind::Joint { actuator }) => {
                        nj += 1;
                        (DofKind::Joint { actuator }, format!("e[{nj}]"))
                    }
                    (1, DefKind::Flexible) => {
                        nf += 1;
                        (DofKind::Flexible, format!("eps[{nf}]"))
                    }
                    _ => continue,
                };
                d.dof = Some(dofs.len());
                dofs.push(Dof {
                    name: dk.1,
                    kind: dk.0,
                    element: d.element,
                    local: d.local,
                    deformation: di,
                });
            }
        }
        let free: Vec<usize> = (0..nc).filter(|&c| !fixed[c]).collect();
        let mut free_of = vec![None; nc];
        for (i, &c) in free.iter().enumerate() {
            free_of[c] = Some(i);
        }
        let rigid = defs.iter().filter(|d| d.kind == DefKind::Rigid).count();
        let prescribed: Vec<usize> = (0..defs.len())
            .filter(|&i| matches!(defs[i].kind, DefKind::Prescribed { .. }))
            .collect();
        if free.len() != defs.len() {
            return Err(ModelError::CountMismatch {
                free: free.len(),
                rigid,
                prescribed: prescribed.len(),
                dofs: dofs.len(),
            });
        }
        // actuators: indices 0..n, each used once
        let mut act: Vec<Option<usize>> = Vec::new();
        for (k, d) in dofs.iter().enumerate() {
            if let DofKind::Joint { actuator: Some(a) } = d.kind {
                if a >= act.len() {
                    act.resize(a + 1, None);
                }
                if act[a].is_some() {
                    return Err(ModelError::Actuators {
                        message: format!("actuator {a} drives two joints (expected one each)"),
                    });
                }
                act[a] = Some(k);
            }
        }
        let mut actuated = Vec::new();
        for (a, k) in act.iter().enumerate() {
            match k {
                Some(k) => actuated.push(*k),
                None => {
                    return Err(ModelError::Actuators {
                        message: format!(
                            "actuator {a} is unused (expected indices 0..{} without gaps)",
                            act.len()
                        ),
                    })
                }
            }
        }
        let first_joint = elements.iter().enumerate().find_map(|(ei, e)| {
            let ElementKind::PlanarHinge(_) = e.kind else {
                return None;
            };
            let d = &defs[e.def_start];
            let prescribed_idx = prescribed.iter().position(|&p| p == e.def_start);
            if d.dof.is_some() || prescribed_idx.is_some() {
                let pe = &self.elements[ei];
                Some(JointInfo {
                    element: ElementId(ei),
                    p: pe.p,
                    q: pe.q,
                    deformation: e.def_start,
                    dof: d.dof,
                    prescribed: prescribed_idx,
                })
            } else {
                None
            }
        });
        Ok(Mechanism {
            node_names: self.names,
            x0: self.x0,
            fixed,
            free,
            free_of,
            elements,
            defs,
            motions,
            dofs,
            prescribed,
            actuated,
            mass,
            force,
            outputs: self.outputs,
            mass_model: self.mass_model,
            gravity: self.gravity,
            first_joint,
        })
    }
}

fn unique(what: &'static str, names: &[String]) -> Result<(), ModelError> {
    let mut v: Vec<&String> = names.iter().collect();
    v.sort();
    for w in v.windows(2) {
        if w[0] == w[1] {
            return Err(ModelError::DuplicateName {
                what,
                name: w[0].clone(),
            });
        }
    }
    Ok(())
}

/// An immutable, checked mechanism.
#[derive(Clone)]
pub struct Mechanism {
    pub(crate) node_names: Vec<String>,
    pub(crate) x0: Vec<f64>,
    pub(crate) fixed: Vec<bool>,
    pub(crate) free: Vec<usize>,
    pub(crate) free_of: Vec<Option<usize>>,
    pub(crate) elements: Vec<ElementData>,
    pub(crate) defs: Vec<Deformation>,
    pub(crate) motions: Vec<Arc<dyn Motion>>,
    pub(crate) dofs: Vec<Dof>,
    /// Global deformation indices of the prescribed deformations.
    pub(crate) prescribed: Vec<usize>,
    /// DOF index driven by actuator a.
    pub(crate) actuated: Vec<usize>,
    /// Global mass matrix (n_coords², row-major), constant.
    pub(crate) mass: Vec<f64>,
    /// Constant nodal forces (gravity + loads) [N, N m].
    pub(crate) force: Vec<f64>,
    pub(crate) outputs: Vec<OutputPoint>,
    pub(crate) mass_model: MassModel,
    pub(crate) gravity: [f64; 3],
    pub(crate) first_joint: Option<JointInfo>,
}

impl fmt::Debug for Mechanism {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Mechanism")
            .field("nodes", &self.node_names.len())
            .field("elements", &self.elements.len())
            .field("dofs", &self.dofs.len())
            .finish()
    }
}

impl Mechanism {
    /// Number of global coordinates (3 per node).
    pub fn n_coords(&self) -> usize {
        self.x0.len()
    }
    /// Number of free coordinates (= number of deformations).
    pub fn n_free(&self) -> usize {
        self.free.len()
    }
    pub fn n_dofs(&self) -> usize {
        self.dofs.len()
    }
    pub fn dofs(&self) -> &[Dof] {
        &self.dofs
    }
    pub fn n_prescribed(&self) -> usize {
        self.prescribed.len()
    }
    pub fn n_actuators(&self) -> usize {
        self.actuated.len()
    }
    /// DOF index driven by each actuator (index = actuator number).
    pub fn actuated_joints(&self) -> &[usize] {
        &self.actuated
    }
    pub fn outputs(&self) -> &[OutputPoint] {
        &self.outputs
    }
    pub fn first_joint(&self) -> Option<JointInfo> {
        self.first_joint
    }
    pub fn deformations(&self) -> &[Deformation] {
        &self.defs
    }
    pub fn elements(&self) -> &[ElementData] {
        &self.elements
    }
    pub fn mass_model(&self) -> MassModel {
        self.mass_model
    }
    pub fn gravity(&self) -> [f64; 3] {
        self.gravity
    }
    /// Initial global coordinates.
    pub fn initial_coords(&self) -> &[f64] {
        &self.x0
    }
    /// Global coordinate indices [x, y, φ] of a node.
    pub fn node_coords(&self, node: NodeId) -> [usize; 3] {
        [3 * node.0, 3 * node.0 + 1, 3 * node.0 + 2]
    }
    pub fn node_name(&self, node: NodeId) -> Option<&str> {
        self.node_names.get(node.0).map(String::as_str)
    }
    pub fn node_id(&self, name: &str) -> Option<NodeId> {
        self.node_names.iter().position(|n| n == name).map(NodeId)
    }
    pub fn element_id(&self, name: &str) -> Option<ElementId> {
        self.elements
            .iter()
            .position(|e| e.name == name)
            .map(ElementId)
    }
    pub fn is_fixed(&self, coord: usize) -> bool {
        self.fixed[coord]
    }
    /// Position of a global coordinate in the free-coordinate vector.
    pub fn free_index(&self, coord: usize) -> Option<usize> {
        self.free_of.get(coord).copied().flatten()
    }
    /// The constant global mass matrix (n_coords², row-major).
    pub fn mass_matrix(&self) -> &[f64] {
        &self.mass
    }
    /// The constant nodal force vector (gravity + loads).
    pub fn force(&self) -> &[f64] {
        &self.force
    }
    /// Prescribed values, rates, accelerations at t (one per prescribed
    /// deformation) written into `out`.
    pub fn prescribed_motion(&self, t: f64, out: &mut [[f64; 3]]) {
        for (o, &d) in out.iter_mut().zip(&self.prescribed) {
            if let DefKind::Prescribed { motion } = self.defs[d].kind {
                *o = self.motions[motion].eval(t);
            }
        }
    }
}
