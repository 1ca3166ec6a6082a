//! Shared helpers for the verification tests: where the reference data is
//! ([`kneeplan_testkit`]), per-column comparison of storage tables, and the reference cases.

use msfe::io::sto::{read_sto, Table};

pub use kneeplan_testkit::refdata;

/// Per-column comparison of a result with a reference on the reference's time grid
/// (linear interpolation of the result), over the overlapping window.
#[derive(Debug, Default)]
pub struct Comparison {
    pub columns: usize,
    /// (column, RMS, max |difference|, time of the max)
    pub per_column: Vec<(String, f64, f64, f64)>,
    pub missing: Vec<String>,
}

impl Comparison {
    pub fn worst_rms(&self) -> (String, f64) {
        self.per_column.iter().fold((String::new(), 0.0), |a, c| {
            if c.1 > a.1 {
                (c.0.clone(), c.1)
            } else {
                a
            }
        })
    }

    pub fn worst_max(&self) -> (String, f64, f64) {
        self.per_column
            .iter()
            .fold((String::new(), 0.0, 0.0), |a, c| {
                if c.2 > a.1 {
                    (c.0.clone(), c.2, c.3)
                } else {
                    a
                }
            })
    }
}

/// Compares every reference column that `skip` keeps and the result has
/// ([`kneeplan_testkit::series::compare`]); panics, failing the test, on a column that cannot
/// be compared (NaN or infinite samples, no overlapping time) and when no column was.
pub fn compare(result: &Table, reference: &Table, skip: impl Fn(&str) -> bool) -> Comparison {
    let mut c = Comparison::default();
    for (k, label) in reference.labels.iter().enumerate() {
        if skip(label) {
            continue;
        }
        let Some(i) = result.column_index(label) else {
            c.missing.push(label.clone());
            continue;
        };
        let d = kneeplan_testkit::series::compare(
            (&result.time, &result.columns[i]),
            (&reference.time, &reference.columns[k]),
        )
        .unwrap_or_else(|e| {
            panic!(
                "{} against {}, column '{label}': {e}",
                result.path.display(),
                reference.path.display()
            )
        });
        c.columns += 1;
        c.per_column.push((label.clone(), d.rms, d.max, d.at));
    }
    assert!(
        c.columns > 0,
        "{} against {}: no column compared (missing: {:?})",
        result.path.display(),
        reference.path.display(),
        c.missing
    );
    c
}

pub fn read(p: &std::path::Path) -> Table {
    read_sto(p).unwrap_or_else(|e| panic!("{e}"))
}

/// COMAK's walking example (`opensim-jam-clnsmith`) on a knee model: the Lenhart model's
/// path and mesh folders, COMAK's muscle forces, and the trial's kinematics (6 Hz, the
/// stance window 1.21–2.32 s) and ground reactions.
pub mod comak_walking {
    use std::path::{Path, PathBuf};

    use msfe::io::external_loads::ExternalLoads;
    use msfe::io::sto::{read_table, Table};
    use msfe::ms::model::Model;
    use msfe::ms::motion::{AccelerationMethod, Motion, MotionSettings};

    /// The window COMAK solved.
    pub const WINDOW: (f64, f64) = (1.21, 2.32);

    /// The Lenhart 2015 model COMAK ran.
    pub fn model(d: &Path) -> PathBuf {
        d.join("opensim-jam-clnsmith/models/lenhart2015/lenhart2015.osim")
    }

    /// The two folders the Lenhart meshes are split between.
    pub fn geometry(d: &Path) -> Vec<PathBuf> {
        vec![
            d.join("jam-resources/models/knee_healthy/lenhart2015/Geometry"),
            d.join("opensim-jam-tutorial-mbblomquist/lenhart2015/Geometry-original-frame"),
        ]
    }

    /// COMAK's results folder.
    pub fn results(d: &Path) -> PathBuf {
        d.join("opensim-jam-clnsmith/examples/walking/results")
    }

    /// COMAK's muscle and reserve forces, the motion on `model`, and the ground reactions.
    pub fn loads(d: &Path, model: &Model) -> (Table, Motion, ExternalLoads) {
        let w = results(d);
        let forces = read_table(&w.join("comak/walking_force.sto")).unwrap();
        let kin = read_table(&w.join("comak-inverse-kinematics/overground_17_ik.mot")).unwrap();
        let motion = Motion::from_table(
            model,
            &kin,
            MotionSettings {
                lowpass_hz: 6.0,
                acceleration: AccelerationMethod::SecondDerivative,
                window: Some(WINDOW),
            },
        )
        .unwrap();
        let ext = ExternalLoads::read(
            &d.join(
                "opensim-jam-clnsmith/models/lenhart2015/motion_data/overground_17_ext_loads.xml",
            ),
            Some(WINDOW),
        )
        .unwrap();
        (forces, motion, ext)
    }

    /// The first `n` frames of the trial solved on `knee`, from its start values.
    pub fn first_frames(
        d: &Path,
        knee: &msfe::knee::model::KneeModel,
        n: usize,
    ) -> msfe::knee::simulate::Simulation {
        use msfe::knee::equilibrium::{Equilibrium, EquilibriumSettings};
        use msfe::knee::simulate::{map_forces, run, start_values};
        let m = &knee.model;
        let (forces, motion, ext) = loads(d, m);
        let map = map_forces(m, &forces).unwrap();
        let eq = Equilibrium::new(m, knee.secondary.clone(), EquilibriumSettings::default());
        let start = start_values(m, &motion, &knee.secondary, WINDOW.0);
        let times: Vec<f64> = forces.time[..n].to_vec();
        run(
            &eq,
            &motion,
            &forces,
            &map,
            Some(&ext),
            &times,
            &start,
            &knee.contact(),
            &mut |_| {},
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(labels: &[&str], time: &[f64], rows: &[&[f64]]) -> Table {
        let mut t = Table::new("t", labels.iter().map(|l| l.to_string()).collect());
        for (time, row) in time.iter().zip(rows) {
            t.push_row(*time, row);
        }
        t
    }

    #[test]
    fn equal_columns_compare_to_zero_and_a_missing_one_is_listed() {
        let a = table(&["x"], &[0.0, 1.0], &[&[1.0], &[2.0]]);
        let b = table(&["x", "y"], &[0.0, 1.0], &[&[1.0, 0.0], &[2.0, 0.0]]);
        let c = compare(&a, &b, |_| false);
        assert_eq!(c.columns, 1);
        assert!(c.worst_rms().1 < 1e-12);
        assert_eq!(c.missing, vec!["y".to_string()]);
    }

    #[test]
    #[should_panic(expected = "not finite")]
    fn a_nan_result_fails_the_comparison() {
        let a = table(&["x"], &[0.0, 1.0], &[&[1.0], &[f64::NAN]]);
        let b = table(&["x"], &[0.0, 1.0], &[&[1.0], &[2.0]]);
        compare(&a, &b, |_| false);
    }

    #[test]
    #[should_panic(expected = "no overlap")]
    fn times_that_do_not_overlap_fail_the_comparison() {
        let a = table(&["x"], &[0.0, 1.0], &[&[1.0], &[2.0]]);
        let b = table(&["x"], &[5.0, 6.0], &[&[1.0], &[2.0]]);
        compare(&a, &b, |_| false);
    }

    #[test]
    #[should_panic(expected = "no column compared")]
    fn nothing_compared_fails() {
        let a = table(&["x"], &[0.0, 1.0], &[&[1.0], &[2.0]]);
        let b = table(&["y"], &[0.0, 1.0], &[&[1.0], &[2.0]]);
        compare(&a, &b, |_| false);
    }
}
