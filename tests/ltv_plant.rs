//! The LTV plant driven through `PlantModel`/`PlantInstance` directly (no FMI).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use flexplant::ltv::LtvModel;
use flexplant::npz::{write_npz, NpyArray};
use flexplant::plant::{NoLog, PlantInstance, PlantModel, SolverLog, StepError};
use flexplant::scene::{build_plant, resource_files, Scene};

static CASE: AtomicUsize = AtomicUsize::new(0);

/// A scene file in a scratch directory that is removed when dropped.
struct Case {
    dir: PathBuf,
    scene: PathBuf,
}

impl std::ops::Deref for Case {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.scene
    }
}

impl Drop for Case {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A fresh directory holding `oscillator.npz` with `arrays` and a scene with
/// `extra` appended to the `[plant]` table.
fn case(arrays: &[(&str, NpyArray)], extra: &str) -> Case {
    let dir = std::env::temp_dir().join(format!(
        "flexplant-ltv-{}-{}",
        std::process::id(),
        CASE.fetch_add(1, Ordering::SeqCst)
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let refs: Vec<(&str, &NpyArray)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
    write_npz(&dir.join("oscillator.npz"), &refs).unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        format!("[plant]\nkind = \"ltv\"\ndata = \"oscillator.npz\"\n{extra}\n"),
    )
    .unwrap();
    Case { dir, scene }
}

fn arr(shape: &[usize], data: &[f64]) -> NpyArray {
    NpyArray::new(shape.to_vec(), data.to_vec())
}

/// 1-DOF m q̈ + c q̇ + k q = u, y = q, constant.
fn one_dof(m: f64, c: f64, k: f64) -> Vec<(&'static str, NpyArray)> {
    vec![
        ("t", arr(&[1], &[0.0])),
        ("M", arr(&[1, 1], &[m])),
        ("C", arr(&[1, 1], &[c])),
        ("K", arr(&[1, 1], &[k])),
        ("B", arr(&[1, 1], &[1.0])),
        ("Cy", arr(&[1, 1], &[1.0])),
    ]
}

fn load(scene: &Path) -> LtvModel {
    let s = Scene::load(scene).unwrap();
    LtvModel::from_scene(&s).unwrap_or_else(|e| panic!("{e}"))
}

fn load_err(scene: &Path) -> String {
    let s = Scene::load(scene).unwrap();
    LtvModel::from_scene(&s).unwrap_err().to_string()
}

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/ltv_oscillator/scene.toml")
}

/// A started instance with `set` applied to the start values.
fn start(model: &LtvModel, set: &[(usize, f64)]) -> (Box<dyn PlantInstance>, Vec<f64>) {
    let mut values = model.start_values();
    for &(vr, v) in set {
        values[vr] = v;
    }
    let mut inst = model.instantiate();
    inst.initialize(
        model.description().default_experiment.start_time,
        &mut values,
    )
    .unwrap();
    (inst, values)
}

#[test]
fn example_scene_has_the_documented_variable_table() {
    let scene = Scene::load(&example()).unwrap();
    let plant = build_plant(&scene).unwrap();
    let md = plant.description();
    let names: Vec<&str> = md.variables.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        ["maxStep", "rhoInf", "u[1]", "y[1]", "y[2]", "dq[1]", "dq[2]", "dqd[1]", "dqd[2]"]
    );
    assert_eq!(md.model_name, "ltv_oscillator");
    assert_eq!(md.variables[2].unit.as_deref(), Some("N"));
    assert_eq!(md.variables[3].unit.as_deref(), Some("m"));
    assert_eq!(md.default_experiment.start_time, 0.0);
    assert_eq!(md.default_experiment.stop_time, 20.0);
    let step = md.default_experiment.step_size.unwrap();
    assert!((step - 0.05).abs() < 1e-12, "{step}");
    assert_eq!(resource_files(&scene).unwrap(), ["oscillator.npz"]);
    assert!(plant.documentation().contains("n = 2 degrees of freedom"));
}

