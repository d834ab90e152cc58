//! The frequency domain of the perturbation model frozen at a time T
//! (`flexplant bode`, slide 19), its stability margins, and the sampled
//! closed loop (exact zero-order hold) that confirms them.
//!
//! Frozen plant (the exported LTV view of [`crate::perturbation::export`],
//! arrays interpolated linearly in t as the LTV plant does):
//!
//! ```text
//!   G(jω) = Cy (K − ω² M + jω C)⁻¹ Bu          (outputs × actuators)
//!   P(jω) = G_ji(jω)                             (decouple = false)
//!   P(jω) = Σ_a G_ja(jω) M̄ee0_ai                 (decouple = true: unit-inertia input v_i, δu = −M̄ee0 v)
//!   L(jω) = H(jω) P(jω)                           (negative feedback δu = −H δe)
//! ```
//!
//! Controllers H(s): PID Kp + Ki/s + Kd s; PID with one additional pole
//! (Kp + Ki/s + Kd s)/(1 + s/p); a transfer function num(s)/den(s)
//! (coefficients in descending powers of s).
//!
//! Margins (the conventions of python-control's `stability_margins`): at
//! every gain crossover |L(jω_gc)| = 1 the phase margin PM = (arg L mod
//! 360°) − 180°; at every phase crossover (Im L = 0, Re L < 0) the gain
//! margin GM = 1/|L(jω_pc)|. Crossovers are bracketed on the frequency grid
//! and refined by bisection on the exact L(jω). A negative phase margin at
//! any gain crossover predicts instability.
//!
//! Sampled closed loop (what an importer stepping the FMU at h runs): plant
//! state x = [δq; δq̇], ẋ = A x + B_c δu with A = [0 I; −M⁻¹K −M⁻¹C],
//! B_c = [0; M⁻¹ Bu], discretised exactly for a held input:
//! [Φ Γ; 0 I] = exp([A B_c; 0 0] h). Controller per joint i at sample k
//! (the discrete law of [`crate::control`], plus the pole):
//!
//! ```text
//!   I_k = I_{k−1} + h δe_k,  v_k = Kp δe_k + Ki I_k + Kd (δe_k − δe_{k−1})/h,
//!   w_k = a w_{k−1} + (1 − a) v_k  (a = e^{−p h}; w = v without the pole),
//!   δu_k = −M̄ee0 w_k,  x_{k+1} = Φ x_k + Γ δu_k.
//! ```
//!
//! The eigenvalue z of largest modulus of the closed-loop map gives the
//! growth rate ln|z|/h [1/s] and the frequency |arg z|/h [rad/s].

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Complex, DMatrix, DVector};

use crate::perturbation::export::Linearization;

pub type C64 = Complex<f64>;

/// The LTV view frozen at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct Frozen {
    /// Time [s].
    pub t: f64,
    pub m: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub k: DMatrix<f64>,
    /// Actuator input matrix (n × na).
    pub bu: DMatrix<f64>,
    /// Output rows (p × n), names in `outputs`.
    pub cy: DMatrix<f64>,
    /// M̄ee0 (na × na) [kg m²].
    pub mee: DMatrix<f64>,
    pub outputs: Vec<String>,
}

/// Linear interpolation weights of `t` on the grid `g` (clamped), as the
/// LTV plant's [`crate::ltv::data::LtvData::locate`].
fn locate(g: &[f64], t: f64) -> (usize, f64) {
    let last = g.len() - 1;
    if last == 0 || t <= g[0] {
        return (0, 0.0);
    }
    if t >= g[last] {
        return (last, 0.0);
    }
    let i = g.partition_point(|&x| x <= t) - 1;
    (i, (t - g[i]) / (g[i + 1] - g[i]))
}

