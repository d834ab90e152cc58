//! Benchmark (not a test): the banded LU of the kinematic Jacobian DD_f
//! against the dense one it replaces, both in one run, for the spin-up beam
//! (examples/one_link) and the planar two-link arm at 4, 8 and 16 elements
//! per link:
//!
//! - nonlinear: CPU time per step of the spin-up / point-to-point motion
//!   (`t_end` cut to 2 s / the scene's, scene step);
//! - perturbation set-up: CPU time per grid point of the linearisation
//!   tables ([`Tables::build_threads`] on one thread, the scene's grid);
//! - the bandwidths k_l, k_u ("-": the mechanism is small enough for the
//!   dense LU, `dense::MIN_BANDED`, so both columns run the same code);
//! - the largest difference between the two runs (nonlinear: the recorded
//!   columns; set-up: every table entry), relative to the largest magnitude
//!   of that column / table along the run.
//!
//! Median of 3 runs each (CPU time).
//!
//!     cargo run --release --example bench_banded [-- [--profile nl|pert] [ELEMENTS..]]
//!
//! `--profile nl|pert`: run only the banded nonlinear or perturbation case,
//! 20 times over, nothing printed (for `perf record`).

use std::path::Path;

use flexplant::cli::perturbation::{load, RunOptions};
use flexplant::cputime::{median_of, process_seconds, thread_seconds};
use flexplant::engine::output::{record_nonlinear, Record, RunOptions as NlOptions};
use flexplant::engine::scene::{MechanismScene, Overrides};
use flexplant::perturbation::linearize::{Linearizer, Series, Tables};

fn rel_diff(a: &Record, b: &Record) -> f64 {
    let mut worst = 0.0f64;
    for (k, name) in a.names.iter().enumerate() {
        if name == "time" {
            continue;
        }
        let scale = a.rows.iter().fold(0.0f64, |m, r| m.max(r[k].abs()));
        if scale == 0.0 {
            continue;
        }
        for (ra, rb) in a.rows.iter().zip(&b.rows) {
            worst = worst.max((ra[k] - rb[k]).abs() / scale);
        }
    }
    worst
}

/// Largest |a − b| over every entry of every series, relative to the
/// largest |a| of that series (matrix) along the grid.
fn table_diff(a: &Tables, b: &Tables) -> f64 {
    let series = |t: &Tables| -> Vec<Series> {
        vec![
            t.m.clone(),
            t.c.clone(),
            t.g.clone(),
            t.n0.clone(),
            t.sigma.clone(),
            t.u0.clone(),
            t.tau0.clone(),
            t.rm.clone(),
            t.rc.clone(),
            t.rk.clone(),
            t.x0.clone(),
            t.dfx.clone(),
        ]
    };
    let mut worst = 0.0f64;
    for (si, (sa, sb)) in series(a).iter().zip(series(b).iter()).enumerate() {
        let scale = sa.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut w = 0.0f64;
        for (x, y) in sa.data.iter().zip(&sb.data) {
            w = w.max((x - y).abs() / scale.max(f64::MIN_POSITIVE));
        }
        if std::env::var_os("BENCH_SERIES").is_some() {
            eprintln!("series {si}: {w:.1e} (scale {scale:.3e})");
        }
        worst = worst.max(w);
    }
    worst
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let profile = args
        .iter()
        .position(|a| a == "--profile")
        .and_then(|i| args.get(i + 1).cloned());
    let meshes: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let meshes = if meshes.is_empty() {
        vec![4, 8, 16]
    } else {
        meshes
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    println!(
        "scene      elem  n_free  k_l  k_u | nonlinear per step [µs] dense  banded  ratio  rel.diff \
         | set-up per grid point [µs] dense  banded  ratio  rel.diff"
    );
    for (label, file, t_end) in [
        ("one_link", "examples/one_link/scene.toml", Some(2.0)),
        ("two_link", "examples/two_link_planar/scene.toml", None),
    ] {
        for &ne in &meshes {
            let ov = Overrides {
                elements: Some(ne),
                mass: None,
            };
            let (banded, settings) = load(&root.join(file), &ov).expect("scene");
            let mut dense: MechanismScene = banded.clone();
            dense.mechanism.use_dense_kinematics();
            let (kl, ku) =
                banded
                    .mechanism
                    .kinematic_ordering()
                    .map_or(("-".into(), "-".into()), |o| {
                        let (l, u) = o.bandwidths();
                        (l.to_string(), u.to_string())
                    });
            let nf = banded.mechanism.n_free();
            let mut nl_opts = NlOptions::from_scene(&banded);
            if let Some(t) = t_end {
                nl_opts.t_end = t;
            }
            let steps = (nl_opts.t_end / nl_opts.step).round();
            let p_opts = RunOptions::from_scene(&banded, &settings);
            match profile.as_deref() {
                Some("nl") => {
                    for _ in 0..20 {
                        record_nonlinear(&banded, &nl_opts).expect("nonlinear");
                    }
                    continue;
                }
                Some(_) => {
                    for _ in 0..20 {
                        let mut lin = Linearizer::new(&banded).expect("linearizer");
                        Tables::build_threads(&mut lin, 0.0, p_opts.grid, p_opts.t_end, 1)
                            .expect("tables");
                    }
                    continue;
                }
                None => {}
            }
            let nl = |s: &MechanismScene| {
                let mut rec = None;
                let t = median_of(3, || {
                    let t0 = process_seconds();
                    let (r, _) = record_nonlinear(s, &nl_opts).expect("nonlinear");
                    let dt = process_seconds() - t0;
                    rec = Some(r);
                    dt
                });
                (t / steps * 1e6, rec.expect("ran"))
            };
            let (nd, rd) = nl(&dense);
            let (nb, rb) = nl(&banded);
            let pert = |s: &MechanismScene| {
                let mut tab = None;
                let t = median_of(3, || {
                    let t0 = thread_seconds();
                    let mut lin = Linearizer::new(s).expect("linearizer");
                    let tb = Tables::build_threads(&mut lin, 0.0, p_opts.grid, p_opts.t_end, 1)
                        .expect("tables");
                    let dt = (thread_seconds() - t0) / tb.len() as f64;
                    tab = Some(tb);
                    dt
                });
                (t * 1e6, tab.expect("ran"))
            };
            let (pd, prd) = pert(&dense);
            let (pb, prb) = pert(&banded);
            println!(
                "{label:9} {ne:5} {nf:7} {kl:4} {ku:4} | {nd:30.1} {nb:7.1} {:6.2} {:9.1e} | {pd:29.1} {pb:7.1} {:6.2} {:9.1e}",
                nd / nb,
                rel_diff(&rd, &rb),
                pd / pb,
                table_diff(&prd, &prb)
            );
        }
    }
}
