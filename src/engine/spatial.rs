//! Spatial SPACAR-style elements on Euler-parameter nodes (spatial.md §1–§5).
//!
//! A spatial rigid node has 7 coordinates `[x, y, z, λ0, λ1, λ2, λ3]`
//! (position [m], Euler parameters [-]); its orientation is
//! R(λ) = (λ0² − λv·λv) I + 2 λv λvᵀ + 2 λ0 [λv×], with
//! E(λ) = [−λv, λ0 I + [λv×]] and G(λ) = [−λv, λ0 I − [λv×]] (3×4):
//! R = E Gᵀ, global angular velocity ω = 2 E λ̇, body ω' = 2 G λ̇.
//!
//! Elements (each implements [`ElementModel`]; derivatives exact, from the one
//! generic `deformations<T>` through [`super::element::ad_jacobian`] and
//! friends unless stated):
//! - [`SpatialBeam`]: 14 coordinates `[x_p, λ_p, x_q, λ_q]`, six deformations
//!   (elongation, torsion, bending in two planes), stiffness from EA, GJ,
//!   EIy, EIz; lumped / linear-consistent / cubic translational mass and
//!   rotary inertia lumped at the nodes.
//! - [`SpatialHinge`]: 14 coordinates, e1 the large relative rotation about
//!   the axis (multi-turn), e2, e3 the two bending angles, e4..e6 = x_q − x_p.
//! - [`EulerNorm`]: the normalisation pseudo-element e_n = ½(λᵀλ − 1) of one
//!   Euler node (4 coordinates); always rigid. Its multiplier σ_n enters the
//!   tangent and G0 as σ_n I4 on the λ block.
//!
//! Node helpers: [`NodeInertia`] (a rigid body's inertia tensor at a node:
//! M_λλ = 4 Gᵀ J_b G, h_λ = 4 G(λ̇)ᵀ J_b ω') and [`moment_force`] /
//! [`moment_load_stiffness`] (a global moment's generalised force
//! f_λ = 2 E(λ)ᵀ M and its derivative 2 E(e_j)ᵀ M).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::f64::consts::PI;
use std::fmt;

use super::element::{
    ad_hessian_pairs, ad_hessians_over, beam_common, centerline_energy, centerline_inertia_force,
    hinge_common, two_node_gravity_load, two_node_translational_mass,
    velocity_second_from_hessians, velocity_second_from_hessians_over, ElementModel,
};
use super::model::MassModel;
use super::scalar::{Jet, Scalar};

// ------------------------------------------------------------ Euler parameters

/// R(λ) a for a 3-vector a (λ need not be unit: R(cλ) = c² R(λ)).
pub fn rotate<T: Scalar>(l: &[T], a: [f64; 3]) -> [T; 3] {
    let (l0, v) = (l[0], [l[1], l[2], l[3]]);
    let vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let va = v[0] * a[0] + v[1] * a[1] + v[2] * a[2];
    let c = [
        v[1] * a[2] - v[2] * a[1],
        v[2] * a[0] - v[0] * a[2],
        v[0] * a[1] - v[1] * a[0],
    ];
    let s = l0 * l0 - vv;
    let mut r = [T::zero(); 3];
    for i in 0..3 {
        r[i] = s * a[i] + v[i] * va * 2.0 + l0 * c[i] * 2.0;
    }
    r
}

/// R(λ) (rows) over any scalar.
fn rotation_of<T: Scalar>(l: &[T]) -> [[T; 3]; 3] {
    let (a, b, c, d) = (l[0], l[1], l[2], l[3]);
    let (aa, bb, cc, dd) = (a * a, b * b, c * c, d * d);
    let (ab, ac, ad) = (a * b, a * c, a * d);
    let (bc, bd, cd) = (b * c, b * d, c * d);
    [
        [aa + bb - cc - dd, (bc - ad) * 2.0, (bd + ac) * 2.0],
        [(bc + ad) * 2.0, aa - bb + cc - dd, (cd - ab) * 2.0],
        [(bd - ac) * 2.0, (cd + ab) * 2.0, aa - bb - cc + dd],
    ]
}

fn mat_vec<T: Scalar>(r: &[[T; 3]; 3], a: [f64; 3]) -> [T; 3] {
    r.map(|row| row[0] * a[0] + row[1] * a[1] + row[2] * a[2])
}

/// The rotation matrix R(λ) (row-major rows).
pub fn rotation_matrix(l: &[f64]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for k in 0..3 {
        let mut e = [0.0; 3];
        e[k] = 1.0;
        let c = rotate(l, e);
        for i in 0..3 {
            m[i][k] = c[i];
        }
    }
    m
}

/// R(λ)ᵀ a.
fn rotate_t(l: &[f64], a: [f64; 3]) -> [f64; 3] {
    rotate(&[l[0], -l[1], -l[2], -l[3]], a)
}

/// G(λ) w = −λv w0 + λ0 wv − λv × wv (3-vector).
fn g_apply<T: Scalar>(l: &[T], w: &[T]) -> [T; 3] {
    let c = cross([l[1], l[2], l[3]], [w[1], w[2], w[3]]);
    [
        -(l[1] * w[0]) + l[0] * w[1] - c[0],
        -(l[2] * w[0]) + l[0] * w[2] - c[1],
        -(l[3] * w[0]) + l[0] * w[3] - c[2],
    ]
}

