//! The `ami` fidelity of the mechanism FMU (issue 5) through the plant
//! interface: all modes = perturbation, error falls with n, MAM beats MDM,
//! frozen modes are worse on the two-link trajectory, the controller outputs
//! Mee[i,j], u0[i] against finite differences / the tables, and the
//! nonlinear fidelity independent of the grid.

use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

/// A plant run: per communication step the output vector.
struct Run {
    t: Vec<f64>,
    rows: Vec<Vec<f64>>,
}

fn model(scene: &str, t_end: f64, grid: f64) -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(scene);
    let mut s = Scene::load(&path).expect("scene");
    s.text = s
        .text
        .replace("t_end = 30.0", &format!("t_end = {t_end}"))
        .replace("t_end = 1.5", &format!("t_end = {t_end}"));
    if !s.text.contains("[perturbation]") {
        s.text
            .push_str(&format!("\n[perturbation]\ngrid = {grid}\n"));
    }
    MechanismModel::from_scene(&s).expect("model")
}

/// Set parameters by name, run with communication step h to t_end.
fn run(m: &MechanismModel, params: &[(&str, f64)], h: f64, t_end: f64) -> Run {
    let mut values = m.start_values();
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    let mut r = Run {
        t: vec![0.0],
        rows: vec![values.clone()],
    };
    let n = (t_end / h).round() as usize;
    for k in 0..n {
        let t = k as f64 * h;
        inst.do_step(t, h, &mut values, &mut NoLog).expect("step");
        r.t.push(t + h);
        r.rows.push(values.clone());
    }
    r
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// max over time of |a − b| on the variables `names`, and max |a|.
fn diff(m: &MechanismModel, a: &Run, b: &Run, names: &[&str]) -> (f64, f64) {
    let idx: Vec<usize> = names.iter().map(|n| vr(m, n)).collect();
    let (mut d, mut s) = (0.0f64, 0.0f64);
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        for &i in &idx {
            d = d.max((ra[i] - rb[i]).abs());
            s = s.max(rb[i].abs());
        }
    }
    (d, s)
}

const AMI: f64 = 3.0;

fn with_grid(m_scene: &str, t_end: f64, grid: f64) -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(m_scene);
    let mut s = Scene::load(&path).expect("scene");
    s.text = s.text.replace("grid = 0.005 ", &format!("grid = {grid} "));
    s.text = s.text.replace("t_end = 1.5 ", &format!("t_end = {t_end} "));
    MechanismModel::from_scene(&s).expect("model")
}

/// AMI run with (modes, correction item, frozen).
fn ami(
    m: &MechanismModel,
    modes: usize,
    corr: f64,
    frozen: bool,
    extra: &[(&str, f64)],
    h: f64,
    t_end: f64,
) -> Run {
    let mut p = vec![
        ("fidelity", AMI),
        ("modes", modes as f64),
        ("modeCorrection", corr),
        ("frozenModes", if frozen { 1.0 } else { 0.0 }),
    ];
    p.extend_from_slice(extra);
    run(m, &p, h, t_end)
}

const MDM: f64 = 1.0;
const MAM: f64 = 2.0;

#[test]
fn one_link_ami_with_all_modes_equals_perturbation_within_its_time_step_error() {
    let m = model("examples/one_link/scene.toml", 10.0, 0.05);
    let pert = run(&m, &[("fidelity", 2.0)], 0.05, 10.0);
    let fine = run(&m, &[("fidelity", 2.0)], 0.025, 10.0);
    let fine = Run {
        t: pert.t.clone(),
        rows: fine.rows.iter().step_by(2).cloned().collect(),
    };
    let (integ, amp) = diff(&m, &fine, &pert, &["tip.v"]);
    let all = m.n_modal();
    assert_eq!(all, 12, "prescribed hub: every DOF is modal");
    for corr in [MDM, MAM] {
        let a = ami(&m, all, corr, false, &[], 0.05, 10.0);
        let (d, _) = diff(&m, &a, &pert, &["tip.v"]);
        println!("one-link all modes (corr {corr}): {d:.3e} m vs time-step error {integ:.3e} m of {amp:.3} m");
        assert!(d < integ, "{d} vs {integ}");
    }
}

