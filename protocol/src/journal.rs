//! Owns the results journal's record codec (docs/daemon.md "Results journal"): the
//! 160-byte record the daemon appends for every trigger (accepted, then its result), its
//! encoding and decoding, and a read-only reader of a journal's two generations for tools
//! (`dcspose inspect journal`). The daemon's journal files, their repair and numbering
//! live in the daemon (`dcspose_daemon::journal`); this crate only knows the bytes.
//!
//! Layout: 0 magic `DCSJ` | 4 version (1) | 5 status (0 ok, 1 ng, 2 failed, 3 accepted) |
//! 6 reason (order of [`Failure::ALL`]) | 7 source | 8 seq u64 | 16 time_ms u64 | 24 part
//! length (0xff: none) | 25 part bytes [32] | 57 box present | 58 box 4 x i32 | 74 R 9 x f32
//! | 110 t 3 x f32 | 122 score f32 | 126 timings 4 x u32 | 142 reserved (zero) | 156
//! CRC-32 (IEEE) of bytes 0..156. Little endian.

use std::path::{Path, PathBuf};

use crate::le::{get_f32, get_u32, get_u64, put_f32, put_u32, put_u64};
use crate::result::{Failure, Outcome, PartName, Pose, PoseResult, Timings};
use crate::Source;

/// Bytes per record.
pub const RECORD_SIZE: usize = 160;
/// The largest sequence number a record may hold (2^53: exact in every JSON reader). A
/// record above it is damage or forgery, never a number the daemon gave.
pub const MAX_SEQ: u64 = 1 << 53;
/// The first 4 bytes of every record.
pub const MAGIC: &[u8; 4] = b"DCSJ";
const VERSION: u8 = 1;
/// Status byte of an accepted record.
pub const ACCEPTED: u8 = 3;

/// The previous generation's path: `path` with `.old` appended.
pub fn old_path(path: &Path) -> PathBuf {
    with_suffix(path, ".old")
}

/// Where undecodable content of `path` is kept: `path` with `.corrupt` appended.
pub fn corrupt_path(path: &Path) -> PathBuf {
    with_suffix(path, ".corrupt")
}

/// `path` with `suffix` appended to its last component.
pub fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// One decoded record.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// A trigger was numbered (the result it gets if it never finishes).
    Accepted(PoseResult),
    /// A result.
    Result(PoseResult),
}

/// The record of trigger `r.seq` being numbered (`accepted`); `r` is the result it stands
/// for if the trigger never finishes.
pub fn encode_accepted(r: &PoseResult) -> [u8; RECORD_SIZE] {
    let mut buf = encode(r);
    buf[5] = ACCEPTED;
    seal(&mut buf);
    buf
}

/// What [`read_journal`] found: results in sequence order (an accepted record without a
/// result counts as the result it stands for, as the daemon's open does) and the count of
/// records that did not decode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JournalContent {
    /// One result per number, oldest first.
    pub results: Vec<PoseResult>,
    /// Records skipped (torn, bad checksum, unknown codes).
    pub bad_records: usize,
}

/// Reads a journal's results read-only: `path.old`, then `path`. `Ok(None)` when neither
/// file exists.
pub fn read_journal(path: &Path) -> std::io::Result<Option<JournalContent>> {
    let mut out = JournalContent::default();
    let mut accepted = Vec::new();
    let mut found = false;
    for p in [old_path(path), path.to_path_buf()] {
        let bytes = match std::fs::read(&p) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        found = true;
        for chunk in bytes.chunks(RECORD_SIZE) {
            match decode_record(chunk) {
                Some(Record::Result(r)) => out.results.push(r),
                Some(Record::Accepted(a)) => accepted.push(a),
                None => out.bad_records += 1,
            }
        }
    }
    if !found {
        return Ok(None);
    }
    let done: std::collections::BTreeSet<u64> = out.results.iter().map(|r| r.seq).collect();
    out.results
        .extend(accepted.into_iter().filter(|a| !done.contains(&a.seq)));
    out.results.sort_by_key(|r| r.seq);
    out.results.dedup_by_key(|r| r.seq);
    Ok(Some(out))
}

fn put_f32s(buf: &mut [u8], vals: &[f32]) {
    for (i, v) in vals.iter().enumerate() {
        put_f32(buf, i * 4, *v);
    }
}

/// Encodes one result as a journal record.
pub fn encode(r: &PoseResult) -> [u8; RECORD_SIZE] {
    let mut b = [0u8; RECORD_SIZE];
    b[0..4].copy_from_slice(MAGIC);
    b[4] = VERSION;
    b[7] = r.source.code();
    put_u64(&mut b, 8, r.seq);
    put_u64(&mut b, 16, r.time_ms);
    match &r.part {
        Some(p) => {
            b[24] = p.len() as u8;
            b[25..25 + p.len()].copy_from_slice(p.as_bytes());
        }
        None => b[24] = 0xff,
    }
    if let Some(bx) = r.roi {
        b[57] = 1;
        for (i, v) in bx.iter().enumerate() {
            put_u32(&mut b, 58 + i * 4, *v as u32);
        }
    }
    match r.outcome {
        Outcome::Pose {
            pose,
            score,
            accepted,
        } => {
            b[5] = if accepted { 0 } else { 1 };
            put_f32s(&mut b[74..110], &pose.r);
            put_f32s(&mut b[110..122], &pose.t);
            put_f32s(&mut b[122..126], &[score]);
        }
        Outcome::Failed(f) => {
            b[5] = 2;
            b[6] = f.code();
        }
    }
    let t = &r.timings;
    for (i, v) in [t.queued_us, t.capture_us, t.estimate_us, t.total_us]
        .iter()
        .enumerate()
    {
        put_u32(&mut b, 126 + i * 4, *v);
    }
    seal(&mut b);
    b
}

