//! The rigidified mechanism reduced once to its rigid bodies, and its exact
//! inverse dynamics by a recursive Newton–Euler pass: the nominal outputs
//! `u0[i]`, `Mee[i,j]` of the mechanism FMU at any time for a cost
//! independent of the mesh.
//!
//! **Reduction** ([`RigidTree::from_mechanism`]). In the rigidified model
//! ([`super::rigidify`]) every beam is rigid, so the nodes fall into rigid
//! bodies: the connected components of the nodes under beams and hinges
//! whose rotation is rigid. The components holding a fixed coordinate form
//! the ground; the hinges whose rotation is a joint DOF or prescribed are
//! the joints, which must make a tree rooted at the ground (one joint per
//! moving body). Under a rigid motion of body b with reference point O_b
//! (its joint's node) and rotation α_b from the initial configuration, node
//! n moves as r_n = r_O + R(α_b) ρ_n (ρ_n = r_n(0) − O_b(0)), φ_n = φ_n(0) +
//! α_b, so the generalised coordinates of b are G (v_O, ω) with the constant
//! G of the initial configuration and the kinetic energy is
//! ½ (v_O, ω)ᵀ Gᵀ M_b G (v_O, ω): with the constant nodal mass matrix M of
//! the model (element mass matrices and point masses; for
//! [`MassModel::Cubic`] its rigid-motion limit, see below)
//!
//! - mass m = Σ_ij μ_ij [kg], first moment h = Σ_ij μ_ij ρ_j [kg m] (about
//!   O_b, in the initial orientation),
//! - inertia J_O = Σ_ij μ_ij ρ_i·ρ_j + Σ_ij M_φiφj [kg m²] (about O_b),
//!
//! where μ_ij I is the translational 2×2 block of M between nodes i and j of
//! b. This is exact for every orientation when each such block is a multiple
//! of I and M has no translation–rotation coupling and no block between two
//! bodies (true of every planar element and point mass; checked, else the
//! reduction is refused). Constant nodal forces f_n (gravity, loads) and
//! moments m_n give the force F = Σ f_n [N] and the moment about O_b
//! Σ (R(α) ρ_n) × f_n + Σ m_n = cos α·A + sin α·B + Σ m_n with
//! A = Σ ρ_n × f_n, B = −Σ ρ_n·f_n [N m].
//!
//! The cubic consistent mass ([`MassModel::Cubic`]) has its translational
//! inertia and gravity in the configuration-dependent inertia forces. Its
//! rigid-motion limit: with every beam deformation held at 0 the Hermite
//! bending terms vanish identically (g_p = g_q = 0 at all times), the centre
//! line is x_p + ξ **l** and a rigid virtual motion does not excite them, so
//! the inertia and gravity forces are exactly those of the linear-consistent
//! mass (ρA l0/6)[[2I, I], [I, 2I]] and the load ρA l0 g/2 per node: the
//! reduction adds them for the beams of a cubic-mass model.
//!
//! **Inverse dynamics** ([`RigidDynamics::eval`]), with k × v = (−v_y, v_x)
//! and a × b = a_x b_y − a_y b_x. A joint of sign s (+1 when the child is
//! the hinge's q side, −1 for its p side) and rotation e gives
//! α_c = α_P + s e. Outward (parents first): ω_c = ω_P + s ė,
//! ω̇_c = ω̇_P + s ë, a_c = a_P + ω̇_P k × d − ω_P² d with d = R(α_P) d_c the
//! offset of O_c from O_P (ground: ω = ω̇ = 0, a = 0). Inward (children
//! first): f_c = m a_c + ω̇_c k × h_g − ω_c² h_g − F + Σ_children f,
//! n_c = J_O ω̇_c + h_g × a_c − M_ext + Σ_children (n + d × f) (h_g =
//! R(α_c) h). The joint transmits the torque s n_c: the reaction of a
//! prescribed joint, and for a joint DOF the residual of the rigid model
//! u = s n_c + k e + c ė (hinge spring k [N m/rad], damper c [N m s/rad]),
//! i.e. the engine's R(q0, q̇0, q̈0, t) at u = 0 (module doc of
//! [`crate::engine::dynamics`]). M̄ee0 column b is the same pass with
//! q̈ = 1_b and no velocity, prescribed acceleration, load or spring (R is
//! linear in q̈).
//!
//! The bodies and the joint tree ([`Topology`]) are shared with the spatial
//! reduction ([`super::rigid_spatial`]: 3-D rigid bodies with rotation
//! matrices, 3×3 inertia tensors and unit joint axes).
//!
//! Contract of [`NominalJointDynamics`]: `u0`, `mee` at exactly t, equal to
//! the rigidified finite-element evaluation ([`NominalDynamics`]) to
//! rounding; evaluated once per time (cached by t), not at all without
//! actuators; no allocation after construction. The planar reduction is
//! tried first, then the spatial one; a mechanism neither covers (closed
//! loops, partly fixed bodies, joints on beam deformations, nodal moments)
//! falls back to [`NominalDynamics`].

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use crate::engine::element::{ElementModel, MAX_COORDS};
use crate::engine::model::{DefKind, MassModel, Mechanism, NodeId, NodeKind};

