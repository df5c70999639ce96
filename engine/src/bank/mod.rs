//! The template bank file: one file per object holding the template poses, boxes, masks
//! and INT8 features, written by [`BankBuilder`] and read whole into memory by
//! [`Bank::open`], which validates it before handing out borrowed slices
//! ([`Bank::templates`] gives the matcher's [`TemplateSet`] straight over that copy).
//!
//! Why a copy and not a memory map: a map of a file that is truncated or rewritten in
//! place (`cp new.bank obj.bank`) kills the reader with `SIGBUS` on its next access, and
//! no check before the access closes that race. The copy cannot change under the daemon;
//! [`Bank::check_unchanged`] tells (one `stat`, no allocation) when the file on disk is no
//! longer the bank that was read, so that the caller refuses to use a stale bank. A bank is
//! identified by its content: when the `stat` differs (a `touch`, an identical copy, a
//! reinstall of the same file) the file's 256-byte header, which holds the checksums of
//! header and payload and the extractor's hash, is read and compared with the one in
//! memory; the same header is the same bank, and the new `stat` is remembered.
//!
//! The byte layout is specified in docs/bank-format.md; the constants here are its source.
//! Writing is `builder.rs` ([`BankBuilder`]); this file reads.
//! All numbers are little-endian (read and written with `dcspose_protocol::le`, the
//! workspace's one byte reader); opening refuses big-endian hosts.

use std::fs::File;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

use dcspose_protocol::le::{get_f32, get_u32, get_u64};
use dcspose_vision::matching::{mask_words, PackedFeatures, TemplateSet};
use sha2::{Digest, Sha256};
use std::os::unix::fs::MetadataExt;

mod builder;
pub use builder::BankBuilder;
use std::time::SystemTime;

/// The file's first 8 bytes.
pub const MAGIC: [u8; 8] = *b"DCSBANK\0";
/// The format version this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Size of the fixed header in bytes.
pub const HEADER_SIZE: usize = 256;
/// Alignment of every section (bytes from the file start).
pub const SECTION_ALIGN: usize = 64;
/// Bytes per pose record.
pub const POSE_RECORD: usize = 64;
/// Bytes per box record.
pub const BOX_RECORD: usize = 16;
/// Feature encoding 1: per-cell unit vectors x 127 as INT8 (the only one so far).
pub const ENCODING_I8_UNIT: u8 = 1;
/// Offset of the header checksum; it covers bytes `0..HEADER_CRC_OFFSET`.
const HEADER_CRC_OFFSET: usize = 172;

/// Errors of writing or opening a bank file; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum BankError {
    /// Reading or writing the file failed.
    #[error("bank {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The file is shorter than its header says (or than a header).
    #[error("bank {path}: truncated: {got} bytes, expected {expected}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes expected.
        expected: u64,
        /// Bytes present.
        got: u64,
    },
    /// The file does not start with the bank magic.
    #[error("bank {path}: not a dcspose template bank (bad magic {found:02x?})")]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first bytes found.
        found: [u8; 8],
    },
    /// The format version is not the one this build reads.
    #[error("bank {path}: format version {found} is not supported (this build reads version {supported}); rebuild the bank")]
    BadVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version supported.
        supported: u32,
    },
    /// The header checksum does not match (the header was damaged).
    #[error(
        "bank {path}: header checksum mismatch (stored {stored:08x}, computed {computed:08x})"
    )]
    HeaderChecksum {
        /// The file.
        path: PathBuf,
        /// Stored CRC-32.
        stored: u32,
        /// Computed CRC-32.
        computed: u32,
    },
    /// The payload checksum does not match (the data was damaged).
    #[error(
        "bank {path}: payload checksum mismatch (stored {stored:08x}, computed {computed:08x})"
    )]
    PayloadChecksum {
        /// The file.
        path: PathBuf,
        /// Stored CRC-32.
        stored: u32,
        /// Computed CRC-32.
        computed: u32,
    },
    /// The bank was built with another extractor model than the one loaded.
    #[error("bank {path}: built with extractor sha256 {bank}, but the loaded model has sha256 {expected}; rebuild the bank with this model")]
    ExtractorMismatch {
        /// The file.
        path: PathBuf,
        /// Hash stored in the bank (hex).
        bank: String,
        /// Hash of the loaded model (hex).
        expected: String,
    },
    /// A header field or section is inconsistent.
    #[error("bank {path}: invalid: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// Bad data given to the builder.
    #[error("bank builder: {0}")]
    Build(String),
    /// The file on disk is no longer the one that was read ([`Bank::check_unchanged`]).
    #[error("bank {path}: {what} since it was loaded; the loaded copy is no longer used until the bank is reloaded (SIGHUP)")]
    Changed {
        /// The file.
        path: PathBuf,
        /// What changed (`replaced`, `removed`, `resized`, `modified`).
        what: &'static str,
    },
}

