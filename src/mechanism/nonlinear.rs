//! The `nonlinear` fidelity: the engine's simulator driven by
//! u = u0(t) + δu_d − Kp (e − e0(t)), its outputs against the nominal
//! motion, its start at t0.

use crate::engine::dynamics::Evaluator;
use crate::engine::integrate::{NewtonOptions, SimError, Simulator, State as SimState};
use crate::engine::model::DofKind;
use crate::integrator::GenAlphaParams;
use crate::perturbation::linearize::JointRole;
use crate::perturbation::rigid::CachedNominal;
use crate::perturbation::solver::{Outputs, Perturbation, PointOutput};

use crate::plant::StepError;

use super::{Core, Key, Needs};
use crate::plant::step::{Failure, SubStepping};

/// The nonlinear fidelity: the engine's simulator plus the nominal tables.
pub(super) struct Nonlinear {
    pub(super) sim: Simulator,
    /// The actuator inputs u applied in the last sub-step [N m].
    pub(super) u: Vec<f64>,
    /// Spring references on the DOFs: e0(t) on the actuated joints (the
    /// simulator's springs carry Kp there).
    pub(super) spring_ref: Vec<f64>,
    /// Generalised forces on the DOFs: `sigma[j]` on the j-th flexible DOF.
    pub(super) f_dof: Vec<f64>,
    pub(super) reactions: Vec<f64>,
    /// Workspace of the deviation check: q0(t), q̇0, q̈0 and δq = q − q0.
    pub(super) nominal_q: [Vec<f64>; 3],
    pub(super) dq: Vec<f64>,
    /// The state at the start of the current sub-step.
    pub(super) good: SimState,
    /// Kinematics of the nominal (ε = 0) configuration at the output time
    /// (the exact nominal positions of the output points; positions only).
    pub(super) ev_nominal: Evaluator<f64>,
    /// Prescribed motions at the output time (workspace of `ev_nominal`).
    pub(super) presc: Vec<[f64; 3]>,
}

impl Nonlinear {
    /// Use the relative Newton tolerance `r` [1] (the parameter
    /// `newtonTolerance`: atol = r/10 [m or rad], rtol = r) from the next
    /// step on. No allocation.
    pub(super) fn set_newton_tolerance(&mut self, r: f64) {
        let (atol, rtol) = newton_tolerances(r);
        self.sim.set_newton_tolerances(atol, rtol);
    }

    /// Keep the simulator's state as the last good one (no allocation).
    pub(super) fn keep_good(&mut self) {
        let (g, s) = (&mut self.good, self.sim.state());
        g.t = s.t;
        for (d, v) in [
            (&mut g.q, &s.q),
            (&mut g.qd, &s.qd),
            (&mut g.qdd, &s.qdd),
            (&mut g.a, &s.a),
            (&mut g.x, &s.x),
            (&mut g.xd, &s.xd),
        ] {
            d.copy_from_slice(v);
        }
    }

    /// The deviation δq = q − q0(t) of the simulator's state from the
    /// nominal motion, checked against `maxDeviation` × the validity
    /// bounds ([`Perturbation::deviation_violation`]). No allocation.
    pub(super) fn deviation_violation(&mut self, p: &Perturbation) -> Option<String> {
        let st = self.sim.state();
        let [q0, qd0, qdd0] = &mut self.nominal_q;
        p.lin.nominal.eval(st.t, q0, qd0, qdd0);
        for ((d, q), q0) in self.dq.iter_mut().zip(&st.q).zip(q0.iter()) {
            *d = q - q0;
        }
        p.deviation_violation(&self.dq)
            .map(|why| format!("nonlinear state at t = {} s: {why}", st.t))
    }
}

