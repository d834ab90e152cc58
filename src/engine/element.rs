//! Finite elements: every element type answers the same questions
//! ([`ElementModel`]), generic over the [`Scalar`]: its deformations, their
//! derivatives (by default from `deformations` alone through second-order
//! jets: [`generic_jacobian`], [`generic_hessian_contract`],
//! [`generic_directional_second`]; the planar elements override them
//! analytically), stiffness, mass, gravity, configuration-dependent inertia,
//! units and bounds of its deformations, its joint rotation. The engine does
//! not look at element kinds: a new element is a new [`ElementKind`]
//! variant (with its [`ElementSpec`] and a case in [`ElementKind::build`]).
//!
//! Element coordinates are the element's slice of the global coordinate
//! vector, in the order given by the element's `coords` list. Both planar
//! elements use `[x_p, y_p, φ_p, x_q, y_q, φ_q]` ([m], [m], [rad]).
//! Matrices are dense, row-major.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::model::{BeamProps, MassModel, ModelError, NodeKind};
use super::scalar::{Jet, Scalar};

/// Largest number of coordinates of one element (planar: 6; spatial beam
/// and hinge: 14 = two nodes of x, y, z, λ0..λ3).
pub const MAX_COORDS: usize = 14;
/// Largest number of deformations of one element (planar: 3; spatial beam: 6).
pub const MAX_DEFS: usize = 6;

/// The questions every element answers.
///
/// Contract: `x` has `n_coords()` entries; `e`, `dd`, `out` have the sizes
/// stated per method; deformations are zero in the initial configuration the
/// element was built in.
pub trait ElementModel {
    fn n_coords(&self) -> usize;
    fn n_defs(&self) -> usize;
    /// Deformations D(x_e), `e.len() == n_defs`.
    fn deformations<T: Scalar>(&self, x: &[T], e: &mut [T]);
    /// Jacobian DD = ∂D/∂x_e, `n_defs × n_coords` row-major. Default:
    /// [`generic_jacobian`] (jets through `deformations`).
    fn jacobian<T: Scalar>(&self, x: &[T], dd: &mut [T]) {
        generic_jacobian(self, x, dd)
    }
    /// Σᵢ σᵢ ∂²Dᵢ/∂x², `n_coords × n_coords` row-major (symmetric). Default:
    /// [`generic_hessian_contract`].
    fn hessian_contract<T: Scalar>(&self, x: &[T], sigma: &[T], out: &mut [T]) {
        generic_hessian_contract(self, x, sigma, out)
    }
    /// vᵀ ∂²Dᵢ/∂x² v for every deformation i, `out.len() == n_defs`.
    /// Default: [`generic_directional_second`].
    fn directional_second<T: Scalar>(&self, x: &[T], v: &[T], out: &mut [T]) {
        generic_directional_second(self, x, v, out)
    }
    /// Stiffness S (σ = S ε), `n_defs × n_defs`.
    fn stiffness(&self, s: &mut [f64]);
    /// Deformation damping S_d (σ_d = S_d ε̇), `n_defs × n_defs`.
    fn damping(&self, sd: &mut [f64]);
    /// Constant mass matrix on the element's coordinates, `n_coords²`.
    fn mass(&self, model: MassModel, m: &mut [f64]);
    /// Work-equivalent nodal forces of the gravity acceleration g [m/s²]
    /// (a global 3-vector; planar elements use its x and y components) on the
    /// constant masses of `mass(model)`; the gravity of the
    /// configuration-dependent masses goes to `inertia_force`.
    fn gravity_load(&self, model: MassModel, g: [f64; 3], f: &mut [f64]);
    /// Whether the element has configuration-dependent masses under `model`
    /// (then the engine calls `inertia_force` at every evaluation and
    /// differentiates it in the tangent). Default: none.
    fn has_configuration_mass(&self, _model: MassModel) -> bool {
        false
    }
    /// The physical kind of deformation `i` (its unit and its stress's).
    fn deformation_unit(&self, i: usize) -> DefUnit;
    /// Half-range [m or rad] of flexible deformation `i` beyond which a
    /// first-order (perturbation) model of it is meaningless.
    fn flexible_bound(&self, i: usize) -> f64;
    /// The large relative rotation of a hinge: (local deformation index,
    /// unit rotation axis, global, in the initial configuration). None for
    /// elements without one (beams, pseudo-elements).
    fn joint_rotation(&self) -> Option<(usize, [f64; 3])> {
        None
    }
    /// Configuration-dependent inertia minus gravity forces, *added* to `f`
    /// (n_coords): ∫ δrᵀ(r̈ − g) dm for masses not in the constant matrix.
    /// `x`, `v`, `a`: element coordinates, velocities, accelerations.
    /// Returns false (and adds nothing) if the element has none.
    fn inertia_force<T: Scalar>(
        &self,
        _model: MassModel,
        _g: [f64; 3],
        _x: &[T],
        _v: &[T],
        _a: &[T],
        _f: &mut [T],
    ) -> bool {
        false
    }
    /// Kinetic and gravity potential energy [J] of the configuration-dependent
    /// masses of `inertia_force`: (½∫|ṙ|² dm, −∫ g·(r − r0) dm).
    fn inertia_energy(
        &self,
        _model: MassModel,
        _g: [f64; 3],
        _x: &[f64],
        _v: &[f64],
    ) -> (f64, f64) {
        (0.0, 0.0)
    }
}

