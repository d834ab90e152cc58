//! The rigid-body reduction of the rigidified mechanism
//! (`flexplant::perturbation::rigid`) gives the same nominal joint-space
//! dynamics u0(t), M̄ee0(t) as the rigidified finite-element model
//! (`NominalDynamics`, the evaluation the FMU used before) to 1e-10
//! relative along the trajectory, for the example scenes and variants with
//! every mass model, gravity, nodal loads and hinge springs and dampers; the
//! prescribed-joint reaction equals the linearisation's τ0 and the rigid
//! spin-up torque J θ̈ of the one-link arm.

use std::sync::Arc;

use flexplant::engine::scene::MechanismScene;
use flexplant::perturbation::linearize::NominalMotion;
use flexplant::perturbation::rigid::{
    CachedNominal, NominalJointDynamics, RigidDynamics, RigidTree,
};
use flexplant::perturbation::{rigidify, Linearizer};

mod rigid_support;

fn scene(
    example: &str,
    edit: &dyn Fn(String) -> String,
    elements: Option<usize>,
) -> MechanismScene {
    rigid_support::scene(&format!("examples/{example}/scene.toml"), edit, elements)
}

/// u0 and M̄ee0 of the planar reduction against the finite-element
/// evaluation at `n` times in [0, t_end] (relative differences).
fn compare(ms: &MechanismScene, t_end: f64, n: usize) -> (f64, f64) {
    rigid_support::compare(
        ms,
        t_end,
        n,
        |rigid| {
            let tree =
                RigidTree::from_mechanism(&rigid).expect("the example reduces to rigid bodies");
            RigidDynamics::new(Arc::new(tree), rigid)
        },
        |rb, t, nominal| {
            rb.eval(t, nominal);
            (rb.js.u0.clone(), rb.js.mee.clone())
        },
    )
}

fn assert_equal(what: &str, ms: &MechanismScene, t_end: f64) {
    let (du, dm) = compare(ms, t_end, 157);
    eprintln!("{what}: u0 {du:.2e}, Mee {dm:.2e}");
    assert!(du <= 1e-10, "{what}: u0 differs by {du:e} relative");
    assert!(dm <= 1e-10, "{what}: Mee differs by {dm:e} relative");
}

fn two_link(edit: &dyn Fn(String) -> String, elements: Option<usize>) -> MechanismScene {
    scene("two_link_planar", edit, elements)
}

#[test]
fn two_link_rigid_reduction_equals_the_finite_element_inverse_dynamics() {
    assert_equal("two-link", &two_link(&|s| s, None), 1.2);
}

#[test]
fn two_link_reduction_holds_for_lumped_and_cubic_mass_gravity_loads_and_springs() {
    let heavy = |s: String| {
        s.replace("gravity = [0.0, 0.0]", "gravity = [1.5, -9.81]")
            + "\n[[loads]]\nnode = \"tip\"\nforce = [3.0, -2.0]\nmoment = 0.7\n\
               [[loads]]\nnode = \"upper.2\"\nforce = [-1.0, 4.0]\nmoment = -0.2\n"
    };
    let springs = |s: String| {
        s.replace(
            "nodes = [\"elbow\", \"forearm\"]\nclass = \"joint\"",
            "nodes = [\"elbow\", \"forearm\"]\nclass = \"joint\"\nstiffness = 40.0\ndamping = 0.3",
        )
    };
    for mass in ["consistent", "lumped", "cubic"] {
        let m = |s: String| s.replace("mass = \"consistent\"", &format!("mass = \"{mass}\""));
        assert_equal(
            &format!("two-link, {mass}, gravity and loads, elbow spring"),
            &two_link(&|s| springs(heavy(m(s))), Some(3)),
            1.2,
        );
    }
}

