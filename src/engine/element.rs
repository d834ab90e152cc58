//! Finite elements: every element type answers the same questions
//! ([`ElementModel`]), generic over the [`Scalar`]: its deformations, their
//! derivatives (by default exact from `deformations` alone: [`ad_jacobian`],
//! [`ad_hessian_contract`], [`ad_directional_second`]; the planar elements
//! override them analytically), stiffness, mass, gravity, configuration-dependent inertia,
//! units and bounds of its deformations, its joint rotation. The engine does
//! not look at element kinds: a new element is a new [`ElementKind`]
//! variant (with its [`ElementSpec`] and a case in [`ElementKind::build`]).
//!
//! What the planar and spatial beams share (units, validity bound,
//! proportional damping: `beam_common!`; translational mass and gravity
//! load: [`two_node_translational_mass`], [`two_node_gravity_load`]) and
//! what every hinge shares (units, bound, spring and damper on e1,
//! massless: `hinge_common!`) is written once here.
//!
//! Element coordinates are the element's slice of the global coordinate
//! vector, in the order given by the element's `coords` list. Both planar
//! elements use `[x_p, y_p, φ_p, x_q, y_q, φ_q]` ([m], [m], [rad]).
//! Matrices are dense, row-major.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::model::{BeamProps, MassModel, ModelError, NodeKind};
use super::scalar::{Dual, HyperDual, Jet, Scalar};
use super::spatial::{
    EulerNorm, NodeInertia, SpatialBeam, SpatialBeamProps, SpatialError, SpatialHinge,
};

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
    /// Deformations D(x_e) with every multi-turn angle on the branch nearest
    /// `reference` (`n_defs` entries, only the multi-turn ones are read: the
    /// spatial hinge's e1). The kinematic Newton solve passes its targets
    /// (see [`super::spatial::SpatialHinge`]); elements without multi-turn
    /// angles ignore it (default).
    fn deformations_near<T: Scalar>(&self, x: &[T], _reference: &[T], e: &mut [T]) {
        self.deformations(x, e)
    }
    /// [`ElementModel::deformations_near`] and [`ElementModel::jacobian`]
    /// at the same x in one call (the kinematic Newton iteration needs
    /// both). Default: the two calls; an element whose two share work
    /// overrides it with the same numbers.
    fn deformations_and_jacobian<T: Scalar>(
        &self,
        x: &[T],
        reference: &[T],
        e: &mut [T],
        dd: &mut [T],
    ) {
        self.deformations_near(x, reference, e);
        self.jacobian(x, dd);
    }
    /// Jacobian DD = ∂D/∂x_e, `n_defs × n_coords` row-major. Default: exact,
    /// from `deformations` by [`ad_jacobian`].
    fn jacobian<T: Scalar>(&self, x: &[T], dd: &mut [T]) {
        ad_jacobian(self, x, dd)
    }
    /// Σᵢ σᵢ ∂²Dᵢ/∂x², `n_coords × n_coords` row-major (symmetric). Default:
    /// exact, from `deformations` by [`ad_hessian_contract`].
    fn hessian_contract<T: Scalar>(&self, x: &[T], sigma: &[T], out: &mut [T]) {
        ad_hessian_contract(self, x, sigma, out)
    }
    /// vᵀ ∂²Dᵢ/∂x² v for every deformation i, `out.len() == n_defs`.
    /// Default: exact, from `deformations` by [`ad_directional_second`].
    fn directional_second<T: Scalar>(&self, x: &[T], v: &[T], out: &mut [T]) {
        ad_directional_second(self, x, v, out)
    }
    /// The second-derivative tables of the tangent's directional stage at
    /// (x, ẋ = v), f64, exact (n = `n_coords`): `dj[(i·n + a)·n + b]` =
    /// ∂DDᵢₐ/∂x_b = ∂²Dᵢ/∂xₐ∂x_b (`n_defs · n²` entries, symmetric in a, b)
    /// and `hv[i·n + b]` = ∂(vᵀD²Dᵢv)/∂v_b = 2 (D²Dᵢ v)_b (`n_defs · n`).
    /// Default: one [`Dual`] pass of `jacobian` and one of
    /// `directional_second` per coordinate ([`dual_jacobian_derivative`],
    /// [`dual_velocity_second`]; 2n passes, cheap where both are analytic).
    fn second_derivatives(&self, x: &[f64], v: &[f64], dj: &mut [f64], hv: &mut [f64]) {
        dual_jacobian_derivative(self, x, dj);
        dual_velocity_second(self, x, v, hv);
    }
    /// Unit of deformation `local` (e.g. "m", "rad").
    fn deformation_unit(&self, local: usize) -> &'static str;
    /// Unit of the stress σ conjugate to deformation `local` (σ·ε is work
    /// [J]: "N" for an ε in m, "N.m" for an angle).
    fn stress_unit(&self, local: usize) -> &'static str;
    /// Half-width of deformation `local` beyond which a first-order
    /// perturbation about zero is meaningless (for beams 0.5 l0: bending
    /// parameters ε = l0 θ with |θ| ≤ 0.5 rad; for hinge angles 0.5 rad).
    fn validity_bound(&self, local: usize) -> f64;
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
    /// The large relative rotation of a hinge: (local deformation index,
    /// unit rotation axis, global, in the initial configuration). None for
    /// elements without one (beams, pseudo-elements).
    fn joint_rotation(&self) -> Option<(usize, [f64; 3])> {
        None
    }
    /// Configuration-dependent inertia minus gravity forces, *added* to `f`
    /// (n_coords): ∫ δrᵀ(r̈ − g) dm (Lagrange's d/dt ∂T/∂ẋ − ∂T/∂x) for
    /// masses not in the constant matrix. `x`, `v`, `a`: element
    /// coordinates, velocities, accelerations. Returns false (and adds
    /// nothing) if the element has none. Not only for
    /// [`MassModel::Cubic`]: rotary inertia of Euler nodes (spatial beams,
    /// point inertias) is configuration-dependent under every mass model, so
    /// the engine must call this for every element and use the return value.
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

