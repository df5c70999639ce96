//! Unit tests of the ONI writer: the byte layout parsed back as the player reads it.

use super::*;
use std::io::Cursor;

/// One parsed record: (position, type, node, fields after the header, payload, undo).
struct Rec {
    pos: u64,
    kind: u32,
    node: u32,
    fields: Vec<u8>,
    payload: Vec<u8>,
    undo: u64,
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes(b[i..i + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(b[i..i + 8].try_into().unwrap())
}

/// Walks the records as the player does: header, `fields_size - 28` field bytes,
/// `payload_size` payload bytes; panics on a bad magic or a short file.
fn parse(bytes: &[u8]) -> Vec<Rec> {
    let mut out = Vec::new();
    let mut at = FILE_HEADER_SIZE;
    while at < bytes.len() {
        assert_eq!(u32_at(bytes, at), RECORD_MAGIC, "record magic at {at}");
        let fields_size = u32_at(bytes, at + 12) as usize;
        let payload_size = u32_at(bytes, at + 16) as usize;
        assert!(fields_size >= RECORD_HEADER_SIZE, "fields size at {at}");
        let f_end = at + fields_size;
        let p_end = f_end + payload_size;
        assert!(p_end <= bytes.len(), "record at {at} runs past the end");
        out.push(Rec {
            pos: at as u64,
            kind: u32_at(bytes, at + 4),
            node: u32_at(bytes, at + 8),
            fields: bytes[at + RECORD_HEADER_SIZE..f_end].to_vec(),
            payload: bytes[f_end..p_end].to_vec(),
            undo: u64_at(bytes, at + 20),
        });
        at = p_end;
    }
    assert_eq!(at, bytes.len(), "records fill the file exactly");
    out
}

/// (name, data) of a property record.
fn prop(r: &Rec) -> (String, Vec<u8>) {
    let n = u32_at(&r.fields, 0) as usize;
    let name = std::str::from_utf8(&r.fields[4..4 + n - 1])
        .unwrap()
        .to_owned();
    assert_eq!(r.fields[4 + n - 1], 0, "name is NUL-terminated");
    let size = u32_at(&r.fields, 4 + n) as usize;
    let data = r.fields[8 + n..].to_vec();
    assert_eq!(
        data.len(),
        size,
        "property {name}: size field matches the data"
    );
    (name, data)
}

fn spec() -> OniStreamSpec {
    OniStreamSpec {
        width: 4,
        height: 3,
        fps: 30,
        hfov: 1.0,
        vfov: 0.8,
    }
}

fn frame(i: u16) -> (Vec<u16>, Vec<[u8; 3]>) {
    let d = (0..12)
        .map(|p| if p == 5 { 0 } else { 1000 + 10 * i + p })
        .collect();
    let c = (0..12u8).map(|p| [p, i as u8, 255 - p]).collect();
    (d, c)
}

fn recording(frames: u16) -> Vec<u8> {
    let mut w = OniWriter::new(Cursor::new(Vec::new()), "mem.oni", spec()).unwrap();
    for i in 0..frames {
        let (d, c) = frame(i);
        w.write_frame(&d, &c).unwrap();
    }
    w.finish().unwrap().into_inner()
}

#[test]
fn file_header_layout() {
    let b = recording(3);
    assert_eq!(&b[0..4], b"NI10");
    assert_eq!((b[4], b[5]), (1, 0));
    assert_eq!(u16::from_le_bytes([b[6], b[7]]), 1);
    assert_eq!(u32_at(&b, 8), 0);
    assert_eq!(
        u64_at(&b, 12),
        spec().timestamp_us(3),
        "max timestamp = the pacing frame, one period after the last"
    );
    assert_eq!(u64_at(&b, 12), 100_000);
    assert_eq!(u32_at(&b, 20), 3, "max node id");
}

#[test]
fn record_sequence_and_node_added_patch() {
    let b = recording(3);
    let recs = parse(&b);
    let kinds: Vec<u32> = recs.iter().map(|r| r.kind).collect();
    let t = |k: RecordType| k as u32;
    // Node 1 added ... state ready, nodes 2 and 3 likewise, three data-begin, 3 x 2
    // frames and the pacing frame.
    assert_eq!(kinds[0], t(RecordType::NodeAdded));
    let ready: Vec<usize> = (0..recs.len())
        .filter(|&i| kinds[i] == t(RecordType::NodeStateReady))
        .collect();
    assert_eq!(ready.len(), 3);
    for (k, node) in [(0, 2), (1, 3)] {
        assert_eq!(kinds[ready[k] + 1], t(RecordType::NodeAdded));
        assert_eq!(recs[ready[k] + 1].node, node);
    }
    for (k, node) in [(1, 1), (2, 2), (3, 3)] {
        assert_eq!(kinds[ready[2] + k], t(RecordType::NodeDataBegin));
        assert_eq!(recs[ready[2] + k].node, node);
    }
    let data: Vec<&Rec> = recs
        .iter()
        .filter(|r| r.kind == t(RecordType::NewData))
        .collect();
    assert_eq!(data.len(), 7);
    assert_eq!(data[6].node, PACE_NODE, "pacing frame after the last frame");
    assert_eq!(kinds.last(), Some(&t(RecordType::End)));
    for r in recs.iter().filter(|r| r.kind == t(RecordType::NodeAdded)) {
        let n = u32_at(&r.fields, 0) as usize;
        let name = &r.fields[4..4 + n - 1];
        let o = 4 + n;
        let (want, node_type, frames, max_ts): (&[u8], u32, u32, u64) = match r.node {
            1 => (b"Depth", 2, 3, 66_666),
            2 => (b"Image", 3, 3, 66_666),
            _ => (b"IR", 5, 1, 100_000),
        };
        assert_eq!(name, want);
        assert_eq!(u32_at(&r.fields, o), node_type, "node type");
        assert_eq!(&r.fields[o + 4..o + 8], b"NONE");
        assert_eq!(u32_at(&r.fields, o + 8), frames, "frame count patched");
        assert_eq!(u64_at(&r.fields, o + 12), 0, "min timestamp");
        assert_eq!(u64_at(&r.fields, o + 20), max_ts, "max timestamp patched");
        let seek = u64_at(&r.fields, o + 28);
        let table = recs
            .iter()
            .find(|s| s.pos == seek)
            .expect("seek position is a record");
        assert_eq!((table.kind, table.node), (t(RecordType::SeekTable), r.node));
        assert_eq!(r.fields.len(), o + 36, "no trailing fields");
    }
}

#[test]
fn new_data_records_hold_the_frames() {
    let b = recording(3);
    let recs = parse(&b);
    let mut last = [0u64; 4];
    let mut seen = [0u32; 4];
    for r in recs.iter().filter(|r| r.kind == RecordType::NewData as u32) {
        let (ts, id) = (u64_at(&r.fields, 0), u32_at(&r.fields, 8));
        assert_eq!(r.fields.len(), 12);
        let i = seen[r.node as usize];
        seen[r.node as usize] += 1;
        assert_eq!(id, i + 1, "frame ids count from 1");
        if r.node == PACE_NODE {
            assert_eq!((ts, r.payload.as_slice()), (100_000, &[0u8, 0][..]));
            continue;
        }
        assert_eq!(ts, spec().timestamp_us(u64::from(i)));
        assert_eq!(
            r.undo, last[r.node as usize],
            "undo = previous frame of the stream"
        );
        last[r.node as usize] = r.pos;
        let (d, c) = frame(i as u16);
        if r.node == DEPTH_NODE {
            let px: Vec<u16> = r
                .payload
                .chunks(2)
                .map(|p| u16::from_le_bytes([p[0], p[1]]))
                .collect();
            assert_eq!(px, d);
        } else {
            assert_eq!(r.payload, c.iter().flatten().copied().collect::<Vec<u8>>());
        }
    }
    assert_eq!(seen, [0, 3, 3, 1]);
}

#[test]
fn seek_tables_point_at_each_frame() {
    let b = recording(3);
    let recs = parse(&b);
    for r in recs
        .iter()
        .filter(|r| r.kind == RecordType::SeekTable as u32)
    {
        assert!(r.fields.is_empty());
        let frames = if r.node == PACE_NODE { 1 } else { 3 };
        assert_eq!(
            r.payload.len(),
            (frames + 1) * SEEK_ENTRY_SIZE,
            "entry 0 plus one per frame"
        );
        assert!(r.payload[..SEEK_ENTRY_SIZE].iter().all(|&x| x == 0));
        for f in 1..=frames {
            let e = &r.payload[f * SEEK_ENTRY_SIZE..];
            let (ts, pos) = (u64_at(e, 0), u64_at(e, 12));
            let d = recs
                .iter()
                .find(|x| x.pos == pos)
                .expect("entry points at a record");
            assert_eq!((d.kind, d.node), (RecordType::NewData as u32, r.node));
            assert_eq!(u64_at(&d.fields, 0), ts);
            assert_eq!(u32_at(&d.fields, 8), f as u32);
        }
    }
}

#[test]
fn stream_properties_the_player_reads() {
    let b = recording(1);
    let recs = parse(&b);
    for node in NODES {
        let props: Vec<(u32, String, Vec<u8>)> = recs
            .iter()
            .filter(|r| r.node == node && (r.kind == 3 || r.kind == 6))
            .map(|r| {
                let (n, d) = prop(r);
                (r.kind, n, d)
            })
            .collect();
        let get = |name: &str| {
            props
                .iter()
                .find(|p| p.1 == name)
                .unwrap_or_else(|| panic!("node {node} lacks {name}"))
        };
        // (width, height, oniPixelFormat, required frame bytes)
        let (w, h, format, bytes) = match node {
            DEPTH_NODE => (4, 3, 100, 24),
            COLOR_NODE => (4, 3, 200, 36),
            _ => (1, 1, 203, 2),
        };
        let mode = &get("xnMapOutputMode").2;
        assert_eq!(mode.len(), 12);
        assert_eq!(
            (u32_at(mode, 0), u32_at(mode, 4), u32_at(mode, 8)),
            (w, h, 30)
        );
        let fmt = get("oniPixelFormat");
        assert_eq!(fmt.0, RecordType::IntProperty as u32);
        assert_eq!(u64_at(&fmt.2, 0), format);
        let fov = &get("xnFOV").2;
        assert_eq!(f64::from_le_bytes(fov[0..8].try_into().unwrap()), 1.0);
        assert_eq!(f64::from_le_bytes(fov[8..16].try_into().unwrap()), 0.8);
        let crop = &get("xnCropping").2;
        assert_eq!(crop.len(), 12, "sizeof(XnCropping)");
        assert_eq!(u32_at(crop, 0), 0, "cropping off");
        assert_eq!(u16::from_le_bytes([crop[8], crop[9]]), w as u16);
        let size = u64_at(&get("oniRequiredFrameSize").2, 0);
        assert_eq!(size, bytes);
        for (kind, name, data) in &props {
            if *kind == RecordType::IntProperty as u32 {
                assert_eq!(data.len(), 8, "int property {name} is a u64");
            }
        }
    }
}

#[test]
fn bad_frames_and_specs_are_errors() {
    let mut w = OniWriter::new(Cursor::new(Vec::new()), "x.oni", spec()).unwrap();
    let (d, c) = frame(0);
    let e = w.write_frame(&d[..11], &c).unwrap_err().to_string();
    assert!(
        e.contains("x.oni") && e.contains("depth has 11 pixels, expected 12 (4x3)"),
        "{e}"
    );
    let e = w.write_frame(&d, &c[..2]).unwrap_err().to_string();
    assert!(e.contains("frame 0: colour has 2 pixels"), "{e}");
    let e = w.finish().unwrap_err().to_string();
    assert!(e.contains("at least one frame"), "{e}");
    let big = OniStreamSpec {
        width: 1920,
        height: 1080,
        ..spec()
    };
    let e = OniWriter::new(Cursor::new(Vec::new()), "b.oni", big)
        .unwrap_err()
        .to_string();
    assert!(e.contains("1920x1080") && e.contains("buffer"), "{e}");
    let flat = OniStreamSpec {
        hfov: 0.0,
        ..spec()
    };
    let e = OniWriter::new(Cursor::new(Vec::new()), "f.oni", flat)
        .unwrap_err()
        .to_string();
    assert!(e.contains("field of view"), "{e}");
}

#[test]
fn fov_from_intrinsics_inverts_the_backend_formula() {
    let k = Intrinsics::new(525.0, 520.0, 319.5, 239.5, 640, 480);
    let s = OniStreamSpec::from_intrinsics(&k, 30);
    // The OpenNI2 backend: fx = (w / 2) / tan(hfov / 2).
    assert!((320.0 / (s.hfov / 2.0).tan() - 525.0).abs() < 1e-9);
    assert!((240.0 / (s.vfov / 2.0).tan() - 520.0).abs() < 1e-9);
    assert_eq!((s.width, s.height, s.fps), (640, 480, 30));
}

#[test]
fn depth_conversion_rounds_and_clamps() {
    let mut out = Vec::new();
    let n = depth_to_mm16(&[0.0, 0.4, 0.6, 812.5, 70000.0, -3.0, f32::NAN], &mut out);
    assert_eq!(out, vec![0, 0, 1, 813, 65535, 0, 0]);
    assert_eq!(n, 1);
}

#[test]
fn record_scene_writes_every_frame_and_names_bad_files() {
    use dcspose_bop::scene::{write_json, CameraEntry, SceneCamera};
    use dcspose_vision::{DepthImage, RgbImage};
    let dir = std::env::temp_dir().join(format!("dcspose-oni-unit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let scene = SceneDir::new(dir.join("000001"));
    let mut cams = SceneCamera::new();
    for im in 0..2u32 {
        let depth = DepthImage {
            width: 4,
            height: 3,
            data: (0..12).map(|p| (500 + p + 100 * im) as f32).collect(),
        };
        let rgb = RgbImage {
            width: 4,
            height: 3,
            data: (0..12).map(|p| [p as u8, im as u8, 7]).collect(),
        };
        images::write_depth(&scene.depth(im), &depth, 1.0).unwrap();
        images::write_rgb(&scene.rgb(im), &rgb).unwrap();
        let k = [3.0, 0.0, 1.5, 0.0, 3.0, 1.0, 0.0, 0.0, 1.0];
        cams.insert(
            im,
            CameraEntry {
                cam_k: k,
                depth_scale: 1.0,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
        );
    }
    write_json(&scene.root.join("scene_camera.json"), &cams).unwrap();
    let out = dir.join("s.oni");
    let sum = record_scene(&scene.root, &out, 15).unwrap();
    assert_eq!(
        (sum.frames, sum.clamped, sum.spec.width, sum.spec.fps),
        (2, 0, 4, 15)
    );
    let b = std::fs::read(&out).unwrap();
    assert_eq!(sum.bytes, b.len() as u64);
    let recs = parse(&b);
    let d2: Vec<&Rec> = recs
        .iter()
        .filter(|r| r.kind == RecordType::NewData as u32 && r.node == DEPTH_NODE)
        .collect();
    assert_eq!(d2.len(), 2);
    assert_eq!(
        u16::from_le_bytes([d2[1].payload[2], d2[1].payload[3]]),
        601
    );
    // A second image of another size is named.
    let small = RgbImage {
        width: 2,
        height: 2,
        data: vec![[0; 3]; 4],
    };
    images::write_rgb(&scene.rgb(1), &small).unwrap();
    let e = record_scene(&scene.root, &out, 15).unwrap_err().to_string();
    assert!(
        e.contains("000001.png") && e.contains("image is 2x2, expected 4x3"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
