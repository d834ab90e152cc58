//! Profiling aid (not a test, not a bench): `reps` initialisations
//! (scene → model → instance → fmi2ExitInitializationMode) of one fidelity
//! with the FMU defaults otherwise, for `perf stat` / `perf record`.
//!
//!     cargo run --release --example profile_init -- SCENE FIDELITY [REPS]
//!
//! FIDELITY: 1 nonlinear, 2 perturbation, 3 ami (the FMU's default modes
//! and modeCorrection). Prints the CPU time per initialisation.
use flexplant::cputime::process_seconds;
use flexplant::mechanism::MechanismModel;
use flexplant::plant::PlantModel;
use flexplant::scene::Scene;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scene = args
        .first()
        .map_or("examples/two_link_planar/scene.toml", |s| s.as_str());
    let fidelity: f64 = args.get(1).map_or(2.0, |s| s.parse().expect("fidelity"));
    let reps: usize = args.get(2).map_or(5, |s| s.parse().expect("reps"));
    let start = process_seconds();
    for _ in 0..reps {
        let s = Scene::load(std::path::Path::new(scene)).expect("scene");
        let m = MechanismModel::from_scene(&s).expect("model");
        let d = m.description();
        let mut values = m.start_values();
        values[d.value_reference("fidelity").expect("fidelity")] = fidelity;
        let mut inst = m.instantiate();
        inst.initialize(d.default_experiment.start_time, &mut values)
            .expect("initialises");
    }
    println!(
        "{scene} fidelity {fidelity}: {:.2} ms CPU per initialisation ({reps} runs)",
        1e3 * (process_seconds() - start) / reps as f64
    );
}
