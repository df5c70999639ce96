//! The config as the daemon binary sees it: every problem a config shows is caught by
//! `--check-config` and by the start alike, both with exit 78 (`EX_CONFIG`, which systemd
//! does not restart-loop on), through the one validation (`dcspose_daemon::check`); and
//! the `[logging]` keys do what docs/config.md says.
//!
//! Fixtures are written per test: a one-template bank (`BankBuilder`, a 2x2 grid of 2
//! channels), a stand-in model file (only its SHA-256 is checked before the model loads),
//! an empty recording.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dcspose_engine::bank::{
    sha256_file, BankBuilder, BankInfo, DepthVariant, Preprocessing, TemplatePose,
};

const BIN: &str = env!("CARGO_BIN_EXE_dcsposed");

/// A folder with `m.onnx`, `scene/` (an empty recording), `a.bank` (object `bank_obj`,
/// built for `m.onnx`) and `state/`.
struct Fixture {
    dir: tempfile::TempDir,
}

impl Fixture {
    fn new(bank_obj: u32) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir(d.join("scene")).unwrap();
        std::fs::write(d.join("scene/scene_camera.json"), b"{}").unwrap();
        std::fs::create_dir(d.join("state")).unwrap();
        std::fs::write(d.join("m.onnx"), b"a stand-in model").unwrap();
        write_bank(
            &d.join("a.bank"),
            bank_obj,
            sha256_file(&d.join("m.onnx")).unwrap(),
        );
        Self { dir }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// A config naming the fixture's files, with `part` keys and `extra` sections.
    fn config(&self, part: &str, extra: &str) -> PathBuf {
        let d = self.dir.path().display();
        let text = format!(
            "[camera]\npath = \"{d}/scene\"\n[model]\npath = \"{d}/m.onnx\"\n\
             [journal]\npath = \"{d}/state/j.bin\"\n{extra}\n\
             [[parts]]\nbank = \"{d}/a.bank\"\n{part}\n"
        );
        let p = self.path("dcsposed.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    /// `dcsposed --check-config FILE`.
    fn check(&self, config: &Path) -> Output {
        Command::new(BIN)
            .arg("--check-config")
            .arg(config)
            .output()
            .unwrap()
    }

    /// `dcsposed -c FILE` (the real engine; it stops at the first problem).
    fn start(&self, config: &Path) -> Output {
        Command::new(BIN)
            .arg("-c")
            .arg(config)
            .arg("--socket")
            .arg(self.path("d.sock"))
            .env_remove("JOURNAL_STREAM")
            .env_remove("DCSPOSE_LOG")
            .output()
            .unwrap()
    }
}

fn write_bank(path: &Path, obj: u32, sha: [u8; 32]) {
    let info = BankInfo {
        object_id: obj,
        extractor_sha256: sha,
        grid: 2,
        channels: 2,
        preprocessing: Preprocessing {
            variant: DepthVariant::Masked,
            crop_size: 224,
            depth_range: [1.0, 255.0],
            rgb_mean: [0.0; 3],
            rgb_std: [1.0; 3],
        },
        template_camera: [570.0, 570.0, 320.0, 240.0],
    };
    let mut b = BankBuilder::new(info);
    let pose = TemplatePose {
        index: 0,
        view_id: 0,
        inplane_id: 0,
        distance: 400.0,
        rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        surface_depth: 390.0,
    };
    b.push(pose, [10.0, 10.0, 50.0, 50.0], &[0b1111], &[1.0; 8])
        .unwrap();
    b.write(path).unwrap();
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Both the check and the start refuse `config` with 78, naming `key` and `what`.
fn refused_by_both(f: &Fixture, config: &Path, key: &str, what: &str) {
    for (how, out) in [
        ("--check-config", f.check(config)),
        ("start", f.start(config)),
    ] {
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(78), "{how}: {err}");
        assert!(err.contains(key) && err.contains(what), "{how}: {err}");
    }
}

/// Issue 10, defect 8: a part name over 32 bytes passed `--check-config` and exited 70.
#[test]
fn a_part_name_over_32_bytes_is_a_config_error() {
    let f = Fixture::new(1);
    let long = "n".repeat(33);
    let c = f.config(&format!("name = \"{long}\"\nobj-id = 1"), "");
    refused_by_both(&f, &c, "parts[0].name", "33 bytes");
}

/// Issue 11: detect mode renders every part's mesh, so a part without one is refused
/// (78, naming the part) by the check and the start; so is a detect key out of range.
#[test]
fn detect_mode_needs_every_parts_mesh_and_its_keys_in_range() {
    let f = Fixture::new(1);
    let detect = "[pipeline]\nlocate = \"detect\"";
    let c = f.config("name = \"bracket\"\nobj-id = 1", detect);
    refused_by_both(&f, &c, "parts[0].mesh", "part `bracket`");
    let c = f.config(
        "name = \"bracket\"\nobj-id = 1",
        "[pipeline]\nmax-instances = 9",
    );
    refused_by_both(&f, &c, "pipeline.max-instances", "9");
}

/// Issue 18: a taught background is a depth PNG the start can read, required with
/// `background = "reference"`; each mistake is refused by the check and the start (78),
/// naming the key.
#[test]
fn a_reference_background_must_be_given_readable_and_asked_for() {
    let f = Fixture::new(1);
    let part = "name = \"a\"\nobj-id = 1";
    let seg = |keys: &str| format!("[pipeline.segmentation]\n{keys}");
    let c = f.config(part, &seg("background = \"reference\""));
    refused_by_both(&f, &c, "pipeline.segmentation.reference", "required");
    std::fs::write(f.path("empty.png"), b"not a png").unwrap();
    let keys = format!(
        "background = \"reference\"\nreference = \"{}\"",
        f.path("empty.png").display()
    );
    let c = f.config(part, &seg(&keys));
    refused_by_both(&f, &c, "pipeline.segmentation.reference", "empty.png");
    let mut blank = dcspose_vision::image::DepthImage::new(64, 48);
    blank.data[0] = 800.0;
    dcspose_bop::images::write_depth(&f.path("empty.png"), &blank, 1.0).unwrap();
    refused_by_both(
        &f,
        &c,
        "pipeline.segmentation.reference",
        "only 1 of 3072 pixels",
    );
}

/// Issue 10, defect 8: an obj-id that does not match its bank exited 70.
#[test]
fn an_obj_id_that_does_not_match_the_bank_is_a_config_error() {
    let f = Fixture::new(2);
    let c = f.config("name = \"a\"\nobj-id = 1", "");
    refused_by_both(&f, &c, "parts[0].obj-id", "which is for object 2");
}

/// Issue 10, defect 8: an unknown socket owner or group exited 70 (at bind).
#[test]
fn an_unknown_socket_owner_or_group_is_a_config_error() {
    let f = Fixture::new(1);
    let part = "name = \"a\"\nobj-id = 1";
    let c = f.config(part, "[socket]\ngroup = \"no-such-group-dcspose\"");
    refused_by_both(&f, &c, "socket.group", "no-such-group-dcspose");
    let c = f.config(part, "[socket]\nowner = \"no-such-user-dcspose\"");
    refused_by_both(&f, &c, "socket.owner", "no-such-user-dcspose");
}

/// A bank built with another model, a file that is no bank, a coarse-to-fine search on
/// a bank without a grid, refinement without a mesh: each failed at start with 70.
#[test]
fn banks_the_start_would_refuse_are_config_errors() {
    let f = Fixture::new(1);
    let part = "name = \"a\"\nobj-id = 1";
    write_bank(&f.path("a.bank"), 1, [7; 32]);
    let c = f.config(part, "");
    refused_by_both(&f, &c, "parts[0].bank", "rebuild the bank with this model");
    std::fs::write(f.path("a.bank"), b"not a bank").unwrap();
    refused_by_both(&f, &c, "parts[0].bank", "not a dcspose template bank");
    let f = Fixture::new(1);
    let c = f.config(part, "[pipeline]\nsearch = \"coarse-to-fine\"");
    refused_by_both(&f, &c, "pipeline.search", "needs a bank on a grid");
    let c = f.config(part, "[pipeline]\nrefine = true");
    refused_by_both(&f, &c, "parts[0].mesh", "pipeline.refine");
}

/// A config that passes the check gets past the start's validation: here it stops at the
/// empty recording, still with 78 and naming it. Unknown keys are 78 for both.
#[test]
fn a_valid_config_passes_and_syntax_errors_are_config_errors() {
    let f = Fixture::new(1);
    let c = f.config("name = \"a\"\nobj-id = 1", "");
    let out = f.check(&c);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = f.start(&c);
    assert_eq!(out.status.code(), Some(78), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("scene_camera.json lists no images"),
        "{}",
        stderr(&out)
    );

    let out = f.check(Path::new("/etc/dcspose/none.toml"));
    assert_eq!(out.status.code(), Some(78));
    assert!(stderr(&out).contains("none.toml"));
    let bad = f.path("bad.toml");
    std::fs::write(&bad, "[socket]\nmax-clients = 4\nmax-clientz = 5\n").unwrap();
    refused_by_both(&f, &bad, "bad.toml", "max-clientz");
}

/// `[logging] level`, `[logging] timestamps` and `DCSPOSE_LOG` (docs/config.md). The
/// config is world-writable (a WARN line) and names no parts (an ERROR, exit 78).
#[test]
fn logging_level_timestamps_and_the_environment_override() {
    use std::os::unix::fs::PermissionsExt;
    let f = Fixture::new(1);
    let run = |logging: &str, env: Option<&str>| {
        let c = f.path("log.toml");
        std::fs::write(&c, format!("[logging]\n{logging}\n")).unwrap();
        std::fs::set_permissions(&c, std::fs::Permissions::from_mode(0o666)).unwrap();
        let mut cmd = Command::new(BIN);
        cmd.arg("-c").arg(&c).env_remove("JOURNAL_STREAM");
        match env {
            Some(v) => cmd.env("DCSPOSE_LOG", v),
            None => cmd.env_remove("DCSPOSE_LOG"),
        };
        let out = cmd.output().unwrap();
        assert_eq!(out.status.code(), Some(78), "{}", stderr(&out));
        let err = stderr(&out);
        let warn = err
            .lines()
            .find(|l| l.contains("WARN") && l.contains("world-writable"))
            .map(str::to_owned);
        (warn, err)
    };
    let (warn, err) = run("level = \"warn\"\ntimestamps = false", None);
    let warn = warn.unwrap_or_else(|| panic!("no WARN line: {err}"));
    assert!(warn.trim_start().starts_with("WARN"), "{warn}");
    let (warn, err) = run("level = \"warn\"\ntimestamps = true", None);
    let warn = warn.unwrap_or_else(|| panic!("no WARN line: {err}"));
    assert!(
        warn.starts_with(|c: char| c.is_ascii_digit()),
        "a timestamp: {warn}"
    );
    let (warn, err) = run("level = \"error\"", None);
    assert!(warn.is_none(), "level error logs no WARN: {err}");
    assert!(err.contains("ERROR"), "{err}");
    let (warn, err) = run("level = \"error\"", Some("warn"));
    assert!(warn.is_some(), "DCSPOSE_LOG overrides the level: {err}");
    let (warn, err) = run("level = \"warn\"", Some("error"));
    assert!(warn.is_none(), "DCSPOSE_LOG overrides the level: {err}");
}

/// `[capture]` (docs/captures.md): limits out of range, a `dir` that is a file, a `dir`
/// whose parent does not exist are config errors (78) for the check and the start; a
/// `dir` that does not exist yet under an existing folder is fine (the daemon makes it).
#[test]
fn capture_limits_and_dir_are_checked() {
    let f = Fixture::new(1);
    let part = "name = \"a\"\nobj-id = 1";
    let d = f.dir.path().display().to_string();
    let c = f.config(part, "[capture]\nmax-count = 0");
    refused_by_both(&f, &c, "capture.max-count", "out of range");
    let c = f.config(part, "[capture]\nmax-bytes = 1000");
    refused_by_both(&f, &c, "capture.max-bytes", "out of range");
    std::fs::write(f.path("afile"), b"x").unwrap();
    let c = f.config(
        part,
        &format!("[capture]\nenabled = true\ndir = \"{d}/afile\""),
    );
    refused_by_both(&f, &c, "capture.dir", "is not a folder");
    let c = f.config(
        part,
        &format!("[capture]\nenabled = true\ndir = \"{d}/no/caps\""),
    );
    refused_by_both(&f, &c, "capture.dir", "does not exist");
    let c = f.config(
        part,
        &format!("[capture]\nenabled = true\ndir = \"{d}/caps\"\nevery-ok = 10"),
    );
    let out = f.check(&c);
    assert!(out.status.success(), "{}", stderr(&out));
}

/// The acceptance calibration beside a bank (docs/calibration.md): one of this bank
/// passes; one of a rebuilt bank, another part's or a corrupt file is refused by both,
/// naming the bank's key and the file; `accept-score` takes `"calibrated"` or a number.
#[test]
fn a_calibration_beside_the_bank_must_belong_to_it() {
    use dcspose_engine::bank::Bank;
    use dcspose_engine::calibration::{path_beside, Calibration, Evidence, FORMAT};
    let f = Fixture::new(1);
    let part = "name = \"a\"\nobj-id = 1";
    let bank = Bank::open(&f.path("a.bank"), None).unwrap();
    let cal = path_beside(&f.path("a.bank"));
    let mut c = Calibration {
        format: FORMAT,
        obj_id: 1,
        bank_fingerprint: bank.fingerprint(),
        threshold: 0.6,
        target_precision: 0.995,
        ppf_max_points: None,
        evidence: Evidence {
            images: 1,
            positives: 1,
            negatives: 0,
            positives_accepted: 1,
            negatives_accepted: 0,
            highest_negative: 0.0,
            seed: 1,
            rule: "test".into(),
            highest_negative_at: None,
            ppf_cap: None,
        },
    };
    c.write(&cal).unwrap();
    for accept in [
        "",
        "[pipeline]\naccept-score = \"calibrated\"",
        "[pipeline]\naccept-score = 0.8",
    ] {
        let out = f.check(&f.config(part, accept));
        assert!(out.status.success(), "{accept}: {}", stderr(&out));
    }
    let typo = f.config(part, "[pipeline]\naccept-score = \"calibrate\"");
    refused_by_both(&f, &typo, "accept-score", "\"calibrated\" or a number");
    let high = f.config(part, "[pipeline]\naccept-score = 1.5");
    refused_by_both(&f, &high, "pipeline.accept-score", "out of range");

    let config = f.config(part, "");
    c.bank_fingerprint = "00".repeat(32);
    c.write(&cal).unwrap();
    refused_by_both(
        &f,
        &config,
        "parts[0].bank",
        "the bank was rebuilt after calibration",
    );
    c.bank_fingerprint = bank.fingerprint();
    c.obj_id = 2;
    c.write(&cal).unwrap();
    refused_by_both(&f, &config, "parts[0].bank", "it calibrates part 2");
    std::fs::write(&cal, "format = 1\nthreshold = \"high\"\n").unwrap();
    refused_by_both(&f, &config, "parts[0].bank", "a.accept.toml");
}
