//! Step 0 of the loop: the held-out split, made before anything else by a deterministic rule
//! that the report states. Held-out rows take no part in the adequacy check, the baseline
//! scatter, the signatures, the ranking or the fit; they are simulated only at the end.
//!
//! The split is by condition: all observables of a row go the same way, and so do all rows of
//! one condition (replicates).

use super::measured::{Condition, Depth};
use serde::{Deserialize, Serialize};

/// A rule that picks the held-out rows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SplitRule {
    /// Sort the distinct conditions by (depth, speed, offset) and hold out every `k`-th,
    /// starting at position `offset` (0-based), with all its rows (replicates stay together):
    /// an interleaved check of interpolation.
    EveryKth {
        /// Period (>= 2).
        k: usize,
        /// First held-out position in the sorted order (< k).
        offset: usize,
    },
    /// Hold out every row whose (representative) depth lies in `from_m..=to_m`: a contiguous
    /// block, a check of extrapolation in depth.
    DepthBlock {
        /// Top of the block [m].
        from_m: f64,
        /// Bottom of the block [m].
        to_m: f64,
    },
    /// Hold nothing out (then no effect can be accepted).
    None,
}

impl Default for SplitRule {
    /// Every third condition in (depth, speed, offset) order from the second, with its
    /// replicates: a third held out.
    fn default() -> Self {
        SplitRule::EveryKth { k: 3, offset: 1 }
    }
}

impl SplitRule {
    /// The rule in words, as the report prints it.
    pub fn describe(&self) -> String {
        match self {
            SplitRule::EveryKth { k, offset } => format!(
                "distinct conditions sorted by depth, then speed, then offset angle; every {} held out with all its rows (replicates together), starting at sorted position {offset} (0-based)",
                ordinal(*k)
            ),
            SplitRule::DepthBlock { from_m, to_m } => {
                format!(
                    "rows with depth in [{from_m}, {to_m}] m held out (a contiguous depth block)"
                )
            }
            SplitRule::None => "no rows held out".to_string(),
        }
    }
}

/// 2nd, 3rd, 4th, 11th, 21st, ...
fn ordinal(k: usize) -> String {
    let suffix = match (k % 10, k % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{k}{suffix}")
}

/// The rows on each side of the split (indices into the data set's rows, ascending).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// The rule used.
    pub rule: SplitRule,
    /// Rows the loop fits and ranks on.
    pub fitted: Vec<usize>,
    /// Rows kept out until the acceptance test.
    pub held_out: Vec<usize>,
}

impl Split {
    /// Whether row `i` is held out.
    pub fn is_held_out(&self, i: usize) -> bool {
        self.held_out.binary_search(&i).is_ok()
    }
}