/// Writes the record's CRC (after a change to its bytes).
pub fn seal(b: &mut [u8; RECORD_SIZE]) {
    let crc = crc32fast::hash(&b[..156]);
    put_u32(b, 156, crc);
}

/// Decodes one result record; `None` if it is an accepted record, or its magic, version,
/// checksum or contents are bad.
pub fn decode(b: &[u8]) -> Option<PoseResult> {
    match decode_record(b)? {
        Record::Result(r) => Some(r),
        Record::Accepted(_) => None,
    }
}

/// Decodes one record; `None` if its magic, version, checksum or contents are bad, or its
/// number is above [`MAX_SEQ`].
pub fn decode_record(b: &[u8]) -> Option<Record> {
    if b.len() != RECORD_SIZE || &b[0..4] != MAGIC || b[4] != VERSION {
        return None;
    }
    if crc32fast::hash(&b[..156]) != get_u32(b, 156) {
        return None;
    }
    if get_u64(b, 8) > MAX_SEQ {
        return None;
    }
    let source = Source::from_code(b[7])?;
    let part = match b[24] {
        0xff => None,
        n if (n as usize) <= 32 => {
            let s = std::str::from_utf8(&b[25..25 + n as usize]).ok()?;
            Some(PartName::try_from(s).ok()?)
        }
        _ => return None,
    };
    let roi = match b[57] {
        0 => None,
        1 => {
            let mut bx = [0i32; 4];
            for (i, v) in bx.iter_mut().enumerate() {
                *v = get_u32(b, 58 + i * 4) as i32;
            }
            Some(bx)
        }
        _ => return None,
    };
    let outcome = match b[5] {
        0 | 1 => {
            let mut r = [0f32; 9];
            let mut t = [0f32; 3];
            for (i, v) in r.iter_mut().enumerate() {
                *v = get_f32(b, 74 + i * 4);
            }
            for (i, v) in t.iter_mut().enumerate() {
                *v = get_f32(b, 110 + i * 4);
            }
            Outcome::Pose {
                pose: Pose { r, t },
                score: get_f32(b, 122),
                accepted: b[5] == 0,
            }
        }
        2 | ACCEPTED => Outcome::Failed(Failure::from_code(b[6])?),
        _ => return None,
    };
    let timings = Timings {
        queued_us: get_u32(b, 126),
        capture_us: get_u32(b, 130),
        estimate_us: get_u32(b, 134),
        total_us: get_u32(b, 138),
    };
    let r = PoseResult {
        seq: get_u64(b, 8),
        time_ms: get_u64(b, 16),
        source,
        part,
        roi,
        outcome,
        // Base poses and the instance list are not journalled (docs/daemon.md
        // "Journal"): the record keeps the best instance as the top-level pose.
        robot: None,
        instances: Default::default(),
        timings,
    };
    Some(if b[5] == ACCEPTED {
        Record::Accepted(r)
    } else {
        Record::Result(r)
    })
}

/// A result that varies with `seq` in every field the record holds (outcome, part, box,
/// source, timings): for round-trip tests here and in the daemon.
#[doc(hidden)]
pub fn example_result(seq: u64) -> PoseResult {
    let outcome = if seq % 3 == 2 {
        Outcome::Failed(Failure::NotFound)
    } else {
        Outcome::Pose {
            pose: Pose {
                r: [1., 0., 0., 0., 1., 0., 0., 0., 1.],
                t: [seq as f32, -2.5, 700.0],
            },
            score: 0.5 + seq as f32 * 0.01,
            accepted: seq.is_multiple_of(3),
        }
    };
    PoseResult {
        seq,
        time_ms: 1_700_000_000_000 + seq,
        source: if seq.is_multiple_of(2) {
            Source::Gpio
        } else {
            Source::Socket
        },
        part: if seq % 4 == 1 {
            None
        } else {
            crate::result::part_name("obj_05")
        },
        roi: if seq.is_multiple_of(2) {
            Some([10, -20, 30, 40])
        } else {
            None
        },
        outcome,
        robot: None,
        instances: Default::default(),
        timings: Timings {
            queued_us: 1,
            capture_us: 2,
            estimate_us: 3,
            total_us: seq as u32,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip() {
        for s in 0..12 {
            let r = example_result(s);
            assert_eq!(decode(&encode(&r)), Some(r));
        }
    }

    /// Detect mode: the record keeps the best instance (the top-level pose), not the list;
    /// `empty` has its own code.
    #[test]
    fn detect_results_keep_the_best_instance_and_empty_round_trips() {
        let mut r = example_result(3);
        let inst = crate::result::Instance {
            part: crate::result::part_name("obj_05").unwrap(),
            pose: Pose::default(),
            score: 0.9,
            match_score: 0.7,
            bbox: [1, 2, 3, 4],
            ..Default::default()
        };
        r.instances = [inst.clone(), inst].into_iter().collect();
        let back = decode(&encode(&r)).unwrap();
        assert!(back.instances.is_empty());
        assert_eq!(
            (back.outcome, back.part.clone()),
            (r.outcome, r.part.clone())
        );
        r.outcome = Outcome::Failed(Failure::Empty);
        r.instances.clear();
        assert_eq!(decode(&encode(&r)), Some(r));
    }

    #[test]
    fn any_flipped_bit_is_detected() {
        let b = encode(&example_result(4));
        for byte in [0, 5, 8, 30, 100, 150, 157] {
            let mut c = b;
            c[byte] ^= 0x10;
            assert_eq!(decode(&c), None, "flip in byte {byte}");
        }
    }
}
