//! Faults with independent peers (issue 12): a driver, a subscriber and evox itself killed with
//! SIGKILL, a sensor that changes size mid-stream, two publishers on one topic (iceoryx2 Python
//! peers; the driver faults also with Cyclone DDS drivers over ROS 2). Each test prints its packet
//! ledger, sent = processed + refused + dropped + lost, and asserts it.

use crate::common::*;
use crate::transport::{Proc, config, finish, grids_of, iox_subscriber, json_lines, offline_grids, spawn_evox, spawn_py, spawn_rclpy, wait_for};
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

/// A node run's packet counters, read from its report.
#[derive(Debug, Default)]
struct Ledger {
    processed: u64,
    lost: u64,
    dropped: u64,
    refused: u64,
}

/// The first number after `label` on the report line that starts with it (0 when the line is absent).
fn counter(log: &str, label: &str, nth: usize) -> u64 {
    log.lines()
        .find_map(|l| l.trim_start().strip_prefix(label))
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).filter(|s| !s.is_empty()).nth(nth).map(|n| n.parse().unwrap()))
        .unwrap_or(0)
}

fn ledger(log: &str) -> Ledger {
    assert!(log.contains("evox run:"), "no run report: {log}");
    // "packets  N (B bytes), L lost (seq gaps)"
    Ledger { processed: counter(log, "packets   ", 0), lost: counter(log, "packets   ", 2), dropped: counter(log, "overload drops", 0), refused: counter(log, "second publisher", 0) }
}

/// Prints and checks sent = processed + refused + dropped + lost.
fn balance(test: &str, sent: u64, l: &Ledger) {
    println!("{test}: sent {sent} = processed {} + refused {} + dropped {} + lost {}", l.processed, l.refused, l.dropped, l.lost);
    assert_eq!(sent, l.processed + l.refused + l.dropped + l.lost, "{test}: every packet sent is accounted for: {l:?}");
}

fn sent(out: &str) -> u64 {
    json_lines(out).iter().find_map(|v| v["sent"].as_u64()).unwrap_or_else(|| panic!("no sent count in {out:?}"))
}

/// Waits until the subscriber `p` has printed `n` grids (their sequence number under `key`).
fn wait_for_grids(p: &Proc, key: &str, n: usize) {
    let arrived = || grids_of(&json_lines(&std::fs::read_to_string(p.out.path()).unwrap_or_default()), key).len() >= n;
    wait_until(Duration::from_secs(60), Duration::from_millis(20), arrived, || format!("fewer than {n} grids arrived"));
}

fn shas(g: &[(u64, String)]) -> Vec<String> {
    g.iter().map(|(_, s)| s.clone()).collect()
}

/// The occupancy hashes of several runs' grids, one run after another.
fn shas_of(runs: &[&[(u64, String)]]) -> Vec<String> {
    runs.iter().flat_map(|g| shas(g)).collect()
}

fn sigkill(p: &mut Proc) {
    p.child.kill().unwrap();
    p.child.wait().unwrap();
}

/// The iceoryx2 nodes of a process, as the Python bindings list them: (state, name, node id, port ids).
fn iox_nodes(pid: u32) -> Vec<(String, String, String, Vec<String>)> {
    let j: Value = serde_json::from_str(py("iox_nodes.py", &[&"--pid", &pid.to_string()]).trim()).unwrap();
    j["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            let ports = n["ports"].as_array().unwrap().iter().map(|p| p.as_str().unwrap().to_string()).collect();
            (n["state"].as_str().unwrap().into(), n["name"].as_str().unwrap().into(), n["id"].as_str().unwrap().into(), ports)
        })
        .collect()
}