impl Frozen {
    /// The exported LTV view of `lz` at t [s].
    pub fn at(lz: &Linearization, t: f64) -> Frozen {
        let g = &lz.array("t").data;
        let (i, w) = locate(g, t);
        let slice = |name: &str, r: usize, c: usize| {
            let a = lz.array(name);
            let len = r * c;
            DMatrix::from_fn(r, c, |a_, b_| {
                let e = a_ * c + b_;
                let x = a.data[i * len + e];
                if w == 0.0 {
                    x
                } else {
                    x + w * (a.data[(i + 1) * len + e] - x)
                }
            })
        };
        let bu = lz.array("Bu");
        let (n, na) = (bu.shape[0], bu.shape[1]);
        let p = lz.array("Cy").shape[1];
        Frozen {
            t,
            m: slice("M", n, n),
            c: slice("C", n, n),
            k: slice("K", n, n),
            bu: DMatrix::from_row_slice(n, na, &bu.data),
            cy: slice("Cy", p, n),
            mee: slice("Mee0", na, na),
            outputs: lz.outputs.iter().map(|o| o.name.clone()).collect(),
        }
    }

    pub fn n(&self) -> usize {
        self.m.nrows()
    }

    pub fn n_act(&self) -> usize {
        self.bu.ncols()
    }

    /// The input direction (n) of the loop input `input` (0-based actuator):
    /// Bu e_i, or Bu M̄ee0 e_i when decoupled.
    pub fn input_direction(&self, input: usize, decouple: bool) -> DVector<f64> {
        if decouple {
            &self.bu * self.mee.column(input)
        } else {
            self.bu.column(input).into_owned()
        }
    }

    /// P(jω) = cy_j (K − ω² M + jω C)⁻¹ b for the direction `b`, output row
    /// `output` (0-based). None if the dynamic stiffness is singular at ω.
    pub fn response(&self, b: &DVector<f64>, output: usize, omega: f64) -> Option<C64> {
        let n = self.n();
        let z = DMatrix::from_fn(n, n, |r, c| {
            C64::new(
                self.k[(r, c)] - omega * omega * self.m[(r, c)],
                omega * self.c[(r, c)],
            )
        });
        let rhs = DVector::from_fn(n, |r, _| C64::new(b[r], 0.0));
        let x = z.lu().solve(&rhs)?;
        Some(
            (0..n)
                .map(|q| x[q] * self.cy[(output, q)])
                .fold(C64::new(0.0, 0.0), |a, v| a + v),
        )
    }

    /// Continuous state matrices A (2n × 2n) and B_c (2n × na) (module doc).
    pub fn state_space(&self) -> Result<(DMatrix<f64>, DMatrix<f64>), String> {
        let n = self.n();
        let lu = self.m.clone().lu();
        let mk = lu
            .solve(&self.k)
            .ok_or_else(|| format!("t = {} s: singular mass matrix", self.t))?;
        let mc = lu.solve(&self.c).expect("same factor");
        let mb = lu.solve(&self.bu).expect("same factor");
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        let mut b = DMatrix::zeros(2 * n, self.n_act());
        for r in 0..n {
            a[(r, n + r)] = 1.0;
            for c in 0..n {
                a[(n + r, c)] = -mk[(r, c)];
                a[(n + r, n + c)] = -mc[(r, c)];
            }
            for c in 0..self.n_act() {
                b[(n + r, c)] = mb[(r, c)];
            }
        }
        Ok((a, b))
    }
}

/// A SISO controller H(s) in the loop δu = −H δe.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerKind {
    /// Kp + Ki/s + Kd s (unit-inertia gains [s⁻²], [s⁻³], [s⁻¹] when
    /// decoupled).
    Pid { kp: f64, ki: f64, kd: f64 },
    /// (Kp + Ki/s + Kd s)/(1 + s/pole), pole [rad/s].
    PidPole {
        kp: f64,
        ki: f64,
        kd: f64,
        pole: f64,
    },
    /// num(s)/den(s), descending powers of s.
    Tf { num: Vec<f64>, den: Vec<f64> },
}

