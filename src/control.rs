//! The external joint controller of slides 15–17 in discrete form, as the
//! examples drive the mechanism FMU (`examples/two_link_planar/closed_loop.py`
//! is the same law in Python):
//!
//! ```text
//!   δu_k = −M̄ee0(t_k) v_k,   v_k,i = Kp δe_k,i + Ki Σ_{j≤k} δe_j,i h + Kd (δe_k,i − δe_{k−1},i)/h
//! ```
//!
//! one SISO PID per joint on unit-inertia gains, decoupled by the nominal
//! joint-space mass matrix M̄ee0 (the FMU outputs `Mee[i,j]`); integral by
//! the rectangle rule, derivative by the backward difference (zero at the
//! first sample); δu is held over the communication step h.
//!
//! [`PidLoop`] closes that loop on the FMU's value array: it reads `de[i]`
//! and `Mee[i,j]`, writes `du[i]`, with the value references looked up once.

/// Unit-inertia PID gains: Kp [s⁻²], Ki [s⁻³], Kd [s⁻¹].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

impl PidGains {
    /// The gains of the examples for bandwidth ω_b [rad/s] and damping ζ:
    /// Kp = ω_b², Kd = 2ζω_b, Ki = Kp ω_b/10.
    pub fn from_bandwidth(omega_b: f64, zeta: f64) -> PidGains {
        let kp = omega_b * omega_b;
        PidGains {
            kp,
            ki: kp * omega_b / 10.0,
            kd: 2.0 * zeta * omega_b,
        }
    }
}

/// The discrete decoupled PID of `n` joints sampled at h [s]; allocates only
/// in [`DecoupledPid::new`].
#[derive(Clone, Debug)]
pub struct DecoupledPid {
    pub gains: PidGains,
    /// Sample time h [s].
    pub h: f64,
    integral: Vec<f64>,
    prev: Vec<f64>,
    v: Vec<f64>,
    started: bool,
}

impl DecoupledPid {
    pub fn new(n: usize, gains: PidGains, h: f64) -> DecoupledPid {
        DecoupledPid {
            gains,
            h,
            integral: vec![0.0; n],
            prev: vec![0.0; n],
            v: vec![0.0; n],
            started: false,
        }
    }

    /// One sample: δu = −M̄ee0 v from the measured δe [rad] and M̄ee0
    /// [kg m²] (n×n, row-major) into `du` [N m].
    ///
    /// Panics if the lengths are not n, n², n (a wiring error of the caller).
    pub fn update(&mut self, de: &[f64], mee: &[f64], du: &mut [f64]) {
        let (g, h, n) = (self.gains, self.h, self.v.len());
        assert!(
            de.len() == n && mee.len() == n * n && du.len() == n,
            "DecoupledPid of {n} joints: got {} deviations, {} mass-matrix entries, {} outputs",
            de.len(),
            mee.len(),
            du.len()
        );
        let parts = self
            .integral
            .iter_mut()
            .zip(&mut self.prev)
            .zip(&mut self.v);
        for (((integral, prev), v), &e) in parts.zip(de) {
            *integral += e * h;
            let d = if self.started { (e - *prev) / h } else { 0.0 };
            *v = g.kp * e + g.ki * *integral + g.kd * d;
            *prev = e;
        }
        self.started = true;
        for (i, u) in du.iter_mut().enumerate() {
            *u = -(0..n).map(|j| mee[i * n + j] * self.v[j]).sum::<f64>();
        }
    }
}

/// A value reference of the model description that the closed loop needs
/// and did not find (e.g. `de[2]` of a plant with one `de`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MissingVariable(pub String);

impl std::fmt::Display for MissingVariable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "closed loop: no variable {} in the model description",
            self.0
        )
    }
}

impl std::error::Error for MissingVariable {}

