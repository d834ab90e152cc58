//! Static start of the spatial arm (issue 10, `[simulation] start`).
//!
//! Default `"static"`: at rest in static equilibrium under gravity with the
//! actuated joints held at their nominal angles, in every fidelity. Claims:
//! - δe(0) = 0 in every fidelity (nonlinear and perturbation exactly, the
//!   AMI to round-off, also with the joints modal under Kp);
//! - the perturbation's tip sag agrees with the nonlinear one to a few %;
//! - under the nonlinear holding torques τ_s (the inputs that zero the held
//!   joints' static residual rows, computed here from the engine's
//!   residual) every acceleration is zero to round-off and the state stays
//!   put for 0.1 s with the motion held; under u0(0) ≠ τ_s the joints start
//!   accelerating;
//! - the AMI with every mode starts where the perturbation does.
//!
//! `"static_free"`: the joints free under u0(0). Claims:
//! - nonlinear: the accelerations at t = 0 are zero to round-off (against
//!   those of the undeformed start) and, with the nominal motion held (it
//!   starts at 1 s), the state stays put for 0.1 s;
//! - perturbation: its static δq is the first-order solution of the same
//!   problem: the tip deflection agrees with the nonlinear one to a few %
//!   and the nonlinear static residual at q0 + δq is second order (O(g δq²):
//!   relative to R(q0) it falls by 4 when gravity is halved);
//! - AMI: starts at rest (z̈ = 0) with the reconstructed deflection;
//! - with Kp inside the plant the springs join the equilibrium of every
//!   fidelity;
//! - a late start t0 > 0 at rest is the same static start;
//! - `start = "undeformed"` keeps the undeformed start.

use flexplant::engine::dynamics::{Evaluator, Inputs};
use flexplant::engine::scene::{load, Overrides};
use flexplant::mechanism::{MechanismInstance, MechanismModel};
use flexplant::perturbation::linearize::NominalMotion;
use flexplant::plant::{NoLog, PlantInstance, PlantModel};
use flexplant::scene::Scene;

fn scene(variant: &str, edit: &dyn Fn(String) -> String) -> Scene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/arm3d")
        .join(variant);
    let mut s = Scene::load(&path).expect("scene");
    s.text = edit(s.text);
    s
}

/// The nominal motion held until 1 s (the line motions start at t0 = 1 s).
fn held(s: String) -> String {
    s.replace("t_acc = 0.2", "t0 = 1.0\nt_acc = 0.2")
}

