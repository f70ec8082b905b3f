//! [`BusError`]: what failed, on which service, and a [`BusErrorKind`] a caller can match on; the
//! iceoryx2 error it came from is kept as the source.

use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::client::RequestSendError;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::builder::request_response::{
    RequestResponseCreateError, RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::service::ServiceListError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

/// What went wrong, in terms a caller can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum BusErrorKind {
    /// An ensemble prefix, node or service name iceoryx2 cannot use.
    InvalidName,
    /// The iceoryx2 node could not be created.
    NodeCreation,
    /// The service's `max_publishers` is reached. A SIGKILLed process's ports count until dead-node
    /// cleanup runs (DESIGN.md).
    TooManyPublishers,
    TooManySubscribers,
    TooManyNotifiers,
    TooManyListeners,
    /// The control channel has one server: another supervisor already serves this ensemble.
    TooManyServers,
    TooManyClients,
    /// The service's (or the configuration's) `max_nodes` is reached.
    TooManyNodes,
    /// The service exists with another payload type (name, size or alignment) or messaging pattern.
    IncompatibleType,
    /// The service exists with other settings (QoS limits, attributes, iceoryx2 version), or a port
    /// asked for more than the service allows.
    IncompatibleSettings,
    /// Another process is creating or removing the service right now (or died while creating it).
    ServiceInUse,
    /// The service's or the system's shared state is corrupted.
    Corrupted,
    PermissionDenied,
    /// A signal interrupted the call.
    Interrupted,
    /// Any other iceoryx2 failure; the source says which.
    Other,
}

impl BusErrorKind {
    fn describe(self) -> &'static str {
        match self {
            Self::InvalidName => "invalid name",
            Self::NodeCreation => "the node could not be created",
            Self::TooManyPublishers => "too many publishers",
            Self::TooManySubscribers => "too many subscribers",
            Self::TooManyNotifiers => "too many notifiers",
            Self::TooManyListeners => "too many listeners",
            Self::TooManyServers => "it already has a server",
            Self::TooManyClients => "too many clients",
            Self::TooManyNodes => "too many nodes",
            Self::IncompatibleType => "it exists with another payload type or messaging pattern",
            Self::IncompatibleSettings => "it exists with other settings",
            Self::ServiceInUse => "another process is creating or removing it",
            Self::Corrupted => "its shared state is corrupted",
            Self::PermissionDenied => "permission denied",
            Self::Interrupted => "interrupted by a signal",
            Self::Other => "iceoryx2 error",
        }
    }
}

impl std::fmt::Display for BusErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.describe())
    }
}

/// The bus call that failed; with the name it reads "creating a publisher on "ens/imu"".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum BusOperation {
    CheckPrefix,
    CheckName,
    CreateNode,
    OpenService,
    CreatePublisher,
    CreateSubscriber,
    CreateNotifier,
    CreateListener,
    CreateServer,
    CreateClient,
    Send,
    Receive,
    UpdateConnections,
    Notify,
    WaitForEvents,
    CreateWaitSet,
    AttachToWaitSet,
    ListNodes,
    ListServices,
    ListEnsembles,
}

impl BusOperation {
    fn describe(self) -> &'static str {
        match self {
            Self::CheckPrefix => "checking ensemble prefix",
            Self::CheckName => "checking name",
            Self::CreateNode => "creating node",
            Self::OpenService => "opening service",
            Self::CreatePublisher => "creating a publisher on",
            Self::CreateSubscriber => "creating a subscriber on",
            Self::CreateNotifier => "creating a notifier on",
            Self::CreateListener => "creating a listener on",
            Self::CreateServer => "creating the server of",
            Self::CreateClient => "creating a client of",
            Self::Send => "sending on",
            Self::Receive => "receiving on",
            Self::UpdateConnections => "updating the connections of",
            Self::Notify => "notifying on",
            Self::WaitForEvents => "waiting for events on",
            Self::CreateWaitSet => "creating a WaitSet",
            Self::AttachToWaitSet => "attaching to a WaitSet the listener on",
            Self::ListNodes => "listing the nodes of ensemble",
            Self::ListServices => "listing the services of ensemble",
            Self::ListEnsembles => "listing the running ensembles",
        }
    }
}

impl std::fmt::Display for BusOperation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.describe())
    }
}

