//! The one encoding of a saved mechanism state (`fmi2GetFMUstate`,
//! `fmi2SerializeFMUstate`): a tag, the physics values, the configuration
//! (fidelity, stiffening, excitation, ρ∞, grid, table span, Kp, AMI
//! choice), the fidelity's state, the held inputs. A restore checks every
//! value and bounds what it allocates. The tunable parameters (`maxStep`,
//! `maxDeviation`, `newtonTolerance`, `exactNominalOutputs`) are not in it:
//! every step reads them from the variable values, which the FMU state
//! holds beside this one.

use crate::engine::integrate::{MatrixPoint, State as SimState};
use crate::integrator::GenAlphaParams;
use crate::perturbation::solver::Config;
use crate::perturbation::Stiffening;
use crate::plant::PlantError;

use super::instance::MechanismInstance;
use super::{correction_from_item, correction_item, AmiChoice, Core, Fidelity, Key};

/// Leading tag of a saved mechanism state (format version 2: the physics
/// values after the tag; 1e6 + 5 is the AMI stepper's tag).
const STATE_TAG: f64 = 1.0e6 + 6.0;

/// The most grid points of the tables a restored state may ask for
/// ((table end − t0) / grid; a bound on the allocation of a restore).
const MAX_RESTORED_GRID_POINTS: f64 = 1e6;

impl MechanismInstance {
    /// Append the saved state to `out`.
    pub(super) fn save(&self, out: &mut Vec<f64>) {
        out.push(STATE_TAG);
        out.extend_from_slice(&self.physics_values);
        let Some(core) = &self.core else {
            out.push(0.0);
            return;
        };
        let key = self.key.as_ref().expect("key with core");
        out.push(key.fidelity.item());
        out.push(
            (Stiffening::ALL
                .iter()
                .position(|s| *s == key.config.stiffening)
                .unwrap_or(0)
                + 1) as f64,
        );
        out.push(if key.config.internal_excitation {
            1.0
        } else {
            0.0
        });
        out.push(key.config.rho_inf);
        out.push(key.grid);
        let p = core.pert();
        out.push(p.tab.t0);
        out.push(p.tab.t_last());
        out.push(key.config.kp.len() as f64);
        out.extend_from_slice(&key.config.kp);
        out.push(key.ami.modes as f64);
        out.push(correction_item(key.ami.correction));
        out.push(if key.ami.frozen { 1.0 } else { 0.0 });
        match core {
            Core::Ami(a) => a.integ.save_state(out),
            Core::Perturbation(p) => {
                let s = &p.state;
                out.push(s.q.len() as f64);
                out.push(s.t);
                for v in [&s.q, &s.qd, &s.qdd, &s.a] {
                    out.extend_from_slice(v);
                }
            }
            Core::Nonlinear(b) => {
                let s = b.1.sim.state();
                out.push(s.q.len() as f64);
                out.push(s.t);
                for v in [&s.q, &s.qd, &s.qdd, &s.a] {
                    out.extend_from_slice(v);
                }
                out.push(s.x.len() as f64);
                out.extend_from_slice(&s.x);
                out.extend_from_slice(&s.xd);
                out.extend_from_slice(&b.1.u);
                // the iteration matrix's point: bit-exact continuation
                let mp = b.1.sim.matrix_point();
                out.push(if mp.valid { 1.0 } else { 0.0 });
                // (no matrix yet: t, h are NaN and unused; saved as 0 so
                // that a saved state is all finite)
                out.push(if mp.valid { mp.t } else { 0.0 });
                out.push(if mp.valid { mp.h } else { 0.0 });
                for v in [&mp.q, &mp.qd, &mp.qdd, &mp.x] {
                    out.extend_from_slice(v);
                }
            }
        }
        out.extend_from_slice(&self.du);
        out.extend_from_slice(&self.sigma);
    }

