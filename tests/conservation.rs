//! Conservation laws and bookkeeping of the whole engine (physics.md: pair forces act equal
//! and opposite on the two balls; velocity Verlet; the energy ledger), bitwise determinism
//! across thread counts, and the canonical benchmark bed against its LIGGGHTS reference
//! (benches/data/README.md).

use glam::{DQuat, DVec3};
use soilbin::engine::geometry::{Plane, TriMesh};
use soilbin::engine::*;

/// A small deterministic generator (splitmix64), so the tests need no extra crate.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [a, b).
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn vec(&mut self, a: f64) -> DVec3 {
        DVec3::new(self.range(-a, a), self.range(-a, a), self.range(-a, a))
    }
}

const RHO: f64 = 2650.0;
const TOOL_K: f64 = 1e9;

fn part(name: &str, shape: Shape, kn: f64, ks: f64, mu: f64) -> ToolPart {
    ToolPart {
        name: name.into(),
        shape,
        material: ToolMaterial::new(kn, ks, mu),
    }
}

fn tool(name: &str, parts: Vec<ToolPart>, motion: Motion) -> Tool {
    Tool {
        name: name.into(),
        parts,
        motion,
        reference: DVec3::ZERO,
    }
}

/// A box of plane walls, open at the top: floor z = 0, sides at x = 0, lx and y = 0, ly.
/// A steel blade: a 0.02 x 0.1 x 0.1 m box mesh centred at `centre` (its triangles in cells
/// of `cell` m), friction 0.4, moving by `motion`.
fn box_blade(centre: DVec3, cell: f64, motion: Motion) -> Tool {
    let (bv, bt) =
        soilbin::scenario::build::box_mesh(centre, DVec3::new(0.02, 0.1, 0.1), DQuat::IDENTITY);
    tool(
        "blade",
        vec![part(
            "blade",
            Shape::Mesh(TriMesh::new(bv, bt, cell)),
            TOOL_K,
            TOOL_K,
            0.4,
        )],
        motion,
    )
}

fn container(lx: f64, ly: f64, kn: f64, mu: f64) -> Tool {
    let wall =
        |p: DVec3, n: DVec3, name: &str| part(name, Shape::Plane(Plane::new(p, n)), kn, kn, mu);
    tool(
        "container",
        vec![
            wall(DVec3::ZERO, DVec3::Z, "floor"),
            wall(DVec3::ZERO, DVec3::X, "x0"),
            wall(DVec3::new(lx, 0.0, 0.0), -DVec3::X, "x1"),
            wall(DVec3::ZERO, DVec3::Y, "y0"),
            wall(DVec3::new(0.0, ly, 0.0), -DVec3::Y, "y1"),
        ],
        Motion::fixed(),
    )
}

/// A cubic lattice of nx x ny x nz balls, spacing `s`, first centre at `lo`, radii uniform in
/// [r_lo, r_hi], positions jittered by up to `jit` per component.
#[allow(clippy::too_many_arguments)]
fn lattice(
    rng: &mut Rng,
    n: [usize; 3],
    lo: DVec3,
    s: f64,
    r: (f64, f64),
    jit: f64,
    kn: f64,
    mu: f64,
) -> Vec<BallSpec> {
    let mut v = Vec::new();
    for kz in 0..n[2] {
        for ky in 0..n[1] {
            for kx in 0..n[0] {
                let p = lo + DVec3::new(kx as f64, ky as f64, kz as f64) * s + rng.vec(jit);
                v.push(BallSpec::new(p, rng.range(r.0, r.1), RHO, kn, kn, mu));
            }
        }
    }
    v
}

