//! Benchmark (not a test): cost of one generalised-α step and of an LTV
//! `do_step`, median of many repetitions, with ratios.
//!
//! `cargo run --release --example bench_ltv`
use std::hint::black_box;
use std::time::Instant;

use flexplant::engine::dense::{Lu, PivotTol};
use flexplant::integrator::{GenAlpha, GenAlphaParams, GenAlphaState, SecondOrderSystem};

/// A dense n-DOF chain-like system with well-conditioned SPD M and K,
/// optionally with a (cheap) time dependence so every step refactorises.
struct Dense {
    n: usize,
    m: Vec<f64>,
    c: Vec<f64>,
    k: Vec<f64>,
    varying: bool,
}

impl Dense {
    fn new(n: usize, varying: bool) -> Self {
        let mut m = vec![0.0; n * n];
        let mut k = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let d = (i as f64 - j as f64).abs();
                m[i * n + j] = if i == j { 2.0 } else { 0.1 / (1.0 + d * d) };
                k[i * n + j] = if i == j {
                    4.0e3
                } else {
                    -1.0e3 / (1.0 + d * d * d)
                };
            }
        }
        let c = m.iter().zip(&k).map(|(m, k)| 0.01 * m + 1e-4 * k).collect();
        Dense {
            n,
            m,
            c,
            k,
            varying,
        }
    }
}

impl SecondOrderSystem for Dense {
    fn dofs(&self) -> usize {
        self.n
    }
    fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
        m.copy_from_slice(&self.m);
        c.copy_from_slice(&self.c);
        let s = if self.varying {
            1.0 + 0.1 * t.sin()
        } else {
            1.0
        };
        for (o, &v) in k.iter_mut().zip(&self.k) {
            *o = s * v;
        }
    }
    fn force(&self, t: f64, f: &mut [f64]) {
        for (i, fi) in f.iter_mut().enumerate() {
            *fi = (t + i as f64).sin();
        }
    }
    fn time_invariant(&self) -> bool {
        !self.varying
    }
}

/// Median over `batches` of the mean time per call of `f` in a batch of `reps` [µs].
fn median_us(batches: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..batches)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..reps {
                f();
            }
            t0.elapsed().as_secs_f64() * 1e6 / reps as f64
        })
        .collect();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn step_cost(n: usize, varying: bool) -> f64 {
    let sys = Dense::new(n, varying);
    let mut ga = GenAlpha::new(n, GenAlphaParams::from_rho_inf(0.8).unwrap());
    let mut st = GenAlphaState::zeros(n);
    ga.initialize(&sys, &mut st).unwrap();
    let h = 1e-3;
    let reps = (200_000 / (n * n)).clamp(20, 20_000);
    median_us(21, reps, || {
        let t = st.t + h;
        ga.step_h(&sys, &mut st, h, t).unwrap();
        black_box(&st);
    })
}

fn lu_cost(n: usize) -> (f64, f64) {
    let sys = Dense::new(n, false);
    let a0: Vec<f64> = sys
        .k
        .iter()
        .zip(&sys.m)
        .map(|(k, m)| m + 0.25e-6 * k)
        .collect();
    let mut lu = Lu::new(n);
    let mut b = vec![1.0; n];
    let reps = (200_000 / (n * n)).clamp(20, 20_000);
    let own = median_us(21, reps, || {
        lu.factor_with(&a0, PivotTol::Absolute(0.0)).unwrap();
        b.fill(1.0);
        lu.solve(&mut b);
        black_box(&b);
    });
    let fa = faer::Mat::<f64>::from_fn(n, n, |i, j| a0[i * n + j]);
    let rhs = faer::Mat::<f64>::from_fn(n, 1, |_, _| 1.0);
    let fcost = median_us(21, reps, || {
        use faer::linalg::solvers::Solve;
        let lu = fa.partial_piv_lu();
        black_box(lu.solve(&rhs));
    });
    (own, fcost)
}

fn main() {
    println!("generalised-alpha step (dense n x n, rho_inf = 0.8), median of 21 batches:");
    println!(
        "{:>5} {:>16} {:>10} {:>16} {:>10}",
        "n", "time-varying us", "ratio", "invariant us", "ratio"
    );
    let base_v = step_cost(2, true);
    let base_i = step_cost(2, false);
    for n in [2, 20, 100] {
        let v = step_cost(n, true);
        let i = step_cost(n, false);
        println!(
            "{n:>5} {v:>16.3} {:>10.1} {i:>16.3} {:>10.1}",
            v / base_v,
            i / base_i
        );
    }
    println!("\nLU factor + solve: in-place (no allocation) vs faer partial_piv_lu (allocates):");
    println!(
        "{:>5} {:>12} {:>12} {:>12}",
        "n", "own us", "faer us", "faer/own"
    );
    for n in [2, 20, 100] {
        let (o, f) = lu_cost(n);
        println!("{n:>5} {o:>12.3} {f:>12.3} {:>12.2}", f / o);
    }

    // LTV plant do_step on the example (n = 2), 1 and 10 sub-steps per call.
    use flexplant::plant::{NoLog, PlantModel};
    let scene = flexplant::scene::Scene::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/ltv_oscillator/scene.toml"
    )))
    .unwrap();
    let model = flexplant::ltv::LtvModel::from_scene(&scene).unwrap();
    let l = model.layout();
    println!("\nLTV do_step on examples/ltv_oscillator (n = 2, tabulated K(t)):");
    let mut base = 0.0;
    for sub in [1usize, 10] {
        let mut values = model.start_values();
        values[l.max_step] = 1e-3;
        let mut inst = model.instantiate();
        inst.initialize(0.0, &mut values).unwrap();
        let h = 1e-3 * sub as f64;
        let mut t = 0.0;
        let us = median_us(21, 2000, || {
            if t + h > 15.0 {
                t = 0.0;
            }
            inst.do_step(t, h, &mut values, &mut NoLog).unwrap();
            t += h;
        });
        if sub == 1 {
            base = us;
        }
        println!(
            "  {sub:>2} sub-steps: {us:8.3} us per do_step (ratio {:.1})",
            us / base
        );
    }
}
