//! `flexplant linearize SCENE --out FILE.npz|FILE.mat`: the perturbation
//! model along the nominal trajectory as data (layout:
//! [`crate::perturbation::export`]). A `.npz` gets an LTV scene beside it
//! (`FILE.ltv.toml`, `kind = "ltv"`) that steps it as an FMU.

use std::path::{Path, PathBuf};

use super::opts::{Flags, SceneOptions};
use crate::perturbation::export::{ExportOptions, Linearization};
use crate::perturbation::Stiffening;

pub const HELP: &str = "\
flexplant linearize: the perturbation model along the nominal trajectory as data

USAGE:
    flexplant linearize SCENE --out FILE.npz|FILE.mat [OPTIONS]

The linearisation tables of a mechanism scene (t, M0, C0, D0, K0 = Kee + G0 + N0
and its parts, sigma0, u0, Mee0, tau0, the input matrices Bu, Bsigma, the output
matrices of de, P.dx, P.dy (and P.dz in a spatial scene) and dtau, the DOF list)
and the LTV view of one stiffening variant (M, C, K, B, s, Cy: what an `ltv`
plant reads). `.npz`: NumPy archive with names.json, plus FILE.ltv.toml, an ltv
scene stepping it
(`fmu-build FILE.ltv.toml` gives an FMU that reproduces the perturbation fidelity);
`.mat`: MATLAB level 5 (scipy.io.loadmat, MATLAB). Layout: README, section
\"Linearisation export\".

OPTIONS:
    --out FILE            .npz or .mat                                  [required]
    --stiffening CASE     variant of M, C, K: full (default: [perturbation]
                          stiffening) | quasiStatic | noRotation | static | noGeometric
    --kp K1,K2,...        proportional gains inside the plant [N m/rad] added to K
                          (default 0)
    --no-excitation       s = 0 (default: the nominal internal excitation sigma0)
    --grid DT             linearisation grid step [s] (default: [perturbation] grid)
    --t-end T             end of the grid [s] (default: [simulation] t_end)
    --elements N          elements of every [[links]] entry
    --mass M              consistent | lumped | cubic
    -h, --help            this text
";

/// Parsed arguments.
#[derive(Clone, Debug, PartialEq)]
pub struct Args {
    pub scene: PathBuf,
    pub out: PathBuf,
    pub common: SceneOptions,
    pub excitation: bool,
}

/// Parse the arguments after `linearize`; Ok(None) for `--help`.
pub fn parse(args: &[String]) -> Result<Option<Args>, String> {
    let mut f = Flags::new(args);
    let mut common = SceneOptions::default();
    let (mut out, mut scene, mut excitation) = (None, None, true);
    while let Some(a) = f.next() {
        if common.take(&a, &mut f)? {
            continue;
        }
        match a.as_str() {
            "-h" | "--help" => return Ok(None),
            "--out" | "-o" => out = Some(PathBuf::from(f.value(&a)?)),
            "--no-excitation" => excitation = false,
            x if x.starts_with('-') => {
                return Err(format!(
                    "unknown option `{x}` (see `flexplant linearize --help`)"
                ))
            }
            _ if scene.is_none() => scene = Some(PathBuf::from(&a)),
            _ => return Err(format!("unexpected argument `{a}` (one scene file only)")),
        }
    }
    let scene = scene.ok_or("linearize: no SCENE file given")?;
    let out = out.ok_or("linearize: --out FILE.npz|FILE.mat is required")?;
    match out.extension().and_then(|e| e.to_str()) {
        Some("npz") | Some("mat") => {}
        _ => {
            return Err(format!(
                "--out {}: expected a .npz or .mat file",
                out.display()
            ))
        }
    }
    Ok(Some(Args {
        scene,
        out,
        common,
        excitation,
    }))
}

/// Build the export of a scene with the common options (also used by
/// `bode`). Returns the export, the scene's simulation settings and the
/// end time t_end [s] of the grid.
pub fn export(
    scene: &Path,
    common: &SceneOptions,
    excitation: bool,
) -> Result<(Linearization, crate::engine::scene::Simulation, f64), String> {
    let (ms, settings) = crate::cli::perturbation::load(scene, &common.overrides)?;
    let na = ms.mechanism.n_actuators();
    let kp = common.kp.clone().unwrap_or_else(|| vec![0.0; na]);
    if kp.len() != na {
        return Err(format!(
            "--kp: {} gains given, the scene has {na} actuators",
            kp.len()
        ));
    }
    let t_end = common.t_end.unwrap_or(ms.simulation.t_end);
    let opts = ExportOptions {
        stiffening: common.stiffening.unwrap_or(settings.stiffening),
        kp,
        internal_excitation: excitation,
        grid: common.grid.unwrap_or(settings.grid),
        t_end,
    };
    let lz = Linearization::build(&ms, &opts).map_err(|e| e.to_string())?;
    Ok((lz, ms.simulation, t_end))
}

/// Run `linearize`; the summary line or the error.
pub fn run(a: &Args) -> Result<String, String> {
    let (lz, sim, t_end) = export(&a.scene, &a.common, a.excitation)?;
    let t = lz.array("t");
    let n = lz.array("M").shape[1];
    let mut extra = String::new();
    if a.out.extension().and_then(|e| e.to_str()) == Some("mat") {
        lz.write_mat(&a.out)?;
    } else {
        lz.write_npz(&a.out)?;
        let scene_path = a.out.with_extension("ltv.toml");
        let data = a
            .out
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        std::fs::write(
            &scene_path,
            lz.ltv_scene(&data, sim.max_step, sim.rho_inf, t_end, sim.step),
        )
        .map_err(|e| format!("{}: cannot write: {e}", scene_path.display()))?;
        extra = format!(" and the ltv scene {}", scene_path.display());
        if matches!(lz.stiffening, Stiffening::QuasiStatic | Stiffening::Static) {
            extra += " (quasi-static variant: M is singular, an ltv plant cannot step it)";
        }
    }
    Ok(format!(
        "linearize ({}): {} grid times from {} s to {} s, {n} DOFs, {} inputs, {} outputs; wrote {}{extra}",
        lz.stiffening.name(),
        t.shape[0],
        t.data[0],
        t.data[t.data.len() - 1],
        lz.inputs.len(),
        lz.outputs.len(),
        a.out.display()
    ))
}

/// `flexplant linearize …`; returns the exit code.
pub fn main(args: &[String]) -> i32 {
    super::opts::command_main(
        parse(args),
        HELP,
        |a| super::opts::check_scene(&a.scene, &a.common.overrides, a.common.kp.as_deref()),
        run,
    )
}
