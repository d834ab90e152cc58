//! The fmu-build command line: errors name file, line and field and exit
//! non-zero; a good scene gives a one-line summary and a loadable archive.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A scratch directory of one test, removed when dropped (also when the
/// test fails).
struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn dir(tag: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("flexplant-cli-build-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_fmu-build"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Any existing file stands in for the library (packaging only copies it).
fn fake_lib(d: &Path) -> String {
    let p = d.join("libfake.so");
    std::fs::write(&p, b"not really a library").unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn a_scene_error_names_file_line_and_field_and_exits_non_zero() {
    let d = dir("bad");
    let scene = d.join("scene.toml");
    std::fs::write(&scene, "[plant]\nkind = \"ltv\"\ndta = \"d.npz\"\n").unwrap();
    let lib = fake_lib(&d);
    let out = d.join("x.fmu");
    let (ok, _, err) = run(&[
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--lib",
        &lib,
    ]);
    assert!(!ok);
    assert!(err.contains(&format!("{}:3", scene.display())), "{err}");
    assert!(err.contains("field `dta`"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_missing_data_file_and_bad_arguments_are_reported() {
    let d = dir("missing");
    let scene = d.join("scene.toml");
    std::fs::write(&scene, "[plant]\nkind = \"ltv\"\ndata = \"nope.npz\"\n").unwrap();
    let lib = fake_lib(&d);
    let (ok, _, err) = run(&[
        scene.to_str().unwrap(),
        "-o",
        "/tmp/never.fmu",
        "--lib",
        &lib,
    ]);
    assert!(!ok);
    assert!(err.contains("nope.npz"), "{err}");
    let (ok, _, err) = run(&["--frobnicate"]);
    assert!(!ok && err.contains("usage: fmu-build"), "{err}");
}

#[test]
fn a_good_scene_is_packaged_with_a_one_line_summary() {
    let d = dir("good");
    std::fs::write(
        d.join("scene.toml"),
        "[plant]\nkind = \"ltv\"\ndata = \"sub/d.npz\"\nname = \"cli_osc\"\n",
    )
    .unwrap();
    std::fs::create_dir_all(d.join("sub")).unwrap();
    use flexplant::npz::{write_npz, NpyArray};
    let a = |s: Vec<usize>, v: Vec<f64>| NpyArray::new(s, v);
    write_npz(
        &d.join("sub/d.npz"),
        &[
            ("t", &a(vec![1], vec![0.0])),
            ("M", &a(vec![1, 1], vec![1.0])),
            ("C", &a(vec![1, 1], vec![0.0])),
            ("K", &a(vec![1, 1], vec![1.0])),
            ("B", &a(vec![1, 1], vec![1.0])),
            ("Cy", &a(vec![1, 1], vec![1.0])),
        ],
    )
    .unwrap();
    let lib = fake_lib(&d);
    let out = d.join("cli.fmu");
    let (ok, stdout, err) = run(&[
        d.join("scene.toml").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--lib",
        &lib,
    ]);
    assert!(ok, "{err}");
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.contains("cli_osc") && stdout.contains("variables") && stdout.contains("GUID {"),
        "{stdout}"
    );
    let mut z = zip::ZipArchive::new(std::fs::File::open(&out).unwrap()).unwrap();
    let mut names: Vec<String> = (0..z.len())
        .map(|i| z.by_index(i).unwrap().name().to_string())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "binaries/linux64/flexplant.so",
            "documentation/index.html",
            "modelDescription.xml",
            "resources/scene.toml",
            "resources/sub/d.npz"
        ]
    );
    let mut html = String::new();
    std::io::Read::read_to_string(
        &mut z.by_name("documentation/index.html").unwrap(),
        &mut html,
    )
    .unwrap();
    assert!(
        html.contains("<td>u[1]</td>") && html.contains("<td>y[1]</td>"),
        "{html}"
    );
}
