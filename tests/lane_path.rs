//! The four-lane path gives the general path's result bit for bit, contact and bond alike.
#![cfg(target_arch = "x86_64")]

use glam::DVec3;
use soilbin::engine::balls::BallMaterial;
use soilbin::engine::lanes::{BondIn, F, LaneIn, V, pairs4};
use soilbin::engine::neighbor::PairState;
use soilbin::engine::pair_kernel::{PairBalls, PairDissipation, pair_interaction};
use soilbin::engine::*;

struct Lcg(u64);
impl Lcg {
    fn u(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn r(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.u()
    }
    fn v(&mut self, s: f64) -> DVec3 {
        DVec3::new(self.r(-s, s), self.r(-s, s), self.r(-s, s))
    }
}

struct Case {
    xi: DVec3,
    xj: DVec3,
    vi: DVec3,
    vj: DVec3,
    wi: DVec3,
    wj: DVec3,
    ri: f64,
    rj: f64,
    mi: BallMaterial,
    mj: BallMaterial,
    st: PairState,
    bond: Option<ParallelBond>,
}

fn case(g: &mut Lcg, bonded: bool, same_mat: bool) -> Case {
    let ri = g.r(0.005, 0.01);
    let rj = g.r(0.005, 0.01);
    let n = g.v(1.0).normalize();
    let gap = g.r(-0.1, 0.02) * ri.min(rj);
    let xi = g.v(0.1);
    let xj = xi + n * (ri + rj + gap);
    let mat = |g: &mut Lcg, r: f64| {
        let m = 2650.0 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        BallMaterial {
            kn: if same_mat { 1e4 } else { g.r(5e3, 5e4) },
            ks: if same_mat { 8e3 } else { g.r(5e3, 5e4) },
            mu: if same_mat { 0.5 } else { g.r(0.2, 0.8) },
            mass: m,
            inertia: 0.4 * m * r * r,
        }
    };
    let mi = mat(g, ri);
    let mj = mat(g, rj);
    let has_prev = g.u() < 0.8;
    let st = PairState {
        hist: soilbin::engine::contact::ContactHistory {
            fs: if has_prev { g.v(0.05) } else { DVec3::ZERO },
            mr: DVec3::ZERO,
        },
        n_prev: if has_prev {
            (n + g.v(2e-3)).normalize()
        } else {
            DVec3::ZERO
        },
    };
    // The stored shear force lies in the old contact plane.
    let mut st = st;
    if has_prev {
        st.hist.fs -= st.n_prev * st.n_prev.dot(st.hist.fs);
    }
    let bond = bonded.then(|| {
        let mut b = ParallelBond::new(
            0,
            1,
            ri,
            rj,
            BondProps {
                kn: g.r(1e6, 1e9),
                ks: g.r(1e6, 1e9),
                tensile: g.r(1e3, 1e6),
                shear: g.r(1e3, 1e6),
                radius_mult: 0.5,
            },
        );
        b.fn_ = g.r(-1e-3, 1e-3);
        if has_prev {
            b.fs = g.v(1e-3);
            b.fs -= st.n_prev * st.n_prev.dot(b.fs);
            b.ms = g.v(1e-6);
            b.ms -= st.n_prev * st.n_prev.dot(b.ms);
        }
        b.mn = g.r(-1e-6, 1e-6);
        b
    });
    Case {
        xi,
        xj,
        vi: g.v(0.5),
        vj: g.v(0.5),
        wi: g.v(2.0),
        wj: g.v(2.0),
        ri,
        rj,
        mi,
        mj,
        st,
        bond,
    }
}

fn lanes_of(cs: &[Case], f: impl Fn(&Case) -> f64) -> F {
    F::new([f(&cs[0]), f(&cs[1]), f(&cs[2]), f(&cs[3])])
}

fn vlanes(cs: &[Case], f: impl Fn(&Case) -> DVec3) -> V {
    V {
        x: lanes_of(cs, |c| f(c).x),
        y: lanes_of(cs, |c| f(c).y),
        z: lanes_of(cs, |c| f(c).z),
    }
}

fn at(v: &V, l: usize) -> DVec3 {
    DVec3::new(v.x.get()[l], v.y.get()[l], v.z.get()[l])
}

fn check(law: ContactLaw, bonded: bool, same_mat: bool, seed: u64) {
    let mut g = Lcg(seed);
    let dt = 1e-5;
    for _ in 0..200 {
        let cs: Vec<Case> = (0..4).map(|_| case(&mut g, bonded, same_mat)).collect();
        let inp = LaneIn {
            xi: vlanes(&cs, |c| c.xi),
            xj: vlanes(&cs, |c| c.xj),
            vi: vlanes(&cs, |c| c.vi),
            vj: vlanes(&cs, |c| c.vj),
            wi: vlanes(&cs, |c| c.wi),
            wj: vlanes(&cs, |c| c.wj),
            ri: lanes_of(&cs, |c| c.ri),
            rj: lanes_of(&cs, |c| c.rj),
            kni: lanes_of(&cs, |c| c.mi.kn),
            knj: lanes_of(&cs, |c| c.mj.kn),
            ksi: lanes_of(&cs, |c| c.mi.ks),
            ksj: lanes_of(&cs, |c| c.mj.ks),
            mui: lanes_of(&cs, |c| c.mi.mu),
            muj: lanes_of(&cs, |c| c.mj.mu),
            mi: lanes_of(&cs, |c| c.mi.mass),
            mj: lanes_of(&cs, |c| c.mj.mass),
            fs: vlanes(&cs, |c| c.st.hist.fs),
            n_prev: vlanes(&cs, |c| c.st.n_prev),
        };
        let bin = bonded.then(|| {
            let b = |c: &Case| c.bond.unwrap();
            BondIn {
                radius: lanes_of(&cs, |c| b(c).radius),
                kn: lanes_of(&cs, |c| b(c).props.kn),
                ks: lanes_of(&cs, |c| b(c).props.ks),
                tensile: lanes_of(&cs, |c| b(c).props.tensile),
                shear: lanes_of(&cs, |c| b(c).props.shear),
                fn_: lanes_of(&cs, |c| b(c).fn_),
                fs: vlanes(&cs, |c| b(c).fs),
                mn: lanes_of(&cs, |c| b(c).mn),
                ms: vlanes(&cs, |c| b(c).ms),
            }
        });
        let Some(o) = pairs4(&inp, bin.as_ref(), &law, dt) else {
            continue;
        };
        for (l, c) in cs.iter().enumerate() {
            let touching = c.ri + c.rj - (c.xj - c.xi).length() > 0.0;
            if !bonded && !touching {
                continue; // the general path handles pairs apart without calling the lanes
            }
            let mut st = c.st;
            let mut bond = c.bond;
            let pb = PairBalls {
                xi: c.xi,
                xj: c.xj,
                vi: c.vi,
                vj: c.vj,
                wi: c.wi,
                wj: c.wj,
                ri: c.ri,
                rj: c.rj,
                mi: &c.mi,
                mj: &c.mj,
            };
            let mut d = PairDissipation::default();
            let (pf, brk) =
                pair_interaction::<false>(&mut st, bond.as_mut(), None, &pb, &law, dt, &mut d);
            assert_eq!(
                pf.f.to_array().map(f64::to_bits),
                at(&o.f, l).to_array().map(f64::to_bits),
                "force"
            );
            assert_eq!(
                pf.ti.to_array().map(f64::to_bits),
                at(&o.ti, l).to_array().map(f64::to_bits),
                "ti"
            );
            assert_eq!(
                pf.tj.to_array().map(f64::to_bits),
                at(&o.tj, l).to_array().map(f64::to_bits),
                "tj"
            );
            assert_eq!(st.hist.fs, at(&o.fs, l), "stored shear");
            assert_eq!(st.n_prev, at(&o.n, l), "normal");
            if let Some(b) = bond {
                let broke_lane = o.tension.get()[l] || o.shear.get()[l];
                assert_eq!(brk.is_some(), broke_lane, "break");
                if brk.is_none() {
                    assert_eq!(b.fn_.to_bits(), o.bond.fn_.get()[l].to_bits(), "bond fn");
                    assert_eq!(b.fs, at(&o.bond.fs, l), "bond fs");
                    assert_eq!(b.mn.to_bits(), o.bond.mn.get()[l].to_bits(), "bond mn");
                    assert_eq!(b.ms, at(&o.bond.ms, l), "bond ms");
                }
            }
        }
    }
}

fn avx2() -> bool {
    std::is_x86_feature_detected!("avx2")
}

#[test]
fn lanes_match_general_path_contacts_absolute_no_tension() {
    if !avx2() {
        return;
    }
    let law = ContactLaw {
        dashpot: Dashpot::Absolute { cn: 3.463, cs: 0.0 },
        mode: DashpotMode::NoTension,
        rolling_mu: 0.0,
    };
    check(law, false, true, 1);
    check(law, false, false, 2);
}

#[test]
fn lanes_match_general_path_contacts_critical_full_with_shear_dashpot() {
    if !avx2() {
        return;
    }
    let law = ContactLaw {
        dashpot: Dashpot::Critical {
            beta_n: 0.7,
            beta_s: 0.3,
        },
        mode: DashpotMode::Full,
        rolling_mu: 0.0,
    };
    check(law, false, false, 3);
}

#[test]
fn lanes_match_general_path_bonds() {
    if !avx2() {
        return;
    }
    let law = ContactLaw {
        dashpot: Dashpot::Critical {
            beta_n: 0.2,
            beta_s: 0.0,
        },
        mode: DashpotMode::NoTension,
        rolling_mu: 0.0,
    };
    check(law, true, true, 4);
    check(law, true, false, 5);
}