#[test]
fn a_driver_and_a_subscriber_killed_mid_stream_leave_the_node_serving_the_rest() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "k1");
    let want = offline_grids(dir.path());
    let survivor = iox_subscriber(dir.path(), "k1", "survivor", 3, 120);
    let mut victim = iox_subscriber(dir.path(), "k1", "victim", 100, 120);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"shm", &"--idle-timeout", &"5"]);
    // The driver dies by SIGKILL after 600 of the recording's 1,001 packets: one whole scan and part of the next.
    let crashed = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--kill-self-after", &"600", &"--service", &"evox-test/k1/events"]);
    let (ok, crashed_out, err) = finish(crashed, Duration::from_secs(60));
    assert!(!ok && sent(&crashed_out) == 600, "the driver should have died after 600 packets: {crashed_out}\n{err}");
    // A subscriber is killed once it has the first grid.
    wait_for_grids(&victim, "seq", 1);
    sigkill(&mut victim);
    // The driver is restarted (a new process, seq from 1) and sends the whole recording.
    std::thread::sleep(Duration::from_millis(300));
    let back = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--service", &"evox-test/k1/events"]);
    let (ok, back_out, err) = finish(back, Duration::from_secs(60));
    assert!(ok, "iox_pub: {back_out}\n{err}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    balance("driver and subscriber killed", 600 + sent(&back_out), &ledger(&log));
    assert!(log.contains("stream restarts   1"), "{log}");
    let (ok, out, err) = finish(survivor, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    let got = grids_of(&json_lines(&out), "seq");
    assert_eq!(shas(&got), shas_of(&[&want[..1], &want]), "the crashed driver's whole scan, then the restarted driver's two");
}

#[test]
fn evox_killed_and_restarted_reopens_its_services_and_leaves_nothing_stale() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "k2");
    let want = offline_grids(dir.path());
    let sub = iox_subscriber(dir.path(), "k2", "sub", 3, 120);
    let mut first = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"shm"]);
    let pid = first.child.id();
    let t = Instant::now();
    let nodes = loop {
        let n = iox_nodes(pid);
        if n.len() == 2 {
            break n;
        }
        assert!(t.elapsed() < Duration::from_secs(30), "evox's two iceoryx2 nodes never appeared: {n:?}");
        std::thread::sleep(Duration::from_millis(100));
    };
    let ports: Vec<String> = nodes.iter().flat_map(|n| n.3.clone()).collect();
    assert!(ports.len() >= 2, "a subscriber and a publisher port: {nodes:?}");
    let driver = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--rate", &"1", &"--service", &"evox-test/k2/events"]);
    wait_for_grids(&sub, "seq", 1);
    sigkill(&mut first);
    let (ok, out, err) = finish(driver, Duration::from_secs(60));
    assert!(ok, "the driver outlives the node it fed: {out}\n{err}");
    // Dead until some process's new node cleans them up (a test beside this one may do it first).
    let dead = iox_nodes(pid);
    assert!(dead.iter().all(|n| n.0 == "dead"), "the killed node's iceoryx2 nodes: {dead:?}");
    // Restarted with the same config: the services open again and serve a new driver.
    let second = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"shm", &"--idle-timeout", &"3"]);
    std::thread::sleep(Duration::from_secs(1));
    let driver = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--service", &"evox-test/k2/events"]);
    let (ok, out, err) = finish(driver, Duration::from_secs(60));
    assert!(ok, "iox_pub: {out}\n{err}");
    let (ok, _, log) = finish(second, Duration::from_secs(60));
    assert!(ok, "{log}");
    balance("evox restarted", sent(&out), &ledger(&log));
    let (ok, out, err) = finish(sub, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    assert_eq!(shas(&grids_of(&json_lines(&out), "seq")), shas_of(&[&want[..1], &want]));
    // Nothing of the killed process is left: no node, and no shared memory of its ports.
    assert_eq!(iox_nodes(pid), vec![], "the restarted node cleaned up the killed one");
    let stale: Vec<String> = std::fs::read_dir("/dev/shm").unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|f| ports.iter().any(|p| f.contains(p.as_str()))).collect();
    assert_eq!(stale, Vec::<String>::new(), "/dev/shm files of the killed node's ports {ports:?}");
}

