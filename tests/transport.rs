//! Live transports against independent peers, loopback only and bounded in time: real ROS 2 Jazzy
//! (rclpy on rmw_fastrtps_cpp, tests/ros2/setup.sh) and Eclipse Cyclone DDS (Python `cyclonedds`)
//! for ROS 2, the `iceoryx2` Python bindings for shared memory.

use crate::common::*;
use serde_json::Value;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A node config on its own DDS domain and iceoryx2 service names, so tests can run in parallel.
/// Each test that speaks DDS has a domain of its own among all the integration tests (61-78; shm-only
/// tests take 0); a second test on one domain would see the other's participants and /tf_static.
/// Likewise each test's `tag` (its iceoryx2 services, `evox-test/{tag}/...`) is its own.
pub(crate) fn config(dir: &Path, domain: u32, tag: &str) -> std::path::PathBuf {
    let p = dir.join("node.toml");
    std::fs::write(
        &p,
        format!("[ros2]\ndomain_id = {domain}\nlocalhost_only = true\n\n[shm]\nevents_service = \"evox-test/{tag}/events\"\nvoxels_service = \"evox-test/{tag}/voxels\"\n"),
    )
    .unwrap();
    p
}

/// A child process whose output goes to files (a pipe nobody reads would block a chatty child).
pub(crate) struct Proc {
    pub(crate) child: Child,
    pub(crate) out: tempfile::NamedTempFile,
    pub(crate) err: tempfile::NamedTempFile,
}

pub(crate) fn spawn(mut c: Command) -> Proc {
    let (out, err) = (tempfile::NamedTempFile::new().unwrap(), tempfile::NamedTempFile::new().unwrap());
    c.stdout(Stdio::from(out.reopen().unwrap())).stderr(Stdio::from(err.reopen().unwrap()));
    Proc { child: c.spawn().expect("spawning a peer"), out, err }
}

