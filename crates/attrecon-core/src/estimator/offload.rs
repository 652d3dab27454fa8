//! A second thread for per-output work that does not feed back into the recursion (the
//! output sigmas of the filter, the smoothed outputs of the sweep): the recursion copies each
//! output's numbers into a chunk, hands full chunks over and goes on. The machine has two
//! cores, so one worker beside the recursion is as many busy threads as pay; the channel is
//! bounded and the chunks are recycled, so at most `IN_FLIGHT + 2` exist at any time.

use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::Scope;

/// Chunks queued for the worker besides the one it works on: enough to ride out a slow
/// chunk, few enough to keep the memory small.
const IN_FLIGHT: usize = 2;

/// Records of `record_len` numbers, each with a tag `M` (what the numbers are of).
pub(super) struct Chunk<M> {
    tags: Vec<M>,
    numbers: Vec<f64>,
    record_len: usize,
}

impl<M> Chunk<M> {
    fn with_capacity(records: usize, record_len: usize) -> Self {
        Self {
            tags: Vec::with_capacity(records),
            numbers: Vec::with_capacity(records * record_len),
            record_len,
        }
    }

    /// The records in the order they were pushed.
    pub(super) fn records(&self) -> impl Iterator<Item = (&M, &[f64])> {
        self.tags
            .iter()
            .zip(self.numbers.chunks_exact(self.record_len))
    }

    fn len(&self) -> usize {
        self.tags.len()
    }

    fn is_empty(&self) -> bool {
        self.tags.is_empty()
    }

    fn clear(&mut self) {
        self.tags.clear();
        self.numbers.clear();
    }
}

/// The worker has stopped (its consumer returned `false`); no more records are taken.
#[derive(Debug)]
pub(super) struct WorkerStopped;

/// The recursion's end of the hand-over.
pub(super) struct Offload<M> {
    records_per_chunk: usize,
    record_len: usize,
    filling: Chunk<M>,
    to_worker: Option<SyncSender<Chunk<M>>>,
    /// Emptied chunks coming back, so a day needs no allocation per chunk.
    spare: Receiver<Chunk<M>>,
}

impl<M: Send> Offload<M> {
    /// Starts the worker in `scope`: it calls `consume` on each chunk, in order, until the
    /// hand-over ends or `consume` returns `false`.
    pub(super) fn spawn<'scope, F>(
        scope: &'scope Scope<'scope, '_>,
        records_per_chunk: usize,
        record_len: usize,
        mut consume: F,
    ) -> Self
    where
        M: 'scope,
        F: FnMut(&Chunk<M>) -> bool + Send + 'scope,
    {
        let records_per_chunk = records_per_chunk.max(1);
        let (to_worker, chunks) = mpsc::sync_channel::<Chunk<M>>(IN_FLIGHT);
        let (return_spare, spare) = mpsc::channel();
        scope.spawn(move || {
            for mut chunk in chunks {
                if !consume(&chunk) {
                    // Dropping `chunks` here makes the next send fail: the recursion stops.
                    return;
                }
                chunk.clear();
                // The recursion may have finished and dropped its end: nothing to return to.
                let _ = return_spare.send(chunk);
            }
        });
        Self {
            records_per_chunk,
            record_len,
            filling: Chunk::with_capacity(records_per_chunk, record_len),
            to_worker: Some(to_worker),
            spare,
        }
    }

    /// Queues one record, copying its `pieces` (`record_len` numbers in all) one after the
    /// other straight into the chunk; hands the chunk over when it is full.
    pub(super) fn push<'p>(
        &mut self,
        tag: M,
        pieces: impl IntoIterator<Item = &'p [f64]>,
    ) -> Result<(), WorkerStopped> {
        let start = self.filling.numbers.len();
        for piece in pieces {
            self.filling.numbers.extend_from_slice(piece);
        }
        assert_eq!(
            self.filling.numbers.len() - start,
            self.record_len,
            "record length"
        );
        self.filling.tags.push(tag);
        if self.filling.len() == self.records_per_chunk {
            let next = self
                .spare
                .try_recv()
                .unwrap_or_else(|_| Chunk::with_capacity(self.records_per_chunk, self.record_len));
            let full = std::mem::replace(&mut self.filling, next);
            self.send(full)?;
        }
        Ok(())
    }

    fn send(&mut self, chunk: Chunk<M>) -> Result<(), WorkerStopped> {
        match &self.to_worker {
            Some(sender) => sender.send(chunk).map_err(|_| WorkerStopped),
            None => Err(WorkerStopped),
        }
    }

    /// Hands over the last, partial chunk and ends the hand-over; the worker finishes its
    /// queue and returns (the scope joins it).
    pub(super) fn finish(mut self) {
        let rest = std::mem::replace(&mut self.filling, Chunk::with_capacity(0, 1));
        if !rest.is_empty() {
            // A stopped worker has already said why.
            let _ = self.send(rest);
        }
        self.to_worker = None;
    }
}
