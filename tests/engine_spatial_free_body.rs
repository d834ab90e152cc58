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
//! and the energy T + V (T cross-checked against the engine's at t0).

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
        gj: std::env::var("GJ")
            .map(|v| v.parse().unwrap())
            .unwrap_or(4.0),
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

/// Maximum drifts over ten spin periods.
struct Drift {
    /// |E − E0| / E0.
    energy: f64,
    /// |L − L0| / |L0|.
    momentum: f64,
    /// |λᵀλ − 1| over the free nodes.
    norm: f64,
}

/// Spinning at SPIN about z with a tilt rate (about y: L is off the z axis
/// by 3 %) and a drift, bent smoothly in both planes and twisted (1.6 % of
/// the energy elastic), integrated with the fixed step h [s] over ten spin
/// periods.
fn spin(h: f64) -> Drift {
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
        atol: 1e-10,
        rtol: 1e-10,
        ..NewtonOptions::default()
    };
    let mut sim = Simulator::new(mech.clone(), params, opts, 0.0).unwrap();
    sim.set_state(0.0, &q, &qd).unwrap();
    let st = sim.state();
    let i0 = invariants(&fb, &st.x, &st.xd);
    let (t0, v0) = sim.energy();
    let e0 = t0 + v0;
    assert!(
        (i0.kinetic - t0).abs() <= 1e-12 * t0,
        "kinetic energy: here {} vs engine {t0}",
        i0.kinetic
    );
    assert!(
        v0 > 0.01 * e0,
        "the initial deformation stores energy: {v0}"
    );
    let l0n = i0.momentum.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        i0.momentum[0].hypot(i0.momentum[1]) > 1e-2 * l0n,
        "L is along the spin axis"
    );
    let steps = (10.0 * 2.0 * std::f64::consts::PI / SPIN / h).round() as usize;
    let mut d = Drift {
        energy: 0.0,
        momentum: 0.0,
        norm: i0.norm_error,
    };
    for _ in 0..steps {
        sim.step(h).unwrap();
        let st = sim.state();
        let inv = invariants(&fb, &st.x, &st.xd);
        let (t, v) = sim.energy();
        d.energy = d.energy.max(((t + v) - e0).abs() / e0);
        let dl = (0..3)
            .map(|i| (inv.momentum[i] - i0.momentum[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        d.momentum = d.momentum.max(dl / l0n);
        d.norm = d.norm.max(inv.norm_error);
    }
    println!(
        "h = {h:.1e} s, {steps} steps (V0/E0 = {:.2e}): energy drift {:.2e}, |L| drift {:.2e}, max |λᵀλ − 1| {:.1e}",
        v0 / e0,
        d.energy,
        d.momentum,
        d.norm
    );
    d
}

/// Generalised-α with ρ∞ = 1 is the trapezoidal rule (α_m = α_f = ½, β = ¼,
/// γ = ½): it conserves neither E nor L exactly on this nonlinear system,
/// its errors oscillate with the vibration at O(h²). Measured over ten
/// periods (energy, |L| drift): h = 2e-3: 1.6e-4, 6.4e-4; 1e-3: 2.2e-5,
/// 9.2e-5; 5e-4: 5.3e-6, 2.3e-5; 2.5e-4: 1.4e-6, 5.8e-6. So the claims
/// hold at h = 5e-4 s for the energy (≤ 1e-5) and |λ|² − 1 (≤ 1e-12);
/// |L| ≤ 1e-8 would need h ≈ 1e-5 s (10⁶ steps), so for L the test shows
/// that the drift vanishes as h² (the model conserves L; a model error
/// would leave a floor): halving h divides both drifts by 4.
#[test]
fn free_spinning_flexible_beam_conserves_energy_and_euler_norm_and_momentum_drift_vanishes_as_h2() {
    let fine = spin(5e-4);
    assert!(fine.energy <= 1e-5, "energy drift {:e}", fine.energy);
    assert!(fine.norm <= 1e-12, "|λ|² − 1 = {:e}", fine.norm);
    let coarse = spin(1e-3);
    for (what, a, b) in [
        ("energy", coarse.energy, fine.energy),
        ("angular momentum", coarse.momentum, fine.momentum),
    ] {
        let ratio = a / b;
        println!("{what}: drift(h) / drift(h/2) = {ratio:.2}");
        assert!(
            (3.5..4.6).contains(&ratio),
            "{what} drift is not O(h²): {a:e} at 1e-3, {b:e} at 5e-4"
        );
    }
    assert!(fine.momentum <= 5e-5, "|L| drift {:e}", fine.momentum);
}