pub(crate) fn spawn_evox(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Proc {
    let mut c = Command::new(env!("CARGO_BIN_EXE_evox"));
    c.current_dir(repo());
    for a in args {
        c.arg(a);
    }
    spawn(c)
}

pub(crate) fn spawn_py(script: &str, args: &[&dyn AsRef<std::ffi::OsStr>]) -> Proc {
    let mut c = Command::new(python());
    c.current_dir(repo().join("tests/py")).arg(script);
    for a in args {
        c.arg(a);
    }
    spawn(c)
}

/// A peer script run by the ROS 2 Jazzy venv's Python in its environment (tests/ros2/env).
pub(crate) fn spawn_rclpy(script: &str, domain: u32, args: &[&dyn AsRef<std::ffi::OsStr>]) -> Proc {
    let mut c = Command::new(repo().join("tests/ros2/env"));
    c.current_dir(repo()).env("ROS_DOMAIN_ID", domain.to_string()).arg(ros2_python()).arg(repo().join("tests/py").join(script));
    for a in args {
        c.arg(a);
    }
    spawn(c)
}

/// Waits at most `limit` for the process; kills it after that. Returns (success, stdout, stderr).
pub(crate) fn finish(mut p: Proc, limit: Duration) -> (bool, String, String) {
    let t = Instant::now();
    let ok = loop {
        if let Some(status) = p.child.try_wait().unwrap() {
            break status.success();
        }
        if t.elapsed() > limit {
            let _ = p.child.kill();
            let _ = p.child.wait();
            break false;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let read = |f: &tempfile::NamedTempFile| std::fs::read_to_string(f.path()).unwrap_or_default();
    (ok, read(&p.out), read(&p.err))
}

/// A Python iceoryx2 subscriber of `evox-test/{tag}/voxels` that takes `count` grids (at most
/// `timeout_s`), started and subscribed before this returns.
pub(crate) fn iox_subscriber(dir: &Path, tag: &str, name: &str, count: usize, timeout_s: u32) -> Proc {
    let ready = dir.join(format!("{name}.ready"));
    let service = format!("evox-test/{tag}/voxels");
    let p = spawn_py("iox_sub.py", &[&"--count", &count.to_string(), &"--timeout", &timeout_s.to_string(), &"--ready", &ready, &"--service", &service]);
    wait_for(&ready);
    p
}

pub(crate) fn wait_for(path: &Path) {
    wait_until(Duration::from_secs(30), Duration::from_millis(50), || path.exists(), || format!("{} never appeared", path.display()));
}

pub(crate) fn json_lines(s: &str) -> Vec<Value> {
    s.lines().filter(|l| l.starts_with('{')).map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// (scan_seq, occupancy sha256) of every grid `evox run` writes offline for the shipped recording.
pub(crate) fn offline_grids(dir: &Path) -> Vec<(u64, String)> {
    offline_grids_of(dir, "recordings/default.mcap")
}

fn offline_grids_of(dir: &Path, recording: &str) -> Vec<(u64, String)> {
    let out = dir.join("offline.mcap");
    let o = evox(&[&"run", &"--input", &recording, &"--output", &out]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: Value = serde_json::from_str(py("read_mcap.py", &[&out]).trim()).unwrap();
    j["grids"]["/evox/voxels"].as_array().unwrap().iter().map(|g| (g[0].as_u64().unwrap(), g[1].as_str().unwrap().to_string())).collect()
}

pub(crate) fn grids_of(lines: &[Value], seq_key: &str) -> Vec<(u64, String)> {
    lines.iter().filter(|v| v["occupancy_sha256"].is_string()).map(|v| (v[seq_key].as_u64().unwrap(), v["occupancy_sha256"].as_str().unwrap().to_string())).collect()
}

#[test]
fn shm_sink_serves_python_iceoryx2_and_shm_source_takes_its_packets() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "a");
    let want = offline_grids(dir.path());
    assert_eq!(want.len(), 2);
    // Python publishes the recording's packets into evox/events; evox reconstructs from shared
    // memory and publishes VoxelFrame32 on evox/voxels to a Python subscriber.
    let sub = iox_subscriber(dir.path(), "a", "sub", 2, 90);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"shm", &"--idle-timeout", &"3"]);
    let publisher = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--rate", &"1", &"--service", &"evox-test/a/events"]);
    let (ok, out, err) = finish(publisher, Duration::from_secs(60));
    assert!(ok, "iox_pub: {out}\n{err}");
    assert!(out.contains("\"sent\": 1001"), "{out}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    assert!(log.contains("1001 (10229094 bytes), 0 lost"), "{log}");
    let (ok, out, err) = finish(sub, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    let lines = json_lines(&out);
    assert_eq!(grids_of(&lines, "seq"), want, "shared-memory voxels equal the offline run's");
    for v in &lines {
        assert_eq!(v["size"], serde_json::json!([32, 32, 32]));
        assert_eq!(v["occupied"], v["occupied_at_threshold"], "occupancy is probability >= threshold");
    }
}

#[test]
fn a_voxel_service_a_consumer_created_first_with_iceoryx2_defaults_still_serves_it() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "s");
    let ready = dir.path().join("ready");
    let sub = spawn_py("iox_sub.py", &[&"--count", &"2", &"--timeout", &"60", &"--ready", &ready, &"--service", &"evox-test/s/voxels", &"--defaults"]);
    wait_for(&ready);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--sink", &"shm"]);
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    assert!(log.contains("evox-test/s/voxels: the service exists with other settings than evox asks for"), "{log}");
    let (ok, out, err) = finish(sub, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    assert_eq!(grids_of(&json_lines(&out), "seq"), offline_grids(dir.path()));
}

#[test]
fn ros2_replay_into_the_node_reaches_cyclone_and_iceoryx2_byte_identical() {
    let dir = tmp();
    let cfg = config(dir.path(), 61, "b");
    let want = offline_grids(dir.path());
    let (cy_ready, iox_ready) = (dir.path().join("cy"), dir.path().join("iox"));
    let cyclone = spawn_py("cyclone_sub.py", &[&"--domain", &"61", &"--grids", &"2", &"--timeout", &"120", &"--ready", &cy_ready]);
    let iox = spawn_py("iox_sub.py", &[&"--count", &"2", &"--timeout", &"120", &"--ready", &iox_ready, &"--service", &"evox-test/b/voxels"]);
    wait_for(&cy_ready);
    wait_for(&iox_ready);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--sink", &"ros2,shm", &"--idle-timeout", &"4"]);
    std::thread::sleep(Duration::from_secs(1));
    let replay = evox(&[&"replay", &"--to", &"ros2", &"--config", &cfg, &"--rate", &"1.0", &"--start-delay", &"2"]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    assert!(stderr(&replay).contains("1001 packets"), "{}", stderr(&replay));
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    assert!(log.contains("0 lost (seq gaps)") && log.contains("scans             2"), "{log}");
    // A healthy graph: nothing for the user to act on (ROS_DISTRO unset included).
    for (who, text) in [("node", &log), ("replay", &stderr(&replay))] {
        assert!(!text.lines().any(|l| l.contains(" WARN ") || l.contains(" ERROR ")), "{who} warned on a healthy ROS 2 graph: {text}");
    }
    let (ok, out, err) = finish(cyclone, Duration::from_secs(30));
    assert!(ok, "cyclone_sub: {out}\n{err}");
    let lines = json_lines(&out);
    assert_eq!(grids_of(&lines, "scan_seq"), want, "Cyclone DDS got the offline run's grids");
    let clouds: Vec<&Value> = lines.iter().filter(|v| v["type"] == "PointCloud2").collect();
    assert_eq!(clouds.len(), 2);
    for (c, g) in clouds.iter().zip(lines.iter().filter(|v| v["type"] == "VoxelGrid")) {
        assert_eq!(c["points"], g["occupied"]);
        assert_eq!(c["fields"], serde_json::json!([["x", 0, 7, 1], ["y", 4, 7, 1], ["z", 8, 7, 1], ["probability", 12, 7, 1]]));
        assert!(c["max_abs"].as_f64().unwrap() < 0.5);
        // Occupied voxels are those at or above p*, so their probabilities are too.
        assert!(c["min_probability"].as_f64().unwrap() >= g["threshold"].as_f64().unwrap() - 1e-6, "{c} {g}");
    }
    let (ok, out, err) = finish(iox, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    assert_eq!(grids_of(&json_lines(&out), "seq"), want, "iceoryx2 got the offline run's grids");
}

#[test]
fn cyclone_event_publisher_feeds_the_ros2_source() {
    let dir = tmp();
    let cfg = config(dir.path(), 62, "c");
    let out = dir.path().join("live.mcap");
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--idle-timeout", &"3", &"--output", &out]);
    let publisher = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"62", &"--rate", &"2", &"--start-delay", &"3"]);
    let (ok, pout, perr) = finish(publisher, Duration::from_secs(60));
    assert!(ok, "cyclone_pub: {pout}\n{perr}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    assert!(log.contains("packets           1001 (10229094 bytes), 0 lost"), "{log}");
    assert!(log.contains("events            2138950"), "{log}");
    let j: Value = serde_json::from_str(py("read_mcap.py", &[&out]).trim()).unwrap();
    let got: Vec<(u64, String)> = j["grids"]["/evox/voxels"].as_array().unwrap().iter().map(|g| (g[0].as_u64().unwrap(), g[1].as_str().unwrap().to_string())).collect();
    assert_eq!(got, offline_grids(dir.path()));
}

#[test]
fn a_publisher_with_the_drivers_best_effort_qos_feeds_the_ros2_source() {
    let dir = tmp();
    let cfg = config(dir.path(), 67, "q");
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--idle-timeout", &"3", &"--no-model"]);
    let publisher = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"67", &"--rate", &"2", &"--start-delay", &"3", &"--qos", &"driver"]);
    let (ok, pout, perr) = finish(publisher, Duration::from_secs(60));
    assert!(ok, "cyclone_pub: {pout}\n{perr}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    // Best effort may lose a packet on a busy machine; every loss is a counted seq gap.
    let line = log.lines().find(|l| l.trim_start().starts_with("packets ")).unwrap_or_else(|| panic!("{log}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let (got, lost): (u64, u64) = (words[1].parse().unwrap(), words[4].parse().unwrap());
    assert!(got >= 950, "{line}");
    assert_eq!(got + lost, 1001, "{line}");
}

#[test]
fn a_reader_that_cannot_match_the_publisher_says_why_by_topic_and_qos() {
    let dir = tmp();
    let cfg = config(dir.path(), 68, "r");
    let strict = dir.path().join("strict.toml");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("[ros2]", "[ros2]\nevents_reliability = \"reliable\"");
    std::fs::write(&strict, text).unwrap();
    let node = spawn_evox(&[&"run", &"--config", &strict, &"--source", &"ros2", &"--idle-timeout", &"3", &"--no-model"]);
    let publisher = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"68", &"--rate", &"1", &"--start-delay", &"6", &"--qos", &"driver"]);
    let (ok, pout, perr) = finish(publisher, Duration::from_secs(60));
    assert!(ok, "cyclone_pub: {pout}\n{perr}");
    assert!(Command::new("kill").args(["-INT", &node.child.id().to_string()]).status().unwrap().success());
    let (_, _, log) = finish(node, Duration::from_secs(30));
    assert!(log.contains("/event_camera/events: 1 publisher(s), none with a QoS evox's reader can match: the publisher is best-effort and the reader reliable"), "{log}");
    assert!(log.contains("packets           0 "), "{log}");
}

#[test]
fn ctrl_c_stops_a_live_node_cleanly_with_final_counters() {
    let dir = tmp();
    let cfg = config(dir.path(), 63, "d");
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--sink", &"ros2,shm"]);
    std::thread::sleep(Duration::from_secs(3));
    let pid = node.child.id().to_string();
    assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
    let (ok, _, log) = finish(node, Duration::from_secs(20));
    assert!(ok, "{log}");
    assert!(log.contains("evox run:") && log.contains("packets           0"), "{log}");
}

#[test]
fn a_flooding_shm_source_under_drop_oldest_never_blocks_and_counts() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "e");
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--overload", &"drop-oldest", &"--idle-timeout", &"3"]);
    std::thread::sleep(Duration::from_millis(1500));
    let replay = evox(&[&"replay", &"--to", &"shm", &"--config", &cfg, &"--rate", &"10", &"--start-delay", &"0.5"]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    // Every packet the publisher sent was either processed or counted as dropped.
    let line = log.lines().find(|l| l.trim_start().starts_with("packets   ")).unwrap_or_else(|| panic!("{log}"));
    let nums: Vec<u64> = line.split(|c: char| !c.is_ascii_digit()).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect();
    let drops = log.lines().find(|l| l.contains("overload drops")).unwrap();
    let dropped: u64 = drops.split(|c: char| !c.is_ascii_digit()).find(|s| !s.is_empty()).unwrap().parse().unwrap();
    assert_eq!(nums[0] + dropped, 1001, "packets processed + dropped by the policy = sent: {line} / {drops}");
}

#[test]
fn a_driver_that_stalls_and_restarts_and_subscribers_that_come_and_go() {
    let dir = tmp();
    let cfg = config(dir.path(), 64, "f");
    let want = offline_grids(dir.path());
    let shas = |g: &[(u64, String)]| g.iter().map(|(_, s)| s.clone()).collect::<Vec<_>>();
    // An iceoryx2 subscriber that leaves after the first grid.
    let first_ready = dir.path().join("first");
    let first = spawn_py("iox_sub.py", &[&"--count", &"1", &"--timeout", &"60", &"--ready", &first_ready, &"--service", &"evox-test/f/voxels"]);
    wait_for(&first_ready);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"ros2,shm", &"--idle-timeout", &"10"]);
    let replay = evox(&[&"replay", &"--to", &"shm", &"--config", &cfg, &"--start-delay", &"1"]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    let (ok, out, err) = finish(first, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    assert_eq!(grids_of(&json_lines(&out), "seq"), want[..1]);
    // The driver has gone and the node waits; a ROS 2 subscriber (Cyclone DDS) joins; then the
    // driver comes back with its seq and clock starting over.
    let cy_ready = dir.path().join("cy");
    let cyclone = spawn_py("cyclone_sub.py", &[&"--domain", &"64", &"--grids", &"2", &"--timeout", &"90", &"--ready", &cy_ready]);
    wait_for(&cy_ready);
    let replay = evox(&[&"replay", &"--to", &"shm", &"--config", &cfg, &"--start-delay", &"2"]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    assert!(log.contains("packets           2002 (20458188 bytes), 0 lost"), "{log}");
    assert!(log.contains("stream restarts   1") && log.contains("scans             4, 2 trailing frames dropped"), "{log}");
    let (ok, out, err) = finish(cyclone, Duration::from_secs(30));
    assert!(ok, "cyclone_sub: {out}\n{err}");
    let got = grids_of(&json_lines(&out), "scan_seq");
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [3, 4], "the restarted stream begins at the scan after the partial one");
    assert_eq!(shas(&got), shas(&want), "the restarted driver's scans reconstruct as the offline run's");
}

/// Waits until the process has printed a line containing `needle` on stdout.
fn wait_for_output(p: &Proc, needle: &str) {
    wait_until(Duration::from_secs(30), Duration::from_millis(50), || std::fs::read_to_string(p.out.path()).unwrap_or_default().contains(needle), || format!("no {needle:?} on stdout"));
}

#[test]
fn evox_listen_hears_the_node_on_both_transports() {
    let dir = tmp();
    let cfg = config(dir.path(), 65, "g");
    // (seq, occupied voxels) of the offline run, from its log.
    let o = evox(&[&"run", &"--output", &dir.path().join("offline.mcap")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let want: Vec<(u64, u64)> = stderr(&o)
        .lines()
        .filter_map(|l| {
            let (seq, rest) = l.split_once("scan ")?.1.split_once(": ")?;
            Some((seq.parse().ok()?, rest.split_once(" occupied voxels")?.0.parse().ok()?))
        })
        .collect();
    assert_eq!(want.len(), 2, "{}", stderr(&o));
    let listeners: Vec<Proc> = ["shm", "ros2"].iter().map(|t| spawn_evox(&[&"listen", &"--from", t, &"--config", &cfg, &"--count", &"2", &"--timeout", &"60"])).collect();
    for l in &listeners {
        wait_for_output(l, "listening");
    }
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"ros2,shm", &"--idle-timeout", &"3"]);
    let replay = evox(&[&"replay", &"--to", &"shm", &"--config", &cfg, &"--start-delay", &"3"]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    for l in listeners {
        let (ok, out, err) = finish(l, Duration::from_secs(30));
        assert!(ok, "evox listen: {out}\n{err}");
        let got: Vec<(u64, u64)> = json_lines(&out).iter().filter(|v| v["seq"].is_u64()).map(|v| (v["seq"].as_u64().unwrap(), v["occupied"].as_u64().unwrap())).collect();
        assert_eq!(got, want, "{out}");
    }
}

#[test]
fn ctrl_c_ends_a_paced_replay_waiting_across_a_jump_in_log_time_within_a_second() {
    use evox::codec::{Event, Evt3Encoder};
    use evox::msgs::{EventPacket, Header};
    let dir = tmp();
    let f = dir.path().join("jump.mcap");
    {
        let mut w = evox::recording::McapWriter::create(&f).unwrap();
        let ch = w.channel::<EventPacket>("/event_camera/events").unwrap();
        let mut enc = Evt3Encoder::new();
        for (seq, log_ns) in [(1u64, 1_000_000u64), (2, 2_000_000), (3, 1_000_000 * 1_000_000_000)] {
            let mut events = Vec::new();
            enc.encode(&[Event { t: seq * 1_000_000, x: 1, y: 1, p: true }], &mut events);
            let p = EventPacket { header: Header::default(), height: 48, width: 64, seq, time_base: 0, encoding: "evt3".into(), is_bigendian: false, events: events.into() };
            w.write(ch, log_ns, &p).unwrap();
        }
        w.finish().unwrap();
    }
    let node = spawn_evox(&[&"run", &"--input", &f, &"--rate", &"1", &"--no-model"]);
    std::thread::sleep(Duration::from_secs(2));
    let pid = node.child.id().to_string();
    let asked = Instant::now();
    assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
    // A pacer that slept through the jump would still be asleep when finish kills it.
    let (ok, _, log) = finish(node, Duration::from_secs(30));
    assert!(ok, "no clean exit {:?} after SIGINT: {log}", asked.elapsed());
    assert!(log.contains("evox run:") && log.contains("packets           2 "), "{log}");
}

/// Two cameras on one domain, each with its own evox in its namespace, between real ROS 2 Jazzy
/// nodes: rclpy drivers publishing with metavision_driver's QoS, one rclpy subscriber of every
/// output. Each namespace gets exactly the grids of its own recording's offline run.
#[test]
fn two_evox_nodes_between_real_ros2_nodes_keep_their_cameras_apart() {
    cameras_between_real_ros2_nodes(78, Nodes::OnePerCamera);
}

#[test]
fn one_evox_node_of_two_cameras_between_real_ros2_nodes_keeps_them_apart() {
    cameras_between_real_ros2_nodes(77, Nodes::OneForBoth);
}

/// How the cameras of [`cameras_between_real_ros2_nodes`] are served.
#[derive(Clone, Copy, PartialEq)]
enum Nodes {
    /// An evox process per camera, each in the camera's namespace (`ros2.namespace`).
    OnePerCamera,
    /// One evox process with a `[[cameras]]` entry per camera, one model for both.
    OneForBoth,
}

/// Each camera's recording reconstructed offline on its own, in a folder of the camera's name.
fn offline_grids_per_camera(dir: &std::path::Path, cams: &[(&str, &str)]) -> Vec<Vec<(u64, String)>> {
    cams.iter().map(|(cam, rec)| {
        let d = dir.join(cam);
        std::fs::create_dir_all(&d).unwrap();
        offline_grids_of(&d, rec)
    }).collect()
}

/// Until `sub` (rclpy_sub.py) reports no topic under `prefix` without a publisher, or has matched
/// every topic.
fn wait_for_publishers(sub: &Proc, prefix: &str, matched: &Path) {
    let lines = || json_lines(&std::fs::read_to_string(sub.out.path()).unwrap_or_default());
    let has_them = || {
        let lines = lines();
        let last = lines.iter().rev().find_map(|v| v["waiting"]["topics_without_publisher"].as_array());
        matched.exists() || last.is_some_and(|l| !l.iter().any(|t| t.as_str().is_some_and(|t| t.starts_with(prefix))))
    };
    wait_until(Duration::from_secs(60), Duration::from_millis(100), has_them, || {
        format!("rclpy never saw the topics under {prefix}: {}", lines().iter().map(Value::to_string).collect::<Vec<_>>().join("\n"))
    });
}

/// Two cameras' drivers (rclpy publishers in /cam1 and /cam2) into evox, and an rclpy subscriber
/// of both cameras' outputs: each camera's grids are its own recording's, as offline.
fn cameras_between_real_ros2_nodes(domain: u32, nodes: Nodes) {
    let dir = tmp();
    let cams = [("cam1", "recordings/default.mcap"), ("cam2", "recordings/car.mcap")];
    let want = offline_grids_per_camera(dir.path(), &cams);
    assert_ne!(want[0], want[1], "the two recordings must reconstruct differently for the test to mean anything");
    let (ready, matched) = (dir.path().join("ready"), dir.path().join("matched"));
    let sub = spawn_rclpy("rclpy_sub.py", domain, &[&"--expect", &format!("/cam1={}", want[0].len()), &"--expect", &format!("/cam2={}", want[1].len()), &"--timeout", &"150", &"--ready", &ready, &"--matched", &matched]);
    wait_for(&ready);
    let ros2 = format!("[ros2]\ndomain_id = {domain}\nlocalhost_only = true\nlinger_ms = 3000\n");
    let node = |name: &str, toml: String| {
        let cfg = dir.path().join(format!("{name}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--sink", &"ros2", &"--idle-timeout", &"4"])
    };
    // The grid frame of each camera: the node's own frame_id, or under one node the camera's name before it.
    // One evox process after the other, each once the subscriber has its topics: started together,
    // the running Fast DDS subscriber once never matched one process's writers under CI load.
    let (nodes, frame_of): (Vec<Proc>, fn(&str) -> String) = match nodes {
        Nodes::OnePerCamera => (cams.iter().map(|(cam, _)| {
            let n = node(cam, format!("{ros2}namespace = \"/{cam}\"\n\n[output]\nframe_id = \"{cam}_grid\"\n"));
            wait_for_publishers(&sub, &format!("/{cam}/"), &matched);
            n
        }).collect(), |cam| format!("{cam}_grid")),
        Nodes::OneForBoth => (vec![node("both", format!("{ros2}\n[output]\nframe_id = \"grid\"\n\n[[cameras]]\nname = \"cam1\"\n\n[[cameras]]\nname = \"cam2\"\n"))], |cam| format!("{cam}/grid")),
    };
    // The outputs are volatile, as ROS 2's default: the drivers start once the subscriber has them.
    wait_until(Duration::from_secs(60), Duration::from_millis(50), || matched.exists(), || {
        format!("rclpy never saw the evox topics: {}", std::fs::read_to_string(sub.out.path()).unwrap_or_default())
    });
    // `ros2 node list` as a user would run it, while both nodes wait for their drivers.
    let graph = spawn_rclpy("rclpy_graph.py", domain, &[&"--node", &"/cam1/evox", &"--node", &"/cam1/evox_events", &"--node", &"/cam2/evox", &"--node", &"/cam2/evox_events", &"--timeout", &"30"]);
    let (ok, gout, gerr) = finish(graph, Duration::from_secs(60));
    assert!(ok, "rclpy's graph lacks an evox node: {gout}\n{gerr}");
    let drivers: Vec<Proc> = cams.iter().map(|(cam, rec)| spawn_rclpy("rclpy_pub.py", domain, &[&repo().join(rec), &"--namespace", &format!("/{cam}"), &"--wait-subscriber", &"60"])).collect();
    for d in drivers {
        let (ok, out, err) = finish(d, Duration::from_secs(90));
        assert!(ok && out.contains("\"sent\": "), "rclpy_pub: {out}\n{err}");
    }
    let mut logs = String::new();
    for n in nodes {
        let (ok, _, log) = finish(n, Duration::from_secs(60));
        logs.push_str(&log);
        assert!(ok, "{log}");
    }
    for (cam, _) in &cams {
        assert!(logs.contains(&format!("ROS 2 /{cam}/evox/voxels, /{cam}/evox/voxels/points, /{cam}/evox/voxels/markers")), "{logs}");
    }
    assert_eq!(logs.matches(" 0 lost (seq gaps)").count(), 2, "a report per camera, and best effort on loopback lost no packet: {logs}");
    let (ok, out, err) = finish(sub, Duration::from_secs(30));
    assert!(ok, "rclpy_sub: {out}\n{err}\nnodes: {logs}");
    let lines = json_lines(&out);
    for (k, (cam, _)) in cams.iter().enumerate() {
        let ns = format!("/{cam}");
        let mine = |t: &str| lines.iter().filter(|v| v["type"] == t && v["ns"] == ns.as_str()).collect::<Vec<_>>();
        // Fast DDS' reader has been seen to hand samples from RustDDS' writer over a second time on
        // a busy machine (the same scans, the same bytes, after the others: a re-match resending
        // the writer's history, we think). Such copies are counted and shown, then set aside; a
        // grid that differs is never set aside.
        fn once<'a>(ns: &str, v: Vec<&'a Value>) -> Vec<&'a Value> {
            let mut first: Vec<&Value> = Vec::new();
            for m in &v {
                if !first.contains(m) {
                    first.push(m);
                }
            }
            if first.len() < v.len() {
                eprintln!("{ns}: {} repeated deliveries", v.len() - first.len());
            }
            first
        }
        let grids = once(&ns, mine("VoxelGrid"));
        let got: Vec<(u64, String)> = grids.iter().map(|v| (v["scan_seq"].as_u64().unwrap(), v["occupancy_sha256"].as_str().unwrap().to_string())).collect();
        assert_eq!(got, want[k], "{ns} got its own recording's grids, as offline");
        let (clouds, markers) = (once(&ns, mine("PointCloud2")), once(&ns, mine("Marker")));
        assert_eq!((clouds.len(), markers.len()), (grids.len(), grids.len()));
        for ((g, c), m) in grids.iter().zip(&clouds).zip(&markers) {
            for v in [g, c, m] {
                assert_eq!(v["frame_id"], frame_of(cam).as_str());
            }
            assert_eq!(c["points"], g["occupied"]);
            assert_eq!((m["points"].clone(), m["colors"].clone()), (g["occupied"].clone(), g["occupied"].clone()));
            assert_eq!((m["marker_type"].as_i64(), m["action"].as_i64(), m["marker_ns"].as_str()), (Some(6), Some(0), Some("evox_voxels")));
            assert_eq!(m["scale"], serde_json::json!([0.03125, 0.03125, 0.03125]));
            assert!(m["colors_in_range"].as_bool().unwrap() && m["max_abs"].as_f64().unwrap() < 0.5, "{m}");
        }
        let tf: Vec<&Value> = lines.iter().filter(|v| v["type"] == "tf_static" && v["child"] == frame_of(cam).as_str()).collect();
        assert_eq!(tf.len(), 1, "{out}");
        assert_eq!(tf[0]["parent"], "world");
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert_eq!(tf[0]["rotation"], serde_json::json!([h, 0.0, 0.0, h]), "y up to z up");
    }
}