/// Pair forces are equal and opposite: a 6 x 6 x 6 box of balls (radii +-3%, jittered) with
/// random overlaps of up to ~10% of R, converging on the centre with random spins, friction
/// and a critical dashpot; no walls, no gravity, no local damping (the only external forces
/// there are). The sum of balls.force over all balls is zero to round-off, 1e-12 relative to
/// the sum of |force|, at steps 1-30 (by step ~50 a wall-less box has sprung apart).
#[test]
fn internal_forces_sum_to_zero() {
    let mut rng = Rng(3);
    let r = 0.01;
    let specs: Vec<BallSpec> = lattice(
        &mut rng,
        [6, 6, 6],
        DVec3::ZERO,
        1.96 * r,
        (0.97 * r, 1.03 * r),
        0.02 * r,
        1e4,
        0.5,
    )
    .into_iter()
    .map(|mut b| {
        // Converging on the centre, so the box stays packed for a while.
        b.vel = -(b.pos - DVec3::splat(2.5 * 1.96 * r)) * 10.0 + rng.vec(0.05);
        b.omega = rng.vec(10.0);
        b
    })
    .collect();
    let mut w = World::new(
        SimParams {
            gravity: DVec3::ZERO,
            law: ContactLaw {
                dashpot: Dashpot::Critical {
                    beta_n: 0.3,
                    beta_s: 0.3,
                },
                ..Default::default()
            },
            ..Default::default()
        },
        &specs,
        vec![],
        None,
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    for step in 1..=30 {
        w.step().unwrap();
        if [1, 5, 10, 20, 30].contains(&step) {
            let sum: DVec3 = w.balls.force.iter().copied().sum();
            let mag: f64 = w.balls.force.iter().map(|f| f.length()).sum();
            let e = sum.length() / mag;
            worst = worst.max(e);
            println!(
                "step {step}: |sum F| = {:.3e} N, sum |F| = {mag:.3e} N, rel {e:.2e}",
                sum.length()
            );
            assert!(
                mag > 1.0,
                "step {step}: the balls no longer touch (sum |F| = {mag})"
            );
            // Tolerance 1e-12 relative.
            assert!(
                e <= 1e-12,
                "step {step}: internal forces sum to {sum} N (rel {e:.2e})"
            );
        }
    }
    println!("worst relative force sum {worst:.2e}");
}

/// Momentum is conserved with periodic sides: a slab of 192 balls in a box periodic in x and y,
/// no walls, no floor, no gravity, random velocities and spins, friction, 6000 steps with
/// thousands of collisions, hundreds of them across the periodic boundaries.
/// |P(t) - P(0)| <= 1e-12 sum m|v| at every step.
#[test]
fn momentum_conserved_in_periodic_box() {
    let mut rng = Rng(5);
    let l = 0.2;
    let specs: Vec<BallSpec> = lattice(
        &mut rng,
        [8, 8, 3],
        DVec3::new(0.0125, 0.0125, 0.0),
        0.025,
        (0.008, 0.011),
        0.002,
        1e4,
        0.5,
    )
    .into_iter()
    .map(|mut b| {
        b.vel = DVec3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-0.1, 0.1),
        );
        b.omega = rng.vec(20.0);
        b
    })
    .collect();
    let pbc = PeriodicBox {
        lo: DVec3::new(0.0, 0.0, -1.0),
        hi: DVec3::new(l, l, 1.0),
        x: true,
        y: true,
    };
    let mut w = World::new(
        SimParams {
            gravity: DVec3::ZERO,
            ..Default::default()
        },
        &specs,
        vec![],
        Some(pbc),
    )
    .unwrap();
    let p0 = w.balls.momentum();
    let scale: f64 = (0..w.balls.len())
        .map(|k| w.balls.mat[k].mass * w.balls.vel[k].length())
        .sum();
    let n = w.balls.len();
    let mut prev: Vec<DVec3> = w.balls.pos.clone();
    let mut touching: std::collections::HashSet<(u32, u32)> = Default::default();
    let (mut collisions, mut periodic_collisions, mut wraps) = (0u64, 0u64, 0u64);
    let mut worst: f64 = 0.0;
    for step in 1..=6000 {
        w.step().unwrap();
        let e = (w.balls.momentum() - p0).length() / scale;
        worst = worst.max(e);
        // Tolerance 1e-12 relative to sum m |v|.
        assert!(e <= 1e-12, "step {step}: momentum drift {e:.3e} relative");
        for (pk, xk) in prev.iter_mut().zip(&w.balls.pos).take(n) {
            let d = *xk - *pk;
            if d.x.abs() > 0.5 * l || d.y.abs() > 0.5 * l {
                wraps += 1;
            }
            *pk = *xk;
        }
        let pl = &w.pairs;
        let mut now = std::collections::HashSet::new();
        for k in 0..pl.len() {
            let (i, j) = (pl.i[k] as usize, pl.j[k] as usize);
            let shift = if pl.shift.is_empty() {
                DVec3::ZERO
            } else {
                pl.shift[k]
            };
            let xj = w.balls.pos[j] + shift;
            if (xj - w.balls.pos[i]).length() < w.balls.radius[i] + w.balls.radius[j] {
                let key = (pl.i[k], pl.j[k]);
                if !touching.contains(&key) {
                    collisions += 1;
                    if shift != DVec3::ZERO {
                        periodic_collisions += 1;
                    }
                }
                now.insert(key);
            }
        }
        touching = now;
    }
    println!(
        "periodic: {n} balls, worst momentum drift {worst:.2e} of sum m|v| = {scale:.3e} kg m/s; \
         {collisions} collisions ({periodic_collisions} across the boundary), {wraps} wraps, {} rebuilds",
        w.rebuilds
    );
    assert!(collisions >= 1000, "too few collisions ({collisions})");
    assert!(
        periodic_collisions >= 50,
        "too few collisions across the periodic boundary ({periodic_collisions})"
    );
    assert!(
        wraps >= 100,
        "too few balls crossed the periodic boundary ({wraps})"
    );
}

