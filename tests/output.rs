//! Nothing lost on the way out: the MCAP output appears under its name only when finished, a
//! write error ends it at its last complete scan (readable), and the other sinks go on.

use crate::common::*;
use crate::transport::{config, finish, grids_of, iox_subscriber, json_lines, offline_grids, spawn, spawn_evox};
use std::process::Command;
use std::time::Duration;

#[test]
fn an_output_on_a_full_device_is_an_error_that_says_the_disk_is_full() {
    let o = evox(&[&"run", &"--output", &"/dev/full"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("/dev/full: writing: No space left on device"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"));
}

/// A paced run is stopped by SIGINT: until then only NAME.partial exists; afterwards NAME is a
/// finished MCAP with every scan completed before the signal, and no .partial is left.
#[test]
fn the_output_appears_under_its_name_only_when_finished_and_sigint_finishes_it() {
    let dir = tmp();
    let out = dir.path().join("out.mcap");
    let partial = dir.path().join("out.mcap.partial");
    let node = spawn_evox(&[&"run", &"--rate", &"1", &"--output", &out]);
    // The first scan ends 0.5 s into the recording; stop after it, before the second (1.0 s).
    wait_until(Duration::from_secs(30), Duration::from_millis(20), || std::fs::read_to_string(node.err.path()).unwrap_or_default().contains("scan 0:"), || "no scan 0".into());
    assert!(partial.exists() && !out.exists(), "while running only the .partial exists");
    assert!(Command::new("kill").args(["-INT", &node.child.id().to_string()]).status().unwrap().success());
    let (ok, _, log) = finish(node, Duration::from_secs(20));
    assert!(ok, "{log}");
    assert!(out.exists() && !partial.exists(), "{log}");
    assert!(log.contains("out.mcap: 1 scan(s)"), "{log}");
    let info = evox(&[&"info", &out]);
    assert!(info.status.success(), "{}", stderr(&info));
    let j: serde_json::Value = serde_json::from_str(py("read_mcap.py", &[&out]).trim()).unwrap();
    assert_eq!(j["topics"]["/evox/voxels"]["count"], 1);
}

/// `--frames` into a 1 MB tmpfs (mounted in a private mount namespace) while ROS 2 and iceoryx2
/// sinks run alongside: the disk fills during the second scan. The run exits 1 within seconds,
/// saying the disk is full and how many scans the file keeps; `evox info` and the Python reader
/// read that file; the iceoryx2 subscriber still gets both grids.
#[test]
fn a_disk_that_fills_keeps_the_complete_scans_readable_and_the_other_sinks_going() {
    let dir = tmp();
    let cfg = config(dir.path(), 69, "full");
    let want = offline_grids(dir.path());
    let sub = iox_subscriber(dir.path(), "full", "sub", 2, 60);
    let disk = dir.path().join("disk");
    std::fs::create_dir(&disk).unwrap();
    let evox_bin = env!("CARGO_BIN_EXE_evox");
    let script = format!(
        "mount -t tmpfs -o size=1000k tmpfs {d} || exit 97\n\
         start=$(date +%s%N)\n\
         {e} run --config {c} --frames --sink mcap,ros2,shm --output {d}/out.mcap\n\
         echo \"exit=$? ms=$(( ($(date +%s%N) - start) / 1000000 ))\"\n\
         ls {d}\n\
         {e} info {d}/out.mcap >&2 && echo info=ok\n\
         {py} tests/py/read_mcap.py {d}/out.mcap\n",
        d = disk.display(),
        e = evox_bin,
        c = cfg.display(),
        py = python().display()
    );
    // Root needs only a mount namespace; anyone else maps itself to root in a user namespace.
    let userns = unsafe { libc::geteuid() } != 0;
    let mut c = Command::new("unshare");
    c.current_dir(repo()).args(if userns { ["-r", "-m"].as_slice() } else { ["-m"].as_slice() }).args(["sh", "-c", &script]);
    let (ok, out, err) = finish(spawn(c), Duration::from_secs(120));
    assert!(!out.contains("exit=97"), "mounting a tmpfs failed (needs root or user namespaces): {err}");
    assert!(ok, "{out}\n{err}");
    println!("{out}");
    let exit = out.lines().find_map(|l| l.strip_prefix("exit=")).unwrap_or_else(|| panic!("{out}\n{err}"));
    let (code, ms) = exit.split_once(" ms=").unwrap();
    eprintln!("disk full run: exit {code} after {ms} ms");
    assert_eq!(code, "1", "{err}");
    assert!(ms.parse::<u64>().unwrap() < 30_000);
    assert!(err.contains("No space left on device") && err.contains("the 1 scan(s) written before it are kept, readable, in"), "{err}");
    assert!(err.contains("voxel grids       2"), "both scans were reconstructed: {err}");
    assert!(out.lines().any(|l| l == "out.mcap") && !out.contains("out.mcap.partial"), "{out}");
    assert!(out.contains("info=ok"), "evox info reads the kept file: {err}");
    let j: serde_json::Value = serde_json::from_str(out.lines().rev().find(|l| l.starts_with('{')).unwrap()).unwrap();
    assert_eq!(j["topics"]["/evox/voxels"]["count"], 1, "{j}");
    assert_eq!(j["grids"]["/evox/voxels"][0][1].as_str(), Some(want[0].1.as_str()), "the kept grid is the offline run's first");
    let (ok, sout, serr) = finish(sub, Duration::from_secs(30));
    assert!(ok, "iox_sub: {sout}\n{serr}");
    assert_eq!(grids_of(&json_lines(&sout), "seq"), want, "iceoryx2 got every grid while the disk was full");
}

/// `kill -9` after the first scan: no file appears under the name asked for; the `.partial` holds
/// the complete first scan, which `evox info` lists before it reports the cut-off end, and which
/// `evox recover` turns into a finished file.
#[test]
fn kill_9_leaves_only_the_partial_file_with_its_complete_scans() {
    let dir = tmp();
    let out = dir.path().join("out.mcap");
    let partial = dir.path().join("out.mcap.partial");
    let mut node = spawn_evox(&[&"run", &"--rate", &"1", &"--output", &out]);
    wait_until(Duration::from_secs(30), Duration::from_millis(20), || std::fs::read_to_string(node.err.path()).unwrap_or_default().contains("scan 0:"), || "no scan 0".into());
    // The sink writes scan 0 just after the log line: killed once the file holds it.
    let voxels_in = |text: &str| text.lines().find(|l| l.trim_start().starts_with("/evox/voxels ")).and_then(|l| l.split_whitespace().nth(2).map(str::to_owned));
    wait_until(Duration::from_secs(30), Duration::from_millis(20), || {
        let info = evox(&[&"info", &partial]);
        voxels_in(&format!("{}{}", String::from_utf8_lossy(&info.stdout), stderr(&info))).as_deref() == Some("1")
    }, || "scan 0 never reached the file".into());
    node.child.kill().unwrap();
    node.child.wait().unwrap();
    assert!(!out.exists() && partial.exists());
    let info = evox(&[&"info", &partial]);
    let text = format!("{}{}", String::from_utf8_lossy(&info.stdout), stderr(&info));
    let voxels = text.lines().find(|l| l.trim_start().starts_with("/evox/voxels ")).unwrap_or_else(|| panic!("{text}"));
    assert_eq!(voxels.split_whitespace().nth(2), Some("1"), "{text}");
    assert!(text.contains("ended in the middle of a record") || info.status.success(), "{text}");

    // `evox recover` finishes a copy that every reader takes, the partial file left as it was.
    let before = std::fs::read(&partial).unwrap();
    let o = evox(&[&"recover", &partial]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&partial).unwrap(), before);
    let info = evox(&[&"info", &out]);
    assert!(info.status.success(), "{}", stderr(&info));
    let text = String::from_utf8_lossy(&info.stdout).into_owned();
    let voxels = text.lines().find(|l| l.trim_start().starts_with("/evox/voxels ")).unwrap_or_else(|| panic!("{text}"));
    assert_eq!(voxels.split_whitespace().nth(2), Some("1"), "{text}");
    let j = py("read_mcap.py", &[&out]);
    assert!(j.contains("evox_msgs/msg/VoxelGrid"), "{j}");
    // It never overwrites.
    assert_eq!(evox(&[&"recover", &partial]).status.code(), Some(2));
}

/// `--split-scans 1 --frames` on the default recording (two scans): a part per scan, each standing
/// alone (its own /tf_static, read by the Python reader) and holding its scan's 100 frames; the
/// frames after the last scan open a part of their own. Together the parts hold, in order, the
/// grids of one file.
#[test]
fn a_split_output_is_parts_that_each_stand_alone_and_together_hold_every_grid() {
    let dir = tmp();
    let want = crate::transport::offline_grids(dir.path());
    assert_eq!(want.len(), 2);
    let out = dir.path().join("split.mcap");
    let o = evox(&[&"run", &"--output", &out, &"--split-scans", &"1", &"--frames"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.starts_with("split")).collect();
    names.sort();
    assert!(names.len() >= 2 && names.iter().enumerate().all(|(i, n)| *n == format!("split_{i}.mcap")), "{names:?}");
    let mut got = Vec::new();
    for (i, n) in names.iter().enumerate() {
        let j: serde_json::Value = serde_json::from_str(py("read_mcap.py", &[&dir.path().join(n)]).trim()).unwrap();
        let grids = j["grids"]["/evox/voxels"].as_array().cloned().unwrap_or_default();
        if i < 2 {
            assert!(stderr(&o).contains(&format!("{n}: 1 scan(s)")), "{}", stderr(&o));
            assert_eq!(grids.len(), 1, "{n}");
            assert_eq!(j["topics"]["/evox/frames"]["count"], 100, "{n}: the frames of its own scan");
            assert_eq!(j["topics"]["/tf_static"]["count"], 1, "{n}");
            assert_eq!(j["first"]["/tf_static"]["transforms"][0][0], "world", "{n}");
        } else {
            assert!(grids.is_empty() && j["topics"]["/evox/frames"]["count"].as_u64().unwrap_or(0) > 0, "{n}: only the frames after the last scan");
        }
        got.extend(grids.iter().map(|g| (g[0].as_u64().unwrap(), g[1].as_str().unwrap().to_string())));
    }
    assert_eq!(got, want);
}
