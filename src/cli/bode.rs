//! `flexplant bode SCENE [--time T...] [--input i] [--output j]
//! [--controller FILE.toml] --out DIR`: frequency responses of the
//! perturbation model frozen at each time T ([`crate::freq`]), optionally
//! in series with a controller, with gain and phase margins.
//!
//! Writes `DIR/bode_t{T}.csv` (omega [rad/s], plant_re, plant_im,
//! plant_mag, plant_mag_db, plant_phase_deg, and with a controller loop_re,
//! loop_im, loop_mag, loop_mag_db, loop_phase_deg; phases unwrapped along
//! ω), `DIR/margins.csv` (time, kind `gain`/`phase` crossover, omega,
//! phase margin [deg] or gain margin [factor, dB]), `DIR/summary.txt` (the
//! printed margins), and `DIR/bode.png` (matplotlib, through
//! `DIR/plot_bode.py` = `examples/bode.py`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::opts::{positive, Flags, SceneOptions};
use crate::freq::{
    anchored_phase, dominant_eigenvalue, log_grid, margins, sampled_closed_loop, Controller,
    Frozen, Margins, C64,
};

pub const HELP: &str = "\
flexplant bode: frequency response of the perturbation model frozen in time

USAGE:
    flexplant bode SCENE --out DIR [--time T...] [--input I] [--output J]
                   [--controller FILE.toml] [OPTIONS]

The LTV model of the scene's stiffening variant frozen at each time T:
G(jw) = Cy (K - w^2 M + jw C)^-1 Bu from the actuator torque du[I] to output J
(de[j] or a tip deviation P.dx, P.dy). With a controller, the open loop
L = H(jw) P(jw) of the feedback du = -H de, where P = G (decouple = false) or
P = (G Mee0(T))_JI (decouple = true: the examples' decoupled PID du = -Mee0 H de,
unit-inertia gains); gain and phase margins and crossover frequencies of L are
printed and written (python-control conventions: PM = (arg L mod 360) - 180 at
|L| = 1, GM = 1/|L| where L crosses the negative real axis).

