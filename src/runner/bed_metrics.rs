//! What a settled bed is made of: its solid-fraction profile, its surface, the porosity of
//! its interior and its coordination number. Volumes are exact for balls wholly inside a
//! region and integrated by Gauss-Legendre quadrature for balls cut by its boundary.

use crate::engine::World;
use glam::DVec3;
use std::f64::consts::PI;

/// Volume of a ball of radius `r` centred at height `zc` between the planes `z1 < z2` [m^3].
pub fn slab_volume(zc: f64, r: f64, z1: f64, z2: f64) -> f64 {
    let a = z1.max(zc - r) - zc;
    let b = z2.min(zc + r) - zc;
    if b <= a {
        return 0.0;
    }
    PI * (r * r * (b - a) - (b * b * b - a * a * a) / 3.0)
}

/// 20-point Gauss-Legendre nodes and weights on [-1, 1] (positive half; symmetric), to
/// 17 digits.
#[allow(clippy::excessive_precision)]
const GL_X: [f64; 10] = [
    0.076_526_521_133_497_33,
    0.227_785_851_141_645_08,
    0.373_706_088_715_419_56,
    0.510_867_001_950_827_1,
    0.636_053_680_726_515,
    0.746_331_906_460_150_8,
    0.839_116_971_822_218_8,
    0.912_234_428_251_325_9,
    0.963_971_927_277_913_8,
    0.993_128_599_185_094_9,
];
#[allow(clippy::excessive_precision)]
const GL_W: [f64; 10] = [
    0.152_753_387_130_725_85,
    0.149_172_986_472_603_74,
    0.142_096_109_318_382_05,
    0.131_688_638_449_176_63,
    0.118_194_531_961_518_42,
    0.101_930_119_817_240_43,
    0.083_276_741_576_704_75,
    0.062_672_048_334_109_06,
    0.040_601_429_800_386_94,
    0.017_614_007_139_152_12,
];

fn gauss(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let (m, h) = (0.5 * (a + b), 0.5 * (b - a));
    let mut s = 0.0;
    for k in 0..10 {
        s += GL_W[k] * (f(m - h * GL_X[k]) + f(m + h * GL_X[k]));
    }
    s * h
}

/// Area of the disc of radius `r` centred at (cx, cy) inside the rectangle [m^2].
fn disc_rect_area(cx: f64, cy: f64, r: f64, lo: [f64; 2], hi: [f64; 2]) -> f64 {
    if r <= 0.0 {
        return 0.0;
    }
    if cx - r >= lo[0] && cx + r <= hi[0] && cy - r >= lo[1] && cy + r <= hi[1] {
        return PI * r * r;
    }
    let x1 = lo[0].max(cx - r);
    let x2 = hi[0].min(cx + r);
    gauss(x1, x2, |x| {
        let h = (r * r - (x - cx) * (x - cx)).max(0.0).sqrt();
        ((cy + h).min(hi[1]) - (cy - h).max(lo[1])).max(0.0)
    })
}

/// Volume of a ball inside an axis-aligned box [m^3].
pub fn ball_box_volume(c: DVec3, r: f64, lo: DVec3, hi: DVec3) -> f64 {
    if c.x - r >= hi.x || c.x + r <= lo.x || c.y - r >= hi.y || c.y + r <= lo.y {
        return 0.0;
    }
    let inside_xy = c.x - r >= lo.x && c.x + r <= hi.x && c.y - r >= lo.y && c.y + r <= hi.y;
    if inside_xy {
        return slab_volume(c.z, r, lo.z, hi.z);
    }
    let z1 = lo.z.max(c.z - r);
    let z2 = hi.z.min(c.z + r);
    // Split at the centre: the disc radius has a square-root kink at the poles only.
    let f = |z: f64| {
        let rr = (r * r - (z - c.z) * (z - c.z)).max(0.0).sqrt();
        disc_rect_area(c.x, c.y, rr, [lo.x, lo.y], [hi.x, hi.y])
    };
    if z1 < c.z && c.z < z2 {
        gauss(z1, c.z, f) + gauss(c.z, z2, f)
    } else {
        gauss(z1, z2, f)
    }
}

/// The measured state of a bed.
#[derive(Clone, Debug, PartialEq)]
pub struct BedMetrics {
    /// Surface height [m].
    pub surface_z: f64,
    /// Interior porosity [-].
    pub porosity: f64,
    /// Mean contacts per interior ball.
    pub coordination: f64,
    /// Interior region, lower corner [m].
    pub interior_lo: DVec3,
    /// Upper corner [m].
    pub interior_hi: DVec3,
    /// `[z, solid fraction]` per slice.
    pub profile: Vec<[f64; 2]>,
}

/// Slices a solid-fraction profile holds at most.
pub const MAX_PROFILE_SLICES: usize = 100_000;

