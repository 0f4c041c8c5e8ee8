//! The soil tests of issue 3 (scenario 8): the DEM soil's own strength from a direct shear box
//! (c and phi by a Mohr-Coulomb fit) and its angle of repose, on small samples.
//!
//! Ranges relied on, and why they are bands rather than points:
//! - Direct shear of cohesionless spheres with mu = 0.5: peak friction angle about 20-30 deg
//!   (the band issue 3 names; DEM studies of spheres with interparticle friction 0.5 report
//!   critical-state angles of about 21-25 deg, e.g. the quasi-static simple-shear friction of
//!   Chialvo, Sun & Sundaresan 2012, Phys. Rev. E 85:021305, and Huang et al. 2014, Int. J.
//!   Numer. Anal. Meth. Geomech. 38:1276, with peaks a few degrees above for denser
//!   packings). Tolerance: the band itself, [20, 30] deg, for a 1,200-ball sample whose
//!   seed-to-seed scatter is about 1-2 deg; cohesion within 300 Pa of 0 (the intercept
//!   scatter of the fit over 1-4.5 kPa: 300 Pa is 2 deg of friction at the largest stress).
//! - Angle of repose of mu = 0.5 spheres without rolling resistance: about 20-26 deg, and
//!   higher with rolling resistance (Zhou, Xu, Yu & Zulli 2001, Phys. Rev. E 64:021301, and
//!   Zhou et al. 2002, Powder Technol. 125:45: the angle rises with both sliding and rolling
//!   friction; the lifted-cylinder heap of the PFC rolling-resistance verification example
//!   does the same). Tolerance: 2 deg either side, [18, 28] deg, for a heap about five balls
//!   high.
//!
//! Each test prints its measurements and wall time. The samples are shared through
//! `OnceLock`s so that one packing serves the cohesionless, rolling and bonded runs (only the
//! contact law differs between them, so their differences are the law's, not the packing's).

use soilbin::engine::{BondProps, ContactLaw, Dashpot, DashpotMode};
use soilbin::study::soil_tests::*;
use std::sync::OnceLock;
use std::time::Instant;

/// The shear soil: radii uniform in 1.6-2.4 mm, 2650 kg/m^3, kn = ks = 5e3 N/m (overlap about
/// 1% of a radius at 4 kPa), mu 0.5, critical dashpots of ratio 0.2, no rolling resistance
/// unless given.
fn shear_soil(rolling_mu: f64) -> SoilSpec {
    let mut s = SoilSpec::cohesionless(1.6e-3, 2.4e-3, 2650.0, 5e3, 0.5, 7);
    s.law.rolling_mu = rolling_mu;
    s
}

/// The test box: the defaults (10 largest diameters, 1, 2 and 4 kPa, a gap of half the
/// smallest diameter, local damping 0.3), sheared to 10% of the side at an inertial number of
/// 1e-2 at 1 kPa (5e-3 at 4 kPa; the mu(I) rise there is about half a degree).
fn shear_config() -> DirectShearConfig {
    DirectShearConfig {
        inertial_number: 1e-2,
        max_displacement_ratio: 0.1,
        ..DirectShearConfig::default()
    }
}

fn sample() -> &'static PreparedShearSample {
    static S: OnceLock<PreparedShearSample> = OnceLock::new();
    S.get_or_init(|| {
        let t = Instant::now();
        let s = prepare_shear_sample(&shear_soil(0.0), &shear_config())
            .expect("the shear sample settles");
        println!(
            "sample: {} balls, side {:.4} m, height {:.4} m, porosity {:.3}, {} settling steps, \
             {:.1} s",
            s.balls.len(),
            s.side_m,
            s.height_m,
            s.porosity,
            s.settle_steps,
            t.elapsed().as_secs_f64()
        );
        s
    })
}

