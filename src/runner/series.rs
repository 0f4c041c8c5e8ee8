//! The time series of a run and the pass statistics of the travelling tool.

use crate::engine::World;
use crate::scenario::build::ToolMeta;
use glam::DVec3;

/// One row: interval means of the loads since the previous row.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Time at the end of the interval [s].
    pub t_s: f64,
    /// Per part (in column order): force [N] and moment [N m].
    pub parts: Vec<(DVec3, DVec3)>,
    /// Draft of the travelling tool [N].
    pub draft_n: f64,
    /// Vertical force [N].
    pub vertical_n: f64,
    /// Lateral force [N].
    pub lateral_n: f64,
    /// Kinetic energy at the end of the interval [J].
    pub ke_j: f64,
    /// Bonds broken so far.
    pub bonds_broken: usize,
    /// Torque of the travelling tool about its shaft [N m] (0 for a tool that does not turn).
    pub shaft_torque_nm: f64,
}

/// Index of the shaft torque in the pass statistics (after draft, vertical, lateral).
pub const SHAFT_TORQUE: usize = 3;

/// What a [`PassStats`] mean is taken over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeanWindow {
    /// The complete passes.
    WholePasses,
    /// No pass is complete: every step from the first pass's start to the end of the run
    /// (the travel after the tool's entry, without its lead-in).
    AfterEntry,
    /// The run ended before the first pass began: every step of the run.
    WholeRun,
}

impl MeanWindow {
    /// The name written to `result.json` (`over`).
    pub fn as_str(self) -> &'static str {
        match self {
            MeanWindow::WholePasses => "whole_passes",
            MeanWindow::AfterEntry => "after_entry",
            MeanWindow::WholeRun => "whole_run",
        }
    }
}

/// Mean, between-pass std and number of complete passes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassStats {
    /// Mean over complete passes; with none, over the travel after entry (see `over`).
    pub mean: f64,
    /// Sample std between pass means (0 with fewer than 2 passes).
    pub std: f64,
    /// Complete passes.
    pub passes: usize,
    /// What the mean is taken over.
    pub over: MeanWindow,
}

/// Accumulates loads every step and keeps rows.
#[derive(Clone, Debug)]
pub struct TimeSeries {
    /// Column names of the parts, `(tool, part)` indices.
    pub part_index: Vec<(usize, usize)>,
    /// Part names.
    pub part_names: Vec<String>,
    /// Rows.
    pub rows: Vec<Row>,
    /// The travelling tool, if any.
    pub primary: Option<usize>,
    travel: DVec3,
    pass_time: f64,
    start_s: f64,
    acc: Vec<(DVec3, DVec3)>,
    acc_n: u64,
    total: Vec<(DVec3, DVec3)>,
    total_n: u64,
    torque_axis: Option<DVec3>,
    /// Parts of the travelling tool, indices into `part_index`.
    primary_parts: Vec<usize>,
    pass_sums: Vec<Vec<f64>>,
    pass_counts: Vec<u64>,
    sum_dvl: Vec<f64>,
    elapsed: f64,
    last_dt: f64,
}

impl TimeSeries {
    /// A series for the world's tools.
    pub fn new(world: &World, metas: &[ToolMeta]) -> Self {
        let mut part_index = Vec::new();
        let mut part_names = Vec::new();
        for (t, tool) in world.tools.iter().enumerate() {
            for (p, part) in tool.parts.iter().enumerate() {
                part_index.push((t, p));
                part_names.push(part.name.clone());
            }
        }
        let primary = metas
            .iter()
            .position(|m| m.travel.is_some() && m.speed_m_s > 0.0);
        let (travel, pass_time, start_s) = match primary {
            Some(k) => (
                metas[k].travel.unwrap_or(DVec3::X),
                metas[k].pass_length_m / metas[k].speed_m_s,
                metas[k].pass_start_s,
            ),
            None => (DVec3::X, f64::INFINITY, 0.0),
        };
        let torque_axis = primary.and_then(|k| metas[k].torque_axis);
        let primary_parts: Vec<usize> = match primary {
            Some(k) => (0..part_index.len())
                .filter(|&i| part_index[i].0 == k)
                .collect(),
            None => Vec::new(),
        };
        let width = 4 + 3 * primary_parts.len();
        let np = part_index.len();
        Self {
            part_index,
            part_names,
            rows: Vec::new(),
            primary,
            travel,
            pass_time,
            start_s,
            acc: vec![(DVec3::ZERO, DVec3::ZERO); np],
            acc_n: 0,
            total: vec![(DVec3::ZERO, DVec3::ZERO); np],
            total_n: 0,
            torque_axis,
            primary_parts,
            pass_sums: Vec::new(),
            pass_counts: Vec::new(),
            sum_dvl: vec![0.0; width],
            elapsed: 0.0,
            last_dt: 0.0,
        }
    }

