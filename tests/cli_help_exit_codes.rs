//! Every `flexplant` command (and `fmu-build`): `--help` explains every
//! option the command accepts, `--version` prints the crate version, usage
//! and scene errors exit 2 with a message, `--newton-tol` reaches the
//! nonlinear run's Newton iteration.

use std::path::PathBuf;
use std::process::{Command, Output};

const ONE_LINK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/one_link/scene.toml");
const TWO_LINK: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/examples/two_link_planar/scene.toml"
);

fn flexplant(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flexplant"))
        .args(args)
        .output()
        .expect("runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A scratch directory of one test, removed when dropped (also on failure).
struct Scratch(PathBuf);

impl Scratch {
    fn new(test: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("flexplant-help-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
    fn path(&self, name: &str) -> String {
        self.0.join(name).to_string_lossy().into_owned()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The scene options `linearize` and `bode` share.
const SCENE_OPTIONS: [&str; 6] = [
    "--stiffening",
    "--kp",
    "--elements",
    "--mass",
    "--grid",
    "--t-end",
];

/// (command, every option its parser accepts)
fn commands() -> Vec<(&'static str, Vec<&'static str>)> {
    let with_scene = |own: &[&'static str]| [own, &SCENE_OPTIONS[..]].concat();
    vec![
        (
            "simulate",
            vec![
                "--out",
                "--fidelity",
                "--stiffening",
                "--t-end",
                "--step",
                "--elements",
                "--mass",
                "--rho-inf",
                "--newton-tol",
                "--quiet",
            ],
        ),
        (
            "modes",
            vec![
                "--out",
                "--stiffening",
                "--kp",
                "--free",
                "--plot",
                "--elements",
            ],
        ),
        (
            "chart",
            vec!["--out", "--t-end", "--step", "--max-modes", "--kp"],
        ),
        ("linearize", with_scene(&["--out", "--no-excitation"])),
        (
            "bode",
            with_scene(&[
                "--out",
                "--time",
                "--input",
                "--output",
                "--controller",
                "--omega-min",
                "--omega-max",
                "--points",
                "--no-plot",
                "--python",
            ]),
        ),
    ]
}

#[test]
fn every_command_help_exits_0_and_explains_every_option() {
    for (cmd, options) in commands() {
        let o = flexplant(&[cmd, "--help"]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{cmd} --help: {}",
            text(&o.stderr)
        );
        let help = text(&o.stdout);
        assert!(help.contains(&format!("flexplant {cmd}")), "{cmd}: {help}");
        for opt in &options {
            // the option followed by its explanation on the same line
            let line = help
                .lines()
                .find(|l| l.trim_start().starts_with(opt))
                .unwrap_or_else(|| panic!("{cmd} --help does not explain {opt}:\n{help}"));
            let rest = line.trim_start()[opt.len()..].trim();
            assert!(
                rest.split_whitespace().count() >= 2,
                "{cmd} --help: `{opt}` without an explanation: {line:?}"
            );
        }
    }
}

#[test]
fn version_prints_the_crate_version() {
    for flag in ["--version", "-V"] {
        let o = flexplant(&[flag]);
        assert_eq!(o.status.code(), Some(0));
        assert_eq!(
            text(&o.stdout).trim(),
            format!("flexplant {}", env!("CARGO_PKG_VERSION"))
        );
    }
}

#[test]
fn an_unknown_option_or_a_missing_scene_exits_2_in_every_command() {
    let d = Scratch::new("usage");
    // (a name every command accepts: linearize wants .npz or .mat)
    let out = d.path("out.npz");
    for (cmd, _) in commands() {
        let o = flexplant(&[cmd, ONE_LINK, "--out", &out, "--no-such-option", "1"]);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", text(&o.stderr));
        assert!(text(&o.stderr).contains("--no-such-option"), "{cmd}");
        let missing = d.path("missing.toml");
        let o = flexplant(&[cmd, &missing, "--out", &out]);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", text(&o.stderr));
        assert!(text(&o.stderr).contains("missing.toml"), "{cmd}");
    }
}

#[test]
fn a_scene_error_exits_2_naming_file_line_and_field_in_every_command() {
    let d = Scratch::new("scene");
    let bad = d.path("bad.toml");
    let scene = std::fs::read_to_string(ONE_LINK).unwrap().replacen(
        "\n[simulation]\n",
        "\n[simulation]\nno_such_field = 1\n",
        1,
    );
    assert!(scene.contains("no_such_field"));
    std::fs::write(&bad, scene).unwrap();
    let out = d.path("out.npz");
    for (cmd, _) in commands() {
        let o = flexplant(&[cmd, &bad, "--out", &out]);
        let e = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {e}");
        assert!(
            e.contains("bad.toml:") && e.contains("no_such_field"),
            "{cmd}: {e}"
        );
    }
    // a gain count that does not match the actuators is a usage error too
    for cmd in ["modes", "chart", "linearize", "bode"] {
        let o = flexplant(&[cmd, TWO_LINK, "--out", &out, "--kp", "1,2,3"]);
        let e = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {e}");
        assert!(
            e.contains("3 gains given, the scene has 2 actuators"),
            "{cmd}: {e}"
        );
    }
}

/// Newton iterations of `simulate` from its summary line.
fn newton_iterations(extra: &[&str]) -> usize {
    let d = Scratch::new(&format!("newton{}", extra.len()));
    let out = d.path("r.csv");
    let mut args = vec!["simulate", ONE_LINK, "--out", &out, "--t-end", "0.5"];
    args.extend_from_slice(extra);
    let o = flexplant(&args);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{e}");
    let tail = e.split(" Newton iterations, ").next().unwrap();
    tail.rsplit(' ').next().unwrap().parse().unwrap()
}

#[test]
fn newton_tol_reaches_the_nonlinear_iteration_and_is_refused_elsewhere() {
    let default = newton_iterations(&[]);
    assert_eq!(newton_iterations(&["--newton-tol", "1e-9"]), default);
    let loose = newton_iterations(&["--newton-tol", "1e-3"]);
    assert!(loose < default, "{loose} vs {default} iterations");
    let d = Scratch::new("newton-pert");
    let o = flexplant(&[
        "simulate",
        ONE_LINK,
        "--fidelity",
        "perturbation",
        "--out",
        &d.path("r.csv"),
        "--newton-tol",
        "1e-6",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--newton-tol applies to --fidelity nonlinear only"));
    let o = flexplant(&["simulate", ONE_LINK, "--out", "-", "--newton-tol", "0"]);
    assert_eq!(o.status.code(), Some(2));
}
