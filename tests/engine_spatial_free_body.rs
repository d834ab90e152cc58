//! A free flexible spatial body (issue 9, "What must be shown"; spatial.md
//! §4.3): a beam spinning about its middle with an initial 3-D deformation,
//! no gravity, no load, integrated by the nonlinear generalised-α with
//! ρ∞ = 1 (no numerical dissipation). The body hangs on a 6-DOF free joint:
//! a spatial hinge from a fixed ground node whose six relative coordinates
//! (rotation e1 about z, the tilts e2, e3 and the offset e4..e6) are all
//! DOFs without stiffness, so it transmits no force or moment. The engine's
//! DOFs are deformations; the joint is how a free body's rigid motion gets
//! its coordinates.
//!
//! Invariants, computed here from the nodal coordinates and velocities and
//! the section data (independent of the engine's inertia forces): the
//! angular momentum about the origin
//!   L = Σ_ij m_ij x_i × ẋ_j + Σ_nodes R(λ) J_b ω',  ω' = 2 G(λ) λ̇,
//! with m_ij the translational (linear-consistent) mass and J_b the lumped
//! rotary inertia (l0/2) diag(ρJ, ρIy, ρIz) of each adjacent element
//! (spatial.md §4.2; beam along x, orien y: the section axes are global),
//! and the energy T + V.
//!
//! The measure is the model the engine integrates: m_ij is checked entry by
//! entry against the engine's mass matrix, and the kinetic energy
//! ½ Σ m_ij ẋ_i·ẋ_j + ½ Σ ω'ᵀ J_b ω' computed here equals the engine's at
//! every step (1e-12 relative), so the rotary inertia and ω' = 2 G λ̇ (exact
//! while λᵀλ = 1) are the engine's too. That model's Lagrangian is invariant
//! under rigid rotations and the normalisation multipliers act along λ (no
//! moment), so the continuous system conserves L exactly. The discrete one
//! does not: generalised-α with ρ∞ = 1 is the trapezoidal rule on the
//! minimal coordinates, which conserves neither E nor L of this nonlinear
//! system; both err by an O(h²) oscillation (at the frequencies of the
//! beam's bending modes) without a secular drift. The tests separate the
//! two: "deviation" is max_t |L(t) − L0| / |L0|, "drift" the change of the
//! Hann-windowed mean of L − L0 from the first to the second half of the
//! run.

use std::sync::Arc;

use flexplant::engine::element::ElementSpec;
use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::model::{DefClass, MassModel, Mechanism, MechanismBuilder, NodeId};
use flexplant::engine::spatial::SpatialBeamProps;
use flexplant::integrator::GenAlphaParams;

const ID: [f64; 4] = [1.0, 0.0, 0.0, 0.0];
/// Elements of the beam, its length [m], spin rate [rad/s].
const N: usize = 4;
const LENGTH: f64 = 1.0;
const SPIN: f64 = 2.0 * std::f64::consts::PI;

/// ρIz > ρIy: the spin axis z is the axis of the largest moment of inertia
/// (about the intermediate one, ρIy > ρIz, the spin is unstable and the beam
/// tumbles within 5 s, beyond the free joint's tilt coordinates).
fn props() -> SpatialBeamProps {
    SpatialBeamProps {
        ea: 1e7,
        gj: 4.0,
        ei_y: 3.0,
        ei_z: 5.0,
        rho_a: 1.0,
        rho_j: 2e-3,
        rho_iy: 0.8e-3,
        rho_iz: 1.2e-3,
        damping: 0.0,
    }
}

struct FreeBeam {
    mech: Mechanism,
    nodes: Vec<NodeId>,
}

