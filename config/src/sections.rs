//! The typed sections of `dcsposed.toml`: what each key means, its type and its default.
//!
//! Every struct denies unknown keys (a typo is an error, not a silently ignored line),
//! spells keys in kebab-case, and takes missing keys from its hand-written `Default`.
//! Durations are integers with their unit in the key name (`debounce-ms`). Relative
//! paths are relative to the folder of the config file ([`crate::Config::resolve_paths`]).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The whole daemon configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct Config {
    /// Where frames come from.
    pub camera: CameraConfig,
    /// Trigger input and signal outputs.
    pub gpio: GpioConfig,
    /// The local socket for the PLC bridge.
    pub socket: SocketConfig,
    /// The feature extractor.
    pub model: ModelConfig,
    /// The parts the daemon recognises.
    pub parts: Vec<PartConfig>,
    /// The persistent result journal.
    pub journal: JournalConfig,
    /// Trigger handling and part location.
    pub pipeline: PipelineConfig,
    /// Log output.
    pub logging: LoggingConfig,
    /// The robot cell: hand-eye transform, angle convention, grasps (docs/robot.md).
    pub robot: Option<crate::robot::RobotConfig>,
    /// Frames of failed (and some good) triggers kept as BOP scene folders.
    pub capture: crate::capture::CaptureConfig,
}

/// Which camera backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraBackend {
    /// A recorded BOP scene folder.
    #[default]
    Replay,
    /// An OpenNI2 device or `.oni` file (daemon built with feature `openni2`).
    Openni2,
    /// A V4L2 device (daemon built with feature `v4l`).
    V4l,
}

/// `[camera]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct CameraConfig {
    /// `replay`, `openni2` or `v4l`.
    pub backend: CameraBackend,
    /// replay: the BOP scene folder (with `scene_camera.json`, `rgb/`, `depth/`).
    pub path: Option<PathBuf>,
    /// replay: frames per second; `0` plays as fast as frames are asked for.
    pub rate_hz: f64,
    /// replay: start again after the last frame (else the stream ends).
    #[serde(rename = "loop")]
    pub looping: bool,
    /// openni2: device URI or `.oni` file; absent: the first device.
    pub uri: Option<String>,
    /// v4l: colour device node.
    pub device: Option<PathBuf>,
    /// v4l: depth (`Z16`) device node, if the camera has one.
    pub depth_device: Option<PathBuf>,
    /// v4l: `[width, height]`; absent: the device's current size.
    pub size: Option<[u32; 2]>,
    /// v4l: `[fx, fy, cx, cy]` in pixels (V4L2 reports none).
    pub intrinsics: Option<[f64; 4]>,
    /// v4l: millimetres per depth unit.
    pub depth_scale: f64,
    /// Frame buffers allocated at start-up.
    pub pool_frames: u32,
    /// First reconnect delay after the camera is lost.
    pub reconnect_initial_ms: u64,
    /// Longest reconnect delay (the back-off doubles up to this).
    pub reconnect_max_ms: u64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            backend: CameraBackend::Replay,
            path: None,
            rate_hz: 0.0,
            looping: true,
            uri: None,
            device: None,
            depth_device: None,
            size: None,
            intrinsics: None,
            depth_scale: 1.0,
            pool_frames: 4,
            reconnect_initial_ms: 100,
            reconnect_max_ms: 5000,
        }
    }
}

/// Which GPIO backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GpioBackend {
    /// The Linux GPIO character device (daemon built with feature `gpio-cdev`).
    Cdev,
    /// Simulated lines, driven through the socket's `trigger` request.
    #[default]
    Sim,
}

/// Which trigger edges start a measurement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EdgeConfig {
    /// Inactive to active.
    #[default]
    Rising,
    /// Active to inactive.
    Falling,
    /// Both.
    Both,
}

