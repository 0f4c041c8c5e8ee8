//! The catalogue of candidate effects the loop traces a residual to: each a physical mechanism
//! with one magnitude (0 = absent, the base scenario unchanged), a unit, two probe magnitudes
//! for its signature, a valid range, the model it stands for (physics.md), the scenario knobs a
//! simulator turns for it, and whether a data set can excite it at all.
//!
//! Names are fixed by contracts.md: `depth_gradient`, `rolling_resistance`, `tool_adhesion`,
//! `cohesion`, `contact_damping`, `rolling_slip`, `offset_angle`.

use super::measured::{Condition, Observable};
use serde::{Deserialize, Serialize};
use std::fmt;

/// The name of a candidate effect (contracts.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EffectName {
    /// Strength and stiffness growing with depth (compaction).
    DepthGradient,
    /// Rolling resistance of the balls (particle shape).
    RollingResistance,
    /// Soil-tool adhesion of a wet soil.
    ToolAdhesion,
    /// Cohesion that carries load (bonds that actually hold).
    Cohesion,
    /// Contact viscous damping: rate dependence.
    ContactDamping,
    /// Slip of a rolling tool: it turns faster or slower than pure rolling.
    RollingSlip,
    /// The tool's offset (gang) angle to the travel direction.
    OffsetAngle,
}

impl EffectName {
    /// Every effect, in catalogue order.
    pub const ALL: [EffectName; 7] = [
        EffectName::DepthGradient,
        EffectName::RollingResistance,
        EffectName::ToolAdhesion,
        EffectName::Cohesion,
        EffectName::ContactDamping,
        EffectName::RollingSlip,
        EffectName::OffsetAngle,
    ];

    /// The contract name, e.g. `depth_gradient`.
    pub fn as_str(self) -> &'static str {
        match self {
            EffectName::DepthGradient => "depth_gradient",
            EffectName::RollingResistance => "rolling_resistance",
            EffectName::ToolAdhesion => "tool_adhesion",
            EffectName::Cohesion => "cohesion",
            EffectName::ContactDamping => "contact_damping",
            EffectName::RollingSlip => "rolling_slip",
            EffectName::OffsetAngle => "offset_angle",
        }
    }

    /// The effect of a contract name.
    pub fn parse(name: &str) -> Option<EffectName> {
        EffectName::ALL.into_iter().find(|e| e.as_str() == name)
    }

    /// Its catalogue entry.
    pub fn effect(self) -> Effect {
        catalogue()
            .into_iter()
            .find(|e| e.name == self)
            .unwrap_or_else(|| unreachable_effect(self))
    }
}

fn unreachable_effect(name: EffectName) -> Effect {
    // The catalogue lists every name; this keeps `effect` total without a panic.
    Effect {
        name,
        symbol: "?",
        unit: "-",
        probes: [1.0, 2.0],
        valid_range: (0.0, 0.0),
        model: "not in the catalogue",
        scenario_knobs: "none",
    }
}

impl fmt::Display for EffectName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One candidate effect.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Effect {
    /// Contract name.
    pub name: EffectName,
    /// Symbol of the magnitude in the model text.
    pub symbol: &'static str,
    /// Unit of the magnitude.
    pub unit: &'static str,
    /// Two probe magnitudes for the signature (raised by the loop when the response is below
    /// three times the model scatter).
    pub probes: [f64; 2],
    /// Magnitudes the loop may fit: (lowest, highest), 0 inside.
    pub valid_range: (f64, f64),
    /// The physical model (physics.md).
    pub model: &'static str,
    /// What a DEM-backed simulator changes in the base scenario for magnitude m.
    pub scenario_knobs: &'static str,
}