/// The spin-up's max tip.v error [m] of the AMI against the perturbation
/// fidelity (10 s, h = 0.05 s) for each mode count in `ns`, per correction.
fn one_link_tip_errors<const C: usize>(ns: &[usize], corrs: [f64; C]) -> [Vec<f64>; C] {
    let m = model("examples/one_link/scene.toml", 10.0, 0.05);
    let pert = run(&m, &[("fidelity", 2.0)], 0.05, 10.0);
    corrs.map(|c| {
        ns.iter()
            .map(|&n| {
                let a = ami(&m, n, c, false, &[], 0.05, 10.0);
                diff(&m, &a, &pert, &["tip.v"]).0
            })
            .collect()
    })
}

#[test]
fn one_link_ami_error_falls_with_modes_and_mam_beats_mdm() {
    let [mdm, mam] = one_link_tip_errors(&[1, 2, 4, 5], [MDM, MAM]);
    println!("one-link tip.v error vs perturbation, n = 1, 2, 4, 5: MDM {mdm:?}, MAM {mam:?}");
    assert!(
        mdm.windows(2).all(|w| w[1] < w[0]),
        "MDM error must fall with n"
    );
    for k in 0..2 {
        assert!(
            mam[k] < 0.5 * mdm[k],
            "MAM at n = {} not more accurate",
            [1, 2][k]
        );
    }
}

#[test]
fn two_link_ami_converges_to_perturbation_and_frozen_modes_are_worse() {
    // Kp inside the plant: every DOF modal, the modes are the modified
    // rigid-link modes plus the flexible ones (slides 13, 20). The basis
    // claims on the plain modes (the excitation correction: MAM's basis
    // there also carries the actuators' load-dependent Ritz vectors, which
    // hold the truncated response to the inputs); MAM reaches the
    // every-mode error from one mode on.
    let m = with_grid("examples/two_link_planar/scene.toml", 1.5, 0.005);
    let kp = [("Kp[1]", 60.0), ("Kp[2]", 15.0)];
    let mut p = vec![("fidelity", 2.0)];
    p.extend_from_slice(&kp);
    let pert = run(&m, &p, 0.001, 1.5);
    let tip = ["tip.dx", "tip.dy"];
    let err = |n, c, f| diff(&m, &ami(&m, n, c, f, &kp, 0.001, 1.5), &pert, &tip);
    let (e1, amp) = err(1, EXC, false);
    let (e2, _) = err(2, EXC, false);
    let (e4, _) = err(4, EXC, false);
    let (f2, _) = err(2, EXC, true);
    let (all, _) = err(18, MDM, false);
    let mam: Vec<f64> = [1, 2, 4].iter().map(|&n| err(n, MAM, false).0).collect();
    println!(
        "two-link (Kp 60, 15) tip error vs perturbation of {amp:.3e} m: excitation n=1 {e1:.3e}, n=2 {e2:.3e}, n=4 {e4:.3e}; frozen n=2 {f2:.3e}; all 18 {all:.3e}; MAM n=1, 2, 4 {mam:?}"
    );
    assert!(e2 < e1 && e4 < e2);
    assert!(all < 1e-3 * amp, "all modes: {all} of {amp}");
    assert!(f2 > 1.5 * e2, "frozen {f2} vs adaptive {e2}");
    assert!(
        mam.iter().all(|&e| e <= 1.05 * all),
        "MAM {mam:?} vs every mode {all}"
    );
}

