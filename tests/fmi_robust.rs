//! Regression tests of issue 13 (items 3-9) and issue 11 ("divergence is
//! reported, never returned as numbers"), driven through the built
//! `libflexplant.so` (`fmi_support`): the LTV oscillator of
//! [`fmi_support::LTV_SCENE`] and the shortened one_link spin-up beam
//! ([`fmi_support::one_link_scene`]) in every fidelity.

mod fmi_support;
use fmi_support::*;

use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn ltv() -> &'static Unzipped {
    static U: OnceLock<Unzipped> = OnceLock::new();
    U.get_or_init(|| {
        let d = scratch("robust").join("ltv");
        let src = d.join("src");
        std::fs::create_dir_all(&src).unwrap();
        write_osc_npz(&src.join("osc.npz"));
        Unzipped::write(&d, LTV_SCENE, &[("osc.npz".into(), src.join("osc.npz"))])
    })
}

/// The one_link beam with its EI replaced by `ei` [N m²] (None: as in the
/// example).
fn one_link_with(ei: Option<&str>) -> Unzipped {
    let mut scene = one_link_scene();
    let tag = match ei {
        Some(e) => {
            let from = "EI = 1.4e4 ";
            assert_eq!(scene.matches(from).count(), 1);
            scene = scene.replace(from, &format!("EI = {e} "));
            format!("one_link_ei_{e}")
        }
        None => "one_link".to_string(),
    };
    Unzipped::write(&scratch("robust").join(tag), &scene, &[])
}

fn one_link() -> &'static Unzipped {
    static U: OnceLock<Unzipped> = OnceLock::new();
    U.get_or_init(|| one_link_with(None))
}

/// The mechanism fidelities (enumeration items) by name.
const FIDELITIES: [(&str, i32); 3] = [("nonlinear", 1), ("perturbation", 2), ("ami", 3)];

/// Step the mechanism `k` steps of 0.01 s from 0 (each must succeed).
fn steps(f: &Fmu, k0: usize, k1: usize) {
    for k in k0..k1 {
        assert_eq!(f.step(k as f64 * 0.01, 0.01), OK, "step {k}: {}", f.last());
    }
}

#[test]
fn a_diverged_step_reaches_the_logger_with_logging_off_naming_time_variable_and_value() {
    for (name, fid) in FIDELITIES {
        let f = Fmu::started(one_link(), false, &[], &[("fidelity", fid)], Some(1.0));
        steps(&f, 0, 10);
        // a bound far below the beam's response: the next step is refused
        assert_eq!(f.set("maxDeviation", 1e-9), OK, "{name}: {}", f.last());
        assert_eq!(f.set("sigma[2]", 50.0), OK);
        assert_eq!(f.step(0.1, 0.01), DISCARD, "{name}");
        let lines = f.lines.lock().unwrap().clone();
        let discard: Vec<_> = lines.iter().filter(|l| l.0 == DISCARD).collect();
        assert_eq!(discard.len(), 1, "{name}: {lines:?}");
        let (_, cat, msg) = discard[0];
        assert_eq!(cat, "logStatusDiscard");
        assert!(
            msg.starts_with("fmi2DoStep: the plant diverged")
                && msg.contains("t = ")
                && msg.contains("maxDeviation = 0.000000001")
                && msg.contains("exceeds the bound"),
            "{name}: {msg}"
        );
        // only the discard: with logging off nothing else is passed on
        assert_eq!(lines.len(), 1, "{name}: {lines:?}");
        assert_eq!(f.last_successful_time(), 0.1, "{name}");
        let mut term = 0;
        assert_eq!(
            unsafe { (api().fmi2GetBooleanStatus)(f.c, 3, &mut term) },
            OK
        );
        assert_eq!(term, 1, "{name}: terminated");
    }
}

#[test]
fn max_deviation_must_be_a_positive_factor_and_is_refused_by_set_real() {
    for bad in [0.0, -1.0] {
        let f = Fmu::started(one_link(), false, &[], &[], Some(1.0));
        assert_eq!(f.set("maxDeviation", bad), ERROR);
        assert!(f.last().contains("maxDeviation"), "{}", f.last());
    }
}

