//! The spatial arm's sampled PID loop with the FMU's own integration step:
//! the closed-loop map of [`GenAlpha`] (input re-solved at each sample by
//! [`GenAlpha::reaccelerate`], then N equal sub-steps with the input held)
//! against the exact zero-order hold of [`sampled_closed_loop`], on the
//! perturbation model frozen at A. One step per sample destabilises the
//! loop that the exact hold keeps stable; N ≥ 2 (the default maxStep = h/4
//! gives N = 4) reproduces the exact eigenvalue. The same map in numpy:
//! `examples/arm3d/discrete_map.py`.

use std::cell::RefCell;
use std::path::PathBuf;

use flexplant::freq::{dominant_eigenvalue, sampled_closed_loop, Controller, Frozen};
use flexplant::integrator::{GenAlpha, GenAlphaParams, GenAlphaState, SecondOrderSystem};
use flexplant::perturbation::export::{ExportOptions, Linearization};
use flexplant::perturbation::Stiffening;
use nalgebra::DMatrix;

/// M q̈ + C q̇ + K q = Bu u with the frozen matrices and a settable held u.
struct Held<'a> {
    fz: &'a Frozen,
    u: RefCell<Vec<f64>>,
}

impl SecondOrderSystem for Held<'_> {
    fn dofs(&self) -> usize {
        self.fz.n()
    }
    fn matrices(&self, _t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
        let n = self.fz.n();
        for r in 0..n {
            for s in 0..n {
                m[r * n + s] = self.fz.m[(r, s)];
                c[r * n + s] = self.fz.c[(r, s)];
                k[r * n + s] = self.fz.k[(r, s)];
            }
        }
    }
    fn force(&self, _t: f64, f: &mut [f64]) {
        let u = self.u.borrow();
        for (r, fr) in f.iter_mut().enumerate() {
            *fr = (0..u.len()).map(|a| self.fz.bu[(r, a)] * u[a]).sum();
        }
    }
    fn time_invariant(&self) -> bool {
        true
    }
}

/// The closed-loop map of the sampled decoupled PID (the discrete law of
/// `flexplant::freq`: I_k = I_{k−1} + h e_k, v = Kp e + Ki I + Kd (e_k −
/// e_{k−1})/h, δu = −M̄ee0 v) with `substeps` generalised-α steps per
/// sample; state [q, q̇, q̈, a, I_{k−1}, e_{k−1}].
fn ga_closed_loop(fz: &Frozen, gains: [f64; 3], h: f64, substeps: usize) -> DMatrix<f64> {
    let (n, na) = (fz.n(), fz.n_act());
    let [kp, ki, kd] = gains;
    let sys = Held {
        fz,
        u: RefCell::new(vec![0.0; na]),
    };
    let dim = 4 * n + 2 * na;
    let mut ga = GenAlpha::new(n, GenAlphaParams::from_rho_inf(0.9).unwrap());
    let mut map = DMatrix::zeros(dim, dim);
    for col in 0..dim {
        let mut z = vec![0.0; dim];
        z[col] = 1.0;
        let mut st = GenAlphaState::zeros(n);
        for (j, v) in [&mut st.q, &mut st.qd, &mut st.qdd, &mut st.a]
            .into_iter()
            .enumerate()
        {
            v.copy_from_slice(&z[j * n..(j + 1) * n]);
        }
        let e: Vec<f64> = (0..na)
            .map(|a| (0..n).map(|q| fz.bu[(q, a)] * st.q[q]).sum())
            .collect();
        let integral: Vec<f64> = (0..na).map(|a| z[4 * n + a] + h * e[a]).collect();
        let v: Vec<f64> = (0..na)
            .map(|a| kp * e[a] + ki * integral[a] + kd * (e[a] - z[4 * n + na + a]) / h)
            .collect();
        *sys.u.borrow_mut() = (0..na)
            .map(|r| -(0..na).map(|c| fz.mee[(r, c)] * v[c]).sum::<f64>())
            .collect();
        ga.reaccelerate(&sys, &mut st).unwrap();
        for j in 1..=substeps {
            ga.step_h(
                &sys,
                &mut st,
                h / substeps as f64,
                j as f64 * h / substeps as f64,
            )
            .unwrap();
        }
        let out = [&st.q, &st.qd, &st.qdd, &st.a, &integral, &e];
        for (r, x) in out.iter().flat_map(|v| v.iter()).enumerate() {
            map[(r, col)] = *x;
        }
    }
    // the same eigenvalues in the variables q, h q̇, h² q̈, h² a, I/h, e
    // (a similarity transform: balanced entries for the eigen-solver)
    let scale = |r: usize| {
        let block = if r < 4 * n {
            r / n
        } else {
            4 + (r - 4 * n) / na
        };
        [1.0, h, h * h, h * h, 1.0 / h, 1.0][block]
    };
    DMatrix::from_fn(dim, dim, |r, c| scale(r) * map[(r, c)] / scale(c))
}

