//! The perturbation method on the spin-up beam (examples/one_link, Kane,
//! Ryan & Banerjee data; shared/reference/README.md "Spin-up beam").

use std::path::Path;

use flexplant::cli::perturbation::{frequencies, load, record_perturbation, RunError, RunOptions};
use flexplant::engine::model::MassModel;
use flexplant::engine::output::{record_nonlinear, Record, RunOptions as NlOptions};
use flexplant::engine::scene::{MechanismScene, Overrides};
use flexplant::perturbation::{Settings, Stiffening};

fn spinup(elements: usize) -> (MechanismScene, Settings) {
    spinup_with(elements, None)
}

fn spinup_with(elements: usize, mass: Option<MassModel>) -> (MechanismScene, Settings) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/one_link/scene.toml");
    load(
        &path,
        &Overrides {
            elements: Some(elements),
            mass,
        },
    )
    .expect("one_link scene")
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, b| a.max(b.abs()))
}

fn run(
    scene: &MechanismScene,
    settings: &Settings,
    s: Stiffening,
) -> (Record, Result<(), RunError>) {
    let mut opts = RunOptions::from_scene(scene, settings);
    opts.config.stiffening = s;
    let (rec, res) = record_perturbation(scene, &opts);
    (rec, res.map(|_| ()))
}

/// The nonlinear and the full perturbation run of the 4-element spin-up
/// (mass model of the scene, or `mass`); asserts the tip deflections agree:
/// 0.5 % in the maximum, 2 mm over the whole history.
fn full_against_nonlinear(mass: Option<MassModel>) -> (Record, Record) {
    let (scene, settings) = spinup_with(4, mass);
    let (nl, _) = record_nonlinear(&scene, &NlOptions::from_scene(&scene)).expect("nonlinear");
    let (pr, res) = run(&scene, &settings, Stiffening::Full);
    res.expect("full perturbation runs");
    let (vn, vp) = (nl.column("tip.v").unwrap(), pr.column("tip.v").unwrap());
    assert_eq!(vn.len(), vp.len());
    let (mn, mp) = (max_abs(&vn), max_abs(&vp));
    let rel = (mp - mn).abs() / mn;
    let worst = vn
        .iter()
        .zip(&vp)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!("{mass:?}: max |v|: nonlinear {mn:.5} m, perturbation {mp:.5} m (rel {rel:.2e}); worst |dv| {worst:.2e} m");
    assert!(rel < 0.005, "max tip deflection differs by {rel}");
    assert!(worst < 2e-3, "history differs by {worst} m");
    (nl, pr)
}

/// README: "case 1 ≈ nonlinear on the same mesh"; issue 4: 0.5 % in the
/// maximum tip deflection and 2 mm over the whole history.
#[test]
fn full_perturbation_matches_nonlinear_spin_up_on_the_same_mesh() {
    let (nl, pr) = full_against_nonlinear(None);
    // the same columns as the nonlinear run, hub torque near the rigid value
    assert_eq!(nl.names, pr.names);
    let tau = max_abs(&pr.column("tau[1]").unwrap());
    // README: peak hub torque ≈ 320 N m (rigid value ρAL³/3 · 2Ω/T)
    assert!((tau - 320.0).abs() < 0.05 * 320.0, "peak hub torque {tau}");
}

/// The same claim for the cubic (configuration-dependent) mass: N0 holds
/// the derivative of its inertia forces (when the split dropped it, the
/// perturbation tip deflection was 42 % off the nonlinear one).
#[test]
fn full_perturbation_matches_nonlinear_spin_up_with_the_cubic_mass() {
    full_against_nonlinear(Some(MassModel::Cubic));
}

