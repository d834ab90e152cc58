//! The immutable mechanism model and its builder.
//!
//! Every node has a [`NodeKind`] with its own coordinates (planar: x [m],
//! y [m], φ [rad]; spatial point: x, y, z [m]; spatial rigid: x, y, z [m],
//! Euler parameters λ0..λ3). The global coordinate vector concatenates them
//! node by node: node k owns `adr[k]..adr[k] + n_coords(kind[k])` (an address
//! array, as MuJoCo's). Every coordinate is fixed or free. Elements see only
//! their `coords` index list. Each node with free Euler parameters gets one
//! rigid normalisation pseudo-element ([`ElementKind::normalisation`]).
//! Elements answer every question about themselves ([`ElementModel`]): the
//! engine does not look at their kind.
//!
//! Every element deformation has a class ([`DefClass`]); the DOFs q are the
//! `Joint` deformations (first, in element order) followed by the `Flexible`
//! ones (in element order).
//!
//! [`MechanismBuilder::build`] checks the SPACAR minimal-coordinate condition:
//! the number of free coordinates equals the number of deformations (rigid +
//! prescribed + DOF), so the kinematics x = F(q, e_p) is a square Newton solve.

use std::fmt;
use std::sync::Arc;

use super::dense::LuOrdering;
use super::element::{ElementKind, ElementModel, ElementSpec, NodeView, MAX_COORDS};
use super::spatial::SpatialBeamProps;

/// A prescribed or nominal joint motion: value, rate, acceleration at t.
pub trait Motion: Send + Sync {
    fn eval(&self, t: f64) -> [f64; 3];
}

/// A node, by index in creation order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(pub usize);

/// What a node is: its coordinates and their meaning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NodeKind {
    /// x, y [m], φ [rad]: a point and an orientation in the x-y plane.
    Planar,
    /// x, y, z [m]: a point in space, without orientation.
    SpatialPoint,
    /// x, y, z [m], λ0..λ3 (Euler parameters, |λ| = 1): a point and an
    /// orientation in space.
    SpatialRigid,
}

impl NodeKind {
    /// Number of coordinates of a node of this kind.
    pub fn n_coords(self) -> usize {
        match self {
            NodeKind::Planar | NodeKind::SpatialPoint => 3,
            NodeKind::SpatialRigid => 7,
        }
    }
    /// Names of the coordinates (in coordinate order).
    pub fn coord_names(self) -> &'static [&'static str] {
        match self {
            NodeKind::Planar => &["x", "y", "phi"],
            NodeKind::SpatialPoint => &["x", "y", "z"],
            NodeKind::SpatialRigid => &["x", "y", "z", "lambda0", "lambda1", "lambda2", "lambda3"],
        }
    }
    /// Offsets of the position coordinates x, y, z within the node (planar
    /// nodes have no z: z ≡ 0).
    pub fn position_offsets(self) -> [Option<usize>; 3] {
        match self {
            NodeKind::Planar => [Some(0), Some(1), None],
            NodeKind::SpatialPoint | NodeKind::SpatialRigid => [Some(0), Some(1), Some(2)],
        }
    }
    /// Offset of the four Euler parameters λ0..λ3 within the node, if the
    /// node has them.
    pub fn euler_offset(self) -> Option<usize> {
        match self {
            NodeKind::SpatialRigid => Some(3),
            NodeKind::Planar | NodeKind::SpatialPoint => None,
        }
    }
    /// The scene/report name of the kind.
    pub fn name(self) -> &'static str {
        match self {
            NodeKind::Planar => "planar",
            NodeKind::SpatialPoint => "spatial point",
            NodeKind::SpatialRigid => "spatial rigid",
        }
    }
}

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
    /// The nodes it connects (p, q for two-node elements).
    pub nodes: Vec<NodeId>,
    /// Global coordinate indices of the element coordinates.
    pub coords: Vec<usize>,
    /// First global deformation index (its deformations are contiguous).
    pub def_start: usize,
    /// S (n_def² row-major) and S_d.
    pub stiffness: Vec<f64>,
    pub damping: Vec<f64>,
    /// The element has configuration-dependent masses under the model's
    /// mass model ([`ElementModel::has_configuration_mass`]).
    pub configuration_mass: bool,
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
    /// Unit rotation axis (global, initial configuration; planar: z).
    pub axis: [f64; 3],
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
    /// An element on a node of the wrong kind.
    NodeKind {
        element: String,
        node: String,
        found: NodeKind,
        expected: NodeKind,
    },
    /// A fix mask, load or point inertia that does not fit the node.
    NodeMismatch {
        context: String,
        message: String,
    },
    /// An element's own check failed (spatial elements).
    Element {
        element: String,
        message: String,
    },
    /// Something the engine cannot model yet.
    Unsupported {
        what: String,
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
            ModelError::NodeKind {
                element,
                node,
                found,
                expected,
            } => write!(
                f,
                "element `{element}`: node `{node}` is a {} node (expected a {} node)",
                found.name(),
                expected.name()
            ),
            ModelError::NodeMismatch { context, message } => write!(f, "{context}: {message}"),
            ModelError::Element { element, message } => write!(f, "element `{element}`: {message}"),
            ModelError::Unsupported { what } => write!(f, "{what}"),
            ModelError::Empty => f.write_str("the mechanism has no nodes (expected at least one)"),
        }
    }
}

