//! Prescribed trajectories e(t) of joints: value, rate and acceleration.
//!
//! Every trajectory is a [`Trajectory`] (variants as data) and returns
//! `[e, ė, ë]` from [`Trajectory::eval`]; units are those of the joint
//! coordinate (rad for a hinge, m for a slider) and seconds. All profiles are
//! C² where they are meant to drive a second-order model (ë exists and is
//! continuous) except the constant-acceleration trapezoid, whose ë jumps at
//! the phase boundaries (by design: it is the textbook profile).
//!
//! Evaluation never allocates; the table is read and its spline built once.

use std::f64::consts::PI;
use std::fmt;
use std::path::{Path, PathBuf};

/// The spin-up manoeuvre of Kane, Ryan & Banerjee (slides 7–10):
/// e(t) = Ω/T (t²/2 + T²/(4π²)(cos 2πt/T − 1)) for 0 ≤ t ≤ T and
/// e(t) = Ω(t − T/2) after; e = 0 before t = 0.
///
/// The rate rises smoothly from 0 to Ω with ë = Ω/T (1 − cos 2πt/T), which is
/// zero at both ends, so e, ė and ë are continuous everywhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpinUp {
    /// Final rate Ω [rad/s].
    pub omega: f64,
    /// Spin-up time T [s], > 0.
    pub t_ramp: f64,
}

impl SpinUp {
    /// `[e, ė, ë]` at time `t` [s].
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let (w, tt) = (self.omega, self.t_ramp);
        if t <= 0.0 {
            [0.0, 0.0, 0.0]
        } else if t <= tt {
            let k = 2.0 * PI / tt;
            let (s, c) = (k * t).sin_cos();
            [
                w / tt * (0.5 * t * t + (c - 1.0) / (k * k)),
                w / tt * (t - s / k),
                w / tt * (1.0 - c),
            ]
        } else {
            [w * (t - 0.5 * tt), w, 0.0]
        }
    }
}

/// Quintic rest-to-rest point-to-point motion from `e0` at `t0` to `e1` at
/// `t1`: e = e0 + (e1 − e0)(10s³ − 15s⁴ + 6s⁵), s = (t − t0)/(t1 − t0);
/// constant outside [t0, t1]. ė and ë vanish at both ends, so the profile is C².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    pub e0: f64,
    pub e1: f64,
    /// Start time [s].
    pub t0: f64,
    /// End time [s], > t0.
    pub t1: f64,
}

impl Quintic {
    /// `[e, ė, ë]` at time `t` [s].
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let d = self.t1 - self.t0;
        if t <= self.t0 {
            return [self.e0, 0.0, 0.0];
        }
        if t >= self.t1 {
            return [self.e1, 0.0, 0.0];
        }
        let s = (t - self.t0) / d;
        let de = self.e1 - self.e0;
        let s2 = s * s;
        let s3 = s2 * s;
        [
            self.e0 + de * s3 * (10.0 - 15.0 * s + 6.0 * s2),
            de / d * 30.0 * s2 * (1.0 - 2.0 * s + s2),
            de / (d * d) * 60.0 * s * (1.0 - 3.0 * s + 2.0 * s2),
        ]
    }
}

/// Shape of the acceleration in the accelerate/decelerate phases of a
/// [`Trapezoid`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccelShape {
    /// Constant acceleration: ë jumps at the phase boundaries.
    Constant,
    /// ë ∝ 1 − cos(2πτ), τ the phase fraction: ë is continuous (zero at the
    /// boundaries), the peak acceleration is twice the constant case's.
    Smooth,
}

/// Accelerate–cruise–decelerate ("trapezoidal velocity") point-to-point
/// motion from `e0` to `e1`, starting at `t0`: acceleration during
/// [t0, t0 + t_acc], cruise at constant rate V, deceleration during the last
/// `t_dec` of `duration`; at rest (constant) outside.
/// Slide 15 uses t_acc = t_dec = 0.2 s, duration = 1 s.
///
/// Both shapes cover the distance V·t_acc/2 while accelerating, so
/// V = 2(e1 − e0)/(2·duration − t_acc − t_dec).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    pub e0: f64,
    pub e1: f64,
    /// Start time [s].
    pub t0: f64,
    /// Length of the acceleration phase [s], > 0.
    pub t_acc: f64,
    /// Length of the deceleration phase [s], > 0.
    pub t_dec: f64,
    /// Total time of the motion [s], ≥ t_acc + t_dec.
    pub duration: f64,
    pub shape: AccelShape,
}