/// A controller file (`--controller FILE.toml`).
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    pub name: String,
    pub kind: ControllerKind,
    /// Loop input v with δu = −M̄ee0 v (the examples' decoupled PID).
    pub decouple: bool,
    /// Sample time h [s] of the discrete controller (None: continuous H(s)).
    pub sample_time: Option<f64>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerFile {
    controller: ControllerTable,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerTable {
    kind: String,
    name: Option<String>,
    omega_b: Option<f64>,
    zeta: Option<f64>,
    kp: Option<f64>,
    ki: Option<f64>,
    kd: Option<f64>,
    pole: Option<f64>,
    num: Option<Vec<f64>>,
    den: Option<Vec<f64>>,
    decouple: Option<bool>,
    sample_time: Option<f64>,
}

fn poly(c: &[f64], s: C64) -> C64 {
    c.iter().fold(C64::new(0.0, 0.0), |a, &x| a * s + x)
}

impl Controller {
    /// Parse a controller file:
    ///
    /// ```toml
    /// [controller]
    /// kind = "pid_pole"      # pid | pid_pole | tf
    /// omega_b = 12.0         # [rad/s] gains of the examples: Kp = ω_b², Kd = 2ζω_b, Ki = Kp ω_b/10
    /// zeta = 0.8             # (or kp, ki, kd explicitly; they override)
    /// pole = 30.0            # [rad/s] pid_pole only
    /// num = [1.0]            # tf only, descending powers of s
    /// den = [1.0, 0.0]
    /// decouple = true        # δu = −M̄ee0 H δe (default true for pid, pid_pole; false for tf)
    /// sample_time = 0.001    # [s] optional: the discrete law of the module doc at this step
    /// ```
    ///
    /// With `sample_time` h (pid, pid_pole), H(jω) is the sampled law seen
    /// from the continuous plant: H_d(z) · (1 − e^{−jωh})/(jωh) with
    /// z = e^{jωh} (zero-order hold; aliasing neglected), H_d(z) = Kp +
    /// Ki h/(1 − z⁻¹) + Kd (1 − z⁻¹)/h, times (1 − a)/(1 − a z⁻¹) with the
    /// pole (a = e^{−p h}).
    pub fn parse(text: &str, file: &str) -> Result<Controller, String> {
        let f: ControllerFile = toml::from_str(text).map_err(|e| format!("{file}: {e}"))?;
        let c = f.controller;
        let bad = |m: String| Err(format!("{file}: field `controller`: {m}"));
        let from_b = c
            .omega_b
            .map(|w| crate::control::PidGains::from_bandwidth(w, c.zeta.unwrap_or(0.8)));
        let gain = |v: Option<f64>, f: fn(&crate::control::PidGains) -> f64, name: &str| {
            v.or(from_b.as_ref().map(f))
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    format!("{file}: field `controller.{name}`: missing (give it or omega_b)")
                })
        };
        let kind = match c.kind.as_str() {
            "pid" | "pid_pole" => {
                let kp = gain(c.kp, |g| g.kp, "kp")?;
                let ki = gain(c.ki, |g| g.ki, "ki")?;
                let kd = gain(c.kd, |g| g.kd, "kd")?;
                if c.kind == "pid" {
                    ControllerKind::Pid { kp, ki, kd }
                } else {
                    match c.pole {
                        Some(p) if p > 0.0 && p.is_finite() => ControllerKind::PidPole {
                            kp,
                            ki,
                            kd,
                            pole: p,
                        },
                        _ => return bad("pid_pole needs `pole` > 0 [rad/s]".into()),
                    }
                }
            }
            "tf" => match (c.num, c.den) {
                (Some(num), Some(den))
                    if !num.is_empty()
                        && den.first().is_some_and(|d| *d != 0.0)
                        && num.iter().chain(&den).all(|x| x.is_finite()) =>
                {
                    ControllerKind::Tf { num, den }
                }
                _ => return bad("tf needs `num` and `den` (leading den coefficient ≠ 0)".into()),
            },
            other => return bad(format!("kind `{other}` (expected pid, pid_pole or tf)")),
        };
        let decouple = c
            .decouple
            .unwrap_or(!matches!(kind, ControllerKind::Tf { .. }));
        if let Some(h) = c.sample_time {
            if !(h > 0.0 && h.is_finite()) || matches!(kind, ControllerKind::Tf { .. }) {
                return bad(format!(
                    "sample_time = {h} (expected a positive step [s], for pid or pid_pole)"
                ));
            }
        }
        Ok(Controller {
            name: c.name.unwrap_or_else(|| c.kind.clone()),
            kind,
            decouple,
            sample_time: c.sample_time,
        })
    }

    /// Read and parse a controller file.
    pub fn load(path: &std::path::Path) -> Result<Controller, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Controller::parse(&text, &path.display().to_string())
    }

    /// H(jω) (continuous, or the sampled law with its hold, module doc of
    /// [`Controller::parse`]).
    pub fn at(&self, omega: f64) -> C64 {
        let s = C64::new(0.0, omega);
        let Some(h) = self.sample_time else {
            return self.eval(s);
        };
        let zi = (-s * h).exp();
        let one = C64::new(1.0, 0.0);
        let hold = (one - zi) / (s * h);
        let (kp, ki, kd, a) = match self.kind {
            ControllerKind::Pid { kp, ki, kd } => (kp, ki, kd, 0.0),
            ControllerKind::PidPole { kp, ki, kd, pole } => (kp, ki, kd, (-pole * h).exp()),
            ControllerKind::Tf { .. } => return self.eval(s),
        };
        let v = (one - zi) * (kd / h) + kp + C64::new(ki * h, 0.0) / (one - zi);
        v * (1.0 - a) / (one - zi * a) * hold
    }

    /// H(s) of the continuous law.
    pub fn eval(&self, s: C64) -> C64 {
        match &self.kind {
            ControllerKind::Pid { kp, ki, kd } => s * *kd + *kp + C64::new(*ki, 0.0) / s,
            ControllerKind::PidPole { kp, ki, kd, pole } => {
                (s * *kd + *kp + C64::new(*ki, 0.0) / s) / (s / *pole + 1.0)
            }
            ControllerKind::Tf { num, den } => poly(num, s) / poly(den, s),
        }
    }
}

