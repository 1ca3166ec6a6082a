//! Importers that turn knee-geometry sources into atlas entries, and [`build`], which
//! recognises each source by its content and writes the atlas.
//!
//! An [`Importer`] says whether a folder is its kind of source and, if so, reads its knees.
//! [`builtin`] lists atlas's own (Clouthier 2019 shape-model sets, bone surfaces with
//! cartilage thickness maps, segmented label maps); a crate above atlas adds its own (msfe's
//! OpenSim-JAM model folders) by passing it to [`build`] in the list.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::attachments::Attachments;
use crate::dimensions::Side;
use crate::entry::{write_entry, write_index, AtlasIndex, SCHEMA_VERSION};
use crate::mesh::TriMesh;
use crate::{AtlasError, Result};

pub mod clouthier_2019;
pub mod label_map;
pub mod pymskt_thickness;

/// A knee read from a source, to be written as an entry.
#[derive(Clone, Debug)]
pub struct ImportedKnee {
    pub id: String,
    /// Where it came from, in words (recorded in the entry).
    pub source: String,
    pub meshes: BTreeMap<String, TriMesh>,
    pub attachments: Attachments,
}

/// What an importer read from a source: its knees, and notes on what it made of the files.
#[derive(Clone, Debug, Default)]
pub struct Imported {
    pub knees: Vec<ImportedKnee>,
    pub notes: Vec<String>,
}

/// A kind of knee source.
pub trait Importer: Sync {
    /// What it reads, as a plural phrase for messages ("segmented NRRD label maps").
    fn kind(&self) -> &'static str;
    /// The knees of `src` (right knees) when `src` is this kind of source; `None` when not.
    fn import(&self, src: &Path) -> Option<Result<Imported>>;
}

/// Clouthier et al. 2019 shape-model sets: every knee of the set, with the set's ligament
/// attachment template.
pub struct Clouthier2019;

impl Importer for Clouthier2019 {
    fn kind(&self) -> &'static str {
        "Clouthier 2019 shape-model sets"
    }
    fn import(&self, src: &Path) -> Option<Result<Imported>> {
        if !clouthier_2019::recognise(src) {
            return None;
        }
        Some((|| {
            let knees = clouthier_2019::knees(src)?;
            let template = clouthier_2019::AttachmentTemplate::read(src)?;
            let source = format!("Clouthier 2019 shape model ({})", src.display());
            let knees = knees
                .into_par_iter()
                .map(|(id, meshes)| {
                    Ok(ImportedKnee {
                        attachments: template.attachments(&meshes)?,
                        id,
                        source: source.clone(),
                        meshes,
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            Ok(Imported {
                knees,
                notes: Vec::new(),
            })
        })())
    }
}

/// The last path component of `p`, as text.
fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default()
}

/// Bone surfaces with cartilage thickness maps (pymskt).
pub struct PymsktThickness;

impl Importer for PymsktThickness {
    fn kind(&self) -> &'static str {
        "bone surfaces with cartilage thickness maps"
    }
    fn import(&self, src: &Path) -> Option<Result<Imported>> {
        if !pymskt_thickness::recognise(src) {
            return None;
        }
        Some(
            pymskt_thickness::structures(src, Side::Right).map(|(meshes, notes)| {
                let name = name_of(src);
                Imported {
                    knees: vec![ImportedKnee {
                        id: format!("pymskt_{}", name.split('_').next().unwrap_or(&name)),
                        source: format!(
                            "bone surfaces with cartilage thickness maps ({})",
                            src.display()
                        ),
                        meshes,
                        attachments: Attachments::default(),
                    }],
                    notes: notes
                        .lines
                        .iter()
                        .map(|l| format!("{}: {l}", src.display()))
                        .collect(),
                }
            }),
        )
    }
}

/// A folder holding a segmented NRRD label map.
pub struct LabelMap;

impl Importer for LabelMap {
    fn kind(&self) -> &'static str {
        "segmented NRRD label maps"
    }
    fn import(&self, src: &Path) -> Option<Result<Imported>> {
        let nrrd = label_map::find(src)?;
        Some(
            label_map::structures(&nrrd, Side::Right).map(|meshes| Imported {
                knees: vec![ImportedKnee {
                    id: format!("labelmap_{}", name_of(src)),
                    source: format!("segmented label map ({})", nrrd.display()),
                    meshes,
                    attachments: Attachments::default(),
                }],
                notes: Vec::new(),
            }),
        )
    }
}

