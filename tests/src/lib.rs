//! The end-to-end test harness (the tests are in `tests/tests/`): a recorded sequence made
//! by the project (a BOP scene of a catalogue part on a dark board, written with `bop`),
//! a bank built for it with the engine's bank builder, a validated daemon config, the
//! daemon core started on a camera with the real engine and hal's simulated GPIO, a
//! line-oriented client for the real PLC socket, and the `dcsposed` binary as a process.
//!
//! The extractor is the tiny fixture model `tests/data/models/tiny_extractor.onnx`
//! (docs/engine.md): on these clutter-free frames, lit like the templates, it retrieves
//! the grid's own template, so the tests check the plumbing, not a trained network's
//! accuracy (docs/results.md). Every wait here is a hang guard; nothing asserts timing.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use dcspose_bop::images::{write_depth, write_mask, write_rgb};
use dcspose_bop::mesh_file::write_ply;
use dcspose_bop::scene::{
    write_json, CameraEntry, GtEntry, GtInfoEntry, SceneCamera, SceneGt, SceneGtInfo,
};
use dcspose_daemon::daemon::{self, Hardware, Running};
use dcspose_daemon::engine::EngineEstimator;
use dcspose_daemon::notify::Watchdog;
use dcspose_daemon::settings::Settings;
use dcspose_hal::camera::{self, Camera, FrameFormat};
use dcspose_hal::gpio::sim::{SimGpio, SimHandle, SimSettings};
use dcspose_hal::{MonotonicClock, RgbdFrame};
use dcspose_vision::geometry::rotation_angle_deg;
use dcspose_vision::image::BBox;
use dcspose_vision::mesh::primitives::cuboid;
use dcspose_vision::pose::ray_rotation;
use dcspose_vision::render::{render, RenderObject};
use dcspose_vision::template::TemplateParams;
use dcspose_vision::viewpoints::TemplateGrid;
use dcspose_vision::{Intrinsics, Pose, RgbImage};
use glam::{DMat3, DVec3, Vec3};
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::unix::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::UnixStream;

/// The recorded part: catalogue object 5 (the L bracket).
pub const OBJ: u32 = 5;
/// The part's name in the config.
pub const PART: &str = "bracket";
/// Hang guard for one socket line (no timing is asserted).
pub const HANG: Duration = Duration::from_secs(60);

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The tiny fixture extractor.
pub fn tiny_model() -> PathBuf {
    dcspose_engine::testing::tiny_model()
}

/// The ONNX Runtime library (`ORT_DYLIB_PATH` or the repository's venv). A missing library
/// fails the test, unless the run skips on purpose (`DCSPOSE_SKIP_ORT=1`: `None`, the skip
/// recorded; `dcspose_engine::testing::ort_or_skip`).
pub fn ort_library() -> Option<PathBuf> {
    dcspose_engine::testing::ort_or_skip("dcspose-tests")
}

/// The recorded part's mesh ([`OBJ`] of the catalogue).
pub fn part_mesh() -> dcspose_vision::mesh::Mesh {
    dcspose_vision::parts::catalogue()
        .into_iter()
        .find(|p| p.obj_id == OBJ)
        .expect("catalogue part")
        .mesh
}

/// Writes a one-frame BOP scene under `dir/scene` (and the part's mesh as `dir/part.ply`):
/// the part at grid template 37 seen along the ray through its centre, in front of a
/// black board 1 mm behind its farthest point; with `distractor`, also a larger block to
/// the lower left, in front of the board. Returns the ground truth and the part's box.
pub fn record_scene(dir: &Path, grid: &TemplateGrid, distractor: bool) -> (Pose, BBox) {
    let views = [(37, DVec3::new(40.0, -30.0, 650.0))];
    record_frames(&dir.join("scene"), grid, &views, distractor)[0]
}