/// A failed bus call. `Display` is one line naming the call and the service (or node) and the
/// kind, e.g. `creating a publisher on "ens/imu" failed: too many publishers`; the iceoryx2 error is
/// the [`source`](std::error::Error::source) (anyhow's `{:#}` appends it).
#[derive(Debug, thiserror::Error)]
#[error("{operation}{} failed: {kind}{}", self.quoted_name(), self.quoted_rule())]
pub struct BusError {
    kind: BusErrorKind,
    operation: BusOperation,
    /// Service, node or prefix; empty where the call concerns none (creating a WaitSet).
    name: String,
    /// The rule a name broke, for the checks the bus makes itself (they have no iceoryx2 source).
    rule: Option<&'static str>,
    #[source]
    source: Option<Box<dyn std::error::Error + Send + Sync + 'static>>,
}

impl BusError {
    /// `operation` on `name` failed with the iceoryx2 error `source`.
    pub(crate) fn iceoryx<E: Classify>(operation: BusOperation, name: &str, source: E) -> Self {
        Self {
            kind: source.kind(),
            operation,
            name: name.to_string(),
            rule: None,
            source: Some(Box::new(source)),
        }
    }

    /// `name` broke one of the bus's own naming rules.
    pub(crate) fn invalid_name(operation: BusOperation, name: &str, rule: &'static str) -> Self {
        Self {
            kind: BusErrorKind::InvalidName,
            operation,
            name: name.to_string(),
            rule: Some(rule),
            source: None,
        }
    }

    pub fn kind(&self) -> BusErrorKind {
        self.kind
    }

    pub fn operation(&self) -> BusOperation {
        self.operation
    }

    /// The service, node or ensemble prefix concerned (empty if none).
    pub fn name(&self) -> &str {
        &self.name
    }

    fn quoted_name(&self) -> String {
        if self.name.is_empty() {
            String::new()
        } else {
            format!(" {:?}", self.name)
        }
    }

    fn quoted_rule(&self) -> String {
        self.rule.map(|r| format!(" ({r})")).unwrap_or_default()
    }
}

/// `map_err` adapter: the iceoryx2 error becomes a [`BusError`] for `operation` on `name`. The name
/// is copied only when an error happens (never on the publish/receive hot path).
pub(crate) fn failed<E: Classify>(
    operation: BusOperation,
    name: &str,
) -> impl FnOnce(E) -> BusError + '_ {
    move |e| BusError::iceoryx(operation, name, e)
}

/// An iceoryx2 error that maps onto a [`BusErrorKind`].
pub(crate) trait Classify: std::error::Error + Send + Sync + 'static {
    fn kind(&self) -> BusErrorKind;
}

/// `Classify` for a flat iceoryx2 error enum: the listed variants map to their kinds, the rest to
/// `Other` (so a variant a later iceoryx2 adds is still an error, just not a specific one).
macro_rules! classify {
    ($($error:ident { $($($variant:ident)|+ => $kind:ident),* $(,)? })*) => {$(
        impl Classify for $error {
            #[allow(unreachable_patterns)]
            fn kind(&self) -> BusErrorKind {
                match self {
                    $($($error::$variant)|+ => BusErrorKind::$kind,)*
                    _ => BusErrorKind::Other,
                }
            }
        }
    )*};
}