/// G(λ)ᵀ u = [−λv·u, λ0 u + λv × u] (4-vector).
fn g_transpose<T: Scalar>(l: &[T], u: [T; 3]) -> [T; 4] {
    let c = cross([l[1], l[2], l[3]], u);
    [
        -(l[1] * u[0] + l[2] * u[1] + l[3] * u[2]),
        l[0] * u[0] + c[0],
        l[0] * u[1] + c[1],
        l[0] * u[2] + c[2],
    ]
}

/// E(λ)ᵀ u = [−λv·u, λ0 u − λv × u] (4-vector).
fn e_transpose<T: Scalar>(l: &[T], u: [T; 3]) -> [T; 4] {
    let c = cross([l[1], l[2], l[3]], u);
    [
        -(l[1] * u[0] + l[2] * u[1] + l[3] * u[2]),
        l[0] * u[0] - c[0],
        l[0] * u[1] - c[1],
        l[0] * u[2] - c[2],
    ]
}

/// E(λ) w = −λv w0 + λ0 wv + λv × wv: the global angular velocity is
/// ω = 2 E(λ) λ̇ [rad/s].
pub fn e_apply<T: Scalar>(l: &[T], w: &[T]) -> [T; 3] {
    let c = cross([l[1], l[2], l[3]], [w[1], w[2], w[3]]);
    [
        -(l[1] * w[0]) + l[0] * w[1] + c[0],
        -(l[2] * w[0]) + l[0] * w[2] + c[1],
        -(l[3] * w[0]) + l[0] * w[3] + c[2],
    ]
}

pub(crate) fn cross<T: Scalar>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn dot<T: Scalar>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross_f(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    cross(a, b)
}

fn norm_f(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Quaternion product (a0, a)⊗(b0, b) = (a0b0 − a·b, a0 b + b0 a + a×b):
/// R(a⊗b) = R(a) R(b).
pub fn quat_mul<T: Scalar>(a: [T; 4], b: [T; 4]) -> [T; 4] {
    let av = [a[1], a[2], a[3]];
    let bv = [b[1], b[2], b[3]];
    let c = cross(av, bv);
    [
        a[0] * b[0] - dot(av, bv),
        a[0] * b[1] + b[0] * a[1] + c[0],
        a[0] * b[2] + b[0] * a[2] + c[1],
        a[0] * b[3] + b[0] * a[3] + c[2],
    ]
}

fn quat_conj<T: Scalar>(a: [T; 4]) -> [T; 4] {
    [a[0], -a[1], -a[2], -a[3]]
}

/// The unit vector of the coordinate axis where |v| has its smallest
/// component (the first such axis on ties), spatial.md §2.1 step 2.
pub(crate) fn smallest_axis(v: [f64; 3]) -> [f64; 3] {
    let mut k = 0;
    for i in 1..3 {
        if v[i].abs() < v[k].abs() {
            k = i;
        }
    }
    let mut e = [0.0; 3];
    e[k] = 1.0;
    e
}

/// Gram–Schmidt of `t` against the unit vector `a`; `None` if the remaining
/// sine √(1 − (t̂·a)²) is below 1e-5 (t along a).
pub(crate) fn orthonormal(a: [f64; 3], t: [f64; 3]) -> Option<[f64; 3]> {
    let n = norm_f(t);
    if !(n > 0.0 && n.is_finite()) {
        return None;
    }
    let t = [t[0] / n, t[1] / n, t[2] / n];
    let pr = dot(t, a);
    let den = (1.0 - pr * pr).max(0.0).sqrt();
    if den < 1e-5 {
        return None;
    }
    Some([
        (t[0] - pr * a[0]) / den,
        (t[1] - pr * a[1]) / den,
        (t[2] - pr * a[2]) / den,
    ])
}

// ------------------------------------------------------------ errors

/// Why a spatial element could not be built.
#[derive(Clone, Debug, PartialEq)]
pub enum SpatialError {
    /// The beam's initial length l0 [m] is below 1e-5 m.
    ShortElement { length: f64 },
    /// The beam's `orien` (cross-section y axis) is zero, not finite or
    /// (nearly) along the element axis: sine of the angle below 1e-5.
    OrienAlongAxis { orien: [f64; 3] },
    /// A hinge axis is zero or not finite.
    BadAxis { axis: [f64; 3] },
    /// An initial Euler-parameter vector is not of unit length (|λ0| − 1
    /// beyond 1e-9) or not finite.
    NotUnitQuaternion { lambda: [f64; 4] },
    /// A negative or non-finite property.
    BadProperty { property: &'static str, value: f64 },
}

impl fmt::Display for SpatialError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SpatialError::ShortElement { length } => {
                write!(
                    f,
                    "spatial beam of length {length:e} m (at least 1e-5 m expected)"
                )
            }
            SpatialError::OrienAlongAxis { orien } => write!(
                f,
                "orien {orien:?} is zero or along the beam axis (a direction across the beam \
                 expected)"
            ),
            SpatialError::BadAxis { axis } => {
                write!(f, "hinge axis {axis:?} is zero or not finite")
            }
            SpatialError::NotUnitQuaternion { lambda } => write!(
                f,
                "initial Euler parameters {lambda:?} are not of unit length"
            ),
            SpatialError::BadProperty { property, value } => write!(
                f,
                "property {property} = {value} (a finite value ≥ 0 expected)"
            ),
        }
    }
}

