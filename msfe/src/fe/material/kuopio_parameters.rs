//! Parameter files of the Kuopio fibril-reinforced tissues (TOML, one per tissue, in
//! `msfe/data/fe/`): they build a [`Biphasic`] of a [`FibrilReinforced`] solid, the
//! strain-dependent permeability k = k₀ J^M and the solid fraction φ₀ˢ = 1 − n_f through the
//! depth.
//!
//! * `kuopio_cartilage.toml` ([`KUOPIO_CARTILAGE`], [`kuopio_cartilage`]): FRPVE cartilage
//!   of the Kuopio knee models (Mononen et al. 2012 after Julkunen et al. 2007 and Wilson et
//!   al. 2004).
//! * `kuopio_meniscus.toml` ([`KUOPIO_MENISCUS`], [`kuopio_meniscus`]): FRPE menisci with
//!   circumferential fibrils.
//!
//! Neither file's values have yet been checked against the source tables; each file says
//! which of its values and citations were verified and which were not.
//!
//! The file's tables: `model` ("frpve": viscoelastic fibrils, needs `fibril.eta`; "frpe":
//! elastic fibrils, no `eta`), `[matrix]` ([`PorousNeoHookeanParameters`]), `[fibril]`,
//! `[network]` with `[network.arrangement]` ([`FibrilNetworkParameters`]), `[permeability]`
//! (k0, exponent) and `[fluid_fraction]` (surface, deep). Each value's unit, bounds and
//! source are comments in the files. A malformed file gives [`MsfeError::Parse`] at its line;
//! a value out of bounds [`MsfeError::InvalidParameter`] naming the file, line, table and
//! parameter.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::fe::material::fibril_reinforced::{
    FibrilNetwork, FibrilNetworkParameters, FibrilReinforced,
};
use crate::fe::material::permeability::StrainDependentPermeability;
use crate::fe::material::wilson_fibril::{
    ElasticFibril, ElasticFibrilParameters, ViscoelasticFibril, ViscoelasticFibrilParameters,
};
use crate::fe::material::wilson_matrix::{PorousNeoHookean, PorousNeoHookeanParameters};
use crate::fe::material::{Biphasic, DepthProfile, Solid};
use crate::{MsfeError, Result};

/// The embedded cartilage file.
pub const KUOPIO_CARTILAGE: &str = include_str!("../../../data/fe/kuopio_cartilage.toml");
/// The embedded meniscus file.
pub const KUOPIO_MENISCUS: &str = include_str!("../../../data/fe/kuopio_meniscus.toml");

/// Elastic or viscoelastic fibrils.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TissueModel {
    /// Fibril-reinforced poroviscoelastic.
    Frpve,
    /// Fibril-reinforced poroelastic.
    Frpe,
}

/// `[fibril]`: E₀, E_ε and, for FRPVE, η.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FibrilSection {
    /// [MPa], ≥ 0.
    pub e0: f64,
    /// [MPa], ≥ 0.
    pub e_eps: f64,
    /// [MPa·s], > 0; FRPVE only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta: Option<f64>,
    /// Toe strain ε_t [-] in [0, 0.1); FRPE only, default 0 (see
    /// [`crate::fe::material::wilson_fibril::ElasticFibrilParameters::toe_strain`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toe_strain: Option<f64>,
}

/// `[permeability]`: k = k₀ J^M.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PermeabilitySection {
    /// k₀ [mm⁴/(N·s)], > 0.
    pub k0: f64,
    /// M [-], ≥ 0.
    pub exponent: f64,
}

/// `[fluid_fraction]`: n_f at the surface and at the bone, linear between.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidFractionSection {
    /// [-], in (0, 1).
    pub surface: f64,
    /// [-], in (0, 1).
    pub deep: f64,
}

/// A tissue's parameter file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TissueParameters {
    pub model: TissueModel,
    pub matrix: PorousNeoHookeanParameters,
    pub fibril: FibrilSection,
    pub network: FibrilNetworkParameters,
    pub permeability: PermeabilitySection,
    pub fluid_fraction: FluidFractionSection,
}

