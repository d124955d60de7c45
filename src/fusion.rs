//! Fusion over revolutions: a live node sees the object turn again and again, and each scan's grid
//! is one noisy look at it. The fused grid is the log-odds mean of the last `fusion.scans` scans'
//! probabilities, binarised at the model's p*. It starts again when the views stop being of one
//! object: after a gap in the scans (a sensor change, a restart, dropped scans, an idle stream) or
//! when a new scan disagrees with the fused grid (the object was changed).

use crate::model::infer::{logit, sigmoid};
use crate::payload::Reconstruction;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// `[fusion]` in the node's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    /// Scans fused (the last N); 0 = no fused grid.
    pub scans: usize,
    /// A scan whose grid overlaps the fused one less than this (IoU) starts a new fusion.
    pub min_agreement: f64,
    /// The network sees each scan as started n mod 4 quarter turns later, n its place in the
    /// unbroken run of scans, and its grid is turned back (`Model::scan_probabilities`), so every
    /// grid stays in one object frame while the scans fused are up to four different looks by the
    /// network rather than one look repeated: the revolutions of a turntable differ by little more
    /// than sensor noise, and the network's errors for one start are the same every revolution.
    /// Only with `scans` > 1 and a model whose network frames are a multiple of 4.
    pub turn_views: bool,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self { scans: 4, min_agreement: 0.35, turn_views: true }
    }
}

/// Why a fusion started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reset {
    /// The scan does not follow the last one (restart, sensor change, dropped scans, idle gap).
    Gap,
    /// The scan disagrees with the fused grid: the object changed.
    Disagrees,
}

/// The last scans' log-odds and their running sum.
#[derive(Debug, Clone, Default)]
pub struct Fusion {
    cfg: FusionConfig,
    logits: VecDeque<Vec<f32>>,
    sum: Vec<f32>,
    /// The scan the fused grid last took in: its sequence number and end.
    last: Option<(u64, u64)>,
    /// Scans since the last gap, the last one included.
    unbroken: u64,
    first_start_ns: VecDeque<u64>,
    pub resets: u64,
}

fn iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut union) = (0u32, 0u32);
    for (&x, &y) in a.iter().zip(b) {
        inter += u32::from(x & y);
        union += u32::from(x | y);
    }
    if union == 0 { 1.0 } else { f64::from(inter) / f64::from(union) }
}

impl Fusion {
    pub fn new(cfg: FusionConfig) -> Self {
        Self { cfg, ..Self::default() }
    }

    /// Takes in one scan's reconstruction and returns the fused grid (None when fusion is off),
    /// and why the fusion started again, if it did.
    pub fn add(&mut self, r: &Reconstruction) -> (Option<Reconstruction>, Option<Reset>) {
        if self.cfg.scans == 0 {
            return (None, None);
        }
        let follows = self.follows(r.scan_seq, r.start_ns);
        self.unbroken = if follows { self.unbroken + 1 } else { 1 };
        let mut reset = None;
        if self.last.is_some() && !follows {
            reset = Some(Reset::Gap);
        } else if !self.logits.is_empty() && iou(&r.occupancy, &self.occupancy(r.threshold)) < self.cfg.min_agreement {
            reset = Some(Reset::Disagrees);
        }
        if reset.is_some() {
            self.logits.clear();
            self.first_start_ns.clear();
            self.resets += 1;
        }
        if self.logits.len() == self.cfg.scans {
            let old = self.logits.pop_front().expect("full");
            self.first_start_ns.pop_front();
            for (s, o) in self.sum.iter_mut().zip(&old) {
                *s -= o;
            }
        }
        let l: Vec<f32> = r.probability.iter().map(|&p| logit(p)).collect();
        if self.logits.is_empty() {
            self.sum = l.clone();
        } else {
            for (s, v) in self.sum.iter_mut().zip(&l) {
                *s += v;
            }
        }
        self.logits.push_back(l);
        self.first_start_ns.push_back(r.start_ns);
        self.last = Some((r.scan_seq, r.end_ns));
        let probability = self.probability();
        let occupancy = probability.iter().map(|&p| u8::from(p >= r.threshold)).collect();
        let fused = Reconstruction {
            start_ns: self.first_start_ns[0],
            occupancy,
            probability,
            model: format!("{} fused over {} scan(s)", r.model, self.logits.len()),
            iou: None,
            ..r.clone()
        };
        (Some(fused), reset)
    }

    /// Whether scan `seq` starting at `start_ns` follows the last one taken in, with no gap.
    fn follows(&self, seq: u64, start_ns: u64) -> bool {
        self.last.is_some_and(|(last_seq, end_ns)| seq == last_seq + 1 && start_ns == end_ns)
    }