/// Nodes at x = −L/2 … L/2 on the x axis, the free joint at the middle one.
fn free_beam() -> FreeBeam {
    let mut b = MechanismBuilder::new();
    let ground = b.rigid_node("ground", [0.0; 3], ID);
    b.fix_coords(ground, &[true; 7]);
    let nodes: Vec<NodeId> = (0..=N)
        .map(|k| {
            let x = LENGTH * (k as f64 / N as f64 - 0.5);
            b.rigid_node(&format!("n{k}"), [x, 0.0, 0.0], ID)
        })
        .collect();
    let mut classes = vec![DefClass::Flexible; 6];
    classes[0] = DefClass::Joint { actuator: None };
    b.element(
        "free",
        ElementSpec::SpatialHinge {
            axis: [0.0, 0.0, 1.0],
            spring: 0.0,
            damping: 0.0,
            initial_angle: 0.0,
        },
        &[ground, nodes[N / 2]],
        classes,
    );
    for k in 0..N {
        // inextensible (ε1 rigid, with its second-order bending term);
        // torsion and both bendings flexible
        let mut c: [DefClass; 6] = std::array::from_fn(|_| DefClass::Flexible);
        c[0] = DefClass::Rigid;
        b.spatial_beam(
            &format!("b{k}"),
            nodes[k],
            nodes[k + 1],
            props(),
            Some([0.0, 1.0, 0.0]),
            c,
        );
    }
    b.mass_model(MassModel::Consistent);
    let mech = b.build().unwrap();
    FreeBeam { mech, nodes }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// R(λ) = (λ0² − λv·λv) I + 2 λv λvᵀ + 2 λ0 [λv×] (spatial.md §1.1).
fn rotation(l: [f64; 4]) -> [[f64; 3]; 3] {
    let (l0, v) = (l[0], [l[1], l[2], l[3]]);
    let s = l0 * l0 - (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    let skew = [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]];
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            (if i == j { s } else { 0.0 }) + 2.0 * v[i] * v[j] + 2.0 * l0 * skew[i][j]
        })
    })
}

/// Body angular velocity ω' = 2 G(λ) λ̇, G = [−λv, λ0 I − [λv×]].
fn body_omega(l: [f64; 4], ld: [f64; 4]) -> [f64; 3] {
    let v = [l[1], l[2], l[3]];
    let vd = [ld[1], ld[2], ld[3]];
    let c = cross(v, vd);
    std::array::from_fn(|i| 2.0 * (-v[i] * ld[0] + l[0] * vd[i] - c[i]))
}

/// Principal rotary inertia (body frame = global initial frame) lumped at
/// node k [kg m²]: half of each adjacent element.
fn node_inertia(k: usize) -> [f64; 3] {
    let p = props();
    let half = 0.5 * LENGTH / N as f64;
    let adjacent = (k > 0) as usize + (k < N) as usize;
    [p.rho_j, p.rho_iy, p.rho_iz].map(|r| adjacent as f64 * half * r)
}

struct Invariants {
    momentum: [f64; 3],
    kinetic: f64,
    /// max over the free nodes of |λᵀλ − 1|.
    norm_error: f64,
}

fn invariants(fb: &FreeBeam, x: &[f64], xd: &[f64]) -> Invariants {
    let mech = &fb.mech;
    let nc = mech.n_coords();
    let m = mech.mass_matrix();
    let mut momentum = [0.0; 3];
    let mut kinetic = 0.0;
    let pos = |n: NodeId, v: &[f64]| mech.node_position(n).map(|c| v[c.unwrap()]);
    for &a in &fb.nodes {
        let ca = mech.node_position(a).map(|c| c.unwrap());
        for &b in &fb.nodes {
            let cb = mech.node_position(b).map(|c| c.unwrap());
            let mab = m[ca[0] * nc + cb[0]];
            for i in 0..3 {
                for j in 0..3 {
                    let mij = m[ca[i] * nc + cb[j]];
                    let expect = if i == j { mab } else { 0.0 };
                    assert_eq!(mij, expect, "translational mass not m ⊗ I3");
                }
            }
            let (xa, vb, va) = (pos(a, x), pos(b, xd), pos(a, xd));
            let l = cross(xa, vb);
            for i in 0..3 {
                momentum[i] += mab * l[i];
                kinetic += 0.5 * mab * va[i] * vb[i];
            }
        }
    }
    let mut norm_error = 0.0f64;
    for (k, &n) in fb.nodes.iter().enumerate() {
        let c = mech.node_coords(n).start + 3;
        let l: [f64; 4] = std::array::from_fn(|i| x[c + i]);
        let ld: [f64; 4] = std::array::from_fn(|i| xd[c + i]);
        norm_error = norm_error.max((l.iter().map(|v| v * v).sum::<f64>() - 1.0).abs());
        let w = body_omega(l, ld);
        let j = node_inertia(k);
        let jw: [f64; 3] = std::array::from_fn(|i| j[i] * w[i]);
        let r = rotation(l);
        for i in 0..3 {
            momentum[i] += (0..3).map(|a| r[i][a] * jw[a]).sum::<f64>();
            kinetic += 0.5 * w[i] * jw[i];
        }
    }
    Invariants {
        momentum,
        kinetic,
        norm_error,
    }
}