/// DD = ∂D/∂x (`n_defs × n_coords`, row-major) of any element, exact: one
/// forward [`Dual`] pass of `deformations` per coordinate.
pub fn ad_jacobian<E: ElementModel + ?Sized, T: Scalar>(el: &E, x: &[T], dd: &mut [T]) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let mut xd = [Dual::constant(T::zero()); MAX_COORDS];
    for (o, &v) in xd.iter_mut().zip(&x[..n]) {
        *o = Dual::constant(v);
    }
    let mut ed = [Dual::constant(T::zero()); MAX_DEFS];
    for k in 0..n {
        xd[k].du = T::from_f64(1.0);
        el.deformations(&xd[..n], &mut ed[..m]);
        xd[k].du = T::zero();
        for i in 0..m {
            dd[i * n + k] = ed[i].du;
        }
    }
}

/// Σᵢ σᵢ ∂²Dᵢ/∂x² (`n_coords²`, row-major, symmetric) of any element, exact:
/// one [`HyperDual`] pass of `deformations` per pair a ≤ b (outer tangent
/// along x_a, inner along x_b; the `du.du` part is ∂²Dᵢ/∂x_a∂x_b).
pub fn ad_hessian_contract<E: ElementModel + ?Sized, T: Scalar>(
    el: &E,
    x: &[T],
    sigma: &[T],
    out: &mut [T],
) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let z = T::zero();
    let one = T::from_f64(1.0);
    let zd = Dual::constant(z);
    let mut xh: [HyperDual<T>; MAX_COORDS] = [Dual::constant(zd); MAX_COORDS];
    for (o, &v) in xh.iter_mut().zip(&x[..n]) {
        *o = Dual::constant(Dual::constant(v));
    }
    let mut eh: [HyperDual<T>; MAX_DEFS] = [Dual::constant(zd); MAX_DEFS];
    for a in 0..n {
        xh[a].du.re = one;
        for b in a..n {
            xh[b].re.du = one;
            el.deformations(&xh[..n], &mut eh[..m]);
            xh[b].re.du = z;
            let mut h = z;
            for i in 0..m {
                h += sigma[i] * eh[i].du.du;
            }
            out[a * n + b] = h;
            out[b * n + a] = h;
        }
        xh[a].du.re = z;
    }
}

/// ∂²Dᵢ/∂xₐ∂x_b of every deformation of any element (`n_defs · n_coords²`,
/// `h[(i·n + a)·n + b]`), exact: one [`HyperDual`] pass of `deformations` per
/// pair a ≤ b (outer tangent along x_a, inner along x_b: n(n+1)/2 passes),
/// mirrored to a > b. The entries a ≤ b are bit for bit those of
/// [`dual_jacobian_derivative`] over [`ad_jacobian`] (the same pass); the
/// mirrored ones come from the pass with the seeds swapped, which equals the
/// swapped pass only to rounding (the hyper-dual product sums its two
/// cross terms in seed order).
pub fn ad_hessians<E: ElementModel + ?Sized>(el: &E, x: &[f64], h: &mut [f64]) {
    let all: [usize; MAX_COORDS] = std::array::from_fn(|k| k);
    ad_hessians_over(el, x, &all[..el.n_coords()], h)
}

/// [`ad_hessians`] for an element whose deformations are (at most) linear
/// in every coordinate outside `coords` (ascending): the passes of the
/// pairs a ≤ b within `coords` only, every other entry 0.
pub fn ad_hessians_over<E: ElementModel + ?Sized>(
    el: &E,
    x: &[f64],
    coords: &[usize],
    h: &mut [f64],
) {
    let (n, m) = (el.n_coords(), el.n_defs());
    debug_assert!(coords.windows(2).all(|w| w[0] < w[1]) && coords.iter().all(|&c| c < n));
    // (all coordinates, strictly ascending: every entry is written)
    if coords.len() < n {
        h[..m * n * n].fill(0.0);
    }
    let pairs = coords
        .iter()
        .enumerate()
        .flat_map(|(ia, &a)| coords[ia..].iter().map(move |&b| (a, b)));
    ad_hessian_pairs(el, x, pairs, h);
}

