//! Owns the results journal: a bounded, append-only record of every result on disk that
//! survives a restart and a `kill -9`, plus the in-memory history the socket reads.
//!
//! # Format (docs/daemon.md "Journal")
//! Two files: the journal path, e.g. `/var/lib/dcspose/journal.bin` (appended to), and the
//! same path with `.old` appended (the previous generation). Each holds fixed-size records
//! of [`RECORD_SIZE`] bytes, little endian, each starting with the magic `DCSJ` and ending
//! with a CRC-32 of the rest. A trigger writes an *accepted* record before its number is
//! given out, and its result record when it ends. When the current file holds
//! `capacity / 2` results it is renamed over `.old` and a new one begins, so the journal
//! keeps between `capacity / 2` and `capacity` results.
//!
//! # Safety on open
//! The files are opened with `O_NOFOLLOW` and created `0600`; a symlink, a non-regular
//! file, or a file that does not start with the magic is refused with an error naming it,
//! and never written to. Anything undecodable (a torn tail, a bad record, a number above
//! [`MAX_SEQ`]) is copied, whole file, to `<file>.corrupt` before the file is rewritten with
//! its good records. An accepted record without a result (the daemon died in between)
//! gets a `failed` / `interrupted` result, journalled at once. The next sequence number is
//! one past the largest one read (accepted or result); if a journal had bad records and
//! no good one, numbering cannot continue safely and opening fails.
//!
//! Appending (and turning a generation over) allocates nothing. Writes are plain `write(2)`
//! calls of one record: the page cache keeps them across a process kill. `fsync = true`
//! adds an `fdatasync` per record (accepted and result), for power loss.

use std::collections::VecDeque;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use crate::result::{
    Failure, Outcome, PartName, Pose, PoseResult, Source, Timings, TriggerRequest,
};

/// Bytes per record.
pub const RECORD_SIZE: usize = 160;
/// The largest sequence number the journal accepts (2^53: exact in every JSON reader). A
/// record above it is damage or forgery, never a number this daemon gave.
pub const MAX_SEQ: u64 = 1 << 53;
const MAGIC: &[u8; 4] = b"DCSJ";
const VERSION: u8 = 1;
/// Status byte of an accepted record.
const ACCEPTED: u8 = 3;

/// The previous generation's path: `path` with `.old` appended.
pub fn old_path(path: &Path) -> PathBuf {
    with_suffix(path, ".old")
}

/// Where undecodable content of `path` is kept: `path` with `.corrupt` appended.
pub fn corrupt_path(path: &Path) -> PathBuf {
    with_suffix(path, ".corrupt")
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// A journal failure, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// An I/O error on a file.
    #[error("journal {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: io::Error,
    },
    /// The capacity is too small.
    #[error("journal capacity {0} is too small (at least 2 records)")]
    Capacity(usize),
    /// A symlink, device or folder at a journal path.
    #[error("journal {0} is a symlink or not a regular file; refusing to use it")]
    NotAFile(PathBuf),
    /// A file that is not a dcsposed journal.
    #[error("journal {0} is not a dcsposed journal (no DCSJ magic); refusing to touch it (move it away or set [journal] path)")]
    Foreign(PathBuf),
    /// Damage without one good record: the highest number given is unknown.
    #[error("journal {path} has no valid record left (its content is kept in {kept}); numbering cannot continue safely: remove both files to start at 0")]
    NoValidRecord {
        /// The journal.
        path: PathBuf,
        /// Where its content was kept.
        kept: PathBuf,
    },
}

/// What [`Journal::open`] found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Recovery {
    /// Results read back.
    pub records: usize,
    /// Bytes of a torn last record cut off.
    pub torn_bytes: u64,
    /// Records skipped because their checksum or contents were bad.
    pub bad_records: usize,
    /// Triggers numbered but never finished (now `failed` / `interrupted`).
    pub interrupted: usize,
    /// Files whose undecodable content was kept aside (`<file>.corrupt`).
    pub kept_aside: Vec<PathBuf>,
}

