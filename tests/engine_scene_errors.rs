//! Mechanism scenes: the example loads into the expected model, overrides
//! apply, and every broken scene names file, line and field.

use std::path::Path;

use flexplant::engine::model::MassModel;
use flexplant::engine::scene::{load, JointDrive, Overrides};
use flexplant::scene::{Scene, SceneError};

const EXAMPLE: &str = include_str!("../examples/one_link/scene.toml");

fn scene(text: &str) -> Scene {
    Scene::from_text(Path::new("broken.toml"), text.to_string()).expect("classifies")
}

/// Load `text`, expect an error; check it names the file, the line and the field.
fn broken(text: &str, line: usize, field: &str) -> SceneError {
    let e = load(&scene(text), &Overrides::default()).expect_err("scene must be rejected");
    let shown = e.to_string();
    assert!(shown.starts_with("broken.toml:"), "no file in `{shown}`");
    assert_eq!(e.line, Some(line), "wrong line in `{shown}`");
    assert!(
        e.field.as_deref().is_some_and(|f| f.contains(field)),
        "field `{field}` not named in `{shown}`"
    );
    e
}

/// The one-link example with one line replaced (`from` must occur once).
fn edit(from: &str, to: &str) -> String {
    assert_eq!(EXAMPLE.matches(from).count(), 1, "`{from}` must be unique");
    EXAMPLE.replace(from, to)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle")
        + 1
}

#[test]
fn example_scene_builds_the_spinup_beam_with_four_flexible_elements() {
    let s = load(
        &Scene::from_text(Path::new("examples/one_link/scene.toml"), EXAMPLE.into()).unwrap(),
        &Overrides::default(),
    )
    .unwrap();
    assert_eq!(s.name, "one_link");
    // 4 beams × (ε1, ε2, ε3) flexible; the hub angle is prescribed.
    assert_eq!(s.mechanism.n_dofs(), 12);
    assert_eq!(s.mechanism.n_prescribed(), 1);
    assert_eq!(s.mechanism.n_coords(), 3 * (3 + 3));
    assert_eq!(s.mechanism.mass_model(), MassModel::Consistent);
    assert_eq!(s.joints.len(), 1);
    assert!(matches!(s.joints[0].drive, JointDrive::Prescribed(_)));
    assert_eq!(s.simulation.t_end, 30.0);
    assert_eq!(s.simulation.step, 0.01);
    let tip = s.mechanism.outputs()[0].node;
    let x0 = s.mechanism.initial_coords();
    assert_eq!(x0[3 * tip.0], 10.0);
    // Intermediate nodes are evenly spaced on the link.
    let n2 = s.mechanism.node_id("arm.2").expect("generated node");
    assert_eq!(x0[3 * n2.0], 5.0);
}

#[test]
fn overrides_change_element_count_and_mass_model() {
    let ov = Overrides {
        elements: Some(8),
        mass: Some(MassModel::Lumped),
    };
    let s = load(&scene(EXAMPLE), &ov).unwrap();
    assert_eq!(s.mechanism.n_dofs(), 24);
    assert_eq!(s.mechanism.mass_model(), MassModel::Lumped);
    assert!(s.mechanism.node_id("arm.7").is_some());
}

#[test]
fn unknown_key_is_rejected_with_its_line() {
    let text = edit("EI = 1.4e4 ", "EJ = 1.4e4 ");
    let e = broken(&text, line_of(&text, "EJ ="), "links[0].EJ");
    assert!(e.message.contains("unknown field"), "{}", e.message);
}

#[test]
fn missing_field_names_itself() {
    let text = edit(
        "EI = 1.4e4                    # bending stiffness [N m²]\n",
        "",
    );
    let e = load(&scene(&text), &Overrides::default()).unwrap_err();
    let shown = e.to_string();
    assert!(shown.contains("missing field `EI`"), "{shown}");
    assert!(e.line.is_some(), "{shown}");
    assert_eq!(e.field.as_deref(), Some("links[0].EI"), "{shown}");
}

#[test]
fn wrong_type_names_field_and_line() {
    let text = edit("elements = 4", "elements = \"four\"");
    broken(&text, line_of(&text, "elements ="), "links[0].elements");
}

#[test]
fn unknown_node_name_is_reported_at_the_reference() {
    let text = edit(
        "nodes = [\"ground\", \"hub\"]",
        "nodes = [\"ground\", \"hb\"]",
    );
    let e = broken(&text, line_of(&text, "\"hb\""), "hinges[0].nodes");
    assert!(e.message.contains("unknown node `hb`"), "{}", e.message);
    assert!(
        e.message.contains("ground"),
        "lists known nodes: {}",
        e.message
    );
}

