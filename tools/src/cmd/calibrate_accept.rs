//! `dcspose calibrate accept`: a part's accept threshold calibrated by simulation, not by
//! training (docs/calibration.md). Renders scenes with the part's own mesh and with
//! shapes that are not the part, runs the detection on them exactly as `dcspose
//! estimate --boxes detect` does (raw scores), labels every reported instance by the
//! evaluator (a correct pose of the part under the headline VSD setting, or not), and
//! writes the least raw score that reaches the target precision beside the bank
//! (`obj_XXXXXX.accept.toml`, [`dcspose_engine::calibration`]).
//!
//! The scenes (all with the default sensor model, seeds from `--seed`):
//! - positives: tabletops of the part among five other shapes (the part in most), piles
//!   of the part with two other shapes (repeats, touching, stacked, in a tray);
//! - negatives: tabletops of six other shapes (no part), empty tables and trays, and
//!   tabletops of generated mechanical parts (`--mechanical-negatives`: plates, brackets,
//!   gears, shafts, housings, flanges; the strangers a cell is likelier to hold than
//!   blocky shapes).
//!
//! Every instance of the positives' scenes that is not a correct pose (a wrong pose of
//! the part, a pose on another shape, a near-symmetric flip that VSD rejects) is a
//! negative too.

use std::path::{Path, PathBuf};

use anyhow::{ensure, Context};
use clap::Parser;
use dcspose_bop::mesh_file::{load_mesh, write_ply};
use dcspose_engine::bank::Bank;
use dcspose_engine::calibration::{
    choose_threshold, highest_negative, highest_negative_index, path_beside, strict_threshold,
    Calibration, Evidence, ANCHOR, FORMAT, NEGATIVE_MARGIN,
};
use dcspose_vision::mesh::Units;
use rand::seq::SliceRandom;
use serde_json::Value;

use super::bank::{DEFAULT_MODEL, DEFAULT_ORT_LIB};

/// Arguments of `dcspose calibrate accept`.
#[derive(Debug, clap::Args)]
pub struct AcceptArgs {
    /// The part's bank.
    #[arg(long)]
    pub bank: PathBuf,
    /// The part's mesh: the file the bank was built from (PLY or STL).
    #[arg(long)]
    pub mesh: PathBuf,
    /// Units of the mesh file.
    #[arg(long, default_value = "mm")]
    pub units: Units,
    /// A folder of shapes that are not the part (PLY in mm), e.g.
    /// `../shared/data/random_shapes`.
    #[arg(long)]
    pub negatives: PathBuf,
    /// Tabletop scenes of each kind (piles: half as many; empty work areas three times as
    /// many unless `--empty-scenes` says otherwise).
    #[arg(long, default_value_t = 20)]
    pub scenes: u32,
    /// Seed of the shapes chosen and of the scenes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The precision the accepted instances must reach.
    #[arg(long, default_value_t = 0.995)]
    pub target_precision: f32,
    /// The threshold is never below this raw score (0.55 since session 13: with the
    /// support check, three development parts sat on the old 0.5, where a box-shaped
    /// stranger passed; docs/calibration.md).
    #[arg(long, default_value_t = 0.55)]
    pub floor: f32,
    /// The threshold lies at least this far above the highest negative scoring below it.
    #[arg(long, default_value_t = NEGATIVE_MARGIN)]
    pub margin: f32,
    /// Where to write the calibration [default: beside the bank, `obj_XXXXXX.accept.toml`].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep the rendered scenes and results here (default: a temporary folder, removed).
    #[arg(long)]
    pub work: Option<PathBuf>,
    /// The ONNX extractor the bank was built with.
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// The ONNX Runtime library.
    #[arg(long, default_value = DEFAULT_ORT_LIB)]
    pub ort_lib: PathBuf,
    /// Threads of the detection.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// The point-pair model's cap to calibrate with (0: none). The file records it (or the
    /// trial's cap, `--ppf-cap-trial`), and the engine builds the part's model with the
    /// recorded cap whatever `[pipeline] ppf-max-points` says.
    #[arg(long, default_value_t = 0)]
    pub ppf_max_points: u32,
    /// Rounds of the point-pair voting to calibrate with: the daemon's `[pipeline]
    /// ppf-rounds` (docs/ppf.md "Session 18").
    #[arg(long, default_value_t = dcspose_config::PipelineConfig::default().ppf_rounds)]
    pub ppf_rounds: u32,
    /// A part whose point-pair model has more points than this is calibrated twice, with
    /// and without this cap on its model, and the capped model is kept (recorded in the
    /// file, which the engine then builds the part's model with) when the capped
    /// detections find and accept at least 90 % of the uncapped ones' correct instances:
    /// heavy parts vote faster where the simulation shows it costs them nothing (0: no
    /// trial; docs/calibration.md "A cap per part").
    #[arg(long, default_value_t = 1000)]
    pub ppf_cap_trial: u32,
    /// Generated mechanical parts (`dcspose parts --generate`'s families) in a further
    /// set of `--scenes` negative tabletops (0: none). Their seeds are
    /// [`MECHANICAL_SEEDS`] + `--seed` x 1000 + i, outside the test sets' 900-999.
    #[arg(long, default_value_t = 12)]
    pub mechanical_negatives: u32,
    /// Empty work areas (tables and trays) among the negatives [default: 3 x `--scenes`;
    /// `--scenes` in sessions 20-24, a quarter of it before]. A thin part fitted along an
    /// empty tray's rim is rare in them and was still met on fresh test sets
    /// (docs/calibration.md "What the command does").
    #[arg(long)]
    pub empty_scenes: Option<u32>,
}