/// `[simulation] start = "static_free"`: the joints free under u0(t0).
fn free(s: String) -> String {
    s.replace("rho_inf = 0.9", "rho_inf = 0.9\nstart = \"static_free\"")
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// An instance of `fidelity` (1 nonlinear, 2 perturbation, 3 ami)
/// initialised at t0 with the experiment [t0, t0 + 0.2].
fn start(
    m: &MechanismModel,
    fidelity: f64,
    t0: f64,
    max_step: f64,
) -> (MechanismInstance, Vec<f64>) {
    let mut values = m.start_values();
    values[vr(m, "fidelity")] = fidelity;
    values[vr(m, "maxStep")] = max_step;
    let mut inst = m.new_instance();
    inst.set_experiment(t0, Some(t0 + 0.2));
    inst.initialize(t0, &mut values).expect("initialize");
    (inst, values)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// (tip.dx, tip.dy, tip.dz) [m] of the outputs.
fn tip(m: &MechanismModel, v: &[f64]) -> [f64; 3] {
    ["tip.dx", "tip.dy", "tip.dz"].map(|n| v[vr(m, n)])
}

/// de[1..3] [rad].
fn de(m: &MechanismModel, v: &[f64]) -> [f64; 3] {
    ["de[1]", "de[2]", "de[3]"].map(|n| v[vr(m, n)])
}

/// 100 steps of 1 ms from t = 0: the state stays within 1e-9 of the
/// flexible deflection of the start `q_s` (DOFs 3.., the joints 0..3).
fn stays_put_for_0_1_s(inst: &mut MechanismInstance, values: &mut [f64], q_s: &[f64], label: &str) {
    for k in 0..100 {
        inst.do_step(k as f64 * 1e-3, 1e-3, values, &mut NoLog)
            .expect("step");
    }
    let (t, q, qd, _) = inst.core_state().expect("state");
    let drift = q
        .iter()
        .zip(q_s)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let deflection = max_abs(&q_s[3..]);
    eprintln!(
        "{label}: after {t} s held: max |q − q_s| = {drift:.3e} (flexible deflection {deflection:.3e}), max |q̇| = {:.3e}",
        max_abs(qd)
    );
    assert!((t - 0.1).abs() < 1e-12);
    assert!(
        drift <= 1e-9 * deflection,
        "{label}: drift {drift:e} of a deflection {deflection:e}"
    );
}

#[test]
fn nonlinear_static_start_has_zero_accelerations_and_stays_put_for_0_1_s_with_the_motion_held() {
    for variant in ["scene.toml", "stiff.toml"] {
        let m = MechanismModel::from_scene(&scene(variant, &|s| free(held(s)))).expect("model");
        let und = MechanismModel::from_scene(&scene(variant, &|s| {
            held(s).replace("rho_inf = 0.9", "rho_inf = 0.9\nstart = \"undeformed\"")
        }))
        .expect("model");
        let (iu, _) = start(&und, 1.0, 0.0, 1e-3);
        let a_undeformed = max_abs(iu.core_state().expect("state").3);
        let (mut inst, mut values) = start(&m, 1.0, 0.0, 1e-3);
        let (_, q_s, qd_s, qdd_s) = inst.core_state().expect("state");
        let (q_s, a_s) = (q_s.to_vec(), max_abs(qdd_s));
        assert_eq!(max_abs(qd_s), 0.0);
        let dtip = tip(&m, &values);
        eprintln!(
            "{variant}: max |q̈(0)| static {a_s:.3e}, undeformed {a_undeformed:.3e}; static tip deflection {dtip:?} m, δe {:?} rad",
            de(&m, &values)
        );
        assert!(
            a_s <= 1e-9 * a_undeformed,
            "{variant}: static start accelerations {a_s:e} vs undeformed {a_undeformed:e}"
        );
        stays_put_for_0_1_s(&mut inst, &mut values, &q_s, variant);
    }
}

/// The nonlinear residual R(q, 0, 0, 0; u0(0)) (max |R_k|) of `variant` at q.
fn residual(s: &Scene, q: &[f64], u0: &[f64]) -> f64 {
    max_abs(&residual_vector(s, q, u0))
}

/// The nonlinear residual R(q, 0, 0, 0; u) of `variant` at q.
fn residual_vector(s: &Scene, q: &[f64], u0: &[f64]) -> Vec<f64> {
    let ms = load(s, &Overrides::default()).expect("scene");
    let mech = &ms.mechanism;
    let mut ev = Evaluator::<f64>::new(mech);
    ev.kin.x.copy_from_slice(mech.initial_coords());
    let n = mech.n_dofs();
    let zero = vec![0.0; n];
    let mut r = vec![0.0; n];
    ev.residual(
        mech,
        q,
        &zero,
        &zero,
        Inputs {
            t: 0.0,
            u: u0,
            load_scale: 1.0,
        },
        &mut r,
    )
    .expect("residual");
    r
}

/// Every coordinate of the perturbation's tip deflection `tp` within 3 % of
/// max |tn| of the nonlinear one `tn` [m].
fn tip_within_3_percent(tn: &[f64; 3], tp: &[f64; 3], variant: &str) {
    let size = max_abs(tn);
    for k in 0..3 {
        assert!(
            (tn[k] - tp[k]).abs() <= 0.03 * size,
            "{variant}: tip {k}: NL {} vs pert {}",
            tn[k],
            tp[k]
        );
    }
}

#[test]
fn perturbation_static_deflection_is_the_first_order_nonlinear_one() {
    for variant in ["scene.toml", "stiff.toml"] {
        let mut ratios = Vec::new();
        for g in [9.81, 4.905] {
            let s = scene(variant, &|s| free(s).replace("-9.81]", &format!("-{g}]")));
            let m = MechanismModel::from_scene(&s).expect("model");
            let (nl, vn) = start(&m, 1.0, 0.0, 1e-3);
            let (pe, vp) = start(&m, 2.0, 0.0, 1e-3);
            let (am, va) = start(&m, 3.0, 0.0, 1e-3);
            let (tn, tp, ta) = (tip(&m, &vn), tip(&m, &vp), tip(&m, &va));
            let (dn, dp) = (de(&m, &vn), de(&m, &vp));
            let da = de(&m, &va);
            eprintln!(
                "{variant}, g = {g}: tip deflection NL {tn:?}, pert {tp:?}, AMI-4 {ta:?} m; δe NL {dn:?}, pert {dp:?}, AMI-4 {da:?} rad"
            );
            assert!(max_abs(&tn) > 1e-7, "{variant}: a deflection under gravity");
            tip_within_3_percent(&tn, &tp, variant);
            for k in 0..3 {
                assert!(
                    (dn[k] - dp[k]).abs() <= 0.03 * max_abs(&dn) + 1e-15,
                    "{variant}: δe {k}: NL {} vs pert {}",
                    dn[k],
                    dp[k]
                );
            }
            // the AMI (4 modes) starts at rest with its reconstruction
            let (_, _, qd, qdd) = am.core_state().expect("state");
            eprintln!(
                "{variant}, g = {g}: AMI-4 start max |δq̇| = {:.3e}, max |δq̈| = {:.3e}; nonlinear max |q̈| = {:.3e}",
                max_abs(qd),
                max_abs(qdd),
                max_abs(nl.core_state().expect("state").3)
            );
            // rest up to the basis-rate floor (finite differences of the
            // modes on the grid at t0) against 4.4e4 rad/s² of the
            // undeformed start; the joint offsets of the reduced static
            // problem within 2 % of the full one's
            assert!(max_abs(qd) <= 1e-7 && max_abs(qdd) <= 0.05, "AMI at rest");
            for k in 0..3 {
                assert!(
                    (da[k] - dp[k]).abs() <= 0.02 * max_abs(&dp),
                    "{variant}: AMI δe {k}: {} vs pert {}",
                    da[k],
                    dp[k]
                );
            }
            // the nonlinear residual at q0 + δq (second order) and at q0
            let ms = load(&s, &Overrides::default()).expect("scene");
            let nominal = NominalMotion::from_scene(&ms).expect("nominal");
            let n = ms.mechanism.n_dofs();
            let (mut q0, mut qd0, mut qdd0) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            nominal.eval(0.0, &mut q0, &mut qd0, &mut qdd0);
            let dq = pe.core_state().expect("state").1.to_vec();
            let q1: Vec<f64> = q0.iter().zip(&dq).map(|(a, b)| a + b).collect();
            let u0: Vec<f64> = (1..=3).map(|i| vp[vr(&m, &format!("u0[{i}]"))]).collect();
            let (r0, r1) = (residual(&s, &q0, &u0), residual(&s, &q1, &u0));
            eprintln!("{variant}, g = {g}: max |R(q0)| = {r0:.4e}, max |R(q0 + δq)| = {r1:.4e}");
            ratios.push(r1 / r0);
        }
        let halving = ratios[0] / ratios[1];
        eprintln!("{variant}: |R(q0 + δq)|/|R(q0)| {ratios:?}, ratio at g / g/2 = {halving:.4}");
        assert!(
            ratios[0] < 0.05,
            "{variant}: the residual falls by the linear solve"
        );
        // R is linear in the deformations (the DOFs) and the loads: what the
        // linear solve leaves is O(g · δq²) = O(g³), so R(q0 + δq)/R(q0)
        // falls as g² (at least second order in δq)
        assert!(
            (3.6..4.4).contains(&halving),
            "{variant}: second-order residual (ratio {halving})"
        );
    }
}

#[test]
fn late_start_at_rest_is_the_static_start_and_undeformed_start_is_kept_on_request() {
    let m = MechanismModel::from_scene(&scene("scene.toml", &free)).expect("model");
    // at rest from 1.0 s at B: the late start at 1.5 s is static there
    for fidelity in [1.0, 2.0] {
        let (inst, v) = start(&m, fidelity, 1.5, 1e-3);
        let dz = tip(&m, &v)[2];
        let a = max_abs(inst.core_state().unwrap().3);
        eprintln!("late start 1.5 s, fidelity {fidelity}: tip.dz = {dz:.4e} m, max |q̈| = {a:.3e}");
        assert!(dz < -1e-5, "static sag at B");
        if fidelity == 1.0 {
            assert!(a < 1e-6, "at rest: {a}");
        }
    }
    // in motion at 0.5 s: the undeformed nominal start
    let (_, v) = start(&m, 2.0, 0.5, 1e-3);
    assert_eq!(tip(&m, &v), [0.0; 3]);
    let u = MechanismModel::from_scene(&scene("scene.toml", &|s| {
        s.replace("rho_inf = 0.9", "rho_inf = 0.9\nstart = \"undeformed\"")
    }))
    .expect("model");
    // (the AMI's MAM output at z = 0 is the static correction of the
    // excitation with the joints locked: not zero)
    for fidelity in [1.0, 2.0] {
        let (_, v) = start(&u, fidelity, 0.0, 1e-3);
        assert!(max_abs(&tip(&u, &v)) <= 1e-12, "fidelity {fidelity}");
    }
}

#[test]
fn static_start_with_kp_inside_the_plant_is_at_rest_in_every_fidelity() {
    // Kp = ω_b² = 144 N m/rad on every joint (the soft loop's P action
    // inside the plant): the springs towards e0(0) join the equilibrium of
    // every fidelity (the yaw joint is then no longer neutral)
    let m = MechanismModel::from_scene(&scene("scene.toml", &|s| free(held(s)))).expect("model");
    let start_kp = |fid: f64| {
        let mut values = m.start_values();
        values[vr(&m, "fidelity")] = fid;
        for i in 1..=3 {
            values[vr(&m, &format!("Kp[{i}]"))] = 144.0;
        }
        let mut inst = m.new_instance();
        inst.set_experiment(0.0, Some(0.2));
        inst.initialize(0.0, &mut values).expect("initialize");
        (inst, values)
    };
    let (nl, vn) = start_kp(1.0);
    let (_, vp) = start_kp(2.0);
    let (am, va) = start_kp(3.0);
    let (tn, tp, ta) = (tip(&m, &vn), tip(&m, &vp), tip(&m, &va));
    let (dn, dp, da) = (de(&m, &vn), de(&m, &vp), de(&m, &va));
    eprintln!("Kp = 144: tip NL {tn:?}, pert {tp:?}, AMI-4 {ta:?} m; δe NL {dn:?}, pert {dp:?}, AMI-4 {da:?} rad");
    let a_nl = nl.core_state().expect("state").3.to_vec();
    eprintln!("Kp = 144: NL max |q̈(0)| {:.3e}", max_abs(&a_nl));
    // round-off against 4.4e4 rad/s² of the undeformed start
    assert!(max_abs(&a_nl) <= 1e-7, "NL at rest");
    let (_, _, qd, qdd) = am.core_state().expect("state");
    eprintln!(
        "Kp = 144: AMI-4 max |δq̇| {:.3e}, |δq̈| {:.3e}",
        max_abs(qd),
        max_abs(qdd)
    );
    // all DOFs modal: the reduced static problem is the full one's
    assert!(max_abs(qd) <= 1e-12 && max_abs(qdd) <= 1e-9, "AMI at rest");
    for k in 0..3 {
        assert!((da[k] - dp[k]).abs() <= 1e-9 * max_abs(&dp), "AMI δe {k}");
    }
    let size = max_abs(&dn);
    assert!(size > 1e-5, "the springs give way under the deflection");
    for k in 0..3 {
        assert!(
            (dn[k] - dp[k]).abs() <= 0.03 * size,
            "δe {k}: NL {} vs pert {}",
            dn[k],
            dp[k]
        );
        assert!(
            (tn[k] - tp[k]).abs() <= 0.03 * max_abs(&tn),
            "tip {k}: NL {} vs pert {}",
            tn[k],
            tp[k]
        );
    }
}

#[test]
fn ami_static_start_with_every_mode_is_the_perturbation_static_start() {
    // the closed loop's AMI set-up: Kp[i] = ω_b² M̄ee0,ii(0) inside the
    // plant (all DOFs modal), the displacement output (MDM), every mode:
    // the reduced static problem TᵀK0T z = Tᵀr is the full one
    let m = MechanismModel::from_scene(&scene("scene.toml", &|s| free(held(s)))).expect("model");
    let (probe, pv) = start(&m, 2.0, 0.0, 1e-3);
    drop(probe);
    let kp: Vec<f64> = (1..=3)
        .map(|i| 144.0 * pv[vr(&m, &format!("Mee[{i},{i}]"))])
        .collect();
    let go = |fid: f64, modes: f64| {
        let mut values = m.start_values();
        values[vr(&m, "fidelity")] = fid;
        values[vr(&m, "modes")] = modes;
        values[vr(&m, "modeCorrection")] = 1.0;
        for (i, k) in kp.iter().enumerate() {
            values[vr(&m, &format!("Kp[{}]", i + 1))] = *k;
        }
        let mut inst = m.new_instance();
        inst.set_experiment(0.0, Some(0.2));
        inst.initialize(0.0, &mut values).expect("initialize");
        (de(&m, &values), tip(&m, &values))
    };
    let n = m.max_modes() as f64;
    let (dp, tp) = go(2.0, 4.0);
    let (da, ta) = go(3.0, n);
    eprintln!("Kp = ω_b² Mee_ii {kp:?}: δe pert {dp:?}, AMI-all MDM {da:?} rad; tip pert {tp:?}, AMI {ta:?} m");
    for k in 0..3 {
        assert!(
            (da[k] - dp[k]).abs() <= 1e-6 * max_abs(&dp),
            "δe {k}: {} vs {}",
            da[k],
            dp[k]
        );
        assert!(
            (ta[k] - tp[k]).abs() <= 1e-6 * max_abs(&tp),
            "tip {k}: {} vs {}",
            ta[k],
            tp[k]
        );
    }
}

/// The actuated joints' DOFs (actuator order) of `s`.
fn joint_dofs(s: &Scene) -> Vec<usize> {
    use flexplant::perturbation::linearize::JointRole;
    let ms = load(s, &Overrides::default()).expect("scene");
    let nominal = NominalMotion::from_scene(&ms).expect("nominal");
    let mut dofs = vec![0; 3];
    for j in &nominal.joints {
        if let JointRole::Actuated { actuator, dof } = j.role {
            dofs[actuator] = dof;
        }
    }
    dofs
}

/// The nonlinear static holding torques τ_s [N m] at the state q of `s` at
/// rest: the inputs that zero the residual rows of the actuated joints
/// (R is affine in u: the slope from unit probes).
fn holding_torques(s: &Scene, q: &[f64]) -> Vec<f64> {
    let res = |u: &[f64]| residual_vector(s, q, u);
    let dofs = joint_dofs(s);
    let r0 = res(&[0.0; 3]);
    (0..3)
        .map(|j| {
            let mut e = [0.0; 3];
            e[j] = 1.0;
            let slope = res(&e)[dofs[j]] - r0[dofs[j]];
            -r0[dofs[j]] / slope
        })
        .collect()
}

#[test]
fn held_static_start_has_zero_joint_offsets_in_every_fidelity_and_the_perturbation_sag_is_first_order(
) {
    for variant in ["scene.toml", "stiff.toml"] {
        let s = scene(variant, &|s| s);
        let m = MechanismModel::from_scene(&s).expect("model");
        let (nl, vn) = start(&m, 1.0, 0.0, 1e-3);
        let (_, vp) = start(&m, 2.0, 0.0, 1e-3);
        let (_, va) = start(&m, 3.0, 0.0, 1e-3);
        let (tn, tp, ta) = (tip(&m, &vn), tip(&m, &vp), tip(&m, &va));
        let (dn, dp, da) = (de(&m, &vn), de(&m, &vp), de(&m, &va));
        eprintln!("{variant} held: tip NL {tn:?}, pert {tp:?}, AMI-4 {ta:?} m; δe NL {dn:?}, pert {dp:?}, AMI-4 {da:?} rad");
        assert_eq!(dn, [0.0; 3], "{variant}: NL δe(0)");
        assert_eq!(dp, [0.0; 3], "{variant}: pert δe(0)");
        assert!(max_abs(&da) <= 1e-15, "{variant}: AMI-4 δe(0) {da:?}");
        assert!(
            max_abs(&tn) > 1e-5,
            "{variant}: the links sag under gravity"
        );
        tip_within_3_percent(&tn, &tp, variant);
        // the holding torques against the feedforward
        let q = nl.core_state().expect("state").1.to_vec();
        let tau = holding_torques(&s, &q);
        let u0: Vec<f64> = (1..=3).map(|i| vn[vr(&m, &format!("u0[{i}]"))]).collect();
        let d: Vec<f64> = tau.iter().zip(&u0).map(|(a, b)| a - b).collect();
        eprintln!("{variant} held: τ_s {tau:?}, u0(0) {u0:?}, τ_s − u0(0) {d:?} N m");
    }
}

#[test]
fn held_static_start_under_the_holding_torques_is_at_rest_and_stays_put_for_0_1_s() {
    for variant in ["scene.toml", "stiff.toml"] {
        let s = scene(variant, &held);
        let m = MechanismModel::from_scene(&s).expect("model");
        let und = MechanismModel::from_scene(&scene(variant, &|s| {
            held(s).replace("rho_inf = 0.9", "rho_inf = 0.9\nstart = \"undeformed\"")
        }))
        .expect("model");
        let (iu, _) = start(&und, 1.0, 0.0, 1e-3);
        let a_undeformed = max_abs(iu.core_state().expect("state").3);
        // under u0(0): the unbalance u0 − τ_s accelerates the joints
        let (probe, pv) = start(&m, 1.0, 0.0, 1e-3);
        let (_, q_s, _, qdd_u0) = probe.core_state().expect("state");
        let (q_s, qdd_u0) = (q_s.to_vec(), qdd_u0.to_vec());
        let dofs = joint_dofs(&s);
        let tau = holding_torques(&s, &q_s);
        let u0: Vec<f64> = (1..=3).map(|i| pv[vr(&m, &format!("u0[{i}]"))]).collect();
        let a_joint = dofs.iter().map(|&k| qdd_u0[k].abs()).fold(0.0, f64::max);
        let a_elastic = (0..q_s.len())
            .filter(|k| !dofs.contains(k))
            .map(|k| qdd_u0[k].abs())
            .fold(0.0, f64::max);
        eprintln!("{variant} held, u = u0(0): max |ë| {a_joint:.4e} rad/s², max elastic |q̈| {a_elastic:.4e}");
        // under τ_s: at rest
        let mut values = m.start_values();
        values[vr(&m, "fidelity")] = 1.0;
        values[vr(&m, "maxStep")] = 1e-3;
        for i in 0..3 {
            values[vr(&m, &format!("du[{}]", i + 1))] = tau[i] - u0[i];
        }
        let mut inst = m.new_instance();
        inst.set_experiment(0.0, Some(0.2));
        inst.initialize(0.0, &mut values).expect("initialize");
        let (_, q1, qd1, qdd1) = inst.core_state().expect("state");
        assert_eq!(q1, &q_s[..], "{variant}: the same static state");
        assert_eq!(max_abs(qd1), 0.0);
        let a_s = max_abs(qdd1);
        eprintln!(
            "{variant} held, u = τ_s: max |q̈(0)| {a_s:.3e} (undeformed start {a_undeformed:.3e})"
        );
        assert!(
            a_s <= 1e-9 * a_undeformed,
            "{variant}: accelerations under τ_s {a_s:e}"
        );
        assert!(a_joint > 1e3 * a_s, "{variant}: u0(0) is not τ_s");
        stays_put_for_0_1_s(
            &mut inst,
            &mut values,
            &q_s,
            &format!("{variant} held, u = τ_s"),
        );
    }
}

#[test]
fn ami_held_static_start_with_every_mode_is_the_perturbation_held_start() {
    // without Kp the joints are physical DOFs of the AMI (z_k = 0), with
    // Kp = ω_b² M̄ee0,ii(0) inside the plant (the closed loop's set-up) they
    // are modal ((T z)_k = 0)
    for variant in ["scene.toml", "stiff.toml"] {
        let m = MechanismModel::from_scene(&scene(variant, &held)).expect("model");
        let (probe, pv) = start(&m, 2.0, 0.0, 1e-3);
        drop(probe);
        let wb2 = if variant == "scene.toml" {
            144.0
        } else {
            3600.0
        };
        let kp: Vec<f64> = (1..=3)
            .map(|i| wb2 * pv[vr(&m, &format!("Mee[{i},{i}]"))])
            .collect();
        for with_kp in [false, true] {
            let go = |fid: f64, modes: f64| {
                let mut values = m.start_values();
                values[vr(&m, "fidelity")] = fid;
                values[vr(&m, "modes")] = modes;
                values[vr(&m, "modeCorrection")] = 1.0;
                if with_kp {
                    for (i, k) in kp.iter().enumerate() {
                        values[vr(&m, &format!("Kp[{}]", i + 1))] = *k;
                    }
                }
                let mut inst = m.new_instance();
                inst.set_experiment(0.0, Some(0.2));
                inst.initialize(0.0, &mut values).expect("initialize");
                (de(&m, &values), tip(&m, &values))
            };
            let n = m.max_modes() as f64 - if with_kp { 0.0 } else { 3.0 };
            let (dp, tp) = go(2.0, 4.0);
            let (da, ta) = go(3.0, n);
            eprintln!("{variant} held, Kp {with_kp}: δe pert {dp:?}, AMI-all ({n}) MDM {da:?} rad; tip pert {tp:?}, AMI {ta:?} m");
            assert_eq!(dp, [0.0; 3]);
            assert!(max_abs(&da) <= 1e-15, "{variant}: AMI δe(0) {da:?}");
            for k in 0..3 {
                assert!(
                    (ta[k] - tp[k]).abs() <= 1e-6 * max_abs(&tp),
                    "{variant}, Kp {with_kp}: tip {k}: {} vs {}",
                    ta[k],
                    tp[k]
                );
            }
        }
    }
}