/// `[gpio]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct GpioConfig {
    /// `cdev` or `sim`.
    pub backend: GpioBackend,
    /// cdev: the chip, e.g. `/dev/gpiochip0`.
    pub chip: PathBuf,
    /// The trigger input.
    pub trigger: TriggerConfig,
    /// The signal outputs.
    pub outputs: OutputsConfig,
}

impl Default for GpioConfig {
    fn default() -> Self {
        Self {
            backend: GpioBackend::Sim,
            chip: PathBuf::from("/dev/gpiochip0"),
            trigger: TriggerConfig::default(),
            outputs: OutputsConfig::default(),
        }
    }
}

/// `[gpio.trigger]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct TriggerConfig {
    /// Line offset on the chip.
    pub offset: u32,
    /// `rising`, `falling` or `both`.
    pub edge: EdgeConfig,
    /// Debounce period (0: none).
    pub debounce_ms: u64,
    /// Active when electrically low.
    pub active_low: bool,
}

impl Default for TriggerConfig {
    fn default() -> Self {
        Self {
            offset: 17,
            edge: EdgeConfig::Rising,
            debounce_ms: 5,
            active_low: false,
        }
    }
}

/// One output line: `{ offset = 22, active-low = false, pulse-ms = 0 }`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct OutputLine {
    /// Line offset on the chip.
    pub offset: u32,
    /// Active when electrically low.
    #[serde(default)]
    pub active_low: bool,
    /// Pulse width; 0 holds the level until the next change.
    #[serde(default)]
    pub pulse_ms: u64,
}

impl OutputLine {
    fn at(offset: u32, pulse_ms: u64) -> Self {
        Self {
            offset,
            active_low: false,
            pulse_ms,
        }
    }
}

/// `[gpio.outputs]`: busy, ok, ng and fault (each may be left out: not wired).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct OutputsConfig {
    /// Asserted while a trigger is processed (normally a level).
    pub busy: Option<OutputLine>,
    /// Pulsed (or held) for a good result.
    pub ok: Option<OutputLine>,
    /// Pulsed (or held) for a no-good result.
    pub ng: Option<OutputLine>,
    /// Held while the daemon cannot work.
    pub fault: Option<OutputLine>,
}

impl Default for OutputsConfig {
    fn default() -> Self {
        Self {
            busy: Some(OutputLine::at(22, 0)),
            ok: Some(OutputLine::at(23, 200)),
            ng: Some(OutputLine::at(24, 200)),
            fault: Some(OutputLine::at(25, 0)),
        }
    }
}

impl OutputsConfig {
    /// `(name, line)` for each wired output, in busy, ok, ng, fault order.
    pub fn wired(&self) -> impl Iterator<Item = (&'static str, &OutputLine)> {
        [
            ("busy", &self.busy),
            ("ok", &self.ok),
            ("ng", &self.ng),
            ("fault", &self.fault),
        ]
        .into_iter()
        .filter_map(|(n, l)| l.as_ref().map(|l| (n, l)))
    }
}

/// `[socket]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct SocketConfig {
    /// The Unix socket path.
    pub path: PathBuf,
    /// Owner user of the socket file (absent: the daemon's user).
    pub owner: Option<String>,
    /// Group of the socket file (absent: the daemon's group).
    pub group: Option<String>,
    /// Permission bits of the socket file (write it in octal: `0o660`).
    pub mode: u32,
    /// Clients served at once; more wait for a free slot.
    pub max_clients: u32,
    /// Longest request line accepted (bytes, newline included).
    pub max_line_bytes: u32,
    /// A client must finish a request line within this time.
    pub read_timeout_ms: u64,
    /// A reply must be taken by the client within this time.
    pub write_timeout_ms: u64,
    /// A connection with no request for this long is closed (0: never).
    pub idle_timeout_ms: u64,
}