/// The seven effects of the contract, with their units, probes, ranges and models.
pub fn catalogue() -> Vec<Effect> {
    vec![
        Effect {
            name: EffectName::DepthGradient,
            symbol: "g",
            unit: "1/m",
            probes: [2.0, 5.0],
            valid_range: (-2.0, 20.0),
            model: "Compaction: ball stiffness kn, ks and the bonds' kn_bar, ks_bar, sigma_bar, tau_bar scale by (1 + g z), z the depth below the surface [m]; a uniform change is g = 0 with a scaled base. Over 75-200 mm its draft signature (about d^3) is close to a uniform strength change (about d^2): vertical force, speed or a second observable must tell them apart.",
            scenario_knobs: "soil.kn_n_m, soil.ks_n_m and bonds.* strengths and stiffnesses as property fields {kind: linear_depth, at_surface: X, per_m: g X, surface_z: bed top}",
        },
        Effect {
            name: EffectName::RollingResistance,
            symbol: "mu_r",
            unit: "-",
            probes: [0.05, 0.15],
            valid_range: (0.0, 0.5),
            model: "Particle shape: elastic-plastic rolling spring (PFC rrlinear, Ai et al. 2011 type C), k_r = K^s R_eff^2, |M_r| <= mu_r R_eff F^n; a ball holds on an incline up to tan(theta) = mu_r.",
            scenario_knobs: "contact.rolling_mu = mu_r",
        },
        Effect {
            name: EffectName::ToolAdhesion,
            symbol: "c_a",
            unit: "Pa",
            probes: [1000.0, 4000.0],
            valid_range: (0.0, 20000.0),
            model: "Soil-tool adhesion of a wet silty clay: the ball-tool normal force is K^n U - F_a while U > 0 and -F_a for -s_a < U <= 0, F_a = c_a pi R^2, s_a a stated rupture gap.",
            scenario_knobs: "tools[*].parts[*].material.adhesion_pa = c_a (adhesion_gap_m a stated s_a, e.g. 0.1 of the mean radius)",
        },
        Effect {
            name: EffectName::Cohesion,
            symbol: "c",
            unit: "Pa",
            probes: [2000.0, 8000.0],
            valid_range: (0.0, 30000.0),
            model: "Load-carrying cohesion: parallel bonds with sigma_bar = c cot(phi), tau_bar = c and kn_bar = ks_bar = r_k K^n / A (r_k = 1), replacing the base bonds. Raising only the strengths at the study's kn_bar = 1e3 Pa/m changes nothing (a zero signature).",
            scenario_knobs: "bonds = parallel {tensile_pa: c cot(phi), shear_pa: c, kn_pa_m = ks_pa_m: r_k kn / (pi (lambda R)^2)}",
        },
        Effect {
            name: EffectName::ContactDamping,
            symbol: "beta",
            unit: "-",
            probes: [0.2, 0.6],
            valid_range: (0.0, 1.0),
            model: "Rate dependence: contact dashpots F_d = -c V with c = 2 beta sqrt(m_eff K) on the normal and shear parts (no_tension mode); forces then grow with travel speed. Excited only by data at more than one speed.",
            scenario_knobs: "contact.dashpot = {kind: critical, beta_n: beta, beta_s: beta}",
        },
        Effect {
            name: EffectName::RollingSlip,
            symbol: "s",
            unit: "-",
            probes: [0.05, 0.15],
            valid_range: (-0.5, 0.5),
            model: "Rolling slip (skid) of the ground-driven tine hub: omega = (1 - s) V / r*, r* the effective rolling radius; s > 0 turns the hub slower than pure rolling, so the lowest tine sweeps backward through the soil more slowly (s < 0: faster).",
            scenario_knobs: "tools.0.preset.slip plus s: the hub's angular velocity scaled by (1 - s) at the same travel velocity",
        },
        Effect {
            name: EffectName::OffsetAngle,
            symbol: "theta",
            unit: "deg",
            probes: [5.0, 10.0],
            valid_range: (-30.0, 30.0),
            model: "The tool's offset angle theta to the travel direction, a roller's gang angle (field: 5 deg; the study's validation runs: 0 deg) or a blade's yaw: the tool turns about the vertical while it travels along the same direction; a lateral force appears and draft rises about as 1/cos(theta).",
            scenario_knobs: "tools.0.preset.offset_deg plus theta: a rolling tine's geometry and angular velocity rotated about z through the hub, a blade's about z through the middle of its tip; travel direction and velocity unchanged",
        },
    ]
}

