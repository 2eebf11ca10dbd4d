//! The topics of a stack, in one table: each message type is tied to its
//! topic ([`Message::TOPIC`]) and to what travels on it ([`Transported`]):
//! a per-cycle topic carries every axis's message of the cycle in one
//! [`Axes`] (`batched`), a request or status topic single messages
//! (`single`). A sender or receiver is opened by type alone and a mismatch
//! is a compile error. The same table gives the service names, the record's
//! frame kinds ([`Frame`]: the recorded topics, one axis's message each) and
//! the list the recorder subscribes to ([`visit_recorded`]).

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::msg::{
    AckMsg, Axes, AxisMessage, CommandMsg, HorizonMsg, OperatorMsg, ParamsMsg, PredictionMsg, ReferenceMsg, SafetyMsg,
    SetpointMsg, StateMsg, StatusMsg, StreamMsg,
};

/// A message of the contract (one axis's, or the robot's): its type names its topic.
pub trait Message: Debug + ZeroCopySend + Copy + 'static {
    /// The topic it belongs to.
    const TOPIC: Topic;
}

/// What travels on a topic: [`Axes`] of a per-cycle message, or a single
/// request or status message.
pub trait Transported: Debug + ZeroCopySend + Copy + 'static {
    /// The topic.
    const TOPIC: Topic;

    /// A copy of a received message (out of shared memory). [`Axes`] copies
    /// only the axes it uses: the rest of its capacity is never read.
    fn received(sample: &Self) -> Self {
        *sample
    }
}

/// Called once per recorded message type by [`visit_recorded`].
pub trait VisitRecorded {
    /// The visitor's error.
    type Error;
    /// A recorded per-cycle type `M`: it travels as `Axes<M>`, each axis's a frame.
    fn batched<M: Message + AxisMessage + Into<Frame>>(&mut self) -> Result<(), Self::Error>
    where
        Axes<M>: Transported;
    /// A recorded single type `M` (its frame is `Frame::from(m)`).
    fn single<M: Message + Transported + Into<Frame>>(&mut self) -> Result<(), Self::Error>;
}

