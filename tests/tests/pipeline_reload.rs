//! Every `[pipeline]` key follows `SIGHUP` (docs/daemon.md "Signals and systemd"): the
//! `dcsposed` binary with the real estimator (the tiny fixture model through ONNX
//! Runtime) in detect mode, then, key by key, the config file rewritten with that one key
//! changed and `SIGHUP`. After each reload the new value is in force: the estimator's
//! keys in `status`'s estimator line (built from what the engine got), the controller's
//! keys (`trigger-while-busy`, `queue-depth`, `min-score`) in its "`[pipeline]` in force"
//! log line; neither said so before. The table must name every key of
//! `PipelineConfig` (a new key without a row fails the test).

use std::collections::BTreeSet;

use dcspose_config::PipelineConfig;
use dcspose_tests::{connect_blocking, Fixture, Process};

/// The base `[pipeline]`: detect mode ranking highest in the camera frame, a queue.
const BASE: &[(&str, &str)] = &[
    ("trigger-while-busy", "\"queue\""),
    ("queue-depth", "1"),
    ("min-score", "0.5"),
    ("locate", "\"detect\""),
    ("accept-score", "0.7"),
    ("max-instances", "8"),
    ("top-k", "20"),
    ("hypotheses", "[\"templates\", \"ppf\"]"),
    ("rank", "\"highest\""),
    ("rank-direction", "[0.0, 0.0, -1.0]"),
    ("rank-frame", "\"camera\""),
    ("support-check", "true"),
    ("ppf-max-points", "0"),
    ("ppf-rounds", "2"),
    ("refine", "false"),
    ("search", "\"auto\""),
    ("k-coarse", "8"),
    ("screen-n", "512"),
    ("segmentation.method", "\"depth\""),
    ("segmentation.max-depth-mm", "1500.0"),
    ("segmentation.min-area-px", "200"),
    ("segmentation.table-margin-mm", "5.0"),
    ("segmentation.fine-edge-mm", "0.0"),
    ("segmentation.background", "\"plane\""),
    ("segmentation.reference", "\"scene/depth/000000.png\""),
    ("segmentation.reference-depth-scale", "0.1"),
];

/// Where a key's value shows once it is in force.
#[derive(Clone, Copy)]
enum Shows {
    /// In `status`'s estimator line.
    Status,
    /// In the daemon's log (the controller's "[pipeline] in force" line).
    Log,
}

/// Each key, its new value, where it shows and the text it shows.
const ROWS: &[(&str, &str, Shows, &str)] = &[
    (
        "trigger-while-busy",
        "\"reject\"",
        Shows::Log,
        "in force: trigger-while-busy reject",
    ),
    ("queue-depth", "3", Shows::Log, "queue-depth 3"),
    ("min-score", "0.25", Shows::Log, "min-score 0.25"),
    ("locate", "\"segment\"", Shows::Status, ", segment ("),
    ("accept-score", "0.55", Shows::Status, "accept 0.55"),
    ("max-instances", "2", Shows::Status, "max 2 instances"),
    ("top-k", "7", Shows::Status, "top-k 7,"),
    ("hypotheses", "[\"ppf\"]", Shows::Status, "hypotheses ppf,"),
    ("rank", "\"nearest\"", Shows::Status, "rank nearest"),
    (
        "rank-direction",
        "[0.0, 1.0, 0.0]",
        Shows::Status,
        "along [0, 1, 0]",
    ),
    ("rank-frame", "\"base\"", Shows::Status, "(base frame)"),
    ("support-check", "false", Shows::Status, "support check off"),
    (
        "ppf-max-points",
        "1000",
        Shows::Status,
        "point-pair cap 1000 points",
    ),
    ("ppf-rounds", "1", Shows::Status, "1 voting rounds"),
    ("refine", "true", Shows::Status, "refine icp"),
    ("search", "\"exact\"", Shows::Status, "search exact search"),
    ("k-coarse", "3", Shows::Status, "k-coarse 3,"),
    (
        "screen-n",
        "100",
        Shows::Status,
        "screened above 100 templates",
    ),
    (
        "segmentation.method",
        "\"roi\"",
        Shows::Status,
        "segmentation roi",
    ),
    (
        "segmentation.max-depth-mm",
        "1200.0",
        Shows::Status,
        "max depth 1200 mm",
    ),
    (
        "segmentation.min-area-px",
        "150",
        Shows::Status,
        "min area 150 px",
    ),
    (
        "segmentation.table-margin-mm",
        "8.0",
        Shows::Status,
        "table margin 8 mm",
    ),
    (
        "segmentation.fine-edge-mm",
        "5.0",
        Shows::Status,
        "finer cut 5 mm",
    ),
    // The recording's first frame (the part and the distractor in front of the board) as
    // the taught background: what the start reads and checks (BASE names its depth PNG).
    (
        "segmentation.background",
        "\"reference\"",
        Shows::Status,
        "background reference (",
    ),
    // Another file of the recording: with background "plane" it is kept, not read.
    (
        "segmentation.reference",
        "\"scene/rgb/000000.png\"",
        Shows::Status,
        "/scene/rgb/000000.png",
    ),
    (
        "segmentation.reference-depth-scale",
        "0.2",
        Shows::Status,
        "x0.2 mm",
    ),
];