/// What a data set can excite: counted on the rows the loop fits.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DataShape {
    /// Distinct depths.
    pub depths: usize,
    /// Distinct stated speeds (0 when the data state none).
    pub speeds: usize,
    /// Whether the data state the offset angle.
    pub offset_stated: bool,
    /// Whether a travelling tool's forces were measured.
    pub tool_forces: bool,
    /// Whether a cone index was measured.
    pub cone: bool,
}

impl DataShape {
    /// The shape of `conditions` with `observables` measured.
    pub fn of(conditions: &[Condition], observables: &[Observable], offset_stated: bool) -> Self {
        let count = |v: Vec<f64>| {
            let mut v = v;
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() <= 1e-12);
            v.len()
        };
        DataShape {
            depths: count(
                conditions
                    .iter()
                    .map(|c| c.depth.representative_m())
                    .collect(),
            ),
            speeds: count(conditions.iter().filter_map(|c| c.speed_m_s).collect()),
            offset_stated,
            tool_forces: observables.iter().any(|o| o.is_tool_force()),
            cone: observables.contains(&Observable::ConeIndex),
        }
    }
}

/// Whether an effect can be told from these data.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Applicability {
    /// Ranked.
    Applicable,
    /// Reported, not ranked.
    NotApplicable {
        /// Why.
        reason: String,
    },
}

impl Effect {
    /// Whether these data can excite the effect (rate dependence needs two speeds, an offset
    /// angle only where the data do not state it, ...).
    pub fn applicability(&self, shape: &DataShape) -> Applicability {
        let na = |r: &str| Applicability::NotApplicable {
            reason: r.to_string(),
        };
        match self.name {
            EffectName::ContactDamping if shape.speeds < 2 => {
                na("rate dependence needs data at more than one speed")
            }
            EffectName::DepthGradient if shape.depths < 2 => na(
                "a depth gradient needs data at more than one depth (at one depth it is a uniform change)",
            ),
            EffectName::OffsetAngle if shape.offset_stated => {
                na("the data state the offset angle (offset_deg)")
            }
            EffectName::OffsetAngle | EffectName::RollingSlip if !shape.tool_forces => na(
                "a cone has no offset angle or rolling slip: no travelling tool's forces were measured",
            ),
            _ => Applicability::Applicable,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_ranges_hold_zero_and_probes() {
        for e in catalogue() {
            assert_eq!(EffectName::parse(e.name.as_str()), Some(e.name));
            assert_eq!(e.name.effect(), e);
            let (lo, hi) = e.valid_range;
            assert!(lo <= 0.0 && 0.0 < hi);
            assert!(0.0 < e.probes[0] && e.probes[0] < e.probes[1] && e.probes[1] <= hi);
        }
        assert_eq!(catalogue().len(), EffectName::ALL.len());
    }

    #[test]
    fn effects_the_data_cannot_excite_are_not_applicable() {
        let cone = DataShape {
            depths: 6,
            speeds: 1,
            offset_stated: false,
            tool_forces: false,
            cone: true,
        };
        let na = |e: EffectName, s: &DataShape| {
            matches!(
                e.effect().applicability(s),
                Applicability::NotApplicable { .. }
            )
        };
        assert!(na(EffectName::ContactDamping, &cone));
        assert!(na(EffectName::OffsetAngle, &cone));
        assert!(na(EffectName::RollingSlip, &cone));
        assert!(!na(EffectName::DepthGradient, &cone));
        let tine = DataShape {
            speeds: 2,
            tool_forces: true,
            cone: false,
            ..cone.clone()
        };
        assert!(!na(EffectName::ContactDamping, &tine));
        assert!(!na(EffectName::OffsetAngle, &tine));
        let stated = DataShape {
            offset_stated: true,
            ..tine
        };
        assert!(na(EffectName::OffsetAngle, &stated));
    }
}
