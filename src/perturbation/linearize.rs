//! Steps 1 and 2 of the perturbation method (slides 4–5, method.md §4):
//! the nominal rigid-link motion and the linearised equations along it.
//!
//! Pipeline per grid time t (each stage reads the immutable mechanisms and
//! writes the [`LinearPoint`] workspace):
//!
//! 1. **nominal** — q0(t) = (e0(t), ε ≡ 0) from the nominal joint motions;
//!    inverse dynamics of the *rigidified* mechanism ([`rigidify`]: every
//!    flexible deformation made rigid) gives the feedforward u0(t) of the
//!    actuated joints and the stress resultants σ0(t) of *all* deformations
//!    (reactions of rigid ones included); σεm0 = σ0 on the flexible DOFs is
//!    the internal excitation, τ0 the reactions of the prescribed joints.
//! 2. **linearise** — the full (flexible) mechanism's residual
//!    R(q, q̇, q̈, t, u) (the engine's one residual, also used by the
//!    nonlinear integrator) differentiated at q0 by its tangent-linear stage
//!    ([`Directional`]: f64 LU of the point, element-local dual numbers), one
//!    direction per column: M0 = ∂R/∂q̈, C0 + D0 = ∂R/∂q̇, K = ∂R/∂q, split
//!    in the same pass into Kεε + G0 + N0 (as
//!    [`crate::engine::dynamics::stiffness_split`]); the same directions give
//!    the sensitivities of the prescribed-joint reactions (dtau rows).
//!    D0 = ∂σ_el/∂ε̇ (element damping matrices) is separated from C0.
//!
//! The linearised equations are then (slide 6)
//! M0 δq̈ + (C0 + D0) δq̇ + (Kεε + G0 + N0) δq = [δu; σεm0],
//! δτ_p = Rp_q̈ δq̈ + Rp_q̇ δq̇ + Rp_q δq for every prescribed joint p.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::fmt;
use std::sync::Arc;

use crate::engine::dynamics::{Directional, Evaluator, Inputs};
use crate::engine::element::ElementModel;
use crate::engine::model::{DefKind, DofKind, Mechanism};
use crate::engine::output::OutputGeometry;
use crate::engine::scene::{JointDrive, MechanismScene, Start};
use crate::engine::trajectory::Trajectory;

use super::rigid::Reduction;
use super::rigid_spatial::BodyPose;

/// An error of the perturbation method: what failed, at which time.
#[derive(Clone, Debug, PartialEq)]
pub struct PerturbationError(pub String);

impl fmt::Display for PerturbationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PerturbationError {}

fn err(m: impl Into<String>) -> PerturbationError {
    PerturbationError(m.into())
}

/// The rigidified copy of `mech`: every `Flexible` deformation becomes
/// `Rigid` (held at 0, its stress a reaction); the DOFs are the joints only.
///
/// Contract: joint DOFs keep their indices (they come first in q), so the
/// actuator map and the first joint are unchanged; prescribed deformations
/// are untouched.
pub fn rigidify(mech: &Mechanism) -> Mechanism {
    let mut r = mech.clone();
    for d in r.defs.iter_mut() {
        if d.kind == DefKind::Flexible {
            d.kind = DefKind::Rigid;
            d.dof = None;
        }
    }
    r.dofs.retain(|d| d.kind != DofKind::Flexible);
    r
}

/// What drives a joint column `e[i]`/`tau[i]` of the results.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointRole {
    /// Prescribed: δe ≡ 0, dtau = reaction perturbation; index into the
    /// prescribed deformations.
    Prescribed { index: usize },
    /// Actuated joint DOF `dof` driven by actuator `actuator`.
    Actuated { actuator: usize, dof: usize },
}

/// One joint hinge of the scene (file order) as seen by the perturbation
/// method.
#[derive(Clone, Debug)]
pub struct JointColumn {
    pub name: String,
    /// Global deformation index of the hinge rotation.
    pub deformation: usize,
    pub role: JointRole,
    /// Nominal motion e0(t) [rad].
    pub motion: Arc<Trajectory>,
}

/// The nominal joint motion of a scene and how its joints are driven.
#[derive(Clone, Debug)]
pub struct NominalMotion {
    /// Nominal motion of joint DOF k (index = DOF index, joints first in q).
    dof_motion: Vec<Arc<Trajectory>>,
    pub joints: Vec<JointColumn>,
}

