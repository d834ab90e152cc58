//! The rigid-body reduction of a rigidified *spatial* mechanism and its
//! recursive Newton–Euler inverse dynamics: the nominal outputs `u0[i]`,
//! `Mee[i,j]` at any time for a cost independent of the mesh (the spatial
//! counterpart of [`super::rigid`], whose topology it shares:
//! [`Topology::of`]).
//!
//! **Reduction** ([`SpatialRigidTree::from_mechanism`]). The bodies and the
//! joint tree are those of [`Topology::of`]. Body b has the reference point
//! O_b (its joint's child-side node) and the rotation R_b from the initial
//! configuration, so node n of b moves as r_n = r_O + R_b ρ_n,
//! ρ_n = r_n(0) − O_b(0), and its orientation as R_n = R_b R_n(0). In the
//! initial configuration a rigid velocity (v_O, ω) of b gives the nodal rates
//! ṙ_n = v_O + ω × ρ_n and λ̇_n = ½ E(λ_n)ᵀ ω (ω = 2 E λ̇, E Eᵀ = I), and the
//! mechanism's kinetic energy (constant mass matrix and the
//! configuration-dependent inertia of every element: rotary inertia of
//! beams, nodal inertia tensors J, the cubic mass) is then the quadratic form
//! T = ½ (v_O, ω)ᵀ M₆ (v_O, ω), read off exactly by polarisation of
//! [`Evaluator::kinetic_energy`] over the six unit rates and their pairwise
//! sums. Every element being objective, the body-frame M₆ is the same in
//! every orientation, and it must have the rigid-body form
//! M₆ = [[m I, −[h×]], [[h×], J_O]]: mass m [kg], first moment h = m c about
//! O_b [kg m], inertia J_O about O_b [kg m²], all in the initial orientation
//! (checked to 1e-12 of max|M₆|, else the reduction is refused). The kinetic
//! energy of all bodies moving at once must be the sum of theirs (no mass
//! coupling between bodies; checked).
//!
//! Loads: the constant nodal forces f_n (gravity of the constant mass, nodal
//! loads) and the gravity of the configuration-dependent masses
//! (−[`ElementModel::inertia_force`] at rest in the initial configuration)
//! on the position coordinates are constant global forces at body-fixed
//! points: resultant F = Σ f_n [N] and moment about O_b
//! Σ (R_b ρ_n) × f_n = ε_ijk (R_b Aᵀ)_jk with A = Σ f_n ρ_nᵀ [N m]. Loads
//! on Euler parameters (global moments ½ E(λ_n) f_λ) must cancel on every
//! body, as the cubic beam's gravity moments ±ρA l² (t × g)/12 at its two
//! nodes do under a rigid motion (else the reduction is refused: a nodal
//! moment is not modelled).
//!
//! **Inverse dynamics** ([`SpatialRigidDynamics::eval`]), global frame. A
//! joint of sign s (+1: the child is the hinge's q side) with unit axis a
//! (initial orientation; fixed in both bodies), rotation e and e₀ its value
//! in the initial configuration: R_c = R_P Rot(a, s (e − e₀)), z = R_P a.
//! Outward (parents first; ground ω = ω̇ = a = 0, R = I):
//! ω_c = ω_P + s ė z, ω̇_c = ω̇_P + s ë z + ω_P × (s ė z),
//! a_c = a_P + ω̇_P × d + ω_P × (ω_P × d), d = R_P d_c the offset of O_c
//! from O_P. Inward (children first), with h_g = R_c h, J_g = R_c J_O R_cᵀ:
//! f_c = m a_c + ω̇_c × h_g + ω_c × (ω_c × h_g) − F + Σ_children f,
//! n_c = J_g ω̇_c + ω_c × (J_g ω_c) + h_g × a_c − M_ext + Σ_children
//! (n + d × f). The joint transmits s z·n_c: the reaction of a prescribed
//! joint and, plus the hinge spring and damper k (e − 0) + c ė as in the
//! engine, the residual of a joint DOF at u = 0. M̄ee0 column b is the same
//! pass with q̈ = 1_b and no velocity, prescribed acceleration or load.
//!
//! Contract: equal to the rigidified finite-element evaluation
//! ([`super::nominal::NominalDynamics`]) to rounding; no allocation in `eval`.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use crate::engine::dynamics::Evaluator;
use crate::engine::element::{ElementModel, MAX_COORDS, MAX_DEFS};
use crate::engine::model::{Mechanism, NodeId, NodeKind};
use crate::engine::spatial::{quat_mul, rotate};

