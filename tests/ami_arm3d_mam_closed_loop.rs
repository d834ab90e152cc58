//! The spatial arm's sampled closed loop (examples/arm3d/scene.toml, the
//! law of examples/arm3d/closed_loop.py: decoupled PID at 1 ms, ω_b =
//! 12 rad/s, zero-order hold, [`flexplant::control::DecoupledPid`]) with the
//! proportional action inside the plant, Kp[i] = ω_b² M̄ee0,ii(0) (every DOF
//! modal; the controller adds diag(Kp) δe back, so every run sees the same
//! total law), through the plant behind the mechanism FMU: the AMI with
//! `modeCorrection = acceleration`, whose basis carries the static vectors
//! of the actuators, ψ_a = K_S⁻¹ B_a, and two blocks of load-dependent Ritz
//! vectors after them (`StaticShapes::Actuators`) instead of a direct
//! feed-through δu → δe, stays stable for every n = 1 … all, and its error
//! against the perturbation fidelity (same Kp, same law) falls from n = 1, 2
//! to the every-mode floor from n = 3 on.

use flexplant::control::{DecoupledPid, PidGains};
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

const H: f64 = 1e-3;
const OMEGA_B: f64 = 12.0;
/// The motion (0 … 1 s) and 0.2 s at rest, as the python tests.
const T_END: f64 = 1.2;