/// A bound violated in a table of the file.
struct Misfit {
    table: &'static str,
    error: MsfeError,
}

fn within(table: &'static str) -> impl Fn(MsfeError) -> Misfit {
    move |error| Misfit { table, error }
}

impl TissueParameters {
    /// Parses and checks a parameter file's text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        let parameters: TissueParameters = toml::from_str(text).map_err(|e| MsfeError::Parse {
            path: origin.to_path_buf(),
            line: e.span().map_or(0, |s| line_at(text, s.start)),
            message: e.message().to_string(),
        })?;
        parameters
            .build()
            .map_err(|m| m.locate(&format!("{}", origin.display()), Some(text)))?;
        Ok(parameters)
    }

    /// The file's text (without its comments).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| MsfeError::Invalid(format!("parameters to TOML: {e}")))
    }

    /// The biphasic mixture of the parameters, checked.
    pub fn biphasic(&self) -> Result<Biphasic> {
        self.build().map_err(|m| m.locate("parameters", None))
    }

    fn build(&self) -> std::result::Result<Biphasic, Misfit> {
        let matrix = PorousNeoHookean::new(self.matrix).map_err(within("matrix"))?;
        let network = FibrilNetwork::new(self.network.clone()).map_err(|e| {
            let table = match &e {
                MsfeError::InvalidParameter {
                    parameter: "superficial_end" | "deep_start",
                    ..
                } => "network.arrangement",
                _ => "network",
            };
            Misfit { table, error: e }
        })?;
        let FibrilSection {
            e0,
            e_eps,
            eta,
            toe_strain,
        } = self.fibril;
        if let (TissueModel::Frpve, Some(t)) = (self.model, toe_strain) {
            return Err(Misfit {
                table: "fibril",
                error: MsfeError::InvalidParameter {
                    component: "fibril".into(),
                    parameter: "toe_strain",
                    value: t,
                    expected: "no toe_strain: model frpve's viscoelastic fibrils have none".into(),
                },
            });
        }
        let solid: Arc<dyn Solid> = match (self.model, eta) {
            (TissueModel::Frpve, Some(eta)) => Arc::new(FibrilReinforced {
                matrix,
                network,
                fibril: ViscoelasticFibril::new(ViscoelasticFibrilParameters { e0, e_eps, eta })
                    .map_err(within("fibril"))?,
            }),
            (TissueModel::Frpe, None) => Arc::new(FibrilReinforced {
                matrix,
                network,
                fibril: ElasticFibril::new(ElasticFibrilParameters {
                    e0,
                    e_eps,
                    toe_strain: toe_strain.unwrap_or(0.0),
                })
                .map_err(within("fibril"))?,
            }),
            (model, eta) => {
                return Err(Misfit {
                    table: "fibril",
                    error: MsfeError::InvalidParameter {
                        component: "fibril".into(),
                        parameter: "eta",
                        value: eta.unwrap_or(f64::NAN),
                        expected: match model {
                            TissueModel::Frpve => "a damping coefficient > 0 MPa·s (model frpve)",
                            TissueModel::Frpe => "no eta: model frpe has elastic fibrils",
                        }
                        .into(),
                    },
                })
            }
        };
        let PermeabilitySection { k0, exponent } = self.permeability;
        let permeability =
            StrainDependentPermeability::new(k0, exponent).map_err(within("permeability"))?;
        let FluidFractionSection { surface, deep } = self.fluid_fraction;
        for (parameter, value) in [("surface", surface), ("deep", deep)] {
            if !(value > 0.0 && value < 1.0) {
                return Err(Misfit {
                    table: "fluid_fraction",
                    error: MsfeError::InvalidParameter {
                        component: "fluid_fraction".into(),
                        parameter,
                        value,
                        expected: "in (0, 1)".into(),
                    },
                });
            }
        }
        Ok(Biphasic {
            solid,
            permeability: Arc::new(permeability),
            solid_fraction: DepthProfile {
                surface: 1.0 - surface,
                deep: 1.0 - deep,
            },
        })
    }
}