/// atlas's importers, in the order sources are tried.
pub fn builtin() -> Vec<&'static dyn Importer> {
    vec![&Clouthier2019, &PymsktThickness, &LabelMap]
}

/// What [`build`] wrote.
#[derive(Clone, Debug)]
pub struct Built {
    pub index: AtlasIndex,
    /// `atlas.toml`.
    pub index_path: PathBuf,
    pub notes: Vec<String>,
}

/// Builds the atlas `out` from `sources`, each read by the first of `importers` that
/// recognises it, with the embedded parametric knee always among its entries; a source no
/// importer recognises is refused by name.
pub fn build(sources: &[PathBuf], out: &Path, importers: &[&dyn Importer]) -> Result<Built> {
    std::fs::create_dir_all(out).map_err(|e| AtlasError::io(out, e))?;
    let mut index = AtlasIndex {
        schema_version: SCHEMA_VERSION,
        entries: Vec::new(),
    };
    let mut notes = Vec::new();
    for src in sources {
        let Some(imported) = importers.iter().find_map(|i| i.import(src)) else {
            let kinds: Vec<&str> = importers.iter().map(|i| i.kind()).collect();
            return Err(AtlasError::Format {
                path: src.clone(),
                message: format!(
                    "not a knee source kneeplan can import (recognised: {})",
                    kinds.join(", ")
                ),
            });
        };
        let imported = imported?;
        notes.extend(imported.notes);
        let entries = imported
            .knees
            .par_iter()
            .map(|k| {
                write_entry(
                    out,
                    &k.id,
                    Side::Right,
                    &k.source,
                    &k.meshes,
                    &k.attachments,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        index.entries.extend(entries);
    }
    let g =
        crate::parametric::generate(&crate::parametric::ParametricKnee::embedded()?, Side::Right)?;
    index
        .entries
        .retain(|e| e.id != crate::parametric::ENTRY_ID);
    index.entries.push(write_entry(
        out,
        crate::parametric::ENTRY_ID,
        Side::Right,
        crate::parametric::ENTRY_SOURCE,
        &g.meshes,
        &g.attachments,
    )?);
    index.entries.sort_by(|a, b| a.id.cmp(&b.id));
    let index_path = write_index(out, &index)?;
    Ok(Built {
        index,
        index_path,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unrecognised_source_is_refused_with_what_is_recognised() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("not_a_knee");
        std::fs::create_dir_all(&src).unwrap();
        std::fs::write(src.join("notes.txt"), "nothing here").unwrap();
        let e = build(
            std::slice::from_ref(&src),
            &dir.path().join("atlas"),
            &builtin(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("not_a_knee") && e.contains("not a knee source"),
            "{e}"
        );
        for i in builtin() {
            assert!(e.contains(i.kind()), "{e}");
        }
    }

    /// An importer of folders named `fake`, whose knee is the parametric one.
    struct Fake;

    impl Importer for Fake {
        fn kind(&self) -> &'static str {
            "fake folders"
        }
        fn import(&self, src: &Path) -> Option<Result<Imported>> {
            (name_of(src) == "fake").then(|| {
                let p = crate::parametric::ParametricKnee::embedded()?;
                let g = crate::parametric::generate(&p, Side::Right)?;
                Ok(Imported {
                    knees: vec![ImportedKnee {
                        id: "fake_knee".into(),
                        source: "a fake".into(),
                        meshes: g.meshes,
                        attachments: g.attachments,
                    }],
                    notes: vec!["read a fake".into()],
                })
            })
        }
    }

    #[test]
    fn a_callers_importer_is_used_and_the_parametric_knee_is_always_there() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("fake");
        std::fs::create_dir_all(&src).unwrap();
        let mut importers = builtin();
        importers.push(&Fake);
        let built = build(&[src], &dir.path().join("atlas"), &importers).unwrap();
        let ids: Vec<&str> = built.index.entries.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(ids, ["fake_knee", crate::parametric::ENTRY_ID]);
        assert_eq!(built.notes, ["read a fake"]);
        assert!(built.index_path.is_file());
    }
}