/// A recording of another sensor size (`evox simulate`), and its grids offline.
fn other_size_recording(dir: &Path) -> (std::path::PathBuf, Vec<(u64, String)>) {
    let f = dir.join("car-192.mcap");
    let o = evox(&[&"simulate", &"--category", &"car", &"--size", &"192", &"--seed", &"5", &"--out", &f]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = dir.join("other");
    std::fs::create_dir_all(&d).unwrap();
    let out = d.join("offline.mcap");
    let o = evox(&[&"run", &"--input", &f, &"--output", &out]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: Value = serde_json::from_str(py("read_mcap.py", &[&out]).trim()).unwrap();
    let grids = j["grids"]["/evox/voxels"].as_array().unwrap().iter().map(|g| (g[0].as_u64().unwrap(), g[1].as_str().unwrap().to_string())).collect();
    (f, grids)
}

#[test]
fn a_sensor_that_changes_size_mid_stream_starts_a_new_stream_at_its_own_size() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "k3");
    let want = offline_grids(dir.path());
    let (other, want_other) = other_size_recording(dir.path());
    assert_eq!(want_other.len(), 1);
    let sub = iox_subscriber(dir.path(), "k3", "sub", 3, 120);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"shm", &"--idle-timeout", &"3"]);
    // One driver, one stream: 256x256 packets, then 192x192 ones, seq counting on.
    let driver = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &other, &"--service", &"evox-test/k3/events"]);
    let (ok, out, err) = finish(driver, Duration::from_secs(60));
    assert!(ok, "iox_pub: {out}\n{err}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    balance("size change", sent(&out), &ledger(&log));
    assert!(log.contains("sensor changes    1") && !log.contains("stream restarts"), "{log}");
    let (ok, out, err) = finish(sub, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    assert_eq!(shas(&grids_of(&json_lines(&out), "seq")), shas_of(&[&want, &want_other]), "each size's scans reconstruct as its own recording offline");
}

/// Waits for drivers `a` (the first to send) and `b` (sending inside a's time) and the node, and
/// checks that every packet of `a` was processed and every one of `b` refused, in one stream; the
/// node's log.
fn followed_one_at_a_time(test: &str, a: Proc, b: Proc, node: Proc) -> String {
    let (ok_b, out_b, err_b) = finish(b, Duration::from_secs(60));
    let (ok_a, out_a, err_a) = finish(a, Duration::from_secs(60));
    assert!(ok_a && ok_b, "{test}, drivers: {out_a}\n{err_a}\n{out_b}\n{err_b}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    let l = ledger(&log);
    balance(test, sent(&out_a) + sent(&out_b), &l);
    assert_eq!((l.processed, l.refused, l.lost), (sent(&out_a), sent(&out_b), 0), "the second publisher's packets are refused while the first sends, never taken as seq gaps: {log}");
    assert!(!log.contains("stream restarts"), "{log}");
    log
}

#[test]
fn two_publishers_on_one_topic_are_followed_one_at_a_time_and_the_other_counted() {
    let dir = tmp();
    let cfg = config(dir.path(), 0, "k4");
    let want = offline_grids(dir.path());
    let sub = iox_subscriber(dir.path(), "k4", "sub", 2, 60);
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"shm", &"--idle-timeout", &"4"]);
    // Two drivers of the same recording: the first at a fifth of recorded speed (5 s), the second
    // at recorded speed (1 s) once the first is sending, so it starts and ends inside the first.
    let a_ready = dir.path().join("a.ready");
    let a = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--rate", &"0.2", &"--ready", &a_ready, &"--service", &"evox-test/k4/events"]);
    wait_for(&a_ready);
    let b = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--rate", &"1", &"--service", &"evox-test/k4/events"]);
    let log = followed_one_at_a_time("two publishers", a, b, node);
    assert!(log.contains("scans             2"), "the first driver's two scans: {log}");
    let (ok, out, err) = finish(sub, Duration::from_secs(30));
    assert!(ok, "iox_sub: {out}\n{err}");
    // The first driver's scans are whole and reconstruct as offline: none is a mix of both.
    assert_eq!(shas(&grids_of(&json_lines(&out), "seq")), shas(&want), "{log}");
}