/// One gain crossover: ω [rad/s] and the phase margin [deg].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainCrossover {
    pub omega: f64,
    pub phase_margin: f64,
}

/// One phase crossover: ω [rad/s] and the gain margin GM = 1/|L| (as a
/// factor; dB = 20 log10 GM).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseCrossover {
    pub omega: f64,
    pub gain_margin: f64,
}

/// All crossovers in the frequency range, ascending.
#[derive(Clone, Debug, PartialEq)]
pub struct Margins {
    pub gain: Vec<GainCrossover>,
    pub phase: Vec<PhaseCrossover>,
}

impl Margins {
    /// The phase margin of smallest |PM| (python-control's choice).
    pub fn min_phase(&self) -> Option<GainCrossover> {
        self.gain
            .iter()
            .copied()
            .min_by(|a, b| a.phase_margin.abs().total_cmp(&b.phase_margin.abs()))
    }
    /// The gain margin closest to 1 in |log GM| (python-control's choice).
    pub fn min_gain(&self) -> Option<PhaseCrossover> {
        self.phase
            .iter()
            .copied()
            .filter(|p| p.gain_margin.is_finite())
            .min_by(|a, b| {
                a.gain_margin
                    .ln()
                    .abs()
                    .total_cmp(&b.gain_margin.ln().abs())
            })
    }
    /// The gain margin: the smallest 1/|L| at the phase crossovers above
    /// the first gain crossover (below it, a crossover with |L| > 1 is the
    /// gain-reduction margin of the integrators, not an instability).
    pub fn upper_gain(&self) -> Option<PhaseCrossover> {
        let w0 = self.gain.first().map_or(0.0, |g| g.omega);
        self.phase
            .iter()
            .copied()
            .filter(|p| p.omega > w0)
            .min_by(|a, b| a.gain_margin.total_cmp(&b.gain_margin))
    }
    /// A negative phase margin at some gain crossover, or a gain margin
    /// below 1 (negative dB) above the first gain crossover.
    pub fn predicts_instability(&self) -> bool {
        self.gain.iter().any(|g| g.phase_margin < 0.0)
            || self.upper_gain().is_some_and(|p| p.gain_margin < 1.0)
    }
}

/// PM = (arg L mod 360°) − 180° [deg] (python-control's definition).
pub fn phase_margin_of(l: C64) -> f64 {
    l.arg().to_degrees().rem_euclid(360.0) - 180.0
}

