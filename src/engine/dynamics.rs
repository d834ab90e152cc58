//! Dynamics stage: the residual of the minimal equations of motion, its
//! tangent, stresses and energy.
//!
//! Residual (generic over the scalar):
//! R(q, q̇, q̈, t, u) = DF_qᵀ (M ẍ − f) + σ_q − B u,
//! ẍ = DF_q q̈ + DF_p ë_p + D²F(ė, ė). Because DF = DD_f⁻¹ (selected
//! columns), DF_qᵀ w is the DOF part of λ = DD_f⁻ᵀ w_f, so one transposed
//! solve gives R; σ = −λ are the stress resultants of all deformations
//! (reactions of rigid ones included) and λ_p = DF_pᵀ(Mẍ − f) the reaction
//! torques of the prescribed deformations. σ_q = S ε + S_d ε̇ for flexible
//! DOFs (and hinge springs on joints). Actuator u_a does positive work u·ė.
//!
//! Tangent (written once): M0 = ∂R/∂q̈, C0 = ∂R/∂q̇, K = ∂R/∂q by forward-mode
//! dual numbers through the same residual, one direction per column. The
//! kinematics is solved in f64; the dual evaluation starts from that solution
//! and takes one Newton correction, which by the implicit function theorem
//! gives the exact first derivative of x(q).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::element::{ElementModel, MAX_COORDS};
use super::kinematics::{gather, targets, KinematicsError, KinematicsWork};
use super::model::{DefKind, MassModel, Mechanism};
use super::scalar::{Dual, Scalar};

/// Inputs of one residual evaluation.
#[derive(Clone, Copy, Debug)]
pub struct Inputs<'a> {
    /// Time t [s] (prescribed motions).
    pub t: f64,
    /// Actuator inputs u (one per actuator) [N m or N].
    pub u: &'a [f64],
    /// Factor on the constant nodal forces f (load stepping in statics; 1).
    pub load_scale: f64,
}

/// Workspace of residual evaluations in scalar T (allocated once).
#[derive(Clone, Debug)]
pub struct Evaluator<T> {
    pub kin: KinematicsWork<T>,
    /// Deformation targets e, ė, ë (all deformations).
    pub e: Vec<T>,
    pub ed: Vec<T>,
    pub edd: Vec<T>,
    /// w_f = (M ẍ − f) on the free coordinates.
    pub w: Vec<T>,
    /// λ = DD_f⁻ᵀ w_f (σ = −λ).
    pub lambda: Vec<T>,
    presc: Vec<[f64; 3]>,
}

impl<T: Scalar> Evaluator<T> {
    pub fn new(mech: &Mechanism) -> Self {
        let nf = mech.n_free();
        Evaluator {
            kin: KinematicsWork::new(mech),
            e: vec![T::zero(); nf],
            ed: vec![T::zero(); nf],
            edd: vec![T::zero(); nf],
            w: vec![T::zero(); nf],
            lambda: vec![T::zero(); nf],
            presc: vec![[0.0; 3]; mech.n_prescribed()],
        }
    }

    /// Kinematics (position, velocity, acceleration) at (q, q̇, q̈, t).
    pub fn kinematics(
        &mut self,
        mech: &Mechanism,
        q: &[T],
        qd: &[T],
        qdd: &[T],
        t: f64,
    ) -> Result<(), KinematicsError> {
        mech.prescribed_motion(t, &mut self.presc);
        targets(
            mech,
            q,
            qd,
            qdd,
            &self.presc,
            &mut self.e,
            &mut self.ed,
            &mut self.edd,
        );
        self.kin.position(mech, &self.e, t)?;
        self.kin.velocity(mech, &self.ed);
        self.kin.acceleration(mech, &self.edd);
        Ok(())
    }

