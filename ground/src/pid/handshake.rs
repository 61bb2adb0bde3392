//! Arming handshake that keeps both daemons on the same controller (docs/baseline.md, "Selecting
//! the controller").
//!
//! The frame fields mean the same to both controllers, so a mismatch would fly, but as a hybrid
//! (PID position loop on a backstepping attitude loop, or the reverse) that neither the operator
//! nor a comparison asked for. Rule:
//!
//! - a ground running the PID cascade reads the vehicle's read-only parameter
//!   [`CONTROLLER_PARAM_ID`] while arming and sends the arm command only once the vehicle answered
//!   `pid`; any other answer (`backstepping`, or "unknown parameter" from a vehicle that predates
//!   the baseline) aborts the mission before the motors start;
//! - a vehicle configured for `pid` refuses to arm until a ground has asked for that parameter, so
//!   a backstepping ground (which never asks) cannot arm it.
//!
//! A backstepping ground with a backstepping vehicle exchanges nothing new: flights are
//! bit-identical to those before the baseline existed.

use core::time::Duration;

pub use common::controller_kind::{CONTROLLER_PARAM_ID, ControllerKind};

/// Where the check stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandshakeState {
    /// Not confirmed yet: do not arm.
    Pending,
    /// The vehicle runs the expected controller (or no check is needed).
    Confirmed,
    /// The vehicle answered something else (`None`: it does not know the parameter).
    Mismatch(Option<ControllerKind>),
    /// No answer after the allowed number of queries.
    NoAnswer,
}

/// The ground's side of the handshake, sans-IO.
#[derive(Debug, Clone)]
pub struct ControllerHandshake {
    expected: ControllerKind,
    state: HandshakeState,
    next_query: Option<Duration>,
    queries: u32,
}

impl ControllerHandshake {
    /// The check for a ground running `expected`: a backstepping ground needs none.
    pub fn new(expected: ControllerKind) -> Self {
        let state = match expected {
            ControllerKind::Backstepping => HandshakeState::Confirmed,
            ControllerKind::Pid => HandshakeState::Pending,
        };
        ControllerHandshake {
            expected,
            state,
            next_query: None,
            queries: 0,
        }
    }

    /// Where it stands.
    pub fn state(&self) -> HandshakeState {
        self.state
    }

    /// Whether the arm command may be sent.
    pub fn confirmed(&self) -> bool {
        self.state == HandshakeState::Confirmed
    }

    /// While pending: whether to send a `ParamGet(CONTROLLER_PARAM_ID)` at `now`; queries are spaced
    /// by `retry` \[s\] and give up (state [`HandshakeState::NoAnswer`]) after `attempts`.
    pub fn poll_query(&mut self, now: Duration, retry: Duration, attempts: u32) -> bool {
        if self.state != HandshakeState::Pending || self.next_query.is_some_and(|t| now < t) {
            return false;
        }
        if self.queries >= attempts {
            self.state = HandshakeState::NoAnswer;
            return false;
        }
        self.queries += 1;
        self.next_query = Some(now + retry);
        true
    }

    /// A `ParamValue` arrived: `ok` false means the vehicle does not know the parameter.
    pub fn on_param_value(&mut self, id: u16, value: f32, ok: bool) {
        if id != CONTROLLER_PARAM_ID || self.state != HandshakeState::Pending {
            return;
        }
        let got = if ok {
            ControllerKind::from_code(value)
        } else {
            None
        };
        self.state = if got == Some(self.expected) {
            HandshakeState::Confirmed
        } else {
            HandshakeState::Mismatch(got)
        };
    }

    /// Why arming is impossible, for the mission's abort reason (`None` while pending or confirmed).
    pub fn failure(&self) -> Option<&'static str> {
        match self.state {
            HandshakeState::Mismatch(Some(ControllerKind::Backstepping)) => {
                Some("vehicle runs the backstepping controller, ground the PID cascade")
            }
            HandshakeState::Mismatch(_) => {
                Some("vehicle does not report the PID controller (older firmware?)")
            }
            HandshakeState::NoAnswer => Some("vehicle never reported its controller"),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: Duration = Duration::from_millis(100);

    #[test]
    fn backstepping_needs_no_query() {
        let mut h = ControllerHandshake::new(ControllerKind::Backstepping);
        assert!(h.confirmed());
        assert!(!h.poll_query(Duration::ZERO, R, 3));
    }

    #[test]
    fn pid_confirms_only_on_a_pid_answer() {
        let mut h = ControllerHandshake::new(ControllerKind::Pid);
        assert!(!h.confirmed());
        assert!(h.poll_query(Duration::ZERO, R, 3));
        assert!(!h.poll_query(Duration::from_millis(50), R, 3));
        assert!(h.poll_query(Duration::from_millis(100), R, 3));
        h.on_param_value(0x0101, 1.0, true);
        assert!(!h.confirmed());
        h.on_param_value(CONTROLLER_PARAM_ID, 1.0, true);
        assert!(h.confirmed() && h.failure().is_none());

        for (value, ok) in [(0.0, true), (0.0, false), (7.0, true)] {
            let mut h = ControllerHandshake::new(ControllerKind::Pid);
            h.on_param_value(CONTROLLER_PARAM_ID, value, ok);
            assert!(!h.confirmed() && h.failure().is_some(), "{value} {ok}");
        }
    }

    #[test]
    fn gives_up_after_the_attempts() {
        let mut h = ControllerHandshake::new(ControllerKind::Pid);
        let mut sent = 0;
        for k in 0..10 {
            sent += u32::from(h.poll_query(R * k, R, 3));
        }
        assert_eq!(sent, 3);
        assert_eq!(h.state(), HandshakeState::NoAnswer);
        assert!(h.failure().is_some());
    }
}
