//! fmu-build refuses a bad scene promptly with exit code 2 (as `flexplant`)
//! and a message naming file:line:field, before building anything; a
//! mechanism too large for the documented limits is such an error.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexplant-build-err-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn build(scene_text: &str, tag: &str) -> (Option<i32>, String, Duration) {
    let d = scratch(tag);
    let scene = d.join("scene.toml");
    std::fs::write(&scene, scene_text).unwrap();
    let lib = d.join("libfake.so");
    std::fs::write(&lib, b"stand-in").unwrap();
    let start = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_fmu-build"))
        .args([scene.to_str().unwrap(), "-o"])
        .arg(d.join("x.fmu"))
        .arg("--lib")
        .arg(&lib)
        .output()
        .unwrap();
    let took = start.elapsed();
    let fmu_exists = d.join("x.fmu").exists();
    std::fs::remove_dir_all(&d).ok();
    assert!(!fmu_exists || out.status.success());
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        took,
    )
}

fn one_link() -> String {
    let p =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/one_link/scene.toml");
    std::fs::read_to_string(p).unwrap()
}

#[test]
fn a_scene_error_exits_2_naming_file_line_and_field() {
    let (code, err, _) = build("[plant]\nkind = \"ltv\"\ndta = \"d.npz\"\n", "ltv");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("scene.toml:3: field `dta`"), "{err}");
}

#[test]
fn a_million_elements_is_refused_promptly_at_the_elements_line() {
    let text = one_link().replace("elements = 4\n", "elements = 1000000\n");
    let line = text
        .lines()
        .position(|l| l.starts_with("elements = 1000000"))
        .unwrap()
        + 1;
    for (t, tag) in [
        (text.clone(), "million"),
        (text.replace("1000000", "1000"), "thousand"),
    ] {
        let (code, err, took) = build(&t, tag);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains(&format!("scene.toml:{line}: field `links[0].elements`")),
            "{err}"
        );
        assert!(err.contains("limit"), "{err}");
        assert!(took < Duration::from_secs(10), "{took:?}");
    }
}