impl std::error::Error for SpatialError {}

fn check_unit(l: [f64; 4]) -> Result<(), SpatialError> {
    let n2 = l.iter().map(|v| v * v).sum::<f64>();
    if !n2.is_finite() || (n2.sqrt() - 1.0).abs() > 1e-9 {
        return Err(SpatialError::NotUnitQuaternion { lambda: l });
    }
    Ok(())
}

// ------------------------------------------------------------ node inertia

/// A rigid body's rotational inertia at an Euler node: the body-frame tensor
/// J_b [kg m²] (symmetric), kinetic energy T = ½ ω'ᵀ J_b ω' with ω' = 2 G λ̇.
///
/// Lagrange's equations on the 4 coordinates λ give the inertia force
/// M_λλ λ̈ + h_λ with M_λλ = 4 Gᵀ J_b G (singular along λ: the node's
/// [`EulerNorm`] completes it) and h_λ = 4 G(λ̇)ᵀ J_b ω'. Both depend on λ,
/// so they are configuration-dependent inertia (never part of a constant
/// mass matrix). For a point mass `XM rotnode Ixx Ixy Ixz Iyy Iyz Izz` give
/// its tensor in the node's body frame (equal to the global one when the
/// node starts at λ = (1, 0, 0, 0)).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct NodeInertia {
    /// J_b [kg m²], body frame, symmetric.
    pub j: [[f64; 3]; 3],
}

impl NodeInertia {
    fn jv<T: Scalar>(&self, w: [T; 3]) -> [T; 3] {
        let mut r = [T::zero(); 3];
        for i in 0..3 {
            r[i] = w[0] * self.j[i][0] + w[1] * self.j[i][1] + w[2] * self.j[i][2];
        }
        r
    }

    /// Whether the tensor is zero (no rotary inertia).
    pub fn is_zero(&self) -> bool {
        self.j.iter().flatten().all(|&v| v == 0.0)
    }

    /// Adds M_λλ λ̈ + h_λ = 4 Gᵀ J_b (G λ̈) + 4 G(λ̇)ᵀ J_b ω' (4 entries) to `f`.
    pub fn force<T: Scalar>(&self, l: &[T], ld: &[T], ldd: &[T], f: &mut [T]) {
        let ga = g_apply(l, ldd);
        let w = g_apply(l, ld);
        let w = [w[0] * 2.0, w[1] * 2.0, w[2] * 2.0];
        let m = g_transpose(l, self.jv(ga));
        let h = g_transpose(ld, self.jv(w));
        for i in 0..4 {
            f[i] += (m[i] + h[i]) * 4.0;
        }
    }

    /// M_λλ = 4 Gᵀ J_b G (4×4, row-major).
    pub fn mass_matrix(&self, l: &[f64], m: &mut [f64]) {
        for b in 0..4 {
            let mut e = [0.0; 4];
            e[b] = 1.0;
            let col = g_transpose(l, self.jv(g_apply(l, &e)));
            for a in 0..4 {
                m[4 * a + b] = 4.0 * col[a];
            }
        }
    }

    /// Kinetic energy ½ ω'ᵀ J_b ω' [J] at (λ, λ̇).
    pub fn kinetic_energy(&self, l: &[f64], ld: &[f64]) -> f64 {
        let w = g_apply(l, ld);
        let w = [2.0 * w[0], 2.0 * w[1], 2.0 * w[2]];
        0.5 * dot(w, self.jv(w))
    }
}

/// The generalised force f_λ = 2 E(λ)ᵀ M (4 entries) of a global moment
/// M [N m] on an Euler node; its power is f_λ·λ̇ = M·ω.
pub fn moment_force<T: Scalar>(l: &[T], m: [f64; 3]) -> [T; 4] {
    let f = e_transpose(l, m.map(T::from_f64));
    f.map(|v| v * 2.0)
}

/// The load stiffness ∂f_λ/∂λ (4×4, row-major, entry (i, j) = ∂f_λi/∂λj) of
/// [`moment_force`]: column j is 2 E(e_j)ᵀ M (E is linear in λ). A static
/// tangent is K0 + G0 − this.
pub fn moment_load_stiffness(m: [f64; 3], k: &mut [f64]) {
    for j in 0..4 {
        let mut e = [0.0; 4];
        e[j] = 1.0;
        let col = moment_force(&e, m);
        for i in 0..4 {
            k[4 * i + j] = col[i];
        }
    }
}

/// The moment M = ½ E(λ) f_λ [N m] of a generalised λ-force (e.g. a
/// reaction).
pub fn moment_of(l: &[f64], f: &[f64]) -> [f64; 3] {
    e_apply(l, f).map(|v| 0.5 * v)
}

