//! Tests of the dataset module: round trips, the pinned file format, every load error, the
//! compatibility check, merging and splitting.

use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde_json::json;
use sha2::{Digest, Sha256};

use super::*;

const TERMS: [&str; 5] = ["speed", "other_lane", "offroad", "collision", "steer"];
const RASTER: RasterShape = RasterShape {
    channels: 2,
    height: 3,
    width: 4,
};

fn layout(version: u32) -> ObsLayout {
    let field = |name: &str, offset, len| ObsField {
        name: name.into(),
        offset,
        len,
    };
    ObsLayout {
        version,
        fields: vec![
            field("speed", 0, 1),
            field("rays", 1, 5),
            field("route", 6, 2),
        ],
    }
}

fn spec(raster: bool) -> EnvSpec {
    EnvSpec {
        vehicle: "sedan".into(),
        control_dt: 0.05,
        obs_layout: layout(3),
        reward: RewardSpec {
            kind: "fenjiro2019".into(),
            terms: TERMS.iter().map(|t| t.to_string()).collect(),
        },
        raster: raster.then_some(RASTER),
    }
}

fn source(town: &str) -> Source {
    Source {
        town: town.into(),
        env_config: json!({"max_steps": 100, "sensors": {"rays": 5, "fov_deg": 180.0}}),
        seeds: vec![7, 8, 9],
    }
}

/// A dataset with episodes of the given lengths and values that depend on the row; even
/// episodes end terminated, odd ones truncated.
fn sample(spec: &EnvSpec, lengths: &[usize], town: &str) -> Dataset {
    let mut ds = Dataset::new(spec.clone(), source(town)).unwrap();
    let d = spec.obs_layout.dim();
    let rl = spec.raster.map_or(0, |r| r.len());
    let mut row = 0usize;
    for (e, &len) in lengths.iter().enumerate() {
        for t in 0..len {
            let r = row as f32;
            let obs: Vec<f32> = (0..d).map(|j| r * 0.5 + j as f32 * 0.01).collect();
            let next_obs: Vec<f32> = (0..d).map(|j| (r + 1.0) * 0.5 + j as f32 * 0.01).collect();
            let terms: Vec<f32> = (0..TERMS.len()).map(|k| r * 0.1 - k as f32).collect();
            let raster: Vec<u8> = (0..rl).map(|j| ((row * 7 + j) % 251) as u8).collect();
            let next_raster: Vec<u8> = (0..rl).map(|j| ((row * 7 + j + 7) % 251) as u8).collect();
            let last = t + 1 == len;
            ds.push(TransitionRef {
                obs: &obs,
                action: [(r * 0.01).sin(), (r * 0.02).cos()],
                // Differs from `action` on the steering, as with the collector's noise.
                applied_action: [(r * 0.01).sin() * 0.5 + 0.25, (r * 0.02).cos()],
                reward: terms.iter().sum(),
                reward_terms: &terms,
                next_obs: &next_obs,
                terminated: last && e % 2 == 0,
                truncated: last && e % 2 == 1,
                episode: e as u32,
                raster: spec.raster.map(|_| raster.as_slice()),
                next_raster: spec.raster.map(|_| next_raster.as_slice()),
            })
            .unwrap();
            row += 1;
        }
    }
    ds
}

fn saved(ds: &Dataset) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    ds.save(dir.path(), SaveOptions::default()).unwrap();
    dir
}

fn load_err(dir: &Path) -> (DatasetError, String) {
    let err = Dataset::load(dir).unwrap_err();
    let msg = err.to_string();
    (err, msg)
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn write_json(path: &Path, v: &serde_json::Value) {
    std::fs::write(path, serde_json::to_string_pretty(v).unwrap()).unwrap();
}

/// Edits the manifest of the dataset in `dir`.
fn edit_manifest(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(MANIFEST_FILE);
    let mut v = read_json(&path);
    f(&mut v);
    write_json(&path, &v);
}

/// Replaces the data file with `bytes` and records its size and checksum in the manifest, as a
/// buggy writer would: the checksum passes and the content checks must catch the problem.
fn replace_data(dir: &Path, bytes: &[u8]) {
    std::fs::write(dir.join(DATA_FILE), bytes).unwrap();
    let sha = format!("{:x}", Sha256::digest(bytes));
    edit_manifest(dir, |m| {
        m["data_bytes"] = json!(bytes.len());
        m["data_sha256"] = json!(sha);
    });
}

type Owned = Vec<(String, Dtype, Vec<usize>, Vec<u8>)>;

fn tensors_of(dir: &Path) -> Owned {
    let bytes = std::fs::read(dir.join(DATA_FILE)).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Owned = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec()))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// Rewrites the data file from `tensors` after `f` changed them, with a matching checksum.
fn rewrite_tensors(dir: &Path, f: impl FnOnce(&mut Owned)) {
    let mut tensors = tensors_of(dir);
    f(&mut tensors);
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, dt, shape, data)| {
            (
                n.clone(),
                TensorView::new(*dt, shape.clone(), data).unwrap(),
            )
        })
        .collect();
    let bytes = safetensors::serialize(views, None).unwrap();
    replace_data(dir, &bytes);
}

fn tensor_mut<'a>(
    tensors: &'a mut Owned,
    name: &str,
) -> &'a mut (String, Dtype, Vec<usize>, Vec<u8>) {
    tensors.iter_mut().find(|t| t.0 == name).unwrap()
}

