//! Scenes: the TOML description of a plant.
//!
//! Every scene has a `[plant]` table whose `kind` selects the plant
//! (`"ltv"`: tabulated linear time-varying system, see `crate::ltv`;
//! `"mechanism"`: a flexible multibody model, see `crate::engine`). Each kind
//! parses the whole text into its own serde struct with [`Scene::parse`], so
//! every error names the file, the line and the field.

use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::plant::PlantModel;

/// A scene error: file, line (1-based, if known), field (if known), message.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub field: Option<String>,
    pub message: String,
}

impl SceneError {
    /// An error about `field` of the scene (line looked up in `text` if the
    /// field's key can be found there).
    pub fn field(scene: &Scene, field: &str, message: impl Into<String>) -> Self {
        SceneError {
            file: scene.path.clone(),
            line: scene.line_of_key(field),
            field: Some(field.to_string()),
            message: message.into(),
        }
    }
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field `{field}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for SceneError {}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> SceneError {
        Scene::from_text(Path::new("bad.toml"), text.to_string()).unwrap_err()
    }

    #[test]
    fn bad_value_error_names_the_key_and_its_line() {
        let e = err("# scene\n[plant]\nkind = 42\n");
        assert_eq!(e.line, Some(3), "{e}");
        assert_eq!(e.field.as_deref(), Some("kind"), "{e}");
        assert!(
            e.to_string().starts_with("bad.toml:3: field `kind`:"),
            "{e}"
        );
    }

    #[test]
    fn missing_field_error_names_the_field() {
        let e = err("[plant]\nname = \"x\"\n");
        assert_eq!(e.field.as_deref(), Some("kind"), "{e}");
        assert!(e.line.is_some(), "{e}");
    }

    #[test]
    fn a_field_of_an_array_entry_is_found_in_that_entry() {
        let text = "[plant]\nkind = \"ltv\"\n[[inputs]]\nunit = \"N\"\n[[outputs]]\nunit = \"m\"\n[[outputs]]\nname = \"b\"\nunit = \"furlong\"\n";
        let s = Scene::from_text(Path::new("s.toml"), text.to_string()).unwrap();
        assert_eq!(s.line_of_key("outputs[1].unit"), Some(9));
        assert_eq!(s.line_of_key("outputs[0].unit"), Some(6));
        assert_eq!(s.line_of_key("inputs[0].unit"), Some(4));
        assert_eq!(s.line_of_key("plant.kind"), Some(2));
    }

    #[test]
    fn non_utf8_scene_is_reported_at_its_line_and_column() {
        let dir = std::env::temp_dir().join(format!("flexplant-utf8-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.toml");
        std::fs::write(&p, b"[plant]\nkind = \"ltv\"\nname = \"a\xff\"\n").unwrap();
        let e = Scene::load(&p).unwrap_err();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(e.line, Some(3), "{e}");
        assert!(
            e.message.contains("column 10") && e.message.contains("UTF-8"),
            "{e}"
        );
    }

    #[test]
    fn unknown_plant_kind_is_reported_at_its_line() {
        let e = err("[plant]\n\nkind = \"robot\"\n");
        assert_eq!(e.line, Some(3), "{e}");
        assert_eq!(e.field.as_deref(), Some("kind"), "{e}");
        assert!(e.message.contains("ltv"), "{e}");
    }
}

/// The plant kinds a scene can describe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    Ltv,
    Mechanism,
}

#[derive(Deserialize)]
struct Head {
    plant: PlantHead,
}

#[derive(Deserialize)]
struct PlantHead {
    kind: PlantKind,
}

/// A scene file read into memory.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The scene file as given.
    pub path: PathBuf,
    /// The directory relative paths in the scene are resolved against.
    pub dir: PathBuf,
    pub text: String,
    pub kind: PlantKind,
}

impl Scene {
    /// Read and classify a scene file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let bytes = std::fs::read(path).map_err(|e| SceneError {
            file: path.to_path_buf(),
            line: None,
            field: None,
            message: format!("cannot read scene file: {e}"),
        })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
            let column =
                good.len() - good.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1) + 1;
            SceneError {
                file: path.to_path_buf(),
                line: Some(line),
                field: None,
                message: format!(
                    "column {column}: the scene is not UTF-8 text (invalid byte 0x{:02x})",
                    e.as_bytes()[good.len()]
                ),
            }
        })?;
        Scene::from_text(path, text)
    }

    /// Classify scene text that claims to come from `path`.
    pub fn from_text(path: &Path, text: String) -> Result<Scene, SceneError> {
        let dir = path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        let mut scene = Scene {
            path: path.to_path_buf(),
            dir,
            text,
            kind: PlantKind::Ltv,
        };
        let head: Head = scene.parse()?;
        scene.kind = head.plant.kind;
        Ok(scene)
    }

    /// Deserialize the whole scene text into `T`; errors carry file, line and
    /// the message of the TOML/serde layer (which names the field).
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, SceneError> {
        toml::from_str::<T>(&self.text).map_err(|e| {
            let line = e.span().map(|s| self.line_of_offset(s.start));
            let message = e.message().to_string();
            // "missing/unknown field `x`" names the field; for a bad value
            // ("invalid type: integer `42`, expected a string") the field is
            // the key assigned on the offending line.
            let names_field =
                message.contains("missing field") || message.contains("unknown field");
            let field = if names_field {
                backticked(&message)
            } else {
                line.and_then(|l| self.key_on_line(l))
                    .or_else(|| backticked(&message))
            }
            // a syntax error off any key: the table it is in
            .or_else(|| line.map(|l| self.table_at(l).unwrap_or_else(|| "(top level)".into())));
            SceneError {
                file: self.path.clone(),
                line,
                field,
                message,
            }
        })
    }

    /// Resolve a path written in the scene (relative to the scene's directory).
    pub fn resolve(&self, relative: &str) -> PathBuf {
        let p = Path::new(relative);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir.join(p)
        }
    }

    /// 1-based line of byte offset `offset` in the text.
    pub fn line_of_offset(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        self.text[..end].bytes().filter(|&b| b == b'\n').count() + 1
    }

    /// The table (`plant`, `links[1]`) whose body holds 1-based `line`, if
    /// any.
    pub fn table_at(&self, line: usize) -> Option<String> {
        let mut counts: std::collections::HashMap<&str, usize> = Default::default();
        let mut table = None;
        for raw in self.text.lines().take(line) {
            let l = raw.trim();
            if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
                let c = counts.entry(name.trim()).or_insert(0);
                table = Some(format!("{}[{c}]", name.trim()));
                *c += 1;
            } else if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
                table = Some(name.trim().to_string());
            }
        }
        table
    }

    /// The key assigned on 1-based `line` (`key = value`), if any.
    pub fn key_on_line(&self, line: usize) -> Option<String> {
        let text = self.text.lines().nth(line.checked_sub(1)?)?;
        let (key, _) = text.split_once('=')?;
        let key = key.trim().trim_matches('"');
        (!key.is_empty() && !key.starts_with('#')).then(|| key.to_string())
    }

    /// 1-based line where the last component of a dotted key (`plant.data`,
    /// `outputs[1].unit`) is assigned, if it can be found: inside its table
    /// (the `[plant]` table, the second `[[outputs]]` entry) when the path
    /// names one that exists, else the first assignment of the key anywhere.
    pub fn line_of_key(&self, dotted: &str) -> Option<usize> {
        let (table, key) = match dotted.rsplit_once('.') {
            Some((t, k)) => (Some(t), k),
            None => (None, dotted),
        };
        let key = key.split('[').next()?;
        let assigns = |l: &str| {
            l.trim_start()
                .strip_prefix(key)
                .map(|rest| rest.trim_start().starts_with('='))
                .unwrap_or(false)
        };
        let lines: Vec<&str> = self.text.lines().collect();
        if let Some(start) = table.and_then(|t| table_line(&lines, t)) {
            for (i, l) in lines.iter().enumerate().skip(start + 1) {
                if l.trim_start().starts_with('[') {
                    break;
                }
                if assigns(l) {
                    return Some(i + 1);
                }
            }
        }
        lines
            .iter()
            .position(|l| assigns(l))
            .or_else(|| table_line(&lines, dotted))
            .map(|i| i + 1)
    }
}

/// 0-based line of the header of table `path` (`plant`, `outputs[1]`: the
/// second `[[outputs]]`, `outputs`: the first), if there is one.
fn table_line(lines: &[&str], path: &str) -> Option<usize> {
    let (name, index) = match path.strip_suffix(']').and_then(|p| p.split_once('[')) {
        Some((n, i)) => (n, Some(i.parse::<usize>().ok()?)),
        None => (path, None),
    };
    let mut seen = 0;
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim();
        match index {
            Some(k) => {
                if t.strip_prefix("[[")
                    .and_then(|r| r.split("]]").next())
                    .map(str::trim)
                    == Some(name)
                {
                    if seen == k {
                        return Some(i);
                    }
                    seen += 1;
                }
            }
            None => {
                let array = t.strip_prefix("[[").and_then(|r| r.split("]]").next());
                if array.map(str::trim) == Some(name) {
                    return Some(i);
                }
                if !t.starts_with("[[")
                    && t.strip_prefix('[')
                        .and_then(|r| r.split(']').next())
                        .map(str::trim)
                        == Some(name)
                {
                    return Some(i);
                }
            }
        }
    }
    None
}

impl Scene {}

fn backticked(message: &str) -> Option<String> {
    let start = message.find('`')? + 1;
    let len = message[start..].find('`')?;
    Some(message[start..start + len].to_string())
}

/// Build the plant a scene describes.
pub fn build_plant(scene: &Scene) -> Result<Arc<dyn PlantModel>, SceneError> {
    match scene.kind {
        PlantKind::Ltv => Ok(Arc::new(crate::ltv::LtvModel::from_scene(scene)?)),
        PlantKind::Mechanism => Ok(Arc::new(crate::mechanism::MechanismModel::from_scene(
            scene,
        )?)),
    }
}

/// Files (relative to the scene's directory) a scene needs besides itself;
/// `fmu-build` copies them into `resources/` at the same relative path.
pub fn resource_files(scene: &Scene) -> Result<Vec<String>, SceneError> {
    match scene.kind {
        PlantKind::Ltv => crate::ltv::LtvModel::resource_files(scene),
        PlantKind::Mechanism => crate::engine::scene::resource_files(scene),
    }
}