use super::linearize::NominalMotion;
use super::rigid::{joint_space_outputs, JointDrive, JointSpace, NewtonEuler, Topology};

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];

/// One moving rigid body of the spatial reduction (module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct SpatialBody {
    /// Parent body (None: the ground).
    pub parent: Option<usize>,
    pub drive: JointDrive,
    /// +1: the body is the hinge's q side, −1: its p side.
    pub sign: f64,
    /// Hinge spring k [N m/rad] and damper c [N m s/rad] on e.
    pub spring: f64,
    pub damper: f64,
    /// e in the initial configuration [rad].
    pub e0: f64,
    /// Unit joint axis a in the initial orientation.
    pub axis: V3,
    /// Offset d of O_b from the parent's reference point, initial orientation
    /// (parent ground: the absolute initial position) [m].
    pub offset: V3,
    /// m [kg], h [kg m], J_O [kg m²] (about O_b, initial orientation).
    pub mass: f64,
    pub first_moment: V3,
    pub inertia: M3,
    /// Resultant F [N] and A = Σ f_n ρ_nᵀ [N m] of the constant loads.
    pub force: V3,
    pub load_moment: M3,
}

/// The rigidified spatial mechanism as a tree of rigid bodies (parents
/// before children).
#[derive(Clone, Debug, PartialEq)]
pub struct SpatialRigidTree {
    pub bodies: Vec<SpatialBody>,
    /// Body of each joint DOF, of each prescribed deformation.
    pub dof_body: Vec<usize>,
    pub prescribed_body: Vec<usize>,
    /// Joint DOF of each actuator.
    pub actuated: Vec<usize>,
    /// Per node: its body (None: ground) and its offset ρ from the body's
    /// reference point in the initial configuration [m]
    /// ([`SpatialRigidTree::configuration`]).
    pub nodes: Vec<(Option<usize>, V3)>,
}

/// The pose of one body in [`SpatialRigidTree::configuration`]: Euler
/// parameters λ_b of R_b (from the initial orientation) and the position of
/// O_b [m].
pub type BodyPose = [f64; 7];

#[inline]
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
fn mv(m: &M3, v: V3) -> V3 {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

#[inline]
fn mm(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// a bᵀ-free product a bᵀ: (a Bᵀ) for 3×3.
#[inline]
fn mmt(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2];
        }
    }
    c
}

const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Rot(a, θ) = I + sin θ [a×] + (1 − cos θ) [a×]² for a unit a.
fn rodrigues(a: V3, theta: f64) -> M3 {
    let (s, c) = theta.sin_cos();
    let k = [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]];
    let k2 = mm(&k, &k);
    let mut r = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] += s * k[i][j] + (1.0 - c) * k2[i][j];
        }
    }
    r
}