fn set_f32(data: &mut [u8], index: usize, value: f32) {
    data[4 * index..4 * index + 4].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn round_trip_is_identical() {
    for raster in [false, true] {
        let ds = sample(&spec(raster), &[4, 3, 5], "town1");
        assert_eq!((ds.len(), ds.episodes(), ds.obs_dim()), (12, 3, 8));
        let dir = saved(&ds);
        let back = Dataset::load(dir.path()).unwrap();
        assert_eq!(back, ds);
        assert_eq!(back.origin(), Some(dir.path()));
        assert_eq!(back.obs(), ds.obs());
        assert_eq!(back.raster().is_some(), raster);
        assert_eq!(back.raster().map(<[u8]>::len), raster.then_some(12 * 24));
        assert_eq!(back.applied_actions(), ds.applied_actions());
        let t = back.get(5).unwrap();
        assert_eq!(t, ds.get(5).unwrap());
        assert_eq!(t.episode, 1);
        let r = 5.0f32;
        assert_eq!(
            t.applied_action,
            [(r * 0.01).sin() * 0.5 + 0.25, (r * 0.02).cos()]
        );
        assert_ne!(t.applied_action, t.action);
        assert!(back.get(12).is_none());
        let collision = back.reward_term("collision").unwrap();
        let expected: Vec<f32> = (0..12).map(|r| r as f32 * 0.1 - 3.0).collect();
        assert_eq!(collision, expected);
        assert!(back.reward_term("nope").is_none());
        // Episode ends: 0 terminated, 1 truncated, 2 terminated.
        assert_eq!(back.terminated(), &[0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 1]);
        assert_eq!(back.truncated(), &[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0]);
        assert_eq!(back.episode(), &[0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 2, 2]);
    }
}

#[test]
fn empty_dataset_round_trips() {
    let ds = Dataset::new(spec(true), source("town1")).unwrap();
    let dir = saved(&ds);
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(back, ds);
    assert!(back.is_empty());
    assert_eq!(back.episodes(), 0);
}

#[test]
fn identical_input_gives_byte_identical_files() {
    for raster in [false, true] {
        let a = saved(&sample(&spec(raster), &[6, 2], "town2"));
        let b = saved(&sample(&spec(raster), &[6, 2], "town2"));
        for file in [DATA_FILE, MANIFEST_FILE] {
            let fa = std::fs::read(a.path().join(file)).unwrap();
            let fb = std::fs::read(b.path().join(file)).unwrap();
            assert_eq!(fa, fb, "{file} differs");
        }
        // Saving a loaded dataset again reproduces the files too.
        let c = saved(&Dataset::load(a.path()).unwrap());
        for file in [DATA_FILE, MANIFEST_FILE] {
            let fa = std::fs::read(a.path().join(file)).unwrap();
            let fc = std::fs::read(c.path().join(file)).unwrap();
            assert_eq!(fa, fc, "{file} differs after a reload");
        }
        // Only the two files remain: no temporary left behind.
        let mut names: Vec<String> = std::fs::read_dir(a.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, [DATA_FILE, MANIFEST_FILE]);
    }
}

/// Pins the safetensors layout without Python: the 8-byte little-endian header length, the
/// JSON header (names, dtypes, shapes, contiguous offsets, no `__metadata__`), 8-byte alignment
/// and little-endian element bytes. This is what `safetensors.numpy.load_file` reads.
#[test]
fn safetensors_header_is_pinned() {
    let ds = sample(&spec(true), &[2, 1], "town1");
    let dir = saved(&ds);
    let bytes = std::fs::read(dir.path().join(DATA_FILE)).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0, "header padded to 8 bytes");
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let header = header.as_object().unwrap();
    assert!(!header.contains_key("__metadata__"));
    let mut expected: Vec<(String, &str, Vec<usize>)> = vec![
        ("obs".into(), "F32", vec![3, 8]),
        ("actions".into(), "F32", vec![3, 2]),
        ("applied_actions".into(), "F32", vec![3, 2]),
        ("rewards".into(), "F32", vec![3]),
        ("next_obs".into(), "F32", vec![3, 8]),
        ("terminated".into(), "U8", vec![3]),
        ("truncated".into(), "U8", vec![3]),
        ("episode".into(), "U32", vec![3]),
        ("raster".into(), "U8", vec![3, 2, 3, 4]),
        ("next_raster".into(), "U8", vec![3, 2, 3, 4]),
    ];
    for t in TERMS {
        expected.push((format!("reward_terms.{t}"), "F32", vec![3]));
    }
    assert_eq!(header.len(), expected.len());
    let data = &bytes[8 + n..];
    let mut spans = Vec::new();
    for (name, dtype, shape) in &expected {
        let info = &header[name.as_str()];
        assert_eq!(info["dtype"], *dtype, "{name}");
        assert_eq!(info["shape"], json!(shape), "{name}");
        let off = &info["data_offsets"];
        let (s, e) = (
            off[0].as_u64().unwrap() as usize,
            off[1].as_u64().unwrap() as usize,
        );
        let size = if *dtype == "U8" { 1 } else { 4 };
        assert_eq!(e - s, shape.iter().product::<usize>() * size, "{name}");
        spans.push((s, e));
    }
    spans.sort_unstable();
    assert_eq!(spans[0].0, 0);
    assert!(spans.windows(2).all(|w| w[0].1 == w[1].0), "contiguous");
    assert_eq!(spans.last().unwrap().1, data.len());
    let span = |name: &str| {
        let off = &header[name]["data_offsets"];
        &data[off[0].as_u64().unwrap() as usize..off[1].as_u64().unwrap() as usize]
    };
    let obs_le: Vec<u8> = ds.obs().iter().flat_map(|x| x.to_le_bytes()).collect();
    assert_eq!(span("obs"), obs_le.as_slice());
    let ep_le: Vec<u8> = ds.episode().iter().flat_map(|x| x.to_le_bytes()).collect();
    assert_eq!(span("episode"), ep_le.as_slice());
    let applied_le: Vec<u8> = ds
        .applied_actions()
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    assert_eq!(span("applied_actions"), applied_le.as_slice());
    assert_eq!(span("raster"), ds.raster().unwrap());
    let steer_le: Vec<u8> = ds
        .reward_term("steer")
        .unwrap()
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    assert_eq!(span("reward_terms.steer"), steer_le.as_slice());
}

