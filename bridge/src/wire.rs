//! The bytes of the link: one Zenoh payload per message, little-endian, fixed-size header
//! fields then the `f64` body. Decoding checks every length: the bytes come from another
//! host and are untrusted (what they say is then validated like every local chunk).

use common::msg::{ChunkHeader, Heartbeat, WeightsHeader};

/// The largest body accepted from the link, in `f64` (64 MiB).
pub const MAX_BODY: usize = 8 << 20;

const CHUNK_TAG: u8 = b'C';
const BEAT_TAG: u8 = b'H';
const WEIGHTS_TAG: u8 = b'W';
const CHUNK_HEAD: usize = 1 + 3 * 8 + 12 * 4 + 20;
const BEAT_LEN: usize = 1 + 3 * 8 + 2 * 4;
const WEIGHTS_HEAD: usize = 1 + 3 * 8 + 8 * 4 + 3 * 8;

/// Why bytes from the link were refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WireError {
    #[error("{what}: {len} bytes, expected {expected}")]
    Length {
        what: &'static str,
        len: usize,
        expected: String,
    },
    #[error("unknown message tag {0:#04x}")]
    Tag(u8),
    #[error("{what}: a body of {len} values, more than {MAX_BODY}")]
    TooLarge { what: &'static str, len: usize },
}

struct Writer(Vec<u8>);

impl Writer {
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn body(&mut self, b: &[f64]) {
        for x in b {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        // lengths are checked before reading
        let (a, rest) = self.0.split_at(N);
        self.0 = rest;
        a.try_into().unwrap_or([0; N])
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn body(&mut self) -> Vec<f64> {
        let b = self
            .0
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect();
        self.0 = &[];
        b
    }
}

fn check_body(what: &'static str, bytes: &[u8], head: usize) -> Result<(), WireError> {
    if bytes.len() < head || !(bytes.len() - head).is_multiple_of(8) {
        return Err(WireError::Length {
            what,
            len: bytes.len(),
            expected: format!("{head} + 8 k"),
        });
    }
    let len = (bytes.len() - head) / 8;
    if len > MAX_BODY {
        return Err(WireError::TooLarge { what, len });
    }
    Ok(())
}

/// A chunk: its header and body.
pub fn encode_chunk(h: &ChunkHeader, body: &[f64]) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(CHUNK_HEAD + 8 * body.len()));
    w.0.push(CHUNK_TAG);
    w.u64(h.policy_version);
    w.u64(h.seq);
    w.u64(h.sent_at_ns);
    for v in [
        h.actor_id,
        h.actor_pid,
        h.steps,
        h.obs_dim,
        h.act_dim,
        h.episodes_finished,
        h.falls,
        h.truncations,
        h.segments,
        h.diverged,
        h.pushes,
        0,
    ] {
        w.u32(v);
    }
    w.0.extend_from_slice(&h.config_digest);
    w.body(body);
    w.0
}

/// Reads a chunk written by [`encode_chunk`].
pub fn decode_chunk(bytes: &[u8]) -> Result<(ChunkHeader, Vec<f64>), WireError> {
    check_body("chunk", bytes, CHUNK_HEAD)?;
    if bytes[0] != CHUNK_TAG {
        return Err(WireError::Tag(bytes[0]));
    }
    let mut r = Reader(&bytes[1..]);
    let mut h = ChunkHeader {
        policy_version: r.u64(),
        seq: r.u64(),
        sent_at_ns: r.u64(),
        ..Default::default()
    };
    for f in [
        &mut h.actor_id,
        &mut h.actor_pid,
        &mut h.steps,
        &mut h.obs_dim,
        &mut h.act_dim,
        &mut h.episodes_finished,
        &mut h.falls,
        &mut h.truncations,
        &mut h.segments,
        &mut h.diverged,
        &mut h.pushes,
    ] {
        *f = r.u32();
    }
    let _reserved = r.u32();
    h.config_digest = r.take();
    Ok((h, r.body()))
}

/// A heartbeat.
pub fn encode_heartbeat(hb: &Heartbeat) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(BEAT_LEN));
    w.0.push(BEAT_TAG);
    w.u64(hb.seq);
    w.u64(hb.policy_version);
    w.u64(hb.env_steps);
    w.u32(hb.actor_id);
    w.u32(hb.pid);
    w.0
}

/// Reads a heartbeat written by [`encode_heartbeat`].
pub fn decode_heartbeat(bytes: &[u8]) -> Result<Heartbeat, WireError> {
    if bytes.len() != BEAT_LEN {
        return Err(WireError::Length {
            what: "heartbeat",
            len: bytes.len(),
            expected: BEAT_LEN.to_string(),
        });
    }
    if bytes[0] != BEAT_TAG {
        return Err(WireError::Tag(bytes[0]));
    }
    let mut r = Reader(&bytes[1..]);
    Ok(Heartbeat {
        seq: r.u64(),
        policy_version: r.u64(),
        env_steps: r.u64(),
        actor_id: r.u32(),
        pid: r.u32(),
    })
}

