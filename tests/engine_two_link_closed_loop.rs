//! Closed-loop control of the two-link planar example on the *nonlinear*
//! model (examples/two_link_planar; method.md §7.2, slides 15–20):
//! u = u0(t) + δu with the rigid-link feedforward u0 and two SISO PID
//! controllers decoupled by the nominal joint-space mass matrix,
//! δu = −M̄ee0(t) H(s) δe.
//!
//! The feedforward and M̄ee0 come from an independent analytic model: the
//! textbook inverse dynamics of a rigid planar two-link arm with uniform links
//! (mass ρA L, rotary inertia ρI L), an elbow mass and a tip mass. It is
//! checked against the engine (rigid links: u0 alone tracks the nominal
//! motion) and against the perturbation method's linearisation (u0, M0ee).

use std::path::Path;
use std::sync::Arc;

use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::scene::{load, JointDrive, MechanismScene, Overrides};
use flexplant::engine::trajectory::Trajectory;
use flexplant::integrator::GenAlphaParams;
use flexplant::perturbation::Linearizer;
use flexplant::scene::Scene;

const SCENE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/examples/two_link_planar/scene.toml"
);

/// The rigid two-link arm of the scene: link length L [m], link mass
/// m = ρA L [kg], link rotary inertia j = ρI L [kg m²], elbow mass m_e [kg]
/// and J_e [kg m²] (turning with the upper arm), tip mass m_t [kg] and J_t
/// [kg m²], shoulder drive inertia J_s and elbow drive inertia J_f [kg m²]
/// (turning with the upper arm and the forearm); initial absolute shoulder angle θ1A and relative elbow angle θ2A
/// [rad] (e = 0 there).
struct RigidArm {
    l: f64,
    m: f64,
    j: f64,
    m_e: f64,
    j_e: f64,
    m_t: f64,
    j_t: f64,
    j_s: f64,
    j_f: f64,
    th1a: f64,
    th2a: f64,
}

const ARM: RigidArm = RigidArm {
    l: 0.6,
    m: 0.644655 * 0.6,
    j: 1.16682e-4 * 0.6,
    m_e: 1.0,
    j_e: 1e-3,
    m_t: 0.5,
    j_t: 5e-4,
    j_s: 0.05,
    j_f: 0.01,
    th1a: -0.8410686705679302,
    th2a: 1.6821373411358602,
};

impl RigidArm {
    /// Joint-space mass matrix M(e) [kg m²] (row-major 2×2) and the Coriolis
    /// coefficient h(e) = −L² sin θ2 (m/2 + m_t) [kg m²].
    fn mass(&self, e: [f64; 2]) -> ([f64; 4], f64) {
        let (l, m) = (self.l, self.m);
        let (s2, c2) = (self.th2a + e[1]).sin_cos();
        let i1 = m * l * l / 3.0 + self.j + self.j_e + self.j_s + self.m_e * l * l;
        let i2c = m * l * l / 12.0 + self.j;
        let m22 = i2c + m * l * l / 4.0 + self.m_t * l * l + self.j_t + self.j_f;
        let m12 = m22 + (0.5 * m + self.m_t) * l * l * c2;
        let m11 = i1 + (m + self.m_t) * l * l + (m + 2.0 * self.m_t) * l * l * c2 + m22;
        ([m11, m12, m12, m22], -l * l * s2 * (0.5 * m + self.m_t))
    }

    /// Inverse dynamics u = M ë + [h(2ė1ė2 + ė2²), −h ė1²] [N m].
    fn torques(&self, e: [f64; 2], ed: [f64; 2], edd: [f64; 2]) -> [f64; 2] {
        let (mm, h) = self.mass(e);
        [
            mm[0] * edd[0] + mm[1] * edd[1] + h * (2.0 * ed[0] * ed[1] + ed[1] * ed[1]),
            mm[2] * edd[0] + mm[3] * edd[1] - h * ed[0] * ed[0],
        ]
    }

    /// Tip position [m] (shoulder at the origin).
    fn tip(&self, e: [f64; 2]) -> [f64; 2] {
        let a1 = self.th1a + e[0];
        let a2 = a1 + self.th2a + e[1];
        [
            self.l * (a1.cos() + a2.cos()),
            self.l * (a1.sin() + a2.sin()),
        ]
    }
}

