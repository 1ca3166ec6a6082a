//! Bessel functions of the first kind J₀ and J₁ of a real argument, by the polynomial
//! approximations of Abramowitz & Stegun:
//!
//! ```text
//! |x| ≤ 3:  J₀(x) = Σₖ aₖ (x/3)^{2k},        x⁻¹J₁(x) = Σₖ bₖ (x/3)^{2k}   (9.4.1, 9.4.4)
//! x ≥ 3:    J₀(x) = x^{−½} f₀ cos θ₀,  J₁(x) = x^{−½} f₁ cos θ₁,
//!           f, θ polynomials in 3/x                                        (9.4.3, 9.4.6)
//! ```
//!
//! (the constant terms of θ₀, θ₁ are −π/4, −3π/4, written to 8 digits in the handbook)
//! with absolute errors below 5e-8 (J₀, |x| ≤ 3), 1.3e-8 (x⁻¹J₁), and 1.6e-8, 7e-9 rad
//! (f₀, θ₀), 4e-8, 9e-9 rad (f₁, θ₁). J₁ is odd, J₀ even.
//!
//! Abramowitz M, Stegun IA. *Handbook of Mathematical Functions*, NBS 1964, §9.4.

/// Horner evaluation of Σ c_k y^k.
fn poly(c: &[f64], y: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ck| acc * y + ck)
}

/// J₀(x).
pub fn j0(x: f64) -> f64 {
    let ax = x.abs();
    if ax <= 3.0 {
        let y = (ax / 3.0).powi(2);
        poly(
            &[
                1.0,
                -2.249_999_7,
                1.265_620_8,
                -0.316_386_6,
                0.044_447_9,
                -0.003_944_4,
                0.000_210_0,
            ],
            y,
        )
    } else {
        let y = 3.0 / ax;
        let f0 = poly(
            &[
                0.797_884_56,
                -0.000_000_77,
                -0.005_527_40,
                -0.000_095_12,
                0.001_372_37,
                -0.000_728_05,
                0.000_144_76,
            ],
            y,
        );
        let t0 = ax
            + poly(
                &[
                    -std::f64::consts::FRAC_PI_4,
                    -0.041_663_97,
                    -0.000_039_54,
                    0.002_625_73,
                    -0.000_541_25,
                    -0.000_293_33,
                    0.000_135_58,
                ],
                y,
            );
        f0 * t0.cos() / ax.sqrt()
    }
}

/// J₁(x).
pub fn j1(x: f64) -> f64 {
    let ax = x.abs();
    let v = if ax <= 3.0 {
        let y = (ax / 3.0).powi(2);
        ax * poly(
            &[
                0.5,
                -0.562_499_85,
                0.210_935_73,
                -0.039_542_89,
                0.004_433_19,
                -0.000_317_61,
                0.000_011_09,
            ],
            y,
        )
    } else {
        let y = 3.0 / ax;
        let f1 = poly(
            &[
                0.797_884_56,
                0.000_001_56,
                0.016_596_67,
                0.000_171_05,
                -0.002_495_11,
                0.001_136_53,
                -0.000_200_33,
            ],
            y,
        );
        let t1 = ax
            + poly(
                &[
                    -3.0 * std::f64::consts::FRAC_PI_4,
                    0.124_996_12,
                    0.000_056_50,
                    -0.006_378_79,
                    0.000_743_48,
                    0.000_798_24,
                    -0.000_291_66,
                ],
                y,
            );
        f1 * t1.cos() / ax.sqrt()
    };
    if x < 0.0 {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tabulated_values_and_zeros() {
        // Abramowitz & Stegun Table 9.1 (10 digits) within the approximations' 5e-8.
        for (x, a, b) in [
            (0.5, 0.938_469_807_2, 0.242_268_457_7),
            (1.0, 0.765_197_686_6, 0.440_050_585_7),
            (2.5, -0.048_383_776_0, 0.497_094_102_5),
            (3.0, -0.260_051_954_9, 0.339_058_958_5),
            (5.0, -0.177_596_771_3, -0.327_579_137_6),
            (10.0, -0.245_935_764_5, 0.043_472_746_2),
        ] {
            assert!((j0(x) - a).abs() < 5e-8, "J0({x})");
            assert!((j1(x) - b).abs() < 5e-8, "J1({x})");
        }
        // First zeros: j₀,₁ = 2.404825558, j₁,₁ = 3.831705970 (Table 9.5).
        assert!(j0(2.404_825_558).abs() < 5e-8);
        assert!(j1(3.831_705_970).abs() < 5e-8);
        assert!((j1(-1.0) + j1(1.0)).abs() < 1e-16);
        // J₀′ = −J₁ by central differences (error of the fits' derivative, ~1e-7).
        let h = 1e-4;
        for x in [0.7, 2.0, 4.5, 12.0] {
            assert!(
                ((j0(x + h) - j0(x - h)) / (2.0 * h) + j1(x)).abs() < 2e-6,
                "{x}"
            );
        }
    }
}
