//! Diagnosis (not a test): the spatial arm's sampled closed loop
//! (examples/arm3d/scene.toml, the law of closed_loop.py: decoupled PID,
//! ω_b = 12 rad/s, ζ = 0.8, h = 1 ms, Kp inside the plant and added back by
//! the controller) around the reduced models of the AMI with the proportional
//! action inside the plant (every DOF modal), by the frozen sampled
//! closed-loop eigenvalues ([`sampled_closed_loop`], exact zero-order hold),
//! as examples/ami_mdm_eigen.rs does for the planar case.
//!
//! At grid times t the perturbation model is frozen ([`Frozen::at`], K
//! without Kp) and projected on a basis T formed with K_S = ½(K + Kᵀ) +
//! diag(Kp) (Kp[i] = ω_b² M̄ee0,ii(0)): the Kp that the plant carries and
//! the controller adds back cancel in the loop, so the loop is the plain PID
//! around TᵀMT, TᵀCT, TᵀKT. Bases (Ṫ = 0):
//!
//! - plain (MDM, excitation): the n lowest modes Φ_n of (K_S, M0);
//! - augmented, depth d: Φ_n and d blocks of the block Krylov sequence
//!   K_S⁻¹ B_a, (K_S⁻¹ M0) K_S⁻¹ B_a, … (one vector per actuator and block,
//!   load-dependent Ritz vectors), M0-orthonormalised against Φ_n and each
//!   other; d = 1: the static vectors only; `modeCorrection = acceleration`
//!   uses d = 3 (`StaticShapes::Actuators`).
//!
//! Printed: per n, the largest growth rate ln|z|/h [1/s] over the times and
//! where (with its frequency), plain and for d = 1, 2, 3, and the Ritz
//! frequencies of the d = 1 model above 1000 rad/s at t = 0.15 s (sampling
//! rate 2π/h = 6283 rad/s).
//!
//!   cargo run --release --example ami_mam_arm_eigen
use std::path::Path;

use nalgebra::{DMatrix, SymmetricEigen};

use flexplant::engine::dense::symmetric_modes;
use flexplant::engine::scene::{load, Overrides};
use flexplant::freq::{
    dominant_eigenvalue, sampled_closed_loop, Controller, ControllerKind, Frozen,
};
use flexplant::perturbation::export::{ExportOptions, Linearization};
use flexplant::perturbation::Stiffening;
use flexplant::scene::Scene;

const H: f64 = 1e-3;
const OMEGA_B: f64 = 12.0;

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

/// K_S = ½(K + Kᵀ) + diag(Kp) on the actuated DOFs.
fn k_with_kp(fz: &Frozen, kp: &[f64]) -> DMatrix<f64> {
    let mut k = 0.5 * (&fz.k + fz.k.transpose());
    for (a, &kpa) in kp.iter().enumerate() {
        for q in 0..fz.n() {
            if fz.bu[(q, a)] != 0.0 {
                k[(q, q)] += kpa * fz.bu[(q, a)];
            }
        }
    }
    k
}

/// n modes of (K_S, M), plus `depth` Krylov blocks from K_S⁻¹ B.
fn basis(fz: &Frozen, kp: &[f64], n: usize, depth: usize) -> DMatrix<f64> {
    let nf = fz.n();
    let ks = k_with_kp(fz, kp);
    let ms = 0.5 * (&fz.m + fz.m.transpose());
    let (_, phi) = symmetric_modes(ks.as_slice(), ms.as_slice(), nf).expect("modes");
    // (symmetric matrices: column-major = row-major)
    let mut cols: Vec<DMatrix<f64>> = (0..n)
        .map(|j| DMatrix::from_fn(nf, 1, |a, _| phi[a * nf + j]))
        .collect();
    {
        let lu = ks.clone().lu();
        let mut prev: Vec<DMatrix<f64>> = (0..fz.n_act())
            .map(|a| DMatrix::from_fn(nf, 1, |q, _| fz.bu[(q, a)]))
            .collect();
        for level in 0..depth {
            let mut next = Vec::new();
            for load in &prev {
                if cols.len() >= nf {
                    break;
                }
                let rhs = if level == 0 { load.clone() } else { &ms * load };
                let mut psi = lu.solve(&rhs).expect("K_S invertible");
                let norm0 = (psi.transpose() * &ms * &psi)[(0, 0)].sqrt();
                for _ in 0..2 {
                    for c in &cols {
                        let d = (c.transpose() * &ms * &psi)[(0, 0)];
                        psi -= d * c;
                    }
                }
                let norm = (psi.transpose() * &ms * &psi)[(0, 0)].sqrt();
                if norm > 1e-8 * norm0 {
                    cols.push(&psi / norm);
                    next.push(psi / norm);
                }
            }
            prev = next;
        }
    }
    DMatrix::from_fn(nf, cols.len(), |a, j| cols[j][(a, 0)])
}

