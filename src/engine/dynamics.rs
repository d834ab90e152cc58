//! Dynamics stage: the residual of the minimal equations of motion, its
//! tangent, stresses and energy.
//!
//! Residual (generic over the scalar):
//! R(q, q̇, q̈, t, u) = DF_qᵀ (M ẍ − f) + σ_q − B u,
//! with f the nodal forces (the constant ones and, for a global moment M
//! on an Euler node, f_λ = 2 E(λ)ᵀM) and M ẍ including the
//! configuration-dependent inertia forces of the elements that have them,
//! ẍ = DF_q q̈ + DF_p ë_p + D²F(ė, ė). Because DF = DD_f⁻¹ (selected
//! columns), DF_qᵀ w is the DOF part of λ = DD_f⁻ᵀ w_f, so one transposed
//! solve gives R; σ = −λ are the stress resultants of all deformations
//! (reactions of rigid ones included) and λ_p = DF_pᵀ(Mẍ − f) the reaction
//! torques of the prescribed deformations. σ_q = S ε + S_d ε̇ for flexible
//! DOFs (and hinge springs on joints). Actuator u_a does positive work u·ė.
//!
//! Tangent (written once): M0 = ∂R/∂q̈, C0 = ∂R/∂q̇, K = ∂R/∂q, one column
//! per direction, by the tangent-linear stage [`Directional`]: the f64 LU of
//! DD_f of the converged point is reused for every direction (for
//! A(ε) = A + εA′: x′ = A⁻¹(b′ − A′x)), and only the element routines run in
//! dual arithmetic (A′ = D²D[δx] from the element Jacobians). This gives the
//! same derivative as running the whole residual in dual numbers (which is
//! still possible: the residual is generic over [`Scalar`]), without a dual
//! LU per direction.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::element::{ElementModel, MAX_COORDS, MAX_DEFS};
use super::kinematics::{gather, targets, KinematicsError, KinematicsWork};
use super::model::{DefKind, Mechanism};
use super::scalar::{Dual, Scalar};
use super::spatial::moment_force;