    /// w_f = (M ẍ − s f)_f from the current ẍ.
    fn inertia_minus_force(&mut self, mech: &Mechanism, load_scale: f64) {
        let nc = mech.n_coords();
        for (i, &c) in mech.free.iter().enumerate() {
            let row = &mech.mass[c * nc..c * nc + nc];
            let mut s = T::from_f64(-load_scale * mech.force[c]);
            for (m, a) in row.iter().zip(&self.kin.xdd) {
                if *m != 0.0 {
                    s += *a * *m;
                }
            }
            self.w[i] = s;
        }
        if mech.mass_model == MassModel::Cubic {
            let mut xe = [T::zero(); MAX_COORDS];
            let mut ve = [T::zero(); MAX_COORDS];
            let mut ae = [T::zero(); MAX_COORDS];
            for el in &mech.elements {
                let ncl = el.kind.n_coords();
                gather(&el.coords, &self.kin.x, &mut xe);
                gather(&el.coords, &self.kin.xd, &mut ve);
                gather(&el.coords, &self.kin.xdd, &mut ae);
                let mut fe = [T::zero(); MAX_COORDS];
                let g = [mech.gravity[0] * load_scale, mech.gravity[1] * load_scale];
                if el.kind.inertia_force(
                    mech.mass_model,
                    g,
                    &xe[..ncl],
                    &ve[..ncl],
                    &ae[..ncl],
                    &mut fe[..ncl],
                ) {
                    for (a, &c) in el.coords.iter().enumerate() {
                        if let Some(i) = mech.free_of[c] {
                            self.w[i] += fe[a];
                        }
                    }
                }
            }
        }
    }

    /// Elastic + damping stress σ_el of deformation `d` (global index).
    pub fn elastic_stress(&self, mech: &Mechanism, d: usize) -> T {
        let def = &mech.defs[d];
        let el = &mech.elements[def.element.0];
        let nd = el.kind.n_defs();
        let i = def.local;
        let mut s = T::zero();
        for j in 0..nd {
            let dj = el.def_start + j;
            let (k, c) = (el.stiffness[i * nd + j], el.damping[i * nd + j]);
            if k != 0.0 {
                s += self.e[dj] * k;
            }
            if c != 0.0 {
                s += self.ed[dj] * c;
            }
        }
        s
    }

    /// The residual R (length n_dofs) at (q, q̇, q̈); afterwards `kin`, `w`,
    /// `lambda` hold the kinematics, M ẍ − f and λ of this point.
    pub fn residual(
        &mut self,
        mech: &Mechanism,
        q: &[T],
        qd: &[T],
        qdd: &[T],
        inp: Inputs<'_>,
        r: &mut [T],
    ) -> Result<(), KinematicsError> {
        self.kinematics(mech, q, qd, qdd, inp.t)?;
        self.inertia_minus_force(mech, inp.load_scale);
        self.lambda.copy_from_slice(&self.w);
        self.kin.lu.solve_transpose(&mut self.lambda);
        for (k, dof) in mech.dofs.iter().enumerate() {
            r[k] = self.lambda[dof.deformation] + self.elastic_stress(mech, dof.deformation);
        }
        for (a, &k) in mech.actuated.iter().enumerate() {
            r[k] -= T::from_f64(inp.u.get(a).copied().unwrap_or(0.0));
        }
        Ok(())
    }
}

impl Evaluator<f64> {
    /// Stress resultants σ = −DD_f⁻ᵀ (M ẍ − f)_f of every deformation after a
    /// residual evaluation (for DOFs in equilibrium: σ_el − B u).
    pub fn stresses(&self, out: &mut [f64]) {
        for (o, l) in out.iter_mut().zip(&self.lambda) {
            *o = -l;
        }
    }

    /// Reaction torques/forces τ = DF_pᵀ (M ẍ − f) of the prescribed
    /// deformations (what a drive must apply), after a residual evaluation.
    pub fn prescribed_reactions(&self, mech: &Mechanism, out: &mut [f64]) {
        for (o, &d) in out.iter_mut().zip(&mech.prescribed) {
            *o = self.lambda[d];
        }
    }

