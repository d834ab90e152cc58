//! Physics of the engine against independent references
//! (/work/shared/reference/README.md, "Cantilever" section): linear tip
//! deflection, the elastica table, clamped–free frequencies; and energy
//! conservation of a free flexible pendulum, and its swing unchanged when
//! spatial point nodes shift the planar coordinate addresses; the Newton
//! error of its swing does not grow as the step shrinks.

use std::sync::Arc;

use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::model::{
    BeamProps, DefClass, MassModel, Mechanism, MechanismBuilder, NodeId,
};
use flexplant::engine::modes::{modes_at_rest, Frequency};
use flexplant::engine::statics::{solve_static, StaticOptions};
use flexplant::integrator::GenAlphaParams;

/// Clamped–free beam of length L along x, N elements, tip load (0, −P).
fn cantilever(
    n: usize,
    l: f64,
    props: BeamProps,
    axial: DefClass,
    p: f64,
    mass: MassModel,
) -> (Mechanism, NodeId) {
    let mut b = MechanismBuilder::new();
    let mut prev = b.node("root", 0.0, 0.0, 0.0);
    b.fix(prev, true, true, true);
    for k in 1..=n {
        let nd = b.node(&format!("n{k}"), l * k as f64 / n as f64, 0.0, 0.0);
        b.beam(
            &format!("b{k}"),
            prev,
            nd,
            props,
            [axial.clone(), DefClass::Flexible, DefClass::Flexible],
        );
        prev = nd;
    }
    b.load(prev, 0.0, -p, 0.0);
    b.mass_model(mass);
    b.output("tip", prev);
    (b.build().expect("cantilever"), prev)
}

#[test]
fn small_tip_load_deflects_cantilever_by_pl3_over_3ei() {
    // reference: δ = PL³/(3EI), tip rotation PL²/(2EI)
    let (l, ei) = (2.0, 350.0);
    let p = 1e-4 * ei / (l * l);
    for n in [1, 4] {
        let props = BeamProps::new(1e9, ei, 1.0);
        let (mech, tip) = cantilever(n, l, props, DefClass::Flexible, p, MassModel::Consistent);
        let sol = solve_static(&mech, 0.0, &[], StaticOptions::default()).unwrap();
        let c: Vec<usize> = mech.node_coords(tip).collect();
        let delta = -(sol.x[c[1]] - 0.0);
        let expect = p * l.powi(3) / (3.0 * ei);
        let rot = -sol.x[c[2]];
        let rot_expect = p * l * l / (2.0 * ei);
        let e = (delta / expect - 1.0).abs();
        let er = (rot / rot_expect - 1.0).abs();
        println!("n = {n}: δ = {delta:e}, error {e:e}; rotation error {er:e}");
        assert!(e < 1e-3, "{n} elements: tip deflection error {e}");
        assert!(er < 1e-3, "{n} elements: tip rotation error {er}");
    }
}

#[test]
fn large_tip_load_reproduces_the_elastica_table() {
    // reference table "elastica (large deflection) under a dead tip load"
    let table = [
        (1.0, 0.30172, 0.05643, 0.46135),
        (2.0, 0.49346, 0.16064, 0.78175),
        (5.0, 0.71379, 0.38763, 1.21537),
        (10.0, 0.81061, 0.55500, 1.43029),
    ];
    let (l, ei) = (1.0, 1.0);
    for (alpha, defl, short, angle) in table {
        let p = alpha * ei / (l * l);
        let props = BeamProps::new(1.0, ei, 1.0);
        let (mech, tip) = cantilever(16, l, props, DefClass::Rigid, p, MassModel::Consistent);
        let opts = StaticOptions {
            load_steps: (alpha as usize).max(2),
            ..StaticOptions::default()
        };
        let sol = solve_static(&mech, 0.0, &[], opts).unwrap();
        let c: Vec<usize> = mech.node_coords(tip).collect();
        let d = -sol.x[c[1]] / l;
        let s = (l - sol.x[c[0]]) / l;
        let a = -sol.x[c[2]];
        let (ed, es, ea) = (d / defl - 1.0, s / short - 1.0, a / angle - 1.0);
        println!("α = {alpha}: ⊥ {d:.5} ({ed:+.2e}), shortening {s:.5} ({es:+.2e}), angle {a:.5} ({ea:+.2e})");
        assert!(ed.abs() < 5e-3, "α = {alpha}: deflection {d} vs {defl}");
        assert!(es.abs() < 5e-3, "α = {alpha}: shortening {s} vs {short}");
        assert!(ea.abs() < 5e-3, "α = {alpha}: tip angle {a} vs {angle}");
    }
}

