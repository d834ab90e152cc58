//! Diagnosis (not a test): why the two-link closed loop around AMI with the
//! mode-displacement method (plain joints-locked modal basis) diverges for
//! some mode counts, by the frozen sampled closed-loop eigenvalues.
//!
//! At grid times t the perturbation model is frozen ([`Frozen::at`] of the
//! export) and closed with the example's sampled decoupled PID
//! (examples/two_link_planar/controller_pid.toml, h = 1 ms) as
//! [`sampled_closed_loop`] does; the dominant eigenvalue gives the growth
//! rate ln|z|/h [1/s]. The same is done for the frozen reduced models the
//! AMI fidelity integrates, formed at t with the basis of t (Ṫ = 0):
//!
//! - plain (MDM): T = [I_P 0; 0 Φ_n], Φ_n the n lowest joints-locked modes of
//!   (K_S,SS, M0,SS), K_S = ½(K + Kᵀ) on the flexible DOFs S, the joints P
//!   physical;
//! - augmented (the MAM instances' basis): T = [I_P 0 0; 0 Φ_n Ψ] with the
//!   static correction vectors ψ_p = K_S,SS⁻¹ M0,Sp M0-orthonormalised
//!   against Φ_n.
//!
//! Printed: per n, the largest growth rate over the times and where, and the
//! joints-free natural frequencies (√eig(K̂, M̂) > 0) of the reduced model
//! near the Nyquist rate π/h against the full model's.
//!
//! `cargo run --release --example ami_mdm_eigen`
use std::path::Path;

use nalgebra::{DMatrix, SymmetricEigen};

use flexplant::engine::dense::symmetric_modes;
use flexplant::engine::scene::{load, Overrides};
use flexplant::freq::{dominant_eigenvalue, sampled_closed_loop, Controller, Frozen};
use flexplant::perturbation::export::{ExportOptions, Linearization};
use flexplant::perturbation::Stiffening;
use flexplant::scene::Scene;

const H: f64 = 1e-3;

/// The frozen model projected on the basis T (n × r).
fn project(fz: &Frozen, t: &DMatrix<f64>) -> Frozen {
    Frozen {
        t: fz.t,
        m: t.transpose() * &fz.m * t,
        c: t.transpose() * &fz.c * t,
        k: t.transpose() * &fz.k * t,
        bu: t.transpose() * &fz.bu,
        cy: &fz.cy * t,
        mee: fz.mee.clone(),
        outputs: fz.outputs.clone(),
    }
}

/// Basis T of n joints-locked modes (plain) or with the static correction
/// (augmented); `phys` the joint DOFs.
fn basis(fz: &Frozen, phys: &[usize], n: usize, augmented: bool) -> DMatrix<f64> {
    let nf = fz.n();
    let s: Vec<usize> = (0..nf).filter(|i| !phys.contains(i)).collect();
    let ns = s.len();
    let sub = |a: &DMatrix<f64>| -> Vec<f64> {
        let mut v = vec![0.0; ns * ns];
        for (i, &p) in s.iter().enumerate() {
            for (j, &q) in s.iter().enumerate() {
                v[i * ns + j] = a[(p, q)];
            }
        }
        v
    };
    let (_, phi) = symmetric_modes(&sub(&fz.k), &sub(&fz.m), ns).expect("modes");
    let mut cols: Vec<Vec<f64>> = (0..n)
        .map(|j| (0..ns).map(|a| phi[a * ns + j]).collect())
        .collect();
    if augmented {
        let mss = DMatrix::from_row_slice(ns, ns, &sub(&fz.m));
        let ks = DMatrix::from_row_slice(ns, ns, &sub(&fz.k));
        let ks = 0.5 * (&ks + ks.transpose());
        let lu = ks.lu();
        for &p in phys {
            let rhs = DMatrix::from_fn(ns, 1, |i, _| fz.m[(s[i], p)]);
            let mut psi = lu.solve(&rhs).expect("K_SS invertible");
            // M-orthonormalise against the columns so far (twice)
            for _ in 0..2 {
                for c in &cols {
                    let cv = DMatrix::from_column_slice(ns, 1, c);
                    let d = (cv.transpose() * &mss * &psi)[(0, 0)];
                    psi -= d * cv;
                }
            }
            let norm = (psi.transpose() * &mss * &psi)[(0, 0)].sqrt();
            cols.push((psi / norm).iter().copied().collect());
        }
    }
    let r = phys.len() + cols.len();
    let mut t = DMatrix::zeros(nf, r);
    for (i, &p) in phys.iter().enumerate() {
        t[(p, i)] = 1.0;
    }
    for (j, c) in cols.iter().enumerate() {
        for (a, &p) in s.iter().enumerate() {
            t[(p, phys.len() + j)] = c[a];
        }
    }
    t
}

