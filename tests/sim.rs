//! The simulator and the dataset layout: determinism, loader round trips, real mesh files, the
//! Python mcap-ros2 reader on simulated recordings.

use crate::common::*;
use evox::config::Config;
use evox::dataset::{Dataset, Split, events_to_packets};
use evox::sim::mesh::{self, IDENTITY, Mesh};
use std::path::Path;

fn files(root: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { stack.push(p) } else { out.push(p.strip_prefix(root).unwrap().to_path_buf()) }
        }
    }
    out.sort();
    out
}

/// The test split of seed 7 at 32x32 in both formats; `--resume` when `resume`. Returns the log.
fn simulate_set(out: &Path, resume: bool) -> String {
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"simulate", &"--preset", &"tiny", &"--per-category", &"10", &"--split", &"test", &"--size", &"32", &"--format", &"both", &"--seed", &"7", &"--out", &out];
    if resume {
        args.push(&"--resume");
    }
    let o = evox(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    stderr(&o)
}

/// Two roots of the same set, written one after the other (the directory holding them first).
fn twin_sets() -> (tempfile::TempDir, std::path::PathBuf, std::path::PathBuf) {
    let dir = tmp();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    simulate_set(&a, false);
    simulate_set(&b, false);
    (dir, a, b)
}

/// Both roots hold the same files, byte for byte; returns their names.
fn assert_same_files(a: &Path, b: &Path) -> Vec<std::path::PathBuf> {
    let names = files(a);
    assert_eq!(names, files(b));
    for f in &names {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{} differs", f.display());
    }
    names
}