/// The grids of a node run's MCAP output, as the Python mcap reader reads them.
fn mcap_grids(out: &Path) -> Vec<(u64, String)> {
    let j: Value = serde_json::from_str(py("read_mcap.py", &[&out]).trim()).unwrap();
    j["grids"]["/evox/voxels"].as_array().map_or_else(Vec::new, |a| a.iter().map(|g| (g[0].as_u64().unwrap(), g[1].as_str().unwrap().to_string())).collect())
}

#[test]
fn a_dds_driver_killed_mid_stream_and_restarted_starts_a_new_stream() {
    let dir = tmp();
    let cfg = config(dir.path(), 71, "k6");
    let want = offline_grids(dir.path());
    let out = dir.path().join("live.mcap");
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--idle-timeout", &"10", &"--output", &out]);
    // A Cyclone DDS driver dies by SIGKILL after 600 of the 1,001 packets (one whole scan and part
    // of the next); a new one, started 3 s later (a new DDS participant, seq from 1), sends them all.
    let crashed = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"71", &"--rate", &"2", &"--start-delay", &"3", &"--kill-self-after", &"600"]);
    let (ok, crashed_out, err) = finish(crashed, Duration::from_secs(60));
    assert!(!ok && sent(&crashed_out) == 600, "the driver should have died after 600 packets: {crashed_out}\n{err}");
    let back = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"71", &"--rate", &"2", &"--start-delay", &"3"]);
    let (ok, back_out, err) = finish(back, Duration::from_secs(60));
    assert!(ok, "cyclone_pub: {back_out}\n{err}");
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "{log}");
    balance("DDS driver killed and restarted", 600 + sent(&back_out), &ledger(&log));
    assert!(log.contains("stream restarts   1"), "{log}");
    assert_eq!(shas(&mcap_grids(&out)), shas_of(&[&want[..1], &want]), "the crashed driver's whole scan, then the restarted driver's two: {log}");
}

#[test]
fn two_dds_publishers_on_one_topic_are_followed_one_at_a_time_and_the_other_counted() {
    let dir = tmp();
    let cfg = config(dir.path(), 72, "k7");
    let want = offline_grids(dir.path());
    let out = dir.path().join("live.mcap");
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"ros2", &"--idle-timeout", &"4", &"--output", &out]);
    // Two Cyclone DDS drivers of the same recording on one topic: the first sends from 3 s on at a
    // fifth of recorded speed (5 s), the second from 5 s on at recorded speed (1 s), inside the first.
    let a = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"72", &"--rate", &"0.2", &"--start-delay", &"3"]);
    let b = spawn_py("cyclone_pub.py", &[&"../../recordings/default.mcap", &"--domain", &"72", &"--rate", &"1", &"--start-delay", &"5"]);
    let log = followed_one_at_a_time("two DDS publishers", a, b, node);
    assert_eq!(shas(&mcap_grids(&out)), shas(&want), "the first driver's scans, whole, none a mix of both: {log}");
}

#[test]
fn a_dds_subscriber_killed_mid_stream_leaves_the_node_serving_the_other() {
    let dir = tmp();
    let cfg = config(dir.path(), 73, "k8");
    let want = offline_grids(dir.path());
    let (survivor_ready, victim_ready) = (dir.path().join("survivor.ready"), dir.path().join("victim.ready"));
    let survivor = spawn_py("cyclone_sub.py", &[&"--domain", &"73", &"--grids", &"2", &"--timeout", &"120", &"--ready", &survivor_ready]);
    let mut victim = spawn_py("cyclone_sub.py", &[&"--domain", &"73", &"--grids", &"100", &"--timeout", &"120", &"--ready", &victim_ready]);
    wait_for(&survivor_ready);
    wait_for(&victim_ready);
    // The recording at a quarter of its speed: a grid about every 2 s, so the victim dies between them.
    let node = spawn_evox(&[&"run", &"--config", &cfg, &"--sink", &"ros2", &"--rate", &"0.25"]);
    wait_for_grids(&victim, "scan_seq", 1);
    sigkill(&mut victim);
    let (ok, _, log) = finish(node, Duration::from_secs(60));
    assert!(ok, "a reliable reader that died must cost the node nothing: {log}");
    assert!(!log.contains("sink drops"), "{log}");
    let (ok, out, err) = finish(survivor, Duration::from_secs(30));
    assert!(ok, "cyclone_sub: {out}\n{err}");
    assert_eq!(grids_of(&json_lines(&out), "scan_seq"), want, "the other subscriber got every grid");
}