/// The first part-generator seed of the calibration's mechanical negatives (test sets
/// use 900-999 and training 100000 and above: docs/synthesis.md).
pub const MECHANICAL_SEEDS: u64 = 50_000;

/// One set of scenes: its name, the ids placed, the layout, scenes, whether it can hold
/// the part.
struct Set {
    name: &'static str,
    ids: Vec<u32>,
    layout: &'static str,
    scenes: u32,
    positive: bool,
}

/// Runs the calibration and writes the file.
pub fn accept(a: AcceptArgs) -> anyhow::Result<()> {
    let bank =
        Bank::open(&a.bank, None).with_context(|| format!("opening {}", a.bank.display()))?;
    let id = bank.info().object_id;
    let tmp;
    let work = match &a.work {
        Some(w) => w.clone(),
        None => {
            tmp = tempfile::tempdir().context("making a temporary folder")?;
            tmp.path().to_path_buf()
        }
    };
    for p in [&work, &a.model, &a.ort_lib, &a.bank] {
        ensure!(
            p.to_str().is_some(),
            "{}: the path must be UTF-8",
            p.display()
        );
    }
    let models = work.join("models");
    std::fs::create_dir_all(&models).with_context(|| format!("creating {}", models.display()))?;
    let mesh =
        load_mesh(&a.mesh, a.units).with_context(|| format!("loading {}", a.mesh.display()))?;
    write_ply(&models.join(format!("obj_{id:06}.ply")), &mesh)?;
    let shapes = pick_shapes(&a.negatives, 13, a.seed)?;
    let mut neg_ids = Vec::new();
    for (i, s) in shapes.iter().enumerate() {
        let nid = id.wrapping_add(1 + i as u32);
        let m =
            load_mesh(s, Units::Millimetre).with_context(|| format!("loading {}", s.display()))?;
        write_ply(&models.join(format!("obj_{nid:06}.ply")), &m)?;
        neg_ids.push(nid);
    }
    let mut mech_ids = Vec::new();
    for i in 0..a.mechanical_negatives {
        let nid = id.wrapping_add(1 + shapes.len() as u32 + i);
        let seed = MECHANICAL_SEEDS + a.seed.wrapping_mul(1000) + u64::from(i);
        let part = dcspose_synth::partgen::generate(seed);
        write_ply(&models.join(format!("obj_{nid:06}.ply")), &part.mesh)?;
        mech_ids.push(nid);
    }
    let banks = work.join("banks");
    std::fs::create_dir_all(&banks)?;
    let link = banks.join(format!("obj_{id:06}.bank"));
    let _ = std::fs::remove_file(&link);
    let target = std::fs::canonicalize(&a.bank)?;
    std::os::unix::fs::symlink(&target, &link)
        .with_context(|| format!("linking {}", link.display()))?;
    let n = a.scenes.max(2);
    let with = |extra: &[u32]| [&[id][..], extra].concat();
    let mut sets = vec![
        Set {
            name: "pos_tabletop",
            ids: with(&neg_ids[0..5]),
            layout: "tabletop",
            scenes: n,
            positive: true,
        },
        Set {
            name: "pos_pile",
            ids: with(&neg_ids[5..7]),
            layout: "pile",
            scenes: n.div_ceil(2),
            positive: true,
        },
        Set {
            name: "neg_tabletop",
            ids: neg_ids[7..13].to_vec(),
            layout: "tabletop",
            scenes: n,
            positive: false,
        },
        Set {
            name: "neg_empty",
            ids: vec![neg_ids[0]],
            layout: "empty",
            // Three times the tabletops (as many in sessions 20-24, a quarter before): a
            // thin part fitted along an empty tray's rim is rare, and 20 frames did not
            // show it as high as fresh test sets did (docs/calibration.md).
            scenes: a.empty_scenes.unwrap_or(3 * n).max(1),
            positive: false,
        },
    ];
    // Last, so that the other sets' seeds do not depend on it.
    if !mech_ids.is_empty() {
        sets.push(Set {
            name: "neg_mechanical",
            ids: mech_ids,
            layout: "tabletop",
            scenes: n,
            positive: false,
        });
    }
    // Every set is rendered first: the detection may run on them twice (a model cap's
    // trial, below).
    let mut images = 0;
    for (k, set) in sets.iter().enumerate() {
        let dir = work.join(set.name);
        let ids = set
            .ids
            .iter()
            .map(u32::to_string)
            .collect::<Vec<_>>()
            .join(",");
        let seed = (a.seed.wrapping_mul(7919).wrapping_add(k as u64)).to_string();
        let scenes = set.scenes.to_string();
        tool(&[
            "synth",
            "--models",
            s(&models),
            "--obj-ids",
            &ids,
            "--layout",
            set.layout,
            "--scenes",
            &scenes,
            "--images-per-scene",
            "1",
            "--seed",
            &seed,
            "--out",
            s(&dir),
        ])?;
        images += set.scenes;
    }
    let run = |cap: u32, tag: &str| detect_sets(&a, &work, &banks, &models, &sets, cap, tag);
    let (mut samples, mut origins) = run(a.ppf_max_points, "")?;
    let mut cap = a.ppf_max_points;
    let mut cap_line = None;
    // A heavy part's model capped: kept where the simulated positives hold.
    let points = |max: u32| -> anyhow::Result<usize> {
        let params = dcspose_vision::ppf::PpfParams {
            max_points: max as usize,
            ..dcspose_engine::policy::ppf_params(&dcspose_config::PipelineConfig::default())
        };
        let d = dcspose_vision::mesh::info::mesh_info(&mesh).map_or(0.0, |i| i.diameter);
        Ok(dcspose_engine::pool::build_model(&mesh, d, params)
            .with_context(|| format!("the point-pair model of {}", a.mesh.display()))?
            .points()
            .len())
    };
    let trial = a.ppf_cap_trial;
    if trial > 0 && (cap == 0 || cap > trial) {
        let full = points(cap)?;
        if full > trial as usize {
            let (capped, capped_origins) = run(trial, &format!(".cap{trial}"))?;
            let (t0, _) = decide(&samples, &a, id, false);
            let (t1, _) = decide(&capped, &a, id, false);
            let tally = |v: &[(f32, bool)], t: f32| {
                let pos = v.iter().filter(|x| x.1).count();
                (v.iter().filter(|x| x.1 && x.0 >= t).count(), pos)
            };
            let ((acc0, pos0), (acc1, pos1)) = (tally(&samples, t0), tally(&capped, t1));
            let keep = cap_holds((acc0, pos0), (acc1, pos1));
            let capped_points = points(trial)?;
            let line = format!(
                "model {full} points; capped at {trial} ({} points): {acc1} of {pos1} correct \
                 accepted against {acc0} of {pos0} without; {} (kept when both counts reach \
                 {:.0} % of the uncapped ones)",
                capped_points,
                if keep { "kept" } else { "not kept" },
                CAP_KEEP * 100.0
            );
            println!("part {id}: {line}");
            if cap_close((acc0, pos0), (acc1, pos1)) {
                eprintln!(
                    "dcspose: warning: part {id}: the cap trial is close (one correct pose \
                     more or less would decide it the other way), and the part's voting time \
                     follows it ({full} against {} model points); calibrate again with twice \
                     the scenes (--scenes {}) to decide",
                    capped_points,
                    2 * a.scenes
                );
            }
            if keep {
                samples = capped;
                origins = capped_origins;
                cap = trial;
            }
            cap_line = Some(line);
        }
    }
    let positives = samples.iter().filter(|x| x.1).count() as u32;
    let negatives = samples.len() as u32 - positives;
    ensure!(
        positives > 0,
        "no correct pose of part {id} among {} reported instances in {images} images: the \
         part cannot be calibrated (is --mesh the bank's mesh, in --units?)",
        samples.len()
    );
    let (threshold, rule) = decide(&samples, &a, id, true);
    let highest_negative = highest_negative(&samples);
    let highest_negative_at = highest_negative_index(&samples).map(|i| origins[i].clone());
    let count = |correct: bool| {
        samples
            .iter()
            .filter(|x| x.1 == correct && x.0 >= threshold)
            .count() as u32
    };
    let cal = Calibration {
        format: FORMAT,
        obj_id: id,
        bank_fingerprint: bank.fingerprint(),
        threshold,
        target_precision: a.target_precision,
        ppf_max_points: Some(cap),
        evidence: Evidence {
            images,
            positives,
            negatives,
            positives_accepted: count(true),
            negatives_accepted: count(false),
            highest_negative,
            highest_negative_at: highest_negative_at.clone(),
            seed: a.seed,
            rule,
            ppf_cap: cap_line,
        },
    };
    let out = a.out.clone().unwrap_or_else(|| path_beside(&a.bank));
    cal.write(&out)?;
    println!(
        "part {id}: threshold {threshold:.3} (confidence {ANCHOR}) from {images} images: \
         {positives} correct instances ({} accepted), {negatives} others ({} accepted, \
         highest {highest_negative:.3}{}); wrote {}",
        cal.evidence.positives_accepted,
        cal.evidence.negatives_accepted,
        highest_negative_at.map_or(String::new(), |at| format!(" in {at}")),
        out.display()
    );
    Ok(())
}

