//! Owns the one validation of a configuration before the daemon uses it: the config
//! crate's checks ([`dcspose_config::Config::check`]) plus every check the start would
//! otherwise fail later with exit 70: part names the results cannot carry (over 32
//! bytes), banks that do not open or are for another object or another model, a bank
//! search the bank's grid cannot run, an acceptance calibration beside a bank that does
//! not read or belongs to another bank, refinement without a mesh, a reference background
//! that does not read as a depth image, an owner or group of the
//! socket that does not exist, a backend this build lacks. `dcsposed --check-config`,
//! the daemon's start and `SIGHUP`, and `dcspose validate -c FILE` all run
//! [`validate`], so a config that passes starts (or fails only on what no file shows,
//! such as a model ONNX Runtime refuses), and one that fails exits 78 (`EX_CONFIG`).

use std::path::Path;

use dcspose_config::{
    BackgroundMethod, CameraBackend, CheckOptions, Config, ConfigError, GpioBackend, Issue, Loaded,
};
use dcspose_engine::bank::{hex, sha256_file, Bank};
use dcspose_engine::estimate::infer_grid;

use crate::result::part_name;

/// Loads `path` (or, without one, the default location) and validates it with
/// [`validate`].
pub fn load_checked(path: Option<&Path>, opts: CheckOptions) -> Result<Loaded, ConfigError> {
    let loaded = dcspose_config::load(path)?;
    validate(&loaded, opts)?;
    Ok(loaded)
}

/// Loads the file at `path` and validates it with [`validate`]: what `--check-config` and
/// `dcspose validate -c FILE` run.
pub fn validate_file(path: &Path, opts: CheckOptions) -> Result<Loaded, ConfigError> {
    load_checked(Some(path), opts)
}

/// Every problem of `loaded`, the config crate's and the daemon's, reported at once with
/// key paths and lines. With `check_files: false` only what the text itself shows is
/// checked (no files, banks, users or groups: a config written for another machine).
pub fn validate(loaded: &Loaded, opts: CheckOptions) -> Result<(), ConfigError> {
    loaded.validate_with(opts, |c| daemon_issues(c, opts))
}

/// The daemon's checks beyond the config crate's.
fn daemon_issues(c: &Config, opts: CheckOptions) -> Vec<Issue> {
    let mut out = Vec::new();
    for (i, p) in c.parts.iter().enumerate() {
        if !p.name.is_empty() && part_name(&p.name).is_none() {
            out.push(Issue::new(
                format!("parts[{i}].name"),
                format!(
                    "`{}` is {} bytes; results carry part names of at most 32 bytes",
                    p.name,
                    p.name.len()
                ),
            ));
        }
        if c.pipeline.refine && p.mesh.is_none() {
            out.push(Issue::new(
                format!("parts[{i}].mesh"),
                "required when pipeline.refine = true (ICP needs the part's mesh)",
            ));
        }
    }
    robot(c, &mut out);
    backends(c, &mut out);
    capture(c, opts, &mut out);
    if opts.check_files {
        reference(c, &mut out);
        banks(c, &mut out);
        socket_ids(c, &mut out);
        socket_folder(c, &mut out);
    }
    out
}

/// `[pipeline.segmentation] reference`: a depth image the start can read (a missing file
/// is the config crate's issue).
fn reference(c: &Config, out: &mut Vec<Issue>) {
    let seg = &c.pipeline.segmentation;
    let Some(path) = seg.reference.as_ref().filter(|p| p.is_file()) else {
        return;
    };
    if seg.background != BackgroundMethod::Reference {
        return;
    }
    if let Err(e) = crate::engine::read_reference(path, seg.reference_depth_scale) {
        out.push(Issue::new("pipeline.segmentation.reference", e));
    }
}

