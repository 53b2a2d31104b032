//! Judging actors by their progress. Every actor, child or started by hand, is tracked
//! by process id from its heartbeats (sent at least every 0.5 s while it waits and while
//! it collects) and by the share of the batch it was asked for: a share must arrive
//! within an allowance derived from the actor's measured speed. An actor that falls
//! silent, or misses the deadline of its share, is *lost*: the learner asks the others
//! for its steps at once, a child is killed and replaced, and every chunk it sent or
//! will send for the versions published until then is void (dropped as stale), so a
//! stopped actor that wakes up later cannot get an old chunk into a batch.
//!
//! An actor is judged by what it could do: the time its process spent runnable but
//! waiting in a run queue for a CPU (a loaded machine, a niced actor beside busy jobs) is
//! not charged to it. Its silence and its share's deadline are moved on by that wait, read
//! at each [`ProgressJudge::check`] from a [`SchedSource`]. A stopped actor (SIGSTOP)
//! waits for no CPU and one spinning without progress is given the CPU it waits for, so
//! both are still lost after the time-out; where nothing can be read, every actor is
//! charged its wall time.
//!
//! No clocks are read here: every call takes `now`, and [`ProgressJudge::check`] the
//! readings, which keeps the rules testable.

use crate::supervise::sched::{SchedReading, SchedSource};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Where an actor came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Origin {
    /// Started and supervised by this learner.
    Child,
    /// Started by hand (`actor run --run NAME`), known from its heartbeats.
    ByHand,
}

/// The time limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Timing {
    /// Longest silence between two heartbeats.
    pub heartbeat_timeout: Duration,
    /// Longest time a new child may take to send its first heartbeat.
    pub startup: Duration,
    /// Smallest allowance for a share.
    pub min_allowance: Duration,
    /// Allowance = `slack` × steps ÷ measured speed (at least `min_allowance`).
    pub slack: f64,
    /// Allowance of a share before the actor's speed is known.
    pub unmeasured_allowance: Duration,
}

impl Timing {
    /// Limits from one time-out: heartbeats and the smallest allowance are `timeout`, a
    /// child gets 10 × `timeout` (at least 20 s) to start, a share 4× the time the
    /// actor's measured speed needs, and 15 × `timeout` (at least 30 s) before any speed
    /// is known.
    pub(crate) fn from_timeout(timeout: Duration) -> Self {
        Self {
            heartbeat_timeout: timeout,
            startup: (timeout * 10).max(Duration::from_secs(20)),
            min_allowance: timeout,
            slack: 4.0,
            unmeasured_allowance: (timeout * 15).max(Duration::from_secs(30)),
        }
    }
}

/// Why an actor was judged lost.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum LossReason {
    /// No heartbeat for `silent`, not counting the time it `waited` for a CPU.
    Silent { silent: Duration, waited: Duration },
    /// Its share of `steps` steps (latest version `version`) was not in after `allowed`.
    MissedDeadline {
        steps: usize,
        version: u64,
        allowed: Duration,
        speed: Option<f64>,
    },
}

impl std::fmt::Display for LossReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LossReason::Silent { silent, waited } => {
                write!(
                    f,
                    "missed its heartbeats (silent for {:.1} s",
                    silent.as_secs_f64()
                )?;
                if *waited > Duration::ZERO {
                    write!(
                        f,
                        ", not counting {:.1} s waiting for a CPU",
                        waited.as_secs_f64()
                    )?;
                }
                write!(f, ")")
            }
            LossReason::MissedDeadline {
                steps,
                version,
                allowed,
                speed,
            } => {
                write!(
                    f,
                    "missed its deadline ({steps} steps of version {version} not in after {:.1} s",
                    allowed.as_secs_f64()
                )?;
                match speed {
                    Some(s) => write!(f, ", measured speed {s:.0} steps/s)"),
                    None => write!(f, ", speed not yet measured)"),
                }
            }
        }
    }
}

/// An actor judged lost.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lost {
    pub pid: u32,
    pub id: u32,
    pub origin: Origin,
    pub reason: LossReason,
    /// Chunks of versions up to this one from this actor are void.
    pub void_through: u64,
}

/// What a heartbeat meant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Beat {
    /// From an actor already tracked.
    Known,
    /// From an actor started by hand that was not tracked: it joined.
    Joined,
    /// From an actor started by hand that had been judged lost: it is back (its old
    /// chunks stay void).
    Back,
    /// From a child that was judged lost (being killed): ignored.
    Ignored,
}

#[derive(Debug, Clone)]
struct Share {
    /// Latest version asked for.
    version: u64,
    /// Steps of all the shares outstanding.
    steps: usize,
    /// When the first outstanding share was asked for.
    since: Instant,
    deadline: Instant,
    /// Only one share outstanding (so its round trip measures the speed).
    single: bool,
}

#[derive(Debug, Clone)]
struct Tracked {
    id: u32,
    origin: Origin,
    last_beat: Instant,
    beats: u64,
    /// Steps per second, smoothed over the shares it delivered.
    speed: Option<f64>,
    share: Option<Share>,
    /// When it was last given a share by [`ProgressJudge::plan_shares`] (ordinal), so the
    /// shares go round.
    last_turn: u64,
    /// Its process's scheduling at the last check, if it could be read.
    sched: Option<SchedReading>,
    /// Wait inferred while it was runnable and not on a CPU, and credited, that the kernel
    /// has not yet added to its total (it adds a wait when the wait ends).
    ahead: Duration,
    /// Time spent waiting for a CPU since its last heartbeat, not charged to it.
    waited: Duration,
}

impl Tracked {
    fn new(id: u32, origin: Origin, now: Instant, beats: u64) -> Self {
        Self {
            id,
            origin,
            last_beat: now,
            beats,
            speed: None,
            share: None,
            last_turn: 0,
            sched: None,
            ahead: Duration::ZERO,
            waited: Duration::ZERO,
        }
    }
}

