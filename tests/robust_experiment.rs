//! The mechanism FMU outside its default experiment (issue 13 items 1, 2):
//! the experiment of fmi2SetupExperiment (start, stop or none) is what is
//! built for, any start time inside the trajectory's domain initialises, the
//! tables stop growing once the nominal motion is at rest, and sizes that
//! would drive an unbounded allocation (a tiny grid, a huge horizon) are
//! refused promptly with a message.

use std::time::{Duration, Instant};

use flexplant::mechanism::{Fidelity, MechanismInstance, MechanismModel};
use flexplant::plant::{NoLog, PlantInstance, PlantModel};
use flexplant::scene::Scene;

fn model(example: &str, edit: &dyn Fn(String) -> String) -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(example)
        .join("scene.toml");
    let mut s = Scene::load(&path).expect("scene");
    s.text = edit(s.text);
    MechanismModel::from_scene(&s).expect("model")
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// Start values with `fidelity` and extra parameters.
fn values(m: &MechanismModel, fidelity: Fidelity, params: &[(&str, f64)]) -> Vec<f64> {
    let mut v = m.start_values();
    v[vr(m, "fidelity")] = fidelity.item();
    for (k, x) in params {
        v[vr(m, k)] = *x;
    }
    v
}

fn same(x: String) -> String {
    x
}

/// The spin-up hub angle e0(t) [rad] (Ω = 6 rad/s, T = 15 s), independent
/// of the engine's trajectory code.
fn spinup(t: f64) -> f64 {
    let (w, tt) = (6.0, 15.0);
    if t <= tt {
        let k = 2.0 * std::f64::consts::PI / tt;
        w / tt * (0.5 * t * t + ((k * t).cos() - 1.0) / (k * k))
    } else {
        w * (t - 0.5 * tt)
    }
}

#[test]
fn one_link_initialises_at_every_start_time_of_its_default_experiment_on_the_nominal_motion() {
    // 10 m beam on the hub: at rest on the nominal motion the tip is at
    // 10 (cos e0, sin e0) m; Newton from the initial configuration fails
    // from about 15 s on (45 rad of hub rotation), continuation does not
    let m = model("one_link", &same);
    let (px, py) = (vr(&m, "tip.x"), vr(&m, "tip.y"));
    for k in 0..=30 {
        let t0 = k as f64;
        let fidelities: &[Fidelity] = if k % 5 == 0 {
            &[Fidelity::Perturbation, Fidelity::Nonlinear]
        } else {
            &[Fidelity::Perturbation]
        };
        for &f in fidelities {
            let mut v = values(&m, f, &[]);
            let mut inst = m.instantiate();
            inst.set_experiment(t0, Some(30.0_f64.max(t0 + 0.1)));
            inst.initialize(t0, &mut v)
                .unwrap_or_else(|e| panic!("{f:?} at t0 = {t0} s: {e}"));
            let e0 = spinup(t0);
            let (x, y) = (10.0 * e0.cos(), 10.0 * e0.sin());
            assert!(
                (v[px] - x).abs() < 1e-6 && (v[py] - y).abs() < 1e-6,
                "{f:?} t0 = {t0} s: tip ({}, {}) m, nominal ({x}, {y}) m",
                v[px],
                v[py]
            );
            inst.do_step(t0, 0.01, &mut v, &mut NoLog)
                .unwrap_or_else(|e| panic!("{f:?} first step at t0 = {t0} s: {e:?}"));
        }
    }
}

#[test]
fn ami_steps_past_the_default_stop_time_when_the_experiment_is_longer_or_open() {
    // two-link: default experiment [0, 1.5] s, the motion rests from 1 s on
    let m = model("two_link_planar", &same);
    for stop in [Some(3.0), None] {
        let mut v = values(&m, Fidelity::Ami, &[]);
        let mut inst = m.instantiate();
        inst.set_experiment(0.0, stop);
        inst.initialize(0.0, &mut v).expect("initialize");
        let h = 0.01;
        for k in 0..300 {
            inst.do_step(k as f64 * h, h, &mut v, &mut NoLog)
                .unwrap_or_else(|e| panic!("stop {stop:?}: step at {} s: {e:?}", k as f64 * h));
        }
    }
    // one-link: the spin-up never rests; a later stop time is built for,
    // beyond an open-ended experiment's default stop the reason is given
    let m = model("one_link", &same);
    let mut v = values(&m, Fidelity::Ami, &[]);
    let mut inst = m.instantiate();
    inst.set_experiment(0.0, Some(32.0));
    inst.initialize(0.0, &mut v).expect("initialize");
    for k in 0..32 {
        inst.do_step(k as f64, 1.0, &mut v, &mut NoLog)
            .unwrap_or_else(|e| panic!("stop 32 s: step at {k} s: {e:?}"));
    }
    let mut inst = m.instantiate();
    inst.set_experiment(0.0, None);
    inst.initialize(0.0, &mut v).expect("initialize");
    for k in 0..30 {
        inst.do_step(k as f64, 1.0, &mut v, &mut NoLog)
            .expect("within the default experiment");
    }
    match inst.do_step(30.0, 1.0, &mut v, &mut NoLog) {
        Err(flexplant::plant::StepError::Input(m)) => {
            assert!(m.contains("stopTime"), "{m}")
        }
        other => panic!("expected the reason beyond the tables, got {other:?}"),
    }
}