/// Writes a BOP scene folder `scene` of one frame per `(template, t)` of `views` (the part
/// at grid template `template`, seen along the ray to `t`, on the board of
/// [`record_scene`]), with `scene_gt.json`, `scene_gt_info.json` and `mask_visib/`, and
/// the part's mesh as `part.ply` beside `scene`. Returns each frame's ground truth and box.
pub fn record_frames(
    scene: &Path,
    grid: &TemplateGrid,
    views: &[(usize, DVec3)],
    distractor: bool,
) -> Vec<(Pose, BBox)> {
    let k = Intrinsics::primesense_vga();
    let mesh = part_mesh();
    let (mut cam, mut gt, mut info) = (SceneCamera::new(), SceneGt::new(), SceneGtInfo::new());
    let mut out = Vec::new();
    for (im, &(template, t)) in views.iter().enumerate() {
        let im = im as u32;
        let truth = Pose::new(ray_rotation(t) * grid.rotation(template), t);
        let (rgb, depth, mask) = render_frame(&mesh, &truth, &k, distractor);
        write_frame(scene, im, &rgb, &depth, &k, &mut cam);
        write_mask(&scene.join(format!("mask_visib/{im:06}_000000.png")), &mask).unwrap();
        gt.insert(im, vec![GtEntry::new(OBJ, &truth)]);
        let bbox = BBox::of_mask(&mask).unwrap();
        let n = mask.data.iter().filter(|&&m| m != 0).count() as u64;
        info.insert(
            im,
            vec![GtInfoEntry {
                bbox_obj: bbox.to_array(),
                bbox_visib: bbox.to_array(),
                px_count_all: n,
                px_count_valid: n,
                px_count_visib: n,
                visib_fract: 1.0,
            }],
        );
        out.push((truth, bbox));
    }
    write_json(&scene.join("scene_camera.json"), &cam).unwrap();
    write_json(&scene.join("scene_gt.json"), &gt).unwrap();
    write_json(&scene.join("scene_gt_info.json"), &info).unwrap();
    write_ply(&scene.parent().unwrap().join("part.ply"), &mesh).unwrap();
    out
}

/// Writes frame `im` of a BOP scene folder: `rgb/`, `depth/` (0.1 mm per unit) and its
/// camera entry in `cam` (write `cam` as `scene_camera.json` after the last frame).
pub fn write_frame(
    scene: &Path,
    im: u32,
    rgb: &RgbImage,
    depth: &dcspose_vision::DepthImage,
    k: &Intrinsics,
    cam: &mut SceneCamera,
) {
    write_rgb(&scene.join(format!("rgb/{im:06}.png")), rgb).unwrap();
    write_depth(&scene.join(format!("depth/{im:06}.png")), depth, 0.1).unwrap();
    let entry = CameraEntry {
        cam_k: k.to_cam_k(),
        depth_scale: 0.1,
        cam_r_w2c: None,
        cam_t_w2c: None,
    };
    cam.insert(im, entry);
}

/// One frame of the part at `truth` on the board (and the block, with `distractor`): the
/// RGB (the part and the block lit, the board black), the depth and the part's mask.
fn render_frame(
    mesh: &dcspose_vision::mesh::Mesh,
    truth: &Pose,
    k: &Intrinsics,
    distractor: bool,
) -> (
    RgbImage,
    dcspose_vision::DepthImage,
    dcspose_vision::image::MaskImage,
) {
    let far = mesh
        .vertices
        .iter()
        .map(|v| truth.transform(v.as_dvec3()).z)
        .fold(0.0, f64::max);
    let board = cuboid(Vec3::new(2000.0, 2000.0, 2.0));
    let board_pose = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, far + 2.0));
    let tp = TemplateParams::default();
    let block = cuboid(Vec3::new(150.0, 150.0, 40.0));
    let block_pose = Pose::new(DMat3::IDENTITY, DVec3::new(-170.0, 60.0, far - 30.0));
    let mut objects = vec![
        RenderObject {
            mesh,
            pose: *truth,
            albedo: tp.albedo,
        },
        RenderObject {
            mesh: &board,
            pose: board_pose,
            albedo: 0.0,
        },
    ];
    if distractor {
        objects.push(RenderObject {
            mesh: &block,
            pose: block_pose,
            albedo: tp.albedo,
        });
    }
    let out = render(&objects, k, &tp.light);
    let rgb = RgbImage {
        width: k.width,
        height: k.height,
        data: out
            .grey
            .data
            .iter()
            .zip(&out.labels.data)
            .map(|(&g, &l)| {
                if l == 1 || l == 3 {
                    [g, g, g]
                } else {
                    [0, 0, 0]
                }
            })
            .collect(),
    };
    let mask = out.mask_of(0);
    (rgb, out.depth, mask)
}

