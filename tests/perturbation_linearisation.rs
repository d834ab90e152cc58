//! The linearised matrices of the perturbation method against finite
//! differences of the engine's nonlinear residual (issue 4: relative 1e-6 or
//! better), G0 against a finite difference in σ0, and the nominal rigid
//! motion against the flexible model's residual.

mod linearisation_support;

use std::path::Path;

use flexplant::engine::dynamics::{geometric_stiffness_hessian_form, Inputs};
use flexplant::engine::scene::{MechanismScene, Overrides};
use flexplant::scene::Scene;
use linearisation_support::{
    assert_close, assert_linearisation_matches_finite_differences, at_times, max_abs,
};

fn spinup() -> MechanismScene {
    spinup_with(Overrides::default())
}

fn spinup_with(o: Overrides) -> MechanismScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/one_link/scene.toml");
    let sc = Scene::load(&path).unwrap();
    flexplant::engine::scene::load(&sc, &o).unwrap()
}

/// An actuated flexible arm under gravity (controlled motion, slide 6 case 3).
const ARM: &str = r#"
[plant]
kind = "mechanism"
[model]
gravity = [0.0, -9.81]
[[nodes]]
name = "ground"
position = [0.0, 0.0]
fixed = ["x", "y", "phi"]
[[nodes]]
name = "root"
position = [0.0, 0.0]
[[nodes]]
name = "tip"
position = [1.0, 0.0]
[[hinges]]
name = "shoulder"
nodes = ["ground", "root"]
class = "joint"
[[actuators]]
hinge = "shoulder"
motion = "p2p"
[[links]]
name = "arm"
nodes = ["root", "tip"]
elements = 2
EA = 2.0e7
EI = 500.0
rhoA = 2.0
rhoI = 1e-4
damping = 1e-3
[[masses]]
node = "tip"
m = 0.5
[[motions]]
name = "p2p"
kind = "poly"
e0 = 0.0
e1 = 1.2
t0 = 0.0
t1 = 1.0
[[outputs]]
name = "tip"
node = "tip"
[simulation]
t_end = 1.5
step = 0.002
"#;

fn arm() -> MechanismScene {
    let sc = Scene::from_text(Path::new("arm.toml"), ARM.to_string()).unwrap();
    flexplant::engine::scene::load(&sc, &Overrides::default()).unwrap()
}

#[test]
fn linearised_matrices_match_finite_differences_of_the_nonlinear_residual() {
    for (scene, times, dt) in [
        (spinup(), vec![3.0, 7.0, 12.0, 20.0], 0.05),
        (arm(), vec![0.2, 0.5, 0.9], 0.01),
    ] {
        at_times(&scene, &times, dt, |lin, p| {
            assert_linearisation_matches_finite_differences(lin, p);
        });
    }
}

/// With the cubic mass model the beam's inertia forces depend on the
/// configuration beyond M ẍ (the centre line bends with ε2, ε3): their
/// derivative belongs to N0, so the split Kεε + G0 + N0 still equals the
/// finite-difference stiffness (and the dual tangent's K).
#[test]
fn linearised_matrices_with_cubic_mass_match_finite_differences_and_split_into_kee_g0_n0() {
    let scene = spinup_with(Overrides {
        elements: None,
        mass: Some(flexplant::engine::model::MassModel::Cubic),
    });
    at_times(&scene, &[3.0, 7.0, 12.0], 0.05, |lin, p| {
        assert_linearisation_matches_finite_differences(lin, p);
    });
}

/// G0 = DFᵀ[Σ σ0ᵢ D²Dᵢ]DF is linear in σ0: a central difference in the
/// scale of σ0 of the Hessian form reproduces the tabulated G0 (the
/// ∂(DFᵀ w)/∂q form of the engine's split), at several times.
#[test]
fn geometric_stiffness_is_linear_in_the_nominal_stresses() {
    for (scene, times, dt) in [
        (spinup(), vec![4.0, 10.0, 18.0], 0.05),
        (arm(), vec![0.3, 0.8], 0.01),
    ] {
        at_times(&scene, &times, dt, |lin, p| {
            let p = p.clone();
            let mech = lin.mech.clone();
            let s = 1e-3;
            let mut ev = lin.evaluator().clone();
            let lambda0 = ev.lambda.clone();
            let mut g = |f: f64| {
                for (l, l0) in ev.lambda.iter_mut().zip(&lambda0) {
                    *l = f * l0;
                }
                geometric_stiffness_hessian_form(&mech, &ev)
            };
            let (gp, gm, g2, g0) = (g(1.0 + s), g(1.0 - s), g(2.0), g(1.0));
            let fd: Vec<f64> = gp
                .iter()
                .zip(&gm)
                .map(|(a, b)| (a - b) / (2.0 * s))
                .collect();
            assert_close("G0 vs dG/dσ0", p.t, &p.g, &fd, 1e-6);
            let half: Vec<f64> = g2.iter().map(|v| 0.5 * v).collect();
            assert_close("G0(2σ0)/2 vs G0(σ0)", p.t, &half, &g0, 1e-12);
        });
    }
}