#[test]
fn manifest_is_pinned() {
    let ds = sample(&spec(false), &[2, 3], "town1");
    let dir = saved(&ds);
    let text = std::fs::read_to_string(dir.path().join(MANIFEST_FILE)).unwrap();
    let keys = [
        "format",
        "format_version",
        "ocirl_version",
        "vehicle",
        "control_dt",
        "obs_layout",
        "reward",
        "raster",
        "sources",
        "episodes",
        "transitions",
        "data_file",
        "data_bytes",
        "data_sha256",
    ];
    let top: Vec<usize> = keys
        .iter()
        .map(|k| {
            text.find(&format!("\n  \"{k}\":"))
                .unwrap_or_else(|| panic!("{k}"))
        })
        .collect();
    assert!(top.windows(2).all(|w| w[0] < w[1]), "key order");
    let m = read_json(&dir.path().join(MANIFEST_FILE));
    assert_eq!(m.as_object().unwrap().len(), keys.len());
    assert_eq!(m["format"], "ocirl-dataset");
    assert_eq!(m["format_version"], 3);
    assert_eq!(m["ocirl_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(m["control_dt"], 0.05);
    assert_eq!(m["raster"], serde_json::Value::Null);
    assert_eq!(m["episodes"], 2);
    assert_eq!(m["transitions"], 5);
    assert_eq!(m["obs_layout"]["version"], 3);
    assert_eq!(
        m["obs_layout"]["fields"][1],
        json!({"name": "rays", "offset": 1, "len": 5})
    );
    assert_eq!(m["reward"]["terms"], json!(TERMS));
    assert_eq!(m["sources"][0]["town"], "town1");
    assert_eq!(m["sources"][0]["env_config"]["sensors"]["rays"], 5);
    assert_eq!(m["sources"][0]["seeds"], json!([7, 8, 9]));
    let data = std::fs::read(dir.path().join(DATA_FILE)).unwrap();
    assert_eq!(m["data_bytes"], data.len());
    assert_eq!(m["data_sha256"], format!("{:x}", Sha256::digest(&data)));
    let manifest = read_manifest(dir.path()).unwrap();
    assert_eq!(manifest.spec(), spec(false));
    assert_eq!(manifest.sources, ds.sources());
}

/// `safetensors.numpy.load_file` reads the data file. Needs a Python with numpy and
/// safetensors: `$OCIRL_PYTHON`, else the workspace's `.venv/bin/python`; skipped with a note
/// when neither has them ([`safetensors_header_is_pinned`] pins the format regardless).
#[test]
fn python_reads_the_data_file() {
    let python = std::env::var("OCIRL_PYTHON").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python").to_string()
    });
    let probe = std::process::Command::new(&python)
        .args(["-c", "import numpy, safetensors.numpy"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!(
            "note: skipping python_reads_the_data_file: {python} lacks numpy or safetensors \
             (set OCIRL_PYTHON to a Python that has both)"
        );
        return;
    }
    let ds = sample(&spec(true), &[3, 2], "town1");
    let dir = saved(&ds);
    let script = r#"
import json, sys
import numpy as np
from safetensors.numpy import load_file
d = sys.argv[1]
t = load_file(d + "/data.safetensors")
m = json.load(open(d + "/manifest.json"))
n, dim = m["transitions"], m["obs_layout"]["fields"][-1]["offset"] + m["obs_layout"]["fields"][-1]["len"]
assert t["obs"].dtype == np.float32 and t["obs"].shape == (n, dim)
assert t["episode"].dtype == np.uint32 and t["terminated"].dtype == np.uint8
assert t["raster"].shape == (n, 2, 3, 4)
assert t["applied_actions"].dtype == np.float32 and t["applied_actions"].shape == (n, 2)
print(json.dumps({
    "obs": float(t["obs"].astype(np.float64).sum()),
    "steer": t["reward_terms.steer"].tobytes().hex(),
    "episode": [int(x) for x in t["episode"]],
    "raster": int(t["raster"].astype(np.int64).sum()),
}))
"#;
    let out = std::process::Command::new(&python)
        .args(["-c", script])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let obs_sum: f64 = ds.obs().iter().map(|&x| f64::from(x)).sum();
    assert!((v["obs"].as_f64().unwrap() - obs_sum).abs() < 1e-9);
    let steer: String = ds
        .reward_term("steer")
        .unwrap()
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(v["steer"], steer);
    assert_eq!(v["episode"], json!(ds.episode()));
    let raster_sum: u64 = ds.raster().unwrap().iter().map(|&x| u64::from(x)).sum();
    assert_eq!(v["raster"], raster_sum);
}

#[test]
fn non_empty_dir_is_refused_unless_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("notes.txt"), "keep me").unwrap();
    let ds = sample(&spec(false), &[2], "town1");
    let err = ds.save(dir.path(), SaveOptions::default()).unwrap_err();
    assert!(matches!(err, DatasetError::NotEmpty { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("notes.txt") && msg.contains("not empty"),
        "{msg}"
    );

    // An existing dataset is refused too, and replaced with overwrite.
    let old = saved(&ds);
    let new = sample(&spec(false), &[3, 3], "town2");
    let err = new.save(old.path(), SaveOptions::default()).unwrap_err();
    assert!(err.to_string().contains(MANIFEST_FILE), "{err}");
    assert_eq!(Dataset::load(old.path()).unwrap(), ds);
    new.save(old.path(), SaveOptions { overwrite: true })
        .unwrap();
    assert_eq!(Dataset::load(old.path()).unwrap(), new);

    // Overwrite leaves other files alone.
    ds.save(dir.path(), SaveOptions { overwrite: true })
        .unwrap();
    assert_eq!(Dataset::load(dir.path()).unwrap(), ds);
    assert!(dir.path().join("notes.txt").exists());
}

#[test]
fn missing_manifest_and_interrupted_write_are_reported() {
    let empty = tempfile::tempdir().unwrap();
    let (err, msg) = load_err(empty.path());
    assert!(matches!(err, DatasetError::MissingManifest { .. }), "{msg}");
    assert!(
        msg.contains("no manifest.json") && msg.contains("not an ocirl dataset"),
        "{msg}"
    );

    let absent = empty.path().join("absent");
    let (err, msg) = load_err(&absent);
    assert!(matches!(err, DatasetError::Io { .. }), "{msg}");
    assert!(msg.contains("absent"), "{msg}");

    // Data written, manifest not: the crash window between the two renames.
    let dir = saved(&sample(&spec(false), &[2], "town1"));
    std::fs::remove_file(dir.path().join(MANIFEST_FILE)).unwrap();
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::Interrupted { .. }), "{msg}");
    assert!(
        msg.contains("interrupted write") && msg.contains(DATA_FILE),
        "{msg}"
    );

    // Only a partial data file: a crash while writing the data.
    let partial = tempfile::tempdir().unwrap();
    std::fs::write(partial.path().join(".data.safetensors.partial"), b"half").unwrap();
    let (err, msg) = load_err(partial.path());
    assert!(matches!(err, DatasetError::Interrupted { .. }), "{msg}");
    assert!(msg.contains(".data.safetensors.partial"), "{msg}");

    // A manifest without its data file names the data file.
    let dir = saved(&sample(&spec(false), &[2], "town1"));
    std::fs::remove_file(dir.path().join(DATA_FILE)).unwrap();
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::Io { .. }), "{msg}");
    assert!(msg.contains(DATA_FILE), "{msg}");
}

