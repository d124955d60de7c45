//! Training, resuming, evaluation, serving and rendering through the `evox` binary on a small
//! simulated dataset; the served voxels are read back by the Python mcap-ros2 reader.

use crate::common::*;
use std::path::Path;

/// 13 simulated objects at 64x64 (the CPU model's input size), relabelled 8 train / 3 val / 2 test.
fn small_dataset(root: &Path) {
    let o = evox(&[&"simulate", &"--preset", &"tiny", &"--per-category", &"10", &"--split", &"test", &"--size", &"64", &"--seed", &"3", &"--out", &root]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = root.join("data_split/tiny_data_split.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut out = String::from("synset,model_id,split\n");
    let test_rows = text.lines().skip(1).filter(|l| l.ends_with(",test"));
    for (i, line) in test_rows.enumerate() {
        let split = match i { 0..8 => "train", 8..11 => "val", _ => "test" };
        out.push_str(&format!("{},{split}\n", line.rsplit_once(',').unwrap().0));
    }
    std::fs::write(&csv, out).unwrap();
}

fn metrics_rows(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap().lines().skip(1).map(String::from).collect()
}

#[test]
fn train_resume_eval_serve_and_render() {
    let dir = tmp();
    let (data, model) = (dir.path().join("data"), dir.path().join("model"));
    small_dataset(&data);
    let cfg = dir.path().join("train.toml");
    // augment_mirror: the training split is loaded in Neg mode too, beside the model's Pos.
    std::fs::write(&cfg, format!("preset = \"cpu\"\ndata = {:?}\nout = {:?}\nepochs = 1\nbatch = 4\naugment_mirror = true\n", data, model)).unwrap();

    let o = evox(&[&"train", &"--config", &cfg]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(model.join("model.toml").exists() && model.join("model.bpk").exists());
    let first = metrics_rows(&model);
    assert_eq!(first.len(), 1);
    // --resume continues from the checkpoint: epoch 1 is kept, epoch 2 is added.
    let o = evox(&[&"train", &"--config", &cfg, &"--epochs", &"2", &"--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = metrics_rows(&model);
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert_eq!(rows[0], first[0]);
    assert!(rows[1].starts_with("2,"));
    let manifest = std::fs::read_to_string(model.join("model.toml")).unwrap();
    assert!(manifest.contains("chosen_on = \"val split of"), "{manifest}");

    // Evaluation: p* on val, report on test, JSON + Markdown + PNG.
    let report = dir.path().join("r.json");
    let o = evox(&[&"eval", &"--model", &model, &"--data", &data, &"--report", &report]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for key in ["miou", "fscore", "threshold", "threshold_fscore"] {
        let v = r[key].as_f64().unwrap_or_else(|| panic!("{key} missing: {r}"));
        assert!((0.0..=1.0).contains(&v), "{key} = {v}");
    }
    assert_eq!(r["threshold_source"], "val");
    assert_eq!(r["thresholds"].as_array().unwrap().len(), 36);
    assert_eq!(r["samples"], 2);
    let cats = r["per_category"].as_object().unwrap();
    assert!(!cats.is_empty() && cats.values().all(|c| c["miou"].is_number() && c["fscore"].is_number()), "{r}");
    // p* is the sweep's argmax.
    let sweep = r["thresholds"].as_array().unwrap();
    let top = sweep.iter().map(|p| p["miou"].as_f64().unwrap()).fold(f64::MIN, f64::max);
    let first_best = sweep.iter().find(|p| p["miou"].as_f64().unwrap() == top).unwrap();
    assert_eq!(first_best["threshold"], r["threshold"], "p* is the first argmax of the val sweep");
    assert!(report.with_extension("md").exists() && report.with_extension("png").exists());
    // The same split as mirror images: Neg inputs flipped and reversed, labels mirrored.
    let mirrored = dir.path().join("m.json");
    let o = evox(&[&"eval", &"--model", &model, &"--data", &data, &"--mirror", &"--report", &mirrored]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&mirrored).unwrap()).unwrap();
    assert_eq!((m["samples"].clone(), m["threshold_source"].clone()), (r["samples"].clone(), r["threshold_source"].clone()));
    // Training with augment_mirror cached the training split twice: Pos and Neg inputs.
    let caches: Vec<String> = std::fs::read_dir(data.join(".evox-cache")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.starts_with("train-")).collect();
    assert_eq!(caches.len(), 2, "{caches:?}");
    // A val sample listed but missing: p* falls back to the model's stored one, with a message.
    let csv = data.join("data_split/tiny_data_split.csv");
    let listed = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, format!("{listed}02691156,not_there,val\n")).unwrap();
    let o = evox(&[&"eval", &"--model", &model, &"--data", &data, &"--report", &report]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("not_there") && stderr(&o).contains("stored"), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["threshold_source"], "model");
    std::fs::write(&csv, listed).unwrap();

    // Serving: voxels of a recording with ground truth, read back by the independent Python reader.
    let sample = std::fs::read_dir(data.join("02691156")).unwrap().next().unwrap().unwrap().path().join("scan.mcap");
    let out = dir.path().join("out.mcap");
    let o = evox(&[&"run", &"--input", &sample, &"--model", &model, &"--output", &out]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = stderr(&o);
    assert!(log.contains("IoU") && log.contains("voxel grids       1"), "{log}");
    let j: serde_json::Value = serde_json::from_str(py("read_mcap.py", &[&out]).trim()).unwrap();
    assert_eq!(j["topics"]["/evox/voxels"]["schema"], "evox_msgs/msg/VoxelGrid");
    assert_eq!(j["topics"]["/evox/voxels"]["count"], 1);
    assert_eq!(j["topics"]["/evox/voxels/points"]["schema"], "sensor_msgs/msg/PointCloud2");
    let (g, p) = (&j["first"]["/evox/voxels"], &j["first"]["/evox/voxels/points"]);
    assert_eq!((g["occupancy_len"].as_u64(), g["probability_len"].as_u64()), (Some(32768), Some(32768)));
    assert_eq!(g["occupied"], g["occupied_at_threshold"], "occupancy is the probabilities at p*");
    assert_eq!(p["points"], g["occupied"]);
    assert_eq!(p["fields"], serde_json::json!([["x", 0, 7, 1], ["y", 4, 7, 1], ["z", 8, 7, 1], ["probability", 12, 7, 1]]));
    if let (Some(min), Some(max)) = (p["min"].as_array(), p["max"].as_array()) {
        assert!(min.iter().chain(max).all(|v| v.as_f64().unwrap().abs() < 0.5), "voxel centres inside the unit cube");
    }
    // What RViz and Foxglove draw: a CUBE_LIST of the occupied voxels, and the grid frame in a
    // z-up world frame.
    let m = &j["first"]["/evox/voxels/markers"];
    assert_eq!(j["topics"]["/evox/voxels/markers"]["count"], 1);
    assert_eq!(m["markers"], serde_json::json!([{"type": 6, "action": 0, "ns": "evox_voxels", "points": g["occupied"], "colors": g["occupied"], "scale": [0.03125, 0.03125, 0.03125], "colors_in_range": true}]));
    assert_eq!(m["frame_id"], "evox");
    let h = std::f64::consts::FRAC_1_SQRT_2;
    assert_eq!(j["first"]["/tf_static"]["transforms"], serde_json::json!([["world", "evox", [0.0, 0.0, 0.0], [h, 0.0, 0.0, h]]]));

    // Render: prediction vs ground truth PNGs.
    let png = dir.path().join("png");
    let o = evox(&[&"render", &"--model", &model, &"--input", &data, &"--count", &"2", &"--out", &png]);
    assert!(o.status.success(), "{}", stderr(&o));
    let n = std::fs::read_dir(&png).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png")).count();
    assert_eq!(n, 2);
}

#[test]
fn bad_model_and_train_config_are_named_errors() {
    let dir = tmp();
    let o = evox(&[&"run", &"--model", &dir.path().join("nope")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope"), "{}", stderr(&o));
    let cfg = dir.path().join("t.toml");
    std::fs::write(&cfg, "preset = \"cpu\"\nepochs = 0\n").unwrap();
    let o = evox(&[&"train", &"--config", &cfg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("t.toml"), "{}", stderr(&o));
    std::fs::write(&cfg, "preset = \"huge\"\n").unwrap();
    let o = evox(&[&"train", &"--config", &cfg]);
    assert!(stderr(&o).contains("huge"), "{}", stderr(&o));
    // A corrupt weights file names the file.
    let m = dir.path().join("m");
    std::fs::create_dir_all(&m).unwrap();
    evox::model::Manifest { model: evox::model::ModelConfig::cpu(), threshold: Default::default() }.save(&m).unwrap();
    std::fs::write(m.join("model.bpk"), b"not a burnpack").unwrap();
    let o = evox(&[&"run", &"--model", &m]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("model.bpk"), "{}", stderr(&o));
}


#[test]
fn the_input_cache_is_read_back_and_keyed_by_spec_and_data() {
    use evox::dataset::{Dataset, Split};
    use evox::training::data::SplitLoad;
    let dir = tmp();
    let data = dir.path().join("data");
    small_dataset(&data);
    let ds = Dataset::open(&data).unwrap();
    let spec = evox::model::ModelConfig::cpu().input;
    let load = SplitLoad { ds: &ds, split: Split::Train, spec: &spec, limit: None, workers: 2 };
    let (built, errors) = load.cached(&|| {});
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(built.len(), 8);
    let path = load.cache_path();
    assert!(path.exists(), "{}", path.display());
    // The second load reads the file: a value changed in it comes back.
    let mut bytes = std::fs::read(&path).unwrap();
    let first_value = 16 + 8; // magic + count, then the first sample's length
    bytes[first_value..first_value + 4].copy_from_slice(&1234.5f32.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let (cached, _) = load.cached(&|| {});
    assert_eq!(cached[0].input[0], 1234.5);
    assert_eq!(cached[1..].iter().map(|s| &s.input).collect::<Vec<_>>(), built[1..].iter().map(|s| &s.input).collect::<Vec<_>>());
    assert_eq!(cached.iter().map(|s| &s.target).collect::<Vec<_>>(), built.iter().map(|s| &s.target).collect::<Vec<_>>());
    // Another spec, or a sample file that changed, has another cache file.
    let other = evox::model::InputSpec { time_pool: 4, ..spec.clone() };
    assert_ne!(SplitLoad { spec: &other, ..load }.cache_path(), path);
    let e = ds.split(Split::Train).next().unwrap();
    let file = ds.sample_files(e)[0].clone();
    let text = std::fs::read(&file).unwrap();
    std::fs::write(&file, [text.as_slice(), b"\0"].concat()).unwrap();
    assert_ne!(load.cache_path(), path);
    // A truncated cache is not trusted: it is rebuilt from the samples.
    std::fs::write(&file, &text).unwrap();
    let (_, errors) = load.cached(&|| {});
    assert!(errors.is_empty(), "{errors:?}");
    let now = load.cache_path();
    let whole = std::fs::read(&now).unwrap();
    std::fs::write(&now, &whole[..100]).unwrap();
    let (rebuilt, errors) = load.cached(&|| {});
    assert_eq!(std::fs::read(&now).unwrap(), whole, "rewritten whole");
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(rebuilt.iter().map(|s| &s.input).collect::<Vec<_>>(), built.iter().map(|s| &s.input).collect::<Vec<_>>());
}

/// The VoxelGrids of `topic` in an output MCAP, in order.
fn grids(path: &Path, topic: &str) -> Vec<evox::msgs::VoxelGrid> {
    let file = evox::recording::McapFile::open(path).unwrap();
    file.messages().unwrap().map(|m| m.unwrap()).filter(|m| m.topic() == topic).map(|m| evox::msgs::from_cdr(&m.data).unwrap()).collect()
}

/// A noisy recording of four revolutions through the shipped model: beside every scan's grid the
/// node writes the fused grid, the log-odds mean of the last `fusion.scans` scans' probabilities,
/// with the scan's crop box; the run report gives both mean IoUs against the ground truth.
#[test]
fn the_node_fuses_the_last_revolutions_into_one_grid() {
    let dir = tmp();
    let (rec, out) = (dir.path().join("four.mcap"), dir.path().join("out.mcap"));
    let o = evox(&[&"simulate", &"--category", &"car", &"--seed", &"12", &"--size", &"128", &"--revolutions", &"4", &"--out", &rec]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = evox(&[&"run", &"--input", &rec, &"--output", &out]);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    let (scans, fused) = (grids(&out, "/evox/voxels"), grids(&out, "/evox/voxels/fused"));
    assert_eq!((scans.len(), fused.len()), (4, 4), "{log}");
    let logit = |p: f32| {
        let p = p.clamp(1e-4, 1.0 - 1e-4);
        (p / (1.0 - p)).ln()
    };
    for (k, f) in fused.iter().enumerate() {
        assert_eq!((f.scan_seq, f.scan_end, f.scan_start), (scans[k].scan_seq, scans[k].scan_end, scans[0].scan_start), "the fused grid spans the scans it holds");
        for v in [0, 4000, 16_000, 32_767] {
            let mean = scans[..=k].iter().map(|s| logit(s.probability[v])).sum::<f32>() / (k + 1) as f32;
            let want = 1.0 / (1.0 + (-mean).exp());
            assert!((f.probability[v] - want).abs() < 1e-4, "scan {k} voxel {v}: {} vs {want}", f.probability[v]);
        }
        assert!(f.crop_width > 0 && f.crop_height > 0, "the crop box travels with the grid");
    }
    assert!(log.contains("mean IoU") && log.contains(", fused "), "{log}");
    // Each scan k is the network's look from k quarter turns on, turned back: the same object in
    // the same place (a car: a quarter turn off would put its length across), not the same grid.
    let plain = dir.path().join("plain.mcap");
    let cfg = dir.path().join("plain.toml");
    std::fs::write(&cfg, "[fusion]\nturn_views = false\n").unwrap();
    let o = evox(&[&"run", &"--config", &cfg, &"--input", &rec, &"--output", &plain]);
    assert!(o.status.success(), "{}", stderr(&o));
    let unturned = grids(&plain, "/evox/voxels");
    assert_eq!(scans[0].occupancy, unturned[0].occupancy, "scan 0 is not turned");
    for k in 1..4 {
        assert_ne!(scans[k].probability, unturned[k].probability, "scan {k} is another look");
        let turned = |j| evox::sim::mesh::turn_grid_about_y(&scans[k].probability, 32, j);
        let by_turn: Vec<f64> = (0..4).map(|j| evox::model::metrics::Confusion::of(&turned(j), &unturned[k].occupancy, scans[k].threshold).iou()).collect();
        assert!(by_turn[0] > 0.75, "scan {k}: the turned look overlaps the plain one by {:.3} only", by_turn[0]);
        // Turned back the wrong way, scans 1 and 3 would be half a turn off: a car is nearly the
        // same then (0.84-0.87 against 0.86-0.89 measured), so the margin is small but it is there.
        if k != 2 {
            assert!(by_turn[0] > by_turn[2] + 0.01, "scan {k}: turned back the wrong way? {by_turn:?}");
        }
    }
}

/// The same objects written as recordings and as inputs only: the stored inputs are the
/// recording's inputs through the node's framing to within the 8-bit step, a sample is a small
/// fraction of a recording, and the rig model scores both sets alike.
#[test]
fn the_fast_path_gives_the_recording_paths_inputs_and_the_same_iou() {
    use evox::dataset::{Dataset, Split};
    use evox::training::data::load_sample;
    let dir = tmp();
    let (rec, inp) = (dir.path().join("rec"), dir.path().join("inp"));
    for (root, format) in [(&rec, "mcap"), (&inp, "inputs")] {
        let o = evox(&[&"simulate", &"--preset", &"tiny", &"--per-category", &"10", &"--split", &"test", &"--size", &"160", &"--seed", &"5", &"--format", &format, &"--out", root]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (a, b) = (Dataset::open(&rec).unwrap(), Dataset::open(&inp).unwrap());
    let entries: Vec<_> = a.split(Split::Test).cloned().collect();
    assert_eq!(entries.len(), 13);
    let model = evox::model::Manifest::load(&repo().join("models/rig-training/stage3")).unwrap().model;
    let specs = [model.input.clone(), model.input.mirror_partner().unwrap()];
    let (mut worst, mut sizes) = (0f32, (0u64, 0u64));
    for e in &entries {
        let dir_b = b.sample_dir(e);
        assert!(!dir_b.join("scan.mcap").exists() && !dir_b.join("events.npz").exists(), "no events on disk");
        sizes.0 += std::fs::metadata(a.sample_dir(e).join("scan.mcap")).unwrap().len();
        sizes.1 += ["inputs.npz", "model_normalized.npz", "sample.toml"].iter().map(|f| std::fs::metadata(dir_b.join(f)).unwrap().len()).sum::<u64>();
        for spec in &specs {
            let (x, y) = (load_sample(&a, e, spec).unwrap(), load_sample(&b, e, spec).unwrap());
            assert_eq!(x.target, y.target, "{}: ground truth", e.model_id);
            assert!(x.input.iter().any(|&v| v > 0.1), "{}: a scan with edges", e.model_id);
            worst = x.input.iter().zip(&y.input).map(|(p, q)| (p - q).abs()).fold(worst, f32::max);
        }
    }
    assert!(worst <= 0.5 / 255.0 + 1e-6, "inputs differ by {worst}, more than the 8-bit step");
    assert!(sizes.1 * 4 < sizes.0, "inputs {} bytes against recordings {}", sizes.1, sizes.0);
    let spec_b = specs[1].clone();
    let err = load_sample(&b, &entries[0], &evox::model::InputSpec { size: 32, ..spec_b }).unwrap_err().to_string();
    assert!(err.contains("network inputs only") && err.contains(&entries[0].model_id), "{err}");
    let miou = |root: &Path| {
        let report = root.join("r.json");
        let o = evox(&[&"eval", &"--model", &"models/rig-training/stage3", &"--data", &root, &"--report", &report]);
        assert!(o.status.success(), "{}", stderr(&o));
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        r["miou"].as_f64().unwrap()
    };
    let (m_rec, m_inp) = (miou(&rec), miou(&inp));
    assert!(m_rec > 0.2 && (m_rec - m_inp).abs() <= 0.01, "mIoU {m_rec} from recordings, {m_inp} from inputs");
}

/// `evox train` makes the data its config's `[[generate]]` names, commits the checkpoint's
/// weights, progress and metrics (not the optimiser state) to the repository that holds the
/// run, and a clone of that repository, with nothing but what was committed, makes the data
/// again and goes on from the committed epoch with the optimiser re-warmed.
#[test]
fn train_makes_its_data_commits_its_checkpoint_and_a_clone_goes_on_from_it() {
    let dir = tmp();
    let (origin, clone) = (dir.path().join("origin"), dir.path().join("clone"));
    let git = |at: &Path, args: &[&str]| {
        let o = std::process::Command::new("git").current_dir(at).args(args).output().unwrap();
        assert!(o.status.success(), "git {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    std::fs::create_dir_all(&origin).unwrap();
    git(&origin, &["init", "-q"]);
    std::fs::write(origin.join(".gitignore"), "/data/\nmodels/**/checkpoint/\n").unwrap();
    let cfg = "preset = \"cpu\"\ndata = \"data\"\nout = \"models/run\"\nepochs = 1\nbatch = 4\naugment_mirror = true\n\
               [[generate]]\nseed = 3\nper_category = 10\nsize = 96\n";
    std::fs::write(origin.join("train.toml"), cfg).unwrap();
    let ident = [("GIT_AUTHOR_NAME", "t"), ("GIT_AUTHOR_EMAIL", "t@t"), ("GIT_COMMITTER_NAME", "t"), ("GIT_COMMITTER_EMAIL", "t@t")];
    let train = |at: &Path, extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_evox")).current_dir(at).envs(ident).args(["train", "--config", "train.toml"]).args(extra).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        stderr(&o)
    };
    train(&origin, &["--commit-checkpoints"]);
    git(&origin, &["add", "train.toml", ".gitignore"]);
    git(&origin, &["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "config"]);
    let files = git(&origin, &["ls-files"]);
    for f in ["models/run/checkpoint/model.bpk", "models/run/checkpoint/state.toml", "models/run/metrics.csv"] {
        assert!(files.lines().any(|l| l == f), "{f} not committed: {files}");
    }
    assert!(!files.contains("optim.bpk") && !files.contains("data/"), "{files}");
    assert!(origin.join("models/run/checkpoint/optim.bpk").exists(), "the optimiser state stays on disk");
    assert_eq!(git(&origin, &["log", "--format=%s"]).lines().filter(|l| l.contains("checkpoint after epoch 1")).count(), 1);
    let first = metrics_rows(&origin.join("models/run"));
    git(dir.path(), &["clone", "-q", origin.to_str().unwrap(), clone.to_str().unwrap()]);
    let log = train(&clone, &["--resume", "--epochs", "2"]);
    assert!(log.contains("re-warmed"), "{log}");
    let rows = metrics_rows(&clone.join("models/run"));
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert_eq!(rows[0], first[0], "the committed epoch is kept");
    let data = evox::dataset::Dataset::open(&clone.join("data")).unwrap();
    assert_eq!(data.entries.len(), 130, "the clone made the whole set again");
}
