//! The supervisor's end of the control channel (`<prefix>/control`, iceoryx2
//! request-response): `status` is answered at once, `swap` when the swap commits, aborts or is
//! refused (an [`Event::Reply`] of the supervisor's pass).

use std::collections::BTreeMap;

use aerograsp_bus::{Bus, ControlCall, ControlServer};
use aerograsp_protocol::{ControlReply, Refusal, CONTROL_STATUS, CONTROL_SWAP};
use anyhow::{Context, Result};

use super::events::CallId;
use super::members::Children;
use super::supervisor::Supervisor;

pub struct ControlPort {
    server: ControlServer,
    pending: BTreeMap<CallId, ControlCall>,
    next_call: u64,
}

impl ControlPort {
    pub fn new(bus: &Bus) -> Result<Self> {
        Ok(Self {
            server: ControlServer::new(bus).context("opening the control channel")?,
            pending: BTreeMap::new(),
            next_call: 1,
        })
    }

    /// Take every waiting request to the supervisor.
    pub fn serve<C: Children>(&mut self, sup: &mut Supervisor<C>, wall_ns: u64) -> Result<()> {
        while let Some(call) = self.server.receive()? {
            let req = *call.payload();
            match req.kind {
                CONTROL_STATUS => {
                    let reply = ControlReply::Status(Box::new(sup.status(wall_ns)));
                    let _ = self.server.reply(&call, &reply.to_json());
                }
                CONTROL_SWAP => {
                    let id = CallId(self.next_call);
                    self.next_call += 1;
                    self.pending.insert(id, call);
                    sup.request_swap(&req.role(), &req.variant(), Some(id), wall_ns);
                }
                other => {
                    let reply = ControlReply::Refused(Refusal::new(
                        format!("unknown request kind {other}"),
                        None,
                        None,
                    ));
                    let _ = self.server.reply(&call, &reply.to_json());
                }
            }
        }
        Ok(())
    }

    /// Answer a pending call (a client that gave up is not an error).
    pub fn answer(&mut self, call: CallId, reply: &ControlReply) {
        if let Some(c) = self.pending.remove(&call) {
            let _ = self.server.reply(&c, &reply.to_json());
        }
    }
}