#[test]
fn cantilever_frequencies_from_the_linearisation_at_rest_match_euler_bernoulli() {
    // reference: ωᵢ = (βᵢL)² √(EI/(ρA L⁴)), βᵢL = 1.875104, 4.694091, 7.854757
    let (l, ei, rho_a): (f64, f64, f64) = (10.0, 1.4e4, 1.2);
    let mut props = BeamProps::new(2.8e7, ei, rho_a);
    props.rho_i = 6e-4;
    // the cubic consistent mass (method.md §3.4); the linear-consistent one
    // is 1.7 % / 5.7 % high on modes 2 / 3 with 8 elements (see the next test)
    let (mech, _) = cantilever(8, l, props, DefClass::Rigid, 0.0, MassModel::Cubic);
    let modes = modes_at_rest(&mech).unwrap();
    let w0 = (ei / (rho_a * l.powi(4))).sqrt();
    for (i, bl) in [1.875104f64, 4.694091, 7.854757].iter().enumerate() {
        let Frequency::Stable(w) = modes.frequency(i) else {
            panic!("mode {i} unstable at rest");
        };
        let expect = bl * bl * w0;
        let e = w / expect - 1.0;
        println!(
            "mode {}: ω = {w:.5} rad/s, reference {expect:.5}, error {e:+.2e}",
            i + 1
        );
        assert!(e.abs() < 5e-3, "mode {}: {w} vs {expect}", i + 1);
    }
    // mass-orthogonality Φᵀ M0 Φ = I
    let m = modes.dofs.len();
    for a in 0..m {
        for b in 0..m {
            let s: f64 = (0..m)
                .map(|i| {
                    (0..m)
                        .map(|j| modes.shapes[a][i] * modes.mass[i * m + j] * modes.shapes[b][j])
                        .sum::<f64>()
                })
                .sum();
            let expect = if a == b { 1.0 } else { 0.0 };
            assert!((s - expect).abs() < 1e-9, "ΦᵀMΦ[{a},{b}] = {s}");
        }
    }
}

#[test]
fn linear_consistent_and_lumped_masses_bracket_the_cantilever_frequencies() {
    // the constant mass models converge from opposite sides (O(h²)):
    // linear-consistent high, lumped low, both within 2 % on mode 2 at 16
    // elements, and halving h reduces the error about four-fold.
    let (l, ei, rho_a): (f64, f64, f64) = (10.0, 1.4e4, 1.2);
    let mut props = BeamProps::new(2.8e7, ei, rho_a);
    props.rho_i = 6e-4;
    let w2 = 4.694091f64.powi(2) * (ei / (rho_a * l.powi(4))).sqrt();
    let err = |n: usize, m: MassModel| {
        let (mech, _) = cantilever(n, l, props, DefClass::Rigid, 0.0, m);
        let Frequency::Stable(w) = modes_at_rest(&mech).unwrap().frequency(1) else {
            panic!("unstable")
        };
        w / w2 - 1.0
    };
    let (c8, c16) = (
        err(8, MassModel::Consistent),
        err(16, MassModel::Consistent),
    );
    let (l8, l16) = (err(8, MassModel::Lumped), err(16, MassModel::Lumped));
    println!("mode 2 errors: consistent {c8:+.2e} / {c16:+.2e}, lumped {l8:+.2e} / {l16:+.2e}");
    assert!(c8 > 0.0 && c16 > 0.0 && l8 < 0.0 && l16 < 0.0);
    assert!(c16.abs() < 0.02 && l16.abs() < 0.02);
    for (a, b) in [(c8, c16), (l8, l16)] {
        let ratio = a / b;
        assert!((3.0..5.0).contains(&ratio), "convergence ratio {ratio}");
    }
}

#[test]
fn axially_compressed_cantilever_becomes_unstable_beyond_euler_load() {
    // reference: P_cr = π²EI/(4L²); 10 % above it the lowest eigenvalue of
    // the loaded linearisation is negative (reported as instability), 10 %
    // below it is positive.
    let (l, ei) = (1.0, 1.0);
    let pcr = std::f64::consts::PI.powi(2) * ei / (4.0 * l * l);
    for (f, stable) in [(0.9, true), (1.1, false)] {
        let mut b = MechanismBuilder::new();
        let mut prev = b.node("root", 0.0, 0.0, 0.0);
        b.fix(prev, true, true, true);
        let mut props = BeamProps::new(1e6, ei, 1.0);
        props.rho_i = 1e-4;
        for k in 1..=8 {
            let nd = b.node(&format!("n{k}"), l * k as f64 / 8.0, 0.0, 0.0);
            b.beam(
                &format!("b{k}"),
                prev,
                nd,
                props,
                [DefClass::Flexible, DefClass::Flexible, DefClass::Flexible],
            );
            prev = nd;
        }
        b.load(prev, -f * pcr, 0.0, 0.0);
        let mech = b.build().unwrap();
        let sol = solve_static(&mech, 0.0, &[], StaticOptions::default()).unwrap();
        let z = vec![0.0; mech.n_dofs()];
        let modes = flexplant::engine::modes::modes_at(&mech, &sol.q, &z, &z, 0.0, &[]).unwrap();
        let first = modes.frequency(0);
        println!("P = {f} P_cr: {first:?}");
        assert_eq!(matches!(first, Frequency::Stable(_)), stable, "{first:?}");
    }
}