/// The journal: files plus in-memory history.
#[derive(Debug)]
pub struct Journal {
    cur_path: PathBuf,
    old_path: PathBuf,
    file: File,
    cur_records: usize,
    per_file: usize,
    fsync: bool,
    history: VecDeque<PoseResult>,
    capacity: usize,
    next_seq: u64,
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> JournalError + '_ {
    move |source| JournalError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens a journal file without following a symlink, created `0600`.
fn open_file(path: &Path, opts: &mut OpenOptions) -> Result<File, JournalError> {
    let f = opts
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(|e| match e.raw_os_error() {
            Some(libc::ELOOP) => JournalError::NotAFile(path.to_path_buf()),
            _ => io_err(path)(e),
        })?;
    let meta = f.metadata().map_err(io_err(path))?;
    if !meta.is_file() {
        return Err(JournalError::NotAFile(path.to_path_buf()));
    }
    Ok(f)
}

fn open_append(path: &Path) -> Result<File, JournalError> {
    open_file(path, OpenOptions::new().create(true).append(true))
}

/// One decoded record.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// A trigger was numbered (the result it gets if it never finishes).
    Accepted(PoseResult),
    /// A result.
    Result(PoseResult),
}

/// What one file held.
#[derive(Default)]
struct FileContent {
    accepted: Vec<PoseResult>,
    results: Vec<PoseResult>,
}

impl Journal {
    /// Opens (or creates) the journal file `path` (and its parent folder), keeping at most
    /// `capacity` results.
    pub fn open(
        path: &Path,
        capacity: usize,
        fsync: bool,
    ) -> Result<(Self, Recovery), JournalError> {
        if capacity < 2 {
            return Err(JournalError::Capacity(capacity));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        let per_file = capacity / 2;
        let mut rec = Recovery::default();
        let old_path = old_path(path);
        let cur_path = path.to_path_buf();
        let old = read_file(&old_path, &mut rec)?;
        let cur = read_file(&cur_path, &mut rec)?;
        let cur_records = cur.results.len();
        let mut results: Vec<PoseResult> = old.results.into_iter().chain(cur.results).collect();
        results.sort_by_key(|r| r.seq);
        results.dedup_by_key(|r| r.seq);
        let accepted: Vec<PoseResult> = old.accepted.into_iter().chain(cur.accepted).collect();
        let next_seq = results
            .iter()
            .chain(&accepted)
            .map(|r| r.seq + 1)
            .max()
            .unwrap_or(0);
        if next_seq == 0 && rec.bad_records > 0 {
            return Err(JournalError::NoValidRecord {
                path: cur_path,
                kept: rec.kept_aside.first().cloned().unwrap_or_default(),
            });
        }
        let interrupted: Vec<PoseResult> = accepted
            .into_iter()
            .filter(|a| results.binary_search_by_key(&a.seq, |r| r.seq).is_err())
            .collect();
        let mut history: VecDeque<PoseResult> = results.into();
        let file = open_append(&cur_path)?;
        let mut j = Self {
            cur_path,
            old_path,
            file,
            cur_records,
            per_file,
            fsync,
            history: VecDeque::new(),
            capacity,
            next_seq,
        };
        history.reserve(capacity);
        j.history = history;
        rec.interrupted = interrupted.len();
        for r in interrupted {
            j.insert_sorted(&r)?;
        }
        while j.history.len() > capacity {
            j.history.pop_front();
        }
        rec.records = j.history.len();
        Ok((j, rec))
    }

    /// One past the largest sequence number journalled.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// The newest result (the highest number).
    pub fn last(&self) -> Option<&PoseResult> {
        self.history.back()
    }

    /// The result with sequence number `seq`, if still kept.
    pub fn get(&self, seq: u64) -> Option<&PoseResult> {
        // Sequence numbers increase along the history: binary search.
        let i = self.history.binary_search_by_key(&seq, |r| r.seq).ok()?;
        self.history.get(i)
    }

    /// Results kept, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &PoseResult> {
        self.history.iter()
    }

