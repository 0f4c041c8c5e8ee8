//! Contact bonds (point bonds with strengths in newtons) and the time-step rule.

use glam::DVec3;
use soilbin::engine::*;

const R: f64 = 0.01;
const KN: f64 = 2e4;

fn pair_world(gap: f64) -> World {
    let params = SimParams {
        gravity: DVec3::ZERO,
        time_step: TimeStep::Fixed(1e-5),
        ..SimParams::default()
    };
    let a = BallSpec::new(DVec3::ZERO, R, 2650.0, KN, KN, 0.5);
    let b = BallSpec::new(DVec3::new(2.0 * R + gap, 0.0, 0.0), R, 2650.0, KN, KN, 0.5);
    World::new(params, &[a, b], vec![], None).unwrap()
}

/// Pull ball 1 away from ball 0 at `v` (ball 0 held), until the bond breaks; returns the
/// largest tension the pair carried (read from ball 0's force) and the break.
/// With `bond` = Some((kn_bar, ks_bar)) [Pa/m], one unbreakable parallel bond of radius
/// multiplier `radius_mult` between the pair's two balls.
fn bond_the_pair(w: &mut World, bond: Option<(f64, f64)>, radius_mult: f64) {
    if let Some((kn_bar, ks_bar)) = bond {
        w.install_parallel_bonds(1e-4, |_| BondProps {
            kn: kn_bar,
            ks: ks_bar,
            tensile: 1e12,
            shear: 1e12,
            radius_mult,
        });
        assert_eq!(w.bonds.len(), 1);
    }
}

fn pull(w: &mut World, v: DVec3) -> (f64, BondBreak) {
    let mut peak: f64 = 0.0;
    for _ in 0..200_000 {
        let (m0, m1) = (w.balls.mat[0].mass, w.balls.mat[1].mass);
        let h = 0.5 * w.dt_info.dt;
        // Prescribe the motion: the first half-kick lands exactly on the wanted velocity.
        w.balls.vel[0] = -w.balls.force[0] * (h / m0);
        w.balls.vel[1] = v - w.balls.force[1] * (h / m1);
        w.balls.omega[0] = DVec3::ZERO;
        w.balls.omega[1] = DVec3::ZERO;
        w.step().unwrap();
        peak = peak.max(w.balls.force[0].length());
        if let Some(b) = w.breaks.first() {
            return (peak, *b);
        }
    }
    panic!("the contact bond never broke");
}

#[test]
fn contact_bond_holds_tension_until_its_tensile_strength() {
    let mut w = pair_world(0.0);
    let strength = 0.5; // N
    w.install_contact_bonds(
        1e-6,
        ContactBondProps {
            tensile_n: strength,
            shear_n: 1e3,
        },
    );
    assert_eq!(w.bonds.len(), 1);
    // 0.5 N at K = 1e4 N/m is a 50 um stretch, reached in 1000 steps of 0.05 um.
    let (peak, brk) = pull(&mut w, DVec3::new(5e-3, 0.0, 0.0));
    assert_eq!(brk.mode, BreakMode::Tension);
    // Tolerance 0.5%: one step of stretch is 5e-8 m, 5e-4 N of 0.5 N (0.1%).
    assert!(
        (peak - strength).abs() <= 5e-3 * strength,
        "peak tension {peak} vs {strength}"
    );
    // Once broken the balls separate freely: no force at all while apart.
    for _ in 0..100 {
        w.step().unwrap();
    }
    assert_eq!(w.balls.force[0], DVec3::ZERO);
}

#[test]
fn contact_bond_breaks_in_shear_at_its_shear_strength() {
    let mut w = pair_world(-1e-5); // touching with a small overlap
    let strength = 0.3;
    w.install_contact_bonds(
        1e-6,
        ContactBondProps {
            tensile_n: 1e3,
            shear_n: strength,
        },
    );
    let (peak, brk) = pull(&mut w, DVec3::new(0.0, 5e-3, 0.0));
    assert_eq!(brk.mode, BreakMode::Shear);
    // The normal force K U = 0.1 N adds to |F| at the shear break: compare the tangential part.
    let normal = 0.5 * KN * 1e-5;
    let tangential = (peak * peak - normal * normal).max(0.0).sqrt();
    assert!(
        (tangential - strength).abs() <= 5e-3 * strength,
        "shear at break {tangential} vs {strength}"
    );
}