/// Step 1: the rigidified inverse dynamics makes the flexible model's
/// residual at q0 exactly [0 (actuated joints); −σεm0 (flexible DOFs)], and
/// its prescribed reaction equals the flexible model's.
#[test]
fn rigidified_inverse_dynamics_gives_feedforward_and_internal_excitation() {
    for (scene, times, dt) in [
        (spinup(), vec![2.0, 7.5, 25.0], 0.05),
        (arm(), vec![0.25, 0.75, 1.2], 0.01),
    ] {
        at_times(&scene, &times, dt, |lin, p| {
            let p = p.clone();
            let mech = lin.mech.clone();
            let n = mech.n_dofs();
            let (q, qd, qdd) = lin.nominal_state();
            let mut ev = lin.evaluator().clone();
            let mut r = vec![0.0; n];
            let inp = Inputs {
                t: p.t,
                u: &p.u0,
                load_scale: 1.0,
            };
            ev.residual(&mech, q, qd, qdd, inp, &mut r).unwrap();
            let minus_sigma: Vec<f64> = p.sigma.iter().map(|s| -s).collect();
            let scale = max_abs(&p.sigma).max(max_abs(&p.u0));
            assert!(scale > 1.0, "no excitation at t = {}", p.t);
            assert_close("R(q0) vs [0; -sigma]", p.t, &r, &minus_sigma, 1e-9);
            let mut react = vec![0.0; mech.n_prescribed()];
            ev.prescribed_reactions(&mech, &mut react);
            if !react.is_empty() {
                assert_close("tau0 rigid vs flexible", p.t, &p.tau0, &react, 1e-9);
            }
            // all stress resultants: the rigid reactions carry the root tension
            assert!(max_abs(&p.sigma0) >= max_abs(&p.sigma));
        });
    }
}

#[test]
fn tables_are_the_same_bit_for_bit_on_one_and_on_several_threads() {
    // planar (RigidTree) and spatial (SpatialRigidTree): the exact rigid
    // Newton start makes every grid point a function of its time only
    for scene in [
        "examples/two_link_planar/scene.toml",
        "examples/arm3d/scene.toml",
    ] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(scene);
        let s = flexplant::scene::Scene::load(&path).expect("scene");
        let ms = flexplant::engine::scene::load(&s, &Overrides::default()).expect("mechanism");
        let build = |threads: usize| {
            let mut lin = flexplant::perturbation::Linearizer::new(&ms).expect("linearizer");
            flexplant::perturbation::Tables::build_threads(&mut lin, 0.0, 0.01, 0.6, threads)
                .expect("tables")
        };
        let serial = build(1);
        assert_eq!(serial.len(), 61, "{scene}");
        for threads in [2, 3, 7] {
            assert!(
                build(threads) == serial,
                "{scene}: {threads} threads differ from one"
            );
        }
        // and a point depends on its time only: the tables extended one
        // point at a time from a shorter build equal the longer build
        let mut lin = flexplant::perturbation::Linearizer::new(&ms).expect("linearizer");
        let mut short = flexplant::perturbation::Tables::build_threads(&mut lin, 0.0, 0.01, 0.3, 2)
            .expect("tables");
        short.extend(&mut lin, 0.6).expect("extend");
        assert!(
            short == serial,
            "{scene}: extended tables differ from the one-pass build"
        );
        // nor on the path to it: tables started at t = 0.25 s (kinematics
        // continued there from t = 0 in steps of their own) hold the same
        // points bit for bit (a grid of 1/64 s: the times are exact)
        let dt = 1.0 / 64.0;
        let on = |t0: f64| {
            let mut lin = flexplant::perturbation::Linearizer::new(&ms).expect("linearizer");
            flexplant::perturbation::Tables::build_threads(&mut lin, t0, dt, 0.5, 1)
                .expect("tables")
        };
        let (serial, late) = (on(0.0), on(0.25));
        assert_eq!((serial.len(), late.len()), (33, 17), "{scene}");
        for i in 0..late.len() {
            for (what, a, b) in [
                ("M0", &late.m, &serial.m),
                ("sigma", &late.sigma, &serial.sigma),
                ("x0", &late.x0, &serial.x0),
                ("dfx", &late.dfx, &serial.dfx),
            ] {
                assert!(
                    a.at(i) == b.at(16 + i),
                    "{scene}: {what} at t = {} s depends on the start time",
                    late.time(i)
                );
            }
        }
    }
}
