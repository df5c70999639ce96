//! A camera wrapper that survives disconnects: when the inner camera reports
//! [`ErrorKind::Disconnected`], it is dropped and reopened through a factory closure,
//! with exponential back-off between attempts (bounded by a maximum).
//!
//! The wrapper never blocks waiting for the device and never panics: while the camera is
//! away, every [`Camera::grab_into`] returns at once with an error of kind
//! [`ErrorKind::Disconnected`] saying what happened and when the next reopen attempt
//! is due ([`Reconnecting::next_attempt_in`] tells a caller how long to sleep). The
//! first grab at or after that time tries to reopen. Sequence numbers continue across
//! reconnects (the wrapper numbers frames itself), so they never repeat.

use super::{Camera, Error, ErrorKind, ErrorType, FrameFormat, RgbdFrame};
use crate::Clock;
use std::time::Duration;

/// Exponential back-off between reopen attempts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Backoff {
    /// Delay before the first reopen attempt after a loss.
    pub initial: Duration,
    /// The delay never grows beyond this.
    pub max: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(5),
        }
    }
}

impl Backoff {
    /// No waiting at all (tests).
    pub const ZERO: Backoff = Backoff {
        initial: Duration::ZERO,
        max: Duration::ZERO,
    };

    fn next(&self, current: Duration) -> Duration {
        current.saturating_mul(2).min(self.max)
    }
}

/// What the reconnecting wrapper reports.
#[derive(Debug, thiserror::Error)]
pub enum ReconnectError<E: Error> {
    /// The camera was just lost during a grab.
    #[error("camera lost ({source}); reopening in {retry_in:?}")]
    Lost {
        /// Why the camera reported the loss.
        #[source]
        source: E,
        /// Time until the first reopen attempt.
        retry_in: Duration,
    },
    /// The camera is away and the next reopen attempt is not due yet.
    #[error("camera disconnected; next reopen attempt in {retry_in:?}")]
    Waiting {
        /// Time until the next reopen attempt.
        retry_in: Duration,
    },
    /// A reopen attempt failed.
    #[error(
        "reopening the camera failed (attempt {attempt}): {source}; next attempt in {retry_in:?}"
    )]
    ReopenFailed {
        /// Why it failed.
        #[source]
        source: E,
        /// Failed attempts since the camera was lost.
        attempt: u64,
        /// Time until the next attempt.
        retry_in: Duration,
    },
    /// Any other error of the camera, passed through unchanged.
    #[error(transparent)]
    Camera(E),
}

impl<E: Error> Error for ReconnectError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            ReconnectError::Lost { .. }
            | ReconnectError::Waiting { .. }
            | ReconnectError::ReopenFailed { .. } => ErrorKind::Disconnected,
            ReconnectError::Camera(e) => e.kind(),
        }
    }
}

/// A camera that reopens itself after a disconnect.
pub struct Reconnecting<Cam: Camera, F, C> {
    camera: Option<Cam>,
    open: F,
    clock: C,
    backoff: Backoff,
    delay: Duration,
    retry_at: Duration,
    attempts: u64,
    reconnects: u64,
    seq: u64,
    format: FrameFormat,
}

impl<Cam: Camera, F, C> std::fmt::Debug for Reconnecting<Cam, F, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reconnecting")
            .field("connected", &self.camera.is_some())
            .field("delay", &self.delay)
            .field("attempts", &self.attempts)
            .field("reconnects", &self.reconnects)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

impl<Cam, F, C> Reconnecting<Cam, F, C>
where
    Cam: Camera,
    F: FnMut() -> Result<Cam, Cam::Error>,
    C: Clock,
{
    /// Opens the camera with `open` (an error here is returned as is: a camera that is
    /// absent at start-up is a configuration problem for the caller to report).
    pub fn open(mut open: F, clock: C, backoff: Backoff) -> Result<Self, Cam::Error> {
        let camera = open()?;
        Ok(Self::new(camera, open, clock, backoff))
    }

    /// Wraps an already open `camera`; `open` makes a new one after a disconnect.
    pub fn new(camera: Cam, open: F, clock: C, backoff: Backoff) -> Self {
        Self {
            format: camera.format(),
            camera: Some(camera),
            open,
            clock,
            backoff,
            delay: backoff.initial,
            retry_at: Duration::ZERO,
            attempts: 0,
            reconnects: 0,
            seq: 0,
        }
    }

    /// Whether the camera is currently open.
    pub fn is_connected(&self) -> bool {
        self.camera.is_some()
    }

    /// How long until the next reopen attempt (`None` while connected).
    pub fn next_attempt_in(&self) -> Option<Duration> {
        self.camera
            .is_none()
            .then(|| self.retry_at.saturating_sub(self.clock.now()))
    }

    /// How many times the camera has been reopened successfully.
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    /// The open camera, if any.
    pub fn inner(&self) -> Option<&Cam> {
        self.camera.as_ref()
    }

    fn schedule_retry(&mut self) -> Duration {
        let wait = self.delay;
        self.retry_at = self.clock.now() + wait;
        self.delay = self.backoff.next(self.delay);
        wait
    }

    fn reopen(&mut self) -> Result<Cam, ReconnectError<Cam::Error>> {
        let now = self.clock.now();
        if now < self.retry_at {
            return Err(ReconnectError::Waiting {
                retry_in: self.retry_at - now,
            });
        }
        match (self.open)() {
            Ok(camera) => {
                // The format may differ after a reopen (another device on the port);
                // frames are resized on the next grab in that case.
                self.format = camera.format();
                self.delay = self.backoff.initial;
                self.attempts = 0;
                self.reconnects += 1;
                Ok(camera)
            }
            Err(source) => {
                self.attempts += 1;
                let retry_in = self.schedule_retry();
                Err(ReconnectError::ReopenFailed {
                    source,
                    attempt: self.attempts,
                    retry_in,
                })
            }
        }
    }
}

impl<Cam: Camera, F, C> ErrorType for Reconnecting<Cam, F, C> {
    type Error = ReconnectError<Cam::Error>;
}

impl<Cam, F, C> Camera for Reconnecting<Cam, F, C>
where
    Cam: Camera,
    F: FnMut() -> Result<Cam, Cam::Error>,
    C: Clock,
{
    fn format(&self) -> FrameFormat {
        self.format
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), Self::Error> {
        if self.camera.is_none() {
            let camera = self.reopen()?;
            self.camera = Some(camera);
        }
        let Some(camera) = self.camera.as_mut() else {
            return Err(ReconnectError::Waiting {
                retry_in: Duration::ZERO,
            });
        };
        match camera.grab_into(frame) {
            Ok(()) => {
                frame.seq = self.seq;
                self.seq += 1;
                Ok(())
            }
            Err(source) if source.kind() == ErrorKind::Disconnected => {
                self.camera = None;
                let retry_in = self.schedule_retry();
                Err(ReconnectError::Lost { source, retry_in })
            }
            Err(e) => Err(ReconnectError::Camera(e)),
        }
    }
}