/// The energy ledger closes over a tool run: a bed of 378 balls settled in a plane container,
/// then a box-mesh tool driven through it at 0.5 m/s with gravity, friction (ball 0.5, walls
/// and tool 0.4), a critical dashpot (beta 0.2, no-tension) and local damping 0.1. Over the
/// run, W_tools + W_gravity = d(KE + strain) + slip + dashpot + local damping, within 1% of
/// the work put in (|W_tools| + |W_gravity|).
#[test]
fn energy_balance_over_a_tool_run() {
    let mut rng = Rng(9);
    let r = 0.01;
    let (lx, ly) = (0.3, 0.2);
    let specs = lattice(
        &mut rng,
        [14, 9, 3],
        DVec3::splat(r + 5e-4),
        2.1 * r,
        (0.9 * r, r),
        1e-4,
        1e4,
        0.5,
    );
    let settle_s = 0.3;
    let blade = box_blade(
        DVec3::new(-0.011, 0.5 * ly, 0.02 + 0.05),
        0.02,
        Motion {
            velocity: DVec3::new(0.5, 0.0, 0.0),
            start_s: settle_s,
            ..Motion::fixed()
        },
    );
    let mut w = World::new(
        SimParams {
            local_damping: 0.7,
            law: ContactLaw {
                dashpot: Dashpot::Critical {
                    beta_n: 0.2,
                    beta_s: 0.2,
                },
                mode: DashpotMode::NoTension,
                rolling_mu: 0.0,
            },
            track_energy: true,
            ..Default::default()
        },
        &specs,
        vec![container(lx, ly, TOOL_K, 0.4), blade],
        None,
    )
    .unwrap();
    while w.time < settle_s {
        w.step().unwrap();
    }
    w.params.local_damping = 0.1;
    let (l0, s0) = (w.energy, w.energy_state());
    let mut max_load: f64 = 0.0;
    while w.time < settle_s + 0.3 {
        w.step().unwrap();
        max_load = max_load.max(w.part_loads[1][0].force.length());
    }
    let (l1, s1) = (w.energy, w.energy_state());
    let wt = l1.work_tools - l0.work_tools;
    let wg = l1.work_gravity - l0.work_gravity;
    let slip = l1.slip - l0.slip;
    let dash = l1.dashpot - l0.dashpot;
    let damp = l1.local_damping - l0.local_damping;
    let dstate = s1.total() - s0.total();
    let input = wt.abs() + wg.abs();
    let resid = wt + wg - (dstate + slip + dash + damp);
    println!(
        "energy over the run: W_tools {wt:.4e}, W_gravity {wg:.4e}; dKE {:.4e}, dstrain {:.4e}, slip {slip:.4e}, \
         dashpot {dash:.4e}, local damping {damp:.4e}; residual {resid:.3e} J = {:.3}% of input; max tool load {max_load:.2} N",
        s1.kinetic - s0.kinetic,
        s1.contact_strain + s1.bond_strain - s0.contact_strain - s0.bond_strain,
        100.0 * resid / input
    );
    assert!(wt > 0.0 && max_load > 1.0, "the tool did no work");
    assert!(
        slip > 0.0 && dash > 0.0 && damp > 0.0,
        "every dissipation channel must be active"
    );
    // Tolerance 1% of the work put in.
    assert!(
        resid.abs() <= 0.01 * input,
        "energy residual {resid:.3e} J vs input {input:.3e} J"
    );
}