/// `need` steps split into shares of at least `min_share` steps (one share when `need` is
/// smaller) over at most `actors` actors, as evenly as whole steps allow: the first
/// `need % k` of the `k` shares get one step more.
pub(crate) fn split_shares(need: usize, actors: usize, min_share: usize) -> Vec<usize> {
    if need == 0 || actors == 0 {
        return Vec::new();
    }
    let k = (need / min_share.max(1)).clamp(1, actors);
    let (base, extra) = (need / k, need % k);
    (0..k).map(|i| base + usize::from(i < extra)).collect()
}

/// Every actor of the run and the judgement of its progress.
#[derive(Debug)]
pub(crate) struct ProgressJudge {
    timing: Timing,
    actors: HashMap<u32, Tracked>,
    /// pid → (origin, newest void version) of every actor judged lost.
    lost: HashMap<u32, (Origin, u64)>,
    /// Actors started by hand whose chunks were refused for another config: never counted
    /// on again.
    refused: std::collections::HashSet<u32>,
    last_check: Option<Instant>,
    turns: u64,
}

/// Weight of a new speed sample in the running estimate.
const SPEED_GAIN: f64 = 0.3;

impl ProgressJudge {
    pub(crate) fn new(timing: Timing) -> Self {
        Self {
            timing,
            actors: HashMap::new(),
            lost: HashMap::new(),
            refused: std::collections::HashSet::new(),
            last_check: None,
            turns: 0,
        }
    }

    /// Actors currently counted on.
    pub(crate) fn live(&self) -> usize {
        self.actors.len()
    }

    /// A child was started; it has `timing.startup` to send its first heartbeat.
    pub(crate) fn child_started(&mut self, pid: u32, id: u32, now: Instant) {
        self.actors
            .insert(pid, Tracked::new(id, Origin::Child, now, 0));
    }

    /// A child exited (or was reaped after a kill): forget it.
    pub(crate) fn child_exited(&mut self, pid: u32, newest_version: u64) {
        // what it sent is void (its share is asked of the others at once), and a heartbeat
        // of it still in the queue never registers the dead pid as an actor started by hand
        self.actors.remove(&pid);
        self.lost.insert(pid, (Origin::Child, newest_version));
    }

    /// A heartbeat of actor `id`, process `pid`.
    pub(crate) fn heartbeat(&mut self, pid: u32, id: u32, now: Instant) -> Beat {
        let unmeasured = self.timing.unmeasured_allowance;
        if let Some(a) = self.actors.get_mut(&pid) {
            a.last_beat = now;
            a.waited = Duration::ZERO;
            a.beats += 1;
            if a.beats == 1
                && let Some(sh) = a.share.as_mut()
            {
                // a share asked of a child that was still starting: its clock starts now
                sh.since = now;
                sh.deadline = now + unmeasured;
            }
            return Beat::Known;
        }
        if self.refused.contains(&pid) {
            return Beat::Ignored;
        }
        let back = match self.lost.get(&pid) {
            Some((Origin::Child, _)) => return Beat::Ignored,
            Some((Origin::ByHand, _)) => true,
            None => false,
        };
        self.actors
            .insert(pid, Tracked::new(id, Origin::ByHand, now, 1));
        if back { Beat::Back } else { Beat::Joined }
    }

    fn allowance(&self, speed: Option<f64>, steps: usize) -> Duration {
        match speed {
            Some(s) if s > 0.0 => self.timing.min_allowance.max(Duration::from_secs_f64(
                self.timing.slack * steps as f64 / s,
            )),
            _ => self.timing.unmeasured_allowance,
        }
    }

    /// Chooses who collects `need` steps of `version`: [`split_shares`] into shares of at
    /// least `min_share`, given to the actors that have waited longest for a turn among those
    /// that have reported (sent a heartbeat; those still starting only when none has); then
    /// asks them as [`ProgressJudge::assign_shares`] does. Returns the `(pid, steps)` table to publish.
    pub(crate) fn plan_shares(
        &mut self,
        version: u64,
        need: usize,
        min_share: usize,
        now: Instant,
    ) -> Vec<(u32, usize)> {
        // actors still starting only when none has reported: a share waits for its actor
        let any_reported = self.actors.values().any(|a| a.beats > 0);
        // ties (actors that never had a turn) by actor id, not by process id, so the same
        // actor gets the same share in every run of a seed
        let mut order: Vec<(u64, u32, u32)> = self
            .actors
            .iter()
            .filter(|(_, a)| a.beats > 0 || !any_reported)
            .map(|(&pid, a)| (a.last_turn, a.id, pid))
            .collect();
        order.sort_unstable();
        let shares = split_shares(need, order.len(), min_share);
        let plan: Vec<(u32, usize)> = order
            .iter()
            .zip(&shares)
            .map(|(&(_, _, pid), &steps)| (pid, steps))
            .collect();
        self.assign_shares(version, &plan, now);
        plan
    }

    /// Weights of `version` were published asking each listed actor for its steps (the
    /// others are asked for nothing). An actor still working on an earlier share gets this
    /// one's allowance on top.
    pub(crate) fn assign_shares(&mut self, version: u64, plan: &[(u32, usize)], now: Instant) {
        for &(pid, steps) in plan {
            let Some(speed) = self.actors.get(&pid).map(|a| a.speed) else {
                continue;
            };
            let allow = self.allowance(speed, steps);
            self.turns += 1;
            let turn = self.turns;
            let a = self.actors.get_mut(&pid).expect("tracked");
            a.last_turn = turn;
            a.share = Some(match a.share.take() {
                Some(old) => Share {
                    version,
                    steps: old.steps + steps,
                    since: old.since,
                    deadline: old.deadline.max(now) + allow,
                    single: false,
                },
                None => Share {
                    version,
                    steps,
                    since: now,
                    deadline: now + allow,
                    single: true,
                },
            });
        }
    }