/// The socket's folder: it exists, or the daemon can make it (its parent exists); the
/// start makes the folder, not its parents (`RuntimeDirectory=` makes it under systemd).
fn socket_folder(c: &Config, out: &mut Vec<Issue>) {
    let Some(dir) = c.socket.path.parent().filter(|d| !d.as_os_str().is_empty()) else {
        return;
    };
    if dir.exists() {
        if !dir.is_dir() {
            out.push(Issue::new(
                "socket.path",
                format!("{} exists and is not a folder", dir.display()),
            ));
        }
    } else if let Some(parent) = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty() && !p.is_dir())
    {
        out.push(Issue::new(
            "socket.path",
            format!(
                "folder {} does not exist (the daemon creates {}, not its parents)",
                parent.display(),
                dir.display()
            ),
        ));
    }
}

/// `[capture]`: the limits' ranges; when enabled, a `dir` the daemon can create.
fn capture(c: &Config, opts: CheckOptions, out: &mut Vec<Issue>) {
    let k = &c.capture;
    let mut range = |key: &str, v: u64, lo: u64, hi: u64| {
        if !(lo..=hi).contains(&v) {
            out.push(Issue::new(key, format!("{v} is out of range {lo}..={hi}")));
        }
    };
    range("capture.max-count", k.max_count as u64, 1, 1_000_000);
    range("capture.max-bytes", k.max_bytes, 1 << 20, 1 << 50);
    range("capture.every-ok", k.every_ok as u64, 0, 1_000_000);
    if !k.enabled {
        return;
    }
    if k.dir.as_os_str().is_empty() {
        out.push(Issue::new("capture.dir", "must name a folder"));
        return;
    }
    if !opts.check_files {
        return;
    }
    if k.dir.exists() {
        if !k.dir.is_dir() {
            out.push(Issue::new(
                "capture.dir",
                format!("{} exists and is not a folder", k.dir.display()),
            ));
        }
    } else if let Some(parent) = k.dir.parent().filter(|p| !p.is_dir()) {
        out.push(Issue::new(
            "capture.dir",
            format!(
                "folder {} does not exist (the daemon creates {}, not its parents)",
                parent.display(),
                k.dir.display()
            ),
        ));
    }
}

/// A `[robot]` section the config crate finds sound but the cell cannot be built from
/// (symmetry generators whose products exceed the set's limit).
fn robot(c: &Config, out: &mut Vec<Issue>) {
    let Some(r) = &c.robot else { return };
    let names: Vec<&str> = c.parts.iter().map(|p| p.name.as_str()).collect();
    if !r.check(&names).is_empty() {
        return; // the config crate reports those
    }
    if let Err(e) = dcspose_robot::Cell::from_config(r) {
        use dcspose_robot::RobotError as E;
        let key = match e {
            E::BadSymmetry(_) | E::TooManySymmetries { .. } => "robot.symmetries",
            E::BadGrasp(_) => "robot.grasps",
            _ => "robot.transform",
        };
        out.push(Issue::new(key, e.to_string()));
    }
}

/// Backends this build was compiled without.
fn backends(c: &Config, out: &mut Vec<Issue>) {
    let missing =
        |feature: &str| format!("this dcsposed was built without the `{feature}` feature");
    if c.gpio.backend == GpioBackend::Cdev && !cfg!(feature = "gpio-cdev") {
        out.push(Issue::new("gpio.backend", missing("gpio-cdev")));
    }
    match c.camera.backend {
        CameraBackend::Openni2 if !cfg!(feature = "openni2") => {
            out.push(Issue::new("camera.backend", missing("openni2")));
        }
        CameraBackend::V4l if !cfg!(feature = "v4l") => {
            out.push(Issue::new("camera.backend", missing("v4l")));
        }
        _ => {}
    }
}