#[test]
fn a_clean_run_with_every_sink_prints_no_error_line() {
    // RustDDS reports the expected parts of closing a participant as errors; the node filters
    // them once its DDS entities close, so that an ERROR line always means something went wrong.
    let dir = tmp();
    let cfg = config(dir.path(), 74, "quiet");
    let out = dir.path().join("out.mcap");
    let o = evox(&[&"run", &"--config", &cfg, &"--sink", &"mcap,ros2,shm", &"--output", &out, &"--log", &"info"]);
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(o.status.success(), "{log}");
    assert!(out.exists() && log.contains("voxel grids") && log.contains("ROS 2"), "{log}");
    assert!(!log.contains("ERROR"), "{log}");
}

#[test]
fn bench_times_the_model_the_node_and_every_hop_into_a_listener_process() {
    let o = evox(&[&"bench", &"--scans", &"2", &"--transport-grids", &"5"]);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    let rows: Vec<Vec<&str>> = out.lines().filter(|l| l.starts_with('|')).map(|l| l.split('|').map(str::trim).collect()).collect();
    let row = |name: &str| rows.iter().find(|r| r[1].starts_with(name)).unwrap_or_else(|| panic!("no row {name:?} in\n{out}"));
    assert_eq!(row("reconstruction (model only")[2], "2", "{out}");
    assert!(row("scan complete -> VoxelGrid")[2].parse::<usize>().unwrap() >= 2, "{out}");
    // Three hops (iceoryx2 after the model, after idle; ROS 2 through the sink thread), each
    // every grid received: n = 5, lost = 0.
    let hops: Vec<_> = rows.iter().filter(|r| r[1].starts_with("iceoryx2") || r[1].starts_with("the same after") || r[1].starts_with("ROS 2 loopback")).collect();
    assert_eq!(hops.len(), 3, "{out}");
    for h in hops {
        assert_eq!((h[2], h[3]), ("5", "0"), "{out}");
    }
    let rss: f64 = row("peak RSS of `evox run`")[2].trim_end_matches(" MiB").parse().unwrap();
    assert!(rss > 10.0, "{out}");
}

