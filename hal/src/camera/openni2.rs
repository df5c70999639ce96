//! The OpenNI2 camera (feature `openni2`): a PrimeSense-class device by URI, the first
//! device found, or an `.oni` recording by path (OpenNI2's own file player), with depth
//! registered to colour and depth/colour frame sync switched on.
//!
//! Frames: colour must be RGB888; depth DEPTH_1_MM (scale 1) or DEPTH_100_UM (scale
//! 0.1). Intrinsics come from the colour stream's field of view (OpenNI2 reports no K):
//! `fx = (w / 2) / tan(hfov / 2)`, `fy` alike from the vertical FOV, principal point at
//! the image centre `((w - 1) / 2, (h - 1) / 2)`. Each grab waits up to 2 s per stream;
//! three timeouts in a row are reported as [`ErrorKind::Disconnected`] so that the
//! reconnecting wrapper reopens the device. In a recording (a device with a playback
//! speed), a colour frame newer than the depth frame just read (at the loop point the
//! player delivers the first frame right after the last) makes the grab catch up with
//! depth frames already delivered, so depth and colour are of the same frame
//! (docs/oni.md).
//!
//! Lifetime: `openni2::Stream` borrows its `Device`, and both live in the camera, so the
//! camera owns the device through [`OwnedDevice`] (a heap allocation that does not move
//! while the streams borrow it) and drops the streams first, then the device, which closes
//! it and frees it: a reconnect (a new camera per reopen) leaks nothing.
//! Known faults of the `openni2` 0.4 crate: `set_playback_repeat_enabled` always fails
//! (it is not called; a recording plays as the player defaults); stepping a recording
//! manually blocks (not used).

use super::{Camera, ErrorKind, ErrorType, FrameFormat, RgbdFrame};
use crate::{Clock, MonotonicClock};
use dcspose_vision::Intrinsics;
use openni2::{Device, OniDepthPixel, OniRGB888Pixel, PixelFormat, SensorType, Status, Stream};
use std::time::Duration;

/// Per-stream wait for a frame.
const WAIT_MS: i32 = 2000;
/// Consecutive timeouts after which the device counts as gone.
const TIMEOUTS_BEFORE_DISCONNECT: u32 = 3;

/// What went wrong with an OpenNI2 device.
#[derive(Debug, thiserror::Error)]
pub enum OpenNi2Error {
    /// OpenNI2 reported an error while doing `what`.
    #[error("OpenNI2 device {uri}: {what}: {status}")]
    Status {
        /// The device URI or file (`first device` when none was given).
        uri: String,
        /// What was being done.
        what: &'static str,
        /// OpenNI2's status.
        status: Status,
    },
    /// No frame arrived in time.
    #[error("OpenNI2 device {uri}: no {stream} frame within {WAIT_MS} ms ({count} in a row)")]
    Timeout {
        /// The device.
        uri: String,
        /// `depth` or `colour`.
        stream: &'static str,
        /// Consecutive timeouts.
        count: u32,
    },
    /// The device delivers a pixel format or size this backend does not handle.
    #[error("OpenNI2 device {uri}: {message}")]
    Format {
        /// The device.
        uri: String,
        /// What is wrong.
        message: String,
    },
}

impl super::Error for OpenNi2Error {
    fn kind(&self) -> ErrorKind {
        match self {
            OpenNi2Error::Status { status, what, .. } => match status {
                Status::NoDevice if *what == "open" => ErrorKind::NotFound,
                Status::NoDevice => ErrorKind::Disconnected,
                Status::TimeOut => ErrorKind::Timeout,
                _ if *what == "open" => ErrorKind::NotFound,
                _ => ErrorKind::Other,
            },
            OpenNi2Error::Timeout { count, .. } if *count >= TIMEOUTS_BEFORE_DISCONNECT => {
                ErrorKind::Disconnected
            }
            OpenNi2Error::Timeout { .. } => ErrorKind::Timeout,
            OpenNi2Error::Format { .. } => ErrorKind::Format,
        }
    }
}