#[test]
fn reduced_bodies_do_not_depend_on_the_mesh_for_consistent_mass() {
    let tree = |e: usize| {
        let ms = two_link(&|s| s, Some(e));
        RigidTree::from_mechanism(&rigidify(&ms.mechanism)).expect("tree")
    };
    let (a, b) = (tree(2), tree(16));
    assert_eq!(a.bodies.len(), 2);
    for (x, y) in a.bodies.iter().zip(&b.bodies) {
        let close = |p: f64, q: f64| (p - q).abs() <= 1e-12 * p.abs().max(1.0);
        assert!(close(x.mass, y.mass), "{} vs {}", x.mass, y.mass);
        assert!(
            close(x.inertia, y.inertia),
            "{} vs {}",
            x.inertia,
            y.inertia
        );
        for k in 0..2 {
            assert!(close(x.first_moment[k], y.first_moment[k]));
        }
    }
    // the upper arm: tube 0.387 kg, elbow motor 1 kg at L1, drive 0.05 kg m²
    // and motor 1e-3 kg m², rotary ρI L1: J about the shoulder analytic
    let (ra, l) = (0.644655, 0.6);
    let j = ra * l * l * l / 3.0 + 1.0 * l * l + 0.05 + 1e-3 + 1.16682e-4 * l;
    let up = &a.bodies[0];
    assert!(
        (up.inertia - j).abs() <= 1e-12 * j,
        "J_upper = {} vs {j}",
        up.inertia
    );
    assert!((up.mass - (ra * l + 1.0)).abs() <= 1e-12);
}

/// The one-link arm with its hub actuated instead of prescribed.
fn one_link_actuated(s: String) -> String {
    s.replace(
        "class = \"prescribed\"          # the hub angle e[1] follows `motion`; tau[1] is its reaction torque\nmotion = \"spinup\"",
        "class = \"joint\"\n\n[[actuators]]\nhinge = \"hub\"\nmotion = \"spinup\"",
    )
}

#[test]
fn one_link_rigid_reduction_equals_the_finite_element_inverse_dynamics() {
    for mass in ["consistent", "cubic"] {
        let ms = scene(
            "one_link",
            &|s| {
                one_link_actuated(s)
                    .replace("mass = \"consistent\"", &format!("mass = \"{mass}\""))
                    .replace("gravity = [0.0, 0.0]", "gravity = [0.0, -9.81]")
            },
            None,
        );
        assert_eq!(ms.mechanism.n_actuators(), 1, "the hub is actuated");
        assert_equal(&format!("one-link actuated, {mass}, gravity"), &ms, 20.0);
    }
}

#[test]
fn one_link_prescribed_reaction_equals_tau0_and_the_rigid_spin_up_torque() {
    let ms = scene("one_link", &|s| s, None);
    let rigid = Arc::new(rigidify(&ms.mechanism));
    let nominal = NominalMotion::from_scene(&ms).expect("nominal");
    let tree = RigidTree::from_mechanism(&rigid).expect("tree");
    let mut rb = RigidDynamics::new(Arc::new(tree), rigid.clone());
    let mut lin = Linearizer::new(&ms).expect("linearizer");
    // 10 m, ρA 1.2 kg/m, ρI 6e-4 kg m: J = ρA L³/3 + ρI L about the hub
    let j = 1.2 * 1000.0 / 3.0 + 6e-4 * 10.0;
    let motion = nominal.joints[0].motion.clone();
    let mut worst: f64 = 0.0;
    for k in 0..=60 {
        let t = 0.5 * k as f64 + 0.013;
        rb.eval(t, &nominal);
        let tau0 = lin.at(t).expect("linearisation").tau0[0];
        let analytic = j * motion.eval(t)[2];
        let scale = j * 6.0 / 15.0;
        worst = worst.max((rb.js.reactions[0] - tau0).abs() / scale);
        assert!(
            (rb.js.reactions[0] - analytic).abs() <= 1e-10 * scale,
            "t = {t}: {} vs J θ̈ = {analytic}",
            rb.js.reactions[0]
        );
    }
    assert!(worst <= 1e-10, "reaction vs τ0: {worst:e}");
}

#[test]
fn the_fmu_nominal_outputs_use_the_reduction_and_nothing_without_actuators() {
    let two = two_link(&|s| s, None);
    let rigid = Arc::new(rigidify(&two.mechanism));
    let nominal = NominalMotion::from_scene(&two).expect("nominal");
    let c = CachedNominal::new(rigid, &nominal, 0.0, 0.01, 10).expect("cached");
    assert!(matches!(c.dynamics, NominalJointDynamics::Rigid(_)));
    let one = scene("one_link", &|s| s, None);
    let rigid = Arc::new(rigidify(&one.mechanism));
    let nominal = NominalMotion::from_scene(&one).expect("nominal");
    let mut c = CachedNominal::new(rigid, &nominal, 0.0, 0.01, 10).expect("cached");
    assert!(matches!(c.dynamics, NominalJointDynamics::None));
    c.eval(1.0, &nominal).expect("no-op");
    assert!(c.u0().is_empty() && c.mee().is_empty());
}