#[test]
fn outputs_at_the_last_successful_time_after_a_discard_are_those_returned_there() {
    // a bending moment far beyond the validity bound, set at t = 0.1 s: every
    // fidelity rejects the step back to t = 0.1 s (AMI with the
    // mode-acceleration output, the example's default)
    for (name, fid) in FIDELITIES {
        let f = Fmu::started(one_link(), false, &[], &[("fidelity", fid)], Some(1.0));
        assert_eq!(f.set("sigma[2]", 50.0), OK);
        steps(&f, 0, 10);
        let at = f.outputs();
        assert_eq!(f.set("sigma[2]", 1e9), OK);
        assert_eq!(f.step(0.1, 0.01), DISCARD, "{name}: {}", f.last());
        let t = f.last_successful_time();
        assert!((0.1..=0.11).contains(&t), "{name}: {t}");
        if t == 0.1 {
            assert_eq!(f.outputs(), at, "{name}: outputs at t = 0.1 s");
        }
        for y in f.outputs() {
            assert!(f64::from_bits(y).is_finite(), "{name}");
        }
    }
}

#[test]
fn an_ltv_state_restored_into_another_instance_continues_with_the_saved_rho_inf() {
    let u = ltv();
    let a = Fmu::started(u, false, &[("rhoInf", 0.5)], &[], Some(10.0));
    assert_eq!(a.set("force", 0.5), OK);
    for k in 0..30 {
        assert_eq!(a.step(k as f64 * 0.01, 0.01), OK);
    }
    let bytes = a.serialise();
    for k in 30..60 {
        assert_eq!(a.step(k as f64 * 0.01, 0.01), OK);
    }
    let b = Fmu::started(u, false, &[], &[], Some(10.0));
    assert_eq!(b.restore(&bytes), OK, "{}", b.last());
    for k in 30..60 {
        assert_eq!(b.step(k as f64 * 0.01, 0.01), OK);
    }
    assert_eq!(b.outputs(), a.outputs());
    assert_eq!(b.real("rhoInf"), 0.5);
}

/// The fields of a serialised state (layout of `src/fmi/state.rs`, version
/// 1), located independently of the library.
struct Layout {
    code: usize,
    times: usize,
    values: usize,
    n_values: usize,
    plant: usize,
    n_plant: usize,
}

fn layout(b: &[u8]) -> Layout {
    let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap()) as usize;
    let glen = u32::from_le_bytes(b[20..24].try_into().unwrap()) as usize;
    let code = 24 + glen;
    let times = code + 3;
    let n_values = u64_at(times + 32);
    let values = times + 40;
    let n_plant = u64_at(values + 8 * n_values);
    Layout {
        code,
        times,
        values,
        n_values,
        plant: values + 8 * n_values + 8,
        n_plant,
    }
}

/// `b` with the f64 at byte `at` replaced by `x` and the checksum recomputed.
fn with_f64(b: &[u8], at: usize, x: f64) -> Vec<u8> {
    let mut c = b.to_vec();
    c[at..at + 8].copy_from_slice(&x.to_le_bytes());
    resum(c)
}

fn resum(mut c: Vec<u8>) -> Vec<u8> {
    let n = c.len() - 8;
    let sum = model_description::fnv1a_128(&c[..n]) as u64;
    c[n..].copy_from_slice(&sum.to_le_bytes());
    c
}

fn refused_quickly(f: &Fmu, bytes: &[u8], what: &str, expect: &str) {
    let t = Instant::now();
    assert_eq!(f.restore(bytes), ERROR, "{what}");
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "{what}: {:?}",
        t.elapsed()
    );
    assert!(f.last().contains(expect), "{what}: {}", f.last());
}