    /// Kinetic energy ½ ẋᵀ M ẋ [J] of the current kinematics.
    pub fn kinetic_energy(&self, mech: &Mechanism) -> f64 {
        let nc = mech.n_coords();
        let v = &self.kin.xd;
        let mut s = 0.0;
        for i in 0..nc {
            for j in 0..nc {
                let m = mech.mass[i * nc + j];
                if m != 0.0 {
                    s += v[i] * m * v[j];
                }
            }
        }
        let mut t = 0.5 * s;
        for el in &mech.elements {
            let (xe, ve) = self.element_state(el);
            t += el
                .kind
                .inertia_energy(
                    mech.mass_model,
                    mech.gravity,
                    &xe[..el.coords.len()],
                    &ve[..el.coords.len()],
                )
                .0;
        }
        t
    }

    fn element_state(
        &self,
        el: &super::model::ElementData,
    ) -> ([f64; MAX_COORDS], [f64; MAX_COORDS]) {
        let mut xe = [0.0; MAX_COORDS];
        let mut ve = [0.0; MAX_COORDS];
        gather(&el.coords, &self.kin.x, &mut xe);
        gather(&el.coords, &self.kin.xd, &mut ve);
        (xe, ve)
    }

    /// Potential energy −fᵀ(x − x0) + ½ Σ εᵀ S ε [J] (elastic part over the
    /// flexible and joint deformations).
    pub fn potential_energy(&self, mech: &Mechanism) -> f64 {
        let mut v = 0.0;
        for (c, f) in mech.force.iter().enumerate() {
            v -= f * (self.kin.x[c] - mech.x0[c]);
        }
        for el in &mech.elements {
            let (xe, ve) = self.element_state(el);
            let n = el.coords.len();
            let mut x0 = [0.0; MAX_COORDS];
            gather(&el.coords, &mech.x0, &mut x0);
            let p1 = el
                .kind
                .inertia_energy(mech.mass_model, mech.gravity, &xe[..n], &ve[..n])
                .1;
            let p0 = el
                .kind
                .inertia_energy(mech.mass_model, mech.gravity, &x0[..n], &ve[..n])
                .1;
            v += p1 - p0;
            let nd = el.kind.n_defs();
            for i in 0..nd {
                for j in 0..nd {
                    let (di, dj) = (el.def_start + i, el.def_start + j);
                    let elastic = |d: usize| {
                        matches!(mech.defs[d].kind, DefKind::Flexible | DefKind::Joint { .. })
                    };
                    if elastic(di) && elastic(dj) {
                        v += 0.5 * self.e[di] * el.stiffness[i * nd + j] * self.e[dj];
                    }
                }
            }
        }
        v
    }
}

/// The tangent matrices (n_dofs², row-major; column j = derivative w.r.t. the
/// j-th entry): M0 = ∂R/∂q̈, C0 = ∂R/∂q̇, K = ∂R/∂q (K0_total).
#[derive(Clone, Debug, PartialEq)]
pub struct Tangent {
    pub n: usize,
    pub m: Vec<f64>,
    pub c: Vec<f64>,
    pub k: Vec<f64>,
}

impl Tangent {
    pub fn new(n: usize) -> Self {
        Tangent {
            n,
            m: vec![0.0; n * n],
            c: vec![0.0; n * n],
            k: vec![0.0; n * n],
        }
    }
}

/// The pieces of K0_total needed by the perturbation method (n_dofs²).
#[derive(Clone, Debug, PartialEq)]
pub struct StiffnessSplit {
    /// Kεε = ∂σ_q/∂q: elastic stiffness (S on flexible DOFs, hinge springs).
    pub elastic: Vec<f64>,
    /// G0 = ∂/∂q [DF_q(q)ᵀ w] with w = M ẍ0 − f held fixed (geometric).
    pub geometric: Vec<f64>,
    /// N0 = DF_qᵀ M ∂ẍ/∂q (dynamic stiffening/softening).
    pub dynamic: Vec<f64>,
}

