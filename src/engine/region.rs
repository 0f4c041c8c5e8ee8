//! What the threads of one parallel region share: a barrier between its stages, and the
//! claiming of each stage's work items.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// A barrier for the threads of one broadcast: it spins a little, then yields, so that a
/// machine with more busy threads than cores still makes progress.
pub(crate) struct SpinBarrier {
    threads: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
}

impl SpinBarrier {
    /// A barrier for `threads` threads.
    pub(crate) fn new(threads: usize) -> Self {
        Self {
            threads,
            arrived: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
        }
    }

    /// Wait until all threads have arrived; what each wrote before is then seen by all.
    pub(crate) fn wait(&self) {
        let start = self.generation.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.threads {
            self.arrived.store(0, Ordering::Relaxed);
            self.generation.fetch_add(1, Ordering::Release);
            return;
        }
        let mut spins = 0u32;
        while self.generation.load(Ordering::Acquire) == start {
            if spins < 256 {
                std::hint::spin_loop();
                spins += 1;
            } else {
                std::thread::yield_now();
            }
        }
    }
}

/// The items `0..n` of one stage of a parallel region, split into one contiguous segment
/// per thread. A thread takes its own segment's items from the front and, once that is
/// empty, the other segments' items from their back. Each thread thus works the same items
/// (the same balls) stage after stage and step after step, their data staying in its cache,
/// and no thread idles while items remain. Who takes an item never changes what the item
/// computes.
pub(crate) struct Claims {
    /// Per segment, its next front item (low 32 bits) and one past its last (high 32 bits).
    seg: Vec<AtomicU64>,
}

impl Claims {
    /// Items `0..n` for `threads` threads (at least one segment; `n` below 2^32).
    pub(crate) fn new(n: usize, threads: usize) -> Self {
        let t = threads.max(1) as u64;
        let n = n as u64;
        assert!(n < 1 << 32, "at most 2^32 - 1 items a stage");
        let seg = (0..t)
            .map(|s| {
                let lo = n * s / t;
                let hi = n * (s + 1) / t;
                AtomicU64::new(lo | hi << 32)
            })
            .collect();
        Self { seg }
    }

    /// The next item for thread `t`, or None once every item is taken.
    pub(crate) fn take(&self, t: usize) -> Option<usize> {
        let ns = self.seg.len();
        for k in 0..ns {
            let s = &self.seg[(t + k) % ns];
            let mut cur = s.load(Ordering::Relaxed);
            loop {
                let (lo, hi) = (cur & 0xffff_ffff, cur >> 32);
                if lo >= hi {
                    break;
                }
                // The owner takes the front, the others the back.
                let (next, item) = if k == 0 {
                    ((lo + 1) | hi << 32, lo)
                } else {
                    (lo | (hi - 1) << 32, hi - 1)
                };
                match s.compare_exchange_weak(cur, next, Ordering::Relaxed, Ordering::Relaxed) {
                    Ok(_) => return Some(item as usize),
                    Err(now) => cur = now,
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_thread_takes_every_item_in_order() {
        let c = Claims::new(7, 1);
        let got: Vec<usize> = std::iter::from_fn(|| c.take(0)).collect();
        assert_eq!(got, (0..7).collect::<Vec<_>>());
    }

    #[test]
    fn a_thread_takes_its_own_segment_first_then_the_others_from_their_back() {
        // Items 0..10 for two threads: segments 0..5 and 5..10.
        let c = Claims::new(10, 2);
        assert_eq!(c.take(1), Some(5));
        assert_eq!(c.take(0), Some(0));
        let mine: Vec<usize> = (0..4).filter_map(|_| c.take(0)).collect();
        assert_eq!(mine, vec![1, 2, 3, 4]);
        // Thread 0's segment is empty: it takes thread 1's items from the back.
        assert_eq!(c.take(0), Some(9));
        assert_eq!(c.take(1), Some(6));
        assert_eq!(c.take(0), Some(8));
        assert_eq!(c.take(1), Some(7));
        assert_eq!(c.take(0), None);
        assert_eq!(c.take(1), None);
    }

    #[test]
    fn fewer_items_than_threads_are_each_taken_once() {
        let c = Claims::new(2, 5);
        let mut got: Vec<usize> = (0..5).flat_map(|t| c.take(t)).collect();
        got.extend((0..5).flat_map(|t| c.take(t)));
        got.sort_unstable();
        assert_eq!(got, vec![0, 1]);
        assert!(Claims::new(0, 3).take(2).is_none());
    }

    #[test]
    fn threads_taking_at_once_take_every_item_exactly_once() {
        // Small stages, many rounds, the threads released together: owners and thieves race
        // for the last items of each segment.
        let threads = 4;
        for round in 0..200 {
            let n = 3 + round % 37;
            let c = Claims::new(n, threads);
            let start = std::sync::Barrier::new(threads);
            let taken: Vec<Vec<usize>> = std::thread::scope(|s| {
                let hs: Vec<_> = (0..threads)
                    .map(|t| {
                        let (c, start) = (&c, &start);
                        s.spawn(move || {
                            start.wait();
                            std::iter::from_fn(|| c.take(t)).collect::<Vec<_>>()
                        })
                    })
                    .collect();
                hs.into_iter().map(|h| h.join().expect("thread")).collect()
            });
            let mut all: Vec<usize> = taken.concat();
            all.sort_unstable();
            assert_eq!(all, (0..n).collect::<Vec<_>>(), "round {round}");
        }
    }
}