use super::linearize::NominalMotion;
use super::nominal::NominalDynamics;
use super::rigid_spatial::{SpatialRigidDynamics, SpatialRigidTree};

/// How a joint's rotation is given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointDrive {
    /// Joint DOF k of q (its nominal motion from [`NominalMotion`]).
    Dof(usize),
    /// The i-th prescribed deformation of the mechanism.
    Prescribed(usize),
}

/// The joint between a body and its parent (planar: a revolute joint about
/// ±z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joint {
    pub drive: JointDrive,
    /// +1: the body turns by +e (it is the hinge's q side), −1: by −e.
    pub sign: f64,
    /// Hinge spring k [N m/rad] and damper c [N m s/rad] on e.
    pub spring: f64,
    pub damper: f64,
    /// Offset d of the body's reference point (the joint) from the parent's
    /// reference point in the parent's initial orientation [m] (parent
    /// ground: the absolute initial position).
    pub offset: [f64; 2],
}

/// One moving rigid body of the reduced model.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBody {
    /// Parent body (None: the ground).
    pub parent: Option<usize>,
    pub joint: Joint,
    /// Mass m [kg].
    pub mass: f64,
    /// First moment h = m c about the joint, initial orientation [kg m].
    pub first_moment: [f64; 2],
    /// Inertia about the joint J_O [kg m²].
    pub inertia: f64,
    /// Resultant of the constant nodal forces F [N].
    pub force: [f64; 2],
    /// Moment of the constant loads about the joint: cos α·A + sin α·B + C
    /// [N m] (module doc).
    pub moment: [f64; 3],
}

/// The rigidified mechanism as a tree of rigid bodies (parents before
/// children).
#[derive(Clone, Debug, PartialEq)]
pub struct RigidTree {
    pub bodies: Vec<RigidBody>,
    /// Body of each joint DOF (index = DOF).
    pub dof_body: Vec<usize>,
    /// Body of each prescribed deformation (index = prescribed number).
    pub prescribed_body: Vec<usize>,
    /// Joint DOF of each actuator.
    pub actuated: Vec<usize>,
    /// Per node: its body (None: ground) and its offset ρ from the body's
    /// reference point in the initial configuration [m].
    pub nodes: Vec<(Option<usize>, [f64; 2])>,
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, a: usize) -> usize {
        let mut r = a;
        while self.0[r] != r {
            r = self.0[r];
        }
        let mut k = a;
        while self.0[k] != r {
            let next = self.0[k];
            self.0[k] = r;
            k = next;
        }
        r
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

/// One joint of the tree found by [`Topology::of`]: the hinge element, the
/// child body it moves (bodies are numbered in the order found, parents
/// first), its parent (None: ground), the sign (+1: the child is the hinge's
/// q side) and the hinge node on the child side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct TreeJoint {
    pub element: usize,
    pub parent: Option<usize>,
    pub sign: f64,
    pub node: NodeId,
    pub drive: JointDrive,
}

/// The rigid bodies of a rigidified mechanism and the joint tree over them
/// (module doc, "Reduction"), for planar and spatial mechanisms alike.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Topology {
    /// One per moving body, parents before children.
    pub joints: Vec<TreeJoint>,
    /// Body of each node (None: ground).
    pub body_of_node: Vec<Option<usize>>,
    pub dof_body: Vec<usize>,
    pub prescribed_body: Vec<usize>,
}

