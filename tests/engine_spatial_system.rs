//! Spatial scenes through the scene reader and the engine (issue 9, "What
//! must be shown", system level). References: the planar engine on the same
//! mechanism (spatial.md §7f: orien = in-plane normal, hinge axis z, planar
//! ρI = spatial ρIz), whose own validation is tests/engine_spinup_validation.

mod fmi_support;

use std::path::Path;
use std::sync::Arc;

use flexplant::engine::dense::symmetric_eigenvalues;
use flexplant::engine::dynamics::{stiffness_split, Evaluator, Inputs, TangentWork};
use flexplant::engine::integrate::{NewtonOptions, Simulator};
use flexplant::engine::model::MassModel;
use flexplant::engine::modes::{modes_at, modes_at_rest, Frequency, Modes};
use flexplant::engine::output::{record_nonlinear, Probe, Record, RunOptions};
use flexplant::engine::scene::{load, MechanismScene, Overrides};
use flexplant::engine::statics::{solve_static, StaticOptions};
use flexplant::integrator::GenAlphaParams;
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

/// Rows of the Probe columns of `s` driven by constant actuator inputs `u`
/// [N m] from rest, `steps` steps of `h` [s].
fn driven(s: &MechanismScene, u: &[f64], h: f64, steps: usize) -> Record {
    let mech = Arc::new(s.mechanism.clone());
    let params = GenAlphaParams::from_rho_inf(s.simulation.rho_inf).unwrap();
    let mut sim = Simulator::new(mech, params, NewtonOptions::default(), 0.0).unwrap();
    sim.set_inputs(u).unwrap();
    let mut probe = Probe::new(s);
    let mut rec = Record {
        names: probe.names().to_vec(),
        rows: Vec::new(),
    };
    let mut row = vec![0.0; rec.names.len()];
    for _ in 0..steps {
        sim.step(h).unwrap();
        probe.sample(&sim, u, &mut row);
        rec.rows.push(row.clone());
    }
    rec
}

#[test]
fn two_link_arm_as_spatial_scene_equals_planar_and_stays_in_plane() {
    // EIy = 2 EI and rhoIy ≠ rhoIz in the spatial scene: the in-plane
    // bending must take EIz (a swapped pairing changes every history)
    let u = [0.8, -0.3];
    for mass in [MassModel::Lumped, MassModel::Consistent, MassModel::Cubic] {
        let p = scene("examples/two_link_planar/scene.toml", Some(3), Some(mass));
        let s = scene("tests/data/two_link_spatial.toml", Some(3), Some(mass));
        let (rp, rs) = (driven(&p, &u, 2e-3, 250), driven(&s, &u, 2e-3, 250));
        let e1 = rp.column("e[1]").unwrap();
        assert!(e1.last().unwrap().abs() > 0.1, "the arm moves: {e1:?}");
        println!("{mass:?}");
        same_histories(&rp, &rs, 1e-9);
    }
}

/// The error of loading the text of `rel` with `from` replaced by `to`.
fn error_of(rel: &str, from: &str, to: &str) -> flexplant::scene::SceneError {
    let path = root(rel);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "{from}");
    let text = text.replacen(from, to, 1);
    let s = Scene::from_text(Path::new("edited.toml"), text).expect("toml");
    match load(&s, &Overrides::default()) {
        Ok(_) => panic!("{from} -> {to}: accepted"),
        Err(e) => e,
    }
}