#[test]
fn a_fixed_step_above_the_critical_estimate_is_reported() {
    // Two touching balls: critical sqrt(I / k_r) with k_r = K_s R^2.
    let mut w = pair_world(-1e-5);
    w.params.time_step = TimeStep::Fixed(1.0);
    w.prime();
    let info = w.dt_info;
    assert!(info.fixed && info.dt == 1.0);
    let m = w.balls.mat[0].mass;
    let kt = 0.5 * KN; // one contact, series stiffness
    let t_trans = (m / kt).sqrt();
    let t_rot = (0.4 * m * R * R / (0.5 * KN * R * R)).sqrt();
    let want = t_trans.min(t_rot);
    assert!(
        (info.critical_dt - want).abs() <= 1e-12 * want,
        "{} vs {want}",
        info.critical_dt
    );
    assert_eq!(info.term.as_str(), "rotation");
    assert!(
        info.dt > info.critical_dt,
        "the check must see the step as too large"
    );
}

#[test]
fn auto_step_includes_the_dashpot_factor() {
    let mut w = pair_world(-1e-5);
    w.params.law.dashpot = Dashpot::Critical {
        beta_n: 1.0,
        beta_s: 0.0,
    };
    w.params.time_step = TimeStep::auto(0.8);
    w.prime();
    let f = 2f64.sqrt() - 1.0; // sqrt(1 + beta^2) - beta at beta = 1
    assert!((w.dt_info.dashpot_factor - f).abs() < 1e-15);
    let m = w.balls.mat[0].mass;
    let t_rot = (0.4 * m * R * R / (0.5 * KN * R * R)).sqrt();
    let want = 0.8 * f * t_rot;
    assert!((w.dt_info.dt - want).abs() <= 1e-12 * want);
}