/// How the query depth is preprocessed (DESIGN.md section 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum DepthVariant {
    /// Holes removed, the whole crop's depth normalised.
    Basic = 0,
    /// Only the part's (masked) depth normalised: the paper's best variant.
    Masked = 1,
}

/// Preprocessing parameters the bank's features were computed with; queries must match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preprocessing {
    /// Depth variant.
    pub variant: DepthVariant,
    /// Side of the square crop fed to the extractor (224).
    pub crop_size: u32,
    /// Depth normalisation output range (0..255).
    pub depth_range: [f32; 2],
    /// RGB normalisation mean per channel (applied after scaling to 0..1).
    pub rgb_mean: [f32; 3],
    /// RGB normalisation standard deviation per channel.
    pub rgb_std: [f32; 3],
}

/// Everything in the header except counts, offsets and checksums.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BankInfo {
    /// Object id (BOP `obj_id`).
    pub object_id: u32,
    /// SHA-256 of the extractor ONNX file (see [`sha256_file`]).
    pub extractor_sha256: [u8; 32],
    /// Feature grid side (28).
    pub grid: u16,
    /// Feature channels (16).
    pub channels: u16,
    /// Preprocessing used for the templates.
    pub preprocessing: Preprocessing,
    /// Intrinsics of the template renders: fx, fy, cx, cy (pixels).
    pub template_camera: [f32; 4],
}

/// One template's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemplatePose {
    /// Template index in the bank (its position).
    pub index: u32,
    /// Viewpoint id (icosphere vertex index in the viewpoint grid).
    pub view_id: u32,
    /// In-plane rotation id (0..36, 10 degrees each).
    pub inplane_id: u32,
    /// Camera distance of the render (mm).
    pub distance: f32,
    /// Rotation model -> camera, row-major.
    pub rotation: [f32; 9],
    /// Median rendered depth over the template's mask (mm): the visible surface depth the
    /// pose estimate needs (`TemplateGeometry::surface_depth`); 0 when unknown.
    pub surface_depth: f32,
}

/// A template's crop box in the template render: x, y, w, h (pixels; the box convention
/// of docs/preprocess.md).
pub type CropBox = [f32; 4];

pub(super) fn align(x: usize) -> usize {
    x.div_ceil(SECTION_ALIGN) * SECTION_ALIGN
}

/// Section offsets for `count` templates of the given dims.
pub(super) fn layout(count: usize, cells: usize, channels: usize) -> [usize; 6] {
    let poses = HEADER_SIZE;
    let boxes = align(poses + count * POSE_RECORD);
    let masks = align(boxes + count * BOX_RECORD);
    let areas = align(masks + count * mask_words(cells) * 8);
    let features = align(areas + count * 4);
    let end = features + count * cells * channels;
    [poses, boxes, masks, areas, features, end]
}

/// Lower-case hex of a hash.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a file (the extractor hash stored in banks).
pub fn sha256_file(path: &Path) -> Result<[u8; 32], io::Error> {
    let mut f = File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().into())
}

/// The bytes of a bank file, 8-byte aligned (the mask section is read as `u64`).
struct Bytes {
    words: Vec<u64>,
    len: usize,
}

impl Bytes {
    /// Reads exactly `len` bytes from `r`.
    fn read(r: &mut impl Read, len: usize) -> io::Result<Self> {
        let mut words = vec![0u64; len.div_ceil(8)];
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        r.read_exact(&mut bytes[..len])?;
        // A file that grew while it was read is not the file whose size was taken.
        let mut probe = [0u8; 1];
        if r.read(&mut probe)? != 0 {
            return Err(io::Error::other("the file grew while it was read"));
        }
        Ok(Self { words, len })
    }
}

impl Bytes {
    /// Keeps the first `len` bytes and gives the rest of the memory back.
    fn truncate(&mut self, len: usize) {
        self.len = self.len.min(len);
        self.words.truncate(self.len.div_ceil(8));
        self.words.shrink_to_fit();
    }
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.words)[..self.len]
    }
}