    /// Journals that trigger `seq` was numbered, before the number is given out: if the
    /// daemon dies before its result, the next start gives it `failed` / `interrupted`.
    /// Allocates nothing.
    pub fn accept(
        &mut self,
        seq: u64,
        time_ms: u64,
        source: Source,
        request: &TriggerRequest,
    ) -> Result<(), JournalError> {
        self.next_seq = self.next_seq.max(seq + 1);
        let r = PoseResult::failed(seq, time_ms, source, request, Failure::Interrupted);
        let mut buf = encode(&r);
        buf[5] = ACCEPTED;
        seal(&mut buf);
        self.write(&buf)
    }

    /// Appends `r` to disk and history. Allocates nothing. The history keeps the result
    /// even if the disk write fails. Results come in sequence order (the controller
    /// publishes them so); one out of order is placed where it belongs.
    pub fn append(&mut self, r: &PoseResult) -> Result<(), JournalError> {
        if self.history.len() == self.capacity {
            self.history.pop_front();
        }
        self.insert_sorted(r)
    }

    fn insert_sorted(&mut self, r: &PoseResult) -> Result<(), JournalError> {
        match self.history.back() {
            Some(last) if last.seq >= r.seq => {
                let i = self.history.partition_point(|h| h.seq < r.seq);
                self.history.insert(i, r.clone());
            }
            _ => self.history.push_back(r.clone()),
        }
        self.next_seq = self.next_seq.max(r.seq + 1);
        if self.cur_records >= self.per_file {
            self.rotate()?;
        }
        self.write(&encode(r))?;
        self.cur_records += 1;
        Ok(())
    }

    fn write(&mut self, buf: &[u8; RECORD_SIZE]) -> Result<(), JournalError> {
        self.file.write_all(buf).map_err(io_err(&self.cur_path))?;
        if self.fsync {
            self.file.sync_data().map_err(io_err(&self.cur_path))?;
        }
        Ok(())
    }

    /// Paths are kept from `open`: turning a generation over allocates nothing either
    /// (short paths go to the kernel through a stack buffer).
    fn rotate(&mut self) -> Result<(), JournalError> {
        fs::rename(&self.cur_path, &self.old_path).map_err(io_err(&self.cur_path))?;
        self.file = open_append(&self.cur_path)?;
        self.cur_records = 0;
        Ok(())
    }
}

/// Reads the records of one journal file (absent: empty). Refuses a symlink, a
/// non-regular file and a foreign file; keeps undecodable content aside in
/// `<file>.corrupt` and rewrites the file with its good records.
fn read_file(path: &Path, rec: &mut Recovery) -> Result<FileContent, JournalError> {
    let mut f = match open_file(path, OpenOptions::new().read(true)) {
        Ok(f) => f,
        Err(JournalError::Io { source, .. }) if source.kind() == io::ErrorKind::NotFound => {
            return Ok(FileContent::default())
        }
        Err(e) => return Err(e),
    };
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).map_err(io_err(path))?;
    let head = &bytes[..bytes.len().min(MAGIC.len())];
    if !MAGIC.starts_with(head) && head.iter().any(|&b| b != 0) {
        return Err(JournalError::Foreign(path.to_path_buf()));
    }
    let mut out = FileContent::default();
    let mut good = Vec::with_capacity(bytes.len());
    let mut torn = bytes.len() % RECORD_SIZE;
    for chunk in bytes.chunks_exact(RECORD_SIZE) {
        match decode_record(chunk) {
            Some(Record::Accepted(a)) => out.accepted.push(a),
            Some(Record::Result(r)) => out.results.push(r),
            // All zeros: the size grew before the data landed (a torn write).
            None if chunk.iter().all(|&b| b == 0) => {
                torn += RECORD_SIZE;
                continue;
            }
            None => {
                rec.bad_records += 1;
                continue;
            }
        }
        good.extend_from_slice(chunk);
    }
    rec.torn_bytes += torn as u64;
    if good.len() < bytes.len() {
        let kept = corrupt_path(path);
        fs::write(&kept, &bytes).map_err(io_err(&kept))?;
        let tmp = with_suffix(path, ".tmp");
        let _ = fs::remove_file(&tmp);
        let mut t = open_file(&tmp, OpenOptions::new().create_new(true).write(true))?;
        t.write_all(&good).map_err(io_err(&tmp))?;
        t.sync_all().map_err(io_err(&tmp))?;
        fs::rename(&tmp, path).map_err(io_err(path))?;
        rec.kept_aside.push(kept);
    }
    Ok(out)
}