/// Solid fraction in horizontal slices of thickness `h` over the bin `lo..hi` (x, y), from
/// `floor` up to the highest ball top; the slices are made thicker than `h` where `h` would
/// give more than [`MAX_PROFILE_SLICES`] (a ball far smaller than the span of the packing).
pub fn solid_fraction_profile(
    pos: &[DVec3],
    radius: &[f64],
    bin_lo: [f64; 2],
    bin_hi: [f64; 2],
    floor: f64,
    h: f64,
) -> Vec<[f64; 2]> {
    let top = pos
        .iter()
        .zip(radius)
        .map(|(p, r)| p.z + r)
        .fold(floor, f64::max);
    let h = h.max((top - floor) / MAX_PROFILE_SLICES as f64);
    let n = (((top - floor) / h).ceil() as usize).clamp(1, MAX_PROFILE_SLICES);
    let mut vol = vec![0.0; n];
    for (p, &r) in pos.iter().zip(radius) {
        let k0 = (((p.z - r - floor) / h).floor().max(0.0)) as usize;
        let k1 = ((((p.z + r - floor) / h).ceil()) as usize).min(n);
        for (k, v) in vol.iter_mut().enumerate().take(k1).skip(k0) {
            let z1 = floor + k as f64 * h;
            *v += slab_volume(p.z, r, z1, z1 + h);
        }
    }
    let area = (bin_hi[0] - bin_lo[0]) * (bin_hi[1] - bin_lo[1]);
    vol.iter()
        .enumerate()
        .map(|(k, v)| [floor + (k as f64 + 0.5) * h, v / (area * h)])
        .collect()
}

/// The surface: the highest height where the slice solid fraction still reaches half of
/// `bulk`, interpolated linearly between slice centres [m].
pub fn surface_height(profile: &[[f64; 2]], bulk: f64) -> f64 {
    let half = 0.5 * bulk;
    for k in (0..profile.len()).rev() {
        if profile[k][1] >= half {
            if k + 1 < profile.len() {
                let (z0, f0) = (profile[k][0], profile[k][1]);
                let (z1, f1) = (profile[k + 1][0], profile[k + 1][1]);
                return z0 + (f0 - half) / (f0 - f1).max(1e-300) * (z1 - z0);
            }
            return profile[k][0];
        }
    }
    profile.first().map(|p| p[0]).unwrap_or(0.0)
}

/// Measure a bed in the bin `bin_lo..bin_hi` (x, y) above `floor`.
pub fn measure(world: &World, bin_lo: [f64; 2], bin_hi: [f64; 2], floor: f64) -> BedMetrics {
    let pos = &world.balls.pos;
    let rad = &world.balls.radius;
    let rmax = rad.iter().copied().fold(0.0, f64::max);
    let rmin = rad.iter().copied().fold(f64::INFINITY, f64::min);
    let d = 2.0 * rmax;
    let h = 0.5 * rmin;
    let profile = solid_fraction_profile(pos, rad, bin_lo, bin_hi, floor, h);
    // Bulk first from the slices between two diameters above the floor and two below the
    // highest ball centre, then the surface from it.
    let top_c = pos.iter().map(|p| p.z).fold(floor, f64::max);
    let bulk_of = |z1: f64, z2: f64| {
        let v: Vec<f64> = profile
            .iter()
            .filter(|p| p[0] >= z1 && p[0] <= z2)
            .map(|p| p[1])
            .collect();
        if v.is_empty() {
            profile.iter().map(|p| p[1]).fold(0.0, f64::max)
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let bulk0 = bulk_of(floor + 2.0 * d, top_c - 2.0 * d);
    let surface_z = surface_height(&profile, bulk0);
    // Walls and periodic seams alike stay two diameters away (no images are counted).
    let lo = DVec3::new(bin_lo[0] + 2.0 * d, bin_lo[1] + 2.0 * d, floor + 2.0 * d);
    let mut hi = DVec3::new(
        bin_hi[0] - 2.0 * d,
        bin_hi[1] - 2.0 * d,
        surface_z - 2.0 * d,
    );
    if hi.z <= lo.z {
        hi.z = lo.z + h;
    }
    let vol: f64 = pos
        .iter()
        .zip(rad)
        .map(|(&p, &r)| ball_box_volume(p, r, lo, hi))
        .sum();
    let region = (hi - lo).x.max(0.0) * (hi - lo).y.max(0.0) * (hi - lo).z.max(0.0);
    let porosity = if region > 0.0 {
        1.0 - vol / region
    } else {
        f64::NAN
    };
    let inside = |p: DVec3| p.cmpge(lo).all() && p.cmple(hi).all();
    let mut contacts = vec![0u32; pos.len()];
    for k in 0..world.pairs.len() {
        if world.pair_overlap(k) > 0.0 {
            contacts[world.pairs.i[k] as usize] += 1;
            contacts[world.pairs.j[k] as usize] += 1;
        }
    }
    let (mut sum, mut cnt) = (0u64, 0u64);
    for (b, &c) in contacts.iter().enumerate() {
        if inside(pos[b]) {
            sum += u64::from(c);
            cnt += 1;
        }
    }
    BedMetrics {
        surface_z,
        porosity,
        coordination: if cnt > 0 {
            sum as f64 / cnt as f64
        } else {
            f64::NAN
        },
        interior_lo: lo,
        interior_hi: hi,
        profile,
    }
}