#[test]
fn bad_array_shapes_name_the_file_the_array_and_the_expected_shape() {
    let mut a = one_dof(1.0, 0.0, 1.0);
    a[0].1 = arr(&[3], &[0.0, 1.0, 2.0]);
    a[1].1 = arr(&[2, 2], &[1.0, 0.0, 0.0, 1.0]);
    a[2].1 = arr(&[2, 2], &[0.0; 4]);
    a[3].1 = arr(&[3, 2, 3], &[0.0; 18]);
    let e = load_err(&case(&a, ""));
    assert!(
        e.contains("oscillator.npz: array `K` has shape (3, 2, 3), expected (nt, n, n) = (3, 2, 2) or (2, 2)"),
        "{e}"
    );
    assert!(e.contains("field `plant.data`"), "{e}");

    let mut b = one_dof(1.0, 0.0, 1.0);
    b[4].1 = arr(&[2, 1], &[1.0, 1.0]);
    let e = load_err(&case(&b, ""));
    assert!(
        e.contains("array `B` has shape (2, 1), expected (nt, n, m) = (1, 1, m) or (1, m)"),
        "{e}"
    );

    let mut c = one_dof(1.0, 0.0, 1.0);
    c.remove(5);
    let e = load_err(&case(&c, ""));
    assert!(e.contains("oscillator.npz: missing array `Cy`"), "{e}");

    let mut d = one_dof(1.0, 0.0, 1.0);
    d.push(("Kx", arr(&[1], &[1.0])));
    let e = load_err(&case(&d, ""));
    assert!(e.contains("unexpected array `Kx`"), "{e}");
}

#[test]
fn bad_data_values_are_rejected_with_the_array_named() {
    let mut a = one_dof(1.0, 0.0, 1.0);
    a[3].1 = arr(&[1, 1], &[f64::NAN]);
    let e = load_err(&case(&a, ""));
    assert!(
        e.contains("array `K` has a non-finite value NaN at index (0, 0)"),
        "{e}"
    );

    let mut b = one_dof(0.0, 0.0, 1.0);
    b.truncate(6);
    let e = load_err(&case(&b, ""));
    assert!(e.contains("array `M` is singular"), "{e}");

    let mut c = one_dof(1.0, 0.0, 1.0);
    c[0].1 = arr(&[3], &[0.0, 1.0, 1.0]);
    let e = load_err(&case(&c, ""));
    assert!(e.contains("array `t` is not strictly increasing"), "{e}");

    let e = load_err(&case(
        &one_dof(1.0, 0.0, 1.0),
        "[integrator]\nrho_inf = 1.5",
    ));
    assert!(e.contains("rho_inf"), "{e}");
    let e = load_err(&case(&one_dof(1.0, 0.0, 1.0), "colour = \"red\""));
    assert!(e.contains("colour"), "{e}");
}

#[test]
fn substep_count_is_ceil_of_h_over_max_step_without_rounding_excess() {
    use flexplant::ltv::LtvInstance;
    assert_eq!(LtvInstance::substeps(0.01, 0.001), 10.0);
    assert_eq!(LtvInstance::substeps(0.3, 0.1), 3.0);
    assert_eq!(LtvInstance::substeps(0.0105, 0.001), 11.0);
    assert_eq!(LtvInstance::substeps(0.001, 0.01), 1.0);
}

struct Capture(Vec<String>);

impl SolverLog for Capture {
    fn enabled(&self) -> bool {
        true
    }
    fn log(&mut self, message: &str) {
        self.0.push(message.to_string());
    }
}

#[test]
fn substeps_land_exactly_on_the_communication_point() {
    // A free mass under a constant force: q = ½ F t² exactly for
    // generalised-α; any drift of the end time would show in q.
    let model = load(&case(
        &one_dof(2.0, 0.0, 0.0),
        "[integrator]\nmax_step = 0.001",
    ));
    let l = model.layout();
    let force = 3.0;
    let (mut inst, mut values) = start(&model, &[(l.u, force)]);
    let mut t = 0.0;
    let mut log = Capture(Vec::new());
    for _ in 0..7 {
        let h = 0.0105;
        inst.do_step(t, h, &mut values, &mut log).unwrap();
        t += h;
        let exact = 0.5 * force / 2.0 * t * t;
        assert!(
            (values[l.dq] - exact).abs() <= 1e-13 * exact,
            "{} vs {exact}",
            values[l.dq]
        );
        assert!((values[l.dqd] - force / 2.0 * t).abs() <= 1e-13 * t);
    }
    assert!(
        log.0[0].contains("11 generalised-alpha sub-steps"),
        "{:?}",
        log.0
    );
}