// ------------------------------------------------------------ beam

/// Cross-section properties of a spatial beam (local axes: x along the beam,
/// y = `orien`, z = x × y).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SpatialBeamProps {
    /// Axial stiffness EA [N].
    pub ea: f64,
    /// Torsional stiffness GJ [N m²].
    pub gj: f64,
    /// Bending stiffness about local y, EIy [N m²] (deformations ε3, ε4).
    pub ei_y: f64,
    /// Bending stiffness about local z, EIz [N m²] (deformations ε5, ε6).
    pub ei_z: f64,
    /// Mass per length ρA [kg/m].
    pub rho_a: f64,
    /// Polar rotary inertia per length ρJ = ρ(Iy + Iz) [kg m].
    pub rho_j: f64,
    /// Rotary inertia per length about local y, ρIy [kg m].
    pub rho_iy: f64,
    /// Rotary inertia per length about local z, ρIz [kg m] (the planar ρI).
    pub rho_iz: f64,
    /// Stiffness-proportional deformation damping β [s]: S_d = β S.
    pub damping: f64,
}

impl SpatialBeamProps {
    fn check(&self) -> Result<(), SpatialError> {
        for (property, value) in [
            ("EA", self.ea),
            ("GJ", self.gj),
            ("EIy", self.ei_y),
            ("EIz", self.ei_z),
            ("rhoA", self.rho_a),
            ("rhoJ", self.rho_j),
            ("rhoIy", self.rho_iy),
            ("rhoIz", self.rho_iz),
            ("damping", self.damping),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SpatialError::BadProperty { property, value });
            }
        }
        Ok(())
    }
}

/// Spatial Euler–Bernoulli beam between Euler nodes p and q (spatial.md §2).
///
/// Coordinates `[x_p(3), λ_p(4), x_q(3), λ_q(4)]`. With **l** = x_q − x_p,
/// l = |**l**|, e_l = **l**/l and the current nodal triads e_k = R(λ) a_k
/// (a_k the initial triad in the node's body frame):
/// ```text
/// ε3 = −l0 e_z^p·e_l     ε4 =  l0 e_z^q·e_l        bending about local y [m]
/// ε5 =  l0 e_y^p·e_l     ε6 = −l0 e_y^q·e_l        bending about local z [m]
/// ε2 = (l0/2)(e_z^p·e_y^q − e_y^p·e_z^q)           torsion [m]
/// ε1 = l − l0 + (2ε3² + ε3ε4 + 2ε4² + 2ε5² + ε5ε6 + 2ε6²)/(30 l0)   elongation [m]
/// ```
/// With `torsion_correction`, ε2* = ε2 + (ε4ε5 − ε3ε6)/l0 (removes the
/// spurious second-order torsion of pure bending, §2.4); ε1 is unchanged.
/// ε is invariant under rigid motions of both nodes and under λ → −λ.
#[derive(Clone, Debug, PartialEq)]
pub struct SpatialBeam {
    /// Undeformed length l0 [m].
    pub l0: f64,
    /// Initial triad (a_x, a_y, a_z) in node p's body frame: R(λp0)ᵀ r_k.
    pub a_p: [[f64; 3]; 3],
    /// Initial triad in node q's body frame: R(λq0)ᵀ r_k.
    pub a_q: [[f64; 3]; 3],
    pub props: SpatialBeamProps,
    /// Use the second-order corrected torsion ε2* (default off).
    pub torsion_correction: bool,
}

impl SpatialBeam {
    /// The beam from node p at x_p0 [m] with Euler parameters λ_p0 to node q
    /// (x_q0, λ_q0). `orien` is the cross-section's local y axis (global, any
    /// length; Gram–Schmidt against the axis); `None`: the coordinate axis of
    /// the smallest axis component (§2.1). Errors: l0 < 1e-5 m, `orien` along
    /// the axis, non-unit λ0, negative properties.
    pub fn new(
        xp0: [f64; 3],
        lp0: [f64; 4],
        xq0: [f64; 3],
        lq0: [f64; 4],
        orien: Option<[f64; 3]>,
        props: SpatialBeamProps,
    ) -> Result<Self, SpatialError> {
        props.check()?;
        check_unit(lp0)?;
        check_unit(lq0)?;
        let d = [xq0[0] - xp0[0], xq0[1] - xp0[1], xq0[2] - xp0[2]];
        let l0 = norm_f(d);
        if !l0.is_finite() || l0 < 1e-5 {
            return Err(SpatialError::ShortElement { length: l0 });
        }
        let ex = d.map(|v| v / l0);
        let t = orien.unwrap_or_else(|| smallest_axis(ex));
        let ey = orthonormal(ex, t).ok_or(SpatialError::OrienAlongAxis { orien: t })?;
        let ez = cross_f(ex, ey);
        let r = [ex, ey, ez];
        Ok(SpatialBeam {
            l0,
            a_p: r.map(|v| rotate_t(&lp0, v)),
            a_q: r.map(|v| rotate_t(&lq0, v)),
            props,
            torsion_correction: false,
        })
    }