impl Trapezoid {
    /// Cruise rate V [unit/s].
    pub fn cruise_rate(&self) -> f64 {
        2.0 * (self.e1 - self.e0) / (2.0 * self.duration - self.t_acc - self.t_dec)
    }

    /// Phase integral over a phase of length `ta` at fraction `tau` ∈ [0, 1]
    /// of a unit-mean acceleration shape: (∬shape, ∫shape, shape), scaled so
    /// that the full phase reaches rate 1 and distance `ta`/2.
    fn phase(&self, ta: f64, tau: f64) -> [f64; 3] {
        match self.shape {
            AccelShape::Constant => [0.5 * ta * tau * tau, tau, 1.0 / ta],
            AccelShape::Smooth => {
                let k = 2.0 * PI;
                let (s, c) = (k * tau).sin_cos();
                [
                    ta * (0.5 * tau * tau + (c - 1.0) / (k * k)),
                    tau - s / k,
                    (1.0 - c) / ta,
                ]
            }
        }
    }

    /// `[e, ė, ë]` at time `t` [s].
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let v = self.cruise_rate();
        let tau = t - self.t0;
        if tau <= 0.0 {
            return [self.e0, 0.0, 0.0];
        }
        if tau >= self.duration {
            return [self.e1, 0.0, 0.0];
        }
        let (ta, td) = (self.t_acc, self.t_dec);
        if tau < ta {
            let [p, r, a] = self.phase(ta, tau / ta);
            [self.e0 + v * p, v * r, v * a]
        } else if tau <= self.duration - td {
            [self.e0 + v * (0.5 * ta + (tau - ta)), v, 0.0]
        } else {
            // Mirror image of an acceleration phase, measured back from the end.
            let back = self.duration - tau;
            let [p, r, a] = self.phase(td, back / td);
            [self.e1 - v * p, v * r, -v * a]
        }
    }
}

/// An error reading a trajectory table: file, line (1-based) and message.
#[derive(Debug, Clone, PartialEq)]
pub struct TableError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for TableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for TableError {}

/// A tabulated trajectory (t_i, e_i) interpolated by a not-a-knot cubic
/// spline: C² inside the table, exact for cubic polynomials, error O(h⁴) in e
/// for smooth data. Outside [t_0, t_n] it continues linearly with the end rate
/// (e and ė continuous, ë = 0): a table that starts and ends at rest holds its
/// end values.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    t: Vec<f64>,
    e: Vec<f64>,
    /// Second derivatives of the spline at the knots.
    m: Vec<f64>,
}

impl Table {
    /// Build the spline through `(t, e)`; `t` strictly increasing, ≥ 2 points,
    /// all finite. Two points give a line, three a parabola.
    pub fn new(t: Vec<f64>, e: Vec<f64>) -> Result<Table, String> {
        if t.len() != e.len() {
            return Err(format!("{} times but {} values", t.len(), e.len()));
        }
        if t.len() < 2 {
            return Err(format!("a table needs at least 2 rows, found {}", t.len()));
        }
        if let Some(i) = t.iter().chain(e.iter()).position(|v| !v.is_finite()) {
            return Err(format!("non-finite entry (value {} of the table)", i + 1));
        }
        for (i, w) in t.windows(2).enumerate() {
            if w[1] <= w[0] {
                return Err(format!(
                    "times must increase strictly: row {} has t = {} after t = {}",
                    i + 2,
                    w[1],
                    w[0]
                ));
            }
        }
        let m = not_a_knot_second_derivatives(&t, &e);
        Ok(Table { t, e, m })
    }

    /// Read a CSV file with columns `t, e` (comma, semicolon or whitespace
    /// separated); an optional first header line that is not numeric is
    /// skipped, as are blank lines and lines starting with `#`.
    pub fn from_csv(path: &Path) -> Result<Table, TableError> {
        let text = std::fs::read_to_string(path).map_err(|e| TableError {
            file: path.to_path_buf(),
            line: None,
            message: format!("cannot read trajectory table: {e}"),
        })?;
        Table::from_csv_text(path, &text)
    }