fn run_shear(name: &str, soil: &SoilSpec) -> DirectShearResult {
    let smp = sample();
    let t = Instant::now();
    let r = direct_shear(soil, smp, &shear_config()).expect("the direct shear test runs");
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{name}: peak c = {:.1} Pa, phi = {:.2} deg (R^2 {:.4}); residual c = {:.1} Pa, phi = \
         {:.2} deg (R^2 {:.4}); {} balls; {} bonds; max I {:.2e}; {secs:.1} s",
        r.peak_fit.cohesion_pa,
        r.peak_fit.phi_deg,
        r.peak_fit.r_squared,
        r.residual_fit.cohesion_pa,
        r.residual_fit.phi_deg,
        r.residual_fit.r_squared,
        r.ball_count,
        r.bonds,
        r.max_inertial_number
    );
    for c in &r.tests {
        println!(
            "  {name} at {:.0} Pa: peak tau {:.1} Pa at sigma {:.1} Pa, s = {:.2} mm; residual \
             tau {:.1} at sigma {:.1} Pa; I {:.2e}; {} + {} steps, dt {:.2e} s; {} of {} bonds \
             broke",
            c.normal_stress_target_pa,
            c.peak.shear_stress_pa,
            c.peak.normal_stress_pa,
            1e3 * c.peak.displacement_m,
            c.residual_shear_stress_pa,
            c.residual_normal_stress_pa,
            c.inertial_number,
            c.consolidation_steps,
            c.shear_steps,
            c.dt_s,
            c.broken_bonds,
            c.intact_bonds_at_start
        );
    }
    r
}

fn cohesionless() -> &'static DirectShearResult {
    static R: OnceLock<DirectShearResult> = OnceLock::new();
    R.get_or_init(|| run_shear("mu 0.5", &shear_soil(0.0)))
}

#[test]
fn mohr_coulomb_fit_recovers_an_exact_line() {
    // Tolerance 1e-9 (relative): the fit is closed-form least squares.
    for (c, phi_deg) in [(2000.0, 28.0), (0.0, 30.0), (150.0, 12.5)] {
        let tan = f64::tan(phi_deg * std::f64::consts::PI / 180.0);
        let pts: Vec<(f64, f64)> = [1e3, 2e3, 4e3, 7.5e3]
            .iter()
            .map(|&s| (s, c + s * tan))
            .collect();
        let f = fit_mohr_coulomb(&pts).expect("the fit runs");
        assert!(
            (f.cohesion_pa - c).abs() <= 1e-9 * c.abs().max(1e3),
            "c: got {} Pa, want {c} Pa",
            f.cohesion_pa
        );
        assert!(
            (f.phi_deg - phi_deg).abs() <= 1e-9 * phi_deg,
            "phi: got {} deg, want {phi_deg} deg",
            f.phi_deg
        );
        assert!((f.r_squared - 1.0).abs() <= 1e-9, "R^2 {}", f.r_squared);
    }
    // Scattered points: R^2 below 1, and the slope of the least-squares line.
    let f = fit_mohr_coulomb(&[(1.0, 1.0), (2.0, 3.0), (3.0, 2.0)]).expect("the fit runs");
    assert!((f.tan_phi - 0.5).abs() < 1e-12 && (f.cohesion_pa - 1.0).abs() < 1e-12);
    assert!((f.r_squared - 0.25).abs() < 1e-12, "R^2 {}", f.r_squared);
}

#[test]
fn bad_inputs_give_errors_naming_the_parameter() {
    let e = fit_mohr_coulomb(&[(1e3, 500.0)]).unwrap_err();
    assert!(e.0.contains("points"), "{e}");
    let e = fit_mohr_coulomb(&[(1e3, 500.0), (1e3, 600.0)]).unwrap_err();
    assert!(e.0.contains("must not all be equal"), "{e}");
    let e = fit_mohr_coulomb(&[(1e3, f64::NAN), (2e3, 600.0)]).unwrap_err();
    assert!(e.0.contains("finite"), "{e}");

    let mut soil = shear_soil(0.0);
    soil.radius_min_m = -1.0;
    let e = prepare_shear_sample(&soil, &shear_config()).unwrap_err();
    assert!(e.0.contains("soil.radius_min_m"), "{e}");
    let mut soil = shear_soil(0.0);
    soil.radius_max_m = 1e-3;
    let e = angle_of_repose(&soil, &AngleOfReposeConfig::default()).unwrap_err();
    assert!(e.0.contains("soil.radius_max_m"), "{e}");
    let mut soil = shear_soil(0.0);
    soil.law.dashpot = Dashpot::Critical {
        beta_n: -0.1,
        beta_s: 0.0,
    };
    let e = prepare_shear_sample(&soil, &shear_config()).unwrap_err();
    assert!(e.0.contains("beta_n"), "{e}");

    let cfg = DirectShearConfig {
        normal_stresses_pa: vec![2e3],
        ..shear_config()
    };
    let e = prepare_shear_sample(&shear_soil(0.0), &cfg).unwrap_err();
    assert!(e.0.contains("direct_shear.normal_stresses_pa"), "{e}");
    let cfg = DirectShearConfig {
        side_diameters: 2.0,
        ..shear_config()
    };
    let e = prepare_shear_sample(&shear_soil(0.0), &cfg).unwrap_err();
    assert!(e.0.contains("direct_shear.side_diameters"), "{e}");
    let cfg = AngleOfReposeConfig {
        fit_band: (0.8, 0.2),
        ..AngleOfReposeConfig::default()
    };
    let e = angle_of_repose(&shear_soil(0.0), &cfg).unwrap_err();
    assert!(e.0.contains("angle_of_repose.fit_band"), "{e}");
    let empty = PreparedShearSample {
        balls: Vec::new(),
        side_m: 0.05,
        height_m: 0.02,
        porosity: 0.4,
        settle_steps: 0,
        radius_max_m: 2.4e-3,
    };
    let e = direct_shear(&shear_soil(0.0), &empty, &shear_config()).unwrap_err();
    assert!(e.0.contains("sample"), "{e}");
}