    /// The same beam with the corrected torsion ε2* on or off.
    pub fn with_torsion_correction(mut self, on: bool) -> Self {
        self.torsion_correction = on;
        self
    }

    /// The current triads e^p_k = R(λp) a^p_k, e^q_k (k = x, y, z).
    fn triads<T: Scalar>(&self, x: &[T]) -> ([[T; 3]; 3], [[T; 3]; 3]) {
        let rp = rotation_of(&x[3..7]);
        let rq = rotation_of(&x[10..14]);
        (
            self.a_p.map(|a| mat_vec(&rp, a)),
            self.a_q.map(|a| mat_vec(&rq, a)),
        )
    }

    /// Centre-line point r(ξ) of the cubic mass model (spatial.md §4.1):
    /// r = x_p + ξ**l** + l[N1(ξ) P e_x^p + N2(ξ) P e_x^q], P = I − e_l e_lᵀ,
    /// N1 = ξ − 2ξ² + ξ³, N2 = −ξ² + ξ³.
    pub fn centerline<T: Scalar>(&self, x: &[T], xi: f64) -> [T; 3] {
        let (tp, tq) = self.triads(x);
        let lv = [x[7] - x[0], x[8] - x[1], x[9] - x[2]];
        let l = dot(lv, lv).sqrt();
        let n1 = xi - 2.0 * xi * xi + xi * xi * xi;
        let n2 = -xi * xi + xi * xi * xi;
        // l P e = l e − (e·**l**) **l**/l
        let cp = dot(tp[0], lv) / l;
        let cq = dot(tq[0], lv) / l;
        let mut r = [T::zero(); 3];
        for i in 0..3 {
            let wp = tp[0][i] * l - cp * lv[i];
            let wq = tq[0][i] * l - cq * lv[i];
            r[i] = x[i] + lv[i] * xi + wp * n1 + wq * n2;
        }
        r
    }

    /// Rotary inertia lumped at node p (`0`) or q (`1`): J_b = (l0/2) A
    /// diag(ρJ, ρIy, ρIz) Aᵀ with A = [a_x a_y a_z] of that node [kg m²].
    pub fn node_inertia(&self, node: usize) -> NodeInertia {
        let a = if node == 0 { &self.a_p } else { &self.a_q };
        let d = [self.props.rho_j, self.props.rho_iy, self.props.rho_iz];
        let mut j = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                j[r][c] = 0.5 * self.l0 * (0..3).map(|k| a[k][r] * d[k] * a[k][c]).sum::<f64>();
            }
        }
        NodeInertia { j }
    }
}

