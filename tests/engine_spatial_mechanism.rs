//! Spatial elements through the engine: built by the mechanism builder on
//! spatial rigid nodes (each free node with its Euler-parameter
//! normalisation), solved by the statics and the nonlinear integrator.
//! References: PL³/(3EI) in both planes (Euler–Bernoulli, one element is
//! exact for a tip load) and the same mechanism built planar. Global nodal
//! moments on Euler nodes (f_λ = 2 E(λ)ᵀM): tip torque TL/GJ and the
//! per-element sine law T = (GJ/2l0) sin 2φ, tip bending moments ML/EI and
//! ML²/(2EI) in both planes, the rigid-body rotation θ̈ = M·a/(aᵀJa) about a
//! fixed axis, and the load stiffness against central differences.

use std::sync::Arc;

mod engine_support;

use flexplant::engine::dynamics::{Evaluator, Inputs};
use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::model::{
    BeamProps, DefClass, MassModel, Mechanism, MechanismBuilder, NodeKind,
};
use flexplant::engine::spatial::SpatialBeamProps;
use flexplant::engine::statics::{solve_static, StaticOptions};
use flexplant::integrator::GenAlphaParams;

const ID: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

fn props() -> SpatialBeamProps {
    SpatialBeamProps {
        ea: 1e7,
        gj: 80.0,
        ei_y: 30.0,
        ei_z: 50.0,
        rho_a: 1.0,
        rho_j: 2e-3,
        rho_iy: 1e-3,
        rho_iz: 1e-3,
        damping: 0.0,
    }
}

#[test]
fn spatial_cantilever_tip_loads_bend_by_pl3_over_3ei_in_each_plane() {
    let l = 1.3;
    for (force, ei, k) in [([0.0, 1e-3, 0.0], 50.0, 1), ([0.0, 0.0, 1e-3], 30.0, 2)] {
        let mut b = MechanismBuilder::new();
        let root = b.rigid_node("root", [0.0; 3], ID);
        b.fix_coords(root, &[true; 7]);
        let tip = b.rigid_node("tip", [l, 0.0, 0.0], ID);
        b.spatial_beam(
            "beam",
            root,
            tip,
            props(),
            Some([0.0, 1.0, 0.0]),
            std::array::from_fn(|_| DefClass::Flexible),
        );
        b.load_3d(tip, force, [0.0; 3]);
        let mech = b.build().unwrap();
        // the free tip's normalisation is the last element (one rigid
        // deformation): 7 free coordinates = 6 beam + 1 normalisation
        assert_eq!(mech.n_free(), 7);
        assert_eq!(mech.elements().last().unwrap().name, "tip/norm");
        let sol = solve_static(&mech, 0.0, &[], StaticOptions::default()).unwrap();
        let c = mech.node_position(tip);
        let delta = sol.x[c[k].unwrap()];
        let expect = 1e-3 * l.powi(3) / (3.0 * ei);
        let lam: f64 = (3..7).map(|i| sol.x[i + 7] * sol.x[i + 7]).sum();
        println!(
            "δ = {delta:e} m vs PL³/3EI = {expect:e}, |λ|² − 1 = {:e}",
            lam - 1.0
        );
        assert!((delta / expect - 1.0).abs() < 1e-6, "{delta} vs {expect}");
        assert!((lam - 1.0).abs() < 1e-12);
    }
}

