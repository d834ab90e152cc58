//! The perturbation method of Jonker & Aarts (slides 4–12, method.md §4, §6):
//! the vibration of a flexible mechanism as a first-order perturbation δq of
//! its nominal rigid-link motion q0(t).
//!
//! - [`linearize`]: step 1 (nominal rigid motion: u0, σ0) and step 2 (the
//!   linearised matrices M0, C0, D0, Kεε, G0, N0 at every grid time), tabulated;
//! - [`solver`]: the LTV system for a chosen [`Stiffening`] variant and
//!   application (constrained / prescribed torque / controlled), integrated by
//!   generalised-α ([`crate::integrator`]), and its outputs;
//! - [`modes`]: natural frequencies along the trajectory (slide 10);
//! - [`export`]: the linearisation along the trajectory as data (`.npz`, `.mat`);
//! - the `simulate --fidelity perturbation`, `modes` and `chart` commands are in [`crate::cli`].
//!
//! Scene settings (an optional `[perturbation]` table of a mechanism scene):
//!
//! ```toml
//! [perturbation]
//! grid = 0.05          # [s] time step of the linearisation grid (default 0.05)
//! stiffening = "full"  # default variant (full | quasiStatic | noRotation | static | noGeometric)
//! ```

pub mod export;
pub mod linearize;
pub mod modes;
pub mod nominal;
pub mod rigid;
pub mod rigid_spatial;
pub mod solver;
pub mod statics;

pub use linearize::{rigidify, LinearPoint, Linearizer, PerturbationError, Tables};

/// Which terms of the linearised equations a superposition variant keeps
/// (slides 8–9). Variants are data: one [`Terms`] each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stiffening {
    /// Case 1: M0, C0 + D0, Kεε + N0 + G0 — the complete linearisation.
    Full,
    /// Case 2: Kεε + N0 + G0 with the flexible part quasi-static: every entry
    /// of M0 and C0 + D0 in a flexible row or column is dropped (joint blocks
    /// M0ee, C0ee are kept).
    QuasiStatic,
    /// Case 3: M0, D0, Kεε — no rotation-induced terms (no C0, N0, G0).
    NoRotation,
    /// Case 4: Kεε only, flexible part quasi-static as in `QuasiStatic`.
    Static,
    /// Case 5: M0, C0 + D0, Kεε + N0 — no geometric stiffening G0 (unstable
    /// on the spin-up once Ω exceeds ω0).
    NoGeometric,
}

/// The terms one variant keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Terms {
    /// Inertia M0 and damping D0 in flexible rows/columns (false: the
    /// flexible part is quasi-static).
    pub flexible_dynamics: bool,
    /// Velocity sensitivity C0 (Coriolis, gyroscopic).
    pub velocity: bool,
    /// Dynamic stiffening N0.
    pub dynamic: bool,
    /// Geometric stiffening G0.
    pub geometric: bool,
}

impl Stiffening {
    /// All variants, in the slide's case order (FMI enumeration items 1..=5).
    pub const ALL: [Stiffening; 5] = [
        Stiffening::Full,
        Stiffening::QuasiStatic,
        Stiffening::NoRotation,
        Stiffening::Static,
        Stiffening::NoGeometric,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stiffening::Full => "full",
            Stiffening::QuasiStatic => "quasiStatic",
            Stiffening::NoRotation => "noRotation",
            Stiffening::Static => "static",
            Stiffening::NoGeometric => "noGeometric",
        }
    }

    pub fn description(self) -> &'static str {
        match self {
            Stiffening::Full => "case 1: M0, C0 + D0, Kee + N0 + G0 (complete linearisation)",
            Stiffening::QuasiStatic => {
                "case 2: Kee + N0 + G0, flexible part quasi-static (no M0, C0, D0 on flexible DOFs)"
            }
            Stiffening::NoRotation => "case 3: M0, D0, Kee (no C0, N0, G0)",
            Stiffening::Static => "case 4: Kee only, flexible part quasi-static",
            Stiffening::NoGeometric => "case 5: M0, C0 + D0, Kee + N0 (no geometric stiffening G0)",
        }
    }

    pub fn from_name(name: &str) -> Option<Stiffening> {
        Stiffening::ALL.into_iter().find(|s| s.name() == name)
    }

    pub fn terms(self) -> Terms {
        let t = |flexible_dynamics, velocity, dynamic, geometric| Terms {
            flexible_dynamics,
            velocity,
            dynamic,
            geometric,
        };
        match self {
            Stiffening::Full => t(true, true, true, true),
            Stiffening::QuasiStatic => t(false, true, true, true),
            Stiffening::NoRotation => t(true, false, false, false),
            Stiffening::Static => t(false, false, false, false),
            Stiffening::NoGeometric => t(true, true, true, false),
        }
    }
}

