//! Shared helper of the tests that run an example scene's FMU plant: the
//! scene file of `examples/<name>/scene.toml` and its mechanism model.
#![allow(dead_code)]

use std::path::PathBuf;

use flexplant::mechanism::MechanismModel;
use flexplant::scene::Scene;

/// `examples/<example>/scene.toml` of this crate.
pub fn scene_path(example: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(example)
        .join("scene.toml")
}

/// The mechanism model of that scene.
pub fn model(example: &str) -> MechanismModel {
    MechanismModel::from_scene(&Scene::load(&scene_path(example)).expect("scene")).expect("model")
}

/// The perturbation simulation of that scene as the CLI prepares it (its
/// run options from the scene's settings, the linearisation tables over
/// the scene's experiment), with those options.
pub fn perturbation(
    example: &str,
) -> (
    flexplant::cli::perturbation::RunOptions,
    flexplant::perturbation::solver::Perturbation,
) {
    use flexplant::cli::perturbation::{prepare, RunOptions};
    let s = Scene::load(&scene_path(example)).expect("scene");
    let settings = flexplant::perturbation::Settings::from_scene(&s).expect("settings");
    let ms = flexplant::engine::scene::load(&s, &Default::default()).expect("mechanism");
    let opts = RunOptions::from_scene(&ms, &settings);
    let pert = prepare(&ms, &opts).expect("tables");
    (opts, pert)
}
