//! The operations' own error: what any backend can say went wrong, so `ops` depends on no
//! backend. Device errors (the GPU's) travel inside it.

/// An operation refused its inputs or its backend failed.
#[derive(Debug, thiserror::Error)]
pub enum OpError {
    #[error("shape error in {op}: {msg}")]
    Shape { op: &'static str, msg: String },
    /// The host backend could not start (threads) or allocate.
    #[error("{0}")]
    Host(String),
    /// The backend's device failed (out of memory, a buffer limit, a lost device).
    #[error(transparent)]
    Device(Box<dyn std::error::Error + Send + Sync + 'static>),
}

impl OpError {
    /// The device's own error, for callers that act on its kind (e.g. out of memory).
    pub fn device_error(&self) -> Option<&(dyn std::error::Error + Send + Sync + 'static)> {
        match self {
            OpError::Device(e) => Some(e.as_ref()),
            _ => None,
        }
    }
}

pub type Result<T> = std::result::Result<T, OpError>;
