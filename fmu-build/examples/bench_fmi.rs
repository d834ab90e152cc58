//! Overhead of the FMI gate: the same LTV plant stepped (a) directly through
//! `PlantInstance::do_step` and (b) through the exported `fmi2SetReal` /
//! `fmi2DoStep` / `fmi2GetReal` (logging off). Prints times and the ratio.
//!
//! `cargo run --release -p fmu-build --example bench_fmi [SCENE.toml]`
//! (default: examples/ltv_oscillator/scene.toml).

use flexplant::fmi::abi::{Fmi2CallbackFunctions, FMI2_OK};
use flexplant::fmi::exports::*;
use flexplant::plant::NoLog;
use std::ffi::CString;
use std::time::Instant;

fn main() {
    let scene_path = std::env::args().nth(1).unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/ltv_oscillator/scene.toml"
        )
        .to_string()
    });
    let scene = flexplant::scene::Scene::load(std::path::Path::new(&scene_path)).unwrap();
    let model = flexplant::scene::build_plant(&scene).unwrap();
    let desc = flexplant::fmi::describe(&*model);
    let first = |c| {
        desc.variables
            .iter()
            .position(|v| v.causality == c)
            .unwrap()
    };
    let (vr_u, vr_y) = (
        first(model_description::Causality::Input) as u32,
        first(model_description::Causality::Output) as u32,
    );
    let (n, h) = (2000usize, 0.005);

    // (a) direct
    let direct_run = || {
        let mut values: Vec<f64> = desc
            .variables
            .iter()
            .map(|v| v.start.unwrap_or(0.0))
            .collect();
        let mut plant = model.instantiate();
        plant.initialize(0.0, &mut values).unwrap();
        let t0 = Instant::now();
        let mut acc = 0.0;
        for k in 0..n {
            values[vr_u as usize] = (k as f64 * 0.01).sin();
            plant
                .do_step(k as f64 * h, h, &mut values, &mut NoLog)
                .unwrap();
            acc += values[vr_y as usize];
        }
        (t0.elapsed().as_secs_f64(), acc)
    };

    // (b) through the C ABI (in-process, same code as the .so)
    let dir = scene.path.parent().unwrap().canonicalize().unwrap();
    let res = std::env::temp_dir().join(format!("flexplant-bench-{}", std::process::id()));
    std::fs::create_dir_all(&res).unwrap();
    std::fs::write(res.join("scene.toml"), &scene.text).unwrap();
    for f in flexplant::scene::resource_files(&scene).unwrap() {
        let to = res.join(&f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(dir.join(&f), to).unwrap();
    }
    let uri = CString::new(format!("file://{}", res.display())).unwrap();
    let guid = CString::new(flexplant::fmi::guid_and_xml(&*model, &scene).unwrap().0).unwrap();
    let cb = Fmi2CallbackFunctions {
        logger: None,
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: std::ptr::null_mut(),
    };
    let fmi_run = || unsafe {
        let mut acc2 = 0.0;
        let c = fmi2Instantiate(c"bench".as_ptr(), 1, guid.as_ptr(), uri.as_ptr(), &cb, 0, 0);
        assert!(!c.is_null());
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), FMI2_OK);
        assert_eq!(fmi2EnterInitializationMode(c), FMI2_OK);
        assert_eq!(fmi2ExitInitializationMode(c), FMI2_OK);
        let t0 = Instant::now();
        let mut y = 0.0;
        for k in 0..n {
            let u = (k as f64 * 0.01).sin();
            assert_eq!(fmi2SetReal(c, &vr_u, 1, &u), FMI2_OK);
            assert_eq!(fmi2DoStep(c, k as f64 * h, h, 1), FMI2_OK);
            assert_eq!(fmi2GetReal(c, &vr_y, 1, &mut y), FMI2_OK);
            acc2 += y;
        }
        let e = t0.elapsed().as_secs_f64();
        fmi2FreeInstance(c);
        (e, acc2)
    };
    // interleaved rounds, minimum of each (the machine is shared)
    let (mut direct, mut via_fmi) = (f64::INFINITY, f64::INFINITY);
    let (mut acc, mut acc2) = (0.0, 0.0);
    for _ in 0..7 {
        let (d, a) = direct_run();
        let (f, b) = fmi_run();
        (direct, via_fmi, acc, acc2) = (direct.min(d), via_fmi.min(f), a, b);
    }
    let _ = std::fs::remove_dir_all(&res);
    println!(
        "{} steps of {h} s (min of 7 rounds): direct {:.3} ms ({:.2} us/step), via FMI {:.3} ms ({:.2} us/step), ratio FMI/direct = {:.3}, outputs agree: {}",
        n,
        direct * 1e3,
        direct * 1e6 / n as f64,
        via_fmi * 1e3,
        via_fmi * 1e6 / n as f64,
        via_fmi / direct,
        acc == acc2
    );
}
