//! Scalars the engine's generic routines run on: `f64`, the forward-mode
//! dual number [`Dual`] (one tangent direction, generic over its inner
//! scalar, so `Dual<Dual<f64>>` = [`HyperDual`] gives exact mixed second
//! derivatives) and the second-order directional [`Jet`], so that every
//! analytic routine written once also yields its exact first and second
//! derivatives.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// The arithmetic the element, kinematics and residual routines need.
///
/// Contract: `re()` is the value part; all operations are the usual real ones
/// on it. For [`Dual`], every operation also propagates the first-order
/// tangent exactly (chain rule).
pub trait Scalar:
    Copy
    + Debug
    + PartialEq
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// Minimum number of Newton corrections a kinematic solve must take even
    /// if the value part has already converged (1 for dual numbers: one
    /// correction from a converged value propagates the tangent exactly by the
    /// implicit function theorem).
    const MIN_NEWTON_STEPS: usize;
    fn from_f64(v: f64) -> Self;
    fn re(self) -> f64;
    fn sqrt(self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    /// The four-quadrant angle of (x, y) = (`x`, `self`) [rad], in (−π, π];
    /// derivative (x dy − y dx)/(x² + y²).
    fn atan2(self, x: Self) -> Self;
    fn zero() -> Self {
        Self::from_f64(0.0)
    }
}

impl Scalar for f64 {
    const MIN_NEWTON_STEPS: usize = 0;
    #[inline]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline]
    fn re(self) -> f64 {
        self
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
}

/// A forward-mode dual number `re + du·ε` with ε² = 0, over an inner scalar
/// `T` (default `f64`).
///
/// Contract: every operation propagates the first-order tangent `du` exactly
/// (chain rule) on top of the inner scalar's own arithmetic. Nesting gives
/// higher derivatives: in the hyper-dual [`HyperDual`] = `Dual<Dual<T>>`,
/// seeded as `Dual::new(Dual::new(x, δ_j), Dual::new(δ_i, 0))`, the part
/// `du.du` of a result f is the exact mixed second derivative ∂²f/∂x_i∂x_j,
/// `re.du` is ∂f/∂x_j and `du.re` is ∂f/∂x_i (no truncation, no step size).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Dual<T = f64> {
    pub re: T,
    pub du: T,
}

/// The hyper-dual number `Dual<Dual<T>>` (mixed second derivatives, see
/// [`Dual`]).
pub type HyperDual<T = f64> = Dual<Dual<T>>;

impl<T> Dual<T> {
    pub const fn new(re: T, du: T) -> Self {
        Dual { re, du }
    }
}

impl<T: Scalar> Dual<T> {
    /// A constant (zero tangent).
    pub fn constant(re: T) -> Self {
        Dual { re, du: T::zero() }
    }
}

impl<T: Scalar> Scalar for Dual<T> {
    const MIN_NEWTON_STEPS: usize = 1;
    #[inline]
    fn from_f64(v: f64) -> Self {
        Dual::constant(T::from_f64(v))
    }
    #[inline]
    fn re(self) -> f64 {
        self.re.re()
    }
    #[inline]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        let du = if s.re() > 0.0 {
            self.du / (s * 2.0)
        } else {
            T::zero()
        };
        Dual::new(s, du)
    }
    #[inline]
    fn sin(self) -> Self {
        Dual::new(self.re.sin(), self.du * self.re.cos())
    }
    #[inline]
    fn cos(self) -> Self {
        Dual::new(self.re.cos(), -(self.du * self.re.sin()))
    }
    fn atan2(self, x: Self) -> Self {
        let r2 = x.re * x.re + self.re * self.re;
        Dual::new(self.re.atan2(x.re), (x.re * self.du - self.re * x.du) / r2)
    }
}

