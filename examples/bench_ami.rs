//! Benchmark: CPU time of AMI versus the full LTV on the synthetic 30-DOF
//! system of `tests/ami_random30.rs` (4 s, h = 5 ms, 800 steps; δq read at
//! every step). Prints times and ratios; run with
//! `cargo run --release --example bench_ami`.

#[path = "../tests/ami_support/mod.rs"]
mod ami_support;

use std::time::Instant;

use ami_support::*;
use flexplant::ami::{AmiIntegrator, Correction};
use flexplant::integrator::GenAlphaParams;

const N: usize = 30;

/// Best of `reps` wall-clock times [s] of `f`.
fn best_of(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let tab = random_system(N, 4.0, 201, false);
    let run = Run {
        h: 0.005,
        steps: 800,
        max_step: 0.005,
        u: 1.0,
    };
    let reps = 5;
    let t_track = best_of(reps, || {
        std::hint::black_box(tab.analyse().unwrap());
    });
    let track = tab.analyse().unwrap();
    let t_full = best_of(reps, || {
        std::hint::black_box(run_full(&tab, GenAlphaParams::trapezoidal(), run));
    });
    println!("full LTV, {N} DOFs, 800 steps: {:.3} ms", 1e3 * t_full);
    println!(
        "modal analysis + tracking, 201 grid points: {:.3} ms ({:.2} x full run)",
        1e3 * t_track,
        t_track / t_full
    );
    println!("modes  build [ms]  MDM run [ms]  MAM run [ms]  full/MDM  full/MAM");
    for n in [1, 2, 4, 8, 16, 30] {
        let t_build = best_of(reps, || {
            std::hint::black_box(
                AmiIntegrator::new(
                    tab.clone(),
                    &track,
                    config(n, Correction::Displacement, false),
                )
                .unwrap(),
            );
        });
        let time_run = |corr| {
            let mut ami = AmiIntegrator::new(tab.clone(), &track, config(n, corr, false)).unwrap();
            let mut dq = vec![0.0; N];
            best_of(reps, || {
                ami.initialize(0.0, &[run.u]).unwrap();
                for j in 0..run.steps {
                    ami.step(j as f64 * run.h, run.h, run.max_step, &[run.u])
                        .unwrap();
                    ami.delta_q(&mut dq).unwrap();
                }
                std::hint::black_box(&dq);
            })
        };
        let t_mdm = time_run(Correction::Displacement);
        let t_mam = time_run(Correction::Acceleration);
        println!(
            "{n:5} {:11.3} {:13.3} {:13.3} {:9.1} {:9.1}",
            1e3 * t_build,
            1e3 * t_mdm,
            1e3 * t_mam,
            t_full / t_mdm,
            t_full / t_mam
        );
    }
}
