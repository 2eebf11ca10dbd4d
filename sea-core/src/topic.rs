//! The topics of a stack, in one table: each message type is tied to its
//! topic ([`Message::TOPIC`]), so a sender or receiver is opened by type
//! alone and a mismatch is a compile error. The same table gives the
//! service names, the record's frame kinds ([`Frame`]: the recorded topics)
//! and the list the recorder subscribes to ([`visit_recorded`]).

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::msg::{
    AckMsg, CommandMsg, HorizonMsg, OperatorMsg, ParamsMsg, PredictionMsg, SafetyMsg, SetpointMsg, StateMsg, StatusMsg,
};

/// A message of the contract: its type names its topic.
pub trait Message: Debug + ZeroCopySend + Copy + 'static {
    /// The topic it travels on.
    const TOPIC: Topic;
}

/// Called once per recorded message type by [`visit_recorded`].
pub trait VisitRecorded {
    /// The visitor's error.
    type Error;
    /// One recorded type `M` (its frame is `Frame::from(m)`).
    fn visit<M: Message + Into<Frame>>(&mut self) -> Result<(), Self::Error>;
}

/// The table: `Variant(Type) = "service name", recorded | live;` with the doc of each topic.
macro_rules! topics {
    ($( #[doc = $doc:literal] $variant:ident($ty:ty) = $name:literal, $kind:ident; )*) => {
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

            /// Whether each axis of a robot has its own service of this topic
            /// (every topic but the processes' status and the operator's
            /// requests, which are the robot's).
            pub fn per_axis(self) -> bool {
                !matches!(self, Topic::Status | Topic::Operator)
            }

            /// The service name of the topic for axis `axis` (0-based): axis 0
            /// is the plain name (a one-axis stack is unchanged), axis i > 0
            /// `name/i`; a robot-wide topic has one name for every axis.
            pub fn service_name(self, axis: usize) -> String {
                if axis == 0 || !self.per_axis() {
                    self.name().to_string()
                } else {
                    format!("{}/{axis}", self.name())
                }
            }
        }

        $( impl Message for $ty { const TOPIC: Topic = Topic::$variant; } )*

        topics!(@frames [] [] $( #[doc = $doc] $variant($ty), $kind; )*);
    };
    (@recorded recorded) => { true };
    (@recorded live) => { false };
    // Collect the recorded rows, then define the frame enum and the visitor over them.
    (@frames [$($frames:tt)*] [$($tys:ty,)*] #[doc = $doc:literal] $variant:ident($ty:ty), recorded; $($rest:tt)*) => {
        topics!(@frames [$($frames)* #[doc = $doc] $variant($ty),] [$($tys,)* $ty,] $($rest)*);
    };
    (@frames [$($frames:tt)*] [$($tys:ty,)*] #[doc = $doc:literal] $variant:ident($ty:ty), live; $($rest:tt)*) => {
        topics!(@frames [$($frames)*] [$($tys,)*] $($rest)*);
    };
    (@frames [$( #[doc = $doc:literal] $variant:ident($ty:ty), )*] [$($tys:ty,)*]) => {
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

        $( impl From<$ty> for Frame {
            fn from(m: $ty) -> Self {
                Frame::$variant(m)
            }
        } )*

        /// Call `v.visit::<M>()` for every recorded message type, in table order.
        pub fn visit_recorded<V: VisitRecorded>(v: &mut V) -> Result<(), V::Error> {
            $( v.visit::<$tys>()?; )*
            Ok(())
        }
    };
}

topics! {
    /// drive-io → all: the sampled state.
    State(StateMsg) = "sea/state", recorded;
    /// observer → controller: the prediction of the next cycle's estimate.
    Prediction(PredictionMsg) = "sea/prediction", recorded;
    /// controller → drive-io: the command.
    Command(CommandMsg) = "sea/command", recorded;
    /// controller → drive-io: the references of the next cycles (the fallback while commands are late).
    Horizon(HorizonMsg) = "sea/horizon", live;
    /// tui → observer, controller: parameter requests.
    Params(ParamsMsg) = "sea/params", recorded;
    /// every process → tui, launcher: status.
    Status(StatusMsg) = "sea/status", recorded;
    /// supervisor → drive-io, all: the safety heartbeat.
    Safety(SafetyMsg) = "sea/safety", recorded;
    /// tui, `sea estop|reset` → supervisor: operator requests.
    Operator(OperatorMsg) = "sea/operator", recorded;
    /// tui → controller: force reference changes.
    Setpoint(SetpointMsg) = "sea/setpoint", recorded;
    /// observer, controller → all: answers to parameter and setpoint requests.
    Ack(AckMsg) = "sea/ack", recorded;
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
            fn visit<M: Message + Into<Frame>>(&mut self) -> Result<(), ()> {
                self.0.push(M::TOPIC);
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
    fn each_axis_has_its_own_services_but_status_and_operator_are_the_robots() {
        assert_eq!(Topic::State.service_name(0), "sea/state");
        assert_eq!(Topic::State.service_name(3), "sea/state/3");
        assert_eq!(Topic::Safety.service_name(15), "sea/safety/15");
        assert_eq!(Topic::Status.service_name(3), "sea/status");
        assert_eq!(Topic::Operator.service_name(2), "sea/operator");
        let mut names: Vec<String> = (0..16).flat_map(|a| Topic::ALL.iter().map(move |t| t.service_name(a))).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 16 * (Topic::ALL.len() - 2) + 2);
    }
}