impl Misfit {
    /// The error with the file, line and table in its component.
    fn locate(self, origin: &str, text: Option<&str>) -> MsfeError {
        match self.error {
            MsfeError::InvalidParameter {
                component,
                parameter,
                value,
                expected,
            } => {
                let line = text
                    .and_then(|t| line_of_key(t, self.table, parameter))
                    .map_or(String::new(), |l| format!(":{l}"));
                MsfeError::InvalidParameter {
                    component: format!("{origin}{line} [{}] {component}", self.table),
                    parameter,
                    value,
                    expected,
                }
            }
            other => other,
        }
    }
}

/// 1-based line of byte offset `at`.
fn line_at(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

/// 1-based line where `key = …` is set in table `[table]`.
fn line_of_key(text: &str, table: &str, key: &str) -> Option<usize> {
    let mut current = "";
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = header.trim();
        } else if current == table
            && line
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        {
            return Some(i + 1);
        }
    }
    None
}

/// The Kuopio knee cartilage (FRPVE) of the embedded file.
pub fn kuopio_cartilage() -> Result<Biphasic> {
    TissueParameters::from_toml(
        KUOPIO_CARTILAGE,
        Path::new("msfe/data/fe/kuopio_cartilage.toml"),
    )?
    .biphasic()
}

/// The meniscus (FRPE) of the embedded file.
pub fn kuopio_meniscus() -> Result<Biphasic> {
    TissueParameters::from_toml(
        KUOPIO_MENISCUS,
        Path::new("msfe/data/fe/kuopio_meniscus.toml"),
    )?
    .biphasic()
}