impl Topology {
    /// Error (a sentence) if the structure is not a tree of rigid bodies on
    /// revolute joints rooted at the ground.
    pub fn of(mech: &Mechanism) -> Result<Topology, String> {
        let nn = mech.n_nodes();
        let defs = mech.deformations();
        let mut uf = UnionFind((0..nn).collect());
        // hinges with a joint rotation: (element, p node, q node)
        let mut joints = Vec::new();
        for (ei, el) in mech.elements().iter().enumerate() {
            let (p, q) = (el.nodes[0].0, el.nodes[el.nodes.len() - 1].0);
            let kinds: Vec<DefKind> = (0..el.kind.n_defs())
                .map(|k| defs[el.def_start + k].kind)
                .collect();
            match el.kind.joint_rotation() {
                None => {
                    if kinds.iter().any(|k| *k != DefKind::Rigid) {
                        return Err(format!(
                            "beam `{}` has a non-rigid deformation in the rigidified model",
                            el.name
                        ));
                    }
                    uf.union(p, q);
                }
                Some((r, _)) => {
                    if (0..kinds.len()).any(|k| k != r && kinds[k] != DefKind::Rigid) {
                        return Err(format!(
                            "hinge `{}`: a positional deformation is not rigid",
                            el.name
                        ));
                    }
                    if r != 0 {
                        return Err(format!(
                            "hinge `{}`: the joint rotation is not its first deformation",
                            el.name
                        ));
                    }
                    match kinds[r] {
                        DefKind::Rigid => uf.union(p, q),
                        DefKind::Joint { .. } | DefKind::Prescribed { .. } => {
                            joints.push((ei, p, q))
                        }
                        DefKind::Flexible => {
                            return Err(format!("hinge `{}` is flexible", el.name))
                        }
                    }
                }
            }
        }
        // ground: the components holding a fixed coordinate (each with a
        // fully fixed node)
        let comp: Vec<usize> = (0..nn).map(|n| uf.find(n)).collect();
        let mut ground = vec![false; nn];
        for c in 0..mech.n_coords() {
            if mech.is_fixed(c) {
                ground[comp[mech.coordinate_name(c).0 .0]] = true;
            }
        }
        let fully_fixed = |n: usize| mech.node_coords(NodeId(n)).all(|c| mech.is_fixed(c));
        let mut anchored = vec![false; nn];
        for n in (0..nn).filter(|&n| fully_fixed(n)) {
            anchored[comp[n]] = true;
        }
        if let Some(n) = (0..nn).find(|&n| ground[comp[n]] && !anchored[comp[n]]) {
            return Err(format!(
                "node `{}` is partly fixed on a body without a fully fixed node",
                mech.node_name(NodeId(n)).unwrap_or("?")
            ));
        }
        // the joint tree from the ground outwards
        let prescribed_defs: Vec<usize> = (0..defs.len())
            .filter(|&d| matches!(defs[d].kind, DefKind::Prescribed { .. }))
            .collect();
        let mut body_of_comp: Vec<Option<usize>> = vec![None; nn];
        let mut reached = ground.clone();
        let mut tree: Vec<TreeJoint> = Vec::new();
        let mut used = vec![false; joints.len()];
        let (mut dof_body, mut prescribed_body) = (
            vec![usize::MAX; mech.n_dofs()],
            vec![usize::MAX; prescribed_defs.len()],
        );
        loop {
            let mut progress = false;
            for (j, &(ei, p, q)) in joints.iter().enumerate() {
                if used[j] {
                    continue;
                }
                let (cp, cq) = (comp[p], comp[q]);
                let (parent_c, child_c, sign, jn) = match (reached[cp], reached[cq]) {
                    (true, true) => {
                        return Err(format!(
                            "hinge `{}` closes a loop (or joins two ground bodies)",
                            mech.elements()[ei].name
                        ))
                    }
                    (true, false) => (cp, cq, 1.0, q),
                    (false, true) => (cq, cp, -1.0, p),
                    (false, false) => continue,
                };
                used[j] = true;
                progress = true;
                reached[child_c] = true;
                let d = mech.elements()[ei].def_start;
                let drive = match defs[d].kind {
                    DefKind::Joint { .. } => {
                        let k = defs[d].dof.ok_or("a joint without a DOF")?;
                        dof_body[k] = tree.len();
                        JointDrive::Dof(k)
                    }
                    _ => {
                        let i = prescribed_defs
                            .iter()
                            .position(|&pd| pd == d)
                            .ok_or("a prescribed joint outside the prescribed list")?;
                        prescribed_body[i] = tree.len();
                        JointDrive::Prescribed(i)
                    }
                };
                let parent = if ground[parent_c] {
                    None
                } else {
                    body_of_comp[parent_c]
                };
                body_of_comp[child_c] = Some(tree.len());
                tree.push(TreeJoint {
                    element: ei,
                    parent,
                    sign,
                    node: NodeId(jn),
                    drive,
                });
            }
            if !progress {
                break;
            }
        }
        if let Some(j) = used.iter().position(|u| !u) {
            return Err(format!(
                "hinge `{}` is not connected to the ground",
                mech.elements()[joints[j].0].name
            ));
        }
        if let Some(n) = (0..nn).find(|&n| !reached[comp[n]]) {
            return Err(format!(
                "node {} is on no body connected to the ground",
                mech.node_name(NodeId(n)).unwrap_or("?")
            ));
        }
        if dof_body.contains(&usize::MAX) {
            return Err("a joint DOF on no hinge".into());
        }
        let body_of_node = (0..nn)
            .map(|n| {
                if ground[comp[n]] {
                    None
                } else {
                    body_of_comp[comp[n]]
                }
            })
            .collect();
        Ok(Topology {
            joints: tree,
            body_of_node,
            dof_body,
            prescribed_body,
        })
    }
}

