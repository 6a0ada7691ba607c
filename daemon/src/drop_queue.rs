//! A bounded queue that drops its oldest item when full, counting what it dropped: the
//! live path's guarantee that a slow subscriber never stalls acquisition.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use tokio::sync::Notify;

/// Bounded drop-oldest queue for one producer side and one consumer task.
#[derive(Debug)]
pub struct DropOldestQueue<T> {
    items: Mutex<VecDeque<T>>,
    capacity: usize,
    dropped: AtomicU64,
    closed: AtomicBool,
    notify: Notify,
}

impl<T> DropOldestQueue<T> {
    /// A queue holding at most `capacity` items (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            items: Mutex::new(VecDeque::with_capacity(capacity.max(1))),
            capacity: capacity.max(1),
            dropped: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            notify: Notify::new(),
        }
    }

    /// Adds `item`, dropping the oldest one if the queue is full. Never blocks on the
    /// consumer. Returns whether an item was dropped.
    pub fn push(&self, item: T) -> bool {
        let dropped = match self.items.lock() {
            Ok(mut q) => {
                let full = q.len() >= self.capacity;
                if full {
                    q.pop_front();
                }
                q.push_back(item);
                full
            }
            Err(_) => true, // a panicked consumer: count the item as dropped
        };
        if dropped {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        self.notify.notify_one();
        dropped
    }

    /// Takes the oldest item, waiting for one; `None` once closed and empty.
    ///
    /// Cancel safety: cancel-safe (an item is removed only when returned).
    pub async fn pop(&self) -> Option<T> {
        loop {
            let notified = self.notify.notified();
            if let Some(item) = self.items.lock().ok().and_then(|mut q| q.pop_front()) {
                return Some(item);
            }
            if self.closed.load(Ordering::Acquire) {
                return None;
            }
            notified.await;
        }
    }

    /// Items dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Items waiting.
    pub fn len(&self) -> usize {
        self.items.lock().map(|q| q.len()).unwrap_or(0)
    }

    /// Whether nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Lets the consumer finish once the queue is empty.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
        self.notify.notify_waiters();
        self.notify.notify_one();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::time::Duration;

    #[test]
    fn full_queue_drops_the_oldest_and_counts() {
        let q = DropOldestQueue::new(3);
        for i in 0..5 {
            q.push(i);
        }
        assert_eq!(q.dropped(), 2);
        assert_eq!(q.len(), 3);
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let got: Vec<_> = rt.block_on(async { vec![q.pop().await, q.pop().await, q.pop().await] });
        assert_eq!(got, vec![Some(2), Some(3), Some(4)]);
    }

    #[tokio::test]
    async fn consumer_wakes_for_new_items_and_ends_on_close() {
        let q = Arc::new(DropOldestQueue::new(2));
        let consumer = {
            let q = q.clone();
            tokio::spawn(async move {
                let mut seen = Vec::new();
                while let Some(x) = q.pop().await {
                    seen.push(x);
                }
                seen
            })
        };
        tokio::time::sleep(Duration::from_millis(10)).await;
        q.push(1);
        tokio::time::sleep(Duration::from_millis(10)).await;
        q.push(2);
        tokio::time::sleep(Duration::from_millis(10)).await;
        q.close();
        let seen = tokio::time::timeout(Duration::from_secs(5), consumer)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(seen, vec![1, 2]);
        assert_eq!(q.dropped(), 0);
    }

    #[tokio::test]
    async fn a_stalled_consumer_never_blocks_the_producer() {
        let q = DropOldestQueue::new(4);
        for i in 0..10_000u32 {
            q.push(i); // nobody pops: must return at once every time
        }
        assert_eq!(q.dropped(), 10_000 - 4);
        assert_eq!(q.pop().await, Some(9_996));
    }
}
