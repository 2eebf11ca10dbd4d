//! The iceoryx2 services of one stack. Every stack has its own iceoryx2
//! prefix (`sea_<prefix>_`), so several stacks and parallel tests never meet,
//! and its files can be found and removed by that prefix.
//!
//! Each topic is a publish-subscribe service plus an event service of the
//! same name: a sender publishes then notifies; a receiver polls, or blocks
//! on the event when it has nothing better to do.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use thiserror::Error;

/// A failure of the IPC layer, naming the topic.
#[derive(Debug, Error)]
pub enum IpcError {
    /// The stack prefix is not usable.
    #[error("invalid stack prefix `{0}`: use 1-32 characters a-z, A-Z, 0-9, '-' or '_'")]
    Prefix(String),
    /// A service exists with another message layout (an older or newer binary).
    #[error("topic `{topic}` was created with another message layout than contract v{version} of this binary; stop the other processes of stack `{prefix}` or rebuild them")]
    Incompatible {
        /// Topic name.
        topic: &'static str,
        /// Stack prefix.
        prefix: String,
        /// Contract version of this binary.
        version: u32,
    },
    /// Any other iceoryx2 failure.
    #[error("iceoryx2 {what} `{topic}`")]
    Iceoryx {
        /// What was attempted.
        what: &'static str,
        /// Topic (or node) name.
        topic: String,
        /// The error iceoryx2 returned.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

pub use sea_core::topic::{Message, Topic, Transported};

/// Largest queue a subscriber may ask for (the recorder's: 2 s at 2 kHz).
pub const MAX_BUFFER: usize = 4096;
/// Queue of a stage's inputs: rides out a 128 ms stall at 2 kHz without
/// dropping a message (a dropped state would force the observer to re-seed).
pub const STAGE_BUFFER: usize = 256;

/// The recorder's queue of a per-cycle topic: 0.5 s at 2 kHz (it drains
/// every millisecond), a quarter of [`MAX_BUFFER`] because every message
/// holds [`sea_core::msg::AXES_MAX`] axes.
pub const BATCHED_MAX_BUFFER: usize = 1024;

/// Queue of a live per-cycle topic's receiver (the horizon: drive-io keeps the newest).
const LIVE_MAX_BUFFER: usize = 16;

/// Largest queue a subscriber of `topic` may ask for. The publisher's shared
/// memory is sized by it times the subscribers, so a per-cycle topic (16
/// axes a message: 2.3 kB a state, 31 kB a horizon) gets less than a
/// request or status topic: about 120 MB for the whole stack. Mapping it
/// is what `mlockall` populates when a subscriber connects.
fn max_buffer(topic: Topic) -> usize {
    match (topic.batched(), topic.recorded()) {
        (false, _) => MAX_BUFFER,
        (true, true) => BATCHED_MAX_BUFFER,
        (true, false) => LIVE_MAX_BUFFER,
    }
}

/// Subscribers a topic may have: stages, the recorder, the dashboard (two),
/// `sea` operator commands.
fn max_subscribers(topic: Topic) -> usize {
    if topic.batched() {
        10
    } else {
        16
    }
}

/// The iceoryx2 prefix of a stack's files.
pub fn file_prefix(prefix: &str) -> String {
    format!("sea_{prefix}_")
}

fn valid_prefix(prefix: &str) -> bool {
    (1..=32).contains(&prefix.len()) && prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

fn ice(what: &'static str, topic: impl Into<String>, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::Iceoryx { what, topic: topic.into(), source: Box::new(e) }
}

/// One process's connection to a stack.
pub struct Stack {
    node: Node<ipc::Service>,
    prefix: String,
}

impl Debug for Stack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stack").field("prefix", &self.prefix).finish()
    }
}

/// Publisher side of a topic: publish, then wake the listeners.
pub struct Sender<T: Transported> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

/// Subscriber side of a topic.
pub struct Receiver<T: Transported> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
}