impl SpatialRigidTree {
    /// Reduce a rigidified spatial mechanism (module doc). Error (a sentence)
    /// if a node is planar, the structure is not a tree of rigid bodies on
    /// revolute joints rooted at the ground, the kinetic energy does not
    /// have the rigid-body form, or a load acts on a rotation coordinate (also
    /// a nodal moment, [`Mechanism::moments`]: the finite-element evaluation
    /// then gives u0, M̄ee0).
    pub fn from_mechanism(mech: &Mechanism) -> Result<SpatialRigidTree, String> {
        let nn = mech.n_nodes();
        if (0..nn).any(|n| mech.node_kind(NodeId(n)) == NodeKind::Planar) {
            return Err("the spatial rigid-body reduction needs spatial nodes".into());
        }
        if !mech.moments().is_empty() {
            // (their generalised forces 2 E(λ)ᵀM are not in `force()`)
            return Err(
                "a nodal moment on an Euler node is not modelled in the rigid-body reduction"
                    .into(),
            );
        }
        let topo = Topology::of(mech)?;
        let x0 = mech.initial_coords();
        let pos = |n: usize| -> V3 {
            let p = mech.node_position(NodeId(n));
            [0, 1, 2].map(|k| p[k].map_or(0.0, |c| x0[c]))
        };
        let lambda = |n: usize| -> Option<[f64; 4]> {
            let off = mech.node_kind(NodeId(n)).euler_offset()?;
            let a = mech.node_coords(NodeId(n)).start + off;
            Some([x0[a], x0[a + 1], x0[a + 2], x0[a + 3]])
        };
        let mut bodies: Vec<SpatialBody> = Vec::new();
        let mut origin: Vec<V3> = Vec::new();
        for tj in &topo.joints {
            let el = &mech.elements()[tj.element];
            let (_, axis_p) = el
                .kind
                .joint_rotation()
                .ok_or("a joint without a rotation")?;
            let lp = lambda(el.nodes[0].0).ok_or("a hinge on a node without orientation")?;
            let a = rotate(&lp, axis_p);
            let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            let mut xe = [0.0; MAX_COORDS];
            for (o, &c) in xe.iter_mut().zip(&el.coords) {
                *o = x0[c];
            }
            let nd = el.kind.n_defs();
            let mut e = [0.0; MAX_DEFS];
            el.kind
                .deformations_near(&xe[..el.coords.len()], &[0.0; MAX_DEFS][..nd], &mut e[..nd]);
            let o = pos(tj.node.0);
            let offset = match tj.parent {
                Some(b) => [0, 1, 2].map(|k| o[k] - origin[b][k]),
                None => o,
            };
            origin.push(o);
            bodies.push(SpatialBody {
                parent: tj.parent,
                drive: tj.drive,
                sign: tj.sign,
                spring: el.stiffness[0],
                damper: el.damping[0],
                e0: e[0],
                axis: a.map(|v| v / na),
                offset,
                mass: 0.0,
                first_moment: [0.0; 3],
                inertia: [[0.0; 3]; 3],
                force: [0.0; 3],
                load_moment: [[0.0; 3]; 3],
            });
        }
        // M₆ of every body by polarisation of the kinetic energy
        let mut ev = Evaluator::<f64>::new(mech);
        ev.kin.x.copy_from_slice(x0);
        let body_of = &topo.body_of_node;
        // nodal rates of the rigid velocities u[b] = (v_O, ω) of the bodies
        let mut energy = |u: &dyn Fn(usize) -> [f64; 6]| -> f64 {
            ev.kin.xd.fill(0.0);
            for n in 0..nn {
                let Some(b) = body_of[n] else { continue };
                let w = u(b);
                let (v, om) = ([w[0], w[1], w[2]], [w[3], w[4], w[5]]);
                let rho = [0, 1, 2].map(|k| pos(n)[k] - origin[b][k]);
                let r = add(v, cross(om, rho));
                let p = mech.node_position(NodeId(n));
                for k in 0..3 {
                    if let Some(c) = p[k] {
                        ev.kin.xd[c] = r[k];
                    }
                }
                if let Some(l) = lambda(n) {
                    // λ̇ = ½ E(λ)ᵀ ω = ½ [−λv·ω, λ0 ω − λv × ω]
                    let lv = [l[1], l[2], l[3]];
                    let c = cross(lv, om);
                    let a = mech.node_coords(NodeId(n)).start
                        + mech.node_kind(NodeId(n)).euler_offset().unwrap_or(3);
                    ev.kin.xd[a] = -0.5 * (lv[0] * om[0] + lv[1] * om[1] + lv[2] * om[2]);
                    for k in 0..3 {
                        ev.kin.xd[a + 1 + k] = 0.5 * (l[0] * om[k] - c[k]);
                    }
                }
            }
            ev.kinetic_energy(mech)
        };
        let unit = |k: usize| {
            let mut w = [0.0; 6];
            w[k] = 1.0;
            w
        };
        let nb = bodies.len();
        let mut total_sum = 0.0;
        for b in 0..nb {
            let mut m6 = [[0.0; 6]; 6];
            let mut tk = [0.0; 6];
            for k in 0..6 {
                tk[k] = energy(&|c| if c == b { unit(k) } else { [0.0; 6] });
                m6[k][k] = 2.0 * tk[k];
            }
            for k in 0..6 {
                for l in k + 1..6 {
                    let mut w = unit(k);
                    w[l] = 1.0;
                    let t = energy(&|c| if c == b { w } else { [0.0; 6] });
                    m6[k][l] = t - tk[k] - tk[l];
                    m6[l][k] = m6[k][l];
                }
            }
            let big = m6.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            let tol = 1e-12 * big.max(f64::MIN_POSITIVE);
            let m = (m6[0][0] + m6[1][1] + m6[2][2]) / 3.0;
            for i in 0..3 {
                for j in 0..3 {
                    let want = if i == j { m } else { 0.0 };
                    if (m6[i][j] - want).abs() > tol {
                        return Err("a body's translational mass is not isotropic".into());
                    }
                }
            }
            // coupling block −[h×]: h = (C[1][2], −C[0][2], −C[1][0])
            let c = |i: usize, j: usize| m6[i][3 + j];
            let h = [c(1, 2), -c(0, 2), -c(1, 0)];
            let skew = [[0.0, h[2], -h[1]], [-h[2], 0.0, h[0]], [h[1], -h[0], 0.0]];
            for i in 0..3 {
                for j in 0..3 {
                    if (c(i, j) - skew[i][j]).abs() > tol {
                        return Err("a body's mass coupling is not a first moment".into());
                    }
                }
            }
            let body = &mut bodies[b];
            body.mass = m;
            body.first_moment = h;
            for i in 0..3 {
                for j in 0..3 {
                    body.inertia[i][j] = m6[3 + i][3 + j];
                }
            }
            total_sum += tk.iter().sum::<f64>() + {
                // the energy of all six unit rates at once, for the check below
                let mut s = 0.0;
                for k in 0..6 {
                    for l in k + 1..6 {
                        s += m6[k][l];
                    }
                }
                s
            };
        }
        let all = energy(&|_| [1.0; 6]);
        if (all - total_sum).abs() > 1e-10 * all.abs().max(total_sum.abs()).max(f64::MIN_POSITIVE) {
            return Err("the mass matrix couples two bodies".into());
        }
        // loads: constant nodal forces and the gravity of the configuration
        // masses at rest in the initial configuration
        let mut f = mech.force().to_vec();
        let (zero, mut fe) = ([0.0; MAX_COORDS], [0.0; MAX_COORDS]);
        for el in mech.elements() {
            let n = el.coords.len();
            let mut xe = [0.0; MAX_COORDS];
            for (o, &c) in xe.iter_mut().zip(&el.coords) {
                *o = x0[c];
            }
            fe[..n].fill(0.0);
            if el.kind.inertia_force(
                mech.mass_model(),
                mech.gravity(),
                &xe[..n],
                &zero[..n],
                &zero[..n],
                &mut fe[..n],
            ) {
                for a in 0..n {
                    f[el.coords[a]] -= fe[a];
                }
            }
        }
        let fmax = f.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut couple = vec![[0.0; 3]; nb];
        for n in 0..nn {
            let Some(b) = body_of[n] else { continue };
            if let Some(off) = mech.node_kind(NodeId(n)).euler_offset() {
                // the global moment ½ E(λ) f_λ of the load on λ
                let a = mech.node_coords(NodeId(n)).start + off;
                let (l, w) = (&x0[a..a + 4], &f[a..a + 4]);
                let c = cross([l[1], l[2], l[3]], [w[1], w[2], w[3]]);
                for k in 0..3 {
                    couple[b][k] += 0.5 * (-(l[1 + k] * w[0]) + l[0] * w[1 + k] + c[k]);
                }
            }
            let p = mech.node_position(NodeId(n));
            let fn_ = [0, 1, 2].map(|k| p[k].map_or(0.0, |c| f[c]));
            let rho = [0, 1, 2].map(|k| pos(n)[k] - origin[b][k]);
            let body = &mut bodies[b];
            body.force = add(body.force, fn_);
            for i in 0..3 {
                for j in 0..3 {
                    body.load_moment[i][j] += fn_[i] * rho[j];
                }
            }
        }
        let tol = 1e-12 * fmax * mech.length_scale();
        if couple.iter().flatten().any(|c| c.abs() > tol) {
            return Err("a resultant moment on a body's rotation coordinates".into());
        }
        let nodes = (0..nn)
            .map(|n| match body_of[n] {
                Some(b) => (Some(b), [0, 1, 2].map(|k| pos(n)[k] - origin[b][k])),
                None => (None, [0.0; 3]),
            })
            .collect();
        Ok(SpatialRigidTree {
            bodies,
            dof_body: topo.dof_body,
            prescribed_body: topo.prescribed_body,
            actuated: mech.actuated_joints().to_vec(),
            nodes,
        })
    }