fn put_f32s(buf: &mut [u8], vals: &[f32]) {
    for (i, v) in vals.iter().enumerate() {
        buf[i * 4..i * 4 + 4].copy_from_slice(&v.to_le_bytes());
    }
}

fn get_f32(buf: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(buf[at..at + 4].try_into().expect("4 bytes"))
}

fn get_u32(buf: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(buf[at..at + 4].try_into().expect("4 bytes"))
}

fn get_u64(buf: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(buf[at..at + 8].try_into().expect("8 bytes"))
}

// Layout: 0 magic[4] | 4 version | 5 status (0 ok, 1 ng, 2 failed, 3 accepted) | 6 reason | 7 source |
// 8 seq u64 | 16 time_ms u64 | 24 part_len (0xff none) | 25 part[32] | 57 has_box |
// 58 box 4 x i32 | 74 R 9 x f32 | 110 t 3 x f32 | 122 score f32 | 126 timings 4 x u32 |
// 142 reserved (zero) | 156 crc32 of bytes 0..156.
/// Encodes one result as a journal record.
pub fn encode(r: &PoseResult) -> [u8; RECORD_SIZE] {
    let mut b = [0u8; RECORD_SIZE];
    b[0..4].copy_from_slice(MAGIC);
    b[4] = VERSION;
    b[7] = r.source.code();
    b[8..16].copy_from_slice(&r.seq.to_le_bytes());
    b[16..24].copy_from_slice(&r.time_ms.to_le_bytes());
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
            b[58 + i * 4..62 + i * 4].copy_from_slice(&v.to_le_bytes());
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
        b[126 + i * 4..130 + i * 4].copy_from_slice(&v.to_le_bytes());
    }
    seal(&mut b);
    b
}