    /// Draft, vertical and lateral force of a force on the travelling tool [N]. The draft is
    /// `0 - F . t` rather than `-(F . t)`, so no force reads as a draft of -0.
    pub fn components(&self, f: DVec3) -> [f64; 3] {
        let t = self.travel;
        [0.0 - f.dot(t), f.z, f.dot(DVec3::Z.cross(t))]
    }

    /// Whether the travelling tool turns (its shaft torque is reported).
    pub fn has_shaft_torque(&self) -> bool {
        self.torque_axis.is_some()
    }

    /// The quantities pass statistics are kept of: draft, vertical, lateral, shaft torque,
    /// then draft, vertical, lateral of each part of the travelling tool.
    fn pass_quantities(&self, world: &World) -> Vec<f64> {
        let Some(k) = self.primary else {
            return Vec::new();
        };
        let loads = &world.part_loads[k];
        let f: DVec3 = loads.iter().map(|l| l.force).sum();
        let m: DVec3 = loads.iter().map(|l| l.torque).sum();
        let c = self.components(f);
        let mut q = vec![c[0], c[1], c[2], self.torque_axis.map_or(0.0, |a| m.dot(a))];
        for &i in &self.primary_parts {
            let (t, p) = self.part_index[i];
            q.extend_from_slice(&self.components(world.part_loads[t][p].force));
        }
        q
    }

    /// Add the current step's loads.
    pub fn accumulate(&mut self, world: &World) {
        for (k, &(t, p)) in self.part_index.iter().enumerate() {
            let l = &world.part_loads[t][p];
            self.acc[k].0 += l.force;
            self.acc[k].1 += l.torque;
            self.total[k].0 += l.force;
            self.total[k].1 += l.torque;
        }
        self.acc_n += 1;
        self.total_n += 1;
        if self.primary.is_some() {
            let c = self.pass_quantities(world);
            for (s, v) in self.sum_dvl.iter_mut().zip(&c) {
                *s += v;
            }
            let since = world.time - self.start_s;
            self.elapsed = since;
            self.last_dt = world.dt_info.dt;
            if since >= 0.0 && self.pass_time.is_finite() {
                let k = (since / self.pass_time) as usize;
                if self.pass_sums.len() <= k {
                    self.pass_sums.resize(k + 1, vec![0.0; c.len()]);
                    self.pass_counts.resize(k + 1, 0);
                }
                for (s, v) in self.pass_sums[k].iter_mut().zip(&c) {
                    *s += v;
                }
                self.pass_counts[k] += 1;
            }
        }
    }

    /// Close the interval into a row.
    pub fn push_row(&mut self, world: &World) -> Row {
        let n = self.acc_n.max(1) as f64;
        let parts: Vec<(DVec3, DVec3)> = self.acc.iter().map(|(f, t)| (*f / n, *t / n)).collect();
        let f: DVec3 = match self.primary {
            Some(k) => self
                .part_index
                .iter()
                .zip(&parts)
                .filter(|((t, _), _)| *t == k)
                .map(|(_, (f, _))| *f)
                .sum(),
            None => DVec3::ZERO,
        };
        let c = self.components(f);
        let torque = match (self.primary, self.torque_axis) {
            (Some(k), Some(a)) => self
                .part_index
                .iter()
                .zip(&parts)
                .filter(|((t, _), _)| *t == k)
                .map(|(_, (_, m))| m.dot(a))
                .sum(),
            _ => 0.0,
        };
        let row = Row {
            t_s: world.time,
            parts,
            draft_n: c[0],
            vertical_n: c[1],
            lateral_n: c[2],
            ke_j: world.balls.kinetic_energy(),
            bonds_broken: world.breaks.len(),
            shaft_torque_nm: torque,
        };
        for a in &mut self.acc {
            *a = (DVec3::ZERO, DVec3::ZERO);
        }
        self.acc_n = 0;
        self.rows.push(row.clone());
        row
    }