    /// Parse CSV text claimed to come from `path` (see [`Table::from_csv`]).
    pub fn from_csv_text(path: &Path, text: &str) -> Result<Table, TableError> {
        let err = |line: Option<usize>, message: String| TableError {
            file: path.to_path_buf(),
            line,
            message,
        };
        let (mut t, mut e) = (Vec::new(), Vec::new());
        let mut rows = Vec::new();
        let mut seen_data = false;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cells: Vec<&str> = line
                .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
                .filter(|s| !s.is_empty())
                .collect();
            let nums: Vec<Option<f64>> = cells.iter().map(|c| c.parse::<f64>().ok()).collect();
            if !seen_data && nums.iter().all(Option::is_none) {
                // Header line (e.g. `t, e`): skipped.
                seen_data = true;
                continue;
            }
            seen_data = true;
            if cells.len() != 2 {
                return Err(err(
                    Some(i + 1),
                    format!("expected 2 columns (t, e), found {}", cells.len()),
                ));
            }
            for (k, (c, n)) in cells.iter().zip(&nums).enumerate() {
                if n.is_none() {
                    let col = if k == 0 { "t" } else { "e" };
                    return Err(err(
                        Some(i + 1),
                        format!("column `{col}`: `{c}` is not a number"),
                    ));
                }
            }
            t.push(nums[0].unwrap_or(f64::NAN));
            e.push(nums[1].unwrap_or(f64::NAN));
            rows.push(i + 1);
        }
        for k in 0..t.len() {
            if !t[k].is_finite() || !e[k].is_finite() {
                return Err(err(Some(rows[k]), "non-finite entry".to_string()));
            }
            if k > 0 && t[k] <= t[k - 1] {
                return Err(err(
                    Some(rows[k]),
                    format!(
                        "times must increase strictly: t = {} after t = {}",
                        t[k],
                        t[k - 1]
                    ),
                ));
            }
        }
        Table::new(t, e).map_err(|m| err(None, m))
    }

    /// First and last time of the table [s].
    pub fn span(&self) -> (f64, f64) {
        (self.t[0], self.t[self.t.len() - 1])
    }

    /// Value, rate and acceleration of the spline on interval `i` at `t`.
    fn on_interval(&self, i: usize, t: f64) -> [f64; 3] {
        let h = self.t[i + 1] - self.t[i];
        let a = self.t[i + 1] - t;
        let b = t - self.t[i];
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let c0 = self.e[i] / h - m0 * h / 6.0;
        let c1 = self.e[i + 1] / h - m1 * h / 6.0;
        [
            m0 * a * a * a / (6.0 * h) + m1 * b * b * b / (6.0 * h) + c0 * a + c1 * b,
            -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - c0 + c1,
            (m0 * a + m1 * b) / h,
        ]
    }

    /// `[e, ė, ë]` at time `t` [s].
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let n = self.t.len();
        let (first, last) = self.span();
        if t < first {
            let [e, r, _] = self.on_interval(0, first);
            return [e + r * (t - first), r, 0.0];
        }
        if t > last {
            let [e, r, _] = self.on_interval(n - 2, last);
            return [e + r * (t - last), r, 0.0];
        }
        // First knot strictly greater than t, minus one.
        let i = self.t.partition_point(|&ti| ti <= t).clamp(1, n - 1) - 1;
        self.on_interval(i, t)
    }
}

