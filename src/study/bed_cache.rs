//! The on-disk cache of settled beds, shared by every `soilbin` process of a user (and by
//! the service's workers): `<dir>/beds/<hash>.bed` holds the balls bit for bit,
//! `<hash>.json` what was measured and the definition the hash was made from.
//!
//! Concurrent builders of the same bed meet at a lock file: the first builds, the others
//! wait for its result. Files are written beside their final name and renamed into place,
//! so a reader never sees half a bed. Beyond the size cap the least recently used beds go.

use crate::scenario::bed::{BedBall, BedReport, BedSnapshot};
use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

const MAGIC: &[u8; 8] = b"SOILBED1";

/// Default cap of the cache [bytes] (2 GiB).
pub const DEFAULT_CAP_BYTES: u64 = 2 << 30;

/// A cache folder.
#[derive(Clone, Debug)]
pub struct BedCache {
    dir: PathBuf,
    cap_bytes: u64,
}

/// One cached bed, as `soilbin cache list` shows it.
#[derive(Clone, Debug)]
pub struct CacheEntry {
    /// The bed's hash.
    pub hash: String,
    /// Balls.
    pub balls: usize,
    /// Bytes on disk (both files).
    pub bytes: u64,
    /// Last use.
    pub modified: SystemTime,
    /// Name of the scenario that built it.
    pub scenario: String,
}

/// The per-user default folder: `$SOILBIN_CACHE_DIR`, else `$XDG_CACHE_HOME/soilbin`, else
/// `~/.cache/soilbin`, else a folder in the system's temporary directory.
pub fn default_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("SOILBIN_CACHE_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(d).join("soilbin");
    }
    if let Some(h) = std::env::var_os("HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(h).join(".cache").join("soilbin");
    }
    std::env::temp_dir().join("soilbin-cache")
}

fn io(path: &Path, e: std::io::Error) -> String {
    format!("bed cache {}: {e}", path.display())
}

fn pid_alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new(&format!("/proc/{pid}")).exists()
    } else {
        true
    }
}