/// What identifies the file a bank was read from: device, inode, size, modification time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FileId {
    dev: u64,
    ino: u64,
    size: u64,
    modified: Option<SystemTime>,
}

impl FileId {
    fn of(m: &std::fs::Metadata) -> Self {
        Self {
            dev: m.dev(),
            ino: m.ino(),
            size: m.len(),
            modified: m.modified().ok(),
        }
    }
}

/// An opened, validated bank, held in memory.
pub struct Bank {
    path: PathBuf,
    map: Bytes,
    /// The `stat` of the file last seen holding this bank's content.
    id: std::sync::Mutex<FileId>,
    info: BankInfo,
    count: usize,
    offsets: [usize; 6],
    /// The mask-packed features that the matcher reads (made at open; the file's dense
    /// features are dropped from `map` then).
    packed: PackedFeatures,
}

impl std::fmt::Debug for Bank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bank")
            .field("path", &self.path)
            .field("bytes", &self.map.len)
            .field("packed_bytes", &self.packed.feature_bytes())
            .field("info", &self.info)
            .field("count", &self.count)
            .finish_non_exhaustive()
    }
}

impl Bank {
    /// Reads `path` into memory and validates it: size, magic, version, header checksum,
    /// section layout, payload checksum (one pass over the bytes), mask areas, and, when
    /// `expected_extractor` is given, the extractor hash. A file changed while it is read
    /// fails a check (size or checksum); a file changed later is noticed by
    /// [`Bank::check_unchanged`].
    pub fn open(path: &Path, expected_extractor: Option<&[u8; 32]>) -> Result<Bank, BankError> {
        let p = || path.to_path_buf();
        let invalid = |what: String| BankError::Invalid { path: p(), what };
        if cfg!(target_endian = "big") {
            return Err(invalid("big-endian hosts are not supported".into()));
        }
        let io = |source| BankError::Io { path: p(), source };
        let mut file = File::open(path).map_err(io)?;
        let id = FileId::of(&file.metadata().map_err(io)?);
        let size = usize::try_from(id.size)
            .map_err(|_| invalid(format!("{} bytes do not fit in memory", id.size)))?;
        let map = Bytes::read(&mut file, size).map_err(|e| match e.kind() {
            io::ErrorKind::UnexpectedEof => invalid("the file shrank while it was read".into()),
            _ => io(e),
        })?;
        let (info, count, lay) = read_header(path, &map, expected_extractor)?;
        let mut bank = Bank {
            path: p(),
            map,
            id: std::sync::Mutex::new(id),
            info,
            count,
            offsets: lay,
            packed: PackedFeatures::default(),
        };
        let set = bank.dense_templates()?;
        for t in 0..count {
            let pop: u32 = set.mask(t).iter().map(|w| w.count_ones()).sum();
            if pop != set.area(t) || bank.pose(t).index as usize != t {
                return Err(invalid(format!(
                    "template {t}: mask popcount {pop}, area {}, index {}",
                    set.area(t),
                    bank.pose(t).index
                )));
            }
        }
        let packed = PackedFeatures::from_set(&set).map_err(|e| invalid(e.to_string()))?;
        bank.packed = packed;
        // The dense features (the last section, 272 MB of a full bank's 276) are not read
        // again: the matcher reads the packed copy.
        bank.map.truncate(bank.offsets[4]);
        Ok(bank)
    }

    /// The file this bank was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Checks that the file at [`Bank::path`] still holds the bank that was read: the same
    /// `stat` (device, inode, size, modification time), or, when that differs, the same
    /// size and the same header bytes (header and payload checksums, extractor hash), so a
    /// `touch` or an identical copy keeps working; [`BankError::Changed`] says what
    /// differs. One `stat`, plus one 256-byte read after the file was touched; no
    /// allocation for paths under 384 bytes (std's on-stack path buffer): cheap enough for
    /// every trigger.
    pub fn check_unchanged(&self) -> Result<(), BankError> {
        let changed = |what| BankError::Changed {
            path: self.path.clone(),
            what,
        };
        let io = |source| BankError::Io {
            path: self.path.clone(),
            source,
        };
        let now = match std::fs::metadata(&self.path) {
            Ok(m) => FileId::of(&m),
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Err(changed("removed")),
            Err(source) => return Err(io(source)),
        };
        let mut known = self.id.lock().unwrap_or_else(|e| e.into_inner());
        if now == *known {
            return Ok(());
        }
        if now.size != known.size {
            return Err(changed("resized"));
        }
        let mut header = [0u8; HEADER_SIZE];
        let read = File::open(&self.path).and_then(|mut f| f.read_exact(&mut header));
        match read {
            Ok(()) if header[..] == self.map[..HEADER_SIZE] => {
                *known = now;
                Ok(())
            }
            Ok(()) if (now.dev, now.ino) != (known.dev, known.ino) => Err(changed("replaced")),
            Ok(()) => Err(changed("modified")),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Err(changed("removed")),
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => Err(changed("resized")),
            Err(source) => Err(io(source)),
        }
    }