/// The [`HyperDual`] passes of [`ad_hessians`] for the given pairs (a, b)
/// only (outer tangent along x_a, inner along x_b): ∂²Dᵢ/∂xₐ∂x_b into
/// `h[(i·n + a)·n + b]` and `h[(i·n + b)·n + a]`, every other entry as it
/// was.
pub fn ad_hessian_pairs<E: ElementModel + ?Sized>(
    el: &E,
    x: &[f64],
    pairs: impl IntoIterator<Item = (usize, usize)>,
    h: &mut [f64],
) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let zd = Dual::constant(0.0);
    let mut xh: [HyperDual; MAX_COORDS] = [Dual::constant(zd); MAX_COORDS];
    for (o, &v) in xh.iter_mut().zip(&x[..n]) {
        *o = Dual::constant(Dual::constant(v));
    }
    let mut eh: [HyperDual; MAX_DEFS] = [Dual::constant(zd); MAX_DEFS];
    for (a, b) in pairs {
        xh[a].du.re = 1.0;
        xh[b].re.du = 1.0;
        el.deformations(&xh[..n], &mut eh[..m]);
        xh[a].du.re = 0.0;
        xh[b].re.du = 0.0;
        for i in 0..m {
            let v = eh[i].du.du;
            h[(i * n + a) * n + b] = v;
            h[(i * n + b) * n + a] = v;
        }
    }
}

/// ∂DDᵢₐ/∂x_b (`n_defs · n_coords²`, `dj[(i·n + a)·n + b]`) of any element:
/// one [`Dual`] pass of `jacobian` per coordinate b (the default of
/// [`ElementModel::second_derivatives`]).
pub fn dual_jacobian_derivative<E: ElementModel + ?Sized>(el: &E, x: &[f64], dj: &mut [f64]) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let mut xe = [Dual::default(); MAX_COORDS];
    let mut je = [Dual::default(); MAX_DEFS * MAX_COORDS];
    for b in 0..n {
        for k in 0..n {
            xe[k] = Dual::new(x[k], if k == b { 1.0 } else { 0.0 });
        }
        el.jacobian(&xe[..n], &mut je[..m * n]);
        for i in 0..m {
            for a in 0..n {
                dj[(i * n + a) * n + b] = je[i * n + a].du;
            }
        }
    }
}

/// ∂(vᵀD²Dᵢv)/∂v_b (`n_defs · n_coords`, `hv[i·n + b]`) of any element: one
/// [`Dual`] pass of `directional_second` along each unit v_b (the default
/// of [`ElementModel::second_derivatives`]).
pub fn dual_velocity_second<E: ElementModel + ?Sized>(
    el: &E,
    x: &[f64],
    v: &[f64],
    hv: &mut [f64],
) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let mut xe = [Dual::default(); MAX_COORDS];
    let mut ve = [Dual::default(); MAX_COORDS];
    let mut he = [Dual::default(); MAX_DEFS];
    for k in 0..n {
        xe[k] = Dual::new(x[k], 0.0);
    }
    for b in 0..n {
        for k in 0..n {
            ve[k] = Dual::new(v[k], if k == b { 1.0 } else { 0.0 });
        }
        el.directional_second(&xe[..n], &ve[..n], &mut he[..m]);
        for i in 0..m {
            hv[i * n + b] = he[i].du;
        }
    }
}

/// ∂(vᵀHᵢv)/∂v_b = Σₐ vₐ Hᵢₐ_b + (Hᵢ v)_b (`hv[i·n + b]`) from the Hessians
/// `h[(i·n + a)·n + b]` (`n_defs · n²`, symmetric). The sums are those of
/// one [`Dual`] pass of the quadratic form Σₐ vₐ (Σ_c Hᵢₐ_c v_c) along v_b
/// without its products by the seed's zeros (which add only ±0 to sums
/// that start at +0), so for the Hessians that `directional_second`
/// itself contracts this is that pass bit for bit (but for the sign of
/// exact zeros).
pub fn velocity_second_from_hessians(h: &[f64], v: &[f64], n: usize, m: usize, hv: &mut [f64]) {
    let all: [usize; MAX_COORDS] = std::array::from_fn(|k| k);
    velocity_second_from_hessians_over(h, v, n, m, &all[..n], hv)
}

/// [`velocity_second_from_hessians`] for Hessians that are +0 outside the
/// rows and columns `coords` (ascending; as [`ad_hessians_over`] leaves
/// them): the same numbers bit for bit (the skipped products are ±0 added
/// to sums that start at +0), `hv` +0 outside `coords`.
pub fn velocity_second_from_hessians_over(
    h: &[f64],
    v: &[f64],
    n: usize,
    m: usize,
    coords: &[usize],
    hv: &mut [f64],
) {
    let mut r = [0.0; MAX_COORDS];
    hv[..m * n].fill(0.0);
    for i in 0..m {
        let hi = &h[i * n * n..(i + 1) * n * n];
        for &a in coords {
            let mut s = 0.0;
            for &c in coords {
                s += hi[a * n + c] * v[c];
            }
            r[a] = s;
        }
        for &b in coords {
            let mut s = 0.0;
            for &a in coords {
                let t = v[a] * hi[a * n + b];
                s += if a == b { r[a] + t } else { t };
            }
            hv[i * n + b] = s;
        }
    }
}

/// vᵀ ∂²Dᵢ/∂x² v for every deformation of any element, exact: one [`Jet`]
/// pass of `deformations` along v (the `d2` part).
pub fn ad_directional_second<E: ElementModel + ?Sized, T: Scalar>(
    el: &E,
    x: &[T],
    v: &[T],
    out: &mut [T],
) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let z = T::zero();
    let mut xj = [Jet::new(z, z, z); MAX_COORDS];
    for k in 0..n {
        xj[k] = Jet::new(x[k], v[k], z);
    }
    let mut ej = [Jet::new(z, z, z); MAX_DEFS];
    el.deformations(&xj[..n], &mut ej[..m]);
    for i in 0..m {
        out[i] = ej[i].d2;
    }
}

