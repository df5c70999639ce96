//! The replay camera: plays a recorded BOP scene folder (`scene_camera.json`, `rgb/`,
//! `depth/`) as if it were a live RGB-D camera.
//!
//! Every frame is decoded when the camera is opened, so grabbing only copies buffers
//! (no allocation, no file I/O). Frames are played in image-id order, paced at a
//! configured rate (or as fast as they are asked for), looping or ending with
//! [`ErrorKind::EndOfStream`]. A [`FaultPlan`] makes the camera drop out after N frames
//! for M attempts (grabs or reopens), which is how the reconnect logic is tested.

use super::{Camera, ErrorKind, ErrorType, FrameFormat, RgbdFrame};
use crate::{Clock, MonotonicClock};
use dcspose_bop::scene::SceneDir;
use dcspose_bop::{images, BopError};
use dcspose_vision::{DepthImage, Intrinsics, RgbImage};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

/// What went wrong with a replayed recording.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A file of the scene could not be read or decoded.
    #[error(transparent)]
    Read(#[from] BopError),
    /// The scene has no images.
    #[error("{path}: scene_camera.json lists no images")]
    Empty {
        /// The scene folder.
        path: PathBuf,
    },
    /// An image has another size than the first one (or colour and depth differ).
    #[error("{path}: image is {got_w}x{got_h}, expected {want_w}x{want_h} like the first frame")]
    Size {
        /// The offending image file.
        path: PathBuf,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The expected width.
        want_w: u32,
        /// The expected height.
        want_h: u32,
    },
    /// The recording has been played to its end (looping off).
    #[error("{path}: end of recording after {frames} frames")]
    EndOfStream {
        /// The scene folder.
        path: PathBuf,
        /// Frames in the recording.
        frames: usize,
    },
    /// The fault plan has taken the camera away.
    #[error("{path}: camera dropped out (injected fault, {left} failing attempts left)")]
    Injected {
        /// The scene folder.
        path: PathBuf,
        /// Attempts that will still fail.
        left: u64,
    },
}

impl super::Error for ReplayError {
    fn kind(&self) -> ErrorKind {
        match self {
            ReplayError::Read(BopError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                ErrorKind::NotFound
            }
            ReplayError::Read(BopError::Io { .. }) => ErrorKind::Other,
            ReplayError::Read(_) | ReplayError::Empty { .. } | ReplayError::Size { .. } => {
                ErrorKind::Format
            }
            ReplayError::EndOfStream { .. } => ErrorKind::EndOfStream,
            ReplayError::Injected { .. } => ErrorKind::Disconnected,
        }
    }
}

/// A scripted drop-out: after `after_frames` frames have been delivered (counted over
/// every camera sharing the plan), the next `attempts` grabs *and* opens fail with
/// [`ErrorKind::Disconnected`]; then the camera works again. Clones share one state, so
/// a camera reopened with the same plan stays "unplugged" until the outage is over.
#[derive(Clone, Debug)]
pub struct FaultPlan {
    state: Arc<Mutex<FaultState>>,
}

#[derive(Debug)]
struct FaultState {
    after_frames: u64,
    attempts_left: u64,
    delivered: u64,
}

impl FaultPlan {
    /// Drop out after `after_frames` frames for `attempts` grab or open attempts.
    pub fn new(after_frames: u64, attempts: u64) -> Self {
        Self {
            state: Arc::new(Mutex::new(FaultState {
                after_frames,
                attempts_left: attempts,
                delivered: 0,
            })),
        }
    }

    /// Frames delivered so far by cameras sharing this plan.
    pub fn delivered(&self) -> u64 {
        self.lock().delivered
    }