    /// The nodal coordinates `x` of `mech` (the rigidified mechanism this
    /// tree reduces) at the joint values `q` (indexed by DOF) and the
    /// prescribed values `presc` ([`Mechanism::prescribed_motion`]): the
    /// exact rigid configuration, r_n = O_b + R_b ρ_n and λ_n = λ_b ⊗ λ_n(0)
    /// for a node of body b, the initial coordinates `x0` for a ground node
    /// (module doc: λ_c = λ_P ⊗ (cos θ/2, sin θ/2 a), θ = s (e − e₀),
    /// O_c = O_P + R_P d_c; continuous in e, so the Euler parameters keep
    /// the sign a continuation from the initial configuration gives them).
    /// `work` holds one [`BodyPose`] per body. No allocation.
    pub fn configuration(
        &self,
        mech: &Mechanism,
        q: &[f64],
        presc: &[[f64; 3]],
        x0: &[f64],
        work: &mut [BodyPose],
        x: &mut [f64],
    ) {
        for (b, body) in self.bodies.iter().enumerate() {
            let e = match body.drive {
                JointDrive::Dof(k) => q[k],
                JointDrive::Prescribed(i) => presc[i][0],
            };
            let (lp, op) = match body.parent {
                Some(p) => {
                    let w = work[p];
                    ([w[0], w[1], w[2], w[3]], [w[4], w[5], w[6]])
                }
                None => ([1.0, 0.0, 0.0, 0.0], [0.0; 3]),
            };
            let half = 0.5 * body.sign * (e - body.e0);
            let (sh, ch) = half.sin_cos();
            let a = body.axis;
            let l = quat_mul(lp, [ch, sh * a[0], sh * a[1], sh * a[2]]);
            let d = rotate(&lp, body.offset);
            work[b] = [
                l[0],
                l[1],
                l[2],
                l[3],
                op[0] + d[0],
                op[1] + d[1],
                op[2] + d[2],
            ];
        }
        for (n, &(b, rho)) in self.nodes.iter().enumerate() {
            let id = NodeId(n);
            let range = mech.node_coords(id);
            let Some(b) = b else {
                x[range.clone()].copy_from_slice(&x0[range]);
                continue;
            };
            let w = work[b];
            let lb = [w[0], w[1], w[2], w[3]];
            let r = rotate(&lb, rho);
            for (k, c) in mech.node_position(id).into_iter().enumerate() {
                if let Some(c) = c {
                    x[c] = w[4 + k] + r[k];
                }
            }
            if let Some(off) = mech.node_kind(id).euler_offset() {
                let a = range.start + off;
                let l0 = [x0[a], x0[a + 1], x0[a + 2], x0[a + 3]];
                x[a..a + 4].copy_from_slice(&quat_mul(lb, l0));
            }
        }
    }
}