#[test]
fn keys_of_the_other_space_are_errors_naming_file_line_and_field() {
    let planar = "examples/one_link/scene.toml";
    let spatial = "tests/data/one_link_spatial.toml";
    let cases = [
        (
            planar,
            "gravity = [0.0, 0.0] ",
            "gravity = [0.0, 0.0, -9.81] ",
            "model.gravity",
            "space = \"spatial\"",
        ),
        (
            planar,
            "EI = 1.4e4",
            "GJ = 1.0\nEI = 1.4e4",
            "links[0].GJ",
            "spatial-only",
        ),
        (
            planar,
            "motion = \"spinup\"",
            "motion = \"spinup\"\naxis = [0.0, 0.0, 1.0]",
            "hinges[0].axis",
            "spatial-only",
        ),
        (
            planar,
            "motion = \"spinup\"",
            "motion = \"spinup\"\ninitial_angle = 1.0",
            "hinges[0].initial_angle",
            "spatial-only",
        ),
        (
            spatial,
            "axis = [0.0, 0.0, 1.0]\n",
            "axis = [0.0, 0.0, 1.0]\ninitial_angle = nan\n",
            "hinges[0].initial_angle",
            "finite",
        ),
        (
            spatial,
            "EIy = 1.4e4",
            "EI = 1.4e4\nEIy = 1.4e4",
            "links[0].EI",
            "planar-only",
        ),
        (
            spatial,
            "rhoIz = 6e-4",
            "rhoIz = 6e-4\nrhoI = 6e-4",
            "links[0].rhoI",
            "planar-only",
        ),
        (
            spatial,
            "fixed = [\"x\", \"y\", \"z\", \"rotation\"]",
            "fixed = [\"x\", \"y\", \"phi\"]",
            "nodes[0].fixed",
            "planar-only",
        ),
        (
            spatial,
            "gravity = [0.0, 0.0, 0.0]",
            "gravity = [0.0, 0.0]",
            "model.gravity",
            "3 finite components",
        ),
        (
            spatial,
            "axis = [0.0, 0.0, 1.0]\n",
            "",
            "hinges[0].axis",
            "missing",
        ),
        (
            spatial,
            "GJ = 1.1e4\n",
            "",
            "links[0].GJ",
            "missing field `GJ`",
        ),
    ];
    for (file, from, to, field, says) in cases {
        let e = error_of(file, from, to);
        let shown = e.to_string();
        println!("{shown}");
        assert_eq!(e.field.as_deref(), Some(field), "{shown}");
        assert!(e.line.is_some(), "{shown}");
        assert!(shown.starts_with("edited.toml:"), "{shown}");
        assert!(shown.contains(says), "{shown}");
    }
}

#[test]
fn spatial_masses_take_principal_moments_or_a_tensor_and_moments_are_3_vectors() {
    let s = "tests/data/two_link_spatial.toml";
    let e = error_of(s, "J = [0.05, 0.05, 0.05]", "J = 0.05");
    assert_eq!(e.field.as_deref(), Some("masses[0].J"), "{e}");
    let e = error_of(
        s,
        "J = [0.05, 0.05, 0.05]",
        "J = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
    );
    assert!(e.to_string().contains("symmetric"), "{e}");
    // a symmetric tensor loads
    let path = root(s);
    let text = std::fs::read_to_string(&path).unwrap().replacen(
        "J = [0.05, 0.05, 0.05]",
        "J = [[0.05, 0.01, 0.0], [0.01, 0.05, 0.0], [0.0, 0.0, 0.05]]",
        1,
    );
    let sc = Scene::from_text(Path::new(&path), text).unwrap();
    assert!(load(&sc, &Overrides::default()).is_ok());
    let e = error_of(
        "examples/one_link/scene.toml",
        "[[outputs]]",
        "[[loads]]\nnode = \"tip\"\nmoment = [0.0, 0.0, 1.0]\n[[outputs]]",
    );
    assert_eq!(e.field.as_deref(), Some("loads[0].moment"), "{e}");
}