#[test]
fn manifest_json_errors_give_line_and_column() {
    let dir = saved(&sample(&spec(false), &[2], "town1"));
    let path = dir.path().join(MANIFEST_FILE);
    std::fs::write(&path, "{\n  \"format\": \"ocirl-dataset\",\n  oops\n}\n").unwrap();
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::ManifestJson { .. }), "{msg}");
    assert!(
        msg.contains("manifest.json") && msg.contains("line 3 column 3"),
        "{msg}"
    );

    // A schema error (a misspelt field) also gives its position.
    let dir = saved(&sample(&spec(false), &[2], "town1"));
    edit_manifest(dir.path(), |m| {
        let v = m["transitions"].take();
        m.as_object_mut().unwrap().remove("transitions");
        m["transitons"] = v;
    });
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::ManifestJson { .. }), "{msg}");
    assert!(
        msg.contains("unknown field `transitons`") && msg.contains("line "),
        "{msg}"
    );

    // A truncated manifest.
    let dir = saved(&sample(&spec(false), &[2], "town1"));
    let path = dir.path().join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &text[..text.len() / 2]).unwrap();
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::ManifestJson { .. }), "{msg}");
    assert!(msg.contains("EOF"), "{msg}");
}

#[test]
fn unsupported_format_is_refused() {
    let dir = saved(&sample(&spec(false), &[2], "town1"));
    edit_manifest(dir.path(), |m| {
        m["format_version"] = json!(4);
        m["a_field_from_the_future"] = json!(true);
    });
    let (err, msg) = load_err(dir.path());
    assert!(
        matches!(err, DatasetError::UnsupportedFormat { .. }),
        "{msg}"
    );
    assert!(
        msg.contains("format version 4") && msg.contains("reads versions 1 to 3"),
        "{msg}"
    );
    edit_manifest(dir.path(), |m| m["format_version"] = json!(0));
    let (err, msg) = load_err(dir.path());
    assert!(
        matches!(err, DatasetError::UnsupportedFormat { .. }) && msg.contains("format version 0"),
        "{msg}"
    );

    edit_manifest(dir.path(), |m| m["format"] = json!("something-else"));
    let (err, msg) = load_err(dir.path());
    assert!(
        matches!(err, DatasetError::UnsupportedFormat { .. }),
        "{msg}"
    );
    assert!(msg.contains("`something-else`"), "{msg}");
}

