//! `fidelity = auto`: the cheapest fidelity whose output-point error over
//! the experiment stays within `tipTolerance`.
//!
//! Candidates, cheapest first ([`candidates`]): AMI with n = 1, 2, … modes,
//! each with the mode-displacement (MDM) and then the mode-acceleration
//! (MAM) output, then `perturbation`, then `nonlinear` (the reference,
//! always within any tolerance). The order is that of the cost per step
//! (README, `bench_fidelities`: AMI grows with n, MAM adds its static
//! correction, the full LTV model is dearer than a few modes, the nonlinear
//! model dearest by far).
//!
//! Error estimate: the error itself, measured on a representative run. At
//! initialisation the FMU simulates its own experiment [t0, stop] at the
//! default communication step h (the scene's `[simulation] step`) with a
//! representative input: the feedforward u0(t) (inside the plant) plus the
//! feedback of the examples' decoupled PID δu = −M̄ee0 (Kp δe + Ki ∫δe +
//! Kd δė) with unit-inertia gains Kp = ω_b², Kd = 2ζω_b, Ki = Kp ω_b/10,
//! ζ = 0.8, at the bandwidth ω_b = `autoBandwidth` [rad/s]
//! ([`crate::control::DecoupledPid`]; ω_b = 0: no feedback, the feedforward
//! only). Every run has the instance's parameters as set (`Kp[i]`,
//! `maxStep`, the tunable physics, …); a proportional action Kp[i] [N m/rad]
//! inside the plant is subtracted from the controller's output,
//! δu_i += Kp[i] δe_i (the examples' `kp_split`, examples/fmi_loop.py), so the
//! loop's total law is that PID with or without it (the plant's spring acts
//! on the continuous δe, the controller's share on the held sample). It
//! runs the nonlinear fidelity once as the reference and then the
//! candidates in cost order, and takes the first whose error
//!
//!   E = max over the communication points and the output points P of
//!       |r_P,candidate(t) − r_P,nonlinear(t)|   [m]  (dx, dy, dz)
//!
//! is ≤ `tipTolerance`; a candidate whose run fails (fmi2Discard) is
//! skipped. Why a closed-loop run and not the open loop or a modal
//! truncation residual: the error of a reduced model depends on the
//! spectrum of its input, and in a closed loop that is set by the
//! controller. On the two-link example the 1-mode MDM model is 0.031 mm
//! off the nonlinear tip in the open loop (feedforward only) but 0.157 mm
//! in the example's closed loop (ω_b = 12 rad/s, 1 ms): the sampled PID's
//! derivative excites the truncated modes, which MDM drops; an open-loop
//! step in δu does not show it (README, "Fidelity for a tolerance"). The
//! estimate is exact for a loop equal to the representative one, and an
//! estimate, not a bound, for another controller. The cost is the runs
//! themselves (the nonlinear one dominates), paid once at initialisation.

use crate::ami::Correction;

use crate::mechanism::Fidelity;

/// One candidate fidelity (modes and correction for AMI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub fidelity: Fidelity,
    /// AMI modes (0 otherwise).
    pub modes: usize,
    pub correction: Option<Correction>,
}

impl Candidate {
    /// `ami-2 MAM`, `perturbation`, `nonlinear`.
    pub fn name(&self) -> String {
        match (self.fidelity, self.correction) {
            (Fidelity::Ami, Some(c)) => format!(
                "ami-{} {}",
                self.modes,
                match c {
                    Correction::Displacement => "MDM",
                    Correction::Excitation => "excitation",
                    Correction::Acceleration => "MAM",
                }
            ),
            (Fidelity::Perturbation, _) => "perturbation".into(),
            _ => "nonlinear".into(),
        }
    }
}

/// The most AMI modes a candidate has (more are rarely cheaper than the
/// full LTV model).
pub const MAX_AUTO_MODES: usize = 8;

/// The candidates in cost order for a model with `max_modes` modal DOFs:
/// AMI n = 1..=min(max_modes, [`MAX_AUTO_MODES`]) (MDM, excitation, then MAM), then
/// perturbation, then nonlinear.
pub fn candidates(max_modes: usize) -> Vec<Candidate> {
    let mut c = Vec::new();
    for n in 1..=max_modes.min(MAX_AUTO_MODES) {
        for k in [
            Correction::Displacement,
            Correction::Excitation,
            Correction::Acceleration,
        ] {
            c.push(Candidate {
                fidelity: Fidelity::Ami,
                modes: n,
                correction: Some(k),
            });
        }
    }
    for f in [Fidelity::Perturbation, Fidelity::Nonlinear] {
        c.push(Candidate {
            fidelity: f,
            modes: 0,
            correction: None,
        });
    }
    c
}