/// One bonded-bed run cut by a moving box mesh; returns (hash, breaks, the neighbour builds
/// made while stepping (those of construction and bond installation left out), balls, the
/// most contacts on the blade at once).
fn bonded_cut_run(steps: u64) -> (u64, usize, u64, usize, u32) {
    let (h, breaks, rebuilds, n, blade, _) = bonded_cut_run_zoned(steps, None);
    (h, breaks, rebuilds, n, blade)
}

/// [`bonded_cut_run`] with an active zone `ahead` [m] in front of the blade (the balls then
/// stored along x, as generated beds are), also giving the balls held at the end.
fn bonded_cut_run_zoned(
    steps: u64,
    ahead: Option<f64>,
) -> (u64, usize, u64, usize, u32, Option<usize>) {
    let mut rng = Rng(21);
    let r = 0.005;
    // 21 x 20 x 5 = 2100 balls, exactly touching on a cubic lattice.
    let mut specs = lattice(
        &mut rng,
        [21, 20, 5],
        DVec3::splat(r),
        2.0 * r,
        (r, r),
        0.0,
        1e4,
        0.5,
    );
    if ahead.is_some() {
        specs.sort_by(|a, b| a.pos.x.total_cmp(&b.pos.x));
    }
    let blade = box_blade(
        DVec3::new(-0.0005 - 0.01, 0.1, 0.02 + 0.05),
        0.01,
        Motion::translation(DVec3::new(1.0, 0.0, 0.0)),
    );
    let floor = tool(
        "floor",
        vec![part(
            "floor",
            Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
            TOOL_K,
            TOOL_K,
            0.4,
        )],
        Motion::fixed(),
    );
    let mut w = World::new(
        SimParams {
            local_damping: 0.1,
            law: ContactLaw {
                dashpot: Dashpot::Critical {
                    beta_n: 0.1,
                    beta_s: 0.1,
                },
                ..Default::default()
            },
            ..Default::default()
        },
        &specs,
        vec![floor, blade],
        None,
    )
    .unwrap();
    w.install_parallel_bonds(1e-6, |_| BondProps {
        kn: 5e8,
        ks: 5e8,
        tensile: 2e4,
        shear: 2e4,
        radius_mult: 0.5,
    });
    w.set_active_zone(ahead).unwrap();
    let builds_before_stepping = w.rebuilds;
    let mut blade_contacts = 0;
    for _ in 0..steps {
        w.step().unwrap();
        blade_contacts = blade_contacts.max(w.part_loads[1].iter().map(|l| l.contacts).sum());
    }
    (
        w.state_hash(),
        w.breaks.len(),
        w.rebuilds - builds_before_stepping,
        w.balls.len(),
        blade_contacts,
        w.active_zone().map(|z| z.held(w.balls.len())),
    )
}

/// Bitwise determinism: the full-state hash of a 2100-ball bonded bed cut by a moving box
/// mesh over 2000 steps (the blade in the bed, bonds breaking, many neighbour rebuilds) is the
/// same on 1, 2 and 3 threads (exact equality).
#[test]
fn state_hash_same_on_1_2_3_threads() {
    let steps = 2000;
    let mut results = Vec::new();
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let t0 = std::time::Instant::now();
        let res = pool.install(|| bonded_cut_run(steps));
        println!(
            "{threads} threads: hash {:016x}, {} breaks, {} rebuilds while stepping, {} balls, up to {} \
             contacts on the blade, {:.2} s",
            res.0,
            res.1,
            res.2,
            res.3,
            res.4,
            t0.elapsed().as_secs_f64()
        );
        results.push(res);
    }
    let (h1, breaks, rebuilds, n, blade) = results[0];
    assert!(n >= 2000, "{n} balls");
    assert!(
        blade >= 10,
        "the blade touched at most {blade} balls at once"
    );
    assert!(breaks > 0, "no bond broke");
    assert!(
        rebuilds >= 5,
        "only {rebuilds} neighbour builds while stepping"
    );
    for (k, r) in results.iter().enumerate() {
        assert_eq!(r.0, h1, "hash on {} threads differs from 1 thread", k + 1);
        assert_eq!(r.1, breaks);
        assert_eq!(r.2, rebuilds);
    }
}