impl BedCache {
    /// A cache in `dir` (created on first use) with the default size cap.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            cap_bytes: DEFAULT_CAP_BYTES,
        }
    }

    /// The same with a size cap [bytes].
    pub fn with_cap(mut self, cap_bytes: u64) -> Self {
        self.cap_bytes = cap_bytes;
        self
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn beds(&self) -> PathBuf {
        self.dir.join("beds")
    }

    fn bed_path(&self, hash: &str) -> PathBuf {
        self.beds().join(format!("{hash}.bed"))
    }

    fn meta_path(&self, hash: &str) -> PathBuf {
        self.beds().join(format!("{hash}.json"))
    }

    /// Load a bed, if cached (and mark it used).
    pub fn load(&self, hash: &str) -> Result<Option<BedSnapshot>, String> {
        if !is_hash(hash) {
            return Err(format!("`{hash}` is not a bed hash"));
        }
        let bp = self.bed_path(hash);
        let mut f = match fs::File::open(&bp) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&bp, e)),
        };
        let mut bytes = Vec::new();
        f.read_to_end(&mut bytes).map_err(|e| io(&bp, e))?;
        let balls = decode(&bytes).ok_or_else(|| format!("bed cache {}: damaged", bp.display()))?;
        let mp = self.meta_path(hash);
        let meta: serde_json::Value =
            serde_json::from_slice(&fs::read(&mp).map_err(|e| io(&mp, e))?)
                .map_err(|e| format!("bed cache {}: {e}", mp.display()))?;
        let mut report: BedReport = serde_json::from_value(meta["report"].clone())
            .map_err(|e| format!("bed cache {}: {e}", mp.display()))?;
        if report.balls != balls.len() {
            return Err(format!("bed cache {}: ball count mismatch", bp.display()));
        }
        report.build_wall_s = 0.0;
        if let Ok(f) = fs::File::options().append(true).open(&bp) {
            let _ = f.set_modified(SystemTime::now());
        }
        Ok(Some(BedSnapshot {
            hash: hash.to_string(),
            balls,
            report,
        }))
    }

    /// Store a bed with the definition its hash came from, then keep the cache under its cap.
    pub fn store(
        &self,
        bed: &BedSnapshot,
        definition: &serde_json::Value,
        scenario: &str,
    ) -> Result<(), String> {
        let dir = self.beds();
        fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let meta = serde_json::json!({
            "hash": bed.hash,
            "scenario": scenario,
            "definition": definition,
            "report": bed.report,
        });
        let tmp_suffix = format!(
            "tmp.{}.{:?}",
            std::process::id(),
            std::thread::current().id()
        );
        let mp = self.meta_path(&bed.hash);
        let mtmp = mp.with_extension(format!("json.{tmp_suffix}"));
        write_file(
            &mtmp,
            serde_json::to_string_pretty(&meta)
                .unwrap_or_default()
                .as_bytes(),
        )?;
        fs::rename(&mtmp, &mp).map_err(|e| io(&mp, e))?;
        let bp = self.bed_path(&bed.hash);
        let btmp = bp.with_extension(format!("bed.{tmp_suffix}"));
        write_file(&btmp, &encode(&bed.balls))?;
        fs::rename(&btmp, &bp).map_err(|e| io(&bp, e))?;
        self.evict(Some(&bed.hash))
    }

    /// The cached bed `hash`, or the one `build` makes; concurrent callers (threads or
    /// processes) with the same hash build it once. `build` returns None when it was
    /// stopped (cancelled or unstable): nothing is stored.
    pub fn get_or_build<E>(
        &self,
        hash: &str,
        definition: &serde_json::Value,
        scenario: &str,
        mut build: impl FnMut() -> Result<Option<BedSnapshot>, E>,
    ) -> Result<Result<Option<(BedSnapshot, bool)>, E>, String> {
        let dir = self.beds();
        fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let lock = dir.join(format!("{hash}.lock"));
        loop {
            if let Some(b) = self.load(hash)? {
                return Ok(Ok(Some((b, true))));
            }
            match fs::File::options().write(true).create_new(true).open(&lock) {
                Ok(mut f) => {
                    let _ = write!(f, "{}", std::process::id());
                    drop(f);
                    // Someone may have finished between our load and our lock.
                    let res = match self.load(hash) {
                        Ok(Some(b)) => Ok(Ok(Some((b, true)))),
                        Ok(None) => match build() {
                            Ok(Some(b)) => self
                                .store(&b, definition, scenario)
                                .map(|_| Ok(Some((b, false)))),
                            Ok(None) => Ok(Ok(None)),
                            Err(e) => Ok(Err(e)),
                        },
                        Err(e) => Err(e),
                    };
                    let _ = fs::remove_file(&lock);
                    return res;
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    // Wait for the builder; take over a lock whose process is gone.
                    let stale = fs::read_to_string(&lock)
                        .ok()
                        .and_then(|t| t.trim().parse::<u32>().ok())
                        .is_some_and(|pid| pid != std::process::id() && !pid_alive(pid));
                    let old = fs::metadata(&lock)
                        .and_then(|m| m.modified())
                        .ok()
                        .and_then(|t| t.elapsed().ok())
                        .is_some_and(|age| age > Duration::from_secs(6 * 3600));
                    if stale || old {
                        let _ = fs::remove_file(&lock);
                        continue;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                Err(e) => return Err(io(&lock, e)),
            }
        }
    }

    /// The cached beds, most recently used first.
    pub fn list(&self) -> Result<Vec<CacheEntry>, String> {
        let dir = self.beds();
        let rd = match fs::read_dir(&dir) {
            Ok(r) => r,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io(&dir, e)),
        };
        let mut out = Vec::new();
        for e in rd.flatten() {
            let p = e.path();
            if p.extension().and_then(|x| x.to_str()) != Some("bed") {
                continue;
            }
            let Some(hash) = p.file_stem().and_then(|s| s.to_str()).map(str::to_string) else {
                continue;
            };
            let md = e.metadata().map_err(|e| io(&p, e))?;
            let mp = self.meta_path(&hash);
            let meta: serde_json::Value = fs::read(&mp)
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok())
                .unwrap_or_default();
            let mbytes = fs::metadata(&mp).map(|m| m.len()).unwrap_or(0);
            out.push(CacheEntry {
                balls: meta["report"]["balls"].as_u64().unwrap_or(0) as usize,
                scenario: meta["scenario"].as_str().unwrap_or("").to_string(),
                hash,
                bytes: md.len() + mbytes,
                modified: md.modified().unwrap_or(SystemTime::UNIX_EPOCH),
            });
        }
        out.sort_by(|a, b| b.modified.cmp(&a.modified).then(a.hash.cmp(&b.hash)));
        Ok(out)
    }

    /// Delete every cached bed; returns how many.
    pub fn clear(&self) -> Result<usize, String> {
        let list = self.list()?;
        for e in &list {
            self.remove(&e.hash)?;
        }
        Ok(list.len())
    }

    fn remove(&self, hash: &str) -> Result<(), String> {
        for p in [self.bed_path(hash), self.meta_path(hash)] {
            match fs::remove_file(&p) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(io(&p, e)),
            }
        }
        Ok(())
    }

    /// Drop least recently used beds until the cache fits its cap (never `keep`).
    fn evict(&self, keep: Option<&str>) -> Result<(), String> {
        let list = self.list()?;
        let mut total: u64 = list.iter().map(|e| e.bytes).sum();
        for e in list.iter().rev() {
            if total <= self.cap_bytes {
                break;
            }
            if Some(e.hash.as_str()) == keep {
                continue;
            }
            self.remove(&e.hash)?;
            total -= e.bytes;
        }
        Ok(())
    }
}

