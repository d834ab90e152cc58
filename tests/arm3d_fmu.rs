//! The spatial arm as an FMU (issue 10) through the C interface of the
//! built `libflexplant.so` (`fmi_support`): in every fidelity (nonlinear,
//! perturbation, ami) a state saved mid-motion (t = 0.2 s) and restored
//! into a fresh instance continues bit for bit like the original, also with
//! a du input applied after the restore; a late start (FMU start time t0 >
//! 0) works mid-motion (t0 = 0.5 s: the undeformed nominal state) and at
//! rest at B (t0 = 1.5 s: the static equilibrium, with the joints held at
//! e0 by default, δe = 0, and with `start = "static_free"` one which stays
//! put with du = 0). Short experiments (≤ 0.4 s of motion) keep it fast.

mod fmi_support;
use fmi_support::*;

use std::os::raw::c_int;
use std::path::PathBuf;
use std::sync::OnceLock;

fn arm() -> &'static Unzipped {
    static U: OnceLock<Unzipped> = OnceLock::new();
    U.get_or_init(|| {
        let scene = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
        Unzipped::of_scene(&scratch("arm3d").join("soft"), &scene)
    })
}

/// The soft arm with `[simulation] start = "static_free"`.
fn arm_free() -> &'static Unzipped {
    static U: OnceLock<Unzipped> = OnceLock::new();
    U.get_or_init(|| {
        let scene = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/arm3d/scene.toml");
        Unzipped::of_scene_edited(&scratch("arm3d").join("soft_free"), &scene, &|t| {
            t.replace("rho_inf = 0.9", "rho_inf = 0.9\nstart = \"static_free\"")
        })
    })
}

const H: f64 = 1e-3;

/// Steps k0..k1 of H from t = k0 H with du[2] = a ramp after `du_from`
/// (an input that changes at every communication point); the outputs after
/// each step.
fn run(f: &Fmu, k0: usize, k1: usize, du_from: usize) -> Vec<Vec<u64>> {
    let mut out = Vec::new();
    for k in k0..k1 {
        if k >= du_from {
            assert_eq!(f.set("du[2]", 0.01 * (k - du_from) as f64), OK);
        }
        assert_eq!(f.step(k as f64 * H, H), OK, "step {k}: {}", f.last());
        out.push(f.outputs());
    }
    out
}

#[test]
fn arm_state_saved_mid_motion_restores_bit_for_bit_in_a_fresh_instance_in_every_fidelity() {
    for fid in [1, 2, 3] {
        let ints: [(&str, c_int); 1] = [("fidelity", fid)];
        let a = Fmu::started(arm(), false, &[], &ints, Some(0.4));
        let _ = run(&a, 0, 200, usize::MAX);
        let bytes = a.serialise();
        let original = run(&a, 200, 260, 230);
        let b = Fmu::started(arm(), false, &[], &ints, Some(0.4));
        assert_eq!(b.restore(&bytes), OK, "fidelity {fid}: {}", b.last());
        let restored = run(&b, 200, 260, 230);
        assert_eq!(original, restored, "fidelity {fid}: restored run differs");
        // rollback into the original instance too
        assert_eq!(a.restore(&bytes), OK);
        assert_eq!(run(&a, 200, 260, 230), original, "fidelity {fid}: rollback");
        let dz = f64::from_bits(
            original[59][a.u.desc.value_reference("tip.dz").unwrap() - first_output()],
        );
        assert!(dz.is_finite() && dz != 0.0);
    }
}

/// The value reference of the first Real output ([`Fmu::outputs`] order).
fn first_output() -> usize {
    arm()
        .desc
        .variables
        .iter()
        .position(|v| v.causality == model_description::Causality::Output)
        .expect("outputs")
}

/// An instance started at `t0` with the experiment [t0, t0 + 0.1].
fn started_at(u: &'static Unzipped, fid: c_int, t0: f64) -> Fmu<'static> {
    let f = Fmu::new(u, false);
    let a = api();
    unsafe {
        let vr = u.vr("fidelity");
        assert_eq!((a.fmi2SetInteger)(f.c, &vr, 1, &fid), OK);
        assert_eq!((a.fmi2SetupExperiment)(f.c, 0, 0.0, t0, 1, t0 + 0.1), OK);
        assert_eq!((a.fmi2EnterInitializationMode)(f.c), OK);
        assert_eq!((a.fmi2ExitInitializationMode)(f.c), OK, "{}", f.last());
    }
    f
}

#[test]
fn arm_late_start_works_mid_motion_and_at_rest_in_every_fidelity() {
    for fid in [1, 2, 3] {
        // mid-motion: the undeformed nominal state (no static start)
        // (the AMI's MAM output is the static correction of the excitation
        // with the joints locked there)
        let f = started_at(arm(), fid, 0.5);
        if fid != 3 {
            assert_eq!(f.real("tip.dz"), 0.0, "fidelity {fid}");
        }
        for k in 0..50 {
            assert_eq!(f.step(0.5 + k as f64 * H, H), OK, "{}", f.last());
        }
        assert!(f.real("tip.dx").abs() > 1e-6, "it vibrates");
        // at rest at B, joints held: the static sag with δe = 0
        let f = started_at(arm(), fid, 1.5);
        let (dz0, de0) = (f.real("tip.dz"), f.real("de[2]"));
        eprintln!("fidelity {fid} at B, joints held: tip.dz {dz0:.6e} m, de[2] {de0:.3e} rad");
        assert!(dz0 < -1e-5, "fidelity {fid}: static sag {dz0}");
        assert!(de0.abs() <= 1e-15, "fidelity {fid}: δe(t0) {de0}");
        // at rest at B, joints free: the static sag, and it stays put
        let f = started_at(arm_free(), fid, 1.5);
        let (dz0, de0) = (f.real("tip.dz"), f.real("de[2]"));
        assert!(dz0 < -1e-5, "fidelity {fid}: static sag {dz0}");
        for k in 0..50 {
            assert_eq!(f.step(1.5 + k as f64 * H, H), OK, "{}", f.last());
        }
        let (dz1, de1) = (f.real("tip.dz"), f.real("de[2]"));
        eprintln!(
            "fidelity {fid} at B: tip.dz {dz0:.6e} → {dz1:.6e} m, de[2] {de0:.6e} → {de1:.6e} rad"
        );
        assert!(
            (dz1 - dz0).abs() <= 1e-9 * dz0.abs().max(1e-3),
            "fidelity {fid}: drift {}",
            dz1 - dz0
        );
    }
}