/// Each part's bank: it opens and validates, it was built with the configured model, it
/// is for the configured object, and the configured search can run on its grid.
fn banks(c: &Config, out: &mut Vec<Issue>) {
    // A missing model file is the config crate's issue already.
    let model_sha = sha256_file(&c.model.path).ok();
    for (i, p) in c.parts.iter().enumerate() {
        if !p.bank.is_file() {
            continue; // the config crate reports it
        }
        let bank = match Bank::open(&p.bank, None) {
            Ok(b) => b,
            Err(e) => {
                out.push(Issue::new(format!("parts[{i}].bank"), error_chain(&e)));
                continue;
            }
        };
        let info = bank.info();
        if info.object_id != p.obj_id {
            out.push(Issue::new(
                format!("parts[{i}].obj-id"),
                format!(
                    "{} does not match the bank {}, which is for object {}",
                    p.obj_id,
                    p.bank.display(),
                    info.object_id
                ),
            ));
        }
        if let Some(sha) = model_sha {
            if sha != info.extractor_sha256 {
                out.push(Issue::new(
                    format!("parts[{i}].bank"),
                    format!(
                        "{} was built with the extractor of sha256 {}, but model.path {} has \
                         sha256 {}; rebuild the bank with this model",
                        p.bank.display(),
                        hex(&info.extractor_sha256),
                        c.model.path.display(),
                        hex(&sha)
                    ),
                ));
            }
        }
        if let Err(e) = crate::engine::search_for(c, &p.name, infer_grid(&bank), bank.len()) {
            out.push(Issue::new("pipeline.search", format!("{e:#}")));
        }
        // The acceptance calibration beside the bank, when there is one, must read and
        // belong to this bank (docs/calibration.md).
        let cal = dcspose_engine::calibration::path_beside(&p.bank);
        if cal.exists() {
            let read = dcspose_engine::calibration::Calibration::read(&cal)
                .and_then(|k| k.check_bank(&cal, &bank));
            if let Err(e) = read {
                out.push(Issue::new(format!("parts[{i}].bank"), error_chain(&e)));
            }
        }
    }
}

/// The socket's owner and group exist on this machine.
fn socket_ids(c: &Config, out: &mut Vec<Issue>) {
    for (key, what, name) in [
        ("socket.owner", "user", &c.socket.owner),
        ("socket.group", "group", &c.socket.group),
    ] {
        if let Some(n) = name.as_deref().filter(|n| !n.trim().is_empty()) {
            if crate::server::resolve_id(what, n).is_none() {
                out.push(Issue::new(
                    key,
                    format!("no {what} `{n}` on this machine (system user and group database)"),
                ));
            }
        }
    }
}