impl<T: Scalar> Add for Dual<T> {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Dual::new(self.re + o.re, self.du + o.du)
    }
}
impl<T: Scalar> Sub for Dual<T> {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        Dual::new(self.re - o.re, self.du - o.du)
    }
}
impl<T: Scalar> Mul for Dual<T> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        Dual::new(self.re * o.re, self.du * o.re + self.re * o.du)
    }
}
impl<T: Scalar> Div for Dual<T> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let r = self.re / o.re;
        Dual::new(r, (self.du - r * o.du) / o.re)
    }
}
impl<T: Scalar> Neg for Dual<T> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Dual::new(-self.re, -self.du)
    }
}
impl<T: Scalar> AddAssign for Dual<T> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<T: Scalar> SubAssign for Dual<T> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}
impl<T: Scalar> MulAssign for Dual<T> {
    #[inline]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}
impl<T: Scalar> Add<f64> for Dual<T> {
    type Output = Self;
    #[inline]
    fn add(self, o: f64) -> Self {
        Dual::new(self.re + o, self.du)
    }
}
impl<T: Scalar> Sub<f64> for Dual<T> {
    type Output = Self;
    #[inline]
    fn sub(self, o: f64) -> Self {
        Dual::new(self.re - o, self.du)
    }
}
impl<T: Scalar> Mul<f64> for Dual<T> {
    type Output = Self;
    #[inline]
    fn mul(self, o: f64) -> Self {
        Dual::new(self.re * o, self.du * o)
    }
}
impl<T: Scalar> Div<f64> for Dual<T> {
    type Output = Self;
    #[inline]
    fn div(self, o: f64) -> Self {
        Dual::new(self.re / o, self.du / o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dual_chain_rule_matches_analytic_derivative() {
        // f(x) = sin(x) * sqrt(x) / (1 + x²), f'(x) by hand at x = 0.7
        let x = 0.7f64;
        let d = Dual::new(x, 1.0);
        let f = d.sin() * d.sqrt() / (d * d + 1.0);
        let g = x.sin() * x.sqrt();
        let dg = x.cos() * x.sqrt() + x.sin() / (2.0 * x.sqrt());
        let h = 1.0 + x * x;
        let expect = (dg * h - g * 2.0 * x) / (h * h);
        assert!((f.re - g / h).abs() < 1e-15);
        assert!((f.du - expect).abs() < 1e-14);
    }
}

/// A second-order Taylor jet along one direction s: f(s) ≈ v + d1 s + d2 s²/2,
/// over an inner scalar T (so jets of dual numbers work). Used for the
/// convective terms vᵀ D²r v of configuration-dependent mass.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Jet<T> {
    pub v: T,
    pub d1: T,
    pub d2: T,
}

impl<T: Scalar> Jet<T> {
    pub fn new(v: T, d1: T, d2: T) -> Self {
        Jet { v, d1, d2 }
    }
}

impl<T: Scalar> Scalar for Jet<T> {
    const MIN_NEWTON_STEPS: usize = T::MIN_NEWTON_STEPS;
    fn from_f64(v: f64) -> Self {
        Jet::new(T::from_f64(v), T::zero(), T::zero())
    }
    fn re(self) -> f64 {
        self.v.re()
    }
    fn sqrt(self) -> Self {
        let s = self.v.sqrt();
        let d1 = self.d1 / (s * 2.0);
        Jet::new(s, d1, (self.d2 - d1 * d1 * 2.0) / (s * 2.0))
    }
    fn sin(self) -> Self {
        let (s, c) = (self.v.sin(), self.v.cos());
        Jet::new(s, c * self.d1, c * self.d2 - s * self.d1 * self.d1)
    }
    fn cos(self) -> Self {
        let (s, c) = (self.v.sin(), self.v.cos());
        Jet::new(c, -(s * self.d1), -(s * self.d2) - c * self.d1 * self.d1)
    }
    /// φ' = (x y' − y x')/r², φ'' = (x y'' − y x'')/r² − φ' (2 x x' + 2 y y')/r².
    fn atan2(self, x: Self) -> Self {
        let y = self;
        let r2 = x.v * x.v + y.v * y.v;
        let n1 = x.v * y.d1 - y.v * x.d1;
        let d1 = n1 / r2;
        let dr2 = (x.v * x.d1 + y.v * y.d1) * 2.0;
        let d2 = (x.v * y.d2 - y.v * x.d2) / r2 - d1 * dr2 / r2;
        Jet::new(y.v.atan2(x.v), d1, d2)
    }
}

impl<T: Scalar> Add for Jet<T> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Jet::new(self.v + o.v, self.d1 + o.d1, self.d2 + o.d2)
    }
}
impl<T: Scalar> Sub for Jet<T> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Jet::new(self.v - o.v, self.d1 - o.d1, self.d2 - o.d2)
    }
}
impl<T: Scalar> Mul for Jet<T> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        Jet::new(
            self.v * o.v,
            self.d1 * o.v + self.v * o.d1,
            self.d2 * o.v + self.d1 * o.d1 * 2.0 + self.v * o.d2,
        )
    }
}
impl<T: Scalar> Div for Jet<T> {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        let q = self.v / o.v;
        let d1 = (self.d1 - q * o.d1) / o.v;
        let d2 = (self.d2 - d1 * o.d1 * 2.0 - q * o.d2) / o.v;
        Jet::new(q, d1, d2)
    }
}
impl<T: Scalar> Neg for Jet<T> {
    type Output = Self;
    fn neg(self) -> Self {
        Jet::new(-self.v, -self.d1, -self.d2)
    }
}
impl<T: Scalar> AddAssign for Jet<T> {
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<T: Scalar> SubAssign for Jet<T> {
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}
impl<T: Scalar> MulAssign for Jet<T> {
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}
impl<T: Scalar> Add<f64> for Jet<T> {
    type Output = Self;
    fn add(self, o: f64) -> Self {
        Jet::new(self.v + o, self.d1, self.d2)
    }
}
impl<T: Scalar> Sub<f64> for Jet<T> {
    type Output = Self;
    fn sub(self, o: f64) -> Self {
        Jet::new(self.v - o, self.d1, self.d2)
    }
}
impl<T: Scalar> Mul<f64> for Jet<T> {
    type Output = Self;
    fn mul(self, o: f64) -> Self {
        Jet::new(self.v * o, self.d1 * o, self.d2 * o)
    }
}
impl<T: Scalar> Div<f64> for Jet<T> {
    type Output = Self;
    fn div(self, o: f64) -> Self {
        Jet::new(self.v / o, self.d1 / o, self.d2 / o)
    }
}

#[cfg(test)]
mod jet_tests {
    use super::*;