/// Apply `rule` to the rows' conditions. Errors name the rule's bad field.
pub fn split(conditions: &[Condition], rule: &SplitRule) -> Result<Split, String> {
    let n = conditions.len();
    let mut held = vec![false; n];
    match *rule {
        SplitRule::EveryKth { k, offset } => {
            if k < 2 {
                return Err(format!("split.k: {k}; must be >= 2"));
            }
            if offset >= k {
                return Err(format!("split.offset: {offset}; must be < k ({k})"));
            }
            // Sorted by (depth, speed, offset); the rest of the key (a band's bounds, whether
            // speed and offset are stated) only tells apart conditions that share those.
            let key = |c: &Condition| {
                let (band, lo, hi) = match c.depth {
                    Depth::At { depth_m } => (false, depth_m, depth_m),
                    Depth::Band { from_m, to_m } => (true, from_m, to_m),
                };
                [
                    c.depth.representative_m(),
                    c.speed_m_s.unwrap_or(0.0),
                    c.offset_deg.unwrap_or(0.0),
                    f64::from(u8::from(band)),
                    lo,
                    hi,
                    f64::from(u8::from(c.speed_m_s.is_some())),
                    f64::from(u8::from(c.offset_deg.is_some())),
                ]
            };
            let cmp = |a: usize, b: usize| {
                let (ka, kb) = (key(&conditions[a]), key(&conditions[b]));
                ka.iter()
                    .zip(&kb)
                    .map(|(x, y)| x.total_cmp(y))
                    .find(|o| o.is_ne())
                    .unwrap_or(std::cmp::Ordering::Equal)
            };
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| cmp(a, b).then(a.cmp(&b)));
            // Replicates (rows of one condition) go to the same side: a held-out row whose
            // twin is fitted would test the replicates' agreement, not the model's.
            let mut position = 0usize;
            for (i, &row) in order.iter().enumerate() {
                if i > 0 && cmp(order[i - 1], row).is_ne() {
                    position += 1;
                }
                if position % k == offset {
                    held[row] = true;
                }
            }
        }
        SplitRule::DepthBlock { from_m, to_m } => {
            if !(from_m.is_finite() && to_m.is_finite() && from_m <= to_m) {
                return Err(format!(
                    "split.from_m, split.to_m: [{from_m}, {to_m}]; need finite from_m <= to_m"
                ));
            }
            for (i, c) in conditions.iter().enumerate() {
                let d = c.depth.representative_m();
                held[i] = d >= from_m - 1e-12 && d <= to_m + 1e-12;
            }
        }
        SplitRule::None => {}
    }
    if n > 0 && held.iter().all(|&h| h) {
        return Err(format!(
            "split: the rule holds out all {n} rows, leaving none to fit and rank on"
        ));
    }
    Ok(Split {
        rule: rule.clone(),
        fitted: (0..n).filter(|&i| !held[i]).collect(),
        held_out: (0..n).filter(|&i| held[i]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::measured::Depth;

    fn at(d: f64, v: f64) -> Condition {
        Condition {
            depth: Depth::At { depth_m: d },
            speed_m_s: Some(v),
            offset_deg: None,
        }
    }

    #[test]
    fn every_kth_is_by_sorted_conditions_not_file_order() {
        let c = vec![at(0.2, 1.0), at(0.1, 1.0), at(0.15, 1.0), at(0.05, 1.0)];
        let s = split(&c, &SplitRule::EveryKth { k: 2, offset: 1 }).unwrap();
        // Sorted: 0.05 (3), 0.1 (1), 0.15 (2), 0.2 (0): positions 1 and 3 held out.
        assert_eq!(s.held_out, vec![0, 1]);
        assert_eq!(s.fitted, vec![2, 3]);
    }

    /// Bug: a rule that held out every row (a depth block over all the depths, or every
    /// 2nd row from position 0 on one row) was accepted: the loop ran every held-out
    /// baseline, pooled the model's scatter from no fitted row (0), and returned
    /// `insufficient_data` with a held-out chi^2 of inf. It is refused, naming the split.
    #[test]
    fn a_split_that_leaves_no_row_to_fit_is_refused() {
        let c = vec![at(0.1, 1.0), at(0.2, 1.0)];
        let all = SplitRule::DepthBlock {
            from_m: 0.0,
            to_m: 1.0,
        };
        let e = split(&c, &all).unwrap_err();
        assert!(e.starts_with("split:") && e.contains("all 2 rows"), "{e}");
        let one = vec![at(0.1, 1.0)];
        assert!(split(&one, &SplitRule::EveryKth { k: 2, offset: 0 }).is_err());
        // The default rule keeps rows to fit on one and two rows.
        assert!(split(&one, &SplitRule::EveryKth { k: 3, offset: 1 }).is_ok());
        assert!(split(&c, &SplitRule::EveryKth { k: 3, offset: 1 }).is_ok());
    }

    /// Bug: replicates (two rows of one depth and speed) sat side by side in the sorted order,
    /// so every k-th row held out one twin and fitted the other: the held-out test then
    /// compared the model with a condition it had been fitted on. Replicates now go together.
    #[test]
    fn replicates_are_held_out_together() {
        let c = vec![
            at(0.1, 1.0),
            at(0.2, 1.0),
            at(0.1, 1.0),
            at(0.3, 1.0),
            at(0.2, 1.0),
            at(0.3, 1.0),
            at(0.4, 1.0),
        ];
        let s = split(&c, &SplitRule::EveryKth { k: 3, offset: 1 }).unwrap();
        // Conditions 0.1 (rows 0, 2), 0.2 (1, 4), 0.3 (3, 5), 0.4 (6): position 1 held out.
        assert_eq!(s.held_out, vec![1, 4]);
        let s = split(&c, &SplitRule::EveryKth { k: 2, offset: 0 }).unwrap();
        assert_eq!(s.held_out, vec![0, 2, 3, 5]);
        // A band and a depth of the same representative depth are two conditions, and so are
        // a stated speed and an unstated one.
        let band = Condition {
            depth: Depth::Band {
                from_m: 0.05,
                to_m: 0.15,
            },
            ..at(0.0, 1.0)
        };
        let unstated = Condition {
            speed_m_s: None,
            ..at(0.1, 0.0)
        };
        let c2 = vec![at(0.1, 1.0), band, at(0.1, 1.0), at(0.1, 0.0), unstated];
        let s = split(&c2, &SplitRule::EveryKth { k: 2, offset: 1 }).unwrap();
        // Sorted: unstated (row 4), 0.1 at 0.0 (3), 0.1 at 1.0 (0, 2), the band (1).
        assert_eq!(s.held_out, vec![1, 3]);
        let s = split(&c2, &SplitRule::EveryKth { k: 2, offset: 0 }).unwrap();
        assert_eq!(s.held_out, vec![0, 2, 4]);
        // Without replicates the rule is as before: every k-th row.
        let c: Vec<Condition> = (0..6).map(|i| at(0.05 * (i + 1) as f64, 1.0)).collect();
        let s = split(&c, &SplitRule::EveryKth { k: 3, offset: 1 }).unwrap();
        assert_eq!(s.held_out, vec![1, 4]);
    }

    #[test]
    fn depth_block_and_bad_rules() {
        let c = vec![at(0.1, 1.0), at(0.2, 1.0)];
        let s = split(
            &c,
            &SplitRule::DepthBlock {
                from_m: 0.15,
                to_m: 0.3,
            },
        )
        .unwrap();
        assert_eq!(s.held_out, vec![1]);
        assert!(
            split(&c, &SplitRule::EveryKth { k: 1, offset: 0 })
                .unwrap_err()
                .contains("split.k")
        );
    }
}