/// Bitwise determinism with an active zone: the bonded cut of
/// [`state_hash_same_on_1_2_3_threads`] with the balls more than 30 mm ahead of the blade
/// held gives the same state on 1, 2 and 3 threads, with balls still held at the end.
#[test]
fn state_hash_same_on_1_2_3_threads_with_an_active_zone() {
    let steps = 1000;
    let results: Vec<_> = [1, 2, 3]
        .into_iter()
        .map(|threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| bonded_cut_run_zoned(steps, Some(0.03)))
        })
        .collect();
    let first = results[0];
    println!("hash {:016x}, {:?} held at the end", first.0, first.5);
    let held = first.5.unwrap();
    assert!(
        held > 100 && held < first.3,
        "{held} of {} balls held",
        first.3
    );
    assert!(first.4 >= 10, "the blade touched at most {} balls", first.4);
    for (k, r) in results.iter().enumerate() {
        assert_eq!(
            *r,
            first,
            "state on {} threads differs from 1 thread",
            k + 1
        );
    }
}

/// The canonical benchmark bed (benches/data/bed.data) built as `soilbin bench` builds it,
/// for `steps` steps, every contact bonded when `bonded`.
fn canonical_bed(steps: u64, bonded: bool) -> World {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/data/bed.data");
    let sc = soilbin::cli::bench_scenario(&path, steps, bonded);
    let built = soilbin::scenario::build_world(&sc, std::path::Path::new("."))
        .expect("bench scenario builds");
    let mut world = built.world;
    if let Some(b) = &built.bonds {
        soilbin::scenario::build::install_bonds(&mut world, b);
    }
    world
}

/// The canonical benchmark bed (20,216 balls, benches/data/bed.data) through the bench's own
/// scenario path reproduces the LIGGGHTS reference kinetic energy (README: 2.319e-3 J after
/// 200 steps, 1.418e-4 J after 1000): within 2% at 200 and 4% at 1000 steps.
#[test]
fn benchmark_bed_kinetic_energy_matches_liggghts() {
    let mut world = canonical_bed(1000, false);
    assert_eq!(world.balls.len(), 20216);
    world.prime();
    world.run(200).unwrap();
    let ke200 = world.balls.kinetic_energy();
    world.run(800).unwrap();
    let ke1000 = world.balls.kinetic_energy();
    let (e200, e1000) = (ke200 / 2.32e-3 - 1.0, ke1000 / 1.42e-4 - 1.0);
    println!(
        "bench bed: KE(200) = {ke200:.4e} J ({:+.2}%), KE(1000) = {ke1000:.4e} J ({:+.2}%)",
        100.0 * e200,
        100.0 * e1000
    );
    // Tolerances: 2% at 200 steps, 4% at 1000 steps.
    assert!(
        e200.abs() <= 0.02,
        "KE after 200 steps {ke200:.4e} J vs 2.32e-3 J"
    );
    assert!(
        e1000.abs() <= 0.04,
        "KE after 1000 steps {ke1000:.4e} J vs 1.42e-4 J"
    );
}