#[test]
fn inconsistent_manifest_is_refused() {
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit); 4] = [
        ("starts at 2, expected 1", |m| {
            m["obs_layout"]["fields"][1]["offset"] = json!(2)
        }),
        ("reward term `speed` appears twice", |m| {
            m["reward"]["terms"][1] = json!("speed")
        }),
        ("not 64 lowercase hex digits", |m| {
            m["data_sha256"] = json!("abc")
        }),
        ("3 episodes for 2 transitions", |m| m["episodes"] = json!(3)),
    ];
    for (needle, edit) in cases {
        let dir = saved(&sample(&spec(false), &[2], "town1"));
        edit_manifest(dir.path(), edit);
        let (err, msg) = load_err(dir.path());
        assert!(matches!(err, DatasetError::InvalidManifest { .. }), "{msg}");
        assert!(
            msg.contains(needle) && msg.contains(MANIFEST_FILE),
            "{needle}: {msg}"
        );
    }
}

#[test]
fn corrupt_or_truncated_data_is_detected() {
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    let path = dir.path().join(DATA_FILE);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::Corrupt { .. }), "{msg}");
    assert!(msg.contains("SHA-256") && msg.contains(DATA_FILE), "{msg}");

    std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::Corrupt { .. }), "{msg}");
    assert!(msg.contains("truncated"), "{msg}");
}

#[test]
fn garbage_safetensors_is_an_error() {
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    let good = std::fs::read(dir.path().join(DATA_FILE)).unwrap();
    let cases: [(&str, Vec<u8>); 4] = [
        ("header too small", b"abc".to_vec()),
        ("invalid header length", {
            let mut b = 1000u64.to_le_bytes().to_vec();
            b.extend_from_slice(b"{}");
            b
        }),
        ("invalid JSON in header", {
            let mut b = 8u64.to_le_bytes().to_vec();
            b.extend_from_slice(b"not json");
            b
        }),
        ("incomplete metadata", good[..good.len() - 4].to_vec()),
    ];
    for (needle, bytes) in cases {
        replace_data(dir.path(), &bytes);
        let (err, msg) = load_err(dir.path());
        assert!(matches!(err, DatasetError::DataFile { .. }), "{msg}");
        assert!(
            msg.contains(needle) && msg.contains(DATA_FILE),
            "{needle}: {msg}"
        );
    }
}

#[test]
fn missing_and_extra_tensors_are_named() {
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        t.retain(|t| t.0 != "rewards" && t.0 != "reward_terms.offroad");
        t.push(("bonus".into(), Dtype::F32, vec![3], vec![0; 12]));
    });
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::TensorSet { .. }), "{msg}");
    assert!(
        msg.contains("missing `reward_terms.offroad`, `rewards`; unexpected `bonus`"),
        "{msg}"
    );

    // A raster in a dataset whose manifest says there is none.
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        t.push(("raster".into(), Dtype::U8, vec![3, 1, 1, 1], vec![0; 3]));
    });
    let (_, msg) = load_err(dir.path());
    assert!(msg.contains("unexpected `raster`"), "{msg}");
}

#[test]
fn wrong_dtypes_are_named() {
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| tensor_mut(t, "episode").1 = Dtype::F32);
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::WrongDtype { .. }), "{msg}");
    assert!(
        msg.contains("`episode` has dtype F32, expected U32"),
        "{msg}"
    );

    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        let obs = tensor_mut(t, "obs");
        obs.1 = Dtype::F64;
        obs.2 = vec![3, 4];
    });
    let (_, msg) = load_err(dir.path());
    assert!(msg.contains("`obs` has dtype F64, expected F32"), "{msg}");
}

#[test]
fn inconsistent_shapes_are_named() {
    // N differs between columns.
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        let a = tensor_mut(t, "actions");
        a.2 = vec![2, 2];
        a.3.truncate(16);
    });
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::WrongShape { .. }), "{msg}");
    assert!(
        msg.contains("`actions` has shape [2, 2], expected [3, 2] (3 transitions in the manifest)"),
        "{msg}"
    );

    // D differs from the layout.
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        let o = tensor_mut(t, "next_obs");
        o.2 = vec![3, 9];
        o.3.extend_from_slice(&[0; 12]);
    });
    let (_, msg) = load_err(dir.path());
    assert!(
        msg.contains("`next_obs` has shape [3, 9], expected [3, 8]")
            && msg.contains("observation layout v3 has 8 values"),
        "{msg}"
    );

    // A raster of another size.
    let dir = saved(&sample(&spec(true), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        let r = tensor_mut(t, "next_raster");
        r.2 = vec![3, 2, 4, 3];
    });
    let (_, msg) = load_err(dir.path());
    assert!(
        msg.contains("`next_raster` has shape [3, 2, 4, 3], expected [3, 2, 3, 4]"),
        "{msg}"
    );
}

#[test]
fn non_finite_values_name_tensor_and_row() {
    let cases: [(&str, usize, f32, &str); 5] = [
        ("obs", 8 * 2 + 5, f32::NAN, "`obs` holds NaN at row 2"),
        ("actions", 3, f32::INFINITY, "`actions` holds inf at row 1"),
        (
            "applied_actions",
            4,
            f32::NAN,
            "`applied_actions` holds NaN at row 2",
        ),
        (
            "rewards",
            2,
            f32::NEG_INFINITY,
            "`rewards` holds -inf at row 2",
        ),
        (
            "reward_terms.steer",
            0,
            f32::NAN,
            "`reward_terms.steer` holds NaN at row 0",
        ),
    ];
    for (name, index, value, needle) in cases {
        let dir = saved(&sample(&spec(false), &[3], "town1"));
        rewrite_tensors(dir.path(), |t| {
            set_f32(&mut tensor_mut(t, name).3, index, value)
        });
        let (err, msg) = load_err(dir.path());
        assert!(matches!(err, DatasetError::NonFinite { .. }), "{msg}");
        assert!(msg.contains(needle), "{needle}: {msg}");
    }
}