    /// Steps asked of the actors counted on, of versions `from` and later, not yet delivered.
    pub(crate) fn outstanding(&self, from: u64) -> usize {
        self.actors
            .values()
            .filter_map(|a| a.share.as_ref())
            .filter(|sh| sh.version >= from)
            .map(|sh| sh.steps)
            .sum()
    }

    /// Actor `pid`, started by hand, sent a chunk produced under another config: it is no
    /// longer counted on, for good (its heartbeats are ignored, so it is never asked for a
    /// share again), and what it sent of versions up to `newest_version` is void. True when
    /// it was such an actor, whose share the collect step asks of the others at once; a
    /// child is left to the usual judgement (its config is the learner's own file).
    pub(crate) fn refuse(&mut self, pid: u32, newest_version: u64) -> bool {
        if self
            .actors
            .get(&pid)
            .is_none_or(|a| a.origin != Origin::ByHand)
        {
            return false;
        }
        self.actors.remove(&pid);
        self.lost.insert(pid, (Origin::ByHand, newest_version));
        self.refused.insert(pid);
        true
    }

    /// A valid chunk of `version` and `steps` steps arrived from `pid`. A chunk of the
    /// latest version asked for completes the share (and, when it was the only one
    /// outstanding, measures the speed); an older one leaves the newer share pending.
    pub(crate) fn chunk(&mut self, pid: u32, version: u64, steps: usize, now: Instant) {
        let Some(a) = self.actors.get_mut(&pid) else {
            return;
        };
        let Some(sh) = &a.share else {
            return;
        };
        if version < sh.version {
            return;
        }
        if sh.single {
            let dt = now.saturating_duration_since(sh.since).as_secs_f64();
            if dt > 0.0 {
                let s = steps as f64 / dt;
                a.speed = Some(match a.speed {
                    Some(old) => old + SPEED_GAIN * (s - old),
                    None => s,
                });
            }
        }
        a.share = None;
    }

    /// True when a chunk of `version` from `pid` must be dropped: the actor was judged
    /// lost after that version was published, so its share went to the others.
    pub(crate) fn is_void(&self, pid: u32, version: u64) -> bool {
        self.lost.get(&pid).is_some_and(|&(_, v)| version <= v)
    }

