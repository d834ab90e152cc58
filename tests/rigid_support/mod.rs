//! Shared helper of the rigid-body reduction tests: u0(t), M̄ee0(t) of a
//! reduction against the rigidified finite-element evaluation
//! (`NominalDynamics`) along the nominal trajectory.
#![allow(dead_code)]

use std::sync::Arc;

use flexplant::engine::model::Mechanism;
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::perturbation::linearize::NominalMotion;
use flexplant::perturbation::nominal::NominalDynamics;
use flexplant::perturbation::rigidify;
use flexplant::scene::Scene;

/// The scene at `file` (relative to the crate) with its text edited by
/// `edit`, `elements` per link if given.
pub fn scene(
    file: &str,
    edit: &dyn Fn(String) -> String,
    elements: Option<usize>,
) -> MechanismScene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    let mut s = Scene::load(&path).expect("scene");
    s.text = edit(s.text.clone());
    load(
        &s,
        &Overrides {
            elements,
            mass: None,
        },
    )
    .expect("mechanism scene")
}

/// Largest differences of u0 and M̄ee0 (each relative to its own largest
/// magnitude along the trajectory) between `reduced` and the
/// finite-element evaluation at `n` times in [0, t_end], both ends
/// included. `make` builds the reduced evaluator from the rigidified
/// mechanism; it returns (u0, M̄ee0) at a time.
pub fn compare<R>(
    ms: &MechanismScene,
    t_end: f64,
    n: usize,
    make: impl FnOnce(Arc<Mechanism>) -> R,
    mut eval: impl FnMut(&mut R, f64, &NominalMotion) -> (Vec<f64>, Vec<f64>),
) -> (f64, f64) {
    let rigid = Arc::new(rigidify(&ms.mechanism));
    let nominal = NominalMotion::from_scene(ms).expect("nominal motion");
    let dt = 0.01;
    let points = (t_end / dt).ceil() as usize + 1;
    let mut fe = NominalDynamics::new(rigid.clone(), &nominal, 0.0, dt, points).expect("fe");
    let mut rb = make(rigid);
    let (mut a_u, mut a_m) = (Vec::new(), Vec::new());
    let (mut b_u, mut b_m) = (Vec::new(), Vec::new());
    for k in 0..n {
        // times off the grid, both ends included
        let t = t_end * k as f64 / (n - 1) as f64;
        fe.eval(t, &nominal).expect("fe eval");
        let (u, m) = eval(&mut rb, t, &nominal);
        a_u.extend_from_slice(&fe.u0);
        a_m.extend_from_slice(&fe.mee);
        b_u.extend_from_slice(&u);
        b_m.extend_from_slice(&m);
    }
    let rel = |a: &[f64], b: &[f64]| {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0, "a nonzero reference");
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    };
    (rel(&a_u, &b_u), rel(&a_m, &b_m))
}