/// Joints-free natural frequencies [rad/s] of a frozen model (the positive
/// ones of eig(K_sym, M)).
fn frequencies(fz: &Frozen) -> Vec<f64> {
    let n = fz.n();
    let m = 0.5 * (&fz.m + fz.m.transpose());
    let k = 0.5 * (&fz.k + fz.k.transpose());
    let l = m.cholesky().expect("M0 positive definite").l();
    let li = l.clone().try_inverse().expect("invertible");
    let a = &li * k * li.transpose();
    let ev = SymmetricEigen::new(0.5 * (&a + a.transpose())).eigenvalues;
    let mut w: Vec<f64> = (0..n)
        .map(|i| ev[i])
        .filter(|&v| v > 1e-6)
        .map(f64::sqrt)
        .collect();
    w.sort_by(f64::total_cmp);
    w
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = Scene::load(&root.join("examples/two_link_planar/scene.toml")).expect("scene");
    let ms = load(&s, &Overrides::default()).expect("mechanism");
    let na = ms.mechanism.n_actuators();
    let opts = ExportOptions {
        stiffening: Stiffening::Full,
        kp: vec![0.0; na],
        internal_excitation: true,
        grid: 0.005,
        t_end: ms.simulation.t_end,
    };
    let lz = Linearization::build(&ms, &opts).expect("linearisation");
    let ctl = Controller::load(&root.join("examples/two_link_planar/controller_pid.toml"))
        .expect("controller");
    let times: Vec<f64> = (0..=30).map(|k| 0.05 * k as f64).collect();
    let frozen: Vec<Frozen> = times.iter().map(|&t| Frozen::at(&lz, t)).collect();
    let phys: Vec<usize> = (0..frozen[0].n())
        .filter(|&q| (0..na).any(|a| frozen[0].bu[(q, a)] != 0.0))
        .collect();
    let worst = |f: &dyn Fn(&Frozen) -> Frozen| {
        let mut w = (f64::NEG_INFINITY, 0.0, 0.0);
        for fz in &frozen {
            let cl = sampled_closed_loop(&f(fz), &ctl, H).expect("closed loop");
            let (_, g, om) = dominant_eigenvalue(&cl, H);
            if g > w.0 {
                w = (g, fz.t, om);
            }
        }
        w
    };
    let nyq = std::f64::consts::PI / H;
    let at = |fz: &Frozen| {
        let w = frequencies(fz);
        w.iter()
            .filter(|&&x| x > 300.0 && x < 2.5 * nyq)
            .map(|x| format!("{x:.0}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let i034 = times
        .iter()
        .position(|&t| (t - 0.35).abs() < 1e-9)
        .unwrap_or(0);
    let (g, t, om) = worst(&|fz: &Frozen| fz.clone());
    println!(
        "sampled closed loop, PID ω_b = 12 rad/s at h = {H} s (Nyquist {nyq:.0} rad/s), t = 0 … 1.5 s"
    );
    println!(
        "full model ({} DOFs): max growth {g:+.3} 1/s at t = {t:.2} s ({om:.0} rad/s); \
         joints-free frequencies 300…{:.0} rad/s at t = 0.35 s: {}",
        frozen[0].n(),
        2.5 * nyq,
        at(&frozen[i034])
    );
    println!("  n | plain (MDM) max growth [1/s] at t, ω | augmented (MAM basis) | plain ω at 0.35 s | augmented ω at 0.35 s");
    for n in 1..=6 {
        let plain = |fz: &Frozen| project(fz, &basis(fz, &phys, n, false));
        let aug = |fz: &Frozen| project(fz, &basis(fz, &phys, n, true));
        let (gp, tp, op) = worst(&plain);
        let (ga, ta, oa) = worst(&aug);
        println!(
            "{n:3} | {gp:+9.3} at {tp:.2} s, {op:5.0} rad/s | {ga:+9.3} at {ta:.2} s, {oa:5.0} rad/s | {} | {}",
            at(&plain(&frozen[i034])),
            at(&aug(&frozen[i034]))
        );
    }
}
