//! The bounded, lock-free single-producer single-consumer queue from the control loop to the
//! log writer thread.
//!
//! The loop side ([`LogSender`]) never blocks, never allocates and never makes a system call:
//! [`LogSender::try_send`] is one `rtrb` push, and a full queue drops the record and counts it.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::record::LogRecord;

/// Default queue capacity in records: about 4 s of a 100 Hz loop logging ~20 records a cycle.
pub const DEFAULT_QUEUE_CAPACITY: usize = 8192;

/// Counters shared between the sender and the writer thread.
#[derive(Debug, Default)]
pub(crate) struct QueueCounters {
    pub(crate) sent: AtomicU64,
    pub(crate) dropped: AtomicU64,
}

/// The control loop's end of the log queue.
///
/// Dropping the sender tells the writer thread that no more records come: it drains the queue,
/// writes the summary and closes the file.
pub struct LogSender {
    producer: rtrb::Producer<LogRecord>,
    counters: Arc<QueueCounters>,
    // Plain copies of the counters, so the hot path does no atomic read-modify-write.
    sent: u64,
    dropped: u64,
}

impl std::fmt::Debug for LogSender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogSender")
            .field("capacity", &self.capacity())
            .field("sent", &self.sent)
            .field("dropped", &self.dropped)
            .finish()
    }
}

/// The writer thread's end of the log queue.
pub(crate) struct LogReceiver {
    pub(crate) consumer: rtrb::Consumer<LogRecord>,
    pub(crate) counters: Arc<QueueCounters>,
}

/// Creates a connected sender/receiver pair holding at most `capacity` records (at least 1).
pub(crate) fn log_queue(capacity: usize) -> (LogSender, LogReceiver) {
    let (producer, consumer) = rtrb::RingBuffer::new(capacity.max(1));
    let counters = Arc::new(QueueCounters::default());
    (
        LogSender {
            producer,
            counters: Arc::clone(&counters),
            sent: 0,
            dropped: 0,
        },
        LogReceiver { consumer, counters },
    )
}

impl LogSender {
    /// Queues a record for the writer; never blocks. Returns false when the queue was full and
    /// the record was dropped (the drop is counted, see [`LogSender::dropped`]).
    #[inline]
    pub fn try_send(&mut self, record: impl Into<LogRecord>) -> bool {
        // A gone writer would never read the record: count it as dropped (one atomic load).
        if self.producer.is_abandoned() {
            self.dropped += 1;
            self.counters.dropped.store(self.dropped, Ordering::Relaxed);
            return false;
        }
        match self.producer.push(record.into()) {
            Ok(()) => {
                self.sent += 1;
                self.counters.sent.store(self.sent, Ordering::Relaxed);
                true
            }
            Err(rtrb::PushError::Full(_)) => {
                self.dropped += 1;
                self.counters.dropped.store(self.dropped, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues a record, waiting (sleeping in 0.1 ms steps until a quarter of the queue is free)
    /// while the queue is full.
    ///
    /// Only for virtual-time runs, where a complete log matters more than latency and there is
    /// no deadline to miss; the real-time loop uses [`LogSender::try_send`]. Gives up and counts
    /// the record as dropped if the writer thread has gone away.
    pub fn send_or_wait(&mut self, record: impl Into<LogRecord>) -> bool {
        let mut record = record.into();
        loop {
            if self.producer.is_abandoned() {
                self.dropped += 1;
                self.counters.dropped.store(self.dropped, Ordering::Relaxed);
                return false;
            }
            match self.producer.push(record) {
                Ok(()) => {
                    self.sent += 1;
                    self.counters.sent.store(self.sent, Ordering::Relaxed);
                    return true;
                }
                Err(rtrb::PushError::Full(back)) => {
                    record = back;
                    // Sleep until a quarter of the queue is free (not a spin: on a 2-core
                    // machine the writer needs the CPU more than this thread does).
                    let want = (self.capacity() / 4).max(1);
                    while self.producer.slots() < want && !self.producer.is_abandoned() {
                        std::thread::sleep(std::time::Duration::from_micros(100));
                    }
                }
            }
        }
    }

    /// Records dropped because the queue was full (or the writer had gone).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Records queued successfully.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Queue capacity in records.
    pub fn capacity(&self) -> usize {
        self.producer.buffer().capacity()
    }

    /// Free slots right now.
    pub fn free_slots(&self) -> usize {
        self.producer.slots()
    }

    /// True when the writer thread has stopped (finished or failed): records sent now are lost.
    pub fn writer_gone(&self) -> bool {
        self.producer.is_abandoned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::record::{EventLevel, EventRecord};

    fn ev(i: u64) -> EventRecord {
        EventRecord::new(i, i, EventLevel::Info, "test", "test")
    }

    #[test]
    fn full_queue_drops_and_counts() {
        let (mut tx, mut rx) = log_queue(4);
        for i in 0..4 {
            assert!(tx.try_send(ev(i)));
        }
        for i in 4..10 {
            assert!(!tx.try_send(ev(i)));
        }
        assert_eq!(tx.sent(), 4);
        assert_eq!(tx.dropped(), 6);
        assert_eq!(rx.counters.dropped.load(Ordering::Relaxed), 6);
        // What was queued comes out in order.
        for i in 0..4 {
            assert_eq!(rx.consumer.pop().map(|r| r.cycle()), Ok(i));
        }
        assert!(tx.try_send(ev(10)));
    }

    #[test]
    fn send_or_wait_gives_up_when_writer_is_gone() {
        let (mut tx, rx) = log_queue(1);
        assert!(tx.send_or_wait(ev(0)));
        drop(rx);
        assert!(tx.writer_gone());
        assert!(!tx.send_or_wait(ev(1)));
        assert_eq!(tx.dropped(), 1);
    }
}
