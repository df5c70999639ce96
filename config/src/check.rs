//! Validation of a parsed [`Config`]: the values serde accepted but the daemon cannot
//! use (missing files, clashing line offsets, out-of-range numbers). It runs after
//! parsing, separately (the daemon runs it once logging is up), and reports every
//! problem at once, each at its key path; [`crate::Loaded::validate`] adds the lines.

use crate::error::Issue;
use crate::sections::{
    AcceptScore, BackgroundMethod, CameraBackend, Config, GpioBackend, LocateMethod, RankFrame,
    SegmentationMethod, MAX_RESULT_INSTANCES,
};
use std::collections::BTreeMap;
use std::path::Path;

/// What validation may look at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CheckOptions {
    /// Check that the files and folders named exist (off for configs shipped as
    /// examples, whose paths belong to the target machine).
    pub check_files: bool,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self { check_files: true }
    }
}

struct Checker {
    issues: Vec<Issue>,
    files: bool,
}

impl Checker {
    fn issue(&mut self, key: impl Into<String>, message: impl Into<String>) {
        self.issues.push(Issue::new(key, message));
    }

    fn range<T: PartialOrd + std::fmt::Display + Copy>(&mut self, key: &str, v: T, lo: T, hi: T) {
        if !(lo <= v && v <= hi) {
            self.issue(key, format!("{v} is out of range {lo}..={hi}"));
        }
    }

    fn file(&mut self, key: &str, p: &Path) {
        if self.files && !p.is_file() {
            self.issue(key, format!("file {} does not exist", p.display()));
        }
    }

    fn dir(&mut self, key: &str, p: &Path) {
        if self.files && !p.is_dir() {
            self.issue(key, format!("folder {} does not exist", p.display()));
        }
    }

    fn exists(&mut self, key: &str, p: &Path) {
        if self.files && !p.exists() {
            self.issue(key, format!("{} does not exist", p.display()));
        }
    }
}

const LEVELS: [&str; 6] = ["off", "error", "warn", "info", "debug", "trace"];