/// The per-term rule (`run.time_step.dashpot_factor = per_term`): f(beta_n) on the translation
/// sqrt(m / k_t), f(sqrt(3.5) beta_s) on the rotation sqrt(I / k_r) with the bonds' shear
/// springs on their lever, ks_bar A R^2, added to k_r; f(beta) = sqrt(1 + beta^2) - beta.
/// Two touching balls (one contact, K^n = K^s = KN / 2), to 1e-12 against those closed forms,
/// with the term and the factor that set the step, and the default rule beside it
/// (f(max(beta_n, beta_s)) on sqrt(m / k_t) and sqrt(I / k_r) without the lever term):
/// 1. beta_n 1, beta_s 0: the rotation, which the default scales by f(1) = 0.414, is unscaled;
///    the translation f(1) sqrt(m / k_t) sets the step, 1 / sqrt(0.4) = 1.58 times the
///    default's;
/// 2. beta_n 0.2, beta_s 0.5: the swing of a ball on its contact is damped at sqrt(3.5) 0.5 =
///    0.94 of critical, so the rotation's factor is f(0.94) = 0.43, not the default's
///    f(0.5) = 0.62: a shorter step than the default's;
/// 3. bonded with R_bar = R / 2, kn_bar 100 Pa/m and ks_bar 1e10 Pa/m, beta_n 1, beta_s 0:
///    ks_bar A R^2 is 8 times the bond's twisting ks_bar J, and it is the rotation on the
///    bond's shear springs, unscaled, that sets the step.
#[test]
fn the_per_term_rule_gives_each_step_term_its_own_dashpot_factor() {
    use std::f64::consts::PI;
    let f = |b: f64| (1.0 + b * b).sqrt() - b;
    let (k, rb) = (0.5 * KN, 0.5 * R);
    let (a, i_bar) = (PI * rb * rb, 0.25 * PI * rb.powi(4));
    let g = 3.5f64.sqrt();
    // (beta_n, beta_s, bond (kn_bar, ks_bar), k_t, k_r without and with the lever term,
    // the per-term rule's term and factor)
    let cases = [
        (
            1.0,
            0.0,
            None,
            k,
            k * R * R,
            k * R * R,
            "translation",
            f(1.0),
        ),
        (
            0.2,
            0.5,
            None,
            k,
            k * R * R,
            k * R * R,
            "rotation",
            f(g * 0.5),
        ),
        (
            1.0,
            0.0,
            Some((100.0, 1e10)),
            k + 100.0 * a,
            k * R * R + 100.0 * i_bar + 1e10 * 2.0 * i_bar,
            k * R * R + 100.0 * i_bar + 1e10 * 2.0 * i_bar + 1e10 * a * R * R,
            "rotation",
            1.0,
        ),
    ];
    for (case, (beta_n, beta_s, bond, kt, kr, kr_lever, term, factor)) in
        cases.into_iter().enumerate()
    {
        let world = |rule: DashpotRule| {
            let mut w = pair_world(-1e-5);
            w.params.law.dashpot = Dashpot::Critical { beta_n, beta_s };
            w.params.time_step = TimeStep::Auto { safety: 0.8, rule };
            bond_the_pair(&mut w, bond, 0.5);
            w.prime();
            w.dt_info
        };
        let per = world(DashpotRule::PerTerm);
        let largest = world(DashpotRule::Largest);
        let m = pair_world(0.0).balls.mat[0].mass;
        let inertia = 0.4 * m * R * R;
        let want = (f(beta_n) * (m / kt).sqrt()).min(f(g * beta_s) * (inertia / kr_lever).sqrt());
        assert!(
            (per.critical_dt - want).abs() <= 1e-12 * want,
            "case {}: per-term critical step {} s, closed form {want} s",
            case + 1,
            per.critical_dt
        );
        assert!((per.dt - 0.8 * want).abs() <= 1e-12 * want);
        assert_eq!(per.term.as_str(), term, "case {}", case + 1);
        assert!(
            (per.dashpot_factor - factor).abs() < 1e-15,
            "case {}",
            case + 1
        );
        assert_eq!((per.beta_n_max, per.beta_s_max), (beta_n, beta_s));
        let want_l = f(beta_n.max(beta_s)) * (m / kt).sqrt().min((inertia / kr).sqrt());
        assert!(
            (largest.critical_dt - want_l).abs() <= 1e-12 * want_l,
            "case {}: default critical step {} s, closed form {want_l} s",
            case + 1,
            largest.critical_dt
        );
        if case == 0 {
            assert!((per.dt / largest.dt - 1.0 / 0.4f64.sqrt()).abs() < 1e-12);
        }
    }
}