impl Default for SocketConfig {
    fn default() -> Self {
        Self {
            path: PathBuf::from("/run/dcspose/dcsposed.sock"),
            owner: None,
            group: None,
            mode: 0o660,
            max_clients: 8,
            max_line_bytes: 64 * 1024,
            read_timeout_ms: 5_000,
            write_timeout_ms: 1_000,
            idle_timeout_ms: 300_000,
        }
    }
}

/// `[model]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct ModelConfig {
    /// The extractor network (`.onnx`).
    pub path: PathBuf,
    /// The ONNX Runtime shared library; the `ORT_DYLIB_PATH` environment variable,
    /// when set, overrides it ([`ModelConfig::onnxruntime_path`]).
    pub onnxruntime: Option<PathBuf>,
    /// Intra-op threads of the inference session.
    pub threads: u32,
    /// Whether those threads spin (busy-wait) between runs: a little less extraction
    /// latency on a machine with cores to spare, at the price of cores held from the
    /// matcher right after each extraction. Off by default (docs/benchmarks.md).
    pub spin: bool,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            path: PathBuf::from("/usr/share/dcspose/extractor.onnx"),
            onnxruntime: None,
            threads: 2,
            spin: false,
        }
    }
}

/// The environment variable that overrides `model.onnxruntime`.
pub const ORT_DYLIB_PATH: &str = "ORT_DYLIB_PATH";

impl ModelConfig {
    /// The ONNX Runtime library to load: `ORT_DYLIB_PATH` when set and not empty, else
    /// `model.onnxruntime`.
    pub fn onnxruntime_path(&self) -> Option<PathBuf> {
        self.onnxruntime_path_with(std::env::var_os(ORT_DYLIB_PATH))
    }

    /// As [`ModelConfig::onnxruntime_path`], with the variable's value passed in.
    pub fn onnxruntime_path_with(&self, env: Option<std::ffi::OsString>) -> Option<PathBuf> {
        env.filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .or_else(|| self.onnxruntime.clone())
    }
}

/// One `[[parts]]` entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct PartConfig {
    /// A short name used in results and logs.
    pub name: String,
    /// The object id (BOP `obj_id`) of the part's templates.
    pub obj_id: u32,
    /// The template bank file built by `dcspose bank`.
    pub bank: PathBuf,
    /// The part's mesh (for refinement and checks), if any.
    #[serde(default)]
    pub mesh: Option<PathBuf>,
    /// Where to look in the image, `[x, y, w, h]` pixels; absent: depth segmentation.
    #[serde(default)]
    pub roi: Option<[u32; 4]>,
}

/// `[journal]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct JournalConfig {
    /// The journal file (results survive a restart).
    pub path: PathBuf,
    /// Results kept; the oldest are dropped.
    pub capacity: u32,
    /// Which records are `fdatasync`ed before the daemon goes on (docs/daemon.md
    /// "Durability").
    pub fsync: JournalFsync,
}

impl Default for JournalConfig {
    fn default() -> Self {
        Self {
            path: PathBuf::from("/var/lib/dcspose/journal.bin"),
            capacity: 1000,
            fsync: JournalFsync::default(),
        }
    }
}

/// `journal.fsync`: which journal records reach the disk before the daemon goes on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JournalFsync {
    /// None (plain `write(2)`s): every record survives a process kill; an OS crash or
    /// power loss may lose the last results (never a number: the high-water mark is
    /// always synced).
    #[default]
    None,
    /// Result records: every published result survives a power loss; a trigger accepted
    /// and still running may be missing afterwards (its number is not reused).
    Results,
    /// Every record, accepted ones too: every acknowledged number answers `get` after a
    /// power loss.
    All,
}

/// What to do with a trigger that arrives while one is being processed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BusyPolicy {
    /// Answer it at once with a `busy` failure result.
    #[default]
    Reject,
    /// Queue it (up to `queue-depth`; beyond that, reject).
    Queue,
}