/// The deformations as second-order jets along the direction d(i) from x.
fn jet_deformations<E: ElementModel + ?Sized, T: Scalar>(
    el: &E,
    x: &[T],
    d: impl Fn(usize) -> T,
    ej: &mut [Jet<T>; MAX_DEFS],
) {
    let z = T::zero();
    let n = el.n_coords();
    let mut xj = [Jet::new(z, z, z); MAX_COORDS];
    for i in 0..n {
        xj[i] = Jet::new(x[i], d(i), z);
    }
    el.deformations(&xj[..n], &mut ej[..el.n_defs()]);
}

/// 1 if i ∈ {a, b}, else 0.
fn unit_pair<T: Scalar>(i: usize, a: usize, b: usize) -> T {
    T::from_f64(if i == a || i == b { 1.0 } else { 0.0 })
}

/// DD from `deformations` alone: one second-order jet per coordinate k
/// along the unit vector e_k (its first-order part is column k).
pub fn generic_jacobian<E: ElementModel + ?Sized, T: Scalar>(el: &E, x: &[T], dd: &mut [T]) {
    let (n, nd) = (el.n_coords(), el.n_defs());
    let z = T::zero();
    let mut ej = [Jet::new(z, z, z); MAX_DEFS];
    for k in 0..n {
        jet_deformations(el, x, |i| unit_pair(i, k, k), &mut ej);
        for i in 0..nd {
            dd[i * n + k] = ej[i].d1;
        }
    }
}

/// vᵀ D²Dᵢ v from `deformations` alone: the second-order part of one jet
/// along v.
pub fn generic_directional_second<E: ElementModel + ?Sized, T: Scalar>(
    el: &E,
    x: &[T],
    v: &[T],
    out: &mut [T],
) {
    let z = T::zero();
    let mut ej = [Jet::new(z, z, z); MAX_DEFS];
    jet_deformations(el, x, |i| v[i], &mut ej);
    for i in 0..el.n_defs() {
        out[i] = ej[i].d2;
    }
}

/// Σᵢ σᵢ D²Dᵢ from `deformations` alone, by polarisation of second-order
/// jets: H_aa from the jet along e_a, H_ab = (h(e_a + e_b) − H_aa − H_bb)/2
/// with h(d) = dᵀ(Σσ D²D)d (n(n+1)/2 jets; exact up to rounding).
pub fn generic_hessian_contract<E: ElementModel + ?Sized, T: Scalar>(
    el: &E,
    x: &[T],
    sigma: &[T],
    out: &mut [T],
) {
    let (n, nd) = (el.n_coords(), el.n_defs());
    let z = T::zero();
    let mut ej = [Jet::new(z, z, z); MAX_DEFS];
    let mut h = |a: usize, b: usize| -> T {
        jet_deformations(el, x, |i| unit_pair(i, a, b), &mut ej);
        let mut s = z;
        for i in 0..nd {
            s += sigma[i] * ej[i].d2;
        }
        s
    };
    for a in 0..n {
        out[a * n + a] = h(a, a);
    }
    for a in 0..n {
        for b in a + 1..n {
            let v = (h(a, b) - out[a * n + a] - out[b * n + b]) * 0.5;
            out[a * n + b] = v;
            out[b * n + a] = v;
        }
    }
}

