//! One shape of service: a struct built at start-up (config, ports, law or filter state) whose
//! `step` runs once per cycle under either clock, and one runner for the followers.

use anyhow::Result;

use crate::clock::Cycle;
use crate::service::{ServiceArgs, ServiceContext};

/// A periodic service. `start` reads the config and opens the ports (start-up is the only place
/// that allocates); `step` is one cycle: read inputs, run the law, publish.
pub trait Service: Sized {
    fn start(ctx: &mut ServiceContext) -> Result<Self>;
    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()>;
}

/// Run `S` as a follower of the clock (every service but plant-sim, the lockstep master):
/// start-up, the loop until stopped or retired, then the final counters.
pub fn run<S: Service>(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let mut service = S::start(&mut ctx)?;
    ctx.run_loop(|ctx, cycle| service.step(ctx, cycle))
}