/// Dual-number workspace for tangents (allocated once).
#[derive(Clone, Debug)]
pub struct TangentWork {
    ev: Evaluator<Dual>,
    q: Vec<Dual>,
    qd: Vec<Dual>,
    qdd: Vec<Dual>,
    r: Vec<Dual>,
    wf: Vec<f64>,
    tmp: Vec<f64>,
}

impl TangentWork {
    pub fn new(mech: &Mechanism) -> Self {
        let n = mech.n_dofs();
        TangentWork {
            ev: Evaluator::new(mech),
            q: vec![Dual::default(); n],
            qd: vec![Dual::default(); n],
            qdd: vec![Dual::default(); n],
            r: vec![Dual::default(); n],
            wf: vec![0.0; mech.n_free()],
            tmp: vec![0.0; mech.n_free()],
        }
    }

    fn seed(&mut self, q: &[f64], qd: &[f64], qdd: &[f64], which: usize, j: usize, x: &[f64]) {
        for i in 0..q.len() {
            self.q[i] = Dual::constant(q[i]);
            self.qd[i] = Dual::constant(qd[i]);
            self.qdd[i] = Dual::constant(qdd[i]);
        }
        match which {
            0 => self.q[j].du = 1.0,
            1 => self.qd[j].du = 1.0,
            _ => self.qdd[j].du = 1.0,
        }
        for (d, &v) in self.ev.kin.x.iter_mut().zip(x) {
            *d = Dual::constant(v);
        }
    }
}

/// M0, C0, K at (q, q̇, q̈): `ev` must hold the converged f64 kinematics of
/// this point (e.g. after [`Evaluator::residual`]); it is not modified.
#[allow(clippy::too_many_arguments)]
pub fn tangent(
    mech: &Mechanism,
    ev: &Evaluator<f64>,
    tw: &mut TangentWork,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    inp: Inputs<'_>,
    out: &mut Tangent,
) -> Result<(), KinematicsError> {
    tangent_parts(mech, ev, tw, q, qd, qdd, inp, [true; 3], out)
}

/// As [`tangent`], computing only the parts selected by `parts` = [K, C0, M0].
#[allow(clippy::too_many_arguments)]
pub fn tangent_parts(
    mech: &Mechanism,
    ev: &Evaluator<f64>,
    tw: &mut TangentWork,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    inp: Inputs<'_>,
    parts: [bool; 3],
    out: &mut Tangent,
) -> Result<(), KinematicsError> {
    let n = q.len();
    for which in (0..3).filter(|&w| parts[w]) {
        for j in 0..n {
            tw.seed(q, qd, qdd, which, j, &ev.kin.x);
            let (qq, qqd, qqdd) = (
                std::mem::take(&mut tw.q),
                std::mem::take(&mut tw.qd),
                std::mem::take(&mut tw.qdd),
            );
            let res = tw.ev.residual(mech, &qq, &qqd, &qqdd, inp, &mut tw.r);
            tw.q = qq;
            tw.qd = qqd;
            tw.qdd = qqdd;
            res?;
            let mat = match which {
                0 => &mut out.k,
                1 => &mut out.c,
                _ => &mut out.m,
            };
            for i in 0..n {
                mat[i * n + j] = tw.r[i].du;
            }
        }
    }
    Ok(())
}