/// Knot second derivatives of the not-a-knot cubic spline through (t, y),
/// t strictly increasing, n ≥ 2 (n = 2: line, n = 3: parabola).
fn not_a_knot_second_derivatives(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    if n == 2 {
        return vec![0.0; 2];
    }
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let d: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    if n == 3 {
        let c = 2.0 * (d[1] - d[0]) / (h[0] + h[1]);
        return vec![c; 3];
    }
    // Unknowns M_1 .. M_{n-2}; rows i = 1 .. n-2 of
    // h_{i-1} M_{i-1} + 2(h_{i-1} + h_i) M_i + h_i M_{i+1} = 6(d_i − d_{i-1}),
    // with M_0 and M_{n-1} eliminated by the not-a-knot conditions
    // (M_1 − M_0)/h_0 = (M_2 − M_1)/h_1 and its mirror at the end.
    let k = n - 2;
    let mut sub = vec![0.0; k];
    let mut diag = vec![0.0; k];
    let mut sup = vec![0.0; k];
    let mut rhs = vec![0.0; k];
    for r in 0..k {
        let i = r + 1;
        sub[r] = h[i - 1];
        diag[r] = 2.0 * (h[i - 1] + h[i]);
        sup[r] = h[i];
        rhs[r] = 6.0 * (d[i] - d[i - 1]);
    }
    // M_0 = (1 + h0/h1) M_1 − (h0/h1) M_2
    let q0 = h[0] / h[1];
    diag[0] += h[0] * (1.0 + q0);
    sup[0] -= h[0] * q0;
    // M_{n-1} = (1 + h_{n-2}/h_{n-3}) M_{n-2} − (h_{n-2}/h_{n-3}) M_{n-3}
    let q1 = h[n - 2] / h[n - 3];
    diag[k - 1] += h[n - 2] * (1.0 + q1);
    sub[k - 1] -= h[n - 2] * q1;
    // Thomas algorithm (the modified system stays diagonally dominant).
    // n ≥ 4 here, so k ≥ 2.
    let mut inner = vec![0.0; k];
    for r in 1..k {
        let w = sub[r] / diag[r - 1];
        diag[r] -= w * sup[r - 1];
        rhs[r] -= w * rhs[r - 1];
    }
    inner[k - 1] = rhs[k - 1] / diag[k - 1];
    for r in (0..k - 1).rev() {
        inner[r] = (rhs[r] - sup[r] * inner[r + 1]) / diag[r];
    }
    let mut m = vec![0.0; n];
    m[1..n - 1].copy_from_slice(&inner);
    m[0] = (1.0 + q0) * m[1] - q0 * m[2];
    m[n - 1] = (1.0 + q1) * m[n - 2] - q1 * m[n - 3];
    m
}

/// Which joint angle of a two-link elbow arm a [`LineIk`] motion gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IkAngle {
    /// Base yaw about +z [rad]: atan2(y, x) of the tip, counter-clockwise positive.
    Yaw,
    /// Elevation of the upper arm above the horizontal plane [rad].
    Elevation,
    /// Elbow angle of the forearm from the upper arm's direction [rad],
    /// positive raising the forearm (negative for the elbow-up posture).
    Elbow,
}

/// A joint angle of a spatial two-link elbow-up arm with equal links of
/// length `link` whose tip moves on the straight line from `from` to `to`
/// (global frame, z up, base joint at the origin), with the arc length s(t)
/// given by `path` (a [`Trapezoid`] from 0 to |to − from|).
///
/// Inverse kinematics, with p the tip, r = |(p_x, p_y)|, d = |p| and
/// c = d/(2L): yaw = atan2(p_y, p_x); elevation = atan2(p_z, r) +
/// atan2(√(1 − c²), c); elbow = −2 atan2(√(1 − c²), c) (for p_z = 0 this is
/// −2·elevation). Rates and accelerations are exact: the angle is evaluated on
/// a second-order [`Jet`](super::scalar::Jet) in time along p(t), ṗ = u ṡ,
/// p̈ = u s̈ (u the unit direction of the line).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineIk {
    /// Start point A [m].
    pub from: [f64; 3],
    /// End point B [m].
    pub to: [f64; 3],
    /// Length of each of the two links L [m].
    pub link: f64,
    pub angle: IkAngle,
    /// Arc length s(t) [m] from 0 to |B − A|.
    pub path: Trapezoid,
}

impl LineIk {
    /// Where the tip is at arc length `s` must be reachable: 0 < d < 2L and
    /// off the vertical axis (r > 0). Checks the whole segment; returns the
    /// first offending point.
    pub fn check_reachable(&self) -> Result<(), String> {
        let n = 200;
        let len = self.length();
        for k in 0..=n {
            let s = len * k as f64 / n as f64;
            let p = self.point(s);
            let r = p[0].hypot(p[1]);
            let d = (r * r + p[2] * p[2]).sqrt();
            if !(d < 2.0 * self.link && r > 1e-9) {
                return Err(format!(
                    "the tip path reaches ({:.4}, {:.4}, {:.4}) m, which a two-link arm of link \
                     length {} m cannot reach off the base axis (expected 0 < |p| < 2L and p \
                     not on the z axis)",
                    p[0], p[1], p[2], self.link
                ));
            }
        }
        Ok(())
    }

    /// |B − A| [m].
    pub fn length(&self) -> f64 {
        let d = [0, 1, 2].map(|i| self.to[i] - self.from[i]);
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }

    fn point(&self, s: f64) -> [f64; 3] {
        let len = self.length();
        [0, 1, 2].map(|i| self.from[i] + (self.to[i] - self.from[i]) * s / len)
    }

    /// `[e, ė, ë]` at time `t` [s].
    pub fn eval(&self, t: f64) -> [f64; 3] {
        use super::scalar::{Jet, Scalar};
        let [s, sd, sdd] = self.path.eval(t);
        let len = self.length();
        let p = self.point(s);
        let u = [0, 1, 2].map(|i| (self.to[i] - self.from[i]) / len);
        let [x, y, z] = [0, 1, 2].map(|i| Jet::new(p[i], u[i] * sd, u[i] * sdd));
        let r = (x * x + y * y).sqrt();
        let c = (r * r + z * z).sqrt() / (2.0 * self.link);
        let half = (-(c * c) + 1.0).sqrt().atan2(c);
        let a = match self.angle {
            IkAngle::Yaw => y.atan2(x),
            IkAngle::Elevation => z.atan2(r) + half,
            IkAngle::Elbow => -(half * 2.0),
        };
        [a.v, a.d1, a.d2]
    }
}

/// A prescribed trajectory: the variants as data.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    SpinUp(SpinUp),
    Quintic(Quintic),
    Trapezoid(Trapezoid),
    Table(Table),
    LineIk(LineIk),
}

impl Trajectory {
    /// `[e, ė, ë]` at time `t` [s].
    pub fn eval(&self, t: f64) -> [f64; 3] {
        match self {
            Trajectory::SpinUp(p) => p.eval(t),
            Trajectory::Quintic(p) => p.eval(t),
            Trajectory::Trapezoid(p) => p.eval(t),
            Trajectory::Table(p) => p.eval(t),
            Trajectory::LineIk(p) => p.eval(t),
        }
    }

    /// The time [s] from which the motion is at rest for good (e constant,
    /// ė = ë = 0 for every later t), if there is one: the end of a `poly`
    /// or `trapezoid` motion and of the path of a `line` motion; −∞ for a spin-up to Ω = 0; the end of a table
    /// whose spline ends with zero rate exactly (it continues linearly).
    pub fn rest_time(&self) -> Option<f64> {
        match self {
            Trajectory::SpinUp(p) => (p.omega == 0.0).then_some(f64::NEG_INFINITY),
            Trajectory::Quintic(p) => Some(p.t1),
            Trajectory::Trapezoid(p) => Some(p.t0 + p.duration),
            Trajectory::LineIk(p) => Some(p.path.t0 + p.path.duration),
            Trajectory::Table(p) => {
                let last = p.span().1;
                (p.eval(last)[1] == 0.0).then_some(last)
            }
        }
    }
}