/// How the part is located before matching.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentationMethod {
    /// Only the part's configured ROI.
    Roi,
    /// Depth segmentation: the largest blob within the depth range.
    #[default]
    Depth,
}

/// What the foreground is measured against (`[pipeline.segmentation] background`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackgroundMethod {
    /// The support plane (table), fitted to each frame by RANSAC: a part is what stands
    /// above it by more than `table-margin-mm`.
    #[default]
    Plane,
    /// A taught depth image of the empty work area (`reference`: a tray, a bin, a
    /// fixture): a part is what is nearer than it by more than `table-margin-mm`, so a
    /// tray's walls and floor are never foreground and an empty tray is `empty`.
    Reference,
}

/// How a trigger finds its part (`[pipeline] locate`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LocateMethod {
    /// The default: `detect` when every part has its `mesh` (every result verified), else
    /// `segment` (the daemon warns at start, naming the parts judged unverified).
    #[default]
    Auto,
    /// The largest depth blob of the part's region, one pose. A part with a `mesh` is
    /// refined and verified, judged against `accept-score` like detect mode; one without
    /// is judged by its raw match score against `min-score`.
    Segment,
    /// Every instance of the configured parts (point-pair voting and crop-match-pose on
    /// proposals, one pool), render-and-compare verification, joint selection, ranking;
    /// judged by the best instance's verification score against `accept-score`. Every
    /// part needs its mesh.
    Detect,
}

impl LocateMethod {
    /// What `auto` means for a config whose parts have (`true`) or lack a mesh each:
    /// `Detect` when all have one, else `Segment`; the others are themselves.
    pub fn resolve(self, meshes: impl IntoIterator<Item = bool>) -> Self {
        match self {
            LocateMethod::Auto if meshes.into_iter().all(|m| m) => LocateMethod::Detect,
            LocateMethod::Auto => LocateMethod::Segment,
            m => m,
        }
    }
}

/// The confidence a part's calibrated threshold maps to: what `accept-score =
/// "calibrated"` means (docs/calibration.md).
pub const CALIBRATED_ACCEPT: f64 = 0.7;

/// `[pipeline] accept-score`: `"calibrated"` (the default: each part's threshold from
/// `dcspose calibrate accept`, which the reported confidence maps to
/// [`CALIBRATED_ACCEPT`]) or a number in 0..=1 on the same confidence scale (a part
/// without a calibration reports its raw verification score on it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum AcceptScore {
    /// Each part's calibrated threshold.
    #[default]
    Calibrated,
    /// This confidence.
    Score(f64),
}

impl AcceptScore {
    /// The accept value on the confidence scale.
    pub fn value(self) -> f64 {
        match self {
            AcceptScore::Calibrated => CALIBRATED_ACCEPT,
            AcceptScore::Score(v) => v,
        }
    }
}

impl std::fmt::Display for AcceptScore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AcceptScore::Calibrated => write!(f, "calibrated ({CALIBRATED_ACCEPT})"),
            AcceptScore::Score(v) => write!(f, "{v}"),
        }
    }
}

impl Serialize for AcceptScore {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            AcceptScore::Calibrated => s.serialize_str("calibrated"),
            AcceptScore::Score(v) => s.serialize_f64(*v),
        }
    }
}