/// The physical kind of one deformation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DefUnit {
    /// A length [m]; its stress is a force [N].
    Length,
    /// An angle [rad]; its stress is a moment [N m].
    Angle,
    /// A pure number (a normalisation); its stress is a work [N m].
    Number,
}

impl DefUnit {
    /// The unit symbol of the deformation (FMI style: `m`, `rad`, ``).
    pub fn symbol(self) -> &'static str {
        match self {
            DefUnit::Length => "m",
            DefUnit::Angle => "rad",
            DefUnit::Number => "",
        }
    }
    /// The unit symbol of its stress resultant σ (`N`, `N.m`).
    pub fn stress_symbol(self) -> &'static str {
        match self {
            DefUnit::Length => "N",
            DefUnit::Angle | DefUnit::Number => "N.m",
        }
    }
}

/// 4-point Gauss–Legendre rule on [0, 1] (exact to degree 7).
const GAUSS4: [(f64, f64); 4] = [
    (0.069_431_844_202_973_71, 0.173_927_422_568_726_93),
    (0.330_009_478_207_571_9, 0.326_072_577_431_273_07),
    (0.669_990_521_792_428_1, 0.326_072_577_431_273_07),
    (0.930_568_155_797_026_3, 0.173_927_422_568_726_93),
];

/// Planar Euler–Bernoulli beam between nodes p and q (method.md §3.2).
///
/// Deformations, with **l** = x_q − x_p, l = |**l**|, l0 the initial length
/// and **e**_y the nodal unit vectors normal to the initial element axis:
/// ε2 = l0 (**e**_y^p·**l**)/l, ε3 = −l0 (**e**_y^q·**l**)/l (bending [m]),
/// ε1 = l − l0 + (2ε2² + ε2ε3 + 2ε3²)/(30 l0) (elongation [m] with the
/// second-order term that yields geometric stiffening).
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarBeam {
    /// Undeformed length l0 [m].
    pub l0: f64,
    /// Offsets [rad] added to φ_p, φ_q to get the nodal axis angle
    /// (initially the element direction).
    pub psi_p: f64,
    pub psi_q: f64,
    pub props: BeamProps,
}

/// All derivatives of the beam deformations up to order two, in the six
/// element coordinates.
struct BeamDerivs<T> {
    e: [T; 3],
    g: [[T; 6]; 3],
    h: [[[T; 6]; 6]; 3],
}

/// Embed a Hessian expressed in (**l**, θ) into the six element coordinates
/// (**l** = x_q − x_p; θ at coordinate `th`), scaled by `s`, added to `out`.
fn embed<T: Scalar>(
    hll: [[T; 2]; 2],
    hlt: [T; 2],
    htt: T,
    th: usize,
    s: f64,
    out: &mut [[T; 6]; 6],
) {
    for a in 0..2 {
        for b in 0..2 {
            let v = hll[a][b] * s;
            out[a][b] += v;
            out[3 + a][3 + b] += v;
            out[a][3 + b] -= v;
            out[3 + a][b] -= v;
        }
        let v = hlt[a] * s;
        out[a][th] -= v;
        out[th][a] -= v;
        out[3 + a][th] += v;
        out[th][3 + a] += v;
    }
    out[th][th] += htt * s;
}

