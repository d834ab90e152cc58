//! `fmu-build SCENE.toml -o OUT.fmu [--lib PATH]`: package a scene as an
//! FMI 2.0 co-simulation FMU (see the `fmu_build` library).
//!
//! Exit codes: 0 success, 1 packaging failed, 2 a usage or scene error
//! (scene errors read `file:line: field `name`: message`, as `flexplant`).

use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "usage: fmu-build SCENE.toml -o OUT.fmu [--lib path/to/libflexplant.so]

Package a flexplant scene as an FMI 2.0 Co-Simulation FMU (linux64).

  SCENE.toml          the scene (mechanism or ltv); its data files go to resources/
  -o, --output PATH   the .fmu to write
  --lib PATH          use this libflexplant.so instead of building it (cargo build --release -p flexplant)
  -h, --help          this text
  -V, --version       the version

Environment: SOURCE_DATE_EPOCH (seconds since 1970 UTC) sets generationDateAndTime;
unset, the attribute is omitted (the GUID never depends on it).
Exit codes: 0 success, 1 packaging failed, 2 usage or scene error.";

fn main() -> ExitCode {
    let mut scene = None;
    let mut out = None;
    let mut lib = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "-o" | "--output" => out = args.next().map(PathBuf::from),
            "--lib" => lib = args.next().map(PathBuf::from),
            "-h" | "--help" => {
                println!("{USAGE}");
                return ExitCode::SUCCESS;
            }
            "-V" | "--version" => {
                println!("fmu-build {}", env!("CARGO_PKG_VERSION"));
                return ExitCode::SUCCESS;
            }
            _ if scene.is_none() && !a.starts_with('-') => scene = Some(PathBuf::from(a)),
            _ => {
                eprintln!("fmu-build: unexpected argument `{a}`\n{USAGE}");
                return ExitCode::from(2);
            }
        }
    }
    let (Some(scene), Some(out)) = (scene, out) else {
        eprintln!("fmu-build: expected a scene file and -o OUT.fmu\n{USAGE}");
        return ExitCode::from(2);
    };
    // scene errors first (exit 2, as `flexplant`), before the library is
    // built: they name file:line:field
    if let Err(e) = flexplant::scene::Scene::load(&scene)
        .and_then(|s| flexplant::scene::build_plant(&s).map(|_| ()))
    {
        eprintln!("{e}");
        return ExitCode::from(2);
    }
    let result = lib
        .map(Ok)
        .unwrap_or_else(fmu_build::build_cdylib)
        .and_then(|lib| fmu_build::package(&scene, &lib, &out));
    match result {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fmu-build: {e}");
            ExitCode::FAILURE
        }
    }
}