/// Workspace of the recursive inverse dynamics of one [`SpatialRigidTree`]
/// (allocated once; [`SpatialRigidDynamics::eval`] does not allocate).
#[derive(Clone, Debug)]
pub struct SpatialRigidDynamics {
    pub tree: Arc<SpatialRigidTree>,
    mech: Arc<Mechanism>,
    /// The joint states and the outputs (u0, M̄ee0, reactions).
    pub js: JointSpace,
    /// Per body: R_b, J_g; z = R_P a, d = R_P d_b, h_g, ω, ω̇, a_O, f, n.
    rot: Vec<M3>,
    jg: Vec<M3>,
    z: Vec<V3>,
    d: Vec<V3>,
    hg: Vec<V3>,
    mext: Vec<V3>,
    omega: Vec<V3>,
    omegad: Vec<V3>,
    acc: Vec<V3>,
    f: Vec<V3>,
    n: Vec<V3>,
}

impl SpatialRigidDynamics {
    /// The workspace for `tree`, the reduction of `mech`.
    pub fn new(tree: Arc<SpatialRigidTree>, mech: Arc<Mechanism>) -> SpatialRigidDynamics {
        let nb = tree.bodies.len();
        let nj = tree.dof_body.len();
        let na = tree.actuated.len();
        let v = || vec![[0.0; 3]; nb];
        SpatialRigidDynamics {
            js: JointSpace::new(nb, nj, tree.prescribed_body.len(), na),
            rot: vec![IDENTITY; nb],
            jg: vec![IDENTITY; nb],
            z: v(),
            d: v(),
            hg: v(),
            mext: v(),
            omega: v(),
            omegad: v(),
            acc: v(),
            f: v(),
            n: v(),
            tree,
            mech,
        }
    }

