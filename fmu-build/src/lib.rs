//! Packaging a flexplant scene into an FMI 2.0 co-simulation FMU.
//!
//! The FMU's `modelDescription.xml` is written from
//! `flexplant::fmi::describe(model)`, the same description the binary's
//! `fmi2Instantiate` rebuilds from `resources/scene.toml` to check the GUID,
//! so XML and binary always agree. The GUID fingerprints the description and
//! the resources (scene text and data files, `flexplant::fmi::guid_and_xml`):
//! FMUs of scenes that differ in physics have different GUIDs.
//!
//! Layout: `modelDescription.xml`, `binaries/linux64/flexplant.so`,
//! `resources/scene.toml` + every file of
//! `flexplant::scene::resource_files` at the same relative path,
//! `documentation/index.html`.

use flexplant::scene::{build_plant, resource_files, Scene};
use model_description::{Causality, Kind, ModelDescription, MODEL_IDENTIFIER};
use std::fmt;
use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// A packaging error: what went wrong, naming the file involved.
#[derive(Debug)]
pub struct BuildError(pub String);

impl fmt::Display for BuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BuildError {}

fn err(msg: impl Into<String>) -> BuildError {
    BuildError(msg.into())
}

/// The contents of an FMU: archive paths (with `/`) and bytes.
pub struct FmuContents {
    pub guid: String,
    pub description: ModelDescription,
    pub entries: Vec<(String, Vec<u8>)>,
}

impl FmuContents {
    /// One-line summary: model name, variables by causality, GUID.
    pub fn summary(&self, bytes: usize) -> String {
        let count = |c: Causality| {
            self.description
                .variables
                .iter()
                .filter(|v| v.causality == c)
                .count()
        };
        format!(
            "{}: {} variables ({} parameters, {} inputs, {} outputs, {} locals), {} files, {} bytes, GUID {}",
            self.description.model_name,
            self.description.variables.len(),
            count(Causality::Parameter),
            count(Causality::Input),
            count(Causality::Output),
            count(Causality::Local),
            self.entries.len(),
            bytes,
            self.guid
        )
    }
}

/// A resource path of a scene, checked to stay inside `resources/`.
pub fn checked_resource_path(relative: &str) -> Result<String, BuildError> {
    let p = Path::new(relative);
    if p.is_absolute() {
        return Err(err(format!(
            "resource `{relative}`: expected a path relative to the scene's directory but it is absolute"
        )));
    }
    let mut parts = Vec::new();
    for c in p.components() {
        match c {
            Component::Normal(s) => parts.push(s.to_string_lossy().into_owned()),
            Component::CurDir => {}
            _ => {
                return Err(err(format!(
                    "resource `{relative}`: expected a path inside the scene's directory but it contains `..` or a root"
                )))
            }
        }
    }
    if parts.is_empty() {
        return Err(err(format!(
            "resource `{relative}`: expected a file path but it is empty"
        )));
    }
    Ok(parts.join("/"))
}

/// `generationDateAndTime` of the FMU: `SOURCE_DATE_EPOCH` (seconds since
/// 1970-01-01 UTC, the reproducible-builds convention) as `xs:dateTime`
/// in UTC if it is set, else none (the attribute is optional in FMI 2.0,
/// and a wall-clock time would make two builds of the same inputs differ).
/// A malformed value is an error.
pub fn generation_date_and_time() -> Result<Option<String>, BuildError> {
    match std::env::var("SOURCE_DATE_EPOCH") {
        Err(_) => Ok(None),
        Ok(v) => v
            .trim()
            .parse::<i64>()
            .ok()
            .filter(|&s| s >= 0)
            .map(|s| Some(utc_date_time(s)))
            .ok_or_else(|| {
                err(format!(
                    "SOURCE_DATE_EPOCH = `{v}`: expected whole seconds since 1970-01-01 UTC"
                ))
            }),
    }
}