/// Builds `dir/part.bank` for the part on `grid` with the tiny model.
pub fn make_bank(dir: &Path, grid: &TemplateGrid, lib: &Path) -> PathBuf {
    let bank = dir.join("part.bank");
    dcspose_engine::testing::catalogue_bank(lib, OBJ, grid, &bank).expect("bank build");
    bank
}

/// The replay camera on `dir/scene`, one frame a trigger, looping.
pub fn replay_scene(dir: &Path) -> dcspose_hal::camera::replay::ReplayCamera {
    use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
    let settings = ReplaySettings {
        rate_hz: None,
        looping: true,
        fault: None,
    };
    ReplayCamera::open(&dir.join("scene"), settings).unwrap()
}

/// Writes `text` as `dir/dcsposed.toml` and returns it loaded and validated as the daemon
/// validates it (files checked); panics with the issues otherwise.
pub fn checked_config(dir: &Path, text: &str) -> dcspose_config::Config {
    let path = dir.join("dcsposed.toml");
    std::fs::write(&path, text).unwrap();
    let loaded = dcspose_daemon::check::load_checked(
        Some(&path),
        dcspose_config::CheckOptions { check_files: true },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    loaded.config
}

/// A recording, its bank and a validated config in a temp dir.
pub struct Fixture {
    /// The temp dir (removed on drop).
    pub dir: tempfile::TempDir,
    /// The recording's ground truth.
    pub truth: Pose,
    /// The part's box in the recording.
    pub bbox: BBox,
    /// The config file (`dir/dcsposed.toml`).
    pub config_path: PathBuf,
    /// The loaded config.
    pub config: dcspose_config::Config,
}

impl Fixture {
    /// Records the scene, builds the bank and writes the config; `extra` is appended to
    /// the config text (more sections). `None` (after a note on stderr) when there is no
    /// ONNX Runtime library.
    pub fn new(extra: &str) -> Option<Fixture> {
        Fixture::build(false, extra, &|_| String::new())
    }

    /// As [`Fixture::new`], with the distractor block in the recording (see
    /// [`record_scene`]); `part_keys` gets the part's box and returns more keys of the
    /// `[[parts]]` entry, `extra` more sections.
    pub fn with_distractor(part_keys: &dyn Fn(BBox) -> String, extra: &str) -> Option<Fixture> {
        Fixture::build(true, extra, part_keys)
    }

    fn build(distractor: bool, extra: &str, part_keys: &dyn Fn(BBox) -> String) -> Option<Fixture> {
        let lib = ort_library()?;
        let dir = tempfile::tempdir().unwrap();
        let grid = TemplateGrid::new(0, 6).unwrap();
        let (truth, bbox) = record_scene(dir.path(), &grid, distractor);
        let bank = make_bank(dir.path(), &grid, &lib);
        std::fs::create_dir(dir.path().join("state")).unwrap();
        let text = format!(
            "[camera]\nbackend = \"replay\"\npath = \"{scene}\"\n\
             [model]\npath = \"{model}\"\nonnxruntime = \"{lib}\"\nthreads = 1\n\
             [socket]\npath = \"{socket}\"\nmax-line-bytes = 512\n\
             [journal]\npath = \"{journal}\"\n\
             {extra}\n[[parts]]\nname = \"{PART}\"\nobj-id = {OBJ}\nbank = \"{bank}\"\n{keys}\n",
            scene = dir.path().join("scene").display(),
            model = tiny_model().display(),
            lib = lib.display(),
            socket = dir.path().join("dcsposed.sock").display(),
            journal = dir.path().join("state/journal.bin").display(),
            bank = bank.display(),
            keys = part_keys(bbox),
        );
        let config_path = dir.path().join("dcsposed.toml");
        std::fs::write(&config_path, text).unwrap();
        let loaded = dcspose_config::load(Some(&config_path)).unwrap();
        loaded
            .validate(dcspose_config::CheckOptions { check_files: true })
            .unwrap();
        Some(Fixture {
            dir,
            truth,
            bbox,
            config_path,
            config: loaded.config,
        })
    }

    /// The daemon settings of the config, with short result pulses.
    pub fn settings(&self) -> Settings {
        fast_settings(&self.config)
    }

    /// The recording, replayed as fast as asked, looping.
    pub fn replay(&self) -> dcspose_hal::camera::replay::ReplayCamera {
        use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
        let settings = ReplaySettings {
            rate_hz: None,
            looping: true,
            fault: None,
        };
        ReplayCamera::open(&self.dir.path().join("scene"), settings).unwrap()
    }

    /// Asserts that `result` is an `ok` pose within 3 degrees and 10 mm of the truth.
    pub fn assert_truth(&self, result: &Value, what: &str) {
        assert_eq!(result["status"], "ok", "{what}: {result}");
        let est = pose_of(result);
        let rot = rotation_angle_deg(&est.r, &self.truth.r);
        let dt = (est.t - self.truth.t).length();
        assert!(
            rot < 3.0 && dt < 10.0,
            "{what}: rotation off {rot} deg, translation off {dt} mm: {result}"
        );
    }
}

/// A result's pose (`pose.R` row-major, `pose.t` mm).
pub fn pose_of(result: &Value) -> Pose {
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap_or_else(|| panic!("no pose in {result}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let r = floats(&result["pose"]["R"]);
    let t = floats(&result["pose"]["t"]);
    Pose::from_bop(&r.try_into().unwrap(), &t.try_into().unwrap())
}

/// A camera the test lets through: each grab waits for a permit from its [`GateHandle`]
/// (or for the gate to be opened), so a trigger can be held in capture deterministically.
pub struct Gated<S> {
    inner: S,
    gate: Arc<(Mutex<Option<usize>>, Condvar)>,
}

/// Opens a [`Gated`] camera's gate.
#[derive(Clone)]
pub struct GateHandle(Arc<(Mutex<Option<usize>>, Condvar)>);

impl<S> Gated<S> {
    /// `inner` behind a closed gate.
    pub fn new(inner: S) -> (Gated<S>, GateHandle) {
        let gate = Arc::new((Mutex::new(Some(0)), Condvar::new()));
        let handle = GateHandle(gate.clone());
        (Gated { inner, gate }, handle)
    }
}

impl GateHandle {
    /// Lets every grab through from now on.
    pub fn open(&self) {
        *self.0 .0.lock().unwrap() = None;
        self.0 .1.notify_all();
    }
}

/// A [`Gated`] camera's error: the gate stayed shut for [`HANG`], or the camera's own.
#[derive(Debug)]
pub enum GateError<E> {
    /// Nobody let the grab through.
    Shut,
    /// The camera behind the gate failed.
    Camera(E),
}

impl<E: std::fmt::Display> std::fmt::Display for GateError<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GateError::Shut => f.write_str("gated camera: the gate stayed shut"),
            GateError::Camera(e) => e.fmt(f),
        }
    }
}