OPTIONS:
    --out DIR             output directory (created)                     [required]
    --time T...           frozen times [s], repeated, space or comma separated
                          (default: the trajectory's start 0 and end t_end)
    --input I             actuator (1-based, or du[I])                   (default 1)
    --output J            output name (de[1], tip.dx, ...) or 1-based index of
                          de[1..], then P.dx, P.dy per point              (default de[I])
    --controller FILE     [controller] kind = \"pid\" | \"pid_pole\" | \"tf\" (README,
                          examples/two_link_planar/controller_*.toml)
    --omega-min W         lowest frequency [rad/s]                     (default 0.1)
    --omega-max W         highest frequency [rad/s]                    (default 1e4)
    --points N            log-spaced frequencies                       (default 6000)
    --no-plot             CSV only (no PNG)
    --python EXE          interpreter for the PNG (default: $FLEXPLANT_PYTHON,
                          target/venv/bin/python, python3)
    --stiffening CASE     perturbation terms: full (default: the scene's) |
                          quasiStatic | noRotation | static | noGeometric
    --kp K1,K2,...        Kp [N m/rad] per actuator inside the plant (default 0)
    --grid DT             linearisation grid step [s] (default: [perturbation] grid)
    --t-end T             end of the trajectory [s] (default: [simulation] t_end)
    --elements N          elements of every [[links]] entry (default: the scene's)
    --mass M              beam mass model: consistent | lumped | cubic
    -h, --help            this text
";

/// The PNG script (also `examples/bode.py`).
pub const PLOT_SCRIPT: &str = include_str!("../../examples/bode.py");

/// Parsed arguments.
#[derive(Clone, Debug, PartialEq)]
pub struct Args {
    pub scene: PathBuf,
    pub out: PathBuf,
    pub times: Vec<f64>,
    pub input: String,
    pub output: Option<String>,
    pub controller: Option<PathBuf>,
    pub omega: (f64, f64, usize),
    pub plot: bool,
    pub python: Option<String>,
    pub common: SceneOptions,
}

/// Parse the arguments after `bode`; Ok(None) for `--help`.
pub fn parse(args: &[String]) -> Result<Option<Args>, String> {
    let mut f = Flags::new(args);
    let mut common = SceneOptions::default();
    let mut a = Args {
        scene: PathBuf::new(),
        out: PathBuf::new(),
        times: Vec::new(),
        input: "1".into(),
        output: None,
        controller: None,
        omega: (0.1, 1e4, 6000),
        plot: true,
        python: None,
        common: SceneOptions::default(),
    };
    let (mut scene, mut out) = (None, None);
    while let Some(x) = f.next() {
        if common.take(&x, &mut f)? {
            continue;
        }
        match x.as_str() {
            "-h" | "--help" => return Ok(None),
            "--out" | "-o" => out = Some(PathBuf::from(f.value(&x)?)),
            "--time" => {
                let v = f.value(&x)?;
                a.times.extend(super::opts::list(&x, &v)?);
                a.times.extend(f.more_numbers());
            }
            "--input" => a.input = f.value(&x)?,
            "--output" => a.output = Some(f.value(&x)?),
            "--controller" => a.controller = Some(PathBuf::from(f.value(&x)?)),
            "--omega-min" => a.omega.0 = positive(&x, &f.value(&x)?)?,
            "--omega-max" => a.omega.1 = positive(&x, &f.value(&x)?)?,
            "--points" => {
                let v = f.value(&x)?;
                a.omega.2 = v
                    .parse()
                    .ok()
                    .filter(|n| *n >= 10)
                    .ok_or(format!("--points `{v}` (expected a whole number ≥ 10)"))?
            }
            "--no-plot" => a.plot = false,
            "--python" => a.python = Some(f.value(&x)?),
            y if y.starts_with('-') => {
                return Err(format!(
                    "unknown option `{y}` (see `flexplant bode --help`)"
                ))
            }
            _ if scene.is_none() => scene = Some(PathBuf::from(&x)),
            _ => return Err(format!("unexpected argument `{x}` (one scene file only)")),
        }
    }
    a.scene = scene.ok_or("bode: no SCENE file given")?;
    a.out = out.ok_or("bode: --out DIR is required")?;
    if a.omega.0 >= a.omega.1 {
        return Err("--omega-min must be below --omega-max".into());
    }
    a.common = common;
    Ok(Some(a))
}

/// 0-based actuator of `--input`.
fn input_index(v: &str, na: usize) -> Result<usize, String> {
    let s = v
        .strip_prefix("du[")
        .and_then(|r| r.strip_suffix(']'))
        .unwrap_or(v);
    match s.parse::<usize>() {
        Ok(i) if (1..=na).contains(&i) => Ok(i - 1),
        _ => Err(format!("--input `{v}` (expected 1..={na} or du[i])")),
    }
}

/// 0-based output row of `--output`.
fn output_index(v: &str, names: &[String]) -> Result<usize, String> {
    if let Some(k) = names.iter().position(|n| n == v) {
        return Ok(k);
    }
    match v.parse::<usize>() {
        Ok(i) if (1..=names.len()).contains(&i) => Ok(i - 1),
        _ => Err(format!(
            "--output `{v}` (expected one of {} or 1..={})",
            names.join(", "),
            names.len()
        )),
    }
}

/// The frequency response of one frozen time.
pub struct Response {
    pub t: f64,
    pub omega: Vec<f64>,
    pub plant: Vec<C64>,
    pub open_loop: Option<Vec<C64>>,
    pub margins: Option<Margins>,
}

/// Responses and margins of `fz` for input `i`, output `j`.
pub fn response(
    fz: &Frozen,
    input: usize,
    output: usize,
    controller: Option<&Controller>,
    omega: &[f64],
) -> Result<Response, String> {
    let decouple = controller.is_some_and(|c| c.decouple);
    let b = fz.input_direction(input, decouple);
    let p = |w: f64| fz.response(&b, output, w);
    let plant: Vec<C64> = omega
        .iter()
        .map(|&w| p(w).ok_or(format!("t = {} s: singular at omega = {w} rad/s", fz.t)))
        .collect::<Result<_, _>>()?;
    let (open_loop, m) = match controller {
        Some(c) => {
            let l = |w: f64| c.at(w) * p(w).unwrap_or(C64::new(f64::NAN, f64::NAN));
            let ol: Vec<C64> = omega.iter().map(|&w| l(w)).collect();
            (Some(ol), Some(margins(&l, omega)))
        }
        None => (None, None),
    };
    Ok(Response {
        t: fz.t,
        omega: omega.to_vec(),
        plant,
        open_loop,
        margins: m,
    })
}

fn fmt_t(t: f64) -> String {
    let s = format!("{t}");
    s.replace('.', "p")
}

/// Write the CSV of one response.
fn write_csv(path: &Path, r: &Response) -> Result<(), String> {
    let mut s = String::from("omega,plant_re,plant_im,plant_mag,plant_mag_db,plant_phase_deg");
    if r.open_loop.is_some() {
        s += ",loop_re,loop_im,loop_mag,loop_mag_db,loop_phase_deg";
    }
    s.push('\n');
    let pp = anchored_phase(&r.plant, &r.omega);
    let lp = r.open_loop.as_deref().map(|l| anchored_phase(l, &r.omega));
    for (k, w) in r.omega.iter().enumerate() {
        let g = r.plant[k];
        let _ = write!(
            s,
            "{w:e},{:e},{:e},{:e},{:e},{:e}",
            g.re,
            g.im,
            g.norm(),
            20.0 * g.norm().log10(),
            pp[k]
        );
        if let (Some(l), Some(lp)) = (&r.open_loop, &lp) {
            let v = l[k];
            let _ = write!(
                s,
                ",{:e},{:e},{:e},{:e},{:e}",
                v.re,
                v.im,
                v.norm(),
                20.0 * v.norm().log10(),
                lp[k]
            );
        }
        s.push('\n');
    }
    std::fs::write(path, s).map_err(|e| format!("{}: {e}", path.display()))
}

/// The interpreter for the PNG.
fn python(a: &Args) -> String {
    if let Some(p) = &a.python {
        return p.clone();
    }
    if let Ok(p) = std::env::var("FLEXPLANT_PYTHON") {
        return p;
    }
    let venv = Path::new("target/venv/bin/python");
    if venv.exists() {
        return venv.display().to_string();
    }
    "python3".into()
}

/// Run `bode`; the summary (margins) or the error.
pub fn run(a: &Args) -> Result<String, String> {
    let controller = match &a.controller {
        Some(p) => Some(Controller::load(p)?),
        None => None,
    };
    let (lz, _, t_end) = super::linearize::export(&a.scene, &a.common, true)?;
    let na = lz.array("Bu").shape[1];
    let input = input_index(&a.input, na)?;
    let names: Vec<String> = lz.outputs.iter().map(|o| o.name.clone()).collect();
    let default_out = format!("de[{}]", input + 1);
    let output = output_index(a.output.as_deref().unwrap_or(&default_out), &names)?;
    let times = if a.times.is_empty() {
        vec![0.0, t_end]
    } else {
        a.times.clone()
    };
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let omega = log_grid(a.omega.0, a.omega.1, a.omega.2);
    let mut summary = format!(
        "bode {}: du[{}] -> {}{} ({})\n",
        lz.scene,
        input + 1,
        names[output],
        match &controller {
            Some(c) => format!(
                ", controller `{}`{}",
                c.name,
                if c.decouple {
                    " (decoupled by Mee0)"
                } else {
                    ""
                }
            ),
            None => String::new(),
        },
        lz.stiffening.name()
    );
    let mut mcsv = String::from(
        "time,kind,omega,phase_margin_deg,gain_margin,gain_margin_db,z_abs,growth_rate\n",
    );
    for &t in &times {
        let fz = Frozen::at(&lz, t);
        let r = response(&fz, input, output, controller.as_ref(), &omega)?;
        write_csv(&a.out.join(format!("bode_t{}.csv", fmt_t(t))), &r)?;
        if let Some(m) = &r.margins {
            let _ = writeln!(summary, "  t = {t} s: {}", describe(m));
        }
        if let Some(c) = controller.as_ref().filter(|c| c.sample_time.is_some()) {
            let h = c.sample_time.unwrap_or(1.0);
            let cl = sampled_closed_loop(&fz, c, h)?;
            let (z, rate, w) = dominant_eigenvalue(&cl, h);
            let _ = writeln!(
                summary,
                "  t = {t} s: sampled closed loop (every joint, h = {h} s, exact ZOH): dominant |z| = {:.6}, growth rate {rate:.4} 1/s at {w:.2} rad/s ({})",
                z.norm(),
                if z.norm() > 1.0 { "UNSTABLE" } else { "stable" }
            );
            let _ = writeln!(mcsv, "{t},sampled,{w:e},,,,{:e},{rate:e}", z.norm());
        }
        if let Some(m) = &r.margins {
            for g in &m.gain {
                let _ = writeln!(mcsv, "{t},gain,{:e},{:e},,,,", g.omega, g.phase_margin);
            }
            for p in &m.phase {
                let _ = writeln!(
                    mcsv,
                    "{t},phase,{:e},,{:e},{:e},,",
                    p.omega,
                    p.gain_margin,
                    20.0 * p.gain_margin.log10()
                );
            }
        }
    }
    if controller.is_some() {
        std::fs::write(a.out.join("margins.csv"), &mcsv)
            .map_err(|e| format!("{}: {e}", a.out.display()))?;
    }
    std::fs::write(a.out.join("summary.txt"), &summary)
        .map_err(|e| format!("{}: {e}", a.out.display()))?;
    print!("{summary}");
    let mut tail = format!("wrote {}/bode_t*.csv", a.out.display());
    if a.plot {
        let script = a.out.join("plot_bode.py");
        std::fs::write(&script, PLOT_SCRIPT).map_err(|e| format!("{}: {e}", script.display()))?;
        let title = format!(
            "{}: du[{}] -> {}{}",
            lz.scene,
            input + 1,
            names[output],
            controller
                .as_ref()
                .map(|c| format!(" with {}", c.name))
                .unwrap_or_default()
        );
        let py = python(a);
        let st = std::process::Command::new(&py)
            .arg(&script)
            .arg(&a.out)
            .arg("--title")
            .arg(&title)
            .status();
        match st {
            Ok(s) if s.success() => tail += &format!(", {}/bode.png", a.out.display()),
            _ => {
                tail += &format!(
                    "; no PNG ({py} with matplotlib failed: run `python3 {} {}`)",
                    script.display(),
                    a.out.display()
                )
            }
        }
    }
    Ok(tail)
}

/// One line of margins: every crossover, the python-control minimum and
/// the prediction.
pub fn describe(m: &Margins) -> String {
    let gc: Vec<String> = m
        .gain
        .iter()
        .map(|g| format!("PM {:.2} deg at {:.3} rad/s", g.phase_margin, g.omega))
        .collect();
    let pc: Vec<String> = m
        .phase
        .iter()
        .map(|p| {
            format!(
                "GM {:.2} dB at {:.3} rad/s",
                20.0 * p.gain_margin.log10(),
                p.omega
            )
        })
        .collect();
    let gm = match m.upper_gain() {
        Some(p) => format!(
            "gain margin {:.2} dB at {:.3} rad/s",
            20.0 * p.gain_margin.log10(),
            p.omega
        ),
        None => "gain margin infinite".into(),
    };
    format!(
        "gain crossovers [{}]; phase crossovers [{}]; {gm}; {}",
        gc.join(", "),
        pc.join(", "),
        if m.predicts_instability() {
            "closed loop predicted UNSTABLE (negative margin)"
        } else {
            "margins positive"
        }
    )
}

/// `flexplant bode …`; returns the exit code.
pub fn main(args: &[String]) -> i32 {
    super::opts::command_main(
        parse(args),
        HELP,
        |a| {
            super::opts::check_scene(&a.scene, &a.common.overrides, a.common.kp.as_deref())?;
            match &a.controller {
                Some(p) => Controller::load(p).map(|_| ()),
                None => Ok(()),
            }
        },
        run,
    )
}
