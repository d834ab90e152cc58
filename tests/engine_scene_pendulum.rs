//! Scene translation checked by physics: small-amplitude oscillators built
//! from [[beams]] (all deformations rigid), a passive joint hinge, [[masses]],
//! gravity, a hinge spring and a [[loads]] moment must oscillate at the
//! analytic frequencies ω² = mgL/(mL² + J) and ω² = k/(mL² + J).

use std::path::Path;

use flexplant::engine::output::{record_nonlinear, RunOptions};
use flexplant::engine::scene::{load, JointDrive, Overrides};
use flexplant::scene::Scene;

/// L [m], m [kg], J [kg m²], g [m/s²], k [N m/rad].
const L: f64 = 2.0;
const M: f64 = 3.0;
const J: f64 = 0.4;
const G: f64 = 9.81;
const K: f64 = 50.0;

fn scene(tip: [f64; 2], gravity: f64, spring: f64, moment: f64) -> String {
    format!(
        r#"
[plant]
kind = "mechanism"
name = "pendulum"
[model]
gravity = [0.0, {g}]
[[nodes]]
name = "ground"
position = [0.0, 0.0]
fixed = ["x", "y", "phi"]
[[nodes]]
name = "pivot"
position = [0.0, 0.0]
[[nodes]]
name = "bob"
position = [{x}, {y}]
[[hinges]]
name = "pivot"
nodes = ["ground", "pivot"]
class = "joint"
stiffness = {spring}
[[beams]]
name = "rod"
nodes = ["pivot", "bob"]
EA = 1e9
EI = 1e9
rhoA = 0.0
classes = ["rigid", "rigid", "rigid"]
[[masses]]
node = "bob"
m = {M}
J = {J}
[[loads]]
node = "bob"
moment = {moment}
[[outputs]]
name = "bob"
node = "bob"
"#,
        g = -gravity,
        x = tip[0],
        y = tip[1],
    )
}

/// Mean period [s] of e(t) − e_mid from its upward crossings (linear interpolation).
fn period(text: &str, t_end: f64, step: f64, e_mid: f64) -> (f64, Vec<f64>) {
    let sc = Scene::from_text(Path::new("pendulum.toml"), text.to_string()).unwrap();
    let s = load(&sc, &Overrides::default()).unwrap();
    assert_eq!(s.mechanism.n_dofs(), 1);
    assert!(matches!(s.joints[0].drive, JointDrive::Passive));
    let mut o = RunOptions::from_scene(&s);
    o.t_end = t_end;
    o.step = step;
    o.rho_inf = 1.0;
    let (r, _) = record_nonlinear(&s, &o).unwrap();
    let t = r.column("time").unwrap();
    let e = r.column("e[1]").unwrap();
    let mut ups = Vec::new();
    for k in 1..t.len() {
        let (a, b) = (e[k - 1] - e_mid, e[k] - e_mid);
        if a < 0.0 && b >= 0.0 {
            ups.push(t[k - 1] + step * a / (a - b));
        }
    }
    assert!(ups.len() >= 3, "too few crossings: {ups:?}");
    let p = (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64;
    (p, r.column("tau[1]").unwrap())
}

#[test]
fn gravity_pendulum_from_beams_masses_and_a_passive_joint_has_the_analytic_period() {
    // Released at rest θ0 = 0.02 rad from the downward vertical; it swings
    // about e = −θ0 (the hinge angle is measured from the initial pose).
    let th0: f64 = 0.02;
    let text = scene([L * th0.sin(), -L * th0.cos()], G, 0.0, 0.0);
    let omega = (M * G * L / (M * L * L + J)).sqrt();
    let expected = 2.0 * std::f64::consts::PI / omega;
    let (p, tau) = period(&text, 4.0 * expected, expected / 400.0, -th0);
    // Amplitude correction (1 + θ0²/16) is 2.5e-5; the step error is smaller.
    assert!(
        (p / expected - 1.0).abs() < 2e-4,
        "period {p} s, expected {expected} s"
    );
    // A passive joint without spring transmits no torque.
    assert!(tau.iter().all(|&x| x == 0.0));
}

#[test]
fn hinge_spring_and_load_moment_give_the_torsional_frequency_and_torque() {
    // No gravity; a constant moment Mz at the bob turns it towards e = Mz/k.
    let mz = 1.0;
    let text = scene([L, 0.0], 0.0, K, mz);
    let omega = (K / (M * L * L + J)).sqrt();
    let expected = 2.0 * std::f64::consts::PI / omega;
    let (p, tau) = period(&text, 4.0 * expected, expected / 400.0, mz / K);
    assert!(
        (p / expected - 1.0).abs() < 2e-4,
        "period {p} s, expected {expected} s"
    );
    // Undamped oscillation from e = 0 to 2Mz/k: the spring torque k·e peaks at 2Mz.
    let peak = tau.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
    assert!(
        (peak - 2.0 * mz).abs() < 0.01 * mz,
        "peak spring torque {peak}"
    );
}