impl<E: std::error::Error> std::error::Error for GateError<E> {}

impl<E: camera::Error> camera::Error for GateError<E> {
    fn kind(&self) -> camera::ErrorKind {
        match self {
            GateError::Shut => camera::ErrorKind::Timeout,
            GateError::Camera(e) => e.kind(),
        }
    }
}

impl<S: Camera> camera::ErrorType for Gated<S> {
    type Error = GateError<S::Error>;
}

impl<S: Camera> Camera for Gated<S> {
    fn format(&self) -> FrameFormat {
        self.inner.format()
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), Self::Error> {
        let (lock, cv) = &*self.gate;
        let permits = lock.lock().unwrap();
        let (mut permits, timeout) = cv
            .wait_timeout_while(permits, HANG, |p| *p == Some(0))
            .unwrap();
        if timeout.timed_out() {
            return Err(GateError::Shut);
        }
        if let Some(n) = permits.as_mut() {
            *n -= 1;
        }
        drop(permits);
        self.inner.grab_into(frame).map_err(GateError::Camera)
    }
}

/// The daemon core running the real engine, and the handle of its simulated GPIO.
pub struct Harness {
    /// The running daemon.
    pub running: Running,
    /// Drives the trigger input and reads the output lines.
    pub gpio: SimHandle<MonotonicClock>,
    /// The socket path.
    pub socket: PathBuf,
}