    /// The bank's identity: the SHA-256 (hex) of its 256-byte header, which holds the
    /// checksums of header and payload and the extractor's hash (what a calibration file
    /// is bound to).
    pub fn fingerprint(&self) -> String {
        hex(&Sha256::digest(&self.map[..HEADER_SIZE]))
    }

    /// Header information.
    pub fn info(&self) -> &BankInfo {
        &self.info
    }

    /// Number of templates.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True when the bank holds no template.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    fn section(&self, k: usize, len: usize) -> &[u8] {
        &self.map[self.offsets[k]..self.offsets[k] + len]
    }

    /// The matcher's view of the bank (borrowed, no copy): masks and areas from the file's
    /// bytes, features from the mask-packed copy made at open (the same scores as the
    /// file's dense features; [`TemplateSet::dense_features_into`] rebuilds those).
    pub fn templates(&self) -> Result<TemplateSet<'_>, BankError> {
        let (masks, areas) = self.masks_and_areas()?;
        let (cells, ch) = self.dims();
        TemplateSet::from_packed(&self.packed, masks, areas, cells, ch).map_err(|e| {
            BankError::Invalid {
                path: self.path.clone(),
                what: e.to_string(),
            }
        })
    }

    /// Cells per map and channels per cell.
    fn dims(&self) -> (usize, usize) {
        (
            self.info.grid as usize * self.info.grid as usize,
            self.info.channels as usize,
        )
    }

    fn masks_and_areas(&self) -> Result<(&[u64], &[u32]), BankError> {
        let (cells, _) = self.dims();
        let n = self.count;
        let cast = |what: &str, e: bytemuck::PodCastError| BankError::Invalid {
            path: self.path.clone(),
            what: format!("{what} section: {e:?}"),
        };
        let masks: &[u64] = bytemuck::try_cast_slice(self.section(2, n * mask_words(cells) * 8))
            .map_err(|e| cast("masks", e))?;
        let areas: &[u32] =
            bytemuck::try_cast_slice(self.section(3, n * 4)).map_err(|e| cast("areas", e))?;
        Ok((masks, areas))
    }

    /// The file's dense features, as read (only while [`Bank::open`] validates and packs
    /// them; the bytes are dropped after).
    fn dense_templates(&self) -> Result<TemplateSet<'_>, BankError> {
        let (masks, areas) = self.masks_and_areas()?;
        let (cells, ch) = self.dims();
        let features: &[i8] = bytemuck::try_cast_slice(self.section(4, self.count * cells * ch))
            .map_err(|e| BankError::Invalid {
                path: self.path.clone(),
                what: format!("features section: {e:?}"),
            })?;
        TemplateSet::new(features, masks, areas, cells, ch).map_err(|e| BankError::Invalid {
            path: self.path.clone(),
            what: e.to_string(),
        })
    }

    /// Template `t`'s pose (panics if `t >= len()`).
    pub fn pose(&self, t: usize) -> TemplatePose {
        let o = self.offsets[0] + t * POSE_RECORD;
        let b = &self.map[..];
        let mut rotation = [0f32; 9];
        for (k, r) in rotation.iter_mut().enumerate() {
            *r = get_f32(b, o + 16 + 4 * k);
        }
        TemplatePose {
            index: get_u32(b, o),
            view_id: get_u32(b, o + 4),
            inplane_id: get_u32(b, o + 8),
            distance: get_f32(b, o + 12),
            rotation,
            surface_depth: get_f32(b, o + 52),
        }
    }

    /// Template `t`'s crop box (panics if `t >= len()`).
    pub fn crop_box(&self, t: usize) -> CropBox {
        let o = self.offsets[1] + t * BOX_RECORD;
        let b = &self.map[..];
        [
            get_f32(b, o),
            get_f32(b, o + 4),
            get_f32(b, o + 8),
            get_f32(b, o + 12),
        ]
    }
}

