//! The actors of a run as the training loop sees them: the children of the
//! [`Supervisor`] and the actors started by hand, judged by their progress
//! ([`ProgressJudge`]). One call of [`Crew::tend`] per wake-up of the collection loop
//! reaps and replaces dead children, reads the heartbeats, judges every actor (by its
//! heartbeats, its share's deadline and, from `/proc`, the time it waited for a CPU), kills and
//! replaces hung children, cleans up the shared memory of this run's dead processes, and
//! counts all of it ([`Tended`]) for the run's counters.

use crate::supervise::judge::{Beat, Origin, ProgressJudge, Timing};
use crate::supervise::sched::ProcSched;
use crate::supervise::supervisor::{ActorEvent, Supervisor};
use common::transport::{LearnerPorts, LossKind, cleanup_dead_nodes};
use std::time::{Duration, Instant};

pub(crate) struct Crew {
    sup: Supervisor,
    judge: ProgressJudge,
    /// The actors' scheduling, read for the judge.
    sched: ProcSched,
    run: String,
    /// Chunks and heartbeats lost in transit since [`Crew::take_losses`] was last called.
    losses: MessageLosses,
    /// The env steps of each process's latest heartbeat.
    steps_heard: std::collections::HashMap<u32, u64>,
}

/// Messages that never reached the learner (see `transport::SeqGaps`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct MessageLosses {
    pub chunks: u64,
    pub heartbeats: u64,
}

/// What one round of supervision ([`Crew::tend`]) counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Tended {
    /// Children that died or were killed, and replaced.
    pub actor_restarts: u64,
    /// Actors judged lost.
    pub actors_lost: u64,
    /// Lost children that were killed and replaced (part of `actors_lost`).
    pub actors_killed: u64,
    /// Actors started by hand that joined or came back.
    pub actors_joined: u64,
    /// Children that exited by themselves (part of `actor_restarts`).
    pub children_died: u64,
    /// Some actor's heartbeat counted more env steps than its last one: the batch is being
    /// collected even when no chunk has come yet (a long share on a starved machine).
    pub stepped: bool,
}

impl Tended {
    /// An actor was judged lost, or a child died: the caller asks the others for the
    /// missing share at once.
    pub(crate) fn lost_actor(&self) -> bool {
        self.actors_lost > 0 || self.children_died > 0
    }
}

impl Crew {
    pub(crate) fn new(sup: Supervisor, timing: Timing, run: &str) -> Self {
        Self {
            sup,
            judge: ProgressJudge::new(timing),
            sched: ProcSched::default(),
            run: run.to_string(),
            losses: MessageLosses::default(),
            steps_heard: Default::default(),
        }
    }

    /// Logs and counts the chunks and heartbeats the ports found missing.
    pub(crate) fn note_losses(&mut self, ports: &LearnerPorts) {
        for l in ports.take_losses() {
            let what = match l.kind {
                LossKind::Chunk => {
                    self.losses.chunks += l.count;
                    "chunk"
                }
                LossKind::Heartbeat => {
                    self.losses.heartbeats += l.count;
                    "heartbeat"
                }
            };
            tracing::warn!(
                "{} {what}(s) of actor {} (pid {}) never arrived (sequence numbers {}..{}): a queue overflowed",
                l.count,
                l.actor_id,
                l.pid,
                l.first_seq,
                l.first_seq + l.count - 1
            );
        }
    }

    /// The losses counted since the last call.
    pub(crate) fn take_losses(&mut self) -> MessageLosses {
        std::mem::take(&mut self.losses)
    }

    /// Starts every child that is not running.
    pub(crate) fn start(&mut self) -> anyhow::Result<()> {
        let now = Instant::now();
        for e in self.sup.start_missing()? {
            self.note(&e, now);
        }
        Ok(())
    }

    fn note(&mut self, e: &ActorEvent, now: Instant) {
        if let ActorEvent::Started { id, pid, .. } = e {
            self.judge.child_started(*pid, *id, now);
        }
        log_event(e);
    }

    /// Actors counted on for the next share (children and actors started by hand).
    pub(crate) fn live(&self) -> usize {
        self.judge.live()
    }

    /// Who collects `need` steps of `version`, in shares of at least `min_share` (see
    /// [`ProgressJudge::plan_shares`]): the `(pid, steps)` table to publish, already assigned.
    pub(crate) fn plan(
        &mut self,
        version: u64,
        need: usize,
        min_share: usize,
    ) -> Vec<(u32, usize)> {
        self.judge
            .plan_shares(version, need, min_share, Instant::now())
    }

    /// Steps asked of the actors counted on, of versions `from` and later, not yet delivered.
    pub(crate) fn outstanding(&self, from: u64) -> usize {
        self.judge.outstanding(from)
    }

    /// True when a chunk of `version` from process `pid` must be dropped as stale: that
    /// actor was judged lost after the version was published.
    pub(crate) fn is_void(&self, pid: u32, version: u64) -> bool {
        self.judge.is_void(pid, version)
    }