fn is_hash(h: &str) -> bool {
    !h.is_empty() && h.len() <= 64 && h.bytes().all(|b| b.is_ascii_hexdigit())
}

fn write_file(p: &Path, bytes: &[u8]) -> Result<(), String> {
    let mut f = fs::File::create(p).map_err(|e| io(p, e))?;
    f.write_all(bytes).map_err(|e| io(p, e))?;
    f.sync_all().map_err(|e| io(p, e))
}

fn encode(balls: &[BedBall]) -> Vec<u8> {
    let mut out = Vec::with_capacity(16 + balls.len() * 88);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(balls.len() as u64).to_le_bytes());
    for b in balls {
        for x in b
            .pos
            .iter()
            .chain(&b.vel)
            .chain(&b.omega)
            .chain([&b.radius, &b.density])
        {
            out.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
    out
}

fn decode(bytes: &[u8]) -> Option<Vec<BedBall>> {
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return None;
    }
    let n = u64::from_le_bytes(bytes[8..16].try_into().ok()?) as usize;
    if bytes.len() != 16 + n.checked_mul(88)? {
        return None;
    }
    let f = |k: usize| f64::from_bits(u64::from_le_bytes(bytes[k..k + 8].try_into().unwrap()));
    Some(
        (0..n)
            .map(|i| {
                let o = 16 + i * 88;
                let g = |j: usize| f(o + 8 * j);
                BedBall {
                    pos: [g(0), g(1), g(2)],
                    vel: [g(3), g(4), g(5)],
                    omega: [g(6), g(7), g(8)],
                    radius: g(9),
                    density: g(10),
                }
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bed too small to have an interior has a NaN coordination number, which JSON holds
    /// as null: the cache must read it back, not call the bed damaged.
    #[test]
    fn a_cached_bed_with_a_nan_coordination_number_loads_again() {
        let dir = std::env::temp_dir().join(format!("soilbin-bed-nan-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let cache = BedCache::new(&dir);
        let hash = "0123456789abcdef0123456789abcdef";
        let bed = one_ball_bed(hash);
        cache
            .store(&bed, &serde_json::json!({"test": true}), "nan bed")
            .expect("store");
        let back = cache.load(hash).expect("loads").expect("present");
        assert_eq!(back.balls, bed.balls);
        assert!(back.report.coordination_number.is_nan());
        assert!(back.report.interior_porosity.is_nan());
        assert_eq!(back.report.surface_z_m, 0.02);
        let _ = fs::remove_dir_all(&dir);
    }

    /// Beyond its size cap the cache drops the least recently used beds (a load counts as a
    /// use), never the bed just stored: with room for two beds, storing a third after loading
    /// the first drops the second; with room for none, a stored bed stays alone.
    #[test]
    fn beyond_its_size_cap_the_cache_drops_the_least_recently_used_beds() {
        let dir = std::env::temp_dir().join(format!("soilbin-bed-cap-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let (a, b, c, d) = ("aaaa", "bbbb", "cccc", "dddd");
        let def = serde_json::json!({"test": true});
        let probe = BedCache::new(&dir);
        probe.store(&one_ball_bed(a), &def, "a").unwrap();
        let one = probe.list().unwrap()[0].bytes;
        let cache = BedCache::new(&dir).with_cap(2 * one + one / 2);
        cache.store(&one_ball_bed(b), &def, "b").unwrap();
        // Last uses set by hand, minutes apart (file times are coarse on some systems): a
        // before b; then the load of a makes it the most recent.
        let now = SystemTime::now();
        for (h, ago) in [(a, 300), (b, 200)] {
            let f = fs::File::options()
                .append(true)
                .open(cache.bed_path(h))
                .unwrap();
            f.set_modified(now - Duration::from_secs(ago)).unwrap();
        }
        assert!(cache.load(a).unwrap().is_some());
        cache.store(&one_ball_bed(c), &def, "c").unwrap();
        let mut kept: Vec<String> = cache.list().unwrap().into_iter().map(|e| e.hash).collect();
        kept.sort();
        assert_eq!(kept, vec![a.to_string(), c.to_string()]);
        assert!(
            cache.load(b).unwrap().is_none(),
            "the least recently used bed went"
        );
        let tiny = BedCache::new(&dir).with_cap(1);
        tiny.store(&one_ball_bed(d), &def, "d").unwrap();
        let kept: Vec<String> = tiny.list().unwrap().into_iter().map(|e| e.hash).collect();
        assert_eq!(kept, vec![d.to_string()]);
        let _ = fs::remove_dir_all(&dir);
    }

    /// A one-ball bed (too small for an interior: NaN porosity and coordination).
    fn one_ball_bed(hash: &str) -> BedSnapshot {
        BedSnapshot {
            hash: hash.to_string(),
            balls: vec![BedBall {
                pos: [0.0, 0.0, 0.01],
                vel: [0.0; 3],
                omega: [0.0; 3],
                radius: 0.01,
                density: 2650.0,
            }],
            report: BedReport {
                balls: 1,
                poured: 1,
                deleted: 0,
                floor_z_m: 0.0,
                surface_z_m: 0.02,
                depth_m: 0.02,
                interior_porosity: f64::NAN,
                bulk_density_kg_m3: f64::NAN,
                coordination_number: f64::NAN,
                interior_lo_m: [0.0; 3],
                interior_hi_m: [0.0; 3],
                target_porosity: None,
                target_met: None,
                settle_time_s: 0.1,
                settle_steps: 10,
                converged: true,
                ke_per_ball_j: 0.0,
                unbalanced_ratio: 0.0,
                build_wall_s: 0.5,
                warnings: Vec::new(),
                solid_fraction_profile: Vec::new(),
            },
        }
    }
}
