//! Spatial elements through the engine: built by the mechanism builder on
//! spatial rigid nodes (each free node with its Euler-parameter
//! normalisation), solved by the statics and the nonlinear integrator.
//! References: PL³/(3EI) in both planes (Euler–Bernoulli, one element is
//! exact for a tip load) and the same mechanism built planar.

use std::sync::Arc;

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