#[test]
fn unknown_motion_name_is_reported() {
    let text = edit("motion = \"spinup\"", "motion = \"spin\"");
    let e = broken(&text, line_of(&text, "\"spin\""), "hinges[0].motion");
    assert!(e.message.contains("spinup"), "{}", e.message);
}

#[test]
fn invalid_class_is_reported() {
    let text = edit("class = \"prescribed\"", "class = \"revolute\"");
    let e = broken(&text, line_of(&text, "revolute"), "hinges[0].class");
    assert!(
        e.message.contains("prescribed"),
        "lists variants: {}",
        e.message
    );
}

#[test]
fn motion_parameters_are_checked_per_kind() {
    let text = edit("T = 15.0 ", "t1 = 15.0 ");
    let e = broken(&text, line_of(&text, "t1 ="), "motions[0].t1");
    assert!(e.message.contains("not a parameter"), "{}", e.message);
    let text = edit("T = 15.0                      # spin-up time [s]\n", "");
    let e = broken(&text, line_of(&text, "kind = \"spinup\""), "motions[0].T");
    assert!(e.message.contains("missing"), "{}", e.message);
    let text = edit("T = 15.0 ", "T = -1.0 ");
    broken(&text, line_of(&text, "T = -1.0"), "motions[0].T");
}

#[test]
fn non_physical_section_values_are_rejected() {
    let text = edit("EA = 2.8e7 ", "EA = -2.8e7 ");
    let e = broken(&text, line_of(&text, "EA = -2.8e7"), "links[0].EA");
    assert!(e.message.contains("positive"), "{}", e.message);
    let text = edit("elements = 4", "elements = 0");
    broken(&text, line_of(&text, "elements = 0"), "links[0].elements");
}

#[test]
fn underconstrained_mechanism_is_explained() {
    let text = edit("fixed = [\"x\", \"y\", \"phi\"]", "fixed = [\"x\", \"y\"]");
    let e = load(&scene(&text), &Overrides::default()).unwrap_err();
    assert!(e.message.contains("free coordinates"), "{e}");
    assert!(e.to_string().starts_with("broken.toml"), "{e}");
}

#[test]
fn hinge_between_distant_nodes_points_at_the_hinge() {
    let text = edit(
        "position = [0.0, 0.0]         # [m]\n\n[[nodes]]\nname = \"tip\"",
        "position = [0.0, 0.5]         # [m]\n\n[[nodes]]\nname = \"tip\"",
    );
    let e = broken(&text, line_of(&text, "[[hinges]]") + 1, "hinges[0]");
    assert!(e.message.contains("coincident"), "{e}");
}

