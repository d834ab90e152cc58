//! The exact nominal joint-space dynamics of the rigidified mechanism
//! ([`NominalDynamics`]): u0(t) and M̄ee0(t) of the controller interface,
//! used by every fidelity of the mechanism FMU (through
//! [`super::rigid::CachedNominal`]) and by the finite-element reference of
//! the rigid-body reduction.

use std::sync::Arc;

use crate::engine::dynamics::{Evaluator, Inputs};
use crate::engine::model::Mechanism;

use super::linearize::NominalMotion;

/// The nominal joint-space dynamics of the rigidified mechanism at exactly
/// t: the feedforward u0(t) [N m] and the mass matrix M̄ee0(t) [kg m²] of the
/// actuated joints (controller interface of slides 15–17).
///
/// Contract: u0 = R_rigid(e0, ė0, ë0, t) on the actuated rows (as
/// [`super::Linearizer::nominal_at`]); M̄ee0[a][b] = R_a(e0, ė0, ë0 + 1_b) −
/// R_a(e0, ė0, ë0) on the actuated rows a and columns b — exact up to
/// round-off because R is linear in q̈. The result depends on t only, not on
/// earlier evaluations: the Newton iteration of the rigid kinematics starts
/// from the nominal nodal coordinates at the grid time t_k ≤ t (t_k = t0 +
/// k Δt, solved once by continuation along the nominal motion from t = 0, at
/// most up to the first grid point at rest), so a
/// restored instance reproduces the original bit for bit. Allocation-free
/// after [`NominalDynamics::new`] within the grid (it extends by
/// continuation beyond).
pub struct NominalDynamics {
    rigid: Arc<Mechanism>,
    ev: Evaluator<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    r0: Vec<f64>,
    r: Vec<f64>,
    zero_u: Vec<f64>,
    /// Grid of the Newton starts: t0 [s], Δt [s], coordinates per point.
    t0: f64,
    dt: f64,
    starts: Vec<f64>,
    /// Newton start of grid point 0: the nominal configuration at t0
    /// continued from t = 0 ([`super::linearize::continue_kinematics`]).
    first: Vec<f64>,
    /// Last grid point with a start of its own: the first one after which
    /// the nominal motion is at rest (later times start from it, so nothing
    /// more is stored).
    k_rest: usize,
    /// u0 per actuator [N m], M̄ee0 (n_act × n_act, row-major) [kg m²].
    pub u0: Vec<f64>,
    pub mee: Vec<f64>,
}

impl NominalDynamics {
    /// The nominal dynamics with Newton starts on the grid t0 + k Δt, k <
    /// `points`. Error: the rigid kinematics fails at a grid time.
    pub fn new(
        rigid: Arc<Mechanism>,
        nominal: &NominalMotion,
        t0: f64,
        dt: f64,
        points: usize,
    ) -> Result<NominalDynamics, String> {
        let nj = nominal.n_joint_dofs();
        let na = rigid.n_actuators();
        let mut nd = NominalDynamics {
            ev: Evaluator::new(&rigid),
            q: vec![0.0; nj],
            qd: vec![0.0; nj],
            qdd: vec![0.0; nj],
            r0: vec![0.0; nj],
            r: vec![0.0; nj],
            zero_u: vec![0.0; na],
            t0,
            dt,
            starts: Vec::with_capacity(points * rigid.n_coords()),
            first: Vec::new(),
            k_rest: nominal.rest_time().map_or(usize::MAX, |tr| {
                ((tr - t0) / dt).ceil().clamp(0.0, usize::MAX as f64 / 2.0) as usize
            }),
            u0: vec![0.0; na],
            mee: vec![0.0; na * na],
            rigid,
        };
        super::linearize::continue_kinematics(&mut nd.ev, &nd.rigid, nominal, t0)
            .map_err(|e| e.0)?;
        nd.first = nd.ev.kin.x.clone();
        nd.cover((points.max(1) - 1).min(nd.k_rest), nominal)?;
        Ok(nd)
    }

    /// Number of grid points with a stored Newton start.
    pub fn grid_points(&self) -> usize {
        self.starts.len() / self.rigid.n_coords().max(1)
    }

    /// Make sure the start of grid point k exists (continuation).
    fn cover(&mut self, k: usize, nominal: &NominalMotion) -> Result<(), String> {
        let nc = self.rigid.n_coords();
        while self.starts.len() / nc <= k {
            let j = self.starts.len() / nc;
            let t = self.t0 + self.dt * j as f64;
            let from = match j {
                0 => &self.first,
                _ => &self.starts[(j - 1) * nc..j * nc],
            };
            self.ev.kin.x.copy_from_slice(from);
            self.solve(t, nominal)?;
            self.starts.extend_from_slice(&self.ev.kin.x);
        }
        Ok(())
    }

    /// The rigid residual at the nominal state of t into `r0` (kinematics
    /// from the current `ev.kin.x`).
    fn solve(&mut self, t: f64, nominal: &NominalMotion) -> Result<(), String> {
        nominal.eval(t, &mut self.q, &mut self.qd, &mut self.qdd);
        let inp = Inputs {
            t,
            u: &self.zero_u,
            load_scale: 1.0,
        };
        self.ev
            .residual(&self.rigid, &self.q, &self.qd, &self.qdd, inp, &mut self.r0)
            .map_err(|e| format!("nominal rigid dynamics at t = {t} s: {e}"))
    }

    /// Evaluate u0(t), M̄ee0(t) into `self.u0`, `self.mee`. Error: the
    /// kinematics of the rigid mechanism fails at t.
    pub fn eval(&mut self, t: f64, nominal: &NominalMotion) -> Result<(), String> {
        let k = (((t - self.t0) / self.dt).floor().max(0.0) as usize).min(self.k_rest);
        self.cover(k, nominal)?;
        let nc = self.rigid.n_coords();
        self.ev
            .kin
            .x
            .copy_from_slice(&self.starts[k * nc..(k + 1) * nc]);
        self.solve(t, nominal)?;
        let rig = &*self.rigid;
        let inp = Inputs {
            t,
            u: &self.zero_u,
            load_scale: 1.0,
        };
        let act = rig.actuated_joints();
        let na = act.len();
        for (a, &k) in act.iter().enumerate() {
            self.u0[a] = self.r0[k];
        }
        for (b, &kb) in act.iter().enumerate() {
            self.qdd[kb] += 1.0;
            self.ev
                .residual(rig, &self.q, &self.qd, &self.qdd, inp, &mut self.r)
                .map_err(|e| format!("nominal rigid dynamics at t = {t} s: {e}"))?;
            self.qdd[kb] -= 1.0;
            for (a, &ka) in act.iter().enumerate() {
                self.mee[a * na + b] = self.r[ka] - self.r0[ka];
            }
        }
        Ok(())
    }
}