#[test]
fn direct_shear_cohesionless_mu_0_5_gives_phi_in_the_published_range() {
    let r = cohesionless();
    assert_eq!(r.tests.len(), 3);
    assert!(r.ball_count > 500, "{} balls", r.ball_count);
    // Quasi-static: the inertial number stays at or below the chosen 1e-2.
    assert!(
        r.max_inertial_number <= 1.0001e-2,
        "I = {}",
        r.max_inertial_number
    );
    for c in &r.tests {
        // The curve exists, reaches the end and the platen held its stress (mean within 10%).
        assert!(c.points.len() >= 100, "{} points", c.points.len());
        let mean_p =
            c.points.iter().map(|p| p.platen_stress_pa).sum::<f64>() / c.points.len() as f64;
        assert!(
            (mean_p / c.normal_stress_target_pa - 1.0).abs() < 0.1,
            "platen stress {mean_p:.1} Pa against {} Pa",
            c.normal_stress_target_pa
        );
        assert!(c.peak.shear_stress_pa > 0.0 && c.residual_shear_stress_pa > 0.0);
    }
    let phi = r.peak_fit.phi_deg;
    assert!(
        (20.0..=30.0).contains(&phi),
        "peak phi {phi:.2} deg outside 20-30 deg"
    );
    assert!(
        r.peak_fit.cohesion_pa.abs() <= 300.0,
        "peak c {:.1} Pa, want |c| <= 300 Pa",
        r.peak_fit.cohesion_pa
    );
    assert!(r.peak_fit.r_squared > 0.95, "R^2 {}", r.peak_fit.r_squared);
    // The residual (critical-state) angle is not above the peak by more than the scatter.
    assert!(
        r.residual_fit.phi_deg <= phi + 1.5,
        "residual phi {:.2} deg above the peak {phi:.2} deg",
        r.residual_fit.phi_deg
    );
}

#[test]
fn direct_shear_rolling_resistance_raises_phi_monotonically() {
    let base = cohesionless().peak_fit.phi_deg;
    let r1 = run_shear("mu 0.5, mu_r 0.1", &shear_soil(0.1));
    let r3 = run_shear("mu 0.5, mu_r 0.3", &shear_soil(0.3));
    let (p1, p3) = (r1.peak_fit.phi_deg, r3.peak_fit.phi_deg);
    // Each step up in rolling resistance raises phi by more than 1 deg (the scatter).
    assert!(
        p1 > base + 1.0 && p3 > p1 + 1.0,
        "phi at mu_r 0, 0.1, 0.3: {base:.2}, {p1:.2}, {p3:.2} deg: not rising by > 1 deg a step"
    );
}