/// A flexible pendulum swinging in the x-y plane under gravity −y: a hinge
/// about z at the origin and two beams; spatial (rigid nodes, spatial hinge
/// and beams with the out-of-plane deformations free) or planar.
fn pendulum(spatial: bool) -> Mechanism {
    let mut b = MechanismBuilder::new();
    let p = props();
    let n = 2;
    let node = |b: &mut MechanismBuilder, name: &str, x: f64| {
        if spatial {
            b.rigid_node(name, [x, 0.0, 0.0], ID)
        } else {
            b.node(name, x, 0.0, 0.0)
        }
    };
    let top = node(&mut b, "top", 0.0);
    let n0 = node(&mut b, "n0", 0.0);
    let joint = DefClass::Joint { actuator: None };
    if spatial {
        b.fix_coords(top, &[true; 7]);
        b.spatial_hinge("pivot", top, n0, [0.0, 0.0, 1.0], joint);
    } else {
        b.fix(top, true, true, true);
        b.hinge("pivot", top, n0, joint);
    }
    let mut prev = n0;
    for k in 1..=n {
        let nd = node(&mut b, &format!("n{k}"), k as f64 / n as f64);
        if spatial {
            b.spatial_beam(
                &format!("b{k}"),
                prev,
                nd,
                p,
                Some([0.0, 1.0, 0.0]),
                std::array::from_fn(|_| DefClass::Flexible),
            );
        } else {
            let mut bp = BeamProps::new(p.ea, p.ei_z, p.rho_a);
            bp.rho_i = p.rho_iz;
            b.beam(
                &format!("b{k}"),
                prev,
                nd,
                bp,
                [DefClass::Flexible, DefClass::Flexible, DefClass::Flexible],
            );
        }
        prev = nd;
    }
    b.gravity([0.0, -9.81]);
    b.mass_model(MassModel::Consistent);
    b.output("tip", prev);
    b.build().unwrap()
}

#[test]
fn spatial_pendulum_swinging_in_plane_follows_the_planar_one() {
    let (ms, mp) = (Arc::new(pendulum(true)), Arc::new(pendulum(false)));
    assert_eq!(ms.node_kind(ms.outputs()[0].node), NodeKind::SpatialRigid);
    let params = GenAlphaParams::from_rho_inf(0.9).unwrap();
    let mut ss = Simulator::new(ms.clone(), params, NewtonOptions::default(), 0.0).unwrap();
    let mut sp = Simulator::new(mp.clone(), params, NewtonOptions::default(), 0.0).unwrap();
    let (ts, tp) = (
        ms.node_position(ms.outputs()[0].node),
        mp.node_position(mp.outputs()[0].node),
    );
    let (mut worst, mut out_of_plane, mut norm) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..400 {
        ss.step(1e-3).unwrap();
        sp.step(1e-3).unwrap();
        let (xs, xp) = (&ss.state().x, &sp.state().x);
        for k in 0..2 {
            worst = worst.max((xs[ts[k].unwrap()] - xp[tp[k].unwrap()]).abs());
        }
        out_of_plane = out_of_plane.max(xs[ts[2].unwrap()].abs());
        for node in 1..ms.n_nodes() {
            let c = ms.node_coords(flexplant::engine::model::NodeId(node));
            let l2: f64 = c.skip(3).map(|i| xs[i] * xs[i]).sum();
            norm = norm.max((l2 - 1.0).abs());
        }
    }
    // the joint angles agree (e1 of the spatial hinge, φ of the planar one)
    let (es, ep) = (ss.state().q[0], sp.state().q[0]);
    println!(
        "tip difference {worst:e} m, out of plane {out_of_plane:e} m, ||λ|² − 1| {norm:e}, \
         e {es} vs {ep}"
    );
    assert!(ep < -0.5, "the pendulum swings ({ep} rad)");
    assert!(worst < 1e-8, "tip differs by {worst} m");
    assert!((es - ep).abs() < 1e-8);
    assert_eq!(out_of_plane, 0.0);
    // the kinematics holds e_n = ½(|λ|² − 1) to its tolerance 1e-12 m·scale
    assert!(norm < 2e-12);
}

// ------------------------------------------------------------ nodal moments

/// A cantilever along x of `n` spatial beams (total length L = 1.3 m, props
/// above: GJ = 80, EIy = 30, EIz = 50 [N m²]) clamped at the root, with the
/// global moment `moment` [N m] (and no force) on the tip.
fn moment_cantilever(n: usize, moment: [f64; 3]) -> (Mechanism, flexplant::engine::model::NodeId) {
    let l = 1.3;
    let mut b = MechanismBuilder::new();
    let root = b.rigid_node("root", [0.0; 3], ID);
    b.fix_coords(root, &[true; 7]);
    let mut prev = root;
    for k in 1..=n {
        let nd = b.rigid_node(&format!("n{k}"), [l * k as f64 / n as f64, 0.0, 0.0], ID);
        b.spatial_beam(
            &format!("b{k}"),
            prev,
            nd,
            props(),
            Some([0.0, 1.0, 0.0]),
            std::array::from_fn(|_| DefClass::Flexible),
        );
        prev = nd;
    }
    b.load_3d(prev, [0.0; 3], moment);
    (b.build().unwrap(), prev)
}

