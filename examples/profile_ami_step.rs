//! Profiling driver (not a test, not a bench): the two-link closed loop of
//! `bench_fidelities --closed-loop` in one fidelity only, so that
//! `valgrind --tool=callgrind target/release/examples/profile_ami_step
//! [STEPS] [MODES] [CORRECTION] [CHECK] [MAXSTEP]` counts the instructions of the
//! steps without the other fidelities (defaults: 1500 steps, AMI 4 modes,
//! the FMU's default modeCorrection = 3 excitation (1 displacement, 2
//! acceleration); MODES = 0 runs the perturbation fidelity, MODES = -1 the nonlinear one; CHECK = 1 prints
//! a hash of every FMU value after every step, to see that a change leaves
//! the results bit for bit; MAXSTEP: the parameter maxStep [s], default the
//! FMU's, the scene's step 1 ms). The scene: `examples/two_link_planar`, or
//! the file in the environment variable `PROFILE_SCENE` (e.g.
//! `PROFILE_SCENE=examples/arm3d/scene.toml`; the PID closes every actuated
//! joint). With CHECK = 1 and the environment variable `PROFILE_DUMP=FILE`
//! the values after every step are also written to FILE (f64, native byte
//! order) or, if FILE exists, compared with it: the largest difference of
//! each value over the run relative to that value's largest magnitude is
//! printed for the worst values, so that a change meant to move results at
//! round-off only can be judged.
use flexplant::control::{PidGains, PidLoop};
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
    let file = std::env::var("PROFILE_SCENE")
        .unwrap_or_else(|_| "examples/two_link_planar/scene.toml".to_string());
    let scene = Scene::load(std::path::Path::new(&file)).unwrap_or_else(|e| panic!("{e}"));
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
    let mut pid = PidLoop::new(PidGains::from_bandwidth(12.0, 0.8), h, |n| {
        d.value_reference(n)
    })
    .unwrap_or_else(|e| panic!("{e}"));
    let mut inst = m.instantiate();
    inst.initialize(0.0, &mut values).expect("initialize");
    // bit check of a change that should not move results: a hash of every
    // value after every step (FNV-1a over the bits)
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let dump = std::env::var("PROFILE_DUMP").ok().filter(|_| check);
    let mut trace: Vec<f64> = Vec::new();
    let start = std::time::Instant::now();
    let cpu = flexplant::cputime::thread_seconds();
    for k in 0..steps {
        pid.step(&mut values);
        inst.do_step(k as f64 * h, h, &mut values, &mut NoLog)
            .unwrap_or_else(|e| panic!("step {k}: {e:?}"));
        if check {
            for v in values.iter() {
                hash = (hash ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3);
            }
            if dump.is_some() {
                trace.extend_from_slice(&values);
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
        pid.de_references()
            .iter()
            .map(|&i| values[i])
            .collect::<Vec<f64>>(),
        per(wall),
        per(cpu),
        if check {
            format!("; hash of all values {hash:016x}")
        } else {
            String::new()
        }
    );
    if let Some(path) = dump {
        compare_or_write(&path, &trace, values.len(), |i| d.variables[i].name.clone());
    }
}

/// Write `trace` (steps × `nv` values) to `path`, or compare it with the
/// trace stored there: per value, max |a − b| over the run / max |b|.
fn compare_or_write(path: &str, trace: &[f64], nv: usize, name: impl Fn(usize) -> String) {
    let p = std::path::Path::new(path);
    if !p.exists() {
        let bytes: Vec<u8> = trace.iter().flat_map(|v| v.to_ne_bytes()).collect();
        std::fs::write(p, bytes).unwrap_or_else(|e| panic!("{path}: {e}"));
        println!("values of every step written to {path}");
        return;
    }
    let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{path}: {e}"));
    let old: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|c| f64::from_ne_bytes(c.try_into().expect("8 bytes")))
        .collect();
    assert_eq!(old.len(), trace.len(), "{path}: another run length");
    let mut worst: Vec<(f64, f64, usize)> = (0..nv)
        .map(|i| {
            let (mut diff, mut scale) = (0.0f64, 0.0f64);
            for (a, b) in trace[i..]
                .iter()
                .step_by(nv)
                .zip(old[i..].iter().step_by(nv))
            {
                diff = diff.max((a - b).abs());
                scale = scale.max(b.abs());
            }
            (if scale > 0.0 { diff / scale } else { diff }, diff, i)
        })
        .collect();
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("against {path}: max |new − old| / max |old| per value, the worst:");
    for (rel, abs, i) in worst.iter().take(6) {
        println!("  {:<24} {rel:.2e} (abs {abs:.2e})", name(*i));
    }
}