impl super::model::Motion for Trajectory {
    fn eval(&self, t: f64) -> [f64; 3] {
        Trajectory::eval(self, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of e and ė against ė and ë at `t`.
    fn check_derivatives(f: &dyn Fn(f64) -> [f64; 3], t: f64, scale: f64) {
        let h = 1e-5;
        let [_, r, a] = f(t);
        let (p, m) = (f(t + h), f(t - h));
        let fd_r = (p[0] - m[0]) / (2.0 * h);
        let fd_a = (p[1] - m[1]) / (2.0 * h);
        assert!(
            (fd_r - r).abs() < 1e-6 * scale,
            "rate at t={t}: fd {fd_r} vs {r}"
        );
        assert!(
            (fd_a - a).abs() < 1e-6 * scale,
            "accel at t={t}: fd {fd_a} vs {a}"
        );
    }

    #[test]
    fn spinup_derivatives_match_finite_differences() {
        let s = SpinUp {
            omega: 6.0,
            t_ramp: 15.0,
        };
        for k in 1..60 {
            let t = 0.37 * k as f64;
            check_derivatives(&|t| s.eval(t), t, 10.0);
        }
    }

    #[test]
    fn spinup_matches_the_aerobeams_closed_form() {
        // θ(t) = 6/15 (t²/2 + (15/(2π))² (cos(2πt/15) − 1)), θ̇ = 2t/5 − (3/π) sin(2πt/15), 6t − 45 after.
        let s = SpinUp {
            omega: 6.0,
            t_ramp: 15.0,
        };
        for &t in &[0.5, 3.0, 6.75, 11.0, 14.9] {
            let th = 6.0 / 15.0
                * (t * t / 2.0 + (15.0 / (2.0 * PI)).powi(2) * ((2.0 * PI * t / 15.0).cos() - 1.0));
            let thd = 2.0 * t / 5.0 - 3.0 / PI * (2.0 * PI * t / 15.0).sin();
            let [e, r, _] = s.eval(t);
            assert!((e - th).abs() < 1e-12 && (r - thd).abs() < 1e-12);
        }
        let [e, r, a] = s.eval(20.0);
        assert_eq!([e, r, a], [6.0 * 20.0 - 45.0, 6.0, 0.0]);
    }

    #[test]
    fn spinup_is_continuous_in_value_rate_and_acceleration_at_the_end_of_the_ramp() {
        let s = SpinUp {
            omega: 6.0,
            t_ramp: 15.0,
        };
        let (l, r) = (s.eval(15.0 - 1e-9), s.eval(15.0 + 1e-9));
        for k in 0..3 {
            assert!(
                (l[k] - r[k]).abs() < 1e-7,
                "component {k}: {} vs {}",
                l[k],
                r[k]
            );
        }
        let (l, r) = (s.eval(-1e-9), s.eval(1e-9));
        for k in 0..3 {
            assert!((l[k] - r[k]).abs() < 1e-7);
        }
    }

    #[test]
    fn quintic_reaches_its_end_at_rest_and_matches_finite_differences() {
        let q = Quintic {
            e0: 0.3,
            e1: -1.2,
            t0: 0.5,
            t1: 2.0,
        };
        assert_eq!(q.eval(0.5), [0.3, 0.0, 0.0]);
        let end = q.eval(2.0 - 1e-12);
        assert!((end[0] + 1.2).abs() < 1e-9 && end[1].abs() < 1e-9 && end[2].abs() < 1e-6);
        // Midpoint: half way, peak rate 15/8 Δe/Δt, zero acceleration.
        let mid = q.eval(1.25);
        assert!((mid[0] - (-0.45)).abs() < 1e-12);
        assert!((mid[1] - 15.0 / 8.0 * (-1.5) / 1.5).abs() < 1e-12);
        assert!(mid[2].abs() < 1e-12);
        for k in 1..30 {
            check_derivatives(&|t| q.eval(t), 0.5 + 0.05 * k as f64, 10.0);
        }
    }

    fn slide15(shape: AccelShape) -> Trapezoid {
        Trapezoid {
            e0: 0.0,
            e1: 1.0,
            t0: 0.0,
            t_acc: 0.2,
            t_dec: 0.2,
            duration: 1.0,
            shape,
        }
    }

    #[test]
    fn trapezoid_cruises_at_the_rate_that_covers_the_distance() {
        for shape in [AccelShape::Constant, AccelShape::Smooth] {
            let p = slide15(shape);
            // Distance 1 over 0.8 s of effective time: V = 1.25.
            assert!((p.cruise_rate() - 1.25).abs() < 1e-12);
            let c = p.eval(0.5);
            assert!((c[1] - 1.25).abs() < 1e-12 && c[2] == 0.0);
            assert!((c[0] - (0.5 * 0.2 * 1.25 + 0.3 * 1.25)).abs() < 1e-12);
            // Integrate the rate numerically (Simpson): the distance is e1 − e0.
            let n = 2000;
            let h = 1.0 / n as f64;
            let mut s = 0.0;
            for i in 0..=n {
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                s += w * p.eval(i as f64 * h)[1];
            }
            assert!(
                (s * h / 3.0 - 1.0).abs() < 1e-6,
                "{shape:?}: ∫ė = {}",
                s * h / 3.0
            );
            assert_eq!(p.eval(1.0), [1.0, 0.0, 0.0]);
        }
    }

    #[test]
    fn trapezoid_derivatives_match_finite_differences_inside_the_phases() {
        for shape in [AccelShape::Constant, AccelShape::Smooth] {
            let p = Trapezoid {
                t0: 0.3,
                ..slide15(shape)
            };
            for &t in &[0.35, 0.41, 0.47, 0.6, 0.9, 1.15, 1.2, 1.27] {
                check_derivatives(&|t| p.eval(t), t, 100.0);
            }
        }
    }

    #[test]
    fn smooth_trapezoid_is_continuous_in_acceleration_and_constant_one_is_not() {
        let eps = 1e-9;
        let s = slide15(AccelShape::Smooth);
        let c = slide15(AccelShape::Constant);
        for &tb in &[0.0, 0.2, 0.8, 1.0] {
            let (l, r) = (s.eval(tb - eps), s.eval(tb + eps));
            for k in 0..3 {
                assert!((l[k] - r[k]).abs() < 1e-6, "smooth, t={tb}, comp {k}");
            }
            let (l, r) = (c.eval(tb - eps), c.eval(tb + eps));
            assert!((l[0] - r[0]).abs() < 1e-6 && (l[1] - r[1]).abs() < 1e-6);
            assert!(
                (l[2] - r[2]).abs() > 1.0,
                "constant shape jumps in ë at {tb}"
            );
        }
    }

    #[test]
    fn table_spline_reproduces_a_cubic_exactly() {
        // Not-a-knot splines are exact for cubics, on uneven knots too.
        let f = |t: f64| [1.0 - 2.0 * t + 0.5 * t * t * t, -2.0 + 1.5 * t * t, 3.0 * t];
        let t: Vec<f64> = vec![0.0, 0.3, 0.5, 1.1, 1.2, 2.0, 2.6];
        let e: Vec<f64> = t.iter().map(|&t| f(t)[0]).collect();
        let tab = Table::new(t, e).unwrap();
        for k in 0..=52 {
            let x = 0.05 * k as f64;
            let (g, w) = (tab.eval(x), f(x));
            for c in 0..3 {
                assert!(
                    (g[c] - w[c]).abs() < 1e-10,
                    "t={x} comp {c}: {} vs {}",
                    g[c],
                    w[c]
                );
            }
        }
    }

    #[test]
    fn table_spline_converges_at_fourth_order_on_smooth_data() {
        let err = |n: usize| {
            let t: Vec<f64> = (0..=n).map(|i| 3.0 * i as f64 / n as f64).collect();
            let e: Vec<f64> = t.iter().map(|t| t.sin()).collect();
            let tab = Table::new(t, e).unwrap();
            (0..300)
                .map(|k| {
                    let x = 0.01 * k as f64 + 0.0013;
                    (tab.eval(x)[0] - x.sin()).abs()
                })
                .fold(0.0, f64::max)
        };
        let (e1, e2) = (err(20), err(40));
        let order = (e1 / e2).log2();
        assert!(
            order > 3.5 && order < 4.7,
            "order {order} ({e1:e} → {e2:e})"
        );
        // Rate and acceleration of the spline match finite differences.
        let t: Vec<f64> = (0..=20).map(|i| 0.15 * i as f64).collect();
        let e: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        let tab = Table::new(t, e).unwrap();
        for k in 1..40 {
            check_derivatives(&|t| tab.eval(t), 0.0731 * k as f64, 10.0);
        }
    }

    #[test]
    fn table_continues_linearly_outside_its_span() {
        let tab = Table::new(vec![0.0, 1.0, 2.0, 3.0], vec![0.0, 1.0, 2.0, 3.0]).unwrap();
        let [e, r, a] = tab.eval(5.0);
        assert!((e - 5.0).abs() < 1e-12 && (r - 1.0).abs() < 1e-12 && a == 0.0);
        let [e, r, _] = tab.eval(-1.0);
        assert!((e + 1.0).abs() < 1e-12 && (r - 1.0).abs() < 1e-12);
        // Two and three points: line and parabola.
        let line = Table::new(vec![0.0, 2.0], vec![1.0, 5.0]).unwrap();
        assert!((line.eval(0.5)[0] - 2.0).abs() < 1e-12);
        let par = Table::new(vec![0.0, 1.0, 3.0], vec![0.0, 1.0, 9.0]).unwrap();
        let [e, r, a] = par.eval(2.0);
        assert!((e - 4.0).abs() < 1e-12 && (r - 4.0).abs() < 1e-12 && (a - 2.0).abs() < 1e-12);
    }

    #[test]
    fn table_csv_errors_name_file_and_line() {
        let p = Path::new("motion.csv");
        let ok = Table::from_csv_text(p, "t, e\n# comment\n0, 0\n1, 1\n\n2, 4\n").unwrap();
        assert_eq!(ok.span(), (0.0, 2.0));
        let e = Table::from_csv_text(p, "t,e\n0,0\n1,x\n").unwrap_err();
        assert_eq!(e.line, Some(3));
        let s = e.to_string();
        assert!(
            s.starts_with("motion.csv:3:") && s.contains("column `e`"),
            "{s}"
        );
        let e = Table::from_csv_text(p, "0,0\n1,1,1\n").unwrap_err();
        assert_eq!(e.line, Some(2));
        let e = Table::from_csv_text(p, "0,0\n1,1\n1,2\n").unwrap_err();
        assert_eq!(e.line, Some(3));
        assert!(e.message.contains("increase"));
        let e = Table::from_csv_text(p, "t,e\n0,0\n").unwrap_err();
        assert!(e.to_string().contains("at least 2 rows"));
    }
    /// The spatial arm of issue 10: tip on the line A = (0.536, 0, 0) → B =
    /// (0, 1.3, 0), L = 1 m, smooth trapezoid 0.2 / 0.2 / 1.0 s.
    fn arm_line(angle: IkAngle) -> LineIk {
        let from = [0.536, 0.0, 0.0];
        let to = [0.0, 1.3, 0.0];
        let len = (0.536f64 * 0.536 + 1.3 * 1.3).sqrt();
        LineIk {
            from,
            to,
            link: 1.0,
            angle,
            path: Trapezoid {
                e0: 0.0,
                e1: len,
                t0: 0.0,
                t_acc: 0.2,
                t_dec: 0.2,
                duration: 1.0,
                shape: AccelShape::Smooth,
            },
        }
    }

    #[test]
    fn line_ik_gives_the_joint_angles_of_issue_10_at_both_ends() {
        let want_a = [0.0, 1.299480, -2.598960];
        let want_b = [PI / 2.0, 0.863212, -1.726424];
        for (k, angle) in [IkAngle::Yaw, IkAngle::Elevation, IkAngle::Elbow]
            .into_iter()
            .enumerate()
        {
            let m = arm_line(angle);
            let a = m.eval(0.0);
            let b = m.eval(2.0);
            assert!((a[0] - want_a[k]).abs() < 1e-6, "{angle:?} at A: {}", a[0]);
            assert!((b[0] - want_b[k]).abs() < 1e-6, "{angle:?} at B: {}", b[0]);
            assert_eq!((a[1], a[2], b[1], b[2]), (0.0, 0.0, 0.0, 0.0));
        }
        // the slide's cruise speed 1.76 m/s: |AB|/0.8 s
        assert!((arm_line(IkAngle::Yaw).path.cruise_rate() - 1.757704).abs() < 1e-6);
    }

    #[test]
    fn line_ik_rates_and_accelerations_match_finite_differences() {
        for angle in [IkAngle::Yaw, IkAngle::Elevation, IkAngle::Elbow] {
            let m = arm_line(angle);
            for k in 1..50 {
                check_derivatives(&|t| m.eval(t), 0.0213 * k as f64, 10.0);
            }
        }
    }

    #[test]
    fn line_ik_tip_by_forward_kinematics_stays_on_the_line() {
        // forward kinematics of the three angles, independent of the IK formulas
        let ms = [IkAngle::Yaw, IkAngle::Elevation, IkAngle::Elbow].map(arm_line);
        for k in 0..=40 {
            let t = 0.03 * k as f64;
            let [yaw, el, elbow] = [0, 1, 2].map(|i| ms[i].eval(t)[0]);
            let (c1, s1) = (yaw.cos(), yaw.sin());
            let r = el.cos() + (el + elbow).cos();
            let tip = [r * c1, r * s1, el.sin() + (el + elbow).sin()];
            let s = ms[0].path.eval(t)[0];
            let on = ms[0].point(s);
            for i in 0..3 {
                assert!((tip[i] - on[i]).abs() < 1e-12, "t = {t}: {tip:?} vs {on:?}");
            }
            // elbow up: the elbow is above the tip
            assert!(el.sin() > tip[2]);
        }
    }

    #[test]
    fn line_ik_refuses_an_unreachable_path() {
        let mut m = arm_line(IkAngle::Yaw);
        m.to = [0.0, 2.5, 0.0];
        assert!(m.check_reachable().unwrap_err().contains("cannot reach"));
        assert!(arm_line(IkAngle::Yaw).check_reachable().is_ok());
    }
}
