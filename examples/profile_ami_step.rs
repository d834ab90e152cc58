//! Profiling driver (not a test, not a bench): the two-link closed loop of
//! `bench_fidelities --closed-loop` in one fidelity only, so that
//! `valgrind --tool=callgrind target/release/examples/profile_ami_step
//! [STEPS] [MODES] [CORRECTION] [CHECK] [MAXSTEP]` counts the instructions of the
//! steps without the other fidelities (defaults: 1500 steps, AMI 4 modes,
//! the FMU's default modeCorrection = 3 excitation (1 displacement, 2
//! acceleration); MODES = 0 runs the perturbation fidelity, MODES = -1 the nonlinear one; CHECK = 1 prints
//! a hash of every FMU value after every step, to see that a change leaves
//! the results bit for bit; MAXSTEP: the parameter maxStep [s], default the
//! FMU's, the scene's step 1 ms).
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
    let corr = a.get(2).copied().unwrap_or(3.0);
    let check = a.get(3).copied().unwrap_or(0.0) != 0.0;
    let max_step = a.get(4).copied();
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
    } else if modes == 0.0 {
        values[vr("fidelity")] = 2.0;
    } else {
        values[vr("fidelity")] = 1.0;
    }
    if let Some(ms) = max_step {
        values[vr("maxStep")] = ms;
    }
    let h = 1e-3;
    let mut pid = DecoupledPid::new(2, PidGains::from_bandwidth(12.0, 0.8), h);
    let (de_i, du_i) = ([vr("de[1]"), vr("de[2]")], [vr("du[1]"), vr("du[2]")]);
    let mee_i = ["Mee[1,1]", "Mee[1,2]", "Mee[2,1]", "Mee[2,2]"].map(vr);
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    // bit check of a change that should not move results: a hash of every
    // value after every step (FNV-1a over the bits)
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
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
        if check {
            for v in values.iter() {
                hash = (hash ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    let (wall, cpu) = (
        start.elapsed().as_secs_f64(),
        flexplant::cputime::thread_seconds() - cpu,
    );
    let per = |s: f64| s / steps.max(1) as f64 * 1e6;
    println!(
        "de = {:?} after {steps} steps; per step {:.2} µs wall, {:.2} µs thread CPU{}",
        de_i.map(|i| values[i]),
        per(wall),
        per(cpu),
        if check {
            format!("; hash of all values {hash:016x}")
        } else {
            String::new()
        }
    );
}