/// An eye-to-hand cell (for `rank-frame = "base"`): the camera above the base, looking
/// down.
const ROBOT: &str = "[robot]\nmode = \"eye-to-hand\"\nconvention = \"zyx\"\n\
    transform = { position = [400.0, 0.0, 1200.0], orientation = [90.0, 0.0, 180.0] }\n";

/// The `[pipeline]` section of `keys`.
fn section(keys: &[(&str, &str)]) -> String {
    let (seg, top): (Vec<_>, Vec<_>) = keys
        .iter()
        .partition(|(k, _)| k.starts_with("segmentation."));
    let mut s = String::from("[pipeline]\n");
    for (k, v) in top {
        s += &format!("{k} = {v}\n");
    }
    s += "[pipeline.segmentation]\n";
    for (k, v) in seg {
        s += &format!("{} = {v}\n", k.trim_start_matches("segmentation."));
    }
    s
}

/// Every key of `[pipeline]` (nested tables as `table.key`).
fn pipeline_keys() -> BTreeSet<String> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut BTreeSet<String>) {
        for (k, v) in v.as_object().unwrap() {
            let path = format!("{prefix}{k}");
            match v {
                serde_json::Value::Object(_) => walk(&format!("{path}."), v, out),
                _ => {
                    out.insert(path);
                }
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(
        "",
        &serde_json::to_value(PipelineConfig::default()).unwrap(),
        &mut out,
    );
    out
}

#[test]
fn every_pipeline_key_follows_sighup() {
    let keys = pipeline_keys();
    let rows: BTreeSet<String> = ROWS.iter().map(|r| r.0.to_string()).collect();
    let base: BTreeSet<String> = BASE.iter().map(|r| r.0.to_string()).collect();
    assert_eq!(rows, keys, "a row for every [pipeline] key");
    assert_eq!(base, keys, "a base value for every [pipeline] key");
    let part_keys = |b: dcspose_vision::image::BBox| {
        format!(
            "mesh = \"part.ply\"\nroi = [{}, {}, {}, {}]\n",
            b.x, b.y, b.w, b.h
        )
    };
    let Some(fx) = Fixture::with_distractor(&part_keys, "") else {
        return;
    };
    let dir = fx.dir.path();
    let fixture_text = std::fs::read_to_string(&fx.config_path).unwrap();
    let write = |keys: &[(&str, &str)]| {
        let text = format!("{fixture_text}\n{ROBOT}{}", section(keys));
        std::fs::write(&fx.config_path, text).unwrap();
    };
    write(BASE);
    let log = dir.join("dcsposed.log");
    let mut p = Process::spawn(&fx.config_path, dir, &log);
    let estimator = || {
        connect_blocking(&fx.config.socket.path)
            .status()
            .unwrap()
            .estimator
    };
    for &(key, value, shows, text) in ROWS {
        let seen = |p: &Process| match shows {
            Shows::Status => estimator(),
            Shows::Log => p.log_text(),
        };
        assert!(
            !seen(&p).contains(text),
            "{key}: {text:?} before the reload:\n{}",
            seen(&p)
        );
        let keys: Vec<(&str, &str)> = BASE
            .iter()
            .map(|&(k, v)| if k == key { (k, value) } else { (k, v) })
            .collect();
        write(&keys);
        p.signal("HUP");
        p.wait_notify("READY=1");
        // The controller logs the policy when the reload's event reaches it, which may
        // be just after READY=1 (hang guard only).
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while !seen(&p).contains(text) && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let now = seen(&p);
        assert!(
            now.contains(text),
            "{key} = {value}: no {text:?} after SIGHUP:\n{now}\nlog:\n{}",
            p.log_text()
        );
        assert!(
            !p.log_text().contains("reload failed"),
            "{key} = {value}:\n{}",
            p.log_text()
        );
    }
}
