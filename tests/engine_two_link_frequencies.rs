//! The two-link planar example (examples/two_link_planar): its geometry is the
//! inverse kinematics of the documented tip points, and its lowest
//! constrained bending frequencies (joints locked, engine modes) lie in the
//! documented band 60–120 rad/s, 5–10× the PID bandwidth ω_b = 12 rad/s.
//! The engine's frequency of the forearm alone (upper arm rigid, joints
//! locked: a clamped–free beam with a tip mass) is checked against the exact
//! root of the Euler–Bernoulli frequency equation and the Rayleigh estimate
//! ω ≈ √(3EI/((m_t + 0.24 ρA L) L³)).

use std::path::Path;
use std::sync::Arc;

use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::modes::{modes_at, Frequency};
use flexplant::engine::scene::{load, JointDrive, MechanismScene, Overrides};
use flexplant::integrator::GenAlphaParams;
use flexplant::scene::Scene;

const SCENE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/examples/two_link_planar/scene.toml"
);

/// Link data of the scene: L [m], EI [N m²], ρA [kg/m], tip mass m_t [kg].
const L: f64 = 0.6;
const EI: f64 = 3025.10;
const RHO_A: f64 = 0.644655;
const M_TIP: f64 = 0.5;
/// PID bandwidth ω_b [rad/s] and the documented band of ωc,1 [rad/s].
const OMEGA_B: f64 = 12.0;
const BAND: (f64, f64) = (60.0, 120.0);
/// Tip points A (start) and B (end) [m].
const A: [f64; 2] = [0.8, 0.0];
const B: [f64; 2] = [0.0, 1.1];

