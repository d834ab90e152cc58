//! The spatial arm's constrained natural frequencies (joints locked, issue
//! 10, slide 18) as `flexplant modes` reports them
//! ([`flexplant::cli::perturbation::frequencies`], full stiffening) at A
//! (t = 0) and B (t = 1 s) against a direct dense eigen-analysis written
//! here: the engine's M0 and K0 = ∂R/∂q (the dual tangent, Kεε + G0 + N0)
//! at the nominal configuration, restricted to the flexible DOFs, K
//! symmetrised, ω² the eigenvalues of M^{-1/2} K M^{-1/2} (M^{-1/2} from
//! the symmetric eigen-decomposition of M, not a Cholesky factor). The soft
//! arm's lowest lies in 40–100 rad/s.

use flexplant::cli::perturbation::frequencies;
use flexplant::engine::model::DofKind;
use flexplant::engine::scene::{load, Overrides};
use flexplant::perturbation::{Linearizer, Stiffening};
use flexplant::scene::Scene;
use nalgebra::DMatrix;

fn scene(variant: &str) -> flexplant::engine::scene::MechanismScene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/arm3d")
        .join(variant);
    load(&Scene::load(&path).expect("scene"), &Overrides::default()).expect("mechanism")
}

/// The `k` lowest constrained ω [rad/s] at t by the direct analysis.
fn direct(ms: &flexplant::engine::scene::MechanismScene, t: f64, k: usize) -> Vec<f64> {
    let mut lin = Linearizer::new(ms).expect("linearizer");
    let p = lin.at(t).expect("linearisation").clone();
    let n = ms.mechanism.n_dofs();
    let flex: Vec<usize> = (0..n)
        .filter(|&i| ms.mechanism.dofs()[i].kind == DofKind::Flexible)
        .collect();
    let nf = flex.len();
    let m = DMatrix::from_fn(nf, nf, |i, j| {
        0.5 * (p.m[flex[i] * n + flex[j]] + p.m[flex[j] * n + flex[i]])
    });
    let kk = DMatrix::from_fn(nf, nf, |i, j| {
        0.5 * (p.k_total[flex[i] * n + flex[j]] + p.k_total[flex[j] * n + flex[i]])
    });
    let me = m.symmetric_eigen();
    assert!(me.eigenvalues.min() > 0.0, "M0 positive definite");
    let inv_sqrt = DMatrix::from_diagonal(&me.eigenvalues.map(|l| 1.0 / l.sqrt()));
    let w = &me.eigenvectors * inv_sqrt * me.eigenvectors.transpose();
    let a = &w * kk * &w;
    let a = 0.5 * (&a + a.transpose());
    let mut l: Vec<f64> = a.symmetric_eigen().eigenvalues.iter().copied().collect();
    l.sort_by(f64::total_cmp);
    l[..k].iter().map(|x| x.sqrt()).collect()
}

#[test]
fn arm_constrained_frequencies_at_a_and_b_equal_a_direct_eigen_analysis_of_m0_k0() {
    for variant in ["scene.toml", "stiff.toml"] {
        let ms = scene(variant);
        let table = frequencies(&ms, 0.005, Stiffening::Full, 4).expect("frequencies");
        for (point, t) in [("A", 0.0), ("B", 1.0)] {
            let row = table
                .times
                .iter()
                .position(|&s| (s - t).abs() < 1e-12)
                .expect("grid time");
            let modes = &table.omega[row];
            let reference = direct(&ms, t, 4);
            eprintln!("{variant} at {point}: modes {modes:?} rad/s, direct {reference:?}");
            for (a, b) in modes.iter().zip(&reference) {
                assert!(
                    (a - b).abs() <= 1e-8 * b,
                    "{variant} at {point}: {a} vs {b}"
                );
            }
            if variant == "scene.toml" {
                assert!(
                    (40.0..100.0).contains(&reference[0]),
                    "soft lowest {} rad/s",
                    reference[0]
                );
            }
        }
    }
}