/// Serialises OpenNI2's device life cycle in this process: initialise-and-open, and
/// stop-and-close. OpenNI2 keeps process-wide state (its driver list, the initialisation
/// count, and, while a driver loads, the current directory), and two cameras opened or
/// closed at the same moment from two threads (a reconnecting camera beside another, or
/// parallel tests) were seen to fail with "No device". Grabbing frames is not serialised.
static LIFECYCLE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn lifecycle() -> std::sync::MutexGuard<'static, ()> {
    // The guarded data is `()`: a panic while it was held leaves nothing inconsistent.
    LIFECYCLE.lock().unwrap_or_else(|p| p.into_inner())
}

/// An OpenNI2 device on the heap, owned by the camera that holds it: freed (and closed,
/// by `Device`'s own `Drop`) when this is dropped. Held as a raw pointer, not a `Box`, so
/// that moving the camera does not assert unique access to a device its streams borrow.
struct OwnedDevice(std::ptr::NonNull<Device>);

impl OwnedDevice {
    fn new(device: Device) -> Self {
        Self(std::ptr::NonNull::from(Box::leak(Box::new(device))))
    }

    /// The device, for streams that the owner of `self` drops before `self`.
    #[allow(unsafe_code)]
    fn get(&self) -> &'static Device {
        // SAFETY: the pointer comes from `Box::leak` and stays valid until `self` drops;
        // only shared references are ever made from it; every `'static` reference handed
        // out goes to a stream stored beside `self` in the same camera (or a local of
        // `open_with_clock`), and the camera drops its streams before its device
        // (`OpenNi2Camera`'s `Drop`), so no reference outlives the allocation.
        unsafe { self.0.as_ref() }
    }
}

impl Drop for OwnedDevice {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        let _life = lifecycle();
        // SAFETY: made by `Box::leak` in `new` and freed only here, once; no reference
        // from `get` is alive any more (see there).
        drop(unsafe { Box::from_raw(self.0.as_ptr()) });
    }
}

/// An open OpenNI2 device with running depth and colour streams.
pub struct OpenNi2Camera<C: Clock = MonotonicClock> {
    uri: String,
    // Dropped in `Drop` before `device` (which closes the device when it drops).
    streams: Option<(Stream<'static>, Stream<'static>)>,
    #[expect(dead_code, reason = "held for its Drop: the streams borrow the device")]
    device: OwnedDevice,
    format: FrameFormat,
    clock: C,
    seq: u64,
    timeouts: u32,
    /// An `.oni` recording (the device has a playback speed).
    recording: bool,
}

// SAFETY: the device and stream handles are owned by this value alone (the device's
// references are held only by its own streams, inside this value), so moving the value
// moves sole use of them. OpenNI2 handles have no thread affinity (the
// library runs its own reader threads and its C API may be called from any thread), so
// using them from the thread the camera moved to is sound. `Sync` is not claimed.
#[allow(unsafe_code)]
unsafe impl<C: Clock> Send for OpenNi2Camera<C> {}

impl<C: Clock> std::fmt::Debug for OpenNi2Camera<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenNi2Camera")
            .field("uri", &self.uri)
            .field("format", &self.format)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

impl OpenNi2Camera<MonotonicClock> {
    /// Opens `uri` (a device URI or an `.oni` path), or the first device for `None`.
    pub fn open(uri: Option<&str>) -> Result<Self, OpenNi2Error> {
        Self::open_with_clock(uri, MonotonicClock)
    }
}

