//! The spatial arm's nominal feedforward u0(t) and joint-space mass matrix
//! M̄ee0(t) (FMU outputs `u0[i]`, `Mee[i,j]`, issue 10) against an
//! independent rigid-body inverse dynamics written here: Newton–Euler of the
//! rigid bodies projected on the partial velocities of the joint rates
//! (Kane's form of d'Alembert's principle), with the masses of the scene —
//! two uniform tubes (m = ρA L, transverse inertia m L²/12 + ρI L about the
//! centre, axial ρJ L), the 4 kg motor at E, the 2 kg payload at T, the
//! rank-one drive inertias J a aᵀ (0.5 about z on the base, 0.5 about the
//! shoulder axis on the upper arm, 0.1 about the elbow axis on the
//! forearm) — along the whole nominal motion of the scene (e0, ė0, ë0 of
//! its `line_ik` motions), to 1e-9 relative; M̄ee0 symmetric positive
//! definite along the whole motion.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use flexplant::engine::scene::{load, Overrides};
use flexplant::mechanism::MechanismModel;
use flexplant::perturbation::linearize::NominalMotion;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

type V = [f64; 3];

fn add(a: V, b: V) -> V {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sc(k: f64, a: V) -> V {
    [k * a[0], k * a[1], k * a[2]]
}
fn dot(a: V, b: V) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V, b: V) -> V {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Link length L [m], section data of both tubes, masses and drives.
const L: f64 = 1.0;
const RHO_A: f64 = 2.90990;
const RHO_J: f64 = 1.64591e-3;
const RHO_I: f64 = 8.22956e-4;
const M_MOTOR: f64 = 4.0;
const M_PAYLOAD: f64 = 2.0;
const J_BASE: f64 = 0.5;
const J_SHOULDER: f64 = 0.5;
const J_ELBOW: f64 = 0.1;
const G: V = [0.0, 0.0, -9.81];

/// A rigid body of the inverse dynamics at one instant: mass m, centre c
/// (position, acceleration), inertia tensor about c in the global frame as
/// a function I(x), angular velocity and acceleration, and the partial
/// velocities of c and ω per joint rate.
struct Body {
    m: f64,
    a_c: V,
    inertia: Box<dyn Fn(V) -> V>,
    w: V,
    wd: V,
    dv: [V; 3],
    dw: [V; 3],
}

/// u = τ (3 joint torques) and M (3×3) of the rigid arm at (e, ė, ë):
/// τ_i = Σ_b ∂v_b/∂ė_i · m_b (a_b − g) + ∂ω_b/∂ė_i · (I_b ω̇_b + ω_b × I_b ω_b),
/// M_ij = Σ_b m_b ∂v_b/∂ė_i · ∂v_b/∂ė_j + ∂ω_b/∂ė_i · I_b ∂ω_b/∂ė_j.
fn inverse_dynamics(e: V, ed: V, edd: V) -> (V, [[f64; 3]; 3]) {
    let (psi, t2, t23) = (e[0], e[1], e[1] + e[2]);
    let (psid, t2d, t23d) = (ed[0], ed[1], ed[1] + ed[2]);
    let (psidd, t2dd, t23dd) = (edd[0], edd[1], edd[1] + edd[2]);
    let (c, s) = (psi.cos(), psi.sin());
    let z = [0.0, 0.0, 1.0];
    let u = [c, s, 0.0];
    // shoulder and elbow axis: R_z(ψ) (0, −1, 0); its rate ψ̇ z × a = ψ̇ u
    let a = [s, -c, 0.0];
    let d1 = add(sc(t2.cos(), u), sc(t2.sin(), z));
    let d2 = add(sc(t23.cos(), u), sc(t23.sin(), z));
    let w0 = sc(psid, z);
    let w1 = add(sc(psid, z), sc(t2d, a));
    let w2 = add(sc(psid, z), sc(t23d, a));
    let wd0 = sc(psidd, z);
    let wd1 = add(add(sc(psidd, z), sc(t2dd, a)), sc(t2d * psid, u));
    let wd2 = add(add(sc(psidd, z), sc(t23dd, a)), sc(t23d * psid, u));
    // acceleration of the point r (from a fixed point of the body) on a
    // body turning with (ω, ω̇)
    let acc = |w: V, wd: V, r: V| add(cross(wd, r), cross(w, cross(w, r)));
    let e_pt = sc(L, d1);
    let a_e = acc(w1, wd1, e_pt);
    let a_c1 = acc(w1, wd1, sc(0.5 * L, d1));
    let a_c2 = add(a_e, acc(w2, wd2, sc(0.5 * L, d2)));
    let a_t = add(a_e, acc(w2, wd2, sc(L, d2)));
    // partial angular velocities per (ψ̇, θ̇2, θ̇3)
    let dw1 = [z, a, [0.0; 3]];
    let dw2 = [z, a, a];
    let pv1 = |r: V| [cross(z, r), cross(a, r), [0.0; 3]];
    let pv2 = |r: V| {
        let (pe, pr) = (pv1(e_pt), [cross(z, r), cross(a, r), cross(a, r)]);
        [add(pe[0], pr[0]), add(pe[1], pr[1]), pr[2]]
    };
    let m_link = RHO_A * L;
    let rod = |d: V| -> Box<dyn Fn(V) -> V> {
        let (it, ia) = (m_link * L * L / 12.0 + RHO_I * L, RHO_J * L);
        Box::new(move |x: V| add(sc(it, x), sc((ia - it) * dot(d, x), d)))
    };
    let rank_one =
        |j: f64, ax: V| -> Box<dyn Fn(V) -> V> { Box::new(move |x: V| sc(j * dot(ax, x), ax)) };
    let none = || -> Box<dyn Fn(V) -> V> { Box::new(|_| [0.0; 3]) };
    let zero3 = [[0.0; 3]; 3];
    let bodies = [
        // base drive (no mass)
        Body {
            m: 0.0,
            a_c: [0.0; 3],
            inertia: rank_one(J_BASE, z),
            w: w0,
            wd: wd0,
            dv: zero3,
            dw: [z, [0.0; 3], [0.0; 3]],
        },
        Body {
            m: m_link,
            a_c: a_c1,
            inertia: rod(d1),
            w: w1,
            wd: wd1,
            dv: pv1(sc(0.5 * L, d1)),
            dw: dw1,
        },
        Body {
            m: 0.0,
            a_c: [0.0; 3],
            inertia: rank_one(J_SHOULDER, a),
            w: w1,
            wd: wd1,
            dv: zero3,
            dw: dw1,
        },
        Body {
            m: M_MOTOR,
            a_c: a_e,
            inertia: none(),
            w: w1,
            wd: wd1,
            dv: pv1(e_pt),
            dw: dw1,
        },
        Body {
            m: m_link,
            a_c: a_c2,
            inertia: rod(d2),
            w: w2,
            wd: wd2,
            dv: pv2(sc(0.5 * L, d2)),
            dw: dw2,
        },
        Body {
            m: 0.0,
            a_c: [0.0; 3],
            inertia: rank_one(J_ELBOW, a),
            w: w2,
            wd: wd2,
            dv: zero3,
            dw: dw2,
        },
        Body {
            m: M_PAYLOAD,
            a_c: a_t,
            inertia: none(),
            w: w2,
            wd: wd2,
            dv: pv2(sc(L, d2)),
            dw: dw2,
        },
    ];
    let mut tau = [0.0; 3];
    let mut mm = [[0.0; 3]; 3];
    for b in &bodies {
        let f = sc(b.m, add(b.a_c, sc(-1.0, G)));
        let mom = add((b.inertia)(b.wd), cross(b.w, (b.inertia)(b.w)));
        for i in 0..3 {
            tau[i] += dot(b.dv[i], f) + dot(b.dw[i], mom);
            for j in 0..3 {
                mm[i][j] += b.m * dot(b.dv[i], b.dv[j]) + dot(b.dw[i], (b.inertia)(b.dw[j]));
            }
        }
    }
    (tau, mm)
}

fn scene_path(variant: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/arm3d")
        .join(variant)
}

/// Smallest eigenvalue of a symmetric 3×3 matrix.
fn min_eigenvalue(m: &[[f64; 3]; 3]) -> f64 {
    let a = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
    a.symmetric_eigen().eigenvalues.min()
}

#[test]
fn arm_feedforward_and_joint_mass_matrix_equal_an_independent_newton_euler_along_the_motion() {
    for variant in ["scene.toml", "stiff.toml"] {
        let scene = Scene::load(&scene_path(variant)).expect("scene");
        let ms = load(&scene, &Overrides::default()).expect("mechanism");
        let nominal = NominalMotion::from_scene(&ms).expect("nominal");
        let m = MechanismModel::from_scene(&scene).expect("model");
        let d = m.description();
        let vr = |n: &str| d.value_reference(n).unwrap_or_else(|| panic!("no {n}"));
        let mut values = m.start_values();
        values[vr("fidelity")] = 2.0;
        let mut inst = m.instantiate();
        inst.set_experiment(0.0, Some(2.0));
        inst.initialize(0.0, &mut values).expect("initialize");
        let n = ms.mechanism.n_dofs();
        let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let (h, steps) = (0.005, 400);
        let (mut err_u, mut err_m, mut asym) = (0.0f64, 0.0f64, 0.0f64);
        let mut peaks = [(0.0f64, 0.0f64); 3];
        let mut lowest = (f64::INFINITY, 0.0);
        for k in 0..=steps {
            let t = k as f64 * h;
            if k > 0 {
                inst.do_step(t - h, h, &mut values, &mut NoLog)
                    .expect("step");
            }
            nominal.eval(t, &mut q, &mut qd, &mut qdd);
            let (tau, mref) = inverse_dynamics(
                [q[0], q[1], q[2]],
                [qd[0], qd[1], qd[2]],
                [qdd[0], qdd[1], qdd[2]],
            );
            let u_scale = tau.iter().fold(1.0f64, |a, v| a.max(v.abs()));
            let mut mee = [[0.0; 3]; 3];
            for i in 0..3 {
                let u0 = values[vr(&format!("u0[{}]", i + 1))];
                err_u = err_u.max((u0 - tau[i]).abs() / u_scale);
                if u0.abs() > peaks[i].0.abs() {
                    peaks[i] = (u0, t);
                }
                for j in 0..3 {
                    mee[i][j] = values[vr(&format!("Mee[{},{}]", i + 1, j + 1))];
                }
            }
            let m_scale = mref.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            for i in 0..3 {
                for j in 0..3 {
                    err_m = err_m.max((mee[i][j] - mref[i][j]).abs() / m_scale);
                    asym = asym.max((mee[i][j] - mee[j][i]).abs() / m_scale);
                }
            }
            let lam = min_eigenvalue(&mee);
            if lam < lowest.0 {
                lowest = (lam, t);
            }
        }
        eprintln!(
            "{variant}: max rel. error u0 {err_u:.2e}, Mee {err_m:.2e}, asymmetry {asym:.1e}; peaks u0 [N m] (value, t [s]) {peaks:?}; smallest eigenvalue of Mee {:.5} kg m² at t = {} s",
            lowest.0, lowest.1
        );
        // the peaks |u0_i| of the (verified) reference on a 0.1 ms grid
        let mut fine = [(0.0f64, 0.0f64); 3];
        for k in 0..=20_000 {
            let t = k as f64 * 1e-4;
            nominal.eval(t, &mut q, &mut qd, &mut qdd);
            let (tau, _) = inverse_dynamics(
                [q[0], q[1], q[2]],
                [qd[0], qd[1], qd[2]],
                [qdd[0], qdd[1], qdd[2]],
            );
            for i in 0..3 {
                if tau[i].abs() > fine[i].0.abs() {
                    fine[i] = (tau[i], t);
                }
            }
        }
        eprintln!("{variant}: peaks u0 on 0.1 ms (value [N m], t [s]): {fine:?}");
        assert!(err_u <= 1e-9, "{variant}: u0 error {err_u:e}");
        assert!(err_m <= 1e-9, "{variant}: Mee error {err_m:e}");
        assert!(asym <= 1e-12, "{variant}: Mee asymmetry {asym:e}");
        assert!(lowest.0 > 0.0, "{variant}: Mee positive definite");
    }
}

#[test]
fn independent_inverse_dynamics_holds_the_arm_at_a_against_gravity_by_hand() {
    // at rest at A: u2 = g Σ m x (horizontal lever arms), u3 the forearm's
    let (t2, t23) = (1.299479836719612f64, 1.299479836719612 - 2.598959673439224);
    let (tau, _) = inverse_dynamics([0.0, t2, t23 - t2], [0.0; 3], [0.0; 3]);
    let (x1, x2) = (L * t2.cos(), L * t23.cos());
    let m = RHO_A * L;
    let u2 = 9.81 * (m * x1 / 2.0 + M_MOTOR * x1 + m * (x1 + x2 / 2.0) + M_PAYLOAD * (x1 + x2));
    let u3 = 9.81 * (m * x2 / 2.0 + M_PAYLOAD * x2);
    assert!(tau[0].abs() < 1e-14);
    assert!(
        (tau[1] - u2).abs() < 1e-12 && (tau[2] - u3).abs() < 1e-12,
        "{tau:?} vs {u2}, {u3}"
    );
}