/// A tissue from a parameter file on disk.
pub fn read_tissue(path: &Path) -> Result<Biphasic> {
    let text = std::fs::read_to_string(path).map_err(|e| MsfeError::io(path, e))?;
    TissueParameters::from_toml(&text, path)?.biphasic()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::material::PointFrame;
    use nalgebra::Matrix3;

    fn cartilage_file() -> TissueParameters {
        TissueParameters::from_toml(KUOPIO_CARTILAGE, Path::new("kuopio_cartilage.toml")).unwrap()
    }

    #[test]
    fn embedded_files_build() {
        let c = kuopio_cartilage().unwrap();
        assert_eq!(c.solid.name(), "frpve");
        assert_eq!(c.solid.state_len(), 9);
        assert!((c.solid_fraction.at(0.0) - 0.2).abs() < 1e-12);
        assert!((c.solid_fraction.at(1.0) - 0.35).abs() < 1e-12);
        let point = PointFrame::default();
        let (k, _) = c.permeability.evaluate(1.0, &point);
        assert!((k - 6e-3).abs() < 1e-15);
        let m = kuopio_meniscus().unwrap();
        assert_eq!((m.solid.name(), m.solid.state_len()), ("frpe", 0));
        assert!((m.solid_fraction.at(0.5) - 0.28).abs() < 1e-12);
        let r = m
            .solid
            .evaluate(&Matrix3::identity(), &point, 0.0, &[], &mut []);
        assert!(r.stress.norm() < 1e-15);
        let p = cartilage_file();
        assert_eq!(p.matrix.e_m, 0.215);
        assert_eq!(p.fibril.eta, Some(1062.0));
    }

    #[test]
    fn round_trip() {
        for text in [KUOPIO_CARTILAGE, KUOPIO_MENISCUS] {
            let p = TissueParameters::from_toml(text, Path::new("file.toml")).unwrap();
            let again =
                TissueParameters::from_toml(&p.to_toml().unwrap(), Path::new("again")).unwrap();
            assert_eq!(p, again);
        }
    }

    fn error_of(text: &str) -> MsfeError {
        TissueParameters::from_toml(text, Path::new("bad.toml")).unwrap_err()
    }

    #[test]
    fn out_of_bounds_values_are_named_with_their_line() {
        let text = KUOPIO_CARTILAGE.replace("e_m = 0.215", "e_m = -0.215");
        let line = text.lines().position(|l| l.starts_with("e_m")).unwrap() + 1;
        match error_of(&text) {
            MsfeError::InvalidParameter {
                component,
                parameter,
                value,
                ..
            } => {
                assert_eq!((parameter, value), ("e_m", -0.215));
                assert!(
                    component.starts_with(&format!("bad.toml:{line} [matrix]")),
                    "{component}"
                );
            }
            other => panic!("{other}"),
        }
        let cases = [
            ("nu_m = 0.15", "nu_m = 0.5", "nu_m", "[matrix]"),
            ("eta = 1062.0", "eta = 0.0", "eta", "[fibril]"),
            // A toe region belongs to the elastic fibrils only.
            (
                "eta = 1062.0",
                "eta = 1062.0\ntoe_strain = 0.01",
                "toe_strain",
                "[fibril]",
            ),
            ("e_eps = 150.0", "e_eps = -1.0", "e_eps", "[fibril]"),
            (
                "deep_start = 0.65",
                "deep_start = 0.1",
                "deep_start",
                "[network.arrangement]",
            ),
            (
                "primary_to_secondary = 12.16",
                "primary_to_secondary = 0.0",
                "primary_to_secondary",
                "[network]",
            ),
            (
                "density = [0.59, -1.1, 1.4]",
                "density = [0.2, -1.1]",
                "density",
                "[network]",
            ),
            ("k0 = 6.0e-3", "k0 = 0.0", "k0", "[permeability]"),
            (
                "exponent = 5.09",
                "exponent = -1.0",
                "exponent",
                "[permeability]",
            ),
            ("deep = 0.65", "deep = 1.0", "deep", "[fluid_fraction]"),
        ];
        for (from, to, name, table) in cases {
            let text = KUOPIO_CARTILAGE.replace(from, to);
            assert_ne!(text, KUOPIO_CARTILAGE, "{from}");
            match error_of(&text) {
                MsfeError::InvalidParameter {
                    component,
                    parameter,
                    ..
                } => {
                    assert_eq!(parameter, name);
                    assert!(component.contains(table), "{component}");
                    assert!(component.starts_with("bad.toml:"), "{component}");
                }
                other => panic!("{from}: {other}"),
            }
        }
    }

    #[test]
    fn eta_must_match_the_model() {
        let missing = KUOPIO_CARTILAGE.replace("eta = 1062.0", "");
        assert!(matches!(
            error_of(&missing),
            MsfeError::InvalidParameter {
                parameter: "eta",
                ..
            }
        ));
        let extra = KUOPIO_MENISCUS.replace("e_eps = 0.0", "e_eps = 0.0\neta = 10.0");
        assert!(matches!(
            error_of(&extra),
            MsfeError::InvalidParameter {
                parameter: "eta",
                value,
                ..
            } if value == 10.0
        ));
    }

    #[test]
    fn malformed_files_give_the_line() {
        let typo = KUOPIO_CARTILAGE.replace("nu_m = 0.15", "nu = 0.15");
        let line = typo.lines().position(|l| l.starts_with("nu =")).unwrap() + 1;
        match error_of(&typo) {
            MsfeError::Parse {
                line: l, message, ..
            } => {
                assert_eq!(l, line, "{message}");
                assert!(message.contains("nu"), "{message}");
            }
            other => panic!("{other}"),
        }
        let text = KUOPIO_CARTILAGE.replace("e0 = 0.92", "e0 = \"stiff\"");
        let line = text.lines().position(|l| l.starts_with("e0 =")).unwrap() + 1;
        assert!(matches!(error_of(&text), MsfeError::Parse { line: l, .. } if l == line));
        let text = KUOPIO_CARTILAGE.replace("model = \"frpve\"", "model = \"frpv\"");
        let line = text.lines().position(|l| l.starts_with("model =")).unwrap() + 1;
        assert!(matches!(error_of(&text), MsfeError::Parse { line: l, .. } if l == line));
        assert!(matches!(
            error_of("[matrix\n"),
            MsfeError::Parse { line: 1, .. }
        ));
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = read_tissue(Path::new("/nonexistent/kuopio.toml")).unwrap_err();
        assert!(matches!(e, MsfeError::Io { .. }));
    }
}