/// The closed loop of a [`DecoupledPid`] around a mechanism plant, on the
/// FMU's value array (indexed by value reference), as the examples wire it.
///
/// Contract of [`PidLoop::step`], one communication point t_k:
///
/// - reads `de[i]` = δe_k,i [rad] and `Mee[i,j]` = M̄ee0,ij(t_k) [kg m²]
///   (i, j = 1..na, row-major) from the values;
/// - writes `du[i]` = δu_k,i + Kp_i δe_k,i [N m]: δu_k the PID's
///   ([`DecoupledPid::update`]), Kp_i [N m/rad] an optional per-joint
///   proportional term ([`PidLoop::with_kp`]; none: δu_k alone), for a
///   plant that carries Kp_i inside (parameter `Kp[i]`) so that the total
///   law is the PID's;
/// - writes nothing else, allocates nothing (the buffers are allocated in
///   [`PidLoop::new`]).
///
/// na is the number of actuated joints: the count of the inputs `du[1]`,
/// `du[2]`, … the lookup finds.
#[derive(Clone, Debug)]
pub struct PidLoop {
    pub pid: DecoupledPid,
    de_vr: Vec<usize>,
    mee_vr: Vec<usize>,
    du_vr: Vec<usize>,
    kp: Vec<f64>,
    de: Vec<f64>,
    mee: Vec<f64>,
    du: Vec<f64>,
}

impl PidLoop {
    /// The loop of a PID with `gains` sampled at h [s] on the variables
    /// that `value_reference` (name → value reference, e.g. the model
    /// description's) finds; the first of `de[i]`, `Mee[i,j]` it does not
    /// find is the error.
    pub fn new(
        gains: PidGains,
        h: f64,
        value_reference: impl Fn(&str) -> Option<usize>,
    ) -> Result<PidLoop, MissingVariable> {
        let du_vr: Vec<usize> = (1..)
            .map_while(|i| value_reference(&format!("du[{i}]")))
            .collect();
        let na = du_vr.len();
        let find = |name: String| value_reference(&name).ok_or(MissingVariable(name));
        let de_vr = (1..=na)
            .map(|i| find(format!("de[{i}]")))
            .collect::<Result<Vec<usize>, _>>()?;
        let mee_vr = (1..=na)
            .flat_map(|i| (1..=na).map(move |j| (i, j)))
            .map(|(i, j)| find(format!("Mee[{i},{j}]")))
            .collect::<Result<Vec<usize>, _>>()?;
        Ok(PidLoop {
            pid: DecoupledPid::new(na, gains, h),
            de_vr,
            mee_vr,
            du_vr,
            kp: Vec::new(),
            de: vec![0.0; na],
            mee: vec![0.0; na * na],
            du: vec![0.0; na],
        })
    }

    /// The loop that adds Kp_i δe_i [N m] to δu_i, Kp [N m/rad] per joint;
    /// an empty `kp`: no proportional term.
    ///
    /// Panics if `kp` is neither empty nor of na gains (a wiring error).
    pub fn with_kp(mut self, kp: &[f64]) -> PidLoop {
        assert!(
            kp.is_empty() || kp.len() == self.joints(),
            "PidLoop of {} joints: got {} proportional gains",
            self.joints(),
            kp.len()
        );
        self.kp = kp.to_vec();
        self
    }

    /// na, the number of actuated joints.
    pub fn joints(&self) -> usize {
        self.du_vr.len()
    }

    /// The value references of `de[1..=na]`.
    pub fn de_references(&self) -> &[usize] {
        &self.de_vr
    }

    /// δe [rad] as the last [`PidLoop::step`] read it.
    pub fn de(&self) -> &[f64] {
        &self.de
    }