#[test]
fn bench_runs_each_camera_through_its_own_stages_and_one_model() {
    let o = evox(&[&"bench", &"--cameras", &"3", &"--scans", &"4"]);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    let rows: Vec<Vec<&str>> = out.lines().filter(|l| l.starts_with("| cam") && !l.starts_with("| camera |")).map(|l| l.split('|').map(str::trim).collect()).collect();
    assert_eq!(rows.iter().map(|r| r[1]).collect::<Vec<_>>(), ["cam0", "cam1", "cam2"], "{out}");
    for r in &rows {
        // Four scans' time of a 1 s recording of two scans, looped: each pass's two grids.
        let (scans, grids): (u64, u64) = (r[2].parse().unwrap(), r[3].parse().unwrap());
        assert!(scans >= 3 && grids == scans, "{out}");
        assert_eq!(r[4].split(" / ").count(), 4, "{out}");
        let (p50, p99): (f64, f64) = (r[5].parse().unwrap(), r[6].parse().unwrap());
        assert!(p50 > 0.0 && p99 >= p50, "{out}");
    }
    let rss = out.lines().find(|l| l.starts_with("| peak RSS of `evox run` with 3 cameras")).unwrap_or_else(|| panic!("{out}"));
    assert!(rss.split('|').nth(2).unwrap().trim().trim_end_matches(" MiB").parse::<f64>().unwrap() > 10.0, "{out}");
}