/// A capped model is kept when its correct instances and those accepted both reach this
/// share of the uncapped model's (docs/calibration.md "A cap per part").
pub const CAP_KEEP: f64 = 0.9;

/// Whether a capped model holds: `(accepted, correct)` with the cap against without.
fn cap_holds(without: (usize, usize), with: (usize, usize)) -> bool {
    let reach = |capped: usize, full: usize| capped as f64 >= CAP_KEEP * full as f64;
    reach(with.0, without.0) && reach(with.1, without.1)
}

/// Whether the cap trial's decision ([`cap_holds`]) would go the other way with one
/// correct pose more or less in any of its four counts: the 20 scenes' noise decides it
/// (docs/calibration.md "A cap per part").
fn cap_close(without: (usize, usize), with: (usize, usize)) -> bool {
    let keep = cap_holds(without, with);
    let nudge = |n: usize| [n.saturating_sub(1), n + 1];
    let flips = |w: (usize, usize), c: (usize, usize)| cap_holds(w, c) != keep;
    nudge(with.0).iter().any(|&x| flips(without, (x, with.1)))
        || nudge(with.1).iter().any(|&x| flips(without, (with.0, x)))
        || nudge(without.0)
            .iter()
            .any(|&x| flips((x, without.1), with))
        || nudge(without.1)
            .iter()
            .any(|&x| flips((without.0, x), with))
}

