//! The Newton stopping rule of the nonlinear generalised-α step
//! (`flexplant::engine::integrate`): the error it accepts must not grow as
//! the step shrinks. The Newton error of a run is isolated by running the
//! same step size twice, with the default options and with the iteration
//! converged to round-off, and comparing the two; the integrator's own
//! (O(h²)) error at h comes from the converged runs at h and h/10
//! (Richardson: e(h) ≈ |x_h − x_{h/10}| · 100/99).
//!
//! The case: a flexible pendulum (hinge, three flexible beams with axial,
//! bending and a tip mass) released horizontally under gravity, 0.5 s.

use std::sync::Arc;

use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::model::{BeamProps, DefClass, Mechanism, MechanismBuilder};
use flexplant::integrator::GenAlphaParams;

/// Run length [s] and samples of the tip position.
const T_END: f64 = 0.5;
const SAMPLES: usize = 50;

fn pendulum() -> Mechanism {
    let mut b = MechanismBuilder::new();
    let top = b.node("top", 0.0, 0.0, 0.0);
    b.fix(top, true, true, true);
    let n0 = b.node("n0", 0.0, 0.0, 0.0);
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
    b.output("tip", prev);
    b.build().unwrap()
}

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
fn swing(h: f64, opts: NewtonOptions) -> (Vec<[f64; 2]>, f64) {
    let mech = Arc::new(pendulum());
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
        let (d, it) = swing(h, NewtonOptions::default());
        let (x, it_x) = swing(h, converged());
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
