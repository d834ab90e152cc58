//! Benchmark (not a test) of the spatial engine (issue 9): the spin-up beam
//! of examples/one_link as a planar scene and as the spatial scene
//! tests/data/one_link_spatial.toml (the same mechanism with Euler-parameter
//! nodes, torsion and out-of-plane bending free), 4 elements: the cost of a
//! nonlinear step (30 s at 0.01 s, ρ∞ 0.9) and of the perturbation set-up
//! (the linearisation tables over 30 s on a 0.1 s grid, one thread), with
//! the spatial : planar ratios; then the 45° bend (Bathe & Bolourchi, 8
//! elements, F = 600 in 12 load steps through the engine's statics) per
//! Newton iteration. CPU time of this thread, median of 5.
//!
//!     cargo run --release --example bench_spatial

use std::path::Path;

use flexplant::cputime::{median_of, thread_seconds};
use flexplant::engine::output::{run_nonlinear, RunOptions};
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::engine::statics::{solve_static, StaticOptions};
use flexplant::perturbation::{Linearizer, Tables};
use flexplant::scene::Scene;

const RUNS: usize = 5;

fn scene(rel: &str) -> MechanismScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    let s = Scene::load(&path).expect("scene");
    load(
        &s,
        &Overrides {
            elements: Some(4),
            mass: None,
        },
    )
    .expect("loads")
}

/// (µs per step, Newton iterations per step) of the nonlinear 30 s run.
fn nonlinear_step(s: &MechanismScene) -> (f64, f64) {
    let opts = RunOptions::from_scene(s);
    let mut per_step = 0.0;
    let us = median_of(RUNS, || {
        let t0 = thread_seconds();
        let sum = run_nonlinear(s, &opts, &mut |_| Ok(()), &mut |_| {}).expect("runs");
        let dt = thread_seconds() - t0;
        per_step = sum.stats.newton_iterations as f64 / sum.stats.steps as f64;
        1e6 * dt / sum.stats.steps as f64
    });
    (us, per_step)
}

/// (ms of the linearisation tables over [0, 30] s every 0.1 s, points).
fn perturbation_setup(s: &MechanismScene) -> (f64, usize) {
    let mut points = 0;
    let ms = median_of(RUNS, || {
        let t0 = thread_seconds();
        let mut lin = Linearizer::new(s).expect("linearizer");
        let tab = Tables::build_threads(&mut lin, 0.0, 0.1, 30.0, 1).expect("tables");
        let dt = thread_seconds() - t0;
        points = tab.len();
        1e3 * dt
    });
    (ms, points)
}

/// (µs per Newton iteration, iterations, tip [m]) of the 45° bend
/// (tests/data/bend45_spatial.toml: 8 elements, F = 600 in z at the tip)
/// in 12 load steps (spatial.md §7b).
fn bend_per_newton_iteration() -> (f64, usize, [f64; 3]) {
    let s = scene("tests/data/bend45_spatial.toml");
    let mech = &s.mechanism;
    let opts = StaticOptions {
        load_steps: 12,
        ..StaticOptions::default()
    };
    let (mut iterations, mut tip) = (0, [0.0; 3]);
    let c = mech.node_position(mech.outputs()[0].node);
    let us = median_of(RUNS, || {
        let t0 = thread_seconds();
        let sol = solve_static(mech, 0.0, &[], opts).expect("solves");
        let dt = thread_seconds() - t0;
        iterations = sol.iterations;
        tip = c.map(|i| sol.x[i.expect("spatial node")]);
        1e6 * dt / sol.iterations as f64
    });
    (us, iterations, tip)
}

fn main() {
    let planar = scene("examples/one_link/scene.toml");
    let spatial = scene("tests/data/one_link_spatial.toml");
    println!(
        "spin-up beam, 4 elements: planar {} DOFs, spatial {} DOFs ({} free coordinates)",
        planar.mechanism.n_dofs(),
        spatial.mechanism.n_dofs(),
        spatial.mechanism.n_free()
    );
    let (sp_step, sp_newton) = nonlinear_step(&spatial);
    let (pl_step, pl_newton) = nonlinear_step(&planar);
    println!(
        "nonlinear step: planar {pl_step:.1} µs ({pl_newton:.2} Newton/step), spatial {sp_step:.1} µs ({sp_newton:.2} Newton/step), spatial/planar {:.1}",
        sp_step / pl_step
    );
    let (sp_set, n) = perturbation_setup(&spatial);
    let (pl_set, _) = perturbation_setup(&planar);
    println!(
        "perturbation set-up ({n} points): planar {pl_set:.1} ms, spatial {sp_set:.1} ms, spatial/planar {:.1}",
        sp_set / pl_set
    );
    let (us, it, tip) = bend_per_newton_iteration();
    println!(
        "45° bend, 8 elements, 12 load steps: {it} Newton iterations, {us:.0} µs per iteration (tip {tip:.3?} m; spec §7b: [15.630, 46.933, 53.661])"
    );
}
