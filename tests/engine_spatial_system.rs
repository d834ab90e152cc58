//! Spatial scenes through the scene reader and the engine (issue 9, "What
//! must be shown", system level). References: the planar engine on the same
//! mechanism (spatial.md §7f: orien = in-plane normal, hinge axis z, planar
//! ρI = spatial ρIz), whose own validation is tests/engine_spinup_validation.

use std::path::Path;

use flexplant::engine::model::MassModel;
use flexplant::engine::output::{record_nonlinear, Record, RunOptions};
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::scene::Scene;

fn root(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn scene(rel: &str, elements: Option<usize>, mass: Option<MassModel>) -> MechanismScene {
    let path = root(rel);
    let text = std::fs::read_to_string(&path).expect("scene file");
    let s = Scene::from_text(Path::new(&path), text).expect("scene");
    load(&s, &Overrides { elements, mass }).expect("loads")
}

fn run(s: &MechanismScene, t_end: f64) -> Record {
    let mut o = RunOptions::from_scene(s);
    o.t_end = t_end;
    record_nonlinear(s, &o).expect("simulates").0
}

/// max over rows of |a − b| / max(|b|_∞ over the column, floor).
fn rel_diff(a: &[f64], b: &[f64], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(floor, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

/// Compare the shared columns of a planar and a spatial record; the spatial
/// z columns must be exactly 0.
fn same_histories(planar: &Record, spatial: &Record, tol: f64) {
    assert_eq!(planar.rows.len(), spatial.rows.len());
    for name in &planar.names {
        let a = spatial
            .column(name)
            .unwrap_or_else(|| panic!("spatial has no {name}"));
        let b = planar.column(name).unwrap();
        let d = rel_diff(&a, &b, 1e-12);
        println!("{name}: relative difference {d:.2e}");
        assert!(d <= tol, "{name}: spatial vs planar {d:.3e} > {tol:.0e}");
    }
    let mut nz = 0;
    for name in spatial.names.iter().filter(|n| n.ends_with(".z")) {
        nz += 1;
        let z = spatial.column(name).unwrap();
        assert!(z.iter().all(|&v| v == 0.0), "{name} is not identically 0");
    }
    assert!(nz > 0, "the spatial record has no z column");
}

#[test]
fn spinup_beam_as_spatial_scene_equals_planar_and_stays_in_plane() {
    for mass in [MassModel::Lumped, MassModel::Consistent, MassModel::Cubic] {
        let p = scene("examples/one_link/scene.toml", Some(4), Some(mass));
        let s = scene("tests/data/one_link_spatial.toml", Some(4), Some(mass));
        // 4 beams × 6 + hinge 6 + 5 normalisations = 7 × 5 free coordinates
        assert_eq!(s.mechanism.n_free(), 35);
        let (rp, rs) = (run(&p, 8.0), run(&s, 8.0));
        println!("{mass:?}");
        same_histories(&rp, &rs, 1e-9);
    }
}