    /// Process `pid` sent a chunk of another config (see [`ProgressJudge::refuse`]): true
    /// when it was an actor started by hand, now dropped for good, whose share is to be asked
    /// of the others.
    pub(crate) fn refuse(&mut self, pid: u32, newest_version: u64) -> bool {
        self.judge.refuse(pid, newest_version)
    }

    /// A valid chunk was taken into the batch.
    pub(crate) fn delivered(&mut self, pid: u32, version: u64, steps: usize) {
        self.judge.chunk(pid, version, steps, Instant::now());
    }

    /// One round of supervision, with `policy_version` the latest version published.
    /// Returns what it counted; see [`Tended::lost_actor`].
    pub(crate) fn tend(
        &mut self,
        ports: &LearnerPorts,
        policy_version: u64,
    ) -> anyhow::Result<Tended> {
        let now = Instant::now();
        let mut counted = Tended::default();
        let mut exited = false;
        for e in self.sup.poll()? {
            match &e {
                ActorEvent::Died { pid, .. } => {
                    self.judge.child_exited(*pid, policy_version);
                    self.steps_heard.remove(pid);
                    ports.forget_process(*pid);
                    counted.actor_restarts += 1;
                    counted.children_died += 1;
                    exited = true;
                }
                ActorEvent::Reaped { pid, .. } => {
                    ports.forget_process(*pid);
                    exited = true
                }
                _ => {}
            }
            self.note(&e, now);
        }
        let (judge, sup, heard) = (&mut self.judge, &mut self.sup, &mut self.steps_heard);
        ports
            .drain_heartbeats(|hb| {
                let last = heard.insert(hb.pid, hb.env_steps);
                counted.stepped |= last.is_some_and(|s| hb.env_steps > s);
                match judge.heartbeat(hb.pid, hb.actor_id, now) {
                Beat::Known => sup.mark_up(hb.pid),
                Beat::Joined => {
                    counted.actors_joined += 1;
                    tracing::info!(
                        "actor {} (pid {}, started by hand) joined",
                        hb.actor_id,
                        hb.pid
                    )
                }
                Beat::Back => {
                    counted.actors_joined += 1;
                    tracing::info!(
                        "actor {} (pid {}, started by hand) is back; its chunks of the versions before its loss stay void",
                        hb.actor_id,
                        hb.pid
                    )
                }
                Beat::Ignored => {}
                }
            })?;
        self.note_losses(ports);
        let lost = self.judge.check(now, policy_version, &mut self.sched);
        for l in &lost {
            counted.actors_lost += 1;
            let who = match l.origin {
                Origin::Child => "child",
                Origin::ByHand => "started by hand",
            };
            tracing::warn!(
                "actor {} (pid {}, {who}) {}; counted as lost, its share goes to the others, its chunks up to version {} are void{}",
                l.id,
                l.pid,
                l.reason,
                l.void_through,
                if l.origin == Origin::Child {
                    "; killing it and starting a replacement"
                } else {
                    ""
                }
            );
            if l.origin == Origin::Child {
                let events = self.sup.kill_hung(l.pid)?;
                if !events.is_empty() {
                    counted.actors_killed += 1;
                    counted.actor_restarts += 1;
                }
                for e in &events {
                    self.note(e, now);
                }
            }
        }
        if exited {
            match cleanup_dead_nodes(&self.run) {
                Ok((n, _)) if n > 0 => {
                    tracing::info!(
                        "removed stale shared-memory resources of {n} dead actor node(s)"
                    )
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("cleanup of dead actor nodes failed: {e}"),
            }
        }
        Ok(counted)
    }

    /// The seed counter of the supervisor (stored in checkpoints).
    pub(crate) fn next_seed(&self) -> u64 {
        self.sup.next_seed()
    }

    /// Stops every child (SIGTERM, then SIGKILL after `grace`), hung ones included.
    pub(crate) fn stop_all(&mut self, grace: Duration) {
        for e in self.sup.stop_all(grace) {
            log_event(&e);
        }
    }
}

fn log_event(e: &ActorEvent) {
    match e {
        ActorEvent::Started { id, pid, seed } => {
            tracing::info!("started actor {id} (pid {pid}, seed {seed})")
        }
        ActorEvent::Died { id, pid, status } => {
            tracing::warn!("actor {id} (pid {pid}) died ({status}); starting a replacement")
        }
        ActorEvent::Killing { id, pid } => {
            tracing::warn!("sent SIGTERM to hung actor {id} (pid {pid}); SIGKILL follows")
        }
        ActorEvent::Reaped { id, pid, status } => {
            tracing::info!("hung actor {id} (pid {pid}) is gone ({status})")
        }
        ActorEvent::StartFailed {
            id,
            cause,
            failures,
            retry_in,
        } => tracing::warn!(
            "starting actor {id} failed ({failures} in a row): {cause}; next start in {:.1} s",
            retry_in.as_secs_f64()
        ),
    }
}