/// Static tip position and Euler parameters of [`moment_cantilever`].
fn tip_under_moment(n: usize, moment: [f64; 3], steps: usize) -> ([f64; 3], [f64; 4]) {
    let (mech, tip) = moment_cantilever(n, moment);
    assert_eq!(mech.moments().len(), 1);
    let opts = StaticOptions {
        load_steps: steps,
        ..StaticOptions::default()
    };
    let sol = solve_static(&mech, 0.0, &[], opts).unwrap();
    let c = mech.node_coords(tip).start;
    (
        std::array::from_fn(|k| sol.x[c + k]),
        std::array::from_fn(|k| sol.x[c + 3 + k]),
    )
}

#[test]
fn tip_torque_about_the_axis_twists_by_tl_over_gj_and_by_the_sine_law_per_element() {
    let (l, gj, n) = (1.3, props().gj, 4);
    // small torque: φ = TL/GJ (linear theory)
    let t = 1e-3;
    let (r, lam) = tip_under_moment(n, [t, 0.0, 0.0], 1);
    let phi = 2.0 * lam[1].atan2(lam[0]);
    println!("T = {t}: φ = {phi:e} rad vs TL/GJ = {:e}", t * l / gj);
    assert!((phi / (t * l / gj) - 1.0).abs() < 1e-8, "φ = {phi:e}");
    assert!(lam[2].abs() < 1e-14 && lam[3].abs() < 1e-14);
    assert!((r[0] - l).abs() < 1e-14 && r[1].abs() < 1e-14 && r[2].abs() < 1e-14);
    // large torque: each element carries T = (GJ/2l0) sin 2φ_e (spec §2.5),
    // so φ = n·½ asin(2 T l0/GJ); the moment stays along the twisted axis
    let t = 40.0;
    let l0 = l / n as f64;
    let (_, lam) = tip_under_moment(n, [t, 0.0, 0.0], 4);
    let phi = 2.0 * lam[1].atan2(lam[0]);
    let expect = n as f64 * 0.5 * (2.0 * t * l0 / gj).asin();
    println!(
        "T = {t}: φ = {phi} rad vs n·½asin(2Tl0/GJ) = {expect} (TL/GJ = {})",
        t * l / gj
    );
    assert!((phi - expect).abs() < 1e-11, "{phi} vs {expect}");
    assert!((phi - t * l / gj).abs() > 0.01, "the sine law is visible");
}

#[test]
fn tip_bending_moments_rotate_by_ml_over_ei_and_deflect_by_ml2_over_2ei_in_both_planes() {
    // EIz = 50 (about z: deflection along +y), EIy = 30 (about y: deflection
    // along −z); a swapped pairing gives 5/3 of the rotation
    let (l, m) = (1.3, 1e-4);
    for n in [1, 3] {
        let (r, lam) = tip_under_moment(n, [0.0, 0.0, m], 1);
        let ei = props().ei_z;
        let rot = 2.0 * lam[3].atan2(lam[0]);
        let (th, d) = (m * l / ei, m * l * l / (2.0 * ei));
        println!(
            "n = {n}, Mz: rotation {rot:e} vs {th:e}, δy {:e} vs {d:e}",
            r[1]
        );
        assert!((rot / th - 1.0).abs() < 1e-7, "rotation {rot:e} vs {th:e}");
        assert!((r[1] / d - 1.0).abs() < 1e-7, "δy {:e} vs {d:e}", r[1]);
        assert!(r[2].abs() < 1e-20 && lam[1].abs() < 1e-20 && lam[2].abs() < 1e-20);
        let (r, lam) = tip_under_moment(n, [0.0, m, 0.0], 1);
        let ei = props().ei_y;
        let rot = 2.0 * lam[2].atan2(lam[0]);
        let (th, d) = (m * l / ei, m * l * l / (2.0 * ei));
        println!(
            "n = {n}, My: rotation {rot:e} vs {th:e}, δz {:e} vs {:e}",
            r[2], -d
        );
        assert!((rot / th - 1.0).abs() < 1e-7, "rotation {rot:e} vs {th:e}");
        // a rotation about +y moves the tip towards −z
        assert!((-r[2] / d - 1.0).abs() < 1e-7, "δz {:e} vs {:e}", r[2], -d);
        assert!(r[1].abs() < 1e-20 && lam[1].abs() < 1e-20 && lam[3].abs() < 1e-20);
    }
}

