//! Messages lost on the way to the learner, found as gaps in each actor process's sequence
//! numbers.

/// Which messages a [`Loss`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossKind {
    Chunk,
    Heartbeat,
}

/// Messages of one actor process that never reached the learner, seen as a gap in the
/// per-process sequence numbers (a queue that overflowed: iceoryx2 then overwrites the oldest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Loss {
    pub kind: LossKind,
    pub pid: u32,
    pub actor_id: u32,
    /// First missing sequence number.
    pub first_seq: u64,
    /// How many are missing.
    pub count: u64,
}

/// The last sequence number seen from each process, for one kind of message. Gaps after the
/// first message seen from a process are losses; what a process sent before the learner first
/// heard from it (e.g. to an earlier learner of the run) is not counted.
#[derive(Debug, Default)]
pub struct SeqGaps {
    last: std::collections::HashMap<u32, u64>,
}

impl SeqGaps {
    /// Message `seq` from `pid`: returns `(first missing, count)` when messages were lost
    /// since the previous one.
    pub fn observe(&mut self, pid: u32, seq: u64) -> Option<(u64, u64)> {
        match self.last.insert(pid, seq) {
            Some(prev) if seq > prev + 1 => Some((prev + 1, seq - prev - 1)),
            // the first message of a process, the next one, or a new process that reused the
            // pid and started again from 0
            _ => None,
        }
    }

    /// Forget a process (it exited).
    pub fn forget(&mut self, pid: u32) {
        self.last.remove(&pid);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_in_sequence_numbers_are_losses_counted_after_the_first_message() {
        let mut g = SeqGaps::default();
        // whatever came before the first message seen is not counted
        assert_eq!(g.observe(7, 5), None);
        assert_eq!(g.observe(7, 6), None);
        assert_eq!(g.observe(7, 9), Some((7, 2)));
        assert_eq!(g.observe(8, 0), None);
        assert_eq!(g.observe(8, 1), None);
        // a new process that got the pid again starts from 0
        g.forget(7);
        assert_eq!(g.observe(7, 0), None);
        assert_eq!(g.observe(7, 0), None);
        assert_eq!(g.observe(7, 1), None);
        assert_eq!(g.observe(7, 3), Some((2, 1)));
    }
}
