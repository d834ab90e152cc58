//! The two-link planar closed loop of `examples/two_link_planar/closed_loop.py`
//! (decoupled PID, no Kp in the plant, 1 ms step) run directly through the
//! plant interface for the perturbation fidelity and the AMI with n = 1…N
//! modes: prints max |Δδe| [mrad], max |Δtip| [mm] of each AMI run against
//! the perturbation and the final δe.
//!
//!   cargo run --release --example ami_two_link_loop [N] [correction: 1 MDM, 2 MAM]

use flexplant::control::{PidGains, PidLoop};
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

struct Run {
    de: Vec<[f64; 2]>,
    tip: Vec<[f64; 2]>,
}

fn vr(m: &MechanismModel, name: &str) -> usize {
    m.description()
        .value_reference(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

/// Closed loop of closed_loop.py: ω_b = 12 rad/s, ζ = 0.8, h = 1 ms.
fn run(m: &MechanismModel, params: &[(&str, f64)], t_end: f64) -> Run {
    let h = 1e-3;
    let d = m.description();
    let mut pid = PidLoop::new(PidGains::from_bandwidth(12.0, 0.8), h, |n| {
        d.value_reference(n)
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(pid.joints(), 2, "the two-link planar arm");
    let mut values = m.start_values();
    for (name, v) in params {
        values[vr(m, name)] = *v;
    }
    let de_i = [0, 1].map(|a| pid.de_references()[a]);
    let tip_i = [vr(m, "tip.dx"), vr(m, "tip.dy")];
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    let steps = (t_end / h).round() as usize;
    let mut r = Run {
        de: Vec::new(),
        tip: Vec::new(),
    };
    for k in 0..=steps {
        let de = [values[de_i[0]], values[de_i[1]]];
        r.de.push(de);
        r.tip.push([values[tip_i[0]], values[tip_i[1]]]);
        if k == steps {
            break;
        }
        pid.step(&mut values);
        if let Err(e) = inst.do_step(k as f64 * h, h, &mut values, &mut NoLog) {
            println!("  stopped at t = {:.3} s: {e:?}", k as f64 * h);
            break;
        }
    }
    r
}

fn diff(a: &Run, b: &Run) -> (f64, f64) {
    let mut de = 0.0f64;
    let mut tip = 0.0f64;
    for (x, y) in a.de.iter().zip(&b.de) {
        de = de.max((x[0] - y[0]).abs()).max((x[1] - y[1]).abs());
    }
    for (x, y) in a.tip.iter().zip(&b.tip) {
        tip = tip.max((x[0] - y[0]).abs()).max((x[1] - y[1]).abs());
    }
    (de, tip)
}

/// The modal analysis of the AMI tables (joints physical): report and ω of
/// the tracked modes at a few times.
fn modal_diagnostic(s: &Scene) {
    use flexplant::cli::perturbation::{prepare, RunOptions};
    use flexplant::mechanism::ami::{AmiKey, AmiShared};
    use flexplant::perturbation::Settings;
    let settings = Settings::from_scene(s).expect("settings");
    let ms = flexplant::engine::scene::load(s, &Default::default()).expect("scene");
    let opts = RunOptions::from_scene(&ms, &settings);
    let pert = prepare(&ms, &opts).expect("tables");
    let key = AmiKey {
        stiffening: opts.config.stiffening,
        kp: opts.config.kp.clone(),
        internal_excitation: true,
        grid: opts.grid,
        t0: 0.0,
        t_last: pert.tab.t_last(),
    };
    let sh = AmiShared::build(&pert, key).expect("ami");
    println!("{}", sh.report());
    let tr = &sh.track;
    let nt = tr.t.len();
    for k in [0, nt / 4, nt / 2, 3 * nt / 4, nt - 1] {
        let w: Vec<String> = tr.omega2_at(k)[..8]
            .iter()
            .map(|x| format!("{:.1}", x.sqrt()))
            .collect();
        println!("t = {:.3} s: ω [rad/s] {}", tr.t[k], w.join(", "));
    }
    // Open-loop poles of the reduced model at t0 (joints free): ω, ζ of the
    // complex pairs.
    for n in (1..=6).chain([16]) {
        let rm = flexplant::ami::ReducedModel::build(&sh.tables, tr, n, false).expect("rm");
        let r = rm.r;
        let mat =
            |t: &flexplant::ltv::data::Table| nalgebra::DMatrix::from_row_slice(r, r, t.slice(0));
        let (m, c, k) = (mat(&rm.mass), mat(&rm.damping), mat(&rm.stiffness));
        let mi = m.clone().lu().try_inverse().expect("M");
        let mut a = nalgebra::DMatrix::zeros(2 * r, 2 * r);
        for i in 0..r {
            a[(i, r + i)] = 1.0;
        }
        a.view_mut((r, 0), (r, r)).copy_from(&(-(&mi * &k)));
        a.view_mut((r, r), (r, r)).copy_from(&(-(&mi * &c)));
        let mut ev: Vec<(f64, f64)> = a
            .complex_eigenvalues()
            .iter()
            .filter(|z| z.im > 1e-6)
            .map(|z| (z.norm(), -z.re / z.norm()))
            .collect();
        ev.sort_by(|x, y| x.0.total_cmp(&y.0));
        let s: Vec<String> = ev.iter().map(|(w, z)| format!("{w:.0} ({z:.3})")).collect();
        println!("n = {n}: joint-free poles ω (ζ): {}", s.join(", "));
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let nmax: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(6);
    let corr: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two_link_planar/scene.toml");
    let s = Scene::load(&path).expect("scene");
    let m = MechanismModel::from_scene(&s).expect("model");
    if std::env::var("AMI_DIAG").is_ok() {
        modal_diagnostic(&s);
    }
    let t_end = 1.5;
    let pert = run(&m, &[("fidelity", 2.0)], t_end);
    let fin = |r: &Run| {
        let f = r.de.last().unwrap();
        format!("[{:.4}, {:.4}]", 1e3 * f[0], 1e3 * f[1])
    };
    println!("perturbation: final δe {} mrad", fin(&pert));
    let ns = 16;
    let mut list: Vec<usize> = (1..=nmax.min(ns)).collect();
    if nmax > 6 {
        list = (1..=6).chain([nmax.min(ns)]).collect();
    }
    for n in list {
        let a = run(
            &m,
            &[
                ("fidelity", 3.0),
                ("modes", n as f64),
                ("modeCorrection", corr),
            ],
            t_end,
        );
        let (de, tip) = diff(&a, &pert);
        if std::env::var("AMI_SERIES").is_ok() {
            for k in (0..a.de.len()).step_by(50) {
                println!(
                    "  t = {:.3}: Δδe [{:+.4}, {:+.4}] mrad",
                    k as f64 * 1e-3,
                    1e3 * (a.de[k][0] - pert.de[k][0]),
                    1e3 * (a.de[k][1] - pert.de[k][1])
                );
            }
        }
        println!(
            "ami n = {n:2}: max |Δδe| {:.4} mrad, max |Δtip| {:.4} mm, final δe {} mrad",
            1e3 * de,
            1e3 * tip,
            fin(&a)
        );
    }
}