impl PlanarBeam {
    fn derivs<T: Scalar>(&self, x: &[T], hess: bool) -> BeamDerivs<T> {
        let z = T::zero();
        let l0 = self.l0;
        let lx = x[3] - x[0];
        let ly = x[4] - x[1];
        let l = (lx * lx + ly * ly).sqrt();
        let u = [lx / l, ly / l];
        let tp = x[2] + self.psi_p;
        let tq = x[5] + self.psi_q;
        let (sp, cp) = (tp.sin(), tp.cos());
        let (sq, cq) = (tq.sin(), tq.cos());
        let np = [-sp, cp];
        let exp = [cp, sp];
        let nq = [-sq, cq];
        let exq = [cq, sq];
        let gp = np[0] * u[0] + np[1] * u[1];
        let gq = nq[0] * u[0] + nq[1] * u[1];
        let e2 = gp * l0;
        let e3 = -(gq * l0);
        let k30 = 1.0 / (30.0 * l0);
        let c = (e2 * e2 * 2.0 + e2 * e3 + e3 * e3 * 2.0) * k30;
        let e1 = l - l0 + c;
        let c2 = (e2 * 4.0 + e3) * k30;
        let c3 = (e2 + e3 * 4.0) * k30;

        // gradients in (l, θ): P n = (n − (n·u) u)/l
        let pnp = [(np[0] - gp * u[0]) / l, (np[1] - gp * u[1]) / l];
        let pnq = [(nq[0] - gq * u[0]) / l, (nq[1] - gq * u[1]) / l];
        let dgp_dt = -(exp[0] * u[0] + exp[1] * u[1]);
        let dgq_dt = -(exq[0] * u[0] + exq[1] * u[1]);
        let mut g = [[z; 6]; 3];
        // ε2
        g[1] = [
            -pnp[0] * l0,
            -pnp[1] * l0,
            dgp_dt * l0,
            pnp[0] * l0,
            pnp[1] * l0,
            z,
        ];
        // ε3
        g[2] = [
            pnq[0] * l0,
            pnq[1] * l0,
            z,
            -pnq[0] * l0,
            -pnq[1] * l0,
            -(dgq_dt * l0),
        ];
        // ε1
        let gl = [-u[0], -u[1], z, u[0], u[1], z];
        for k in 0..6 {
            g[0][k] = gl[k] + c2 * g[1][k] + c3 * g[2][k];
        }
        let mut h = [[[z; 6]; 6]; 3];
        if hess {
            let l2 = l * l;
            // H of n·u in l: [−(n uᵀ + u nᵀ) + 3 (n·u) u uᵀ − (n·u) I]/l²
            let hn = |n: [T; 2], gn: T| -> [[T; 2]; 2] {
                let mut m = [[z; 2]; 2];
                for a in 0..2 {
                    for b in 0..2 {
                        let mut v = -(n[a] * u[b] + u[a] * n[b]) + gn * u[a] * u[b] * 3.0;
                        if a == b {
                            v -= gn;
                        }
                        m[a][b] = v / l2;
                    }
                }
                m
            };
            // ∂(P n)/∂θ = −P e_x
            let hlt = |ex: [T; 2]| -> [T; 2] {
                let gx = ex[0] * u[0] + ex[1] * u[1];
                [-(ex[0] - gx * u[0]) / l, -(ex[1] - gx * u[1]) / l]
            };
            embed(hn(np, gp), hlt(exp), -gp, 2, l0, &mut h[1]);
            embed(hn(nq, gq), hlt(exq), -gq, 5, -l0, &mut h[2]);
            // length: ∂²l/∂l² = (I − u uᵀ)/l
            let mut hl = [[z; 2]; 2];
            for a in 0..2 {
                for b in 0..2 {
                    let d = if a == b { 1.0 } else { 0.0 };
                    hl[a][b] = (-(u[a] * u[b]) + d) / l;
                }
            }
            embed(hl, [z, z], z, 2, 1.0, &mut h[0]);
            let c22 = 4.0 * k30;
            let c23 = k30;
            let c33 = 4.0 * k30;
            for a in 0..6 {
                for b in 0..6 {
                    h[0][a][b] += c2 * h[1][a][b]
                        + c3 * h[2][a][b]
                        + g[1][a] * g[1][b] * c22
                        + (g[1][a] * g[2][b] + g[2][a] * g[1][b]) * c23
                        + g[2][a] * g[2][b] * c33;
                }
            }
        }
        BeamDerivs {
            e: [e1, e2, e3],
            g,
            h,
        }
    }
}

impl PlanarBeam {
    /// Centre-line point r(ξ) of the cubic consistent mass model (see
    /// [`MassModel::Cubic`]).
    pub fn centerline<T: Scalar>(&self, x: &[T], xi: f64) -> [T; 2] {
        let lx = x[3] - x[0];
        let ly = x[4] - x[1];
        let l = (lx * lx + ly * ly).sqrt();
        let tp = x[2] + self.psi_p;
        let tq = x[5] + self.psi_q;
        let gp = (-(tp.sin() * lx) + tp.cos() * ly) / l;
        let gq = (-(tq.sin() * lx) + tq.cos() * ly) / l;
        let n1 = xi - 2.0 * xi * xi + xi * xi * xi;
        let n2 = -xi * xi + xi * xi * xi;
        let w = gp * n1 + gq * n2;
        [x[0] + lx * xi + w * ly, x[1] + ly * xi - w * lx]
    }
}

