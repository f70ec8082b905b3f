//! `aerograsp-rogue`: a foreign process on a flying ensemble's bus (fault campaigns and tests;
//! nothing in the product uses it). The attacks live in [`aerograsp_supervisor::rogue`], which
//! `aerograsp chaos` also runs (as the hidden `aerograsp rogue`, so one build has it).

use clap::Parser;

fn main() {
    // Levels from RUST_LOG, iceoryx2's messages included (its console logger is off).
    aerograsp_runtime::log::init();
    std::process::exit(aerograsp_supervisor::rogue::main_with(
        aerograsp_supervisor::rogue::Args::parse(),
    ));
}