/// Reported instances: (raw score, correct pose) and, in the same order, where each was
/// reported (set, scene, image).
type Labelled = (Vec<(f32, bool)>, Vec<String>);

/// Runs the detection (raw scores, model cap `cap`) on every set of `work` and labels each
/// reported instance (correct pose of the part or not), with where it was reported (set,
/// scene, image); CSVs and JSON get `tag` in their names.
fn detect_sets(
    a: &AcceptArgs,
    work: &Path,
    banks: &Path,
    models: &Path,
    sets: &[Set],
    cap: u32,
    tag: &str,
) -> anyhow::Result<Labelled> {
    let mut samples = Vec::new();
    let mut origins = Vec::new();
    for set in sets {
        let dir = work.join(set.name);
        let csv = work.join(format!("{}{tag}.csv", set.name));
        let threads = a.threads.to_string();
        let cap = cap.to_string();
        let rounds = a.ppf_rounds.to_string();
        tool(&[
            "estimate",
            "--dataset",
            s(&dir),
            "--banks",
            s(banks),
            "--models",
            s(models),
            "--out",
            s(&csv),
            "--boxes",
            "detect",
            "--raw-scores",
            "--refine",
            "icp",
            "--threads",
            &threads,
            "--no-spin",
            "--ppf-max-points",
            &cap,
            "--ppf-rounds",
            &rounds,
            "--model",
            s(&a.model),
            "--ort-lib",
            s(&a.ort_lib),
        ])?;
        let correct = if set.positive {
            let json = work.join(format!("{}{tag}.json", set.name));
            tool(&[
                "eval",
                "--dataset",
                s(&dir),
                "--results",
                s(&csv),
                "--json",
                s(&json),
            ])?;
            correct_keys(&json)?
        } else {
            Vec::new()
        };
        for (key, score) in result_rows(&csv)? {
            let ok = correct
                .iter()
                .any(|(k, sc)| *k == key && (sc - score).abs() < 1e-5);
            samples.push((score, ok));
            origins.push(format!("{} scene {} image {}", set.name, key.0, key.1));
        }
    }
    Ok((samples, origins))
}

