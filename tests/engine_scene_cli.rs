//! The `flexplant simulate` command line: result layout, overrides, errors
//! and exit codes; the progress lines of `chart` and `modes`: one per unit
//! of work on stderr with `--progress` (stderr here is a pipe, not a
//! terminal) and none without it (a script reading stderr sees only the
//! summary).

use std::path::PathBuf;
use std::process::{Command, Output};

const SCENE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/one_link/scene.toml");

fn flexplant(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_flexplant"))
        .args(args)
        .output()
        .expect("runs")
}

/// A scratch directory of one test, removed when dropped (also on failure).
struct Scratch(PathBuf);

impl Scratch {
    fn new(test: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("flexplant-cli-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }
    fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `flexplant simulate SCENE --fidelity F --out OUT EXTRA…` on the one-link scene.
fn simulate(fidelity: &str, out: &std::path::Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "simulate",
        SCENE,
        "--fidelity",
        fidelity,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    flexplant(&args)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn help_lists_the_simulate_command_and_its_options() {
    let o = flexplant(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    let s = String::from_utf8_lossy(&o.stdout);
    for w in [
        "simulate",
        "--fidelity",
        "--out",
        "--t-end",
        "--elements",
        "--step",
        "--mass",
    ] {
        assert!(s.contains(w), "help lacks {w}");
    }
}

#[test]
fn simulate_writes_header_and_one_row_per_step_with_overrides_applied() {
    let dir = Scratch::new("overrides");
    let out = dir.file("one_link.csv");
    let o = simulate(
        "nonlinear",
        &out,
        &[
            "--t-end",
            "1.0",
            "--step",
            "0.02",
            "--elements",
            "2",
            "--mass",
            "lumped",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    // the header names every column with its unit
    assert_eq!(
        lines.next(),
        Some("time [s],e[1] [rad],tau[1] [N.m],tip.x [m],tip.y [m],tip.v [m]")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse::<f64>().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 51);
    let last = rows.last().unwrap();
    assert!((last[0] - 1.0).abs() < 1e-12);
    // e[1] is the prescribed spin-up angle Ω/T (t²/2 + T²/4π² (cos 2πt/T − 1)).
    let (w, tt, t) = (6.0, 15.0, last[0]);
    let k = 2.0 * std::f64::consts::PI / tt;
    let e = w / tt * (0.5 * t * t + ((k * t).cos() - 1.0) / (k * k));
    assert!((last[1] - e).abs() < 1e-12, "{} vs {e}", last[1]);
    // The tip stays at radius ≈ L and v matches its definition.
    let (x, y, v) = (last[3], last[4], last[5]);
    assert!((x.hypot(y) - 10.0).abs() < 1e-3);
    assert!((v - (-last[1].sin() * x + last[1].cos() * y)).abs() < 1e-12);
    assert!(
        stderr(&o).contains("(6 DOFs, lumped mass)"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn scene_errors_print_file_line_and_field_and_exit_2() {
    let dir = Scratch::new("scene-errors");
    let bad = dir.file("bad.toml");
    let text = std::fs::read_to_string(SCENE)
        .unwrap()
        .replace("rhoA = 1.2 ", "rhoA = \"heavy\" ");
    std::fs::write(&bad, &text).unwrap();
    let line = text.lines().position(|l| l.contains("heavy")).unwrap() + 1;
    let o = flexplant(&[
        "simulate",
        bad.to_str().unwrap(),
        "--out",
        dir.file("x.csv").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains(&format!("bad.toml:{line}: field `links[0].rhoA`")),
        "{e}"
    );
}

#[test]
fn perturbation_fidelity_writes_the_same_columns_as_nonlinear() {
    let dir = Scratch::new("columns");
    let header = |f: &str| {
        let out = dir.file(&format!("columns-{f}.csv"));
        let o = simulate(f, &out, &[]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let text = std::fs::read_to_string(&out).unwrap();
        text.lines().next().unwrap().to_string()
    };
    assert_eq!(header("perturbation"), header("nonlinear"));
}

#[test]
fn ami_fidelity_in_simulate_points_to_the_fmu_and_chart() {
    let o = flexplant(&["simulate", SCENE, "--fidelity", "ami", "--out", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("flexplant chart"), "{}", stderr(&o));
}

#[test]
fn usage_errors_exit_2_with_a_message() {
    for args in [
        vec!["simulate", SCENE],
        vec!["simulate", SCENE, "--out", "-", "--elements", "0"],
        vec!["simulate", SCENE, "--out", "-", "--mass", "heavy"],
        vec!["simulate", SCENE, "--out", "-", "--frobnicate"],
        vec!["simulate", SCENE, "--out", "-", "--step"],
        vec!["fly"],
        vec![],
    ] {
        let o = flexplant(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            stderr(&o).starts_with("flexplant: "),
            "{args:?}: {}",
            stderr(&o)
        );
    }
    let o = flexplant(&["simulate", "/nonexistent/scene.toml", "--out", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/scene.toml"));
}

#[test]
fn perturbation_takes_the_run_options_of_the_nonlinear_run_and_both_write_exact_times() {
    let dir = Scratch::new("run-options");
    let run = |fidelity: &str| {
        let out = dir.file(&format!("{fidelity}.csv"));
        let o = simulate(
            fidelity,
            &out,
            &[
                "--t-end",
                "0.77",
                "--step",
                "0.01",
                "--elements",
                "2",
                "--mass",
                "lumped",
                "--rho-inf",
                "0.8",
                "--quiet",
            ],
        );
        assert_eq!(o.status.code(), Some(0), "{fidelity}: {}", stderr(&o));
        assert!(stderr(&o).is_empty(), "--quiet: {}", stderr(&o));
        let text = std::fs::read_to_string(&out).unwrap();
        text.lines()
            .skip(1)
            .map(|l| l.split(',').map(|c| c.parse::<f64>().unwrap()).collect())
            .collect::<Vec<Vec<f64>>>()
    };
    let (nl, pt) = (run("nonlinear"), run("perturbation"));
    assert_eq!((nl.len(), pt.len()), (78, 78));
    for rows in [&nl, &pt] {
        for (k, r) in rows.iter().enumerate() {
            // the output time, not a sum of steps (0.77, not 0.7699999…)
            let t = if k == 77 { 0.77 } else { k as f64 * 0.01 };
            assert_eq!(r[0], t, "row {k}");
        }
    }
    // same model (2 lumped elements): the first-order tip deflection agrees
    // with the nonlinear one early in the spin-up
    let (v_nl, v_pt) = (nl[77][5], pt[77][5]);
    assert!(v_nl.abs() > 1e-4, "{v_nl}");
    assert!((v_nl - v_pt).abs() < 0.02 * v_nl.abs(), "{v_nl} vs {v_pt}");
    // the perturbation model with another element count is another model
    let out = dir.file("p4.csv");
    let o = simulate(
        "perturbation",
        &out,
        &["--t-end", "0.77", "--step", "0.01", "--quiet"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let last = std::fs::read_to_string(&out).unwrap();
    let v4: f64 = last
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(5)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (v4 - v_pt).abs() > 1e-9,
        "--elements/--mass ignored: {v4} = {v_pt}"
    );
}

#[test]
fn stiffening_is_checked_and_only_for_the_perturbation_fidelity() {
    for args in [
        vec![
            "simulate",
            SCENE,
            "--out",
            "-",
            "--fidelity",
            "perturbation",
            "--stiffening",
            "soft",
        ],
        vec!["simulate", SCENE, "--out", "-", "--stiffening", "full"],
    ] {
        let o = flexplant(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains("--stiffening"), "{}", stderr(&o));
    }
}

#[test]
fn chart_reports_each_run_with_progress_and_nothing_without() {
    let d = Scratch::new("progress-chart");
    let out = d.file("c");
    let args = [
        "chart",
        SCENE,
        "--out",
        out.to_str().unwrap(),
        "--t-end",
        "0.2",
        "--max-modes",
        "1",
    ];
    let quiet = flexplant(&args);
    let with = flexplant(&[&args[..], &["--progress"]].concat());
    drop(d);
    assert_eq!(quiet.status.code(), Some(0));
    assert_eq!(with.status.code(), Some(0));
    let (q, w) = (stderr(&quiet), stderr(&with));
    assert!(!q.contains("chart ["), "{q}");
    // nonlinear, perturbation, then 1 mode of MDM, MAM, frozen MAM
    let lines: Vec<&str> = w.lines().filter(|l| l.starts_with("chart [")).collect();
    assert_eq!(lines.len(), 5, "{w}");
    assert!(lines[0].starts_with("chart [1/5] nonlinear ("), "{w}");
    assert!(
        lines[4].starts_with("chart [5/5] ami-frozen-mam, 1 modes ("),
        "{w}"
    );
}

#[test]
fn modes_reports_each_table_with_progress_and_nothing_without() {
    let d = Scratch::new("progress-modes");
    let (csv, svg) = (d.file("f.csv"), d.file("f.svg"));
    let args = [
        "modes",
        SCENE,
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
        "--elements",
        "2",
    ];
    let quiet = flexplant(&args);
    let with = flexplant(&[&args[..], &["--progress"]].concat());
    drop(d);
    assert_eq!(
        with.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&with.stderr)
    );
    let (q, w) = (stderr(&quiet), stderr(&with));
    assert!(!q.contains("modes ["), "{q}");
    let lines: Vec<&str> = w.lines().filter(|l| l.starts_with("modes [")).collect();
    assert_eq!(lines.len(), 2, "{w}");
    assert!(
        lines[0]
            .starts_with("modes [1/2] nominal motion, linearisation and frequency tables (full"),
        "{w}"
    );
    assert!(
        lines[1].starts_with("modes [2/2] the noGeometric curve"),
        "{w}"
    );
}