impl Harness {
    /// Which of ok / ng went active in the GPIO log since entry `from`, and its length.
    pub fn lines_since(&self, from: usize) -> (bool, bool, usize) {
        let log = self.gpio.log();
        let on = |s| log[from..].iter().any(|t| t.signal == s && t.active);
        (
            on(dcspose_hal::Signal::Ok),
            on(dcspose_hal::Signal::Ng),
            log.len(),
        )
    }
}

/// The daemon settings of `cfg` with 1 ms result pulses (a test's triggers follow each
/// other at once).
pub fn fast_settings(cfg: &dcspose_config::Config) -> Settings {
    let mut s = Settings::from_config(cfg);
    s.pipeline.pulse = dcspose_daemon::settings::ResultPulse::both(Duration::from_millis(1));
    s
}

/// Starts the daemon core on `camera` with the engine of `cfg` and hal's simulated GPIO.
pub async fn start<S: Camera + Send + 'static>(
    settings: &Settings,
    camera: S,
    cfg: &dcspose_config::Config,
) -> Harness {
    let (trig, outs, gpio) = SimGpio::open(MonotonicClock, SimSettings::default());
    let factory_cfg = cfg.clone();
    let hw = Hardware {
        camera,
        factory: Box::new(move || Ok(Box::new(EngineEstimator::load(&factory_cfg)?) as _)),
        lines: outs,
        trigger: trig,
        clock: MonotonicClock,
    };
    let running = daemon::start(settings, hw, Watchdog::disabled())
        .await
        .expect("the daemon starts");
    Harness {
        running,
        gpio,
        socket: settings.socket.path.clone(),
    }
}

/// A line-oriented async client of the PLC socket (the daemon core runs on the test's own
/// runtime, so a blocking client would stall it): requests are `dcspose-protocol`
/// [`Request`](dcspose_protocol::Request) lines, and every line read is checked to be a
/// protocol v1 [`Message`](dcspose_protocol::Message) before it is returned as JSON.
pub struct Client {
    reader: BufReader<OwnedReadHalf>,
    writer: OwnedWriteHalf,
}

impl Client {
    /// Connects to `path`.
    pub async fn connect(path: &Path) -> Client {
        let (r, w) = UnixStream::connect(path)
            .await
            .unwrap_or_else(|e| panic!("connect {}: {e}", path.display()))
            .into_split();
        Client {
            reader: BufReader::new(r),
            writer: w,
        }
    }

    /// Connects and subscribes.
    pub async fn subscriber(path: &Path) -> Client {
        let mut c = Client::connect(path).await;
        c.send_cmd("sub".into(), dcspose_protocol::Command::Subscribe)
            .await;
        let r = c.recv().await;
        assert_eq!(r["subscribed"], true, "{r}");
        c
    }

    /// Writes raw bytes.
    pub async fn send_raw(&mut self, bytes: &[u8]) {
        self.writer.write_all(bytes).await.expect("write");
    }

    /// Writes one line.
    pub async fn send(&mut self, line: &str) {
        self.send_raw(format!("{line}\n").as_bytes()).await;
    }

    /// Writes one typed request.
    pub async fn send_cmd(&mut self, id: Value, cmd: dcspose_protocol::Command) {
        let line = dcspose_protocol::Request { id, cmd }.to_line();
        self.send_raw(&line).await;
    }

    /// The next line as JSON.
    pub async fn recv(&mut self) -> Value {
        let mut s = String::new();
        let n = tokio::time::timeout(HANG, self.reader.read_line(&mut s))
            .await
            .expect("a line in time")
            .expect("read");
        assert!(n > 0, "the daemon closed the connection");
        if let Err(e) = dcspose_protocol::Message::decode(s.as_bytes()) {
            panic!("the daemon sent a line that is not protocol v1: {e}");
        }
        serde_json::from_str(&s).unwrap_or_else(|e| panic!("{s:?} is not JSON: {e}"))
    }

    /// Sends `line` and returns the next line.
    pub async fn call(&mut self, line: &str) -> Value {
        self.send(line).await;
        self.recv().await
    }