    /// One communication point: read δe and M̄ee0 from `values`, update the
    /// PID, write δu (+ Kp δe) into `values` (see [`PidLoop`]).
    pub fn step(&mut self, values: &mut [f64]) {
        for (x, &i) in self.de.iter_mut().zip(&self.de_vr) {
            *x = values[i];
        }
        for (x, &i) in self.mee.iter_mut().zip(&self.mee_vr) {
            *x = values[i];
        }
        self.pid.update(&self.de, &self.mee, &mut self.du);
        if self.kp.is_empty() {
            for (&u, &i) in self.du.iter().zip(&self.du_vr) {
                values[i] = u;
            }
        } else {
            let terms = self.du.iter().zip(&self.kp).zip(&self.de);
            for (((&u, &k), &e), &i) in terms.zip(&self.du_vr) {
                values[i] = u + k * e;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pid_sample_is_minus_mee_times_the_unit_inertia_law() {
        let g = PidGains::from_bandwidth(10.0, 0.5);
        assert_eq!((g.kp, g.ki, g.kd), (100.0, 100.0, 10.0));
        let h = 0.01;
        let mut pid = DecoupledPid::new(2, g, h);
        let mee = [2.0, 0.5, 0.5, 3.0];
        let mut du = [0.0; 2];
        // first sample: no derivative; v = (Kp + Ki h) δe
        pid.update(&[1e-3, -2e-3], &mee, &mut du);
        let v = [101.0 * 1e-3, 101.0 * -2e-3];
        assert!((du[0] + (2.0 * v[0] + 0.5 * v[1])).abs() < 1e-15);
        assert!((du[1] + (0.5 * v[0] + 3.0 * v[1])).abs() < 1e-15);
        // second sample: integral sums, derivative is the backward difference
        pid.update(&[2e-3, -2e-3], &mee, &mut du);
        let v = [
            100.0 * 2e-3 + 100.0 * 3e-3 * h + 10.0 * 1e-3 / h,
            100.0 * -2e-3 + 100.0 * -4e-3 * h,
        ];
        assert!((du[0] + (2.0 * v[0] + 0.5 * v[1])).abs() < 1e-14);
        assert!((du[1] + (0.5 * v[0] + 3.0 * v[1])).abs() < 1e-14);
    }

    /// A two-joint value array: every name at its index.
    const NAMES: [&str; 10] = [
        "t", "de[1]", "de[2]", "du[1]", "du[2]", "Mee[1,1]", "Mee[1,2]", "Mee[2,1]", "Mee[2,2]",
        "tip.dx",
    ];

    fn lookup(name: &str) -> Option<usize> {
        NAMES.iter().position(|n| *n == name)
    }

    #[test]
    fn loop_step_writes_the_pid_output_plus_kp_de_into_du_and_nothing_else() {
        let (g, h, kp) = (PidGains::from_bandwidth(10.0, 0.5), 0.01, [3.0, 7.0]);
        let mut lp = PidLoop::new(g, h, lookup)
            .expect("all variables")
            .with_kp(&kp);
        assert_eq!(lp.joints(), 2);
        let mut pid = DecoupledPid::new(2, g, h);
        let mee = [2.0, 0.5, 0.5, 3.0];
        for (k, de) in [[1e-3, -2e-3], [2e-3, -2e-3], [-5e-4, 1e-3]]
            .iter()
            .enumerate()
        {
            let mut values = [9.0; 10];
            values[1..3].copy_from_slice(de);
            values[5..9].copy_from_slice(&mee);
            let before = values;
            lp.step(&mut values);
            let mut du = [0.0; 2];
            pid.update(de, &mee, &mut du);
            let want = [du[0] + kp[0] * de[0], du[1] + kp[1] * de[1]];
            assert_eq!([values[3], values[4]], want, "sample {k}");
            assert_eq!(lp.de(), de);
            for i in (0..10).filter(|i| ![3, 4].contains(i)) {
                assert_eq!(
                    values[i].to_bits(),
                    before[i].to_bits(),
                    "{} changed",
                    NAMES[i]
                );
            }
        }
        // without Kp: the PID's δu alone
        let mut lp = PidLoop::new(g, h, lookup).expect("all variables");
        let mut values = [0.0; 10];
        values[1..3].copy_from_slice(&[1e-3, -2e-3]);
        values[5..9].copy_from_slice(&mee);
        lp.step(&mut values);
        let mut du = [0.0; 2];
        DecoupledPid::new(2, g, h).update(&[1e-3, -2e-3], &mee, &mut du);
        assert_eq!([values[3], values[4]], du);
    }

    #[test]
    fn loop_names_the_missing_variable() {
        let without = |missing: &'static str| {
            move |name: &str| if name == missing { None } else { lookup(name) }
        };
        let g = PidGains::from_bandwidth(10.0, 0.5);
        let e = PidLoop::new(g, 0.01, without("Mee[2,1]")).unwrap_err();
        assert_eq!(e, MissingVariable("Mee[2,1]".into()));
        assert!(e.to_string().contains("Mee[2,1]"), "{e}");
        let e = PidLoop::new(g, 0.01, without("de[2]")).unwrap_err();
        assert_eq!(e, MissingVariable("de[2]".into()));
        // du[2] missing: one joint, which needs de[1] and Mee[1,1] only
        let lp = PidLoop::new(g, 0.01, without("du[2]")).expect("one joint");
        assert_eq!(lp.joints(), 1);
    }
}