    /// Mean force and moment per part over the whole run.
    pub fn part_means(&self) -> Vec<(DVec3, DVec3)> {
        let n = self.total_n.max(1) as f64;
        self.total.iter().map(|(f, t)| (*f / n, *t / n)).collect()
    }

    /// Pass statistics of the draft, vertical and lateral force of part `p` of the
    /// travelling tool (in its part order), `which` 0, 1, 2.
    pub fn part_pass_stats(&self, p: usize, which: usize) -> PassStats {
        self.pass_stats(4 + 3 * p + which)
    }

    /// Names of the travelling tool's parts.
    pub fn primary_part_names(&self) -> Vec<&str> {
        self.primary_parts
            .iter()
            .map(|&i| self.part_names[i].as_str())
            .collect()
    }

    /// Pass statistics of draft (0), vertical (1), lateral (2) force and shaft torque
    /// ([`SHAFT_TORQUE`]).
    pub fn pass_stats(&self, which: usize) -> PassStats {
        // A pass is complete when the run covered its whole travel.
        let covered = ((self.elapsed + 0.5 * self.last_dt) / self.pass_time).floor();
        let full = if covered.is_finite() && covered > 0.0 {
            (covered as usize).min(self.pass_counts.len())
        } else {
            0
        };
        let means: Vec<f64> = (0..full)
            .filter(|&k| self.pass_counts[k] > 0)
            .map(|k| self.pass_sums[k][which] / self.pass_counts[k] as f64)
            .collect();
        if means.is_empty() {
            // No pass is complete: the steps after the first pass's start, if any, rather
            // than a mean diluted by the lead-in (a tine outside the soil, or entering it).
            let n: u64 = self.pass_counts.iter().sum();
            if n > 0 {
                let sum: f64 = self.pass_sums.iter().map(|p| p[which]).sum();
                return PassStats {
                    mean: sum / n as f64,
                    std: 0.0,
                    passes: 0,
                    over: MeanWindow::AfterEntry,
                };
            }
            return PassStats {
                mean: self.sum_dvl[which] / self.total_n.max(1) as f64,
                std: 0.0,
                passes: 0,
                over: MeanWindow::WholeRun,
            };
        }
        let m = means.iter().sum::<f64>() / means.len() as f64;
        let std = if means.len() > 1 {
            (means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64).sqrt()
        } else {
            0.0
        };
        PassStats {
            mean: m,
            std,
            passes: means.len(),
            over: MeanWindow::WholePasses,
        }
    }

    /// The CSV text: a header with units, one line per row.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("t_s");
        for name in &self.part_names {
            for c in ["fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm"] {
                s.push_str(&format!(",{name}_{c}"));
            }
        }
        s.push_str(",draft_n,vertical_n,lateral_n,ke_j,bonds_broken");
        if self.has_shaft_torque() {
            s.push_str(",shaft_torque_nm");
        }
        s.push('\n');
        for r in &self.rows {
            s.push_str(&format!("{:.9e}", r.t_s));
            for (f, t) in &r.parts {
                for x in [f.x, f.y, f.z, t.x, t.y, t.z] {
                    s.push_str(&format!(",{x:.9e}"));
                }
            }
            s.push_str(&format!(
                ",{:.9e},{:.9e},{:.9e},{:.9e},{}",
                r.draft_n, r.vertical_n, r.lateral_n, r.ke_j, r.bonds_broken
            ));
            if self.has_shaft_torque() {
                s.push_str(&format!(",{:.9e}", r.shaft_torque_nm));
            }
            s.push('\n');
        }
        s
    }
}
