use super::CommandError;
use crate::cli::RecoverArgs;
use std::path::PathBuf;

/// `evox recover IN [OUT]`: a finished copy of an MCAP that was cut off.
pub fn recover(a: RecoverArgs) -> Result<(), CommandError> {
    let output = match a.output {
        Some(o) => o,
        None => match a.input.to_str().and_then(|s| s.strip_suffix(".partial")) {
            Some(stem) => PathBuf::from(stem),
            None => return Err(CommandError::Usage(format!("{}: give an output path (the input does not end in .partial)", a.input.display()))),
        },
    };
    if output.exists() {
        return Err(CommandError::Usage(format!("{} exists; evox recover does not overwrite it", output.display())));
    }
    let r = crate::recording::recover::recover(&a.input, &output)?;
    if r.was_finished {
        eprintln!("{}: the file was finished already; copied to {} ({} messages)", a.input.display(), r.output.display(), r.messages);
    } else {
        eprintln!("{} -> {}: {} messages in {} bytes kept, {} bytes after the last whole record left out", a.input.display(), r.output.display(), r.messages, r.kept_bytes, r.dropped_bytes);
    }
    Ok(())
}
