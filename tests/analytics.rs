//! The analytical cross-checks against closed forms: Reece's wedge reduces to Rankine's
//! passive pressure on a smooth vertical wall; the failure plane returned is a minimum;
//! forces grow with depth and speed; the narrow tine's effective width, lateral failure and
//! critical depth follow their formulas; and the study's soil gives 1e2-1e3 N per tine.

use soilbin::analytics::{
    CriticalDepthRule, CriticalDepthSource, GRAVITY_M_S2, NarrowTineInput, ReeceInput,
    lateral_factors, narrow_tine, reece, speed_term_n,
};

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

fn kp(phi_deg: f64) -> f64 {
    (45f64 + 0.5 * phi_deg).to_radians().tan().powi(2)
}

fn smooth_wall(phi_deg: f64, c: f64) -> ReeceInput {
    ReeceInput {
        rake_deg: 90.0,
        phi_deg,
        delta_deg: 0.0,
        gamma_n_m3: 15_000.0,
        cohesion_pa: c,
        adhesion_pa: 0.0,
        surcharge_pa: 0.0,
        depth_m: 0.2,
        width_m: 0.5,
        speed_m_s: 0.0,
    }
}

/// The study's soil on a tine of the given rake, width, depth and speed.
fn study(rake: f64, w: f64, d: f64, v: f64) -> ReeceInput {
    ReeceInput {
        rake_deg: rake,
        phi_deg: 28.0,
        delta_deg: 0.42f64.atan().to_degrees(),
        gamma_n_m3: 1500.0 * GRAVITY_M_S2,
        cohesion_pa: 2000.0,
        adhesion_pa: 0.0,
        surcharge_pa: 0.0,
        depth_m: d,
        width_m: w,
        speed_m_s: v,
    }
}

/// F at failure-plane angle `b_deg`, from the public factors (the same formula as reece()).
fn force_at(i: &ReeceInput, b_deg: f64) -> f64 {
    match i.factors(b_deg.to_radians()) {
        Some(n) => {
            (i.static_force_per_width(&n, i.depth_m) + i.inertia_n_m3() * i.depth_m * n.n_a)
                * i.width_m
        }
        None => f64::INFINITY,
    }
}

#[test]
fn rankine_case() {
    for phi in [20.0, 28.0, 35.0] {
        let k = kp(phi);
        let r = reece(&smooth_wall(phi, 0.0)).unwrap();
        assert!(
            (r.beta_deg - (45.0 - 0.5 * phi)).abs() < 0.01,
            "phi {phi}: beta {} vs {}",
            r.beta_deg,
            45.0 - 0.5 * phi
        );
        assert!(
            rel(r.n_gamma, 0.5 * k) < 1e-6,
            "N_gamma {} vs {}",
            r.n_gamma,
            0.5 * k
        );
        assert!(
            rel(r.n_c, 2.0 * k.sqrt()) < 1e-6,
            "N_c {} vs {}",
            r.n_c,
            2.0 * k.sqrt()
        );
        assert!(rel(r.n_q, k) < 1e-6, "N_q {} vs {k}", r.n_q);
        // Passive force on a smooth vertical wall, with and without cohesion.
        let (g, d, w) = (15_000.0, 0.2, 0.5);
        assert!(rel(r.force_n, 0.5 * g * d * d * k * w) < 1e-6);
        for c in [1000.0, 8000.0] {
            let r = reece(&smooth_wall(phi, c)).unwrap();
            let exact = 0.5 * g * d * d * k * w + 2.0 * c * d * k.sqrt() * w;
            assert!(
                rel(r.force_n, exact) < 1e-6,
                "phi {phi} c {c}: {} vs {exact}",
                r.force_n
            );
            assert!((r.beta_deg - (45.0 - 0.5 * phi)).abs() < 0.01);
            // A vertical smooth wall: all horizontal.
            assert!(rel(r.draft_n, exact) < 1e-6);
            assert!(r.vertical_n.abs() < 1e-9 * exact);
        }
    }
}