fn scene_text(edits: &[(&str, &str)]) -> MechanismScene {
    let mut text = std::fs::read_to_string(SCENE).expect("example scene");
    for (from, to) in edits {
        assert!(text.contains(from), "scene has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let scene = Scene::from_text(Path::new(SCENE), text).expect("scene");
    load(&scene, &Overrides::default()).expect("loads")
}

/// Final joint angles e(t_end of the motions) of the actuated joints.
fn final_angles(s: &MechanismScene) -> Vec<f64> {
    s.joints
        .iter()
        .map(|j| match &j.drive {
            JointDrive::Actuated {
                nominal: Some(m), ..
            } => m.eval(10.0)[0],
            _ => panic!("joint {} is not actuated with a nominal motion", j.name),
        })
        .collect()
}

/// q at rest with the joints at `e` (joints first in q).
fn config(s: &MechanismScene, e: &[f64]) -> Vec<f64> {
    let mut q = vec![0.0; s.mechanism.n_dofs()];
    q[..e.len()].copy_from_slice(e);
    q
}

/// Lowest constrained frequency ω [rad/s] at rest with joints at `e`.
fn lowest(s: &MechanismScene, e: &[f64]) -> f64 {
    let q = config(s, e);
    let z = vec![0.0; q.len()];
    let u = vec![0.0; s.mechanism.n_actuators()];
    let m = modes_at(&s.mechanism, &q, &z, &z, 0.0, &u).expect("modes");
    match m.frequency(0) {
        Frequency::Stable(w) => w,
        f => panic!("unstable lowest mode {f:?}"),
    }
}

/// Global position [m] of node `name` at rest with joints at `e`.
fn node_position(s: &MechanismScene, e: &[f64], name: &str) -> [f64; 2] {
    let mech = Arc::new(s.mechanism.clone());
    let params = GenAlphaParams::from_rho_inf(0.9).unwrap();
    let mut sim = Simulator::new(mech.clone(), params, NewtonOptions::default(), 0.0).unwrap();
    let q = config(s, e);
    sim.set_state(0.0, &q, &vec![0.0; q.len()]).unwrap();
    let c = mech.node_xy(mech.node_id(name).expect("node"));
    [sim.state().x[c[0]], sim.state().x[c[1]]]
}

#[test]
fn tip_moves_from_a_to_b_under_the_nominal_joint_motions() {
    let s = scene_text(&[]);
    let e1 = final_angles(&s);
    assert_eq!(e1.len(), 2);
    let a = node_position(&s, &[0.0, 0.0], "tip");
    let b = node_position(&s, &e1, "tip");
    for k in 0..2 {
        assert!((a[k] - A[k]).abs() < 1e-9, "start tip {a:?}, A = {A:?}");
        assert!((b[k] - B[k]).abs() < 1e-9, "end tip {b:?}, B = {B:?}");
    }
    // Independent forward kinematics of two links of length L: elbow at
    // L(cos θ1, sin θ1), tip at elbow + L(cos(θ1+θ2), sin(θ1+θ2)).
    let th1a = A[1].atan2(A[0]) - {
        let c2 = (A[0] * A[0] + A[1] * A[1] - 2.0 * L * L) / (2.0 * L * L);
        let t2 = c2.acos();
        (L * t2.sin()).atan2(L + L * t2.cos())
    };
    let elbow = node_position(&s, &[0.0, 0.0], "elbow");
    assert!((elbow[0] - L * th1a.cos()).abs() < 1e-9);
    assert!((elbow[1] - L * th1a.sin()).abs() < 1e-9);
}

#[test]
fn lowest_constrained_frequency_lies_5_to_10_times_above_the_bandwidth() {
    let s = scene_text(&[]);
    let e1 = final_angles(&s);
    let w0 = lowest(&s, &[0.0, 0.0]);
    let mid: Vec<f64> = e1.iter().map(|e| 0.5 * e).collect();
    let wm = lowest(&s, &mid);
    let w1 = lowest(&s, &e1);
    eprintln!("ωc,1: initial {w0:.2}, halfway {wm:.2}, final {w1:.2} rad/s");
    for (what, w) in [("initial", w0), ("halfway", wm), ("final", w1)] {
        assert!(
            w > BAND.0 && w < BAND.1,
            "{what} configuration: ωc,1 = {w:.2} rad/s outside {BAND:?}"
        );
        let ratio = w / OMEGA_B;
        assert!(
            (5.0..=10.0).contains(&ratio),
            "{what}: ωc,1/ω_b = {ratio:.2}"
        );
    }
}

#[test]
fn four_elements_per_link_resolve_the_lowest_frequency_to_half_a_percent() {
    let coarse = scene_text(&[]);
    let sc = Scene::from_text(Path::new(SCENE), std::fs::read_to_string(SCENE).unwrap()).unwrap();
    let fine = load(
        &sc,
        &Overrides {
            elements: Some(8),
            mass: None,
        },
    )
    .unwrap();
    for e in [vec![0.0, 0.0], final_angles(&coarse)] {
        let (wc, wf) = (lowest(&coarse, &e), lowest(&fine, &e));
        eprintln!("e = {e:?}: 4 elements {wc:.3}, 8 elements {wf:.3} rad/s");
        assert!((wc - wf).abs() < 5e-3 * wf, "{wc} vs {wf}");
    }
}

/// First root β of the clamped–free beam with tip mass ratio μ = m_t/(ρAL)
/// (no rotary inertia): 1 + cos β cosh β + μβ(cos β sinh β − sin β cosh β) = 0,
/// by bisection on (0.5, π/2 + 0.4] (β1 ∈ (0, 1.875] for μ ≥ 0).
fn beta1(mu: f64) -> f64 {
    let f = |b: f64| 1.0 + b.cos() * b.cosh() + mu * b * (b.cos() * b.sinh() - b.sin() * b.cosh());
    let (mut lo, mut hi) = (0.5, 1.9);
    assert!(f(lo) > 0.0 && f(hi) < 0.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn beta1_reproduces_the_tabulated_clamped_free_root() {
    // μ = 0: β1 = 1.8751 (cantilever); μ = 1: β1 = 1.2479 (Blevins table 8-1).
    assert!((beta1(0.0) - 1.87510).abs() < 1e-4);
    assert!((beta1(1.0) - 1.24792).abs() < 1e-4);
}

#[test]
fn forearm_with_locked_joints_is_a_clamped_free_beam_with_tip_mass() {
    // Upper arm rigid (first `bending = "flexible"` is the upper arm's), the
    // payload's rotary inertia removed: the only flexible body is the forearm,
    // clamped at the locked elbow, carrying m_t at its free end.
    let s = scene_text(&[
        ("bending = \"flexible\"", "bending = \"rigid\""),
        ("J = 5e-4", "J = 0.0"),
    ]);
    assert_eq!(s.mechanism.n_dofs(), 2 + 2 * 4);
    let mu = M_TIP / (RHO_A * L);
    let b = beta1(mu);
    let exact = b * b * (EI / (RHO_A * L.powi(4))).sqrt();
    let rayleigh = (3.0 * EI / ((M_TIP + 0.24 * RHO_A * L) * L.powi(3))).sqrt();
    for e in [vec![0.0, 0.0], final_angles(&s)] {
        let w = lowest(&s, &e);
        eprintln!("forearm: engine {w:.3}, exact {exact:.3}, Rayleigh {rayleigh:.3} rad/s");
        // 4 linear-consistent elements and the beam's rotary inertia ρI:
        // within 1 % of the exact Euler–Bernoulli root.
        assert!(
            (w - exact).abs() < 0.01 * exact,
            "engine {w} vs exact {exact}"
        );
        // The Rayleigh estimate is itself within 1 % of exact for μ ≈ 1.3.
        assert!(
            (w - rayleigh).abs() < 0.02 * rayleigh,
            "engine {w} vs Rayleigh {rayleigh}"
        );
    }
}