/// Writes the record's CRC.
fn seal(b: &mut [u8; RECORD_SIZE]) {
    let crc = crc32fast::hash(&b[..156]);
    b[156..160].copy_from_slice(&crc.to_le_bytes());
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::part_name;

    fn sample(seq: u64) -> PoseResult {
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
                part_name("obj_05")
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

    #[test]
    fn records_round_trip() {
        for s in 0..12 {
            let r = sample(s);
            assert_eq!(decode(&encode(&r)), Some(r));
        }
    }

    /// Detect mode: the record keeps the best instance (the top-level pose), not the list;
    /// `empty` has its own code.
    #[test]
    fn detect_results_keep_the_best_instance_and_empty_round_trips() {
        let mut r = sample(3);
        let inst = crate::result::Instance {
            part: part_name("obj_05").unwrap(),
            pose: Pose::default(),
            score: 0.9,
            match_score: 0.7,
            bbox: [1, 2, 3, 4],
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
        let b = encode(&sample(4));
        for byte in [0, 5, 8, 30, 100, 150, 157] {
            let mut c = b;
            c[byte] ^= 0x10;
            assert_eq!(decode(&c), None, "flip in byte {byte}");
        }
    }

    #[test]
    fn restart_continues_sequence_and_keeps_results() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut j, rec) = Journal::open(&dir.path().join("j.bin"), 10, false).unwrap();
            assert_eq!(rec, Recovery::default());
            for s in 0..4 {
                j.append(&sample(s)).unwrap();
            }
        }
        let (j, rec) = Journal::open(&dir.path().join("j.bin"), 10, false).unwrap();
        assert_eq!(rec.records, 4);
        assert_eq!(j.next_seq(), 4);
        assert_eq!(j.get(2), Some(&sample(2)));
        assert_eq!(j.last(), Some(&sample(3)));
        assert_eq!(j.get(9), None);
    }

    #[test]
    fn torn_last_record_is_dropped_and_earlier_kept() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut j, _) = Journal::open(&dir.path().join("j.bin"), 100, false).unwrap();
            for s in 0..5 {
                j.append(&sample(s)).unwrap();
            }
        }
        let cur = dir.path().join("j.bin");
        // A kill -9 in the middle of the write of record 5: only part of it landed.
        let mut f = OpenOptions::new().append(true).open(&cur).unwrap();
        f.write_all(&encode(&sample(5))[..77]).unwrap();
        drop(f);
        let (mut j, rec) = Journal::open(&dir.path().join("j.bin"), 100, false).unwrap();
        assert_eq!(rec.records, 5);
        assert_eq!(rec.torn_bytes, 77);
        assert_eq!(j.next_seq(), 5);
        assert_eq!(fs::metadata(&cur).unwrap().len(), 5 * RECORD_SIZE as u64);
        // Appending after repair lands on a record boundary and reads back.
        j.append(&sample(5)).unwrap();
        drop(j);
        let (j, rec) = Journal::open(&dir.path().join("j.bin"), 100, false).unwrap();
        assert_eq!((rec.records, rec.torn_bytes, rec.bad_records), (6, 0, 0));
        assert_eq!(j.last(), Some(&sample(5)));
    }

    #[test]
    fn zero_filled_tail_is_torn_and_middle_damage_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut j, _) = Journal::open(&dir.path().join("j.bin"), 100, false).unwrap();
            for s in 0..6 {
                j.append(&sample(s)).unwrap();
            }
        }
        let cur = dir.path().join("j.bin");
        let mut bytes = fs::read(&cur).unwrap();
        bytes[2 * RECORD_SIZE + 40] ^= 1; // damage record 2
        bytes.extend_from_slice(&[0u8; RECORD_SIZE]); // size grew, data never landed
        fs::write(&cur, &bytes).unwrap();
        let (j, rec) = Journal::open(&dir.path().join("j.bin"), 100, false).unwrap();
        assert_eq!(rec.bad_records, 1);
        assert_eq!(rec.torn_bytes, RECORD_SIZE as u64);
        assert_eq!(rec.records, 5);
        assert_eq!(j.get(2), None);
        assert_eq!(j.get(3), Some(&sample(3)));
        assert_eq!(j.next_seq(), 6);
    }

    #[test]
    fn rotation_bounds_the_journal() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut j, _) = Journal::open(&dir.path().join("j.bin"), 6, false).unwrap();
            for s in 0..20 {
                j.append(&sample(s)).unwrap();
            }
            assert_eq!(j.iter().count(), 6);
            assert_eq!(j.iter().next().unwrap().seq, 14);
        }
        let size = |n: &str| fs::metadata(dir.path().join(n)).unwrap().len();
        assert!(size("j.bin") <= 3 * RECORD_SIZE as u64);
        assert_eq!(size("j.bin.old"), 3 * RECORD_SIZE as u64);
        let (j, rec) = Journal::open(&dir.path().join("j.bin"), 6, false).unwrap();
        assert!(rec.records >= 3 && rec.records <= 6, "{rec:?}");
        assert_eq!(j.next_seq(), 20);
        assert_eq!(j.last().unwrap().seq, 19);
    }

    #[test]
    fn unwritable_dir_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain");
        fs::write(&file, b"x").unwrap();
        let e = Journal::open(&file.join("sub").join("j.bin"), 10, false).unwrap_err();
        assert!(e.to_string().contains("plain"), "{e}");
        assert!(Journal::open(&dir.path().join("j.bin"), 1, false)
            .unwrap_err()
            .to_string()
            .contains("capacity"));
    }
}