#[test]
fn returned_beta_is_a_minimum() {
    for rake in [20.0, 45.0, 60.0, 90.0, 110.0] {
        for phi in [20.0, 35.0] {
            for delta in [0.0, 20.0] {
                for c in [0.0, 5000.0] {
                    for v in [0.0, 4.0] {
                        let i = ReeceInput {
                            rake_deg: rake,
                            phi_deg: phi,
                            delta_deg: delta,
                            cohesion_pa: c,
                            adhesion_pa: 0.3 * c,
                            speed_m_s: v,
                            ..ReeceInput::default()
                        };
                        let r = reece(&i).unwrap();
                        let f0 = force_at(&i, r.beta_deg);
                        assert!(rel(f0, r.force_n) < 1e-12);
                        for db in [-0.5, 0.5, -0.05, 0.05, -5.0, 5.0] {
                            let f = force_at(&i, r.beta_deg + db);
                            assert!(
                                f >= f0,
                                "rake {rake} phi {phi} delta {delta} c {c} v {v}: \
                                 F(beta {db:+}) = {f} < F(beta) = {f0}"
                            );
                        }
                        assert!(r.beta_deg > 0.0 && r.beta_deg < 90.0);
                        let ad = (rake + delta).to_radians();
                        assert!(rel(r.draft_n, r.force_n * ad.sin()) < 1e-12);
                        assert!((r.vertical_n - r.force_n * ad.cos()).abs() < 1e-9 * r.force_n);
                        let s = speed_term_n(i.gamma_n_m3, v, r.n_a, i.depth_m, i.width_m);
                        assert!((r.speed_term_n - s).abs() <= 1e-12 * r.force_n);
                        assert!(rel(r.force_n, r.static_force_n + r.speed_term_n) < 1e-12);
                    }
                }
            }
        }
    }
}

#[test]
fn forces_grow_with_depth_and_speed() {
    for rake in [45.0, 90.0] {
        let mut last = (0.0, 0.0, 0.0);
        for k in 1..=20 {
            let d = 0.02 * k as f64;
            let i = study(rake, 0.05, d, 0.4);
            let r = reece(&i).unwrap();
            let n = narrow_tine(&NarrowTineInput {
                wedge: i.clone(),
                ..NarrowTineInput::default()
            })
            .unwrap();
            let e = narrow_tine(&NarrowTineInput {
                wedge: i,
                critical_depth_rule: CriticalDepthRule::EqualRate,
                ..NarrowTineInput::default()
            })
            .unwrap();
            assert!(r.draft_n > last.0, "reece draft not increasing at {d}");
            assert!(n.draft_n > last.1, "narrow draft not increasing at {d}");
            assert!(
                e.draft_n > last.2,
                "narrow (equal rate) draft not increasing at {d}"
            );
            last = (r.draft_n, n.draft_n, e.draft_n);
        }
        let mut last = (0.0, 0.0);
        for k in 0..=20 {
            let v = 0.25 * k as f64;
            let i = study(rake, 0.05, 0.15, v);
            let r = reece(&i).unwrap();
            let n = narrow_tine(&NarrowTineInput {
                wedge: i,
                ..NarrowTineInput::default()
            })
            .unwrap();
            if k > 0 {
                assert!(r.draft_n > last.0, "reece draft not increasing at {v} m/s");
                assert!(n.draft_n > last.1, "narrow draft not increasing at {v} m/s");
            } else {
                assert_eq!(r.speed_term_n, 0.0);
                assert_eq!(n.speed_term_n, 0.0);
            }
            last = (r.draft_n, n.draft_n);
        }
    }
}