fn model() -> MechanismModel {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
    MechanismModel::from_scene(&Scene::load(&path).expect("scene")).expect("model")
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

const NA: usize = 3;

/// δe [rad] and the tip deviation [m] at the communication points, and the
/// step error that stopped the run (if any).
struct Run {
    de: Vec<[f64; NA]>,
    tip: Vec<[f64; 3]>,
    /// The initialisation or step error that stopped the run.
    stopped: Option<String>,
}

/// One closed loop with `kp` [N m/rad] inside the plant (added back by the
/// controller), maxStep = h/4 (closed_loop.py's default).
fn closed_loop(m: &MechanismModel, params: &[(&str, f64)], kp: &[f64; NA]) -> Run {
    let mut values = m.start_values();
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
    values[vr(m, "maxStep")] = H / 4.0;
    for (i, k) in kp.iter().enumerate() {
        values[vr(m, &format!("Kp[{}]", i + 1))] = *k;
    }
    let de_i: [usize; NA] = std::array::from_fn(|i| vr(m, &format!("de[{}]", i + 1)));
    let du_i: [usize; NA] = std::array::from_fn(|i| vr(m, &format!("du[{}]", i + 1)));
    let mee_i: [usize; NA * NA] =
        std::array::from_fn(|e| vr(m, &format!("Mee[{},{}]", e / NA + 1, e % NA + 1)));
    let tip_i = ["tip.dx", "tip.dy", "tip.dz"].map(|n| vr(m, n));
    let mut pid = DecoupledPid::new(NA, PidGains::from_bandwidth(OMEGA_B, 0.8), H);
    let mut inst = m.instantiate();
    let mut run = Run {
        de: Vec::new(),
        tip: Vec::new(),
        stopped: None,
    };
    if let Err(e) = inst.initialize(0.0, &mut values) {
        run.stopped = Some(format!("initialisation: {e:?}"));
        return run;
    }
    let steps = (T_END / H).round() as usize;
    let mut du = [0.0; NA];
    for k in 0..=steps {
        let de = de_i.map(|i| values[i]);
        run.de.push(de);
        run.tip.push(tip_i.map(|i| values[i]));
        if k == steps {
            break;
        }
        pid.update(&de, &mee_i.map(|i| values[i]), &mut du);
        for a in 0..NA {
            values[du_i[a]] = du[a] + kp[a] * de[a];
        }
        if let Err(e) = inst.do_step(k as f64 * H, H, &mut values, &mut NoLog) {
            run.stopped = Some(format!("t = {} s: {e:?}", k as f64 * H));
            break;
        }
    }
    run
}

/// Kp[i] = ω_b² M̄ee0,ii(0) [N m/rad] (closed_loop.py's kp_split).
fn kp_split(m: &MechanismModel) -> [f64; NA] {
    let mut values = m.start_values();
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    std::array::from_fn(|i| OMEGA_B * OMEGA_B * values[vr(m, &format!("Mee[{},{}]", i + 1, i + 1))])
}

/// Σ over the joints of max_t |δe_i − δe_i,ref| [rad] and Σ over the tip
/// axes of max_t |Δtip| [m].
fn gap(a: &Run, b: &Run) -> (f64, f64) {
    let mut de = [0.0f64; NA];
    let mut tip = [0.0f64; 3];
    for ((x, y), (p, q)) in a.de.iter().zip(&b.de).zip(a.tip.iter().zip(&b.tip)) {
        for i in 0..NA {
            de[i] = de[i].max((x[i] - y[i]).abs());
        }
        for c in 0..3 {
            tip[c] = tip[c].max((p[c] - q[c]).abs());
        }
    }
    (de.iter().sum(), tip.iter().sum())
}

fn peak(x: &[[f64; 3]]) -> f64 {
    x.iter().flatten().fold(0.0, |a, v| a.max(v.abs()))
}

#[test]
fn arm_mam_with_the_actuator_ritz_vectors_is_stable_for_every_mode_count_and_reaches_the_every_mode_error_from_three_modes(
) {
    let m = model();
    let kp = kp_split(&m);
    let ndof = m
        .description()
        .value_reference("modes")
        .and_then(|r| m.description().variables[r].max)
        .expect("modes has a maximum") as usize;
    let pert = closed_loop(&m, &[("fidelity", 2.0)], &kp);
    assert!(pert.stopped.is_none(), "{:?}", pert.stopped);
    println!(
        "Kp in the plant {kp:.2?} N m/rad; perturbation peaks: δe {:.4} mrad, tip {:.4} mm",
        1e3 * peak(&pert.de),
        1e3 * peak(&pert.tip)
    );
    // the loop is meaningful: the controller acts on deviations of ~1 mrad
    assert!(peak(&pert.de) > 1e-4, "{}", peak(&pert.de));
    let mut errs = Vec::new();
    for n in 1..=ndof {
        let run = |corr: f64| {
            closed_loop(
                &m,
                &[
                    ("fidelity", 3.0),
                    ("modes", n as f64),
                    ("modeCorrection", corr),
                ],
                &kp,
            )
        };
        let (mam, exc) = (run(2.0), run(3.0));
        assert!(mam.stopped.is_none(), "MAM n = {n}: {:?}", mam.stopped);
        assert!(
            exc.stopped.is_none(),
            "excitation n = {n}: {:?}",
            exc.stopped
        );
        let (de, tip) = gap(&mam, &pert);
        let (de_x, tip_x) = gap(&exc, &pert);
        println!(
            "n = {n:2}: vs perturbation, Σ max |Δδe| / Σ max |Δtip|: MAM {:.5} mrad, {:.5} mm; excitation {:.5} mrad, {:.5} mm",
            1e3 * de,
            1e3 * tip,
            1e3 * de_x,
            1e3 * tip_x
        );
        assert!(de.is_finite() && tip.is_finite());
        errs.push(((de, tip), (de_x, tip_x)));
    }
    // with every mode the reduction is exact up to the adaptive basis's
    // floor (O(Δt²) tables, finite-difference Φ̇, Φ̈); MAM reaches it from
    // the three joint-dominated modes on, and below that its error is at
    // most a third of the excitation correction's (which lacks the
    // truncated modes' response to δu)
    let ((floor_de, floor_tip), _) = errs[ndof - 1];
    for (i, &((de, tip), (de_x, tip_x))) in errs.iter().enumerate() {
        let n = i + 1;
        if n >= 3 {
            assert!(
                de <= 1.01 * floor_de && tip <= 1.01 * floor_tip,
                "MAM n = {n}: {de}, {tip} against the every-mode floor {floor_de}, {floor_tip}"
            );
        } else {
            assert!(de > 2.0 * floor_de && tip > 2.0 * floor_tip, "n = {n}");
        }
        if n <= 4 {
            assert!(
                3.0 * de <= de_x && 3.0 * tip <= tip_x,
                "n = {n}: MAM {de}, {tip}; excitation {de_x}, {tip_x}"
            );
        }
    }
}