/// The largest distance [m] between two histories of output-point
/// deviations (rows of `stride` coordinates per point, equal lengths).
pub fn max_distance(a: &[f64], b: &[f64], stride: usize) -> f64 {
    a.chunks(stride)
        .zip(b.chunks(stride))
        .map(|(p, q)| {
            p.iter()
                .zip(q)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

/// The outcome of the selection.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    pub candidate: Candidate,
    /// Its error E [m] on the representative run (0 for the reference).
    pub estimate: f64,
    /// One line per candidate tried, for the log.
    pub report: String,
}

/// The text of a failure up to its first `": "` (`diverged at t = 0.003 s`
/// of a divergence message), at most 80 characters: the report is one log
/// line, and importers cap those (fmpy's logger at 2047 bytes, which the 26
/// candidates of an 8-mode model with their full divergence messages exceed).
fn first_clause(why: &str) -> &str {
    let head = why.split(": ").next().unwrap_or(why);
    match head.char_indices().nth(80) {
        Some((i, _)) => &head[..i],
        None => head,
    }
}

/// Pick the first of `cands` whose history (from `run`, rows of output-point
/// deviations with `stride` coordinates each) is within `tolerance` [m] of
/// the nonlinear reference (`run` of the last candidate, which must be the
/// nonlinear one). `run` errors are skipped candidates (the first clause of
/// their reason goes to the report), except the reference's, which is the
/// error.
pub fn choose(
    cands: &[Candidate],
    tolerance: f64,
    stride: usize,
    mut run: impl FnMut(&Candidate) -> Result<Vec<f64>, String>,
) -> Result<Choice, String> {
    let reference = cands
        .last()
        .filter(|c| c.fidelity == Fidelity::Nonlinear)
        .ok_or("internal: the last candidate must be the nonlinear reference")?;
    let start = std::time::Instant::now();
    let r = run(reference).map_err(|e| format!("the nonlinear reference run failed: {e}"))?;
    let mut report = format!(
        "nonlinear reference in {:.3} s",
        start.elapsed().as_secs_f64()
    );
    for c in &cands[..cands.len() - 1] {
        match run(c) {
            Ok(h) => {
                let e = max_distance(&h, &r, stride);
                let ok = e <= tolerance;
                report.push_str(&format!(
                    "; {}: {e:.3e} m{}",
                    c.name(),
                    if ok { " (chosen)" } else { "" }
                ));
                if ok {
                    return Ok(Choice {
                        candidate: *c,
                        estimate: e,
                        report,
                    });
                }
            }
            Err(why) => {
                report.push_str(&format!("; {}: failed ({})", c.name(), first_clause(&why)))
            }
        }
    }
    report.push_str("; nonlinear (chosen)");
    Ok(Choice {
        candidate: *reference,
        estimate: 0.0,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates_run_from_one_mode_mdm_to_the_nonlinear_model() {
        let c = candidates(3);
        let names: Vec<String> = c.iter().map(Candidate::name).collect();
        assert_eq!(
            names,
            [
                "ami-1 MDM",
                "ami-1 excitation",
                "ami-1 MAM",
                "ami-2 MDM",
                "ami-2 excitation",
                "ami-2 MAM",
                "ami-3 MDM",
                "ami-3 excitation",
                "ami-3 MAM",
                "perturbation",
                "nonlinear"
            ]
        );
        assert_eq!(candidates(40).len(), 3 * MAX_AUTO_MODES + 2);
    }

    #[test]
    fn the_first_candidate_within_the_tolerance_is_chosen_and_failures_skipped() {
        let c = candidates(2);
        // errors of the fake runs: reference 0; ami-1 MDM 3, fails, 0.5, ...
        let err = |c: &Candidate| match c.name().as_str() {
            "nonlinear" => Ok(vec![0.0, 0.0]),
            "ami-1 MDM" => Ok(vec![3.0, 4.0]),
            "ami-1 excitation" => Err("diverged".to_string()),
            "ami-1 MAM" => Err(format!(
                "diverged at t = 0.003 s: modes = 1: {}",
                "x".repeat(500)
            )),
            _ => Ok(vec![0.3, 0.4]),
        };
        let ch = choose(&c, 1.0, 2, err).unwrap();
        assert_eq!(ch.candidate.name(), "ami-2 MDM");
        assert_eq!(ch.estimate, 0.5);
        assert!(
            ch.report.contains("ami-1 MDM: 5.000e0 m") && ch.report.contains("failed (diverged)"),
            "{}",
            ch.report
        );
        // a long failure reason is cut to its first clause
        assert!(
            ch.report
                .contains("ami-1 MAM: failed (diverged at t = 0.003 s);")
                && !ch.report.contains("xxx"),
            "{}",
            ch.report
        );
        assert_eq!(first_clause(&"é".repeat(100)).chars().count(), 80);
        let ch = choose(&c, 0.1, 2, err).unwrap();
        assert_eq!(ch.candidate.fidelity, Fidelity::Nonlinear);
        assert!(choose(&c, 1.0, 2, |_| Err("no".to_string())).is_err());
    }
}
