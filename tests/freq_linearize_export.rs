//! The linearisation export (`flexplant linearize`) is the perturbation
//! fidelity as data: an LTV plant (`kind = "ltv"`) built from the exported
//! `.npz` and its scene steps to the mechanism FMU's perturbation outputs
//! (the same equations, the same generalised-α steps), and the frozen
//! sampled closed loop of `flexplant bode` agrees with its frequency-domain
//! prediction for the example controllers.

use std::path::PathBuf;

use flexplant::freq::{
    dominant_eigenvalue, log_grid, margins, sampled_closed_loop, Controller, Frozen,
};
use flexplant::ltv::LtvModel;
use flexplant::mechanism::MechanismModel;
use flexplant::perturbation::export::{ExportOptions, Linearization};
use flexplant::perturbation::Stiffening;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexplant_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn two_link_export() -> (flexplant::engine::scene::MechanismScene, Linearization) {
    export_of(&root().join("examples/two_link_planar/scene.toml"))
}

/// The full-variant export (Kp = 0, with excitation) of the two-actuator
/// scene at `path`.
fn export_of(path: &std::path::Path) -> (flexplant::engine::scene::MechanismScene, Linearization) {
    let (ms, settings) = flexplant::cli::perturbation::load(path, &Default::default()).unwrap();
    let opts = ExportOptions {
        stiffening: Stiffening::Full,
        kp: vec![0.0; 2],
        internal_excitation: true,
        grid: settings.grid,
        t_end: ms.simulation.t_end,
    };
    let lz = Linearization::build(&ms, &opts).unwrap();
    (ms, lz)
}

