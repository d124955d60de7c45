use super::CommandError;
use crate::cli::InfoArgs;
use crate::recording::McapInfo;

pub fn info(a: InfoArgs) -> Result<McapInfo, CommandError> {
    Ok(crate::recording::inspect(&a.input)?)
}