impl Nonlinear {
    /// Hold the inputs of time t on the simulator: u = u0(t) + δu [N m] (the
    /// exact feedforward, not the grid's), the Kp springs' reference e0(t)
    /// on the actuated joints, and `sigma[j]` as a generalised force on the
    /// j-th flexible DOF (as in the perturbation model). t is a sub-step's
    /// end (the implicit step's evaluation time) or, before
    /// [`Simulator::reaccelerate`], the current time. No allocation.
    pub(super) fn hold(
        &mut self,
        p: &Perturbation,
        nd: &mut CachedNominal,
        du: &[f64],
        sigma: &[f64],
        t: f64,
    ) -> Result<(), String> {
        nd.eval(t, &p.lin.nominal)?;
        for (u, (u0, d)) in self.u.iter_mut().zip(nd.u0().iter().zip(du)) {
            *u = u0 + d;
        }
        let mut flex = sigma.iter();
        for (f, dof) in self.f_dof.iter_mut().zip(p.lin.mech.dofs()) {
            *f = match dof.kind {
                DofKind::Flexible => flex.next().copied().unwrap_or(0.0),
                DofKind::Joint { .. } => 0.0,
            };
        }
        for jc in &p.lin.nominal.joints {
            if let JointRole::Actuated { dof, .. } = jc.role {
                self.spring_ref[dof] = jc.motion.eval(t)[0];
            }
        }
        self.sim
            .set_inputs(&self.u)
            .and_then(|_| self.sim.set_dof_forces(&self.f_dof))
            .and_then(|_| self.sim.set_spring_reference(&self.spring_ref))
            .map_err(|e| e.to_string())
    }
}

/// (atol [m or rad], rtol [1]) of the relative Newton tolerance `r`: those
/// of `flexplant simulate --newton-tol r`.
fn newton_tolerances(r: f64) -> (f64, f64) {
    (r / 10.0, r)
}

/// The core of the nonlinear fidelity for `key` with the perturbation
/// `pert` (tables, nominal motion) and the Newton rtol `newton_rtol`. Its
/// simulator is [`Simulator::unstarted`] until the instance starts it at
/// t0 ([`nonlinear_start`], in `initialize`) or restores a saved state:
/// either sets every part of the state, so a start here would be computed
/// only to be replaced. Allocates (set-up only).
pub(super) fn core(pert: Perturbation, key: &Key, newton_rtol: f64) -> Result<Core, String> {
    let mech = pert.lin.mech.clone();
    let params = GenAlphaParams::from_rho_inf(key.config.rho_inf).map_err(|m| m.to_string())?;
    let (atol, rtol) = newton_tolerances(newton_rtol);
    let newton = NewtonOptions {
        rtol,
        atol,
        ..NewtonOptions::default()
    };
    let mut sim = Simulator::unstarted(mech.clone(), params, newton, 0.0);
    let n = mech.n_dofs();
    // Kp inside the plant: an implicit joint spring towards e0(t)
    let mut kp_dof = vec![0.0; n];
    for j in &pert.lin.nominal.joints {
        if let JointRole::Actuated { actuator, dof } = j.role {
            kp_dof[dof] = key.config.kp[actuator];
        }
    }
    sim.set_dof_springs(&kp_dof).map_err(|e| e.to_string())?;
    let good = sim.state().clone();
    Ok(Core::Nonlinear(Box::new((
        pert,
        Nonlinear {
            sim,
            u: vec![0.0; mech.n_actuators()],
            spring_ref: vec![0.0; n],
            f_dof: vec![0.0; n],
            reactions: vec![0.0; mech.n_prescribed()],
            nominal_q: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            dq: vec![0.0; n],
            good,
            ev_nominal: Evaluator::new(&mech),
            presc: vec![[0.0; 3]; mech.n_prescribed()],
        },
    ))))
}