/// The automatic step counts a ball's bonds and its rolling spring beside its contacts
/// (physics.md: k_t = sum K^n + kn_bar A, k_r = sum K^s l^2 + kn_bar I + ks_bar J + the
/// rolling stiffness K^s R_e^2, with the engine's lever l taken as the radius R, which can
/// only shorten the step): two touching balls, bonded with R_bar = R at two settings and
/// unbonded with rolling resistance at a third; the critical estimate
/// min(sqrt(m / k_t), sqrt(I / k_r)) and the term that set it, to 1e-12.
#[test]
fn the_automatic_step_counts_the_bond_and_rolling_stiffness() {
    use std::f64::consts::PI;
    let (a, i_bar, j_bar) = (PI * R * R, 0.25 * PI * R.powi(4), 0.5 * PI * R.powi(4));
    let (kn, ks) = (0.5 * KN, 0.5 * KN); // one contact, series springs
    // (bond kn_bar, ks_bar [Pa/m] or none, rolling mu, expected k_t, k_r, term)
    let cases = [
        (
            Some((1e8, 5e7)),
            0.0,
            kn + 1e8 * a,
            ks * R * R + 1e8 * i_bar + 5e7 * j_bar,
            "rotation",
        ),
        (
            Some((1e9, 0.0)),
            0.0,
            kn + 1e9 * a,
            ks * R * R + 1e9 * i_bar,
            "translation",
        ),
        (
            None,
            0.1,
            kn,
            ks * R * R + ks * (0.5 * R).powi(2),
            "rotation",
        ),
    ];
    for (case, (bond, rolling_mu, kt, kr, term)) in cases.into_iter().enumerate() {
        let mut w = pair_world(-1e-5);
        w.params.time_step = TimeStep::auto(0.8);
        w.params.law.rolling_mu = rolling_mu;
        bond_the_pair(&mut w, bond, 1.0);
        w.prime();
        let m = w.balls.mat[0].mass;
        let (t_trans, t_rot) = ((m / kt).sqrt(), (0.4 * m * R * R / kr).sqrt());
        let want = t_trans.min(t_rot);
        let info = w.dt_info;
        assert!(
            (info.critical_dt - want).abs() <= 1e-12 * want,
            "case {case}: critical step {} s where the stiffness sums give {want} s",
            info.critical_dt
        );
        assert_eq!(info.term.as_str(), term, "case {case}");
        assert!((info.dt - 0.8 * want).abs() <= 1e-12 * want, "case {case}");
    }
}

/// The override is checked where a user reads it: the run's sanity report warns of a fixed
/// step above the critical estimate, and says nothing of one below it.
#[test]
fn the_sanity_report_warns_of_a_fixed_step_above_the_critical_estimate_only() {
    let warned = |dt: f64| {
        let mut w = pair_world(-1e-5);
        w.params.time_step = TimeStep::Fixed(dt);
        w.prime();
        let crit = w.dt_info.critical_dt;
        let s = soilbin::runner::sanity::sanity(&w, false);
        let hit = s["warnings"].as_array().unwrap().iter().any(|m| {
            m.as_str()
                .unwrap()
                .contains("exceeds the critical estimate")
        });
        (hit, crit)
    };
    let (_, crit) = warned(1e-6);
    assert!(warned(1.5 * crit).0, "no warning at 1.5 x critical");
    assert!(!warned(0.5 * crit).0, "a warning at 0.5 x critical");
}

/// Bonds are installed between pairs whose gap is within the tolerance, and only those:
/// a pair 0.9 tolerances apart gets one, a pair 1.1 tolerances apart none, an overlapping
/// pair one.
#[test]
fn bonds_are_installed_within_the_gap_tolerance_and_not_beyond() {
    let tol = 1e-4;
    for (gap, want) in [(0.9 * tol, 1), (1.1 * tol, 0), (-0.5 * tol, 1)] {
        let mut w = pair_world(gap);
        w.install_parallel_bonds(tol, |_| BondProps {
            kn: 1e6,
            ks: 1e6,
            tensile: 1e12,
            shear: 1e12,
            radius_mult: 0.5,
        });
        assert_eq!(w.bonds.len(), want, "gap {gap:e} m, tolerance {tol:e} m");
    }
}

/// An unstable run stops with a reason on each of its tests: a NaN velocity (the drift
/// turns the position NaN), a NaN spin, and a speed past the limit; the world reports the
/// step it stopped at.
#[test]
fn a_nan_or_runaway_ball_stops_the_run_with_its_reason() {
    let stop = |set: &dyn Fn(&mut World)| {
        let mut w = pair_world(1e-3);
        w.prime();
        w.step().unwrap();
        set(&mut w);
        let e = w.step().expect_err("the run went on");
        (e.reason, e.step)
    };
    let (why, step) = stop(&|w| w.balls.vel[1].x = f64::NAN);
    assert!(why.contains("position became NaN"), "{why}");
    assert_eq!(step, 1, "a NaN drift is reported at the step before it");
    let (why, _) = stop(&|w| w.balls.omega[0].y = f64::NAN);
    assert!(why.contains("velocity became NaN"), "{why}");
    let (why, _) = stop(&|w| w.balls.vel[0].x = 2.0 * w.params.max_speed);
    assert!(why.contains("runaway kinetic energy"), "{why}");
}

