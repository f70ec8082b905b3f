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

/// A fieldless enum whose `Display` is the text beside each variant.
macro_rules! described {
    ($(#[$meta:meta])* pub enum $name:ident { $($(#[$vmeta:meta])* $variant:ident => $text:literal,)* }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[non_exhaustive]
        pub enum $name {
            $($(#[$vmeta])* $variant,)*
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(match self {
                    $(Self::$variant => $text,)*
                })
            }
        }
    };
}

described! {
    /// What went wrong, in terms a caller can act on.
    pub enum BusErrorKind {
        /// An ensemble prefix, node or service name iceoryx2 cannot use.
        InvalidName => "invalid name",
        /// The iceoryx2 node could not be created.
        NodeCreation => "the node could not be created",
        /// The service's `max_publishers` is reached. A SIGKILLed process's ports count until dead-node
        /// cleanup runs (DESIGN.md).
        TooManyPublishers => "too many publishers",
        TooManySubscribers => "too many subscribers",
        TooManyNotifiers => "too many notifiers",
        TooManyListeners => "too many listeners",
        /// The control channel has one server: another supervisor already serves this ensemble.
        TooManyServers => "it already has a server",
        TooManyClients => "too many clients",
        /// The service's (or the configuration's) `max_nodes` is reached.
        TooManyNodes => "too many nodes",
        /// The service exists with another payload type (name, size or alignment) or messaging pattern.
        IncompatibleType => "it exists with another payload type or messaging pattern",
        /// The service exists with other settings (QoS limits, attributes, iceoryx2 version), or a port
        /// asked for more than the service allows.
        IncompatibleSettings => "it exists with other settings",
        /// Another process is creating or removing the service right now (or died while creating it).
        ServiceInUse => "another process is creating or removing it",
        /// The service's or the system's shared state is corrupted.
        Corrupted => "its shared state is corrupted",
        PermissionDenied => "permission denied",
        /// A signal interrupted the call.
        Interrupted => "interrupted by a signal",
        /// Any other iceoryx2 failure; the source says which.
        Other => "iceoryx2 error",
    }
}

described! {
    /// The bus call that failed; with the name it reads `creating a publisher on "ens/imu"`.
    pub enum BusOperation {
        CheckPrefix => "checking ensemble prefix",
        CheckName => "checking name",
        CreateNode => "creating node",
        OpenService => "opening service",
        CreatePublisher => "creating a publisher on",
        CreateSubscriber => "creating a subscriber on",
        CreateNotifier => "creating a notifier on",
        CreateListener => "creating a listener on",
        CreateServer => "creating the server of",
        CreateClient => "creating a client of",
        Send => "sending on",
        Receive => "receiving on",
        UpdateConnections => "updating the connections of",
        Notify => "notifying on",
        WaitForEvents => "waiting for events on",
        CreateWaitSet => "creating a WaitSet",
        AttachToWaitSet => "attaching to a WaitSet the listener on",
        ListNodes => "listing the nodes of ensemble",
        CleanDeadNodes => "cleaning the dead nodes of ensemble",
        ListServices => "listing the services of ensemble",
        ListEnsembles => "listing the running ensembles",
        PrepareRoot => "preparing the iceoryx2 root of ensemble",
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
    rule: Option<std::borrow::Cow<'static, str>>,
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

    /// A file-system step of the bus's own (the ensemble's root directory) failed.
    pub(crate) fn io(operation: BusOperation, name: &str, source: std::io::Error) -> Self {
        Self {
            kind: match source.kind() {
                std::io::ErrorKind::PermissionDenied => BusErrorKind::PermissionDenied,
                _ => BusErrorKind::Other,
            },
            operation,
            name: name.to_string(),
            // The io error says which directory and why: part of the one line (and not repeated
            // as a source).
            rule: Some(source.to_string().into()),
            source: None,
        }
    }

    /// `name` broke one of the bus's own naming rules.
    pub(crate) fn invalid_name(operation: BusOperation, name: &str, rule: &'static str) -> Self {
        Self {
            kind: BusErrorKind::InvalidName,
            operation,
            name: name.to_string(),
            rule: Some(rule.into()),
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
        self.rule
            .as_ref()
            .map(|r| format!(" ({r})"))
            .unwrap_or_default()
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

/// `classify!` for the service builders' open and create errors, which share most variants.
macro_rules! classify_service {
    (
        open { $($open:ident { $($($ov:ident)|+ => $ok:ident),* $(,)? })* }
        create { $($create:ident { $($($cv:ident)|+ => $ck:ident),* $(,)? })* }
    ) => {
        classify! {
            $($open {
                ExceedsMaxNumberOfNodes => TooManyNodes,
                DoesNotExist | HangsInCreation | IsMarkedForDestruction => ServiceInUse,
                ServiceInCorruptedState => Corrupted,
                InsufficientPermissions => PermissionDenied,
                Interrupt => Interrupted,
                $($($ov)|+ => $ok),*
            })*
            $($create {
                ServiceInCorruptedState => Corrupted,
                InsufficientPermissions => PermissionDenied,
                Interrupt => Interrupted,
                $($($cv)|+ => $ck),*
            })*
        }
    };
}

classify_service! {
    open {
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
        }
    }
    create {
        PublishSubscribeCreateError {
            SubscriberBufferMustBeLargerThanHistorySize => IncompatibleSettings,
            AlreadyExists | IsBeingCreatedByAnotherInstance | HangsInCreation => ServiceInUse,
        }
        EventCreateError {
            EventIdExceedsMaxSupportedValue => IncompatibleSettings,
            AlreadyExists | IsBeingCreatedByAnotherInstance => ServiceInUse,
        }
        RequestResponseCreateError {
            AlreadyExists | IsBeingCreatedByAnotherInstance | HangsInCreation => ServiceInUse,
        }
    }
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
