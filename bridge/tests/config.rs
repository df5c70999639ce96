//! The bridge config: the shipped example parses and validates, its defaults match the
//! documented ones, bad values are all reported with their keys, the allow-list
//! matches addresses and networks, and the removed `robot-config` key says where the
//! robot frame comes from now.

use dcspose_bridge::config::{BridgeConfig, ConfigError, Net};
use std::path::PathBuf;

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bridge.example.toml")
}

#[test]
fn the_example_validates_and_sets_the_defaults() {
    let c = BridgeConfig::load(&example()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.parts, ["bracket", "nut"]);
    assert_eq!(c.modbus.allow.len(), 2);
    let d = BridgeConfig::default();
    assert_eq!(c.modbus.port, d.modbus.port);
    assert_eq!(c.modbus.slots, d.modbus.slots);
    assert_eq!(c.daemon, d.daemon);
    let nets = c.allow();
    assert_eq!(nets[1].systemd(), "192.168.10.0/24");
}

#[test]
fn bad_values_are_reported_with_their_keys() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.toml");
    std::fs::write(
        &p,
        "parts = [\"a\", \"a\"]\n[modbus]\nallow = [\"10.0.0.300\", \"10.0.0.0/40\"]\nslots = 0\n\
         [daemon]\nresult-timeout-ms = 0\n",
    )
    .unwrap();
    let Err(ConfigError::Invalid { issues, .. }) = BridgeConfig::load(&p) else {
        panic!("expected invalid");
    };
    let got: Vec<(&str, Option<usize>, &str)> = issues
        .iter()
        .map(|i| (i.key.as_str(), i.line, i.message.as_str()))
        .collect();
    let want = [
        (
            "modbus.allow[0]",
            Some(3),
            "`10.0.0.300` is not an IP address",
        ),
        (
            "modbus.allow[1]",
            Some(3),
            "`10.0.0.0/40`: prefix must be 0..=32",
        ),
        ("modbus.slots", Some(4), "0 is out of range 1..=16"),
        (
            "daemon.result-timeout-ms",
            Some(6),
            "0 is out of range 1..=600000",
        ),
        ("parts[1]", Some(1), "`a` is listed twice"),
    ];
    assert_eq!(got, want);
    std::fs::write(&p, "[modbus]\nalow = []\n").unwrap();
    let e = BridgeConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("alow") && e.contains("b.toml:2:"), "{e}");
    std::fs::write(&p, "[modbus]\n").unwrap();
    let e = BridgeConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("modbus.allow: empty"), "{e}");
}

#[test]
fn allow_list_entries_match_addresses_and_networks() {
    let one = Net::parse("127.0.0.1").unwrap();
    assert!(one.contains("127.0.0.1".parse().unwrap()));
    assert!(!one.contains("127.0.0.2".parse().unwrap()));
    assert!(one.contains("::ffff:127.0.0.1".parse().unwrap()));
    let net = Net::parse("192.168.10.0/28").unwrap();
    assert!(net.contains("192.168.10.15".parse().unwrap()));
    assert!(!net.contains("192.168.10.16".parse().unwrap()));
    assert!(Net::parse("0.0.0.0/0")
        .unwrap()
        .contains("8.8.8.8".parse().unwrap()));
    assert!(!net.contains("fe80::1".parse().unwrap()));
}

#[test]
fn the_removed_robot_config_key_names_the_daemons_robot_section() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("b.toml");
    let text = "parts = [\"nut\"]\nrobot-config = \"/etc/dcspose/dcsposed.toml\"\n\
                [modbus]\nallow = [\"127.0.0.1\"]\n";
    std::fs::write(&p, text).unwrap();
    let e = BridgeConfig::load(&p).unwrap_err();
    let issues = e.issues();
    assert_eq!(issues.len(), 1, "{e}");
    assert_eq!(
        (issues[0].key.as_str(), issues[0].line),
        ("robot-config", Some(2))
    );
    assert!(issues[0].message.contains("[robot]"), "{e}");
    std::fs::write(
        &p,
        text.replace("robot-config = \"/etc/dcspose/dcsposed.toml\"\n", ""),
    )
    .unwrap();
    BridgeConfig::load(&p).unwrap();
}