    /// One Newton–Euler pass (module doc) into `self.torque`: with `full`
    /// the joint rates of `self.e` and the loads; otherwise only ë.
    fn pass(&mut self, full: bool) {
        let bodies = &self.tree.bodies;
        for (b, body) in bodies.iter().enumerate() {
            let [_, ed, edd] = self.js.e[b];
            let s = body.sign;
            let (w_p, wd_p, a_p) = match body.parent {
                Some(p) => (self.omega[p], self.omegad[p], self.acc[p]),
                None => ([0.0; 3], [0.0; 3], [0.0; 3]),
            };
            let (z, d) = (self.z[b], self.d[b]);
            let mut wd = add(wd_p, scale(z, s * edd));
            let mut a = add(a_p, cross(wd_p, d));
            let w = if full {
                let rel = scale(z, s * ed);
                wd = add(wd, cross(w_p, rel));
                a = add(a, cross(w_p, cross(w_p, d)));
                add(w_p, rel)
            } else {
                [0.0; 3]
            };
            self.omega[b] = w;
            self.omegad[b] = wd;
            self.acc[b] = a;
            self.f[b] = [0.0; 3];
            self.n[b] = [0.0; 3];
        }
        for b in (0..bodies.len()).rev() {
            let body = &bodies[b];
            let (w, wd, a, hg) = (self.omega[b], self.omegad[b], self.acc[b], self.hg[b]);
            let jg = &self.jg[b];
            let mut f = add(scale(a, body.mass), cross(wd, hg));
            let mut n = add(mv(jg, wd), cross(hg, a));
            if full {
                f = add(f, cross(w, cross(w, hg)));
                f = add(f, scale(body.force, -1.0));
                n = add(n, cross(w, mv(jg, w)));
                n = add(n, scale(self.mext[b], -1.0));
            }
            f = add(f, self.f[b]);
            n = add(n, self.n[b]);
            let z = self.z[b];
            self.js.torque[b] = body.sign * (z[0] * n[0] + z[1] * n[1] + z[2] * n[2]);
            if let Some(p) = body.parent {
                self.f[p] = add(self.f[p], f);
                self.n[p] = add(self.n[p], add(n, cross(self.d[b], f)));
            }
        }
    }

    /// u0(t), M̄ee0(t), the DOF residuals and prescribed reactions of the
    /// nominal motion at t into the public fields. No allocation.
    pub fn eval(&mut self, t: f64, nominal: &NominalMotion) {
        let tree = self.tree.clone();
        self.js
            .load(t, nominal, &self.mech, tree.bodies.iter().map(|b| b.drive));
        for (b, body) in tree.bodies.iter().enumerate() {
            let e = self.js.e[b];
            let rp = match body.parent {
                Some(p) => self.rot[p],
                None => IDENTITY,
            };
            self.z[b] = mv(&rp, body.axis);
            self.d[b] = mv(&rp, body.offset);
            let r = mm(&rp, &rodrigues(body.axis, body.sign * (e[0] - body.e0)));
            self.hg[b] = mv(&r, body.first_moment);
            self.jg[b] = mmt(&mm(&r, &body.inertia), &r);
            // M_ext,i = ε_ijk (R Aᵀ)_jk
            let ra = mmt(&r, &body.load_moment);
            self.mext[b] = [
                ra[1][2] - ra[2][1],
                ra[2][0] - ra[0][2],
                ra[0][1] - ra[1][0],
            ];
            self.rot[b] = r;
        }
        let bodies = &tree.bodies;
        joint_space_outputs(
            self,
            bodies.len(),
            |b| (bodies[b].drive, bodies[b].spring, bodies[b].damper),
            &tree.dof_body,
            &tree.prescribed_body,
            &tree.actuated,
        );
    }
}

impl NewtonEuler for SpatialRigidDynamics {
    fn pass(&mut self, full: bool) {
        SpatialRigidDynamics::pass(self, full)
    }
    fn joint_space(&mut self) -> &mut JointSpace {
        &mut self.js
    }
}