/// Configuration-dependent translational inertia of a centre line r(ξ)
/// (dimension `D`) with mass `mass` [kg] spread uniformly over ξ ∈ [0, 1],
/// added to `f`: mass Σ_g w_g J_gᵀ (J_g a + vᵀD²r_g v − g), J_g = ∂r(ξ_g)/∂x
/// (one [`Jet`] pass per coordinate), the convective term from a jet along
/// v; 4-point Gauss. `r` evaluates the centre line (the planar and spatial
/// cubic beams).
pub(crate) fn centerline_inertia_force<T: Scalar, const D: usize>(
    mass: f64,
    g: [f64; 3],
    x: &[T],
    v: &[T],
    a: &[T],
    f: &mut [T],
    r: impl Fn(&[Jet<T>], f64) -> [Jet<T>; D],
) {
    let n = x.len();
    let z = T::zero();
    let mut xj = [Jet::new(z, z, z); MAX_COORDS];
    gauss_inertia_force(mass, g, a, f, |xi, jac| {
        for k in 0..n {
            for i in 0..n {
                xj[i] = Jet::new(x[i], T::from_f64(if i == k { 1.0 } else { 0.0 }), z);
            }
            let rk = r(&xj[..n], xi);
            for d in 0..D {
                jac[d][k] = rk[d].d1;
            }
        }
        for i in 0..n {
            xj[i] = Jet::new(x[i], v[i], z);
        }
        r(&xj[..n], xi)
    });
}

/// The Gauss sum of [`centerline_inertia_force`] over the `a.len()`
/// coordinates, added to `f`: mass Σ_g w_g J_gᵀ (J_g a + c_g − g), with
/// `at(ξ_g, J_g)` writing J_g = ∂r(ξ_g)/∂x and returning the jet of r(ξ_g)
/// along v (c_g its second-order part, the convective term).
fn gauss_inertia_force<T: Scalar, const D: usize>(
    mass: f64,
    g: [f64; 3],
    a: &[T],
    f: &mut [T],
    mut at: impl FnMut(f64, &mut [[T; MAX_COORDS]; D]) -> [Jet<T>; D],
) {
    let n = a.len();
    let z = T::zero();
    for &(xi, w) in &GAUSS4 {
        let mut jac = [[z; MAX_COORDS]; D];
        let rc = at(xi, &mut jac);
        let mut acc = [z; D];
        for d in 0..D {
            acc[d] = rc[d].d2 - g[d];
            for k in 0..n {
                acc[d] += jac[d][k] * a[k];
            }
        }
        for k in 0..n {
            let mut s = z;
            for d in 0..D {
                s += jac[d][k] * acc[d];
            }
            f[k] += s * (mass * w);
        }
    }
}

/// Kinetic and gravity potential energy [J] of the centre line of
/// [`centerline_inertia_force`]: (½ mass Σ w |ṙ|², −mass Σ w g·r).
pub(crate) fn centerline_energy<const D: usize>(
    mass: f64,
    g: [f64; 3],
    x: &[f64],
    v: &[f64],
    r: impl Fn(&[Jet<f64>], f64) -> [Jet<f64>; D],
) -> (f64, f64) {
    let n = x.len();
    let mut xj = [Jet::new(0.0, 0.0, 0.0); MAX_COORDS];
    for i in 0..n {
        xj[i] = Jet::new(x[i], v[i], 0.0);
    }
    let (mut t, mut p) = (0.0, 0.0);
    for &(xi, w) in &GAUSS4 {
        let rc = r(&xj[..n], xi);
        let (mut v2, mut gr) = (0.0, 0.0);
        for d in 0..D {
            v2 += rc[d].d1 * rc[d].d1;
            gr += g[d] * rc[d].v;
        }
        t += 0.5 * mass * w * v2;
        p -= mass * w * gr;
    }
    (t, p)
}

/// The constant translational mass of a two-node beam of mass `mt` [kg]
/// into `m` (`n × n`, zeroed first): node p's `dim` position coordinates
/// start at 0, node q's at n/2. Consistent (mt/6)[[2I, I], [I, 2I]], lumped
/// mt/2 per node, none for [`MassModel::Cubic`] (configuration-dependent).
pub(crate) fn two_node_translational_mass(
    model: MassModel,
    mt: f64,
    n: usize,
    dim: usize,
    m: &mut [f64],
) {
    m[..n * n].fill(0.0);
    let (d, o) = match model {
        MassModel::Consistent => (mt / 3.0, mt / 6.0),
        MassModel::Lumped => (mt / 2.0, 0.0),
        MassModel::Cubic => (0.0, 0.0),
    };
    let q = n / 2;
    for a in 0..dim {
        m[n * a + a] = d;
        m[n * (q + a) + q + a] = d;
        m[n * a + q + a] = o;
        m[n * (q + a) + a] = o;
    }
}

/// The work-equivalent gravity load of the constant translational mass of
/// [`two_node_translational_mass`] (same `mt` [kg], `n`, `dim`) for the
/// acceleration g [m/s²] into `f` (n, zeroed first): (mt/2) g on each node's
/// `dim` position coordinates (exact for linear interpolation); none for
/// [`MassModel::Cubic`] (there gravity is part of `inertia_force`).
pub(crate) fn two_node_gravity_load(
    model: MassModel,
    mt: f64,
    g: [f64; 3],
    n: usize,
    dim: usize,
    f: &mut [f64],
) {
    f[..n].fill(0.0);
    if model == MassModel::Cubic {
        return;
    }
    let h = mt / 2.0;
    for a in 0..dim {
        f[a] = h * g[a];
        f[n / 2 + a] = h * g[a];
    }
}

