//! `stereograsp calib show|convert` (to be written).

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum CalibCommand {}

pub fn run(command: CalibCommand) -> anyhow::Result<()> {
    match command {}
}
