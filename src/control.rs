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
}
