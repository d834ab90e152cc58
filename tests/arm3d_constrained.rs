//! The constrained application (slide 6, case 1) of the spatial arm from
//! the command line: `flexplant simulate SCENE --joints prescribed
//! --fidelity nonlinear|perturbation` makes every actuated joint follow its
//! nominal motion exactly and writes time, tau[i], tip.x/y/z, tip.dx/dy/dz
//! (and the elbow's). Claims: the perturbation tip deviation agrees with
//! the nonlinear one to 3 % of its maximum per axis, soft and stiff; the
//! joint torques agree to 1 %; a planar scene gets the columns without z;
//! every header cell is `name [unit]` with the unit of the FMU variable of
//! that quantity (time [s], tau[i] [N.m], positions and deviations [m]).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

fn root(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Run the CLI; returns the column names (the header cells before ` [`) and the rows.
fn run(scene: &str, fidelity: &str, extra: &[&str]) -> (Vec<String>, Vec<Vec<f64>>) {
    let (cells, rows) = run_raw(scene, fidelity, extra);
    let names = cells
        .iter()
        .map(|c| c.split(" [").next().unwrap_or(c).to_string())
        .collect();
    (names, rows)
}

/// Run the CLI; returns the header cells as written and the rows.
fn run_raw(scene: &str, fidelity: &str, extra: &[&str]) -> (Vec<String>, Vec<Vec<f64>>) {
    // tests run in parallel, some on the same scene and fidelity: one file per run
    static RUN: AtomicUsize = AtomicUsize::new(0);
    let out = std::env::temp_dir().join(format!(
        "flexplant_constrained_{}_{}_{fidelity}_{}.csv",
        std::process::id(),
        scene.replace(['/', '.'], "_"),
        RUN.fetch_add(1, Ordering::Relaxed)
    ));
    let status = Command::new(env!("CARGO_BIN_EXE_flexplant"))
        .arg("simulate")
        .arg(if Path::new(scene).is_absolute() {
            PathBuf::from(scene)
        } else {
            root(scene)
        })
        .args([
            "--joints",
            "prescribed",
            "--fidelity",
            fidelity,
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .args(extra)
        .status()
        .expect("flexplant runs");
    assert!(status.success(), "{scene} {fidelity}: {status}");
    let text = std::fs::read_to_string(&out).expect("csv");
    let _ = std::fs::remove_file(&out);
    let mut lines = text.lines();
    let head = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    (head, rows)
}

fn column(head: &[String], name: &str) -> usize {
    head.iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn constrained_arm_perturbation_tip_deviation_is_within_3_percent_of_the_nonlinear() {
    for variant in ["scene.toml", "stiff.toml"] {
        let scene = format!("examples/arm3d/{variant}");
        let (head, nl) = run(&scene, "nonlinear", &[]);
        let (head_p, pe) = run(&scene, "perturbation", &[]);
        assert_eq!(head, head_p);
        assert_eq!(
            head[..10],
            [
                "time", "tau[1]", "tau[2]", "tau[3]", "tip.x", "tip.y", "tip.z", "tip.dx",
                "tip.dy", "tip.dz"
            ]
        );
        assert_eq!(nl.len(), pe.len());
        for name in ["tip.dx", "tip.dy", "tip.dz", "tau[1]", "tau[2]", "tau[3]"] {
            let c = column(&head, name);
            let (peak, at) = nl
                .iter()
                .map(|r| (r[c].abs(), r[0]))
                .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
            let peak_p = pe.iter().fold(0.0f64, |a, r| a.max(r[c].abs()));
            let diff = nl
                .iter()
                .zip(&pe)
                .fold(0.0f64, |a, (x, y)| a.max((x[c] - y[c]).abs()));
            eprintln!(
                "{variant} {name}: peak NL {peak:.4e} at {at:.3} s, pert {peak_p:.4e}; max |pert − NL| {diff:.3e} ({:.2} %)",
                100.0 * diff / peak
            );
            let tol = if name.starts_with("tau") { 0.01 } else { 0.03 };
            assert!(diff <= tol * peak, "{variant} {name}: {diff:e} of {peak:e}");
        }
    }
}

#[test]
fn constrained_planar_run_has_the_columns_without_z() {
    let (head, rows) = run(
        "examples/two_link_planar/scene.toml",
        "perturbation",
        &["--t-end", "0.05"],
    );
    assert_eq!(head[0], "time");
    assert!(
        head.iter().any(|h| h == "tip.dx")
            && !head.iter().any(|h| h.ends_with(".z") || h.ends_with(".dz"))
    );
    assert!(rows.len() > 1);
}

#[test]
fn constrained_header_cells_carry_the_units_of_the_fmu_variables() {
    // the unit symbols of the FMU's variables of the same quantities
    // (modelDescription: time s, u0[i]/dtau[i] N.m, tip.dx m)
    let (cells, rows) = run_raw(
        "examples/arm3d/scene.toml",
        "perturbation",
        &["--t-end", "0.01"],
    );
    let mut expected = vec!["time [s]".to_string()];
    expected.extend((1..=3).map(|i| format!("tau[{i}] [N.m]")));
    for p in ["tip", "elbow"] {
        for c in ["x", "y", "z", "dx", "dy", "dz"] {
            expected.push(format!("{p}.{c} [m]"));
        }
    }
    assert_eq!(cells, expected);
    assert!(rows.len() > 1 && rows.iter().all(|r| r.len() == cells.len()));
    let (planar, _) = run_raw(
        "examples/two_link_planar/scene.toml",
        "nonlinear",
        &["--t-end", "0.005"],
    );
    assert_eq!(planar[0], "time [s]");
    assert!(
        planar.contains(&"tau[2] [N.m]".to_string()) && planar.contains(&"tip.dy [m]".to_string())
    );
    assert!(
        planar
            .iter()
            .all(|c| c.ends_with(" [s]") || c.ends_with(" [N.m]") || c.ends_with(" [m]")),
        "{planar:?}"
    );
}

#[test]
fn nonlinear_deviation_of_a_nearly_rigid_arm_vanishes_with_the_compliance() {
    // EI, GJ × 1e5: the tip deviation scales as 1e-5 of the soft arm's
    // (2.6e-3 … 3.4e-3 m), so it measures from the exact nominal tip, not
    // from the nominal positions interpolated on the 5 ms grid (whose error
    // is ~5e-5 m on this motion)
    let text = std::fs::read_to_string(root("examples/arm3d/scene.toml"))
        .expect("scene")
        .replace("= 2.21565e4 ", "= 2.21565e9 ")
        .replace("= 1.70922e4 ", "= 1.70922e9 ");
    let path =
        std::env::temp_dir().join(format!("flexplant_rigid_arm_{}.toml", std::process::id()));
    std::fs::write(&path, text).expect("write scene");
    let (head, nl) = run(path.to_str().expect("path"), "nonlinear", &[]);
    let _ = std::fs::remove_file(&path);
    for name in ["tip.dx", "tip.dy", "tip.dz"] {
        let c = column(&head, name);
        let peak = nl.iter().fold(0.0f64, |a, r| a.max(r[c].abs()));
        eprintln!("nearly rigid arm: peak |{name}| = {peak:.3e} m");
        assert!(peak > 0.0 && peak <= 1e-7, "{name}: {peak:e}");
    }
}
