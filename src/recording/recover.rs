//! Recovering an MCAP that was never finished (`evox recover`): the `.partial` file a killed node
//! leaves, or any MCAP cut off mid-write. Its records are walked from the start; the copy ends
//! after the last record the file holds whole, with a footer (no summary section), and is then read
//! back through [`super::McapFile`] to count what it holds. The input is never changed.

use super::{McapFile, RecordingError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
const OP_DATA_END: u8 = 0x0F;

/// What a recovery kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    pub output: PathBuf,
    /// Bytes of the input kept (every record before the cut).
    pub kept_bytes: u64,
    /// Bytes after the last whole record, left out.
    pub dropped_bytes: u64,
    /// The input already ended with DataEnd: it was finished and is copied as it is.
    pub was_finished: bool,
    /// Messages the recovered file holds (read back).
    pub messages: u64,
}

/// Where the last whole record ends, and whether a DataEnd record was found (a finished file).
fn last_whole_record(bytes: &[u8]) -> (usize, bool) {
    let mut pos = MAGIC.len();
    while let Some(head) = bytes.get(pos..pos + 9) {
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap());
        let Some(end) = usize::try_from(len).ok().and_then(|l| (pos + 9).checked_add(l)).filter(|&e| e <= bytes.len()) else { break };
        if head[0] == OP_DATA_END {
            return (pos, true);
        }
        pos = end;
    }
    (pos, false)
}

/// Copies `input` up to its last whole record into `output`, ends it with a footer, and reads it
/// back. `output` is written under a temporary name and renamed when complete.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered> {
    let open = |source| RecordingError::Open { path: input.into(), source };
    let bytes = std::fs::read(input).map_err(open)?;
    if !bytes.starts_with(MAGIC) {
        return Err(RecordingError::Recover { path: input.into(), reason: "not an MCAP file (no magic at its start)".into() });
    }
    let (cut, was_finished) = last_whole_record(&bytes);
    let write_err = |source| RecordingError::Open { path: output.into(), source };
    let dir = output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(write_err)?;
    if was_finished {
        tmp.write_all(&bytes).map_err(write_err)?;
    } else {
        tmp.write_all(&bytes[..cut]).map_err(write_err)?;
        tmp.write_all(&crate::recording::sink::footer_without_summary()).map_err(write_err)?;
    }
    tmp.as_file().sync_all().map_err(write_err)?;
    tmp.persist(output).map_err(|e| write_err(e.error))?;
    let file = McapFile::open(output)?;
    let mut messages = 0;
    for m in file.messages()? {
        m?;
        messages += 1;
    }
    let kept = if was_finished { bytes.len() } else { cut };
    Ok(Recovered { output: output.into(), kept_bytes: kept as u64, dropped_bytes: (bytes.len() - kept) as u64, was_finished, messages })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cut_is_after_the_last_whole_record() {
        let mut f = MAGIC.to_vec();
        f.push(0x01);
        f.extend_from_slice(&3u64.to_le_bytes());
        f.extend_from_slice(b"abc");
        let whole = f.len();
        f.push(0x06);
        f.extend_from_slice(&100u64.to_le_bytes());
        f.extend_from_slice(b"short");
        assert_eq!(last_whole_record(&f), (whole, false));
        // A length that overflows is a cut too.
        f.truncate(whole);
        f.push(0x06);
        f.extend_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(last_whole_record(&f), (whole, false));
        f.truncate(whole);
        f.push(OP_DATA_END);
        f.extend_from_slice(&4u64.to_le_bytes());
        f.extend_from_slice(&[0; 4]);
        assert_eq!(last_whole_record(&f), (whole, true));
    }
}