fn scene(edits: &[(&str, &str)]) -> MechanismScene {
    let mut text = std::fs::read_to_string(SCENE).expect("example scene");
    for (from, to) in edits {
        assert!(text.contains(from), "scene has no `{from}`");
        text = text.replace(from, to);
    }
    let sc = Scene::from_text(Path::new(SCENE), text).expect("scene");
    load(&sc, &Overrides::default()).expect("loads")
}

/// The nominal motions of the two actuated joints.
fn nominal(s: &MechanismScene) -> [Arc<Trajectory>; 2] {
    let m: Vec<Arc<Trajectory>> = s
        .joints
        .iter()
        .map(|j| match &j.drive {
            JointDrive::Actuated {
                nominal: Some(m), ..
            } => m.clone(),
            _ => panic!("joint {} has no nominal motion", j.name),
        })
        .collect();
    [m[0].clone(), m[1].clone()]
}

/// Nominal [e, ė, ë] of both joints at t.
fn nominal_at(m: &[Arc<Trajectory>; 2], t: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let (a, b) = (m[0].eval(t), m[1].eval(t));
    ([a[0], b[0]], [a[1], b[1]], [a[2], b[2]])
}

/// PID gains per unit inertia from the bandwidth (method.md §7.2):
/// Kp = ω_b² [s⁻²], Kd = 2ζω_b [s⁻¹], Ki = Kp ω_b/10 [s⁻³].
#[derive(Clone, Copy)]
struct Gains {
    kp: f64,
    ki: f64,
    kd: f64,
}

impl Gains {
    fn from_bandwidth(omega_b: f64, zeta: f64) -> Gains {
        let kp = omega_b * omega_b;
        Gains {
            kp,
            ki: kp * omega_b / 10.0,
            kd: 2.0 * zeta * omega_b,
        }
    }
}

/// Time series of one closed-loop run at the communication points.
struct Run {
    t: Vec<f64>,
    /// δe = e − e_nom [rad] per joint.
    de: Vec<[f64; 2]>,
    /// Tip deviation from the rigid nominal tip [m].
    dtip: Vec<[f64; 2]>,
}

impl Run {
    fn max_de(&self) -> f64 {
        self.de.iter().flatten().fold(0.0, |a, v| a.max(v.abs()))
    }
    fn max_dtip(&self) -> f64 {
        self.dtip.iter().flatten().fold(0.0, |a, v| a.max(v.abs()))
    }
}

/// Closed loop on the nonlinear simulator: communication step h [s] (the
/// integrator takes one step per communication step), discrete PID in the
/// form of closed_loop.py: integral by the rectangle rule, derivative by the
/// backward difference of δe; δu held over the step, u0 evaluated at the end
/// of the step (where the implicit integrator evaluates the residual).
/// `gains = None`: feedforward only; the feedforward is `ff_scale`·u0 (1: the
/// exact rigid-link inverse dynamics).
fn closed_loop(
    s: &MechanismScene,
    gains: Option<Gains>,
    ff_scale: f64,
    h: f64,
    t_end: f64,
    newton: NewtonOptions,
) -> Run {
    let mech = Arc::new(s.mechanism.clone());
    assert_eq!(mech.n_actuators(), 2);
    let motions = nominal(s);
    let params = GenAlphaParams::from_rho_inf(s.simulation.rho_inf).unwrap();
    let mut sim = Simulator::new(mech.clone(), params, newton, 0.0).unwrap();
    let dofs = mech.actuated_joints().to_vec();
    let tip = mech.node_xy(mech.node_id("tip").unwrap());
    let (mut integral, mut prev) = ([0.0; 2], [0.0; 2]);
    let mut run = Run {
        t: Vec::new(),
        de: Vec::new(),
        dtip: Vec::new(),
    };
    let steps = (t_end / h).round() as usize;
    for k in 0..=steps {
        let t = k as f64 * h;
        let st = sim.state();
        let (en, _, _) = nominal_at(&motions, t);
        let de = [st.q[dofs[0]] - en[0], st.q[dofs[1]] - en[1]];
        let tn = ARM.tip(en);
        run.t.push(t);
        run.de.push(de);
        run.dtip.push([st.x[tip[0]] - tn[0], st.x[tip[1]] - tn[1]]);
        if k == steps {
            break;
        }
        let mut du = [0.0; 2];
        if let Some(g) = gains {
            let mut v = [0.0; 2];
            for i in 0..2 {
                integral[i] += de[i] * h;
                let d = if k == 0 { 0.0 } else { (de[i] - prev[i]) / h };
                v[i] = g.kp * de[i] + g.ki * integral[i] + g.kd * d;
            }
            let (mm, _) = ARM.mass(en);
            du = [
                -(mm[0] * v[0] + mm[1] * v[1]),
                -(mm[2] * v[0] + mm[3] * v[1]),
            ];
        }
        prev = de;
        let (e1, ed1, edd1) = nominal_at(&motions, t + h);
        let u0 = ARM.torques(e1, ed1, edd1);
        sim.set_inputs(&[ff_scale * u0[0] + du[0], ff_scale * u0[1] + du[1]])
            .unwrap();
        sim.step(h)
            .unwrap_or_else(|e| panic!("step to {} s: {e}", t + h));
    }
    run
}