    /// Judges every actor at `now`; `newest_version` is the newest version published,
    /// `sched` tells how long each actor's process has waited for a CPU. Returns the actors
    /// lost since the last call (no longer counted on). A gap since the previous call
    /// longer than half the heartbeat time-out is the learner's own pause (a long update,
    /// the learner stopped or descheduled): it is not charged to the actors, whose clocks
    /// are moved on by it. Otherwise the run-queue wait of an actor's process since the
    /// previous call (at most the gap) is not charged to it: its silence and its share's
    /// deadline are moved on by that wait. For a process runnable at both calls that is the
    /// part of the gap it was given no CPU in (the kernel reports a wait only once it ends,
    /// whole, in whichever gap that falls); otherwise the wait the kernel reports, less what
    /// was credited before it was reported (no wait is credited twice). An
    /// actor whose process cannot be read, is stopped, or is another process under the same
    /// pid, is charged the whole gap.
    pub(crate) fn check(
        &mut self,
        now: Instant,
        newest_version: u64,
        sched: &mut dyn SchedSource,
    ) -> Vec<Lost> {
        // the wall time since the previous call that the actors' waits may be set against
        let mut window = Duration::ZERO;
        if let Some(prev) = self.last_check {
            let gap = now.saturating_duration_since(prev);
            window = gap;
            if gap > self.timing.heartbeat_timeout / 2 {
                // moved on whole: a wait in it is not credited twice
                window = Duration::ZERO;
                // only what was already running before the pause is moved on: a beat
                // read, or a share asked for, since then owes the pause nothing
                for a in self.actors.values_mut() {
                    if a.last_beat <= prev {
                        a.last_beat += gap;
                    }
                    if let Some(sh) = a.share.as_mut().filter(|sh| sh.since <= prev) {
                        sh.deadline += gap;
                    }
                }
            }
        }
        self.last_check = Some(now);
        for (&pid, a) in &mut self.actors {
            let reading = sched.read(pid);
            let waited = match (a.sched, reading) {
                (Some(old), Some(new)) if old.start_ticks == new.start_ticks && !new.halted => {
                    let reported = new.run_wait.saturating_sub(old.run_wait);
                    let cpu = new.cpu.saturating_sub(old.cpu);
                    let credit = if old.runnable && new.runnable {
                        // runnable at both readings: what of the window it was not given
                        // the CPU it waited for, whatever part of that wait the kernel has
                        // reported yet (a wait straddling a reading is reported whole when
                        // it ends, so what it reports in a window is not that window's)
                        window.saturating_sub(cpu)
                    } else {
                        // it slept: only the waits reported, less what was credited ahead
                        reported.saturating_sub(a.ahead).min(window)
                    };
                    a.ahead = (a.ahead + credit).saturating_sub(reported);
                    credit
                }
                _ => {
                    a.ahead = Duration::ZERO;
                    Duration::ZERO
                }
            };
            a.sched = reading;
            if waited > Duration::ZERO {
                // only the part of the wait after the last beat, or after the share was
                // asked for, moves those on
                let beat = waited.min(now.saturating_duration_since(a.last_beat));
                a.last_beat += beat;
                a.waited += beat;
                if let Some(sh) = a.share.as_mut() {
                    sh.deadline += waited.min(now.saturating_duration_since(sh.since));
                }
            }
        }
        let mut out = Vec::new();
        for (&pid, a) in &self.actors {
            let silent = now.saturating_duration_since(a.last_beat);
            let limit = if a.beats == 0 {
                self.timing.startup
            } else {
                self.timing.heartbeat_timeout
            };
            let reason = if silent > limit {
                Some(LossReason::Silent {
                    silent,
                    waited: a.waited,
                })
            } else {
                a.share.as_ref().filter(|sh| now > sh.deadline).map(|sh| {
                    LossReason::MissedDeadline {
                        steps: sh.steps,
                        version: sh.version,
                        allowed: sh.deadline.saturating_duration_since(sh.since),
                        speed: a.speed,
                    }
                })
            };
            if let Some(reason) = reason {
                out.push(Lost {
                    pid,
                    id: a.id,
                    origin: a.origin,
                    reason,
                    void_through: newest_version,
                });
            }
        }
        for l in &out {
            self.actors.remove(&l.pid);
            self.lost.insert(l.pid, (l.origin, l.void_through));
        }
        out.sort_by_key(|l| l.pid);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervise::sched::NoSched;

    impl ProgressJudge {
        /// Weights of `version` were published asking every actor for `steps` steps. An
        /// actor still working on an earlier share gets this one's allowance on top.
        fn assign(&mut self, version: u64, steps: usize, now: Instant) {
            let mut plan: Vec<(u32, usize)> = self.actors.keys().map(|&pid| (pid, steps)).collect();
            plan.sort_unstable();
            self.assign_shares(version, &plan, now);
        }

        /// True once the actor `pid` has sent a heartbeat.
        fn has_reported(&self, pid: u32) -> bool {
            self.actors.get(&pid).is_some_and(|a| a.beats > 0)
        }
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn judge() -> (ProgressJudge, Instant) {
        (
            ProgressJudge::new(Timing::from_timeout(ms(2000))),
            Instant::now(),
        )
    }

    /// Beats every 100 ms for `for_ms` from `from` (checking as the learner would).
    fn beat_along(j: &mut ProgressJudge, pids: &[u32], from: Instant, for_ms: u64) -> Vec<Lost> {
        let mut lost = Vec::new();
        for k in 1..=for_ms / 100 {
            let t = from + ms(100 * k);
            for &p in pids {
                j.heartbeat(p, p, t);
            }
            lost.extend(j.check(t, 1, &mut NoSched));
        }
        lost
    }

    #[test]
    fn a_dead_child_is_gone_for_good_its_share_no_longer_counted_and_its_chunks_void() {
        let (mut j, t0) = judge();
        j.child_started(7, 0, t0);
        j.child_started(8, 1, t0);
        j.heartbeat(7, 0, t0);
        j.heartbeat(8, 1, t0);
        j.assign_shares(3, &[(7, 400), (8, 400)], t0);
        assert_eq!(j.outstanding(3), 800);
        j.child_exited(7, 3);
        // the others no longer count on its share, so the collect step asks for it again
        assert_eq!((j.live(), j.outstanding(3)), (1, 400));
        assert!(j.is_void(7, 3) && !j.is_void(7, 4) && !j.is_void(8, 3));
        // a heartbeat it sent before dying, read later, registers no actor started by hand
        assert_eq!(j.heartbeat(7, 0, t0), Beat::Ignored);
        assert_eq!(j.live(), 1);
    }

    #[test]
    fn an_actor_by_hand_of_another_config_is_dropped_for_good_and_a_child_is_not() {
        let (mut j, t0) = judge();
        j.child_started(7, 0, t0);
        j.heartbeat(7, 0, t0);
        assert_eq!(j.heartbeat(9, 9, t0), Beat::Joined);
        j.assign_shares(3, &[(7, 400), (9, 400)], t0);
        assert!(!j.refuse(7, 3), "a child is judged as usual");
        assert!(j.refuse(9, 3));
        assert_eq!((j.live(), j.outstanding(3)), (1, 400));
        assert!(j.is_void(9, 3));
        // its heartbeats no longer bring it back
        assert_eq!(j.heartbeat(9, 9, t0 + ms(100)), Beat::Ignored);
        assert_eq!(j.live(), 1);
        assert!(!j.refuse(9, 4));
    }

    #[test]
    fn shares_are_split_evenly_with_a_minimum_size() {
        assert_eq!(split_shares(800, 2, 32), vec![400, 400]);
        assert_eq!(split_shares(800, 3, 32), vec![267, 267, 266]);
        // many actors: no share below the minimum, the batch exactly
        let s = split_shares(800, 256, 32);
        assert_eq!((s.len(), s.iter().sum::<usize>()), (25, 800));
        assert!(s.iter().all(|&x| x == 32));
        let s = split_shares(800, 64, 50);
        assert_eq!((s.len(), s.iter().sum::<usize>()), (16, 800));
        // less than a minimum share: one actor takes it all
        assert_eq!(split_shares(20, 64, 32), vec![20]);
        assert_eq!(split_shares(801, 256, 32), {
            let mut v = vec![33];
            v.extend(vec![32; 24]);
            v
        });
        assert!(split_shares(0, 4, 32).is_empty() && split_shares(5, 0, 32).is_empty());
    }

    #[test]
    fn planned_shares_go_round_reported_actors_first_and_a_late_start_is_not_charged() {
        let (mut j, t0) = judge();
        for pid in 10..16 {
            j.child_started(pid, pid - 10, t0);
        }
        for pid in [12, 13, 14, 15] {
            j.heartbeat(pid, pid - 10, t0);
        }
        // 6 shares of 100 for 6 actors, 2 still starting: only the four that reported
        let mut other = ProgressJudge::new(j.timing);
        for pid in 10..16 {
            other.child_started(pid, pid - 10, t0);
        }
        assert_eq!(
            other.plan_shares(1, 600, 100, t0).len(),
            6,
            "none reported: all"
        );
        for pid in [12, 13, 14, 15] {
            other.heartbeat(pid, pid - 10, t0);
        }
        assert_eq!(
            other.plan_shares(2, 600, 100, t0),
            vec![(12, 150), (13, 150), (14, 150), (15, 150)]
        );
        let p1 = j.plan_shares(1, 400, 100, t0);
        assert_eq!(p1, vec![(12, 100), (13, 100), (14, 100), (15, 100)]);
        assert_eq!(j.outstanding(1), 400);
        for (pid, steps) in &p1 {
            j.chunk(*pid, 1, *steps, t0 + ms(100));
        }
        assert_eq!(j.outstanding(1), 0);
        // once the two that were starting report, they have waited longest: they are next
        j.heartbeat(10, 0, t0 + ms(200));
        j.heartbeat(11, 1, t0 + ms(200));
        let p2 = j.plan_shares(2, 200, 100, t0 + ms(200));
        assert_eq!(p2, vec![(10, 100), (11, 100)]);
        let p3 = j.plan_shares(3, 200, 100, t0 + ms(200));
        assert_eq!(p3, vec![(12, 100), (13, 100)]);
        assert_eq!(j.outstanding(2), 400);
        assert_eq!(j.outstanding(3), 200);

        // a share given to a child that has not reported yet: its clock starts at its
        // first heartbeat, so a slow start does not make it miss the deadline
        let (mut j, t0) = judge();
        j.child_started(20, 0, t0);
        assert_eq!(j.plan_shares(1, 100, 32, t0), vec![(20, 100)]);
        assert!(!j.has_reported(20));
        let t1 = t0 + ms(15_000);
        j.heartbeat(20, 0, t1);
        assert!(j.has_reported(20));
        let lost = beat_along(&mut j, &[20], t1, 29_000);
        assert!(lost.is_empty(), "{lost:?}");
        let lost = beat_along(&mut j, &[20], t1 + ms(29_000), 2_000);
        assert_eq!(lost.len(), 1, "lost 30 s after its first heartbeat");
    }

    #[test]
    fn a_silent_actor_is_lost_after_the_timeout_and_a_beating_one_is_not() {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.child_started(11, 1, t0);
        j.heartbeat(10, 0, t0);
        j.heartbeat(11, 1, t0);
        assert!(j.check(t0, 1, &mut NoSched).is_empty());
        // pid 11 keeps beating, pid 10 stops (SIGSTOP)
        let mut lost = Vec::new();
        for k in 1..=25 {
            let t = t0 + ms(100 * k);
            j.heartbeat(11, 1, t);
            lost.extend(j.check(t, 7, &mut NoSched));
        }
        assert_eq!(lost.len(), 1, "{lost:?}");
        let l = &lost[0];
        assert_eq!(
            (l.pid, l.id, l.origin, l.void_through),
            (10, 0, Origin::Child, 7)
        );
        assert!(matches!(l.reason, LossReason::Silent { silent, waited }
            if silent > ms(2000) && silent <= ms(2100) && waited.is_zero()));
        assert_eq!(j.live(), 1);
        // its chunks up to version 7 are void, later ones are not; others' never
        assert!(j.is_void(10, 7) && j.is_void(10, 3) && !j.is_void(10, 8));
        assert!(!j.is_void(11, 7));
        // a killed child's late heartbeat does not bring it back
        assert_eq!(j.heartbeat(10, 0, t0 + ms(2600)), Beat::Ignored);
        assert_eq!(j.live(), 1);
    }

    #[test]
    fn a_new_child_gets_the_startup_time_for_its_first_heartbeat() {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        let mut t = t0;
        let mut lost = Vec::new();
        while t < t0 + ms(21_000) {
            t += ms(500);
            lost.extend(j.check(t, 1, &mut NoSched));
            if !lost.is_empty() {
                break;
            }
        }
        assert_eq!(lost.len(), 1);
        assert!(t > t0 + ms(20_000), "lost after {:?}", t - t0);
    }

    #[test]
    fn the_deadline_follows_the_measured_speed() {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.heartbeat(10, 0, t0);
        // first share: speed unknown, 1000 steps in 0.5 s -> 2000 steps/s
        j.assign(1, 1000, t0);
        assert!(beat_along(&mut j, &[10], t0, 500).is_empty());
        j.chunk(10, 1, 1000, t0 + ms(500));
        // next share of 4000 steps: allowance 4 x 2 s = 8 s; beats continue but no chunk
        let t1 = t0 + ms(500);
        j.assign(2, 4000, t1);
        let lost = beat_along(&mut j, &[10], t1, 8500);
        assert_eq!(lost.len(), 1, "{lost:?}");
        match &lost[0].reason {
            LossReason::MissedDeadline {
                steps,
                version,
                allowed,
                speed,
            } => {
                assert_eq!((*steps, *version), (4000, 2));
                assert!((allowed.as_secs_f64() - 8.0).abs() < 1e-6, "{allowed:?}");
                assert!((speed.unwrap() - 2000.0).abs() < 1e-6);
            }
            r => panic!("{r:?}"),
        }
        let text = lost[0].reason.to_string();
        assert!(
            text.contains("missed its deadline") && text.contains("2000 steps/s"),
            "{text}"
        );
    }

    #[test]
    fn a_short_share_gets_the_minimum_allowance_and_a_top_up_stacks() {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.heartbeat(10, 0, t0);
        j.assign(1, 100, t0);
        j.chunk(10, 1, 100, t0 + ms(10)); // 10000 steps/s
        let t1 = t0 + ms(10);
        j.assign(2, 100, t1); // 4 x 10 ms < 2 s minimum
        j.assign(3, 50, t1 + ms(5)); // top-up while the first is outstanding
        // the chunk of version 2 arrives: version 3 stays pending
        j.chunk(10, 2, 100, t1 + ms(20));
        let lost = beat_along(&mut j, &[10], t1, 4100);
        assert_eq!(lost.len(), 1);
        match &lost[0].reason {
            LossReason::MissedDeadline {
                steps,
                version,
                allowed,
                ..
            } => {
                assert_eq!((*steps, *version), (150, 3));
                assert!((allowed.as_secs_f64() - 4.0).abs() < 0.01, "{allowed:?}");
            }
            r => panic!("{r:?}"),
        }
    }

    #[test]
    fn an_actor_started_by_hand_joins_leaves_and_comes_back_with_its_old_chunks_void() {
        let (mut j, t0) = judge();
        assert_eq!(j.heartbeat(50, 9, t0), Beat::Joined);
        assert_eq!(j.heartbeat(50, 9, t0 + ms(100)), Beat::Known);
        j.assign(4, 200, t0 + ms(100));
        let lost = j.check(t0 + ms(2200), 5, &mut NoSched);
        assert_eq!(lost.len(), 1);
        assert_eq!(lost[0].origin, Origin::ByHand);
        assert!(j.is_void(50, 4) && j.is_void(50, 5) && !j.is_void(50, 6));
        assert_eq!(j.live(), 0);
        assert_eq!(j.heartbeat(50, 9, t0 + ms(5000)), Beat::Back);
        assert_eq!(j.live(), 1);
        assert!(
            j.is_void(50, 5),
            "its old chunks stay void after it is back"
        );
    }

    #[test]
    fn the_learners_own_pause_is_not_charged_to_the_actors() {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.heartbeat(10, 0, t0);
        assert!(j.check(t0 + ms(500), 1, &mut NoSched).is_empty());
        // the learner itself stood still for 5 s (the actor's beats queue up meanwhile)
        assert!(j.check(t0 + ms(5500), 1, &mut NoSched).is_empty());
        j.heartbeat(10, 0, t0 + ms(5500));
        // a share asked for after the pause gets no extra time from it
        j.assign(2, 100, t0 + ms(5500));
        // without beats after that, it is lost once the time-out passes again
        let mut t = t0 + ms(5500);
        while j.check(t, 1, &mut NoSched).is_empty() {
            t += ms(100);
            assert!(t < t0 + ms(9000));
        }
        assert_eq!(t, t0 + ms(7600));
    }

    #[test]
    fn a_share_asked_for_after_a_pause_gets_no_extra_time() {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.heartbeat(10, 0, t0);
        j.assign(1, 100, t0);
        j.chunk(10, 1, 100, t0 + ms(10));
        assert!(j.check(t0 + ms(10), 1, &mut NoSched).is_empty());
        // the learner's update takes 3 s, then it asks for the next share (2 s minimum)
        let t1 = t0 + ms(3010);
        j.heartbeat(10, 0, t1);
        j.assign(2, 100, t1);
        let lost = beat_along(&mut j, &[10], t1, 2100);
        assert_eq!(lost.len(), 1, "{lost:?}");
        assert!(matches!(
            lost[0].reason,
            LossReason::MissedDeadline { version: 2, .. }
        ));
    }

    /// Made-up scheduling readings: each process's run-queue wait and CPU time are moved
    /// on by the test.
    #[derive(Default)]
    struct FakeSched {
        procs: HashMap<u32, SchedReading>,
    }

    impl SchedSource for FakeSched {
        fn read(&mut self, pid: u32) -> Option<SchedReading> {
            self.procs.get(&pid).copied()
        }
    }

    impl FakeSched {
        fn with(pids: &[u32]) -> Self {
            let mut f = Self::default();
            for &p in pids {
                f.procs.insert(
                    p,
                    SchedReading {
                        start_ticks: 1000 + u64::from(p),
                        halted: false,
                        runnable: false,
                        cpu: Duration::ZERO,
                        run_wait: Duration::ZERO,
                    },
                );
            }
            f
        }

        /// `pid` spent `wait_ms` waiting for a CPU and `cpu_ms` running.
        fn spend(&mut self, pid: u32, wait_ms: u64, cpu_ms: u64) {
            let r = self.procs.get_mut(&pid).expect("fake process");
            r.run_wait += ms(wait_ms);
            r.cpu += ms(cpu_ms);
        }
    }

    /// Checks every 100 ms for `for_ms` from `from`, `pid` sending nothing and spending
    /// each 100 ms as `wait_ms` waiting for a CPU and `cpu_ms` running. Returns the time of
    /// the loss, if it was lost.
    fn silent_along(
        j: &mut ProgressJudge,
        f: &mut FakeSched,
        pid: u32,
        from: Instant,
        for_ms: u64,
        (wait_ms, cpu_ms): (u64, u64),
    ) -> Option<(Instant, Lost)> {
        for k in 1..=for_ms / 100 {
            f.spend(pid, wait_ms, cpu_ms);
            let t = from + ms(100 * k);
            if let Some(l) = j.check(t, 1, f).pop() {
                return Some((t, l));
            }
        }
        None
    }

    /// One child, pid 10, that has reported at `t0` (its first reading taken then).
    fn one_actor(f: &mut FakeSched) -> (ProgressJudge, Instant) {
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.heartbeat(10, 0, t0);
        assert!(j.check(t0, 1, f).is_empty());
        (j, t0)
    }

    #[test]
    fn a_starved_actor_is_not_charged_its_wait_for_a_cpu() {
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        // silent for 2 s, 1.8 s of it waiting in the run queue: not silent
        assert!(silent_along(&mut j, &mut f, 10, t0, 2000, (90, 10)).is_none());
        // 10 s like that: 1 s of its own time, still within the time-out
        assert!(silent_along(&mut j, &mut f, 10, t0 + ms(2000), 8000, (90, 10)).is_none());
        assert_eq!(j.live(), 1);
        // it beats again: its silence starts over
        let t1 = t0 + ms(10_000);
        j.heartbeat(10, 0, t1);
        // then it gets the CPU and stays silent: lost after the time-out of its own time,
        // and the message says what it waited
        let (t, l) = silent_along(&mut j, &mut f, 10, t1, 5000, (0, 100)).expect("lost");
        assert_eq!(t, t1 + ms(2100));
        assert!(matches!(l.reason, LossReason::Silent { waited, .. } if waited.is_zero()));

        // the wait is credited against wall time only: a reading that claims more wait
        // than time passed moves the clock on by the time that passed
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        let (t, l) = silent_along(&mut j, &mut f, 10, t0, 60_000, (95, 5)).expect("lost");
        // 5 ms of its own time per 100 ms: 2 s of it after 40 s
        assert!(t > t0 + ms(40_000) && t <= t0 + ms(40_200), "{:?}", t - t0);
        let text = l.reason.to_string();
        assert!(
            text.contains("silent for 2.0 s, not counting 38.")
                && text.contains("waiting for a CPU"),
            "{text}"
        );

        // a reading of more wait than wall time (threads, clock skew) is capped at the gap
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        f.spend(10, 5000, 0);
        assert!(j.check(t0 + ms(100), 1, &mut f).is_empty());
        let (t, _) = silent_along(&mut j, &mut f, 10, t0 + ms(100), 5000, (0, 100)).unwrap();
        assert_eq!(t, t0 + ms(2200), "only 100 ms credited");
    }

    #[test]
    fn a_wait_still_going_on_is_credited_once() {
        // runnable at every reading and given no CPU: waiting for one, though the kernel
        // reports the wait only when it ends
        let mut f = FakeSched::with(&[10]);
        f.procs.get_mut(&10).unwrap().runnable = true;
        let (mut j, t0) = one_actor(&mut f);
        assert!(silent_along(&mut j, &mut f, 10, t0, 3000, (0, 0)).is_none());
        // it gets a CPU at last: the kernel reports the 3 s (and 50 ms more) at once, it runs
        // 10 ms and goes to sleep; only the 50 ms are new
        f.spend(10, 3050, 10);
        f.procs.get_mut(&10).unwrap().runnable = false;
        assert!(j.check(t0 + ms(3100), 1, &mut f).is_empty());
        // silent from here, sleeping: 2 s after the 3.05 s credited
        let (t, l) = silent_along(&mut j, &mut f, 10, t0 + ms(3100), 5000, (0, 0)).unwrap();
        assert_eq!(t, t0 + ms(5100));
        assert!(
            matches!(l.reason, LossReason::Silent { waited, .. } if waited == ms(3050)),
            "{l:?}"
        );
        // running, not waiting: runnable at every reading and given the CPU is no credit
        let mut f = FakeSched::with(&[10]);
        f.procs.get_mut(&10).unwrap().runnable = true;
        let (mut j, t0) = one_actor(&mut f);
        let (t, _) = silent_along(&mut j, &mut f, 10, t0, 5000, (0, 100)).unwrap();
        assert_eq!(t, t0 + ms(2100));
    }

    #[test]
    fn a_starved_actor_gets_its_wait_on_top_of_its_shares_deadline() {
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        // 1000 steps in 0.5 s: 2000 steps/s; then 4000 steps, an allowance of 8 s
        j.assign(1, 1000, t0);
        j.chunk(10, 1, 1000, t0 + ms(500));
        let t1 = t0 + ms(500);
        assert!(j.check(t1, 1, &mut f).is_empty());
        j.assign(2, 4000, t1);
        // it beats along but spends half its time waiting for a CPU: 16 s of wall time
        let mut lost = None;
        for k in 1..=200 {
            let t = t1 + ms(100 * k);
            f.spend(10, 50, 50);
            j.heartbeat(10, 0, t);
            if let Some(l) = j.check(t, 2, &mut f).pop() {
                lost = Some((t, l));
                break;
            }
        }
        let (t, l) = lost.expect("lost at its deadline");
        assert!(t > t1 + ms(15_900) && t <= t1 + ms(16_100), "{:?}", t - t1);
        match l.reason {
            LossReason::MissedDeadline { allowed, .. } => {
                assert!((allowed.as_secs_f64() - 16.0).abs() < 0.11, "{allowed:?}")
            }
            r => panic!("{r:?}"),
        }
    }

    /// Cumulative (CPU time, reported run-queue wait) at `t_us` of a thread that runs for
    /// `run_us` at the start of every `period_us` and waits for a CPU the rest of it, as a
    /// niced actor beside a busy loop does: the kernel reports each wait when it ends.
    fn periodic_starvation(t_us: u64, period_us: u64, run_us: u64) -> (Duration, Duration) {
        let (k, into) = (t_us / period_us, t_us % period_us);
        let cpu = k * run_us + into.min(run_us);
        (
            Duration::from_micros(cpu),
            Duration::from_micros(k * (period_us - run_us)),
        )
    }

    #[test]
    fn a_starved_actor_is_credited_all_its_wait_whatever_the_phase_of_the_readings() {
        // 3 ms of CPU every 205 ms, read every 200 ms and runnable at every reading: its
        // waits are reported only when they end, straddling the readings. A share of 4.5 s
        // of its own time (1500 steps at 1343 steps/s, 4x slack) must keep its deadline for
        // as long as it waits: 60 s here, 1 % of its time on a CPU.
        for (period, run) in [(205_000, 3_000), (190_000, 3_000), (400_000, 2_000)] {
            let mut f = FakeSched::with(&[10]);
            f.procs.get_mut(&10).unwrap().runnable = true;
            let (mut j, t0) = one_actor(&mut f);
            j.assign(1, 1343, t0);
            j.chunk(10, 1, 1343, t0 + ms(1000));
            let t1 = t0 + ms(1000);
            assert!(j.check(t1, 1, &mut f).is_empty());
            j.assign(2, 1500, t1);
            for k in 1..=300u64 {
                let (cpu, wait) = periodic_starvation(k * 200_000, period, run);
                let r = f.procs.get_mut(&10).unwrap();
                (r.cpu, r.run_wait) = (cpu, wait);
                let t = t1 + ms(200 * k);
                j.heartbeat(10, 0, t);
                let lost = j.check(t, 2, &mut f);
                assert!(lost.is_empty(), "period {period} us: lost at {k}: {lost:?}");
            }
            // and the wait is not credited more than once: once it runs freely, what is
            // left of the 4.5 s after the CPU time it had runs out (within a reading)
            let last = periodic_starvation(300 * 200_000, period, run);
            let left = 4.0 * 1500.0 / 1343.0 - last.0.as_secs_f64();
            let expect = (left / 0.2).ceil() as u64;
            let mut lost_at = None;
            for k in 1..=100u64 {
                let r = f.procs.get_mut(&10).unwrap();
                (r.cpu, r.run_wait) = (last.0 + ms(200 * k), last.1);
                let t = t1 + ms(60_000 + 200 * k);
                j.heartbeat(10, 0, t);
                if !j.check(t, 2, &mut f).is_empty() {
                    lost_at = Some(k);
                    break;
                }
            }
            let k = lost_at.expect("lost once it runs freely");
            assert!(
                (expect..=expect + 1).contains(&k),
                "period {period} us: lost after {k} readings, not {expect}"
            );
        }
    }

    #[test]
    fn a_stopped_actor_waits_for_no_cpu_and_is_lost_after_the_time_out() {
        let mut f = FakeSched::with(&[10, 11]);
        let (mut j, t0) = judge();
        j.child_started(10, 0, t0);
        j.child_started(11, 1, t0);
        j.heartbeat(10, 0, t0);
        j.heartbeat(11, 1, t0);
        assert!(j.check(t0, 1, &mut f).is_empty());
        // pid 10 is SIGSTOPped: state T, no run-queue wait; pid 11 beats along, starved
        f.procs.get_mut(&10).unwrap().halted = true;
        f.procs.get_mut(&11).unwrap().runnable = true;
        let mut lost = Vec::new();
        let mut at = None;
        for k in 1..=40 {
            let t = t0 + ms(100 * k);
            f.spend(11, 90, 10);
            if k % 5 == 0 {
                j.heartbeat(11, 1, t);
            }
            let l = j.check(t, 1, &mut f);
            if !l.is_empty() && at.is_none() {
                at = Some(t);
            }
            lost.extend(l);
        }
        assert_eq!(lost.len(), 1, "{lost:?}");
        assert_eq!(lost[0].pid, 10);
        assert_eq!(at, Some(t0 + ms(2100)));
        // a stopped process that still reports a growing wait (a race with the reading)
        // is not credited either
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        f.procs.get_mut(&10).unwrap().halted = true;
        let (t, _) = silent_along(&mut j, &mut f, 10, t0, 5000, (100, 0)).expect("lost");
        assert_eq!(t, t0 + ms(2100));
    }

    #[test]
    fn a_spinning_actor_is_given_the_cpu_and_is_lost_after_the_time_out() {
        // it runs all the time and sends nothing
        let mut f = FakeSched::with(&[10]);
        f.procs.get_mut(&10).unwrap().runnable = true;
        let (mut j, t0) = one_actor(&mut f);
        let (t, l) = silent_along(&mut j, &mut f, 10, t0, 5000, (0, 100)).expect("lost");
        assert_eq!(t, t0 + ms(2100));
        assert_eq!(
            l.reason.to_string(),
            "missed its heartbeats (silent for 2.1 s)"
        );
        // on a loaded machine it waits half the time: lost after 2 s of the CPU time it
        // could have had
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        let (t, _) = silent_along(&mut j, &mut f, 10, t0, 10_000, (50, 50)).expect("lost");
        assert!(t > t0 + ms(4000) && t <= t0 + ms(4200), "{:?}", t - t0);
    }

    #[test]
    fn an_unreadable_or_reused_process_is_charged_its_wall_time() {
        // no /proc readings: the plain time-out
        let mut f = FakeSched::default();
        let (mut j, t0) = one_actor(&mut f);
        let mut t = t0;
        while j.check(t, 1, &mut f).is_empty() {
            t += ms(100);
        }
        assert_eq!(t, t0 + ms(2100));
        // the pid now belongs to another process (another start time): its wait is not
        // the actor's
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        f.procs.get_mut(&10).unwrap().start_ticks += 1;
        f.spend(10, 100, 0);
        assert!(j.check(t0 + ms(100), 1, &mut f).is_empty());
        let (t, _) = silent_along(&mut j, &mut f, 10, t0 + ms(100), 5000, (0, 100)).unwrap();
        assert_eq!(t, t0 + ms(2100));
    }

    #[test]
    fn the_learners_own_pause_is_not_credited_again_as_the_actors_wait() {
        let mut f = FakeSched::with(&[10]);
        let (mut j, t0) = one_actor(&mut f);
        // the learner and the actor were both descheduled for 1.5 s: the pause moves the
        // actor's clock on once
        f.spend(10, 1500, 0);
        assert!(j.check(t0 + ms(1500), 1, &mut f).is_empty());
        let (t, _) = silent_along(&mut j, &mut f, 10, t0 + ms(1500), 5000, (0, 100)).unwrap();
        assert_eq!(t, t0 + ms(3600));
    }

    #[test]
    fn ties_for_a_turn_go_by_actor_id_not_process_id() {
        let (mut j, t0) = judge();
        j.child_started(30, 0, t0);
        j.child_started(20, 1, t0);
        assert_eq!(j.plan_shares(1, 201, 100, t0), vec![(30, 101), (20, 100)]);
    }
}