/// The [`ElementModel`] methods both beams share, inside their `impl`
/// (the type has `l0` [m] and `props.damping` β [s]): every deformation a
/// length [m] (bending and torsion parameters scaled by l0) with a stress
/// in N, the validity bound 0.5 l0 (a bending angle of 0.5 rad), and the
/// stiffness-proportional deformation damping S_d = β S (n_defs²).
macro_rules! beam_common {
    () => {
        fn deformation_unit(&self, _local: usize) -> &'static str {
            "m"
        }
        fn stress_unit(&self, _local: usize) -> &'static str {
            "N"
        }
        fn validity_bound(&self, _local: usize) -> f64 {
            0.5 * self.l0
        }
        /// S_d = β S (stiffness-proportional deformation damping, β [s]).
        fn damping(&self, sd: &mut [f64]) {
            self.stiffness(sd);
            let nd = self.n_defs();
            for v in sd.iter_mut().take(nd * nd) {
                *v *= self.props.damping;
            }
        }
    };
}
pub(crate) use beam_common;

/// The [`ElementModel`] methods every hinge shares, inside its `impl` (the
/// type has `spring` k [N m/rad] and `damping` c [N m s/rad]): deformations
/// 0..`$angles` are angles [rad] with moments [N m] as stresses, the rest
/// offsets [m] with forces [N]; the validity bound 0.5 (rad); the spring and
/// the damper act on the large relative rotation e1 only, S = diag(k, 0, …)
/// and S_d = diag(c, 0, …) (n_defs²); a hinge is massless (no mass matrix,
/// no gravity load).
macro_rules! hinge_common {
    ($angles:expr) => {
        fn deformation_unit(&self, local: usize) -> &'static str {
            if local < $angles {
                "rad"
            } else {
                "m"
            }
        }
        fn stress_unit(&self, local: usize) -> &'static str {
            if local < $angles {
                "N.m"
            } else {
                "N"
            }
        }
        fn validity_bound(&self, _local: usize) -> f64 {
            0.5
        }
        fn stiffness(&self, s: &mut [f64]) {
            let nd = self.n_defs();
            s[..nd * nd].fill(0.0);
            s[0] = self.spring;
        }
        fn damping(&self, sd: &mut [f64]) {
            let nd = self.n_defs();
            sd[..nd * nd].fill(0.0);
            sd[0] = self.damping;
        }
        fn mass(&self, _model: MassModel, m: &mut [f64]) {
            let nc = self.n_coords();
            m[..nc * nc].fill(0.0);
        }
        fn gravity_load(&self, _model: MassModel, _g: [f64; 3], f: &mut [f64]) {
            f[..self.n_coords()].fill(0.0);
        }
    };
}
pub(crate) use hinge_common;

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

/// The planar beam's coupling of elongation and bending in ε₁ = l − l0 +
/// c: c(ε₂, ε₃) = (2ε₂² + ε₂ε₃ + 2ε₃²)/(30 l0) [m] and its derivatives
/// c₂ = ∂c/∂ε₂, c₃ = ∂c/∂ε₃, with k30 = 1/(30 l0) [1/m] (the second
/// derivatives are 4 k30, k30, 4 k30). Returns (k30, c, c₂, c₃).
#[inline(always)]
fn bending_coupling<T: Scalar>(l0: f64, e2: T, e3: T) -> (f64, T, T, T) {
    let k30 = 1.0 / (30.0 * l0);
    let c = (e2 * e2 * 2.0 + e2 * e3 + e3 * e3 * 2.0) * k30;
    let c2 = (e2 * 4.0 + e3) * k30;
    let c3 = (e2 + e3 * 4.0) * k30;
    (k30, c, c2, c3)
}

