//! The ligament law of Blankevoort & Huiskes (1991), as OpenSim's `Blankevoort1991Ligament`
//! implements it (Smith et al. 2016): a tension-only spring with a quadratic toe region and a
//! linear region, plus strain-rate damping.
//!
//! With strain ε = l/l₀ − 1 (l the path length, l₀ the slack length), transition strain εₜ and
//! linear stiffness k [N per unit strain]:
//!
//! * spring: F_s = 0 for ε ≤ 0; F_s = k ε²/(2εₜ) for 0 < ε < εₜ; F_s = k (ε − εₜ/2) for ε ≥ εₜ;
//! * damping: F_d = c ε̇ · step(ε) when ε > 0 and ε̇ > 0, else 0, with ε̇ = l̇/l₀ and step the
//!   quintic smooth step from 0 at ε = 0 to 1 at ε = 0.01 (SimTK `Function::Step`);
//! * total: F = max(F_s + F_d, 0).
//!
//! Blankevoort L, Huiskes R. Ligament-bone interaction in a three-dimensional model of the
//! knee. *J Biomech Eng* 113(3):263–269, 1991. Smith CR, Lenhart RL, Kaiser J, Vignos MF,
//! Thelen DG. Influence of ligament properties on tibiofemoral mechanics in walking. *J Knee
//! Surg* 29(2):99–106, 2016.
//!
//! Departure from OpenSim: `c` here multiplies the strain rate directly as OpenSim does
//! (units N·s per unit strain); there is nothing else.

use serde::{Deserialize, Serialize};

/// Parameters of one bundle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Blankevoort1991Params {
    /// k [N per unit strain], > 0.
    pub linear_stiffness: f64,
    /// l₀ [m], > 0.
    pub slack_length: f64,
    /// εₜ [-], default 0.06 (OpenSim's default), > 0.
    #[serde(default = "default_transition")]
    pub transition_strain: f64,
    /// c [N·s per unit strain], default 0.003 (OpenSim's default), ≥ 0.
    #[serde(default = "default_damping")]
    pub damping_coefficient: f64,
}

fn default_transition() -> f64 {
    0.06
}

fn default_damping() -> f64 {
    0.003
}

/// The law.
#[derive(Clone, Copy, Debug)]
pub struct Blankevoort1991;

impl Blankevoort1991 {
    /// Strain at length `l` [m].
    pub fn strain(p: &Blankevoort1991Params, l: f64) -> f64 {
        l / p.slack_length - 1.0
    }

    /// Spring force [N] and its derivative with respect to the length [N/m].
    pub fn spring(p: &Blankevoort1991Params, l: f64) -> (f64, f64) {
        let e = Self::strain(p, l);
        let (k, et) = (p.linear_stiffness, p.transition_strain);
        let (f, df_de) = if e <= 0.0 {
            (0.0, 0.0)
        } else if e < et {
            (0.5 * k / et * e * e, k / et * e)
        } else {
            (k * (e - 0.5 * et), k)
        };
        (f, df_de / p.slack_length)
    }

    /// Total tension [N] at length `l` [m] and lengthening speed `v` [m/s].
    pub fn force(p: &Blankevoort1991Params, l: f64, v: f64) -> f64 {
        let e = Self::strain(p, l);
        let rate = v / p.slack_length;
        let damping = if e > 0.0 && rate > 0.0 {
            let t = (e / 0.01).clamp(0.0, 1.0);
            p.damping_coefficient * rate * t * t * t * (10.0 + t * (6.0 * t - 15.0))
        } else {
            0.0
        };
        (Self::spring(p, l).0 + damping).max(0.0)
    }

    /// Checks the parameters (`name` for the message).
    pub fn check(p: &Blankevoort1991Params, name: &str) -> Result<(), String> {
        let ok = |x: f64| x.is_finite() && x > 0.0;
        if !ok(p.linear_stiffness) {
            return Err(format!(
                "ligament '{name}': linear_stiffness {} must be > 0",
                p.linear_stiffness
            ));
        }
        if !ok(p.slack_length) {
            return Err(format!(
                "ligament '{name}': slack_length {} m must be > 0 (a ligament of zero length)",
                p.slack_length
            ));
        }
        if !ok(p.transition_strain) {
            return Err(format!(
                "ligament '{name}': transition_strain {} must be > 0",
                p.transition_strain
            ));
        }
        if !(p.damping_coefficient.is_finite() && p.damping_coefficient >= 0.0) {
            return Err(format!(
                "ligament '{name}': damping_coefficient {} must be ≥ 0",
                p.damping_coefficient
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> Blankevoort1991Params {
        Blankevoort1991Params {
            linear_stiffness: 2000.0,
            slack_length: 0.03,
            transition_strain: 0.06,
            damping_coefficient: 0.003,
        }
    }

    #[test]
    fn regions_of_the_force_strain_curve() {
        let p = p();
        let at = |e: f64| Blankevoort1991::spring(&p, p.slack_length * (1.0 + e)).0;
        assert!(at(-0.01).abs() < 1e-12);
        // Toe: k ε²/(2εₜ); at ε = εₜ both branches give k εₜ/2 = 60 N.
        assert!((at(0.03) - 2000.0 * 0.03 * 0.03 / 0.12).abs() < 1e-9);
        assert!((at(0.06 - 1e-12) - 60.0).abs() < 1e-6 && (at(0.06) - 60.0).abs() < 1e-9);
        assert!((at(0.1) - 2000.0 * 0.07).abs() < 1e-9);
    }

    #[test]
    fn stiffness_matches_finite_differences() {
        let p = p();
        for e in [0.01, 0.05, 0.059, 0.061, 0.2] {
            let l = p.slack_length * (1.0 + e);
            let h = 1e-9;
            let fd = (Blankevoort1991::spring(&p, l + h).0 - Blankevoort1991::spring(&p, l - h).0)
                / (2.0 * h);
            let an = Blankevoort1991::spring(&p, l).1;
            // Central differences of a C¹ piecewise quadratic: round-off ~1e-7 relative.
            assert!(
                (fd - an).abs() < 1e-5 * an.abs().max(1.0),
                "ε {e}: {fd} vs {an}"
            );
        }
    }

    #[test]
    fn damping_only_when_stretched_and_lengthening() {
        let p = p();
        let l = p.slack_length * 1.1;
        let s = Blankevoort1991::spring(&p, l).0;
        // Full step at ε = 0.1: F_d = c l̇/l₀.
        let f = Blankevoort1991::force(&p, l, 0.3);
        assert!((f - s - 0.003 * 0.3 / 0.03).abs() < 1e-12);
        assert!((Blankevoort1991::force(&p, l, -0.3) - s).abs() < 1e-12);
        assert!(Blankevoort1991::force(&p, 0.02, 1.0).abs() < 1e-15);
        let mut bad = p;
        bad.slack_length = 0.0;
        assert!(Blankevoort1991::check(&bad, "ACLam1")
            .unwrap_err()
            .contains("zero length"));
    }
}