/// An error and its sources, `: `-joined.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(cause) = src {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        src = cause.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parsed(text: &str) -> Loaded {
        Loaded {
            config: dcspose_config::parse_str(text, Path::new("t.toml")).unwrap(),
            origin: dcspose_config::Origin::File("t.toml".into()),
            source: Some(text.into()),
            warnings: Vec::new(),
        }
    }

    fn issues(text: &str, files: bool) -> Vec<Issue> {
        let loaded = parsed(text);
        match validate(&loaded, CheckOptions { check_files: files }) {
            Ok(()) => Vec::new(),
            Err(e) => e.issues().to_vec(),
        }
    }

    #[test]
    fn long_names_missing_meshes_and_unbuilt_backends_are_issues_with_lines() {
        let long = "x".repeat(33);
        let text = format!(
            "[camera]\npath = \".\"\n[gpio]\nbackend = \"cdev\"\n[pipeline]\nrefine = true\n\
             [[parts]]\nname = \"{long}\"\nobj-id = 1\nbank = \"b.bank\"\n"
        );
        let got = issues(&text, false);
        let find = |k: &str| got.iter().find(|i| i.key == k);
        let name = find("parts[0].name").expect("long name");
        assert!(name.message.contains("33 bytes"), "{name:?}");
        assert_eq!(name.line, Some(8));
        assert!(find("parts[0].mesh").is_some(), "{got:?}");
        assert_eq!(
            find("gpio.backend").is_some(),
            !cfg!(feature = "gpio-cdev"),
            "{got:?}"
        );
        // 32 bytes is fine.
        let ok = text.replace(&long, &"x".repeat(32));
        assert!(issues(&ok, false).iter().all(|i| i.key != "parts[0].name"));
    }

    #[test]
    fn robot_sections_are_checked_with_the_rest_and_name_their_keys() {
        let base =
            "[camera]\npath = \".\"\n[[parts]]\nname = \"a\"\nobj-id = 1\nbank = \"b.bank\"\n";
        let good = format!(
            "{base}[robot]\nmode = \"eye-in-hand\"\ntransform = {{ position = [0, 0, 50], \
             orientation = [0, 0, 0] }}\n[[robot.grasps]]\npart = \"a\"\nposition = [0, 0, 5]\n\
             approach = [0, 0, -1]\n"
        );
        assert!(
            issues(&good, false).is_empty(),
            "{:?}",
            issues(&good, false)
        );
        // The config crate's checks: a wrong count of numbers, a grasp of another part.
        let bad = good
            .replace("orientation = [0, 0, 0]", "orientation = [0, 0]")
            .replace("part = \"a\"\nposition", "part = \"zz\"\nposition");
        let got = issues(&bad, false);
        let keys: Vec<&str> = got.iter().map(|i| i.key.as_str()).collect();
        assert!(keys.contains(&"robot.transform.orientation"), "{got:?}");
        assert!(keys.contains(&"robot.grasps[0].part"), "{got:?}");
        assert_eq!(
            got.iter()
                .find(|i| i.key == "robot.transform.orientation")
                .unwrap()
                .line,
            Some(9)
        );
        // The daemon's: symmetries whose products exceed the set's limit (360 x 360).
        let huge = format!(
            "{good}[[robot.symmetries]]\npart = \"a\"\naxis = [0, 0, 1]\nfold = 0\n\
             [[robot.symmetries]]\npart = \"a\"\naxis = [1, 0, 0]\nfold = 0\n"
        );
        let got = issues(&huge, false);
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].key, "robot.symmetries");
        assert!(got[0].message.contains("4096"), "{got:?}");
    }

    /// Issue 19 (8): a socket path in a missing folder passed `--check-config` and failed
    /// the start with 70.
    #[test]
    fn a_socket_in_a_folder_the_daemon_cannot_make_is_an_issue() {
        let dir = tempfile::tempdir().unwrap();
        let text = |p: &Path| {
            format!(
                "[camera]\npath = \".\"\n[socket]\npath = \"{}\"\n[[parts]]\nname = \"a\"\n\
                 obj-id = 1\nbank = \"b.bank\"\n",
                p.display()
            )
        };
        let deep = dir.path().join("no").join("such").join("s.sock");
        let got = issues(&text(&deep), true);
        let i = got
            .iter()
            .find(|i| i.key == "socket.path")
            .expect("an issue");
        assert!(i.message.contains("does not exist"), "{i:?}");
        assert_eq!(i.line, Some(4));
        // One missing level is made at the start; without file checks nothing is said.
        let one = dir.path().join("run").join("s.sock");
        assert!(issues(&text(&one), true)
            .iter()
            .all(|i| i.key != "socket.path"));
        assert!(issues(&text(&deep), false)
            .iter()
            .all(|i| i.key != "socket.path"));
    }

    #[test]
    fn unknown_socket_owner_and_group_are_issues_only_with_system_checks() {
        let text = "[camera]\npath = \".\"\n[socket]\nowner = \"no-such-user-xyz\"\n\
                    group = \"no-such-group-xyz\"\n[[parts]]\nname = \"a\"\nobj-id = 1\n\
                    bank = \"b.bank\"\n";
        let with = issues(text, true);
        let owner = with.iter().find(|i| i.key == "socket.owner").unwrap();
        assert!(owner.message.contains("no-such-user-xyz"), "{owner:?}");
        assert_eq!(owner.line, Some(4));
        assert!(with.iter().any(|i| i.key == "socket.group"));
        let without = issues(text, false);
        assert!(without.iter().all(|i| !i.key.starts_with("socket.")));
        let root = text
            .replace("no-such-user-xyz", "root")
            .replace("no-such-group-xyz", "0");
        assert!(issues(&root, true)
            .iter()
            .all(|i| !i.key.starts_with("socket.")));
    }
}
