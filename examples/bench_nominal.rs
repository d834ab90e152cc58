//! Benchmark (not a test): one evaluation of the exact nominal outputs
//! u0(t), M̄ee0(t) of the mechanism FMU — the rigidified finite-element
//! model (`NominalDynamics`: kinematics Newton, one residual per actuator
//! column) against its rigid-body reduction (`perturbation::rigid`, or
//! `perturbation::rigid_spatial` for a spatial scene, as the FMU picks it)
//! — at 2, 4, 8 and 16 elements per link, thread CPU time per evaluation,
//! median of 5 runs of 1500 evaluations at distinct times.
//!
//! `cargo run --release --example bench_nominal [SCENE]` (default: the
//! two-link example; e.g. examples/arm3d/scene.toml for 3 spatial joints).
use std::path::PathBuf;
use std::sync::Arc;

use flexplant::cputime::{median_of, thread_seconds};
use flexplant::engine::scene::{load, Overrides};
use flexplant::perturbation::linearize::NominalMotion;
use flexplant::perturbation::nominal::NominalDynamics;
use flexplant::perturbation::rigid::{CachedNominal, NominalJointDynamics};
use flexplant::perturbation::rigidify;
use flexplant::scene::Scene;

fn main() {
    let scene = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("examples/two_link_planar/scene.toml"));
    let s = Scene::load(&scene).unwrap_or_else(|e| panic!("{e}"));
    let n_eval = 1500;
    println!(
        "{}: u0/Mee per evaluation, thread CPU time, median of 5 x {n_eval}",
        scene.display()
    );
    println!("elements/link   finite element    rigid bodies   ratio  reduction");
    for elements in [2, 4, 8, 16] {
        let ms = load(
            &s,
            &Overrides {
                elements: Some(elements),
                mass: None,
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let t_end = ms.simulation.t_end;
        let times: Vec<f64> = (0..n_eval)
            .map(|k| t_end * k as f64 / n_eval as f64)
            .collect();
        let rigid = Arc::new(rigidify(&ms.mechanism));
        let nominal = NominalMotion::from_scene(&ms).unwrap_or_else(|e| panic!("{e}"));
        let dt = 0.005;
        let points = (t_end / dt).ceil() as usize + 1;
        let mut fe = NominalDynamics::new(rigid.clone(), &nominal, 0.0, dt, points)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut rb = CachedNominal::new(rigid.clone(), &nominal, 0.0, dt, points)
            .unwrap_or_else(|e| panic!("{e}"));
        let kind = match rb.dynamics {
            NominalJointDynamics::Rigid(_) => "planar",
            NominalJointDynamics::Spatial(_) => "spatial",
            _ => panic!("the scene does not reduce to rigid bodies"),
        };
        let mut sink = 0.0;
        let t_fe = median_of(5, || {
            let start = thread_seconds();
            for &t in &times {
                fe.eval(t, &nominal).expect("fe");
                sink += fe.u0[0];
            }
            (thread_seconds() - start) / n_eval as f64
        });
        let t_rb = median_of(5, || {
            let start = thread_seconds();
            for &t in &times {
                rb.eval(t, &nominal).expect("rigid");
                sink += rb.u0()[0];
            }
            (thread_seconds() - start) / n_eval as f64
        });
        println!(
            "{elements:>13} {:>13.3} µs {:>12.3} µs {:>7.0} x  {kind}",
            1e6 * t_fe,
            1e6 * t_rb,
            t_fe / t_rb
        );
        assert!(sink.is_finite());
    }
}