impl std::error::Error for ModelError {}

struct PendingElement {
    name: String,
    spec: ElementSpec,
    nodes: Vec<NodeId>,
    classes: Vec<DefClass>,
}

/// A constant nodal load: force [N] and moment [N m], global 3-vectors.
#[derive(Clone, Copy, Debug)]
struct Load {
    node: NodeId,
    force: [f64; 3],
    moment: [f64; 3],
}

/// Builds a [`Mechanism`]; every misuse is reported by [`MechanismBuilder::build`].
pub struct MechanismBuilder {
    names: Vec<String>,
    kinds: Vec<NodeKind>,
    /// First global coordinate of each node.
    adr: Vec<usize>,
    x0: Vec<f64>,
    elements: Vec<PendingElement>,
    point_masses: Vec<(NodeId, f64, f64)>,
    point_inertias: Vec<(NodeId, [[f64; 3]; 3])>,
    loads: Vec<Load>,
    fix_calls: Vec<(NodeId, Vec<bool>)>,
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
            kinds: Vec::new(),
            adr: Vec::new(),
            x0: Vec::new(),
            elements: Vec::new(),
            point_masses: Vec::new(),
            point_inertias: Vec::new(),
            loads: Vec::new(),
            fix_calls: Vec::new(),
            gravity: [0.0, 0.0, 0.0],
            mass_model: MassModel::Consistent,
            outputs: Vec::new(),
        }
    }

    /// A node of `kind` with initial coordinates `x0` (`kind.n_coords()`
    /// entries, in the order of [`NodeKind::coord_names`]); all coordinates
    /// free.
    fn add_node(&mut self, name: &str, kind: NodeKind, x0: &[f64]) -> NodeId {
        debug_assert_eq!(x0.len(), kind.n_coords());
        self.names.push(name.to_string());
        self.kinds.push(kind);
        self.adr.push(self.x0.len());
        self.x0.extend_from_slice(x0);
        NodeId(self.names.len() - 1)
    }

    /// A planar node at (x [m], y [m]) with angle φ [rad]; all coordinates free.
    pub fn node(&mut self, name: &str, x: f64, y: f64, phi: f64) -> NodeId {
        self.add_node(name, NodeKind::Planar, &[x, y, phi])
    }

    /// A spatial point node at r [m] (no orientation); all coordinates free.
    pub fn point_node(&mut self, name: &str, r: [f64; 3]) -> NodeId {
        self.add_node(name, NodeKind::SpatialPoint, &r)
    }

    /// A spatial rigid node at r [m] with orientation λ (Euler parameters;
    /// normalised here, (1, 0, 0, 0) = the global axes); all coordinates
    /// free. The builder adds its normalisation pseudo-element.
    pub fn rigid_node(&mut self, name: &str, r: [f64; 3], lambda: [f64; 4]) -> NodeId {
        let n = lambda.iter().map(|v| v * v).sum::<f64>().sqrt();
        let l = lambda.map(|v| v / n);
        self.add_node(
            name,
            NodeKind::SpatialRigid,
            &[r[0], r[1], r[2], l[0], l[1], l[2], l[3]],
        )
    }

    /// Fix the chosen coordinates of a planar node (true = fixed).
    pub fn fix(&mut self, node: NodeId, x: bool, y: bool, phi: bool) {
        self.fix_calls.push((node, vec![x, y, phi]));
    }

    /// Fix the chosen coordinates of any node: `mask` has one entry per
    /// coordinate of the node (true = fixed), in the order of
    /// [`NodeKind::coord_names`].
    pub fn fix_coords(&mut self, node: NodeId, mask: &[bool]) {
        self.fix_calls.push((node, mask.to_vec()));
    }

    /// An element of `spec` on `nodes` with the classes of its deformations
    /// (in the element's deformation order).
    pub fn element(
        &mut self,
        name: &str,
        spec: ElementSpec,
        nodes: &[NodeId],
        classes: Vec<DefClass>,
    ) -> ElementId {
        self.elements.push(PendingElement {
            name: name.to_string(),
            spec,
            nodes: nodes.to_vec(),
            classes,
        });
        ElementId(self.elements.len() - 1)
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
        self.element(
            name,
            ElementSpec::PlanarBeam(props),
            &[p, q],
            classes.to_vec(),
        )
    }

    /// A planar hinge between coincident nodes p and q; `class` is that of the
    /// relative rotation (the two positional deformations are rigid).
    pub fn hinge(&mut self, name: &str, p: NodeId, q: NodeId, class: DefClass) -> ElementId {
        self.element(
            name,
            ElementSpec::PlanarHinge {
                spring: 0.0,
                damping: 0.0,
            },
            &[p, q],
            vec![class, DefClass::Rigid, DefClass::Rigid],
        )
    }

    /// Torsion spring k [N m/rad] and damper c [N m s/rad] on a hinge's
    /// relative rotation (ignored for beams).
    pub fn hinge_spring(&mut self, hinge: ElementId, k: f64, c: f64) {
        if let Some(e) = self.elements.get_mut(hinge.0) {
            e.spec.set_spring(k, c);
        }
    }

    /// The value [rad] of a spatial hinge's relative rotation e1 in the
    /// initial configuration (default 0; ignored for other elements).
    pub fn hinge_initial_angle(&mut self, hinge: ElementId, angle: f64) {
        if let Some(e) = self.elements.get_mut(hinge.0) {
            e.spec.set_initial_angle(angle);
        }
    }

    /// Point mass m [kg] and rotational inertia j [kg m²] (about the plane
    /// normal; planar nodes only) at a node.
    pub fn point_mass(&mut self, node: NodeId, m: f64, j: f64) {
        self.point_masses.push((node, m, j));
    }

    /// Rotational point inertia J_b [kg m²] (symmetric, in the node's body
    /// frame: the global tensor for λ0 = (1, 0, 0, 0)) at a spatial rigid
    /// node; carried by the node's normalisation element.
    pub fn point_inertia(&mut self, node: NodeId, j: [[f64; 3]; 3]) {
        self.point_inertias.push((node, j));
    }

    /// A spatial beam from p to q (spatial rigid nodes) with the section
    /// `props`, the section's local y axis `orien` (global; None: the
    /// smallest-component rule) and the classes of [ε1, …, ε6] (elongation,
    /// torsion, bending about y (ε3, ε4) and about z (ε5, ε6)).
    pub fn spatial_beam(
        &mut self,
        name: &str,
        p: NodeId,
        q: NodeId,
        props: SpatialBeamProps,
        orien: Option<[f64; 3]>,
        classes: [DefClass; 6],
    ) -> ElementId {
        self.element(
            name,
            ElementSpec::SpatialBeam {
                props,
                orien,
                torsion_correction: false,
            },
            &[p, q],
            classes.to_vec(),
        )
    }

    /// A spatial hinge about the global `axis` between coincident spatial
    /// rigid nodes p and q; `class` is that of the relative rotation e1 (the
    /// bending angles e2, e3 and the offsets e4..e6 are rigid).
    pub fn spatial_hinge(
        &mut self,
        name: &str,
        p: NodeId,
        q: NodeId,
        axis: [f64; 3],
        class: DefClass,
    ) -> ElementId {
        let mut classes = vec![DefClass::Rigid; 6];
        classes[0] = class;
        self.element(
            name,
            ElementSpec::SpatialHinge {
                axis,
                spring: 0.0,
                damping: 0.0,
                initial_angle: 0.0,
            },
            &[p, q],
            classes,
        )
    }

    /// Constant planar nodal load: force (fx, fy) [N], moment mz [N m].
    pub fn load(&mut self, node: NodeId, fx: f64, fy: f64, mz: f64) {
        self.load_3d(node, [fx, fy, 0.0], [0.0, 0.0, mz]);
    }

    /// Constant nodal load: force [N] and moment [N m], global 3-vectors (a
    /// planar node takes fx, fy, mz only, a spatial point node no moment; on
    /// a spatial rigid node the moment is fixed in the global frame, with the
    /// configuration-dependent generalised force 2 E(λ)ᵀM of [`NodalMoment`]).
    pub fn load_3d(&mut self, node: NodeId, force: [f64; 3], moment: [f64; 3]) {
        self.loads.push(Load {
            node,
            force,
            moment,
        });
    }

    /// Gravity acceleration vector [m/s²] in the plane, e.g. [0, −9.81].
    pub fn gravity(&mut self, g: [f64; 2]) {
        self.gravity = [g[0], g[1], 0.0];
    }

    /// Gravity acceleration vector [m/s²], global (planar elements use x, y).
    pub fn gravity_3d(&mut self, g: [f64; 3]) {
        self.gravity = g;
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

    fn view(&self, n: NodeId) -> NodeView<'_> {
        let kind = self.kinds[n.0];
        let adr = self.adr[n.0];
        NodeView {
            name: &self.names[n.0],
            kind,
            adr,
            x0: &self.x0[adr..adr + kind.n_coords()],
        }
    }

    /// Global indices of the position coordinates x, y, z of a node (None:
    /// absent, z of planar nodes).
    fn positions(&self, n: NodeId) -> [Option<usize>; 3] {
        self.kinds[n.0]
            .position_offsets()
            .map(|o| o.map(|o| self.adr[n.0] + o))
    }

    /// Check and freeze the model: the user's elements (in creation order),
    /// then one rigid normalisation pseudo-element per node whose Euler
    /// parameters are not all fixed (named `NODE/norm`).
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
        let nc = self.x0.len();
        let mut fixed = vec![false; nc];
        for (n, f) in &self.fix_calls {
            self.check_node("fix", *n)?;
            let v = self.view(*n);
            if f.len() != v.kind.n_coords() {
                return Err(ModelError::NodeMismatch {
                    context: format!("fix node `{}`", v.name),
                    message: format!(
                        "{} flags for a {} node (expected {}: {})",
                        f.len(),
                        v.kind.name(),
                        v.kind.n_coords(),
                        v.kind.coord_names().join(", ")
                    ),
                });
            }
            for (k, c) in v.coords().enumerate() {
                fixed[c] |= f[k];
            }
        }
        // length scale: the largest position component (at least 1 m)
        let scale = (0..nn)
            .map(|k| {
                self.positions(NodeId(k))
                    .iter()
                    .flatten()
                    .map(|&c| self.x0[c].abs())
                    .fold(0.0, f64::max)
            })
            .fold(1.0, f64::max);
        for (n, j) in &self.point_inertias {
            self.check_node("point inertia", *n)?;
            let v = self.view(*n);
            if v.kind != NodeKind::SpatialRigid {
                return Err(ModelError::NodeMismatch {
                    context: format!("point inertia at node `{}`", v.name),
                    message: format!(
                        "a {} node has no orientation (expected a spatial rigid node)",
                        v.kind.name()
                    ),
                });
            }
            let symmetric = (0..3).all(|r| (0..3).all(|c| j[r][c] == j[c][r]));
            if !(j.iter().flatten().all(|x| x.is_finite()) && symmetric) {
                return Err(ModelError::NodeMismatch {
                    context: format!("point inertia at node `{}`", v.name),
                    message: format!("{j:?} (expected a finite symmetric tensor)"),
                });
            }
        }
        let coord_node: Vec<usize> = (0..nn)
            .flat_map(|k| std::iter::repeat_n(k, self.kinds[k].n_coords()))
            .collect();

        let mut elements = Vec::new();
        let mut defs = Vec::new();
        let mut motions: Vec<Arc<dyn Motion>> = Vec::new();
        let mut mass = vec![0.0; nc * nc];
        let mut force = vec![0.0; nc];
        let mut me = [0.0; MAX_COORDS * MAX_COORDS];
        let mut fe = [0.0; MAX_COORDS];
        // the user's elements, then one normalisation per Euler node
        type Built = (String, ElementKind, Vec<NodeId>, Vec<usize>, Vec<DefClass>);
        let mut built: Vec<Built> = Vec::new();
        for pe in &self.elements {
            let context = format!("element `{}`", pe.name);
            if pe.nodes.len() != pe.spec.n_nodes() {
                return Err(ModelError::NodeMismatch {
                    context,
                    message: format!("{} nodes (expected {})", pe.nodes.len(), pe.spec.n_nodes()),
                });
            }
            for &n in &pe.nodes {
                self.check_node(&context, n)?;
            }
            let views: Vec<NodeView> = pe.nodes.iter().map(|&n| self.view(n)).collect();
            let (kind, coords) = ElementKind::build(&pe.name, &pe.spec, &views, scale)?;
            built.push((
                pe.name.clone(),
                kind,
                pe.nodes.clone(),
                coords,
                pe.classes.clone(),
            ));
        }
        for k in 0..nn {
            let v = self.view(NodeId(k));
            let Some(o) = v.kind.euler_offset() else {
                continue;
            };
            if (v.adr + o..v.adr + o + 4).all(|c| fixed[c]) {
                continue;
            }
            {
                let mut j = [[0.0; 3]; 3];
                for (_, jn) in self.point_inertias.iter().filter(|(n, _)| n.0 == k) {
                    for r in 0..3 {
                        for c in 0..3 {
                            j[r][c] += jn[r][c];
                        }
                    }
                }
                let (kind, coords) = ElementKind::normalisation(&v, j)?;
                let classes = vec![DefClass::Rigid; kind.n_defs()];
                built.push((
                    format!("{}/norm", v.name),
                    kind,
                    vec![NodeId(k)],
                    coords,
                    classes,
                ));
            }
        }
        for (ei, (name, kind, nodes, coords, classes)) in built.into_iter().enumerate() {
            let nd = kind.n_defs();
            let ncl = kind.n_coords();
            let mut s = vec![0.0; nd * nd];
            let mut sd = vec![0.0; nd * nd];
            kind.stiffness(&mut s);
            kind.damping(&mut sd);
            kind.mass(self.mass_model, &mut me);
            kind.gravity_load(self.mass_model, self.gravity, &mut fe);
            for a in 0..ncl {
                force[coords[a]] += fe[a];
                for b in 0..ncl {
                    mass[coords[a] * nc + coords[b]] += me[a * ncl + b];
                }
            }
            let def_start = defs.len();
            for (local, class) in classes.iter().enumerate().take(nd) {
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
            let configuration_mass = kind.has_configuration_mass(self.mass_model);
            elements.push(ElementData {
                name,
                kind,
                nodes,
                coords,
                def_start,
                stiffness: s,
                damping: sd,
                configuration_mass,
            });
        }
        for (n, m, j) in &self.point_masses {
            self.check_node("point mass", *n)?;
            let v = self.view(*n);
            let what = || format!("point mass at node `{}`", v.name);
            for (k, val) in [*m, *j].iter().enumerate() {
                if !(val.is_finite() && *val >= 0.0) {
                    return Err(ModelError::BadProperty {
                        element: what(),
                        property: if k == 0 { "m" } else { "j" },
                        value: *val,
                    });
                }
            }
            let pos = self.positions(*n);
            for c in pos.iter().flatten() {
                mass[c * nc + c] += m;
            }
            match v.kind {
                NodeKind::Planar => {
                    let c = v.adr + 2;
                    mass[c * nc + c] += j;
                }
                _ if *j != 0.0 => {
                    return Err(ModelError::Unsupported {
                        what: format!(
                            "{}: a planar rotational inertia j on a {} node (expected j = 0; \
                             spatial rigid nodes take a tensor: point_inertia)",
                            what(),
                            v.kind.name()
                        ),
                    })
                }
                _ => {}
            }
            for (k, c) in pos.iter().enumerate() {
                if let Some(c) = c {
                    force[*c] += m * self.gravity[k];
                }
            }
        }
        let mut moments: Vec<NodalMoment> = Vec::new();
        for l in &self.loads {
            self.check_node("load", l.node)?;
            let v = self.view(l.node);
            let bad = |message: String| {
                Err(ModelError::NodeMismatch {
                    context: format!("load on node `{}`", v.name),
                    message,
                })
            };
            match v.kind {
                NodeKind::Planar => {
                    if l.force[2] != 0.0 || l.moment[0] != 0.0 || l.moment[1] != 0.0 {
                        return bad("out-of-plane force or moment on a planar node \
                                    (expected fz = mx = my = 0)"
                            .to_string());
                    }
                    force[v.adr] += l.force[0];
                    force[v.adr + 1] += l.force[1];
                    force[v.adr + 2] += l.moment[2];
                }
                NodeKind::SpatialPoint | NodeKind::SpatialRigid => {
                    if l.moment.iter().any(|&m| m != 0.0) {
                        match v.kind.euler_offset() {
                            None => {
                                return bad("a moment on a point node (expected none)".to_string())
                            }
                            Some(o) => moments.push(NodalMoment {
                                lambda: std::array::from_fn(|k| v.adr + o + k),
                                moment: l.moment,
                            }),
                        }
                    }
                    for k in 0..3 {
                        force[v.adr + k] += l.force[k];
                    }
                }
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
            let (local, axis_p) = e.kind.joint_rotation()?;
            let axis = self.view(e.nodes[0]).body_to_global(axis_p);
            let di = e.def_start + local;
            let d = &defs[di];
            let prescribed_idx = prescribed.iter().position(|&p| p == di);
            if d.dof.is_some() || prescribed_idx.is_some() {
                Some(JointInfo {
                    element: ElementId(ei),
                    p: e.nodes[0],
                    q: e.nodes[1],
                    deformation: di,
                    axis,
                    dof: d.dof,
                    prescribed: prescribed_idx,
                })
            } else {
                None
            }
        });
        let kinematic_ordering = kinematic_ordering(free.len(), &elements, &free_of);
        let free_mass_rows = SparseRows::from_dense_rows(&mass, nc, &free);
        Ok(Mechanism {
            node_names: self.names,
            node_kinds: self.kinds,
            node_adr: self.adr,
            coord_node,
            scale,
            x0: self.x0,
            fixed,
            free,
            free_of,
            defs,
            motions,
            dofs,
            prescribed,
            actuated,
            mass,
            force,
            moments,
            outputs: self.outputs,
            mass_model: self.mass_model,
            gravity: self.gravity,
            first_joint,
            configuration_mass: elements.iter().any(|e| e.configuration_mass),
            kinematic_ordering,
            free_mass_rows,
            elements,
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

/// A constant moment M [N m], fixed in the global frame, on a node with
/// Euler parameters λ. Its virtual work is M·δθ with the global virtual
/// rotation δθ = 2 E(λ) δλ (spatial.md §1.1: ω = 2 E λ̇), so its
/// generalised force on λ is f_λ = 2 E(λ)ᵀ M
/// ([`moment_force`](super::spatial::moment_force)), linear in λ: its
/// load stiffness ∂f_λ/∂λ = [2 E(e_j)ᵀ M]_j is constant and not symmetric
/// (a dead moment is not conservative in 3-D).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodalMoment {
    /// Global coordinate indices of λ0..λ3 of the node.
    pub lambda: [usize; 4],
    /// The moment M [N m], global frame.
    pub moment: [f64; 3],
}

/// An immutable, checked mechanism.
#[derive(Clone)]
pub struct Mechanism {
    pub(crate) node_names: Vec<String>,
    pub(crate) node_kinds: Vec<NodeKind>,
    /// First global coordinate of each node (address array).
    pub(crate) node_adr: Vec<usize>,
    /// The node of each global coordinate.
    pub(crate) coord_node: Vec<usize>,
    /// Length scale [m]: the largest initial position component, at least 1.
    pub(crate) scale: f64,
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
    /// Constant global moments on Euler-parameter nodes (their generalised
    /// forces 2 E(λ)ᵀM depend on the configuration: not in `force`).
    pub(crate) moments: Vec<NodalMoment>,
    pub(crate) outputs: Vec<OutputPoint>,
    pub(crate) mass_model: MassModel,
    pub(crate) gravity: [f64; 3],
    pub(crate) first_joint: Option<JointInfo>,
    /// Some element has configuration-dependent masses (its
    /// `inertia_force` runs at every evaluation).
    pub(crate) configuration_mass: bool,
    /// The banded ordering of DD_f (rows: deformations, columns: free
    /// coordinates; None: dense LU).
    pub(crate) kinematic_ordering: Option<LuOrdering>,
    /// The nonzeros of the mass rows of the free coordinates (same values
    /// as `mass`, in column order).
    pub(crate) free_mass_rows: SparseRows,
}

/// Rows of a sparse matrix (CSR): row i holds `nz[ptr[i]..ptr[i + 1]]` as
/// (column, value) in increasing column order.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseRows {
    ptr: Vec<usize>,
    nz: Vec<(usize, f64)>,
}

impl SparseRows {
    /// The nonzero entries of the rows `rows` of the row-major `a` (`nc`
    /// columns).
    pub fn from_dense_rows(a: &[f64], nc: usize, rows: &[usize]) -> Self {
        let mut ptr = vec![0];
        let mut nz = Vec::new();
        for &r in rows {
            nz.extend(
                a[r * nc..(r + 1) * nc]
                    .iter()
                    .enumerate()
                    .filter(|(_, m)| **m != 0.0)
                    .map(|(k, &m)| (k, m)),
            );
            ptr.push(nz.len());
        }
        SparseRows { ptr, nz }
    }

    /// The (column, value) pairs of row i.
    #[inline]
    pub fn row(&self, i: usize) -> &[(usize, f64)] {
        &self.nz[self.ptr[i]..self.ptr[i + 1]]
    }
}

/// The [`LuOrdering`] of DD_f from the element blocks (deformations ×
/// free coordinates of each element); None if DD_f is not square or the band
/// would not pay.
fn kinematic_ordering(
    n_free: usize,
    elements: &[ElementData],
    free_of: &[Option<usize>],
) -> Option<LuOrdering> {
    let blocks: Vec<(Vec<usize>, Vec<usize>)> = elements
        .iter()
        .map(|e| {
            let rows = (e.def_start..e.def_start + e.kind.n_defs()).collect();
            let cols = e.coords.iter().filter_map(|&c| free_of[c]).collect();
            (rows, cols)
        })
        .collect();
    if blocks.iter().any(|(r, _)| r.iter().any(|&i| i >= n_free)) {
        return None;
    }
    LuOrdering::from_blocks(n_free, &blocks)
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
    /// Number of global coordinates (the sum over the nodes).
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
    /// Whether the mechanism carries gravity or constant nodal loads
    /// (forces, or moments on Euler nodes).
    pub fn has_loads(&self) -> bool {
        self.gravity.iter().chain(&self.force).any(|&v| v != 0.0) || !self.moments.is_empty()
    }
    /// Initial global coordinates.
    pub fn initial_coords(&self) -> &[f64] {
        &self.x0
    }
    pub fn n_nodes(&self) -> usize {
        self.node_kinds.len()
    }
    pub fn node_kind(&self, node: NodeId) -> NodeKind {
        self.node_kinds[node.0]
    }
    /// Global coordinate indices of a node (in [`NodeKind::coord_names`] order).
    pub fn node_coords(&self, node: NodeId) -> std::ops::Range<usize> {
        let a = self.node_adr[node.0];
        a..a + self.node_kinds[node.0].n_coords()
    }
    /// Global indices of the position coordinates x, y, z of a node (None:
    /// absent, z of planar nodes, which is 0).
    pub fn node_position(&self, node: NodeId) -> [Option<usize>; 3] {
        let a = self.node_adr[node.0];
        self.node_kinds[node.0]
            .position_offsets()
            .map(|o| o.map(|o| a + o))
    }
    /// Global indices of x and y of a node (every node kind has them).
    pub fn node_xy(&self, node: NodeId) -> [usize; 2] {
        let a = self.node_adr[node.0];
        [a, a + 1]
    }
    /// The node owning global coordinate `c` and the coordinate's name.
    pub fn coordinate_name(&self, c: usize) -> (NodeId, &'static str) {
        let n = self.coord_node[c];
        (
            NodeId(n),
            self.node_kinds[n].coord_names()[c - self.node_adr[n]],
        )
    }
    /// Length scale [m]: the largest initial position component, at least 1
    /// (the kinematics tolerance is 1e-12 of it).
    pub fn length_scale(&self) -> f64 {
        self.scale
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
    /// The banded ordering of the kinematic Jacobian DD_f (None: dense).
    pub fn kinematic_ordering(&self) -> Option<&LuOrdering> {
        self.kinematic_ordering.as_ref()
    }

    /// Factor DD_f densely from now on (the reference of the banded LU, for
    /// benchmarks and comparisons; same results to rounding).
    pub fn use_dense_kinematics(&mut self) {
        self.kinematic_ordering = None;
    }

    /// Position of a global coordinate in the free-coordinate vector.
    pub fn free_index(&self, coord: usize) -> Option<usize> {
        self.free_of.get(coord).copied().flatten()
    }
    /// The constant global mass matrix (n_coords², row-major).
    pub fn mass_matrix(&self) -> &[f64] {
        &self.mass
    }
    /// The constant nodal force vector (gravity + loads; without the
    /// moments on Euler-parameter nodes, [`Mechanism::moments`]).
    pub fn force(&self) -> &[f64] {
        &self.force
    }
    /// The constant global moments on Euler-parameter nodes (their
    /// generalised forces depend on λ; the residual and its tangent include
    /// them).
    pub fn moments(&self) -> &[NodalMoment] {
        &self.moments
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