classify! {
    SemanticStringError { InvalidContent | ExceedsMaximumLength => InvalidName }
    ServiceNameError { InvalidContent | ExceedsMaximumLength => InvalidName }
    NodeCreationFailure {
        InsufficientPermissions | InternalError | SystemCorrupted | UnableToGenerateUniqueNodeId
            => NodeCreation,
    }
    NodeListFailure { InsufficientPermissions => PermissionDenied, Interrupt => Interrupted }
    ServiceListError { InsufficientPermissions => PermissionDenied }
    PublishSubscribeOpenError {
        IncompatibleTypes | IncompatibleMessagingPattern | InvalidTypeDefinition => IncompatibleType,
        IncompatibleAttributes
            | DoesNotSupportRequestedMinBufferSize
            | DoesNotSupportRequestedMinHistorySize
            | DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | DoesNotSupportRequestedAmountOfPublishers
            | DoesNotSupportRequestedAmountOfSubscribers
            | DoesNotSupportRequestedAmountOfNodes
            | IncompatibleOverflowBehavior
            | VersionMismatch => IncompatibleSettings,
        ExceedsMaxNumberOfNodes => TooManyNodes,
        DoesNotExist | HangsInCreation | IsMarkedForDestruction => ServiceInUse,
        ServiceInCorruptedState => Corrupted,
        InsufficientPermissions => PermissionDenied,
        Interrupt => Interrupted,
    }
    PublishSubscribeCreateError {
        SubscriberBufferMustBeLargerThanHistorySize => IncompatibleSettings,
        AlreadyExists | IsBeingCreatedByAnotherInstance | HangsInCreation => ServiceInUse,
        ServiceInCorruptedState => Corrupted,
        InsufficientPermissions => PermissionDenied,
        Interrupt => Interrupted,
    }
    EventOpenError {
        IncompatibleMessagingPattern => IncompatibleType,
        IncompatibleAttributes
            | IncompatibleDeadline
            | IncompatibleNotifierCreatedEvent
            | IncompatibleNotifierDroppedEvent
            | IncompatibleNotifierDeadEvent
            | DoesNotSupportRequestedAmountOfNotifiers
            | DoesNotSupportRequestedAmountOfListeners
            | DoesNotSupportRequestedMaxEventId
            | DoesNotSupportRequestedAmountOfNodes
            | VersionMismatch => IncompatibleSettings,
        ExceedsMaxNumberOfNodes => TooManyNodes,
        DoesNotExist | HangsInCreation | IsMarkedForDestruction => ServiceInUse,
        ServiceInCorruptedState => Corrupted,
        InsufficientPermissions => PermissionDenied,
        Interrupt => Interrupted,
    }
    EventCreateError {
        EventIdExceedsMaxSupportedValue => IncompatibleSettings,
        AlreadyExists | IsBeingCreatedByAnotherInstance => ServiceInUse,
        ServiceInCorruptedState => Corrupted,
        InsufficientPermissions => PermissionDenied,
        Interrupt => Interrupted,
    }
    RequestResponseOpenError {
        IncompatibleRequestOrResponseType | IncompatibleMessagingPattern | InvalidTypeDefinition
            => IncompatibleType,
        IncompatibleAttributes
            | DoesNotSupportRequestedAmountOfClientRequestLoans
            | DoesNotSupportRequestedAmountOfActiveRequestsPerClient
            | DoesNotSupportRequestedResponseBufferSize
            | DoesNotSupportRequestedAmountOfServers
            | DoesNotSupportRequestedAmountOfClients
            | DoesNotSupportRequestedAmountOfNodes
            | DoesNotSupportRequestedAmountOfBorrowedResponsesPerPendingResponse
            | IncompatibleOverflowBehaviorForRequests
            | IncompatibleOverflowBehaviorForResponses
            | IncompatibleBehaviorForFireAndForgetRequests
            | VersionMismatch => IncompatibleSettings,
        ExceedsMaxNumberOfNodes => TooManyNodes,
        DoesNotExist | HangsInCreation | IsMarkedForDestruction => ServiceInUse,
        ServiceInCorruptedState => Corrupted,
        InsufficientPermissions => PermissionDenied,
        Interrupt => Interrupted,
    }
    RequestResponseCreateError {
        AlreadyExists | IsBeingCreatedByAnotherInstance | HangsInCreation => ServiceInUse,
        ServiceInCorruptedState => Corrupted,
        InsufficientPermissions => PermissionDenied,
        Interrupt => Interrupted,
    }
    PublisherCreateError { ExceedsMaxSupportedPublishers => TooManyPublishers }
    SubscriberCreateError {
        ExceedsMaxSupportedSubscribers => TooManySubscribers,
        BufferSizeExceedsMaxSupportedBufferSizeOfService
            | HistoryRequestExceedsHistorySizeOfService
            | HistoryRequestExceedsBufferSizeOfSubscriber => IncompatibleSettings,
    }
    NotifierCreateError { ExceedsMaxSupportedNotifiers => TooManyNotifiers }
    ListenerCreateError { ExceedsMaxSupportedListeners => TooManyListeners }
    ServerCreateError { ExceedsMaxSupportedServers => TooManyServers }
    ClientCreateError {
        ExceedsMaxSupportedClients => TooManyClients,
        MaxActiveRequestsExceedsMaxSupportedActiveRequestsOfService => IncompatibleSettings,
    }
    LoanError {}
    ReceiveError {}
    ConnectionFailure {}
    NotifierNotifyError { EventIdOutOfBounds => IncompatibleSettings }
    ListenerWaitError { InterruptSignal => Interrupted }
    WaitSetCreateError {}
    WaitSetAttachmentError {}
    WaitSetRunError { InsufficientPermissions => PermissionDenied }
}