#[test]
fn free_undamped_flexible_pendulum_conserves_energy() {
    for mass in [MassModel::Consistent, MassModel::Cubic] {
        pendulum_energy(mass);
    }
}

/// Hinge joint (no actuator torque) at the top, three flexible beams and a
/// tip mass, horizontal under gravity; `extra`: with fully fixed spatial
/// point nodes before and between the planar ones (they shift every planar
/// coordinate address).
fn flexible_pendulum(mass: MassModel, extra: bool) -> Mechanism {
    let mut b = MechanismBuilder::new();
    if extra {
        let a = b.point_node("anchor", [0.3, -0.2, 0.7]);
        b.fix_coords(a, &[true; 3]);
    }
    let top = b.node("top", 0.0, 0.0, 0.0);
    b.fix(top, true, true, true);
    let n0 = b.node("n0", 0.0, 0.0, 0.0);
    if extra {
        let a = b.point_node("marker", [0.1, 0.1, 0.1]);
        b.fix_coords(a, &[true; 3]);
    }
    b.hinge("pivot", top, n0, DefClass::Joint { actuator: None });
    let mut props = BeamProps::new(5e4, 40.0, 1.0);
    props.rho_i = 1e-4;
    let mut prev = n0;
    for k in 1..=3 {
        let nd = b.node(&format!("n{k}"), k as f64 / 3.0, 0.0, 0.0);
        b.beam(
            &format!("b{k}"),
            prev,
            nd,
            props,
            [DefClass::Flexible, DefClass::Flexible, DefClass::Flexible],
        );
        prev = nd;
    }
    b.point_mass(prev, 0.2, 0.0);
    b.gravity([0.0, -9.81]);
    b.mass_model(mass);
    b.output("tip", prev);
    b.build().unwrap()
}

fn pendulum_energy(mass: MassModel) {
    // released horizontally under gravity; trapezoidal rule (ρ∞ = 1).
    let mech = Arc::new(flexible_pendulum(mass, false));
    let mut sim = Simulator::new(
        mech.clone(),
        GenAlphaParams::trapezoidal(),
        NewtonOptions::default(),
        0.0,
    )
    .unwrap();
    let (t0, v0) = sim.energy();
    let e0 = t0 + v0;
    // rigid-pendulum period estimate (large amplitude): ~2 s; run 10 periods
    let h = 1e-3;
    let mut tmax = 0.0f64;
    let mut drift = 0.0f64;
    let mut crossings = 0;
    let mut last_angle = 0.0;
    for _ in 0..22000 {
        sim.step(h).unwrap();
        let (t, v) = sim.energy();
        tmax = tmax.max(t);
        drift = drift.max((t + v - e0).abs());
        let angle = sim.state().q[0];
        let mean = -std::f64::consts::FRAC_PI_2;
        if (last_angle - mean) * (angle - mean) < 0.0 {
            crossings += 1;
        }
        last_angle = angle;
    }
    let periods = crossings as f64 / 2.0;
    let rel = drift / tmax;
    let st = sim.stats();
    println!(
        "{mass:?}: periods {periods}, max kinetic {tmax:.4} J, relative drift {rel:.2e}, stats {st:?}"
    );
    assert!(periods >= 10.0, "only {periods} periods");
    assert!(rel < 1e-4, "relative energy drift {rel}");
}

/// (q, tip x, tip y) every 50 steps of a 0.5 s free swing.
fn swing(mech: Mechanism) -> Vec<(Vec<f64>, f64, f64)> {
    let mech = Arc::new(mech);
    let tip = mech.node_position(mech.outputs()[0].node);
    let mut sim = Simulator::new(
        mech.clone(),
        GenAlphaParams::from_rho_inf(0.9).unwrap(),
        NewtonOptions::default(),
        0.0,
    )
    .unwrap();
    let mut out = Vec::new();
    for k in 1..=500 {
        sim.step(1e-3).unwrap();
        if k % 50 == 0 {
            let st = sim.state();
            let (x, y) = (st.x[tip[0].unwrap()], st.x[tip[1].unwrap()]);
            out.push((st.q.clone(), x, y));
        }
    }
    out
}

