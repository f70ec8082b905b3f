//! CLI → supervisor: requests on the control channel (`<prefix>/control`, request-response).
//! The reply is JSON text of a [`crate::records::ControlReply`].

use iceoryx2::prelude::ZeroCopySend;

/// CLI → supervisor request on the control channel (`<prefix>/control`, request-response);
/// the reply is JSON text.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("aerograsp::ControlRequest")]
pub struct ControlRequest {
    /// CONTROL_STATUS or CONTROL_SWAP.
    pub kind: u32,
    pub role_len: u32,
    pub role: [u8; 64],
    pub variant_len: u32,
    pub _pad: u32,
    pub variant: [u8; 64],
    /// The run's control token (RUN_DIR/control.token, readable by the run's owner only):
    /// requests without it are refused.
    pub token: [u8; CONTROL_TOKEN_LEN],
}

pub const CONTROL_STATUS: u32 = 1;
pub const CONTROL_SWAP: u32 = 2;
/// End the run cleanly, as Ctrl-C would (`aerograsp stop`).
pub const CONTROL_STOP: u32 = 3;
/// Count the requester as an observer of the run (a recorder attaching to it), not an
/// intruder: `role` carries its process id as iceoryx2 records it, in decimal.
pub const CONTROL_OBSERVE: u32 = 4;
/// Bytes of a control token.
pub const CONTROL_TOKEN_LEN: usize = 16;

impl Default for ControlRequest {
    fn default() -> Self {
        Self {
            kind: 0,
            role_len: 0,
            role: [0; 64],
            variant_len: 0,
            _pad: 0,
            variant: [0; 64],
            token: [0; CONTROL_TOKEN_LEN],
        }
    }
}

impl ControlRequest {
    /// A request; names longer than 64 bytes are refused.
    pub fn new(kind: u32, role: &str, variant: &str) -> Option<Self> {
        if role.len() > 64 || variant.len() > 64 {
            return None;
        }
        let mut r = Self {
            kind,
            role_len: role.len() as u32,
            variant_len: variant.len() as u32,
            ..Default::default()
        };
        r.role[..role.len()].copy_from_slice(role.as_bytes());
        r.variant[..variant.len()].copy_from_slice(variant.as_bytes());
        Some(r)
    }
    /// The request carrying the run's control token.
    pub fn with_token(mut self, token: [u8; CONTROL_TOKEN_LEN]) -> Self {
        self.token = token;
        self
    }

    pub fn role(&self) -> String {
        String::from_utf8_lossy(&self.role[..(self.role_len as usize).min(64)]).into_owned()
    }
    pub fn variant(&self) -> String {
        String::from_utf8_lossy(&self.variant[..(self.variant_len as usize).min(64)]).into_owned()
    }
}