#[test]
fn direct_shear_strong_parallel_bonds_raise_cohesion() {
    let free_c = cohesionless().peak_fit.cohesion_pa;
    // Bonds as stiff as the contacts (kn_bar A = K^n for the smallest balls, lambda 0.5) and
    // strong: 100 kPa in tension and shear, a bond carrying at least 0.2 N, three times the
    // mean contact force at 4 kPa.
    let mut soil = shear_soil(0.0);
    let r_bar = 0.5 * 1.6e-3;
    let area = std::f64::consts::PI * r_bar * r_bar;
    let k_bar = 0.5 * soil.kn_n_m / area;
    soil.bonds = Some(BondProps {
        kn: k_bar,
        ks: k_bar,
        tensile: 1e5,
        shear: 1e5,
        radius_mult: 0.5,
    });
    let r = run_shear("bonded", &soil);
    assert!(
        r.bonds > r.ball_count,
        "{} bonds for {} balls",
        r.bonds,
        r.ball_count
    );
    for t in &r.tests {
        assert!(
            t.intact_bonds_at_start > r.ball_count && t.broken_bonds > 0,
            "at {} Pa: {} bonds intact when shearing began, {} broke",
            t.normal_stress_target_pa,
            t.intact_bonds_at_start,
            t.broken_bonds
        );
    }
    let c = r.peak_fit.cohesion_pa;
    // "Clearly above": more than 1 kPa, a quarter of the largest normal stress, above the
    // cohesionless intercept.
    assert!(
        c > free_c + 1000.0,
        "bonded c {c:.1} Pa against cohesionless {free_c:.1} Pa"
    );
}

/// The repose soil: the shear soil's balls with softer contacts, kn = ks = 1e3 N/m (overlap
/// about 1% of a radius at the column's foot), to halve the steps.
fn repose_soil(rolling_mu: f64) -> SoilSpec {
    let mut s = shear_soil(rolling_mu);
    s.kn_n_m = 1e3;
    s.ks_n_m = 1e3;
    s.law = ContactLaw {
        dashpot: Dashpot::Critical {
            beta_n: 0.2,
            beta_s: 0.2,
        },
        mode: DashpotMode::NoTension,
        rolling_mu,
    };
    s
}

/// The defaults: a tube of 10 largest diameters, a column one tube diameter high, lifted at
/// 0.05 sqrt(g H0), on a rough floor of 3.5 tube radii.
fn repose_config() -> AngleOfReposeConfig {
    AngleOfReposeConfig::default()
}

fn run_repose(name: &str, soil: &SoilSpec) -> AngleOfReposeResult {
    let t = Instant::now();
    let r = angle_of_repose(soil, &repose_config()).expect("the heap forms");
    println!(
        "{name}: angle of repose {:.2} deg (R^2 {:.4}, fitted {:.4}-{:.4} m), heap {:.4} m \
         high, {} balls on {} floor balls, {} escaped, lift {:.4} m/s, {} steps, {:.1} s",
        r.angle_deg,
        r.fit_r_squared,
        r.fit_range_m.0,
        r.fit_range_m.1,
        r.heap_height_m,
        r.ball_count,
        r.floor_balls,
        r.escaped,
        r.lift_speed_m_s,
        r.steps,
        t.elapsed().as_secs_f64()
    );
    r
}

fn repose_free() -> &'static AngleOfReposeResult {
    static R: OnceLock<AngleOfReposeResult> = OnceLock::new();
    R.get_or_init(|| run_repose("repose mu 0.5", &repose_soil(0.0)))
}

#[test]
fn angle_of_repose_mu_0_5_without_rolling_resistance_in_the_published_range() {
    let r = repose_free();
    assert!(
        (18.0..=28.0).contains(&r.angle_deg),
        "angle of repose {:.2} deg outside 18-28 deg",
        r.angle_deg
    );
    assert!(r.fit_r_squared > 0.9, "profile fit R^2 {}", r.fit_r_squared);
    assert!(r.profile.iter().filter(|b| b.fitted).count() >= 4);
    assert!(
        r.heap_height_m > 3.0 * 4e-3,
        "heap {} m high",
        r.heap_height_m
    );
}

#[test]
fn angle_of_repose_rises_with_rolling_resistance() {
    let free = repose_free().angle_deg;
    let r = run_repose("repose mu 0.5, mu_r 0.2", &repose_soil(0.2));
    assert!(
        r.angle_deg > free + 3.0,
        "with mu_r 0.2: {:.2} deg against {free:.2} deg without",
        r.angle_deg
    );
}

