//! The law a [`crate::station::Station`] runs: the paper's backstepping law or the PID cascade. Both
//! produce a [`GroundOutput`] (the same frame) and have the same integrator switches.

use common::controller_kind::ControllerKind;

use crate::gains::GroundGains;
use crate::law::{GroundLaw, GroundOutput, PoseEstimate};
use crate::pid::gains::PidGroundGains;
use crate::pid::law::PidGroundLaw;
use crate::trajectory::RefSample;

/// One of the two ground laws.
#[derive(Debug, Clone)]
pub enum GroundController {
    /// The paper's law (9), lines 1–4.
    Backstepping(GroundLaw),
    /// The PID cascade's position and velocity loops.
    Pid(PidGroundLaw),
}

impl From<GroundLaw> for GroundController {
    fn from(l: GroundLaw) -> Self {
        GroundController::Backstepping(l)
    }
}

impl From<PidGroundLaw> for GroundController {
    fn from(l: PidGroundLaw) -> Self {
        GroundController::Pid(l)
    }
}

impl GroundController {
    /// The law of `kind`, with the backstepping or PID gains given.
    pub fn new(kind: ControllerKind, backstepping: GroundGains, pid: PidGroundGains) -> Self {
        match kind {
            ControllerKind::Backstepping => GroundLaw::new(backstepping).into(),
            ControllerKind::Pid => PidGroundLaw::new(pid).into(),
        }
    }

    /// Which one.
    pub fn kind(&self) -> ControllerKind {
        match self {
            GroundController::Backstepping(_) => ControllerKind::Backstepping,
            GroundController::Pid(_) => ControllerKind::Pid,
        }
    }

    /// One step (see [`GroundLaw::update`], [`PidGroundLaw::update`]); `dt` \[s\].
    pub fn update(&mut self, est: &PoseEstimate, r: &RefSample, dt: f64) -> GroundOutput {
        match self {
            GroundController::Backstepping(l) => l.update(est, r, dt),
            GroundController::Pid(l) => l.update(est, r, dt),
        }
    }

    /// Integrators (β1, β2, or the PID's) to zero.
    pub fn reset(&mut self) {
        match self {
            GroundController::Backstepping(l) => l.reset(),
            GroundController::Pid(l) => l.reset(),
        }
    }

    /// Freezes or resumes the integrators.
    pub fn set_integrating(&mut self, on: bool) {
        match self {
            GroundController::Backstepping(l) => l.set_integrating(on),
            GroundController::Pid(l) => l.set_integrating(on),
        }
    }

    /// Whether the integrators run.
    pub fn is_integrating(&self) -> bool {
        match self {
            GroundController::Backstepping(l) => l.is_integrating(),
            GroundController::Pid(l) => l.is_integrating(),
        }
    }
}