/// Outputs of the nonlinear fidelity: totals from the simulator, deviations
/// from the nominal motion (the actuator torques from the exact u0(t) given),
/// frequencies of the linearisation; what `needs` leaves out is NaN
/// ([`Needs`]: without tables ω and δτ of prescribed joints, without nominal
/// positions the point deviations δr).
pub(super) fn sample_nonlinear(
    p: &Perturbation,
    nl: &mut Nonlinear,
    u0: &[f64],
    needs: Needs,
    out: &mut Outputs,
) {
    let Nonlinear {
        sim,
        reactions,
        ev_nominal,
        presc,
        nominal_q: [q0, qd0, qdd0],
        ..
    } = nl;
    let st = sim.state();
    let t = st.t;
    let ev = sim.evaluator();
    let mech = sim.mechanism();
    // the nominal configuration at t, its positions (no rates: only the
    // positions are output) started from the current one (deterministic in
    // the state)
    let exact = needs.nominal_positions && {
        p.lin.nominal.eval(t, q0, qd0, qdd0);
        mech.prescribed_motion(t, presc);
        let Evaluator {
            kin, e, ed, edd, ..
        } = ev_nominal;
        crate::engine::kinematics::targets(mech, q0, qd0, qdd0, presc, e, ed, edd);
        kin.x.copy_from_slice(&st.x);
        kin.position(mech, e, t).is_ok()
    };
    let tab = &p.tab;
    let (i, w) = tab.locate(t);
    ev.prescribed_reactions(mech, reactions);
    for (c, j) in p.lin.nominal.joints.iter().enumerate() {
        let e0 = j.motion.eval(t)[0];
        let e = ev.e[j.deformation];
        out.e[c] = e;
        out.de[c] = e - e0;
        match j.role {
            JointRole::Prescribed { index } => {
                out.tau[c] = reactions[index];
                out.dtau[c] = if needs.tables {
                    reactions[index] - tab.tau0.lerp(i, w, index)
                } else {
                    f64::NAN
                };
            }
            JointRole::Actuated { actuator, .. } => {
                // u0(t) + δu − Kp δe (the spring of Kp inside the plant)
                out.tau[c] = nl.u[actuator] - p.config().kp[actuator] * (e - e0);
                out.dtau[c] = out.tau[c] - u0[actuator];
            }
        }
    }
    // nominal r_P0: the nominal configuration's (else r_J0 + R(e0_J) l0
    // from the tabulated offsets)
    let np = out.points.len();
    let g = &p.lin.geometry;
    let rj = g.joint_origin(&st.x);
    let angle = p.lin.frame_angle(t);
    let rj0: [f64; 3] = std::array::from_fn(|c| tab.x0.lerp(i, w, 3 * np + c));
    let ej = p.lin.frame_joint().map_or(0.0, |j| out.e[j]);
    for k in 0..np {
        let r = g.point(k, &st.x);
        let r0 = if exact {
            g.point(k, &ev_nominal.kin.x)
        } else if !needs.tables || !needs.nominal_positions {
            [f64::NAN; 3]
        } else {
            let l0: [f64; 3] = std::array::from_fn(|c| tab.x0.lerp(i, w, 3 * k + c));
            let o0 = g.rotate(angle, l0);
            std::array::from_fn(|c| rj0[c] + o0[c])
        };
        let dr = std::array::from_fn(|c| r[c] - r0[c]);
        out.points[k] = PointOutput {
            r,
            dr,
            v: g.transverse(k, r, rj, ej),
        };
    }
    for (r, o) in out.omega.iter_mut().enumerate() {
        if !needs.tables {
            *o = f64::NAN;
            continue;
        }
        let a = p.modes.at(i, r);
        let b = if w > 0.0 { p.modes.at(i + 1, r) } else { a };
        *o = crate::perturbation::modes::signed_frequency(a + w * (b - a));
    }
}

