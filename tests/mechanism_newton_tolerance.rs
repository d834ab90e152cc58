//! The parameter `newtonTolerance` of the nonlinear fidelity (issue 12: "a
//! Newton tolerance that is a CLI/FMU parameter"), on the one_link spin-up
//! (examples/one_link, 30 s in the scene's 10 ms steps, the Simo–Vu-Quoc
//! beam, max deflection 0.578 m): the tip of a looser tolerance converges to
//! that of a tighter one, a looser tolerance takes fewer Newton iterations,
//! and the parameter changes nothing in the other fidelities.
//!
//! The bound of R = 1e-4 against 1e-9 is the figure for the same
//! spin-up ("1e-4 gave the same spin-up to 0.01 mm"); the independent
//! reference is the run at 1e-12, whose distance to 1e-9 estimates the error
//! of the default.

use flexplant::mechanism::{Fidelity, MechanismModel, Needs};
use flexplant::plant::{NoLog, PlantInstance, PlantModel};
use flexplant::scene::Scene;

fn model() -> MechanismModel {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/one_link/scene.toml");
    MechanismModel::from_scene(&Scene::load(&path).expect("scene")).expect("model")
}

/// The tip positions (x, y) [m] after every step of the scene's experiment
/// in `fidelity` at `newtonTolerance` = r, and the Newton iterations.
fn spin_up(m: &MechanismModel, fidelity: Fidelity, r: f64) -> (Vec<[f64; 2]>, Option<usize>) {
    let d = m.description();
    let vr = |n: &str| d.value_reference(n).unwrap_or_else(|| panic!("{n}"));
    let mut v = m.start_values();
    v[vr("fidelity")] = fidelity.item();
    v[vr("newtonTolerance")] = r;
    let (tx, ty) = (vr("tip.x"), vr("tip.y"));
    let h = d.default_experiment.step_size.expect("step");
    let steps = (d.default_experiment.stop_time / h).round() as usize;
    let mut inst = m.new_instance();
    // the nonlinear trajectory does not depend on which outputs are read
    // (tests/mechanism_needs.rs)
    if fidelity == Fidelity::Nonlinear {
        inst.set_needs(Needs {
            tables: false,
            nominal_positions: false,
        });
    }
    inst.set_experiment(0.0, Some(steps as f64 * h));
    inst.initialize(0.0, &mut v).expect("initialize");
    let mut tip = Vec::with_capacity(steps);
    for k in 0..steps {
        inst.do_step(k as f64 * h, h, &mut v, &mut NoLog)
            .unwrap_or_else(|e| panic!("R = {r}, step {k}: {e:?}"));
        tip.push([v[tx], v[ty]]);
    }
    (tip, inst.newton_iterations())
}

fn max_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

#[test]
fn a_looser_newton_tolerance_takes_fewer_iterations_and_the_tip_converges_monotonically() {
    let m = model();
    let (tip9, it9) = spin_up(&m, Fidelity::Nonlinear, 1e-9);
    let (tip4, it4) = spin_up(&m, Fidelity::Nonlinear, 1e-4);
    let (tip12, it12) = spin_up(&m, Fidelity::Nonlinear, 1e-12);
    let (it9, it4, it12) = (it9.unwrap(), it4.unwrap(), it12.unwrap());
    let (d4, d12) = (max_distance(&tip4, &tip9), max_distance(&tip12, &tip9));
    eprintln!("one_link spin-up: iterations {it4} (1e-4), {it9} (1e-9), {it12} (1e-12); max |tip - tip(1e-9)| {d4:.3e} m (1e-4), {d12:.3e} m (1e-12)");
    assert!(it4 < it9 && it9 < it12, "{it4} < {it9} < {it12}");
    assert!(d4 <= 1e-5, "1e-4 within 0.01 mm of 1e-9: {d4:.3e} m");
    assert!(
        d12 < d4,
        "1e-12 closer to 1e-9 than 1e-4: {d12:.3e} vs {d4:.3e} m"
    );
    // the tolerance is used: 1e-4 is not the run of 1e-9
    assert!(d4 > 0.0);
}

#[test]
fn the_perturbation_fidelity_ignores_the_newton_tolerance() {
    let m = model();
    let (a, ia) = spin_up(&m, Fidelity::Perturbation, 1e-9);
    let (b, _) = spin_up(&m, Fidelity::Perturbation, 1e-2);
    assert_eq!(ia, None);
    assert_eq!(a, b, "bit for bit");
}
