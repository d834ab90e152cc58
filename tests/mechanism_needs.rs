//! [`Needs`] (issue 12, "work only for what the parameters ask for"): a
//! nonlinear instance told which outputs are read leaves out the work of
//! the others (the linearisation and frequency tables along the experiment,
//! the nominal kinematics of the point deviations) and steps exactly as the
//! instance with every output: the outputs it still writes are the same bit
//! for bit, the ones it left out are NaN, and it stores the first grid
//! interval of the tables only.

use flexplant::mechanism::{Fidelity, MechanismModel, Needs};
use flexplant::plant::{NoLog, PlantInstance, PlantModel};

mod example_support;

use example_support::model;

/// Every variable's value after each of `steps` nonlinear steps of h [s]
/// from t = 0 (experiment [0, steps·h]), and the stored grid points.
fn run(m: &MechanismModel, needs: Needs, h: f64, steps: usize) -> (Vec<Vec<f64>>, usize) {
    let d = m.description();
    let mut v = m.start_values();
    v[d.value_reference("fidelity").expect("fidelity")] = Fidelity::Nonlinear.item();
    let mut inst = m.new_instance();
    inst.set_needs(needs);
    inst.set_experiment(0.0, Some(steps as f64 * h));
    inst.initialize(0.0, &mut v).expect("initialize");
    let mut rows = vec![v.clone()];
    for k in 0..steps {
        inst.do_step(k as f64 * h, h, &mut v, &mut NoLog)
            .unwrap_or_else(|e| panic!("step {k}: {e:?}"));
        rows.push(v.clone());
    }
    (rows, inst.stored_points().0)
}

/// Compare the runs variable by variable: `left_out(name)` must be NaN in
/// `lean` and finite in `full` (from the first step on), every other
/// variable equal bit for bit.
fn compare(
    m: &MechanismModel,
    full: &[Vec<f64>],
    lean: &[Vec<f64>],
    left_out: &dyn Fn(&str) -> bool,
) -> usize {
    let d = m.description();
    let mut nan = 0;
    for (k, (f, l)) in full.iter().zip(lean).enumerate() {
        for (i, var) in d.variables.iter().enumerate() {
            if left_out(&var.name) {
                assert!(l[i].is_nan(), "{} at step {k}: {}", var.name, l[i]);
                assert!(f[i].is_finite(), "{} at step {k}: {}", var.name, f[i]);
                nan += 1;
            } else {
                assert_eq!(f[i].to_bits(), l[i].to_bits(), "{} at step {k}", var.name);
            }
        }
    }
    nan
}

#[test]
fn without_tables_and_nominal_positions_the_spin_up_steps_the_same_and_stores_one_grid_interval() {
    let m = model("one_link");
    // 1.5 s in steps of 10 ms: many grid intervals of the default grid
    let (full, stored_full) = run(&m, Needs::ALL, 0.01, 150);
    let lean_needs = Needs {
        tables: false,
        nominal_positions: false,
    };
    let (lean, stored_lean) = run(&m, lean_needs, 0.01, 150);
    assert_eq!(stored_lean, 2, "the first grid interval only");
    assert!(
        stored_full > 10,
        "the full run tabulates 1.5 s: {stored_full}"
    );
    // the hub is prescribed: dtau is its reaction minus the tabulated τ0
    let left_out = |n: &str| {
        n.starts_with("omega[")
            || n.starts_with("dtau[")
            || n.ends_with(".dx")
            || n.ends_with(".dy")
    };
    let nan = compare(&m, &full, &lean, &left_out);
    assert!(nan > 0, "some outputs were left out");
}

#[test]
fn without_tables_the_two_link_arm_steps_the_same_with_its_exact_nominal_outputs() {
    let m = model("two_link_planar");
    // 0.3 s in steps of 1 ms (60 intervals of the 5 ms grid)
    let (full, _) = run(&m, Needs::ALL, 0.001, 300);
    let lean_needs = Needs {
        tables: false,
        nominal_positions: true,
    };
    let (lean, stored) = run(&m, lean_needs, 0.001, 300);
    assert_eq!(stored, 2);
    // actuated joints: dtau, Mee, u0 and the point deviations stay exact
    let nan = compare(&m, &full, &lean, &|n| n.starts_with("omega["));
    assert!(nan > 0);
}