#[test]
fn out_of_range_integers_are_refused() {
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| tensor_mut(t, "terminated").3[1] = 2);
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::BadValue { .. }), "{msg}");
    assert!(
        msg.contains("`terminated` at row 1: 2 is not 0 or 1"),
        "{msg}"
    );

    let dir = saved(&sample(&spec(false), &[2, 2], "town1"));
    rewrite_tensors(dir.path(), |t| {
        tensor_mut(t, "episode").3[12..16].copy_from_slice(&5u32.to_le_bytes())
    });
    let (_, msg) = load_err(dir.path());
    assert!(
        msg.contains("`episode` at row 3: episode 5, the manifest records 2 episodes"),
        "{msg}"
    );

    let dir = saved(&sample(&spec(false), &[2, 2], "town1"));
    edit_manifest(dir.path(), |m| m["episodes"] = json!(3));
    // The checksum still matches; the episode column lacks episode 2.
    let (_, msg) = load_err(dir.path());
    assert!(
        msg.contains("only 2 episodes present, the manifest records 3"),
        "{msg}"
    );
}

#[test]
fn actions_outside_the_unit_box_are_refused() {
    for (name, index, value, needle) in [
        (
            "actions",
            1,
            1.5,
            "`actions` at row 0: 1.5 is outside [-1, 1]",
        ),
        (
            "applied_actions",
            4,
            -1.01,
            "`applied_actions` at row 2: -1.01 is outside [-1, 1]",
        ),
    ] {
        let dir = saved(&sample(&spec(false), &[3], "town1"));
        rewrite_tensors(dir.path(), |t| {
            set_f32(&mut tensor_mut(t, name).3, index, value)
        });
        let (err, msg) = load_err(dir.path());
        assert!(matches!(err, DatasetError::BadValue { .. }), "{msg}");
        assert!(
            msg.contains(needle) && msg.contains(DATA_FILE),
            "{needle}: {msg}"
        );
    }
}

/// Rewrites a saved (version 3) dataset as version 1 wrote it: no `applied_actions` column,
/// no `control_dt`, `format_version` 1.
fn as_version_1(dir: &Path) {
    rewrite_tensors(dir, |t| t.retain(|t| t.0 != "applied_actions"));
    edit_manifest(dir, |m| {
        m["format_version"] = json!(1);
        m.as_object_mut().unwrap().remove("control_dt");
    });
}

/// A version 2 manifest has no `control_dt`: it was recorded at the default 20 Hz.
#[test]
fn version_2_reads_as_recorded_at_20_hz() {
    let mut slow = spec(false);
    slow.control_dt = 0.2;
    let dir = saved(&sample(&slow, &[3], "town1"));
    assert_eq!(read_manifest(dir.path()).unwrap().control_dt, 0.2);
    edit_manifest(dir.path(), |m| {
        m["format_version"] = json!(2);
        m.as_object_mut().unwrap().remove("control_dt");
    });
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(back.spec().control_dt, 0.05);
    back.check_compatible(&spec(false)).unwrap();
    let msg = back.check_compatible(&slow).unwrap_err().to_string();
    assert!(
        msg.contains("dataset recorded at a control period of 0.05 s, this environment steps 0.2 s (world.control_dt)"),
        "{msg}"
    );
    // An impossible period is named.
    edit_manifest(dir.path(), |m| m["control_dt"] = json!(0.0));
    let (_, msg) = load_err(dir.path());
    assert!(
        msg.contains("control_dt 0 s is not in [0.001, 1] s"),
        "{msg}"
    );
}

#[test]
fn version_1_loads_with_the_recorded_action_as_the_applied_one() {
    for raster in [false, true] {
        let ds = sample(&spec(raster), &[3, 2], "town1");
        assert_ne!(
            ds.applied_actions(),
            ds.actions(),
            "the sample tells them apart"
        );
        let dir = saved(&ds);
        as_version_1(dir.path());
        let back = Dataset::load(dir.path()).unwrap();
        assert_eq!(back.applied_actions(), ds.actions());
        assert_eq!(back.actions(), ds.actions());
        assert_eq!(back.obs(), ds.obs());
        assert_eq!(back.rewards(), ds.rewards());
        assert_eq!(back.raster(), ds.raster());
        let t = back.get(3).unwrap();
        assert_eq!(t.applied_action, t.action);
        // Saving it again writes the current version, with the column.
        let again = saved(&back);
        assert_eq!(read_manifest(again.path()).unwrap().format_version, 3);
        assert_eq!(Dataset::load(again.path()).unwrap(), back);
    }

    // A version-1 file that has the column contradicts its version.
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    edit_manifest(dir.path(), |m| m["format_version"] = json!(1));
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::TensorSet { .. }), "{msg}");
    assert!(msg.contains("unexpected `applied_actions`"), "{msg}");
}

#[test]
fn version_2_without_applied_actions_is_refused() {
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| t.retain(|t| t.0 != "applied_actions"));
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::TensorSet { .. }), "{msg}");
    assert!(
        msg.contains("missing `applied_actions`") && msg.contains(DATA_FILE),
        "{msg}"
    );

    // The wrong width is named too.
    let dir = saved(&sample(&spec(false), &[3], "town1"));
    rewrite_tensors(dir.path(), |t| {
        let a = tensor_mut(t, "applied_actions");
        a.2 = vec![6, 1];
    });
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::WrongShape { .. }), "{msg}");
    assert!(
        msg.contains("`applied_actions` has shape [6, 1], expected [3, 2]"),
        "{msg}"
    );
}