impl Stack {
    /// Join stack `prefix` as node `node_name` (cleans up dead nodes of the stack on the way).
    pub fn join(prefix: &str, node_name: &str) -> Result<Self, IpcError> {
        if !valid_prefix(prefix) {
            return Err(IpcError::Prefix(prefix.into()));
        }
        let mut config = Config::default();
        config.global.prefix = FileName::new(file_prefix(prefix).as_bytes()).map_err(|e| ice("prefix", prefix, e))?;
        let name = NodeName::new(node_name).map_err(|e| ice("node name", node_name, e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| ice("node", node_name, e))?;
        Ok(Self { node, prefix: prefix.into() })
    }

    /// The stack prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn pubsub<T: Transported>(
        &self,
        service: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
        let topic = T::TOPIC;
        let name = ServiceName::new(service).map_err(|e| ice("service name", service, e))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(4)
            .max_subscribers(max_subscribers(topic))
            .max_nodes(32)
            .history_size(1)
            .subscriber_max_buffer_size(max_buffer(topic))
            .subscriber_max_borrowed_samples(4)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| match e {
                iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::IncompatibleTypes,
                ) => IpcError::Incompatible { topic: topic.name(), prefix: self.prefix.clone(), version: sea_core::msg::CONTRACT_VERSION },
                e => ice("service", service, e),
            })
    }

    fn event(
        &self,
        service: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = ServiceName::new(service).map_err(|e| ice("service name", service, e))?;
        self.node
            .service_builder(&name)
            .event()
            .max_notifiers(8)
            .max_listeners(16)
            .max_nodes(32)
            .open_or_create()
            .map_err(|e| ice("event", service, e))
    }

    /// A sender on `T`'s topic.
    pub fn sender<T: Transported>(&self) -> Result<Sender<T>, IpcError> {
        self.sender_at(0)
    }

    /// A sender on copy `copy` of `T`'s topic ([`Topic::service_name`]; 0 is the topic).
    pub fn sender_at<T: Transported>(&self, copy: usize) -> Result<Sender<T>, IpcError> {
        let service = T::TOPIC.service_name(copy);
        let publisher =
            self.pubsub::<T>(&service)?.publisher_builder().create().map_err(|e| ice("publisher", &*service, e))?;
        let notifier = self.event(&service)?.notifier_builder().create().map_err(|e| ice("notifier", &*service, e))?;
        Ok(Sender { publisher, notifier })
    }

    /// A receiver on `T`'s topic keeping up to `buffer` unread messages (the oldest are dropped).
    pub fn receiver<T: Transported>(&self, buffer: usize) -> Result<Receiver<T>, IpcError> {
        self.receiver_at(0, buffer)
    }

    /// A receiver on copy `copy` of `T`'s topic keeping up to `buffer` unread messages.
    pub fn receiver_at<T: Transported>(&self, copy: usize, buffer: usize) -> Result<Receiver<T>, IpcError> {
        let service = T::TOPIC.service_name(copy);
        let subscriber = self
            .pubsub::<T>(&service)?
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, max_buffer(T::TOPIC)))
            .create()
            .map_err(|e| ice("subscriber", &*service, e))?;
        let listener = self.event(&service)?.listener_builder().create().map_err(|e| ice("listener", &*service, e))?;
        Ok(Receiver { subscriber, listener })
    }

    /// Names of the live nodes of this stack (dead ones are cleaned up on the way).
    pub fn live_nodes(&self) -> Vec<String> {
        let mut names = Vec::new();
        let _ = Node::<ipc::Service>::list(self.node.config(), |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(d) = iceoryx2::node::NodeView::details(&view) {
                        names.push(d.name().to_string());
                    }
                }
                NodeState::Dead(view) => {
                    let _ = view.try_remove_stale_resources();
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        names
    }
}

impl<T: Transported> Sender<T> {
    /// Publish `msg` and wake the listeners. Never blocks (safe overflow).
    pub fn send(&self, msg: T) -> Result<(), IpcError> {
        self.publish(msg)?;
        self.notify()
    }

    /// Publish `msg` without waking anyone: pollers see it at once; call
    /// [`Self::notify`] later (off the critical path) for event waiters.
    pub fn publish(&self, msg: T) -> Result<(), IpcError> {
        self.publisher.send_copy(msg).map_err(|e| ice("send", T::TOPIC.name(), e))?;
        Ok(())
    }

    /// Wake the listeners of the topic.
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier.notify().map_err(|e| ice("notify", T::TOPIC.name(), e))?;
        Ok(())
    }
}

impl<T: Transported> Receiver<T> {
    /// The next unread message, if any.
    pub fn try_next(&self) -> Result<Option<T>, IpcError> {
        Ok(self.subscriber.receive().map_err(|e| ice("receive", T::TOPIC.name(), e))?.map(|s| T::received(&s)))
    }

    /// Drain the queue and return the newest message, if any.
    pub fn latest(&self) -> Result<Option<T>, IpcError> {
        let mut last = None;
        while let Some(m) = self.try_next()? {
            last = Some(m);
        }
        Ok(last)
    }

    /// Block until a notification arrives or `timeout` passes (millisecond
    /// granularity: a fallback wait, never a cycle deadline). Pending
    /// notifications are consumed.
    pub fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) => Ok(()),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(ice("wait", T::TOPIC.name(), e)),
        }
    }
}
