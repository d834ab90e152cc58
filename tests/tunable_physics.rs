//! Tunable physics (`[fmu] parameters`): a physical parameter set before
//! initialisation gives the model of the scene file edited to that value,
//! in every fidelity; instances with equal values share one rebuilt model;
//! the parameter list is checked where the scene is read.

use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;
use std::path::Path;

fn two_link_text() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/two_link_planar/scene.toml");
    let text = std::fs::read_to_string(path)
        .unwrap()
        .replace("t_end = 1.5 ", "t_end = 0.3 ");
    // without the example's own [fmu] table (each test gives its list)
    let from = "[fmu]\nparameters = [\"masses.tip.m\", \"links.*.EI\", \"links.*.damping\"]\n";
    assert_eq!(text.matches(from).count(), 1);
    text.replace(from, "")
}

const PARAMS: &str = "\n[fmu]\nparameters = [\"masses.tip.m\", \"links.*.EI\", { name = \"links.*.damping\", min = 0.0, max = 1e-3 }]\n";

fn model(text: &str) -> MechanismModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/two_link_planar/scene.toml");
    MechanismModel::from_scene(&Scene::from_text(&path, text.to_string()).expect("scene"))
        .expect("model")
}

/// The payload entry of the two-link scene with mass `m` [kg].
fn with_payload(text: &str, m: &str) -> String {
    let from = "node = \"tip\"                  # payload\nm = 0.5 ";
    assert_eq!(text.matches(from).count(), 1);
    text.replace(
        from,
        &format!("node = \"tip\"                  # payload\nm = {m} "),
    )
}

/// u0[1], u0[2], de[1], de[2], tip.dx, tip.dy after each of 300 steps of
/// 1 ms (a small du[1] excitation), fidelity `fid`, `params` set first.
fn run(m: &MechanismModel, fid: f64, params: &[(&str, f64)]) -> Vec<[f64; 6]> {
    let d = m.description();
    let vr = |n: &str| d.value_reference(n).unwrap_or_else(|| panic!("{n}"));
    let mut values = m.start_values();
    values[vr("fidelity")] = fid;
    for (n, x) in params {
        values[vr(n)] = *x;
    }
    let mut inst = m.instantiate();
    inst.set_experiment(0.0, Some(0.3));
    inst.initialize(0.0, &mut values).expect("initialize");
    let names = ["u0[1]", "u0[2]", "de[1]", "de[2]", "tip.dx", "tip.dy"];
    let mut rows = Vec::new();
    for k in 0..300 {
        values[vr("du[1]")] = 0.05 * (k as f64 * 0.02).sin();
        inst.do_step(k as f64 * 1e-3, 1e-3, &mut values, &mut NoLog)
            .expect("step");
        rows.push(names.map(|n| values[vr(n)]));
    }
    rows
}

fn max_diff(a: &[[f64; 6]], b: &[[f64; 6]], col: usize) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x[col] - y[col]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn a_payload_parameter_gives_the_model_of_the_edited_scene_in_every_fidelity() {
    let base = two_link_text() + PARAMS;
    let tuned = model(&base);
    let edited = model(&with_payload(&base, "1.25"));
    assert_eq!(
        tuned
            .physics()
            .params
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>(),
        [
            "masses.tip.m",
            "links.upper.EI",
            "links.fore.EI",
            "links.upper.damping",
            "links.fore.damping"
        ]
    );
    for fid in [2.0, 3.0, 1.0] {
        let a = run(&tuned, fid, &[("masses.tip.m", 1.25)]);
        let b = run(&edited, fid, &[]);
        let nominal = run(&tuned, fid, &[]);
        for col in 0..6 {
            let scale = b.iter().map(|r| r[col].abs()).fold(0.0, f64::max);
            let d = max_diff(&a, &b, col);
            assert!(
                d <= 1e-12 * scale,
                "fidelity {fid}, column {col}: parameter vs edited scene differ by {d:e} (scale {scale:e})"
            );
        }
        // the payload matters: u0 and the response change
        let du0 = max_diff(&a, &nominal, 0);
        let ddx = max_diff(&a, &nominal, 4);
        let u0_scale = nominal.iter().map(|r| r[0].abs()).fold(0.0, f64::max);
        assert!(
            du0 > 0.1 * u0_scale,
            "fidelity {fid}: u0[1] changes by {du0} of {u0_scale}"
        );
        assert!(ddx > 1e-5, "fidelity {fid}: tip.dx changes by {ddx} m");
    }
}