#[test]
fn one_node_of_two_recorded_cameras_writes_each_cameras_grids_to_its_own_file() {
    let dir = tmp();
    let cams = [("a", "recordings/default.mcap"), ("b", "recordings/car.mcap")];
    let want = offline_grids_per_camera(dir.path(), &cams);
    let out = dir.path().join("out.mcap");
    let o = evox(&[&"run", &"--camera", &"a=recordings/default.mcap", &"--camera", &"b=recordings/car.mcap", &"--output", &out]);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    for ((cam, _), want) in cams.iter().zip(&want) {
        assert!(log.contains(&format!("evox run, camera {cam}: ")), "a report per camera: {log}");
        let file = dir.path().join(format!("out_{cam}.mcap"));
        assert!(log.contains(&format!("MCAP {}", file.display())), "{log}");
        let j: Value = serde_json::from_str(py("read_mcap.py", &[&file]).trim()).unwrap();
        let got: Vec<(u64, String)> = j["grids"]["/evox/voxels"].as_array().unwrap().iter().map(|g| (g[0].as_u64().unwrap(), g[1].as_str().unwrap().to_string())).collect();
        assert_eq!(&got, want, "camera {cam}: its own recording's grids, as a node of one camera writes them");
    }
    assert!(!out.exists());
    // A name that is no ROS 2 namespace, and one camera twice, are refused by name.
    for (args, says) in [(vec!["--camera", "2a=recordings/default.mcap"], "camera name \"2a\""), (vec!["--camera", "a", "--camera", "a"], "cameras.name")] {
        let mut all: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"run", &"--no-model"];
        all.extend(args.iter().map(|a| a as &dyn AsRef<std::ffi::OsStr>));
        let o = evox(&all);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(says), "{}", stderr(&o));
    }
}

#[test]
fn a_short_soak_reports_its_minutes_deliveries_and_a_clean_run() {
    let o = evox(&[&"bench", &"--soak", &"0.05"]);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    let value = |name: &str| out.lines().find(|l| l.starts_with(&format!("| {name}"))).and_then(|l| l.split('|').nth(2)).map(str::trim).unwrap_or_else(|| panic!("no {name:?} in\n{out}")).to_string();
    assert_eq!(value("run clean"), "true", "{out}");
    let written: Vec<u64> = value("scans reconstructed / grids written").split(" / ").map(|v| v.parse().unwrap()).collect();
    assert!(written[0] >= 2 && written[1] == written[0], "{out}");
    let received: Vec<u64> = value("grids received").split(" / ").map(|v| v.parse().unwrap()).collect();
    assert!(received.iter().all(|&r| r >= 1 && r <= written[1]), "{out}");
    assert!(value("loops over the recordings").parse::<u64>().unwrap() >= 1, "{out}");
}