    /// Failing attempts still to come.
    pub fn attempts_left(&self) -> u64 {
        self.lock().attempts_left
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FaultState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// `Some(left)` when this attempt fails (and is counted).
    fn attempt(&self) -> Option<u64> {
        let mut s = self.lock();
        if s.delivered >= s.after_frames && s.attempts_left > 0 {
            s.attempts_left -= 1;
            Some(s.attempts_left)
        } else {
            None
        }
    }

    fn delivered_one(&self) {
        self.lock().delivered += 1;
    }
}

/// How a recording is played.
#[derive(Clone, Debug, Default)]
pub struct ReplaySettings {
    /// Frames per second; `None` plays as fast as frames are asked for.
    pub rate_hz: Option<f64>,
    /// Start again at the first frame after the last (else [`ErrorKind::EndOfStream`]).
    pub looping: bool,
    /// A scripted drop-out, for tests.
    pub fault: Option<FaultPlan>,
}

#[derive(Debug)]
struct Recorded {
    intrinsics: Intrinsics,
    depth_scale: f64,
    rgb: RgbImage,
    depth: DepthImage,
}

/// A camera that replays a BOP scene folder.
#[derive(Debug)]
pub struct ReplayCamera<C: Clock = MonotonicClock> {
    root: PathBuf,
    frames: Vec<Recorded>,
    format: FrameFormat,
    settings: ReplaySettings,
    clock: C,
    next: usize,
    seq: u64,
    played: u64,
    next_due: Option<Duration>,
}

impl ReplayCamera<MonotonicClock> {
    /// Opens and decodes the scene folder `root` on the process's monotonic clock.
    pub fn open(root: &Path, settings: ReplaySettings) -> Result<Self, ReplayError> {
        Self::open_with_clock(root, settings, MonotonicClock)
    }
}

impl<C: Clock> ReplayCamera<C> {
    /// Opens and decodes the scene folder `root`, pacing and stamping frames on `clock`.
    pub fn open_with_clock(
        root: &Path,
        settings: ReplaySettings,
        clock: C,
    ) -> Result<Self, ReplayError> {
        if let Some(left) = settings.fault.as_ref().and_then(FaultPlan::attempt) {
            return Err(ReplayError::Injected {
                path: root.into(),
                left,
            });
        }
        let scene = SceneDir::new(root);
        let cameras = scene.read_camera()?;
        let mut frames = Vec::with_capacity(cameras.len());
        let mut size: Option<(u32, u32)> = None;
        for (&im_id, cam) in &cameras {
            let rgb_path = scene.rgb_existing(im_id);
            let rgb = images::read_rgb(&rgb_path)?;
            let depth_path = scene.depth(im_id);
            let depth = images::read_depth(&depth_path, cam.depth_scale)?;
            let (want_w, want_h) = *size.get_or_insert((rgb.width, rgb.height));
            for (path, w, h) in [
                (&rgb_path, rgb.width, rgb.height),
                (&depth_path, depth.width, depth.height),
            ] {
                if (w, h) != (want_w, want_h) {
                    return Err(ReplayError::Size {
                        path: path.clone(),
                        got_w: w,
                        got_h: h,
                        want_w,
                        want_h,
                    });
                }
            }
            frames.push(Recorded {
                intrinsics: cam.intrinsics(rgb.width, rgb.height),
                depth_scale: cam.depth_scale,
                rgb,
                depth,
            });
        }
        let first = frames
            .first()
            .ok_or_else(|| ReplayError::Empty { path: root.into() })?;
        let format = FrameFormat {
            intrinsics: first.intrinsics,
            depth_scale: first.depth_scale,
        };
        Ok(Self {
            root: root.into(),
            frames,
            format,
            settings,
            clock,
            next: 0,
            seq: 0,
            played: 0,
            next_due: None,
        })
    }

    /// Frames in the recording.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Always false: an open recording has at least one frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The scene folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn period(&self) -> Option<Duration> {
        self.settings
            .rate_hz
            .filter(|r| r.is_finite() && *r > 0.0)
            .map(|r| Duration::from_secs_f64(1.0 / r))
    }
}

impl<C: Clock> ErrorType for ReplayCamera<C> {
    type Error = ReplayError;
}

impl<C: Clock> Camera for ReplayCamera<C> {
    fn format(&self) -> FrameFormat {
        self.format
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), ReplayError> {
        if let Some(left) = self.settings.fault.as_ref().and_then(FaultPlan::attempt) {
            return Err(ReplayError::Injected {
                path: self.root.clone(),
                left,
            });
        }
        if self.next >= self.frames.len() {
            if !self.settings.looping {
                return Err(ReplayError::EndOfStream {
                    path: self.root.clone(),
                    frames: self.frames.len(),
                });
            }
            self.next = 0;
        }
        let period = self.period();
        if let (Some(_), Some(due)) = (period, self.next_due) {
            let now = self.clock.now();
            if now < due {
                self.clock.sleep(due - now);
            }
        }
        let now = self.clock.now();
        if let Some(period) = period {
            // Keep a steady cadence when slightly late, but never burst to catch up
            // after a stall of a whole period or more.
            self.next_due = Some(match self.next_due {
                Some(due) if due + period > now => due + period,
                _ => now + period,
            });
        }
        let rec = &self.frames[self.next];
        frame.ensure_size(rec.rgb.width, rec.rgb.height);
        frame.rgb.data.copy_from_slice(&rec.rgb.data);
        frame.depth.data.copy_from_slice(&rec.depth.data);
        frame.intrinsics = rec.intrinsics;
        frame.depth_scale = rec.depth_scale;
        frame.seq = self.seq;
        frame.timestamp = now;
        frame.source_timestamp = period.map(|p| p.mul_f64(self.played as f64));
        self.seq += 1;
        self.played += 1;
        self.next += 1;
        if let Some(plan) = &self.settings.fault {
            plan.delivered_one();
        }
        Ok(())
    }
}