#[test]
fn two_link_adaptive_basis_error_with_all_modes_is_second_order_in_the_grid() {
    // Joints physical (no Kp), open loop: with all 16 joints-locked modes the
    // modal model is a change of coordinates, exact up to how the adaptive
    // basis is represented between grid points (Φ̇, Φ̈ by central
    // differences, the projected M̂, Ĉ, K̂ interpolated linearly): an O(Δt²)
    // floor. The frozen basis (constant T) has no such floor. This floor,
    // not the physics, is why frozen modes are not worse on this trajectory
    // (the joints-locked modes change little; with Kp inside the plant they
    // do: see the test above).
    let tip = ["tip.dx", "tip.dy"];
    let floor = |grid: f64| {
        let m = with_grid("examples/two_link_planar/scene.toml", 1.5, grid);
        let pert = run(&m, &[("fidelity", 2.0)], 0.001, 1.5);
        let all = m.n_modal();
        assert_eq!(all, 16, "joints physical: the flexible DOFs are modal");
        let adaptive = diff(&m, &ami(&m, all, MDM, false, &[], 0.001, 1.5), &pert, &tip);
        let frozen = diff(&m, &ami(&m, all, MDM, true, &[], 0.001, 1.5), &pert, &tip);
        (adaptive.0, frozen.0, adaptive.1)
    };
    let (a1, f1, amp) = floor(0.005);
    let (a2, f2, _) = floor(0.0025);
    println!(
        "two-link all 16 modes vs perturbation (tip deviation up to {amp:.3e} m): adaptive {a1:.3e} m (grid 5 ms), {a2:.3e} m (2.5 ms), ratio {:.2}; frozen {f1:.1e}, {f2:.1e} m",
        a1 / a2
    );
    assert!((3.0..5.5).contains(&(a1 / a2)), "ratio {}", a1 / a2);
    assert!(a1 < 0.02 * amp, "adaptive floor {a1} of {amp}");
    assert!(f1 < 1e-3 * a1 && f2 < 1e-3 * a2, "frozen {f1}, {f2}");
}

#[test]
fn two_link_mam_with_the_joint_static_correction_beats_mdm_at_one_mode() {
    // Joints physical, open loop: with one joints-locked mode the MDM misses
    // the quasi-static bending from the joint accelerations; MAM (with the
    // static-correction vectors of the joint coupling) has it.
    let m = with_grid("examples/two_link_planar/scene.toml", 1.5, 0.005);
    let pert = run(&m, &[("fidelity", 2.0)], 0.001, 1.5);
    let tip = ["tip.dx", "tip.dy"];
    let (mdm, amp) = diff(&m, &ami(&m, 1, MDM, false, &[], 0.001, 1.5), &pert, &tip);
    let (mam, _) = diff(&m, &ami(&m, 1, MAM, false, &[], 0.001, 1.5), &pert, &tip);
    println!(
        "two-link n = 1 tip error vs perturbation (of {amp:.3e} m): MDM {mdm:.3e}, MAM {mam:.3e} m"
    );
    assert!(mam < 0.3 * mdm, "MAM {mam} vs MDM {mdm}");
}

#[test]
fn controller_outputs_match_the_linearised_joint_mass_at_grid_times() {
    // Mee = R(ë0 + 1_b) − R(ë0) of the rigid model vs M0ee of the flexible
    // linearisation (dual numbers, flexible mechanism at ε = 0): equal at
    // the grid times. u0 is applied inside the plant: with du = 0 and the
    // joints rigid the nonlinear dtau = u − u0 = 0.
    let m = with_grid("examples/two_link_planar/scene.toml", 0.2, 0.05);
    let r = run(&m, &[("fidelity", 2.0)], 0.05, 0.2);
    let (scene, settings) = flexplant::cli::perturbation::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/two_link_planar/scene.toml"),
        &Default::default(),
    )
    .expect("scene");
    let _ = settings;
    let mut lin = flexplant::perturbation::Linearizer::new(&scene).expect("lin");
    for (k, t) in r.t.iter().enumerate() {
        let n = lin.n();
        let act = lin.mech.actuated_joints().to_vec();
        let pt = lin.at(*t).expect("point").clone();
        for (a, &ka) in act.iter().enumerate() {
            let u0 = r.rows[k][vr(&m, &format!("u0[{}]", a + 1))];
            assert!(
                (u0 - pt.u0[a]).abs() <= 1e-9 * (1.0 + pt.u0[a].abs()),
                "u0 at {t}"
            );
            for (b, &kb) in act.iter().enumerate() {
                let mee = r.rows[k][vr(&m, &format!("Mee[{},{}]", a + 1, b + 1))];
                let m0 = pt.m[ka * n + kb];
                assert!(
                    (mee - m0).abs() <= 1e-9 * m0.abs().max(1e-3),
                    "Mee[{a},{b}] at {t}: {mee} vs {m0}"
                );
            }
        }
    }
}