/// Bisection of a sign change of `f` on [a, b] (f(a)·f(b) < 0) to a
/// relative width of 1e-14.
fn bisect(f: &dyn Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let fa0 = f(a);
    let mut fa = fa0;
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if (b - a) <= 1e-14 * m {
            break;
        }
        let fm = f(m);
        if (fm < 0.0) == (fa < 0.0) {
            a = m;
            fa = fm;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// Crossovers of `l` on the grid `omega` (ascending, > 0), refined on the
/// exact function. The phase margin at a crossover is 180° + φ with φ the
/// phase unwrapped along the grid from the low-frequency asymptote −90°·q
/// ([`anchored_phase`]): the margin read off the Bode plot, which equals
/// python-control's (arg L mod 360°) − 180° modulo 360°.
pub fn margins(l: &dyn Fn(f64) -> C64, omega: &[f64]) -> Margins {
    let mag = |w: f64| l(w).norm().ln();
    let im = |w: f64| l(w).im;
    let vals: Vec<C64> = omega.iter().map(|&w| l(w)).collect();
    let phase = anchored_phase(&vals, omega);
    let pm_at = |k: usize, w: f64| {
        // the unwrapped branch of grid point k carried to ω (|Δφ| < 180°)
        let p = phase_margin_of(l(w));
        let near = 180.0 + phase[k];
        p + 360.0 * ((near - p) / 360.0).round()
    };
    let mut gain = Vec::new();
    let mut phase = Vec::new();
    for k in 0..omega.len().saturating_sub(1) {
        let (a, b) = (vals[k], vals[k + 1]);
        let (ma, mb) = (a.norm().ln(), b.norm().ln());
        if ma.is_finite() && mb.is_finite() && (ma < 0.0) != (mb < 0.0) {
            let w = bisect(&mag, omega[k], omega[k + 1]);
            gain.push(GainCrossover {
                omega: w,
                phase_margin: pm_at(k, w),
            });
        }
        if (a.im < 0.0) != (b.im < 0.0) && (a.re < 0.0 || b.re < 0.0) {
            let w = bisect(&im, omega[k], omega[k + 1]);
            let v = l(w);
            if v.re <= 0.0 {
                phase.push(PhaseCrossover {
                    omega: w,
                    gain_margin: 1.0 / v.norm(),
                });
            }
        }
    }
    Margins { gain, phase }
}

/// `count` frequencies log-spaced over [lo, hi] [rad/s].
pub fn log_grid(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    let (a, b) = (lo.ln(), hi.ln());
    (0..count)
        .map(|k| (a + (b - a) * k as f64 / (count - 1).max(1) as f64).exp())
        .collect()
}

/// The phase [deg] of `z` on the grid `omega`, unwrapped and put on the
/// branch of the low-frequency asymptote −90°·q, q = −round(d ln|z| / d ln ω)
/// between the first two points (the number of poles at s = 0).
pub fn anchored_phase(z: &[C64], omega: &[f64]) -> Vec<f64> {
    let mut p = unwrap_deg(z);
    if z.len() >= 2 {
        let q = -((z[1].norm() / z[0].norm()).ln() / (omega[1] / omega[0]).ln()).round();
        let shift = 360.0 * ((-90.0 * q - p[0]) / 360.0).round();
        for v in p.iter_mut() {
            *v += shift;
        }
    }
    p
}

/// Unwrapped phase [deg] of a sequence (steps of more than 180° folded).
pub fn unwrap_deg(z: &[C64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(z.len());
    let mut prev: Option<f64> = None;
    for v in z {
        let p = v.arg().to_degrees();
        let q = match prev {
            None => p,
            Some(q0) => {
                let mut d = p - q0.rem_euclid(360.0);
                d = (d + 180.0).rem_euclid(360.0) - 180.0;
                q0 + d
            }
        };
        out.push(q);
        prev = Some(q);
    }
    out
}

/// Discrete controller parameters of a sampled PID (with pole).
fn discrete_gains(c: &Controller, h: f64) -> Result<(f64, f64, f64, f64), String> {
    match c.kind {
        ControllerKind::Pid { kp, ki, kd } => Ok((kp, ki, kd, 0.0)),
        ControllerKind::PidPole { kp, ki, kd, pole } => Ok((kp, ki, kd, (-pole * h).exp())),
        ControllerKind::Tf { .. } => {
            Err("the sampled closed loop is defined for pid and pid_pole controllers".into())
        }
    }
}

/// The sampled closed loop of the module doc: every actuated joint under
/// the controller (decoupled by M̄ee0 if the controller says so), step h
/// [s]. Returns the closed-loop map (2n + 3 na square).
pub fn sampled_closed_loop(fz: &Frozen, c: &Controller, h: f64) -> Result<DMatrix<f64>, String> {
    let (kp, ki, kd, a) = discrete_gains(c, h)?;
    let (ac, bc) = fz.state_space()?;
    let n = fz.n();
    let na = fz.n_act();
    let ns = 2 * n;
    let mut aug = DMatrix::zeros(ns + na, ns + na);
    aug.view_mut((0, 0), (ns, ns)).copy_from(&(ac * h));
    aug.view_mut((0, ns), (ns, na)).copy_from(&(bc * h));
    let e = aug.exp();
    let phi = e.view((0, 0), (ns, ns)).into_owned();
    let gam = e.view((0, ns), (ns, na)).into_owned();
    // δe_k = Ce x_k: the actuated joint DOFs
    let mut ce = DMatrix::zeros(na, ns);
    for r in 0..na {
        for q in 0..n {
            ce[(r, q)] = fz.bu[(q, r)];
        }
    }
    let mee = if c.decouple {
        fz.mee.clone()
    } else {
        DMatrix::identity(na, na)
    };
    // state z = [x; I_{k-1}; e_{k-1}; w_{k-1}]
    let nz = ns + 3 * na;
    let (oi, oe, ow) = (ns, ns + na, ns + 2 * na);
    // rows of v_k and w_k as linear maps of z_k
    let mut v = DMatrix::zeros(na, nz);
    for r in 0..na {
        for q in 0..ns {
            v[(r, q)] = (kp + ki * h + kd / h) * ce[(r, q)];
        }
        v[(r, oi + r)] = ki;
        v[(r, oe + r)] = -kd / h;
    }
    let mut w = (1.0 - a) * &v;
    for r in 0..na {
        w[(r, ow + r)] += a;
    }
    let du = -(&mee * &w);
    let mut cl = DMatrix::zeros(nz, nz);
    let xn = &phi * DMatrix::<f64>::identity(ns, nz) + &gam * &du;
    cl.view_mut((0, 0), (ns, nz)).copy_from(&xn);
    for r in 0..na {
        // I_k = I_{k-1} + h e_k
        cl[(oi + r, oi + r)] = 1.0;
        for q in 0..ns {
            cl[(oi + r, q)] = h * ce[(r, q)];
            cl[(oe + r, q)] = ce[(r, q)];
        }
        for q in 0..nz {
            cl[(ow + r, q)] = w[(r, q)];
        }
    }
    Ok(cl)
}

/// The dominant eigenvalue z of the sampled closed loop: (z, growth rate
/// ln|z|/h [1/s], frequency |arg z|/h [rad/s]).
pub fn dominant_eigenvalue(cl: &DMatrix<f64>, h: f64) -> (C64, f64, f64) {
    let ev = cl.complex_eigenvalues();
    let z = ev
        .iter()
        .copied()
        .max_by(|a, b| a.norm().total_cmp(&b.norm()))
        .unwrap_or(C64::new(0.0, 0.0));
    (z, z.norm().ln() / h, z.arg().abs() / h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margins_of_a_known_loop_match_the_analytic_crossovers() {
        // L = 1/(s (s+1)^2): phase crossover at ω = 1 (GM = 2), gain crossover
        // where ω (1 + ω²) = 1
        let l = |w: f64| {
            let s = C64::new(0.0, w);
            C64::new(1.0, 0.0) / (s * (s + 1.0) * (s + 1.0))
        };
        let m = margins(&l, &log_grid(0.01, 100.0, 500));
        assert_eq!(m.phase.len(), 1);
        assert!((m.phase[0].omega - 1.0).abs() < 1e-12);
        assert!((m.phase[0].gain_margin - 2.0).abs() < 1e-12);
        assert_eq!(m.gain.len(), 1);
        let wc = m.gain[0].omega;
        assert!((wc * (1.0 + wc * wc) - 1.0).abs() < 1e-12);
        let pm = 180.0 - 90.0 - 2.0 * wc.atan().to_degrees();
        assert!((m.gain[0].phase_margin - pm).abs() < 1e-9);
        assert!(!m.predicts_instability());
    }

    #[test]
    fn controller_files_give_the_pid_its_pole_and_an_equal_transfer_function() {
        let pid = Controller::parse(
            "[controller]\nkind = \"pid\"\nomega_b = 10.0\nzeta = 0.5\n",
            "pid.toml",
        )
        .unwrap();
        assert_eq!(
            pid.kind,
            ControllerKind::Pid {
                kp: 100.0,
                ki: 100.0,
                kd: 10.0
            }
        );
        assert!(pid.decouple && pid.sample_time.is_none());
        // (Kd s² + Kp s + Ki)/s, not decoupled by default
        let tf = Controller::parse(
            "[controller]\nkind = \"tf\"\nnum = [10.0, 100.0, 100.0]\nden = [1.0, 0.0]\n",
            "tf.toml",
        )
        .unwrap();
        assert!(!tf.decouple);
        let pole = Controller::parse(
            "[controller]\nkind = \"pid_pole\"\nkp = 100.0\nki = 100.0\nkd = 10.0\npole = 50.0\n",
            "pole.toml",
        )
        .unwrap();
        for w in [0.3, 7.0, 120.0] {
            let s = C64::new(0.0, w);
            let (a, b) = (pid.at(w), tf.at(w));
            assert!((a - b).norm() <= 1e-13 * a.norm(), "{a} {b}");
            let c = pole.at(w) * (s / 50.0 + 1.0);
            assert!((c - a).norm() <= 1e-13 * a.norm(), "{c} {a}");
        }
        // the sampled law tends to the continuous one at low frequency
        let sampled = Controller {
            sample_time: Some(1e-4),
            ..pid.clone()
        };
        let (a, b) = (pid.at(2.0), sampled.at(2.0));
        assert!((a - b).norm() < 1e-3 * a.norm(), "{a} {b}");
        for bad in [
            "[controller]\nkind = \"pid_pole\"\nomega_b = 10.0\n",
            "[controller]\nkind = \"tf\"\nnum = [1.0]\nden = [0.0, 1.0]\n",
            "[controller]\nkind = \"lqr\"\n",
            "[controller]\nkind = \"tf\"\nnum = [1.0]\nden = [1.0]\nsample_time = 0.001\n",
        ] {
            let e = Controller::parse(bad, "bad.toml").unwrap_err();
            assert!(e.starts_with("bad.toml"), "{e}");
        }
    }

    #[test]
    fn unwrap_follows_a_phase_through_minus_180() {
        let z: Vec<C64> = (0..10)
            .map(|k| C64::from_polar(1.0, -(100.0 + 20.0 * k as f64).to_radians()))
            .collect();
        let p = unwrap_deg(&z);
        for (k, v) in p.iter().enumerate() {
            assert!((v + 100.0 + 20.0 * k as f64).abs() < 1e-9, "{p:?}");
        }
    }

    #[test]
    fn sampled_closed_loop_of_a_unit_mass_matches_its_hand_derivation() {
        // one DOF, M = 1, no stiffness: Φ = [1 h; 0 1], Γ = [h²/2; h]
        let one = |v: f64| DMatrix::from_element(1, 1, v);
        let fz = Frozen {
            t: 0.0,
            m: one(1.0),
            c: one(0.0),
            k: one(0.0),
            bu: one(1.0),
            cy: one(1.0),
            mee: one(2.0),
            outputs: vec!["de[1]".into()],
        };
        let c = Controller {
            name: "p".into(),
            kind: ControllerKind::Pid {
                kp: 4.0,
                ki: 0.0,
                kd: 0.0,
            },
            decouple: true,
            sample_time: None,
        };
        let h = 0.01;
        let cl = sampled_closed_loop(&fz, &c, h).unwrap();
        // x_{k+1} = Φ x_k − Γ M̄ Kp e_k
        let g = 2.0 * 4.0;
        let expect = [[1.0 - g * h * h / 2.0, h], [-g * h, 1.0]];
        for r in 0..2 {
            for q in 0..2 {
                assert!((cl[(r, q)] - expect[r][q]).abs() < 1e-14, "{cl}");
            }
        }
        // continuous limit: ω = √(M̄ Kp / M) = √8
        let (_, _, f) = dominant_eigenvalue(&cl, h);
        assert!((f - 8f64.sqrt()).abs() < 1e-3 * 8f64.sqrt(), "{f}");
    }
}