impl RigidTree {
    /// Reduce a rigidified mechanism (module doc). Error (a sentence) if its
    /// structure is not a tree of rigid bodies on revolute joints rooted at
    /// the ground, or its mass matrix does not reduce exactly.
    pub fn from_mechanism(mech: &Mechanism) -> Result<RigidTree, String> {
        let nc = mech.n_coords();
        let nn = mech.n_nodes();
        // planar nodes only: node n owns coordinates 3n..3n + 3
        if (0..nn).any(|n| mech.node_kind(NodeId(n)) != NodeKind::Planar) {
            return Err("the rigid-body reduction is planar (a node is not planar)".into());
        }
        let node = |c: usize| c / 3;
        let topo = Topology::of(mech)?;
        let x0 = mech.initial_coords();
        let mut bodies: Vec<RigidBody> = Vec::new();
        let mut body_ref: Vec<[f64; 2]> = Vec::new();
        for tj in &topo.joints {
            let el = &mech.elements()[tj.element];
            let jn = tj.node.0;
            let o = [x0[3 * jn], x0[3 * jn + 1]];
            let offset = match tj.parent {
                Some(b) => [o[0] - body_ref[b][0], o[1] - body_ref[b][1]],
                None => o,
            };
            body_ref.push(o);
            bodies.push(RigidBody {
                parent: tj.parent,
                joint: Joint {
                    drive: tj.drive,
                    sign: tj.sign,
                    spring: el.stiffness[0],
                    damper: el.damping[0],
                    offset,
                },
                mass: 0.0,
                first_moment: [0.0; 2],
                inertia: 0.0,
                force: [0.0; 2],
                moment: [0.0; 3],
            });
        }
        let Topology {
            body_of_node,
            dof_body,
            prescribed_body,
            ..
        } = topo;
        // mass matrix and loads of the rigid-motion limit
        let mut mass = mech.mass_matrix().to_vec();
        let mut force = mech.force().to_vec();
        if mech.mass_model() == MassModel::Cubic {
            let (mut mc, mut mq) = (
                [0.0; MAX_COORDS * MAX_COORDS],
                [0.0; MAX_COORDS * MAX_COORDS],
            );
            let mut fe = [0.0; MAX_COORDS];
            for el in mech.elements() {
                if !el.configuration_mass {
                    continue;
                }
                let n = el.kind.n_coords();
                el.kind.mass(MassModel::Consistent, &mut mc);
                el.kind.mass(MassModel::Cubic, &mut mq);
                el.kind
                    .gravity_load(MassModel::Consistent, mech.gravity(), &mut fe);
                for a in 0..n {
                    force[el.coords[a]] += fe[a];
                    for b in 0..n {
                        mass[el.coords[a] * nc + el.coords[b]] += mc[a * n + b] - mq[a * n + b];
                    }
                }
            }
        }
        let scale = mass.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        let tol = 1e-14 * scale;
        for a in 0..nc {
            for b in 0..nc {
                let m = mass[a * nc + b];
                if m == 0.0 {
                    continue;
                }
                let (na, nb) = (node(a), node(b));
                let (ka, kb) = (a % 3, b % 3);
                let (ba, bb) = (body_of_node[na], body_of_node[nb]);
                if ba.is_none() && bb.is_none() {
                    continue;
                }
                if ba != bb {
                    return Err("the mass matrix couples two bodies".into());
                }
                let bi = ba.expect("a body");
                if (ka == 2) != (kb == 2) && m.abs() > tol {
                    return Err("the mass matrix couples translation and rotation".into());
                }
                if ka < 2 && kb < 2 {
                    let other = |k: usize| 3 * nb + k;
                    let iso = if ka == kb {
                        mass[(3 * na + 1 - ka) * nc + other(1 - kb)]
                    } else {
                        0.0
                    };
                    if (m - iso).abs() > tol {
                        return Err("a translational mass block is not isotropic".into());
                    }
                }
                let o = body_ref[bi];
                let rho = |n: usize| [x0[3 * n] - o[0], x0[3 * n + 1] - o[1]];
                let (ri, rj) = (rho(na), rho(nb));
                let body = &mut bodies[bi];
                match (ka, kb) {
                    (0, 0) => {
                        // μ_ij from the x–x block (the y–y block is equal)
                        body.mass += m;
                        body.first_moment[0] += m * rj[0];
                        body.first_moment[1] += m * rj[1];
                        body.inertia += m * (ri[0] * rj[0] + ri[1] * rj[1]);
                    }
                    (2, 2) => body.inertia += m,
                    _ => {}
                }
            }
        }
        for n in 0..nn {
            let Some(bi) = body_of_node[n] else {
                continue;
            };
            let o = body_ref[bi];
            let rho = [x0[3 * n] - o[0], x0[3 * n + 1] - o[1]];
            let f = [force[3 * n], force[3 * n + 1], force[3 * n + 2]];
            let body = &mut bodies[bi];
            body.force[0] += f[0];
            body.force[1] += f[1];
            body.moment[0] += rho[0] * f[1] - rho[1] * f[0];
            body.moment[1] -= rho[0] * f[0] + rho[1] * f[1];
            body.moment[2] += f[2];
        }
        let nodes = (0..nn)
            .map(|n| {
                let b = body_of_node[n];
                let o = b.map(|b| body_ref[b]).unwrap_or([0.0; 2]);
                (b, [x0[3 * n] - o[0], x0[3 * n + 1] - o[1]])
            })
            .collect();
        Ok(RigidTree {
            bodies,
            dof_body,
            prescribed_body,
            actuated: mech.actuated_joints().to_vec(),
            nodes,
        })
    }

