//! The fair queue: jobs taken round-robin between owners, each owner's own jobs in the order
//! submitted. An owner with fifty queued jobs gets one turn in each round, like an owner with
//! one; the owner served longest ago goes first.

use std::collections::{BTreeMap, HashMap, VecDeque};
use uuid::Uuid;

#[derive(Debug, Default)]
struct OwnerQueue {
    /// (submission order, id), oldest first.
    jobs: VecDeque<(i64, Uuid)>,
    /// Dispatch counter when this owner was last served (0: never).
    last_served: i64,
    /// Admissions in flight (counted against the per-owner limit).
    reserved: usize,
}

/// The queue of jobs waiting for a worker.
#[derive(Debug, Default)]
pub struct FairQueue {
    owners: BTreeMap<String, OwnerQueue>,
    counter: i64,
}

impl FairQueue {
    /// An empty queue whose dispatch counter starts after `counter` (restored after a
    /// restart from the store's largest `start_seq`).
    pub fn new(counter: i64) -> Self {
        FairQueue {
            owners: BTreeMap::new(),
            counter,
        }
    }

    /// Note when `owner` was last served (restored after a restart).
    pub fn set_last_served(&mut self, owner: &str, at: i64) {
        let o = self.owners.entry(owner.to_string()).or_default();
        o.last_served = o.last_served.max(at);
    }

    /// Reserve a place for one more of `owner`'s jobs if fewer than `limit` are queued or
    /// being admitted. Release it with [`FairQueue::push`] (admitted) or
    /// [`FairQueue::release`] (not).
    pub fn try_reserve(&mut self, owner: &str, limit: usize) -> bool {
        let o = self.owners.entry(owner.to_string()).or_default();
        if o.jobs.len() + o.reserved >= limit {
            return false;
        }
        o.reserved += 1;
        true
    }

    /// Give back a reservation that did not become a job.
    pub fn release(&mut self, owner: &str) {
        if let Some(o) = self.owners.get_mut(owner) {
            o.reserved = o.reserved.saturating_sub(1);
        }
    }

    /// Queue a job (after a reservation, if `reserved`).
    pub fn push(&mut self, owner: &str, seq: i64, id: Uuid, reserved: bool) {
        let o = self.owners.entry(owner.to_string()).or_default();
        if reserved {
            o.reserved = o.reserved.saturating_sub(1);
        }
        let at = o.jobs.partition_point(|&(s, _)| s < seq);
        o.jobs.insert(at, (seq, id));
    }

    /// Take a job out of the queue (cancelled). True when it was there.
    pub fn remove(&mut self, id: Uuid) -> bool {
        for o in self.owners.values_mut() {
            if let Some(k) = o.jobs.iter().position(|&(_, j)| j == id) {
                o.jobs.remove(k);
                return true;
            }
        }
        false
    }

    /// The next job to run: its owner, id, dispatch number and submission order.
    pub fn pop(&mut self) -> Option<(String, Uuid, i64, i64)> {
        let owner = self
            .owners
            .iter()
            .filter_map(|(name, o)| o.jobs.front().map(|&(seq, _)| (o.last_served, seq, name)))
            .min()
            .map(|(_, _, name)| name.clone())?;
        let o = self.owners.get_mut(&owner)?;
        let (seq, id) = o.jobs.pop_front()?;
        self.counter += 1;
        o.last_served = self.counter;
        Some((owner, id, self.counter, seq))
    }

    /// Every queued job in the order it will be dispatched if nothing else arrives.
    pub fn order(&self) -> Vec<Uuid> {
        let mut owners: Vec<&OwnerQueue> = self
            .owners
            .values()
            .filter(|o| !o.jobs.is_empty())
            .collect();
        owners.sort_by_key(|o| (o.last_served, o.jobs.front().map(|j| j.0)));
        let rounds = owners.iter().map(|o| o.jobs.len()).max().unwrap_or(0);
        let mut out = Vec::with_capacity(self.len());
        for r in 0..rounds {
            for o in &owners {
                if let Some(&(_, id)) = o.jobs.get(r) {
                    out.push(id);
                }
            }
        }
        out
    }

    /// 1-based queue positions of every queued job.
    pub fn positions(&self) -> HashMap<Uuid, usize> {
        self.order()
            .into_iter()
            .enumerate()
            .map(|(k, id)| (id, k + 1))
            .collect()
    }

    /// Jobs `owner` has queued.
    pub fn queued(&self, owner: &str) -> usize {
        self.owners.get(owner).map(|o| o.jobs.len()).unwrap_or(0)
    }

    /// Jobs queued in all.
    pub fn len(&self) -> usize {
        self.owners.values().map(|o| o.jobs.len()).sum()
    }

    /// True when nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_owner_does_not_starve_another() {
        let mut q = FairQueue::new(0);
        let mut ids = Vec::new();
        for s in 0..50 {
            let id = Uuid::new_v4();
            q.push("ann", s, id, false);
            ids.push(id);
        }
        let bob = Uuid::new_v4();
        q.push("bob", 100, bob, false);
        let order = q.order();
        assert_eq!(order[0], ids[0]);
        assert_eq!(order[1], bob);
        assert_eq!(q.positions()[&bob], 2);
        let (o, first, _, _) = q.pop().expect("a job");
        assert_eq!((o.as_str(), first), ("ann", ids[0]));
        let (o, second, _, _) = q.pop().expect("a job");
        assert_eq!((o.as_str(), second), ("bob", bob));
        let mut popped = Vec::new();
        while let Some((_, id, _, _)) = q.pop() {
            popped.push(id);
        }
        assert_eq!(popped, ids[1..]);
    }

    #[test]
    fn order_predicts_pops() {
        let mut q = FairQueue::new(0);
        let mut seq = 0;
        for (owner, n) in [("a", 5), ("b", 2), ("c", 3)] {
            for _ in 0..n {
                seq += 1;
                q.push(owner, seq, Uuid::new_v4(), false);
            }
        }
        q.pop();
        let predicted = q.order();
        let mut actual = Vec::new();
        while let Some((_, id, _, _)) = q.pop() {
            actual.push(id);
        }
        assert_eq!(predicted, actual);
    }

    #[test]
    fn reservations_count_against_the_limit() {
        let mut q = FairQueue::new(0);
        assert!(q.try_reserve("a", 2));
        assert!(q.try_reserve("a", 2));
        assert!(!q.try_reserve("a", 2));
        q.release("a");
        assert!(q.try_reserve("a", 2));
        q.push("a", 1, Uuid::new_v4(), true);
        assert!(!q.try_reserve("a", 2));
        assert!(q.try_reserve("b", 2));
    }
}