fn step_response_error(max_step: f64, rho: f64) -> f64 {
    // undamped 1-DOF m q̈ + k q = F from rest: q = F/k (1 − cos ω t)
    let (m, k, f): (f64, f64, f64) = (1.0, 400.0, 2.0);
    let w = (k / m).sqrt();
    let model = load(&case(&one_dof(m, 0.0, k), ""));
    let l = model.layout();
    let (mut inst, mut values) = start(
        &model,
        &[(l.u, f), (l.max_step, max_step), (l.rho_inf, rho)],
    );
    let h = 0.05;
    let mut err: f64 = 0.0;
    for i in 0..20 {
        let t = i as f64 * h;
        inst.do_step(t, h, &mut values, &mut NoLog).unwrap();
        let exact = f / k * (1.0 - (w * (t + h)).cos());
        err = err.max((values[l.y] - exact).abs() / (2.0 * f / k));
    }
    err
}

#[test]
fn step_response_converges_at_second_order_in_max_step() {
    for rho in [1.0, 0.6] {
        let errs: Vec<f64> = [0.01, 0.005, 0.0025, 0.00125]
            .iter()
            .map(|&h| step_response_error(h, rho))
            .collect();
        for w in errs.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!((order - 2.0).abs() < 0.2, "rho {rho}: errors {errs:?}");
        }
        assert!(errs[3] < 1e-3, "{errs:?}");
    }
}