/// `soilbin bench` itself, as a user runs it on the canonical bed: it prints the contact law
/// it ran, the step-0 contact count (the benchmark's 49,350, exactly), the final kinetic
/// energy (after 200 steps within 2% of the LIGGGHTS reference 2.32e-3 J) and, as its last
/// line, `particle_steps_per_s=` with a positive number; `--bonded` reports its bonds.
#[test]
fn the_bench_command_prints_the_law_the_contacts_the_energy_and_the_speed_last() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/data/bed.data");
    let bench = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_soilbin"))
            .args(["bench", "--data", data.to_str().unwrap(), "--threads", "2"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let value = |text: &str, key: &str| -> f64 {
        let at = text
            .find(&format!("{key}="))
            .unwrap_or_else(|| panic!("no {key}= in:\n{text}"));
        let rest = &text[at + key.len() + 1..];
        let end = rest.find(|c: char| c.is_whitespace()).unwrap_or(rest.len());
        rest[..end].parse().unwrap()
    };
    let out = bench(&["--steps", "200"]);
    assert!(
        out.starts_with("law: linear spring") && out.contains("Coulomb mu 0.5"),
        "{out}"
    );
    assert_eq!(value(&out, "step0_ball_ball_contacts"), 49_350.0, "{out}");
    let ke = value(&out, "kinetic_energy_j");
    assert!((ke / 2.32e-3 - 1.0).abs() <= 0.02, "{out}");
    let last = out.lines().last().unwrap();
    assert!(last.starts_with("particle_steps_per_s="), "{out}");
    assert!(value(last, "particle_steps_per_s") > 0.0, "{out}");
    let bonded = bench(&["--steps", "20", "--bonded"]);
    assert!(value(&bonded, "bonds") > 40_000.0, "{bonded}");
    assert!(
        bonded
            .lines()
            .last()
            .unwrap()
            .starts_with("particle_steps_per_s="),
        "{bonded}"
    );
}

/// The canonical bed's state after 300 steps, bit for bit, plain and with every contact
/// bonded, as this physics version computes it. A speed-up must leave these unchanged; a
/// deliberate change of the physics bumps `PHYSICS_VERSION` (which also keys the bed cache)
/// and records the new hashes here. (Recorded again when the hash came to take in the tool
/// contacts' rolling moments and each break's time, mode, midpoint and stresses: the same
/// states, checked under the earlier definition before the change, 0b14ba4bdf8d3917 and
/// 8725f8b13fac77e8.)
#[test]
fn the_canonical_bed_state_is_pinned_bit_for_bit_for_this_physics_version() {
    assert_eq!(
        soilbin::engine::PHYSICS_VERSION,
        2,
        "the physics changed: record the new hashes below"
    );
    for (bonded, want) in [
        (false, 0x33b5_67d5_7ff7_c957u64),
        (true, 0xe10d_ed61_9fbb_7988),
    ] {
        let mut world = canonical_bed(300, bonded);
        world.prime();
        world.run(300).unwrap();
        assert_eq!(
            world.state_hash(),
            want,
            "bonded = {bonded}: the state after 300 steps is {:016x}",
            world.state_hash()
        );
    }
}

/// FNV-1a over 64-bit words: the bits of the figures a pinned run compares.
fn fnv(words: impl IntoIterator<Item = u64>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for w in words {
        for b in w.to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// The paths the canonical bed does not take, pinned bit for bit the same way: energy
/// tracking, local damping, critical-ratio dashpots, rolling resistance, adhesive plane walls
/// and a moving mesh blade (1500 steps). Besides the state hash, the energy ledger and every
/// ball's moment sum, which the state hash leaves out. (The state hash recorded again with
/// the tool contacts' rolling moments in it: under the earlier definition the same run gave
/// 892f7c502977ccd1 before the change.)
#[test]
fn a_damped_adhesive_tool_run_is_pinned_bit_for_bit_for_this_physics_version() {
    assert_eq!(
        soilbin::engine::PHYSICS_VERSION,
        2,
        "the physics changed: record the new hashes below"
    );
    let mut rng = Rng(21);
    let r = 0.01;
    let (lx, ly) = (0.3, 0.2);
    let specs = lattice(
        &mut rng,
        [14, 9, 3],
        DVec3::splat(r + 5e-4),
        2.1 * r,
        (0.9 * r, r),
        1e-4,
        1e4,
        0.5,
    );
    let blade = box_blade(
        DVec3::new(-0.011, 0.5 * ly, 0.045),
        0.02,
        Motion {
            velocity: DVec3::new(0.8, 0.0, 0.0),
            ..Motion::fixed()
        },
    );
    let mut walls = container(lx, ly, TOOL_K, 0.4);
    for p in walls.parts.iter_mut() {
        p.material.adhesion = Some(Adhesion {
            stress: 3000.0,
            rupture_gap: 2e-4,
        });
    }
    let mut w = World::new(
        SimParams {
            local_damping: 0.3,
            law: ContactLaw {
                dashpot: Dashpot::Critical {
                    beta_n: 0.3,
                    beta_s: 0.1,
                },
                mode: DashpotMode::NoTension,
                rolling_mu: 0.05,
            },
            track_energy: true,
            ..Default::default()
        },
        &specs,
        vec![walls, blade],
        None,
    )
    .unwrap();
    w.run(1500).unwrap();
    let e = w.energy;
    let ledger = fnv([
        e.work_tools,
        e.work_gravity,
        e.slip,
        e.dashpot,
        e.local_damping,
    ]
    .map(f64::to_bits));
    let torques = fnv(w
        .balls
        .torque
        .iter()
        .flat_map(|t| t.to_array().map(f64::to_bits)));
    let got = (w.state_hash(), ledger, torques);
    // Every path it pins is in use at the end: the blade and the adhesive walls touch, and
    // slip, dashpots and local damping have dissipated.
    let wall_contacts: u32 = w.part_loads[0].iter().map(|l| l.contacts).sum();
    assert!(
        w.part_loads[1][0].contacts > 0 && wall_contacts > 0,
        "blade {} and wall {wall_contacts} contacts",
        w.part_loads[1][0].contacts
    );
    assert!(
        e.slip > 0.0 && e.dashpot > 0.0 && e.local_damping > 0.0,
        "{e:?}"
    );
    assert_eq!(
        got,
        (
            0x6103_1a44_fd40_1590,
            0xcead_5975_3fbf_6d0e,
            0x0f4f_484b_28fd_08d1
        ),
        "state, ledger and moments after 1500 steps: {:016x} {:016x} {:016x}",
        got.0,
        got.1,
        got.2
    );
}

/// Bug: on a processor without AVX2 (or not x86-64) the pair pass evaluated a bed's pairs one
/// by one in list order, while the SIMD lanes take touching and bonded pairs in separate groups
/// of four, so once new unbonded contacts mixed with bonded ones the sums were added in another
/// order and a bonded bed's state differed in its last bits from one machine to the other.
/// Both paths now fill the same groups; the canonical bed, every contact bonded, 300 steps
/// (new contacts form meanwhile), gives the same state either way.
#[test]
fn a_bonded_bed_without_simd_lanes_gets_the_same_state_bit_for_bit() {
    let lanes = lanes_against_general(true);
    let unbonded = (0..lanes.pairs.len())
        .filter(|&k| {
            lanes.pair_overlap(k) > 0.0 && lanes.pairs.bond[k] == soilbin::engine::neighbor::NO_BOND
        })
        .count();
    assert!(unbonded > 0, "no unbonded contact formed");
    println!("{unbonded} touching pairs without a bond after 300 steps");
}

/// The canonical bed, 300 steps, with the SIMD lanes (where the processor has them) and
/// without: asserts the two states are the same bit for bit and returns the lanes' world.
fn lanes_against_general(bonded: bool) -> World {
    let mut lanes = canonical_bed(300, bonded);
    assert_eq!(lanes.bonds.is_empty(), !bonded);
    let mut general = lanes.clone();
    general.set_simd_lanes(false);
    for w in [&mut lanes, &mut general] {
        w.prime();
        w.run(300).unwrap();
    }
    assert_eq!(
        general.state_hash(),
        lanes.state_hash(),
        "bonded = {bonded}: the general pair path departs from the lanes"
    );
    lanes
}

/// The four-lane screen (a world without bonds on a processor with AVX2) and the general
/// screen fill the same groups in the same order: the canonical bed, unbonded, 300 steps,
/// gives the same state either way. (On a processor without the lanes both runs take the
/// general path and the test says nothing more than the pinned hashes.)
#[test]
fn an_unbonded_bed_without_simd_lanes_gets_the_same_state_bit_for_bit() {
    lanes_against_general(false);
}
