//! Failures of the message layer ([`IpcError`]): the operation that failed and iceoryx2's
//! error, with a missing service told apart by iceoryx2's error variant.

use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

/// A failure of the message layer, with the operation that failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("iceoryx2: {op}: {detail}")]
pub struct IpcError {
    /// What was being done.
    pub op: String,
    /// The iceoryx2 error.
    pub detail: String,
    /// Opening a service failed because it does not exist.
    missing_service: bool,
}

impl IpcError {
    /// A failure of `op` described by `detail`.
    pub fn new(op: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            op: op.into(),
            detail: detail.into(),
            missing_service: false,
        }
    }

    /// True when a service of the run does not exist (yet): no learner has created it.
    pub fn is_missing_service(&self) -> bool {
        self.missing_service
    }
}

/// Maps an iceoryx2 error of operation `op` to an [`IpcError`].
pub(super) fn ipc_err<E: core::fmt::Debug>(op: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let op = op.into();
    move |e| IpcError::new(op, format!("{e:?}"))
}

/// An iceoryx2 error of opening an existing service.
pub(super) trait OpenError: core::fmt::Debug {
    /// The service does not exist.
    fn does_not_exist(&self) -> bool;
}

impl OpenError for PublishSubscribeOpenError {
    fn does_not_exist(&self) -> bool {
        matches!(self, PublishSubscribeOpenError::DoesNotExist)
    }
}

impl OpenError for EventOpenError {
    fn does_not_exist(&self) -> bool {
        matches!(self, EventOpenError::DoesNotExist)
    }
}

/// [`ipc_err`] for opening an existing service: remembers whether the service was missing.
pub(super) fn open_err<E: OpenError>(op: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let op = op.into();
    move |e| IpcError {
        missing_service: e.does_not_exist(),
        ..IpcError::new(op, format!("{e:?}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_service_is_told_apart() {
        use PublishSubscribeOpenError as E;
        assert!(open_err("open chunks service")(E::DoesNotExist).is_missing_service());
        assert!(
            open_err("open to_actors event")(EventOpenError::DoesNotExist).is_missing_service()
        );
        assert!(!open_err("open chunks service")(E::IncompatibleTypes).is_missing_service());
        assert!(!open_err("open to_actors event")(EventOpenError::Interrupt).is_missing_service());
        // only the opening of a service can find it missing
        assert!(!ipc_err("create node")(E::DoesNotExist).is_missing_service());
        // the message is unchanged
        assert_eq!(
            open_err("open chunks service")(E::DoesNotExist).to_string(),
            "iceoryx2: open chunks service: DoesNotExist"
        );
    }
}