#[test]
fn compatibility_lists_every_mismatch() {
    let ds = sample(&spec(false), &[2], "town1");
    ds.check_compatible(&spec(false)).unwrap();

    let mut env = spec(true);
    env.obs_layout = layout(4);
    env.vehicle = "truck".into();
    env.control_dt = 0.1;
    env.reward.kind = "shaped".into();
    let err = ds.check_compatible(&env).unwrap_err();
    let DatasetError::Incompatible { mismatches, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(
        mismatches,
        &[
            "dataset recorded with observation layout v3, this environment has v4",
            "dataset recorded with reward `fenjiro2019`, this environment has `shaped`",
            "dataset recorded with no raster, this environment has raster 2x3x4",
            "dataset recorded with vehicle `sedan`, this environment uses `truck`",
            "dataset recorded at a control period of 0.05 s, this environment steps 0.1 s (world.control_dt)",
        ]
    );

    // Same version, other fields; other reward terms.
    let mut env = spec(false);
    env.obs_layout.fields[2].name = "waypoints".into();
    env.reward.terms.pop();
    let msg = ds.check_compatible(&env).unwrap_err().to_string();
    assert!(
        msg.contains("observation layout v3 fields differ: dataset has speed[0..1], rays[1..6], route[6..8], this environment has speed[0..1], rays[1..6], waypoints[6..8]"),
        "{msg}"
    );
    assert!(
        msg.contains("this environment has [speed, other_lane, offroad, collision]"),
        "{msg}"
    );

    // From disk, the message names the directory.
    let dir = saved(&ds);
    let err = Dataset::load_for(dir.path(), &spec(true)).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains(&dir.path().display().to_string()), "{msg}");
    assert!(msg.contains("this environment has raster 2x3x4"), "{msg}");
    Dataset::load_for(dir.path(), &spec(false)).unwrap();
}

#[test]
fn push_checks_each_transition_and_leaves_the_dataset_unchanged_on_error() {
    let mut ds = sample(&spec(true), &[2], "town1");
    let before = ds.clone();
    let good = before.get(1).unwrap();
    let (obs7, terms4, nan_obs) = (vec![0.0; 7], vec![0.0; 4], {
        let mut v = good.obs.to_vec();
        v[4] = f32::NAN;
        v
    });
    let small = vec![0u8; 5];
    let cases: Vec<(TransitionRef<'_>, &str)> = vec![
        (
            TransitionRef { obs: &obs7, ..good },
            "`obs` has 7 values, the observation layout has 8",
        ),
        (
            TransitionRef {
                reward_terms: &terms4,
                ..good
            },
            "4 reward terms, the reward has 5",
        ),
        (
            TransitionRef {
                obs: &nan_obs,
                ..good
            },
            "`obs` holds NaN at index 4",
        ),
        (
            TransitionRef {
                reward: f32::INFINITY,
                ..good
            },
            "`reward` holds inf",
        ),
        (
            TransitionRef {
                applied_action: [f32::NAN, 0.0],
                ..good
            },
            "`applied_action` holds NaN at index 0",
        ),
        (
            TransitionRef {
                applied_action: [0.0, 1.5],
                ..good
            },
            "`applied_action` holds 1.5 at index 1, outside [-1, 1]",
        ),
        (
            TransitionRef {
                action: [-2.0, 0.0],
                ..good
            },
            "`action` holds -2 at index 0, outside [-1, 1]",
        ),
        (
            TransitionRef {
                raster: None,
                ..good
            },
            "`raster` or `next_raster` is missing",
        ),
        (
            TransitionRef {
                next_raster: Some(&small),
                ..good
            },
            "`next_raster` has 5 bytes, raster 2x3x4 has 24",
        ),
        (
            TransitionRef { episode: 2, ..good },
            "episode 2 skips ahead: 1 episodes so far",
        ),
    ];
    for (t, needle) in cases {
        let err = ds.push(t).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with("transition 2: ") && msg.contains(needle),
            "{needle}: {msg}"
        );
        assert_eq!(ds, before);
    }
    ds.push(TransitionRef { episode: 1, ..good }).unwrap();
    assert_eq!((ds.len(), ds.episodes()), (3, 2));

    let mut plain = sample(&spec(false), &[1], "town1");
    let copy = plain.clone();
    let t = copy.get(0).unwrap();
    let raster = vec![0u8; 24];
    let err = plain
        .push(TransitionRef {
            raster: Some(&raster),
            ..t
        })
        .unwrap_err();
    assert!(err.to_string().contains("the spec has none"), "{err}");
}

#[test]
fn invalid_specs_are_refused() {
    let mut s = spec(false);
    s.reward.terms[2] = "off-road".into();
    let err = Dataset::new(s, source("town1")).unwrap_err();
    assert!(err.to_string().contains("`off-road` must be"), "{err}");

    let mut s = spec(false);
    s.obs_layout.fields[0].len = 2;
    let err = Dataset::new(s, source("town1")).unwrap_err();
    assert!(
        err.to_string().contains("`rays` starts at 1, expected 2"),
        "{err}"
    );

    let mut s = spec(false);
    s.obs_layout.fields.clear();
    assert!(Dataset::new(s, source("town1")).is_err());

    let mut s = spec(true);
    s.raster = Some(RasterShape {
        channels: 0,
        height: 3,
        width: 4,
    });
    let err = Dataset::new(s, source("town1")).unwrap_err();
    assert!(err.to_string().contains("zero dimension"), "{err}");
}