impl ElementModel for PlanarBeam {
    fn n_coords(&self) -> usize {
        6
    }
    fn n_defs(&self) -> usize {
        3
    }
    fn deformations<T: Scalar>(&self, x: &[T], e: &mut [T]) {
        let d = self.derivs(x, false);
        e[..3].copy_from_slice(&d.e);
    }
    fn jacobian<T: Scalar>(&self, x: &[T], dd: &mut [T]) {
        let d = self.derivs(x, false);
        for i in 0..3 {
            dd[6 * i..6 * i + 6].copy_from_slice(&d.g[i]);
        }
    }
    fn hessian_contract<T: Scalar>(&self, x: &[T], sigma: &[T], out: &mut [T]) {
        let d = self.derivs(x, true);
        for a in 0..6 {
            for b in 0..6 {
                out[6 * a + b] =
                    sigma[0] * d.h[0][a][b] + sigma[1] * d.h[1][a][b] + sigma[2] * d.h[2][a][b];
            }
        }
    }
    fn directional_second<T: Scalar>(&self, x: &[T], v: &[T], out: &mut [T]) {
        let d = self.derivs(x, true);
        for (i, o) in out.iter_mut().enumerate().take(3) {
            let mut s = T::zero();
            for a in 0..6 {
                let mut r = T::zero();
                for (hb, vb) in d.h[i][a].iter().zip(v) {
                    r += *hb * *vb;
                }
                s += v[a] * r;
            }
            *o = s;
        }
    }
    /// S = [[EA/l0, 0, 0], [0, 4EI/l0³, −2EI/l0³], [0, −2EI/l0³, 4EI/l0³]].
    fn stiffness(&self, s: &mut [f64]) {
        let l0 = self.l0;
        let b = self.props.ei / (l0 * l0 * l0);
        let m = [
            [self.props.ea / l0, 0.0, 0.0],
            [0.0, 4.0 * b, -2.0 * b],
            [0.0, -2.0 * b, 4.0 * b],
        ];
        for i in 0..3 {
            s[3 * i..3 * i + 3].copy_from_slice(&m[i]);
        }
    }
    /// S_d = β_d S (stiffness-proportional deformation damping, β_d [s]).
    fn damping(&self, sd: &mut [f64]) {
        self.stiffness(sd);
        for v in sd.iter_mut().take(9) {
            *v *= self.props.damping;
        }
    }
    /// Consistent: (ρA l0/6)[[2I, I], [I, 2I]] on the positions; lumped:
    /// ρA l0/2 per node. Rotary inertia ρI l0/2 lumped on each angle.
    fn mass(&self, model: MassModel, m: &mut [f64]) {
        m[..36].fill(0.0);
        let mt = self.props.rho_a * self.l0;
        let (d, o) = match model {
            MassModel::Consistent => (mt / 3.0, mt / 6.0),
            MassModel::Lumped => (mt / 2.0, 0.0),
            MassModel::Cubic => (0.0, 0.0),
        };
        for a in 0..2 {
            m[6 * a + a] = d;
            m[6 * (3 + a) + 3 + a] = d;
            m[6 * a + 3 + a] = o;
            m[6 * (3 + a) + a] = o;
        }
        let j = self.props.rho_i * self.l0 / 2.0;
        m[6 * 2 + 2] = j;
        m[6 * 5 + 5] = j;
    }
    /// ρA l0 g/2 on each node (work-equivalent for linear interpolation);
    /// none for [`MassModel::Cubic`] (there gravity is in `inertia_force`).
    fn gravity_load(&self, model: MassModel, g: [f64; 3], f: &mut [f64]) {
        if self.has_configuration_mass(model) {
            f[..6].fill(0.0);
            return;
        }
        let h = self.props.rho_a * self.l0 / 2.0;
        f[..6].copy_from_slice(&[h * g[0], h * g[1], 0.0, h * g[0], h * g[1], 0.0]);
    }
    /// The cubic consistent mass ([`MassModel::Cubic`]) depends on the
    /// configuration.
    fn has_configuration_mass(&self, model: MassModel) -> bool {
        model == MassModel::Cubic
    }
    /// All three deformations are lengths (ε2, ε3 = l0 θ).
    fn deformation_unit(&self, _i: usize) -> DefUnit {
        DefUnit::Length
    }
    /// 0.5 l0 (bending parameters ε = l0 θ: |θ| ≤ 0.5 rad).
    fn flexible_bound(&self, _i: usize) -> f64 {
        0.5 * self.l0
    }
    /// Cubic consistent mass: ρA l0 Σ_g w_g J_gᵀ (J_g a + vᵀD²r_g v − g),
    /// J_g = ∂r(ξ_g)/∂x, the convective term from a second-order jet along v.
    fn inertia_force<T: Scalar>(
        &self,
        model: MassModel,
        g: [f64; 3],
        x: &[T],
        v: &[T],
        a: &[T],
        f: &mut [T],
    ) -> bool {
        if !self.has_configuration_mass(model) {
            return false;
        }
        let z = T::zero();
        let m = self.props.rho_a * self.l0;
        let mut xj = [Jet::new(z, z, z); 6];
        for &(xi, w) in &GAUSS4 {
            let mut jac = [[z; 6]; 2];
            for k in 0..6 {
                for i in 0..6 {
                    xj[i] = Jet::new(x[i], T::from_f64(if i == k { 1.0 } else { 0.0 }), z);
                }
                let r = self.centerline(&xj, xi);
                jac[0][k] = r[0].d1;
                jac[1][k] = r[1].d1;
            }
            for i in 0..6 {
                xj[i] = Jet::new(x[i], v[i], z);
            }
            let rc = self.centerline(&xj, xi);
            let mut acc = [rc[0].d2 - g[0], rc[1].d2 - g[1]];
            for (d, ad) in acc.iter_mut().enumerate() {
                for k in 0..6 {
                    *ad += jac[d][k] * a[k];
                }
            }
            for k in 0..6 {
                f[k] += (jac[0][k] * acc[0] + jac[1][k] * acc[1]) * (m * w);
            }
        }
        true
    }
    fn inertia_energy(&self, model: MassModel, g: [f64; 3], x: &[f64], v: &[f64]) -> (f64, f64) {
        if !self.has_configuration_mass(model) {
            return (0.0, 0.0);
        }
        let m = self.props.rho_a * self.l0;
        let mut xj = [Jet::new(0.0, 0.0, 0.0); 6];
        for i in 0..6 {
            xj[i] = Jet::new(x[i], v[i], 0.0);
        }
        let (mut t, mut p) = (0.0, 0.0);
        for &(xi, w) in &GAUSS4 {
            let r = self.centerline(&xj, xi);
            t += 0.5 * m * w * (r[0].d1 * r[0].d1 + r[1].d1 * r[1].d1);
            p -= m * w * (g[0] * r[0].v + g[1] * r[1].v);
        }
        (t, p)
    }
}

