//! The conversions between the stack's quantities and MAVLink's, each a pure function.
//!
//! Frames: the stack is NED with z down (docs/paper-to-code.md), and its φ, θ, ψ are the ZYX
//! (yaw-pitch-roll) Euler angles of the paper's R, body axes forward-right-down. That is exactly the
//! convention of MAVLink's LOCAL_POSITION_NED and ATTITUDE, so positions and angles pass unchanged.
//! What does need converting: MAVLink's `rollspeed`/`pitchspeed`/`yawspeed` and ATTITUDE_TARGET's
//! body rates are body angular rates (p, q, r), while the telemetry and the setpoint carry Euler
//! rates (φ̇, θ̇, ψ̇): Ω = W η̇ with the paper's W.

use mavlink::dialects::common::{MavModeFlag, MavState};
use protocol::{ArmState, FailsafeState, Telemetry};

use crate::station::MissionPhase;

/// Body rates Ω = [p, q, r] [rad/s] from the Euler angles η = [φ, θ, ψ] \[rad\] and their rates
/// η̇ [rad/s]: the paper's Ω = W η̇, W = [[1, 0, −sθ], [0, cφ, cθ sφ], [0, −sφ, cθ cφ]].
pub fn body_rates(euler: [f64; 3], euler_rates: [f64; 3]) -> [f64; 3] {
    let [phi, theta, _] = euler;
    let [dphi, dtheta, dpsi] = euler_rates;
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    [
        dphi - st * dpsi,
        cp * dtheta + ct * sp * dpsi,
        -sp * dtheta + ct * cp * dpsi,
    ]
}

/// The unit quaternion [w, x, y, z] (MAVLink's order, Hamilton, body → NED) of the ZYX Euler angles
/// φ, θ, ψ \[rad\]: q = q_z(ψ) q_y(θ) q_x(φ), whose rotation matrix is the paper's R.
pub fn quaternion(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Whether the vehicle's motors run (MAVLink's "armed"): armed, or descending to touchdown.
pub fn motors_armed(arm: ArmState) -> bool {
    matches!(arm, ArmState::Armed | ArmState::Landing)
}

/// Whether the motors run as far as the ground knows: the vehicle's latest telemetry, except that a
/// mission that is `Done` ended on the vehicle's acknowledgement of the disarm (or kill), which may
/// be newer than the latest telemetry.
pub fn armed(phase: MissionPhase, arm: ArmState) -> bool {
    phase != MissionPhase::Done && motors_armed(arm)
}

/// HEARTBEAT `base_mode`. The ground always flies an automatic, stabilised mission (there is no
/// manual or guided input), so AUTO and STABILIZE are set and the phase is the custom mode; ARMED
/// is [`armed`].
pub fn base_mode(phase: MissionPhase, arm: ArmState) -> MavModeFlag {
    let mut m = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if armed(phase, arm) {
        m |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    m
}

/// HEARTBEAT `custom_mode`: the mission phase's code (0 wait-pose, 1 arming, 2 flying, 3 landing,
/// 4 disarming, 5 done, 6 aborted; `MissionPhase::code`) plus the vehicle's failsafe stage × 256.
pub fn custom_mode(phase: MissionPhase, failsafe: FailsafeState) -> u32 {
    u32::from(phase.code()) | u32::from(failsafe.code()) << 8
}

/// HEARTBEAT `system_status` from the vehicle's reported state. The failsafe stage counts only while
/// the motors run: a disarmed vehicle that has no setpoints yet reports a link-loss stage, but there
/// is nothing for it to hold or descend from.
pub fn system_status(phase: MissionPhase, tm: &Telemetry) -> MavState {
    if tm.arm == ArmState::Killed {
        return MavState::MAV_STATE_FLIGHT_TERMINATION;
    }
    if !armed(phase, tm.arm) {
        return MavState::MAV_STATE_STANDBY;
    }
    match tm.failsafe {
        // Levelling and descending on its own: going down, not navigating.
        FailsafeState::LevelDescend => MavState::MAV_STATE_EMERGENCY,
        // Holding the last setpoint: non-normal, still controlled.
        FailsafeState::Hold => MavState::MAV_STATE_CRITICAL,
        FailsafeState::Nominal => MavState::MAV_STATE_ACTIVE,
    }
}

/// Frame delivery over a window: `received / (received + lost)`; `None` when nothing was expected
/// (no frame and no gap in the window).
pub fn delivery_ratio(received: u64, lost: u64) -> Option<f64> {
    let expected = received + lost;
    (expected > 0).then(|| received as f64 / expected as f64)
}

/// RADIO_STATUS `rssi`/`remrssi` (device-dependent scale, 255 = unknown): the frame delivery ratio
/// × 254, so 254 is "every frame arrived", 0 "none did". It is a link quality, not a signal strength:
/// the stack's radios do not report one.
pub fn quality_byte(ratio: Option<f64>) -> u8 {
    match ratio {
        Some(r) => (r.clamp(0.0, 1.0) * 254.0).round() as u8,
        None => u8::MAX,
    }
}

/// SYS_STATUS `drop_rate_comm` [0.01 %] from a delivery ratio (0 when nothing was expected).
pub fn drop_rate_centi_percent(ratio: Option<f64>) -> u16 {
    ratio.map_or(0, |r| ((1.0 - r.clamp(0.0, 1.0)) * 10_000.0).round() as u16)
}

/// Fits `text` into a STATUSTEXT (50 bytes, not NUL-terminated when full), cutting at a character
/// boundary.
pub fn status_text(text: &str) -> mavlink::types::CharArray<50> {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    mavlink::types::CharArray::from(&text[..end])
}

/// A parameter name as MAVLink carries it (16 bytes, NUL-padded).
pub fn param_id(name: &str) -> mavlink::types::CharArray<16> {
    mavlink::types::CharArray::from(name)
}