    /// The nodal coordinates x (3 per node) of the rigid configuration with
    /// joint DOFs `q` and prescribed joint values `presc` (their [e, ė, ë];
    /// only e is used): ground nodes stay at `x0`, node n of body b at
    /// r_O(b) + R(α_b) ρ_n with angle φ_n(0) + α_b (module doc); `work`
    /// holds (cos α, sin α, α, r_O) per body. No allocation.
    pub fn configuration(
        &self,
        q: &[f64],
        presc: &[[f64; 3]],
        x0: &[f64],
        work: &mut [[f64; 5]],
        x: &mut [f64],
    ) {
        for (b, body) in self.bodies.iter().enumerate() {
            let e = match body.joint.drive {
                JointDrive::Dof(k) => q[k],
                JointDrive::Prescribed(i) => presc[i][0],
            };
            let (alpha_p, c, s, o) = match body.parent {
                Some(p) => {
                    let w = work[p];
                    (w[2], w[0], w[1], [w[3], w[4]])
                }
                None => (0.0, 1.0, 0.0, [0.0; 2]),
            };
            let d = rot(c, s, body.joint.offset);
            let alpha = alpha_p + body.joint.sign * e;
            let (sn, cs) = alpha.sin_cos();
            work[b] = [cs, sn, alpha, o[0] + d[0], o[1] + d[1]];
        }
        for (n, &(b, rho)) in self.nodes.iter().enumerate() {
            let Some(b) = b else {
                x[3 * n..3 * n + 3].copy_from_slice(&x0[3 * n..3 * n + 3]);
                continue;
            };
            let w = work[b];
            let r = rot(w[0], w[1], rho);
            x[3 * n] = w[3] + r[0];
            x[3 * n + 1] = w[4] + r[1];
            x[3 * n + 2] = x0[3 * n + 2] + w[2];
        }
    }
}

