//! Benchmark (not a test): what `fidelity = auto` chooses and what its
//! selection costs at initialisation. For tipTolerance 1 mm, 0.1 mm,
//! 0.01 mm: the choice, its error estimate, the wall and CPU time of the
//! initialisation with `auto` and, as the ratio's base, of a fixed
//! perturbation fidelity (a fresh model each, so no cache is shared).
//!
//! `cargo run --release --example auto_fidelity [SCENE] [--bandwidth W] [--plant-kp]`
//! (default: examples/two_link_planar/scene.toml, W = 12 rad/s: the
//! example's PID; 0 = feedforward only; `--plant-kp`: the proportional
//! action inside the plant, Kp[i] = W² M̄ee0,ii(0) [N m/rad], as
//! examples/arm3d/closed_loop.py runs the arm's AMI:
//! `cargo run --release --example auto_fidelity examples/arm3d/scene.toml --plant-kp`).
use flexplant::cputime::process_seconds;
use flexplant::mechanism::MechanismModel;
use flexplant::plant::PlantModel;
use flexplant::scene::Scene;

/// (wall [s], CPU [s]) of one initialisation with `params`, and the values.
fn init(scene: &Scene, params: &[(&str, f64)]) -> (f64, f64, Vec<f64>) {
    let m = MechanismModel::from_scene(scene).unwrap_or_else(|e| panic!("{e}"));
    let d = m.description();
    let mut values = m.start_values();
    for (n, x) in params {
        values[d.value_reference(n).unwrap_or_else(|| panic!("{n}"))] = *x;
    }
    let mut inst = m.instantiate();
    inst.set_experiment(0.0, Some(d.default_experiment.stop_time));
    let (w, c) = (std::time::Instant::now(), process_seconds());
    inst.initialize(0.0, &mut values)
        .unwrap_or_else(|e| panic!("{e}"));
    (w.elapsed().as_secs_f64(), process_seconds() - c, values)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut path = String::from("examples/two_link_planar/scene.toml");
    let mut wb = 12.0;
    let mut plant_kp = false;
    while let Some(a) = args.next() {
        if a == "--plant-kp" {
            plant_kp = true;
        } else if a == "--bandwidth" {
            wb = args
                .next()
                .and_then(|x| x.parse().ok())
                .expect("--bandwidth W");
        } else {
            path = a;
        }
    }
    let scene = Scene::load(std::path::Path::new(&path)).unwrap_or_else(|e| panic!("{e}"));
    let m = MechanismModel::from_scene(&scene).unwrap_or_else(|e| panic!("{e}"));
    let l = m.layout();
    let (_, _, v0) = init(&scene, &[("fidelity", 2.0)]);
    let names: Vec<String> = (1..=l.n_act).map(|i| format!("Kp[{i}]")).collect();
    let kp: Vec<(&str, f64)> = if plant_kp {
        (0..l.n_act)
            .map(|i| (names[i].as_str(), wb * wb * v0[l.mee + i * l.n_act + i]))
            .collect()
    } else {
        Vec::new()
    };
    let mut fixed = vec![("fidelity", 2.0)];
    fixed.extend_from_slice(&kp);
    let (w0, c0, _) = init(&scene, &fixed);
    println!(
        "{path}, autoBandwidth {wb} rad/s, plant Kp {:?} N m/rad; fixed perturbation initialisation: {w0:.3} s wall, {c0:.3} s CPU",
        kp.iter().map(|k| k.1).collect::<Vec<_>>()
    );
    println!("tipTolerance [m] | chosen (fidelity, modes, correction) | estimate [m] | init wall [s] | init CPU [s] | CPU / fixed");
    for tol in [1e-3, 1e-4, 1e-5] {
        let mut params = vec![
            ("fidelity", 4.0),
            ("tipTolerance", tol),
            ("autoBandwidth", wb),
        ];
        params.extend_from_slice(&kp);
        let (w, c, v) = init(&scene, &params);
        println!(
            "{tol:e} | ({}, {}, {}) | {:.3e} | {w:.3} | {c:.3} | {:.1}",
            v[l.chosen_fidelity],
            v[l.chosen_modes],
            v[l.chosen_correction],
            v[l.tip_error],
            c / c0
        );
    }
}
