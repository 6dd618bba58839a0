//! A bounded inbound queue between receive tasks and the loop that consumes them.
//!
//! When full, a push drops the **oldest** entry: under a flood the freshest datagrams
//! (the latest setpoint, the latest heartbeat) are the ones worth keeping, as with a
//! keep-last queue. Drops are counted ([`BoundedQueue::dropped`], reported as
//! `queue_dropped`). Memory is bounded by capacity × the largest entry
//! ([`crate::MAX_DATAGRAM_LEN`] for datagrams).

use crate::counters::TrafficCounters;
use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use tokio::sync::Notify;

/// Default capacity for datagram queues: far above what a GCS sends between two looks of
/// the loop (a few datagrams per 2.5 ms step), small enough to bound memory at a few MiB.
pub const DEFAULT_CAPACITY: usize = 512;

/// A multi-producer, single-consumer bounded queue that drops the oldest entry when full.
#[derive(Debug)]
pub struct BoundedQueue<T> {
    items: Mutex<VecDeque<T>>,
    capacity: usize,
    dropped: AtomicU64,
    reported: AtomicU64,
    closed: AtomicBool,
    notify: Notify,
}

impl<T> BoundedQueue<T> {
    /// A queue of at least one entry.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        BoundedQueue {
            items: Mutex::new(VecDeque::with_capacity(capacity.min(1024))),
            capacity,
            dropped: AtomicU64::new(0),
            reported: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            notify: Notify::new(),
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<T>> {
        // A panic while holding the lock leaves a valid VecDeque: keep using it.
        self.items.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Appends; when full, the oldest entry is dropped (and counted). Returns false when
    /// something was dropped.
    pub fn push(&self, item: T) -> bool {
        let kept = {
            let mut q = self.lock();
            let kept = if q.len() >= self.capacity {
                q.pop_front();
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            } else {
                true
            };
            q.push_back(item);
            kept
        };
        self.notify.notify_one();
        kept
    }

    pub fn try_pop(&self) -> Option<T> {
        self.lock().pop_front()
    }

    /// Waits for an entry; `None` once closed and empty.
    pub async fn pop(&self) -> Option<T> {
        loop {
            let notified = self.notify.notified();
            if let Some(x) = self.try_pop() {
                return Some(x);
            }
            if self.closed.load(Ordering::SeqCst) {
                return None;
            }
            notified.await;
        }
    }

    /// No more pushes are expected: a waiting `pop` returns `None` once empty.
    pub fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
        self.notify.notify_waiters();
        self.notify.notify_one();
    }

    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Entries dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Adds the drops not reported before to `counters.queue_dropped`.
    pub fn report_into(&self, counters: &mut TrafficCounters) {
        let now = self.dropped();
        let before = self.reported.swap(now, Ordering::Relaxed);
        counters.queue_dropped += now.saturating_sub(before);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn drops_the_oldest_and_counts() {
        let q = BoundedQueue::new(3);
        for i in 0..5 {
            q.push(i);
        }
        assert_eq!(q.len(), 3);
        assert_eq!(q.dropped(), 2);
        let mut c = TrafficCounters::default();
        q.report_into(&mut c);
        q.report_into(&mut c);
        assert_eq!(c.queue_dropped, 2, "each drop reported once");
        assert_eq!(
            (q.try_pop(), q.try_pop(), q.try_pop(), q.try_pop()),
            (Some(2), Some(3), Some(4), None)
        );
        assert_eq!(BoundedQueue::<u8>::new(0).capacity(), 1);
    }

    #[tokio::test]
    async fn pop_waits_for_a_push_from_another_task_and_ends_on_close() {
        let q = Arc::new(BoundedQueue::new(8));
        let q2 = q.clone();
        let t = tokio::spawn(async move {
            for i in 0..100u32 {
                q2.push(i);
                tokio::task::yield_now().await;
            }
            q2.close();
        });
        let mut got = Vec::new();
        while let Some(x) = q.pop().await {
            got.push(x);
        }
        t.await.unwrap();
        assert_eq!(got.len() as u64 + q.dropped(), 100);
        assert!(got.windows(2).all(|w| w[0] < w[1]), "in order");
        assert_eq!(*got.last().unwrap(), 99, "the newest is kept");
    }
}