#[inline]
fn rot(c: f64, s: f64, v: [f64; 2]) -> [f64; 2] {
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

#[inline]
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Workspace of the recursive inverse dynamics of one [`RigidTree`]
/// (allocated once; [`RigidDynamics::eval`] does not allocate).
#[derive(Clone, Debug)]
pub struct RigidDynamics {
    pub tree: Arc<RigidTree>,
    mech: Arc<Mechanism>,
    /// The joint states and the outputs (u0, M̄ee0, reactions).
    pub js: JointSpace,
    /// Per body: cos α, sin α of itself and of its parent (ground: 1, 0).
    cs: Vec<[f64; 4]>,
    omega: Vec<[f64; 2]>,
    acc: Vec<[f64; 2]>,
    f: Vec<[f64; 2]>,
    n: Vec<f64>,
}

impl RigidDynamics {
    /// The workspace for `tree`, the rigid reduction of `mech` (its
    /// prescribed motions are evaluated from it).
    pub fn new(tree: Arc<RigidTree>, mech: Arc<Mechanism>) -> RigidDynamics {
        let nb = tree.bodies.len();
        let nj = tree.dof_body.len();
        let na = tree.actuated.len();
        RigidDynamics {
            js: JointSpace::new(nb, nj, tree.prescribed_body.len(), na),
            cs: vec![[1.0, 0.0, 1.0, 0.0]; nb],
            omega: vec![[0.0; 2]; nb],
            acc: vec![[0.0; 2]; nb],
            f: vec![[0.0; 2]; nb],
            n: vec![0.0; nb],
            tree,
            mech,
        }
    }

    /// One Newton–Euler pass (module doc) into `self.torque`: with
    /// `full`, the joint rates of `self.e` with loads; otherwise only the
    /// accelerations ë of `self.e` (velocities and loads off).
    fn pass(&mut self, full: bool) {
        let bodies = &self.tree.bodies;
        for (b, body) in bodies.iter().enumerate() {
            let s = body.joint.sign;
            let [_, ed, edd] = self.js.e[b];
            let (w_p, wd_p, a_p, cp, sp) = match body.parent {
                Some(p) => (
                    self.omega[p][0],
                    self.omega[p][1],
                    self.acc[p],
                    self.cs[p][0],
                    self.cs[p][1],
                ),
                None => (0.0, 0.0, [0.0; 2], 1.0, 0.0),
            };
            let d = rot(cp, sp, body.joint.offset);
            let w = if full { w_p + s * ed } else { 0.0 };
            let wd = wd_p + s * edd;
            let mut a = [a_p[0] - wd_p * d[1], a_p[1] + wd_p * d[0]];
            if full {
                a[0] -= w_p * w_p * d[0];
                a[1] -= w_p * w_p * d[1];
            }
            self.omega[b] = [w, wd];
            self.acc[b] = a;
            self.f[b] = [0.0; 2];
            self.n[b] = 0.0;
        }
        for b in (0..bodies.len()).rev() {
            let body = &bodies[b];
            let [c, s] = [self.cs[b][0], self.cs[b][1]];
            let hg = rot(c, s, body.first_moment);
            let [w, wd] = self.omega[b];
            let a = self.acc[b];
            let mut f = [
                body.mass * a[0] - wd * hg[1] - w * w * hg[0],
                body.mass * a[1] + wd * hg[0] - w * w * hg[1],
            ];
            let mut n = body.inertia * wd + cross(hg, a);
            if full {
                f[0] -= body.force[0];
                f[1] -= body.force[1];
                n -= c * body.moment[0] + s * body.moment[1] + body.moment[2];
            }
            f[0] += self.f[b][0];
            f[1] += self.f[b][1];
            n += self.n[b];
            self.js.torque[b] = body.joint.sign * n;
            if let Some(p) = body.parent {
                let d = rot(self.cs[p][0], self.cs[p][1], body.joint.offset);
                self.f[p][0] += f[0];
                self.f[p][1] += f[1];
                self.n[p] += n + cross(d, f);
            }
        }
    }

    /// u0(t), M̄ee0(t) (and the DOF residuals and prescribed reactions) of
    /// the nominal motion at t into the public fields. No allocation.
    pub fn eval(&mut self, t: f64, nominal: &NominalMotion) {
        let tree = self.tree.clone();
        self.js.load(
            t,
            nominal,
            &self.mech,
            tree.bodies.iter().map(|b| b.joint.drive),
        );
        for (b, body) in tree.bodies.iter().enumerate() {
            let e = self.js.e[b];
            let alpha_p = match body.parent {
                Some(p) => self.cs[p][2],
                None => 0.0,
            };
            let alpha = alpha_p + body.joint.sign * e[0];
            let (s, c) = alpha.sin_cos();
            self.cs[b] = [c, s, alpha, 0.0];
        }
        let bodies = &tree.bodies;
        joint_space_outputs(
            self,
            bodies.len(),
            |b| {
                let j = &bodies[b].joint;
                (j.drive, j.spring, j.damper)
            },
            &tree.dof_body,
            &tree.prescribed_body,
            &tree.actuated,
        );
    }
}

impl NewtonEuler for RigidDynamics {
    fn pass(&mut self, full: bool) {
        RigidDynamics::pass(self, full)
    }
    fn joint_space(&mut self) -> &mut JointSpace {
        &mut self.js
    }
}

/// A recursive Newton–Euler workspace (planar or spatial) as
/// [`joint_space_outputs`] drives it.
pub(crate) trait NewtonEuler {
    /// One pass into `joint_space().torque`: `full`, the joint rates and
    /// loads of the joint states; otherwise only the accelerations ë.
    fn pass(&mut self, full: bool);
    fn joint_space(&mut self) -> &mut JointSpace;
}

/// The joint states of a rigid-body tree and its joint-space outputs
/// (allocated once).
#[derive(Clone, Debug)]
pub struct JointSpace {
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    presc: Vec<[f64; 3]>,
    /// Per body: its joint's e, ė, ë [rad, rad/s, rad/s²].
    pub e: Vec<[f64; 3]>,
    /// Joint torque of each body [N m].
    pub torque: Vec<f64>,
    /// The rigid residual of each joint DOF at u = 0 [N m].
    pub dof_residual: Vec<f64>,
    /// Reaction of each prescribed joint [N m].
    pub reactions: Vec<f64>,
    /// u0 per actuator [N m], M̄ee0 (n_act × n_act, row-major) [kg m²].
    pub u0: Vec<f64>,
    pub mee: Vec<f64>,
}

impl JointSpace {
    /// For `nb` bodies, `nj` joint DOFs, `np` prescribed joints, `na`
    /// actuators.
    pub fn new(nb: usize, nj: usize, np: usize, na: usize) -> JointSpace {
        JointSpace {
            q: vec![0.0; nj],
            qd: vec![0.0; nj],
            qdd: vec![0.0; nj],
            presc: vec![[0.0; 3]; np],
            e: vec![[0.0; 3]; nb],
            torque: vec![0.0; nb],
            dof_residual: vec![0.0; nj],
            reactions: vec![0.0; np],
            u0: vec![0.0; na],
            mee: vec![0.0; na * na],
        }
    }

    /// The joint states at t of the bodies driven by `drives` (in body
    /// order): nominal joint DOFs and prescribed motions of `mech`.
    pub(crate) fn load(
        &mut self,
        t: f64,
        nominal: &NominalMotion,
        mech: &Mechanism,
        drives: impl Iterator<Item = JointDrive>,
    ) {
        nominal.eval(t, &mut self.q, &mut self.qd, &mut self.qdd);
        mech.prescribed_motion(t, &mut self.presc);
        for (e, drive) in self.e.iter_mut().zip(drives) {
            *e = match drive {
                JointDrive::Dof(k) => [self.q[k], self.qd[k], self.qdd[k]],
                JointDrive::Prescribed(i) => self.presc[i],
            };
        }
    }
}

/// From the joint states of every body (set by the caller): the DOF
/// residuals (torque + k e + c ė), the prescribed reactions, u0 and M̄ee0
/// (one acceleration-only pass per actuator with q̈ = 1_b); `joint(b)` =
/// (drive, spring k, damper c) of body b. No allocation.
pub(crate) fn joint_space_outputs<D: NewtonEuler>(
    d: &mut D,
    n_bodies: usize,
    joint: impl Fn(usize) -> (JointDrive, f64, f64),
    dof_body: &[usize],
    prescribed_body: &[usize],
    actuated: &[usize],
) {
    d.pass(true);
    let js = d.joint_space();
    for (k, &b) in dof_body.iter().enumerate() {
        let (_, spring, damper) = joint(b);
        let [e, ed, _] = js.e[b];
        js.dof_residual[k] = js.torque[b] + spring * e + damper * ed;
    }
    for (i, &b) in prescribed_body.iter().enumerate() {
        js.reactions[i] = js.torque[b];
    }
    for (a, &k) in actuated.iter().enumerate() {
        js.u0[a] = js.dof_residual[k];
    }
    let na = actuated.len();
    for (cb, &kb) in actuated.iter().enumerate() {
        let js = d.joint_space();
        for b in 0..n_bodies {
            let unit = matches!(joint(b).0, JointDrive::Dof(k) if k == kb);
            js.e[b][2] = if unit { 1.0 } else { 0.0 };
        }
        d.pass(false);
        let js = d.joint_space();
        for (ra, &ka) in actuated.iter().enumerate() {
            js.mee[ra * na + cb] = js.torque[dof_body[ka]];
        }
    }
}

/// The exact nominal joint-space dynamics of the controller interface
/// (module doc): the rigid-body reduction where it applies, else the
/// rigidified finite-element model; nothing without actuators.
pub enum NominalJointDynamics {
    /// No actuator: no `u0`/`Mee` to evaluate.
    None,
    Rigid(Box<RigidDynamics>),
    /// The spatial rigid-body reduction ([`super::rigid_spatial`]).
    Spatial(Box<SpatialRigidDynamics>),
    FiniteElement(Box<NominalDynamics>),
}

/// The rigid-body reduction of a rigidified mechanism: planar
/// ([`RigidTree`]) or spatial ([`SpatialRigidTree`]).
#[derive(Clone, Debug)]
pub enum Reduction {
    Planar(Arc<RigidTree>),
    Spatial(Arc<SpatialRigidTree>),
}

impl Reduction {
    /// The reduction of `rigid` that applies (planar first), None if
    /// neither does.
    pub fn of(rigid: &Mechanism) -> Option<Reduction> {
        match RigidTree::from_mechanism(rigid) {
            Ok(t) => Some(Reduction::Planar(Arc::new(t))),
            Err(_) => SpatialRigidTree::from_mechanism(rigid)
                .ok()
                .map(|t| Reduction::Spatial(Arc::new(t))),
        }
    }
}

/// [`NominalJointDynamics`] with the time of its last evaluation.
pub struct CachedNominal {
    pub dynamics: NominalJointDynamics,
    /// Time of the values in `u0()`, `mee()` (NaN: none yet) [s].
    t: f64,
}

impl CachedNominal {
    /// The nominal dynamics of the rigidified mechanism `rigid` along
    /// `nominal`: the rigid-body reduction, or (if it does not apply) the
    /// finite-element evaluation with Newton starts on the grid t0 + k Δt,
    /// k < `points` ([`NominalDynamics::new`]). Error: the latter fails.
    pub fn new(
        rigid: Arc<Mechanism>,
        nominal: &NominalMotion,
        t0: f64,
        dt: f64,
        points: usize,
    ) -> Result<CachedNominal, String> {
        let reduction = if rigid.n_actuators() == 0 {
            None
        } else {
            Reduction::of(&rigid)
        };
        Self::with_reduction(rigid, reduction, nominal, t0, dt, points)
    }

    /// [`CachedNominal::new`] with the reduction of `rigid` already at hand
    /// ([`Reduction::of`], e.g. the linearizer's): not reduced again.
    pub fn with_reduction(
        rigid: Arc<Mechanism>,
        reduction: Option<Reduction>,
        nominal: &NominalMotion,
        t0: f64,
        dt: f64,
        points: usize,
    ) -> Result<CachedNominal, String> {
        let dynamics = if rigid.n_actuators() == 0 {
            NominalJointDynamics::None
        } else {
            match reduction {
                Some(Reduction::Planar(tree)) => {
                    NominalJointDynamics::Rigid(Box::new(RigidDynamics::new(tree, rigid)))
                }
                Some(Reduction::Spatial(tree)) => {
                    NominalJointDynamics::Spatial(Box::new(SpatialRigidDynamics::new(tree, rigid)))
                }
                None => NominalJointDynamics::FiniteElement(Box::new(NominalDynamics::new(
                    rigid, nominal, t0, dt, points,
                )?)),
            }
        };
        Ok(CachedNominal {
            dynamics,
            t: f64::NAN,
        })
    }

    /// Evaluate at t unless the values are of t already. Error: the
    /// finite-element kinematics fails at t.
    pub fn eval(&mut self, t: f64, nominal: &NominalMotion) -> Result<(), String> {
        if t == self.t {
            return Ok(());
        }
        self.t = f64::NAN;
        match &mut self.dynamics {
            NominalJointDynamics::None => {}
            NominalJointDynamics::Rigid(r) => r.eval(t, nominal),
            NominalJointDynamics::Spatial(r) => r.eval(t, nominal),
            NominalJointDynamics::FiniteElement(f) => f.eval(t, nominal)?,
        }
        self.t = t;
        Ok(())
    }

    /// u0 per actuator [N m] of the last evaluation.
    pub fn u0(&self) -> &[f64] {
        match &self.dynamics {
            NominalJointDynamics::None => &[],
            NominalJointDynamics::Rigid(r) => &r.js.u0,
            NominalJointDynamics::Spatial(r) => &r.js.u0,
            NominalJointDynamics::FiniteElement(f) => &f.u0,
        }
    }

    /// M̄ee0 (n_act², row-major) [kg m²] of the last evaluation.
    pub fn mee(&self) -> &[f64] {
        match &self.dynamics {
            NominalJointDynamics::None => &[],
            NominalJointDynamics::Rigid(r) => &r.js.mee,
            NominalJointDynamics::Spatial(r) => &r.js.mee,
            NominalJointDynamics::FiniteElement(f) => &f.mee,
        }
    }
}