/// Slide 9 in kind: quasiStatic close to full, noRotation and static
/// larger, noGeometric unbounded and reported with time and negative stiffness.
#[test]
fn superposition_variants_reproduce_the_structure_of_slide_9() {
    let (scene, settings) = spinup(4);
    let max_v = |s| {
        let (rec, res) = run(&scene, &settings, s);
        res.unwrap_or_else(|e| panic!("{s:?} failed: {e}"));
        max_abs(&rec.column("tip.v").unwrap())
    };
    let full = max_v(Stiffening::Full);
    let quasi = max_v(Stiffening::QuasiStatic);
    let norot = max_v(Stiffening::NoRotation);
    let stat = max_v(Stiffening::Static);
    println!("full {full:.4}, quasiStatic {quasi:.4}, noRotation {norot:.4}, static {stat:.4}");
    assert!(
        (quasi - full).abs() < 0.03 * full,
        "quasiStatic {quasi} vs full {full}"
    );
    assert!(
        norot > 1.02 * full,
        "noRotation {norot} not larger than full {full}"
    );
    assert!(
        stat > 1.02 * full,
        "static {stat} not larger than full {full}"
    );
    let (rec, res) = run(&scene, &settings, Stiffening::NoGeometric);
    match res {
        Err(RunError::Diverged { time, message }) => {
            println!("noGeometric: {message}");
            // Ω passes ω0 = 3.8 rad/s at t ≈ 8.5 s; the growth needs time
            assert!(time > 8.5 && time < 30.0, "diverged at {time}");
            assert!(message.contains("negative eigenvalue"), "{message}");
            assert!(message.contains("t = "), "{message}");
            let v = max_abs(&rec.column("tip.v").unwrap());
            assert!(v > 2.0 * full, "noGeometric grew only to {v} m");
        }
        other => panic!("noGeometric was expected to diverge: {other:?}"),
    }
}

/// Slide 10 and README "first in-plane bending frequency under steady
/// rotation" (16 elements): Ω = 0: 3.797; Ω = 6: 4.513 (with G0) and
/// unstable, ω² = −21.6 rad²/s² (without); noGeometric crosses zero where Ω
/// passes ω0.
#[test]
fn frequencies_along_the_spin_up_match_steady_rotation_analysis() {
    let (mut scene, settings) = spinup(16);
    scene.simulation.t_end = 16.0;
    let grid = 0.5;
    let full = frequencies(&scene, grid, Stiffening::Full, 2).expect("full");
    let nog = frequencies(&scene, grid, Stiffening::NoGeometric, 2).expect("noGeometric");
    let _ = settings;
    let w0 = full.omega[0][0];
    println!(
        "t=0: {w0}, t=16: full {:?}, noG {:?}",
        full.omega.last(),
        nog.omega.last()
    );
    assert!((w0 - 3.797).abs() < 0.01 * 3.797, "omega0 = {w0}");
    let w_end = full.omega.last().unwrap()[0];
    assert!(
        (w_end - 4.513).abs() < 0.01 * 4.513,
        "full at Ω = 6: {w_end}"
    );
    // rises with Ω (geometric stiffening beats centrifugal softening)
    for w in full.omega.windows(2) {
        assert!(w[1][0] >= w[0][0] - 1e-6, "full frequency falls: {:?}", w);
    }
    // noGeometric: −ω² = 21.6 growth at Ω = 6
    let g = -nog.omega.last().unwrap()[0];
    assert!(
        (g * g - 21.6).abs() < 0.02 * 21.6,
        "noGeometric growth² {}",
        g * g
    );
    let (t_c, _) = nog.first_unstable.expect("noGeometric becomes unstable");
    let spin = flexplant::engine::trajectory::SpinUp {
        omega: 6.0,
        t_ramp: 15.0,
    };
    let omega_c = spin.eval(t_c)[1];
    let omega_before = spin.eval(t_c - grid)[1];
    assert!(
        omega_before <= 3.797 * 1.01 && omega_c >= 3.797 * 0.99,
        "crossing at t = {t_c} s, Ω from {omega_before} to {omega_c} rad/s"
    );
}

/// Ω = 3 rad/s steady (README: 4.010 with G0, 2.327 without).
#[test]
fn frequencies_at_three_rad_per_second_match_steady_rotation_analysis() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/one_link/scene.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("omega = 6.0", "omega = 3.0")
        .replace("t_end = 30.0", "t_end = 16.0");
    let sc = flexplant::scene::Scene::from_text(&path, text).unwrap();
    let scene = flexplant::engine::scene::load(
        &sc,
        &Overrides {
            elements: Some(16),
            mass: None,
        },
    )
    .unwrap();
    let full = frequencies(&scene, 0.5, Stiffening::Full, 1).unwrap();
    let nog = frequencies(&scene, 0.5, Stiffening::NoGeometric, 1).unwrap();
    let (wf, wn) = (full.omega.last().unwrap()[0], nog.omega.last().unwrap()[0]);
    println!("Ω = 3: full {wf}, noGeometric {wn}");
    assert!((wf - 4.010).abs() < 0.01 * 4.010, "{wf}");
    assert!((wn - 2.327).abs() < 0.015 * 2.327, "{wn}");
}
