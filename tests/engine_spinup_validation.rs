//! The spin-up beam (Kane, Ryan & Banerjee data; examples/one_link) against
//! the independent figures of /work/shared/reference/README.md ("Spin-up
//! beam") and the mesh table of method.md §8. Each run simulates only as far
//! as its claim needs (t ≤ 9 s for the maximum deflection).

use std::path::Path;

use flexplant::engine::model::MassModel;
use flexplant::engine::output::{record_nonlinear, Record, RunOptions};
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::scene::Scene;

const SCENE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/one_link/scene.toml");

/// ρA [kg/m], L [m], EA [N], Ω [rad/s], T [s] of the example (reference table).
const RHO_A: f64 = 1.2;
const L: f64 = 10.0;
const EA: f64 = 2.8e7;
const OMEGA: f64 = 6.0;
const T_RAMP: f64 = 15.0;

fn scene_with(elements: usize, mass: MassModel, text_edit: Option<(&str, &str)>) -> MechanismScene {
    let mut text = std::fs::read_to_string(SCENE).expect("example scene");
    if let Some((from, to)) = text_edit {
        assert!(text.contains(from));
        text = text.replace(from, to);
    }
    let scene = Scene::from_text(Path::new(SCENE), text).expect("scene");
    load(
        &scene,
        &Overrides {
            elements: Some(elements),
            mass: Some(mass),
        },
    )
    .expect("loads")
}

fn run(s: &MechanismScene, t_end: f64, step: f64) -> Record {
    let mut o = RunOptions::from_scene(s);
    o.t_end = t_end;
    o.step = step;
    record_nonlinear(s, &o).expect("simulates").0
}

/// (t, v) at the largest |v| of the tip.
fn max_deflection(r: &Record) -> (f64, f64) {
    let t = r.column("time").unwrap();
    let v = r.column("tip.v").unwrap();
    let i = (0..v.len())
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .unwrap();
    (t[i], v[i])
}

fn mesh_study(mass: MassModel, expected: [f64; 3]) -> [f64; 3] {
    let mut got = [0.0; 3];
    for (k, n) in [4, 8, 16].into_iter().enumerate() {
        let (t, v) = max_deflection(&run(&scene_with(n, mass, None), 9.0, 0.01));
        // The tip lags behind the hub: negative v.
        assert!(v < 0.0, "{n} elements: v = {v}");
        got[k] = -v;
        assert!(
            (got[k] - expected[k]).abs() < 1.5e-3,
            "{mass:?}, {n} elements: max |v| = {:.4} m, method.md §8: {} m",
            got[k],
            expected[k]
        );
        assert!((t - 6.8).abs() < 0.1, "{n} elements: max at t = {t} s");
    }
    // Mesh convergence: each refinement changes the answer less.
    assert!(
        (got[0] - got[1]).abs() > (got[1] - got[2]).abs(),
        "{mass:?}: {got:?} does not converge"
    );
    got
}

#[test]
fn consistent_mass_max_tip_deflection_converges_to_reference_0_574() {
    // method.md §8, linear-consistent: 0.5782 / 0.5749 / 0.5741 m.
    let got = mesh_study(MassModel::Consistent, [0.5782, 0.5749, 0.5741]);
    // reference README: converged 0.574 m at t ≈ 6.75 s.
    assert!((got[2] - 0.574).abs() < 1.5e-3, "16 elements: {}", got[2]);
}

#[test]
fn lumped_mass_max_tip_deflection_matches_mesh_table() {
    // method.md §8, lumped: 0.6010 / 0.5807 / 0.5755 m.
    let got = mesh_study(MassModel::Lumped, [0.6010, 0.5807, 0.5755]);
    assert!((got[2] - 0.574).abs() < 2.5e-3, "16 elements: {}", got[2]);
}

#[test]
fn halving_the_step_shrinks_the_error_at_second_order() {
    let s = scene_with(4, MassModel::Consistent, None);
    let v: Vec<Vec<f64>> = [0.04, 0.02, 0.01]
        .iter()
        .map(|&h| run(&s, 9.0, h).column("tip.v").unwrap())
        .collect();
    // Compare at the coarse grid's times (row k of step h is row 2k of h/2).
    let diff = |a: &[f64], b: &[f64]| {
        (0..a.len())
            .map(|k| (a[k] - b[2 * k]).abs())
            .fold(0.0, f64::max)
    };
    let (d1, d2) = (diff(&v[0], &v[1]), diff(&v[1], &v[2]));
    let ratio = d1 / d2;
    assert!(
        ratio > 3.0 && ratio < 5.5,
        "differences {d1:e} → {d2:e}, ratio {ratio} (second order: 4)"
    );
    // And the maximum itself is step-converged to well below a millimetre.
    assert!(d2 < 1e-3, "{d2:e}");
}

