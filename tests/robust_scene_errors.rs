//! Scene validation gaps of issue 13 item 10: each of these scenes used to
//! be accepted (and failed later as "singular constraint Jacobian" or
//! "Newton did not converge") or was reported at the wrong line; each is
//! now an error naming file, line and field. `flexplant chart` and
//! `flexplant simulate` report the same line; an LTV output's unit error is
//! at its own `[[outputs]]` line.

use std::path::{Path, PathBuf};
use std::process::Command;

use flexplant::engine::scene::{load, Overrides};
use flexplant::scene::{Scene, SceneError};

const ONE_LINK: &str = include_str!("../examples/one_link/scene.toml");
const TWO_LINK: &str = include_str!("../examples/two_link_planar/scene.toml");

fn scene(text: &str) -> Scene {
    Scene::from_text(Path::new("broken.toml"), text.to_string()).expect("classifies")
}

/// `text` with `from` (unique) replaced by `to`, and the 1-based line of
/// `needle` in the result.
fn edit(base: &str, from: &str, to: &str, needle: &str) -> (String, usize) {
    assert_eq!(base.matches(from).count(), 1, "`{from}` must be unique");
    let t = base.replace(from, to);
    let line = t.lines().position(|l| l.contains(needle)).expect("needle") + 1;
    (t, line)
}

fn broken(text: &str, line: usize, field: &str) -> SceneError {
    let e = load(&scene(text), &Overrides::default()).expect_err("scene must be rejected");
    let shown = e.to_string();
    assert!(shown.starts_with("broken.toml:"), "no file in `{shown}`");
    assert_eq!(e.line, Some(line), "wrong line in `{shown}`");
    assert_eq!(e.field.as_deref(), Some(field), "`{shown}`");
    e
}

#[test]
fn a_hinge_joining_a_node_to_itself_is_an_error_at_the_hinge() {
    let (t, line) = edit(
        ONE_LINK,
        "nodes = [\"ground\", \"hub\"]",
        "nodes = [\"hub\", \"hub\"]",
        "nodes = [\"hub\", \"hub\"]",
    );
    let e = broken(&t, line, "hinges[0].nodes");
    assert!(e.message.contains("itself"), "{e}");
}

#[test]
fn non_finite_loads_and_gravity_are_errors_at_their_line() {
    let (t, line) = edit(
        ONE_LINK,
        "gravity = [0.0, 0.0]",
        "gravity = [0.0, nan]",
        "gravity =",
    );
    broken(&t, line, "model.gravity");
    let with_load = format!("{ONE_LINK}\n[[loads]]\nnode = \"tip\"\nforce = [inf, 0.0]\n");
    let line = with_load.lines().count();
    broken(&with_load, line, "loads[0].force");
    let with_moment = format!("{ONE_LINK}\n[[loads]]\nnode = \"tip\"\nmoment = nan\n");
    let line = with_moment.lines().count();
    broken(&with_moment, line, "loads[0].moment");
}

#[test]
fn masses_beyond_the_documented_bound_are_errors() {
    let (t, line) = edit(TWO_LINK, "m = 0.5 ", "m = 1e300 ", "m = 1e300");
    let e = broken(&t, line, "masses[3].m");
    assert!(e.message.contains("at most"), "{e}");
    let (t, line) = edit(TWO_LINK, "J = 5e-4 ", "J = -1.0 ", "J = -1.0");
    broken(&t, line, "masses[3].J");
    let (t, line) = edit(ONE_LINK, "EI = 1.4e4 ", "EI = 1e300 ", "EI = 1e300");
    broken(&t, line, "links[0].EI");
}