    /// The quarter turns the network's view of scan `seq` (starting at `start_ns`) is turned by
    /// ([`FusionConfig::turn_views`]): its place in the unbroken run of scans, mod 4, so the first
    /// scan after a gap (a restart, a sensor change) is seen as an offline run would see it.
    pub fn quarter_turns(&self, seq: u64, start_ns: u64) -> usize {
        if !(self.cfg.turn_views && self.cfg.scans > 1 && self.follows(seq, start_ns)) {
            return 0;
        }
        (self.unbroken % 4) as usize
    }

    /// Scans in the fused grid now.
    pub fn len(&self) -> usize {
        self.logits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.logits.is_empty()
    }

    /// The fused probabilities: the sigmoid of the mean log-odds.
    fn probability(&self) -> Vec<f32> {
        let n = self.logits.len() as f32;
        self.sum.iter().map(|&s| sigmoid(s / n)).collect()
    }

    fn occupancy(&self, threshold: f32) -> Vec<u8> {
        self.probability().into_iter().map(|p| u8::from(p >= threshold)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn scan(seq: u64, probability: Vec<f32>) -> Reconstruction {
        let occupancy = probability.iter().map(|&p| u8::from(p >= 0.5)).collect();
        Reconstruction { scan_seq: seq, start_ns: seq * 10, end_ns: seq * 10 + 10, stamp_ns: seq * 10 + 10, threshold: 0.5, occupancy, probability, model: "m".into(), iou: None, crop: Default::default(), scan_complete: Instant::now(), inference: Duration::ZERO }
    }

    #[test]
    fn the_fused_grid_is_the_log_odds_mean_of_the_last_scans() {
        let mut f = Fusion::new(FusionConfig { scans: 2, min_agreement: 0.0, turn_views: false });
        let (a, _) = f.add(&scan(0, vec![0.9, 0.2, 0.6]));
        assert_eq!(a.unwrap().probability, [0.9f32, 0.2, 0.6].iter().map(|&p| 1.0 / (1.0 + (-logit(p)).exp())).collect::<Vec<_>>());
        let (b, reset) = f.add(&scan(1, vec![0.5, 0.8, 0.2]));
        let b = b.unwrap();
        assert_eq!(reset, None);
        let want = |x: f32, y: f32| 1.0 / (1.0 + (-(logit(x) + logit(y)) / 2.0).exp());
        for (got, w) in b.probability.iter().zip([want(0.9, 0.5), want(0.2, 0.8), want(0.6, 0.2)]) {
            assert!((got - w).abs() < 1e-6);
        }
        assert_eq!((b.start_ns, b.end_ns, b.occupancy.clone()), (0, 20, vec![1, 1, 0]));
        // The third scan pushes the first out.
        let c = f.add(&scan(2, vec![0.5, 0.8, 0.2])).0.unwrap();
        assert!((c.probability[0] - 0.5).abs() < 1e-6 && c.start_ns == 10 && f.len() == 2);
    }

    #[test]
    fn a_gap_or_a_changed_object_starts_again_and_zero_scans_turns_fusion_off() {
        let mut f = Fusion::new(FusionConfig { scans: 4, min_agreement: 0.5, turn_views: false });
        f.add(&scan(0, vec![0.9, 0.9, 0.1, 0.1]));
        assert_eq!(f.add(&scan(1, vec![0.9, 0.8, 0.1, 0.1])).1, None);
        assert_eq!(f.add(&scan(3, vec![0.9, 0.8, 0.1, 0.1])).1, Some(Reset::Gap));
        assert_eq!(f.len(), 1);
        let (g, reset) = f.add(&scan(4, vec![0.1, 0.1, 0.9, 0.9]));
        assert_eq!((reset, f.len(), f.resets), (Some(Reset::Disagrees), 1, 2));
        assert_eq!(g.unwrap().occupancy, vec![0, 0, 1, 1]);
        assert!(matches!(Fusion::new(FusionConfig { scans: 0, ..FusionConfig::default() }).add(&scan(0, vec![0.9])), (None, None)));
    }

    #[test]
    fn views_turn_by_the_place_in_the_unbroken_run_and_start_again_after_a_gap() {
        let mut f = Fusion::new(FusionConfig::default());
        let mut turns = Vec::new();
        for seq in [0, 1, 2, 3, 4, 5, 9, 10] {
            let r = scan(seq, vec![0.9, 0.1]);
            turns.push(f.quarter_turns(r.scan_seq, r.start_ns));
            f.add(&r);
        }
        assert_eq!(turns, [0, 1, 2, 3, 0, 1, 0, 1]);
        let off = Fusion::new(FusionConfig { turn_views: false, ..FusionConfig::default() });
        let single = Fusion::new(FusionConfig { scans: 1, ..FusionConfig::default() });
        assert_eq!((off.quarter_turns(0, 0), single.quarter_turns(0, 0)), (0, 0));
    }
}