const H: f64 = 1e-3;

/// Newton tolerances far below the integration error of the rigid-arm check.
fn tight() -> NewtonOptions {
    NewtonOptions {
        atol: 1e-14,
        rtol: 1e-13,
        ..NewtonOptions::default()
    }
}
const T_END: f64 = 1.5;

#[test]
fn analytic_feedforward_drives_the_rigid_arm_along_the_nominal_motion() {
    // Both links rigid: the analytic inverse dynamics is the exact input of
    // the engine's rigid model, so feedforward alone tracks e_nom up to the
    // integration error of generalised-α at h = 1 ms.
    let s = scene(&[("bending = \"flexible\"", "bending = \"rigid\"")]);
    assert_eq!(s.mechanism.n_dofs(), 2);
    let r = closed_loop(&s, None, 1.0, H, T_END, tight());
    eprintln!(
        "rigid arm, feedforward only: max |δe| = {:.3e} rad",
        r.max_de()
    );
    assert!(r.max_de() < 1e-4, "max |δe| = {}", r.max_de());
    // Halving h shrinks the deviation (it is integration error, not a model
    // mismatch): at second order, ≈ 4×.
    let r2 = closed_loop(&s, None, 1.0, 0.5 * H, T_END, tight());
    let ratio = r.max_de() / r2.max_de();
    eprintln!("h/2: max |δe| = {:.3e} rad, ratio {ratio:.2}", r2.max_de());
    assert!(ratio > 3.0, "ratio {ratio}");
}

#[test]
fn perturbation_linearisation_has_the_analytic_feedforward_and_mass_matrix() {
    let s = scene(&[]);
    let motions = nominal(&s);
    let mut lin = Linearizer::new(&s).expect("linearizer");
    let n = lin.n();
    let dofs = s.mechanism.actuated_joints().to_vec();
    let mut worst = [0.0f64; 2];
    for k in 0..=30 {
        let t = k as f64 * 0.05;
        let (e, ed, edd) = nominal_at(&motions, t);
        let u = ARM.torques(e, ed, edd);
        let (mm, _) = ARM.mass(e);
        let p = lin.at(t).expect("linearises");
        for i in 0..2 {
            worst[0] = worst[0].max((p.u0[i] - u[i]).abs());
            for j in 0..2 {
                worst[1] = worst[1].max((p.m[dofs[i] * n + dofs[j]] - mm[2 * i + j]).abs());
            }
        }
    }
    eprintln!(
        "|u0 − analytic| ≤ {:.2e} N m, |M0ee − analytic| ≤ {:.2e} kg m²",
        worst[0], worst[1]
    );
    assert!(worst[0] < 1e-8 && worst[1] < 1e-10, "{worst:?}");
}

/// ω_b [rad/s] and ζ of the example's design (scene.toml, closed_loop.py).
const OMEGA_B: f64 = 12.0;
const ZETA: f64 = 0.8;

