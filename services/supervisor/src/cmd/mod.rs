//! One file per verb of the CLI.

pub mod control;
pub mod experiment;
pub mod profile;
pub mod resources;
pub mod service;
pub mod summary;
pub mod supervise;
pub mod up;
