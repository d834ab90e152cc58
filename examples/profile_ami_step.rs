//! Profiling driver (not a test, not a bench): the two-link closed loop of
//! `bench_fidelities --closed-loop` in one fidelity only, so that
//! `valgrind --tool=callgrind target/release/examples/profile_ami_step
//! [STEPS] [MODES] [CORRECTION]` counts the instructions of the steps
//! without the other fidelities (defaults: 1500 steps, AMI 4 modes, MAM =
//! 2; MODES = 0 runs the perturbation fidelity).
use flexplant::control::{DecoupledPid, PidGains};
use flexplant::mechanism::MechanismModel;
use flexplant::plant::{NoLog, PlantModel};
use flexplant::scene::Scene;

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("a number"))
        .collect();
    let steps = a.first().copied().unwrap_or(1500.0) as usize;
    let modes = a.get(1).copied().unwrap_or(4.0);
    let corr = a.get(2).copied().unwrap_or(2.0);
    let scene = Scene::load(std::path::Path::new("examples/two_link_planar/scene.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let m = MechanismModel::from_scene(&scene).unwrap_or_else(|e| panic!("{e}"));
    let d = m.description();
    let vr = |name: &str| d.value_reference(name).expect(name);
    let mut values = m.start_values();
    if modes > 0.0 {
        values[vr("fidelity")] = 3.0;
        values[vr("modes")] = modes;
        values[vr("modeCorrection")] = corr;
    } else {
        values[vr("fidelity")] = 2.0;
    }
    let h = 1e-3;
    let mut pid = DecoupledPid::new(2, PidGains::from_bandwidth(12.0, 0.8), h);
    let (de_i, du_i) = ([vr("de[1]"), vr("de[2]")], [vr("du[1]"), vr("du[2]")]);
    let mee_i = ["Mee[1,1]", "Mee[1,2]", "Mee[2,1]", "Mee[2,2]"].map(vr);
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    let start = std::time::Instant::now();
    let cpu = flexplant::cputime::thread_seconds();
    for k in 0..steps {
        let de = de_i.map(|i| values[i]);
        let mut du = [0.0; 2];
        pid.update(&de, &mee_i.map(|i| values[i]), &mut du);
        for i in 0..2 {
            values[du_i[i]] = du[i];
        }
        inst.do_step(k as f64 * h, h, &mut values, &mut NoLog)
            .unwrap_or_else(|e| panic!("step {k}: {e:?}"));
    }
    let (wall, cpu) = (
        start.elapsed().as_secs_f64(),
        flexplant::cputime::thread_seconds() - cpu,
    );
    let per = |s: f64| s / steps.max(1) as f64 * 1e6;
    println!(
        "de = {:?} after {steps} steps; per step {:.2} µs wall, {:.2} µs thread CPU",
        de_i.map(|i| values[i]),
        per(wall),
        per(cpu)
    );
}