    /// Skips replies until a pushed result event, and returns its result.
    pub async fn next_result(&mut self) -> Value {
        loop {
            let v = self.recv().await;
            if v["event"] == "result" {
                return v["result"].clone();
            }
        }
    }

    /// Sends a socket trigger for the part and returns its pushed result (this client
    /// must be subscribed).
    pub async fn trigger(&mut self, id: u32) -> Value {
        let request = dcspose_protocol::TriggerRequest {
            part: dcspose_protocol::result::part_name(PART),
            ..Default::default()
        };
        let cmd = dcspose_protocol::Command::Trigger {
            request,
            wait: false,
        };
        self.send_cmd(id.into(), cmd).await;
        self.next_result().await
    }
}

/// The `dcsposed` binary of this build: `target/<profile>/dcsposed` beside this test's
/// `deps/` folder. `cargo test --workspace` builds it (the daemon's own tests need it);
/// after `cargo test -p dcspose-tests` alone it may be missing or stale.
pub fn dcsposed_binary() -> PathBuf {
    built_binary("dcsposed")
}

/// A binary of the workspace (`dcsposed`, `dcspose-opcua`, ..): the folder named by
/// `DCSPOSE_BIN_DIR` (e.g. `target/release`, to time release binaries from a debug test
/// build), else `target/<profile>/` beside this test's `deps/` folder.
pub fn built_binary(name: &str) -> PathBuf {
    let dir = match std::env::var_os("DCSPOSE_BIN_DIR") {
        Some(d) => repo_root().join(d),
        None => {
            let exe = std::env::current_exe().expect("current_exe");
            exe.parent()
                .and_then(Path::parent)
                .expect("test binary in target/<profile>/deps")
                .to_path_buf()
        }
    };
    let bin = dir.join(name);
    assert!(
        bin.is_file(),
        "{} is missing: run `cargo build --bins` first (scripts/test.sh does)",
        bin.display()
    );
    bin
}

/// A `dcsposed` process, killed on drop.
pub struct Process {
    child: Child,
    notify: std::os::unix::net::UnixDatagram,
    log: PathBuf,
}

impl Process {
    /// Starts `dcsposed --config config` (stderr to `log`) with a notify socket in `dir`,
    /// and waits for `READY=1`.
    pub fn spawn(config: &Path, dir: &Path, log: &Path) -> Process {
        Process::spawn_args(config, dir, log, &[])
    }

    /// As [`Process::spawn`], with more arguments (e.g. `--fake-estimator`).
    pub fn spawn_args(config: &Path, dir: &Path, log: &Path, args: &[&str]) -> Process {
        let notify_path = dir.join("notify");
        let _ = std::fs::remove_file(&notify_path);
        let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
        notify
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let child = Command::new(dcsposed_binary())
            .arg("--config")
            .arg(config)
            .args(args)
            .env("NOTIFY_SOCKET", &notify_path)
            .env_remove("WATCHDOG_USEC")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .unwrap();
        let mut p = Process {
            child,
            notify,
            log: log.to_path_buf(),
        };
        p.wait_notify("READY=1");
        p
    }

    /// Waits for a notify line `want` (hang guard only); panics with the log.
    pub fn wait_notify(&mut self, want: &str) {
        let deadline = Instant::now() + HANG;
        let mut buf = [0u8; 4096];
        while Instant::now() < deadline {
            if let Ok(Some(st)) = self.child.try_wait() {
                panic!("dcsposed exited ({st}):\n{}", self.log_text());
            }
            if let Ok(n) = self.notify.recv(&mut buf) {
                if String::from_utf8_lossy(&buf[..n])
                    .lines()
                    .any(|l| l == want)
                {
                    return;
                }
            }
        }
        panic!("no {want} from dcsposed:\n{}", self.log_text());
    }

    /// Sends `signal` (`kill -<signal>`, e.g. `"HUP"`) to the process.
    pub fn signal(&self, signal: &str) {
        let ok = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(self.child.id().to_string())
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{signal} {}", self.child.id());
    }