#[test]
fn table_motion_errors_name_the_table_file_and_its_line() {
    let dir = std::env::temp_dir().join(format!("flexplant-scene-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("hub.csv"), "t, e\n0, 0\n1, zero\n").unwrap();
    let text = edit(
        "kind = \"spinup\"\nomega = 6.0                   # final rate Ω [rad/s]\nT = 15.0                      # spin-up time [s]",
        "kind = \"table\"\nfile = \"hub.csv\"",
    );
    let s = Scene::from_text(&dir.join("scene.toml"), text.clone()).unwrap();
    let e = load(&s, &Overrides::default()).unwrap_err();
    let shown = e.to_string();
    assert!(shown.contains("hub.csv:3"), "{shown}");
    assert_eq!(e.line, Some(line_of(&text, "file = \"hub.csv\"")));
    // A good table loads and drives the hinge.
    std::fs::write(dir.join("hub.csv"), "t, e\n0, 0\n1, 0.5\n2, 2\n3, 4.5\n").unwrap();
    let s = load(&s, &Overrides::default()).unwrap();
    let JointDrive::Prescribed(m) = &s.joints[0].drive else {
        panic!("prescribed")
    };
    assert!((m.eval(1.5)[0] - 1.125).abs() < 1e-12);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mass_model_is_read_from_the_scene_and_bad_names_are_rejected() {
    let text = edit("mass = \"consistent\"", "mass = \"cubic\"");
    let s = load(&scene(&text), &Overrides::default()).unwrap();
    assert_eq!(s.mechanism.mass_model(), MassModel::Cubic);
    let text = edit("mass = \"consistent\"", "mass = \"heavy\"");
    let e = broken(&text, line_of(&text, "\"heavy\""), "model.mass");
    assert!(
        e.message.contains("lumped"),
        "lists variants: {}",
        e.message
    );
}

#[test]
fn poly_and_trapezoid_motions_are_read_with_their_parameters() {
    use flexplant::engine::trajectory::{AccelShape, Quintic, Trapezoid};
    let spin = "kind = \"spinup\"\nomega = 6.0                   # final rate Ω [rad/s]\nT = 15.0                      # spin-up time [s]";
    let cases = [
        (
            "kind = \"poly\"\ne0 = 0.0\ne1 = 1.5\nt0 = 0.5\nt1 = 2.0",
            Quintic {
                e0: 0.0,
                e1: 1.5,
                t0: 0.5,
                t1: 2.0,
            }
            .eval(1.1),
        ),
        (
            "kind = \"trapezoid\"\ne0 = 0.0\ne1 = 1.0\nt_acc = 0.2\nt_dec = 0.2\nduration = 1.0",
            Trapezoid {
                e0: 0.0,
                e1: 1.0,
                t0: 0.0,
                t_acc: 0.2,
                t_dec: 0.2,
                duration: 1.0,
                shape: AccelShape::Smooth,
            }
            .eval(0.1),
        ),
    ];
    for (k, (text, expected)) in cases.iter().enumerate() {
        let s = load(&scene(&edit(spin, text)), &Overrides::default()).unwrap();
        let JointDrive::Prescribed(m) = &s.joints[0].drive else {
            panic!("prescribed")
        };
        let t = if k == 0 { 1.1 } else { 0.1 };
        assert_eq!(m.eval(t), *expected);
    }
    // t_acc + t_dec longer than the motion is rejected at `duration`.
    let text = edit(
        spin,
        "kind = \"trapezoid\"\ne0 = 0.0\ne1 = 1.0\nt_acc = 0.6\nt_dec = 0.6\nduration = 1.0",
    );
    broken(
        &text,
        line_of(&text, "duration = 1.0"),
        "motions[0].duration",
    );
}

#[test]
fn table_motion_files_are_listed_as_scene_resources() {
    let text = edit(
        "kind = \"spinup\"\nomega = 6.0                   # final rate Ω [rad/s]\nT = 15.0                      # spin-up time [s]",
        "kind = \"table\"\nfile = \"data/hub.csv\"",
    );
    let s = scene(&text);
    assert_eq!(
        flexplant::scene::resource_files(&s).unwrap(),
        vec!["data/hub.csv".to_string()]
    );
    assert!(flexplant::scene::resource_files(&scene(EXAMPLE))
        .unwrap()
        .is_empty());
}

/// The one-link example with one more `[[motions]]` entry (`extra`, its lines).
fn with_motion(extra: &str) -> String {
    edit(
        "[[motions]]\nname = \"spinup\"",
        &format!("{extra}\n\n[[motions]]\nname = \"spinup\""),
    )
}

const ARM_YAW: &str = "[[motions]]\nname = \"yaw\"\nkind = \"line_ik\"\nfrom = [0.536, 0.0, 0.0]\nto = [0.0, 1.3, 0.0]\nlink = 1.0\nangle = \"yaw\"\nt_acc = 0.2\nt_dec = 0.2\nduration = 1.0";

#[test]
fn line_ik_motion_reads_the_spatial_arm_path_of_issue_10() {
    let text = with_motion(ARM_YAW);
    let s = load(&scene(&text), &Overrides::default()).unwrap();
    let (_, m) = s.motions.iter().find(|(n, _)| n == "yaw").unwrap();
    let [e0, ..] = m.eval(0.0);
    let [e1, ..] = m.eval(1.5);
    assert_eq!(e0, 0.0);
    assert!((e1 - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // the yaw turns counter-clockwise throughout the motion
    assert!((1..10).all(|k| m.eval(0.1 * k as f64)[1] > 0.0));
}

#[test]
fn line_ik_motion_errors_name_line_and_field() {
    let t = with_motion(&ARM_YAW.replace("to = [0.0, 1.3, 0.0]", "to = [0.0, 2.5, 0.0]"));
    let e = broken(&t, line_of(&t, "to = [0.0, 2.5"), "motions[0].to");
    assert!(e.message.contains("cannot reach"), "{e}");
    let t = with_motion(&ARM_YAW.replace("to = [0.0, 1.3, 0.0]", "to = [0.0, 1.3]"));
    broken(&t, line_of(&t, "to = [0.0, 1.3]"), "motions[0].to");
    let t = with_motion(&ARM_YAW.replace("angle = \"yaw\"\n", ""));
    broken(&t, line_of(&t, "kind = \"line_ik\""), "motions[0].angle");
    let t = with_motion(&ARM_YAW.replace("link = 1.0", "link = -1.0"));
    broken(&t, line_of(&t, "link = -1.0"), "motions[0].link");
    let t = with_motion(&ARM_YAW.replace("link = 1.0", "omega = 1.0\nlink = 1.0"));
    broken(&t, line_of(&t, "omega = 1.0"), "motions[0].omega");
}