#[test]
fn one_generalised_alpha_step_per_sample_destabilises_the_arm_loop_two_or_more_give_the_exact_hold()
{
    let scene = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
    let (ms, settings) = flexplant::cli::perturbation::load(&scene, &Default::default()).unwrap();
    let opts = ExportOptions {
        stiffening: Stiffening::Full,
        kp: vec![0.0; 3],
        internal_excitation: true,
        grid: settings.grid,
        t_end: 0.01,
    };
    let lz = Linearization::build(&ms, &opts).unwrap();
    let fz = Frozen::at(&lz, 0.0);
    let h = ms.simulation.step;
    let wb: f64 = 12.0;
    let gains = [wb * wb, wb.powi(3) / 10.0, 1.6 * wb];
    let c = Controller::parse(
        &format!(
            "[controller]\nkind = \"pid\"\nname = \"arm\"\nomega_b = {wb}\nzeta = 0.8\ndecouple = true\nsample_time = {h}\n"
        ),
        "test",
    )
    .unwrap();
    let (exact, _, _) = dominant_eigenvalue(&sampled_closed_loop(&fz, &c, h).unwrap(), h);
    let radius = |substeps| dominant_eigenvalue(&ga_closed_loop(&fz, gains, h, substeps), h).0;
    let (z1, z2, z4) = (radius(1), radius(2), radius(4));
    println!(
        "|z|: exact ZOH {:.5}, generalised-alpha N = 1: {:.5}, 2: {:.5}, 4: {:.5}",
        exact.norm(),
        z1.norm(),
        z2.norm(),
        z4.norm()
    );
    // the exact sampled loop is stable, slowly (the integral action)
    assert!(exact.norm() < 1.0 && exact.norm() > 0.99);
    // one step per sample: a sign-alternating (arg z near π) unstable mode
    assert!(z1.norm() > 1.1, "N = 1: |z| = {}", z1.norm());
    assert!(z1.arg().abs() > 2.0, "N = 1: arg z = {}", z1.arg());
    // two and four sub-steps: the exact hold's dominant eigenvalue
    for (n, z) in [(2, z2), (4, z4)] {
        assert!((z - exact).norm() < 1e-4, "N = {n}: z = {z}, exact {exact}");
    }
    // the scene's default maxStep gives at least 2 sub-steps at its h
    assert!((h / ms.simulation.max_step).ceil() >= 2.0);
}

#[test]
fn scene_max_step_is_the_fmu_default_max_step_and_defaults_to_the_simulation_step() {
    use flexplant::mechanism::MechanismModel;
    use flexplant::plant::PlantModel;
    use flexplant::scene::Scene;
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
    let scene = Scene::load(&path).unwrap();
    let max_step = |text: String| -> Result<f64, String> {
        let s = Scene::from_text(&path, text).map_err(|e| e.to_string())?;
        let m = MechanismModel::from_scene(&s).map_err(|e| e.to_string())?;
        let vr = m.description().value_reference("maxStep").unwrap();
        Ok(m.start_values()[vr])
    };
    assert_eq!(max_step(scene.text.clone()), Ok(0.00025));
    let without = scene.text.replace("max_step = 0.00025", "");
    assert_eq!(max_step(without), Ok(0.001));
    let bad = scene.text.replace("max_step = 0.00025", "max_step = 0.0");
    let err = max_step(bad).unwrap_err();
    assert!(err.contains("simulation.max_step"), "{err}");
}
