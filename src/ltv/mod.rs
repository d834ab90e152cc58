//! The tabulated linear time-varying plant (to be written).
use crate::plant::{PlantInstance, PlantModel};
use crate::scene::{Scene, SceneError};
use model_description::ModelDescription;

pub struct LtvModel;

impl LtvModel {
    pub fn from_scene(scene: &Scene) -> Result<LtvModel, SceneError> {
        Err(SceneError::field(scene, "plant.kind", "ltv plant not yet built"))
    }
    pub fn resource_files(_scene: &Scene) -> Result<Vec<String>, SceneError> {
        Ok(Vec::new())
    }
}

impl PlantModel for LtvModel {
    fn description(&self) -> ModelDescription {
        unimplemented!()
    }
    fn instantiate(&self) -> Box<dyn PlantInstance> {
        unimplemented!()
    }
}