/// Planar hinge between coincident nodes p and q: deformations
/// [φ_q − φ_p − Δφ0 (the joint rotation [rad]), x_q − x_p, y_q − y_p]; the
/// two positional ones are rigid (coincidence). Massless.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarHinge {
    /// Initial relative rotation φ_q − φ_p [rad].
    pub dphi0: f64,
    /// Torsion spring k [N m/rad] on the relative rotation (0: none).
    pub spring: f64,
    /// Viscous damping c [N m s/rad] on the relative rotation.
    pub damping: f64,
}

impl ElementModel for PlanarHinge {
    fn n_coords(&self) -> usize {
        6
    }
    fn n_defs(&self) -> usize {
        3
    }
    fn deformations<T: Scalar>(&self, x: &[T], e: &mut [T]) {
        e[0] = x[5] - x[2] - self.dphi0;
        e[1] = x[3] - x[0];
        e[2] = x[4] - x[1];
    }
    fn jacobian<T: Scalar>(&self, _x: &[T], dd: &mut [T]) {
        let z = T::zero();
        let one = T::from_f64(1.0);
        dd[..18].fill(z);
        dd[2] = -one;
        dd[5] = one;
        dd[6] = -one;
        dd[6 + 3] = one;
        dd[12 + 1] = -one;
        dd[12 + 4] = one;
    }
    fn hessian_contract<T: Scalar>(&self, _x: &[T], _sigma: &[T], out: &mut [T]) {
        out[..36].fill(T::zero());
    }
    fn directional_second<T: Scalar>(&self, _x: &[T], _v: &[T], out: &mut [T]) {
        out[..3].fill(T::zero());
    }
    fn stiffness(&self, s: &mut [f64]) {
        s[..9].fill(0.0);
        s[0] = self.spring;
    }
    fn damping(&self, sd: &mut [f64]) {
        sd[..9].fill(0.0);
        sd[0] = self.damping;
    }
    fn mass(&self, _model: MassModel, m: &mut [f64]) {
        m[..36].fill(0.0);
    }
    fn gravity_load(&self, _model: MassModel, _g: [f64; 3], f: &mut [f64]) {
        f[..6].fill(0.0);
    }
    /// The relative rotation is an angle, the two offsets lengths.
    fn deformation_unit(&self, i: usize) -> DefUnit {
        if i == 0 {
            DefUnit::Angle
        } else {
            DefUnit::Length
        }
    }
    /// 0.5 rad on the relative rotation.
    fn flexible_bound(&self, _i: usize) -> f64 {
        0.5
    }
    /// The relative rotation about the plane's normal z.
    fn joint_rotation(&self) -> Option<(usize, [f64; 3])> {
        Some((0, [0.0, 0.0, 1.0]))
    }
}