impl<'de> Deserialize<'de> for AcceptScore {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = AcceptScore;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("\"calibrated\" or a number in 0..=1")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<AcceptScore, E> {
                match v {
                    "calibrated" => Ok(AcceptScore::Calibrated),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<AcceptScore, E> {
                Ok(AcceptScore::Score(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<AcceptScore, E> {
                Ok(AcceptScore::Score(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<AcceptScore, E> {
                Ok(AcceptScore::Score(v as f64))
            }
        }
        d.deserialize_any(V)
    }
}

/// A source of pose hypotheses in detect mode (`[pipeline] hypotheses`; docs/ppf.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HypothesisSource {
    /// Crop-match-pose on the proposals' boxes (the templates of the bank).
    Templates,
    /// Point-pair voting on the depth of the whole work area (no segmentation needed).
    Ppf,
    /// Point-pair voting within each proposal's blob as well: its votes compete only
    /// with those of its own blob, so a part beside a larger or busier neighbour keeps
    /// its peaks (docs/ppf.md "Session 11").
    PpfProposals,
    /// Crop-match-pose on the colour frame's closed regions on the table or the tray, for
    /// the parts thinner than the foreground's least height (sheets the depth cannot see;
    /// docs/ppf.md "Session 15").
    Flat,
}

/// The order of the instances in detect mode (`[pipeline] rank`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RankMethod {
    /// Highest verification score first.
    #[default]
    Score,
    /// Nearest to the camera first.
    Nearest,
    /// Highest along `rank-direction` (in `rank-frame`) first.
    Highest,
}

/// The frame `rank-direction` is given in (`[pipeline] rank-frame`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RankFrame {
    /// The camera frame (x right, y down, z forward).
    #[default]
    Camera,
    /// The robot base frame of the `[robot]` section (required): eye-to-hand through the
    /// fixed `base_from_camera`, eye-in-hand through the trigger's flange pose (a trigger
    /// without one is ranked nearest to the camera first).
    Base,
}

/// The most instances a result carries (`[pipeline] max-instances` is 1 to this).
pub const MAX_RESULT_INSTANCES: u32 = 8;

/// How a part's bank is searched.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchMethod {
    /// The screened search on banks larger than `screen-n`, the exact search on smaller
    /// ones; never coarse-to-fine, which loses recall on new shapes (docs/results.md).
    #[default]
    Auto,
    /// Every template.
    Exact,
    /// The coarse level's templates, then the children of the best `k-coarse`; every
    /// part's bank must be a grid of level 1 or more (checked when the banks load).
    CoarseToFine,
    /// Every template on 2x2-pooled features, then the best `screen-n` at full resolution.
    Screen,
}

/// `[pipeline]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// `reject` or `queue`.
    pub trigger_while_busy: BusyPolicy,
    /// Triggers queued at most (policy `queue`).
    pub queue_depth: u32,
    /// Segment mode: results whose match score is below this are reported as NG.
    pub min_score: f64,
    /// `auto` (detect when every part has a mesh, else segment), `detect` (every instance,
    /// verified and ranked) or `segment` (one pose).
    pub locate: LocateMethod,
    /// The best instance's confidence must reach this for `ok` (detect mode, and segment
    /// mode for parts with a mesh): `"calibrated"` or a number.
    pub accept_score: AcceptScore,
    /// Detect mode: instances a result carries at most (1 to 8).
    pub max_instances: u32,
    /// Detect mode: templates verified per proposal and part.
    pub top_k: u32,
    /// Detect mode: the hypothesis sources (`["templates", "ppf", "ppf-proposals", "flat"]`; at
    /// least one).
    pub hypotheses: Vec<HypothesisSource>,
    /// Detect mode: the order of the instances.
    pub rank: RankMethod,
    /// Detect mode, `rank = "highest"`: the direction "up" in `rank-frame` (any length
    /// but zero; in the camera frame `[0, 0, -1]` is towards the camera).
    pub rank_direction: [f64; 3],
    /// Detect mode, `rank = "highest"`: the frame `rank-direction` is in.
    pub rank_frame: RankFrame,
    /// Detect mode: parts rest on the table or the tray, or on each other, so a pose
    /// hypothesis with a tenth of the part behind the measured background (sunk into the
    /// table or tray) is dropped. `false` where parts may lie below the support (a nest
    /// recessed into the table, with `background = "plane"`).
    pub support_check: bool,
    /// Detect mode: a part's point-pair model keeps at most this many points (0, the
    /// default: no cap); a part with more surface for its size is sampled coarser. Faster
    /// voting on such parts, fewer of them found (docs/ppf.md "Session 15"). Calibrate
    /// the parts with the same value (`dcspose calibrate accept --ppf-max-points`).
    pub ppf_max_points: u32,
    /// Detect mode: rounds of the point-pair voting (1 to 4). Each round after the first
    /// explains away the pixels of the instances kept so far and votes again on the
    /// pieces of the foreground that border them, together and one by one: parts hidden
    /// by their neighbours' votes in a pile are found (docs/ppf.md "Session 18"). 1 is the
    /// detection before session 18. Calibrate with the same value.
    pub ppf_rounds: u32,
    /// Refine the pose against the depth (ICP) after matching.
    pub refine: bool,
    /// `auto`, `exact`, `coarse-to-fine` or `screen`.
    pub search: SearchMethod,
    /// Coarse candidates expanded by the coarse-to-fine search.
    pub k_coarse: u32,
    /// Templates the screened search rescores at full resolution.
    pub screen_n: u32,
    /// Part location.
    pub segmentation: SegmentationConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            trigger_while_busy: BusyPolicy::Reject,
            queue_depth: 1,
            min_score: 0.5,
            locate: LocateMethod::Auto,
            accept_score: AcceptScore::Calibrated,
            max_instances: MAX_RESULT_INSTANCES,
            top_k: 20,
            hypotheses: vec![
                HypothesisSource::Templates,
                HypothesisSource::Ppf,
                HypothesisSource::PpfProposals,
                HypothesisSource::Flat,
            ],
            rank: RankMethod::Score,
            rank_direction: [0.0, 0.0, -1.0],
            rank_frame: RankFrame::Camera,
            support_check: true,
            ppf_max_points: 0,
            ppf_rounds: 2,
            refine: false,
            search: SearchMethod::Auto,
            k_coarse: 8,
            screen_n: 512,
            segmentation: SegmentationConfig::default(),
        }
    }
}

