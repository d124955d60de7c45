use super::{CommandError, progress_bar};
use crate::cli::SimulateArgs;
use crate::msgs::{Header, Point, VoxelGrid, ns_to_time};
use crate::publish::McapWriter;
use crate::publish::mcap::EventPacketRecorder;
use crate::sim::render::Mesh;
use crate::sim::{Rng, SimConfig, simulate as run_sim};
use anyhow::Context;
use std::collections::BTreeMap;

/// Ground-truth grid size, as SynthEVox3D.
const GRID: usize = 32;

/// One recording: EVT3 EventPackets (1 ms) on /event_camera/events, the ground truth on
/// /evox/ground_truth at the end of every revolution, the object and camera as metadata.
pub fn simulate(a: SimulateArgs) -> Result<(), CommandError> {
    if a.size == 0 || a.size > 2048 || a.revolutions == 0 {
        return Err(CommandError::Usage("--size must be in 1..=2048 and --revolutions > 0".into()));
    }
    let cfg = SimConfig { width: a.size, height: a.size, revolutions: a.revolutions, seed: a.seed, ..Default::default() };
    let mesh = Mesh::chair(&mut Rng::new(a.seed ^ 0xC4A1));
    let mut w = McapWriter::create(&a.out).context("creating output")?;
    let mut rec = EventPacketRecorder::new(&mut w, "/event_camera/events", cfg.width, cfg.height, 1_000_000, "event_camera").context("adding channel")?;
    let gt = w.channel::<VoxelGrid>("/evox/ground_truth").context("adding channel")?;
    let mut meta = BTreeMap::new();
    for (k, v) in [
        ("category", "chair".to_string()),
        ("synset", "03001627".to_string()),
        ("seed", a.seed.to_string()),
        ("width", cfg.width.to_string()),
        ("height", cfg.height.to_string()),
        ("revolution_s", cfg.revolution_s.to_string()),
        ("elevation_deg", cfg.elevation_deg.to_string()),
        ("distance", cfg.distance.to_string()),
        ("fov_deg", cfg.fov_deg.to_string()),
        ("threshold", cfg.threshold.to_string()),
        ("threshold_sigma", cfg.threshold_sigma.to_string()),
        ("render_hz", cfg.render_hz.to_string()),
    ] {
        meta.insert(k.to_string(), v);
    }
    w.metadata("evox.simulation", meta).context("writing metadata")?;
    let steps = (cfg.revolution_s * f64::from(cfg.revolutions) * cfg.render_hz).round() as u64;
    let pb = progress_bar(Some(steps), "render steps");
    let mut result = Ok(());
    let mut n = 0u64;
    run_sim(&mesh, &cfg, |events| {
        n += events.len() as u64;
        if result.is_ok() {
            result = rec.push(&mut w, events);
        }
        pb.inc(1);
    });
    result.context("writing events")?;
    rec.flush(&mut w).context("writing events")?;
    let occupancy = mesh.voxelize(GRID);
    let rev_ns = (cfg.revolution_s * 1e9) as u64;
    for r in 0..u64::from(cfg.revolutions) {
        let msg = VoxelGrid {
            header: Header { stamp: ns_to_time((r + 1) * rev_ns), frame_id: "object".into() },
            scan_seq: r,
            scan_start: ns_to_time(r * rev_ns),
            scan_end: ns_to_time((r + 1) * rev_ns),
            size_x: GRID as u32,
            size_y: GRID as u32,
            size_z: GRID as u32,
            voxel_size: 1.0 / GRID as f32,
            origin: Point { x: -0.5, y: -0.5, z: -0.5 },
            threshold: 0.5,
            occupancy: occupancy.clone(),
            probability: Vec::new(),
            model: "ground-truth".into(),
        };
        w.write(gt, (r + 1) * rev_ns, &msg).context("writing ground truth")?;
    }
    w.finish().context("finishing output")?;
    pb.finish_and_clear();
    eprintln!("{}: {} events, {}x{}, {} revolution(s), ground truth {} occupied voxels", a.out.display(), n, cfg.width, cfg.height, cfg.revolutions, occupancy.iter().filter(|&&v| v == 1).count());
    Ok(())
}