impl PlanarBeam {
    /// ε, ∂ε/∂x and (if `hess`) ∂²ε/∂x². Inlined: each caller's `hess` is
    /// a constant, so the caller of ε alone or of ε and ∂ε/∂x does not pay
    /// for (nor zero and copy) the second derivatives.
    #[inline(always)]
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
        let (k30, c, c2, c3) = bending_coupling(l0, e2, e3);
        let e1 = l - l0 + c;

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
        centerline_at(&self.centerline_terms(x, |t, _| (t.sin(), t.cos())), xi)
    }

    /// The terms of the centre line r(ξ) that do not depend on ξ: (x_p,
    /// y_p, l_x, l_y, g_p, g_q) (l = x_q − x_p, g = n(θ)·l/|l|), with
    /// `trig(θ, node)` giving (sin θ, cos θ) of the absolute angle θ of node
    /// p (0) and q (1).
    fn centerline_terms<S: Scalar>(&self, x: &[S], trig: impl Fn(S, usize) -> (S, S)) -> [S; 6] {
        let lx = x[3] - x[0];
        let ly = x[4] - x[1];
        let l = (lx * lx + ly * ly).sqrt();
        let (sp, cp) = trig(x[2] + self.psi_p, 0);
        let (sq, cq) = trig(x[5] + self.psi_q, 1);
        let gp = (-(sp * lx) + cp * ly) / l;
        let gq = (-(sq * lx) + cq * ly) / l;
        [x[0], x[1], lx, ly, gp, gq]
    }

    /// [`centerline_inertia_force`] of this beam's centre line, with the
    /// ξ-independent terms of every jet pass computed once for the four
    /// Gauss points and sin, cos of the two nodal angles once per call (the
    /// jets' sines and cosines from them by the chain rule of
    /// [`Jet`]'s own `sin`, `cos`: the same numbers).
    fn centerline_inertia_force<T: Scalar>(
        &self,
        mass: f64,
        g: [f64; 3],
        x: &[T],
        v: &[T],
        a: &[T],
        f: &mut [T],
    ) {
        let z = T::zero();
        let angle = |c: usize, psi: f64| {
            let t = x[c] + psi;
            (t.sin(), t.cos())
        };
        let sc = [angle(2, self.psi_p), angle(5, self.psi_q)];
        let trig = |t: Jet<T>, node: usize| {
            let (s, c) = sc[node];
            (
                Jet::new(s, c * t.d1, c * t.d2 - s * t.d1 * t.d1),
                Jet::new(c, -(s * t.d1), -(s * t.d2) - c * t.d1 * t.d1),
            )
        };
        // the terms along each coordinate direction (k < 6), then along v
        let zj = Jet::new(z, z, z);
        let mut xj = [zj; 6];
        let mut terms = [[zj; 6]; 7];
        for (k, tk) in terms.iter_mut().enumerate() {
            for i in 0..6 {
                xj[i] = if k < 6 {
                    Jet::new(x[i], T::from_f64(if i == k { 1.0 } else { 0.0 }), z)
                } else {
                    Jet::new(x[i], v[i], z)
                };
            }
            *tk = self.centerline_terms(&xj, trig);
        }
        gauss_inertia_force(mass, g, &a[..6], f, |xi, jac| {
            for k in 0..6 {
                let rk = centerline_at(&terms[k], xi);
                for d in 0..2 {
                    jac[d][k] = rk[d].d1;
                }
            }
            centerline_at(&terms[6], xi)
        });
    }
}