/// A set grown in two steps keeps both requests' rows and says how it was made.
#[test]
fn a_second_request_adds_its_rows_and_its_line_to_the_dataset_description() {
    let dir = tmp();
    let root = dir.path().join("set");
    simulate_set(&root, false);
    let o = evox(&[&"simulate", &"--preset", &"tiny", &"--per-category", &"10", &"--split", &"val", &"--size", &"32", &"--seed", &"8", &"--out", &root]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ds = Dataset::open(&root).unwrap();
    assert_eq!((ds.split(Split::Test).count(), ds.split(Split::Val).count()), (13, 13));
    let info: toml::Value = toml::from_str(&std::fs::read_to_string(root.join("evox_dataset.toml")).unwrap()).unwrap();
    assert_eq!(info["seed"].as_integer(), Some(8));
    let requests = info["requests"].as_array().unwrap();
    let made: Vec<_> = requests.iter().map(|r| (r["seed"].as_integer().unwrap(), r["split"].as_str().unwrap().to_string(), r["objects"].as_integer().unwrap())).collect();
    assert_eq!(made, [(7, "test".to_string(), 13), (8, "val".to_string(), 13)]);
}

/// A stopped generation resumed: finished samples are kept as they are, a missing one and one left
/// half written (a `.partial` file) are written again, byte-identical to an uninterrupted run, and
/// the description lists the request once.
#[test]
fn a_resumed_generation_keeps_finished_samples_and_writes_the_rest_as_an_uninterrupted_run_would() {
    let (_dir, whole, resumed) = twin_sets();
    let sample = |root: &Path, synset: &str| root.join(synset).join("evox7_0009");
    // One sample gone, one stopped half way through its events file.
    std::fs::remove_dir_all(sample(&resumed, "02691156")).unwrap();
    let cut = sample(&resumed, "03001627");
    std::fs::rename(cut.join("events.npz"), cut.join("events.npz.partial")).unwrap();
    // A finished one, marked: kept means not rewritten.
    let kept = sample(&resumed, "04379243").join("model_normalized.npz");
    let marked: Vec<u8> = std::fs::read(&kept).unwrap();
    std::fs::write(&kept, b"kept").unwrap();
    let log = simulate_set(&resumed, true);
    assert!(log.contains("11 kept from the earlier run"), "{log}");
    assert_eq!(std::fs::read(&kept).unwrap(), b"kept");
    std::fs::write(&kept, marked).unwrap();
    assert!(!cut.join("events.npz.partial").exists(), "the half-written file was written again");
    assert_same_files(&whole, &resumed);
    let info = std::fs::read_to_string(resumed.join("evox_dataset.toml")).unwrap();
    assert_eq!(info.matches("[[requests]]").count(), 1, "{info}");
}

#[test]
fn same_seed_gives_byte_identical_files_and_the_loader_reads_them_back() {
    let (_dir, a, b) = twin_sets();
    let fa = assert_same_files(&a, &b);
    // 13 test samples x (events.npz, model_normalized.npz, scan.mcap) + the split file + the
    // dataset's description (evox_dataset.toml).
    assert_eq!(fa.len(), 13 * 3 + 2, "{fa:?}");

    let ds = Dataset::open(&a).unwrap();
    // Only the rows of the objects written (the test split of 10 per category).
    assert_eq!(ds.entries.len(), 13);
    assert_eq!(ds.split(Split::Train).count(), 0);
    let info: toml::Value = toml::from_str(&std::fs::read_to_string(a.join("evox_dataset.toml")).unwrap()).unwrap();
    assert_eq!(info["appearance"]["sensors"].to_string(), "[[32, 32, 1.0]]", "--size fixes the sensor");
    assert_eq!(info["appearance"]["threshold"].to_string(), "[0.15, 0.35]");
    assert!(info["ground_truth"].as_str().unwrap().contains("binvox"), "{info}");
    assert_eq!(info["requests"].to_string(), r#"[{ objects = 13, per_category = 10, seed = 7, split = "test" }]"#);
    let test: Vec<_> = ds.split(Split::Test).cloned().collect();
    assert_eq!(test.len(), 13);
    let cats: std::collections::BTreeSet<_> = test.iter().map(|e| e.category().unwrap()).collect();
    assert_eq!(cats.len(), 13);
    let mut cfg = Config::default();
    cfg.frame.size = [16, 16];
    for e in &test {
        let npz = ds.recording(e).unwrap();
        let (npz_events, voxels) = (npz.events, npz.ground_truth.unwrap());
        assert_eq!(npz.sensor, (512, 512)); // .npz files do not record the sensor size
        let rec = evox::dataset::read_recording(&ds.sample_dir(e).join("scan.mcap")).unwrap();
        assert_eq!(rec.sensor, (32, 32));
        assert_eq!(rec.ground_truth.as_deref(), Some(voxels.as_slice()));
        assert!(voxels.iter().filter(|&&v| v == 1).count() > 20);
        // The same events both ways (EVT3 keeps microseconds and orders a microsecond by row).
        let key = |ev: &evox::codec::Event| (ev.t / 1000, ev.y, ev.x, ev.p);
        let (mut x, mut y): (Vec<_>, Vec<_>) = (npz_events.iter().map(key).collect(), rec.events.iter().map(key).collect());
        x.sort();
        y.sort();
        assert_eq!(x, y, "{}", e.model_id);
        // Through the node's own framing code, given the sample's period: one revolution, one scan.
        let framing = cfg.framing().with_revolution(rec.revolution_ns);
        let (scans, report) = evox::framing::scans_offline(&framing, events_to_packets(&rec.events, 32, 32), usize::MAX);
        assert_eq!(scans.len(), 1, "{}", e.model_id);
        assert_eq!(report.decode.events, rec.events.len() as u64);
    }
}

#[test]
fn simulated_recording_reads_with_python_mcap_ros2_and_previews_are_written() {
    let dir = tmp();
    let out = dir.path().join("lamp.mcap");
    let prev = dir.path().join("preview");
    let o = evox(&[&"simulate", &"--out", &out, &"--category", &"lamp", &"--size", &"64", &"--preview", &prev]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json = py("read_mcap.py", &[&out]);
    assert!(json.contains("\"/event_camera/events\": {\"schema\": \"event_camera_msgs/msg/EventPacket\", \"count\": 500}"), "{json}");
    assert!(json.contains("\"/evox/ground_truth\": {\"schema\": \"evox_msgs/msg/VoxelGrid\", \"count\": 1}"), "{json}");
    let pngs: Vec<_> = files(&prev);
    assert_eq!(pngs.len(), 3, "{pngs:?}");
    for p in pngs {
        let img = image::open(prev.join(&p)).unwrap();
        assert!(img.width() > 32, "{}", p.display());
    }
    let info = evox::commands::info(evox::cli::InfoArgs { input: out }).unwrap();
    assert!(info.metadata.iter().any(|(n, kv)| n == "evox.simulation" && kv["category"] == "lamp" && kv["synset"] == "03636649"));
}

/// With stderr a pipe (as in a log file) a progress bar cannot draw: it logs its position, total
/// and rate instead, as often as `--progress-every` says, and not at all with 0.
#[test]
fn progress_is_logged_where_stderr_is_not_a_terminal() {
    let dir = tmp();
    let out = dir.path().join("lamp.mcap");
    let run = |every: &str| {
        let o = evox(&[&"simulate", &"--out", &out, &"--category", &"lamp", &"--size", &"64", &"--progress-every", &every]);
        assert!(o.status.success(), "{}", stderr(&o));
        stderr(&o).lines().filter(|l| l.contains("render steps: ")).map(str::to_string).collect::<Vec<_>>()
    };
    let logged = run("0.005");
    assert!(!logged.is_empty(), "no progress line");
    for line in &logged {
        let rest = line.split("render steps: ").nth(1).unwrap();
        let (done, total) = rest.split(',').next().unwrap().split_once('/').unwrap_or_else(|| panic!("{line}"));
        let (done, total): (u64, u64) = (done.parse().unwrap(), total.parse().unwrap());
        assert!(done <= total, "{line}");
        assert!(line.contains("/s, eta "), "{line}");
    }
    assert!(logged.iter().any(|l| !l.contains(" 0/0,")), "no line once the total was known: {logged:?}");
    assert_eq!(run("0"), Vec::<String>::new());
    let o = evox(&[&"simulate", &"--out", &out, &"--progress-every=-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--progress-every"), "{}", stderr(&o));
}

/// A unit cube as OBJ, OFF, ASCII STL and ASCII PLY text.
fn cube_files(dir: &Path) -> Vec<std::path::PathBuf> {
    let v: [[f64; 3]; 8] = [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.], [0., 0., 1.], [1., 0., 1.], [1., 1., 1.], [0., 1., 1.]];
    // Outward quads.
    let q: [[usize; 4]; 6] = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]];
    let mut obj = String::new();
    let mut off = "OFF\n8 6 0\n".to_string();
    let mut ply = "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n".to_string();
    for p in &v {
        obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
        off += &format!("{} {} {}\n", p[0], p[1], p[2]);
        ply += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    let mut stl = String::from("solid cube\n");
    for f in &q {
        obj += &format!("f {} {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1, f[3] + 1);
        off += &format!("4 {} {} {} {}\n", f[0], f[1], f[2], f[3]);
        ply += &format!("4 {} {} {} {}\n", f[0], f[1], f[2], f[3]);
        for t in [[f[0], f[1], f[2]], [f[0], f[2], f[3]]] {
            stl += "facet normal 0 0 0\nouter loop\n";
            for i in t {
                stl += &format!("vertex {} {} {}\n", v[i][0], v[i][1], v[i][2]);
            }
            stl += "endloop\nendfacet\n";
        }
    }
    stl += "endsolid cube\n";
    let mut out = Vec::new();
    for (name, text) in [("cube.obj", obj), ("cube.off", off), ("cube.stl", stl), ("cube.ply", ply)] {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        out.push(p);
    }
    out
}

#[test]
fn real_mesh_files_load_normalise_and_voxelise_like_primitives() {
    let dir = tmp();
    let mut reference = Mesh::default();
    reference.cuboid([0.0; 3], [0.5; 3], IDENTITY, 1.0);
    let want = reference.voxelize(32);
    assert_eq!(want.iter().filter(|&&v| v == 1).count(), 32 * 32 * 32);
    for f in cube_files(dir.path()) {
        let m = mesh::load(&f).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.voxelize(32), want, "{}", f.display());
    }
    let bad = dir.path().join("bad.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 0 0\n").unwrap();
    assert!(mesh::load(&bad).unwrap_err().to_string().contains("bad.off"));
    assert!(mesh::load(&dir.path().join("x.fbx")).is_err());
}

#[test]
fn real_meshes_scan_into_recordings_that_eval_reads_as_a_folder() {
    // pymeshlab's airplane and cow (OBJ) and pyvista's airplane (PLY), two-sided, as recordings
    // with ground truth; then `evox eval` on the folder reports each file.
    let dir = tmp();
    let recs = dir.path().join("recs");
    std::fs::create_dir_all(&recs).unwrap();
    for (file, up, category) in [("airplane.obj", "y", "airplane"), ("cow.obj", "y", "chair"), ("airplane.ply", "z", "airplane")] {
        let stem = file.replace('.', "_");
        let out = recs.join(format!("{stem}.mcap"));
        let o = evox(&[&"simulate", &"--mesh", &test_mesh(file), &"--up", &up, &"--category", &category, &"--size", &"96", &"--noise", &"clean", &"--out", &out]);
        assert!(o.status.success(), "{}", stderr(&o));
        let rec = evox::dataset::read_recording(&out).unwrap();
        let gt = rec.ground_truth.unwrap();
        let occupied = gt.iter().filter(|&&v| v == 1).count();
        assert!(occupied > 300, "{file}: {occupied} voxels");
        assert!(rec.events.len() > 20_000, "{file}: {} events", rec.events.len());
        // The recorded truth is the loaded mesh's grid (same normalisation, same rule).
        let mut m = mesh::load(&test_mesh(file)).unwrap();
        if up == "z" {
            m = m.rotated(evox::sim::mesh::rotation(0, -std::f64::consts::FRAC_PI_2));
            m.normalise();
        }
        assert_eq!(m.voxelize(32), gt, "{file}");
    }
    let report = dir.path().join("r.json");
    let o = evox(&[&"eval", &"--data", &recs, &"--report", &report]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["samples"], 3);
    assert_eq!(r["threshold_source"], "model", "no val split: the model's stored p*");
    let per: Vec<&String> = r["per_category"].as_object().unwrap().keys().collect();
    assert_eq!(per, ["airplane_obj", "airplane_ply", "cow_obj"]);
}

#[test]
fn a_dataset_request_with_no_objects_is_refused() {
    // 3 per category split 80/10/10 has no test object: exit 2 and nothing written.
    let dir = tmp();
    let out = dir.path().join("none");
    let o = evox(&[&"simulate", &"--preset", &"tiny", &"--per-category", &"3", &"--split", &"test", &"--out", &out]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no test objects"), "{}", stderr(&o));
    assert!(!out.exists());
}

/// One simulated scan of `mesh` on the rig `cfg` (clean sensor, no pose jitter) through the node's
/// framing for `spec`, given the turntable's period: the network inputs of each revolution.
fn rig_inputs(mesh: &Mesh, cfg: &evox::sim::SimConfig, spec: &evox::model::InputSpec) -> Vec<Vec<f32>> {
    let mut events = Vec::new();
    evox::sim::simulate(mesh, cfg, &mut evox::sim::Rng::new(3), |e| events.extend_from_slice(e));
    let framing = spec.framing().with_revolution(Some((cfg.revolution_s * 1e9) as u64));
    let (scans, _) = evox::framing::scans_offline(&framing, events_to_packets(&events, cfg.width, cfg.height), usize::MAX);
    scans.iter().map(|s| evox::model::scan_input(s, spec).unwrap()).collect()
}

/// Mean absolute difference of two inputs over the reference's mean absolute value.
fn relative_l1(a: &[f32], reference: &[f32]) -> f64 {
    let d: f64 = a.iter().zip(reference).map(|(x, y)| f64::from((x - y).abs())).sum();
    d / reference.iter().map(|v| f64::from(v.abs())).sum::<f64>()
}

/// Where in the input the object's edges are, whatever their thickness: each network frame
/// pooled to 16x16 by 4x4 means and scaled to sum 1.
fn edge_layout(input: &[f32], side: usize) -> Vec<f64> {
    let (cells, k) = (16, side / 16);
    input
        .chunks_exact(side * side)
        .flat_map(|frame| {
            let mut p = vec![0f64; cells * cells];
            for (i, &v) in frame.iter().enumerate() {
                p[(i / side / k) * cells + (i % side) / k] += f64::from(v);
            }
            let sum = p.iter().sum::<f64>().max(1e-12);
            p.into_iter().map(move |v| v / sum)
        })
        .collect()
}

/// How far apart two inputs' edge layouts are: the mean over network frames of the L1 distance
/// of the pooled frames (0 = the same layout, 2 = nothing in common).
fn layout_distance(a: &[f32], b: &[f32], side: usize) -> f64 {
    let (la, lb) = (edge_layout(a, side), edge_layout(b, side));
    la.iter().zip(&lb).map(|(x, y)| (x - y).abs()).sum::<f64>() / (a.len() / (side * side)) as f64
}

fn rig(width: u32, height: u32) -> evox::sim::SimConfig {
    evox::sim::SimConfig { width, height, events: evox::sim::EventConfig::CLEAN, jitter_deg: 0.0, render_hz: 1000.0, ..Default::default() }
}

/// Object-centred input: the same object nearer or farther, through a wider or narrower lens, or
/// off the image centre, reaches the network with its edges where they are on the training rig
/// (pooled edge layouts within [`RIG_TOLERANCE`]); the centre crop of the same scans moves them
/// much further.
#[test]
fn object_centred_inputs_match_across_distance_field_of_view_and_offset() {
    use evox::frame::Fit;
    use evox::sim::SimConfig;
    let mesh = evox::sim::Category::Chair.generate(&mut evox::sim::Rng::new(11));
    let object = evox::model::ModelConfig::cpu().input;
    assert_eq!(object.fit, Fit::Object);
    let centre = evox::model::InputSpec { fit: Fit::Crop, ..object.clone() };
    let base = rig(256, 256);
    let (reference, reference_centre) = (&rig_inputs(&mesh, &base, &object)[0], &rig_inputs(&mesh, &base, &centre)[0]);
    let mut failed = Vec::new();
    for (name, cfg) in [
        ("distance 3.2", SimConfig { distance: 3.2, ..base.clone() }),
        ("distance 1.9", SimConfig { distance: 1.9, ..base.clone() }),
        ("FOV 60", SimConfig { fov_deg: 60.0, ..base.clone() }),
        ("FOV 35", SimConfig { fov_deg: 35.0, ..base.clone() }),
        ("offset right", SimConfig { offset: [0.18, 0.0], ..base.clone() }),
        ("offset up left", SimConfig { offset: [-0.12, -0.12], ..base.clone() }),
    ] {
        let side = object.size;
        let (o, c) = (layout_distance(&rig_inputs(&mesh, &cfg, &object)[0], reference, side), layout_distance(&rig_inputs(&mesh, &cfg, &centre)[0], reference_centre, side));
        eprintln!("{name}: object-centred {o:.3}, centre crop {c:.3}");
        if o >= RIG_TOLERANCE || c <= 1.5 * o {
            failed.push(format!("{name}: object-centred {o:.3} (tolerance {RIG_TOLERANCE}), centre crop {c:.3} (should be over 1.5x)"));
        }
    }
    assert!(failed.is_empty(), "{failed:#?}");
}

/// Training's mirror augmentation (`augment_mirror`): a scan's input in the opposite polarity, its
/// frames flipped left-right and in reverse order (`model::mirror_input`), is the input of the
/// mirrored object on the same turntable (lit from the mirrored side), whose label is the mirrored
/// grid. Not exact where a pixel fires both polarities in one window (a frame keeps its last
/// event, which played backwards is the first), so it must be nearer to the simulated input than
/// the same object seen from 5 degrees further round (training's start jitter is 3), and far
/// nearer than the mirror without the time reversal or without the polarity swap.
#[test]
fn a_mirrored_scan_is_the_scan_of_the_mirrored_object() {
    use evox::sim::SimConfig;
    let mesh = evox::sim::Category::Composite.generate(&mut evox::sim::Rng::new(12));
    let mirrored = mesh.mirrored_x();
    // The centre crop is its own mirror image; the object crop of a mirrored scan may move by a
    // pixel (its cells' rounding), which says nothing about the augmentation.
    let spec = evox::model::InputSpec { fit: evox::frame::Fit::Crop, ..evox::model::ModelConfig::cpu().input };
    let partner = spec.mirror_partner().expect("Pos has a partner");
    let base = rig(256, 256);
    let light = base.shading.light;
    let lit_mirrored = SimConfig { shading: evox::sim::render::Shading { light: [-light[0], light[1], light[2]], ..base.shading }, ..base.clone() };
    let truth = &rig_inputs(&mirrored, &lit_mirrored, &spec)[0];
    let input = &rig_inputs(&mesh, &base, &spec)[0];
    let d = |x: &[f32]| relative_l1(x, truth);
    let mirror = d(&evox::model::mirror_input(&rig_inputs(&mesh, &base, &partner)[0], &spec));
    let turned = relative_l1(&rig_inputs(&mesh, &SimConfig { azimuth_deg: 5.0, ..base.clone() }, &spec)[0], input);
    let same_polarity = d(&evox::model::mirror_input(input, &spec));
    let not_reversed = d(&input.chunks_exact(spec.size).flat_map(|row| row.iter().rev().copied()).collect::<Vec<f32>>());
    eprintln!("relative L1 to the mirrored object's input: mirror {mirror:.3}, turned 5 degrees {turned:.3}, same polarity {same_polarity:.3}, not reversed {not_reversed:.3}");
    assert!(mirror < turned, "mirrored input {mirror:.3} off the mirrored object's, more than 5 degrees of turn ({turned:.3})");
    assert!(4.0 * mirror < same_polarity.min(not_reversed), "mirror {mirror:.3} against same polarity {same_polarity:.3} / not reversed {not_reversed:.3}");
    assert_eq!(mirrored.voxelize(32), mesh::mirror_grid_x(&mesh.voxelize(32), 32));
}

/// How far ([`layout_distance`]) object-centred inputs of one object may move when one rig
/// setting does.
const RIG_TOLERANCE: f64 = 0.5;

/// A scan is one revolution whatever the turntable's period, when the period is given.
#[test]
fn the_turntable_period_makes_one_scan_per_revolution_at_any_speed() {
    use evox::sim::SimConfig;
    let mesh = evox::sim::Category::Table.generate(&mut evox::sim::Rng::new(4));
    let spec = evox::model::ModelConfig::cpu().input;
    let base = rig(128, 128);
    let reference = rig_inputs(&mesh, &evox::sim::SimConfig { revolutions: 2, ..base.clone() }, &spec);
    for period in [0.25, 1.0, 2.0] {
        // The same steps per revolution as the 0.5 s scan: only time is stretched.
        let cfg = SimConfig { revolution_s: period, revolutions: 2, render_hz: base.render_hz * 0.5 / period, ..base.clone() };
        let inputs = rig_inputs(&mesh, &cfg, &spec);
        assert_eq!(inputs.len(), 2, "{period} s: two revolutions, two scans");
        for (x, r) in inputs.iter().zip(&reference) {
            let d = relative_l1(x, r);
            eprintln!("{period} s per revolution: {d:.4}");
            assert!(d < 0.05, "{period} s: a revolution's input differs from the 0.5 s one by {d:.3}");
        }
    }
}

/// `scan.revolution_s = "auto"` on simulated turntables: the period is found within 2% after at
/// most 3 revolutions, and the scans it makes match those of the period given by hand.
#[test]
fn the_turntable_period_is_found_in_the_events_and_locked_again_when_it_changes() {
    use evox::sim::SimConfig;
    let mesh = evox::sim::Category::Airplane.generate(&mut evox::sim::Rng::new(8));
    let spec = evox::model::ModelConfig::cpu().input;
    let noisy = |period: f64, revolutions: u32| SimConfig { revolution_s: period, revolutions, render_hz: 500.0 / period, events: evox::sim::EventConfig::NOISY, ..rig(128, 128) };
    let events_of = |cfg: &SimConfig| {
        let mut events = Vec::new();
        evox::sim::simulate(&mesh, cfg, &mut evox::sim::Rng::new(3), |e| events.extend_from_slice(e));
        events
    };
    let auto = evox::framing::FramingConfig { find_revolution: true, ..spec.framing() };
    // The scans of `events` with the period found, and what the lock did.
    let locked = |events: &[evox::codec::Event]| {
        let mut framing = evox::framing::FramingChain::new(&auto, false);
        let mut scans = Vec::new();
        framing.offline_each(events_to_packets(events, 128, 128), |s| {
            scans.push(s);
            std::ops::ControlFlow::Continue(())
        });
        (scans, framing.renderer.first.as_ref().unwrap().report.clone())
    };
    for period in [0.25, 1.0, 2.0] {
        let (scans, lock) = locked(&events_of(&noisy(period, 5)));
        let found = lock.period_ns.unwrap() as f64 * 1e-9;
        eprintln!("{period} s: found {found:.4} s (confidence {:.2}), first lock at {:.3} s, {} scans", lock.confidence, lock.first_lock_ns.unwrap() as f64 * 1e-9, scans.len());
        assert!((found / period - 1.0).abs() < 0.02, "{period} s: found {found} s");
        assert!(lock.first_lock_ns.unwrap() as f64 * 1e-9 <= 3.0 * period, "{period} s: locked after {:?}", lock.first_lock_ns);
        assert!(scans.len() >= 2, "{period} s: {} scans", scans.len());
        // Successive scans start one period apart (the same phase of the turn) and each spans it.
        let step = (scans[1].start_ns - scans[0].start_ns) as f64 * 1e-9;
        assert!((step / period - 1.0).abs() < 0.02, "{period} s: scans {step} s apart");
        let span = (scans[0].end_ns - scans[0].start_ns) as f64 * 1e-9;
        assert!((span / period - 1.0).abs() < 0.02 && scans[1].start_ns == scans[0].end_ns, "{period} s: a scan spans {span} s");
    }
    // One turntable that speeds up half way: 1 s, then 0.6 s per revolution.
    let (slow, fast) = (events_of(&noisy(1.0, 4)), events_of(&noisy(0.6, 6)));
    let offset = slow.last().unwrap().t + 1000;
    let events: Vec<_> = slow.iter().copied().chain(fast.iter().map(|e| evox::codec::Event { t: e.t + offset, ..*e })).collect();
    let (scans, lock) = locked(&events);
    let found = lock.period_ns.unwrap() as f64 * 1e-9;
    eprintln!("1 s then 0.6 s: {} locks, last {found:.4} s, {} scans", lock.locks, scans.len());
    assert!(lock.locks >= 2 && (found / 0.6 - 1.0).abs() < 0.02, "{lock:?}");
}