/// Index of the DOF of deformation `local` of element `name`.
fn dof(mech: &Mechanism, name: &str, local: usize) -> usize {
    let e = mech.element_id(name).unwrap();
    mech.dofs()
        .iter()
        .position(|d| d.element == e && d.local == local)
        .unwrap_or_else(|| panic!("{name}[{local}] is no DOF"))
}

/// Errors of the invariants over ten spin periods.
struct Run {
    /// Ten spin periods [s].
    duration: f64,
    /// max_t |E − E0| / E0.
    energy: f64,
    /// max_t |L − L0| / |L0|.
    momentum: f64,
    /// Change of the Hann-windowed mean of (E − E0) / E0 from the first to
    /// the second half of the run.
    energy_drift: f64,
    /// The same for (L − L0) / |L0| (Euclidean norm of the change).
    momentum_drift: f64,
    /// max_t |λᵀλ − 1| over the free nodes.
    norm: f64,
}

/// Hann-weighted means of the rows of `v` over the first and the second
/// half (a window that fades to zero at both ends: an oscillation of many
/// cycles averages out to O(1/cycles³), a drift does not).
fn half_means<const K: usize>(v: &[[f64; K]]) -> ([f64; K], [f64; K]) {
    let half = v.len() / 2;
    let mean = |part: &[[f64; K]]| {
        let n = part.len() as f64;
        let (mut s, mut ws) = ([0.0; K], 0.0);
        for (i, r) in part.iter().enumerate() {
            let w = (std::f64::consts::PI * (i as f64 + 0.5) / n).sin().powi(2);
            ws += w;
            for k in 0..K {
                s[k] += w * r[k];
            }
        }
        s.map(|x| x / ws)
    };
    (mean(&v[..half]), mean(&v[half..]))
}

