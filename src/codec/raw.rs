//! Prophesee RAW files: text header lines starting with `% `, ended by `% end` (or by the first
//! line that does not start with `%`), then EVT 2.0, 2.1 or 3.0 words.
//!
//! The format comes from `% format EVT3;height=H;width=W` (Metavision 4+; `EVT21` may add
//! `endianness=legacy`, the IMX636's word order) or `% evt 2.0|2.1|3.0`; the sensor size from the
//! `format` line or `% geometry WxH`. Files without a size (early EVT 2.0 cameras) need one given.

use std::path::{Path, PathBuf};

/// Why a RAW file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RawError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: header does not say the sensor size (no `% format ...;width=;height=` or `% geometry WxH` line): give it (evox convert --size WxH)")]
    NoGeometry { path: PathBuf },
    #[error("{path}: format {format:?} is not EVT 2.0, 2.1 or 3.0")]
    UnknownFormat { path: PathBuf, format: String },
    #[error("{path}: header names no format (no `% format` or `% evt` line)")]
    NoFormat { path: PathBuf },
    #[error("{path}: the header says a {width}x{height} sensor, over evox's limit of {} pixels (16 Mpx, each side below 32768): give the real size with evox convert --size WxH", super::MAX_SENSOR_PIXELS)]
    SensorTooLarge { path: PathBuf, width: u32, height: u32 },
}

/// The word format after the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawFormat {
    Evt2(super::Evt2Version),
    Evt3,
}

/// A memory-mapped RAW recording.
pub struct RawFile {
    map: memmap2::Mmap,
    data_start: usize,
    pub format: RawFormat,
    pub width: u32,
    pub height: u32,
    /// Header lines without the leading `% `.
    pub header: Vec<String>,
}

impl RawFile {
    /// `size` is used when the header does not give the sensor size.
    pub fn open(path: &Path, size: Option<(u32, u32)>) -> Result<Self, RawError> {
        let io = |source| RawError::Io { path: path.to_path_buf(), source };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: read-only map of a file we do not modify; a concurrent writer could change bytes
        // under us, which only yields garbage events, never unsafety in our code (we copy words out).
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        let mut pos = 0;
        let mut header = Vec::new();
        while map.get(pos) == Some(&b'%') {
            let end = map[pos..].iter().position(|&b| b == b'\n').map_or(map.len(), |i| pos + i);
            let line = String::from_utf8_lossy(&map[pos + 1..end]).trim().to_string();
            pos = (end + 1).min(map.len());
            if line == "end" {
                break;
            }
            header.push(line);
        }
        let (mut width, mut height, mut format, mut legacy) = (None, None, None, false);
        for line in &header {
            if let Some(rest) = line.strip_prefix("format ") {
                let mut parts = rest.split(';');
                format = parts.next().map(|f| f.trim().to_ascii_uppercase());
                for kv in parts {
                    match kv.split_once('=').map(|(k, v)| (k.trim(), v.trim())) {
                        Some(("width", v)) => width = v.parse().ok(),
                        Some(("height", v)) => height = v.parse().ok(),
                        Some(("endianness", v)) => legacy = v == "legacy",
                        _ => {}
                    }
                }
            } else if let Some(g) = line.strip_prefix("geometry ") {
                if let Some((w, h)) = g.trim().split_once('x') {
                    width = width.or(w.parse().ok());
                    height = height.or(h.parse().ok());
                }
            } else if let Some(e) = line.strip_prefix("evt ") {
                format = format.or(Some(format!("EVT{}", e.trim().trim_end_matches(".0").replace('.', ""))));
            }
        }
        let format = match format.as_deref() {
            Some("EVT2") => RawFormat::Evt2(super::Evt2Version::V20),
            Some("EVT21") => RawFormat::Evt2(super::Evt2Version::V21 { halves_swapped: legacy }),
            Some("EVT3") => RawFormat::Evt3,
            Some(other) => return Err(RawError::UnknownFormat { path: path.to_path_buf(), format: other.to_string() }),
            None => return Err(RawError::NoFormat { path: path.to_path_buf() }),
        };
        // A size given by the caller wins over the header's (a header can be wrong).
        let Some((width, height)) = size.or(width.zip(height).filter(|&(w, h)| w > 0 && h > 0)) else {
            return Err(RawError::NoGeometry { path: path.to_path_buf() });
        };
        if !super::sensor_within_limits(width, height) {
            return Err(RawError::SensorTooLarge { path: path.to_path_buf(), width, height });
        }
        Ok(Self { map, data_start: pos, format, width, height, header })
    }

    /// The words after the header.
    pub fn data(&self) -> &[u8] {
        &self.map[self.data_start..]
    }
}

/// Splits an EVT 3.0 stream into packets of at most `period_us` of sensor time each, cutting just
/// before the time word that starts a new period (as metavision_driver sends them). Returns
/// `(start_us, byte range)` per packet; the first packet also holds any words before the first time.
pub fn split_by_time(words: &[u8], period_us: u64) -> Vec<(u64, std::ops::Range<usize>)> {
    let mut out = Vec::new();
    let (mut high, mut synced) = (0u64, false);
    let mut start = 0usize;
    let mut period_start: Option<u64> = None;
    for (i, b) in words.as_chunks::<2>().0.iter().enumerate() {
        let w = u16::from_le_bytes(*b);
        let (nh, nl) = match w >> 12 {
            0x8 => {
                let ext = if synced { super::evt3::extend_time_high(high, w).0 } else { u64::from(w & 0xFFF) };
                synced = true;
                if ext == high && period_start.is_some() {
                    continue; // keep-alive repeat: time unchanged
                }
                (ext, 0)
            }
            0x6 if synced => (high, u64::from(w & 0xFFF)),
            _ => continue,
        };
        let t = (nh << 12) | nl;
        match period_start {
            None => period_start = Some(t),
            Some(p0) if t >= p0 + period_us || t < p0 => {
                out.push((p0, start..2 * i));
                start = 2 * i;
                period_start = Some(t);
            }
            _ => {}
        }
        high = nh;
    }
    if start < words.len() {
        out.push((period_start.unwrap_or(0), start..words.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Event, Evt3Encoder, evt3::decode_all};

    #[test]
    fn split_keeps_every_byte_and_bounds_periods() {
        let evs: Vec<Event> = (0..5000u64).map(|i| Event { t: i * 1700, x: (i % 300) as u16, y: (i % 200) as u16, p: i % 3 == 0 }).collect();
        let mut bytes = Vec::new();
        Evt3Encoder::new().encode(&evs, &mut bytes);
        let parts = split_by_time(&bytes, 1000);
        let joined: Vec<u8> = parts.iter().flat_map(|(_, r)| bytes[r.clone()].to_vec()).collect();
        assert_eq!(joined, bytes);
        for (p0, r) in &parts {
            let (e, _) = decode_all(&bytes[..r.end], 640, 480);
            let (before, _) = decode_all(&bytes[..r.start], 640, 480);
            for ev in &e[before.len()..] {
                assert!(ev.t / 1000 >= *p0 && ev.t / 1000 < p0 + 1000, "event at {} in packet from {p0}", ev.t);
            }
        }
        assert!(parts.len() >= 8);
    }
}
