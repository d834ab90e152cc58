//! The `ami` fidelity of the plant: the AMI core ([`AmiCore`]) of a
//! configuration on the modal analysis shared by the model's instances.

use std::sync::Arc;

use crate::perturbation::ami::{AmiCore, AmiKey, AmiShared};
use crate::perturbation::solver::Perturbation;

use super::model::AmiCache;
use super::{Core, Key};

/// The core of the `ami` fidelity for `key` with the perturbation `pert`,
/// its modal analysis taken from `ami_cache` (or built and cached there),
/// and the log line of the modal analysis.
pub(super) fn core(
    ami_cache: &AmiCache,
    pert: Perturbation,
    key: &Key,
) -> Result<(Core, Option<String>), String> {
    let ami_log;
    let ak = AmiKey {
        stiffening: key.config.stiffening,
        kp: key.config.kp.clone(),
        internal_excitation: key.config.internal_excitation,
        grid: key.grid,
        t0: pert.tab.t0,
        t_last: pert.tab.t_last(),
    };
    let shared = {
        let mut cache = ami_cache
            .lock()
            .map_err(|_| "the AMI cache is poisoned".to_string())?;
        match cache.iter().find(|s| s.key == ak) {
            Some(s) => {
                ami_log = Some(format!(
                    "AMI modal analysis reused (shared by the instances of this model): {}",
                    s.report()
                ));
                s.clone()
            }
            None => {
                let s = Arc::new(AmiShared::build(&pert, ak)?);
                ami_log = Some(s.report());
                cache.push(s.clone());
                s
            }
        }
    };
    let a = &key.ami;
    let core = Core::Ami(Box::new(AmiCore::new(
        pert,
        shared,
        a.modes,
        a.correction,
        a.frozen,
    )?));
    Ok((core, ami_log))
}