impl<C: Clock> OpenNi2Camera<C> {
    /// Opens a device as [`OpenNi2Camera::open`] does, stamping frames on `clock`.
    pub fn open_with_clock(uri: Option<&str>, clock: C) -> Result<Self, OpenNi2Error> {
        let name = uri.unwrap_or("(first device)").to_owned();
        let err = |what: &'static str| {
            let name = name.clone();
            move |status| OpenNi2Error::Status {
                uri: name,
                what,
                status,
            }
        };
        let life = lifecycle();
        openni2::init().map_err(err("initialise OpenNI2"))?;
        let mut device = match uri {
            Some(u) => Device::open_uri(u),
            None => Device::open_default(),
        }
        .map_err(err("open"))?;
        // Sync is best effort: recordings do not support it.
        let _ = device.enable_color_depth_sync(true);
        let owned = OwnedDevice::new(device);
        let device = owned.get();
        let opened = (|| {
            // Recordings cannot register (their frames are stored as recorded).
            if device.is_image_registration_mode_supported(
                openni2::ImageRegistrationMode::DEPTH_TO_COLOR,
            ) {
                device
                    .set_image_registration(true)
                    .map_err(err("enable depth-to-colour registration"))?;
            }
            let depth = device
                .create_stream(SensorType::DEPTH)
                .map_err(err("create depth stream"))?;
            let color = device
                .create_stream(SensorType::COLOR)
                .map_err(err("create colour stream"))?;
            depth.start().map_err(err("start depth stream"))?;
            color.start().map_err(err("start colour stream"))?;
            let format = stream_format(&name, &depth, &color)?;
            Ok((depth, color, format))
        })();
        // On an error the streams made so far are already dropped, and `owned` drops
        // (closes and frees the device, taking the lock again) on return.
        drop(life);
        let (depth, color, format) = opened?;
        Ok(Self {
            recording: device.get_playback_speed().is_ok(),
            uri: name,
            streams: Some((depth, color)),
            device: owned,
            format,
            clock,
            seq: 0,
            timeouts: 0,
        })
    }

    fn wait(&mut self, stream: &Stream<'static>, which: &'static str) -> Result<(), OpenNi2Error> {
        let mut handles = [stream.handle()];
        let mut ready: std::os::raw::c_int = -1;
        // SAFETY: `handles` holds one valid stream handle (the stream is alive for the
        // call), the count is 1, and `ready` is a valid out-pointer for the call.
        #[allow(unsafe_code)]
        let status: Status = unsafe {
            openni2_sys::oniWaitForAnyStream(handles.as_mut_ptr(), 1, &mut ready, WAIT_MS)
        }
        .into();
        match status {
            Status::Ok => Ok(()),
            Status::TimeOut => {
                self.timeouts += 1;
                Err(OpenNi2Error::Timeout {
                    uri: self.uri.clone(),
                    stream: which,
                    count: self.timeouts,
                })
            }
            status => Err(OpenNi2Error::Status {
                uri: self.uri.clone(),
                what: "wait for a frame",
                status,
            }),
        }
    }

    /// Whether `stream` has a frame not yet read (polls without waiting).
    fn ready_now(stream: &Stream<'static>) -> bool {
        let mut handles = [stream.handle()];
        let mut ready: std::os::raw::c_int = -1;
        // SAFETY: as in `wait`: one live stream handle, count 1, valid out-pointer.
        #[allow(unsafe_code)]
        let status: Status =
            unsafe { openni2_sys::oniWaitForAnyStream(handles.as_mut_ptr(), 1, &mut ready, 0) }
                .into();
        matches!(status, Status::Ok)
    }
}

fn stream_format(
    uri: &str,
    depth: &Stream<'static>,
    color: &Stream<'static>,
) -> Result<FrameFormat, OpenNi2Error> {
    let st = |what: &'static str| {
        move |status| OpenNi2Error::Status {
            uri: uri.to_owned(),
            what,
            status,
        }
    };
    let fmt_err = |message: String| OpenNi2Error::Format {
        uri: uri.to_owned(),
        message,
    };
    let dm = depth
        .get_video_mode()
        .map_err(st("read depth video mode"))?;
    let cm = color
        .get_video_mode()
        .map_err(st("read colour video mode"))?;
    let depth_scale = match dm.pixel_format {
        PixelFormat::DEPTH_1_MM => 1.0,
        PixelFormat::DEPTH_100_UM => 0.1,
        other => return Err(fmt_err(format!("unsupported depth pixel format {other:?}"))),
    };
    if !matches!(cm.pixel_format, PixelFormat::RGB888) {
        return Err(fmt_err(format!(
            "colour pixel format {:?}, expected RGB888",
            cm.pixel_format
        )));
    }
    if (dm.resolution_x, dm.resolution_y) != (cm.resolution_x, cm.resolution_y) {
        return Err(fmt_err(format!(
            "depth {}x{} and colour {}x{} differ (registration needs equal sizes)",
            dm.resolution_x, dm.resolution_y, cm.resolution_x, cm.resolution_y
        )));
    }
    let (w, h) = (cm.resolution_x.max(1) as u32, cm.resolution_y.max(1) as u32);
    let hfov = f64::from(color.get_horizontal_fov().map_err(st("read colour FOV"))?);
    let vfov = f64::from(color.get_vertical_fov().map_err(st("read colour FOV"))?);
    let fx = f64::from(w) / 2.0 / (hfov / 2.0).tan();
    let fy = f64::from(h) / 2.0 / (vfov / 2.0).tan();
    let intrinsics = Intrinsics::new(
        fx,
        fy,
        (f64::from(w) - 1.0) / 2.0,
        (f64::from(h) - 1.0) / 2.0,
        w,
        h,
    );
    Ok(FrameFormat {
        intrinsics,
        depth_scale,
    })
}

