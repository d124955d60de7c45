use super::{CommandError, progress_bar};
use crate::cli::TrainArgs;
use crate::training::{RunOptions, TrainConfig, TrainEvent, train as run_training};
use std::sync::Mutex;

pub fn train(a: TrainArgs) -> Result<(), CommandError> {
    let mut cfg = TrainConfig::load(&a.config).map_err(|e| CommandError::Usage(e.to_string()))?;
    if let Some(d) = a.data {
        cfg.data = d;
    }
    if let Some(o) = a.out {
        cfg.out = o;
    }
    if let Some(e) = a.epochs {
        cfg.epochs = e;
    }
    if let Some(b) = a.backend {
        cfg.backend = b;
    }
    if let Some(r) = a.replicas {
        cfg.replicas = r;
    }
    if a.init.is_some() {
        cfg.init = a.init;
    }
    cfg.validate().map_err(|e| CommandError::Usage(format!("{}: {e}", a.config.display())))?;
    let model = cfg.model_config().map_err(|e| CommandError::Usage(e.to_string()))?;
    eprintln!(
        "training {} ({}, ResNet-{}, ECA {}, {:?} {:?}) on {} -> {}, {} epochs, batch {} over {} replicas, lr {}{}",
        model.name,
        cfg.preset,
        model.depth,
        if model.eca { "on" } else { "off" },
        model.input.mode,
        model.input.representation,
        cfg.data.display(),
        cfg.out.display(),
        cfg.epochs,
        cfg.batch,
        cfg.replicas,
        cfg.lr,
        cfg.init.as_ref().map_or(String::new(), |d| format!(", from the weights of {}", d.display()))
    );
    let pb = Mutex::new(progress_bar(None, "loading"));
    let report = |ev: TrainEvent| {
        let mut pb = pb.lock().expect("progress");
        match ev {
            TrainEvent::Generating { seed, total } => {
                pb.finish_and_clear();
                *pb = progress_bar(Some(total as u64), &format!("data of seed {seed}"));
            }
            TrainEvent::Generated => pb.inc(1),
            TrainEvent::Loading { split, total } => {
                pb.finish_and_clear();
                *pb = progress_bar(Some(total as u64), &format!("loading {}", split.as_str()));
            }
            TrainEvent::Loaded => pb.inc(1),
            TrainEvent::Epoch { epoch, batches } => {
                pb.finish_and_clear();
                *pb = progress_bar(Some(batches as u64), &format!("epoch {epoch}/{}", cfg.epochs));
                pb.set_style(indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} batches, epoch eta {eta} {msg}").expect("static").progress_chars("=> "));
            }
            TrainEvent::Batch { loss, samples_per_s, eta_s } => {
                pb.inc(1);
                pb.set_message(format!("loss {loss:.5}, {samples_per_s:.2} samples/s, run eta {}", indicatif::HumanDuration(std::time::Duration::from_secs_f64(eta_s))));
            }
            TrainEvent::EpochDone(m) => {
                pb.finish_and_clear();
                eprintln!(
                    "epoch {}: lr {:.2e}, train loss {:.5}, val loss {:.5}, val mIoU {:.4} / F {:.4} at p*={:.2}, {:.0} s, {:.2} samples/s",
                    m.epoch, m.lr, m.train_loss, m.val_loss, m.val_miou, m.val_fscore, m.threshold, m.seconds, m.samples_per_s
                );
            }
        }
    };
    if a.commit_checkpoints && !(a.commit_every > 0.0) {
        return Err(CommandError::Usage(format!("--commit-every {}: expected minutes > 0", a.commit_every)));
    }
    let commit_every = a.commit_checkpoints.then(|| std::time::Duration::from_secs_f64(a.commit_every * 60.0));
    let summary = run_training(&cfg, RunOptions { resume: a.resume, commit_every }, &report)?;
    pb.lock().expect("progress").finish_and_clear();
    let t = &summary.manifest.threshold;
    eprintln!(
        "done: {} train / {} val samples, {:.0} s of training; p* = {:.2} (mIoU), {:.2} (F-Score); model in {}",
        summary.train_samples,
        summary.val_samples,
        summary.seconds,
        t.miou,
        t.fscore,
        cfg.out.display()
    );
    Ok(())
}