impl ElementModel for SpatialBeam {
    fn n_coords(&self) -> usize {
        14
    }
    fn n_defs(&self) -> usize {
        6
    }
    fn deformations<T: Scalar>(&self, x: &[T], e: &mut [T]) {
        let l0 = self.l0;
        let (tp, tq) = self.triads(x);
        let lv = [x[7] - x[0], x[8] - x[1], x[9] - x[2]];
        let l = dot(lv, lv).sqrt();
        let el = lv.map(|v| v / l);
        let e3 = -(dot(tp[2], el) * l0);
        let e4 = dot(tq[2], el) * l0;
        let e5 = dot(tp[1], el) * l0;
        let e6 = -(dot(tq[1], el) * l0);
        let mut e2 = (dot(tp[2], tq[1]) - dot(tp[1], tq[2])) * (0.5 * l0);
        if self.torsion_correction {
            e2 += (e4 * e5 - e3 * e6) / l0;
        }
        let b = e3 * e3 * 2.0 + e3 * e4 + e4 * e4 * 2.0 + e5 * e5 * 2.0 + e5 * e6 + e6 * e6 * 2.0;
        e[0] = l - l0 + b / (30.0 * l0);
        e[1] = e2;
        e[2] = e3;
        e[3] = e4;
        e[4] = e5;
        e[5] = e6;
    }
    /// The tables of [`super::element::ad_hessians`] (one pass per a ≤ b,
    /// the Hessians are symmetric) with 81 of its 105 passes: the
    /// deformations depend on x_p, x_q only through **l** = x_q − x_p, so a
    /// pass with a seed on x_p,k is the pass with it on x_q,k negated (in
    /// that seed's tangent; rounding commutes with negation), bit for bit
    /// but for the sign of exact zeros. The pairs (x_p,k, x_p,l ≥ k),
    /// (x_p,k, x_q,l ≥ k) and (x_p,k, λq) are taken from the passes of
    /// (x_q,k, x_q,l) and (x_q,k, λq); only (x_p,k, λp) and
    /// (x_p,k, x_q,l < k) have no such pass in the same seed order.
    fn second_derivatives(&self, x: &[f64], v: &[f64], dj: &mut [f64], hv: &mut [f64]) {
        const REST: [usize; 11] = [3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13];
        ad_hessians_over(self, x, &REST, dj);
        let own = (0..3).flat_map(|k| (3..7).chain(7..7 + k).map(move |b| (k, b)));
        ad_hessian_pairs(self, x, own, dj);
        let n = 14;
        for i in 0..6 {
            let h = &mut dj[i * n * n..(i + 1) * n * n];
            let set = |h: &mut [f64], a: usize, b: usize, v: f64| {
                h[a * n + b] = v;
                h[b * n + a] = v;
            };
            for k in 0..3 {
                for l in k..3 {
                    let v = h[(7 + k) * n + 7 + l];
                    set(h, k, l, v);
                    set(h, k, 7 + l, -v);
                }
                for b in 10..14 {
                    set(h, k, b, -h[(7 + k) * n + b]);
                }
            }
        }
        velocity_second_from_hessians(dj, v, 14, 6, hv);
    }
    // all six deformations are lengths (torsion and bending parameters
    // scaled by l0); S_d = β S
    beam_common!();
    /// S = blockdiag(EA/l0, GJ/l0³, S_b(EIy), S_b(EIz)),
    /// S_b(EI) = (EI/l0³)[[4, −2], [−2, 4]] (σ [N] per ε [m]).
    fn stiffness(&self, s: &mut [f64]) {
        let l0 = self.l0;
        let l3 = l0 * l0 * l0;
        let p = &self.props;
        s[..36].fill(0.0);
        s[0] = p.ea / l0;
        s[7] = p.gj / l3;
        for (k, ei) in [(2, p.ei_y), (4, p.ei_z)] {
            let b = ei / l3;
            s[6 * k + k] = 4.0 * b;
            s[6 * k + k + 1] = -2.0 * b;
            s[6 * (k + 1) + k] = -2.0 * b;
            s[6 * (k + 1) + k + 1] = 4.0 * b;
        }
    }
    /// Translational only (rotary inertia is configuration-dependent and in
    /// `inertia_force`): consistent (ρA l0/6)[[2I, I], [I, 2I]], lumped
    /// ρA l0/2 per node, none for cubic (in `inertia_force`).
    fn mass(&self, model: MassModel, m: &mut [f64]) {
        two_node_translational_mass(model, self.props.rho_a * self.l0, 14, 3, m);
    }
    /// ρA l0 g/2 on each node's position (work-equivalent for linear
    /// interpolation); none for [`MassModel::Cubic`] (there gravity is part
    /// of `inertia_force`).
    fn gravity_load(&self, model: MassModel, g: [f64; 3], f: &mut [f64]) {
        two_node_gravity_load(model, self.props.rho_a * self.l0, g, 14, 3, f);
    }
    /// The cubic centre line (with ρA > 0) and the rotary inertia of either
    /// node depend on the configuration.
    fn has_configuration_mass(&self, model: MassModel) -> bool {
        (model == MassModel::Cubic && self.props.rho_a != 0.0)
            || !self.node_inertia(0).is_zero()
            || !self.node_inertia(1).is_zero()
    }
    /// Rotary inertia at both nodes, always (M_λλ λ̈ + h_λ of
    /// [`SpatialBeam::node_inertia`]), plus for [`MassModel::Cubic`] the
    /// centre line's ρA l0 Σ_g w_g J_gᵀ (J_g a + vᵀD²r_g v − g). Returns
    /// whether anything was added.
    fn inertia_force<T: Scalar>(
        &self,
        model: MassModel,
        g: [f64; 3],
        x: &[T],
        v: &[T],
        a: &[T],
        f: &mut [T],
    ) -> bool {
        let mut any = false;
        if model == MassModel::Cubic && self.props.rho_a != 0.0 {
            let m = self.props.rho_a * self.l0;
            centerline_inertia_force(
                m,
                g,
                &x[..14],
                &v[..14],
                &a[..14],
                &mut f[..14],
                |xj, xi| self.centerline(xj, xi),
            );
            any = true;
        }
        for (node, o) in [(0, 3), (1, 10)] {
            let j = self.node_inertia(node);
            if !j.is_zero() {
                j.force(&x[o..o + 4], &v[o..o + 4], &a[o..o + 4], &mut f[o..o + 4]);
                any = true;
            }
        }
        any
    }
    /// (½∫|ṙ|² dm of the cubic centre line + ½ ω'ᵀ J_b ω' of both nodes,
    /// −∫ g·r dm of the cubic centre line).
    fn inertia_energy(&self, model: MassModel, g: [f64; 3], x: &[f64], v: &[f64]) -> (f64, f64) {
        let (mut t, mut p) = (0.0, 0.0);
        if model == MassModel::Cubic {
            let m = self.props.rho_a * self.l0;
            (t, p) = centerline_energy(m, g, &x[..14], &v[..14], |xj: &[Jet<f64>], xi| {
                self.centerline(xj, xi)
            });
        }
        for (node, o) in [(0, 3), (1, 10)] {
            t += self
                .node_inertia(node)
                .kinetic_energy(&x[o..o + 4], &v[o..o + 4]);
        }
        (t, p)
    }
}

// ------------------------------------------------------------ hinge