#[test]
fn peak_hub_torque_matches_rigid_body_value() {
    // Rigid value ρAL³/3 · 2Ω/T = 320 N m (J ë at t = T/2).
    let rigid = RHO_A * L.powi(3) / 3.0 * 2.0 * OMEGA / T_RAMP;
    assert!((rigid - 320.0).abs() < 1e-9);
    for n in [4, 16] {
        let r = run(&scene_with(n, MassModel::Consistent, None), 9.0, 0.01);
        let tau = r.column("tau[1]").unwrap();
        let t = r.column("time").unwrap();
        let i = (0..tau.len())
            .max_by(|&a, &b| tau[a].total_cmp(&tau[b]))
            .unwrap();
        assert!(
            (tau[i] - rigid).abs() < 0.015 * rigid,
            "{n} elements: peak torque {} N m at {} s",
            tau[i],
            t[i]
        );
        assert!((t[i] - 0.5 * T_RAMP).abs() < 1.0, "peak at {} s", t[i]);
    }
}

#[test]
fn steady_axial_stretch_matches_centrifugal_value_and_vibration_stays_small() {
    // ρAΩ²L³/(3EA) = 0.514 mm; residual vibration after T about ±4 mm.
    let expected = RHO_A * OMEGA * OMEGA * L.powi(3) / (3.0 * EA);
    assert!((expected - 0.514e-3).abs() < 1e-6);
    let r = run(&scene_with(4, MassModel::Consistent, None), 20.0, 0.01);
    let (t, x, y, e, v) = (
        r.column("time").unwrap(),
        r.column("tip.x").unwrap(),
        r.column("tip.y").unwrap(),
        r.column("e[1]").unwrap(),
        r.column("tip.v").unwrap(),
    );
    let late: Vec<usize> = (0..t.len()).filter(|&k| t[k] > 16.0).collect();
    // Radial tip position in the hub frame minus L, averaged over 4 s.
    let stretch = late
        .iter()
        .map(|&k| e[k].cos() * x[k] + e[k].sin() * y[k] - L)
        .sum::<f64>()
        / late.len() as f64;
    assert!(
        (stretch - expected).abs() < 0.03 * expected,
        "stretch {stretch:e} m, expected {expected:e} m"
    );
    let residual = late.iter().map(|&k| v[k].abs()).fold(0.0, f64::max);
    assert!(
        residual > 2e-3 && residual < 6e-3,
        "residual vibration {residual:e} m (reference: about 4 mm)"
    );
    // The hub angle follows the prescribed law Ω(t − T/2) after spin-up.
    let k = *late.last().unwrap();
    assert!((e[k] - OMEGA * (t[k] - 0.5 * T_RAMP)).abs() < 1e-9);
}

#[test]
fn rigid_elongation_gives_the_same_deflection_as_stiff_flexible_elongation() {
    // EA is so large that constraining ε1 (a Lagrange multiplier carries the
    // normal force) changes the maximum by far less than a millimetre.
    let flexible = max_deflection(&run(&scene_with(4, MassModel::Consistent, None), 9.0, 0.01)).1;
    let rigid = scene_with(
        4,
        MassModel::Consistent,
        Some(("elongation = \"flexible\"", "elongation = \"rigid\"")),
    );
    assert_eq!(rigid.mechanism.n_dofs(), 8);
    let r = max_deflection(&run(&rigid, 9.0, 0.01)).1;
    assert!(
        (r - flexible).abs() < 2e-4,
        "rigid {r} vs flexible {flexible}"
    );
}

#[test]
fn cubic_consistent_mass_reaches_the_converged_deflection_on_four_elements() {
    // method.md §3.4: the cubic (configuration-dependent) consistent mass is
    // the model of the independent re-implementation; reference README:
    // converged 0.574 m. It must sit there already on the coarse mesh and
    // agree with the 16-element linear-consistent run.
    let (t, v) = max_deflection(&run(&scene_with(4, MassModel::Cubic, None), 9.0, 0.01));
    assert!((v.abs() - 0.574).abs() < 1.5e-3, "cubic, 4 elements: {v}");
    assert!((t - 6.75).abs() < 0.1, "max at {t} s");
    let fine = max_deflection(&run(
        &scene_with(16, MassModel::Consistent, None),
        9.0,
        0.01,
    ))
    .1;
    assert!(
        (v - fine).abs() < 1e-3,
        "cubic 4 el. {v} vs consistent 16 el. {fine}"
    );
}
