//! Held (zero-order-hold) inputs: the response of every fidelity of the
//! mechanism FMU to inputs that jump at the communication points is
//! second-order accurate in the internal step (the accelerations are
//! re-solved for the new inputs at each communication point), and the
//! two-link arm's sampled closed loop stays stable and agrees with the full
//! model for the AMI with the static correction of the joint coupling (MAM)
//! from one mode on.

use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

fn two_link(t_end: f64) -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two_link_planar/scene.toml");
    let mut s = Scene::load(&path).expect("scene");
    s.text = s.text.replace("t_end = 1.5 ", &format!("t_end = {t_end} "));
    MechanismModel::from_scene(&s).expect("model")
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// Value references of de[1], de[2] and du[1], du[2].
fn joints(m: &MechanismModel) -> ([usize; 2], [usize; 2]) {
    (
        [vr(m, "de[1]"), vr(m, "de[2]")],
        [vr(m, "du[1]"), vr(m, "du[2]")],
    )
}

fn set(m: &MechanismModel, values: &mut [f64], params: &[(&str, f64)]) {
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
}

/// Communication step [s].
const H: f64 = 1e-3;

/// Open loop: δu [N m] held over communication steps of H = 1 ms (0.2 s), a
/// different value in every step (a sampled two-tone signal), `max_step`
/// sub-steps; returns de[1], de[2] [rad] at every communication point.
fn held_input_run(m: &MechanismModel, params: &[(&str, f64)], max_step: f64) -> Vec<[f64; 2]> {
    let (h, steps) = (H, 200);
    let mut values = m.start_values();
    set(m, &mut values, params);
    set(m, &mut values, &[("maxStep", max_step)]);
    let (de, du) = joints(m);
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    let mut out = Vec::new();
    for k in 0..steps {
        let t = k as f64 * h;
        values[du[0]] = 0.4 * (37.0 * t).sin() + 0.2 * (k % 3) as f64;
        values[du[1]] = -0.15 * (53.0 * t).cos();
        inst.do_step(t, h, &mut values, &mut NoLog).expect("step");
        out.push([values[de[0]], values[de[1]]]);
    }
    out
}

fn max_diff(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| [(x[0] - y[0]).abs(), (x[1] - y[1]).abs()])
        .fold(0.0, f64::max)
}

/// The max |δe| error against maxStep = H/`reference` at maxStep = H/d for
/// the divisors `d`; each halving must divide it by 3.2…5 (second order: 4;
/// without re-solving the accelerations at the input jumps: 2.1…2.4). The
/// joint-dominated modes up to ~3·10³ rad/s are resolved from H/2 on; the
/// nonlinear fidelity's Newton tolerance (rtol 1e-9) accumulates to ~3e-7
/// rad over the 3200 steps of H/16, so it is checked against H/16 at H/2
/// and H/4 only.
fn assert_second_order(name: &str, params: &[(&str, f64)], reference: f64, divisors: &[f64]) {
    let m = two_link(0.2);
    let reference = held_input_run(&m, params, H / reference);
    let errors: Vec<f64> = divisors
        .iter()
        .map(|d| max_diff(&held_input_run(&m, params, H / d), &reference))
        .collect();
    let ratios: Vec<f64> = errors.windows(2).map(|w| w[0] / w[1]).collect();
    println!(
        "{name}: max |δe| error [rad] at maxStep = H/{divisors:?}: {:?}, ratios {ratios:.2?}",
        errors
            .iter()
            .map(|e| format!("{e:.3e}"))
            .collect::<Vec<_>>()
    );
    for r in ratios {
        assert!(
            (3.2..5.0).contains(&r),
            "{name}: error ratio {r} per halving of the step (second order: 4; the stale accelerations of a held input give 2)"
        );
    }
}

#[test]
fn perturbation_response_to_held_input_jumps_is_second_order() {
    assert_second_order("perturbation", &[("fidelity", 2.0)], 32.0, &[2.0, 4.0, 8.0]);
}

#[test]
fn ami_response_to_held_input_jumps_is_second_order() {
    assert_second_order(
        "ami (MAM, 4 modes)",
        &[("fidelity", 3.0), ("modes", 4.0), ("modeCorrection", 2.0)],
        32.0,
        &[2.0, 4.0, 8.0],
    );
}

