//! Benchmark (not a test): cost of one element evaluation per derivative
//! kind, for the planar beam's analytic derivatives against the generic path
//! (Dual / HyperDual / Jet through `deformations<T>`), and for the spatial
//! beam, hinge and normalisation element (generic path); wall time per call
//! as the best of several rounds, and ratios.
//!
//!     cargo run --release --example bench_elements

use std::hint::black_box;
use std::time::Instant;

use flexplant::engine::element::{
    ad_directional_second, ad_hessian_contract, ad_jacobian, ElementModel, PlanarBeam,
};
use flexplant::engine::model::BeamProps;
use flexplant::engine::spatial::{SpatialBeam, SpatialBeamProps, SpatialHinge};

/// Best time per call [ns] of `f` over 5 rounds of `n` calls.
fn per_call(n: usize, mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e9 / n as f64);
    }
    best
}

/// (deformations, DD, Σσ D²D, vᵀD²Dv) per call [ns] of `el` at `x`.
fn costs<E: ElementModel>(el: &E, x: &[f64], generic: bool) -> [f64; 4] {
    let (n, m) = (el.n_coords(), el.n_defs());
    let v: Vec<f64> = (0..n).map(|k| 0.1 * (k as f64 + 1.0).sin()).collect();
    let sigma: Vec<f64> = (0..m).map(|i| 1.0 + i as f64).collect();
    let mut e = vec![0.0; m];
    let mut dd = vec![0.0; m * n];
    let mut h = vec![0.0; n * n];
    let reps = 20_000;
    [
        per_call(reps, || el.deformations(black_box(x), &mut e)),
        per_call(reps, || {
            if generic {
                ad_jacobian(el, black_box(x), &mut dd)
            } else {
                el.jacobian(black_box(x), &mut dd)
            }
        }),
        per_call(reps / 10, || {
            if generic {
                ad_hessian_contract(el, black_box(x), &sigma, &mut h)
            } else {
                el.hessian_contract(black_box(x), &sigma, &mut h)
            }
        }),
        per_call(reps, || {
            if generic {
                ad_directional_second(el, black_box(x), &v, &mut e)
            } else {
                el.directional_second(black_box(x), &v, &mut e)
            }
        }),
    ]
}

fn main() {
    let pb = PlanarBeam {
        l0: 0.8,
        psi_p: 0.3,
        psi_q: 0.25,
        props: BeamProps::new(1e6, 50.0, 2.0),
    };
    let xp = [0.01, -0.02, 0.05, 0.78, 0.25, 0.08];
    let analytic = costs(&pb, &xp, false);
    let generic = costs(&pb, &xp, true);
    let id = [1.0, 0.0, 0.0, 0.0];
    let sb = SpatialBeam::new(
        [0.0; 3],
        id,
        [1.0, 0.2, 0.1],
        id,
        Some([0.0, 1.0, 0.0]),
        SpatialBeamProps {
            ea: 1e6,
            gj: 30.0,
            ei_y: 40.0,
            ei_z: 50.0,
            rho_a: 2.0,
            ..Default::default()
        },
    )
    .expect("beam");
    let r = |t: f64| {
        [
            (0.5 * t).cos(),
            0.6 * (0.5 * t).sin(),
            0.0,
            0.8 * (0.5 * t).sin(),
        ]
    };
    let mut xs = [0.0; 14];
    xs[3..7].copy_from_slice(&r(0.05));
    xs[7..10].copy_from_slice(&[0.98, 0.22, 0.12]);
    xs[10..14].copy_from_slice(&r(-0.04));
    let spatial = costs(&sb, &xs, false);
    let hinge = SpatialHinge::new([0.0, 0.0, 1.0], id, id, 1.0, 0.0).expect("hinge");
    let mut xh = xs;
    xh[7..10].copy_from_slice(&[0.0; 3]);
    let hinge_c = costs(&hinge, &xh, false);
    let names = ["deformations", "DD", "Σσ D²D", "vᵀD²Dv"];
    println!(
        "{:<14} {:>16} {:>16} {:>8} {:>16} {:>16}",
        "ns per call",
        "planar analytic",
        "planar generic",
        "ratio",
        "spatial beam",
        "spatial hinge"
    );
    for k in 0..4 {
        println!(
            "{:<14} {:>16.0} {:>16.0} {:>8.2} {:>16.0} {:>16.0}",
            names[k],
            analytic[k],
            generic[k],
            generic[k] / analytic[k],
            spatial[k],
            hinge_c[k]
        );
    }
    println!(
        "spatial beam / planar analytic: DD {:.1}, Σσ D²D {:.1}, vᵀD²Dv {:.1}",
        spatial[1] / analytic[1],
        spatial[2] / analytic[2],
        spatial[3] / analytic[3]
    );
}