impl<C: Clock> ErrorType for OpenNi2Camera<C> {
    type Error = OpenNi2Error;
}

impl<C: Clock> Camera for OpenNi2Camera<C> {
    fn format(&self) -> FrameFormat {
        self.format
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), OpenNi2Error> {
        let Some((depth, color)) = self.streams.take() else {
            return Err(OpenNi2Error::Format {
                uri: self.uri.clone(),
                message: "streams are closed".into(),
            });
        };
        let result = self.grab_pair(&depth, &color, frame);
        self.streams = Some((depth, color));
        result
    }
}

impl<C: Clock> OpenNi2Camera<C> {
    fn grab_pair(
        &mut self,
        depth: &Stream<'static>,
        color: &Stream<'static>,
        frame: &mut RgbdFrame,
    ) -> Result<(), OpenNi2Error> {
        let st = |uri: &str, what: &'static str| {
            let uri = uri.to_owned();
            move |status| OpenNi2Error::Status { uri, what, status }
        };
        self.wait(depth, "depth")?;
        let mut d = depth
            .read_frame::<OniDepthPixel>()
            .map_err(st(&self.uri, "read depth frame"))?;
        self.wait(color, "colour")?;
        let c = color
            .read_frame::<OniRGB888Pixel>()
            .map_err(st(&self.uri, "read colour frame"))?;
        // A recording stores each frame's depth before its colour, and after its last
        // frame the player rewinds and delivers the first at once: the colour read after
        // the depth may already belong to the next frame, whose depth is then waiting.
        // Catch up with depth frames already delivered (never waits).
        let mut catch_up = 0;
        while self.recording && d.index() != c.index() && catch_up < 4 && Self::ready_now(depth) {
            d = depth
                .read_frame::<OniDepthPixel>()
                .map_err(st(&self.uri, "read depth frame"))?;
            catch_up += 1;
        }
        self.timeouts = 0;
        let (w, h) = (self.format.width(), self.format.height());
        let n = w as usize * h as usize;
        let (dp, cp) = (d.pixels(), c.pixels());
        if d.dimensions() != (w as u16, h as u16) || dp.len() < n || cp.len() < n {
            return Err(OpenNi2Error::Format {
                uri: self.uri.clone(),
                message: format!(
                    "frame is {:?} (depth) / {:?} (colour), expected {w}x{h}",
                    d.dimensions(),
                    c.dimensions()
                ),
            });
        }
        frame.ensure_size(w, h);
        let scale = self.format.depth_scale as f32;
        for (out, &raw) in frame.depth.data.iter_mut().zip(dp) {
            *out = f32::from(raw) * scale;
        }
        for (out, px) in frame.rgb.data.iter_mut().zip(cp) {
            *out = [px.r, px.g, px.b];
        }
        frame.seq = self.seq;
        frame.timestamp = self.clock.now();
        frame.source_timestamp = Some(Duration::from_micros(d.timestamp()));
        frame.intrinsics = self.format.intrinsics;
        frame.depth_scale = self.format.depth_scale;
        self.seq += 1;
        Ok(())
    }
}

impl<C: Clock> Drop for OpenNi2Camera<C> {
    fn drop(&mut self) {
        if let Some((depth, color)) = self.streams.take() {
            let _life = lifecycle();
            depth.stop();
            color.stop();
            // Destroyed under the lock too (a binding would drop after the guard).
            drop((depth, color));
        }
        // `self.device` drops after this: `Device`'s `Drop` closes it, then it is freed.
    }
}
