//! Other models' muscles on the generic lower-limb model (`data/muscle_names.toml`): which of
//! its muscles stand for a muscle of the model a subject's calibration was made on (Gait2392's
//! `med_gas_r` is the generic `gas_med_r`), so that calibrated parameters carry over.

use std::collections::BTreeMap;
use std::path::Path;

use msfe::ms::model::Model;
use serde::Deserialize;

use crate::error::{ExercisesError, Result};
use crate::template::side_of;

/// The correspondence, embedded.
pub const MUSCLE_NAMES: &str = include_str!("../data/muscle_names.toml");

/// The name errors give the embedded file.
pub const MUSCLE_NAMES_PATH: &str = "exercises/data/muscle_names.toml";

#[derive(Deserialize)]
struct NamesFile {
    schema_version: u32,
    #[serde(flatten)]
    models: BTreeMap<String, BTreeMap<String, Vec<String>>>,
}

/// Per muscle of another model (without its side), the generic muscles (without their side)
/// that stand for it.
#[derive(Clone, Debug, PartialEq)]
pub struct MuscleNames {
    names: BTreeMap<String, Vec<String>>,
}

impl MuscleNames {
    /// The embedded correspondence.
    pub fn embedded() -> Result<MuscleNames> {
        MuscleNames::parse(MUSCLE_NAMES, Path::new(MUSCLE_NAMES_PATH))
    }

    /// Parses a correspondence file; a name mapped differently by two models, or to no
    /// muscle, is an error naming it.
    pub fn parse(text: &str, path: &Path) -> Result<MuscleNames> {
        let bad = |message: String| ExercisesError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let f: NamesFile = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        if f.schema_version != 1 {
            return Err(bad(format!(
                "schema_version {} (this version reads 1)",
                f.schema_version
            )));
        }
        let mut names: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (model, table) in f.models {
            for (name, generic) in table {
                if generic.is_empty() {
                    return Err(bad(format!("[{model}] {name}: no generic muscle")));
                }
                if let Some(other) = names.get(&name) {
                    if *other != generic {
                        return Err(bad(format!(
                            "[{model}] {name}: mapped to {generic:?} here and to {other:?} by another model"
                        )));
                    }
                }
                names.insert(name, generic);
            }
        }
        Ok(MuscleNames { names })
    }

    /// The muscles of `generic` that stand for the sided muscle `name` of another model: the
    /// muscle itself when `generic` has it, else those the file maps it to (on its side);
    /// empty when neither.
    pub fn on_generic(&self, name: &str, generic: &Model) -> Vec<String> {
        if generic.muscle_index(name).is_some() {
            return vec![name.to_string()];
        }
        let Some(side) = side_of(name) else {
            return Vec::new();
        };
        let base = &name[..name.len() - 2];
        self.names
            .get(base)
            .map(|g| {
                g.iter()
                    .map(|m| format!("{m}{}", side.suffix()))
                    .filter(|m| generic.muscle_index(m).is_some())
                    .collect()
            })
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_mapped_muscle_is_in_the_generic_model() {
        let model = crate::generic_model::generic_model().unwrap();
        let n = MuscleNames::embedded().unwrap();
        for (name, generic) in &n.names {
            for s in ["_r", "_l"] {
                assert_eq!(
                    n.on_generic(&format!("{name}{s}"), &model).len(),
                    generic.len()
                );
            }
        }
        assert_eq!(n.on_generic("med_gas_l", &model), vec!["gas_med_l"]);
        assert_eq!(n.on_generic("soleus_r", &model), vec!["soleus_r"]);
        assert!(n.on_generic("pect_r", &model).is_empty());
        assert!(n.on_generic("med_gas", &model).is_empty());
    }

    #[test]
    fn bad_files_are_refused_with_the_name() {
        let p = Path::new("names.toml");
        let e = MuscleNames::parse("schema_version = 2\n", p).unwrap_err();
        assert!(e.to_string().contains("schema_version 2"), "{e}");
        let e = MuscleNames::parse("schema_version = 1\n[a]\nx = []\n", p).unwrap_err();
        assert!(e.to_string().contains("[a] x: no generic muscle"), "{e}");
        let e = MuscleNames::parse(
            "schema_version = 1\n[a]\nx = [\"soleus\"]\n[b]\nx = [\"tib_ant\"]\n",
            p,
        )
        .unwrap_err();
        assert!(e.to_string().contains("x: mapped to"), "{e}");
    }
}