    /// Continue from a state of [`MechanismInstance::save`].
    pub(super) fn restore(&mut self, state: &[f64]) -> Result<(), PlantError> {
        let bad = |why: &str| {
            PlantError::new(format!(
                "not a saved state of this mechanism plant ({why}; {} values)",
                state.len()
            ))
        };
        let mut it = state.iter().copied();
        let mut next = |what: &str| it.next().ok_or_else(|| bad(&format!("missing {what}")));
        if next("tag")? != STATE_TAG {
            return Err(bad("wrong tag"));
        }
        let mut physics = Vec::with_capacity(self.layout.n_physics);
        for k in 0..self.layout.n_physics {
            let x = next("physics")?;
            let p = &self.physics.physics.params[k];
            if !(p.min..=p.max).contains(&x) || self.physics.physics.check(k, x).is_err() {
                return Err(bad(&format!("{} = {x} out of range", p.name)));
            }
            physics.push(x);
        }
        self.use_physics(&physics).map_err(PlantError::new)?;
        let fid = next("fidelity")?;
        if fid == 0.0 {
            self.core = None;
            self.key = None;
            return Ok(());
        }
        let fidelity = Fidelity::from_item(fid).ok_or_else(|| bad("fidelity"))?;
        let si = next("stiffening")? as usize;
        let stiffening = *Stiffening::ALL
            .get(si.wrapping_sub(1))
            .ok_or_else(|| bad("stiffening"))?;
        let internal_excitation = next("internalExcitation")? != 0.0;
        let rho_inf = next("rhoInf")?;
        let grid = next("grid")?;
        let t0 = next("t0")?;
        let t_last = next("table end")?;
        let nk = next("Kp count")? as usize;
        if nk != self.layout.n_act {
            return Err(bad("Kp count"));
        }
        let mut kp = Vec::with_capacity(nk);
        for _ in 0..nk {
            kp.push(next("Kp")?);
        }
        let modes = next("modes")?;
        let correction =
            correction_from_item(next("modeCorrection")?).ok_or_else(|| bad("modeCorrection"))?;
        let frozen = next("frozenModes")? != 0.0;
        if !(modes >= 1.0 && modes.fract() == 0.0 && modes <= 1e6) {
            return Err(bad("modes"));
        }
        // the checks of the parameters where they are set, and a bound on
        // the tables the restore would build (a crafted grid or table end
        // must not allocate without bound)
        if GenAlphaParams::from_rho_inf(rho_inf).is_err()
            || kp.iter().any(|k| !(k.is_finite() && *k >= 0.0))
        {
            return Err(bad("rhoInf or Kp out of range"));
        }
        let points = (t_last - t0) / grid;
        if !(grid > 0.0 && t0.is_finite() && (0.0..=MAX_RESTORED_GRID_POINTS).contains(&points)) {
            return Err(bad(&format!(
                "grid = {grid} s, tables [{t0}, {t_last}] s: expected a positive grid and at most {MAX_RESTORED_GRID_POINTS:.0} grid points"
            )));
        }
        let key = Key {
            fidelity,
            config: Config {
                stiffening,
                kp,
                internal_excitation,
                rho_inf,
                n_omega: self.layout.n_omega,
            },
            grid,
            ami: AmiChoice {
                modes: modes as usize,
                correction,
                frozen,
            },
        };
        if fidelity == Fidelity::Ami {
            let tag = next("AMI tag")?;
            let r = next("AMI size")?;
            if !(r >= 1.0 && r.fract() == 0.0 && r <= 1e6) {
                return Err(bad("AMI size"));
            }
            let mut ami_state = vec![tag, r];
            for _ in 0..1 + 4 * r as usize {
                ami_state.push(next("AMI state")?);
            }
            self.restore_inputs_and_core(&key, t0, t_last, &mut next, &bad)?;
            let Some(Core::Ami(a)) = self.core.as_mut() else {
                return Err(bad("AMI core"));
            };
            a.set_inputs(&self.du, &self.sigma);
            return a.restore(&ami_state).map_err(PlantError::new);
        }
        let n = next("n")? as usize;
        if n != self.scene.mechanism.n_dofs() {
            return Err(bad("DOF count"));
        }
        let t = next("t")?;
        let mut vecs: Vec<Vec<f64>> = Vec::new();
        for _ in 0..4 {
            let mut v = Vec::with_capacity(n);
            for _ in 0..n {
                v.push(next("state")?);
            }
            vecs.push(v);
        }
        let mut nl_extra = None;
        if fidelity == Fidelity::Nonlinear {
            let nc = next("coordinate count")? as usize;
            if nc != self.scene.mechanism.n_coords() {
                return Err(bad("coordinate count"));
            }
            let mut x = Vec::with_capacity(nc);
            let mut xd = Vec::with_capacity(nc);
            for _ in 0..nc {
                x.push(next("x")?);
            }
            for _ in 0..nc {
                xd.push(next("xd")?);
            }
            let mut u = Vec::new();
            for _ in 0..self.layout.n_act {
                u.push(next("u")?);
            }
            let valid = next("matrix flag")? == 1.0;
            let (mt, mh) = (next("matrix t")?, next("matrix h")?);
            let mut mv: Vec<Vec<f64>> = Vec::new();
            for len in [n, n, n, nc] {
                let mut v = Vec::with_capacity(len);
                for _ in 0..len {
                    v.push(next("matrix point")?);
                }
                mv.push(v);
            }
            let mut mv = mv.into_iter();
            let mut take = || mv.next().expect("four vectors");
            let mp = MatrixPoint {
                valid,
                t: mt,
                h: mh,
                q: take(),
                qd: take(),
                qdd: take(),
                x: take(),
            };
            nl_extra = Some((x, xd, u, mp));
        }
        self.restore_inputs_and_core(&key, t0, t_last, &mut next, &bad)?;
        let core = self.core.as_mut().expect("core");
        core.pert_mut()
            .cover(t_last)
            .map_err(|e| PlantError::new(e.0))?;
        let [q, qd, qdd, a]: [Vec<f64>; 4] = vecs.try_into().map_err(|_| bad("state"))?;
        match core {
            Core::Ami(_) => return Err(bad("AMI core")),
            Core::Perturbation(p) => {
                p.set_inputs(&self.du, &self.sigma);
                p.forget_stepper_cache();
                let s = &mut p.state;
                s.t = t;
                s.q.copy_from_slice(&q);
                s.qd.copy_from_slice(&qd);
                s.qdd.copy_from_slice(&qdd);
                s.a.copy_from_slice(&a);
            }
            Core::Nonlinear(b) => {
                let (x, xd, u, mp) = nl_extra.expect("nonlinear extra");
                let s = SimState {
                    t,
                    q,
                    qd,
                    qdd,
                    a,
                    x,
                    xd,
                };
                b.1.u.copy_from_slice(&u);
                b.1.sim
                    .set_inputs(&u)
                    .and_then(|_| b.1.sim.restore_with_matrix(&s, &mp))
                    .map_err(|e| PlantError::new(e.to_string()))?;
            }
        }
        Ok(())
    }

    /// The common end of every saved state: the held inputs du, sigma and
    /// nothing after them; then the core is rebuilt if its configuration
    /// (`key`, t0) differs from the current one.
    pub(super) fn restore_inputs_and_core(
        &mut self,
        key: &Key,
        t0: f64,
        t_last: f64,
        next: &mut dyn FnMut(&str) -> Result<f64, PlantError>,
        bad: &dyn Fn(&str) -> PlantError,
    ) -> Result<(), PlantError> {
        let mut du = Vec::with_capacity(self.layout.n_act);
        for _ in 0..self.layout.n_act {
            du.push(next("du")?);
        }
        let mut sg = Vec::with_capacity(self.layout.n_flex);
        for _ in 0..self.layout.n_flex {
            sg.push(next("sigma")?);
        }
        if next("end").is_ok() {
            return Err(bad("trailing values"));
        }
        let same = self.key.as_ref() == Some(key)
            && self.core.as_ref().is_some_and(|c| c.pert().tab.t0 == t0);
        if !same {
            self.horizon = self.horizon.max(t_last);
            self.build(key, t0).map_err(PlantError::new)?;
        }
        self.du = du;
        self.sigma = sg;
        Ok(())
    }
}