/// The sanity report's ratios against their closed forms on two touching balls (radius R,
/// stiffness KN, one contact of series stiffness KN / 2), with the warnings on each side of
/// their thresholds:
/// - steps per shortest contact, pi sqrt(m_eff / K) / dt with m_eff = m / 2: 8 warns (want
///   >= 10), 20 does not;
/// - overlap over radius (mean and largest): 3% passes, 8% warns (above 5%);
/// - bond-to-contact stiffness ratio kn_bar pi R_bar^2 / K and breaking stretch over radius
///   sigma_bar / kn_bar / R, with the warning that the bonds carry almost nothing below 1e-3;
/// - local damping with a moving tool warned of, without one not.
///
/// Tolerance 1e-12 relative (the same arithmetic).
#[test]
fn the_sanity_report_ratios_match_their_closed_forms_and_warn_at_their_thresholds() {
    use soilbin::runner::sanity::sanity;
    let warns = |s: &serde_json::Value, what: &str| {
        s["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m.as_str().unwrap().contains(what))
    };
    let close = |a: f64, b: f64, what: &str| {
        assert!((a - b).abs() <= 1e-12 * b.abs(), "{what}: {a} against {b}");
    };
    // Steps per shortest contact.
    for (steps, warned) in [(8.0, true), (20.0, false)] {
        let mut w = pair_world(-1e-5);
        let m = w.balls.mat[0].mass;
        let t_c = std::f64::consts::PI * (0.5 * m / (0.5 * KN)).sqrt();
        w.params.time_step = TimeStep::Fixed(t_c / steps);
        w.prime();
        let s = sanity(&w, false);
        close(
            s["steps_per_shortest_contact"].as_f64().unwrap(),
            steps,
            "steps per contact",
        );
        assert_eq!(
            warns(&s, "steps per shortest contact"),
            warned,
            "{steps} steps"
        );
    }
    // Overlap over radius.
    for (ratio, warned) in [(0.03, false), (0.08, true)] {
        let mut w = pair_world(-ratio * R);
        w.prime();
        let s = sanity(&w, false);
        close(
            s["overlap_over_radius_max"].as_f64().unwrap(),
            ratio,
            "largest overlap",
        );
        close(
            s["overlap_over_radius_mean"].as_f64().unwrap(),
            ratio,
            "mean overlap",
        );
        assert_eq!(warns(&s, "largest overlap"), warned, "overlap {ratio}");
    }
    // Bonds: ratio and stretch.
    for (kn_bar, warned) in [(1e3, true), (1e9, false)] {
        let mut w = pair_world(-1e-5);
        let (tensile, mult) = (4e3, 0.5);
        w.install_parallel_bonds(1e-4, |_| BondProps {
            kn: kn_bar,
            ks: kn_bar,
            tensile,
            shear: tensile,
            radius_mult: mult,
        });
        w.prime();
        let s = sanity(&w, false);
        let rb = mult * R;
        close(
            s["bond_to_contact_stiffness_ratio"].as_f64().unwrap(),
            kn_bar * std::f64::consts::PI * rb * rb / (0.5 * KN),
            "bond-to-contact stiffness",
        );
        close(
            s["bond_breaking_stretch_over_radius"].as_f64().unwrap(),
            tensile / kn_bar / R,
            "breaking stretch",
        );
        assert_eq!(
            warns(&s, "bonds carry almost nothing"),
            warned,
            "kn_bar {kn_bar}"
        );
    }
    // Local damping with a moving tool.
    let mut w = pair_world(-1e-5);
    w.params.local_damping = 0.7;
    w.prime();
    assert!(warns(
        &sanity(&w, true),
        "local damping 0.7 is on with a moving tool"
    ));
    assert!(!warns(&sanity(&w, false), "local damping"));
}