/// Seconds since 1970-01-01T00:00:00Z (>= 0) as `YYYY-MM-DDThh:mm:ssZ`
/// (proleptic Gregorian calendar; days to civil date after H. Hinnant).
pub fn utc_date_time(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86400), secs.rem_euclid(86400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Gather everything an FMU of `scene_path` needs, with the shared library
/// at `lib_path`.
pub fn collect(scene_path: &Path, lib_path: &Path) -> Result<FmuContents, BuildError> {
    let scene = Scene::load(scene_path).map_err(|e| err(e.to_string()))?;
    let model = build_plant(&scene).map_err(|e| err(e.to_string()))?;
    let mut description = flexplant::fmi::describe(&*model);
    // (not part of the GUID: the binary's check never sees it)
    description.info.generation_date_and_time = generation_date_and_time()?;
    let (guid, _) = flexplant::fmi::guid_and_xml(&*model, &scene)
        .map_err(|e| err(format!("{}: {e}", scene_path.display())))?;
    let xml = description
        .to_xml(&guid)
        .map_err(|e| err(format!("{}: {e}", scene_path.display())))?;
    let read =
        |p: &Path| std::fs::read(p).map_err(|e| err(format!("{}: cannot read: {e}", p.display())));
    let mut entries = vec![
        ("modelDescription.xml".to_string(), xml.into_bytes()),
        (
            format!("binaries/linux64/{MODEL_IDENTIFIER}.so"),
            read(lib_path)?,
        ),
        (
            "resources/scene.toml".to_string(),
            scene.text.clone().into_bytes(),
        ),
    ];
    for r in resource_files(&scene).map_err(|e| err(e.to_string()))? {
        let rel = checked_resource_path(&r)?;
        if rel == "scene.toml" {
            return Err(err(format!(
                "resource `{r}`: the name resources/scene.toml is reserved for the scene itself"
            )));
        }
        entries.push((format!("resources/{rel}"), read(&scene.resolve(&r))?));
    }
    entries.push((
        "documentation/index.html".to_string(),
        documentation(&description, &model.documentation()).into_bytes(),
    ));
    Ok(FmuContents {
        guid,
        description,
        entries,
    })
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// documentation/index.html: the plant's own HTML fragment and a table of
/// every variable (value reference, name, causality, variability, type,
/// unit, start, description).
pub fn documentation(d: &ModelDescription, plant_html: &str) -> String {
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>");
    s.push_str(&html_escape(&d.model_name));
    s.push_str("</title></head><body>\n<h1>");
    s.push_str(&html_escape(&d.model_name));
    s.push_str("</h1>\n<p>");
    s.push_str(&html_escape(&d.description));
    s.push_str("</p>\n");
    s.push_str(plant_html);
    s.push_str(&import_guide(d));
    for e in &d.enumerations {
        s.push_str(&format!(
            "\n<h2>Enumeration {}</h2>\n<table border=\"1\">\n<tr><th>value</th><th>item</th><th>description</th></tr>\n",
            html_escape(&e.name)
        ));
        for (k, (name, desc)) in e.items.iter().enumerate() {
            s.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                k + 1,
                html_escape(name),
                html_escape(desc)
            ));
        }
        s.push_str("</table>\n");
    }
    s.push_str("\n<h2>Variables</h2>\n<table border=\"1\">\n<tr><th>vr</th><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th><th>range</th><th>description</th></tr>\n");
    for (vr, v) in d.variables.iter().enumerate() {
        let ty = match &v.kind {
            Kind::Real => "Real".to_string(),
            Kind::Integer => "Integer".to_string(),
            Kind::Boolean => "Boolean".to_string(),
            Kind::Enumeration(t) => format!("Enumeration {t}"),
        };
        let unit = match (&v.unit, &v.display_unit) {
            (Some(u), Some(d)) => format!("{u} (displayed in {d})"),
            (Some(u), None) => u.clone(),
            _ => String::new(),
        };
        let range = match (v.min, v.max) {
            (None, None) => String::new(),
            (lo, hi) => format!(
                "{} .. {}",
                lo.map_or("-inf".into(), |x| x.to_string()),
                hi.map_or("inf".into(), |x| x.to_string())
            ),
        };
        s.push_str(&format!(
            "<tr><td>{vr}</td><td>{}</td><td>{:?}</td><td>{:?}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            html_escape(&v.name),
            v.causality,
            v.variability,
            html_escape(&ty),
            html_escape(&unit),
            v.start.map(|x| x.to_string()).unwrap_or_default(),
            range,
            html_escape(&v.description)
        ));
    }
    s.push_str("</table>\n<p>Generated by fmu-build (flexplant).</p>\n</body></html>\n");
    s
}