#[test]
fn nonlinear_fidelity_does_not_depend_on_the_grid() {
    let names = ["de[1]", "de[2]", "dtau[1]", "dtau[2]"];
    let fine = with_grid("examples/two_link_planar/scene.toml", 0.5, 0.005);
    let coarse = with_grid("examples/two_link_planar/scene.toml", 0.5, 0.05);
    let a = run(&fine, &[("fidelity", 1.0)], 0.001, 0.5);
    let b = run(&coarse, &[("fidelity", 1.0)], 0.001, 0.5);
    let (d, s) = diff(&fine, &b, &a, &names[..2]);
    println!("nonlinear de, grid 0.05 vs 0.005: {d:.3e} of {s:.3e} rad");
    assert!(s > 1e-4 && d < 1e-6 * s, "{d} of {s}");
    // absolute tip position (tip.dx, tip.dy are measured from the tabulated,
    // interpolated nominal position and do depend on the grid)
    let (d, s) = diff(&fine, &b, &a, &["tip.x", "tip.y"]);
    assert!(s > 0.1 && d < 1e-9 * s, "tip {d} of {s}");
}

#[test]
fn ami_rejects_a_mode_count_beyond_the_modal_dofs_and_quasi_static_variants() {
    let m = with_grid("examples/two_link_planar/scene.toml", 0.1, 0.05);
    let mut values = m.start_values();
    values[vr(&m, "fidelity")] = AMI;
    values[vr(&m, "modes")] = (m.n_modal() + 1) as f64;
    let mut inst = m.instantiate();
    let e = inst.initialize(0.0, &mut values).unwrap_err();
    assert!(
        e.message.contains("modes = 17") && e.message.contains("between 1 and 16"),
        "{}",
        e.message
    );
    values[vr(&m, "modes")] = 4.0;
    values[vr(&m, "stiffening")] = 2.0;
    let e = m.instantiate().initialize(0.0, &mut values).unwrap_err();
    assert!(e.message.contains("flexible dynamics"), "{}", e.message);
}

const EXC: f64 = 3.0;

#[test]
fn one_link_excitation_correction_is_as_accurate_as_mam_and_beats_mdm() {
    // the spin-up has no input: the excitation-only correction differs from
    // MAM only by the static-correction form (no quasi-static response of the
    // truncated modes to the retained modes' inertia forces)
    let ns = [1, 2, 4, 5];
    let [mdm, mam, exc] = one_link_tip_errors(&ns, [MDM, MAM, EXC]);
    println!("one-link tip.v error vs perturbation, n = 1, 2, 4, 5: MDM {mdm:?}, MAM {mam:?}, excitation {exc:?}");
    for k in 0..ns.len() {
        assert!(
            (exc[k] - mam[k]).abs() <= 0.05 * mam[k],
            "excitation {} vs MAM {} at n = {}",
            exc[k],
            mam[k],
            ns[k]
        );
    }
    for k in 0..2 {
        assert!(
            exc[k] < 0.5 * mdm[k],
            "excitation not better than MDM at n = {}",
            ns[k]
        );
    }
}
