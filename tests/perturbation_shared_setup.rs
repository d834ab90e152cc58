//! Instances of one mechanism model share its immutable set-up: a second
//! instance with the same grid and start builds no linearisation tables
//! (counted, not timed) and steps bit for bit like the first; another grid
//! builds its own.

use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

mod example_support;

fn model() -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two_link_planar/scene.toml");
    let mut s = Scene::load(&path).expect("scene");
    s.text = s.text.replace("t_end = 1.5 ", "t_end = 0.1 ");
    MechanismModel::from_scene(&s).expect("model")
}

/// de[1] after 50 steps of 1 ms of a fresh instance with `params`.
fn run(m: &MechanismModel, params: &[(&str, f64)]) -> f64 {
    let d = m.description();
    let vr = |n: &str| d.value_reference(n).expect("variable");
    let mut values = m.start_values();
    for (n, v) in params {
        values[vr(n)] = *v;
    }
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    for k in 0..50 {
        values[vr("du[1]")] = 0.1 * (k as f64 * 0.3).sin();
        inst.do_step(k as f64 * 1e-3, 1e-3, &mut values, &mut NoLog)
            .expect("step");
    }
    values[vr("de[1]")]
}

#[test]
fn a_second_instance_with_the_same_parameters_builds_no_tables() {
    let m = model();
    assert_eq!(m.table_builds(), 0);
    for fidelity in [2.0, 3.0, 1.0] {
        let p = [("fidelity", fidelity)];
        let first = run(&m, &p);
        let second = run(&m, &p);
        assert_eq!(
            m.table_builds(),
            1,
            "fidelity {fidelity}: tables built once"
        );
        assert!(
            first != 0.0 && first.to_bits() == second.to_bits(),
            "{first} vs {second}"
        );
    }
    run(&m, &[("fidelity", 2.0), ("grid", 0.01)]);
    assert_eq!(m.table_builds(), 2, "another grid builds its own tables");
}

/// The memory report counts what is allocated, and the linearisation
/// tables hold their matrices without slack: M0, C0, G0, N0 (4 n² doubles)
/// plus σ0, u0, τ0, x0 and the output rows of a grid point, together at
/// most 1.6× the four matrices (1.15× measured; a doubled allocation would
/// fail), allocated once (a second instance adds no table set).
#[test]
fn the_shared_tables_hold_their_matrices_without_slack() {
    let m = model();
    assert!(
        m.table_bytes().is_empty(),
        "nothing built before an instance"
    );
    run(&m, &[("fidelity", 2.0)]);
    let n = 18; // the two-link scene: 2 joints + 2 links × 4 beams × 2
    assert_eq!(m.matrix_bytes_per_point(), 3 * 8 * n * n);
    let sets = m.table_bytes();
    let lin: Vec<_> = sets
        .iter()
        .filter(|t| t.name.starts_with("linearisation"))
        .collect();
    assert_eq!(lin.len(), 1, "{sets:?}");
    let matrices = (4 * 8 * n * n) as f64;
    let per_point = lin[0].per_point();
    assert!(
        per_point >= matrices && per_point <= 1.6 * matrices,
        "{per_point} B per point against {matrices} B of M0, C0, G0, N0"
    );
    // 0.1 s on the default 5 ms grid (+ the rest after the motion)
    assert!(lin[0].points >= 21, "{}", lin[0].points);
    run(&m, &[("fidelity", 3.0)]);
    let after = m.table_bytes();
    for part in [
        "AMI: LTV data",
        "AMI: modal track",
        "reduced model",
        "output map",
    ] {
        assert!(
            after.iter().any(|t| t.name.contains(part) && t.bytes > 0),
            "{part} in {after:?}"
        );
    }
    run(&m, &[("fidelity", 3.0)]);
    assert_eq!(m.table_bytes(), after, "a second instance adds nothing");
}

/// The spatial arm with the static start free under u0 and the Kp springs
/// (`start = "static_free"`, where the start depends on Kp), short.
fn arm_model() -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
    let mut s = Scene::load(&path).expect("scene");
    s.text = s
        .text
        .replace("t_end = 2.0 ", "t_end = 0.05 ")
        .replace("[simulation]\n", "[simulation]\nstart = \"static_free\"\n");
    MechanismModel::from_scene(&s).expect("model")
}

/// Every value after initialising a nonlinear instance of `m` with Kp.
fn nonlinear_start_values(m: &MechanismModel, kp: f64) -> Vec<f64> {
    let d = m.description();
    let vr = |n: &str| d.value_reference(n).expect("variable");
    let mut values = m.start_values();
    values[vr("fidelity")] = 1.0;
    for a in 1..=3 {
        values[vr(&format!("Kp[{a}]"))] = kp;
    }
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    values
}

/// The nonlinear fidelity's start (a static equilibrium, solved by Newton)
/// is kept per model, t0 and Kp: a second instance starts from the same
/// bits, and an instance with other gains from its own start, as in a
/// fresh model (a start kept per model and t0 alone would fail here).
#[test]
fn a_second_nonlinear_instance_starts_from_the_kept_start_of_its_own_gains() {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let m = arm_model();
    let soft = nonlinear_start_values(&m, 0.0);
    assert_eq!(bits(&nonlinear_start_values(&m, 0.0)), bits(&soft));
    let stiff = nonlinear_start_values(&m, 2e3);
    let fresh = nonlinear_start_values(&arm_model(), 2e3);
    assert_eq!(bits(&stiff), bits(&fresh));
    let tip = m.description().value_reference("tip.dz").expect("tip.dz");
    assert!(
        soft[tip] != stiff[tip],
        "the start depends on Kp: {}",
        soft[tip]
    );
}

/// Stepping past the last grid point into the rest of the nominal motion
/// (the two-link arm rests from about 1 s; its tables end two grid steps
/// later) neither extends nor copies the tables another instance shares
/// (`Perturbation::cover`; it once cloned them, 2.4 MB, on every instance's
/// first step past their end).
#[test]
fn covering_a_time_in_the_rest_of_the_motion_keeps_the_shared_tables() {
    let (_, mut pert) = example_support::perturbation("two_link_planar");
    let shared = pert.tab.clone();
    let (t_last, len) = (shared.t_last(), shared.len());
    assert!(
        shared.rest_end.is_some() && t_last < 1.5,
        "rests before 1.5 s"
    );
    for t in [t_last, t_last + 0.1, 1.5, 10.0] {
        pert.cover(t).expect("covered");
        assert!(
            std::sync::Arc::ptr_eq(&pert.tab, &shared),
            "t = {t} s: the tables were copied"
        );
        assert_eq!(pert.tab.len(), len, "t = {t} s: the tables grew");
    }
}