impl NominalMotion {
    /// Read the nominal motions: prescribed hinges follow their motion,
    /// actuated joints the motion named in `[[actuators]]` (or on the hinge).
    ///
    /// Errors: a passive joint DOF or an actuated joint without a nominal
    /// motion (the perturbation method needs e0(t) for every joint).
    pub fn from_scene(scene: &MechanismScene) -> Result<NominalMotion, PerturbationError> {
        let mech = &scene.mechanism;
        let nj = mech
            .dofs()
            .iter()
            .filter(|d| matches!(d.kind, DofKind::Joint { .. }))
            .count();
        let mut dof_motion: Vec<Option<Arc<Trajectory>>> = vec![None; nj];
        let mut joints = Vec::new();
        let mut n_presc = 0;
        for j in &scene.joints {
            let d = mech.elements()[j.element.0].def_start;
            let dof = mech.deformations()[d].dof;
            match (&j.drive, dof) {
                (JointDrive::Prescribed(m), _) => {
                    let index = mech
                        .prescribed
                        .iter()
                        .position(|&p| p == d)
                        .ok_or_else(|| {
                            err(format!(
                                "hinge `{}`: prescribed but not in the prescribed list",
                                j.name
                            ))
                        })?;
                    n_presc += 1;
                    joints.push(JointColumn {
                        name: j.name.clone(),
                        deformation: d,
                        role: JointRole::Prescribed { index },
                        motion: m.clone(),
                    });
                }
                (
                    JointDrive::Actuated {
                        actuator,
                        nominal: Some(m),
                    },
                    Some(k),
                ) => {
                    dof_motion[k] = Some(m.clone());
                    joints.push(JointColumn {
                        name: j.name.clone(),
                        deformation: d,
                        role: JointRole::Actuated {
                            actuator: *actuator,
                            dof: k,
                        },
                        motion: m.clone(),
                    });
                }
                (JointDrive::Actuated { nominal: None, .. }, _) => {
                    return Err(err(format!(
                        "actuated hinge `{}` has no nominal motion (expected `motion` in its \
                         [[actuators]] entry or on the hinge: the perturbation method linearises \
                         about e0(t))",
                        j.name
                    )))
                }
                _ => {
                    return Err(err(format!(
                        "hinge `{}` is a passive joint (expected prescribed or actuated with a \
                         nominal motion: the perturbation method needs e0(t) for every joint)",
                        j.name
                    )))
                }
            }
        }
        let _ = n_presc;
        let dof_motion = dof_motion
            .into_iter()
            .enumerate()
            .map(|(k, m)| {
                m.ok_or_else(|| {
                    err(format!(
                        "joint DOF {} has no nominal motion (expected an actuated hinge with a motion)",
                        k + 1
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(NominalMotion { dof_motion, joints })
    }

    /// The time [s] from which every nominal joint motion (prescribed and
    /// actuated) is at rest for good (constant, zero rate and acceleration),
    /// if there is one: the nominal configuration, u0, σ0 and every matrix of
    /// the linearisation are then constant (the loads and gravity are).
    pub fn rest_time(&self) -> Option<f64> {
        self.joints
            .iter()
            .try_fold(f64::NEG_INFINITY, |t, j| Some(t.max(j.motion.rest_time()?)))
    }

    /// Largest nominal joint travel max_j |e0_j(b) − e0_j(a)| [rad] between
    /// times a and b [s].
    pub fn travel(&self, a: f64, b: f64) -> f64 {
        self.joints.iter().fold(0.0, |m, j| {
            let d = (j.motion.eval(b)[0] - j.motion.eval(a)[0]).abs();
            if d.is_nan() {
                f64::INFINITY
            } else {
                m.max(d)
            }
        })
    }

    /// Number of joint DOFs (the first entries of q).
    pub fn n_joint_dofs(&self) -> usize {
        self.dof_motion.len()
    }

    /// q0, q̇0, q̈0 at t in the layout of q (length ≥ n_joint_dofs; flexible
    /// entries are set to 0).
    pub fn eval(&self, t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        q.fill(0.0);
        qd.fill(0.0);
        qdd.fill(0.0);
        for (k, m) in self.dof_motion.iter().enumerate() {
            let [e, ed, edd] = m.eval(t);
            q[k] = e;
            qd[k] = ed;
            qdd[k] = edd;
        }
    }
}

/// The linearisation at one time of the nominal trajectory. Matrices are
/// n×n row-major (n = n_dofs of the flexible mechanism), reaction rows
/// n_p×n, output rows (2 per output point, x then y) × n.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearPoint {
    pub t: f64,
    /// M0 = ∂R/∂q̈ [kg, kg m, kg m²].
    pub m: Vec<f64>,
    /// C0: velocity sensitivity ∂R/∂q̇ − D0 (Coriolis, gyroscopic).
    pub c: Vec<f64>,
    /// D0 = ∂σ_el/∂q̇: deformation (and hinge) damping.
    pub d: Vec<f64>,
    /// Kεε = ∂σ_el/∂q: structural stiffness (flexible DOFs, hinge springs).
    pub kee: Vec<f64>,
    /// G0: geometric stiffening, linear in σ0.
    pub g: Vec<f64>,
    /// N0: dynamic stiffening/softening.
    pub n0: Vec<f64>,
    /// ∂R/∂q as computed by the dual tangent (= Kεε + G0 + N0).
    pub k_total: Vec<f64>,
    /// Right-hand side σεm0 on the flexible DOFs (0 on joint rows) [N or N m].
    pub sigma: Vec<f64>,
    /// Feedforward u0 of each actuator [N m].
    pub u0: Vec<f64>,
    /// Nominal reaction τ0 of each prescribed joint [N m].
    pub tau0: Vec<f64>,
    /// Reaction sensitivities ∂τ_p/∂q̈, ∂τ_p/∂q̇, ∂τ_p/∂q.
    pub rm: Vec<f64>,
    pub rc: Vec<f64>,
    pub rk: Vec<f64>,
    /// Nominal offsets r_P − r_J (x, y, z) of the output points from the
    /// first joint's node, in the frame of the first joint (rotated by
    /// −e0_J(t) about its axis, so they interpolate well while the mechanism
    /// turns), then the absolute position of that node (last triple) [m]
    /// ([`OutputGeometry`]).
    pub x0: Vec<f64>,
    /// Their first-order transfer rows ∂(r_P − r_J)/∂q, same frame, then
    /// ∂r_J/∂q (same row order as `x0`).
    pub dfx: Vec<f64>,
    /// All nominal stress resultants σ0 of the rigidified model (one per
    /// deformation; reactions of rigid deformations included).
    pub sigma0: Vec<f64>,
}

/// Workspace of the linearisation along a nominal trajectory (allocated
/// once; [`Linearizer::at`] does not allocate).
///
/// Newton starts: when the rigidified mechanism reduces to rigid bodies
/// ([`Reduction`]: planar or spatial), the kinematics of every point start from the exact rigid
/// configuration at e0(t) (the nominal ε = 0 configuration of both models),
/// so a point depends on t only, not on the points before it (grid points
/// can be computed in any order or in parallel, bit for bit the same);
/// otherwise from the previous point extrapolated to t.
#[derive(Clone)]
pub struct Linearizer {
    pub mech: Arc<Mechanism>,
    pub rigid: Arc<Mechanism>,
    pub nominal: NominalMotion,
    ev_rigid: Evaluator<f64>,
    ev: Evaluator<f64>,
    dir: Directional,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    r: Vec<f64>,
    rr: Vec<f64>,
    zero_u: Vec<f64>,
    /// u0 of the current point (inputs of the flexible residual).
    u_nom: Vec<f64>,
    /// Positions of the output points and the first joint's frame.
    pub geometry: OutputGeometry,
    /// Coordinate indices (x, y, z; None: 0) of the output points, then of
    /// the frame node.
    out_coords: Vec<Option<usize>>,
    /// Joint column of the first joint (frame of the output offsets).
    frame_joint: Option<usize>,
    pub point: LinearPoint,
    /// Times [s] of the converged kinematics held by `ev_rigid` and `ev`
    /// (Newton predictor of the next point).
    t_rigid: Option<f64>,
    t_flex: Option<f64>,
    /// The rigid-body reduction (exact Newton starts) and its workspaces.
    tree: Option<Reduction>,
    tree_work: Vec<[f64; 5]>,
    spatial_work: Vec<BodyPose>,
    presc: Vec<[f64; 3]>,
    /// See [`Linearizer::start_coords`].
    start_x: Vec<f64>,
    /// The scene's `[simulation] start` ([`super::statics`]).
    pub start: Start,
}

/// Longest step [s] over which the kinematics of the previous point are
/// extrapolated (second-order Taylor) as the Newton start of the next one.
const PREDICT_MAX_STEP: f64 = 0.2;

/// x ← x + ẋ dt + ½ ẍ dt² from the point converged at `from` (if any and
/// 0 < dt ≤ [`PREDICT_MAX_STEP`]); records `t` as the new time.
fn predict_to(ev: &mut Evaluator<f64>, mech: &Mechanism, from: &mut Option<f64>, t: f64) {
    if let Some(t0) = *from {
        let dt = t - t0;
        if dt > 0.0 && dt <= PREDICT_MAX_STEP {
            ev.kin.predict(mech, dt);
        }
    }
    *from = None;
}

/// Largest nominal joint travel [rad] between two points of the
/// continuation of [`continue_kinematics`].
pub const CONTINUATION_TRAVEL: f64 = 0.1;

/// Most points of one continuation of [`continue_kinematics`] (a documented
/// limit: a start time whose nominal joints travel more than about
/// `CONTINUATION_TRAVEL · MAX_CONTINUATION_POINTS` = 10⁴ rad from t = 0 is
/// refused).
pub const MAX_CONTINUATION_POINTS: usize = 100_000;

/// Converge the kinematics of `ev` (of `mech`: the rigidified mechanism or
/// the flexible one at ε = 0, whose nodal coordinates are the same) at the
/// nominal configuration of time `t` [s] by continuation along the nominal
/// motion from t = 0: the first solve starts from the scene's initial
/// configuration at t = 0 (as a direct solve at t = 0 does), each next one
/// from the previous solution, at times whose nominal joint travel from the
/// previous one is at most [`CONTINUATION_TRAVEL`] (steps halved on a
/// failed Newton iteration, doubled after a success). Only the nominal
/// joint values matter (the rigid configuration is a function of e0), so
/// the steps are long where the motion rests.
///
/// Errors: the kinematics fails at t = 0 or cannot be continued (a
/// singular configuration on the way), or more than
/// [`MAX_CONTINUATION_POINTS`] points are needed. Allocates (set-up only).
pub fn continue_kinematics(
    ev: &mut Evaluator<f64>,
    mech: &Mechanism,
    nominal: &NominalMotion,
    t: f64,
) -> Result<(), PerturbationError> {
    if !t.is_finite() {
        return Err(err(format!("start time {t} s (expected a finite time)")));
    }
    let n = mech.n_dofs();
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut solve = |ev: &mut Evaluator<f64>, s: f64| {
        nominal.eval(s, &mut q, &mut qd, &mut qdd);
        ev.kinematics(mech, &q, &qd, &qdd, s)
    };
    ev.kin.x.copy_from_slice(mech.initial_coords());
    solve(ev, 0.0).map_err(|e| err(format!("nominal kinematics at t = 0 s: {e}")))?;
    let mut s = 0.0f64;
    let mut dt = t.abs();
    let mut good = ev.kin.x.clone();
    let mut points = 1usize;
    while s != t {
        let mut next = if (t - s).abs() <= dt {
            t
        } else {
            s + dt.copysign(t)
        };
        let mut halvings = 0;
        while nominal.travel(s, next) > CONTINUATION_TRAVEL && halvings < 200 {
            dt *= 0.5;
            next = s + dt.copysign(t);
            halvings += 1;
        }
        if next == s || dt <= 1e-12 * t.abs().max(1.0) {
            return Err(err(format!(
                "start time t = {t} s: the nominal kinematics cannot be continued from t = 0 s beyond t = {s} s (a singular configuration or a jump of the nominal motion)"
            )));
        }
        match solve(ev, next) {
            Ok(()) => {
                s = next;
                good.copy_from_slice(&ev.kin.x);
                dt *= 2.0;
                points += 1;
            }
            Err(_) => {
                ev.kin.x.copy_from_slice(&good);
                dt *= 0.5;
            }
        }
        if points > MAX_CONTINUATION_POINTS {
            return Err(err(format!(
                "start time t = {t} s: continuing the nominal kinematics from t = 0 s needs more than {MAX_CONTINUATION_POINTS} points of at most {CONTINUATION_TRAVEL} rad joint travel (reached t = {s} s; the limit is about 10⁴ rad of nominal joint travel)"
            )));
        }
    }
    Ok(())
}

impl Linearizer {
    /// Converge both evaluators' kinematics at the nominal configuration of
    /// the start time t0 [s] by [`continue_kinematics`] (the Newton start of
    /// the first [`Linearizer::at`]). Allocates (set-up only).
    pub fn start_at(&mut self, t0: f64) -> Result<(), PerturbationError> {
        let rigid = self.rigid.clone();
        continue_kinematics(&mut self.ev_rigid, &rigid, &self.nominal, t0)?;
        self.ev.kin.x.copy_from_slice(&self.ev_rigid.kin.x);
        self.start_x.clone_from(&self.ev_rigid.kin.x);
        self.t_rigid = None;
        self.t_flex = None;
        Ok(())
    }

    /// The nodal coordinates of the nominal configuration at the start time
    /// of the last [`Linearizer::start_at`] (the same for the rigidified and
    /// the flexible mechanism at ε = 0; the initial ones before).
    pub fn start_coords(&self) -> &[f64] {
        &self.start_x
    }

    /// Bytes of one grid point of the [`Tables`] of this linearizer.
    pub fn bytes_per_point(&self) -> usize {
        let p = &self.point;
        8 * (4 * p.m.len()
            + p.sigma.len()
            + p.u0.len()
            + p.tau0.len()
            + p.rm.len()
            + p.rc.len()
            + p.rk.len()
            + p.x0.len()
            + p.dfx.len())
    }

    /// A linearizer of the scene's mechanism along its nominal motion.
    pub fn new(scene: &MechanismScene) -> Result<Linearizer, PerturbationError> {
        let nominal = NominalMotion::from_scene(scene)?;
        let mech = Arc::new(scene.mechanism.clone());
        let rigid = Arc::new(rigidify(&mech));
        let tree = Reduction::of(&rigid);
        let n = mech.n_dofs();
        let nj = nominal.n_joint_dofs();
        let np = mech.n_prescribed();
        let na = mech.n_actuators();
        let geometry = OutputGeometry::new(&mech);
        let mut out_coords = Vec::new();
        for k in 0..geometry.n_points() {
            out_coords.extend_from_slice(&geometry.point_coords(k));
        }
        out_coords.extend_from_slice(&geometry.joint_coords());
        let no = out_coords.len();
        let nf = mech.n_free();
        let z = |k: usize| vec![0.0; k];
        Ok(Linearizer {
            ev_rigid: Evaluator::new(&rigid),
            ev: Evaluator::new(&mech),
            dir: Directional::new(&mech),
            q: z(n),
            qd: z(n),
            qdd: z(n),
            r: z(n),
            rr: z(nj),
            zero_u: z(na),
            u_nom: z(na),
            out_coords,
            geometry,
            frame_joint: mech.first_joint().and_then(|fj| {
                nominal
                    .joints
                    .iter()
                    .position(|j| j.deformation == fj.deformation)
            }),
            point: LinearPoint {
                t: 0.0,
                m: z(n * n),
                c: z(n * n),
                d: z(n * n),
                kee: z(n * n),
                g: z(n * n),
                n0: z(n * n),
                k_total: z(n * n),
                sigma: z(n),
                u0: z(na),
                tau0: z(np),
                rm: z(np * n),
                rc: z(np * n),
                rk: z(np * n),
                x0: z(no),
                dfx: z(no * n),
                sigma0: z(nf),
            },
            tree_work: match &tree {
                Some(Reduction::Planar(t)) => vec![[0.0; 5]; t.bodies.len()],
                _ => Vec::new(),
            },
            spatial_work: match &tree {
                Some(Reduction::Spatial(t)) => vec![[0.0; 7]; t.bodies.len()],
                _ => Vec::new(),
            },
            presc: vec![[0.0; 3]; np],
            start_x: mech.initial_coords().to_vec(),
            start: scene.simulation.start,
            tree,
            mech,
            rigid,
            nominal,
            t_rigid: None,
            t_flex: None,
        })
    }

    /// The rigid-body reduction of the rigidified mechanism, if one applies
    /// (the exact Newton starts; [`super::rigid::CachedNominal::with_reduction`]).
    pub fn reduction(&self) -> Option<&Reduction> {
        self.tree.as_ref()
    }

    /// Number of DOFs n of the linearised system (joints + flexible).
    pub fn n(&self) -> usize {
        self.mech.n_dofs()
    }

    /// Nominal rigid-link motion at t (step 1): writes `point.u0`,
    /// `point.tau0`, `point.sigma0`, `point.sigma` and q0, q̇0, q̈0.
    ///
    /// Contract: inverse dynamics of the rigidified mechanism at
    /// (e0, ė0, ë0): u0 = R_rigid(e0, ė0, ë0, t, 0) on the actuated rows, so
    /// that R_rigid − B u0 = 0; σ0 = −DD_f⁻ᵀ(M ẍ0 − f) for every deformation.
    pub fn nominal_at(&mut self, t: f64) -> Result<(), PerturbationError> {
        let nj = self.nominal.n_joint_dofs();
        self.nominal
            .eval(t, &mut self.q, &mut self.qd, &mut self.qdd);
        let rig = &*self.rigid;
        let inp = Inputs {
            t,
            u: &self.zero_u,
            load_scale: 1.0,
        };
        match &self.tree {
            Some(Reduction::Planar(tree)) => {
                rig.prescribed_motion(t, &mut self.presc);
                let x0 = rig.initial_coords();
                let x = &mut self.ev_rigid.kin.x;
                tree.configuration(&self.q[..nj], &self.presc, x0, &mut self.tree_work, x);
            }
            Some(Reduction::Spatial(tree)) => {
                rig.prescribed_motion(t, &mut self.presc);
                let x0 = rig.initial_coords();
                let x = &mut self.ev_rigid.kin.x;
                let w = &mut self.spatial_work;
                tree.configuration(rig, &self.q[..nj], &self.presc, x0, w, x);
            }
            None => predict_to(&mut self.ev_rigid, rig, &mut self.t_rigid, t),
        }
        self.ev_rigid
            .residual(
                rig,
                &self.q[..nj],
                &self.qd[..nj],
                &self.qdd[..nj],
                inp,
                &mut self.rr,
            )
            .map_err(|e| err(format!("nominal rigid motion: {e}")))?;
        self.t_rigid = Some(t);
        let p = &mut self.point;
        p.t = t;
        for (a, &k) in rig.actuated_joints().iter().enumerate() {
            p.u0[a] = self.rr[k];
        }
        self.ev_rigid.stresses(&mut p.sigma0);
        self.ev_rigid.prescribed_reactions(rig, &mut p.tau0);
        for (k, dof) in self.mech.dofs().iter().enumerate() {
            p.sigma[k] = match dof.kind {
                DofKind::Flexible => p.sigma0[dof.deformation],
                DofKind::Joint { .. } => 0.0,
            };
        }
        Ok(())
    }

    /// Steps 1 and 2 at time t: nominal motion, then every matrix of
    /// [`LinearPoint`] at q0(t) of the flexible mechanism.
    pub fn at(&mut self, t: f64) -> Result<&LinearPoint, PerturbationError> {
        self.nominal_at(t)?;
        let mech = self.mech.clone();
        let n = mech.n_dofs();
        let at_t = |e: crate::engine::kinematics::KinematicsError| {
            err(format!("linearisation at t = {t} s: {e}"))
        };
        self.u_nom.copy_from_slice(&self.point.u0);
        let inp = Inputs {
            t,
            u: &self.u_nom,
            load_scale: 1.0,
        };
        match self.tree {
            // the converged rigid configuration is the nominal one (ε = 0)
            Some(_) => self.ev.kin.x.copy_from_slice(&self.ev_rigid.kin.x),
            None => predict_to(&mut self.ev, &mech, &mut self.t_flex, t),
        }
        self.ev
            .residual(&mech, &self.q, &self.qd, &self.qdd, inp, &mut self.r)
            .map_err(at_t)?;
        self.t_flex = Some(t);
        // tangent, its stiffness split and the reaction sensitivities: one
        // directional derivative of the residual per column
        self.dir.prepare_units(&mech, &self.ev, 1.0);
        // (all n columns of one kind at once: multi-right-hand-side solves)
        for which in 0..3 {
            let p = &mut self.point;
            self.dir
                .eval_units(&mech, &self.ev, which, which == 0, |j, d| {
                    let (mat, react) = match which {
                        0 => (&mut p.k_total, &mut p.rk),
                        1 => (&mut p.c, &mut p.rc),
                        _ => (&mut p.m, &mut p.rm),
                    };
                    for i in 0..n {
                        mat[i * n + j] = d.dr[i];
                    }
                    for (pi, &dp) in mech.prescribed.iter().enumerate() {
                        react[pi * n + j] = d.dlambda[dp];
                    }
                    if which == 0 {
                        for (i, dof) in mech.dofs().iter().enumerate() {
                            p.kee[i * n + j] = d.delastic[i];
                            p.g[i * n + j] = d.dlambda_geometric[dof.deformation];
                            p.n0[i * n + j] = d.dlambda_dynamic[dof.deformation];
                        }
                    }
                });
        }
        let angle = self.frame_angle(t);
        let p = &mut self.point;
        // D0 from the element damping matrices; C0 = ∂R/∂q̇ − D0
        let dofs = mech.dofs();
        for i in 0..n {
            for j in 0..n {
                let (a, b) = (&dofs[i], &dofs[j]);
                let mut dij = 0.0;
                if a.element == b.element {
                    let el = &mech.elements()[a.element.0];
                    let nd = el.kind.n_defs();
                    dij = el.damping[a.local * nd + b.local];
                }
                p.d[i * n + j] = dij;
                p.c[i * n + j] -= dij;
            }
        }
        // outputs: nominal positions and transfer rows in the joint frame
        // (the DOF transfer columns DD_f⁻¹ e_d tabulated by `prepare_units`)
        for (r, &c) in self.out_coords.iter().enumerate() {
            p.x0[r] = c.map_or(0.0, |c| self.ev.kin.x[c]);
            for j in 0..n {
                p.dfx[r * n + j] = match c.and_then(|c| mech.free_of[c]) {
                    Some(f) => self.dir.transfer_column(j)[f],
                    None => 0.0,
                };
            }
        }
        // offsets from the joint node, rotated back by e0_J(t)
        let nr = self.out_coords.len();
        let jr = nr - 3;
        let back = |g: &OutputGeometry, v: &[f64], a: usize, stride: usize| {
            let d = [0, 1, 2].map(|i| v[(a + i) * stride] - v[(jr + i) * stride]);
            g.rotate(-angle, d)
        };
        for k in 0..nr / 3 - 1 {
            let a = 3 * k;
            let l = back(&self.geometry, &p.x0, a, 1);
            p.x0[a..a + 3].copy_from_slice(&l);
            for j in 0..n {
                let l = back(&self.geometry, &p.dfx[j..], a, n);
                for i in 0..3 {
                    p.dfx[(a + i) * n + j] = l[i];
                }
            }
        }
        Ok(&self.point)
    }

    /// Joint column (index into `nominal.joints`) of the first joint, the
    /// frame of the output offsets (None: no first joint).
    pub fn frame_joint(&self) -> Option<usize> {
        self.frame_joint
    }

    /// Nominal rotation e0_J(t) [rad] of the first joint (0 if none): the
    /// frame the output offsets are tabulated in.
    pub fn frame_angle(&self, t: f64) -> f64 {
        match self.frame_joint {
            Some(j) => self.nominal.joints[j].motion.eval(t)[0],
            None => 0.0,
        }
    }

    /// The full mechanism's evaluator after [`Linearizer::at`] (kinematics,
    /// λ of the nominal point).
    pub fn evaluator(&self) -> &Evaluator<f64> {
        &self.ev
    }

    /// q0, q̇0, q̈0 of the last point.
    pub fn nominal_state(&self) -> (&[f64], &[f64], &[f64]) {
        (&self.q, &self.qd, &self.qdd)
    }
}

/// Half-length bound on each DOF beyond which the first-order perturbation
/// is meaningless (a diverging state): 0.5 l0 [m] for beam deformations
/// (bending parameters ε = l0 θ: |θ| ≤ 0.5 rad), 0.5 rad for flexible
/// hinges, π rad for joint DOFs.
pub fn validity_bounds(mech: &Mechanism) -> Vec<f64> {
    mech.dofs()
        .iter()
        .map(|d| match d.kind {
            DofKind::Joint { .. } => std::f64::consts::PI,
            DofKind::Flexible => mech.elements()[d.element.0].kind.validity_bound(d.local),
        })
        .collect()
}

/// One time series of fixed-width records on a uniform grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub width: usize,
    pub data: Vec<f64>,
}

impl Series {
    fn new(width: usize, capacity: usize) -> Series {
        Series {
            width,
            data: Vec::with_capacity(width * capacity),
        }
    }
    fn push(&mut self, v: &[f64]) {
        self.data.extend_from_slice(&v[..self.width]);
    }
    /// Record i.
    pub fn at(&self, i: usize) -> &[f64] {
        &self.data[i * self.width..(i + 1) * self.width]
    }
    /// Entry k of the linear interpolation between records i and i+1 with
    /// weight w of record i+1.
    #[inline]
    pub fn lerp(&self, i: usize, w: f64, k: usize) -> f64 {
        let a = self.data[i * self.width + k];
        if w == 0.0 {
            return a;
        }
        let b = self.data[(i + 1) * self.width + k];
        a + w * (b - a)
    }
    /// `out` = the first `out.len()` entries of record i interpolated
    /// towards record i + 1 with weight w, [`Series::lerp`] entry by entry
    /// (record i itself where w = 0: the same bits).
    pub fn lerp_into(&self, i: usize, w: f64, out: &mut [f64]) {
        let a = &self.at(i)[..out.len()];
        if w == 0.0 {
            out.copy_from_slice(a);
            return;
        }
        crate::ltv::data::lerp_slices(out, a, self.at(i + 1), w);
    }
    /// `out` += that interpolation ([`Series::lerp_into`]).
    pub fn lerp_add(&self, i: usize, w: f64, out: &mut [f64]) {
        let a = &self.at(i)[..out.len()];
        if w == 0.0 {
            for (o, &a) in out.iter_mut().zip(a) {
                *o += a;
            }
            return;
        }
        let b = &self.at(i + 1)[..out.len()];
        for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
            *o += a + w * (b - a);
        }
    }
}

/// The linearised equations tabulated on the grid t_i = t0 + i·dt
/// (interpolated linearly in t; D0 and Kεε are constant and stored once).
#[derive(Clone, Debug, PartialEq)]
pub struct Tables {
    pub n: usize,
    pub t0: f64,
    /// Grid step dt [s].
    pub dt: f64,
    pub m: Series,
    pub c: Series,
    pub g: Series,
    pub n0: Series,
    pub sigma: Series,
    pub u0: Series,
    pub tau0: Series,
    pub rm: Series,
    pub rc: Series,
    pub rk: Series,
    pub x0: Series,
    pub dfx: Series,
    /// D0, Kεε (constant along the trajectory).
    pub d: Vec<f64>,
    pub kee: Vec<f64>,
    /// The last grid time [s] worth tabulating: two grid steps after the
    /// first grid time at which the nominal motion is at rest for good
    /// (None: it never rests).
    pub rest_end: Option<f64>,
    /// Most grid points (see [`Tables::max_points`]).
    max_points: usize,
}

/// The last grid time worth tabulating (see [`Tables::rest_end`]).
fn rest_end(nominal: &NominalMotion, t0: f64, dt: f64) -> Option<f64> {
    nominal
        .rest_time()
        .map(|tr| t0 + (((tr - t0) / dt).ceil().max(0.0) + 2.0) * dt)
}

/// The error of tables that would need `count` grid points.
fn too_many_points(
    count: f64,
    dt: f64,
    t0: f64,
    t_end: f64,
    max_points: usize,
    lin: &Linearizer,
) -> PerturbationError {
    err(format!(
        "the linearisation tables over [{t0}, {t_end}] s on a grid of {dt} s need {count:.4e} grid points of {} bytes, more than the limit of {max_points} points ({MAX_GRID_POINTS} points, {} MiB): choose a coarser grid or a shorter experiment",
        lin.bytes_per_point(),
        MAX_TABLE_BYTES >> 20
    ))
}

/// Most grid points of one set of linearisation [`Tables`] (a documented
/// limit).
pub const MAX_GRID_POINTS: usize = 1_000_000;

/// Most bytes of one set of linearisation [`Tables`] (a documented limit:
/// 256 MiB; the `ami` fidelity holds about as much again per configuration
/// of modes and correction: modal track, reduced model, operator and output
/// map: 1.45–1.57 × M0, C0, K0 per grid point for the FMU defaults on the
/// example arms, `bench_fidelities`).
pub const MAX_TABLE_BYTES: usize = 256 << 20;

/// Error if the structural stiffness Kεε of `p` differs from `kee` (it is
/// ∂σ_el/∂q: constant along the trajectory) by more than 1e-9 of its
/// largest entry.
fn check_kee(kee: &[f64], p: &LinearPoint) -> Result<(), PerturbationError> {
    let scale = kee.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    if p.kee
        .iter()
        .zip(kee)
        .any(|(a, b)| (a - b).abs() > 1e-9 * scale)
    {
        return Err(err(format!(
            "structural stiffness Kεε changed along the trajectory at t = {} s",
            p.t
        )));
    }
    Ok(())
}

impl LinearPoint {
    /// The values [`Tables`] records of this point, in its series order:
    /// M0, C0, G0, N0, σεm0, u0, τ0, the reaction rows ∂τ/∂q̈, ∂τ/∂q̇,
    /// ∂τ/∂q, x0 and its rows.
    fn series(&self) -> [&[f64]; 12] {
        [
            &self.m,
            &self.c,
            &self.g,
            &self.n0,
            &self.sigma,
            &self.u0,
            &self.tau0,
            &self.rm,
            &self.rc,
            &self.rk,
            &self.x0,
            &self.dfx,
        ]
    }
}

impl Tables {
    /// Linearise at t0, t0 + dt, … until t_end is covered (at least two
    /// points), or, once the nominal motion is at rest for good
    /// ([`NominalMotion::rest_time`]), until two grid points past the first
    /// one at rest: every later record would be the same, and [`Tables::locate`]
    /// holds the last one (the constant rest values, with zero slopes also in
    /// grid differences).
    ///
    /// Contract: records the exact linearisation ([`Linearizer::at`]) at
    /// every grid time, the kinematics continued from t = 0 to t0
    /// ([`Linearizer::start_at`]); fails with the time if the kinematics
    /// fails or if Kεε changes along the trajectory (it must not: it is
    /// ∂σ_el/∂q). The number of grid points is checked before anything is
    /// allocated: more than [`Tables::max_points`] (the limits
    /// [`MAX_GRID_POINTS`] and [`MAX_TABLE_BYTES`]) is an error naming them.
    pub fn build(
        lin: &mut Linearizer,
        t0: f64,
        dt: f64,
        t_end: f64,
    ) -> Result<Tables, PerturbationError> {
        Self::build_threads(lin, t0, dt, t_end, crate::parallel::default_threads())
    }

    /// As [`Tables::build`] on up to `threads` threads: the grid points in
    /// contiguous chunks, one [`Linearizer`] clone per chunk, when every
    /// point depends on its time only (module doc of [`Linearizer`]: the
    /// result is then the same bit for bit for every `threads`); serial
    /// otherwise.
    pub fn build_threads(
        lin: &mut Linearizer,
        t0: f64,
        dt: f64,
        t_end: f64,
        threads: usize,
    ) -> Result<Tables, PerturbationError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(err(format!("grid step {dt} s (expected > 0)")));
        }
        if !(t0.is_finite() && t_end.is_finite()) {
            return Err(err(format!(
                "tables over [{t0}, {t_end}] s (expected finite times)"
            )));
        }
        let n = lin.n();
        let rest_end = rest_end(&lin.nominal, t0, dt);
        let t_cover = rest_end.map_or(t_end, |r| t_end.min(r));
        let max_points = Tables::point_limit(lin.bytes_per_point());
        let count_f = Tables::planned_points(&lin.nominal, t0, dt, t_end);
        if count_f > max_points as f64 {
            return Err(too_many_points(count_f, dt, t0, t_cover, max_points, lin));
        }
        let count = count_f as usize;
        lin.start_at(t0)?;
        let p0 = lin.at(t0)?.clone();
        let np = p0.tau0.len();
        let mk = |w: usize| Series::new(w, count);
        let mut tab = Tables {
            n,
            t0,
            dt,
            rest_end,
            max_points,
            m: mk(n * n),
            c: mk(n * n),
            g: mk(n * n),
            n0: mk(n * n),
            sigma: mk(n),
            u0: mk(p0.u0.len()),
            tau0: mk(np),
            rm: mk(np * n),
            rc: mk(np * n),
            rk: mk(np * n),
            x0: mk(p0.x0.len()),
            dfx: mk(p0.dfx.len()),
            d: p0.d.clone(),
            kee: p0.kee.clone(),
        };
        tab.push(&p0)?;
        if lin.tree.is_some() && threads > 1 {
            // points 1..count written into the series in place by the
            // chunks (the same values as one push per point: a copy of each
            // record)
            let shared = &*lin;
            let kee = std::mem::take(&mut tab.kee);
            let series = tab.series_mut();
            let widths = series.each_ref().map(|s| s.width);
            let outs = series.map(|s| {
                s.data.resize(count * s.width, 0.0);
                &mut s.data[s.width..]
            });
            let filled = crate::parallel::fill_chunks(
                count - 1,
                threads,
                outs,
                widths,
                || shared.clone(),
                |l, i, parts| {
                    let p = l.at(t0 + (i + 1) as f64 * dt)?;
                    check_kee(&kee, p)?;
                    for (part, v) in parts.into_iter().zip(p.series()) {
                        part.copy_from_slice(&v[..part.len()]);
                    }
                    Ok(())
                },
                || err("a linearisation thread panicked"),
            );
            tab.kee = kee;
            filled?;
        } else {
            tab.extend(lin, t0 + (count - 1) as f64 * dt)?;
        }
        Ok(tab)
    }

    /// Grid points [`Tables::build`] would tabulate over [t0, t_end] on a
    /// grid of dt [s] (as f64: it may be astronomically large).
    pub fn planned_points(nominal: &NominalMotion, t0: f64, dt: f64, t_end: f64) -> f64 {
        let t_cover = rest_end(nominal, t0, dt).map_or(t_end, |r| t_end.min(r));
        (((t_cover - t0) / dt) - 1e-9).ceil().max(1.0) + 1.0
    }

    /// Most grid points of tables of `bytes_per_point` bytes each
    /// ([`MAX_GRID_POINTS`], [`MAX_TABLE_BYTES`]).
    pub fn point_limit(bytes_per_point: usize) -> usize {
        (MAX_TABLE_BYTES / bytes_per_point.max(1)).min(MAX_GRID_POINTS)
    }

    /// Most grid points these tables may hold: [`MAX_GRID_POINTS`], or
    /// fewer so that they stay within [`MAX_TABLE_BYTES`].
    pub fn max_points(&self) -> usize {
        self.max_points
    }

    /// Whether the tables hold every time from t on: t lies within them, or
    /// beyond their end where the nominal motion is at rest.
    pub fn covers(&self, t: f64) -> bool {
        t <= self.t_last() + 1e-9 * self.dt
            || self
                .rest_end
                .is_some_and(|r| self.t_last() >= r - 1e-9 * self.dt)
    }

    fn push(&mut self, p: &LinearPoint) -> Result<(), PerturbationError> {
        check_kee(&self.kee, p)?;
        for (s, v) in self.series_mut().into_iter().zip(p.series()) {
            s.push(v);
        }
        Ok(())
    }

    /// The tabulated series, in the order of [`LinearPoint::series`].
    fn series_mut(&mut self) -> [&mut Series; 12] {
        [
            &mut self.m,
            &mut self.c,
            &mut self.g,
            &mut self.n0,
            &mut self.sigma,
            &mut self.u0,
            &mut self.tau0,
            &mut self.rm,
            &mut self.rc,
            &mut self.rk,
            &mut self.x0,
            &mut self.dfx,
        ]
    }

    /// Number of grid points.
    pub fn len(&self) -> usize {
        self.sigma.data.len() / self.n.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Time of grid point i.
    pub fn time(&self, i: usize) -> f64 {
        self.t0 + i as f64 * self.dt
    }

    /// Last tabulated time.
    pub fn t_last(&self) -> f64 {
        self.time(self.len() - 1)
    }

    /// Append grid points until `t_end` is covered (allocates), or up to
    /// the end of the motion's rest (see [`Tables::build`]: nothing more is
    /// stored once the nominal motion is at rest). Error: more than
    /// [`Tables::max_points`] points would be needed (nothing appended).
    pub fn extend(&mut self, lin: &mut Linearizer, t_end: f64) -> Result<(), PerturbationError> {
        let t_end = self.rest_end.map_or(t_end, |r| t_end.min(r));
        let count_f = (((t_end - self.t0) / self.dt) - 1e-9).ceil().max(1.0) + 1.0;
        if count_f > self.max_points as f64 {
            return Err(too_many_points(
                count_f,
                self.dt,
                self.t0,
                t_end,
                self.max_points,
                lin,
            ));
        }
        while self.t_last() < t_end - 1e-9 * self.dt {
            let t = self.time(self.len());
            self.push(lin.at(t)?)?;
        }
        Ok(())
    }

    /// (i, w): t lies between grid points i and i+1 with weight w of i+1;
    /// clamped to the tabulated interval.
    #[inline]
    pub fn locate(&self, t: f64) -> (usize, f64) {
        let len = self.len();
        if len < 2 {
            return (0, 0.0);
        }
        let s = (t - self.t0) / self.dt;
        if s <= 0.0 {
            return (0, 0.0);
        }
        let i = (s.floor() as usize).min(len - 2);
        let w = (s - i as f64).min(1.0);
        (i, w)
    }
}