/// A bent spatial chain (a sprung hub hinge about a skew axis, three
/// beams with the default section axes) with a tip force and, if `moments`,
/// global moments in generic directions on the tip and on the first beam
/// node, for the tangent checks; gravity −z and the mass model `mass`.
fn moment_chain(moments: bool, mass: MassModel) -> Mechanism {
    let mut b = MechanismBuilder::new();
    let base = b.rigid_node("base", [0.0; 3], ID);
    b.fix_coords(base, &[true; 7]);
    let hub = b.rigid_node("hub", [0.0; 3], ID);
    let h = b.spatial_hinge(
        "hub",
        base,
        hub,
        [0.3, -0.2, 1.0],
        DefClass::Joint { actuator: Some(0) },
    );
    b.hinge_spring(h, 40.0, 0.0);
    let pts = [[0.4, 0.1, 0.05], [0.7, 0.35, -0.1], [0.9, 0.5, 0.2]];
    let mut nodes = vec![hub];
    for (k, p) in pts.iter().enumerate() {
        let nd = b.rigid_node(&format!("n{k}"), *p, ID);
        b.spatial_beam(
            &format!("b{k}"),
            nodes[k],
            nd,
            props(),
            None,
            std::array::from_fn(|_| DefClass::Flexible),
        );
        nodes.push(nd);
    }
    b.load_3d(nodes[3], [0.3, -0.5, 0.8], [0.0; 3]);
    if moments {
        b.load_3d(nodes[3], [0.0; 3], [1.5, -2.0, 0.7]);
        b.load_3d(nodes[1], [0.0; 3], [-0.4, 0.9, 1.1]);
    }
    b.gravity_3d([0.0, 0.0, -9.81]);
    b.mass_model(mass);
    b.build().unwrap()
}

/// The residual R(q, 0, 0) at q, its kinematics started from `ev`'s.
fn static_residual(mech: &Mechanism, ev: &mut Evaluator<f64>, q: &[f64], u: &[f64]) -> Vec<f64> {
    let n = q.len();
    let zero = vec![0.0; n];
    let mut r = vec![0.0; n];
    let inp = Inputs {
        t: 0.0,
        u,
        load_scale: 1.0,
    };
    ev.residual(mech, q, &zero, &zero, inp, &mut r).unwrap();
    r
}