/// Natural frequencies [rad/s] of (TᵀK_S T, TᵀMT).
fn ritz(fz: &Frozen, kp: &[f64], t: &DMatrix<f64>) -> Vec<f64> {
    let m = t.transpose() * 0.5 * (&fz.m + fz.m.transpose()) * t;
    let k = t.transpose() * k_with_kp(fz, kp) * t;
    let l = m.cholesky().expect("M positive definite").l();
    let li = l.try_inverse().expect("invertible");
    let a = &li * k * li.transpose();
    let ev = SymmetricEigen::new(0.5 * (&a + a.transpose())).eigenvalues;
    let mut w: Vec<f64> = ev.iter().map(|&v| v.max(0.0).sqrt()).collect();
    w.sort_by(f64::total_cmp);
    w
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = Scene::load(&root.join("examples/arm3d/scene.toml")).expect("scene");
    let ms = load(&s, &Overrides::default()).expect("mechanism");
    let na = ms.mechanism.n_actuators();
    let opts = ExportOptions {
        stiffening: Stiffening::Full,
        kp: vec![0.0; na],
        internal_excitation: true,
        grid: 0.005,
        t_end: 1.2,
    };
    let lz = Linearization::build(&ms, &opts).expect("linearisation");
    let ctl = Controller {
        name: "PID".into(),
        kind: ControllerKind::Pid {
            kp: OMEGA_B * OMEGA_B,
            ki: OMEGA_B.powi(3) / 10.0,
            kd: 1.6 * OMEGA_B,
        },
        decouple: true,
        sample_time: Some(H),
    };
    let times: Vec<f64> = (0..=24).map(|k| 0.05 * k as f64).collect();
    let frozen: Vec<Frozen> = times.iter().map(|&t| Frozen::at(&lz, t)).collect();
    let kp: Vec<f64> = (0..na)
        .map(|i| OMEGA_B * OMEGA_B * frozen[0].mee[(i, i)])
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
    let nf = frozen[0].n();
    let (g, t, om) = worst(&|fz: &Frozen| fz.clone());
    println!(
        "arm, Kp in the plant {kp:.2?} N m/rad, sampled PID ω_b = {OMEGA_B} rad/s at h = {H} s (2π/h = {:.0} rad/s), t = 0 … 1.2 s",
        2.0 * std::f64::consts::PI / H
    );
    println!("full model ({nf} DOFs): max growth {g:+.3} 1/s at t = {t:.2} s ({om:.0} rad/s)");
    let i015 = 3;
    println!(
        "  n | plain: max growth [1/s] at t, ω | depth 1 | depth 2 | depth 3 | depth-1 Ritz ω > 1000 rad/s at {:.2} s",
        times[i015]
    );
    for n in 1..=nf {
        let mut line = format!("{n:3}");
        for depth in 0..=3 {
            let (g, t, om) = worst(&|fz: &Frozen| project(fz, &basis(fz, &kp, n, depth)));
            line.push_str(&format!(" | {g:+8.3} at {t:.2} s, {om:4.0} rad/s"));
        }
        let w = ritz(&frozen[i015], &kp, &basis(&frozen[i015], &kp, n, 1));
        let hi: Vec<String> = w
            .iter()
            .filter(|&&x| x > 1000.0)
            .map(|x| format!("{x:.0}"))
            .collect();
        println!("{line} | {}", hi.join(" "));
    }
}