/// r(ξ) of a planar beam's centre line from its ξ-independent terms
/// ([`PlanarBeam::centerline_terms`]): r_p + l ξ + w(ξ) (l_y, −l_x) with
/// w = g_p N1(ξ) + g_q N2(ξ) (cubic Hermite shape functions).
fn centerline_at<S: Scalar>(t: &[S; 6], xi: f64) -> [S; 2] {
    let [x0, y0, lx, ly, gp, gq] = *t;
    let n1 = xi - 2.0 * xi * xi + xi * xi * xi;
    let n2 = -xi * xi + xi * xi * xi;
    let w = gp * n1 + gq * n2;
    [x0 + lx * xi + w * ly, y0 + ly * xi - w * lx]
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
    /// ε and ∂ε/∂x from one evaluation (one sin, cos per nodal angle).
    fn deformations_and_jacobian<T: Scalar>(
        &self,
        x: &[T],
        _reference: &[T],
        e: &mut [T],
        dd: &mut [T],
    ) {
        let d = self.derivs(x, false);
        e[..3].copy_from_slice(&d.e);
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
    /// vᵀ ∂²εᵢ/∂x² v as the second derivative of εᵢ(x + s v) in s, in
    /// closed form (without forming the 3 × 6 × 6 Hessians): with
    /// d = (v₃ − v₀, v₄ − v₁), u·d = d_u, P d = d − d_u u (P = I − u uᵀ),
    /// along the path l″ = dᵀP d / l and, for g = n(θ)·u with θ′ = v₂ (p)
    /// or v₅ (q), n′ = −e_x, n″ = −n, u′ = P d / l and
    /// u″ = −(2 d_u P d + (dᵀP d) u)/l²:
    /// g′ = −(e_x·u) θ′ + n·P d / l,
    /// g″ = −g θ′² − 2 (e_x·P d) θ′ / l − (2 d_u (n·P d) + (dᵀP d) g)/l²;
    /// ε₂ = l0 g_p, ε₃ = −l0 g_q, and ε₁ = l − l0 + c(ε₂, ε₃) adds
    /// c″ = (4 ε₂′² + 2 ε₂′ε₃′ + 4 ε₃′²)/(30 l0) + c₂ ε₂″ + c₃ ε₃″.
    fn directional_second<T: Scalar>(&self, x: &[T], v: &[T], out: &mut [T]) {
        let l0 = self.l0;
        let lx = x[3] - x[0];
        let ly = x[4] - x[1];
        let l = (lx * lx + ly * ly).sqrt();
        let u = [lx / l, ly / l];
        let d = [v[3] - v[0], v[4] - v[1]];
        let du = u[0] * d[0] + u[1] * d[1];
        let pd = [d[0] - du * u[0], d[1] - du * u[1]];
        let dpd = d[0] * pd[0] + d[1] * pd[1];
        // g, g′, g″ of one node's axis angle θ and rate θ′
        let path = |theta: T, rate: T| {
            let (s, c) = (theta.sin(), theta.cos());
            let (n, ex) = ([-s, c], [c, s]);
            let g = n[0] * u[0] + n[1] * u[1];
            let npd = n[0] * pd[0] + n[1] * pd[1];
            let exu = ex[0] * u[0] + ex[1] * u[1];
            let expd = ex[0] * pd[0] + ex[1] * pd[1];
            let g1 = -(exu * rate) + npd / l;
            let g2 =
                -(g * rate * rate) - expd * rate * 2.0 / l - (du * npd * 2.0 + dpd * g) / (l * l);
            (g, g1, g2)
        };
        let (gp, gp1, gp2) = path(x[2] + self.psi_p, v[2]);
        let (gq, gq1, gq2) = path(x[5] + self.psi_q, v[5]);
        let (e2, e21, e22) = (gp * l0, gp1 * l0, gp2 * l0);
        let (e3, e31, e32) = (-(gq * l0), -(gq1 * l0), -(gq2 * l0));
        let (k30, _, c2, c3) = bending_coupling(l0, e2, e3);
        let c_dd = (e21 * e21 * 4.0 + e21 * e31 * 2.0 + e31 * e31 * 4.0) * k30;
        out[0] = dpd / l + c_dd + c2 * e22 + c3 * e32;
        out[1] = e22;
        out[2] = e32;
    }
    /// ∂DD/∂x by the default Dual passes of the analytic `jacobian`; ∂h/∂v
    /// from one f64 evaluation of the analytic Hessians (instead of one Dual
    /// evaluation of the closed-form `directional_second` per coordinate),
    /// the default's numbers to rounding ([`velocity_second_from_hessians`]).
    fn second_derivatives(&self, x: &[f64], v: &[f64], dj: &mut [f64], hv: &mut [f64]) {
        dual_jacobian_derivative(self, x, dj);
        let d = self.derivs(x, true);
        let mut h = [0.0; 3 * 36];
        for i in 0..3 {
            for a in 0..6 {
                h[(i * 6 + a) * 6..(i * 6 + a + 1) * 6].copy_from_slice(&d.h[i][a]);
            }
        }
        velocity_second_from_hessians(&h, v, 6, 3, hv);
    }
    beam_common!();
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
    /// Consistent: (ρA l0/6)[[2I, I], [I, 2I]] on the positions; lumped:
    /// ρA l0/2 per node. Rotary inertia ρI l0/2 lumped on each angle.
    fn mass(&self, model: MassModel, m: &mut [f64]) {
        two_node_translational_mass(model, self.props.rho_a * self.l0, 6, 2, m);
        let j = self.props.rho_i * self.l0 / 2.0;
        m[6 * 2 + 2] = j;
        m[6 * 5 + 5] = j;
    }
    /// ρA l0 g/2 on each node (work-equivalent for linear interpolation);
    /// none for [`MassModel::Cubic`] (there gravity is in `inertia_force`).
    fn gravity_load(&self, model: MassModel, g: [f64; 3], f: &mut [f64]) {
        two_node_gravity_load(model, self.props.rho_a * self.l0, g, 6, 2, f);
    }
    /// The cubic consistent mass ([`MassModel::Cubic`]) depends on the
    /// configuration.
    fn has_configuration_mass(&self, model: MassModel) -> bool {
        model == MassModel::Cubic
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
        let m = self.props.rho_a * self.l0;
        self.centerline_inertia_force(m, g, &x[..6], &v[..6], &a[..6], &mut f[..6]);
        true
    }
    fn inertia_energy(&self, model: MassModel, g: [f64; 3], x: &[f64], v: &[f64]) -> (f64, f64) {
        if !self.has_configuration_mass(model) {
            return (0.0, 0.0);
        }
        let m = self.props.rho_a * self.l0;
        centerline_energy(m, g, &x[..6], &v[..6], |xj, xi| self.centerline(xj, xi))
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
    // e1 [rad], the offsets x_q − x_p, y_q − y_p [m]
    hinge_common!(1);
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
    SpatialBeam(SpatialBeam),
    SpatialHinge(SpatialHinge),
    EulerNorm(EulerNorm),
}

macro_rules! dispatch {
    ($s:expr, $e:ident => $body:expr) => {
        match $s {
            ElementKind::PlanarBeam($e) => $body,
            ElementKind::PlanarHinge($e) => $body,
            ElementKind::SpatialBeam($e) => $body,
            ElementKind::SpatialHinge($e) => $body,
            ElementKind::EulerNorm($e) => $body,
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
    fn deformations_near<T: Scalar>(&self, x: &[T], reference: &[T], out: &mut [T]) {
        dispatch!(self, e => e.deformations_near(x, reference, out))
    }
    fn deformations_and_jacobian<T: Scalar>(
        &self,
        x: &[T],
        reference: &[T],
        out: &mut [T],
        dd: &mut [T],
    ) {
        dispatch!(self, e => e.deformations_and_jacobian(x, reference, out, dd))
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
    fn second_derivatives(&self, x: &[f64], v: &[f64], dj: &mut [f64], hv: &mut [f64]) {
        dispatch!(self, e => e.second_derivatives(x, v, dj, hv))
    }
    fn deformation_unit(&self, local: usize) -> &'static str {
        dispatch!(self, e => e.deformation_unit(local))
    }
    fn stress_unit(&self, local: usize) -> &'static str {
        dispatch!(self, e => e.stress_unit(local))
    }
    fn validity_bound(&self, local: usize) -> f64 {
        dispatch!(self, e => e.validity_bound(local))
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
    /// A spatial beam between two spatial rigid nodes: its section, the
    /// section's local y axis `orien` (global; None: the smallest-component
    /// rule) and the second-order torsion correction flag.
    SpatialBeam {
        props: SpatialBeamProps,
        orien: Option<[f64; 3]>,
        torsion_correction: bool,
    },
    /// A spatial hinge between coincident spatial rigid nodes about the
    /// global `axis` (initial configuration), with spring k [N m/rad] and
    /// damper c [N m s/rad] on e1.
    SpatialHinge {
        axis: [f64; 3],
        spring: f64,
        damping: f64,
        /// e1 in the initial configuration [rad].
        initial_angle: f64,
    },
}

impl ElementSpec {
    /// Set the spring k [N m/rad] and damper c [N m s/rad] on a hinge's
    /// relative rotation (no effect on other elements).
    pub fn set_spring(&mut self, k: f64, c: f64) {
        match self {
            ElementSpec::PlanarHinge { spring, damping }
            | ElementSpec::SpatialHinge {
                spring, damping, ..
            } => {
                *spring = k;
                *damping = c;
            }
            ElementSpec::PlanarBeam(_) | ElementSpec::SpatialBeam { .. } => {}
        }
    }

    /// Set the value [rad] of a spatial hinge's e1 in the initial
    /// configuration (no effect on other elements).
    pub fn set_initial_angle(&mut self, angle: f64) {
        if let ElementSpec::SpatialHinge { initial_angle, .. } = self {
            *initial_angle = angle;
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
    /// A vector given in the node's body frame, in global axes in the
    /// initial configuration: R(λ0) v for Euler nodes, v otherwise (planar
    /// and point nodes have the global axes).
    pub fn body_to_global(&self, v: [f64; 3]) -> [f64; 3] {
        match self.kind.euler_offset() {
            Some(o) => super::spatial::rotate(&self.x0[o..o + 4], v),
            None => v,
        }
    }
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
        let spatial = matches!(
            spec,
            ElementSpec::SpatialBeam { .. } | ElementSpec::SpatialHinge { .. }
        );
        let node_kind = if spatial {
            NodeKind::SpatialRigid
        } else {
            NodeKind::Planar
        };
        for n in [p, q] {
            if n.kind != node_kind {
                return Err(node_kind_error(name, n, node_kind));
            }
        }
        if spatial {
            return Self::build_spatial(name, spec, p, q, scale);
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
            ElementSpec::SpatialBeam { .. } | ElementSpec::SpatialHinge { .. } => {
                unreachable!("built by build_spatial")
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

    /// The spatial elements (both nodes spatial rigid, checked).
    fn build_spatial(
        name: &str,
        spec: &ElementSpec,
        p: &NodeView,
        q: &NodeView,
        scale: f64,
    ) -> Result<(ElementKind, Vec<usize>), ModelError> {
        let pos = |n: &NodeView| [n.x0[0], n.x0[1], n.x0[2]];
        let lam = |n: &NodeView| [n.x0[3], n.x0[4], n.x0[5], n.x0[6]];
        let spatial_error = |e: SpatialError| ModelError::Element {
            element: name.to_string(),
            message: e.to_string(),
        };
        let kind = match spec {
            ElementSpec::SpatialBeam {
                props,
                orien,
                torsion_correction,
            } => ElementKind::SpatialBeam(
                SpatialBeam::new(pos(p), lam(p), pos(q), lam(q), *orien, *props)
                    .map_err(spatial_error)?
                    .with_torsion_correction(*torsion_correction),
            ),
            ElementSpec::SpatialHinge {
                axis,
                spring,
                damping,
                initial_angle,
            } => {
                let d = [0, 1, 2].map(|i| q.x0[i] - p.x0[i]);
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                if len > 1e-9 * scale {
                    return Err(ModelError::HingeNotCoincident {
                        element: name.to_string(),
                        distance: len,
                    });
                }
                ElementKind::SpatialHinge(
                    SpatialHinge::new(*axis, lam(p), lam(q), *spring, *damping)
                        .map_err(spatial_error)?
                        .with_initial_angle(*initial_angle),
                )
            }
            ElementSpec::PlanarBeam(_) | ElementSpec::PlanarHinge { .. } => {
                unreachable!("planar elements are built by build")
            }
        };
        let coords = p.coords().chain(q.coords()).collect();
        Ok((kind, coords))
    }

    /// The normalisation pseudo-element of a node with Euler parameters
    /// ([`EulerNorm`]: one rigid deformation ½(λᵀλ − 1) on its λ
    /// coordinates, spatial.md §1.2), carrying the node's point inertia
    /// J_b [kg m²] (body frame), with its global coordinate indices. The
    /// builder adds it once per such node whose λ are not all fixed, after
    /// the user's elements.
    ///
    /// Error: the node has no Euler parameters.
    pub fn normalisation(
        node: &NodeView,
        inertia: [[f64; 3]; 3],
    ) -> Result<(ElementKind, Vec<usize>), ModelError> {
        let Some(o) = node.kind.euler_offset() else {
            return Err(ModelError::Unsupported {
                what: format!(
                    "node `{}` ({} node) has no Euler parameters to normalise",
                    node.name,
                    node.kind.name()
                ),
            });
        };
        let a = node.adr + o;
        Ok((
            ElementKind::EulerNorm(EulerNorm {
                inertia: NodeInertia { j: inertia },
            }),
            (a..a + 4).collect(),
        ))
    }
}