/// The nonlinear fidelity's start q at t0 (at rest): the nominal q0(t0),
/// or, where the static start applies ([`crate::perturbation::statics`]), the static
/// equilibrium from it: the actuated joints held at e0(t0) (`"static"`), or
/// free with u = u0(t0) (exact rigid inverse dynamics) and the Kp springs
/// (gains `kp` per actuator [N m/rad]) towards e0(t0) (`"static_free"`).
/// Allocates (set-up only).
pub(super) fn nonlinear_start(
    p: &Perturbation,
    nd: &mut CachedNominal,
    kp: &[f64],
    t0: f64,
) -> Result<Vec<f64>, String> {
    let n = p.tab.n;
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    p.lin.nominal.eval(t0, &mut q, &mut qd, &mut qdd);
    if crate::perturbation::statics::applies(p.lin.start, &p.lin.mech, &p.lin.nominal, t0) {
        nd.eval(t0, &p.lin.nominal)?;
        let u0 = nd.u0().to_vec();
        let mut k = vec![0.0; n];
        for j in &p.lin.nominal.joints {
            if let JointRole::Actuated { actuator, dof } = j.role {
                k[dof] = kp[actuator];
            }
        }
        let reference = q.clone();
        let hold = crate::perturbation::statics::held_joints(p.lin.start, &p.lin.nominal, n);
        crate::engine::statics::nonlinear_static(
            &p.lin.mech,
            t0,
            &u0,
            crate::engine::statics::Restraints {
                spring_k: &k,
                spring_ref: &reference,
                hold: &hold,
            },
            &mut q,
            p.lin.start_coords(),
        )?;
    }
    Ok(q)
}

/// One nonlinear step of h with step halving (depth ≤ 6).
pub(super) fn advance(sim: &mut Simulator, h: f64, depth: u32) -> Result<(), SimError> {
    match sim.step(h) {
        Ok(()) => Ok(()),
        Err(SimError::NoConvergence { .. } | SimError::NonFinite { .. }) if depth > 0 => {
            advance(sim, 0.5 * h, depth - 1)?;
            advance(sim, 0.5 * h, depth - 1)
        }
        Err(e) => Err(e),
    }
}

/// The nonlinear fidelity in one communication step
/// ([`crate::plant::step::communication_step`]): the perturbation `p` (nominal
/// motion, validity bounds), the exact nominal dynamics `nd` (u0(t)) and
/// the held inputs `du` [N m], `sigma` [N or N m].
pub(super) struct Stepping<'a> {
    pub p: &'a Perturbation,
    pub nl: &'a mut Nonlinear,
    pub nd: &'a mut CachedNominal,
    pub du: &'a [f64],
    pub sigma: &'a [f64],
}

impl SubStepping for Stepping<'_> {
    fn now(&self) -> f64 {
        self.nl.sim.state().t
    }

    fn reaccelerate(&mut self) -> Result<(), StepError> {
        // q̈ jumps with the held inputs at the communication point
        // (unchanged inputs: q̈ is consistent already)
        let t_now = self.nl.sim.state().t;
        self.nl
            .hold(self.p, self.nd, self.du, self.sigma, t_now)
            .and_then(|_| self.nl.sim.reaccelerate().map_err(|e| e.to_string()))
            .map_err(|e| StepError::Diverged {
                time: t_now,
                message: format!("re-solving the accelerations for the new inputs: {e}"),
            })
    }

    fn keep_good(&mut self) {
        self.nl.keep_good();
    }

    fn advance(&mut self, _h: f64, t_next: f64) -> Result<(), Failure> {
        let t_now = self.nl.sim.state().t;
        self.nl
            .hold(self.p, self.nd, self.du, self.sigma, t_next)
            .map_err(|message| {
                Failure::Failed(StepError::Diverged {
                    time: t_now,
                    message,
                })
            })?;
        advance(&mut self.nl.sim, t_next - t_now, 6).map_err(|e| {
            Failure::Failed(StepError::Diverged {
                time: t_now,
                message: format!("nonlinear step to t = {t_next} s failed: {e}"),
            })
        })?;
        match self.nl.deviation_violation(self.p) {
            Some(why) => Err(Failure::Refused(why)),
            None => Ok(()),
        }
    }

    fn roll_back(&mut self, _t_next: f64, why: String) -> String {
        let t_now = self.nl.good.t;
        match self.nl.sim.restore(&self.nl.good) {
            Ok(()) => why,
            Err(e) => format!("{why}; going back to t = {t_now} s: {e}"),
        }
    }
}
