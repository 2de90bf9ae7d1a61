//! `stereograsp experiment ...` (to be written).

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {}

pub fn run(command: ExperimentCommand) -> anyhow::Result<()> {
    match command {}
}