/// RK4 on the example's first-order form with the same interpolated K(t).
fn example_reference(model: &LtvModel, force: f64, t_end: f64) -> [f64; 2] {
    let d = model.data();
    let at_k = |t: f64| {
        let g = d.locate(t);
        let mut k = [0.0; 4];
        d.stiffness.interpolate_into(g, &mut k);
        k
    };
    let mm = d.mass.slice(0);
    let cc = d.damping.slice(0);
    let rhs = |t: f64, x: [f64; 4]| {
        let k = at_k(t);
        let q = [x[0], x[1]];
        let v = [x[2], x[3]];
        let mut r = [force, 0.0];
        for i in 0..2 {
            for j in 0..2 {
                r[i] -= cc[i * 2 + j] * v[j] + k[i * 2 + j] * q[j];
            }
        }
        // M is diagonal in the example
        [v[0], v[1], r[0] / mm[0], r[1] / mm[3]]
    };
    let n = 400_000;
    let h = t_end / n as f64;
    let mut x = [0.0; 4];
    let add = |a: [f64; 4], b: [f64; 4], s: f64| {
        [
            a[0] + s * b[0],
            a[1] + s * b[1],
            a[2] + s * b[2],
            a[3] + s * b[3],
        ]
    };
    for i in 0..n {
        let t = i as f64 * h;
        let k1 = rhs(t, x);
        let k2 = rhs(t + h / 2.0, add(x, k1, h / 2.0));
        let k3 = rhs(t + h / 2.0, add(x, k2, h / 2.0));
        let k4 = rhs(t + h, add(x, k3, h));
        for j in 0..4 {
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    [x[0], x[1]]
}

#[test]
fn example_time_varying_oscillator_matches_an_independent_rk4() {
    let model = load(&example());
    let l = model.layout();
    let force = 5.0;
    let (mut inst, mut values) = start(&model, &[(l.u, force), (l.max_step, 1e-3)]);
    let h = 0.05;
    let t_end = 4.0;
    let steps = (t_end / h) as usize;
    for i in 0..steps {
        inst.do_step(i as f64 * h, h, &mut values, &mut NoLog)
            .unwrap();
    }
    let reference = example_reference(&model, force, t_end);
    let scale = force / 100.0; // static deflection of mass 1 [m]
    for k in 0..2 {
        let err = (values[l.y + k] - reference[k]).abs() / scale;
        assert!(
            err < 2e-3,
            "y[{}] = {} vs RK4 {}: rel err {err}",
            k + 1,
            values[l.y + k],
            reference[k]
        );
    }
}

fn run(
    inst: &mut dyn PlantInstance,
    values: &mut [f64],
    l: flexplant::ltv::Layout,
    t0: f64,
    steps: usize,
) -> Vec<u64> {
    let h = 0.05;
    let mut out = Vec::new();
    for i in 0..steps {
        let t = t0 + i as f64 * h;
        values[l.u] = (3.0 * t).sin();
        inst.do_step(t, h, values, &mut NoLog).unwrap();
        out.extend(values[l.y..l.len].iter().map(|v| v.to_bits()));
    }
    out
}

#[test]
fn save_and_restore_continue_bit_identically() {
    let model = load(&example());
    let l = model.layout();
    for rho in [1.0, 0.3] {
        let (mut inst, mut values) = start(&model, &[(l.rho_inf, rho), (l.max_step, 0.01)]);
        run(inst.as_mut(), &mut values, l, 0.0, 10);
        let mut saved = Vec::new();
        inst.save_state(&mut saved);
        let saved_values = values.clone();
        let first = run(inst.as_mut(), &mut values, l, 0.5, 10);
        inst.restore_state(&saved).unwrap();
        let mut values2 = saved_values.clone();
        let second = run(inst.as_mut(), &mut values2, l, 0.5, 10);
        assert_eq!(first, second);
        // into a fresh instance
        let (mut fresh, _) = start(&model, &[(l.rho_inf, rho), (l.max_step, 0.01)]);
        fresh.restore_state(&saved).unwrap();
        let mut values3 = saved_values.clone();
        let third = run(fresh.as_mut(), &mut values3, l, 0.5, 10);
        assert_eq!(first, third);
    }
    let (mut inst, _) = start(&model, &[]);
    assert!(inst.restore_state(&[1.0, 2.0]).is_err());
}

#[test]
fn non_finite_input_is_rejected_and_leaves_the_state_unchanged() {
    let model = load(&example());
    let l = model.layout();
    let (mut a, mut va) = start(&model, &[]);
    let (mut b, mut vb) = start(&model, &[]);
    let h = 0.05;
    va[l.u] = 1.0;
    vb[l.u] = 1.0;
    a.do_step(0.0, h, &mut va, &mut NoLog).unwrap();
    b.do_step(0.0, h, &mut vb, &mut NoLog).unwrap();
    vb[l.u] = f64::NAN;
    match b.do_step(h, h, &mut vb, &mut NoLog) {
        Err(StepError::Input(m)) => assert!(m.contains("u[1]") && m.contains("NaN"), "{m}"),
        other => panic!("expected StepError::Input, got {other:?}"),
    }
    vb[l.u] = 1.0;
    a.do_step(h, h, &mut va, &mut NoLog).unwrap();
    b.do_step(h, h, &mut vb, &mut NoLog).unwrap();
    assert_eq!(va, vb);
    vb[l.u] = f64::INFINITY;
    assert!(matches!(
        b.do_step(2.0 * h, h, &mut vb, &mut NoLog),
        Err(StepError::Input(_))
    ));
}

#[test]
fn divergence_reports_the_last_good_time_and_rolls_back() {
    // negative stiffness: q grows like e^{100 t} and overflows within 10 s
    let mut a = one_dof(1.0, 0.0, -1e4);
    a.push(("q0", arr(&[1], &[1.0])));
    let model = load(&case(&a, "[integrator]\nmax_step = 0.01"));
    let l = model.layout();
    let (mut inst, mut values) = start(&model, &[]);
    match inst.do_step(0.0, 10.0, &mut values, &mut NoLog) {
        Err(StepError::Diverged { time, message }) => {
            assert!(time > 0.0 && time < 10.0, "{time}");
            assert!(message.contains("non-finite"), "{message}");
            assert!(values[l.y].is_finite() && values[l.dq].is_finite());
            let mut saved = Vec::new();
            inst.save_state(&mut saved);
            assert_eq!(saved[2], time, "state rolled back to the last good time");
        }
        other => panic!("expected divergence, got {other:?}"),
    }
}

#[test]
fn tabulated_matrices_are_interpolated_linearly_and_clamped() {
    let model = load(&example());
    let d = model.data();
    let k2 = |t: f64| 50.0 * (1.0 + 0.5 * (0.5 * t).sin());
    let mut k = [0.0; 4];
    // between grid points 0.05 and 0.10
    d.stiffness.interpolate_into(d.locate(0.075), &mut k);
    let lin = 0.5 * (k2(0.05) + k2(0.10));
    assert!((k[3] - lin).abs() < 1e-12, "{} vs {lin}", k[3]);
    d.stiffness.interpolate_into(d.locate(25.0), &mut k);
    assert!((k[3] - k2(20.0)).abs() < 1e-12);
    d.stiffness.interpolate_into(d.locate(-1.0), &mut k);
    assert!((k[3] - k2(0.0)).abs() < 1e-12);
}