#[test]
fn narrow_tine_follows_its_formulas() {
    // Prandtl's factors at phi = 30 deg: N_q = 18.40, N_c = 30.14 (textbook values).
    let (nq, nc) = lateral_factors(30f64.to_radians());
    assert!(
        rel(nq, 18.401) < 1e-3 && rel(nc, 30.140) < 1e-3,
        "{nq} {nc}"
    );
    let (nq0, nc0) = lateral_factors(0.0);
    assert!(nq0 == 1.0 && rel(nc0, std::f64::consts::PI + 2.0) < 1e-15);

    // A set critical depth: crescent to 0.1 m, lateral below.
    let i = study(70.0, 0.05, 0.2, 1.0);
    let n = narrow_tine(&NarrowTineInput {
        wedge: i.clone(),
        critical_depth_m: Some(0.1),
        ..NarrowTineInput::default()
    })
    .unwrap();
    assert_eq!(n.critical_depth_source, CriticalDepthSource::Set);
    assert_eq!(n.crescent_depth_m, 0.1);
    let (d, dc, w) = (0.2, 0.1, 0.05);
    let b = n.beta_deg.to_radians();
    let m = 1.0 / 70f64.to_radians().tan() + 1.0 / b.tan();
    assert!(rel(n.m, m) < 1e-12);
    assert!(rel(n.rupture_distance_m, m * dc) < 1e-12);
    assert!(rel(n.effective_width_m, w + dc * (m - (m - 1.0) / 3.0)) < 1e-12);
    let (nq, nc) = lateral_factors(28f64.to_radians());
    let lateral = w * (0.5 * i.gamma_n_m3 * nq * (d * d - dc * dc) + 2000.0 * nc * (d - dc));
    assert!(rel(n.lateral_draft_n, lateral) < 1e-12);
    let f = n.factors;
    let crescent = (i.gamma_n_m3 * dc * dc * f.n_gamma + 2000.0 * dc * f.n_c) * n.effective_width_m
        + i.gamma_n_m3 / GRAVITY_M_S2 * f.n_a * dc * (w + 0.6 * dc);
    assert!(rel(n.crescent_force_n, crescent) < 1e-12);
    let ad = (70.0 + i.delta_deg).to_radians();
    assert!(rel(n.draft_n, crescent * ad.sin() + lateral) < 1e-12);
    assert!(rel(n.vertical_n, crescent * ad.cos()) < 1e-12);

    // Continuity across the critical depth.
    let at = |depth: f64| {
        narrow_tine(&NarrowTineInput {
            wedge: study(70.0, 0.05, depth, 0.0),
            critical_depth_m: Some(0.1),
            ..NarrowTineInput::default()
        })
        .unwrap()
        .draft_n
    };
    assert!(rel(at(0.1 - 1e-7), at(0.1 + 1e-7)) < 1e-4);

    // The default rule: six tine widths.
    let n = narrow_tine(&NarrowTineInput {
        wedge: study(90.0, 0.04, 0.3, 0.0),
        ..NarrowTineInput::default()
    })
    .unwrap();
    assert_eq!(n.critical_depth_source, CriticalDepthSource::AspectRatio);
    assert!(rel(n.critical_depth_m.unwrap(), 0.24) < 1e-12);
    assert!(rel(n.crescent_depth_m, 0.24) < 1e-12);

    // The equal-rate rule: at d_c the crescent's draft grows as fast as lateral failure
    // costs per unit depth (checked by a finite difference of a crescent-only tine).
    for (rake, w) in [(90.0, 0.05), (60.0, 0.05), (90.0, 0.02)] {
        let n = narrow_tine(&NarrowTineInput {
            wedge: study(rake, w, 0.3, 0.0),
            critical_depth_rule: CriticalDepthRule::EqualRate,
            ..NarrowTineInput::default()
        })
        .unwrap();
        assert_eq!(n.critical_depth_source, CriticalDepthSource::EqualRate);
        let dc = n.critical_depth_m.unwrap();
        let crescent_only = |depth: f64| {
            narrow_tine(&NarrowTineInput {
                wedge: study(rake, w, depth, 0.0),
                critical_depth_m: Some(100.0),
                ..NarrowTineInput::default()
            })
            .unwrap()
            .draft_n
        };
        let h = 1e-5;
        let rate = (crescent_only(dc + h) - crescent_only(dc - h)) / (2.0 * h);
        let gamma = 1500.0 * GRAVITY_M_S2;
        let lateral_rate = w * (gamma * dc * nq + 2000.0 * nc);
        assert!(
            rel(rate, lateral_rate) < 1e-4,
            "rake {rake} w {w}: d_c {dc}: crescent rate {rate} vs lateral {lateral_rate}"
        );
        assert!(n.draft_n > 0.0 && n.lateral_draft_n > 0.0);
    }
}

