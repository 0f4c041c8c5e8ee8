//! Four ball-ball pairs at a time: the linear contact and the parallel bond written lane by
//! lane, so that the compiler emits SIMD instructions for them. The arithmetic is the same,
//! operation for operation, as in [`pair_kernel`](super::pair_kernel), so a pair gets the
//! same result bit for bit whichever path evaluates it.

use super::params::{ContactLaw, Dashpot, DashpotMode};
use std::ops::{Add, Mul, Neg, Sub};

/// Lanes per group.
pub const W: usize = 4;

/// Four f64 lanes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct F(pub [f64; W]);

/// Four lane flags.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct M(pub [bool; W]);

macro_rules! lanes {
    (|$l:ident| $e:expr) => {{
        let mut r = [0.0; W];
        for $l in 0..W {
            r[$l] = $e;
        }
        F(r)
    }};
}

macro_rules! mask {
    (|$l:ident| $e:expr) => {{
        let mut r = [false; W];
        for $l in 0..W {
            r[$l] = $e;
        }
        M(r)
    }};
}

impl Add for F {
    type Output = F;
    #[inline(always)]
    fn add(self, o: F) -> F {
        lanes!(|l| self.0[l] + o.0[l])
    }
}
impl Sub for F {
    type Output = F;
    #[inline(always)]
    fn sub(self, o: F) -> F {
        lanes!(|l| self.0[l] - o.0[l])
    }
}
impl Mul for F {
    type Output = F;
    #[inline(always)]
    fn mul(self, o: F) -> F {
        lanes!(|l| self.0[l] * o.0[l])
    }
}
impl Neg for F {
    type Output = F;
    #[inline(always)]
    fn neg(self) -> F {
        lanes!(|l| -self.0[l])
    }
}

impl F {
    /// All lanes `x`.
    #[inline(always)]
    pub fn splat(x: f64) -> F {
        F([x; W])
    }
    #[inline(always)]
    fn div(self, o: F) -> F {
        lanes!(|l| self.0[l] / o.0[l])
    }
    #[inline(always)]
    fn sqrt(self) -> F {
        lanes!(|l| self.0[l].sqrt())
    }
    #[inline(always)]
    fn max0(self) -> F {
        lanes!(|l| self.0[l].max(0.0))
    }
    #[inline(always)]
    fn min(self, o: F) -> F {
        lanes!(|l| self.0[l].min(o.0[l]))
    }
    #[inline(always)]
    fn abs(self) -> F {
        lanes!(|l| self.0[l].abs())
    }
    #[inline(always)]
    fn sel(m: M, a: F, b: F) -> F {
        lanes!(|l| if m.0[l] { a.0[l] } else { b.0[l] })
    }
    #[inline(always)]
    fn gt(self, o: F) -> M {
        mask!(|l| self.0[l] > o.0[l])
    }
    #[inline(always)]
    fn ge(self, o: F) -> M {
        mask!(|l| self.0[l] >= o.0[l])
    }
    #[inline(always)]
    fn lt(self, o: F) -> M {
        mask!(|l| self.0[l] < o.0[l])
    }
    #[inline(always)]
    fn ne(self, o: F) -> M {
        mask!(|l| self.0[l] != o.0[l])
    }
    #[inline(always)]
    fn eq(self, o: F) -> M {
        mask!(|l| self.0[l] == o.0[l])
    }
}

impl M {
    #[inline(always)]
    fn and(self, o: M) -> M {
        mask!(|l| self.0[l] && o.0[l])
    }
    #[inline(always)]
    fn or(self, o: M) -> M {
        mask!(|l| self.0[l] || o.0[l])
    }
    #[inline(always)]
    fn not(self) -> M {
        mask!(|l| !self.0[l])
    }
    /// True if any lane is set.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().any(|&b| b)
    }
}

/// Three-vectors of four lanes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct V {
    /// x lanes.
    pub x: F,
    /// y lanes.
    pub y: F,
    /// z lanes.
    pub z: F,
}

