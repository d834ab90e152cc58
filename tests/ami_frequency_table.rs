//! The outputs `omega[r]` of the ami fidelity come from the AMI's own modal
//! analysis when its modal set is the frequency table's DOFs (issue 12: "the
//! frequencies from the modal analysis that AMI does anyway"), and from the
//! frequency table otherwise. Either way they are the perturbation
//! fidelity's, computed independently by `ModeTable::build` in a separate
//! model, bit for bit at every communication point: joints physical (the
//! flexible DOFs), Kp on every joint (every DOF), Kp on one joint only (the
//! sets differ: the table is computed), planar and spatial. And the reuse
//! itself: `AmiShared::mode_table` is `ModeTable::build` bit for bit where
//! the sets coincide and declines (None) where they do not.

use flexplant::cli::perturbation::{prepare, RunOptions};
use flexplant::engine::model::DofKind;
use flexplant::mechanism::ami::{AmiKey, AmiShared};
use flexplant::mechanism::Fidelity;
use flexplant::perturbation::modes::{active_dofs, ModeTable};
use flexplant::perturbation::Settings;
use flexplant::plant::{NoLog, PlantInstance, PlantModel};
use flexplant::scene::Scene;

mod example_support;

use example_support::model;

/// `omega[r]` after each of `steps` steps of h [s] from t = 0, in a model
/// of its own (nothing shared with another run), with Kp per actuator.
fn omegas(example: &str, fidelity: Fidelity, kp: &[f64], h: f64, steps: usize) -> Vec<Vec<f64>> {
    let m = model(example);
    let d = m.description();
    let mut v = m.start_values();
    v[d.value_reference("fidelity").expect("fidelity")] = fidelity.item();
    for (a, &k) in kp.iter().enumerate() {
        v[d.value_reference(&format!("Kp[{}]", a + 1)).expect("Kp")] = k;
    }
    let vr: Vec<usize> = (1..)
        .map_while(|r| d.value_reference(&format!("omega[{r}]")))
        .collect();
    assert!(!vr.is_empty(), "{example}: no omega outputs");
    let mut inst = m.new_instance();
    inst.set_experiment(0.0, Some(steps as f64 * h));
    inst.initialize(0.0, &mut v).expect("initialize");
    let mut rows = vec![vr.iter().map(|&i| v[i]).collect::<Vec<f64>>()];
    for k in 0..steps {
        inst.do_step(k as f64 * h, h, &mut v, &mut NoLog)
            .unwrap_or_else(|e| panic!("{example} {fidelity:?} step {k}: {e:?}"));
        rows.push(vr.iter().map(|&i| v[i]).collect());
    }
    rows
}

fn assert_same(example: &str, kp: &[f64], h: f64, steps: usize) {
    let pert = omegas(example, Fidelity::Perturbation, kp, h, steps);
    let ami = omegas(example, Fidelity::Ami, kp, h, steps);
    for (k, (p, a)) in pert.iter().zip(&ami).enumerate() {
        for (r, (x, y)) in p.iter().zip(a).enumerate() {
            assert!(
                x.is_finite() && *x != 0.0,
                "{example} Kp {kp:?}: omega[{}] = {x}",
                r + 1
            );
            assert_eq!(
                x.to_bits(),
                y.to_bits(),
                "{example} Kp {kp:?}: omega[{}] at step {k}: perturbation {x}, ami {y}",
                r + 1
            );
        }
    }
}

#[test]
fn the_ami_frequencies_are_the_perturbation_frequencies_bit_for_bit_on_the_planar_arm() {
    // 0.3 s in steps of 10 ms: the frequencies move with the configuration
    let (h, steps) = (0.01, 30);
    assert_same("two_link_planar", &[0.0, 0.0], h, steps);
    assert_same("two_link_planar", &[60.0, 15.0], h, steps);
    assert_same("two_link_planar", &[60.0, 0.0], h, steps);
}

#[test]
fn the_ami_frequencies_are_the_perturbation_frequencies_bit_for_bit_on_the_spatial_arm() {
    let m = model("arm3d");
    let n_act = (1..)
        .take_while(|a| {
            m.description()
                .value_reference(&format!("Kp[{a}]"))
                .is_some()
        })
        .count();
    assert_eq!(n_act, 3, "the arm has three actuated joints");
    let (h, steps) = (0.01, 20);
    assert_same("arm3d", &[0.0; 3], h, steps);
    assert_same("arm3d", &[2000.0, 2000.0, 500.0], h, steps);
}

/// `AmiShared::mode_table` of `example` with Kp per actuator against
/// `ModeTable::build` on the same tables: Some(bit-equal) or None.
fn reuse(example: &str, kp: &[f64]) -> Option<bool> {
    let s = Scene::load(&example_support::scene_path(example)).expect("scene");
    let settings = Settings::from_scene(&s).expect("settings");
    let ms = flexplant::engine::scene::load(&s, &Default::default()).expect("scene");
    let mut opts = RunOptions::from_scene(&ms, &settings);
    opts.config.kp = kp.to_vec();
    let pert = prepare(&ms, &opts).expect("tables");
    let key = AmiKey {
        stiffening: opts.config.stiffening,
        kp: kp.to_vec(),
        internal_excitation: true,
        grid: opts.grid,
        t0: pert.tab.t0,
        t_last: pert.tab.t_last(),
    };
    let shared = AmiShared::build(&pert, key).expect("ami");
    let mech = &pert.lin.mech;
    let flexible: Vec<bool> = mech
        .dofs()
        .iter()
        .map(|d| d.kind == DofKind::Flexible)
        .collect();
    let mut kp_dof = vec![0.0; mech.n_dofs()];
    for (a, &k) in mech.actuated_joints().iter().enumerate() {
        kp_dof[k] = kp[a];
    }
    let active = active_dofs(&flexible, &kp_dof);
    let r = opts.config.n_omega;
    let nt = pert.tab.len();
    let table = shared.mode_table(&active, nt, r)?;
    let own = ModeTable::build(
        &pert.tab,
        opts.config.stiffening.terms(),
        &kp_dof,
        &active,
        r,
    )
    .expect("frequency table");
    assert_eq!(table.r, own.r, "{example} Kp {kp:?}");
    assert_eq!(
        table.omega2.len(),
        nt * r.min(active.len()),
        "{example} Kp {kp:?}"
    );
    Some(
        table
            .omega2
            .iter()
            .zip(&own.omega2)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
    )
}

#[test]
fn the_ami_analysis_gives_the_frequency_table_where_the_dof_sets_coincide_and_declines_elsewhere() {
    for (example, kps) in [
        ("two_link_planar", vec![vec![0.0, 0.0], vec![60.0, 15.0]]),
        ("arm3d", vec![vec![0.0; 3], vec![2000.0, 2000.0, 500.0]]),
    ] {
        for kp in kps {
            assert_eq!(reuse(example, &kp), Some(true), "{example} Kp {kp:?}");
        }
    }
    assert_eq!(reuse("two_link_planar", &[60.0, 0.0]), None, "partial Kp");
}