    /// The process's stderr so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// `SIGKILL`, then waits for the process.
    pub fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A blocking protocol client of the socket at `path` (process tests); the hang guard is
/// its read timeout.
pub fn connect_blocking(path: &Path) -> dcspose_protocol::Client {
    dcspose_protocol::Client::connect(path, Some(HANG)).unwrap_or_else(|e| panic!("{e}"))
}

/// Polls `status` on the socket at `path` until the daemon is idle (hang guard only).
pub fn wait_idle_blocking(path: &Path) {
    let deadline = Instant::now() + HANG;
    let mut c = connect_blocking(path);
    while Instant::now() < deadline {
        let st = c.status().unwrap_or_else(|e| panic!("{e}"));
        if st.phase == dcspose_protocol::Phase::Idle {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("dcsposed at {} never went idle", path.display());
}

/// A recording and a daemon config for it (without `[robot]`), for the real estimator (the
/// tiny fixture model through ONNX Runtime) where the library is present, else for the
/// daemon's `--fake-estimator` (identity rotation, the box's centre, on the same
/// recording) where the run skips on purpose (`DCSPOSE_SKIP_ORT=1`); without the library
/// and without that, a failure ([`Fixture`]).
pub struct Setup {
    _tmp: Option<tempfile::TempDir>,
    _fixture: Option<Fixture>,
    /// The folder of the recording, the config, the socket and the log.
    pub dir: PathBuf,
    /// The config's text (without `[robot]`).
    pub text: String,
    /// The config file.
    pub config: PathBuf,
    /// The daemon's socket.
    pub socket: PathBuf,
    /// The part's box in the recording.
    pub bbox: BBox,
    /// Whether the daemon runs `--fake-estimator` (no ONNX Runtime library here).
    pub fake: bool,
}

impl Setup {
    /// The real estimator's fixture where the library is present, else the recording
    /// for `--fake-estimator`; says on stderr which (`test` names the test).
    pub fn new(test: &str) -> Setup {
        if let Some(fx) = Fixture::new("") {
            eprintln!("{test}: the real estimator (tiny fixture model, ONNX Runtime)");
            return Setup {
                dir: fx.dir.path().to_path_buf(),
                text: std::fs::read_to_string(&fx.config_path).unwrap(),
                config: fx.config_path.clone(),
                socket: fx.config.socket.path.clone(),
                bbox: fx.bbox,
                fake: false,
                _tmp: None,
                _fixture: Some(fx),
            };
        }
        eprintln!("{test}: dcsposed --fake-estimator on the recording");
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        let (_, bbox) = record_scene(&dir, &TemplateGrid::new(0, 6).unwrap(), false);
        std::fs::create_dir(dir.join("state")).unwrap();
        let text = format!(
            "[camera]\nbackend = \"replay\"\npath = \"{scene}\"\n\
             [socket]\npath = \"{socket}\"\n[journal]\npath = \"{journal}\"\n\
             [[parts]]\nname = \"{PART}\"\nobj-id = 5\nbank = \"{bank}\"\n",
            scene = dir.join("scene").display(),
            socket = dir.join("dcsposed.sock").display(),
            journal = dir.join("state/journal.bin").display(),
            bank = dir.join("part.bank").display(),
        );
        Setup {
            config: dir.join("dcsposed.toml"),
            socket: dir.join("dcsposed.sock"),
            dir,
            text,
            bbox,
            fake: true,
            _tmp: Some(tmp),
            _fixture: None,
        }
    }

    /// Writes the config with `robot` (TOML) appended and starts the daemon on it.
    pub fn daemon(&self, robot: &str) -> Process {
        std::fs::write(&self.config, format!("{}\n{robot}", self.text)).unwrap();
        let args: &[&str] = if self.fake {
            &["--fake-estimator"]
        } else {
            &[]
        };
        let log = self.dir.join("dcsposed.log");
        let p = Process::spawn_args(&self.config, &self.dir, &log, args);
        wait_idle_blocking(&self.socket);
        p
    }

    /// The socket's result `seq`.
    pub fn get(&self, seq: u32) -> dcspose_protocol::PoseResult {
        tokio::task::block_in_place(|| connect_blocking(&self.socket).get(seq as u64))
            .unwrap()
            .expect("the result is kept")
    }
}