/// Weights: header and the whole body (parameters, statistics, share table).
pub fn encode_weights(h: &WeightsHeader, body: &[f64]) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(WEIGHTS_HEAD + 8 * body.len()));
    w.0.push(WEIGHTS_TAG);
    w.u64(h.version);
    w.u64(h.sent_at_ns);
    w.u64(h.obs_count);
    for v in [
        h.n_policy_params,
        h.obs_dim,
        h.act_dim,
        h.steps_per_actor,
        h.flags,
        h.n_shares,
        h.learner_pid,
        h.reserved,
    ] {
        w.u32(v);
    }
    w.0.extend_from_slice(&h.push_max_newtons.to_le_bytes());
    w.0.extend_from_slice(&h.terrain_max_m.to_le_bytes());
    w.0.extend_from_slice(&h.command_ramp.to_le_bytes());
    w.body(body);
    w.0
}

/// Reads weights written by [`encode_weights`]; the body must be as long as the header
/// says (parameters, two statistics vectors, the share table).
pub fn decode_weights(bytes: &[u8]) -> Result<(WeightsHeader, Vec<f64>), WireError> {
    check_body("weights", bytes, WEIGHTS_HEAD)?;
    if bytes[0] != WEIGHTS_TAG {
        return Err(WireError::Tag(bytes[0]));
    }
    let mut r = Reader(&bytes[1..]);
    let mut h = WeightsHeader {
        version: r.u64(),
        sent_at_ns: r.u64(),
        obs_count: r.u64(),
        ..Default::default()
    };
    for f in [
        &mut h.n_policy_params,
        &mut h.obs_dim,
        &mut h.act_dim,
        &mut h.steps_per_actor,
        &mut h.flags,
        &mut h.n_shares,
        &mut h.learner_pid,
        &mut h.reserved,
    ] {
        *f = r.u32();
    }
    h.push_max_newtons = f64::from_le_bytes(r.take());
    h.terrain_max_m = f64::from_le_bytes(r.take());
    h.command_ramp = f64::from_le_bytes(r.take());
    let body = r.body();
    let expected = h.n_policy_params as usize + 2 * h.obs_dim as usize + 2 * h.n_shares as usize;
    if body.len() != expected {
        return Err(WireError::Length {
            what: "weights body",
            len: body.len(),
            expected: expected.to_string(),
        });
    }
    Ok((h, body))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_reads_back_bit_for_bit() {
        let h = ChunkHeader {
            policy_version: 7,
            seq: 3,
            sent_at_ns: 99,
            actor_id: 1001,
            actor_pid: 4242,
            steps: 2,
            obs_dim: 3,
            act_dim: 1,
            pushes: 5,
            config_digest: [9; 20],
            ..Default::default()
        };
        let body = vec![1.5, -0.0, f64::MIN_POSITIVE, 3.0];
        let (h2, b2) = decode_chunk(&encode_chunk(&h, &body)).unwrap();
        assert_eq!(h2, h);
        assert_eq!(
            b2.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            body.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn truncated_or_foreign_bytes_are_refused() {
        let bytes = encode_chunk(&ChunkHeader::default(), &[1.0]);
        assert!(decode_chunk(&bytes[..bytes.len() - 1]).is_err());
        assert!(decode_chunk(&bytes[..10]).is_err());
        let mut other = bytes.clone();
        other[0] = b'X';
        assert_eq!(decode_chunk(&other), Err(WireError::Tag(b'X')));
        let hb = encode_heartbeat(&Heartbeat::default());
        assert!(decode_heartbeat(&hb[..hb.len() - 1]).is_err());
        assert!(decode_chunk(&hb).is_err());
    }

    #[test]
    fn weights_must_be_as_long_as_their_header_says() {
        let h = WeightsHeader {
            version: 4,
            n_policy_params: 2,
            obs_dim: 1,
            n_shares: 1,
            push_max_newtons: 22.5,
            terrain_max_m: 0.017,
            command_ramp: 0.375,
            ..Default::default()
        };
        let body = [1.0, 2.0, 3.0, 4.0, 77.0, 10.0];
        let (h2, b2) = decode_weights(&encode_weights(&h, &body)).unwrap();
        assert_eq!((h2, b2.as_slice()), (h, &body[..]));
        assert!(decode_weights(&encode_weights(&h, &body[..5])).is_err());
    }
}
