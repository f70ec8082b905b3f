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
}

pub const CONTROL_STATUS: u32 = 1;
pub const CONTROL_SWAP: u32 = 2;

impl Default for ControlRequest {
    fn default() -> Self {
        Self {
            kind: 0,
            role_len: 0,
            role: [0; 64],
            variant_len: 0,
            _pad: 0,
            variant: [0; 64],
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
    pub fn role(&self) -> String {
        String::from_utf8_lossy(&self.role[..(self.role_len as usize).min(64)]).into_owned()
    }
    pub fn variant(&self) -> String {
        String::from_utf8_lossy(&self.variant[..(self.variant_len as usize).min(64)]).into_owned()
    }
}
