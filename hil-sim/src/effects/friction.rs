//! Friction: the Stribeck steady-state curve, its Coulomb special case, and the LuGre
//! dynamic model (seed 2).

use serde::{Deserialize, Serialize};

/// Velocity below which the sign of the velocity is smoothed (a `tanh`), in the coordinate's
/// unit per s: keeps fixed-step integration stable through zero velocity.
pub const SMOOTHING_VELOCITY: f64 = 1e-4;

/// Steady-state friction `τ(ω) = [Fc + (Fs − Fc)·exp(−(ω/ωs)²)]·sgn(ω) + σ2·ω`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stribeck {
    /// Coulomb level Fc, in the coordinate's force unit (N or N·m).
    pub coulomb: f64,
    /// Static (breakaway) level Fs ≥ Fc, same unit.
    pub static_level: f64,
    /// Stribeck velocity ωs, in the coordinate's unit per s.
    pub stribeck_velocity: f64,
    /// Viscous coefficient σ2, force unit per (unit/s).
    pub viscous: f64,
}

impl Stribeck {
    /// Pure Coulomb friction of level `fc`.
    pub fn coulomb(fc: f64) -> Self {
        Self {
            coulomb: fc,
            static_level: fc,
            stribeck_velocity: 1.0,
            viscous: 0.0,
        }
    }

    /// `g(ω) = Fc + (Fs − Fc)·exp(−(ω/ωs)²)`.
    pub fn level(&self, w: f64) -> f64 {
        let r = w / self.stribeck_velocity;
        // Past 8 ωs the Stribeck term is below e⁻⁶⁴ ≈ 1.6e-28 of Fs − Fc: skip the exp.
        if r * r > 64.0 {
            return self.coulomb;
        }
        self.coulomb + (self.static_level - self.coulomb) * (-r * r).exp()
    }

    /// Friction force at velocity `w`, opposing it (sign smoothed below
    /// [`SMOOTHING_VELOCITY`]).
    pub fn force(&self, w: f64) -> f64 {
        self.level(w) * (w / SMOOTHING_VELOCITY).tanh() + self.viscous * w
    }
}

/// LuGre friction (seed 2): bristle state `z`, `z' = ω − σ0·|ω|·z/g(ω)`,
/// `τ_f = σ0·z + σ1·z' + σ2·ω`, with `g` the Stribeck level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LuGreParams {
    /// Steady-state curve (Fc, Fs, ωs, σ2).
    pub stribeck: Stribeck,
    /// Bristle stiffness σ0, force unit per coordinate unit (N·m/rad).
    pub sigma0: f64,
    /// Bristle damping σ1, force unit per (unit/s).
    pub sigma1: f64,
}

impl LuGreParams {
    /// The seed-2 set (CFA column of Tables 6 and 7): Fc = 0.073, Fs = 0.08 N·m,
    /// σ2 = 0.005 N·m·s/rad, ωs = 0.22 rad/s, σ0 = 3.13 N·m/rad, σ1 = 0.651 N·m·s/rad.
    /// Table 6's columns run Fc, Fs, σ2, ωs: only this reading fits Fig. 5 (±0.15 N·m over
    /// ±8 rad/s; σ2 = 0.22 would give 1.8 N·m at 8 rad/s). The home of these numbers: the
    /// identification's truth, the compensators' model and `plants/arm*.toml` derive from it.
    pub const SEED2: Self = Self {
        stribeck: Stribeck {
            coulomb: 0.073,
            static_level: 0.08,
            stribeck_velocity: 0.22,
            viscous: 0.005,
        },
        sigma0: 3.13,
        sigma1: 0.651,
    };

    /// The seed-2 set identified by GSO (Tables 6 and 7, GSO row): Fc = 0.072, Fs = 0.08 N·m,
    /// σ2 = 0.006 N·m·s/rad, ωs = 0.22 rad/s, σ0 = 3.11 N·m/rad, σ1 = 0.652 N·m·s/rad.
    pub const SEED2_GSO: Self = Self {
        stribeck: Stribeck {
            coulomb: 0.072,
            static_level: 0.08,
            stribeck_velocity: 0.22,
            viscous: 0.006,
        },
        sigma0: 3.11,
        sigma1: 0.652,
    };

    /// `z'` at bristle state `z` and velocity `w`.
    pub fn z_rate(&self, z: f64, w: f64) -> f64 {
        w - self.sigma0 * w.abs() * z / self.stribeck.level(w)
    }

    /// Friction force at state `z`, velocity `w`.
    pub fn force(&self, z: f64, w: f64) -> f64 {
        self.sigma0 * z + self.sigma1 * self.z_rate(z, w) + self.stribeck.viscous * w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lugre_settles_on_the_stribeck_curve_at_constant_velocity() {
        let p = LuGreParams::SEED2;
        for w in [-0.5, -0.01, 0.002, 0.01, 0.3] {
            // Thirty time constants of the bristle, τ = g/(σ0·|ω|).
            let dt = 0.01 * p.stribeck.level(w) / (p.sigma0 * w.abs());
            let mut z = 0.0;
            for _ in 0..3000 {
                z += dt * p.z_rate(z, w);
            }
            let ss = p.stribeck.level(w) * w.signum() + p.stribeck.viscous * w;
            assert!((p.force(z, w) - ss).abs() < 1e-6, "ω {w}");
        }
    }

    #[test]
    fn seed2_friction_spans_the_papers_fig5() {
        // Fig. 5: ±0.15 N·m over ±8 rad/s, the breakaway bump below 1 rad/s.
        let s = LuGreParams::SEED2.stribeck;
        let top = s.force(8.0);
        assert!(top > 0.1 && top < 0.15, "{top}");
        assert!(s.force(0.05) > s.force(1.0), "Stribeck dip");
    }

    #[test]
    fn the_arm_plant_files_carry_the_seed2_friction() {
        use crate::plant::PlantSpec;
        for (name, text) in [
            ("arm.toml", include_str!("../../plants/arm.toml")),
            ("arm_worn.toml", include_str!("../../plants/arm_worn.toml")),
        ] {
            match PlantSpec::from_toml(text, name) {
                Ok(PlantSpec::Arm(p)) => {
                    assert_eq!(p.friction, Some(LuGreParams::SEED2), "{name}")
                }
                other => panic!("{name}: {other:?}"),
            }
        }
    }
}
