//! The spatial elements at element level (spatial.md §1–§5): finite-difference
//! twins of the generic derivatives, rigid-motion invariance, the planar
//! reduction, the analytic one-element cantilever (Newton statics with the
//! Euler normalisation), the hinge's multi-turn branch rule, cubic mass
//! against the classical Hermite mass, rotary inertia against Euler's
//! equations and the nodal moment's power.
//!
//! Quaternion and rotation helpers here are the test's own (independent of
//! `engine::spatial`).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use flexplant::engine::element::{
    ad_directional_second, ad_hessian_contract, ad_jacobian, dual_jacobian_derivative,
    dual_velocity_second, ElementKind, ElementModel, PlanarBeam, PlanarHinge, MAX_COORDS,
};
use flexplant::engine::model::{BeamProps, MassModel};
use flexplant::engine::scalar::{Dual, Scalar};
use flexplant::engine::spatial::{
    moment_force, moment_load_stiffness, moment_of, EulerNorm, NodeInertia, SpatialBeam,
    SpatialBeamProps, SpatialError, SpatialHinge,
};

use std::f64::consts::PI;

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn vec3(&mut self, s: f64) -> [f64; 3] {
        [s * self.next(), s * self.next(), s * self.next()]
    }
}

// ------------------------------------------------------------ own quaternion helpers

/// Unit quaternion of the rotation vector θ [rad]: (cos |θ|/2, sin |θ|/2 θ/|θ|).
fn quat(th: [f64; 3]) -> [f64; 4] {
    let a = (th[0] * th[0] + th[1] * th[1] + th[2] * th[2]).sqrt();
    if a == 0.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let s = (0.5 * a).sin() / a;
    [(0.5 * a).cos(), s * th[0], s * th[1], s * th[2]]
}

fn qmul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Rodrigues: rotate v by the rotation vector θ.
fn rodrigues(th: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let a = (th[0] * th[0] + th[1] * th[1] + th[2] * th[2]).sqrt();
    if a == 0.0 {
        return v;
    }
    let k = [th[0] / a, th[1] / a, th[2] / a];
    let kv = cross(k, v);
    let kd = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
    let (s, c) = (a.sin(), a.cos());
    [0, 1, 2].map(|i| v[i] * c + kv[i] * s + k[i] * kd * (1.0 - c))
}

