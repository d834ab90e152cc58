//! Small option parsing shared by the `linearize` and `bode` commands:
//! `--flag value` or `--flag=value`, numbers and comma-separated lists.

use std::path::{Path, PathBuf};

use crate::engine::scene::{self as mscene, Overrides};
use crate::perturbation::Stiffening;

/// The arguments split into (flag, optional inline value) or positionals.
pub struct Flags {
    items: Vec<String>,
    pos: usize,
}

impl Flags {
    pub fn new(args: &[String]) -> Flags {
        let mut items = Vec::new();
        for a in args {
            match a.split_once('=') {
                Some((f, v)) if f.starts_with("--") => {
                    items.push(f.to_string());
                    items.push(v.to_string());
                }
                _ => items.push(a.clone()),
            }
        }
        Flags { items, pos: 0 }
    }

    /// The next argument.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<String> {
        let v = self.items.get(self.pos).cloned();
        self.pos += 1;
        v
    }

    /// The value of `flag`.
    pub fn value(&mut self, flag: &str) -> Result<String, String> {
        self.next().ok_or_else(|| format!("{flag} needs a value"))
    }

    /// Further values that parse as numbers (for `--time T1 T2 …`).
    pub fn more_numbers(&mut self) -> Vec<f64> {
        let mut out = Vec::new();
        while let Some(v) = self.items.get(self.pos) {
            match v.parse::<f64>() {
                Ok(x) => {
                    out.push(x);
                    self.pos += 1;
                }
                Err(_) => break,
            }
        }
        out
    }
}

/// A finite number.
pub fn number(flag: &str, v: &str) -> Result<f64, String> {
    v.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| format!("{flag} `{v}` (expected a number)"))
}

/// A positive number.
pub fn positive(flag: &str, v: &str) -> Result<f64, String> {
    let x = number(flag, v)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(format!("{flag} {x} (expected a positive number)"))
    }
}

/// A comma-separated list of numbers.
pub fn list(flag: &str, v: &str) -> Result<Vec<f64>, String> {
    v.split(',').map(|p| number(flag, p.trim())).collect()
}

/// The options every scene command shares: `--stiffening`, `--kp`,
/// `--elements`, `--mass`, `--grid`, `--t-end`. Returns false if `flag` is
/// not one of them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneOptions {
    pub scene: Option<PathBuf>,
    pub stiffening: Option<Stiffening>,
    pub kp: Option<Vec<f64>>,
    pub grid: Option<f64>,
    pub t_end: Option<f64>,
    pub overrides: Overrides,
}

impl SceneOptions {
    pub fn take(&mut self, flag: &str, f: &mut Flags) -> Result<bool, String> {
        match flag {
            "--stiffening" => {
                let v = f.value(flag)?;
                self.stiffening = Some(Stiffening::from_name(&v).ok_or_else(|| {
                    format!(
                        "--stiffening `{v}` (expected one of {})",
                        Stiffening::ALL.map(Stiffening::name).join(", ")
                    )
                })?)
            }
            "--kp" => {
                let k = list(flag, &f.value(flag)?)?;
                if k.iter().any(|x| *x < 0.0) {
                    return Err("--kp: gains must be non-negative [N m/rad]".into());
                }
                self.kp = Some(k)
            }
            "--grid" => self.grid = Some(positive(flag, &f.value(flag)?)?),
            "--t-end" => self.t_end = Some(positive(flag, &f.value(flag)?)?),
            "--elements" => {
                let v = f.value(flag)?;
                match v.parse::<usize>() {
                    Ok(n) if n >= 1 => self.overrides.elements = Some(n),
                    _ => return Err(format!("--elements `{v}` (expected a whole number ≥ 1)")),
                }
            }
            "--mass" => {
                let v = f.value(flag)?;
                self.overrides.mass = Some(mscene::mass_model_named(&v).ok_or_else(|| {
                    format!("--mass `{v}` (expected consistent, lumped or cubic)")
                })?)
            }
            _ => return Ok(false),
        }
        Ok(true)
    }
}

/// The scene errors of a command (exit code 2), found before it runs: the
/// file loads, is a mechanism scene, its `[perturbation]`/`[fmu]` tables and
/// its mechanism (with `overrides`) are valid, and `kp` has one gain per
/// actuator. The message names file, line and field.
pub fn check_scene(path: &Path, overrides: &Overrides, kp: Option<&[f64]>) -> Result<(), String> {
    let scene = crate::scene::Scene::load(path).map_err(|e| e.to_string())?;
    if scene.kind != crate::scene::PlantKind::Mechanism {
        return Err(format!(
            "{}: field `plant.kind`: this command needs kind = \"mechanism\"",
            scene.path.display()
        ));
    }
    let (ms, _) = crate::cli::perturbation::load(path, overrides)?;
    let na = ms.mechanism.n_actuators();
    match kp {
        Some(k) if k.len() != na => Err(format!(
            "--kp: {} gains given, the scene has {na} actuators",
            k.len()
        )),
        _ => Ok(()),
    }
}

/// The `main` of a command: `parse` gives Ok(None) for `--help` (print
/// `help`, exit 0); a usage error or an error of `check` (the scene, see
/// [`check_scene`]) exits 2, a failed `run` 1.
pub fn command_main<A>(
    parsed: Result<Option<A>, String>,
    help: &str,
    check: fn(&A) -> Result<(), String>,
    run: fn(&A) -> Result<String, String>,
) -> i32 {
    match parsed.and_then(|a| match a {
        Some(a) => check(&a).map(|_| Some(a)),
        None => Ok(None),
    }) {
        Ok(None) => {
            print!("{help}");
            0
        }
        Ok(Some(a)) => match run(&a) {
            Ok(s) => {
                eprintln!("flexplant: {s}");
                0
            }
            Err(e) => {
                eprintln!("flexplant: {e}");
                1
            }
        },
        Err(e) => {
            eprintln!("flexplant: {e}");
            2
        }
    }
}
