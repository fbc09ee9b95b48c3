//! `bas-train act`: hardware-in-the-loop, the blob's controller on stdin and stdout in the
//! line format of [`bas_train::act`].
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use bas_train::eval;
use bas_train::export::load_blob;

#[derive(clap::Args)]
pub struct ActArgs {
    /// The blob.
    #[arg(long)]
    policy: PathBuf,
}

/// Answer every line of stdin; exit code 1 at the end if a line was an error.
pub fn run(args: &ActArgs) -> Result<ExitCode> {
    let (_, bytes) = load_blob(&args.policy)?;
    // The firmware's decision: the controller takes the path the blob says.
    let controller = eval::load_controller(&bytes)?;
    let ok = bas_train::act::act(
        &controller,
        std::io::stdin().lock(),
        std::io::stdout().lock(),
    )?;
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
