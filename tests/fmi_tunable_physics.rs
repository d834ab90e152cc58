//! Tunable physics through the C ABI (dlopen of the built library): the
//! parameters are fixed (refused after initialisation), bounded (refused
//! outside their range with the bound in the message), and an FMU state
//! carries its physics (restored into an instance initialised with other
//! values, it continues bit for bit).

mod fmi_support;
use fmi_support::*;

/// The two-link FMU unzipped into its own directory `dir` (one per test:
/// the tests run in parallel and must not rewrite each other's files).
fn two_link(dir: &str) -> Unzipped {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two_link_planar/scene.toml");
    let text = std::fs::read_to_string(path)
        .unwrap()
        .replace("t_end = 1.5 ", "t_end = 0.2 ")
        .replace(
            "parameters = [\"masses.tip.m\", \"links.*.EI\", \"links.*.damping\"]",
            "parameters = [{ name = \"masses.tip.m\", max = 5.0 }, \"links.*.EI\"]",
        );
    assert!(text.contains("max = 5.0"));
    Unzipped::write(&scratch("tunable").join(dir), &text, &[])
}

#[test]
fn a_physical_parameter_is_fixed_bounded_and_positive_where_a_stiffness() {
    let u = two_link("fixed_bounded");
    let f = Fmu::new(&u, false);
    assert_eq!(f.set("masses.tip.m", 6.0), ERROR);
    assert!(
        f.last()
            .contains("masses.tip.m = 6 kg is above its maximum 5 kg"),
        "{}",
        f.last()
    );
    let f = Fmu::new(&u, false);
    assert_eq!(f.set("masses.tip.m", -0.1), ERROR);
    assert!(f.last().contains("below its minimum 0 kg"), "{}", f.last());
    let f = Fmu::new(&u, false);
    assert_eq!(f.set("links.fore.EI", 0.0), ERROR);
    assert!(
        f.last().contains("links.fore.EI must be positive [N.m2]"),
        "{}",
        f.last()
    );
    let f = Fmu::started(&u, false, &[("masses.tip.m", 2.0)], &[], Some(0.2));
    assert_eq!(f.real("masses.tip.m"), 2.0);
    assert_eq!(f.step(0.0, 1e-3), OK);
    assert_eq!(
        f.set("masses.tip.m", 1.0),
        ERROR,
        "set after initialisation"
    );
    assert!(
        f.last().contains("may not be set in state StepComplete")
            && f.last()
                .contains("expected an input or a tunable parameter"),
        "{}",
        f.last()
    );
}

#[test]
fn a_state_carries_its_physics_into_an_instance_with_other_values() {
    let u = two_link("state_carries");
    let a = Fmu::started(
        &u,
        false,
        &[("masses.tip.m", 2.0)],
        &[("fidelity", 2)],
        Some(0.2),
    );
    for k in 0..50 {
        assert_eq!(a.step(k as f64 * 1e-3, 1e-3), OK);
    }
    let saved = a.serialise();
    let b = Fmu::started(&u, false, &[], &[("fidelity", 2)], Some(0.2));
    assert_eq!(b.restore(&saved), OK, "{}", b.last());
    assert_eq!(b.real("masses.tip.m"), 2.0);
    for k in 50..100 {
        assert_eq!(a.step(k as f64 * 1e-3, 1e-3), OK);
        assert_eq!(b.step(k as f64 * 1e-3, 1e-3), OK);
    }
    assert_eq!(
        a.outputs(),
        b.outputs(),
        "restored physics continue bit for bit"
    );
    // and the payload mattered: an instance at the scene's 0.5 kg differs
    let c = Fmu::started(&u, false, &[], &[("fidelity", 2)], Some(0.2));
    for k in 0..100 {
        assert_eq!(c.step(k as f64 * 1e-3, 1e-3), OK);
    }
    assert_ne!(a.real("u0[1]"), c.real("u0[1]"));
}