impl Config {
    /// Every problem with this config (empty when it is valid), without line numbers.
    pub fn check(&self, opts: CheckOptions) -> Vec<Issue> {
        let mut c = Checker {
            issues: Vec::new(),
            files: opts.check_files,
        };
        self.check_camera(&mut c);
        self.check_gpio(&mut c);
        self.check_socket(&mut c);
        self.check_model(&mut c);
        self.check_parts(&mut c);
        if let Some(r) = &self.robot {
            let names: Vec<&str> = self.parts.iter().map(|p| p.name.as_str()).collect();
            c.issues.extend(r.check(&names));
        }
        let j = &self.journal;
        c.range("journal.capacity", j.capacity, 1, 1_000_000);
        match j.path.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => c.dir("journal.path", parent),
            _ => {}
        }
        let p = &self.pipeline;
        c.range("pipeline.queue-depth", p.queue_depth, 1, 64);
        c.range("pipeline.min-score", p.min_score, 0.0, 1.0);
        c.range("pipeline.k-coarse", p.k_coarse, 1, 64);
        c.range("pipeline.screen-n", p.screen_n, 1, 100_000);
        if let AcceptScore::Score(v) = p.accept_score {
            c.range("pipeline.accept-score", v, 0.0, 1.0);
        }
        c.range(
            "pipeline.max-instances",
            p.max_instances,
            1,
            MAX_RESULT_INSTANCES,
        );
        c.range("pipeline.top-k", p.top_k, 1, 256);
        c.range("pipeline.ppf-rounds", p.ppf_rounds, 1, 4);
        if p.hypotheses.is_empty() {
            c.issue(
                "pipeline.hypotheses",
                "no hypothesis source: give [\"templates\"], [\"ppf\"] or both",
            );
        }
        let d = p.rank_direction;
        if d.iter().any(|v| !v.is_finite()) || d.iter().all(|v| *v == 0.0) {
            c.issue(
                "pipeline.rank-direction",
                format!(
                    "{d:?} is not a direction: give [x, y, z] in the rank-frame (camera or \
                     base), not all zero"
                ),
            );
        }
        if p.rank_frame == RankFrame::Base && self.robot.is_none() {
            c.issue(
                "pipeline.rank-frame",
                "\"base\" needs a [robot] section (mode and transform: where the camera is \
                 relative to the robot base); add one, or rank in the camera frame \
                 (rank-frame = \"camera\", rank-direction in camera coordinates)",
            );
        }
        let s = &p.segmentation;
        c.range(
            "pipeline.segmentation.max-depth-mm",
            s.max_depth_mm,
            1.0,
            20_000.0,
        );
        c.range(
            "pipeline.segmentation.table-margin-mm",
            s.table_margin_mm,
            0.0,
            500.0,
        );
        c.range(
            "pipeline.segmentation.fine-edge-mm",
            s.fine_edge_mm,
            0.0,
            100.0,
        );
        match (s.background, &s.reference) {
            (BackgroundMethod::Reference, Some(r)) => {
                c.file("pipeline.segmentation.reference", r);
                c.range(
                    "pipeline.segmentation.reference-depth-scale",
                    s.reference_depth_scale,
                    0.001,
                    100.0,
                );
            }
            (BackgroundMethod::Reference, None) => c.issue(
                "pipeline.segmentation.reference",
                "required when background = \"reference\": the depth PNG of the empty work \
                 area (a capture's depth/NNNNNN.png, with reference-depth-scale its depth_scale)",
            ),
            // Kept for switching back: a taught reference is not read with "plane".
            (BackgroundMethod::Plane, _) => {}
        }
        let level = self.logging.level.trim();
        let bad = level.is_empty()
            || level.split(',').any(|d| {
                let lvl = d.rsplit('=').next().unwrap_or("").trim();
                !LEVELS.contains(&lvl.to_ascii_lowercase().as_str())
            });
        if bad {
            c.issue(
                "logging.level",
                format!("`{level}` is not a level (off, error, warn, info, debug, trace) or `target=level` list"),
            );
        }
        c.issues
    }

    fn check_camera(&self, c: &mut Checker) {
        let cam = &self.camera;
        match cam.backend {
            CameraBackend::Replay => match &cam.path {
                None => c.issue(
                    "camera.path",
                    "required for backend `replay` (a BOP scene folder)",
                ),
                Some(p) => {
                    c.dir("camera.path", p);
                    if c.files && p.is_dir() {
                        c.file("camera.path", &p.join("scene_camera.json"));
                    }
                }
            },
            CameraBackend::Openni2 => {
                if let Some(uri) = &cam.uri {
                    if uri.ends_with(".oni") {
                        c.file("camera.uri", Path::new(uri));
                    } else if uri.trim().is_empty() {
                        c.issue(
                            "camera.uri",
                            "empty; leave the key out to use the first device",
                        );
                    }
                }
            }
            CameraBackend::V4l => {
                match &cam.device {
                    None => c.issue("camera.device", "required for backend `v4l`"),
                    Some(d) => c.exists("camera.device", d),
                }
                if let Some(d) = &cam.depth_device {
                    c.exists("camera.depth-device", d);
                }
            }
        }
        c.range("camera.rate-hz", cam.rate_hz, 0.0, 1000.0);
        if let Some([w, h]) = cam.size {
            if w == 0 || h == 0 || w > 8192 || h > 8192 || w % 2 != 0 {
                c.issue(
                    "camera.size",
                    format!("{w}x{h} is not a usable size (even width, 1..=8192)"),
                );
            }
        }
        if let Some([fx, fy, cx, cy]) = cam.intrinsics {
            if !(fx > 0.0
                && fy > 0.0
                && fx.is_finite()
                && fy.is_finite()
                && cx.is_finite()
                && cy.is_finite())
            {
                c.issue(
                    "camera.intrinsics",
                    "fx and fy must be positive, all four finite",
                );
            }
        }
        if !(cam.depth_scale > 0.0 && cam.depth_scale <= 100.0) {
            c.issue(
                "camera.depth-scale",
                format!("{} is not in (0, 100] mm per unit", cam.depth_scale),
            );
        }
        c.range("camera.pool-frames", cam.pool_frames, 1, 64);
        c.range("camera.reconnect-max-ms", cam.reconnect_max_ms, 0, 600_000);
        if cam.reconnect_initial_ms > cam.reconnect_max_ms {
            c.issue(
                "camera.reconnect-initial-ms",
                format!(
                    "{} is above reconnect-max-ms ({})",
                    cam.reconnect_initial_ms, cam.reconnect_max_ms
                ),
            );
        }
    }

    fn check_gpio(&self, c: &mut Checker) {
        let g = &self.gpio;
        if g.backend == GpioBackend::Cdev {
            c.exists("gpio.chip", &g.chip);
        }
        c.range("gpio.trigger.debounce-ms", g.trigger.debounce_ms, 0, 1000);
        let mut used: BTreeMap<u32, String> = BTreeMap::new();
        used.insert(g.trigger.offset, "gpio.trigger.offset".into());
        for (name, line) in g.outputs.wired() {
            let key = format!("gpio.outputs.{name}.offset");
            if let Some(other) = used.get(&line.offset) {
                c.issue(
                    &key,
                    format!("line {} is already used by {other}", line.offset),
                );
            } else {
                used.insert(line.offset, key);
            }
            let key = format!("gpio.outputs.{name}.pulse-ms");
            if matches!(name, "busy" | "fault") && line.pulse_ms != 0 {
                // Busy and fault are levels (high while a trigger runs / while the daemon
                // cannot work); a width there would do nothing, so it is refused.
                c.issue(
                    &key,
                    format!("{name} is a level, not a pulse: pulse-ms applies to ok and ng only"),
                );
            } else {
                c.range(&key, line.pulse_ms, 0, 10_000);
            }
        }
    }

    fn check_socket(&self, c: &mut Checker) {
        let s = &self.socket;
        let len = s.path.as_os_str().len();
        if len == 0 || s.path.file_name().is_none() {
            c.issue("socket.path", "must name a socket file");
        } else if len > 107 {
            c.issue(
                "socket.path",
                format!("{len} bytes is longer than a Unix socket path may be (107)"),
            );
        }
        if s.mode > 0o777 {
            c.issue(
                "socket.mode",
                format!("{:#o} is not a permission mode (at most 0o777)", s.mode),
            );
        }
        for (key, v) in [("socket.owner", &s.owner), ("socket.group", &s.group)] {
            if v.as_deref().is_some_and(|v| v.trim().is_empty()) {
                c.issue(key, "empty; leave the key out to keep the daemon's own");
            }
        }
        c.range("socket.max-clients", s.max_clients, 1, 1024);
        c.range("socket.max-line-bytes", s.max_line_bytes, 256, 16 << 20);
        c.range("socket.read-timeout-ms", s.read_timeout_ms, 1, 3_600_000);
        c.range("socket.write-timeout-ms", s.write_timeout_ms, 1, 3_600_000);
    }

    fn check_model(&self, c: &mut Checker) {
        let m = &self.model;
        c.file("model.path", &m.path);
        let from_env =
            std::env::var_os(crate::sections::ORT_DYLIB_PATH).is_some_and(|v| !v.is_empty());
        if let Some(lib) = m.onnxruntime_path() {
            if c.files && !lib.is_file() {
                let via = if from_env {
                    " (from ORT_DYLIB_PATH)"
                } else {
                    ""
                };
                c.issue(
                    "model.onnxruntime",
                    format!("file {}{via} does not exist", lib.display()),
                );
            }
        }
        c.range("model.threads", m.threads, 1, 256);
    }

    fn check_parts(&self, c: &mut Checker) {
        if self.parts.is_empty() {
            c.issue("parts", "no parts configured; add a [[parts]] entry");
        }
        let roi_only = self.pipeline.segmentation.method == SegmentationMethod::Roi;
        for (i, p) in self.parts.iter().enumerate() {
            let k = |f: &str| format!("parts[{i}].{f}");
            if p.name.trim().is_empty() {
                c.issue(k("name"), "must not be empty");
            }
            if let Some(j) = self.parts[..i].iter().position(|q| q.name == p.name) {
                c.issue(
                    k("name"),
                    format!("`{}` is already the name of parts[{j}]", p.name),
                );
            }
            if let Some(j) = self.parts[..i].iter().position(|q| q.obj_id == p.obj_id) {
                c.issue(
                    k("obj-id"),
                    format!("{} is already the obj-id of parts[{j}]", p.obj_id),
                );
            }
            c.file(&k("bank"), &p.bank);
            match &p.mesh {
                Some(m) => c.file(&k("mesh"), m),
                None if self.pipeline.locate == LocateMethod::Detect => c.issue(
                    k("mesh"),
                    format!(
                        "part `{}`: required when pipeline.locate = \"detect\" \
                         (the verification renders the part's mesh)",
                        p.name
                    ),
                ),
                None => {}
            }
            match p.roi {
                Some([_, _, w, h]) if w == 0 || h == 0 => {
                    c.issue(k("roi"), "width and height must be positive");
                }
                None if roi_only => {
                    c.issue(
                        k("roi"),
                        "required when pipeline.segmentation.method = \"roi\"",
                    );
                }
                _ => {}
            }
        }
    }
}