fn vr(m: &dyn PlantModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

#[test]
fn ltv_plant_from_the_exported_npz_steps_to_the_perturbation_fidelity_outputs() {
    let names = ["de[1]", "de[2]", "tip.dx", "tip.dy", "elbow.dx", "elbow.dy"];
    ltv_export_steps_to_the_fidelity(&root().join("examples/two_link_planar/scene.toml"), &names);
}

#[test]
fn spatial_export_has_p_dz_rows_and_steps_to_the_perturbation_fidelity_outputs() {
    // the spatial two-link arm with its elbow axis tilted out of the plane
    // (z, 0.3 x): du[2] moves the tip out of the plane, so tip.dz responds
    let dir = scratch("export_spatial");
    let text = std::fs::read_to_string(root().join("tests/data/two_link_spatial.toml")).unwrap();
    let elbow = "nodes = [\"elbow\", \"forearm\"]\nclass = \"joint\"\naxis = [0.0, 0.0, 1.0]";
    assert!(text.contains(elbow));
    let text = text.replacen(
        elbow,
        "nodes = [\"elbow\", \"forearm\"]\nclass = \"joint\"\naxis = [0.3, 0.0, 1.0]",
        1,
    );
    let path = dir.join("two_link_tilted.toml");
    std::fs::write(&path, text).unwrap();
    let (_, lz) = export_of(&path);
    let outputs: Vec<&str> = lz.outputs.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(
        outputs,
        ["de[1]", "de[2]", "tip.dx", "tip.dy", "tip.dz", "elbow.dx", "elbow.dy", "elbow.dz"]
    );
    let cy = lz.array("Cy");
    assert_eq!(cy.shape[1], 8);
    ltv_export_steps_to_the_fidelity(&path, &outputs);
    let _ = std::fs::remove_dir_all(&dir);
}

/// An LTV plant from the export of `scene` (written as `.npz` with its ltv
/// scene) and the mechanism FMU in the perturbation fidelity, both driven
/// by the same δu(t) for 1.5 s: the outputs `names` agree to 1e-12 of
/// their maximum (`de` everywhere, point deviations on the grid).
fn ltv_export_steps_to_the_fidelity(scene: &std::path::Path, names: &[&str]) {
    let (ms, lz) = export_of(scene);
    let stem = scene.file_stem().unwrap().to_string_lossy();
    let dir = scratch(&format!("export_ltv_{stem}"));
    let npz = dir.join("two_link.npz");
    lz.write_npz(&npz).unwrap();
    let sim = &ms.simulation;
    let text = lz.ltv_scene("two_link.npz", sim.step, sim.rho_inf, sim.t_end, sim.step);
    let scene_path = dir.join("two_link.ltv.toml");
    std::fs::write(&scene_path, &text).unwrap();
    let ltv = LtvModel::from_scene(&Scene::load(&scene_path).unwrap()).expect("ltv scene");
    let mech = MechanismModel::from_scene(&Scene::load(scene).unwrap()).unwrap();
    let (mut vl, mut vm) = (ltv.start_values(), mech.start_values());
    let max_step = 2.5e-4;
    vl[vr(&ltv, "maxStep")] = max_step;
    vm[vr(&mech, "maxStep")] = max_step;
    let mut il = ltv.instantiate();
    let mut im = mech.instantiate();
    il.initialize(0.0, &mut vl).unwrap();
    im.initialize(0.0, &mut vm).unwrap();
    let no = names.len();
    let (rl, rm): (Vec<usize>, Vec<usize>) =
        names.iter().map(|n| (vr(&ltv, n), vr(&mech, n))).unzip();
    let (ul, um) = (
        [vr(&ltv, "du[1]"), vr(&ltv, "du[2]")],
        [vr(&mech, "du[1]"), vr(&mech, "du[2]")],
    );
    // 1 ms communication step; the grid is 5 ms: the tip rows agree on the
    // grid (the fidelity interpolates them in the joint frame, the LTV
    // plant the rotated rows), de everywhere
    let (h, steps) = (1e-3, 1500);
    let grid_every = 5;
    let mut scale = vec![0.0f64; no];
    let mut worst = vec![0.0f64; no];
    let mut between = 0.0f64;
    for k in 0..steps {
        let t = k as f64 * h;
        let du = [
            0.3 * (23.0 * t).sin() + 0.1 * (k % 4) as f64,
            -0.2 * (41.0 * t).cos(),
        ];
        for a in 0..2 {
            vl[ul[a]] = du[a];
            vm[um[a]] = du[a];
        }
        il.do_step(t, h, &mut vl, &mut NoLog).unwrap();
        im.do_step(t, h, &mut vm, &mut NoLog).unwrap();
        for j in 0..no {
            let (a, b) = (vl[rl[j]], vm[rm[j]]);
            scale[j] = scale[j].max(b.abs());
            if j < 2 || (k + 1) % grid_every == 0 {
                worst[j] = worst[j].max((a - b).abs());
            } else {
                between = between.max((a - b).abs());
            }
        }
    }
    for j in 0..no {
        eprintln!(
            "{}: max |diff| / max |y| = {:.2e}",
            names[j],
            worst[j] / scale[j]
        );
        assert!(scale[j] > 1e-6, "{}: no response ({})", names[j], scale[j]);
        assert!(
            worst[j] <= 1e-12 * scale[j],
            "{}: max difference {:e} of max |y| {:e}",
            names[j],
            worst[j],
            scale[j]
        );
    }
    // between grid points only the output interpolation differs, O(grid²)
    eprintln!(
        "between grid points: {:.2e} of max |tip.dx|",
        between / scale[2]
    );
    assert!(between < 1e-2 * scale[2], "{between:e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mat_and_npz_hold_the_same_arrays_and_the_ltv_scene_ignores_the_extra_ones() {
    let (_, lz) = two_link_export();
    let dir = scratch("export_mat");
    let npz = dir.join("x.npz");
    lz.write_npz(&npz).unwrap();
    lz.write_mat(&dir.join("x.mat")).unwrap();
    let back = flexplant::npz::read_npz(&npz).unwrap();
    for (name, a) in &lz.arrays {
        assert_eq!(&back[name], a, "{name}");
    }
    // the parts add up: K0 = Kee + G0 + N0, M0 joint block = Mee0
    let (n, nt) = (lz.array("Kee").shape[0], lz.array("t").shape[0]);
    let i = nt / 2;
    for e in 0..n * n {
        let k = lz.array("Kee").data[e]
            + lz.array("G0").data[i * n * n + e]
            + lz.array("N0").data[i * n * n + e];
        assert!((k - lz.array("K0").data[i * n * n + e]).abs() <= 1e-9 * k.abs().max(1.0));
    }
    assert_eq!(lz.array("Mee0").data[i * 4], lz.array("M0").data[i * n * n]);
    // without the mapping the ltv plant refuses the extra arrays
    std::fs::write(
        dir.join("plain.toml"),
        "[plant]\nkind = \"ltv\"\ndata = \"x.npz\"\n",
    )
    .unwrap();
    let e = LtvModel::from_scene(&Scene::load(&dir.join("plain.toml")).unwrap())
        .expect_err("unmapped export must be refused")
        .to_string();
    assert!(e.contains("unexpected array"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn controller(file: &str) -> Controller {
    Controller::load(&root().join("examples/two_link_planar").join(file)).unwrap()
}

#[test]
fn pid_with_a_pole_is_predicted_unstable_by_its_margins_and_by_the_sampled_closed_loop() {
    let (ms, lz) = two_link_export();
    let omega = log_grid(0.1, 3000.0, 6000);
    for (file, unstable) in [
        ("controller_pid.toml", false),
        ("controller_pid_pole.toml", true),
    ] {
        let c = controller(file);
        let h = c.sample_time.expect("sampled controller");
        for t in [0.0, ms.simulation.t_end] {
            let fz = Frozen::at(&lz, t);
            let b = fz.input_direction(0, c.decouple);
            let l = |w: f64| c.at(w) * fz.response(&b, 0, w).unwrap();
            let m = margins(&l, &omega);
            assert_eq!(m.predicts_instability(), unstable, "{file} t = {t}: {m:?}");
            let (z, rate, _) = dominant_eigenvalue(&sampled_closed_loop(&fz, &c, h).unwrap(), h);
            assert_eq!(
                z.norm() > 1.0,
                unstable,
                "{file} t = {t}: |z| = {} rate {rate}",
                z.norm()
            );
            if !unstable {
                assert!(m.gain.iter().all(|g| g.phase_margin > 0.0));
                assert!(m.upper_gain().is_some_and(|p| p.gain_margin > 1.0));
            }
        }
    }
}

#[test]
fn frozen_response_is_the_static_compliance_at_low_frequency_with_joints_held_by_kp() {
    // with Kp inside K the joints have a static stiffness: P(0) = [K⁻¹ Bu]_jj
    let (ms, _) = flexplant::cli::perturbation::load(
        &root().join("examples/two_link_planar/scene.toml"),
        &Default::default(),
    )
    .unwrap();
    let opts = ExportOptions {
        stiffening: Stiffening::Full,
        kp: vec![200.0, 50.0],
        internal_excitation: true,
        grid: 0.05,
        t_end: 0.2,
    };
    let lz = Linearization::build(&ms, &opts).unwrap();
    let fz = Frozen::at(&lz, 0.1);
    let b = fz.input_direction(0, false);
    let x =
        fz.k.clone()
            .lu()
            .solve(&nalgebra::DVector::from_column_slice(b.as_slice()))
            .unwrap();
    let p = fz.response(&b, 0, 1e-6).unwrap();
    assert!((p.re - x[0]).abs() < 1e-9 * x[0].abs(), "{p} vs {}", x[0]);
}

#[test]
fn bode_command_writes_the_frozen_response_of_a_tip_coordinate() {
    let dir = scratch("bode_cli");
    let args: Vec<String> = [
        "examples/two_link_planar/scene.toml",
        "--time",
        "0.5",
        "--input",
        "du[2]",
        "--output",
        "tip.dy",
        "--points",
        "50",
        "--no-plot",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([dir.display().to_string()])
    .collect();
    let mut a = flexplant::cli::bode::parse(&args)
        .unwrap()
        .expect("not help");
    a.scene = root().join(&a.scene);
    flexplant::cli::bode::run(&a).unwrap();
    let text = std::fs::read_to_string(dir.join("bode_t0p5.csv")).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("omega,plant_re,plant_im"));
    let (_, lz) = two_link_export();
    let fz = Frozen::at(&lz, 0.5);
    let out = fz.outputs.iter().position(|o| o == "tip.dy").unwrap();
    let b = fz.input_direction(1, false);
    let mut rows = 0;
    for l in lines {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let p = fz.response(&b, out, v[0]).unwrap();
        assert!((v[1] - p.re).abs() <= 1e-12 * p.norm() && (v[2] - p.im).abs() <= 1e-12 * p.norm());
        rows += 1;
    }
    assert_eq!(rows, 50);
    let help = flexplant::cli::bode::parse(&["--help".to_string()]).unwrap();
    assert!(help.is_none());
    let e = flexplant::cli::bode::parse(&["x.toml".to_string()]).unwrap_err();
    assert!(e.contains("--out"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