/// Spinning at SPIN about z with a tilt rate (about y: L is off the z axis
/// by 3 %) and a drift, bent smoothly in both planes and twisted (1.6 % of
/// the energy elastic), integrated with the fixed step h [s] over ten spin
/// periods with the Newton tolerance (atol = rtol) `newton_tol`. A moment
/// τ = `rate` |L0| [N m] about z on the joint's rotation e1 makes L change
/// at the relative rate `rate` [1/s] (0: a free body).
fn spin(h: f64, newton_tol: f64, rate: f64) -> Run {
    let fb = free_beam();
    let mech = Arc::new(fb.mech.clone());
    let n = mech.n_dofs();
    let (mut q, mut qd) = (vec![0.0; n], vec![0.0; n]);
    qd[dof(&mech, "free", 0)] = SPIN;
    qd[dof(&mech, "free", 2)] = 0.05 * SPIN;
    qd[dof(&mech, "free", 4)] = 0.03;
    let l0 = LENGTH / N as f64;
    // a smooth initial shape: uniform curvature [1/m] about y (ε3 = ε4 =
    // κ l0²/2) and z (ε5, ε6) and a uniform twist [rad/m] (ε2 = l0 Δφ)
    let (ky, kz, twist) = (0.06, -0.09, 0.03);
    for k in 0..N {
        let b = format!("b{k}");
        q[dof(&mech, &b, 1)] = l0 * twist * l0;
        for (local, kappa) in [(2, ky), (3, ky), (4, kz), (5, kz)] {
            q[dof(&mech, &b, local)] = kappa * l0 * l0 / 2.0;
        }
    }
    let params = GenAlphaParams::from_rho_inf(1.0).unwrap();
    let opts = NewtonOptions {
        atol: newton_tol,
        rtol: newton_tol,
        ..NewtonOptions::default()
    };
    let mut sim = Simulator::new(mech.clone(), params, opts, 0.0).unwrap();
    sim.set_state(0.0, &q, &qd).unwrap();
    let st = sim.state();
    let i0 = invariants(&fb, &st.x, &st.xd);
    let (t0, v0) = sim.energy();
    let e0 = t0 + v0;
    assert!(
        v0 > 0.01 * e0,
        "the initial deformation stores energy: {v0}"
    );
    let l0n = i0.momentum.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        i0.momentum[0].hypot(i0.momentum[1]) > 1e-2 * l0n,
        "L is along the spin axis"
    );
    let torque = rate * l0n;
    if torque != 0.0 {
        let mut f = vec![0.0; n];
        f[dof(&mech, "free", 0)] = torque;
        sim.set_dof_forces(&f).unwrap();
        sim.reaccelerate().unwrap();
    }
    let steps = (10.0 * 2.0 * std::f64::consts::PI / SPIN / h).round() as usize;
    let mut d = Run {
        duration: steps as f64 * h,
        energy: 0.0,
        momentum: 0.0,
        energy_drift: 0.0,
        momentum_drift: 0.0,
        norm: i0.norm_error,
    };
    let mut de = Vec::with_capacity(steps + 1);
    let mut dl = Vec::with_capacity(steps + 1);
    de.push([0.0]);
    dl.push([0.0; 3]);
    for step in 0..=steps {
        if step > 0 {
            sim.step(h).unwrap();
        }
        let st = sim.state();
        let inv = invariants(&fb, &st.x, &st.xd);
        let (t, v) = sim.energy();
        // the measure is the engine's model at every state, not only at t0
        assert!(
            (inv.kinetic - t).abs() <= 1e-12 * t,
            "step {step}: kinetic energy here {} vs engine {t}",
            inv.kinetic
        );
        if step == 0 {
            continue;
        }
        let e = ((t + v) - e0) / e0;
        let l: [f64; 3] = std::array::from_fn(|i| (inv.momentum[i] - i0.momentum[i]) / l0n);
        d.energy = d.energy.max(e.abs());
        d.momentum = d.momentum.max(l.iter().map(|v| v * v).sum::<f64>().sqrt());
        d.norm = d.norm.max(inv.norm_error);
        de.push([e]);
        dl.push(l);
    }
    let (a, b) = half_means(&de);
    d.energy_drift = (b[0] - a[0]).abs();
    let (a, b) = half_means(&dl);
    d.momentum_drift = (0..3).map(|i| (b[i] - a[i]).powi(2)).sum::<f64>().sqrt();
    println!(
        "h = {h:.1e} s, {steps} steps, Newton tol {newton_tol:.0e}, torque {torque:.1e} N m \
         (V0/E0 = {:.2e}): \
         energy deviation {:.2e} drift {:.1e}, |L| deviation {:.2e} drift {:.1e}, \
         max |λᵀλ − 1| {:.1e}",
        v0 / e0,
        d.energy,
        d.energy_drift,
        d.momentum,
        d.momentum_drift,
        d.norm
    );
    d
}

/// Newton tolerance of the run whose drift is asserted: at 1e-10 the
/// residual Newton error moved the windowed mean of L by 3.7e-8 at
/// h = 5e-4 s under the former Newton test (on β' Δq̈, β' ∝ h²); from 1e-12
/// on it is the integrator's. (The deviations do not
/// depend on it: the runs asserting only them use 1e-10.)
const TIGHT: f64 = 1e-12;