    #[test]
    fn jet_second_derivative_matches_analytic() {
        // f(s) = sqrt(1 + s) · sin(2s) / (3 + s), at s = 0.4 along direction 1
        let s0 = 0.4f64;
        let j = Jet::new(s0, 1.0, 0.0);
        let f = (j + 1.0).sqrt() * (j * 2.0).sin() / (j + 3.0);
        let g = |s: f64| (1.0 + s).sqrt() * (2.0 * s).sin() / (3.0 + s);
        let h = 1e-4;
        let d1 = (g(s0 + h) - g(s0 - h)) / (2.0 * h);
        let d2 = (g(s0 + h) - 2.0 * g(s0) + g(s0 - h)) / (h * h);
        assert!((f.v - g(s0)).abs() < 1e-15);
        assert!((f.d1 - d1).abs() < 1e-8);
        assert!((f.d2 - d2).abs() < 1e-6, "{} vs {d2}", f.d2);
    }

    #[test]
    fn jet_atan2_matches_finite_differences_in_every_quadrant() {
        for &(x0, y0) in &[(0.7, 0.3), (-0.4, 0.9), (-0.8, -0.2), (0.3, -1.1)] {
            let g = |s: f64| (y0 + 0.5 * s + 0.2 * s * s).atan2(x0 - 0.3 * s + 0.1 * s * s);
            let js = Jet::new(0.0, 1.0, 0.0);
            let f = (js * 0.5 + js * js * 0.2 + y0).atan2(js * -0.3 + js * js * 0.1 + x0);
            let h = 1e-4;
            let d1 = (g(h) - g(-h)) / (2.0 * h);
            let d2 = (g(h) - 2.0 * g(0.0) + g(-h)) / (h * h);
            assert!((f.v - g(0.0)).abs() < 1e-15);
            assert!((f.d1 - d1).abs() < 1e-8, "{} vs {d1}", f.d1);
            assert!((f.d2 - d2).abs() < 1e-6, "{} vs {d2}", f.d2);
            let dd = Dual::new(y0, 0.5).atan2(Dual::new(x0, -0.3));
            assert!((dd.du - d1).abs() < 1e-8);
        }
    }
}

#[cfg(test)]
mod hyper_dual_tests {
    use super::*;

    /// f(x, y) = atan2(y sin x, √(x² + y)) · x / (1 + y²), generic.
    fn f<T: Scalar>(x: T, y: T) -> T {
        (y * x.sin()).atan2((x * x + y).sqrt()) * x / (y * y + 1.0)
    }

    #[test]
    fn hyper_dual_mixed_second_derivative_matches_central_differences() {
        let (x0, y0) = (0.7, 1.3);
        let fx = |x: f64, y: f64| f(x, y);
        let h = 1e-4;
        let fxy = (fx(x0 + h, y0 + h) - fx(x0 + h, y0 - h) - fx(x0 - h, y0 + h)
            + fx(x0 - h, y0 - h))
            / (4.0 * h * h);
        let fxx = (fx(x0 + h, y0) - 2.0 * fx(x0, y0) + fx(x0 - h, y0)) / (h * h);
        let dfx = (fx(x0 + h, y0) - fx(x0 - h, y0)) / (2.0 * h);
        let dfy = (fx(x0, y0 + h) - fx(x0, y0 - h)) / (2.0 * h);
        // outer tangent along x, inner along y
        let hx: HyperDual = Dual::new(Dual::new(x0, 0.0), Dual::new(1.0, 0.0));
        let hy: HyperDual = Dual::new(Dual::new(y0, 1.0), Dual::new(0.0, 0.0));
        let r = f(hx, hy);
        assert!((r.re.re - fx(x0, y0)).abs() < 1e-15);
        assert!((r.du.re - dfx).abs() < 1e-8);
        assert!((r.re.du - dfy).abs() < 1e-8);
        assert!((r.du.du - fxy).abs() < 1e-6, "{} vs {fxy}", r.du.du);
        // both tangents along x: ∂²f/∂x²
        let hxx: HyperDual = Dual::new(Dual::new(x0, 1.0), Dual::new(1.0, 0.0));
        let hy0: HyperDual = Dual::constant(Dual::constant(y0));
        let r = f(hxx, hy0);
        assert!((r.du.du - fxx).abs() < 1e-6, "{} vs {fxx}", r.du.du);
        // a jet over dual numbers agrees (d2 along x, tangent along y)
        let jx = Jet::new(Dual::new(x0, 0.0), Dual::new(1.0, 0.0), Dual::constant(0.0));
        let jy = Jet::new(Dual::new(y0, 1.0), Dual::constant(0.0), Dual::constant(0.0));
        let rj = f(jx, jy);
        assert!((rj.d2.re - fxx).abs() < 1e-6);
        assert!((rj.d1.du - fxy).abs() < 1e-6);
    }
}