#[test]
fn spatial_point_nodes_shift_addresses_without_changing_a_planar_swing() {
    for mass in [MassModel::Consistent, MassModel::Cubic] {
        let (a, b) = (
            flexible_pendulum(mass, false),
            flexible_pendulum(mass, true),
        );
        assert_eq!(b.n_coords(), a.n_coords() + 6);
        assert_eq!(b.n_free(), a.n_free());
        let (ra, rb) = (swing(a), swing(b));
        // the swing moves (not a trivially equal rest state) ...
        assert!((ra.last().unwrap().0[0]).abs() > 0.1);
        // ... and the same arithmetic runs on shifted addresses
        assert_eq!(ra, rb, "{mass:?}");
    }
}

// The Newton stopping rule of the nonlinear generalised-α step: the error it
// accepts must not grow as the step shrinks. The Newton error of a run is
// isolated by running the same step size twice, with the default options
// and with the iteration converged to near round-off, and comparing the
// two; the integrator's own (O(h²)) error at h comes from the converged
// runs at h and h/10 (Richardson: e(h) ≈ |x_h − x_{h/10}| · 100/99). The
// case: the flexible pendulum released horizontally, 0.5 s.

/// Run length [s] and samples of the tip position of the Newton-error runs.
const T_END: f64 = 0.5;
const SAMPLES: usize = 50;

/// Newton converged to near round-off: every acceleration increment
/// ≤ 4e-11 (1 + |q|) [m/s² or rad/s²].
fn converged() -> NewtonOptions {
    NewtonOptions {
        atol: 1e-11,
        rtol: 1e-11,
        time_scale: 1.0,
        ..NewtonOptions::default()
    }
}

/// Tip positions (x, y) [m] at SAMPLES equidistant times and the Newton
/// iterations per step of a run with step h [s].
fn newton_swing(h: f64, opts: NewtonOptions) -> (Vec<[f64; 2]>, f64) {
    let mech = Arc::new(flexible_pendulum(MassModel::Consistent, false));
    let tip = mech.node_position(mech.outputs()[0].node);
    let params = GenAlphaParams::from_rho_inf(0.9).unwrap();
    let mut sim = Simulator::new(mech.clone(), params, opts, 0.0).unwrap();
    let steps = (T_END / h).round() as usize;
    let every = steps / SAMPLES;
    let mut out = Vec::with_capacity(SAMPLES);
    for k in 1..=steps {
        sim.step(h).unwrap();
        if k % every == 0 {
            let st = sim.state();
            out.push([st.x[tip[0].unwrap()], st.x[tip[1].unwrap()]]);
        }
    }
    let s = sim.stats();
    (out, s.newton_iterations as f64 / s.steps as f64)
}

fn max_diff(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

/// The Newton error of the default options stays below a tenth of the
/// integrator's own error at the smallest step, 1e-5 s, at every step from
/// 1e-3 to 1e-5 s: it is bounded independently of h (a bound on the
/// increment of q alone lets it grow as 1/h², measured 1.0e-10, 7.8e-9 and
/// 1.0e-8 m at 1e-3, 1e-4 and 1e-5 s, above that integrator error).
#[test]
fn newton_error_does_not_grow_as_the_step_shrinks() {
    let hs = [1e-3, 1e-4, 1e-5];
    let mut newton = Vec::new();
    let mut exact = Vec::new();
    for &h in &hs {
        let (d, it) = newton_swing(h, NewtonOptions::default());
        let (x, it_x) = newton_swing(h, converged());
        let e = max_diff(&d, &x);
        println!(
            "h = {h:.0e} s: Newton error {e:.2e} m (default, {it:.2} iterations/step; \
             converged {it_x:.2})"
        );
        newton.push(e);
        exact.push(x);
    }
    // the integrator's own error at 1e-4 s (Richardson from 1e-5 s) and,
    // O(h²), at 1e-5 s
    let own = max_diff(&exact[1], &exact[2]) * 100.0 / 99.0;
    let own_fine = own / 100.0;
    println!("integrator error: h = 1e-4 s {own:.2e} m, 1e-5 s ≈ {own_fine:.2e} m");
    for (h, e) in hs.iter().zip(&newton) {
        assert!(
            *e <= 0.1 * own_fine,
            "h = {h:.0e} s: Newton error {e:.2e} m above a tenth of the integrator's \
             own error at 1e-5 s, {own_fine:.2e} m"
        );
    }
}