/// Spatial hinge between coincident Euler nodes p and q with an axis
/// (spatial.md §5). Coordinates `[x_p, λ_p, x_q, λ_q]` (14).
///
/// Set-up: a the unit axis (global, initial configuration), b ⊥ a by the
/// smallest-component rule, c = a × b; stored in the node body frames
/// (a_p, b_p, c_p = R(λp0)ᵀ(a, b, c), a_q = R(λq0)ᵀ a) with μ0 = λp0* ⊗ λq0.
/// With μ = λp* ⊗ λq ⊗ μ0* (the relative rotation since the initial state,
/// p body frame):
/// ```text
/// e1 = e1_0 + 2 atan2(μv·a_p, μ0) + 2πk   rotation about the axis [rad]
/// e2 = −c^p·a^q,  e3 = b^p·a^q         bending of the axis [-] (normally rigid)
/// e4..e6 = x_q − x_p                   coincidence [m] (rigid)
/// ```
/// e1_0 is the value of e1 in the initial configuration ([`Self::with_initial_angle`],
/// default 0): it lets e1 be the physical joint angle (e.g. the elevation of
/// an arm that starts raised) instead of the rotation since the start.
/// **Branch (multi-turn).** The raw 2·atan2 lies in (−2π, 2π] and a sign
/// flip of λp or λq shifts it by 2π. The integer k is not element state: it
/// is chosen at every evaluation so that |e1 − e_ref| ≤ π, where e_ref is
/// the `reference` of [`ElementModel::deformations_near`]. The engine must
/// pass as reference the Newton target of e1 (the DOF value q, the
/// prescribed e_p(t), or 0 if rigid): the target is fixed during the Newton
/// iterations, so k is frozen there (and changes by ±2 exactly where the raw
/// value wraps, keeping e1 continuous), and it is restored with the state
/// (q) on step rejection or FMU state restore — no extra state to save. The
/// result is the true angle as long as it stays within π of the reference
/// (a Newton step below π). Where no target exists (e.g. evaluating a free
/// configuration) pass the last accepted e1; [`ElementModel::deformations`]
/// uses the reference 0 (e1 in (−π, π]). Derivatives do not depend on k.
/// Singular only for a 180° swing of the axis (μ0 = μv·a_p = 0).
#[derive(Clone, Debug, PartialEq)]
pub struct SpatialHinge {
    /// Axis a, and b, c, in node p's body frame.
    pub a_p: [f64; 3],
    pub b_p: [f64; 3],
    pub c_p: [f64; 3],
    /// Axis a in node q's body frame.
    pub a_q: [f64; 3],
    /// Initial relative rotation μ0 = λp0* ⊗ λq0.
    pub mu0: [f64; 4],
    /// Torsion spring k [N m/rad] on e1 (0: none).
    pub spring: f64,
    /// Viscous damping c [N m s/rad] on e1.
    pub damping: f64,
    /// e1 in the initial configuration, e1_0 [rad].
    pub initial_angle: f64,
}

impl SpatialHinge {
    /// The hinge about the global `axis` (any length) between nodes with the
    /// initial Euler parameters λp0, λq0; spring k [N m/rad] and damping
    /// c [N m s/rad] on e1.
    pub fn new(
        axis: [f64; 3],
        lp0: [f64; 4],
        lq0: [f64; 4],
        spring: f64,
        damping: f64,
    ) -> Result<Self, SpatialError> {
        check_unit(lp0)?;
        check_unit(lq0)?;
        for (property, value) in [("spring", spring), ("damping", damping)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SpatialError::BadProperty { property, value });
            }
        }
        let n = norm_f(axis);
        if !(n > 0.0 && n.is_finite()) {
            return Err(SpatialError::BadAxis { axis });
        }
        let a = axis.map(|v| v / n);
        let b = orthonormal(a, smallest_axis(a)).ok_or(SpatialError::BadAxis { axis })?;
        let c = cross_f(a, b);
        Ok(SpatialHinge {
            a_p: rotate_t(&lp0, a),
            b_p: rotate_t(&lp0, b),
            c_p: rotate_t(&lp0, c),
            a_q: rotate_t(&lq0, a),
            mu0: quat_mul(quat_conj(lp0), lq0),
            spring,
            damping,
            initial_angle: 0.0,
        })
    }

    /// The same hinge with e1 = `angle` [rad] in the initial configuration
    /// (the spring, if any, stays relaxed at e1 = 0).
    pub fn with_initial_angle(mut self, angle: f64) -> Self {
        self.initial_angle = angle;
        self
    }

    /// The integer k that puts `raw` + 2πk within π of `reference` [rad].
    pub fn branch(raw: f64, reference: f64) -> i64 {
        ((reference - raw) / (2.0 * PI)).round() as i64
    }

    fn defs<T: Scalar>(&self, x: &[T], reference: f64, e: &mut [T]) {
        let lp = [x[3], x[4], x[5], x[6]];
        let lq = [x[10], x[11], x[12], x[13]];
        let mu = quat_mul(
            quat_mul(quat_conj(lp), lq),
            quat_conj(self.mu0.map(T::from_f64)),
        );
        let s = mu[1] * self.a_p[0] + mu[2] * self.a_p[1] + mu[3] * self.a_p[2];
        let raw = s.atan2(mu[0]) * 2.0;
        let k = Self::branch(raw.re(), reference - self.initial_angle);
        e[0] = raw + (2.0 * PI * k as f64 + self.initial_angle);
        let aq = rotate(&lq, self.a_q);
        let bp = rotate(&lp, self.b_p);
        let cp = rotate(&lp, self.c_p);
        e[1] = -dot(cp, aq);
        e[2] = dot(bp, aq);
        for i in 0..3 {
            e[3 + i] = x[7 + i] - x[i];
        }
    }
}