/// The issue's three bounds at h = 5e-4 s over ten periods: energy
/// deviation ≤ 1e-5, |λ|² − 1 ≤ 1e-12 at every step, angular momentum
/// drift ≤ 1e-8. The deviations of both invariants are the trapezoidal
/// rule's O(h²) oscillation: they fall by 4 from h = 1e-3 to 5e-4 (a defect
/// of the model, e.g. a missing inertia term or a moment from the
/// normalisation multipliers, would leave an h-independent floor), and
/// their windowed means move by less than 2 % of them (a linear drift
/// moves it by half its deviation). L's deviation itself meets 1e-8 only
/// at a step 50 times smaller (the long test below).
#[test]
fn free_spinning_flexible_beam_conserves_energy_to_1e5_euler_norm_to_1e12_and_angular_momentum_drift_to_1e8(
) {
    let fine = spin(5e-4, TIGHT, 0.0);
    assert!(fine.energy <= 1e-5, "energy deviation {:e}", fine.energy);
    assert!(fine.norm <= 1e-12, "|λ|² − 1 = {:e}", fine.norm);
    assert!(
        fine.momentum_drift <= 1e-8,
        "angular momentum drift {:e}",
        fine.momentum_drift
    );
    let coarse = spin(1e-3, 1e-10, 0.0);
    for (what, a, b, drift) in [
        ("energy", coarse.energy, fine.energy, fine.energy_drift),
        (
            "angular momentum",
            coarse.momentum,
            fine.momentum,
            fine.momentum_drift,
        ),
    ] {
        let ratio = a / b;
        println!(
            "{what}: deviation(h) / deviation(h/2) = {ratio:.2}, drift / deviation = {:.1e}",
            drift / b
        );
        assert!(
            (3.5..4.6).contains(&ratio),
            "{what} deviation is not O(h²): {a:e} at 1e-3, {b:e} at 5e-4"
        );
        assert!(
            drift <= 2e-2 * b,
            "{what} drifts: windowed mean moves by {drift:e}, deviation {b:e}"
        );
    }
}

/// The drift measure sees a drift: a constant moment τ about z makes L_z
/// grow as τ t, so the windowed means of the two halves differ by τ T / 2
/// (T = ten periods). With τ chosen for 5e-6 relative (about 30 times the
/// free body's own windowed change at h = 1e-3 s), the measure returns it
/// within 10 %.
#[test]
fn angular_momentum_drift_measure_returns_the_drift_of_a_constant_moment() {
    let expect = 5e-6;
    let duration = 10.0 * 2.0 * std::f64::consts::PI / SPIN;
    let rate = 2.0 * expect / duration;
    let run = spin(1e-3, 1e-10, rate);
    let expect = rate * run.duration / 2.0;
    assert!(
        (run.momentum_drift - expect).abs() <= 0.1 * expect,
        "drift {:e}, expected {expect:e}",
        run.momentum_drift
    );
}

/// The issue's bounds on the deviations themselves: with h = 1e-5 s the
/// trapezoidal rule's O(h²) oscillation of L falls below 1e-8 over the ten
/// periods, at the engine's default Newton tolerance (1e-10). Before the
/// Newton test measured the acceleration increment over max(h, time_scale)
/// (`NewtonOptions::time_scale`) it was on β' Δq̈ with β' = h²/4: at this h
/// 1e-10 accepted one iteration with a stale iteration matrix, the
/// invariants erred by 2e-4, and this run needed 1e-15.
#[test]
#[ignore = "long: 10⁶ steps, minutes in release; run with -- --ignored"]
fn free_spinning_flexible_beam_deviations_within_the_issue_bounds_at_h_1e5() {
    let run = spin(1e-5, 1e-10, 0.0);
    assert!(run.energy <= 1e-5, "energy deviation {:e}", run.energy);
    assert!(run.norm <= 1e-12, "|λ|² − 1 = {:e}", run.norm);
    assert!(
        run.momentum <= 1e-8,
        "angular momentum deviation {:e}",
        run.momentum
    );
}
