//! Benchmark (not a test): the 30 s spin-up of examples/one_link for 4, 8 and
//! 16 elements, with steps, Newton iterations and factorisations, wall time as
//! the best of several runs and ratios to the 4-element run; then the
//! mass-model study (max tip deflection, consistent vs lumped).
//!
//!     cargo run --release --example bench_spinup

use std::path::Path;
use std::time::Duration;

use flexplant::engine::model::MassModel;
use flexplant::engine::output::{record_nonlinear, run_nonlinear, RunOptions, RunSummary};
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::scene::Scene;

fn scene(elements: usize, mass: MassModel) -> MechanismScene {
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/one_link/scene.toml"
    ));
    let s = Scene::load(path).expect("scene");
    load(
        &s,
        &Overrides {
            elements: Some(elements),
            mass: Some(mass),
        },
    )
    .expect("loads")
}

/// Best of `reps` runs (rows discarded).
fn timed(s: &MechanismScene, opts: &RunOptions, reps: usize) -> RunSummary {
    let mut best: Option<RunSummary> = None;
    for _ in 0..reps {
        let sum = run_nonlinear(s, opts, &mut |_| Ok(()), &mut |_| {}).expect("runs");
        if best.is_none_or(|b| sum.wall < b.wall) {
            best = Some(sum);
        }
    }
    best.expect("at least one run")
}

fn max_abs_v(s: &MechanismScene, t_end: f64, step: f64) -> (f64, f64) {
    let mut o = RunOptions::from_scene(s);
    o.t_end = t_end;
    o.step = step;
    let (r, _) = record_nonlinear(s, &o).expect("runs");
    let t = r.column("time").unwrap();
    let v = r.column("tip.v").unwrap();
    let i = (0..v.len())
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .unwrap();
    (v[i].abs(), t[i])
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    println!("spin-up beam, 30 s, step 0.01 s, rho_inf 0.9, consistent mass (best of 5)");
    println!(
        "{:>8} {:>5} {:>7} {:>8} {:>7} {:>10} {:>9} {:>10} {:>10}",
        "elements",
        "DOFs",
        "steps",
        "Newton",
        "factor",
        "wall [ms]",
        "µs/step",
        "wall/wall4",
        "Newton/step"
    );
    let mut base = None;
    for n in [4, 8, 16] {
        let s = scene(n, MassModel::Consistent);
        let opts = RunOptions::from_scene(&s);
        let sum = timed(&s, &opts, 5);
        let wall = ms(sum.wall);
        let b = *base.get_or_insert(wall);
        println!(
            "{:>8} {:>5} {:>7} {:>8} {:>7} {:>10.1} {:>9.1} {:>10.2} {:>10.2}",
            n,
            s.mechanism.n_dofs(),
            sum.stats.steps,
            sum.stats.newton_iterations,
            sum.stats.factorizations,
            wall,
            1e3 * wall / sum.stats.steps as f64,
            wall / b,
            sum.stats.newton_iterations as f64 / sum.stats.steps as f64
        );
    }

    println!();
    println!("mass-model study: max |v_tip| [m] (t of max [s]), t ≤ 9 s, step 0.01 s");
    println!("reference (method.md §8): lumped 0.6010/0.5807/0.5755, linear-consistent 0.5782/0.5749/0.5741; converged 0.574");
    println!(
        "{:>8} {:>18} {:>18} {:>18}",
        "elements", "consistent", "lumped", "cubic"
    );
    for n in [4, 8, 16] {
        let (c, tc) = max_abs_v(&scene(n, MassModel::Consistent), 9.0, 0.01);
        let (l, tl) = max_abs_v(&scene(n, MassModel::Lumped), 9.0, 0.01);
        let (q, tq) = max_abs_v(&scene(n, MassModel::Cubic), 9.0, 0.01);
        println!("{n:>8} {c:>10.4} ({tc:>4.2}) {l:>10.4} ({tl:>4.2}) {q:>10.4} ({tq:>4.2})");
    }

    println!();
    println!("step study (4 elements, consistent): max |v_tip| [m]");
    let s = scene(4, MassModel::Consistent);
    let mut prev: Option<f64> = None;
    for h in [0.04, 0.02, 0.01, 0.005] {
        let (v, t) = max_abs_v(&s, 9.0, h);
        match prev {
            Some(p) => println!("  h = {h:<6} {v:.6} at {t:.3} s   change {:+.2e}", v - p),
            None => println!("  h = {h:<6} {v:.6} at {t:.3} s"),
        }
        prev = Some(v);
    }
}