/// The table: `Variant(Type) = "service name", recorded | live, batched | single;` with the doc of each topic.
macro_rules! topics {
    ($( #[doc = $doc:literal] $variant:ident($ty:ty) = $name:literal, $kind:ident, $wire:ident; )*) => {
        /// The topics of a stack.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Topic {
            $( #[doc = $doc] $variant, )*
        }

        impl Topic {
            /// Every topic, in table order.
            pub const ALL: &'static [Topic] = &[$(Topic::$variant,)*];

            /// Service name of the topic.
            pub fn name(self) -> &'static str {
                match self { $(Topic::$variant => $name,)* }
            }

            /// Whether the recorder keeps its messages (a live-only topic is not in records).
            pub fn recorded(self) -> bool {
                match self { $(Topic::$variant => topics!(@recorded $kind),)* }
            }

            /// Whether it carries every axis's message of a cycle in one [`Axes`].
            pub fn batched(self) -> bool {
                match self { $(Topic::$variant => topics!(@batched $wire),)* }
            }

            /// The service name of the topic, or of a copy of it numbered
            /// `copy` (0 is the topic itself; `sea bench ipc --axes` measures
            /// a topic per axis on such copies).
            pub fn service_name(self, copy: usize) -> String {
                if copy == 0 {
                    self.name().to_string()
                } else {
                    format!("{}/{copy}", self.name())
                }
            }
        }

        $( impl Message for $ty { const TOPIC: Topic = Topic::$variant; } )*
        $( topics!(@wire $wire $variant $ty); )*

        topics!(@frames [] [] $( #[doc = $doc] $variant($ty), $kind, $wire; )*);
    };
    (@recorded recorded) => { true };
    (@recorded live) => { false };
    (@batched batched) => { true };
    (@batched single) => { false };
    (@wire batched $variant:ident $ty:ty) => {
        impl Transported for Axes<$ty> {
            const TOPIC: Topic = Topic::$variant;
            fn received(sample: &Self) -> Self {
                sample.compact_copy()
            }
        }
    };
    (@wire single $variant:ident $ty:ty) => { impl Transported for $ty { const TOPIC: Topic = Topic::$variant; } };
    (@visit batched $v:ident $ty:ty) => { $v.batched::<$ty>()? };
    (@visit single $v:ident $ty:ty) => { $v.single::<$ty>()? };
    // Collect the recorded rows, then define the frame enum and the visitor over them.
    (@frames [$($frames:tt)*] [$($tys:tt)*] #[doc = $doc:literal] $variant:ident($ty:ty), recorded, $wire:ident; $($rest:tt)*) => {
        topics!(@frames [$($frames)* #[doc = $doc] $variant($ty),] [$($tys)* ($wire $ty)] $($rest)*);
    };
    (@frames [$($frames:tt)*] [$($tys:tt)*] #[doc = $doc:literal] $variant:ident($ty:ty), live, $wire:ident; $($rest:tt)*) => {
        topics!(@frames [$($frames)*] [$($tys)*] $($rest)*);
    };
    (@frames [$( #[doc = $doc:literal] $variant:ident($ty:ty), )*] [$(($wire:ident $tys:ty))*]) => {
        /// One recorded message: a frame of the record, one kind per recorded topic.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        pub enum Frame {
            $( #[doc = $doc] $variant($ty), )*
        }

        impl Frame {
            /// The topic the message came on.
            pub fn topic(&self) -> Topic {
                match self { $(Frame::$variant(_) => Topic::$variant,)* }
            }
        }

        impl Frame {
            /// The axis a request or its answer names ([`crate::msg::AXIS_ALL`]: every
            /// axis); None for the robot's messages (status, operator) and for
            /// per-cycle ones (their axis is their place in [`Axes`]).
            pub fn axis(&self) -> Option<u32> {
                match self {
                    Frame::Params(p) => Some(p.axis),
                    Frame::Setpoint(s) => Some(s.axis),
                    Frame::Ack(a) => Some(a.axis),
                    Frame::Stream(s) => Some(s.axis),
                    _ => None,
                }
            }
        }

        $( impl From<$ty> for Frame {
            fn from(m: $ty) -> Self {
                Frame::$variant(m)
            }
        } )*

        /// Call `v.batched::<M>()` or `v.single::<M>()` for every recorded message type, in table order.
        pub fn visit_recorded<V: VisitRecorded>(v: &mut V) -> Result<(), V::Error> {
            $( topics!(@visit $wire v $tys); )*
            Ok(())
        }
    };
}

topics! {
    /// drive-io → all: the sampled state.
    State(StateMsg) = "sea/state", recorded, batched;
    /// observer → controller: the prediction of the next cycle's estimate.
    Prediction(PredictionMsg) = "sea/prediction", recorded, batched;
    /// controller → drive-io: the command.
    Command(CommandMsg) = "sea/command", recorded, batched;
    /// controller → drive-io: the references of the next cycles (the fallback while commands are late).
    Horizon(HorizonMsg) = "sea/horizon", live, batched;
    /// tui → observer, controller: parameter requests (naming their axis, or all).
    Params(ParamsMsg) = "sea/params", recorded, single;
    /// every process → tui, launcher: status.
    Status(StatusMsg) = "sea/status", recorded, single;
    /// supervisor → drive-io, all: the safety heartbeat.
    Safety(SafetyMsg) = "sea/safety", recorded, batched;
    /// tui, `sea estop|reset` → supervisor: operator requests.
    Operator(OperatorMsg) = "sea/operator", recorded, single;
    /// tui → controller: force reference changes (naming their axis, or all).
    Setpoint(SetpointMsg) = "sea/setpoint", recorded, single;
    /// observer, controller → all: answers to parameter and setpoint requests (naming their axis).
    Ack(AckMsg) = "sea/ack", recorded, single;
    /// applications → controller: streamed references (every axis's slot).
    Reference(ReferenceMsg) = "sea/reference", recorded, batched;
    /// controller → tui, applications: what drives each axis (naming its axis).
    Stream(StreamMsg) = "sea/stream", recorded, single;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_names_every_topic_once_and_frames_are_the_recorded_ones() {
        let mut names: Vec<&str> = Topic::ALL.iter().map(|t| t.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), Topic::ALL.len());
        struct Count(Vec<Topic>);
        impl VisitRecorded for Count {
            type Error = ();
            fn batched<M: Message + AxisMessage + Into<Frame>>(&mut self) -> Result<(), ()>
            where
                Axes<M>: Transported,
            {
                assert_eq!(<Axes<M> as Transported>::TOPIC, M::TOPIC);
                assert!(M::TOPIC.batched());
                self.0.push(M::TOPIC);
                Ok(())
            }
            fn single<M: Message + Transported + Into<Frame>>(&mut self) -> Result<(), ()> {
                assert_eq!(<M as Transported>::TOPIC, <M as Message>::TOPIC);
                assert!(!<M as Message>::TOPIC.batched());
                self.0.push(<M as Message>::TOPIC);
                Ok(())
            }
        }
        let mut c = Count(Vec::new());
        visit_recorded(&mut c).unwrap();
        let recorded: Vec<Topic> = Topic::ALL.iter().copied().filter(|t| t.recorded()).collect();
        assert_eq!(c.0, recorded);
        assert!(!Topic::Horizon.recorded());
        assert_eq!(Frame::from(StateMsg::default()).topic(), Topic::State);
        assert_eq!(<CommandMsg as Message>::TOPIC.name(), "sea/command");
    }

    #[test]
    fn per_cycle_topics_carry_every_axis_and_requests_travel_alone() {
        let batched: Vec<Topic> = Topic::ALL.iter().copied().filter(|t| t.batched()).collect();
        let per_cycle =
            [Topic::State, Topic::Prediction, Topic::Command, Topic::Horizon, Topic::Safety, Topic::Reference];
        assert_eq!(batched, per_cycle);
        assert_eq!(<Axes<StateMsg> as Transported>::TOPIC, Topic::State);
        assert_eq!(<ParamsMsg as Transported>::TOPIC, Topic::Params);
        assert_eq!(Topic::State.service_name(0), "sea/state");
        assert_eq!(Topic::State.service_name(3), "sea/state/3");
    }
}
