//! The sanity report that goes with every run: ratios a DEM user checks, with warnings.

use crate::engine::World;
use crate::engine::contact::series;
use crate::engine::{Dashpot, DashpotMode, DashpotRule};
use serde_json::{Value, json};

/// Ratios and warnings for a world (at the end of its run).
pub fn sanity(world: &World, moving_tool: bool) -> Value {
    let mut warnings: Vec<String> = Vec::new();
    let info = &world.dt_info;
    let b = &world.balls;
    // Shortest contact: pi sqrt(m_eff / K) over the lightest pair with the stiffest springs.
    let mut m_min = f64::INFINITY;
    let mut k_max: f64 = 0.0;
    for m in &b.mat {
        m_min = m_min.min(m.mass);
        k_max = k_max.max(m.kn);
    }
    let contact_time = std::f64::consts::PI * (0.5 * m_min / series(k_max, k_max)).sqrt();
    let steps_per_contact = contact_time / info.dt;
    if steps_per_contact < 10.0 {
        warnings.push(format!(
            "only {steps_per_contact:.1} steps per shortest contact (want >= 10)"
        ));
    }
    let (mut sum, mut max, mut count) = (0.0f64, 0.0f64, 0usize);
    for r in super::overlap_ratios(world) {
        sum += r;
        max = max.max(r);
        count += 1;
    }
    let mean = if count > 0 { sum / count as f64 } else { 0.0 };
    if max > 0.05 {
        warnings.push(format!(
            "largest overlap is {:.1}% of a radius (warn above 5%)",
            100.0 * max
        ));
    }
    let mut bond_ratio = Value::Null;
    let mut break_stretch = Value::Null;
    if let Some(bd) = world.bonds.first() {
        let kb = bd.props.kn * bd.area();
        let kc = series(b.mat[bd.i as usize].kn, b.mat[bd.j as usize].kn);
        bond_ratio = json!(kb / kc);
        if bd.props.kn > 0.0 {
            let stretch = bd.props.tensile / bd.props.kn;
            break_stretch = json!(stretch / b.radius[bd.i as usize]);
            if kb / kc < 1e-3 {
                warnings.push(format!(
                    "bond springs are {:.1e} times the contact's: the bonds carry almost nothing \
                     (kn_bar is read per unit area, Pa/m)",
                    kb / kc
                ));
            }
        }
    }
    if info.fixed && info.dt > info.critical_dt {
        warnings.push(format!(
            "the fixed dt {:.3e} s exceeds the critical estimate {:.3e} s",
            info.dt, info.critical_dt
        ));
    }
    // physics.md: in `full` mode a normal dashpot at or past critical holds the balls
    // together (the total normal force turns tensile before they part).
    let law = &world.params.law;
    if law.mode == DashpotMode::Full {
        let beta_n = match law.dashpot {
            Dashpot::Critical { beta_n, .. } => Some(beta_n),
            // An absolute coefficient: its normal ratio on the lightest, softest pair,
            // c_n / (2 sqrt(m_eff K^n)) (the time step's `beta_max` mixes in the shear one).
            Dashpot::Absolute { cn, .. } => {
                let k_min = b.mat.iter().map(|m| m.kn).fold(f64::INFINITY, f64::min);
                Some(cn / (2.0 * (0.5 * m_min * series(k_min, k_min)).sqrt()))
            }
            Dashpot::None => None,
        };
        if let Some(beta) = beta_n.filter(|&b| b >= 1.0) {
            warnings.push(format!(
                "normal dashpot at beta = {beta:.3} (critical or above) in `full` mode: the \
                 dashpot pulls the balls together as they part, so a contact never separates \
                 (use `no_tension` or beta < 1)"
            ));
        }
    }
    if moving_tool && world.params.local_damping > 0.0 {
        warnings.push(format!(
            "local damping {} is on with a moving tool: it biases dynamic, speed-dependent forces",
            world.params.local_damping
        ));
    }
    json!({
        "dt_s": info.dt,
        "dt_auto_s": info.auto_dt,
        "dt_critical_s": info.critical_dt,
        "dt_term": info.term.as_str(),
        "dt_fixed": info.fixed,
        "dashpot_factor": info.dashpot_factor,
        "dashpot_beta_max": info.beta_max,
        "dashpot_beta_n_max": info.beta_n_max,
        "dashpot_beta_s_max": info.beta_s_max,
        "dt_dashpot_factor_rule": match info.rule {
            DashpotRule::Largest => "largest",
            DashpotRule::PerTerm => "per_term",
        },
        "balls": b.len(),
        "steps_per_shortest_contact": steps_per_contact,
        "overlap_over_radius_mean": mean,
        "overlap_over_radius_max": max,
        "bond_to_contact_stiffness_ratio": bond_ratio,
        "bond_breaking_stretch_over_radius": break_stretch,
        "local_damping": world.params.local_damping,
        "neighbour_builds": world.rebuilds,
        "tool_candidate_builds": world.tool_rebuilds,
        "active_zone": world.active_zone().map(|z| json!({
            "ahead_m": z.ahead,
            "balls_held_at_end": z.held(b.len()),
        })),
        "warnings": warnings,
    })
}