/// The element types, dispatched by variant (every variant implements
/// [`ElementModel`]).
#[derive(Clone, Debug, PartialEq)]
pub enum ElementKind {
    PlanarBeam(PlanarBeam),
    PlanarHinge(PlanarHinge),
}

macro_rules! dispatch {
    ($s:expr, $e:ident => $body:expr) => {
        match $s {
            ElementKind::PlanarBeam($e) => $body,
            ElementKind::PlanarHinge($e) => $body,
        }
    };
}

impl ElementModel for ElementKind {
    fn n_coords(&self) -> usize {
        dispatch!(self, e => e.n_coords())
    }
    fn n_defs(&self) -> usize {
        dispatch!(self, e => e.n_defs())
    }
    fn deformations<T: Scalar>(&self, x: &[T], out: &mut [T]) {
        dispatch!(self, e => e.deformations(x, out))
    }
    fn jacobian<T: Scalar>(&self, x: &[T], dd: &mut [T]) {
        dispatch!(self, e => e.jacobian(x, dd))
    }
    fn hessian_contract<T: Scalar>(&self, x: &[T], sigma: &[T], out: &mut [T]) {
        dispatch!(self, e => e.hessian_contract(x, sigma, out))
    }
    fn directional_second<T: Scalar>(&self, x: &[T], v: &[T], out: &mut [T]) {
        dispatch!(self, e => e.directional_second(x, v, out))
    }
    fn stiffness(&self, s: &mut [f64]) {
        dispatch!(self, e => e.stiffness(s))
    }
    fn damping(&self, sd: &mut [f64]) {
        dispatch!(self, e => e.damping(sd))
    }
    fn mass(&self, model: MassModel, m: &mut [f64]) {
        dispatch!(self, e => e.mass(model, m))
    }
    fn gravity_load(&self, model: MassModel, g: [f64; 3], f: &mut [f64]) {
        dispatch!(self, e => e.gravity_load(model, g, f))
    }
    fn has_configuration_mass(&self, model: MassModel) -> bool {
        dispatch!(self, e => e.has_configuration_mass(model))
    }
    fn deformation_unit(&self, i: usize) -> DefUnit {
        dispatch!(self, e => e.deformation_unit(i))
    }
    fn flexible_bound(&self, i: usize) -> f64 {
        dispatch!(self, e => e.flexible_bound(i))
    }
    fn joint_rotation(&self) -> Option<(usize, [f64; 3])> {
        dispatch!(self, e => e.joint_rotation())
    }
    fn inertia_force<T: Scalar>(
        &self,
        model: MassModel,
        g: [f64; 3],
        x: &[T],
        v: &[T],
        a: &[T],
        f: &mut [T],
    ) -> bool {
        dispatch!(self, e => e.inertia_force(model, g, x, v, a, f))
    }
    fn inertia_energy(&self, model: MassModel, g: [f64; 3], x: &[f64], v: &[f64]) -> (f64, f64) {
        dispatch!(self, e => e.inertia_energy(model, g, x, v))
    }
}

/// What the builder holds of an element before it is built (the element's
/// own parameters; its nodes and deformation classes are the builder's).
#[derive(Clone, Debug, PartialEq)]
pub enum ElementSpec {
    /// A planar beam with its cross-section.
    PlanarBeam(BeamProps),
    /// A planar hinge with a torsion spring k [N m/rad] and damper
    /// c [N m s/rad] on its relative rotation.
    PlanarHinge { spring: f64, damping: f64 },
}

impl ElementSpec {
    /// Set the spring k [N m/rad] and damper c [N m s/rad] on a hinge's
    /// relative rotation (no effect on other elements).
    pub fn set_spring(&mut self, k: f64, c: f64) {
        if let ElementSpec::PlanarHinge { spring, damping } = self {
            *spring = k;
            *damping = c;
        }
    }