#[test]
fn instances_with_equal_physics_values_share_one_rebuilt_model() {
    let m = model(&(two_link_text() + PARAMS));
    assert_eq!(m.physics_rebuilds(), 0);
    let a = run(&m, 2.0, &[("masses.tip.m", 0.8)]);
    let b = run(&m, 2.0, &[("masses.tip.m", 0.8)]);
    assert_eq!(m.physics_rebuilds(), 1, "equal values: one rebuild");
    assert!(a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    run(&m, 2.0, &[]);
    assert_eq!(m.physics_rebuilds(), 1, "the scene's values: no rebuild");
    run(&m, 2.0, &[("links.fore.EI", 2000.0)]);
    assert_eq!(m.physics_rebuilds(), 2, "other values: their own model");
}

#[test]
fn scaling_the_ei_of_every_link_by_4_doubles_the_first_frequency() {
    // the lowest joints-locked bending frequency omega[1] at t = 0 scales
    // with sqrt(EI) when every link's EI is scaled (mass unchanged)
    let m = model(&(two_link_text() + PARAMS));
    let d = m.description();
    let vr = |n: &str| d.value_reference(n).unwrap();
    let omega = |ei: f64| {
        let mut values = m.start_values();
        values[vr("links.upper.EI")] = ei;
        values[vr("links.fore.EI")] = ei;
        let mut inst = m.instantiate();
        inst.initialize(0.0, &mut values).expect("initialize");
        values[vr("omega[1]")]
    };
    let (w1, w4) = (omega(3025.10), omega(4.0 * 3025.10));
    assert!(
        (w4 / w1 - 2.0).abs() < 1e-9,
        "omega[1] {w1} -> {w4} rad/s, ratio {}",
        w4 / w1
    );
}

fn scene_error(params: &str) -> String {
    let path = Path::new("s.toml");
    let s = Scene::from_text(
        path,
        two_link_text() + "\n[fmu]\nparameters = " + params + "\n",
    )
    .expect("scene");
    match MechanismModel::from_scene(&s) {
        Ok(_) => panic!("{params} accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_bad_parameter_list_is_a_scene_error_naming_the_entry() {
    for (params, expect) in [
        (
            "[\"masses.hub.m\"]",
            "no [[masses]] entry with node = \"hub\"",
        ),
        (
            "[\"masses.tip.EI\"]",
            "`EI` is not a tunable number of [[masses]]",
        ),
        ("[\"links.upper.GJ\"]", "not a number of a planar scene"),
        ("[\"joints.a.b\"]", "unknown table `joints`"),
        ("[\"masses.tip\"]", "expected TABLE.ENTRY.KEY"),
        ("[\"masses.tip.m\", \"masses.tip.m\"]", "named twice"),
        (
            "[{ name = \"masses.tip.m\", min = 0.6 }]",
            "outside the range [0.6",
        ),
        ("[{ name = \"masses.tip.m\", max = -1.0 }]", "range [0, -1]"),
    ] {
        let e = scene_error(params);
        assert!(
            e.contains("field `fmu.parameters`") && e.contains(expect),
            "{params}: {e}"
        );
    }
}

#[test]
fn the_spatial_arms_payload_parameter_gives_the_model_of_the_edited_scene() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("t_end = 2.0 ", "t_end = 0.05 ");
    let from = "node = \"tip\"                    # payload\nm = 2.0 ";
    assert_eq!(text.matches(from).count(), 1);
    let edited = text.replace(
        from,
        "node = \"tip\"                    # payload\nm = 2.5 ",
    );
    let load = |t: &str| {
        MechanismModel::from_scene(&Scene::from_text(&path, t.to_string()).expect("scene"))
            .expect("model")
    };
    let (tuned, edited) = (load(&text), load(&edited));
    let run = |m: &MechanismModel, payload: Option<f64>| {
        let d = m.description();
        let vr = |n: &str| d.value_reference(n).unwrap_or_else(|| panic!("{n}"));
        let mut values = m.start_values();
        if let Some(x) = payload {
            values[vr("masses.tip.m")] = x;
        }
        let mut inst = m.instantiate();
        inst.set_experiment(0.0, Some(0.05));
        inst.initialize(0.0, &mut values).expect("initialize");
        let mut rows = Vec::new();
        for k in 0..50 {
            inst.do_step(k as f64 * 1e-3, 1e-3, &mut values, &mut NoLog)
                .expect("step");
            rows.push(["u0[2]", "tip.dx", "tip.dz"].map(|n| values[vr(n)]));
        }
        rows
    };
    let (a, b, nominal) = (
        run(&tuned, Some(2.5)),
        run(&edited, None),
        run(&tuned, None),
    );
    for col in 0..3 {
        let scale = b.iter().map(|r| r[col].abs()).fold(0.0, f64::max);
        let d = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x[col] - y[col]).abs())
            .fold(0.0, f64::max);
        assert!(d <= 1e-12 * scale, "column {col}: {d:e} of {scale:e}");
    }
    assert!(
        a.iter().zip(&nominal).any(|(x, y)| x[0] != y[0]),
        "the payload moves u0[2]"
    );
}