#[test]
fn spatial_cantilever_buckles_at_pi2_ei_over_4l2_in_both_planes_via_eig_k0_g0() {
    // eig(−K0, G0) at the statically loaded state (unit compression P):
    // G0 v = ν K0 v, P_cr = −P/ν for the negative ν (K0 = Kεε is positive
    // definite on the deformation DOFs, G0 only semi-definite)
    let s = scene("tests/data/cantilever_spatial.toml", None, None);
    let mech = &s.mechanism;
    let sol = solve_static(mech, 0.0, &[], StaticOptions::default()).unwrap();
    let n = mech.n_dofs();
    let (z, u) = (vec![0.0; n], vec![0.0; mech.n_actuators()]);
    let inp = Inputs {
        t: 0.0,
        u: &u,
        load_scale: 1.0,
    };
    let mut ev = Evaluator::<f64>::new(mech);
    let mut r = vec![0.0; n];
    ev.residual(mech, &sol.q, &z, &z, inp, &mut r).unwrap();
    let rmax = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(rmax < 1e-9, "static residual {rmax}");
    let mut tw = TangentWork::new(mech);
    let split = stiffness_split(mech, &ev, &mut tw, &sol.q, &z, &z, 0.0).unwrap();
    let nu = symmetric_eigenvalues(&split.geometric, &split.elastic, n).unwrap();
    let mut p_cr: Vec<f64> = nu.iter().filter(|&&v| v < 0.0).map(|v| -1.0 / v).collect();
    p_cr.sort_by(f64::total_cmp);
    let pi2 = std::f64::consts::PI.powi(2);
    // EIy = 2 bends in x-z (first), EIz = 3 in x-y
    for (k, ei) in [(0, 2.0), (1, 3.0)] {
        let exact = pi2 * ei / 4.0;
        let rel = (p_cr[k] - exact) / exact;
        println!(
            "P_cr {k}: {:.6} (π²EI/4L² = {exact:.6}, {rel:.2e})",
            p_cr[k]
        );
        assert!(rel.abs() < 1e-4, "P_cr = {} vs {exact}", p_cr[k]);
    }
}

/// The `k` lowest frequencies ω [rad/s], all stable.
fn lowest(modes: &Modes, k: usize) -> Vec<f64> {
    (0..k)
        .map(|i| match modes.frequency(i) {
            Frequency::Stable(w) => w,
            f => panic!("mode {i}: {f:?}"),
        })
        .collect()
}