/// The import guide of `documentation/index.html`: which ports to connect,
/// what to feed back, the communication step (from the description).
pub fn import_guide(d: &ModelDescription) -> String {
    let of = |c: Causality| -> Vec<&str> {
        d.variables
            .iter()
            .filter(|v| v.causality == c)
            .map(|v| v.name.as_str())
            .collect()
    };
    let code = |names: &[&str]| -> String {
        if names.is_empty() {
            return "none".into();
        }
        names
            .iter()
            .map(|n| format!("<code>{}</code>", html_escape(n)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (inputs, outputs) = (of(Causality::Input), of(Causality::Output));
    let no_feedthrough = d
        .variables
        .iter()
        .filter(|v| v.causality == Causality::Output)
        .all(|v| v.depends_on.as_ref().is_some_and(|x| x.is_empty()));
    let step = d
        .default_experiment
        .step_size
        .map_or("the default experiment's".into(), |h| format!("{h} s"));
    let mut s = String::from("\n<h2>Using this FMU in a block diagram</h2>\n<ul>\n");
    s.push_str(&format!(
        "<li>Import it as an FMI 2.0 Co-Simulation block (one instance per block; \
         several instances may share a process). Inputs: {}. Outputs: {}.</li>\n",
        code(&inputs),
        code(&outputs)
    ));
    if no_feedthrough {
        s.push_str(
            "<li>No output depends directly on an input (ModelStructure <code>dependencies=\"\"</code>): \
             outputs are computed by <code>fmi2DoStep</code> from the state and the inputs held over the \
             step, so any output may be fed back to the inputs through a controller without an \
             algebraic loop.</li>\n",
        );
    }
    if inputs.iter().any(|n| n.starts_with("du[")) {
        s.push_str(
            "<li>Connect your controller's torque perturbation to <code>du[i]</code> [N.m] (the FMU applies \
             the feedforward <code>u0(t)</code> itself) and feed back <code>de[i]</code> [rad], the joint \
             deviations from the nominal motion; <code>Mee[i,j]</code> [kg.m2] is the decoupling gain of \
             du = -Mee H(s) de. The tip outputs (<code>P.dx</code>, <code>P.dy</code> [m]) go to scopes; \
             <code>dtau</code>, <code>omega</code>, <code>u0</code> are diagnostics and may stay \
             unconnected. The <code>sigma[j]</code> inputs exist only in FMUs of scenes with \
             <code>[fmu] sigma_inputs = true</code>; unconnected they are zero.</li>\n",
        );
    }
    s.push_str(&format!(
        "<li>Communication step: {step} (DefaultExperiment stepSize; any step is accepted, \
         variable steps too). Inside a step the FMU integrates with sub-steps of at most the \
         parameter <code>maxStep</code>. A sampled controller sees the plant at the communication \
         points only: choose the step as its sampling time.</li>\n\
         <li>A failed step (e.g. a diverging loop) returns fmi2Discard with the reason in the log; \
         <code>fmi2GetBooleanStatus(fmi2Terminated)</code> is then true and \
         <code>fmi2GetRealStatus(fmi2LastSuccessfulTime)</code> gives the last good time.</li>\n</ul>\n"
    ));
    s
}

/// Write the contents as an unzipped FMU directory (for tests and debugging).
pub fn write_dir(c: &FmuContents, dir: &Path) -> Result<(), BuildError> {
    for (name, bytes) in &c.entries {
        let p = dir.join(name);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| err(format!("{}: cannot create: {e}", parent.display())))?;
        }
        std::fs::write(&p, bytes)
            .map_err(|e| err(format!("{}: cannot write: {e}", p.display())))?;
    }
    Ok(())
}

/// The zip bytes of the FMU (deflate, `/` separators, no leading `./`).
pub fn zip_bytes(c: &FmuContents) -> Result<Vec<u8>, BuildError> {
    let mut z = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in &c.entries {
        z.start_file(name.as_str(), opts)
            .map_err(|e| err(format!("zip entry {name}: {e}")))?;
        z.write_all(bytes)
            .map_err(|e| err(format!("zip entry {name}: {e}")))?;
    }
    let cur = z.finish().map_err(|e| err(format!("zip: {e}")))?;
    Ok(cur.into_inner())
}

/// Package `scene_path` with `lib_path` into the .fmu `out`; returns the
/// one-line summary.
pub fn package(scene_path: &Path, lib_path: &Path, out: &Path) -> Result<String, BuildError> {
    let c = collect(scene_path, lib_path)?;
    let bytes = zip_bytes(&c)?;
    std::fs::write(out, &bytes)
        .map_err(|e| err(format!("{}: cannot write: {e}", out.display())))?;
    Ok(format!("{}: {}", out.display(), c.summary(bytes.len())))
}

/// Build the flexplant cdylib in release mode with the cargo that runs us
/// (`$CARGO`, else `cargo`) and return the path of `libflexplant.so`.
pub fn build_cdylib() -> Result<PathBuf, BuildError> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = std::process::Command::new(&cargo)
        .args(["build", "--release", "-p", "flexplant", "--lib"])
        .status()
        .map_err(|e| err(format!("cannot run {}: {e}", cargo.to_string_lossy())))?;
    if !status.success() {
        return Err(err(format!(
            "`cargo build --release -p flexplant --lib` failed ({status})"
        )));
    }
    let target = match std::env::var_os("CARGO_TARGET_DIR") {
        Some(d) => PathBuf::from(d),
        None => workspace_target_dir(),
    };
    let lib = target.join("release").join("libflexplant.so");
    if !lib.is_file() {
        return Err(err(format!(
            "expected the library at {} but it is not there",
            lib.display()
        )));
    }
    Ok(lib)
}