/// σ_el = Σⱼ S_ij e_j + S_d,ij ė_j of deformation `d` (global index) from
/// the deformation values `e` [m, rad] and rates `ed` (all deformations).
fn elastic_stress_of<T: Scalar>(mech: &Mechanism, d: usize, e: &[T], ed: &[T]) -> T {
    let def = &mech.defs[d];
    let el = &mech.elements[def.element.0];
    let nd = el.kind.n_defs();
    let i = def.local;
    let mut s = T::zero();
    for j in 0..nd {
        let dj = el.def_start + j;
        let (k, c) = (el.stiffness[i * nd + j], el.damping[i * nd + j]);
        if k != 0.0 {
            s += e[dj] * k;
        }
        if c != 0.0 {
            s += ed[dj] * c;
        }
    }
    s
}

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

    /// w_f = (M ẍ − s f − s f_M(λ) + f_c)_f from the current ẍ: f the
    /// constant nodal forces, f_M = 2 E(λ)ᵀM of the global moments on Euler
    /// nodes, f_c the configuration-dependent inertia forces of the elements.
    fn inertia_minus_force(&mut self, mech: &Mechanism, load_scale: f64) {
        for (i, &c) in mech.free.iter().enumerate() {
            let mut s = T::from_f64(-load_scale * mech.force[c]);
            for &(k, m) in mech.free_mass_rows.row(i) {
                s += self.kin.xdd[k] * m;
            }
            self.w[i] = s;
        }
        for nm in &mech.moments {
            let l = nm.lambda.map(|c| self.kin.x[c]);
            let f = moment_force(&l, nm.moment);
            for (k, &c) in nm.lambda.iter().enumerate() {
                if let Some(i) = mech.free_of[c] {
                    self.w[i] -= f[k] * load_scale;
                }
            }
        }
        if mech.configuration_mass {
            let mut xe = [T::zero(); MAX_COORDS];
            let mut ve = [T::zero(); MAX_COORDS];
            let mut ae = [T::zero(); MAX_COORDS];
            for el in mech.elements.iter().filter(|e| e.configuration_mass) {
                let ncl = el.kind.n_coords();
                gather(&el.coords, &self.kin.x, &mut xe);
                gather(&el.coords, &self.kin.xd, &mut ve);
                gather(&el.coords, &self.kin.xdd, &mut ae);
                let mut fe = [T::zero(); MAX_COORDS];
                let g = mech.gravity.map(|c| c * load_scale);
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
        elastic_stress_of(mech, d, &self.e, &self.ed)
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
    /// flexible and joint deformations). Global moments on Euler nodes have
    /// no potential in 3-D (a dead moment is not conservative) and are left
    /// out: with them, T + V is not an invariant.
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
    /// G0 = ∂/∂q [DF_q(q)ᵀ w] with w = M ẍ0 − f held fixed (geometric),
    /// plus the load stiffnesses −DF_qᵀ ∂f/∂x DF_q of the
    /// configuration-dependent loads (f_M = 2 E(λ)ᵀM of the moments on Euler
    /// nodes, the gravity load of a cubic centre line), linear in the static
    /// loads as G0 is.
    pub geometric: Vec<f64>,
    /// N0 = DF_qᵀ [M ∂ẍ/∂q + ∂f_c/∂q] (dynamic stiffening/softening), f_c the
    /// configuration-dependent inertia forces without gravity (rotary
    /// inertia of Euler nodes, the cubic centre line).
    pub dynamic: Vec<f64>,
}

/// Local second-derivative matrices of one element at a converged point
/// (f64, from element-local dual numbers in [`Directional::prepare`]); the
/// directional stage contracts them with the element part of δx, δẋ, δẍ.
/// `prepare` overwrites the entries within the element's coordinates and
/// deformations at every point; those beyond stay 0 from
/// [`Directional::new`] (the products over `MAX_COORDS` read them).
#[derive(Clone, Debug, Default)]
struct ElementCache {
    /// gv[i][b] = Σₐ ∂DDᵢₐ/∂x_b ẋₐ, ga the same with ẍ.
    gv: [[f64; MAX_COORDS]; MAX_DEFS],
    ga: [[f64; MAX_COORDS]; MAX_DEFS],
    /// hl[a][b] = Σᵢ λᵢ ∂DDᵢₐ/∂x_b.
    hl: [[f64; MAX_COORDS]; MAX_COORDS],
    /// ∂hᵢ/∂x_b and ∂hᵢ/∂ẋ_b of hᵢ = ẋᵀ D²Dᵢ ẋ.
    hx: [[f64; MAX_COORDS]; MAX_DEFS],
    hv: [[f64; MAX_COORDS]; MAX_DEFS],
    /// The element has configuration-dependent inertia forces f
    /// ([`ElementData::configuration_mass`](super::model::ElementData)).
    config_mass: bool,
    /// ∂f_a/∂x_b, ∂f_a/∂ẋ_b, ∂f_a/∂ẍ_b.
    fx: [[f64; MAX_COORDS]; MAX_COORDS],
    fv: [[f64; MAX_COORDS]; MAX_COORDS],
    fa: [[f64; MAX_COORDS]; MAX_COORDS],
    /// The gravity part of fx: ∂f_a/∂x_b at ẋ = ẍ = 0 (the load stiffness
    /// of a configuration-dependent gravity load; zero without gravity).
    fg: [[f64; MAX_COORDS]; MAX_COORDS],
    /// Row a of fx, fv, fa or fg has an entry that is not zero (±0).
    f_row: [bool; MAX_COORDS],
}

/// Whether every entry is zero (±0).
#[inline]
fn all_zero(v: &[f64]) -> bool {
    v.iter().all(|&x| x == 0.0)
}

#[inline]
fn dot6(a: &[f64; MAX_COORDS], b: &[f64; MAX_COORDS]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// One directional derivative of the residual at a converged f64 point, by
/// the tangent-linear (forward-mode) equations of the pipeline with the f64
/// LU of DD_f of the point and element-local second derivatives.
///
/// Contract: for a direction (δq, δq̇, δq̈) and an evaluator `ev` that holds
/// the converged kinematics, w and λ of the point (after
/// [`Evaluator::residual`]), [`Directional::eval`] writes the exact first
/// derivatives (to rounding) of the pipeline's intermediate results:
/// δx = DD_f⁻¹ δe, δẋ = DD_f⁻¹(δė − DD_f′ ẋ),
/// δẍ = DD_f⁻¹(δë − δ[ẋᵀD²Dẋ] − DD_f′ ẍ), δw = (M δẍ)_f + δf_c − s δf_M
/// (f_c the configuration-dependent inertia forces of the elements that have
/// them, δf_M = 2 E(δλ)ᵀM of the global moments on Euler nodes, s the load
/// scale), δλ = DD_f⁻ᵀ(δw − DD_f′ᵀ λ) and δR = δλ_q + δσ_el, where
/// DD_f′ = D²D[δx].
/// The element second derivatives are tabulated once per point by
/// [`Directional::prepare`] (element-local dual numbers along unit
/// directions), so a direction costs a few f64 triangular solves and small
/// local products. For the unit directions of the tangent,
/// [`Directional::prepare_units`] also tabulates the transfer columns
/// DD_f⁻¹ e_d of the DOF deformations, and [`Directional::eval_unit`] starts
/// from them (one solve less per direction). These are the same quantities
/// the dual residual computes (one dual LU per direction). No allocation
/// after `new`.
#[derive(Clone, Debug)]
pub struct Directional {
    /// δx, δẋ, δẍ on all coordinates (fixed coordinates 0) [m, rad, /s, /s²].
    pub dx: Vec<f64>,
    pub dxd: Vec<f64>,
    pub dxdd: Vec<f64>,
    /// δλ (all deformations; δσ = −δλ).
    pub dlambda: Vec<f64>,
    /// With `split`: the geometric part −DD_f⁻ᵀ (DD_f′ᵀ λ + s δf_M − δf_g)
    /// (w held fixed but for the load stiffnesses: moments, and f_g the
    /// gravity part of the configuration-dependent inertia forces f_c) and
    /// the dynamic part DD_f⁻ᵀ ((M δẍ)_f + δf_c − δf_g) of δλ; their sum is
    /// δλ.
    pub dlambda_geometric: Vec<f64>,
    pub dlambda_dynamic: Vec<f64>,
    /// δR (n_dofs) and its elastic part δσ_el on the DOFs.
    pub dr: Vec<f64>,
    pub delastic: Vec<f64>,
    de: Vec<f64>,
    ded: Vec<f64>,
    dedd: Vec<f64>,
    jv: Vec<f64>,
    ja: Vec<f64>,
    jl: Vec<f64>,
    fc: Vec<f64>,
    /// −s δf_M on the free coordinates.
    fm: Vec<f64>,
    /// The gravity part of `fc` (split only).
    fcg: Vec<f64>,
    /// The load scale s of the prepared point.
    load_scale: f64,
    rhs: Vec<f64>,
    presc0: Vec<[f64; 3]>,
    /// Per-element second derivatives of the prepared point.
    cache: Vec<ElementCache>,
    /// Transfer columns DD_f⁻¹ e_{d_j} of the DOFs (column j at
    /// `tq[j·nf..(j+1)·nf]`, free-coordinate order).
    tq: Vec<f64>,
    /// Unit seed and zeros (n_dofs).
    seed: Vec<f64>,
    zero: Vec<f64>,
    /// The batches of [`Directional::eval_units`] (nf × n_dofs, row-major,
    /// column j the unit direction j): right-hand sides and solutions of
    /// δẋ, δẍ and δλ (`bt2`: the geometric part with `split`), and DD_f′ ẍ,
    /// DD_f′ᵀ λ of each direction.
    bv: Vec<f64>,
    ba: Vec<f64>,
    bt: Vec<f64>,
    bt2: Vec<f64>,
    ja_m: Vec<f64>,
    jl_m: Vec<f64>,
    /// Whether direction j has a nonzero δẋ (n_dofs).
    has_v: Vec<bool>,
    /// The deformations whose target is DOF j ([`targets`]), per DOF.
    dof_defs: Vec<Vec<usize>>,
}

impl Directional {
    pub fn new(mech: &Mechanism) -> Self {
        let (nc, nf, n) = (mech.n_coords(), mech.n_free(), mech.n_dofs());
        let z = |k: usize| vec![0.0; k];
        Directional {
            dx: z(nc),
            dxd: z(nc),
            dxdd: z(nc),
            dlambda: z(nf),
            dlambda_geometric: z(nf),
            dlambda_dynamic: z(nf),
            dr: z(n),
            delastic: z(n),
            de: z(nf),
            ded: z(nf),
            dedd: z(nf),
            jv: z(nf),
            ja: z(nf),
            jl: z(nf),
            fc: z(nf),
            fm: z(nf),
            fcg: z(nf),
            load_scale: 1.0,
            rhs: z(nf),
            presc0: vec![[0.0; 3]; mech.n_prescribed()],
            cache: vec![ElementCache::default(); mech.elements.len()],
            tq: z(n * nf),
            seed: z(n),
            zero: z(n),
            bv: z(nf * n),
            ba: z(nf * n),
            bt: z(nf * n),
            bt2: z(nf * n),
            ja_m: z(nf * n),
            jl_m: z(nf * n),
            has_v: vec![false; n],
            dof_defs: (0..n)
                .map(|j| {
                    (0..mech.defs.len())
                        .filter(|&i| match mech.defs[i].kind {
                            DefKind::Flexible | DefKind::Joint { .. } => {
                                mech.defs[i].dof.unwrap_or(0) == j
                            }
                            _ => false,
                        })
                        .collect()
                })
                .collect(),
        }
    }

    /// Tabulate the element second derivatives at the point of `ev` (after
    /// [`Evaluator::residual`]); `load_scale` as in [`Inputs`].
    pub fn prepare(&mut self, mech: &Mechanism, ev: &Evaluator<f64>, load_scale: f64) {
        let kin = &ev.kin;
        self.load_scale = load_scale;
        let g = mech.gravity.map(|c| c * load_scale);
        let mut x0 = [0.0; MAX_COORDS];
        let mut v0 = [0.0; MAX_COORDS];
        let mut a0 = [0.0; MAX_COORDS];
        let mut xe = [Dual::default(); MAX_COORDS];
        let mut ve = [Dual::default(); MAX_COORDS];
        let mut ae = [Dual::default(); MAX_COORDS];
        let mut dj = [0.0; MAX_DEFS * MAX_COORDS * MAX_COORDS];
        let mut hv = [0.0; MAX_DEFS * MAX_COORDS];
        let mut he = [Dual::default(); MAX_DEFS];
        for (el, c) in mech.elements.iter().zip(self.cache.iter_mut()) {
            let nd = el.kind.n_defs();
            let ncl = el.kind.n_coords();
            gather(&el.coords, &kin.x, &mut x0);
            gather(&el.coords, &kin.xd, &mut v0);
            gather(&el.coords, &kin.xdd, &mut a0);
            // every entry read later is written below for a, b < ncl; the
            // rest stays 0 from `new` (the element's shape does not change)
            c.config_mass = false;
            let seed =
                |out: &mut [Dual; MAX_COORDS], base: &[f64; MAX_COORDS], b: Option<usize>| {
                    for k in 0..ncl {
                        out[k] = Dual::new(base[k], if Some(k) == b { 1.0 } else { 0.0 });
                    }
                };
            // ∂DDᵢₐ/∂x_b and ∂hᵢ/∂ẋ_b
            el.kind
                .second_derivatives(&x0[..ncl], &v0[..ncl], &mut dj, &mut hv);
            seed(&mut ve, &v0, None);
            let lam = &ev.lambda[el.def_start..el.def_start + nd];
            for b in 0..ncl {
                for i in 0..nd {
                    let (mut gv, mut ga) = (0.0, 0.0);
                    for a in 0..ncl {
                        let h = dj[(i * ncl + a) * ncl + b];
                        gv += h * v0[a];
                        ga += h * a0[a];
                    }
                    c.gv[i][b] = gv;
                    c.ga[i][b] = ga;
                    c.hv[i][b] = hv[i * ncl + b];
                }
                for a in 0..ncl {
                    let mut hl = 0.0;
                    for (i, &l) in lam.iter().enumerate() {
                        hl += dj[(i * ncl + a) * ncl + b] * l;
                    }
                    c.hl[a][b] = hl;
                }
                // ∂hᵢ/∂x_b
                seed(&mut xe, &x0, Some(b));
                el.kind
                    .directional_second(&xe[..ncl], &ve[..ncl], &mut he[..nd]);
                for i in 0..nd {
                    c.hx[i][b] = he[i].du;
                }
            }
            if !el.configuration_mass {
                continue;
            }
            for which in 0..3 {
                for b in 0..ncl {
                    seed(&mut xe, &x0, if which == 0 { Some(b) } else { None });
                    seed(&mut ve, &v0, if which == 1 { Some(b) } else { None });
                    seed(&mut ae, &a0, if which == 2 { Some(b) } else { None });
                    let mut fe = [Dual::default(); MAX_COORDS];
                    c.config_mass = el.kind.inertia_force(
                        mech.mass_model,
                        g,
                        &xe[..ncl],
                        &ve[..ncl],
                        &ae[..ncl],
                        &mut fe[..ncl],
                    );
                    if !c.config_mass {
                        break;
                    }
                    let m = match which {
                        0 => &mut c.fx,
                        1 => &mut c.fv,
                        _ => &mut c.fa,
                    };
                    for a in 0..ncl {
                        m[a][b] = fe[a].du;
                    }
                }
                if !c.config_mass {
                    break;
                }
            }
            if !(c.config_mass && g.iter().any(|&v| v != 0.0)) {
                for row in &mut c.fg[..ncl] {
                    row[..ncl].fill(0.0);
                }
            } else {
                let rest = [0.0; MAX_COORDS];
                for b in 0..ncl {
                    seed(&mut xe, &x0, Some(b));
                    seed(&mut ve, &rest, None);
                    seed(&mut ae, &rest, None);
                    let mut fe = [Dual::default(); MAX_COORDS];
                    el.kind.inertia_force(
                        mech.mass_model,
                        g,
                        &xe[..ncl],
                        &ve[..ncl],
                        &ae[..ncl],
                        &mut fe[..ncl],
                    );
                    for a in 0..ncl {
                        c.fg[a][b] = fe[a].du;
                    }
                }
            }
            for a in 0..ncl {
                c.f_row[a] = [&c.fx, &c.fv, &c.fa, &c.fg]
                    .iter()
                    .any(|m| !all_zero(&m[a][..ncl]));
            }
        }
    }

    /// [`Directional::prepare`] and the transfer columns DD_f⁻¹ e_d of the
    /// DOF deformations, for [`Directional::eval_unit`].
    pub fn prepare_units(&mut self, mech: &Mechanism, ev: &Evaluator<f64>, load_scale: f64) {
        self.prepare(mech, ev, load_scale);
        // one multi-right-hand-side solve (in `bv`, free until `eval_units`)
        let (nf, k) = (self.rhs.len(), mech.n_dofs());
        self.bv.fill(0.0);
        for (j, dof) in mech.dofs.iter().enumerate() {
            self.bv[dof.deformation * k + j] = 1.0;
        }
        ev.kin.lu.solve_many(&mut self.bv, k);
        for j in 0..k {
            for i in 0..nf {
                self.tq[j * nf + i] = self.bv[i * k + j];
            }
        }
    }

    /// The transfer column ∂x_f/∂q_j = DD_f⁻¹ e_{d_j} (free-coordinate
    /// order) of the point last given to [`Directional::prepare_units`].
    pub fn transfer_column(&self, j: usize) -> &[f64] {
        let nf = self.rhs.len();
        &self.tq[j * nf..(j + 1) * nf]
    }

    /// The derivative along (δq, δq̇, δq̈) at the point of `ev` (see the type's
    /// contract); `load_scale` as in [`Inputs`]; `split` also fills the
    /// geometric/dynamic parts of δλ. Tabulates the point first
    /// ([`Directional::prepare`]); for many directions at one point use
    /// `prepare` once and [`Directional::eval_prepared`].
    #[allow(clippy::too_many_arguments)]
    pub fn eval(
        &mut self,
        mech: &Mechanism,
        ev: &Evaluator<f64>,
        dq: &[f64],
        dqd: &[f64],
        dqdd: &[f64],
        load_scale: f64,
        split: bool,
    ) {
        self.prepare(mech, ev, load_scale);
        self.eval_prepared(mech, ev, dq, dqd, dqdd, split);
    }

    /// As [`Directional::eval`] at the point last given to `prepare` (same
    /// `ev`, unchanged since).
    pub fn eval_prepared(
        &mut self,
        mech: &Mechanism,
        ev: &Evaluator<f64>,
        dq: &[f64],
        dqd: &[f64],
        dqdd: &[f64],
        split: bool,
    ) {
        targets(
            mech,
            dq,
            dqd,
            dqdd,
            &self.presc0,
            &mut self.de,
            &mut self.ded,
            &mut self.dedd,
        );
        self.propagate(mech, ev, split, None);
    }

    /// The derivative along the j-th unit vector of q (`which` = 0), q̇ (1)
    /// or q̈ (2) at the point last given to [`Directional::prepare_units`].
    pub fn eval_unit(
        &mut self,
        mech: &Mechanism,
        ev: &Evaluator<f64>,
        which: usize,
        j: usize,
        split: bool,
    ) {
        self.unit_targets(mech, which, j);
        self.propagate(mech, ev, split, Some((which, j)));
    }

    /// [`Directional::eval_unit`] for every DOF j = 0..n_dofs at once (the
    /// same `which` and `split`), calling `out(j, self)` with the results of
    /// direction j in the public fields. Each of the pipeline's linear solves
    /// is one multi-right-hand-side solve for all n directions
    /// ([`Lu::solve_many`](super::dense::Lu::solve_many),
    /// [`Lu::solve_transpose_many`](super::dense::Lu::solve_transpose_many)),
    /// and every direction undergoes the operations of `eval_unit` in the
    /// same order: the results are `eval_unit`'s bit for bit.
    pub fn eval_units(
        &mut self,
        mech: &Mechanism,
        ev: &Evaluator<f64>,
        which: usize,
        split: bool,
        mut out: impl FnMut(usize, &Directional),
    ) {
        let lu = &ev.kin.lu;
        let (nf, k) = (self.rhs.len(), mech.n_dofs());
        let has_x = which == 0;
        // the targets of the zero direction; `unit_seed` sets and clears the
        // entries of direction j
        targets(
            mech,
            &self.zero,
            &self.zero,
            &self.zero,
            &self.presc0,
            &mut self.de,
            &mut self.ded,
            &mut self.dedd,
        );
        self.dx.fill(0.0);
        self.dxd.fill(0.0);
        self.dxdd.fill(0.0);
        // δx (the transfer columns), DD_f′ ẋ, DD_f′ ẍ, DD_f′ᵀ λ; the
        // right-hand sides of δẋ (without δx: DD_f′ = 0, and δẋ is the
        // transfer column (q̇) or zero (q̈))
        if has_x {
            for j in 0..k {
                self.unit_seed(which, j, 1.0);
                self.load_column(mech, which, j, 0);
                self.second_terms_x(mech, true);
                for i in 0..nf {
                    self.rhs[i] = self.ded[i] - self.jv[i];
                }
                self.has_v[j] = self.rhs.iter().any(|&v| v != 0.0);
                put_column(&mut self.bv, k, j, &self.rhs);
                put_column(&mut self.ja_m, k, j, &self.ja);
                put_column(&mut self.jl_m, k, j, &self.jl);
                self.unit_seed(which, j, 0.0);
            }
            lu.solve_many(&mut self.bv, k);
        } else {
            self.second_terms_x(mech, false);
            self.has_v.fill(which == 1);
        }
        // the right-hand sides of δẍ
        if which != 2 {
            for j in 0..k {
                self.unit_seed(which, j, 1.0);
                self.load_column(mech, which, j, 1);
                if has_x {
                    get_column(&self.ja_m, k, j, &mut self.ja);
                }
                self.accel_rhs(mech, has_x || self.has_v[j]);
                put_column(&mut self.ba, k, j, &self.rhs);
                self.unit_seed(which, j, 0.0);
            }
            lu.solve_many(&mut self.ba, k);
        }
        // the right-hand sides of δλ
        for j in 0..k {
            self.load_column(mech, which, j, 2);
            if has_x {
                get_column(&self.jl_m, k, j, &mut self.jl);
            }
            self.multiplier_rhs(mech, split, has_x);
            if split {
                put_column(&mut self.bt, k, j, &self.dlambda_dynamic);
                put_column(&mut self.bt2, k, j, &self.dlambda_geometric);
            } else {
                put_column(&mut self.bt, k, j, &self.dlambda);
            }
        }
        lu.solve_transpose_many(&mut self.bt, k);
        if split {
            lu.solve_transpose_many(&mut self.bt2, k);
        }
        for j in 0..k {
            self.unit_seed(which, j, 1.0);
            self.load_column(mech, which, j, 2);
            if split {
                get_column(&self.bt, k, j, &mut self.dlambda_dynamic);
                get_column(&self.bt2, k, j, &mut self.dlambda_geometric);
            } else {
                get_column(&self.bt, k, j, &mut self.dlambda);
            }
            self.finish(mech, split, Some((which, j)));
            out(j, self);
            self.unit_seed(which, j, 0.0);
        }
    }

    /// δe, δė, δë of the j-th unit vector of q (`which` = 0), q̇ (1) or q̈ (2).
    fn unit_targets(&mut self, mech: &Mechanism, which: usize, j: usize) {
        self.seed[j] = 1.0;
        let (s, z) = (&self.seed, &self.zero);
        let (dq, dqd, dqdd) = match which {
            0 => (s, z, z),
            1 => (z, s, z),
            _ => (z, z, s),
        };
        targets(
            mech,
            dq,
            dqd,
            dqdd,
            &self.presc0,
            &mut self.de,
            &mut self.ded,
            &mut self.dedd,
        );
        self.seed[j] = 0.0;
    }

    /// From the targets of the zero direction to those of the j-th unit
    /// vector of q/q̇/q̈ (`value` 1) and back (`value` 0): the deformations
    /// whose target is DOF j ([`targets`]: a flexible or joint deformation
    /// takes q of its DOF, so the others stay 0 either way).
    fn unit_seed(&mut self, which: usize, j: usize, value: f64) {
        let e = match which {
            0 => &mut self.de,
            1 => &mut self.ded,
            _ => &mut self.dedd,
        };
        for &d in &self.dof_defs[j] {
            e[d] = value;
        }
    }

    /// δx, δẋ (stage ≥ 1) and δẍ (stage 2) of unit direction j of
    /// [`Directional::eval_units`] from the transfer columns and the solved
    /// batches `bv`, `ba`; entries not yet known are left as they are (the
    /// fixed coordinates stay zero, as `eval_units` sets them).
    fn load_column(&mut self, mech: &Mechanism, which: usize, j: usize, stage: usize) {
        let (nf, k) = (self.rhs.len(), mech.n_dofs());
        let tq = &self.tq[j * nf..(j + 1) * nf];
        let col = |b: &[f64], dst: &mut [f64]| {
            for (&c, &v) in mech.free.iter().zip(b[j..].iter().step_by(k)) {
                dst[c] = v;
            }
        };
        match which {
            0 => {
                scatter_free(mech, tq, &mut self.dx);
                if stage >= 1 {
                    if self.has_v[j] {
                        col(&self.bv, &mut self.dxd);
                    } else {
                        self.dxd.fill(0.0);
                    }
                }
                if stage >= 2 {
                    col(&self.ba, &mut self.dxdd);
                }
            }
            1 => {
                scatter_free(mech, tq, &mut self.dxd);
                if stage >= 2 {
                    col(&self.ba, &mut self.dxdd);
                }
            }
            _ => scatter_free(mech, tq, &mut self.dxdd),
        }
    }

    /// DD_f′ ẋ, DD_f′ ẍ, DD_f′ᵀ λ (`jv`, `ja`, `jl`) from δx (zero unless
    /// `has_x`) and the tabulated element derivatives.
    fn second_terms_x(&mut self, mech: &Mechanism, has_x: bool) {
        self.jv.fill(0.0);
        self.ja.fill(0.0);
        self.jl.fill(0.0);
        if !has_x {
            return;
        }
        let mut xl = [0.0; MAX_COORDS];
        for (el, c) in mech.elements.iter().zip(&self.cache) {
            let nd = el.kind.n_defs();
            gather(&el.coords, &self.dx, &mut xl);
            for i in 0..nd {
                let r = el.def_start + i;
                self.jv[r] += dot6(&c.gv[i], &xl);
                self.ja[r] += dot6(&c.ga[i], &xl);
            }
            for (a, &cc) in el.coords.iter().enumerate() {
                if let Some(j) = mech.free_of[cc] {
                    self.jl[j] += dot6(&c.hl[a], &xl);
                }
            }
        }
    }

    /// `rhs` = δë − δh − DD_f′ ẍ, h = [ẋᵀ D²Dᵢ ẋ]ᵢ (δh from δx, δẋ only if
    /// `has_xv`).
    fn accel_rhs(&mut self, mech: &Mechanism, has_xv: bool) {
        for i in 0..self.rhs.len() {
            self.rhs[i] = self.dedd[i] - self.ja[i];
        }
        if !has_xv {
            return;
        }
        let mut xl = [0.0; MAX_COORDS];
        let mut vl = [0.0; MAX_COORDS];
        for (el, c) in mech.elements.iter().zip(&self.cache) {
            let nd = el.kind.n_defs();
            gather(&el.coords, &self.dx, &mut xl);
            gather(&el.coords, &self.dxd, &mut vl);
            // the products of a zero δx or δẋ are ±0: skipped (`rhs` is
            // never −0 here, so subtracting ±0 leaves it as it is)
            let ncl = el.coords.len();
            let (ux, uv) = (!all_zero(&xl[..ncl]), !all_zero(&vl[..ncl]));
            for i in 0..nd {
                let r = &mut self.rhs[el.def_start + i];
                match (ux, uv) {
                    (true, true) => *r -= dot6(&c.hx[i], &xl) + dot6(&c.hv[i], &vl),
                    (true, false) => *r -= dot6(&c.hx[i], &xl),
                    (false, true) => *r -= dot6(&c.hv[i], &vl),
                    (false, false) => {}
                }
            }
        }
    }

    /// From δx, δẋ, δẍ and `jl`: the right-hand sides of δλ before the
    /// transposed solve, in `dlambda` or (`split`) in `dlambda_dynamic` and
    /// `dlambda_geometric`; `has_x`: δx is not zero.
    fn multiplier_rhs(&mut self, mech: &Mechanism, split: bool, has_x: bool) {
        let nf = self.rhs.len();
        // (M δẍ)_f, into `rhs`
        for i in 0..nf {
            let mut s = 0.0;
            for &(k, m) in mech.free_mass_rows.row(i) {
                s += m * self.dxdd[k];
            }
            self.rhs[i] = s;
        }
        // δ of the configuration-dependent inertia forces (`fc`) and, with
        // `split`, of their gravity part (`fcg`)
        let config_mass = mech.configuration_mass;
        self.fc.fill(0.0);
        self.fcg.fill(0.0);
        if config_mass {
            let mut xl = [0.0; MAX_COORDS];
            let mut vl = [0.0; MAX_COORDS];
            let mut al = [0.0; MAX_COORDS];
            for (el, c) in mech.elements.iter().zip(&self.cache) {
                if !c.config_mass {
                    continue;
                }
                gather(&el.coords, &self.dx, &mut xl);
                gather(&el.coords, &self.dxd, &mut vl);
                gather(&el.coords, &self.dxdd, &mut al);
                // the products of a zero δx, δẋ or δẍ and of a zero row
                // are ±0, added to sums that start at +0: skipped (the
                // sums the same bit for bit)
                let ncl = el.coords.len();
                let live = [&xl, &vl, &al].map(|v| !all_zero(&v[..ncl]));
                for (a, &cc) in el.coords.iter().enumerate() {
                    let Some(i) = mech.free_of[cc] else {
                        continue;
                    };
                    if !c.f_row[a] {
                        continue;
                    }
                    let mut t = None;
                    for (k, (m, v)) in [(&c.fx, &xl), (&c.fv, &vl), (&c.fa, &al)]
                        .into_iter()
                        .enumerate()
                    {
                        if live[k] {
                            let d = dot6(&m[a], v);
                            t = Some(t.map_or(d, |t: f64| t + d));
                        }
                    }
                    if let Some(t) = t {
                        self.fc[i] += t;
                    }
                    if split && live[0] {
                        self.fcg[i] += dot6(&c.fg[a], &xl);
                    }
                }
            }
        }
        // −s δf_M = −s 2 E(δλ)ᵀM of the moments (f_M is linear in λ)
        self.fm.fill(0.0);
        if has_x {
            for nm in &mech.moments {
                let f = moment_force(&nm.lambda.map(|c| self.dx[c]), nm.moment);
                for (k, &c) in nm.lambda.iter().enumerate() {
                    if let Some(i) = mech.free_of[c] {
                        self.fm[i] -= f[k] * self.load_scale;
                    }
                }
            }
        }
        // δλ = DD_f⁻ᵀ(δw − DD_f′ᵀ λ)
        if split {
            // dynamic: (M δẍ)_f and δ of the inertia forces but for their
            // gravity part; geometric: −DD_f′ᵀ λ and the load stiffnesses
            // (moments, configuration-dependent gravity)
            self.dlambda_dynamic.copy_from_slice(&self.rhs);
            for ((g, &l), &f) in self
                .dlambda_geometric
                .iter_mut()
                .zip(&self.jl)
                .zip(&self.fm)
            {
                *g = f - l;
            }
            if config_mass {
                for i in 0..nf {
                    self.dlambda_dynamic[i] += self.fc[i] - self.fcg[i];
                    self.dlambda_geometric[i] += self.fcg[i];
                }
            }
        } else {
            for i in 0..self.dlambda.len() {
                self.dlambda[i] = self.rhs[i] + self.fc[i] + self.fm[i] - self.jl[i];
            }
        }
    }

    /// After the transposed solve(s): δλ (the sum of the parts with
    /// `split`), δσ_el and δR on the DOFs. `unit` = Some((which, j)): the
    /// direction is the j-th unit vector of q/q̇/q̈, whose δe, δė vanish but
    /// at the deformations of DOF j (both for q̈), so δσ_el is +0 (what
    /// [`elastic_stress_of`] sums from 0) on the DOFs of other elements.
    fn finish(&mut self, mech: &Mechanism, split: bool, unit: Option<(usize, usize)>) {
        if split {
            for i in 0..self.dlambda.len() {
                self.dlambda[i] = self.dlambda_geometric[i] + self.dlambda_dynamic[i];
            }
        }
        for (k, dof) in mech.dofs.iter().enumerate() {
            let d = dof.deformation;
            let touched = match unit {
                None => true,
                Some((2, _)) => false,
                Some((_, j)) => {
                    let el = &mech.elements[mech.defs[d].element.0];
                    let defs = el.def_start..el.def_start + el.kind.n_defs();
                    self.dof_defs[j].iter().any(|dj| defs.contains(dj))
                }
            };
            let s = if touched {
                elastic_stress_of(mech, d, &self.de, &self.ded)
            } else {
                0.0
            };
            self.delastic[k] = s;
            self.dr[k] = self.dlambda[dof.deformation] + s;
        }
    }

    /// The tangent-linear pipeline from δe, δė, δë (in `de`, `ded`, `dedd`);
    /// `unit` = Some((which, j)): the direction is the j-th unit vector of
    /// q/q̇/q̈ and the first solve is the tabulated transfer column.
    fn propagate(
        &mut self,
        mech: &Mechanism,
        ev: &Evaluator<f64>,
        split: bool,
        unit: Option<(usize, usize)>,
    ) {
        let kin = &ev.kin;
        let nf = self.rhs.len();
        let is_unit = |w: usize| matches!(unit, Some((u, _)) if u == w);
        let col_j = unit.map_or(0, |(_, j)| j);
        // δx = DD_f⁻¹ δe
        let has_x = match unit {
            Some((w, _)) => w == 0,
            None => self.de.iter().any(|&v| v != 0.0),
        };
        self.dx.fill(0.0);
        if has_x {
            if is_unit(0) {
                self.rhs
                    .copy_from_slice(&self.tq[col_j * nf..(col_j + 1) * nf]);
            } else {
                self.rhs.copy_from_slice(&self.de);
                kin.lu.solve(&mut self.rhs);
            }
            scatter_free(mech, &self.rhs, &mut self.dx);
        }
        // DD_f′ ẋ, DD_f′ ẍ, DD_f′ᵀ λ from the tabulated element derivatives
        self.second_terms_x(mech, has_x);
        // δẋ = DD_f⁻¹(δė − DD_f′ ẋ)
        for i in 0..nf {
            self.rhs[i] = self.ded[i] - self.jv[i];
        }
        let has_v = is_unit(1) || (!is_unit(2) && self.rhs.iter().any(|&v| v != 0.0));
        self.dxd.fill(0.0);
        if has_v {
            if is_unit(1) {
                self.rhs
                    .copy_from_slice(&self.tq[col_j * nf..(col_j + 1) * nf]);
            } else {
                kin.lu.solve(&mut self.rhs);
            }
            scatter_free(mech, &self.rhs, &mut self.dxd);
        }
        // δẍ = DD_f⁻¹(δë − δh − DD_f′ ẍ), h = [ẋᵀ D²Dᵢ ẋ]ᵢ
        if is_unit(2) {
            self.rhs
                .copy_from_slice(&self.tq[col_j * nf..(col_j + 1) * nf]);
        } else {
            self.accel_rhs(mech, has_x || has_v);
            kin.lu.solve(&mut self.rhs);
        }
        self.dxdd.fill(0.0);
        scatter_free(mech, &self.rhs, &mut self.dxdd);
        // δλ = DD_f⁻ᵀ(δw − DD_f′ᵀ λ)
        self.multiplier_rhs(mech, split, has_x);
        if split {
            kin.lu.solve_transpose(&mut self.dlambda_dynamic);
            kin.lu.solve_transpose(&mut self.dlambda_geometric);
        } else {
            kin.lu.solve_transpose(&mut self.dlambda);
        }
        self.finish(mech, split, unit);
    }
}

/// Column j of the row-major batch `b` with k columns ← `v`.
fn put_column(b: &mut [f64], k: usize, j: usize, v: &[f64]) {
    for (x, &y) in b[j..].iter_mut().step_by(k).zip(v) {
        *x = y;
    }
}

/// `v` ← column j of the row-major batch `b` with k columns.
fn get_column(b: &[f64], k: usize, j: usize, v: &mut [f64]) {
    for (y, &x) in v.iter_mut().zip(b[j..].iter().step_by(k)) {
        *y = x;
    }
}

/// `dst[c] = src[i]` for the i-th free coordinate c.
fn scatter_free(mech: &Mechanism, src: &[f64], dst: &mut [f64]) {
    for (i, &c) in mech.free.iter().enumerate() {
        dst[c] = src[i];
    }
}

/// Workspace for tangents (allocated once): an f64 evaluator re-solved at
/// the point and the directional stage.
#[derive(Clone, Debug)]
pub struct TangentWork {
    ev: Evaluator<f64>,
    dir: Directional,
    r: Vec<f64>,
}

impl TangentWork {
    pub fn new(mech: &Mechanism) -> Self {
        let n = mech.n_dofs();
        TangentWork {
            ev: Evaluator::new(mech),
            dir: Directional::new(mech),
            r: vec![0.0; n],
        }
    }

    /// The residual R(q, q̇, q̈, inp) at the point of the last
    /// [`tangent_parts`] (re-solved there in f64).
    pub fn residual(&self) -> &[f64] {
        &self.r
    }
}

/// M0, C0, K at (q, q̇, q̈): `ev` must hold converged f64 kinematics near
/// this point (its x is the Newton start); it is not modified.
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
///
/// Contract: column j of each part is the exact directional derivative of
/// [`Evaluator::residual`] along the j-th unit vector of q, q̇ or q̈
/// ([`Directional`]); the residual is first re-solved in f64 at
/// (q, q̇, q̈, inp) starting from `ev.kin.x`.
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
    tw.ev.kin.x.copy_from_slice(&ev.kin.x);
    tw.ev.residual(mech, q, qd, qdd, inp, &mut tw.r)?;
    tw.dir.prepare_units(mech, &tw.ev, inp.load_scale);
    for which in (0..3).filter(|&w| parts[w]) {
        let mat = match which {
            0 => &mut out.k,
            1 => &mut out.c,
            _ => &mut out.m,
        };
        tw.dir.eval_units(mech, &tw.ev, which, false, |j, d| {
            for i in 0..n {
                mat[i * n + j] = d.dr[i];
            }
        });
    }
    Ok(())
}

/// Split K0_total at (q, q̇, q̈) into Kεε, G0, N0 (K0_total = Kεε + G0 + N0 up
/// to rounding, for every mass model). `ev` must hold the converged
/// f64 kinematics, w and λ of this point (after [`Evaluator::residual`] with
/// the same inputs).
pub fn stiffness_split(
    mech: &Mechanism,
    ev: &Evaluator<f64>,
    tw: &mut TangentWork,
    q: &[f64],
    _qd: &[f64],
    _qdd: &[f64],
    _t: f64,
) -> Result<StiffnessSplit, KinematicsError> {
    let n = q.len();
    let mut split = StiffnessSplit {
        elastic: vec![0.0; n * n],
        geometric: vec![0.0; n * n],
        dynamic: vec![0.0; n * n],
    };
    tw.dir.prepare_units(mech, ev, 1.0);
    tw.dir.eval_units(mech, ev, 0, true, |j, d| {
        for (i, dof) in mech.dofs.iter().enumerate() {
            split.geometric[i * n + j] = d.dlambda_geometric[dof.deformation];
            split.dynamic[i * n + j] = d.dlambda_dynamic[dof.deformation];
            split.elastic[i * n + j] = d.delastic[i];
        }
    });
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
    let mut sig = [0.0; MAX_DEFS];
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
