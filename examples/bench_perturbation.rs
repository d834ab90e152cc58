//! Benchmark: wall time of the 30 s spin-up (examples/one_link) for the
//! nonlinear engine vs the perturbation method (set-up + integration) at 4,
//! 8, 16 elements, printed as ratios, with the maximum tip deflection of
//! both. Run: `cargo run --release --example bench_perturbation [-- 4 8 16]`.

use std::path::Path;
use std::time::Instant;

use flexplant::cli::perturbation::{load, record_perturbation, RunOptions};
use flexplant::engine::output::{record_nonlinear, RunOptions as NlOptions};
use flexplant::engine::scene::Overrides;

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, b| a.max(b.abs()))
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let meshes = if args.is_empty() {
        vec![4, 8, 16]
    } else {
        args
    };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/one_link/scene.toml");
    println!("elements  nonlinear[s]  perturbation[s] (setup + integration)  ratio  max|v| nl [m]  max|v| pert [m]");
    for ne in meshes {
        let ov = Overrides {
            elements: Some(ne),
            mass: None,
        };
        let (scene, settings) = load(&path, &ov).expect("scene");
        let t = Instant::now();
        let (nl, _) = record_nonlinear(&scene, &NlOptions::from_scene(&scene)).expect("nonlinear");
        let t_nl = t.elapsed().as_secs_f64();
        let opts = RunOptions::from_scene(&scene, &settings);
        let t = Instant::now();
        let (pr, res) = record_perturbation(&scene, &opts);
        let s = res.expect("perturbation");
        let t_p = t.elapsed().as_secs_f64();
        let vn = max_abs(&nl.column("tip.v").unwrap());
        let vp = max_abs(&pr.column("tip.v").unwrap());
        println!(
            "{ne:8}  {t_nl:12.3}  {t_p:15.3} ({:.3} + {:.3})  {:>22.2}  {vn:13.4}  {vp:15.4}",
            s.setup.as_secs_f64(),
            s.integration.as_secs_f64(),
            t_nl / t_p
        );
    }
}