/// Split K0_total at (q, q̇, q̈) into Kεε, G0, N0 (K0_total = Kεε + G0 + N0 up
/// to rounding). `ev` must hold the converged f64 kinematics and w of this
/// point (after [`Evaluator::residual`] with the same inputs).
pub fn stiffness_split(
    mech: &Mechanism,
    ev: &Evaluator<f64>,
    tw: &mut TangentWork,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    t: f64,
) -> Result<StiffnessSplit, KinematicsError> {
    let n = q.len();
    let nc = mech.n_coords();
    let mut split = StiffnessSplit {
        elastic: vec![0.0; n * n],
        geometric: vec![0.0; n * n],
        dynamic: vec![0.0; n * n],
    };
    tw.wf.copy_from_slice(&ev.w);
    for j in 0..n {
        tw.seed(q, qd, qdd, 0, j, &ev.kin.x);
        let (qq, qqd, qqdd) = (
            std::mem::take(&mut tw.q),
            std::mem::take(&mut tw.qd),
            std::mem::take(&mut tw.qdd),
        );
        let res = tw.ev.kinematics(mech, &qq, &qqd, &qqdd, t);
        tw.q = qq;
        tw.qd = qqd;
        tw.qdd = qqdd;
        res?;
        // G0: d/dq_j of DD_f(q)⁻ᵀ w with w fixed
        for (l, &w) in tw.ev.lambda.iter_mut().zip(&tw.wf) {
            *l = Dual::constant(w);
        }
        tw.ev.kin.lu.solve_transpose(&mut tw.ev.lambda);
        // N0: DF_qᵀ M ∂ẍ/∂q_j (f64 LU of the point)
        for (i, &c) in mech.free.iter().enumerate() {
            let row = &mech.mass[c * nc..c * nc + nc];
            tw.tmp[i] = row.iter().zip(&tw.ev.kin.xdd).map(|(m, a)| m * a.du).sum();
        }
        ev.kin.lu.solve_transpose(&mut tw.tmp);
        for (i, dof) in mech.dofs.iter().enumerate() {
            split.geometric[i * n + j] = tw.ev.lambda[dof.deformation].du;
            split.dynamic[i * n + j] = tw.tmp[dof.deformation];
            split.elastic[i * n + j] = tw.ev.elastic_stress(mech, dof.deformation).du;
        }
    }
    Ok(split)
}

/// G0 in its first form DF_qᵀ [Σᵢ σ0ᵢ D²Dᵢ] DF_q, σ0 = −λ of `ev` (after a
/// residual evaluation); n_dofs², row-major.
pub fn geometric_stiffness_hessian_form(mech: &Mechanism, ev: &Evaluator<f64>) -> Vec<f64> {
    let nf = mech.n_free();
    let n = mech.n_dofs();
    // DF_q restricted to the free coordinates: nf × n
    let mut df = vec![0.0; nf * n];
    let mut col = vec![0.0; nf];
    for (k, dof) in mech.dofs.iter().enumerate() {
        col.fill(0.0);
        col[dof.deformation] = 1.0;
        ev.kin.lu.solve(&mut col);
        for i in 0..nf {
            df[i * n + k] = col[i];
        }
    }
    let mut h = vec![0.0; nf * nf];
    let mut xe = [0.0; MAX_COORDS];
    let mut he = [0.0; MAX_COORDS * MAX_COORDS];
    let mut sig = [0.0; 3];
    for el in &mech.elements {
        let nd = el.kind.n_defs();
        let ncl = el.kind.n_coords();
        gather(&el.coords, &ev.kin.x, &mut xe);
        for (i, s) in sig.iter_mut().enumerate().take(nd) {
            *s = -ev.lambda[el.def_start + i];
        }
        el.kind
            .hessian_contract(&xe[..ncl], &sig[..nd], &mut he[..ncl * ncl]);
        for a in 0..ncl {
            let Some(fa) = mech.free_of[el.coords[a]] else {
                continue;
            };
            for b in 0..ncl {
                if let Some(fb) = mech.free_of[el.coords[b]] {
                    h[fa * nf + fb] += he[a * ncl + b];
                }
            }
        }
    }
    let mut g = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for a in 0..nf {
                let dai = df[a * n + i];
                if dai == 0.0 {
                    continue;
                }
                for b in 0..nf {
                    s += dai * h[a * nf + b] * df[b * n + j];
                }
            }
            g[i * n + j] = s;
        }
    }
    g
}