impl Add for V {
    type Output = V;
    #[inline(always)]
    fn add(self, o: V) -> V {
        V {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
}
impl Sub for V {
    type Output = V;
    #[inline(always)]
    fn sub(self, o: V) -> V {
        V {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
}

impl V {
    #[inline(always)]
    fn s(self, k: F) -> V {
        V {
            x: self.x * k,
            y: self.y * k,
            z: self.z * k,
        }
    }
    #[inline(always)]
    fn neg(self) -> V {
        V {
            x: -self.x,
            y: -self.y,
            z: -self.z,
        }
    }
    #[inline(always)]
    fn dot(self, o: V) -> F {
        // (x * x) + (y * y) + (z * z), as glam does.
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline(always)]
    fn cross(self, o: V) -> V {
        V {
            x: self.y * o.z - o.y * self.z,
            y: self.z * o.x - o.z * self.x,
            z: self.x * o.y - o.x * self.y,
        }
    }
    #[inline(always)]
    fn sel(m: M, a: V, b: V) -> V {
        V {
            x: F::sel(m, a.x, b.x),
            y: F::sel(m, a.y, b.y),
            z: F::sel(m, a.z, b.z),
        }
    }
    #[inline(always)]
    fn is_zero(self) -> M {
        let z = F::splat(0.0);
        self.x.eq(z).and(self.y.eq(z)).and(self.z.eq(z))
    }
}

/// Inputs of four pairs.
#[derive(Clone, Copy, Debug, Default)]
pub struct LaneIn {
    /// Centre of i.
    pub xi: V,
    /// Centre of j (image shift included).
    pub xj: V,
    /// Velocity of i.
    pub vi: V,
    /// Velocity of j.
    pub vj: V,
    /// Spin of i.
    pub wi: V,
    /// Spin of j.
    pub wj: V,
    /// Radius of i.
    pub ri: F,
    /// Radius of j.
    pub rj: F,
    /// Normal stiffness of i.
    pub kni: F,
    /// Normal stiffness of j.
    pub knj: F,
    /// Shear stiffness of i.
    pub ksi: F,
    /// Shear stiffness of j.
    pub ksj: F,
    /// Friction of i.
    pub mui: F,
    /// Friction of j.
    pub muj: F,
    /// Mass of i.
    pub mi: F,
    /// Mass of j.
    pub mj: F,
    /// Stored shear force.
    pub fs: V,
    /// Normal of the last step (zero: none).
    pub n_prev: V,
}

/// Bond inputs of four pairs (used when `bonded`).
#[derive(Clone, Copy, Debug, Default)]
pub struct BondIn {
    /// R_bar.
    pub radius: F,
    /// kn_bar.
    pub kn: F,
    /// ks_bar.
    pub ks: F,
    /// sigma_bar.
    pub tensile: F,
    /// tau_bar.
    pub shear: F,
    /// Normal force.
    pub fn_: F,
    /// Shear force.
    pub fs: V,
    /// Twist moment.
    pub mn: F,
    /// Bending moment.
    pub ms: V,
}

/// Outputs of four pairs.
#[derive(Clone, Copy, Debug, Default)]
pub struct LaneOut {
    /// Force on j.
    pub f: V,
    /// Moment on i.
    pub ti: V,
    /// Moment on j.
    pub tj: V,
    /// New stored shear force.
    pub fs: V,
    /// New normal.
    pub n: V,
    /// Bond state after the step (bonded only).
    pub bond: BondIn,
    /// Bond broke in tension.
    pub tension: M,
    /// Bond broke in shear.
    pub shear: M,
}

/// The contact plane's rotation for four lanes.
struct Rot {
    c: V,
    d: F,
    k: F,
    n: V,
    cos_t: F,
    sin_t: F,
    tilt: M,
    twist: M,
}

impl Rot {
    #[inline(always)]
    fn apply_in_plane(&self, v: V) -> V {
        let rot = v.s(self.d) + self.c.cross(v) + self.c.s(self.c.dot(v) * self.k);
        let mut v = V::sel(self.tilt, rot, v);
        v = v - self.n.s(self.n.dot(v));
        let tw = v.s(self.cos_t) + self.n.cross(v).s(self.sin_t);
        V::sel(self.twist, tw, v)
    }
}

#[inline(always)]
fn series(a: F, b: F) -> F {
    let s = a + b;
    let prod = (a * b).div(s);
    let other = F::sel(s.gt(F::splat(0.0)), prod, F::splat(0.0));
    F::sel(a.eq(b), F::splat(0.5) * a, other)
}

/// Evaluate four pairs; `bond` holds the bonds of bonded groups. Returns `None` when a lane
/// needs the general path (a twist angle too large for the short series); nothing has been
/// changed then.
#[inline(always)]
pub fn pairs4(inp: &LaneIn, bond: Option<&BondIn>, law: &ContactLaw, dt: f64) -> Option<LaneOut> {
    let zero = F::splat(0.0);
    let half = F::splat(0.5);
    let dtv = F::splat(dt);
    let d = inp.xj - inp.xi;
    let dist2 = d.dot(d);
    let dist = dist2.sqrt();
    let inv = F::splat(1.0).div(dist);
    let n = V::sel(
        dist.gt(zero),
        d.s(inv),
        V {
            x: zero,
            y: zero,
            z: F::splat(1.0),
        },
    );
    let sum_r = inp.ri + inp.rj;
    let overlap = sum_r - dist;
    let li = inp.ri - half * overlap;
    let lj = inp.rj - half * overlap;
    let dv = inp.vj - inp.vi - (inp.wi.s(li) + inp.wj.s(lj)).cross(n);
    let has_prev = inp.n_prev.is_zero().not();
    let angle = half * (inp.wi + inp.wj).dot(n) * dtv;
    if angle.abs().ge(F::splat(2e-3)).and(has_prev).any() {
        return None;
    }
    // Rotation (as PlaneRotation::new).
    let c = inp.n_prev.cross(n);
    let dd = inp.n_prev.dot(n);
    let tilt = has_prev
        .and(c.is_zero().not())
        .and(dd.gt(F::splat(-1.0 + 1e-12)));
    let u = half * (F::splat(1.0) - dd);
    let one = F::splat(1.0);
    let poly = half * (one + u * (one + u * (one + u * (one + u))));
    let exact = one.div(one + dd);
    let k = F::sel(tilt, F::sel(u.lt(F::splat(1e-4)), poly, exact), zero);
    let x2 = angle * angle;
    let sin_t = angle
        * (one
            - x2 * F::splat(1.0 / 6.0)
                * (one - x2 * F::splat(1.0 / 20.0) * (one - x2 * F::splat(1.0 / 42.0))));
    let cos_t =
        one - x2 * half * (one - x2 * F::splat(1.0 / 12.0) * (one - x2 * F::splat(1.0 / 30.0)));
    let rot = Rot {
        c,
        d: dd,
        k,
        n,
        cos_t,
        sin_t,
        tilt,
        twist: has_prev.and(angle.ne(zero)),
    };

    // Linear contact.
    let touch = overlap.gt(zero);
    let kn = series(inp.kni, inp.knj);
    let ks = series(inp.ksi, inp.ksj);
    let mu = inp.mui.min(inp.muj);
    let (cn, cs) = match law.dashpot {
        Dashpot::None => (zero, zero),
        Dashpot::Absolute { cn, cs } => (F::splat(cn), F::splat(cs)),
        Dashpot::Critical { beta_n, beta_s } => {
            let m = (inp.mi * inp.mj).div(inp.mi + inp.mj);
            (
                F::splat(2.0 * beta_n) * (m * kn).sqrt(),
                F::splat(2.0 * beta_s) * (m * ks).sqrt(),
            )
        }
    };
    let vn = dv.dot(n);
    let vs = dv - n.s(vn);
    let f_spring = kn * overlap.max0() + zero;
    let f_dash = -cn * vn;
    let mut fn_total = f_spring + f_dash;
    if law.mode == DashpotMode::NoTension {
        fn_total = F::sel(fn_total.lt(zero), zero, fn_total);
    }
    let fs_rot = rot.apply_in_plane(inp.fs);
    let fs_trial = fs_rot - vs.s(ks * dtv);
    let cap = mu * fn_total.max0();
    let fs2 = fs_trial.dot(fs_trial);
    let sliding = fs2.gt(cap * cap);
    let scale = F::sel(fs2.gt(zero), cap.div(fs2.sqrt()), zero);
    let fs = V::sel(sliding, fs_trial.s(scale), fs_trial);
    let dsh = vs.neg().s(cs);
    let tot = fs + dsh;
    let t2 = tot.dot(tot);
    let clipped = tot.s(cap.div(t2.sqrt())) - fs;
    let dsh = V::sel(t2.gt(cap * cap), clipped, dsh);
    let fs_dash = V::sel(sliding, V::default(), dsh);
    let f_contact = n.s(fn_total) + fs + fs_dash;
    let zv = V::default();
    let mut out = LaneOut {
        f: V::sel(touch, f_contact, zv),
        fs: V::sel(touch, fs, zv),
        n,
        ..LaneOut::default()
    };
    let mut m = zv;
    if let Some(b) = bond {
        let pi = F::splat(std::f64::consts::PI);
        let a = pi * b.radius * b.radius;
        let r2 = b.radius * b.radius;
        let inertia = F::splat(0.25) * pi * (r2 * r2);
        let polar = F::splat(2.0) * inertia;
        let dth = (inp.wj - inp.wi).s(dtv);
        let dth_n = dth.dot(n);
        let dth_s = dth - n.s(dth_n);
        let fn_ = b.fn_ - b.kn * a * vn * dtv;
        let fsb = rot.apply_in_plane(b.fs) - vs.s(b.ks * a * dtv);
        let mn = b.mn - b.ks * polar * dth_n;
        let ms = rot.apply_in_plane(b.ms) - dth_s.s(b.kn * inertia);
        let sigma = (-fn_).div(a) + (ms.dot(ms).sqrt() * b.radius).div(inertia);
        let tension = sigma.ge(b.tensile);
        let tau = fsb.dot(fsb).sqrt().div(a) + (mn.abs() * b.radius).div(polar);
        let shear = tension.not().and(tau.ge(b.shear));
        let broke = tension.or(shear);
        let fb = n.s(fn_) + fsb;
        let mb = n.s(mn) + ms;
        out.f = out.f + V::sel(broke, zv, fb);
        m = V::sel(broke, zv, mb);
        out.bond = BondIn {
            fn_,
            fs: fsb,
            mn,
            ms,
            ..*b
        };
        out.tension = tension;
        out.shear = shear;
    }
    let nf = n.cross(out.f);
    out.ti = nf.s(-li) - m;
    out.tj = nf.s(-lj) + m;
    Some(out)
}