#[test]
fn evox_killed_under_a_ros2_and_an_iceoryx2_subscriber_serves_both_again_once_restarted() {
    let dir = tmp();
    let (domain, tag) = (75, "k5");
    let cfg = dir.path().join("node.toml");
    std::fs::write(&cfg, format!("[ros2]\ndomain_id = {domain}\nlocalhost_only = true\nlinger_ms = 3000\n\n[shm]\nevents_service = \"evox-test/{tag}/events\"\nvoxels_service = \"evox-test/{tag}/voxels\"\n")).unwrap();
    let want = offline_grids(dir.path());
    assert_eq!(want.len(), 2);
    // Both subscribers stay up across the crash: 1 grid of the killed run, then the new run's 2.
    let (ready, matched) = (dir.path().join("rclpy.ready"), dir.path().join("rclpy.matched"));
    let rclpy = spawn_rclpy("rclpy_sub.py", domain, &[&"--expect", &"=3", &"--timeout", &"150", &"--ready", &ready, &"--matched", &matched]);
    let iox = iox_subscriber(dir.path(), tag, "sub", 3, 150);
    wait_for(&ready);
    let mut first = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"ros2,shm"]);
    let pid = first.child.id();
    wait_until(Duration::from_secs(60), Duration::from_millis(50), || matched.exists(), || "rclpy never saw the evox topics".into());
    // The driver sends the first 0.8 s only: the first scan completes, the second cannot, so the
    // node is killed after its first grid however slow the subscribers are to report it.
    let driver = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--until", &"0.8", &"--service", &format!("evox-test/{tag}/events")]);
    wait_for_grids(&iox, "seq", 1);
    // The grid, its point cloud and its markers, which rclpy_sub counts alike: each arrives on its
    // own (the 290 KB grid in many fragments), so the node is killed once all three are there.
    let all_three = || ["VoxelGrid", "PointCloud2", "Marker"].iter().all(|k| json_lines(&std::fs::read_to_string(rclpy.out.path()).unwrap_or_default()).iter().any(|v| v["type"] == *k));
    wait_until(Duration::from_secs(60), Duration::from_millis(20), all_three, || "rclpy did not get the first grid's three messages".into());
    sigkill(&mut first);
    let (ok, out, err) = finish(driver, Duration::from_secs(60));
    assert!(ok, "the driver outlives the node it fed: {out}\n{err}");
    let second = spawn_evox(&[&"run", &"--config", &cfg, &"--source", &"shm", &"--sink", &"ros2,shm", &"--idle-timeout", &"3"]);
    // The rclpy reader matches the new node's writers (volatile topics: only what comes after).
    std::thread::sleep(Duration::from_secs(4));
    let driver = spawn_py("iox_pub.py", &[&"../../recordings/default.mcap", &"--service", &format!("evox-test/{tag}/events")]);
    let (ok, out, err) = finish(driver, Duration::from_secs(60));
    assert!(ok, "iox_pub: {out}\n{err}");
    let (ok, _, log) = finish(second, Duration::from_secs(60));
    assert!(ok, "{log}");
    for (name, sub, key) in [("rclpy", rclpy, "scan_seq"), ("iceoryx2", iox, "seq")] {
        let (ok, out, err) = finish(sub, Duration::from_secs(60));
        assert!(ok, "{name} subscriber: {out}\n{err}");
        assert_eq!(shas(&grids_of(&json_lines(&out), key)), shas_of(&[&want[..1], &want]), "{name}: the killed run's first grid, then the new run's two");
    }
    // The restarted node cleaned up the killed one's iceoryx2 node and ports.
    assert_eq!(iox_nodes(pid), vec![], "the killed node's iceoryx2 nodes are gone");
}