/// Rotation matrix of a unit quaternion from Rodrigues applied to the axes.
fn rot_of_quat(l: [f64; 4]) -> [[f64; 3]; 3] {
    let s = (l[1] * l[1] + l[2] * l[2] + l[3] * l[3]).sqrt();
    let ang = 2.0 * s.atan2(l[0]);
    let th = if s == 0.0 {
        [0.0; 3]
    } else {
        [l[1] / s * ang, l[2] / s * ang, l[3] / s * ang]
    };
    let mut m = [[0.0; 3]; 3];
    for k in 0..3 {
        let mut e = [0.0; 3];
        e[k] = 1.0;
        let c = rodrigues(th, e);
        for i in 0..3 {
            m[i][k] = c[i];
        }
    }
    m
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn id4() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let scale = max_abs(a).max(max_abs(b)).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

// ------------------------------------------------------------ fixtures

fn props() -> SpatialBeamProps {
    SpatialBeamProps {
        ea: 1e9,
        gj: 3e4,
        ei_y: 2e4,
        ei_z: 5e4,
        rho_a: 2.0,
        rho_j: 0.03,
        rho_iy: 0.01,
        rho_iz: 0.02,
        damping: 1e-3,
    }
}

/// A beam with random initial node orientations and orien, and its initial
/// coordinates.
fn random_beam(rng: &mut Lcg, corrected: bool) -> (SpatialBeam, [f64; 14]) {
    let xp0 = rng.vec3(1.0);
    let d = rng.vec3(1.0);
    let xq0 = [xp0[0] + 1.2 + d[0] * 0.3, xp0[1] + d[1], xp0[2] + d[2]];
    let lp0 = quat(rng.vec3(2.0));
    let lq0 = quat(rng.vec3(2.0));
    let orien = rng.vec3(1.0);
    let b = SpatialBeam::new(xp0, lp0, xq0, lq0, Some(orien), props())
        .unwrap()
        .with_torsion_correction(corrected);
    let mut x = [0.0; 14];
    x[..3].copy_from_slice(&xp0);
    x[3..7].copy_from_slice(&lp0);
    x[7..10].copy_from_slice(&xq0);
    x[10..14].copy_from_slice(&lq0);
    (b, x)
}

/// A deformed state: node positions moved by 5–20 % of l0, nodes rotated up
/// to ~0.4 rad (each λ stays unit).
fn perturb(rng: &mut Lcg, x0: &[f64; 14], l0: f64) -> [f64; 14] {
    let mut x = *x0;
    for base in [0, 7] {
        let d = rng.vec3(0.2 * l0);
        for i in 0..3 {
            x[base + i] += d[i];
        }
        let l = [x[base + 3], x[base + 4], x[base + 5], x[base + 6]];
        let l = qmul(quat(rng.vec3(0.4)), l);
        x[base + 3..base + 7].copy_from_slice(&l);
    }
    x
}

/// DD and Σσ D²D of `el` at `x` against central differences (of D and of
/// σᵀDD), and vᵀD²Dᵢv against the contracted Hessian; returns the worst
/// relative errors (DD, Hessian).
fn fd_twin<E: ElementModel>(el: &E, x: &[f64], rng: &mut Lcg, scale: f64) -> (f64, f64) {
    let n = el.n_coords();
    let m = el.n_defs();
    let h = 1e-6 * scale;
    let mut dd = vec![0.0; m * n];
    el.jacobian(x, &mut dd);
    let mut fd = vec![0.0; m * n];
    let (mut ep, mut em) = (vec![0.0; m], vec![0.0; m]);
    for k in 0..n {
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[k] += h;
        xm[k] -= h;
        el.deformations(&xp, &mut ep);
        el.deformations(&xm, &mut em);
        for i in 0..m {
            fd[i * n + k] = (ep[i] - em[i]) / (2.0 * h);
        }
    }
    let e_dd = rel_err(&dd, &fd);
    let sigma: Vec<f64> = (0..m).map(|_| rng.next() * 10.0).collect();
    let mut hc = vec![0.0; n * n];
    el.hessian_contract(x, &sigma, &mut hc);
    let mut fdh = vec![0.0; n * n];
    let hh = 1e-5 * scale;
    let (mut dp, mut dm) = (vec![0.0; m * n], vec![0.0; m * n]);
    for k in 0..n {
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[k] += hh;
        xm[k] -= hh;
        el.jacobian(&xp, &mut dp);
        el.jacobian(&xm, &mut dm);
        for a in 0..n {
            let s: f64 = (0..m)
                .map(|i| sigma[i] * (dp[i * n + a] - dm[i * n + a]))
                .sum();
            fdh[a * n + k] = s / (2.0 * hh);
        }
    }
    let e_h = rel_err(&hc, &fdh);
    // symmetric
    for a in 0..n {
        for b in 0..n {
            assert_eq!(hc[a * n + b], hc[b * n + a]);
        }
    }
    // vᵀ D²Dᵢ v equals the Hessian of deformation i contracted twice
    let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut ds = vec![0.0; m];
    el.directional_second(x, &v, &mut ds);
    for i in 0..m {
        let mut unit = vec![0.0; m];
        unit[i] = 1.0;
        el.hessian_contract(x, &unit, &mut hc);
        let vhv: f64 = (0..n)
            .map(|a| v[a] * (0..n).map(|b| hc[a * n + b] * v[b]).sum::<f64>())
            .sum();
        assert!(
            (ds[i] - vhv).abs() <= 1e-11 * (1.0 + vhv.abs()),
            "vHv {} vs {vhv}",
            ds[i]
        );
    }
    (e_dd, e_h)
}

// ------------------------------------------------------------ beam derivatives

/// [`fd_twin`] at 12 random deformed states of elements from `make`
/// (element, initial coordinates, perturbation length); asserts relative
/// errors below 1e-6.
fn fd_twins<E: ElementModel>(
    what: &str,
    seed: u64,
    make: impl Fn(&mut Lcg) -> (E, [f64; 14], f64),
) {
    let mut rng = Lcg(seed);
    let (mut worst_dd, mut worst_h) = (0.0f64, 0.0f64);
    for _ in 0..12 {
        let (el, x0, len) = make(&mut rng);
        let x = perturb(&mut rng, &x0, len);
        let (e1, e2) = fd_twin(&el, &x, &mut rng, 1.0);
        worst_dd = worst_dd.max(e1);
        worst_h = worst_h.max(e2);
    }
    eprintln!("{what}: DD {worst_dd:.1e}, Σσ D²D {worst_h:.1e}");
    assert!(worst_dd < 1e-6, "DD vs central differences: {worst_dd:e}");
    assert!(worst_h < 1e-6, "Σσ D²D vs central differences: {worst_h:e}");
}

fn beam_fd(corrected: bool, seed: u64) {
    fd_twins(&format!("beam (corrected ε2: {corrected})"), seed, |rng| {
        let (b, x0) = random_beam(rng, corrected);
        let l0 = b.l0;
        (b, x0, l0)
    });
}

#[test]
fn beam_dd_and_contracted_hessian_match_central_differences_at_random_states() {
    beam_fd(false, 11);
}

#[test]
fn torsion_corrected_beam_dd_and_contracted_hessian_match_central_differences() {
    beam_fd(true, 12);
}

#[test]
fn beam_torsion_correction_adds_the_second_order_bending_product() {
    let mut rng = Lcg(13);
    for _ in 0..5 {
        let (b, x0) = random_beam(&mut rng, false);
        let bc = b.clone().with_torsion_correction(true);
        let x = perturb(&mut rng, &x0, b.l0);
        let (mut e, mut ec) = ([0.0; 6], [0.0; 6]);
        b.deformations(&x, &mut e);
        bc.deformations(&x, &mut ec);
        let expect = e[1] + (e[3] * e[4] - e[2] * e[5]) / b.l0;
        assert!((ec[1] - expect).abs() < 1e-15);
        for i in [0, 2, 3, 4, 5] {
            assert_eq!(e[i], ec[i]);
        }
    }
}

// ------------------------------------------------------------ invariance

/// x → Q x + t and λ → q ⊗ λ on both nodes of a 14-coordinate element.
fn rigid_motion(x: &[f64; 14], th: [f64; 3], t: [f64; 3]) -> [f64; 14] {
    let q = quat(th);
    let mut y = *x;
    for base in [0, 7] {
        let p = rodrigues(th, [x[base], x[base + 1], x[base + 2]]);
        for i in 0..3 {
            y[base + i] = p[i] + t[i];
        }
        let l = qmul(q, [x[base + 3], x[base + 4], x[base + 5], x[base + 6]]);
        y[base + 3..base + 7].copy_from_slice(&l);
    }
    y
}

#[test]
fn beam_deformations_are_zero_undeformed_and_invariant_under_rigid_motion_to_1e_12() {
    let mut rng = Lcg(21);
    for corrected in [false, true] {
        for _ in 0..10 {
            let (b, x0) = random_beam(&mut rng, corrected);
            let mut e0 = [0.0; 6];
            b.deformations(&x0, &mut e0);
            assert!(max_abs(&e0) < 1e-14, "undeformed ε = {e0:?}");
            let x = perturb(&mut rng, &x0, b.l0);
            let mut e = [0.0; 6];
            b.deformations(&x, &mut e);
            assert!(max_abs(&e) > 1e-3);
            let y = rigid_motion(&x, rng.vec3(2.0), rng.vec3(10.0));
            let mut er = [0.0; 6];
            b.deformations(&y, &mut er);
            let d = (0..6).fold(0.0f64, |m, i| m.max((e[i] - er[i]).abs()));
            assert!(d < 1e-12, "rigid motion changed ε by {d:e}");
        }
    }
}

#[test]
fn beam_deformations_are_unchanged_when_lambda_changes_sign() {
    let mut rng = Lcg(22);
    for corrected in [false, true] {
        for _ in 0..10 {
            let (b, x0) = random_beam(&mut rng, corrected);
            let x = perturb(&mut rng, &x0, b.l0);
            let mut e = [0.0; 6];
            b.deformations(&x, &mut e);
            for flip in [3usize, 10] {
                let mut y = x;
                for k in flip..flip + 4 {
                    y[k] = -y[k];
                }
                let mut ef = [0.0; 6];
                b.deformations(&y, &mut ef);
                assert_eq!(e, ef);
            }
        }
    }
}

/// ẋ = v + ω × x, λ̇ = ½ E(λ)ᵀ ω on both nodes (E from its definition).
fn rigid_velocity(x: &[f64; 14], v: [f64; 3], w: [f64; 3]) -> [f64; 14] {
    let mut xd = [0.0; 14];
    for base in [0, 7] {
        let c = cross(w, [x[base], x[base + 1], x[base + 2]]);
        for i in 0..3 {
            xd[base + i] = v[i] + c[i];
        }
        let l = [x[base + 3], x[base + 4], x[base + 5], x[base + 6]];
        // ½ Eᵀ ω = ½ (0, ω) ⊗ λ
        let ld = qmul([0.0, w[0], w[1], w[2]], l);
        for k in 0..4 {
            xd[base + 3 + k] = 0.5 * ld[k];
        }
    }
    xd
}

fn dd_times(el: &impl ElementModel, x: &[f64], xd: &[f64]) -> Vec<f64> {
    let (n, m) = (el.n_coords(), el.n_defs());
    let mut dd = vec![0.0; m * n];
    el.jacobian(x, &mut dd);
    (0..m)
        .map(|i| (0..n).map(|k| dd[i * n + k] * xd[k]).sum())
        .collect()
}

#[test]
fn beam_rigid_velocity_field_gives_zero_deformation_rates() {
    let mut rng = Lcg(23);
    for corrected in [false, true] {
        for _ in 0..10 {
            let (b, x0) = random_beam(&mut rng, corrected);
            let x = perturb(&mut rng, &x0, b.l0);
            let xd = rigid_velocity(&x, rng.vec3(3.0), rng.vec3(3.0));
            let r = dd_times(&b, &x, &xd);
            assert!(max_abs(&r) < 1e-12, "DD ẋ = {r:?}");
        }
    }
}

// ------------------------------------------------------------ closed forms

#[test]
fn beam_pure_torsion_gives_l0_sin_phi_and_no_other_deformation() {
    // spec §2.3: l0 = 2, φ = 1e-3 → 2.000e-3, φ = 0.1 → 0.199667; also on a
    // skew beam with general initial orientations
    let mut rng = Lcg(31);
    for case in 0..3 {
        let (b, x0) = if case == 0 {
            let b = SpatialBeam::new(
                [0.0; 3],
                [1.0, 0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
                Some([0.0, 1.0, 0.0]),
                props(),
            )
            .unwrap();
            let mut x = [0.0; 14];
            x[3] = 1.0;
            x[7] = 2.0;
            x[10] = 1.0;
            (b, x)
        } else {
            random_beam(&mut rng, false)
        };
        let axis: Vec<f64> = (0..3).map(|i| (x0[7 + i] - x0[i]) / b.l0).collect();
        for phi in [1e-3, 0.1, 0.7] {
            let mut x = x0;
            let q = quat([axis[0] * phi, axis[1] * phi, axis[2] * phi]);
            let l = qmul(q, [x0[10], x0[11], x0[12], x0[13]]);
            x[10..14].copy_from_slice(&l);
            let mut e = [0.0; 6];
            b.deformations(&x, &mut e);
            let expect = b.l0 * phi.sin();
            assert!((e[1] - expect).abs() < 1e-14, "ε2 {} vs {expect}", e[1]);
            for i in [0, 2, 3, 4, 5] {
                assert!(e[i].abs() < 1e-14, "ε{} = {}", i + 1, e[i]);
            }
        }
    }
    let b = SpatialBeam::new(
        [0.0; 3],
        [1.0, 0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        None,
        props(),
    )
    .unwrap();
    let mut x = [
        0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    x[10..14].copy_from_slice(&quat([0.1, 0.0, 0.0]));
    let mut e = [0.0; 6];
    b.deformations(&x, &mut e);
    assert!(
        (e[1] - 0.199667).abs() < 5e-7,
        "spec value 0.199667, got {}",
        e[1]
    );
}

#[test]
fn beam_bending_signs_follow_the_spec_conventions() {
    // spec §2.3 / §8: tip translation v along +y: ε5 = +v, ε6 = −v; w along
    // +z: ε3 = −w, ε4 = +w (first order); uniform curvature κ about +z
    // (nodes rotated ∓κl0/2 about z) gives ε5 = ε6 = κ l0²/2 > 0, about +y
    // gives ε3 = ε4 = κ l0²/2 > 0.
    let l0 = 1.5;
    let b = SpatialBeam::new(
        [0.0; 3],
        [1.0, 0.0, 0.0, 0.0],
        [l0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        Some([0.0, 1.0, 0.0]),
        props(),
    )
    .unwrap();
    let base = [1.0, 0.0, 0.0, 0.0];
    let state = |dq: [f64; 3], thp: [f64; 3], thq: [f64; 3]| -> [f64; 6] {
        let mut x = [0.0; 14];
        x[3..7].copy_from_slice(&qmul(quat(thp), base));
        x[7] = l0 + dq[0];
        x[8] = dq[1];
        x[9] = dq[2];
        x[10..14].copy_from_slice(&qmul(quat(thq), base));
        let mut e = [0.0; 6];
        b.deformations(&x, &mut e);
        e
    };
    let s = 1e-6;
    let e = state([0.0, s, 0.0], [0.0; 3], [0.0; 3]);
    assert!((e[4] / s - 1.0).abs() < 1e-5 && (e[5] / s + 1.0).abs() < 1e-5);
    let e = state([0.0, 0.0, s], [0.0; 3], [0.0; 3]);
    assert!((e[2] / s + 1.0).abs() < 1e-5 && (e[3] / s - 1.0).abs() < 1e-5);
    let k = 1e-6;
    // curvature about +z: the tangent turns from −κl0/2 at p to +κl0/2 at q
    let e = state(
        [0.0; 3],
        [0.0, 0.0, -k * l0 / 2.0],
        [0.0, 0.0, k * l0 / 2.0],
    );
    let c = k * l0 * l0 / 2.0;
    assert!(
        (e[4] / c - 1.0).abs() < 1e-5 && (e[5] / c - 1.0).abs() < 1e-5,
        "{e:?}"
    );
    // about +y (rotation about +y moves x toward −z)
    let e = state(
        [0.0; 3],
        [0.0, -k * l0 / 2.0, 0.0],
        [0.0, k * l0 / 2.0, 0.0],
    );
    assert!(
        (e[2] / c - 1.0).abs() < 1e-5 && (e[3] / c - 1.0).abs() < 1e-5,
        "{e:?}"
    );
}

#[test]
fn beam_planar_motion_reproduces_the_planar_beam_to_1e_14() {
    // λ = (cos φ/2, 0, 0, sin φ/2), orien = the in-plane normal of the axis
    let mut rng = Lcg(41);
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let xp0 = [rng.next(), rng.next()];
        let alpha = 3.0 * rng.next();
        let len = 0.8 + 0.5 * rng.next().abs();
        let xq0 = [xp0[0] + len * alpha.cos(), xp0[1] + len * alpha.sin()];
        let (fp0, fq0) = (2.0 * rng.next(), 2.0 * rng.next());
        let lz = |f: f64| [(0.5 * f).cos(), 0.0, 0.0, (0.5 * f).sin()];
        let sb = SpatialBeam::new(
            [xp0[0], xp0[1], 0.0],
            lz(fp0),
            [xq0[0], xq0[1], 0.0],
            lz(fq0),
            Some([-alpha.sin(), alpha.cos(), 0.0]),
            props(),
        )
        .unwrap();
        let pb = PlanarBeam {
            l0: len,
            psi_p: alpha - fp0,
            psi_q: alpha - fq0,
            props: BeamProps::new(1e9, 5e4, 2.0),
        };
        let xpl = [
            xp0[0] + 0.2 * len * rng.next(),
            xp0[1] + 0.2 * len * rng.next(),
            fp0 + 0.5 * rng.next(),
            xq0[0] + 0.2 * len * rng.next(),
            xq0[1] + 0.2 * len * rng.next(),
            fq0 + 0.5 * rng.next(),
        ];
        let mut xs = [0.0; 14];
        xs[0] = xpl[0];
        xs[1] = xpl[1];
        xs[3..7].copy_from_slice(&lz(xpl[2]));
        xs[7] = xpl[3];
        xs[8] = xpl[4];
        xs[10..14].copy_from_slice(&lz(xpl[5]));
        let (mut es, mut ep) = ([0.0; 6], [0.0; 3]);
        sb.deformations(&xs, &mut es);
        pb.deformations(&xpl, &mut ep);
        assert!((sb.l0 - len).abs() < 1e-15);
        for (s, p) in [(0, 0), (4, 1), (5, 2)] {
            worst = worst.max((es[s] - ep[p]).abs());
        }
        for i in 1..4 {
            worst = worst.max(es[i].abs());
        }
    }
    assert!(worst < 1e-14, "planar reduction differs by {worst:e}");
}

#[test]
fn beam_second_order_elongation_term_is_the_arc_length_of_the_cubic_centre_line() {
    // ε1 = l − l0 + ½∫w′² of the Hermite lateral field (both planes, no
    // cross-plane terms): with the chord at its initial length and small end
    // rotations θ, the arc length of the element's cubic centre line minus
    // l0 equals ε1 up to O(θ⁴ l0). A flipped cross term ε3ε4 or ε5ε6 is off
    // by O(θ² l0).
    let mut rng = Lcg(42);
    let mut worst = 0.0f64;
    for _ in 0..10 {
        let (b, x0) = random_beam(&mut rng, false);
        let mut x = x0;
        let th = 1e-2;
        for (o, a) in [(3usize, b.a_p), (10, b.a_q)] {
            // bending rotations only (axis ⊥ chord: twist changes the triads
            // at second order without bending the centre line)
            let l0n = [x0[o], x0[o + 1], x0[o + 2], x0[o + 3]];
            let (ry, rz) = (to_global(l0n, a[1]), to_global(l0n, a[2]));
            let (sy, sz) = (th * rng.next(), th * rng.next());
            let l = qmul(quat([0, 1, 2].map(|i| sy * ry[i] + sz * rz[i])), l0n);
            x[o..o + 4].copy_from_slice(&l);
        }
        let mut e = [0.0; 6];
        b.deformations(&x, &mut e);
        // arc length by composite 8-point Gauss on 64 panels
        let g8 = [
            (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
            (-0.796_666_477_413_626_7, 0.222_381_034_453_374_48),
            (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
            (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
            (0.183_434_642_495_649_8, 0.362_683_783_378_362),
            (0.525_532_409_916_329, 0.313_706_645_877_887_3),
            (0.796_666_477_413_626_7, 0.222_381_034_453_374_48),
            (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
        ];
        let panels = 64;
        let mut arc = 0.0;
        for p in 0..panels {
            for &(t, w) in &g8 {
                let xi = (p as f64 + 0.5 * (t + 1.0)) / panels as f64;
                let hh = 1e-5;
                let (ra, rb) = (b.centerline(&x, xi + hh), b.centerline(&x, xi - hh));
                let d = [0, 1, 2].map(|i| (ra[i] - rb[i]) / (2.0 * hh));
                arc += 0.5 * w / panels as f64 * dot3(d, d).sqrt();
            }
        }
        let bend = e[0]; // l = l0 here, so ε1 is the bending term alone
        worst = worst.max((arc - b.l0 - bend).abs() / bend);
        assert!(bend > 1e-6 * b.l0, "{bend:e}");
        assert!(
            (arc - b.l0 - bend).abs() < 2e-4 * bend,
            "arc − l0 = {:e} vs ε1 = {bend:e}",
            arc - b.l0
        );
    }
    eprintln!("ε1 vs arc length of the cubic centre line: relative {worst:.1e}");
}

// ------------------------------------------------------------ constructors

#[test]
fn beam_constructor_rejects_short_elements_and_orien_along_the_axis() {
    let id = [1.0, 0.0, 0.0, 0.0];
    let e = SpatialBeam::new([0.0; 3], id, [5e-6, 0.0, 0.0], id, None, props());
    assert!(matches!(e, Err(SpatialError::ShortElement { .. })), "{e:?}");
    let e = SpatialBeam::new(
        [0.0; 3],
        id,
        [1.0, 1.0, 0.0],
        id,
        Some([2.0, 2.0, 1e-7]),
        props(),
    );
    assert!(
        matches!(e, Err(SpatialError::OrienAlongAxis { .. })),
        "{e:?}"
    );
    let e = SpatialBeam::new([0.0; 3], id, [1.0, 0.0, 0.0], id, Some([0.0; 3]), props());
    assert!(
        matches!(e, Err(SpatialError::OrienAlongAxis { .. })),
        "{e:?}"
    );
    let e = SpatialBeam::new(
        [0.0; 3],
        [1.0, 0.1, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        id,
        None,
        props(),
    );
    assert!(
        matches!(e, Err(SpatialError::NotUnitQuaternion { .. })),
        "{e:?}"
    );
    let mut p = props();
    p.ei_y = -1.0;
    let e = SpatialBeam::new([0.0; 3], id, [1.0, 0.0, 0.0], id, None, p);
    assert!(
        matches!(
            e,
            Err(SpatialError::BadProperty {
                property: "EIy",
                ..
            })
        ),
        "{e:?}"
    );
    // default orien of a vertical beam: the first axis of the smallest
    // component, global x (spec §8)
    let b = SpatialBeam::new([0.0; 3], id, [0.0, 0.0, 2.0], id, None, props()).unwrap();
    assert_eq!(b.a_p[1], [1.0, 0.0, 0.0]);
    assert_eq!(b.a_p[2], [0.0, 1.0, 0.0]);
    let e = SpatialHinge::new([0.0; 3], id, id, 0.0, 0.0);
    assert!(matches!(e, Err(SpatialError::BadAxis { .. })), "{e:?}");
}

// ------------------------------------------------------------ hinge

fn random_hinge(rng: &mut Lcg) -> (SpatialHinge, [f64; 14], [f64; 3]) {
    let axis = rng.vec3(1.0);
    let lp0 = quat(rng.vec3(2.0));
    let lq0 = quat(rng.vec3(2.0));
    let h = SpatialHinge::new(axis, lp0, lq0, 10.0, 0.5).unwrap();
    let p = rng.vec3(1.0);
    let mut x = [0.0; 14];
    x[..3].copy_from_slice(&p);
    x[3..7].copy_from_slice(&lp0);
    x[7..10].copy_from_slice(&p);
    x[10..14].copy_from_slice(&lq0);
    let n = dot3(axis, axis).sqrt();
    (h, x, axis.map(|v| v / n))
}

#[test]
fn hinge_dd_and_contracted_hessian_match_central_differences_at_random_states() {
    fd_twins("hinge", 51, |rng| {
        let (h, x0, _) = random_hinge(rng);
        (h, x0, 0.5)
    });
}

#[test]
fn hinge_is_zero_initially_invariant_under_rigid_motion_and_lambda_sign() {
    let mut rng = Lcg(52);
    for _ in 0..10 {
        let (h, x0, _) = random_hinge(&mut rng);
        let mut e0 = [0.0; 6];
        h.deformations(&x0, &mut e0);
        assert!(max_abs(&e0) < 1e-14, "{e0:?}");
        let x = perturb(&mut rng, &x0, 0.5);
        let mut e = [0.0; 6];
        h.deformations(&x, &mut e);
        let y = rigid_motion(&x, rng.vec3(2.0), rng.vec3(10.0));
        let mut er = [0.0; 6];
        h.deformations(&y, &mut er);
        // e4..e6 = x_q − x_p rotate with the motion; e1..e3 are invariant
        for i in 0..3 {
            assert!(
                (e[i] - er[i]).abs() < 1e-12,
                "e{}: {} vs {}",
                i + 1,
                e[i],
                er[i]
            );
        }
        for flip in [3usize, 10] {
            let mut z = x;
            for k in flip..flip + 4 {
                z[k] = -z[k];
            }
            let mut ef = [0.0; 6];
            h.deformations(&z, &mut ef);
            for i in 0..6 {
                assert!((e[i] - ef[i]).abs() < 1e-12, "λ sign changed e{}", i + 1);
            }
        }
        // rigid velocity field of the coincident pair
        let mut xc = x;
        for i in 0..3 {
            xc[7 + i] = xc[i];
        }
        let xd = rigid_velocity(&xc, rng.vec3(3.0), rng.vec3(3.0));
        let r = dd_times(&h, &xc, &xd);
        assert!(max_abs(&r) < 1e-12, "DD ẋ = {r:?}");
    }
}

#[test]
fn hinge_small_rotations_about_the_axis_normals_give_e2_and_e3() {
    // axis a along global z from λ = identity: b = x (smallest component,
    // first on ties), c = z × x = y; rotating q by β about b gives e2 = β,
    // by γ about c gives e3 = γ (first order), and e1 stays 0.
    let id = [1.0, 0.0, 0.0, 0.0];
    let h = SpatialHinge::new([0.0, 0.0, 3.0], id, id, 0.0, 0.0).unwrap();
    let s = 1e-6;
    for (th, i) in [([s, 0.0, 0.0], 1usize), ([0.0, s, 0.0], 2usize)] {
        let mut x = [0.0; 14];
        x[3] = 1.0;
        x[10..14].copy_from_slice(&quat(th));
        let mut e = [0.0; 6];
        h.deformations(&x, &mut e);
        assert!((e[i] / s - 1.0).abs() < 1e-6, "{e:?}");
        assert!(e[0].abs() < 1e-12);
    }
}

#[test]
fn hinge_five_pi_of_rotation_in_eleven_samples_is_followed_exactly_with_lambda_flips() {
    let mut rng = Lcg(53);
    for trial in 0..4 {
        let (h, x0, a) = random_hinge(&mut rng);
        // node p also turns (the relative rotation is what counts)
        let thp = rng.vec3(1.0);
        let mut e_ref = 0.0;
        let mut wrapped = false;
        for k in 0..=10 {
            let phi = 5.0 * PI * k as f64 / 10.0;
            let qp = quat(thp.map(|v| v * k as f64 / 10.0));
            let mut x = x0;
            let lp = qmul(qp, [x0[3], x0[4], x0[5], x0[6]]);
            // q: the common rotation of p, then φ about the (rotated) axis
            let ar = rodrigues(thp.map(|v| v * k as f64 / 10.0), a);
            let lq = qmul(
                quat(ar.map(|v| v * phi)),
                qmul(qp, [x0[10], x0[11], x0[12], x0[13]]),
            );
            x[3..7].copy_from_slice(&lp);
            x[10..14].copy_from_slice(&lq);
            // flip signs of λp / λq on some samples
            if (k + trial) % 3 == 1 {
                for j in 10..14 {
                    x[j] = -x[j];
                }
            }
            if (k + trial) % 4 == 2 {
                for j in 3..7 {
                    x[j] = -x[j];
                }
            }
            let mut reference = [0.0; 6];
            reference[0] = e_ref;
            let mut e = [0.0; 6];
            h.deformations_near(&x, &reference, &mut e);
            assert!(
                (e[0] - phi).abs() < 1e-12,
                "sample {k}: e1 = {} vs φ = {phi}",
                e[0]
            );
            assert!(max_abs(&e[1..3]) < 1e-12);
            e_ref = e[0];
            // without the reference the value is wrapped into (−π, π]
            let mut e0 = [0.0; 6];
            h.deformations(&x, &mut e0);
            assert!(e0[0].abs() <= PI + 1e-12);
            wrapped |= (e0[0] - phi).abs() > 1.0;
            // the dispatching kind does the same
            let mut ek = [0.0; 6];
            ElementKind::SpatialHinge(h.clone()).deformations_near(&x, &reference, &mut ek);
            assert_eq!(ek, e);
        }
        assert!(wrapped);
        assert_eq!(SpatialHinge::branch(-5.283, 1.0), 1);
    }
}

// ------------------------------------------------------------ normalisation

#[test]
fn euler_norm_derivatives_match_central_differences_and_vanish_on_rotations() {
    let mut rng = Lcg(61);
    let n = EulerNorm::default();
    for _ in 0..10 {
        let l: Vec<f64> = (0..4).map(|_| rng.next()).collect();
        let (a, b) = fd_twin(&n, &l, &mut rng, 1.0);
        assert!(a < 1e-6 && b < 1e-6, "{a:e} {b:e}");
        // generic path equals the analytic override
        let (mut d1, mut d2) = ([0.0; 4], [0.0; 4]);
        n.jacobian(&l, &mut d1);
        ad_jacobian(&n, &l, &mut d2);
        assert!(rel_err(&d1, &d2) < 1e-15);
        let (mut h1, mut h2) = ([0.0; 16], [0.0; 16]);
        n.hessian_contract(&l, &[2.5], &mut h1);
        ad_hessian_contract(&n, &l, &[2.5], &mut h2);
        assert!(rel_err(&h1, &h2) < 1e-15);
        // a rotation rate ½ Eᵀω keeps |λ|
        let lu = quat(rng.vec3(2.0));
        let w = rng.vec3(2.0);
        let ld = qmul([0.0, w[0], w[1], w[2]], lu).map(|v| 0.5 * v);
        let r = dd_times(&n, &lu, &ld);
        assert!(r[0].abs() < 1e-15);
        let mut e = [0.0];
        n.deformations(&lu, &mut e);
        assert!(e[0].abs() < 1e-15);
    }
}

// ------------------------------------------------------------ generic vs analytic planar

#[test]
fn planar_analytic_derivatives_equal_the_generic_dual_and_jet_path() {
    let mut rng = Lcg(71);
    let pb = PlanarBeam {
        l0: 0.8,
        psi_p: 0.3,
        psi_q: -0.2,
        props: BeamProps::new(1e6, 50.0, 2.0),
    };
    let ph = PlanarHinge {
        dphi0: 0.4,
        spring: 1.0,
        damping: 0.0,
    };
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let x: Vec<f64> = [0.1, 0.1, 0.4, 0.8, 0.3, 0.4]
            .iter()
            .enumerate()
            .map(|(i, s)| {
                if i == 3 {
                    0.8 + s * rng.next() * 0.1
                } else {
                    s * rng.next()
                }
            })
            .collect();
        let v: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let sigma = [rng.next() * 5.0, rng.next(), rng.next()];
        for el in [
            ElementKind::PlanarBeam(pb.clone()),
            ElementKind::PlanarHinge(ph.clone()),
        ] {
            let (mut a, mut b) = ([0.0; 18], [0.0; 18]);
            el.jacobian(&x, &mut a);
            ad_jacobian(&el, &x, &mut b);
            worst = worst.max(rel_err(&a, &b));
            let (mut a, mut b) = ([0.0; 36], [0.0; 36]);
            el.hessian_contract(&x, &sigma, &mut a);
            ad_hessian_contract(&el, &x, &sigma, &mut b);
            if max_abs(&a) > 0.0 {
                worst = worst.max(rel_err(&a, &b));
            } else {
                assert_eq!(max_abs(&b), 0.0);
            }
            let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
            el.directional_second(&x, &v, &mut a);
            ad_directional_second(&el, &x, &v, &mut b);
            if max_abs(&a) > 0.0 {
                worst = worst.max(rel_err(&a, &b));
            }
            // and over dual numbers (the engine's tangent path): both give
            // the same tangent of DD
            let xd: Vec<Dual> = x
                .iter()
                .enumerate()
                .map(|(k, &v)| Dual::new(v, if k == 2 { 1.0 } else { 0.0 }))
                .collect();
            let (mut a, mut b) = ([Dual::default(); 18], [Dual::default(); 18]);
            el.jacobian(&xd, &mut a);
            ad_jacobian(&el, &xd, &mut b);
            let da: Vec<f64> = a.iter().map(|d| d.du).collect();
            let db: Vec<f64> = b.iter().map(|d| d.du).collect();
            if max_abs(&da) > 0.0 {
                worst = worst.max(rel_err(&da, &db));
            }
        }
    }
    assert!(worst < 1e-12, "analytic vs generic: {worst:e}");
}

// ------------------------------------------------------------ cantilever statics

/// Solve A z = b (dense, partial pivoting).
fn solve(mut a: Vec<f64>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
            .unwrap();
        for k in 0..n {
            a.swap(c * n + k, p * n + k);
        }
        b.swap(c, p);
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            for k in c..n {
                a[r * n + k] -= f * a[c * n + k];
            }
            b[r] -= f * b[c];
        }
    }
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| a[c * n + k] * b[k]).sum();
        b[c] = (b[c] - s) / a[c * n + c];
    }
    b
}

/// Internal force Σ DDᵀ S ε, elastic stiffness Σ DDᵀ S DD and geometric
/// stiffness Σ Σσ D²D of a chain of beams (beam e joins nodes e, e + 1; 7
/// coordinates per node), all coordinates.
fn assemble(beams: &[SpatialBeam], x: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let nc = x.len();
    let mut r = vec![0.0; nc];
    let mut k = vec![0.0; nc * nc];
    let mut g = vec![0.0; nc * nc];
    for (e, b) in beams.iter().enumerate() {
        let idx: Vec<usize> = (7 * e..7 * e + 14).collect();
        let xe: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
        let mut st = [0.0; 36];
        b.stiffness(&mut st);
        let mut eps = [0.0; 6];
        b.deformations(&xe, &mut eps);
        let sig: Vec<f64> = (0..6)
            .map(|i| (0..6).map(|j| st[6 * i + j] * eps[j]).sum())
            .collect();
        let mut dd = [0.0; 84];
        b.jacobian(&xe, &mut dd);
        let mut h = [0.0; 196];
        b.hessian_contract(&xe, &sig, &mut h);
        for a in 0..14 {
            r[idx[a]] += (0..6).map(|i| dd[i * 14 + a] * sig[i]).sum::<f64>();
            for c in 0..14 {
                let mut v = 0.0;
                for i in 0..6 {
                    for j in 0..6 {
                        v += dd[i * 14 + a] * st[6 * i + j] * dd[j * 14 + c];
                    }
                }
                k[idx[a] * nc + idx[c]] += v;
                g[idx[a] * nc + idx[c]] += h[a * 14 + c];
            }
        }
    }
    (r, k, g)
}

/// A solved chain: tip positions after every load step, the coordinates and
/// multipliers σ_n at the end, and the tangent K + G + σ_n I4 − K_f on the
/// free coordinates (row-major, of the last Newton iteration).
struct Chain {
    tips: Vec<[f64; 3]>,
    x: Vec<f64>,
    mu: Vec<f64>,
    tangent: Vec<f64>,
}

/// Static equilibrium of a chain of spatial beams (node 0 clamped, every
/// other node free with its normalisation) under a dead tip force and a
/// global tip moment (f_λ = 2EᵀM with its load stiffness K_f), by Newton on
/// [Σ DDᵀ S ε + σ_n λ − s f; e_n] with load steps s = k/steps; the test's
/// own assembly of the element answers.
fn chain_static(
    beams: &[SpatialBeam],
    x0: &[f64],
    tip_force: [f64; 3],
    tip_moment: [f64; 3],
    steps: usize,
) -> Chain {
    let nn = beams.len() + 1;
    let nc = 7 * nn;
    let nf = nc - 7;
    let nu = nf + (nn - 1);
    let norm = EulerNorm::default();
    let mut x = x0.to_vec();
    let mut mu = vec![0.0; nn - 1];
    let mut tips = Vec::new();
    let mut tangent = vec![0.0; nf * nf];
    for step in 1..=steps {
        let s = step as f64 / steps as f64;
        let mut converged = false;
        for _ in 0..40 {
            let (mut r, k, g) = assemble(beams, &x);
            for a in 0..3 {
                r[nc - 7 + a] -= s * tip_force[a];
            }
            let m = tip_moment.map(|v| s * v);
            let fl = moment_force(&x[nc - 4..], m);
            let mut kf = [0.0; 16];
            moment_load_stiffness(m, &mut kf);
            // restrict to the free coordinates, add the normalisations
            let mut kk = vec![0.0; nu * nu];
            let mut rr = vec![0.0; nu];
            for a in 0..nf {
                rr[a] = r[7 + a];
                for c in 0..nf {
                    let i = (7 + a) * nc + 7 + c;
                    kk[a * nu + c] = k[i] + g[i];
                }
            }
            for a in 0..4 {
                rr[nf - 4 + a] -= fl[a];
                for c in 0..4 {
                    kk[(nf - 4 + a) * nu + nf - 4 + c] -= kf[4 * a + c];
                }
            }
            for n in 0..nn - 1 {
                let o = 7 * n + 3; // λ of free node n + 1 in the free numbering
                let lam = &x[7 + o..7 + o + 4];
                let mut en = [0.0];
                norm.deformations(lam, &mut en);
                let mut dn = [0.0; 4];
                norm.jacobian(lam, &mut dn);
                let mut hn = [0.0; 16];
                norm.hessian_contract(lam, &[mu[n]], &mut hn);
                for a in 0..4 {
                    rr[o + a] += mu[n] * dn[a];
                    for c in 0..4 {
                        kk[(o + a) * nu + o + c] += hn[a * 4 + c];
                    }
                    kk[(o + a) * nu + nf + n] = dn[a];
                    kk[(nf + n) * nu + o + a] = dn[a];
                }
                rr[nf + n] = en[0];
            }
            for a in 0..nf {
                tangent[a * nf..(a + 1) * nf].copy_from_slice(&kk[a * nu..a * nu + nf]);
            }
            let d = solve(kk, rr);
            for a in 0..nf {
                x[7 + a] -= d[a];
            }
            for n in 0..nn - 1 {
                mu[n] -= d[nf + n];
            }
            let scale = 1.0 + max_abs(&x);
            if max_abs(&d[..nf]) < 1e-11 * scale {
                converged = true;
                break;
            }
        }
        assert!(converged, "load step {step} did not converge");
        tips.push([x[nc - 7], x[nc - 6], x[nc - 5]]);
    }
    Chain {
        tips,
        x,
        mu,
        tangent,
    }
}

struct Cantilever {
    beam: SpatialBeam,
    /// free-node coordinates [x_q, λ_q] and the normalisation multiplier σ_n
    z: [f64; 8],
    /// tangent [K + G − K_f + σ_n I] on the 7 free coordinates
    tangent: Vec<f64>,
}

/// One element clamped at p (origin, λ = identity), free node q at (L, 0, 0)
/// with 7 coordinates = 6 beam deformations (flexible) + 1 normalisation
/// (rigid), L = 1.3, EIy = 2e4, EIz = 5e4, GJ = 3e4 (verify3.py).
fn cantilever(force: [f64; 3], moment: [f64; 3]) -> Cantilever {
    let (l, id) = (1.3, [1.0, 0.0, 0.0, 0.0]);
    let beam = SpatialBeam::new(
        [0.0; 3],
        id,
        [l, 0.0, 0.0],
        id,
        Some([0.0, 1.0, 0.0]),
        props(),
    )
    .unwrap();
    let x0 = [
        0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, l, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0,
    ];
    let c = chain_static(std::slice::from_ref(&beam), &x0, force, moment, 1);
    let mut z = [0.0; 8];
    z[..7].copy_from_slice(&c.x[7..14]);
    z[7] = c.mu[0];
    Cantilever {
        beam,
        z,
        tangent: c.tangent,
    }
}

#[test]
fn one_element_cantilever_tip_loads_give_pl3_over_3ei_in_each_plane() {
    // EIz = 5e4 (bending in the x-y plane), EIy = 2e4 (x-z plane): a swapped
    // pairing would give 2.5 times the deflection
    let (l, p) = (1.3, 1e-3);
    let c = cantilever([0.0, p, 0.0], [0.0; 3]);
    let ei_z = c.beam.props.ei_z;
    let dy = c.z[1];
    assert!(
        (dy / (p * l * l * l / (3.0 * ei_z)) - 1.0).abs() < 1e-8,
        "δy = {dy:e}"
    );
    let rot = 2.0 * c.z[6].atan2(c.z[3]);
    assert!((rot / (p * l * l / (2.0 * ei_z)) - 1.0).abs() < 1e-8);
    assert!(c.z[2].abs() < 1e-20);
    let c = cantilever([0.0, 0.0, p], [0.0; 3]);
    let ei_y = c.beam.props.ei_y;
    let dz = c.z[2];
    assert!(
        (dz / (p * l * l * l / (3.0 * ei_y)) - 1.0).abs() < 1e-8,
        "δz = {dz:e}"
    );
    // rotation about −y for a deflection along +z
    let rot = -2.0 * c.z[5].atan2(c.z[3]);
    assert!((rot / (p * l * l / (2.0 * ei_y)) - 1.0).abs() < 1e-8);
    assert!(c.z[1].abs() < 1e-20);
    // the normalisation holds at the solution
    let n2: f64 = c.z[3..7].iter().map(|v| v * v).sum();
    assert!((n2 - 1.0).abs() < 1e-15);
}

#[test]
fn one_element_cantilever_tip_torque_gives_tl_over_gj_and_the_sine_law() {
    let (l, gj) = (1.3, 3e4);
    let c = cantilever([0.0; 3], [1e-3, 0.0, 0.0]);
    let phi = 2.0 * c.z[4].atan2(c.z[3]);
    assert!((phi / (1e-3 * l / gj) - 1.0).abs() < 1e-9, "φ = {phi:e}");
    // large torque: T = (GJ/2l0) sin 2φ (spec §2.5: T = 1000 → φ = 0.043388)
    for t in [1000.0, 5000.0] {
        let c = cantilever([0.0; 3], [t, 0.0, 0.0]);
        let phi = 2.0 * c.z[4].atan2(c.z[3]);
        let expect = 0.5 * (2.0 * t * l / gj).asin();
        assert!(
            (phi - expect).abs() < 1e-12,
            "T = {t}: φ = {phi} vs {expect}"
        );
        if t == 1000.0 {
            assert!((phi - 0.043388).abs() < 5e-7);
        }
        // the reduced tangent along a rotation about x, with σ_n I4, equals
        // the exact dT/dφ = (GJ/l0) cos 2φ (spec §1.2, verify9: 20797.70 at
        // T = 5000, with the normalisation multiplier σ_n = −2279)
        let lam = &c.z[3..7];
        // δλ = ½ E(λ)ᵀ e_x = ½ (0, e_x) ⊗ λ
        let dl = qmul([0.0, 1.0, 0.0, 0.0], [lam[0], lam[1], lam[2], lam[3]]).map(|v| 0.5 * v);
        let mut tv = [0.0; 7];
        tv[3..7].copy_from_slice(&dl);
        let k: f64 = (0..7)
            .map(|a| tv[a] * (0..7).map(|b| c.tangent[a * 7 + b] * tv[b]).sum::<f64>())
            .sum();
        let exact = gj / l * (2.0 * phi).cos();
        assert!((k / exact - 1.0).abs() < 1e-9, "tangent {k} vs {exact}");
        if t == 5000.0 {
            assert!((k - 20797.70).abs() < 0.01, "{k}");
            assert!((c.z[7] + 2279.0).abs() < 1.0, "σ_n = {}", c.z[7]);
        }
    }
}

// ------------------------------------------------------------ mass

/// The configuration-dependent mass ∂f/∂a of `inertia_force` at x (v = 0,
/// g = 0), by dual numbers.
fn inertia_mass(el: &impl ElementModel, model: MassModel, x: &[f64]) -> Vec<f64> {
    let n = el.n_coords();
    let mut m = vec![0.0; n * n];
    let xd: Vec<Dual> = x.iter().map(|&v| Dual::constant(v)).collect();
    let vd = vec![Dual::default(); n];
    for k in 0..n {
        let ad: Vec<Dual> = (0..n)
            .map(|j| Dual::new(0.0, if j == k { 1.0 } else { 0.0 }))
            .collect();
        let mut f = vec![Dual::default(); n];
        el.inertia_force(model, [0.0; 3], &xd, &vd, &ad, &mut f);
        for a in 0..n {
            m[a * n + k] = f[a].du;
        }
    }
    m
}

#[test]
fn cubic_mass_at_the_straight_state_is_hermite_laterally_and_linear_axially() {
    let l = 1.7;
    let id = [1.0, 0.0, 0.0, 0.0];
    let mut p = props();
    p.rho_j = 0.0;
    p.rho_iy = 0.0;
    p.rho_iz = 0.0;
    let b = SpatialBeam::new([0.0; 3], id, [l, 0.0, 0.0], id, Some([0.0, 1.0, 0.0]), p).unwrap();
    let mut x = [0.0; 14];
    x[3] = 1.0;
    x[7] = l;
    x[10] = 1.0;
    let m = inertia_mass(&b, MassModel::Cubic, &x);
    let mt = p.rho_a * l;
    // Hermite (v1, θ1, v2, θ2) with θ = dv/dx: ρAl/420[...]
    let hm = [
        [156.0, 22.0 * l, 54.0, -13.0 * l],
        [22.0 * l, 4.0 * l * l, 13.0 * l, -3.0 * l * l],
        [54.0, 13.0 * l, 156.0, -22.0 * l],
        [-13.0 * l, -3.0 * l * l, -22.0 * l, 4.0 * l * l],
    ]
    .map(|r| r.map(|v| v * mt / 420.0));
    // at λ = identity, a rotation θ about axis k is δλ_k = θ/2; dv/dx = θz in
    // the x-y plane and dw/dx = −θy in the x-z plane
    let planes = [
        ([1usize, 8usize], [6usize, 13usize], 0.5),
        ([2, 9], [5, 12], -0.5),
    ];
    let mut worst = 0.0f64;
    for (tr, rot, sgn) in planes {
        let dof = [(tr[0], 1.0), (rot[0], sgn), (tr[1], 1.0), (rot[1], sgn)];
        for i in 0..4 {
            for j in 0..4 {
                let (a, sa) = dof[i];
                let (c, sc) = dof[j];
                // M in θ = Tᵀ M_λ T with T = ∂λ/∂θ = ±½
                let v = m[a * 14 + c] * sa * sc;
                worst = worst.max((v - hm[i][j]).abs() / mt);
            }
        }
    }
    // axial: the linear consistent mass
    for (i, j, v) in [(0, 0, 2.0), (0, 7, 1.0), (7, 7, 2.0), (7, 0, 1.0)] {
        worst = worst.max((m[i * 14 + j] - v * mt / 6.0).abs() / mt);
    }
    assert!(worst < 1e-14, "cubic vs Hermite/linear: {worst:e}");
    // nothing on λ0, the torsion λ1 or between the planes
    for a in [3usize, 4, 10, 11] {
        for c in 0..14 {
            assert!(m[a * 14 + c].abs() < 1e-14 * mt);
        }
    }
    assert!(m[14 + 2].abs() < 1e-14 * mt && m[14 + 5].abs() < 1e-14 * mt);
    // the constant mass models
    let mut mc = [0.0; 196];
    b.mass(MassModel::Consistent, &mut mc);
    assert_eq!(mc[0], mt / 3.0);
    assert_eq!(mc[7], mt / 6.0);
    assert_eq!(mc[3 * 14 + 3], 0.0);
    b.mass(MassModel::Lumped, &mut mc);
    assert_eq!(mc[8 * 14 + 8], mt / 2.0);
    assert_eq!(mc[8], 0.0);
    b.mass(MassModel::Cubic, &mut mc);
    assert_eq!(max_abs(&mc), 0.0);
}

#[test]
fn cubic_inertia_of_planar_motion_equals_the_planar_cubic_beam() {
    // the same centre line: spatial forces on (x, y, λ) mapped to φ by
    // ∂λ/∂φ = ½(−sin φ/2, 0, 0, cos φ/2) equal the planar ones
    let mut rng = Lcg(81);
    let mut worst = 0.0f64;
    for _ in 0..10 {
        let alpha = rng.next();
        let len = 1.1;
        let (fp0, fq0) = (rng.next(), rng.next());
        let lz = |f: f64| [(0.5 * f).cos(), 0.0, 0.0, (0.5 * f).sin()];
        let mut p = props();
        p.rho_j = 0.0;
        p.rho_iy = 0.0;
        p.rho_iz = 0.0;
        let sb = SpatialBeam::new(
            [0.0; 3],
            lz(fp0),
            [len * alpha.cos(), len * alpha.sin(), 0.0],
            lz(fq0),
            Some([-alpha.sin(), alpha.cos(), 0.0]),
            p,
        )
        .unwrap();
        let pb = PlanarBeam {
            l0: len,
            psi_p: alpha - fp0,
            psi_q: alpha - fq0,
            props: BeamProps::new(1e9, 5e4, p.rho_a),
        };
        let xp = [
            0.1 * rng.next(),
            0.1 * rng.next(),
            fp0 + 0.3 * rng.next(),
            len * alpha.cos() + 0.1 * rng.next(),
            len * alpha.sin() + 0.1 * rng.next(),
            fq0 + 0.3 * rng.next(),
        ];
        let vp: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let ap: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let g = [0.3, -9.81, 0.0];
        let (mut xs, mut vs, mut as_) = ([0.0; 14], [0.0; 14], [0.0; 14]);
        for &(pb_, sb_) in &[(0usize, 0usize), (3, 7)] {
            let f = xp[pb_ + 2];
            let (fd, fdd) = (vp[pb_ + 2], ap[pb_ + 2]);
            xs[sb_..sb_ + 2].copy_from_slice(&xp[pb_..pb_ + 2]);
            vs[sb_..sb_ + 2].copy_from_slice(&vp[pb_..pb_ + 2]);
            as_[sb_..sb_ + 2].copy_from_slice(&ap[pb_..pb_ + 2]);
            let (s, c) = ((0.5 * f).sin(), (0.5 * f).cos());
            xs[sb_ + 3..sb_ + 7].copy_from_slice(&[c, 0.0, 0.0, s]);
            vs[sb_ + 3..sb_ + 7].copy_from_slice(&[-0.5 * s * fd, 0.0, 0.0, 0.5 * c * fd]);
            as_[sb_ + 3..sb_ + 7].copy_from_slice(&[
                -0.5 * s * fdd - 0.25 * c * fd * fd,
                0.0,
                0.0,
                0.5 * c * fdd - 0.25 * s * fd * fd,
            ]);
        }
        let mut fs = [0.0; 14];
        assert!(sb.inertia_force(MassModel::Cubic, g, &xs, &vs, &as_, &mut fs));
        let mut fp = [0.0; 6];
        assert!(pb.inertia_force(MassModel::Cubic, g, &xp, &vp, &ap, &mut fp));
        for (pb_, sb_) in [(0usize, 0usize), (3, 7)] {
            let f = xp[pb_ + 2];
            let (s, c) = ((0.5 * f).sin(), (0.5 * f).cos());
            let fphi = fs[sb_ + 3] * (-0.5 * s) + fs[sb_ + 6] * (0.5 * c);
            worst = worst.max((fphi - fp[pb_ + 2]).abs() / (1.0 + fp[pb_ + 2].abs()));
            for i in 0..2 {
                worst = worst.max((fs[sb_ + i] - fp[pb_ + i]).abs() / (1.0 + fp[pb_ + i].abs()));
            }
            assert!(fs[sb_ + 2].abs() < 1e-13);
        }
        let es = sb.inertia_energy(MassModel::Cubic, g, &xs, &vs);
        let ep = pb.inertia_energy(MassModel::Cubic, g, &xp, &vp);
        worst = worst.max((es.0 - ep.0).abs()).max((es.1 - ep.1).abs());
    }
    assert!(worst < 1e-12, "spatial vs planar cubic inertia: {worst:e}");
}

#[test]
fn beam_inertia_force_power_equals_the_rate_of_its_kinetic_energy() {
    // Lagrange forces of a quadratic T: ẋ·f(x, ẋ, ẍ) = dT/dt (g = 0); cubic
    // centre line and rotary inertia at both nodes, random deformed state
    let mut rng = Lcg(82);
    for model in [MassModel::Cubic, MassModel::Lumped] {
        for _ in 0..5 {
            let (b, x0) = random_beam(&mut rng, false);
            let x = perturb(&mut rng, &x0, b.l0);
            let v: Vec<f64> = (0..14).map(|_| rng.next()).collect();
            let a: Vec<f64> = (0..14).map(|_| rng.next()).collect();
            let mut f = [0.0; 14];
            assert!(b.inertia_force(model, [0.0; 3], &x, &v, &a, &mut f));
            let power: f64 = f.iter().zip(&v).map(|(f, v)| f * v).sum();
            let h = 1e-5;
            let t = |s: f64| {
                let xs: Vec<f64> = (0..14)
                    .map(|k| x[k] + s * v[k] + 0.5 * s * s * a[k])
                    .collect();
                let vs: Vec<f64> = (0..14).map(|k| v[k] + s * a[k]).collect();
                b.inertia_energy(model, [0.0; 3], &xs, &vs).0
            };
            let dt = (t(h) - t(-h)) / (2.0 * h);
            assert!(
                (power - dt).abs() < 1e-7 * (1.0 + dt.abs()),
                "{model:?}: power {power} vs dT/dt {dt}"
            );
        }
    }
    // gravity: −∫ g·δr dm is the force of the potential −∫ g·r dm
    let (b, x0) = random_beam(&mut rng, false);
    let x = perturb(&mut rng, &x0, b.l0);
    let g = [0.5, -9.81, 2.0];
    let z = [0.0; 14];
    let mut f = [0.0; 14];
    b.inertia_force(MassModel::Cubic, g, &x, &z, &z, &mut f);
    let mut f0 = [0.0; 14];
    b.inertia_force(MassModel::Cubic, [0.0; 3], &x, &z, &z, &mut f0);
    for k in 0..14 {
        let h = 1e-6;
        let (mut xp, mut xm) = (x, x);
        xp[k] += h;
        xm[k] -= h;
        let dp = (b.inertia_energy(MassModel::Cubic, g, &xp, &z).1
            - b.inertia_energy(MassModel::Cubic, g, &xm, &z).1)
            / (2.0 * h);
        assert!(
            (f[k] - f0[k] - dp).abs() < 1e-7 * (1.0 + dp.abs()),
            "{k}: {} vs {dp}",
            f[k]
        );
    }
}

// ------------------------------------------------------------ rotary inertia

fn random_inertia(rng: &mut Lcg) -> NodeInertia {
    // J = Q diag(d) Qᵀ, positive definite
    let d = [
        1.0 + rng.next().abs(),
        2.0 + rng.next().abs(),
        0.5 + rng.next().abs(),
    ];
    let q = rot_of_quat(quat(rng.vec3(2.0)));
    let mut j = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            j[r][c] = (0..3).map(|k| q[r][k] * d[k] * q[c][k]).sum();
        }
    }
    NodeInertia { j }
}

/// Body-frame vector → global: R(λ) u.
fn to_global(l: [f64; 4], u: [f64; 3]) -> [f64; 3] {
    let r = rot_of_quat(l);
    [0, 1, 2].map(|i| dot3(r[i], u))
}

#[test]
fn rotary_inertia_force_with_eulers_equations_is_parallel_to_lambda() {
    let mut rng = Lcg(91);
    for torque in [false, true] {
        for _ in 0..10 {
            let jb = random_inertia(&mut rng);
            let l = quat(rng.vec3(3.0));
            let w = rng.vec3(3.0); // body ω'
            let tau = if torque { rng.vec3(2.0) } else { [0.0; 3] }; // body torque
                                                                     // Euler: J ω̇' = τ' − ω' × J ω'
            let jw = [0, 1, 2].map(|i| dot3(jb.j[i], w));
            let rhs = [0, 1, 2].map(|i| tau[i] - cross(w, jw)[i]);
            // solve J ω̇' = rhs (3×3)
            let wd = {
                let a: Vec<f64> = jb.j.iter().flatten().copied().collect();
                let s = solve(a, rhs.to_vec());
                [s[0], s[1], s[2]]
            };
            // λ̇ = ½ λ ⊗ (0, ω'), λ̈ = ½ λ̇ ⊗ (0, ω') + ½ λ ⊗ (0, ω̇')
            let ld = qmul(l, [0.0, w[0], w[1], w[2]]).map(|v| 0.5 * v);
            let a1 = qmul(ld, [0.0, w[0], w[1], w[2]]);
            let a2 = qmul(l, [0.0, wd[0], wd[1], wd[2]]);
            let ldd = [0, 1, 2, 3].map(|k| 0.5 * (a1[k] + a2[k]));
            let mut f = [0.0; 4];
            jb.force(&l, &ld, &ldd, &mut f);
            // the torque's generalised force from the global moment R τ'
            let fm = moment_force(&l, to_global(l, tau));
            let r = [0, 1, 2, 3].map(|k| f[k] - fm[k]);
            // r = μ λ: remove the λ component
            let mu: f64 = (0..4).map(|k| r[k] * l[k]).sum();
            let perp = [0, 1, 2, 3].map(|k| r[k] - mu * l[k]);
            let scale = max_abs(&f).max(1.0);
            assert!(max_abs(&perp) < 1e-13 * scale, "residual ⊥ λ: {perp:?}");
            // the mass matrix is 4 Gᵀ J G: ¼ E M Eᵀ = R J Rᵀ (spec §1.4), via
            // M applied to λ̈-directions ½ λ ⊗ (0, e_k)
            let mut m = [0.0; 16];
            jb.mass_matrix(&l, &mut m);
            for k in 0..3 {
                let mut e = [0.0; 3];
                e[k] = 1.0;
                let dk = qmul(l, [0.0, e[0], e[1], e[2]]).map(|v| 0.5 * v);
                let md: Vec<f64> = (0..4)
                    .map(|i| (0..4).map(|j| m[4 * i + j] * dk[j]).sum())
                    .collect();
                for i in 0..3 {
                    let mut ei = [0.0; 3];
                    ei[i] = 1.0;
                    let di = qmul(l, [0.0, ei[0], ei[1], ei[2]]).map(|v| 0.5 * v);
                    let v: f64 = (0..4).map(|a| di[a] * md[a]).sum();
                    assert!(
                        (v - jb.j[i][k]).abs() < 1e-13 * scale,
                        "{v} vs {}",
                        jb.j[i][k]
                    );
                }
            }
            // kinetic energy ½ ω'ᵀ J ω'
            let t = jb.kinetic_energy(&l, &ld);
            assert!((t - 0.5 * dot3(w, jw)).abs() < 1e-13 * t.max(1.0));
        }
    }
}

#[test]
fn beam_rotary_inertia_is_the_lumped_section_inertia_in_the_node_frames() {
    // J_b = (l0/2) A diag(ρJ, ρIy, ρIz) Aᵀ: in global terms at the initial
    // state, R(λ0) J_b R(λ0)ᵀ = (l0/2)(ρJ e_x e_xᵀ + ρIy e_y e_yᵀ + ρIz e_z e_zᵀ)
    let mut rng = Lcg(92);
    let (b, x0) = random_beam(&mut rng, false);
    let ex: Vec<f64> = (0..3).map(|i| (x0[7 + i] - x0[i]) / b.l0).collect();
    let ex = [ex[0], ex[1], ex[2]];
    for (node, o) in [(0usize, 3usize), (1, 10)] {
        let j = b.node_inertia(node);
        let l = [x0[o], x0[o + 1], x0[o + 2], x0[o + 3]];
        let r = rot_of_quat(l);
        // global tensor R J Rᵀ
        let mut jg = [[0.0; 3]; 3];
        for a in 0..3 {
            for c in 0..3 {
                jg[a][c] = (0..3)
                    .map(|k| (0..3).map(|m| r[a][k] * j.j[k][m] * r[c][m]).sum::<f64>())
                    .sum();
            }
        }
        // along the axis: ρJ l0/2; across: ρIy + ρIz split by orien
        let jx: f64 = (0..3)
            .map(|a| (0..3).map(|c| ex[a] * jg[a][c] * ex[c]).sum::<f64>())
            .sum();
        assert!((jx - b.props.rho_j * b.l0 / 2.0).abs() < 1e-14);
        let tr = jg[0][0] + jg[1][1] + jg[2][2];
        let p = b.props;
        assert!((tr - (p.rho_j + p.rho_iy + p.rho_iz) * b.l0 / 2.0).abs() < 1e-14);
    }
}

// ------------------------------------------------------------ nodal moments

#[test]
fn nodal_moment_power_equals_moment_dot_angular_velocity() {
    let mut rng = Lcg(101);
    for _ in 0..10 {
        let th = rng.vec3(3.0);
        let w = rng.vec3(2.0);
        let m = rng.vec3(5.0);
        let l0 = quat(th);
        // λ(t) = quat(ω t) ⊗ λ0: global angular velocity ω
        let lam = |t: f64| qmul(quat(w.map(|v| v * t)), l0);
        let h = 1e-6;
        let (lp, lm) = (lam(h), lam(-h));
        let ld = [0, 1, 2, 3].map(|k| (lp[k] - lm[k]) / (2.0 * h));
        // ω from R: [ω×] = Ṙ Rᵀ, R from the test's Rodrigues
        let (rp, rm, r0) = (rot_of_quat(lp), rot_of_quat(lm), rot_of_quat(l0));
        let rd = |i: usize, j: usize| (rp[i][j] - rm[i][j]) / (2.0 * h);
        let wx = |i: usize, j: usize| (0..3).map(|k| rd(i, k) * r0[j][k]).sum::<f64>();
        let omega = [wx(2, 1), wx(0, 2), wx(1, 0)];
        assert!(rel_err(&omega, &w) < 1e-8);
        let f = moment_force(&l0, m);
        let power: f64 = (0..4).map(|k| f[k] * ld[k]).sum();
        assert!(
            (power - dot3(m, omega)).abs() < 1e-8 * (1.0 + power.abs()),
            "{power}"
        );
        // reaction: M = ½ E f_λ
        let back = moment_of(&l0, &f);
        assert!(rel_err(&back, &m) < 1e-14);
        // load stiffness = ∂f_λ/∂λ by central differences
        let mut k = [0.0; 16];
        moment_load_stiffness(m, &mut k);
        for j in 0..4 {
            let (mut a, mut b) = (l0, l0);
            a[j] += 1e-6;
            b[j] -= 1e-6;
            let (fa, fb) = (moment_force(&a, m), moment_force(&b, m));
            for i in 0..4 {
                assert!((k[4 * i + j] - (fa[i] - fb[i]) / 2e-6).abs() < 1e-8);
            }
        }
    }
}

#[test]
fn element_kinds_dispatch_to_the_spatial_elements() {
    let mut rng = Lcg(111);
    let (b, x0) = random_beam(&mut rng, false);
    let x = perturb(&mut rng, &x0, b.l0);
    let k = ElementKind::SpatialBeam(b.clone());
    assert_eq!((k.n_coords(), k.n_defs()), (14, 6));
    assert!(k.n_coords() <= MAX_COORDS);
    let (mut e1, mut e2) = ([0.0; 6], [0.0; 6]);
    k.deformations(&x, &mut e1);
    b.deformations(&x, &mut e2);
    assert_eq!(e1, e2);
    let mut s = [0.0; 36];
    k.stiffness(&mut s);
    let l3 = b.l0.powi(3);
    assert_eq!(s[0], b.props.ea / b.l0);
    assert_eq!(s[7], b.props.gj / l3);
    assert_eq!(
        [s[14], s[15], s[20], s[21]],
        [4.0, -2.0, -2.0, 4.0].map(|v| v * b.props.ei_y / l3)
    );
    assert_eq!(
        [s[28], s[29], s[34], s[35]],
        [4.0, -2.0, -2.0, 4.0].map(|v| v * b.props.ei_z / l3)
    );
    let mut sd = [0.0; 36];
    k.damping(&mut sd);
    assert_eq!(sd[28], s[28] * b.props.damping);
    // units and validity bounds (FMU variable table, perturbation bounds)
    assert_eq!((k.deformation_unit(1), k.stress_unit(4)), ("m", "N"));
    assert_eq!(k.validity_bound(2), 0.5 * b.l0);
    let h = ElementKind::SpatialHinge(
        SpatialHinge::new([0.0, 0.0, 1.0], id4(), id4(), 1.0, 0.0).unwrap(),
    );
    assert_eq!((h.deformation_unit(0), h.stress_unit(0)), ("rad", "N.m"));
    assert_eq!((h.deformation_unit(4), h.stress_unit(4)), ("m", "N"));
    let n = ElementKind::EulerNorm(EulerNorm::default());
    assert_eq!((n.n_coords(), n.n_defs()), (4, 1));
    // the normalisation element carries its node's point inertia (any mass
    // model); without one it has no inertia
    let l = quat(rng.vec3(2.0));
    let (ld, ldd) = ([0.1, -0.2, 0.3, 0.05], [0.2, 0.1, -0.3, 0.4]);
    let mut f = [0.0; 4];
    assert!(!n.inertia_force(MassModel::Lumped, [0.0; 3], &l, &ld, &ldd, &mut f));
    assert_eq!(f, [0.0; 4]);
    let jb = random_inertia(&mut rng);
    let nj = ElementKind::EulerNorm(EulerNorm { inertia: jb });
    assert!(nj.inertia_force(MassModel::Consistent, [0.0; 3], &l, &ld, &ldd, &mut f));
    let mut fj = [0.0; 4];
    jb.force(&l, &ld, &ldd, &mut fj);
    assert_eq!(f, fj);
    let t = nj.inertia_energy(MassModel::Lumped, [0.0; 3], &l, &ld);
    assert_eq!(t, (jb.kinetic_energy(&l, &ld), 0.0));
    let _ = Scalar::re(1.0f64);
}

#[test]
fn beam_hinge_and_mass_match_the_independent_numpy_reference_values() {
    // values printed by the spec's independent numpy scripts
    // (spatial_check/sp.py Beam.defs, Hinge.raw; massmod.py beam_cubic_mass,
    // node_inertia_body, rot_mass) for this configuration
    let lp0 = [
        0.9528748528860296,
        0.14763625576652625,
        -0.2460604262775438,
        0.09842417051101751,
    ];
    let lq0 = [
        0.9344782872121428,
        -0.19561250161002314,
        0.048903125402505784,
        0.2934187524150347,
    ];
    let x = [
        0.15,
        -0.1,
        0.25,
        0.9381483350397287,
        0.24482412203680515,
        -0.14689447322208307,
        0.19585929762944412,
        1.2,
        0.55,
        0.05,
        0.9013534240972048,
        -0.09668963221491964,
        0.16920685637610933,
        0.38675852885967854,
    ];
    let xd = [
        0.3, -0.2, 0.1, 0.05, -0.1, 0.2, 0.15, -0.3, 0.25, 0.1, -0.1, 0.2, 0.05, -0.15,
    ];
    let defs = [
        -0.13256539863543687,
        0.16305926931010298,
        -0.4228375496605042,
        0.44797297111794154,
        -0.01969175570016301,
        -0.24004647239671617,
    ];
    let defs_corrected_e2 = 0.08425781466695582;
    let cubic_h = [
        0.01043600510091882,
        -0.07367910861333771,
        0.04387081103174195,
        -0.00963843746135801,
        -0.00788229525288033,
        -0.027881035590134773,
        -0.02914516297158868,
        -0.0261994264006215,
        -0.11539922033036927,
        0.06983996149069782,
        -0.005691106561104723,
        0.004576631284498947,
        0.023777024421336945,
        0.04043133920824318,
    ];
    let m_row1 = [
        -0.045711282017662946,
        1.0089899141584995,
        0.010286746013594665,
        -0.01646493233619824,
        0.1686509910009406,
        0.07123553811547649,
        0.24897182260961845,
        0.06294809575154894,
        0.3946581142204945,
        -0.0290185772776776,
        0.04019787528131096,
        -0.05998476001397382,
        0.009440212427566848,
        -0.17081180623395367,
    ];
    let m_row12 = [
        0.019426667777048254,
        0.009440212427566846,
        0.20456380507407274,
        -0.052971507453582124,
        0.05332036981158375,
        -0.09015501312146787,
        -0.0016402932782658326,
        0.058059017275870164,
        0.03163551795735883,
        0.3357321652047574,
        0.01709977996424733,
        -0.0477725962474048,
        0.14674823633354342,
        0.01968512021546831,
    ];
    let rot_m_row2 = [
        0.0072706691748350965,
        0.01080944483977267,
        0.040262754552965886,
        -0.018140588402359086,
    ];
    let rot_h = [
        -0.005396140122026041,
        -0.0008185270012103333,
        7.420322694320187e-05,
        0.0011540910706108554,
    ];
    let hinge = [
        -0.1780977850093442,
        0.08014852472710254,
        -0.03524461806226743,
    ];

    let mut p = props();
    let b = SpatialBeam::new(
        [0.1, -0.2, 0.3],
        lp0,
        [1.3, 0.4, -0.1],
        lq0,
        Some([0.2, 0.9, 0.4]),
        p,
    )
    .unwrap();
    let mut e = [0.0; 6];
    b.deformations(&x, &mut e);
    assert!(rel_err(&e, &defs) < 1e-14, "{e:?}");
    b.clone()
        .with_torsion_correction(true)
        .deformations(&x, &mut e);
    assert!((e[1] - defs_corrected_e2).abs() < 1e-15);
    // rotary inertia of node p
    let jp = b.node_inertia(0);
    let mut mr = [0.0; 16];
    jp.mass_matrix(&x[3..7], &mut mr);
    assert!(rel_err(&mr[8..12], &rot_m_row2) < 1e-14);
    let mut hr = [0.0; 4];
    jp.force(&x[3..7], &xd[3..7], &[0.0; 4], &mut hr);
    assert!(rel_err(&hr, &rot_h) < 1e-14, "{hr:?}");
    // cubic translational mass alone
    p.rho_j = 0.0;
    p.rho_iy = 0.0;
    p.rho_iz = 0.0;
    let bt = SpatialBeam::new(
        [0.1, -0.2, 0.3],
        lp0,
        [1.3, 0.4, -0.1],
        lq0,
        Some([0.2, 0.9, 0.4]),
        p,
    )
    .unwrap();
    let m = inertia_mass(&bt, MassModel::Cubic, &x);
    assert!(rel_err(&m[14..28], &m_row1) < 1e-14);
    assert!(rel_err(&m[12 * 14..13 * 14], &m_row12) < 1e-14);
    let mut h = [0.0; 14];
    bt.inertia_force(MassModel::Cubic, [0.0; 3], &x, &xd, &[0.0; 14], &mut h);
    assert!(rel_err(&h, &cubic_h) < 1e-13, "{h:?}");
    // hinge (numpy: 8 coordinates [λp, λq])
    let hg = SpatialHinge::new([0.3, -0.7, 0.5], lp0, lq0, 0.0, 0.0).unwrap();
    hg.deformations(&x, &mut e);
    assert!(rel_err(&e[..3], &hinge) < 1e-14, "{e:?}");
}

#[test]
fn nested_dual_paths_of_the_engine_agree_with_the_hyper_dual_hessian() {
    // the engine differentiates DD and vᵀD²Dv once more with dual numbers
    // (Dual<Dual> and Jet<Dual> here): both must equal the Hessian
    let mut rng = Lcg(121);
    for make_hinge in [false, true] {
        let (el, x0) = if make_hinge {
            let (h, x0, _) = random_hinge(&mut rng);
            (ElementKind::SpatialHinge(h), x0)
        } else {
            let (b, x0) = random_beam(&mut rng, true);
            (ElementKind::SpatialBeam(b), x0)
        };
        let x = perturb(&mut rng, &x0, 0.5);
        let v: Vec<f64> = (0..14).map(|_| rng.next()).collect();
        let sigma: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let mut h = [0.0; 196];
        el.hessian_contract(&x, &sigma, &mut h);
        let mut worst = 0.0f64;
        for b in 0..14 {
            let xd: Vec<Dual> = (0..14)
                .map(|k| Dual::new(x[k], if k == b { 1.0 } else { 0.0 }))
                .collect();
            let mut dd = [Dual::default(); 84];
            el.jacobian(&xd, &mut dd);
            for a in 0..14 {
                let s: f64 = (0..6).map(|i| sigma[i] * dd[i * 14 + a].du).sum();
                worst = worst.max((s - h[a * 14 + b]).abs() / (1.0 + h[a * 14 + b].abs()));
            }
            // ∂(vᵀD²Dᵢv)/∂x_b by a jet over duals vs FD of the f64 jet
            let vd: Vec<Dual> = v.iter().map(|&c| Dual::constant(c)).collect();
            let mut ds = [Dual::default(); 6];
            el.directional_second(&xd, &vd, &mut ds);
            let hh = 1e-6;
            let (mut xp, mut xm) = (x, x);
            xp[b] += hh;
            xm[b] -= hh;
            let (mut sp, mut sm) = ([0.0; 6], [0.0; 6]);
            el.directional_second(&xp, &v, &mut sp);
            el.directional_second(&xm, &v, &mut sm);
            for i in 0..6 {
                let fd = (sp[i] - sm[i]) / (2.0 * hh);
                assert!((ds[i].re - sp[i].midpoint(sm[i])).abs() < 1e-8);
                assert!(
                    (ds[i].du - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{} vs {fd}",
                    ds[i].du
                );
            }
        }
        assert!(worst < 1e-12, "nested dual vs hyper-dual: {worst:e}");
    }
}

#[test]
fn bathe_bolourchi_45_degree_bend_with_8_elements_matches_the_numpy_model_and_the_8_code_mean() {
    // spec §7b: R = 100 from (0, 0, 0) to (29.29, 70.71, 0), E = 1e7, A = 1,
    // I = 1/12, GJ = 8.333e5, dead tip load in z; the element's own numpy
    // model (verify4.py): (22.235, 58.711, 40.279) at F = 300 and
    // (15.630, 46.933, 53.661) at F = 600; 8-code mean (22.28, 58.74, 40.12)
    // and (15.67, 46.99, 53.52), within 0.5 %
    let (nel, r) = (8, 100.0);
    let p = SpatialBeamProps {
        ea: 1e7,
        gj: 1e7 / 2.0 / 6.0,
        ei_y: 1e7 / 12.0,
        ei_z: 1e7 / 12.0,
        ..Default::default()
    };
    let id = [1.0, 0.0, 0.0, 0.0];
    let pos: Vec<[f64; 3]> = (0..=nel)
        .map(|k| {
            let th = k as f64 / nel as f64 * PI / 4.0;
            [r - r * th.cos(), r * th.sin(), 0.0]
        })
        .collect();
    let beams: Vec<SpatialBeam> = (0..nel)
        .map(|k| SpatialBeam::new(pos[k], id, pos[k + 1], id, Some([0.0, 0.0, 1.0]), p).unwrap())
        .collect();
    let x0: Vec<f64> = pos
        .iter()
        .flat_map(|q| [q[0], q[1], q[2], 1.0, 0.0, 0.0, 0.0])
        .collect();
    let tips = chain_static(&beams, &x0, [0.0, 0.0, 600.0], [0.0; 3], 12).tips;
    let (t300, t600) = (tips[5], tips[11]);
    for (tip, numpy, mean) in [
        (t300, [22.235, 58.711, 40.279], [22.28, 58.74, 40.12]),
        (t600, [15.630, 46.933, 53.661], [15.67, 46.99, 53.52]),
    ] {
        eprintln!("45° bend tip {tip:?}");
        for i in 0..3 {
            assert!(
                (tip[i] - numpy[i]).abs() < 6e-4,
                "{tip:?} vs numpy {numpy:?}"
            );
            assert!(
                (tip[i] / mean[i] - 1.0).abs() < 5e-3,
                "{tip:?} vs mean {mean:?}"
            );
        }
    }
}

/// `nel` equal beams on the x axis from the origin, length `l` [m], orien
/// = y, all nodes at λ = identity; and their coordinates.
fn straight_chain(nel: usize, l: f64, p: SpatialBeamProps) -> (Vec<SpatialBeam>, Vec<f64>) {
    let id = [1.0, 0.0, 0.0, 0.0];
    let pos: Vec<[f64; 3]> = (0..=nel)
        .map(|k| [k as f64 * l / nel as f64, 0.0, 0.0])
        .collect();
    let beams = (0..nel)
        .map(|k| SpatialBeam::new(pos[k], id, pos[k + 1], id, Some([0.0, 1.0, 0.0]), p).unwrap())
        .collect();
    let x = pos
        .iter()
        .flat_map(|q| [q[0], q[1], q[2], 1.0, 0.0, 0.0, 0.0])
        .collect();
    (beams, x)
}

/// Sorted eigenvalues μ of Tᵀ A T v = μ Tᵀ B T v (B positive definite on
/// the tangent space), T the tangent basis of the free nodes 1.. of `x`:
/// positions and ½ E(λ)ᵀ e_i = ½ (0, e_i) ⊗ λ (δλ of a rotation δθ).
fn tangent_space_eigenvalues(x: &[f64], a: &[f64], b: &[f64]) -> Vec<f64> {
    let nc = x.len();
    let nel = nc / 7 - 1;
    let nt = 6 * nel;
    let mut t = vec![0.0; nc * nt];
    for n in 1..=nel {
        let c = 6 * (n - 1);
        let lam = [x[7 * n + 3], x[7 * n + 4], x[7 * n + 5], x[7 * n + 6]];
        for i in 0..3 {
            t[(7 * n + i) * nt + c + i] = 1.0;
            let mut e = [0.0; 4];
            e[i + 1] = 1.0;
            let col = qmul(e, lam).map(|v| 0.5 * v);
            for k in 0..4 {
                t[(7 * n + 3 + k) * nt + c + 3 + i] = col[k];
            }
        }
    }
    let tm = nalgebra::DMatrix::from_row_slice(nc, nt, &t);
    let ar = tm.transpose() * nalgebra::DMatrix::from_row_slice(nc, nc, a) * &tm;
    let br = tm.transpose() * nalgebra::DMatrix::from_row_slice(nc, nc, b) * &tm;
    // B = L Lᵀ: the eigenvalues of L⁻¹ A L⁻ᵀ
    let linv = br
        .cholesky()
        .expect("B positive definite")
        .l()
        .try_inverse()
        .unwrap();
    let c = &linv * ar * linv.transpose();
    let c = (&c + c.transpose()) * 0.5;
    let mut mu: Vec<f64> = nalgebra::SymmetricEigen::new(c)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    mu.sort_by(f64::total_cmp);
    mu
}

#[test]
fn buckling_of_an_8_element_cantilever_is_pi2_ei_over_4l2_in_both_planes() {
    // spec §3 (verify8.py): L = 2, EIy = 1, EIz = 2, unit compressive tip
    // load; eig(K0, −G0) on the tangent space of the Euler nodes (δλ = ½Eᵀδθ)
    // with G0 = Σσ D²D + σ_n I4: 0.61686 (EIy) and 1.23372 (EIz) against
    // π²EI/(4L²) = 0.61685, 1.23370 (within 0.01 %)
    let (nel, l) = (8, 2.0);
    let p = SpatialBeamProps {
        ea: 1e5,
        gj: 1.0,
        ei_y: 1.0,
        ei_z: 2.0,
        ..Default::default()
    };
    let (beams, x0) = straight_chain(nel, l, p);
    let Chain { x, mu, .. } = chain_static(&beams, &x0, [-1.0, 0.0, 0.0], [0.0; 3], 1);
    let (_, k, mut g) = assemble(&beams, &x);
    let nc = x.len();
    for (n, m) in mu.iter().enumerate() {
        let o = 7 * (n + 1) + 3;
        for a in 0..4 {
            g[(o + a) * nc + o + a] += m;
        }
    }
    // −G0 v = (1/α) K0 v
    let neg_g: Vec<f64> = g.iter().map(|v| -v).collect();
    let mut alphas: Vec<f64> = tangent_space_eigenvalues(&x, &neg_g, &k)
        .into_iter()
        .filter(|&v| v > 1e-9)
        .map(|v| 1.0 / v)
        .collect();
    alphas.sort_by(f64::total_cmp);
    let (py, pz) = (
        PI * PI * p.ei_y / (4.0 * l * l),
        PI * PI * p.ei_z / (4.0 * l * l),
    );
    eprintln!("buckling load factors {:?} vs {py}, {pz}", &alphas[..3]);
    assert!((alphas[0] / py - 1.0).abs() < 1e-4, "{} vs {py}", alphas[0]);
    let second = alphas
        .iter()
        .copied()
        .find(|&v| (v / pz - 1.0).abs() < 1e-2)
        .unwrap();
    assert!((second / pz - 1.0).abs() < 1e-4, "{second} vs {pz}");
    assert!((alphas[0] - 0.61686).abs() < 1e-5);
    assert!((second - 1.23372).abs() < 1e-5);
}

#[test]
fn cantilever_frequencies_with_cubic_mass_and_lumped_rotary_inertia_match_the_spec() {
    // spec §7c (verify5.py): L = 1, EIy = 2, EIz = 3, GJ = 1, EA = 1e4,
    // ρA = 1, ρJ = 0.01, ρIy = ρIz = 0, 8 elements, cubic mass: 4.9724,
    // 6.0899, 15.6827, 31.1640, 38.1679 rad/s; the torsion mode equals the
    // lumped chain value 2N √(GJ/ρJ)/L sin(π/4N) exactly, the first bending
    // modes (βL)² √(EI/ρA L⁴) within 0.01 %.
    let (nel, l) = (8usize, 1.0);
    let p = SpatialBeamProps {
        ea: 1e4,
        gj: 1.0,
        ei_y: 2.0,
        ei_z: 3.0,
        rho_a: 1.0,
        rho_j: 0.01,
        ..Default::default()
    };
    let (beams, x) = straight_chain(nel, l, p);
    let nc = x.len();
    let (_, k, g) = assemble(&beams, &x);
    let mut m = vec![0.0; nc * nc];
    for (e, b) in beams.iter().enumerate() {
        let me = inertia_mass(b, MassModel::Cubic, &x[7 * e..7 * e + 14]);
        let mut mc = [0.0; 196];
        b.mass(MassModel::Cubic, &mut mc);
        for a in 0..14 {
            for c in 0..14 {
                m[(7 * e + a) * nc + 7 * e + c] += me[a * 14 + c] + mc[a * 14 + c];
            }
        }
    }
    let kk: Vec<f64> = k.iter().zip(&g).map(|(a, b)| a + b).collect();
    let w: Vec<f64> = tangent_space_eigenvalues(&x, &kk, &m)
        .iter()
        .map(|v| v.sqrt())
        .collect();
    eprintln!("cantilever frequencies {:?}", &w[..5]);
    for (got, spec) in w.iter().zip([4.9724, 6.0899, 15.6827, 31.1640, 38.1679]) {
        assert!((got - spec).abs() < 6e-5, "{got} vs {spec}");
    }
    let n = nel as f64;
    let chain = 2.0 * n * (p.gj / p.rho_j).sqrt() / l * (PI / (4.0 * n)).sin();
    assert!(
        (w[2] / chain - 1.0).abs() < 1e-12,
        "torsion {} vs {chain}",
        w[2]
    );
    let bl: f64 = 1.875_104_068_711_961;
    for (got, ei) in [(w[0], p.ei_y), (w[1], p.ei_z)] {
        let exact = bl * bl * (ei / (p.rho_a * l.powi(4))).sqrt();
        assert!((got / exact - 1.0).abs() < 1e-4, "{got} vs {exact}");
    }
}

#[test]
fn hinge_initial_angle_offsets_e1_and_its_branch_but_not_the_derivatives() {
    // e1 = e1_0 + rotation since the start: with e1_0 = 3.0 rad a further
    // 0.5 rad about the axis gives 3.5 (not 3.5 − 2π, as the branch nearest
    // 0 of the raw angle would), and the reference picks the branch as for
    // a hinge without offset.
    let mut rng = Lcg(54);
    for _ in 0..4 {
        let (h0, x0, a) = random_hinge(&mut rng);
        let e10 = 3.0;
        let h = h0.clone().with_initial_angle(e10);
        let mut e = [0.0; 6];
        h.deformations(&x0, &mut e);
        assert!((e[0] - e10).abs() < 1e-14, "{e:?}");
        for (phi, reference) in [(0.5, 3.4), (0.5 + 2.0 * PI, 3.4 + 2.0 * PI), (-7.0, -4.0)] {
            let mut x = x0;
            let lq = qmul(quat(a.map(|v| v * phi)), [x0[10], x0[11], x0[12], x0[13]]);
            x[10..14].copy_from_slice(&lq);
            let mut r = [0.0; 6];
            r[0] = reference;
            let mut e = [0.0; 6];
            h.deformations_near(&x, &r, &mut e);
            assert!(
                (e[0] - (e10 + phi)).abs() < 1e-12,
                "φ = {phi}: e1 = {}",
                e[0]
            );
            let mut e_plain = [0.0; 6];
            r[0] = reference - e10;
            h0.deformations_near(&x, &r, &mut e_plain);
            assert!((e[0] - e10 - e_plain[0]).abs() < 1e-12);
            assert_eq!(&e[1..], &e_plain[1..]);
            let xd = rng.vec3(1.0);
            let mut v = [0.0; 14];
            v[10..13].copy_from_slice(&xd);
            assert_eq!(dd_times(&h, &x, &v), dd_times(&h0, &x, &v));
        }
    }
}

// ------------------------------------------------------------ tangent tables

/// The symmetric tables of `second_derivatives` (n(n+1)/2 hyper-dual passes)
/// against the n² passes of the default (a Dual pass of the AD Jacobian per
/// coordinate) at a deformed state with a random velocity: entries a ≤ b
/// equal (bit for bit but for the sign of zeros), mirrored ones and ∂h/∂v
/// to rounding. Returns the worst relative differences (mirrored ∂DD/∂x,
/// ∂h/∂v), relative to each deformation's largest entry.
fn symmetric_tables_vs_full<E: ElementModel>(el: &E, x: &[f64], rng: &mut Lcg) -> (f64, f64) {
    let (n, m) = (el.n_coords(), el.n_defs());
    let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut dj = vec![0.0; m * n * n];
    let mut hv = vec![0.0; m * n];
    el.second_derivatives(x, &v, &mut dj, &mut hv);
    let mut dj_full = vec![0.0; m * n * n];
    let mut hv_full = vec![0.0; m * n];
    dual_jacobian_derivative(el, x, &mut dj_full);
    dual_velocity_second(el, x, &v, &mut hv_full);
    let (mut mirror, mut vel) = (0.0f64, 0.0f64);
    for i in 0..m {
        let hi = &dj_full[i * n * n..(i + 1) * n * n];
        let scale = max_abs(hi).max(1e-300);
        for a in 0..n {
            for b in 0..n {
                let (got, full) = (dj[(i * n + a) * n + b], hi[a * n + b]);
                if a <= b {
                    // the same pass, or an entry the element knows is 0
                    // (== : the full pass may give −0)
                    assert!(got == full, "D{i} ({a}, {b}): {got:e} vs {full:e}");
                } else {
                    mirror = mirror.max((got - full).abs() / scale);
                }
            }
        }
        let hvi = &hv_full[i * n..(i + 1) * n];
        let vs = max_abs(hvi).max(1e-300);
        for b in 0..n {
            vel = vel.max((hv[i * n + b] - hvi[b]).abs() / vs);
        }
    }
    (mirror, vel)
}

#[test]
fn spatial_symmetric_second_derivative_tables_match_the_full_dual_passes_to_1e_13() {
    let mut rng = Lcg(0x5eed_7ab1e);
    let (mut mirror, mut vel) = (0.0f64, 0.0f64);
    for k in 0..6 {
        let (b, x0) = random_beam(&mut rng, k % 2 == 1);
        let x = perturb(&mut rng, &x0, b.l0);
        let (m, v) = symmetric_tables_vs_full(&b, &x, &mut rng);
        let (h, x, _) = random_hinge(&mut rng);
        let (mh, vh) = symmetric_tables_vs_full(&h, &perturb(&mut rng, &x, 1.0), &mut rng);
        mirror = mirror.max(m).max(mh);
        vel = vel.max(v).max(vh);
    }
    println!("max relative difference: mirrored ∂DD/∂x {mirror:.2e}, ∂h/∂v {vel:.2e}");
    assert!(mirror < 1e-13, "{mirror:e}");
    assert!(vel < 1e-13, "{vel:e}");
}

#[test]
fn planar_beam_second_derivative_tables_equal_the_default_dual_passes() {
    let mut rng = Lcg(0xb1d_1de);
    for _ in 0..20 {
        let pb = PlanarBeam {
            l0: 0.3 + 0.2 * rng.next(),
            psi_p: rng.next(),
            psi_q: rng.next(),
            props: BeamProps::new(1e9, 5e4, 2.0),
        };
        let x: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let v: Vec<f64> = (0..6).map(|_| rng.next()).collect();
        let (mut dj, mut hv) = ([0.0; 108], [0.0; 18]);
        pb.second_derivatives(&x, &v, &mut dj, &mut hv);
        let (mut dj_d, mut hv_d) = ([0.0; 108], [0.0; 18]);
        dual_jacobian_derivative(&pb, &x, &mut dj_d);
        dual_velocity_second(&pb, &x, &v, &mut hv_d);
        // == (not to_bits): the sign of an exact zero may differ
        assert_eq!(dj, dj_d);
        // ∂h/∂v from the analytic Hessians against Dual passes of the
        // closed-form convective term (two derivations): to rounding
        let scale = hv_d.iter().fold(1.0f64, |m, y| m.max(y.abs()));
        for (a, b) in hv.iter().zip(&hv_d) {
            assert!((a - b).abs() < 1e-13 * scale, "{hv:?} vs {hv_d:?}");
        }
    }
}
