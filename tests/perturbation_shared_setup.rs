//! Instances of one mechanism model share its immutable set-up: a second
//! instance with the same grid and start builds no linearisation tables
//! (counted, not timed) and steps bit for bit like the first; another grid
//! builds its own.

use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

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