#[test]
fn merge_renumbers_episodes_and_keeps_sources() {
    let a = sample(&spec(true), &[2, 3], "town1");
    let b = sample(&spec(true), &[1, 1, 2], "town2");
    let m = Dataset::merge(&[&a, &b]).unwrap();
    assert_eq!((m.len(), m.episodes()), (9, 5));
    assert_eq!(m.episode(), &[0, 0, 1, 1, 1, 2, 3, 4, 4]);
    assert_eq!(&m.obs()[..a.obs().len()], a.obs());
    assert_eq!(&m.obs()[a.obs().len()..], b.obs());
    assert_eq!(m.raster().unwrap().len(), 9 * 24);
    let towns: Vec<&str> = m.sources().iter().map(|s| s.town.as_str()).collect();
    assert_eq!(towns, ["town1", "town2"]);
    let dir = saved(&m);
    assert_eq!(Dataset::load(dir.path()).unwrap(), m);

    let mut other = spec(true);
    other.obs_layout = layout(2);
    let c = sample(&other, &[1], "town1");
    let err = Dataset::merge(&[&a, &c]).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("cannot merge dataset 1 into dataset 0")
            && msg.contains("dataset 1 recorded with observation layout v2, dataset 0 has v3"),
        "{msg}"
    );
    assert!(Dataset::merge(&[]).is_err());
}

#[test]
fn split_is_by_whole_episodes_and_deterministic() {
    let lengths: Vec<usize> = (0..20).map(|e| 1 + e % 4).collect();
    let ds = sample(&spec(false), &lengths, "town1");
    let (train, val) = ds.split_episodes(0.2, 42).unwrap();
    assert_eq!((train.episodes(), val.episodes()), (16, 4));
    assert_eq!(train.len() + val.len(), ds.len());

    // Same seed, same split; the split is a partition of the episodes.
    let (ids_train, ids_val) = split_episode_ids(20, 0.2, 42).unwrap();
    assert_eq!(
        split_episode_ids(20, 0.2, 42).unwrap(),
        (ids_train.clone(), ids_val.clone())
    );
    assert_ne!(split_episode_ids(20, 0.2, 43).unwrap().1, ids_val);
    let mut all: Vec<u32> = ids_train.iter().chain(&ids_val).copied().collect();
    all.sort_unstable();
    assert_eq!(all, (0..20).collect::<Vec<u32>>());
    let (train2, val2) = ds.split_episodes(0.2, 42).unwrap();
    assert_eq!((&train2, &val2), (&train, &val));

    // Each validation episode arrives whole and in order: rows match the source's rows.
    let expected = ds.select_episodes(&ids_val).unwrap();
    assert_eq!(val, expected);
    let source = &ds;
    let rows_of = |e: u32| (0..source.len()).filter(move |&i| source.episode()[i] == e);
    let mut vi = 0;
    for (k, &e) in ids_val.iter().enumerate() {
        for i in rows_of(e) {
            let t = val.get(vi).unwrap();
            assert_eq!(t.obs, ds.get(i).unwrap().obs);
            assert_eq!(t.episode, k as u32);
            vi += 1;
        }
    }
    assert_eq!(vi, val.len());

    // Edge cases.
    assert_eq!(split_episode_ids(5, 0.0, 1).unwrap().1, Vec::<u32>::new());
    assert_eq!(split_episode_ids(5, 1.0, 1).unwrap().0, Vec::<u32>::new());
    assert_eq!(split_episode_ids(5, 0.01, 1).unwrap().1.len(), 1);
    assert_eq!(split_episode_ids(5, 0.99, 1).unwrap().1.len(), 4);
    assert!(split_episode_ids(1, 0.5, 1).is_err());
    assert!(split_episode_ids(5, 1.5, 1).is_err());
    assert!(split_episode_ids(5, f64::NAN, 1).is_err());
    let err = ds.select_episodes(&[20]).unwrap_err();
    assert!(
        err.to_string().contains("episode 20 does not exist"),
        "{err}"
    );
}

/// Pins the split for seed 42 so that a change in the RNG or the algorithm, which would
/// silently move episodes between training and validation, is noticed.
#[test]
fn split_for_a_fixed_seed_is_pinned() {
    let (train, val) = split_episode_ids(10, 0.3, 42).unwrap();
    assert_eq!(val, [1, 5, 7]);
    assert_eq!(train, [0, 2, 3, 4, 6, 8, 9]);
}

/// A save that fails after the data file is in place (here the manifest's temporary name is
/// taken by a directory) leaves no manifest, so the directory reads as an interrupted write,
/// not as the old manifest over the new data.
#[test]
fn failed_overwrite_leaves_an_interrupted_write() {
    let old = sample(&spec(false), &[2], "town1");
    let dir = saved(&old);
    std::fs::create_dir(dir.path().join(".manifest.json.partial")).unwrap();
    let new = sample(&spec(false), &[4], "town2");
    let err = new
        .save(dir.path(), SaveOptions { overwrite: true })
        .unwrap_err();
    assert!(matches!(err, DatasetError::Io { .. }), "{err}");
    assert!(err.to_string().contains(".manifest.json.partial"), "{err}");
    let (err, msg) = load_err(dir.path());
    assert!(matches!(err, DatasetError::Interrupted { .. }), "{msg}");
    assert!(msg.contains(DATA_FILE), "{msg}");
}