#[test]
fn three_component_positions_and_gravity_in_a_planar_scene_are_errors() {
    let (t, line) = edit(
        ONE_LINK,
        "position = [10.0, 0.0]",
        "position = [10.0, 0.0, 1.0]",
        "position = [10.0, 0.0, 1.0]",
    );
    let e = broken(&t, line, "nodes[2].position");
    assert!(e.message.contains("3 components"), "{e}");
    let (t, line) = edit(
        ONE_LINK,
        "gravity = [0.0, 0.0]",
        "gravity = [0.0, 0.0, -9.81]",
        "gravity =",
    );
    broken(&t, line, "model.gravity");
}

#[test]
fn a_hinge_error_is_reported_at_the_hinge_even_if_an_output_has_its_name() {
    // the elbow hinge joins non-coincident nodes; an output is called
    // `elbow` too
    let (t, line) = edit(
        TWO_LINK,
        "nodes = [\"elbow\", \"forearm\"]",
        "nodes = [\"elbow\", \"tip\"]",
        "nodes = [\"elbow\", \"tip\"]",
    );
    let hinge_name_line = t
        .lines()
        .position(|l| l.starts_with("name = \"elbow\"                # e[2]"))
        .unwrap()
        + 1;
    assert!(hinge_name_line < line);
    let e = load(&scene(&t), &Overrides::default()).unwrap_err();
    assert_eq!(e.line, Some(hinge_name_line), "{e}");
    assert_eq!(e.field.as_deref(), Some("hinges[1]"), "{e}");
}

#[test]
fn an_ltv_output_unit_error_is_reported_at_its_outputs_line() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/ltv_oscillator/scene.toml");
    let mut s = Scene::load(&path).unwrap();
    let text = s.text.clone();
    let second = text.rfind("unit = \"m\"").unwrap();
    s.text = format!(
        "{}unit = \"furlong\"{}",
        &text[..second],
        &text[second + 10..]
    );
    let line = s.text.lines().position(|l| l.contains("furlong")).unwrap() + 1;
    let e = match flexplant::scene::build_plant(&s) {
        Err(e) => e,
        Ok(_) => panic!("unit accepted"),
    };
    assert_eq!(e.line, Some(line), "{e}");
    assert_eq!(e.field.as_deref(), Some("outputs[1].unit"), "{e}");
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexplant-robust-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn flexplant(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_flexplant"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn chart_and_simulate_report_a_scene_error_at_the_same_line_and_non_utf8_has_a_position() {
    let d = scratch("chart");
    let link_ei = "EI = 3025.10                  # [N m²]";
    assert_eq!(TWO_LINK.matches(link_ei).count(), 2);
    let t = TWO_LINK.replacen(link_ei, "EI = -1.0 # [N m²]", 1);
    let line = t.lines().position(|l| l.starts_with("EI = -1.0")).unwrap() + 1;
    let p = d.join("scene.toml");
    std::fs::write(&p, &t).unwrap();
    let ps = p.to_str().unwrap();
    let out = d.join("out");
    let (c1, e1) = flexplant(&["simulate", ps, "--out", "-", "--quiet"]);
    let (c2, e2) = flexplant(&["chart", ps, "--out", out.to_str().unwrap()]);
    let want = format!("{ps}:{line}: field `links[0].EI`");
    assert_eq!(c1, Some(2), "{e1}");
    assert_eq!(c2, Some(2), "{e2}");
    assert!(e1.contains(&want), "simulate: {e1}");
    assert!(e2.contains(&want), "chart: {e2}");
    let mut bytes = TWO_LINK.as_bytes().to_vec();
    let at = TWO_LINK.find("name = \"two_link_planar\"").unwrap() + 8;
    bytes[at] = 0xff;
    std::fs::write(&p, bytes).unwrap();
    let line = TWO_LINK[..at].matches('\n').count() + 1;
    let (c, e) = flexplant(&["simulate", ps, "--out", "-", "--quiet"]);
    std::fs::remove_dir_all(&d).ok();
    assert_eq!(c, Some(2), "{e}");
    assert!(
        e.contains(&format!("{ps}:{line}:")) && e.contains("UTF-8"),
        "{e}"
    );
}