#[test]
fn spatial_cantilever_frequencies_match_spec_table_and_analytic_values() {
    // spatial.md §7c: L = 1, EIy = 2, EIz = 3, GJ = 1, ρA = 1, ρJ = 0.01,
    // ρIy = ρIz = 0, cubic mass, 8 elements (verify5.py): 4.9724, 6.0899,
    // 15.6827, 31.1640, 38.1679 [rad/s]; analytic bending (βL)²√(EI/ρAL⁴),
    // torsion π/(2L)√(GJ/ρJ)
    let path = root("tests/data/cantilever_spatial.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let unloaded = text.split("[[loads]]").next().unwrap().to_string()
        + "[[outputs]]\nname = \"tip\"\nnode = \"tip\"\n";
    let s = load(
        &Scene::from_text(Path::new(&path), unloaded).unwrap(),
        &Overrides::default(),
    )
    .unwrap();
    let modes = modes_at_rest(&s.mechanism).unwrap();
    let w = lowest(&modes, 5);
    println!("ω = {w:?}");
    let table = [4.9724, 6.0899, 15.6827, 31.1640, 38.1679];
    let bl = [1.875104f64, 4.694091];
    let analytic = [
        bl[0].powi(2) * 2f64.sqrt(),
        bl[0].powi(2) * 3f64.sqrt(),
        std::f64::consts::FRAC_PI_2 * 100f64.sqrt(),
        bl[1].powi(2) * 2f64.sqrt(),
        bl[1].powi(2) * 3f64.sqrt(),
    ];
    for i in 0..5 {
        assert!(
            (w[i] - table[i]).abs() < 1.5e-4,
            "mode {i}: {} vs table {}",
            w[i],
            table[i]
        );
        let rel = (w[i] - analytic[i]) / analytic[i];
        // bending converges from above to < 1e-4, torsion (lumped rotary
        // inertia) from below to −0.16 % on 8 elements
        assert!(
            rel.abs() < 2e-3,
            "mode {i}: {} vs analytic {}",
            w[i],
            analytic[i]
        );
    }
}

/// The scene text of `rel` (a spin-up scene) with its motion replaced by
/// five full turns of the hub: 0 → 10π rad, quintic rest to rest over
/// `duration` [s].
fn five_turns_text(rel: &str, duration: f64) -> String {
    let turns =
        format!("kind = \"poly\"\ne0 = 0.0\ne1 = 31.41592653589793\nt0 = 0.0\nt1 = {duration:?}");
    let text = std::fs::read_to_string(root(rel)).unwrap();
    // the motion's parameters (kind … up to [[outputs]]) replaced
    let a = text.find("kind = \"spinup\"").unwrap();
    let b = text[a..].find("[[outputs]]").unwrap() + a;
    format!("{}{turns}\n\n{}", &text[..a], &text[b..])
}

#[test]
fn hub_driven_through_five_turns_keeps_e1_continuous_and_equal_to_planar() {
    // the hub angle runs 0 → 10π (quintic, 4 s): the hinge's e1 must follow
    // the multi-turn branch through ±π, 2π, … (spatial.md §5), equal the
    // prescribed motion and the planar engine's history
    let with_turns = |rel: &str| {
        let s = Scene::from_text(Path::new(&root(rel)), five_turns_text(rel, 4.0)).unwrap();
        load(
            &s,
            &Overrides {
                elements: Some(4),
                mass: None,
            },
        )
        .unwrap()
    };
    let (p, s) = (
        with_turns("examples/one_link/scene.toml"),
        with_turns("tests/data/one_link_spatial.toml"),
    );
    let (rp, rs) = (run(&p, 4.5), run(&s, 4.5));
    let e = rs.column("e[1]").unwrap();
    let t = rs.column("time").unwrap();
    assert!(
        (e.last().unwrap() - 10.0 * std::f64::consts::PI).abs() < 1e-9,
        "{}",
        e.last().unwrap()
    );
    for k in 1..e.len() {
        let de = e[k] - e[k - 1];
        assert!((0.0..0.3).contains(&de), "e jumps by {de} at t = {}", t[k]);
    }
    same_histories(&rp, &rs, 1e-9);
}

#[test]
fn rotating_spatial_cantilever_flap_frequency_matches_table_and_lag_is_flap_minus_omega2() {
    // spatial.md §7d (verify6.py, 10 elements, cubic): flap 1 at Ω = 1, 2,
    // 4, 6, 10; Coriolis neglected (modes of K0, M0 at the steady state)
    let path = root("tests/data/rotating_cantilever_spatial.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    for (omega, flap, lag_table) in [
        (1.0, 3.6816, 3.5432),
        (2.0, 4.1373, 3.6218),
        (4.0, 5.5850, 3.8977),
        (6.0, 7.3604, 4.2633),
        (10.0, 11.2025, 5.0495),
    ] {
        let edited = text.replace("omega = 1.0 ", &format!("omega = {omega:.1} "));
        let s = load(
            &Scene::from_text(Path::new(&path), edited).unwrap(),
            &Overrides::default(),
        )
        .unwrap();
        let mech = &s.mechanism;
        let t = 1.0;
        let sol = solve_static(mech, t, &[], StaticOptions::default()).unwrap();
        let z = vec![0.0; mech.n_dofs()];
        let modes = modes_at(mech, &sol.q, &z, &z, t, &[]).unwrap();
        let w = lowest(&modes, 4);
        println!("Ω = {omega}: ω = {w:?}");
        // lag (in the rotation plane) first, then flap
        let (lag, fl) = (w[0], w[1]);
        assert!(
            (fl - flap).abs() / flap < 1e-4,
            "Ω = {omega}: flap {fl} vs {flap}"
        );
        let lag2 = fl * fl - omega * omega;
        // the relation is exact for an inextensible beam; EA = 1e7 and the
        // table's 4 decimals leave ~1e-4
        assert!(
            (lag - lag_table).abs() / lag_table < 1e-4,
            "Ω = {omega}: lag {lag} vs {lag_table}"
        );
        assert!(
            (lag * lag - lag2).abs() < 2e-4 * lag2,
            "Ω = {omega}: lag² {} vs flap² − Ω² {lag2}",
            lag * lag
        );
    }
}

/// The FMU plant of `rel` in fidelity `fidelity` (1 nonlinear, 2
/// perturbation) stepped `n` × 10 ms from rest: the variable names and the
/// values after each step.
fn plant_run(rel: &str, fidelity: f64, n: usize) -> (Vec<String>, Vec<Vec<f64>>) {
    plant_run_with(rel, &[("fidelity", fidelity)], n)
}

/// As [`plant_run`] with the parameters `set` (name, value).
fn plant_run_with(rel: &str, set: &[(&str, f64)], n: usize) -> (Vec<String>, Vec<Vec<f64>>) {
    use flexplant::plant::NoLog;
    let sc = Scene::load(Path::new(&root(rel))).unwrap();
    let model = flexplant::scene::build_plant(&sc).unwrap();
    let desc = flexplant::fmi::describe(&*model);
    let names: Vec<String> = desc.variables.iter().map(|v| v.name.clone()).collect();
    let mut values: Vec<f64> = desc
        .variables
        .iter()
        .map(|v| v.start.unwrap_or(0.0))
        .collect();
    for (name, v) in set {
        values[names.iter().position(|n| n == name).unwrap()] = *v;
    }
    let mut plant = model.instantiate();
    plant.initialize(0.0, &mut values).unwrap();
    let mut rows = Vec::new();
    for k in 0..n {
        plant
            .do_step(k as f64 * 0.01, 0.01, &mut values, &mut NoLog)
            .unwrap();
        rows.push(values.clone());
    }
    (names, rows)
}

type Run = (Vec<String>, Vec<Vec<f64>>);

/// The spatial run's `tip.z`, `tip.dz` are exactly 0 and its planar outputs
/// equal the planar run's to `tol` relative ([`rel_diff`]).
fn in_plane_and_equal(label: &str, planar: &Run, spatial: &Run, tol: f64) {
    let ((np, rp), (ns, rs)) = (planar, spatial);
    for z in ["tip.z", "tip.dz"] {
        let i = ns.iter().position(|n| n == z).expect(z);
        let zmax = rs.iter().fold(0.0f64, |m, r| m.max(r[i].abs()));
        println!("{label}: max |{z}| = {zmax:.2e} m");
        assert!(zmax == 0.0, "{label}: {z} = {zmax:e}");
    }
    for name in ["tip.x", "tip.y", "tip.dx", "tip.dy", "tip.v"] {
        let (ip, is) = (
            np.iter().position(|n| n == name).unwrap(),
            ns.iter().position(|n| n == name).unwrap(),
        );
        let a: Vec<f64> = rs.iter().map(|r| r[is]).collect();
        let b: Vec<f64> = rp.iter().map(|r| r[ip]).collect();
        let d = rel_diff(&a, &b, 1e-12);
        println!("{label}: {name} relative difference {d:.2e}");
        assert!(d <= tol, "{label}: {name} {d:.3e}");
    }
}

#[test]
fn spatial_fmu_has_z_outputs_that_stay_zero_and_planar_outputs_equal_the_planar_fmu() {
    // nonlinear and perturbation (ami: the next test); issue 9: the same
    // histories to 1e-9 in both fidelities (the perturbation tables differed
    // by 5e-8 while the stiffness split dropped the rotary inertia's
    // derivative from N0)
    for fidelity in [1.0, 2.0] {
        let planar = plant_run("examples/one_link/scene.toml", fidelity, 300);
        let spatial = plant_run("tests/data/one_link_spatial.toml", fidelity, 300);
        assert!(!planar.0.iter().any(|n| n == "tip.z" || n == "tip.dz"));
        in_plane_and_equal(&format!("fidelity {fidelity}"), &planar, &spatial, 1e-9);
    }
}

#[test]
fn spatial_ami_stays_exactly_in_plane_and_with_twice_the_modes_equals_the_planar_ami() {
    // the bending modes come in degenerate in-/out-of-plane pairs at rest
    // (EIy = EIz); solved as one eigenproblem they were arbitrary mixtures
    // of the pair, and the in-plane load drove the tip 6–17 µm out of the
    // plane in 3 s. The decoupled blocks are now solved apart: every mode is
    // in or out of the plane, so 2k spatial modes hold the k planar ones
    for (spatial, planar) in [(8.0, 4.0), (2.0, 1.0)] {
        let s = plant_run_with(
            "tests/data/one_link_spatial.toml",
            &[("fidelity", 3.0), ("modes", spatial)],
            300,
        );
        let p = plant_run_with(
            "examples/one_link/scene.toml",
            &[("fidelity", 3.0), ("modes", planar)],
            300,
        );
        in_plane_and_equal(&format!("ami, {spatial} vs {planar} modes"), &p, &s, 1e-9);
    }
}

#[test]
fn spinup_with_hub_axis_and_beam_tilted_30_degrees_about_x_deflects_the_same_in_the_rotated_frame()
{
    // the whole scene rotated by R = Rx(30°): hub axis R z, section axis R y,
    // every node's initial orientation λ = (cos 15°, sin 15°, 0, 0) (the
    // nodes on the x axis keep their positions); no gravity, so the tilted
    // history is R times the upright one
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let (ch, sh) = (15f64.to_radians().cos(), 15f64.to_radians().sin());
    let path = root("tests/data/one_link_spatial.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut tilted = text
        .replacen(
            "axis = [0.0, 0.0, 1.0]",
            &format!("axis = [0.0, {:?}, {c:?}]", -s),
            1,
        )
        .replacen(
            "orien = [0.0, 1.0, 0.0]",
            &format!("orien = [0.0, {c:?}, {s:?}]"),
            1,
        );
    for p in ["[0.0, 0.0, 0.0]\n", "[10.0, 0.0, 0.0]\n"] {
        tilted = tilted.replace(
            &format!("position = {p}"),
            &format!("position = {p}lambda = [{ch:?}, {sh:?}, 0.0, 0.0]\n"),
        );
    }
    assert_eq!(tilted.matches("lambda").count(), 3);
    let load_text = |t: String| {
        let sc = Scene::from_text(Path::new(&path), t).unwrap();
        load(
            &sc,
            &Overrides {
                elements: Some(4),
                mass: None,
            },
        )
        .unwrap()
    };
    // Newton converged to 1e-12 (the default 1e-9 leaves differences of
    // that order between the two rounding paths: 7.7e-9 on tau)
    let tight = |s: &MechanismScene| {
        let mut o = RunOptions::from_scene(s);
        o.t_end = 8.0;
        o.newton.atol = 1e-13;
        o.newton.rtol = 1e-12;
        record_nonlinear(s, &o).expect("simulates").0
    };
    let (ru, rt) = (tight(&load_text(text)), tight(&load_text(tilted)));
    let col = |r: &Record, n: &str| r.column(n).unwrap();
    let (x, y, z) = (col(&rt, "tip.x"), col(&rt, "tip.y"), col(&rt, "tip.z"));
    // Rᵀ p of the tilted tip against the upright tip
    let back = [
        x.clone(),
        (0..x.len())
            .map(|k| c * y[k] + s * z[k])
            .collect::<Vec<_>>(),
        (0..x.len())
            .map(|k| -s * y[k] + c * z[k])
            .collect::<Vec<_>>(),
    ];
    let v = col(&ru, "tip.v");
    let vmax = v.iter().fold(0.0f64, |m, a| m.max(a.abs()));
    assert!(vmax > 0.1, "the beam deflects: {vmax} m");
    for (k, name) in ["tip.x", "tip.y", "tip.z"].iter().enumerate() {
        // against the tip radius (10 m): z is 0 upright
        let d = rel_diff(&back[k], &col(&ru, name), 10.0);
        println!("Rᵀ {name}: relative difference {d:.2e}");
        assert!(d <= 1e-9, "{name}: {d:e}");
    }
    for name in ["e[1]", "tau[1]", "tip.v"] {
        let d = rel_diff(&col(&rt, name), &col(&ru, name), 1e-12);
        println!("{name}: relative difference {d:.2e}");
        assert!(d <= 1e-9, "{name}: {d:e}");
    }
}

#[test]
fn hub_through_five_turns_in_the_fmu_is_continuous_and_a_mid_turn_state_restores_bit_exactly() {
    // the five turns of the spatial spin-up beam over 20 s (within the
    // perturbation model's validity; the 4 s of the engine test bend it by
    // 0.5 rad per element) as an FMU driven through the C API
    // (tests/fmi_support), in every fidelity: the tip turns continuously
    // through ±π, 2π, … (per step by less than 0.3 rad, 10π in all); the
    // state got at t = 11 s (hub at 5.93π, just before the Euler
    // parameters' 4π-periodic raw hinge angle wraps at 6π), continued to
    // 21 s, set back (fmi2SetFMUstate) and continued again gives the same
    // outputs bit for bit, as does its serialised form in a new instance
    use fmi_support::{api, scratch, Fmu, Unzipped, OK};
    let text = five_turns_text("tests/data/one_link_spatial.toml", 20.0);
    let text = text.replacen("t_end = 30.0", "t_end = 21.0", 1);
    let u = Unzipped::write(&scratch("spatial-turns").join("one_link"), &text, &[]);
    let (h, n, k_save) = (0.01, 2100, 1100);
    let a = api();
    for (name, fid) in [("nonlinear", 1), ("perturbation", 2), ("ami", 3)] {
        let f = Fmu::started(&u, false, &[], &[("fidelity", fid)], Some(21.0));
        let tip_of = |f: &Fmu| [f.real("tip.x"), f.real("tip.y"), f.real("tip.v")];
        // (all outputs as bits, tip x, y, v [m]) after each step from k0
        let run = |f: &Fmu, k0: usize| -> Vec<(Vec<u64>, [f64; 3])> {
            (k0..n)
                .map(|k| {
                    assert_eq!(f.step(k as f64 * h, h), OK, "{name} step {k}: {}", f.last());
                    (f.outputs(), tip_of(f))
                })
                .collect()
        };
        let mut tip = vec![tip_of(&f)];
        for k in 0..k_save {
            assert_eq!(f.step(k as f64 * h, h), OK, "{name} step {k}: {}", f.last());
            tip.push(tip_of(&f));
        }
        let mut saved = std::ptr::null_mut();
        assert_eq!(unsafe { (a.fmi2GetFMUstate)(f.c, &mut saved) }, OK);
        let bytes = f.serialise();
        let first = run(&f, k_save);
        tip.extend(first.iter().map(|r| r.1));
        assert_eq!(
            unsafe { (a.fmi2SetFMUstate)(f.c, saved) },
            OK,
            "{}",
            f.last()
        );
        let again = run(&f, k_save);
        assert!(
            again == first,
            "{name}: outputs after fmi2SetFMUstate differ"
        );
        assert_eq!(unsafe { (a.fmi2FreeFMUstate)(f.c, &mut saved) }, OK);
        let g = Fmu::started(&u, false, &[], &[("fidelity", fid)], Some(21.0));
        assert_eq!(g.restore(&bytes), OK, "{}", g.last());
        assert!(
            run(&g, k_save) == first,
            "{name}: deserialised state differs"
        );
        // the tip's turning angle, step by step
        let mut total = 0.0;
        for w in tip.windows(2) {
            let ([x0, y0, v0], [x1, y1, v1]) = (w[0], w[1]);
            let d = (x0 * y1 - y0 * x1).atan2(x0 * x1 + y0 * y1);
            // (backwards only by the tip's vibration: it lags the hub's
            // start by non-minimum-phase bending, and rings after the stop)
            assert!(
                (-1e-3..0.3).contains(&d),
                "{name}: the tip turns by {d} rad"
            );
            assert!((v1 - v0).abs() < 0.05, "{name}: v jumps {v0} -> {v1}");
            total += d;
        }
        let v_end = tip.last().unwrap()[2];
        println!(
            "{name}: tip turned {:.6}π rad in all, v at 21 s {v_end:.3e} m",
            total / std::f64::consts::PI
        );
        assert!(
            (total - 10.0 * std::f64::consts::PI).abs() < 0.05,
            "{name}: {total}"
        );
    }
}