/// A soil test is a file `soilbin run` reads (`"kind": "direct_shear"`): a small box (6
/// largest diameters, 1 and 3 kPa) through the command line gives the library's c and phi for
/// the same soil bit for bit, writes its curves and plots, and refuses a field out of range
/// (named, with the range), an unknown field and a single normal stress.
#[test]
fn a_direct_shear_file_runs_through_soilbin_run_as_the_library_does() {
    use serde_json::{Value, json};
    use std::process::Command;
    let dir = std::env::temp_dir().join(format!("soilbin-soiltest-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = json!({
        "kind": "direct_shear", "seed": 7,
        "soil": {"radius_m": {"min": 1.6e-3, "max": 2.4e-3}, "kn_n_m": 5e3, "mu": 0.5},
        "normal_stresses_pa": [1000.0, 3000.0], "side_diameters": 6.0,
        "max_displacement_ratio": 0.05, "inertial_number": 0.02
    });
    let run = |doc: &Value, name: &str| {
        let f = dir.join(format!("{name}.json"));
        std::fs::write(&f, doc.to_string()).unwrap();
        Command::new(env!("CARGO_BIN_EXE_soilbin"))
            .arg("run")
            .arg(&f)
            .arg("--out")
            .arg(dir.join(name))
            .args(["--quiet", "--threads", "1"])
            .output()
            .unwrap()
    };
    let o = run(&file, "ok");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ok/result.json")).unwrap())
            .unwrap();
    assert_eq!(doc["kind"], "direct_shear");
    let s = &doc["summary"];
    assert_eq!(s["tests"].as_array().unwrap().len(), 2);
    assert!(s["tests"][0]["curve"].as_array().unwrap().len() > 10);
    for p in ["mohr_coulomb.svg", "shear_curves.svg"] {
        let svg = std::fs::read_to_string(dir.join("ok/plots").join(p)).unwrap();
        assert!(svg.contains("<polyline"), "{p}");
    }

    let soil = SoilSpec::cohesionless(1.6e-3, 2.4e-3, 2650.0, 5e3, 0.5, 7);
    let cfg = DirectShearConfig {
        normal_stresses_pa: vec![1000.0, 3000.0],
        side_diameters: 6.0,
        max_displacement_ratio: 0.05,
        inertial_number: 0.02,
        ..DirectShearConfig::default()
    };
    let sample = prepare_shear_sample(&soil, &cfg).unwrap();
    let lib = direct_shear(&soil, &sample, &cfg).unwrap();
    println!(
        "command line: c = {} Pa, phi = {} deg; library: c = {} Pa, phi = {} deg",
        s["cohesion_pa"], s["phi_deg"], lib.peak_fit.cohesion_pa, lib.peak_fit.phi_deg
    );
    assert_eq!(s["cohesion_pa"].as_f64().unwrap(), lib.peak_fit.cohesion_pa);
    assert_eq!(s["phi_deg"].as_f64().unwrap(), lib.peak_fit.phi_deg);
    assert_eq!(s["balls"].as_u64().unwrap() as usize, lib.ball_count);

    // Refused files: exit 2, the field named, nothing written.
    let refused = |doc: &Value, name: &str| {
        let o = run(doc, name);
        assert_eq!(o.status.code(), Some(2), "{name}");
        assert!(!dir.join(name).join("result.json").exists(), "{name}");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let mut bad = file.clone();
    bad["soil"]["mu"] = json!(-0.5);
    let e = refused(&bad, "mu");
    assert!(e.contains("soil.mu") && e.contains("[0, 10]"), "{e}");
    let mut bad = file.clone();
    bad["soil"]["colour"] = json!("brown");
    let e = refused(&bad, "stray");
    assert!(e.contains("colour"), "{e}");
    let mut bad = file.clone();
    bad["normal_stresses_pa"] = json!([2000.0]);
    let e = refused(&bad, "one");
    assert!(
        e.contains("normal_stresses_pa") && e.contains("at least 2"),
        "{e}"
    );
    let mut bad = file.clone();
    bad["side_diameters"] = json!(60.0);
    let e = refused(&bad, "side");
    assert!(e.contains("side_diameters") && e.contains("40"), "{e}");
    // A test that cannot finish (shearing so slow that it would need more steps than the
    // test allows): exit 3 and a result that says why, in the file's own field names.
    let mut slow = file.clone();
    slow["inertial_number"] = json!(1e-8);
    let o = run(&slow, "slow");
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let failed: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("slow/result.json")).unwrap())
            .unwrap();
    assert_eq!(failed["status"], "failed");
    let why = failed["reason"].as_str().unwrap();
    assert!(
        why.contains("steps") && why.contains("inertial_number") && !why.contains("direct_shear."),
        "{why}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