    /// Number of nodes the element connects.
    pub fn n_nodes(&self) -> usize {
        2
    }
}

/// A node as an element constructor sees it: its kind, the global index of
/// its first coordinate (its coordinates are `adr..adr + kind.n_coords()`)
/// and its initial coordinates.
#[derive(Clone, Copy, Debug)]
pub struct NodeView<'a> {
    pub name: &'a str,
    pub kind: NodeKind,
    pub adr: usize,
    pub x0: &'a [f64],
}

impl NodeView<'_> {
    /// All global coordinate indices of the node.
    pub fn coords(&self) -> std::ops::Range<usize> {
        self.adr..self.adr + self.kind.n_coords()
    }
}

/// The error of a node of the wrong kind for an element.
fn node_kind_error(element: &str, node: &NodeView, expected: NodeKind) -> ModelError {
    ModelError::NodeKind {
        element: element.to_string(),
        node: node.name.to_string(),
        found: node.kind,
        expected,
    }
}

/// A non-negative finite property, or the error naming it.
fn check_property(element: &str, property: &'static str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::BadProperty {
            element: element.to_string(),
            property,
            value: v,
        })
    }
}

impl ElementKind {
    /// Build the element `name` of `spec` on `nodes` (as many as
    /// `spec.n_nodes()`) from their initial coordinates; `scale` [m] is the
    /// model's length scale (zero-length tolerance 1e-9·scale). Returns the
    /// element and its global coordinate indices (element coordinate order).
    ///
    /// Errors: nodes of the wrong kind, a zero-length beam, a hinge between
    /// distinct points, a negative or non-finite property.
    pub fn build(
        name: &str,
        spec: &ElementSpec,
        nodes: &[NodeView],
        scale: f64,
    ) -> Result<(ElementKind, Vec<usize>), ModelError> {
        let (p, q) = (&nodes[0], &nodes[1]);
        for n in [p, q] {
            if n.kind != NodeKind::Planar {
                return Err(node_kind_error(name, n, NodeKind::Planar));
            }
        }
        let (xp, xq) = (p.x0, q.x0);
        let dx = xq[0] - xp[0];
        let dy = xq[1] - xp[1];
        let len = (dx * dx + dy * dy).sqrt();
        let kind = match spec {
            ElementSpec::PlanarBeam(props) => {
                if len.is_nan() || len <= 1e-9 * scale {
                    return Err(ModelError::ZeroLength {
                        element: name.to_string(),
                        length: len,
                    });
                }
                for (property, v) in [
                    ("EA", props.ea),
                    ("EI", props.ei),
                    ("rhoA", props.rho_a),
                    ("rhoI", props.rho_i),
                    ("damping", props.damping),
                ] {
                    check_property(name, property, v)?;
                }
                let alpha = dy.atan2(dx);
                ElementKind::PlanarBeam(PlanarBeam {
                    l0: len,
                    psi_p: alpha - xp[2],
                    psi_q: alpha - xq[2],
                    props: *props,
                })
            }
            ElementSpec::PlanarHinge { spring, damping } => {
                if len > 1e-9 * scale {
                    return Err(ModelError::HingeNotCoincident {
                        element: name.to_string(),
                        distance: len,
                    });
                }
                check_property(name, "spring", *spring)?;
                check_property(name, "damping", *damping)?;
                ElementKind::PlanarHinge(PlanarHinge {
                    dphi0: xq[2] - xp[2],
                    spring: *spring,
                    damping: *damping,
                })
            }
        };
        let coords = nodes.iter().flat_map(NodeView::coords).collect();
        Ok((kind, coords))
    }

    /// The normalisation pseudo-element of a node with Euler parameters
    /// (one rigid deformation ½(λᵀλ − 1) on its λ coordinates,
    /// spatial.md §1.2) and its global coordinate indices. The builder adds
    /// it once per such node whose λ are not all fixed, after the user's
    /// elements.
    ///
    /// Error: the node has no Euler parameters, or the element is not in
    /// this build.
    pub fn normalisation(node: &NodeView) -> Result<(ElementKind, Vec<usize>), ModelError> {
        Err(ModelError::Unsupported {
            what: format!(
                "node `{}` ({} node): Euler-parameter normalisation element not in this build",
                node.name,
                node.kind.name()
            ),
        })
    }
}