impl ElementModel for SpatialHinge {
    fn n_coords(&self) -> usize {
        14
    }
    fn n_defs(&self) -> usize {
        6
    }
    /// e1 on the branch nearest 0 (in (−π, π]); see the type's docs.
    fn deformations<T: Scalar>(&self, x: &[T], e: &mut [T]) {
        self.defs(x, 0.0, e)
    }
    /// e1 on the branch nearest `reference[0]`.
    fn deformations_near<T: Scalar>(&self, x: &[T], reference: &[T], e: &mut [T]) {
        self.defs(x, reference[0].re(), e)
    }
    /// As [`SpatialBeam`]'s, but the deformations are linear in the node
    /// positions (e1..e3 depend on λp, λq only, e4..e6 = x_q − x_p): the
    /// 36 hyper-dual passes of the λ pairs ([`ad_hessians_over`]), the other
    /// entries 0.
    fn second_derivatives(&self, x: &[f64], v: &[f64], dj: &mut [f64], hv: &mut [f64]) {
        const ROTATIONS: [usize; 8] = [3, 4, 5, 6, 10, 11, 12, 13];
        ad_hessians_over(self, x, &ROTATIONS, dj);
        velocity_second_from_hessians_over(dj, v, 14, 6, &ROTATIONS, hv);
    }
    // e1 [rad]; e2, e3 [-] (sines, rad for small values); e4..e6 [m]
    hinge_common!(3);
    /// e1 about the axis, given in node p's body frame (`a_p`).
    fn joint_rotation(&self) -> Option<(usize, [f64; 3])> {
        Some((0, self.a_p))
    }
}

// ------------------------------------------------------------ normalisation

/// The normalisation pseudo-element of one Euler node: coordinates λ (4),
/// one deformation e_n = ½(λᵀλ − 1) [-], always rigid; DD = λᵀ, D²D = I4
/// (analytic). Its multiplier σ_n is not zero in general (R is quadratic in
/// λ, so elastic λ-forces have a component along λ): it enters the tangent
/// and G0 as σ_n I4 on the λ block through `hessian_contract`. No
/// stiffness.
///
/// It also carries the node's rigid-body inertia `inertia` (a point inertia
/// tensor at the node, zero by default) as configuration-dependent inertia
/// through `inertia_force` / `inertia_energy` (every mass model), so a
/// point inertia needs no element of its own.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EulerNorm {
    pub inertia: NodeInertia,
}

impl ElementModel for EulerNorm {
    fn n_coords(&self) -> usize {
        4
    }
    fn n_defs(&self) -> usize {
        1
    }
    fn deformations<T: Scalar>(&self, x: &[T], e: &mut [T]) {
        e[0] = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3] - 1.0) * 0.5;
    }
    fn jacobian<T: Scalar>(&self, x: &[T], dd: &mut [T]) {
        dd[..4].copy_from_slice(&x[..4]);
    }
    fn hessian_contract<T: Scalar>(&self, _x: &[T], sigma: &[T], out: &mut [T]) {
        for a in 0..4 {
            for b in 0..4 {
                out[4 * a + b] = if a == b { sigma[0] } else { T::zero() };
            }
        }
    }
    fn directional_second<T: Scalar>(&self, _x: &[T], v: &[T], out: &mut [T]) {
        out[0] = v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3];
    }
    fn deformation_unit(&self, _local: usize) -> &'static str {
        "1"
    }
    fn stress_unit(&self, _local: usize) -> &'static str {
        "1"
    }
    fn validity_bound(&self, _local: usize) -> f64 {
        0.5
    }
    fn stiffness(&self, s: &mut [f64]) {
        s[0] = 0.0;
    }
    fn damping(&self, sd: &mut [f64]) {
        sd[0] = 0.0;
    }
    fn mass(&self, _model: MassModel, m: &mut [f64]) {
        m[..16].fill(0.0);
    }
    fn gravity_load(&self, _model: MassModel, _g: [f64; 3], f: &mut [f64]) {
        f[..4].fill(0.0);
    }
    /// The node's point inertia, if any, depends on λ.
    fn has_configuration_mass(&self, _model: MassModel) -> bool {
        !self.inertia.is_zero()
    }
    /// M_λλ λ̈ + h_λ of the node's `inertia` (any mass model).
    fn inertia_force<T: Scalar>(
        &self,
        _model: MassModel,
        _g: [f64; 3],
        x: &[T],
        v: &[T],
        a: &[T],
        f: &mut [T],
    ) -> bool {
        if self.inertia.is_zero() {
            return false;
        }
        self.inertia.force(&x[..4], &v[..4], &a[..4], &mut f[..4]);
        true
    }
    fn inertia_energy(&self, _model: MassModel, _g: [f64; 3], x: &[f64], v: &[f64]) -> (f64, f64) {
        (self.inertia.kinetic_energy(&x[..4], &v[..4]), 0.0)
    }
}