/// `[pipeline.segmentation]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct SegmentationConfig {
    /// `depth` or `roi`.
    pub method: SegmentationMethod,
    /// Farthest depth considered (mm).
    pub max_depth_mm: f64,
    /// Blobs smaller than this many pixels are ignored.
    pub min_area_px: u32,
    /// Depth above the table plane below which pixels count as table (mm).
    pub table_margin_mm: f64,
    /// Detect mode's proposals: a finer cut at every depth step over this (mm) between
    /// neighbouring pixels, whose new pieces the point pairs vote within too (stacked
    /// plates in a pile); 0 (the default) turns it off.
    pub fine_edge_mm: f64,
    /// `plane` (fitted to each frame) or `reference` (the taught empty work area).
    pub background: BackgroundMethod,
    /// `background = "reference"`: a 16-bit depth PNG of the empty work area as the camera
    /// sees it (for example a capture's `depth/NNNNNN.png`); relative to the config file.
    pub reference: Option<PathBuf>,
    /// Millimetres per count of `reference` (a capture's `depth_scale` in its
    /// `scene_camera.json`; 1.0 for a PNG in millimetres).
    pub reference_depth_scale: f64,
}

impl Default for SegmentationConfig {
    fn default() -> Self {
        Self {
            method: SegmentationMethod::Depth,
            max_depth_mm: 1500.0,
            min_area_px: 200,
            table_margin_mm: 5.0,
            fine_edge_mm: 0.0,
            background: BackgroundMethod::Plane,
            reference: None,
            reference_depth_scale: 1.0,
        }
    }
}

/// `[logging]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// A `tracing` filter: a level (`error` .. `trace`) or directives such as
    /// `info,dcspose_daemon=debug`. The `DCSPOSE_LOG` environment variable, when set and
    /// not empty, overrides it.
    pub level: String,
    /// Start each log line with a timestamp (leave it off under systemd, whose journal
    /// stamps lines itself).
    pub timestamps: bool,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            level: "info".into(),
            timestamps: false,
        }
    }
}