/// Settings of the `[perturbation]` table of a mechanism scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Linearisation grid step [s].
    pub grid: f64,
    pub stiffening: Stiffening,
    /// `[fmu] sigma_inputs`: whether the FMU has the `sigma[j]` inputs (extra
    /// stress resultants on the flexible DOFs); without them they are zero.
    pub sigma_inputs: bool,
    /// Newton convergence of the nonlinear fidelity: |Δq_k| ≤ rtol/10 +
    /// rtol·|q_k| [m or rad], Δq_k the displacement of the acceleration
    /// increment over max(h, [`NewtonOptions::time_scale`]) (`flexplant
    /// simulate --newton-tol`).
    ///
    /// [`NewtonOptions::time_scale`]: crate::engine::integrate::NewtonOptions::time_scale
    pub newton_rtol: f64,
}

/// Default grid step [s] of the linearisation tables.
pub const DEFAULT_GRID: f64 = 0.05;

impl Default for Settings {
    fn default() -> Self {
        Settings {
            grid: DEFAULT_GRID,
            stiffening: Stiffening::Full,
            sigma_inputs: false,
            newton_rtol: 1e-9,
        }
    }
}

#[derive(serde::Deserialize)]
struct SettingsFile {
    #[serde(default)]
    perturbation: Option<SettingsTable>,
    #[serde(default)]
    fmu: Option<FmuTable>,
}

/// `[fmu]`: what the FMU of a mechanism scene exposes.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FmuTable {
    sigma_inputs: Option<bool>,
    /// `[fmu] parameters`: read by [`crate::mechanism::tunable::Physics::from_scene`].
    #[allow(dead_code)]
    parameters: Option<toml::Value>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingsTable {
    grid: Option<f64>,
    stiffening: Option<String>,
}

impl Settings {
    /// The `[perturbation]` and `[fmu]` tables of a scene (defaults where absent).
    pub fn from_scene(scene: &crate::scene::Scene) -> Result<Settings, crate::scene::SceneError> {
        let f: SettingsFile =
            toml::from_str(&scene.text).map_err(|e| crate::scene::SceneError {
                file: scene.path.clone(),
                line: e.span().map(|s| scene.line_of_offset(s.start)),
                field: Some("perturbation".into()),
                message: e.message().to_string(),
            })?;
        let mut s = Settings::default();
        if let Some(v) = f.fmu.and_then(|t| t.sigma_inputs) {
            s.sigma_inputs = v;
        }
        if let Some(t) = f.perturbation {
            if let Some(g) = t.grid {
                if !(g > 0.0 && g.is_finite()) {
                    return Err(crate::scene::SceneError::field(
                        scene,
                        "perturbation.grid",
                        format!("{g} s (expected a positive grid step)"),
                    ));
                }
                s.grid = g;
            }
            if let Some(name) = t.stiffening {
                s.stiffening = Stiffening::from_name(&name).ok_or_else(|| {
                    crate::scene::SceneError::field(
                        scene,
                        "perturbation.stiffening",
                        format!(
                            "unknown variant `{name}` (expected one of: {})",
                            Stiffening::ALL.map(Stiffening::name).join(", ")
                        ),
                    )
                })?;
            }
        }
        Ok(s)
    }
}