// The open-or-create and send errors wrap the ones above.
impl Classify for PublishSubscribeOpenOrCreateError {
    fn kind(&self) -> BusErrorKind {
        match self {
            Self::PublishSubscribeOpenError(e) => e.kind(),
            Self::PublishSubscribeCreateError(e) => e.kind(),
            Self::SystemInFlux => BusErrorKind::ServiceInUse,
        }
    }
}

impl Classify for EventOpenOrCreateError {
    fn kind(&self) -> BusErrorKind {
        match self {
            Self::EventOpenError(e) => e.kind(),
            Self::EventCreateError(e) => e.kind(),
            Self::SystemInFlux => BusErrorKind::ServiceInUse,
        }
    }
}

impl Classify for RequestResponseOpenOrCreateError {
    fn kind(&self) -> BusErrorKind {
        match self {
            Self::RequestResponseOpenError(e) => e.kind(),
            Self::RequestResponseCreateError(e) => e.kind(),
            Self::SystemInFlux => BusErrorKind::ServiceInUse,
        }
    }
}

impl Classify for SendError {
    fn kind(&self) -> BusErrorKind {
        match self {
            Self::LoanError(e) => e.kind(),
            Self::ConnectionCorrupted => BusErrorKind::Corrupted,
            _ => BusErrorKind::Other,
        }
    }
}

impl Classify for RequestSendError {
    fn kind(&self) -> BusErrorKind {
        match self {
            Self::SendError(e) => e.kind(),
            _ => BusErrorKind::Other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn nested_iceoryx_errors_map_to_the_inner_kind() {
        use PublishSubscribeOpenOrCreateError as E;
        let cases = [
            (
                E::PublishSubscribeOpenError(PublishSubscribeOpenError::IncompatibleTypes),
                BusErrorKind::IncompatibleType,
            ),
            (
                E::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfPublishers,
                ),
                BusErrorKind::IncompatibleSettings,
            ),
            (
                E::PublishSubscribeOpenError(PublishSubscribeOpenError::ExceedsMaxNumberOfNodes),
                BusErrorKind::TooManyNodes,
            ),
            (
                E::PublishSubscribeCreateError(
                    PublishSubscribeCreateError::ServiceInCorruptedState,
                ),
                BusErrorKind::Corrupted,
            ),
            (E::SystemInFlux, BusErrorKind::ServiceInUse),
        ];
        for (error, kind) in cases {
            assert_eq!(error.kind(), kind, "{error:?}");
        }
        assert_eq!(
            RequestSendError::SendError(SendError::ConnectionCorrupted).kind(),
            BusErrorKind::Corrupted
        );
        assert_eq!(LoanError::OutOfMemory.kind(), BusErrorKind::Other);
        assert_eq!(
            EventOpenOrCreateError::EventOpenError(EventOpenError::Interrupt).kind(),
            BusErrorKind::Interrupted
        );
    }

    #[test]
    fn message_is_one_line_naming_call_service_and_kind_with_the_iceoryx_error_as_source() {
        let e = BusError::iceoryx(
            BusOperation::CreatePublisher,
            "ens/imu",
            PublisherCreateError::ExceedsMaxSupportedPublishers,
        );
        assert_eq!(e.kind(), BusErrorKind::TooManyPublishers);
        assert_eq!(e.name(), "ens/imu");
        assert_eq!(
            e.to_string(),
            "creating a publisher on \"ens/imu\" failed: too many publishers"
        );
        let source = e.source().expect("iceoryx2 error kept");
        assert_eq!(
            source.downcast_ref::<PublisherCreateError>(),
            Some(&PublisherCreateError::ExceedsMaxSupportedPublishers)
        );

        let nameless = BusError::iceoryx(
            BusOperation::CreateWaitSet,
            "",
            WaitSetCreateError::InternalError,
        );
        assert_eq!(
            nameless.to_string(),
            "creating a WaitSet failed: iceoryx2 error"
        );

        let rule = BusError::invalid_name(BusOperation::CheckPrefix, "a b", "use [a-z]");
        assert_eq!(
            rule.to_string(),
            "checking ensemble prefix \"a b\" failed: invalid name (use [a-z])"
        );
        assert!(rule.source().is_none());
    }
}