#[test]
fn moment_load_stiffness_matches_central_differences_and_enters_g0() {
    let c = MassModel::Consistent;
    let (mm, m0) = (moment_chain(true, c), moment_chain(false, c));
    assert_eq!(mm.moments().len(), 2);
    let n = mm.n_dofs();
    assert_eq!(n, 1 + 3 * 6);
    let u = [0.2];
    // a deformed, rotated state (the moments' generalised forces 2 E(λ)ᵀM
    // change with λ)
    let q: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 {
                0.7
            } else {
                0.02 * ((k * 7 % 11) as f64 - 5.0) / 5.0
            }
        })
        .collect();
    let zero = vec![0.0; n];
    let k_of = |mech: &Mechanism| {
        let (ev, tan, split) = engine_support::tangent_and_split(mech, &q, &zero, &zero, &u);
        // central differences of the residual, h = 1e-6 [m, rad]
        let h = 1e-6;
        let mut fd = vec![0.0; n * n];
        for j in 0..n {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let mut e = ev.clone();
            let rp = static_residual(mech, &mut e, &qp, &u);
            let mut e = ev.clone();
            let rm = static_residual(mech, &mut e, &qm, &u);
            for i in 0..n {
                fd[i * n + j] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        (tan.k, fd, split)
    };
    let (km, fdm, split) = k_of(&mm);
    let (k0, fd0, _) = k_of(&m0);
    let max = |v: &[f64]| v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    // the moments' part of the tangent: K_M − K_0 against its FD twin
    let dk: Vec<f64> = km.iter().zip(&k0).map(|(a, b)| a - b).collect();
    let dfd: Vec<f64> = fdm.iter().zip(&fd0).map(|(a, b)| a - b).collect();
    let err: Vec<f64> = dk.iter().zip(&dfd).map(|(a, b)| a - b).collect();
    let (e_part, e_full) = (
        max(&err) / max(&dk),
        max(&km.iter().zip(&fdm).map(|(a, b)| a - b).collect::<Vec<_>>()) / max(&km),
    );
    println!(
        "moments' tangent part: max {:.3e}, FD error {e_part:.2e} relative; full K error {e_full:.2e}",
        max(&dk)
    );
    assert!(
        max(&dk) > 1e-2 * max(&km).min(1e3),
        "the moments change the tangent"
    );
    assert!(e_part < 1e-6, "{e_part:e}");
    assert!(e_full < 1e-7, "{e_full:e}");
    // at rest K = Kεε + G0 (+ N0 = 0): the load stiffness is in G0
    let sum: Vec<f64> = (0..n * n)
        .map(|e| split.elastic[e] + split.geometric[e] + split.dynamic[e])
        .collect();
    let e_split = max(&sum.iter().zip(&km).map(|(a, b)| a - b).collect::<Vec<_>>()) / max(&km);
    println!("Kεε + G0 + N0 vs K: {e_split:.2e} relative");
    assert!(e_split < 1e-12, "{e_split:e}");
}

#[test]
fn global_moment_spins_a_body_on_a_skew_hinge_at_its_axial_part_over_the_axial_inertia() {
    // a rigid body on a hinge about the unit axis a (skew), inertia tensor J
    // (body frame = global at t = 0), a constant global moment M: the angular
    // momentum about the fixed axis gives θ̈ = M·a / (aᵀJa) exactly (R a = a),
    // θ(t) = ½ θ̈ t² (the hinge's rigid e2, e3 react the rest of M)
    let n = (0.3f64 * 0.3 + 0.2 * 0.2 + 1.0).sqrt();
    let a = [0.3 / n, -0.2 / n, 1.0 / n];
    let j = [[0.5, 0.05, -0.02], [0.05, 0.4, 0.03], [-0.02, 0.03, 0.3]];
    let m = [1.5, -2.0, 0.7];
    let mut b = MechanismBuilder::new();
    let base = b.rigid_node("base", [0.0; 3], ID);
    b.fix_coords(base, &[true; 7]);
    let body = b.rigid_node("body", [0.0; 3], ID);
    b.spatial_hinge("hinge", base, body, a, DefClass::Joint { actuator: None });
    b.point_inertia(body, j);
    b.load_3d(body, [0.0; 3], m);
    let mech = Arc::new(b.build().unwrap());
    assert_eq!(mech.n_dofs(), 1);
    let jaa: f64 = (0..3)
        .map(|r| a[r] * (0..3).map(|c| j[r][c] * a[c]).sum::<f64>())
        .sum();
    let acc = (0..3).map(|k| m[k] * a[k]).sum::<f64>() / jaa;
    let params = GenAlphaParams::from_rho_inf(0.9).unwrap();
    let mut sim = Simulator::new(mech, params, NewtonOptions::default(), 0.0).unwrap();
    let mut worst = 0.0f64;
    for _ in 0..200 {
        sim.step(1e-2).unwrap();
        let t = sim.state().t;
        let expect = 0.5 * acc * t * t;
        worst = worst.max((sim.state().q[0] - expect).abs() / expect.abs());
    }
    println!(
        "θ(2 s) = {} rad, θ̈ = {acc} rad/s², worst relative error {worst:.2e}",
        sim.state().q[0]
    );
    assert!(sim.state().q[0] > 1.0, "it turns by more than a radian");
    assert!(worst < 1e-8, "{worst:e}");
}

#[test]
fn scene_tip_moment_on_the_spatial_cantilever_bends_it_by_ml_over_ei() {
    // tests/data/cantilever_spatial.toml (L = 1, EIz = 3, 8 elements) with
    // its compressive tip force replaced by a moment about z
    use flexplant::engine::scene::{load, Overrides};
    let path = format!(
        "{}/tests/data/cantilever_spatial.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap().replacen(
        "force = [-1.0, 0.0, 0.0]",
        "moment = [0.0, 0.0, 3e-4]",
        1,
    );
    assert!(text.contains("moment = [0.0, 0.0, 3e-4]"));
    let sc = flexplant::scene::Scene::from_text(std::path::Path::new(&path), text).unwrap();
    let ms = load(&sc, &Overrides::default()).unwrap();
    let mech = &ms.mechanism;
    assert_eq!(mech.moments().len(), 1);
    // the moment is the only load: the static start applies to the scene
    assert!(mech.force().iter().all(|&f| f == 0.0) && mech.gravity() == [0.0; 3]);
    assert!(mech.has_loads());
    let sol = solve_static(mech, 0.0, &[], StaticOptions::default()).unwrap();
    let tip = mech.node_id("tip").unwrap();
    let c = mech.node_coords(tip).start;
    let (th, d) = (3e-4 / 3.0, 3e-4 / (2.0 * 3.0));
    let rot = 2.0 * sol.x[c + 6].atan2(sol.x[c + 3]);
    println!("rotation {rot:e} vs {th:e}, δy {:e} vs {d:e}", sol.x[c + 1]);
    assert!((rot / th - 1.0).abs() < 1e-7);
    assert!((sol.x[c + 1] / d - 1.0).abs() < 1e-7);
}

#[test]
fn stiffness_split_sums_to_the_tangent_with_rotary_inertia_moments_and_cubic_gravity() {
    // K = Kεε + G0 + N0 at a moving state: the configuration-dependent
    // inertia forces (rotary inertia 4GᵀJG of the Euler nodes, the cubic
    // centre line) belong to N0, the load stiffnesses (moments, the cubic
    // gravity load) to G0 (while the split dropped the inertia forces'
    // derivative, the spatial spin-up's perturbation run differed from the
    // planar one by 7.5e-6)
    for mass in [MassModel::Consistent, MassModel::Lumped, MassModel::Cubic] {
        let mech = moment_chain(true, mass);
        let n = mech.n_dofs();
        let v = |s: f64, k0: usize| -> Vec<f64> {
            (0..n)
                .map(|k| s * (((k + k0) * 7 % 13) as f64 - 6.0) / 6.0)
                .collect()
        };
        let (q, qd, qdd) = (v(0.02, 0), v(0.5, 3), v(2.0, 5));
        let (_, tan, split) = engine_support::tangent_and_split(&mech, &q, &qd, &qdd, &[0.2]);
        let max = |v: &[f64]| v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        let err: Vec<f64> = (0..n * n)
            .map(|e| split.elastic[e] + split.geometric[e] + split.dynamic[e] - tan.k[e])
            .collect();
        let rel = max(&err) / max(&split.dynamic);
        println!(
            "{mass:?}: |Kεε + G0 + N0 − K| / |N0| = {rel:.2e}, |N0| = {:.3e}, |K| = {:.3e}",
            max(&split.dynamic),
            max(&tan.k)
        );
        assert!(max(&split.dynamic) > 1.0);
        assert!(rel < 1e-12, "{mass:?}: {rel:e}");
    }
}

#[test]
fn rigid_body_reduction_refuses_nodal_moments_so_the_nominal_comes_from_the_fe_model() {
    // the spatial rigid-body Newton–Euler of u0, M̄ee0 has no nodal moments
    // (they are not in the constant force vector): it must refuse them
    use flexplant::perturbation::linearize::rigidify;
    use flexplant::perturbation::rigid_spatial::SpatialRigidTree;
    let c = MassModel::Consistent;
    let plain = SpatialRigidTree::from_mechanism(&rigidify(&moment_chain(false, c)));
    assert!(plain.is_ok(), "{:?}", plain.err());
    let e = SpatialRigidTree::from_mechanism(&rigidify(&moment_chain(true, c))).err();
    println!("{e:?}");
    assert!(e.is_some_and(|e| e.contains("nodal moment")));
}