#[test]
fn deserialised_states_get_the_range_checks_of_parameters_and_inputs() {
    // LTV: plant state [tag, n, t, q, qd, qdd, a, rhoInf]
    let u = ltv();
    let src = Fmu::started(u, false, &[], &[], Some(10.0));
    assert_eq!(src.step(0.0, 0.01), OK);
    let good = src.serialise();
    let l = layout(&good);
    assert_eq!(l.n_values, u.desc.variables.len());
    assert_eq!(l.n_plant, 4 + 4);
    let f = Fmu::started(u, false, &[], &[], Some(10.0));
    assert_eq!(f.restore(&good), OK, "the untouched state: {}", f.last());
    for (code, name) in [
        (0u8, "StartAndEnd"),
        (4, "StepInProgress"),
        (6, "StepCanceled"),
        (9, "Fatal"),
    ] {
        let mut c = good.clone();
        c[l.code] = code;
        refused_quickly(&f, &resum(c), name, "never saves");
    }
    for (k, name) in ["time", "startTime", "stopTime", "lastSuccessfulTime"]
        .iter()
        .enumerate()
    {
        for x in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
            let c = with_f64(&good, l.times + 8 * k, x);
            refused_quickly(&f, &c, name, "not finite");
        }
    }
    let vr_max_step = u.vr("maxStep") as usize;
    let vr_rho = u.vr("rhoInf") as usize;
    let vr_force = u.vr("force") as usize;
    for (vr, x, expect) in [
        (vr_max_step, -1.0, "maxStep = -1 refused"),
        (vr_max_step, 0.0, "maxStep = 0 refused"),
        (vr_rho, 2.0, "rhoInf = 2 refused"),
        (vr_force, f64::NAN, "force must be finite"),
    ] {
        let c = with_f64(&good, l.values + 8 * vr, x);
        refused_quickly(&f, &c, expect, expect);
    }
    // NaN and inf in the plant's own state (q, then t)
    for (k, x) in [(3, f64::NAN), (2, f64::INFINITY), (7, 7.0)] {
        let c = with_f64(&good, l.plant + 8 * k, x);
        let expect = if x.is_finite() {
            "rhoInf"
        } else {
            "non-finite"
        };
        refused_quickly(&f, &c, &format!("plant[{k}] = {x}"), expect);
    }

    // mechanism (perturbation): a crafted grid of 1e-9 s in the values and
    // the plant state ([tag, fidelity, stiffening, excitation, rhoInf, grid,
    // t0, table end, ...]) would ask for 1e9 grid points
    let m = one_link();
    let src = Fmu::started(m, false, &[], &[("fidelity", 2)], Some(1.0));
    assert_eq!(src.step(0.0, 0.01), OK);
    let good = src.serialise();
    let l = layout(&good);
    let f = Fmu::started(m, false, &[], &[("fidelity", 2)], Some(1.0));
    let c = with_f64(&good, l.values + 8 * m.vr("grid") as usize, 1e-9);
    let c = with_f64(&c, l.plant + 8 * 5, 1e-9);
    refused_quickly(&f, &c, "grid 1e-9", "grid points");
    for (k, x) in [(6, f64::NEG_INFINITY), (7, f64::INFINITY)] {
        let c = with_f64(&good, l.plant + 8 * k, x);
        refused_quickly(&f, &c, &format!("plant[{k}] = {x}"), "non-finite");
    }
    assert_eq!(f.restore(&good), OK, "{}", f.last());
}

#[test]
fn a_zero_length_step_is_a_no_op_with_ok_in_every_fidelity() {
    for (name, fid) in FIDELITIES {
        let f = Fmu::started(one_link(), false, &[], &[("fidelity", fid)], Some(1.0));
        steps(&f, 0, 50);
        let at = f.outputs();
        assert_eq!(0.5 + 5e-17, 0.5);
        assert_eq!(f.step(0.5, 5e-17), OK, "{name}: {}", f.last());
        assert_eq!(f.outputs(), at, "{name}");
        assert_eq!(f.step(0.5, 0.01), OK, "{name}: {}", f.last());
    }
    let f = Fmu::started(ltv(), false, &[], &[], Some(10.0));
    assert_eq!(f.step(0.0, 0.01), OK);
    assert_eq!(f.step(0.01, 1e-20), OK);
}

#[test]
fn the_work_of_one_do_step_is_bounded_and_refused_quickly_with_the_limit() {
    let u = ltv();
    // maxStep far below the communication step: 1e7 sub-steps
    let f = Fmu::started(u, false, &[], &[], Some(10.0));
    assert_eq!(f.set("maxStep", 1e-9), OK);
    let t = Instant::now();
    assert_eq!(f.step(0.0, 0.01), ERROR);
    assert!(t.elapsed() < Duration::from_secs(1));
    assert!(
        f.last()
            .contains("more than the limit of 100000 sub-steps per fmi2DoStep"),
        "{}",
        f.last()
    );
    // a long communication step without a stop time
    let f = Fmu::started(u, false, &[], &[], None);
    let t = Instant::now();
    assert_eq!(f.step(0.0, 1000.0), ERROR);
    assert!(t.elapsed() < Duration::from_secs(1));
    assert!(f.last().contains("h = 1000 s needs"), "{}", f.last());
    // the same on the mechanism (nonlinear: the most expensive sub-steps)
    let f = Fmu::started(one_link(), false, &[], &[("fidelity", 1)], None);
    assert_eq!(f.set("maxStep", 1e-9), OK);
    let t = Instant::now();
    assert_eq!(f.step(0.0, 0.001), ERROR);
    assert!(t.elapsed() < Duration::from_secs(1));
    assert!(f.last().contains("limit of 100000"), "{}", f.last());
}