fn workspace_target_dir() -> PathBuf {
    // fmu-build lives in <workspace>/fmu-build
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(|p| p.join("target"))
        .unwrap_or_else(|| PathBuf::from("target"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_paths_must_stay_inside_the_scene_directory() {
        assert_eq!(checked_resource_path("a/./b.npz").unwrap(), "a/b.npz");
        for bad in ["../x.npz", "/etc/passwd", "a/../../b", ""] {
            assert!(checked_resource_path(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn documentation_lists_enumeration_items_ranges_and_the_ports_to_connect() {
        let scene =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/two_link_planar/scene.toml");
        let model = build_plant(&Scene::load(&scene).unwrap()).unwrap();
        let d = flexplant::fmi::describe(&*model);
        let html = documentation(&d, "");
        for want in [
            "<h2>Enumeration Fidelity</h2>",
            "<tr><td>2</td><td>perturbation</td>",
            "<tr><td>3</td><td>ami</td>",
            "<h2>Using this FMU in a block diagram</h2>",
            "Inputs: <code>du[1]</code>, <code>du[2]</code>.",
            "No output depends directly on an input",
            "rad/s (displayed in Hz)",
            "N.m/rad",
        ] {
            assert!(html.contains(want), "{want} not in the documentation");
        }
        let modes = d.variables.iter().find(|v| v.name == "modes").unwrap();
        let range = format!("<td>1 .. {}</td>", modes.max.unwrap());
        assert!(html.contains(&range), "{range}");
    }

    #[test]
    fn utc_date_time_matches_known_dates() {
        // reference values: `date -u -d @SECS +%FT%TZ`
        for (secs, want) in [
            (0, "1970-01-01T00:00:00Z"),
            (951_782_400, "2000-02-29T00:00:00Z"),
            (1_781_481_600, "2026-06-15T00:00:00Z"),
            (4_107_542_399, "2100-02-28T23:59:59Z"),
            (1_700_000_000, "2023-11-14T22:13:20Z"),
        ] {
            assert_eq!(utc_date_time(secs), want, "{secs}");
        }
    }
}