/// Checks the header of bank bytes `b` (read from `path`): size, magic, version, header
/// checksum, section layout, payload checksum and, when given, the extractor hash.
/// Returns what it says, the template count and the section offsets.
fn read_header(
    path: &Path,
    b: &[u8],
    expected_extractor: Option<&[u8; 32]>,
) -> Result<(BankInfo, usize, [usize; 6]), BankError> {
    let p = || path.to_path_buf();
    let invalid = |what: String| BankError::Invalid { path: p(), what };
    let len = b.len() as u64;
    if b.len() < HEADER_SIZE {
        if b.len() >= 8 && b[..8] != MAGIC {
            return Err(BankError::BadMagic {
                path: p(),
                found: b[..8].try_into().unwrap_or([0; 8]),
            });
        }
        return Err(BankError::Truncated {
            path: p(),
            expected: HEADER_SIZE as u64,
            got: len,
        });
    }
    if b[..8] != MAGIC {
        let mut found = [0u8; 8];
        found.copy_from_slice(&b[..8]);
        return Err(BankError::BadMagic { path: p(), found });
    }
    let version = get_u32(b, 8);
    if version != FORMAT_VERSION {
        return Err(BankError::BadVersion {
            path: p(),
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let stored = get_u32(b, HEADER_CRC_OFFSET);
    let computed = crc32fast::hash(&b[..HEADER_CRC_OFFSET]);
    if stored != computed {
        return Err(BankError::HeaderChecksum {
            path: p(),
            stored,
            computed,
        });
    }
    let file_size = get_u64(b, 152);
    if len < file_size {
        return Err(BankError::Truncated {
            path: p(),
            expected: file_size,
            got: len,
        });
    }
    if len > file_size {
        return Err(invalid(format!(
            "{} bytes after the end the header states ({file_size})",
            len - file_size
        )));
    }
    if get_u32(b, 12) as usize != HEADER_SIZE || b[65] != ENCODING_I8_UNIT {
        return Err(invalid(format!(
            "header size {} / feature encoding {} not supported",
            get_u32(b, 12),
            b[65]
        )));
    }
    let variant = match b[64] {
        0 => DepthVariant::Basic,
        1 => DepthVariant::Masked,
        v => return Err(invalid(format!("unknown depth variant {v}"))),
    };
    let count = get_u32(b, 20) as usize;
    let grid = u16::from_le_bytes([b[24], b[25]]);
    let channels = u16::from_le_bytes([b[26], b[27]]);
    if grid == 0 || channels == 0 {
        return Err(invalid(format!("grid {grid}, channels {channels}")));
    }
    let cells = grid as usize * grid as usize;
    let lay = layout(count, cells, channels as usize);
    let stored_offsets = [
        HEADER_SIZE as u64,
        get_u64(b, 120),
        get_u64(b, 128),
        get_u64(b, 136),
        get_u64(b, 144),
        file_size,
    ];
    if stored_offsets
        .iter()
        .zip(&lay)
        .any(|(s, l)| *s != *l as u64)
    {
        return Err(invalid(format!(
                "section offsets {stored_offsets:?} do not match the layout {lay:?} for {count} templates"
            )));
    }
    let stored = get_u32(b, 168);
    let computed = crc32fast::hash(&b[HEADER_SIZE..]);
    if stored != computed {
        return Err(BankError::PayloadChecksum {
            path: p(),
            stored,
            computed,
        });
    }
    let mut sha = [0u8; 32];
    sha.copy_from_slice(&b[32..64]);
    if let Some(want) = expected_extractor {
        if *want != sha {
            return Err(BankError::ExtractorMismatch {
                path: p(),
                bank: hex(&sha),
                expected: hex(want),
            });
        }
    }
    let f = |k: usize| get_f32(b, 68 + 4 * k);
    let info = BankInfo {
        object_id: get_u32(b, 16),
        extractor_sha256: sha,
        grid,
        channels,
        preprocessing: Preprocessing {
            variant,
            crop_size: get_u32(b, 28),
            depth_range: [f(0), f(1)],
            rgb_mean: [f(2), f(3), f(4)],
            rgb_std: [f(5), f(6), f(7)],
        },
        template_camera: [f(8), f(9), f(10), f(11)],
    };
    Ok((info, count, lay))
}

#[cfg(test)]
mod tests;