#[test]
fn validation_names_fields() {
    let e = reece(&ReeceInput {
        phi_deg: 70.0,
        ..ReeceInput::default()
    })
    .unwrap_err();
    assert_eq!(e.field, "phi_deg");
    let e = NarrowTineInput {
        critical_depth_m: Some(-1.0),
        ..NarrowTineInput::default()
    }
    .validate("analytic")
    .unwrap_err();
    assert_eq!(e.field, "analytic.critical_depth_m");
    let e = NarrowTineInput {
        wedge: ReeceInput {
            depth_m: f64::NAN,
            ..ReeceInput::default()
        },
        ..NarrowTineInput::default()
    }
    .validate("a")
    .unwrap_err();
    assert_eq!(e.field, "a.wedge.depth_m");
    let i: ReeceInput = serde_json::from_str(r#"{"depth_m": 0.1}"#).unwrap();
    assert_eq!(i.depth_m, 0.1);
    assert_eq!(i.phi_deg, 28.0);
    assert!(serde_json::from_str::<ReeceInput>(r#"{"depth": 0.1}"#).is_err());
}

/// The AerWay tine is radial, so it is vertical (rake 90 deg) at the bottom of its path.
const AERWAY_RAKE_DEG: f64 = 90.0;

#[test]
fn study_soil_gives_the_order_of_magnitude() {
    eprintln!(
        "study soil (c 2 kPa, phi 28 deg, tan delta 0.42, 1500 kg/m^3), 50 mm tine, \
         rake {AERWAY_RAKE_DEG} deg; vertical positive downward (negative: the soil lifts the tine)"
    );
    eprintln!(
        "{:>7} {:>5} {:>9} | {:>7} {:>7} {:>9} {:>9} | {:>7} {:>9} {:>9}",
        "depth_m",
        "v_m_s",
        "reece_2d",
        "d_c_6w",
        "w_eff",
        "draft",
        "vertical",
        "d_c_eq",
        "lateral",
        "draft"
    );
    for v in [0.4, 1.3] {
        for k in 0..6 {
            let d = 0.075 + 0.025 * k as f64;
            let i = study(AERWAY_RAKE_DEG, 0.05, d, v);
            let r = reece(&i).unwrap();
            let n = narrow_tine(&NarrowTineInput {
                wedge: i.clone(),
                ..NarrowTineInput::default()
            })
            .unwrap();
            let e = narrow_tine(&NarrowTineInput {
                wedge: i,
                critical_depth_rule: CriticalDepthRule::EqualRate,
                ..NarrowTineInput::default()
            })
            .unwrap();
            eprintln!(
                "{d:>7.3} {v:>5.2} {:>9.1} | {:>7.3} {:>7.3} {:>9.1} {:>9.1} | \
                 {:>7.3} {:>9.1} {:>9.1}",
                r.draft_n,
                n.critical_depth_m.unwrap_or(f64::NAN),
                n.effective_width_m,
                n.draft_n,
                n.vertical_n,
                e.critical_depth_m.unwrap_or(f64::NAN),
                e.lateral_draft_n,
                e.draft_n,
            );
            // The order of magnitude 1e2-1e3 N (up to 3e3 N at the deepest, fastest point).
            for (rule, x) in [("6w", n.draft_n), ("equal rate", e.draft_n)] {
                assert!(
                    (100.0..=3000.0).contains(&x),
                    "depth {d} speed {v} ({rule}): narrow-tine draft {x} N is outside 1e2-3e3 N"
                );
            }
            assert!(n.draft_n > r.draft_n, "the crescent adds to the 2-D wedge");
            assert!(
                e.draft_n <= n.draft_n * (1.0 + 1e-12),
                "lateral failure is cheaper"
            );
        }
    }
}