#[test]
fn a_non_positive_max_step_is_refused_by_set_real_itself() {
    for u in [ltv(), one_link()] {
        for bad in [0.0, -1e-3] {
            let f = Fmu::started(u, false, &[], &[], Some(1.0));
            assert_eq!(f.set("maxStep", bad), ERROR);
            assert!(
                f.last()
                    .contains(&format!("fmi2SetReal: maxStep = {bad} refused")),
                "{}",
                f.last()
            );
        }
        // also in Instantiated
        let f = Fmu::new(u, false);
        assert_eq!(f.set("maxStep", 0.0), ERROR);
    }
}

#[test]
fn scenes_differing_in_physics_have_different_guids_and_refuse_each_others_states() {
    let a = one_link();
    let b = one_link_with(Some("30.0"));
    assert_ne!(a.guid, b.guid);
    let fa = Fmu::started(a, false, &[], &[("fidelity", 2)], Some(1.0));
    assert_eq!(fa.step(0.0, 0.01), OK);
    let bytes = fa.serialise();
    let fb = Fmu::started(&b, false, &[], &[("fidelity", 2)], Some(1.0));
    assert_eq!(fb.restore(&bytes), ERROR);
    assert!(
        fb.last().contains("the state belongs to a model with GUID"),
        "{}",
        fb.last()
    );
    // and the data file of an LTV plant counts too
    let d = scratch("robust").join("ltv_other_data");
    let src = d.join("src");
    std::fs::create_dir_all(&src).unwrap();
    write_osc_npz_with(&src.join("osc9.npz"), 9.0);
    let other = Unzipped::write(&d, LTV_SCENE, &[("osc.npz".into(), src.join("osc9.npz"))]);
    assert_ne!(other.guid, ltv().guid);
}

#[test]
fn newton_tolerance_outside_zero_to_one_percent_is_refused_with_fmi2_error_naming_it() {
    let m = one_link();
    for bad in [0.0, -1e-9, 0.011, 1.0, f64::NAN, f64::INFINITY] {
        // before initialisation (Instantiated) and between steps (tunable)
        let f = Fmu::new(m, false);
        assert_eq!(f.set("newtonTolerance", bad), ERROR, "{bad}");
        assert!(f.last().contains("newtonTolerance"), "{bad}: {}", f.last());
        let f = Fmu::started(m, false, &[], &[("fidelity", 1)], Some(1.0));
        steps(&f, 0, 2);
        assert_eq!(f.set("newtonTolerance", bad), ERROR, "{bad}");
        assert!(f.last().contains("newtonTolerance"), "{bad}: {}", f.last());
    }
    // the bounds themselves are admissible
    for good in [1e-2, 1e-15] {
        let f = Fmu::started(
            m,
            false,
            &[("newtonTolerance", good)],
            &[("fidelity", 1)],
            Some(1.0),
        );
        steps(&f, 0, 2);
    }
    // a deserialised state with an out-of-range value gets the same check
    let src = Fmu::started(m, false, &[], &[("fidelity", 1)], Some(1.0));
    steps(&src, 0, 1);
    let good = src.serialise();
    let l = layout(&good);
    let f = Fmu::started(m, false, &[], &[("fidelity", 1)], Some(1.0));
    let c = with_f64(&good, l.values + 8 * m.vr("newtonTolerance") as usize, 0.5);
    refused_quickly(&f, &c, "newtonTolerance 0.5", "newtonTolerance");
    assert_eq!(f.restore(&good), OK, "{}", f.last());
}

#[test]
fn a_saved_state_continues_with_its_newton_tolerance_bit_exactly_in_another_instance() {
    let m = one_link();
    let a = Fmu::started(m, false, &[], &[("fidelity", 1)], Some(1.0));
    steps(&a, 0, 5);
    // tunable: changed between steps
    assert_eq!(a.set("newtonTolerance", 1e-4), OK, "{}", a.last());
    assert_eq!(a.set("sigma[2]", 50.0), OK);
    steps(&a, 5, 10);
    let saved = a.serialise();
    steps(&a, 10, 20);
    let want = a.outputs();
    // another instance at the default 1e-9 takes the saved 1e-4 with the state
    let b = Fmu::started(m, false, &[], &[("fidelity", 1)], Some(1.0));
    steps(&b, 0, 3);
    assert_eq!(b.restore(&saved), OK, "{}", b.last());
    assert_eq!(b.real("newtonTolerance"), 1e-4);
    steps(&b, 10, 20);
    assert_eq!(b.outputs(), want, "continued with the saved tolerance");
    // the tolerance matters: the same state stepped at 1e-9 goes elsewhere
    assert_eq!(b.restore(&saved), OK, "{}", b.last());
    assert_eq!(b.set("newtonTolerance", 1e-9), OK);
    steps(&b, 10, 20);
    assert_ne!(b.outputs(), want, "1e-9 from the same state");
}
