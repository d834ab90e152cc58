//! The mechanism FMU's value references ([`flexplant::mechanism::Layout`],
//! allocated in table order) name the variables the model description
//! lists there: every scalar of the table in exactly one layout range, the
//! first and last of each range by name, for a planar scene with tunable
//! physics (with and without `sigma[j]` inputs) and a spatial one.

use flexplant::mechanism::{Layout, MechanismModel};
use flexplant::plant::PlantModel;
use flexplant::scene::Scene;
use std::path::Path;

fn model(example: &str, edit: impl Fn(String) -> String) -> MechanismModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(example);
    let text = edit(std::fs::read_to_string(&path).expect("scene file"));
    MechanismModel::from_scene(&Scene::from_text(&path, text).expect("scene")).expect("model")
}

/// (first value reference, count, name of the first, name of the last)
fn ranges(
    l: &Layout,
    names: &[String],
    point_columns: &[&str],
) -> Vec<(usize, usize, String, String)> {
    let (na, nj) = (l.n_act, l.n_joints);
    let one = |at: usize, name: &str| (at, 1, name.to_string(), name.to_string());
    let arr =
        |at: usize, n: usize, base: &str| (at, n, format!("{base}[1]"), format!("{base}[{n}]"));
    let p0 = names[l.points].split('.').next().unwrap().to_string();
    let last_point = names[l.points + l.point_stride * l.n_points - 1]
        .split('.')
        .next()
        .unwrap()
        .to_string();
    vec![
        one(l.fidelity, "fidelity"),
        one(l.stiffening, "stiffening"),
        one(l.excitation, "internalExcitation"),
        one(l.max_step, "maxStep"),
        one(l.rho_inf, "rhoInf"),
        one(l.grid, "grid"),
        arr(l.kp, na, "Kp"),
        arr(l.du, na, "du"),
        arr(l.sigma, l.n_sigma, "sigma"),
        arr(l.de, nj, "de"),
        arr(l.dtau, nj, "dtau"),
        (
            l.points,
            l.point_stride * l.n_points,
            format!("{p0}.{}", point_columns[0]),
            format!("{last_point}.{}", point_columns[point_columns.len() - 1]),
        ),
        arr(l.omega, l.n_omega, "omega"),
        one(l.modes, "modes"),
        one(l.mode_correction, "modeCorrection"),
        one(l.frozen, "frozenModes"),
        (l.mee, na * na, "Mee[1,1]".into(), format!("Mee[{na},{na}]")),
        arr(l.u0, na, "u0"),
        one(l.exact_nominal, "exactNominalOutputs"),
        one(l.max_deviation, "maxDeviation"),
        one(l.tip_tolerance, "tipTolerance"),
        one(l.auto_bandwidth, "autoBandwidth"),
        one(l.chosen_fidelity, "chosenFidelity"),
        one(l.chosen_modes, "chosenModes"),
        one(l.chosen_correction, "chosenModeCorrection"),
        one(l.tip_error, "tipErrorEstimate"),
        one(l.newton_tolerance, "newtonTolerance"),
        (
            l.physics,
            l.n_physics,
            names.get(l.physics).cloned().unwrap_or_default(),
            names.last().cloned().unwrap_or_default(),
        ),
    ]
}

fn check(m: &MechanismModel, spatial: bool) {
    let l = m.layout();
    let names: Vec<String> = m
        .description()
        .variables
        .into_iter()
        .map(|v| v.name)
        .collect();
    assert_eq!(names.len(), l.len, "the layout's length is the table's");
    let columns: &[&str] = if spatial {
        &["x", "y", "z", "dx", "dy", "dz", "v"]
    } else {
        &["x", "y", "dx", "dy", "v"]
    };
    assert_eq!(l.point_stride, columns.len());
    for k in 0..l.point_stride * l.n_points {
        let col = names[l.points + k].rsplit('.').next().unwrap();
        assert_eq!(
            col,
            columns[k % l.point_stride],
            "point column at {}",
            l.points + k
        );
    }
    let mut owner = vec![0usize; l.len];
    for (at, n, first, last) in ranges(&l, &names, columns) {
        for o in &mut owner[at..at + n] {
            *o += 1;
        }
        if n > 0 {
            assert_eq!(names[at], first, "value reference {at}");
            assert_eq!(names[at + n - 1], last, "value reference {}", at + n - 1);
        }
    }
    assert!(
        owner.iter().all(|&c| c == 1),
        "every variable in exactly one layout range: {owner:?}"
    );
}

#[test]
fn layout_names_every_variable_of_the_planar_table_with_physics() {
    let m = model("examples/two_link_planar/scene.toml", |t| t);
    assert!(m.layout().n_physics > 0 && m.layout().n_sigma == 0);
    check(&m, false);
}

#[test]
fn layout_names_every_variable_with_sigma_inputs() {
    let m = model("examples/two_link_planar/scene.toml", |t| {
        assert_eq!(t.matches("\n[fmu]\n").count(), 1);
        t.replace("\n[fmu]\n", "\n[fmu]\nsigma_inputs = true\n")
    });
    assert!(m.layout().n_sigma > 1);
    check(&m, false);
}

#[test]
fn layout_names_every_variable_of_the_spatial_table() {
    let m = model("examples/arm3d/scene.toml", |t| t);
    assert_eq!(m.layout().point_stride, 7);
    check(&m, true);
}

#[test]
fn newton_tolerance_is_a_tunable_unitless_parameter_starting_at_the_scenes_value() {
    use model_description::{Causality, Variability};
    for example in ["examples/one_link/scene.toml", "examples/arm3d/scene.toml"] {
        let m = model(example, |t| t);
        let d = m.description();
        let vr = d
            .value_reference("newtonTolerance")
            .expect("newtonTolerance");
        assert_eq!(vr, m.layout().newton_tolerance);
        let v = &d.variables[vr];
        assert_eq!(v.causality, Causality::Parameter);
        assert_eq!(v.variability, Variability::Tunable);
        assert_eq!(v.unit.as_deref(), Some("1"));
        let scene = flexplant::perturbation::Settings::default().newton_rtol;
        assert_eq!(v.start, Some(scene));
        assert_eq!(m.start_values()[vr], scene);
        assert_eq!(v.max, Some(flexplant::mechanism::NEWTON_TOLERANCE_MAX));
        assert!(v.description.contains("--newton-tol"), "{}", v.description);
        // in the XML as written into the FMU
        let (_, xml) = d.to_xml_with_guid().expect("xml");
        let at = xml.find("name=\"newtonTolerance\"").expect("in the XML");
        let end = at + xml[at..].find("</ScalarVariable>").expect("closed");
        let sv = &xml[at..end];
        for attr in [
            "causality=\"parameter\"",
            "variability=\"tunable\"",
            "unit=\"1\"",
            "start=\"1e-9\"",
        ] {
            assert!(sv.contains(attr), "{attr} in {sv}");
        }
    }
}