#[test]
fn nonlinear_response_with_kp_inside_the_plant_is_second_order() {
    // Kp is an implicit joint spring towards e0(t) in the nonlinear engine
    // (held explicitly over a sub-step, it was first order: ratio 2.2).
    assert_second_order(
        "nonlinear, Kp = (60, 15)",
        &[("fidelity", 1.0), ("Kp[1]", 60.0), ("Kp[2]", 15.0)],
        16.0,
        &[2.0, 4.0],
    );
}

#[test]
fn nonlinear_response_to_held_input_jumps_is_second_order() {
    assert_second_order("nonlinear", &[("fidelity", 1.0)], 16.0, &[2.0, 4.0]);
}

/// Inputs that jump at some communication points and repeat at others.
fn input_at(k: usize) -> [f64; 2] {
    let held = (k / 3) as f64; // changes every third step
    [0.3 * (0.7 * held).sin(), -0.1 * (1.3 * held).cos()]
}

#[test]
fn restored_state_continues_bit_identically_with_repeating_and_jumping_inputs() {
    // The re-solve at an input jump depends on the held input before it: a
    // restored instance (a fresh one, as in another process) must hold the
    // saved input and continue exactly like the original.
    let m = two_link(0.1);
    let (de, du) = joints(&m);
    for params in [
        vec![("fidelity", 1.0)],
        vec![("fidelity", 2.0)],
        vec![("fidelity", 3.0), ("modes", 2.0), ("modeCorrection", 2.0)],
        vec![("fidelity", 3.0), ("modes", 2.0), ("modeCorrection", 1.0)],
        vec![("fidelity", 1.0), ("Kp[1]", 60.0), ("Kp[2]", 15.0)],
    ] {
        let mut values = m.start_values();
        set(&m, &mut values, &params);
        let mut a = m.instantiate();
        a.initialize(0.0, &mut values).expect("initialize");
        // every value after the step: de, tip, dtau, Mee, u0, ω, …
        let step = |inst: &mut Box<dyn flexplant::plant::PlantInstance>,
                    values: &mut Vec<f64>,
                    k: usize| {
            let u = input_at(k);
            values[du[0]] = u[0];
            values[du[1]] = u[1];
            inst.do_step(k as f64 * H, H, values, &mut NoLog)
                .expect("step");
            assert!(values[de[0]] != 0.0);
            values.clone()
        };
        for k in 0..10 {
            step(&mut a, &mut values, k);
        }
        let mut saved = Vec::new();
        a.save_state(&mut saved);
        let mut values_b = values.clone();
        let original: Vec<Vec<f64>> = (10..30).map(|k| step(&mut a, &mut values, k)).collect();
        let mut b = m.instantiate();
        let mut init = m.start_values();
        set(&m, &mut init, &params);
        b.initialize(0.0, &mut init).expect("initialize b");
        // b has held other inputs before the restore
        step(&mut b, &mut init, 4);
        b.restore_state(&saved).expect("restore");
        let restored: Vec<Vec<f64>> = (10..30).map(|k| step(&mut b, &mut values_b, k)).collect();
        assert_eq!(original, restored, "{params:?}");
    }
}

#[test]
fn an_input_set_before_initialisation_acts_like_one_that_jumps_at_the_first_step() {
    // Held from t0 either way: given to initialize (accelerations consistent
    // with it from the start) or set at the first communication point (the
    // jump re-solves them).
    let m = two_link(0.05);
    let (de, du) = joints(&m);
    for params in [
        vec![("fidelity", 1.0)],
        vec![("fidelity", 2.0)],
        vec![("fidelity", 3.0), ("modes", 3.0), ("modeCorrection", 2.0)],
    ] {
        let run = |at_init: bool| {
            let mut values = m.start_values();
            set(&m, &mut values, &params);
            if at_init {
                values[du[0]] = 0.5;
                values[du[1]] = -0.2;
            }
            let mut inst = m.instantiate();
            inst.initialize(0.0, &mut values).expect("initialize");
            values[du[0]] = 0.5;
            values[du[1]] = -0.2;
            (0..20)
                .map(|k| {
                    inst.do_step(k as f64 * H, H, &mut values, &mut NoLog)
                        .expect("step");
                    [values[de[0]], values[de[1]]]
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = (run(true), run(false));
        let scale = a.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
        let gap = max_diff(&a, &b);
        println!("{params:?}: max |δe| {scale:.3e} rad, gap {gap:.1e}");
        assert!(scale > 1e-6, "the input moves the joints: {scale}");
        assert!(gap < 1e-9 * scale, "{params:?}: gap {gap} of {scale}");
    }
}
