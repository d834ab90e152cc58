//! The spatial rigid-body reduction (`flexplant::perturbation::rigid_spatial`)
//! gives the same nominal joint-space dynamics u0(t), M̄ee0(t) as the
//! rigidified finite-element model (`NominalDynamics`, the FMU's evaluation
//! of spatial scenes before) to 1e-10 relative along the trajectory: the
//! spatial two-link arm (tests/data/two_link_spatial.toml) with every mass
//! model, in-plane gravity, nodal loads and a hinge spring, and the spatial
//! arm examples/arm3d (yaw + shoulder + elbow, gravity, beams with rotary
//! inertia and rank-one drive inertias), both also at a finer mesh.

use std::sync::Arc;

use flexplant::engine::dynamics::Evaluator;
use flexplant::engine::scene::MechanismScene;
use flexplant::perturbation::linearize::{continue_kinematics, NominalMotion};
use flexplant::perturbation::rigid::{CachedNominal, NominalJointDynamics};
use flexplant::perturbation::rigid_spatial::{SpatialRigidDynamics, SpatialRigidTree};
use flexplant::perturbation::rigidify;

mod rigid_support;

use rigid_support::scene;

/// u0 and M̄ee0 of the spatial reduction against the finite-element
/// evaluation at `n` times in [0, t_end] (relative differences).
fn compare(ms: &MechanismScene, t_end: f64, n: usize) -> (f64, f64) {
    rigid_support::compare(
        ms,
        t_end,
        n,
        |rigid| {
            let tree = SpatialRigidTree::from_mechanism(&rigid).expect("reduces to rigid bodies");
            SpatialRigidDynamics::new(Arc::new(tree), rigid)
        },
        |rb, t, nominal| {
            rb.eval(t, nominal);
            (rb.js.u0.clone(), rb.js.mee.clone())
        },
    )
}

fn assert_equal(what: &str, ms: &MechanismScene, t_end: f64) {
    let (du, dm) = compare(ms, t_end, 97);
    eprintln!("{what}: u0 {du:.2e}, Mee {dm:.2e}");
    assert!(du <= 1e-10, "{what}: u0 differs by {du:e} relative");
    assert!(dm <= 1e-10, "{what}: Mee differs by {dm:e} relative");
}

const TWO_LINK: &str = "tests/data/two_link_spatial.toml";
const ARM3D: &str = "examples/arm3d/scene.toml";

#[test]
fn spatial_two_link_reduction_equals_the_finite_element_inverse_dynamics() {
    assert_equal("spatial two-link", &scene(TWO_LINK, &|s| s, None), 1.2);
}

#[test]
fn spatial_two_link_reduction_holds_for_every_mass_model_gravity_loads_and_a_spring() {
    let heavy = |s: String| {
        s.replace("gravity = [0.0, 0.0, 0.0]", "gravity = [1.5, -9.81, -2.0]")
            + "\n[[loads]]\nnode = \"tip\"\nforce = [3.0, -2.0, 1.0]\n\
               [[loads]]\nnode = \"elbow\"\nforce = [-1.0, 4.0, 0.5]\n"
    };
    let spring = |s: String| {
        s.replace(
            "nodes = [\"elbow\", \"forearm\"]\nclass = \"joint\"",
            "nodes = [\"elbow\", \"forearm\"]\nclass = \"joint\"\nstiffness = 40.0\ndamping = 0.3",
        )
    };
    for mass in ["consistent", "lumped", "cubic"] {
        let m = |s: String| s.replace("mass = \"consistent\"", &format!("mass = \"{mass}\""));
        assert_equal(
            &format!("spatial two-link, {mass}, gravity and loads, elbow spring"),
            &scene(TWO_LINK, &|s| spring(heavy(m(s))), Some(3)),
            1.2,
        );
    }
}

#[test]
fn spatial_arm_reduction_equals_the_finite_element_inverse_dynamics() {
    assert_equal("arm3d", &scene(ARM3D, &|s| s, None), 2.0);
    for mass in ["lumped", "cubic"] {
        let m = |s: String| s.replace("mass = \"consistent\"", &format!("mass = \"{mass}\""));
        assert_equal(
            &format!("arm3d, {mass}, 5 elements"),
            &scene(ARM3D, &m, Some(5)),
            2.0,
        );
    }
}

#[test]
fn spatial_fmu_nominal_outputs_use_the_spatial_reduction() {
    for file in [TWO_LINK, ARM3D] {
        let ms = scene(file, &|s| s, None);
        let rigid = Arc::new(rigidify(&ms.mechanism));
        let nominal = NominalMotion::from_scene(&ms).expect("nominal");
        let c = CachedNominal::new(rigid, &nominal, 0.0, 0.01, 10).expect("cached");
        assert!(
            matches!(c.dynamics, NominalJointDynamics::Spatial(_)),
            "{file}"
        );
    }
}

/// Largest difference of the nodal coordinates [m and 1] between the
/// reduction's rigid configuration ([`SpatialRigidTree::configuration`]) and
/// the Newton kinematics of the rigidified mechanism continued from the
/// initial configuration ([`continue_kinematics`]) at `n` times in
/// [0, t_end].
fn configuration_difference(ms: &MechanismScene, t_end: f64, n: usize) -> f64 {
    let rigid = Arc::new(rigidify(&ms.mechanism));
    let nominal = NominalMotion::from_scene(ms).expect("nominal motion");
    let tree = SpatialRigidTree::from_mechanism(&rigid).expect("reduces to rigid bodies");
    let nd = rigid.n_dofs();
    let (mut q, mut qd, mut qdd) = (vec![0.0; nd], vec![0.0; nd], vec![0.0; nd]);
    let mut presc = vec![[0.0; 3]; rigid.n_prescribed()];
    let mut work = vec![[0.0; 7]; tree.bodies.len()];
    let mut x = vec![f64::NAN; rigid.n_coords()];
    let mut worst = 0.0f64;
    for k in 0..n {
        let t = t_end * k as f64 / (n - 1) as f64;
        let mut ev = Evaluator::<f64>::new(&rigid);
        continue_kinematics(&mut ev, &rigid, &nominal, t).expect("kinematics");
        nominal.eval(t, &mut q, &mut qd, &mut qdd);
        rigid.prescribed_motion(t, &mut presc);
        tree.configuration(
            &rigid,
            &q,
            &presc,
            rigid.initial_coords(),
            &mut work,
            &mut x,
        );
        for (a, b) in ev.kin.x.iter().zip(&x) {
            assert!(b.is_finite(), "t = {t}: a coordinate left unset");
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

#[test]
fn spatial_reduction_gives_the_converged_rigid_configuration_with_the_continued_euler_signs() {
    // the linearisation's exact Newton start (grid points independent, in
    // parallel): the joints travel far (arm3d over 2 s), and a wrong sign of
    // λ or a wrong composition order would show as O(1)
    for (what, file, t_end) in [("spatial two-link", TWO_LINK, 1.2), ("arm3d", ARM3D, 2.0)] {
        let d = configuration_difference(&scene(file, &|s| s, None), t_end, 41);
        eprintln!("{what}: largest coordinate difference {d:.2e}");
        assert!(d <= 1e-10, "{what}: the configurations differ by {d:e}");
    }
}
