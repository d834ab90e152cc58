//! The two-link arm's sampled closed loop (examples/two_link_planar: decoupled
//! PID at 1 ms, zero-order hold, no Kp in the plant, so the joints stay
//! physical) through the plant interface of the mechanism FMU, for every
//! fidelity with one controller ([`flexplant::control::DecoupledPid`]):
//! the AMI with the mode-acceleration correction (n modes + the static
//! correction of the joint coupling) stays stable from one mode on and within
//! the perturbation-vs-nonlinear difference (slide 20); a loop that does
//! diverge around a truncated model is stopped with a message.

use flexplant::control::{DecoupledPid, PidGains};
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel, StepError};
use flexplant::scene::Scene;

const H: f64 = 1e-3;
const T_END: f64 = 1.5;

fn model() -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two_link_planar/scene.toml");
    MechanismModel::from_scene(&Scene::load(&path).expect("scene")).expect("model")
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// δe [rad] and the tip deviation (tip.dx, tip.dy) [m] at the communication
/// points, and the step error that stopped the run (if any).
struct Run {
    de: Vec<[f64; 2]>,
    tip: Vec<[f64; 2]>,
    stopped: Option<StepError>,
}

fn closed_loop(m: &MechanismModel, params: &[(&str, f64)]) -> Run {
    let mut values = m.start_values();
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
    let de_i = [vr(m, "de[1]"), vr(m, "de[2]")];
    let du_i = [vr(m, "du[1]"), vr(m, "du[2]")];
    let tip_i = [vr(m, "tip.dx"), vr(m, "tip.dy")];
    let mee_i = ["Mee[1,1]", "Mee[1,2]", "Mee[2,1]", "Mee[2,2]"].map(|n| vr(m, n));
    let mut pid = DecoupledPid::new(2, PidGains::from_bandwidth(12.0, 0.8), H);
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    let mut run = Run {
        de: Vec::new(),
        tip: Vec::new(),
        stopped: None,
    };
    let steps = (T_END / H).round() as usize;
    for k in 0..steps {
        let de = de_i.map(|i| values[i]);
        run.de.push(de);
        run.tip.push(tip_i.map(|i| values[i]));
        let mut du = [0.0; 2];
        pid.update(&de, &mee_i.map(|i| values[i]), &mut du);
        for (i, &d) in du_i.iter().zip(&du) {
            values[*i] = d;
        }
        if let Err(e) = inst.do_step(k as f64 * H, H, &mut values, &mut NoLog) {
            run.stopped = Some(e);
            break;
        }
    }
    run
}

/// max |a − b| over time of δe [rad] and of the tip deviation [m].
fn gap(a: &Run, b: &Run) -> (f64, f64) {
    let m = |x: &[[f64; 2]], y: &[[f64; 2]]| {
        x.iter()
            .zip(y)
            .flat_map(|(p, q)| [(p[0] - q[0]).abs(), (p[1] - q[1]).abs()])
            .fold(0.0, f64::max)
    };
    (m(&a.de, &b.de), m(&a.tip, &b.tip))
}

fn max_abs(x: &[[f64; 2]]) -> f64 {
    x.iter().flatten().fold(0.0, |a, v| a.max(v.abs()))
}

#[test]
fn mam_keeps_the_sampled_loop_stable_and_within_the_perturbation_vs_nonlinear_gap_from_one_mode_on()
{
    let m = model();
    let nonlinear = closed_loop(&m, &[("fidelity", 1.0)]);
    let pert = closed_loop(&m, &[("fidelity", 2.0)]);
    assert!(nonlinear.stopped.is_none() && pert.stopped.is_none());
    let (de_pn, tip_pn) = gap(&pert, &nonlinear);
    println!(
        "max |δe|: nonlinear {:.4} mrad, perturbation {:.4} mrad; perturbation vs nonlinear: δe {:.4} mrad, tip {:.4} mm",
        1e3 * max_abs(&nonlinear.de),
        1e3 * max_abs(&pert.de),
        1e3 * de_pn,
        1e3 * tip_pn
    );
    // the loop is meaningful: the controller acts on deviations of ~1 mrad
    assert!(max_abs(&pert.de) > 5e-4, "{}", max_abs(&pert.de));
    for n in 1..=4 {
        let ami = closed_loop(
            &m,
            &[
                ("fidelity", 3.0),
                ("modes", n as f64),
                ("modeCorrection", 2.0),
            ],
        );
        assert!(ami.stopped.is_none(), "MAM n = {n}: {:?}", ami.stopped);
        let (de, tip) = gap(&ami, &pert);
        println!(
            "ami MAM n = {n}: vs perturbation δe {:.5} mrad, tip {:.5} mm",
            1e3 * de,
            1e3 * tip
        );
        assert!(
            de < de_pn && tip < tip_pn,
            "MAM n = {n}: δe gap {de} (perturbation vs nonlinear {de_pn}), tip gap {tip} ({tip_pn})"
        );
    }
}

#[test]
fn a_loop_diverging_around_a_truncated_model_is_stopped_with_a_message() {
    // The plain mode-displacement model with 3 joints-locked modes misplaces
    // the joint-dominated modes near the 1 ms Nyquist rate (ami module doc):
    // this sampled loop grows without bound around it.
    let m = model();
    let run = closed_loop(
        &m,
        &[("fidelity", 3.0), ("modes", 3.0), ("modeCorrection", 1.0)],
    );
    let Some(StepError::Diverged { time, message }) = run.stopped else {
        panic!("expected a diverged step, got {:?}", run.stopped);
    };
    println!("stopped at t = {time} s: {message}");
    assert!(time > 0.0 && time < T_END);
    assert!(message.contains("exceeds the bound"), "{message}");
    // the instance went back to the start of the failing step: the last
    // recorded communication point
    let last_good = (run.de.len() - 1) as f64 * H;
    assert!((time - last_good).abs() < 1e-12, "{time} vs {last_good}");
}

#[test]
fn a_diverging_mode_displacement_loop_names_the_missing_static_correction() {
    // examples/ami_mdm_eigen.rs: the frozen sampled loop around the plain
    // 3-mode basis grows at +212 1/s at the Nyquist rate, the full model and
    // the augmented (MAM) basis decay; the FMU says why
    let m = model();
    let run = closed_loop(
        &m,
        &[("fidelity", 3.0), ("modes", 3.0), ("modeCorrection", 1.0)],
    );
    let Some(StepError::Diverged { message, .. }) = run.stopped else {
        panic!("expected a diverged step, got {:?}", run.stopped);
    };
    assert!(
        message.contains("lacks the static correction of the joint coupling")
            && message.contains("modeCorrection = acceleration"),
        "{message}"
    );
    // the mode-acceleration instance of the same n is not told so: it runs
    let mam = closed_loop(
        &m,
        &[("fidelity", 3.0), ("modes", 3.0), ("modeCorrection", 2.0)],
    );
    assert!(mam.stopped.is_none(), "{:?}", mam.stopped);
}