#[test]
fn decoupled_pid_keeps_the_flexible_arm_within_10_mrad_of_the_nominal_motion() {
    let s = scene(&[]);
    let g = Gains::from_bandwidth(OMEGA_B, ZETA);
    let pid = closed_loop(&s, Some(g), 1.0, H, T_END, NewtonOptions::default());
    let ff = closed_loop(&s, None, 1.0, H, T_END, NewtonOptions::default());
    let last = pid.de.len() - 1;
    eprintln!(
        "closed loop: max |δe| = {:.3} mrad, max tip deviation = {:.3} mm, final δe = [{:.3}, {:.3}] mrad, \
         final tip deviation = [{:.3}, {:.3}] mm; feedforward only: max |δe| = {:.3} mrad, \
         max tip deviation = {:.3} mm, final δe = [{:.3}, {:.3}] mrad",
        1e3 * pid.max_de(),
        1e3 * pid.max_dtip(),
        1e3 * pid.de[last][0],
        1e3 * pid.de[last][1],
        1e3 * pid.dtip[last][0],
        1e3 * pid.dtip[last][1],
        1e3 * ff.max_de(),
        1e3 * ff.max_dtip(),
        1e3 * ff.de[last][0],
        1e3 * ff.de[last][1],
    );
    assert!((pid.t[last] - T_END).abs() < 1e-12);
    // The deviations are the links' bending under the rigid-link
    // feedforward: nonzero, bounded by 10 mrad, and settled to < 0.2 mrad
    // 0.5 s after the motion (integral action).
    assert!(
        pid.max_de() > 1e-4 && pid.max_de() < 1e-2,
        "max |δe| = {}",
        pid.max_de()
    );
    assert!(
        pid.max_de() < ff.max_de(),
        "PID {} vs feedforward {}",
        pid.max_de(),
        ff.max_de()
    );
    for i in 0..2 {
        assert!(
            pid.de[last][i].abs() < 2e-4,
            "final δe = {:?}",
            pid.de[last]
        );
    }
}

#[test]
fn closed_loop_at_1_ms_matches_the_half_step_run() {
    // The 1 ms communication step of closed_loop.py resolves the loop: δe of
    // h = 1 ms and h = 0.5 ms differ by < 3 % of max |δe|.
    let s = scene(&[]);
    let g = Gains::from_bandwidth(OMEGA_B, ZETA);
    let a = closed_loop(&s, Some(g), 1.0, H, T_END, NewtonOptions::default());
    let b = closed_loop(&s, Some(g), 1.0, 0.5 * H, T_END, NewtonOptions::default());
    let mut diff = 0.0f64;
    for k in 0..a.de.len() {
        for i in 0..2 {
            diff = diff.max((a.de[k][i] - b.de[2 * k][i]).abs());
        }
    }
    eprintln!(
        "max |δe(1 ms) − δe(0.5 ms)| = {:.3e} rad (max |δe| {:.3e})",
        diff,
        a.max_de()
    );
    assert!(diff < 0.03 * a.max_de(), "{diff} vs {}", a.max_de());
}

#[test]
fn pid_rejects_a_10_percent_feedforward_error() {
    // The feedforward 10 % short (e.g. an under-estimated payload): alone it
    // lets the arm fall behind by a large angle; the decoupled PID holds the
    // deviation near the rigid-arm estimate |δe| ≈ 0.1 max|ë_nom|/ω_b² and
    // is bringing it back 0.5 s after the motion (the slow integral mode,
    // ω_b/10, is still settling then: final |δe| < ½ max |δe|).
    let s = scene(&[]);
    let g = Gains::from_bandwidth(OMEGA_B, ZETA);
    let pid = closed_loop(&s, Some(g), 0.9, H, T_END, NewtonOptions::default());
    let ff = closed_loop(&s, None, 0.9, H, T_END, NewtonOptions::default());
    let motions = nominal(&s);
    let amax = (0..=1000)
        .map(|k| {
            let (_, _, a) = nominal_at(&motions, k as f64 * 1e-3);
            a[0].abs().max(a[1].abs())
        })
        .fold(0.0, f64::max);
    let estimate = 0.1 * amax / (OMEGA_B * OMEGA_B);
    let last = pid.de.len() - 1;
    eprintln!(
        "90 % feedforward: PID max |δe| = {:.2} mrad (estimate {:.2}), final [{:.3}, {:.3}] mrad; \
         feedforward only max |δe| = {:.1} mrad",
        1e3 * pid.max_de(),
        1e3 * estimate,
        1e3 * pid.de[last][0],
        1e3 * pid.de[last][1],
        1e3 * ff.max_de()
    );
    assert!(ff.max_de() > 0.05, "feedforward only: {}", ff.max_de());
    assert!(
        pid.max_de() < 2.0 * estimate,
        "PID {} vs estimate {estimate}",
        pid.max_de()
    );
    assert!(pid.max_de() < 0.1 * ff.max_de());
    for i in 0..2 {
        assert!(
            pid.de[last][i].abs() < 0.5 * pid.max_de(),
            "final δe = {:?}",
            pid.de[last]
        );
    }
}