/// Run `inst` with communication step h to each time of `marks`, returning
/// the stored points at each.
fn stored_along(
    inst: &mut MechanismInstance,
    v: &mut [f64],
    h: f64,
    marks: &[f64],
) -> Vec<(usize, usize)> {
    let mut t = 0.0;
    let mut out = Vec::new();
    for &mark in marks {
        while t < mark - 1e-9 {
            inst.do_step(t, h, v, &mut NoLog)
                .unwrap_or_else(|e| panic!("step at {t} s: {e:?}"));
            t += h;
        }
        out.push(inst.stored_points());
    }
    out
}

#[test]
fn a_long_run_past_the_end_of_the_motion_stores_nothing_more() {
    // two-link: the trapezoid motions end at 1 s; grid 5 ms
    let m = model("two_link_planar", &same);
    for (f, h, marks) in [
        (Fidelity::Perturbation, 0.002, vec![1.2, 2.0, 20.0]),
        (Fidelity::Nonlinear, 0.002, vec![1.2, 2.0, 3.0]),
    ] {
        let mut v = values(&m, f, &[("maxStep", h)]);
        let mut inst = m.new_instance();
        inst.set_experiment(0.0, None);
        inst.initialize(0.0, &mut v).expect("initialize");
        let stored = stored_along(&mut inst, &mut v, h, &marks);
        // the tables hold up to two grid points past the rest at 1 s
        assert!(
            stored[0].0 <= 203 && stored[0].0 >= 201,
            "{f:?}: {stored:?}"
        );
        assert!(
            stored.iter().all(|s| *s == stored[0]),
            "{f:?}: stored points grow: {stored:?}"
        );
        assert!(stored[0].1 <= stored[0].0, "{f:?}: {stored:?}");
    }
}

#[test]
fn a_tiny_grid_or_a_huge_horizon_is_refused_promptly_at_initialisation() {
    let m = model("two_link_planar", &same);
    for grid in [1e-9, 1e-300] {
        for f in [Fidelity::Perturbation, Fidelity::Nonlinear, Fidelity::Ami] {
            let mut v = values(&m, f, &[("grid", grid)]);
            let mut inst = m.instantiate();
            inst.set_experiment(0.0, Some(1.5));
            let start = Instant::now();
            let e = inst.initialize(0.0, &mut v).expect_err("refused");
            assert!(
                start.elapsed() < Duration::from_secs(5),
                "{:?}",
                start.elapsed()
            );
            assert!(
                e.message.contains("grid points") && e.message.contains("limit"),
                "{e}"
            );
        }
    }
    // the spin-up never rests: t_end = 1e6 s on a 0.05 s grid is 2e7 points
    let m = model("one_link", &|t| t.replace("t_end = 30.0", "t_end = 1e6"));
    let mut v = values(&m, Fidelity::Perturbation, &[]);
    let mut inst = m.instantiate();
    inst.set_experiment(0.0, Some(1e6));
    let start = Instant::now();
    let e = inst.initialize(0.0, &mut v).expect_err("refused");
    assert!(start.elapsed() < Duration::from_secs(5));
    assert!(e.message.contains("limit"), "{e}");
    // the two-link motion rests after 1 s: a 1e6 s experiment is fine
    let m = model("two_link_planar", &|t| {
        t.replace("t_end = 1.5 ", "t_end = 1e6 ")
    });
    let mut v = values(&m, Fidelity::Ami, &[]);
    let mut inst = m.new_instance();
    inst.set_experiment(0.0, Some(1e6));
    inst.initialize(0.0, &mut v)
        .expect("a resting motion needs tables to its rest only");
    assert!(inst.stored_points().0 < 300, "{:?}", inst.stored_points());
    inst.do_step(0.0, 0.5, &mut v, &mut NoLog).expect("step");
}
