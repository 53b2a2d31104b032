//! What an actor host counts on its link: bytes each way, chunks and their env steps, and the
//! weights' latency from the learner's publication to their arrival here (the stamps of one
//! clock when the hosts share it, as in the namespace tests; across machines it needs
//! synchronised clocks). Printed as one JSON line when the host ends.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

#[derive(Default)]
pub struct LinkStats {
    bytes_up: AtomicU64,
    bytes_down: AtomicU64,
    chunks: AtomicU64,
    env_steps: AtomicU64,
    beats: AtomicU64,
    latencies_ns: Mutex<Vec<u64>>,
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl LinkStats {
    pub fn weights_in(&self, bytes: usize, sent_at_ns: u64) {
        self.bytes_down.fetch_add(bytes as u64, Relaxed);
        if sent_at_ns > 0
            && let Ok(mut l) = self.latencies_ns.lock()
        {
            l.push(now_ns().saturating_sub(sent_at_ns));
        }
    }

    pub fn chunk_out(&self, bytes: usize, steps: u32) {
        self.bytes_up.fetch_add(bytes as u64, Relaxed);
        self.chunks.fetch_add(1, Relaxed);
        self.env_steps.fetch_add(u64::from(steps), Relaxed);
    }

    pub fn beat_out(&self, bytes: usize) {
        self.bytes_up.fetch_add(bytes as u64, Relaxed);
        self.beats.fetch_add(1, Relaxed);
    }

    pub fn summary_json(&self, host: u16) -> String {
        let arrival = self
            .latencies_ns
            .lock()
            .map(|l| l.clone())
            .unwrap_or_default();
        let mut l = arrival.clone();
        l.sort_unstable();
        let ms = |ns: u64| ns as f64 / 1e6;
        let pick = |q: f64| {
            l.get(((l.len() as f64 - 1.0) * q).round() as usize)
                .copied()
        };
        let steps = self.env_steps.load(Relaxed);
        let (up, down) = (self.bytes_up.load(Relaxed), self.bytes_down.load(Relaxed));
        serde_json::json!({
            "host": host,
            "chunks": self.chunks.load(Relaxed),
            "heartbeats": self.beats.load(Relaxed),
            "env_steps": steps,
            "bytes_up": up,
            "bytes_down": down,
            "link_bytes_per_env_step": if steps > 0 { (up + down) as f64 / steps as f64 } else { 0.0 },
            "weights": l.len(),
            "weights_latency_ms_p50": pick(0.5).map(ms),
            "weights_latency_ms_min": l.first().copied().map(ms),
            "weights_latency_ms_p90": pick(0.9).map(ms),
            "weights_latency_ms_max": l.last().copied().map(ms),
            // in arrival order, rounded to 10 µs
            "weights_latency_ms": arrival.iter().map(|&n| (n / 10_000) as f64 / 100.0).collect::<Vec<_>>(),
        })
        .to_string()
    }
}