/// The threshold of `samples` and its rule line (the strict rule, with a warning when
/// `warn`, where no score reaches the target precision).
fn decide(samples: &[(f32, bool)], a: &AcceptArgs, id: u32, warn: bool) -> (f32, String) {
    match choose_threshold(samples, a.target_precision, a.floor, a.margin) {
        Some(t) => (
            t,
            format!(
                "least raw score with precision >= {} over the instances at or above it, \
                 moved halfway to the next negative below but at least {} above it, \
                 floor {}",
                a.target_precision, a.margin, a.floor
            ),
        ),
        None => {
            let t = strict_threshold(samples, a.floor);
            if warn {
                eprintln!(
                    "dcspose: warning: part {id}: no raw score reaches precision {} (a wrong \
                     pose outscores the correct ones); the threshold {t:.3} lies above every \
                     negative seen, so the part will rarely be ok",
                    a.target_precision
                );
            }
            (
                t,
                format!(
                    "precision {} not reachable: halfway from the highest negative to 1, \
                     floor {}",
                    a.target_precision, a.floor
                ),
            )
        }
    }
}

/// A path as an argument (checked to be UTF-8 at the start).
fn s(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

/// Runs one `dcspose` subcommand in this process.
fn tool(args: &[&str]) -> anyhow::Result<()> {
    let argv = std::iter::once("dcspose").chain(args.iter().copied());
    let cli = super::Cli::try_parse_from(argv).map_err(|e| anyhow::anyhow!("{e}"))?;
    super::run(cli).with_context(|| format!("dcspose {}", args[0]))
}

/// `count` shape files (`*.ply`) of `dir`, chosen by `seed`.
fn pick_shapes(dir: &Path, count: usize, seed: u64) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("ply")))
        .collect();
    files.sort();
    ensure!(
        files.len() >= count,
        "{}: {} PLY shapes, the calibration needs {count}",
        dir.display(),
        files.len()
    );
    let mut rng = dcspose_synth::seeded_rng(seed, 0xCA11, 0);
    files.shuffle(&mut rng);
    files.truncate(count);
    Ok(files)
}

/// `(scene, image, object)` of an estimate.
type Key = (u64, u64, u64);

/// The rows `(key, score)` of a BOP results CSV (the project's reader).
fn result_rows(csv: &Path) -> anyhow::Result<Vec<(Key, f32)>> {
    Ok(dcspose_bop::results::read_results(csv)?
        .into_iter()
        .map(|r| {
            let key = (r.scene_id as u64, r.im_id as u64, r.obj_id as u64);
            (key, r.score as f32)
        })
        .collect())
}

/// The estimates `dcspose eval` matched to a ground-truth instance (`scored[].correct`).
fn correct_keys(json: &Path) -> anyhow::Result<Vec<(Key, f32)>> {
    let text =
        std::fs::read_to_string(json).with_context(|| format!("reading {}", json.display()))?;
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", json.display()))?;
    let list = v["scored"]
        .as_array()
        .with_context(|| format!("{}: no `scored` list", json.display()))?;
    Ok(list
        .iter()
        .filter(|e| e["correct"].as_bool() == Some(true))
        .filter_map(|e| {
            let u = |k: &str| e[k].as_u64();
            Some((
                (u("scene_id")?, u("im_id")?, u("obj_id")?),
                e["score"].as_f64()? as f32,
            ))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Part 3's trials (docs/calibration.md "A cap per part"): `(accepted, correct)`
    /// uncapped, then capped.
    #[test]
    fn the_cap_holds_at_90_percent_and_a_trial_at_its_edge_is_close() {
        // Session 18: 27 of 30 accepted, exactly 90 %: kept, and one fewer would not be.
        assert!(cap_holds((30, 33), (27, 35)));
        assert!(cap_close((30, 33), (27, 35)));
        // Session 19, 20 scenes: 27 against 31 (87 %): not kept; 28 would be.
        assert!(!cap_holds((31, 33), (27, 35)));
        assert!(cap_close((31, 33), (27, 35)));
        // 40 scenes: 31 against 43 (72 %): not kept, and not close.
        assert!(!cap_holds((43, 64), (31, 64)));
        assert!(!cap_close((43, 64), (31, 64)));
        // Fewer correct poses found with the cap fails the trial too.
        assert!(!cap_holds((20, 40), (20, 30)));
        assert!(!cap_close((20, 40), (20, 30)));
        // Well above the bar: kept, not close.
        assert!(cap_holds((20, 30), (20, 30)));
        assert!(!cap_close((20, 30), (20, 30)));
    }
}
