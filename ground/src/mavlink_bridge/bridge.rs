//! The bridge, sans-IO: [`Bridge::update`] reads a [`StationView`] and queues what a GCS should hear,
//! [`Bridge::handle_message`] turns what a GCS says into a [`StationRequest`] (the caller passes it to
//! the station), [`Bridge::poll_transmit`] hands out the queued messages with their headers. `now` is
//! the daemon's clock (time since the ground started), which is also MAVLink's `time_boot_ms`.
//!
//! Streams (while the vehicle is heard, i.e. its telemetry is at most `vehicle_timeout` old):
//!
//! | message | rate | from |
//! | --- | --- | --- |
//! | HEARTBEAT | 1 Hz | quadrotor, generic autopilot; mode and state from the vehicle's telemetry and the mission phase ([`mapping`]) |
//! | SYS_STATUS | 1 Hz | pose freshness, the vehicle's failsafe stage, link counters; battery unknown |
//! | RADIO_STATUS | 1 Hz | frame delivery over the last second, both directions |
//! | ATTITUDE | every telemetry frame (10 Hz) | the vehicle's φ, θ, ψ and body rates, stamped on arrival |
//! | LOCAL_POSITION_NED | 10 Hz | the pose filter's estimate, stamped with the pose's arrival |
//! | ATTITUDE_TARGET | 10 Hz | the setpoint the ground sends: θd, φd, ψd of the reference, their rates |
//! | POSITION_TARGET_LOCAL_NED | 10 Hz | the reference: position, velocity, acceleration, ψ, ψ̇ |
//! | STATUSTEXT | on change | mission phase, failsafe stage, arm state, vehicle heard/lost, refusals |
//!
//! When the vehicle falls silent the streams stop, HEARTBEAT included, so that the GCS raises its own
//! "communication lost" alarm instead of showing a healthy vehicle that nobody hears.
//!
//! [`mapping`]: super::mapping

use core::time::Duration;
use std::collections::VecDeque;

use mavlink::MavHeader;
use mavlink::dialects::common::{
    ATTITUDE_DATA, ATTITUDE_TARGET_DATA, AttitudeTargetTypemask, COMMAND_ACK_DATA,
    COMMAND_LONG_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavFrame,
    MavMessage, MavParamType, MavResult, MavSeverity, MavSysStatusSensor, MavType,
    PARAM_VALUE_DATA, POSITION_TARGET_LOCAL_NED_DATA, PositionTargetTypemask, RADIO_STATUS_DATA,
    STATUSTEXT_DATA, SYS_STATUS_DATA,
};
use protocol::{ArmState, CommandKind, FailsafeState, RefusalReason, Telemetry};

use super::commands::{Awaiting, Decision, StationRequest, decide};
use super::mapping;
use super::params::ParamTable;
use super::view::StationView;
use crate::station::MissionPhase;

/// MAV_COMP_ID_AUTOPILOT1: the component a GCS talks to for arming and landing.
pub const COMPONENT_ID: u8 = 1;

/// Settings of the bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    /// MAVLink system id of the vehicle (1..=254).
    pub system_id: u8,
    /// Whether the mission waits for a GCS's arm (only changes the wording of the ready message).
    pub gcs_arms: bool,
    /// Height that counts as touched down [m] (a plain disarm is refused above twice this).
    pub touchdown_height: f64,
    /// Telemetry older than this means the vehicle is not heard: the streams stop [s].
    pub vehicle_timeout: Duration,
    /// A pose older than this marks the mocap unhealthy in SYS_STATUS [s].
    pub pose_timeout: Duration,
    /// Period of LOCAL_POSITION_NED and the two targets [s].
    pub stream_period: Duration,
    /// Period of HEARTBEAT, SYS_STATUS and RADIO_STATUS, and the link-quality window [s].
    pub status_period: Duration,
    /// A deferred command still unsettled after this is answered FAILED [s] (the station gives up
    /// well before: 30 sends 100 ms apart by default).
    pub command_timeout: Duration,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            system_id: 1,
            gcs_arms: true,
            touchdown_height: 0.05,
            vehicle_timeout: Duration::from_millis(1500),
            pose_timeout: Duration::from_millis(200),
            stream_period: Duration::from_millis(100),
            status_period: Duration::from_secs(1),
            command_timeout: Duration::from_secs(15),
        }
    }
}

/// Counters for the daemon's log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// MAVLink messages received from GCSs [count].
    pub received: u64,
    /// COMMAND_LONGs addressed to us [count].
    pub commands: u64,
    /// Station requests made on a GCS's behalf [count].
    pub requests: u64,
    /// Messages handed out [count].
    pub sent: u64,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    command: MavCmd,
    awaiting: Awaiting,
    since: Duration,
    announced: bool,
}

/// What the previous pass saw, for the STATUSTEXT transitions.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Seen {
    phase: MissionPhase,
    heard: bool,
    arm: Option<ArmState>,
    failsafe: Option<FailsafeState>,
}

/// Counters at the start of the link-quality window.
#[derive(Debug, Clone, Copy)]
struct LinkMark {
    up_received: u16,
    up_lost: u16,
    down_frames: u64,
    down_lost: u64,
}

/// The MAVLink side of the ground station.
pub struct Bridge {
    cfg: BridgeConfig,
    params: ParamTable,
    out: VecDeque<MavMessage>,
    seq: u8,
    pending: Vec<Pending>,
    next_stream: Duration,
    next_status: Duration,
    attitude_sent_for: Option<Duration>,
    poses: u64,
    pose_at: Option<Duration>,
    seen: Option<Seen>,
    ever_heard: bool,
    /// The refusal already said in a STATUSTEXT.
    last_refusal: Option<(CommandKind, RefusalReason)>,
    mark: Option<LinkMark>,
    /// Delivery ratios (uplink, downlink) over the last window.
    quality: (Option<f64>, Option<f64>),
    stats: BridgeStats,
}

fn time_boot_ms(t: Duration) -> u32 {
    // Wraps after 49.7 days, as MAVLink's field does.
    (t.as_millis() & 0xFFFF_FFFF) as u32
}

impl Bridge {
    /// A bridge answering for `cfg.system_id` with `params` as its parameter table.
    pub fn new(cfg: BridgeConfig, params: ParamTable) -> Self {
        Self {
            cfg,
            params,
            out: VecDeque::new(),
            seq: 0,
            pending: Vec::new(),
            next_stream: Duration::ZERO,
            next_status: Duration::ZERO,
            attitude_sent_for: None,
            poses: 0,
            pose_at: None,
            seen: None,
            ever_heard: false,
            last_refusal: None,
            mark: None,
            quality: (None, None),
            stats: BridgeStats::default(),
        }
    }

    /// Counters.
    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    /// The next message to send, with its header (our system and component, the next sequence).
    pub fn poll_transmit(&mut self) -> Option<(MavHeader, MavMessage)> {
        let msg = self.out.pop_front()?;
        let header = MavHeader {
            system_id: u32::from(self.cfg.system_id),
            component_id: COMPONENT_ID,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        self.stats.sent += 1;
        Some((header, msg))
    }

    fn heard(&self, view: &StationView, now: Duration) -> bool {
        view.telemetry
            .is_some_and(|(at, _)| now.saturating_sub(at) <= self.cfg.vehicle_timeout)
    }

    fn for_us(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.cfg.system_id)
            && (target_component == 0 || target_component == COMPONENT_ID)
    }

    fn text(&mut self, severity: MavSeverity, text: &str) {
        self.out.push_back(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: mapping::status_text(text),
        }));
    }

    fn ack(&mut self, command: MavCmd, result: MavResult) {
        self.out
            .push_back(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command,
                result,
            }));
    }

    /// One message from a GCS (`from` is its header). Returns the request to pass to the station,
    /// if the message asks for one; the COMMAND_ACK follows from later [`Self::update`]s.
    pub fn handle_message(
        &mut self,
        from: &MavHeader,
        msg: &MavMessage,
        view: &StationView,
        now: Duration,
    ) -> Option<StationRequest> {
        if from.system_id == u32::from(self.cfg.system_id) {
            // Our own messages looped back (a broadcast address, a MAVProxy echo): not a GCS.
            return None;
        }
        self.stats.received += 1;
        match msg {
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                self.stats.commands += 1;
                self.command(c, view, now)
            }
            MavMessage::COMMAND_INT(c) if self.for_us(c.target_system, c.target_component) => {
                // Arm, land and kill carry no position: QGroundControl and MAVProxy send them as
                // COMMAND_LONG, which is what this answers.
                self.ack(c.command, MavResult::MAV_RESULT_COMMAND_LONG_ONLY);
                None
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                for i in 0..self.params.len() {
                    self.param_value(i);
                }
                None
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < self.params.len())
                } else {
                    r.param_id.to_str().ok().and_then(|n| self.params.find(n))
                };
                if let Some(i) = index {
                    self.param_value(i);
                }
                None
            }
            MavMessage::PARAM_SET(s) if self.for_us(s.target_system, s.target_component) => {
                if let Some(i) = s.param_id.to_str().ok().and_then(|n| self.params.find(n)) {
                    // A refused set is answered with the value still in force.
                    self.param_value(i);
                    self.text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Parameters are read-only: edit the ground config",
                    );
                }
                None
            }
            _ => None,
        }
    }

    fn param_value(&mut self, index: usize) {
        let Some(p) = self.params.get(index) else {
            return;
        };
        let msg = MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: p.value,
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: mapping::param_id(&p.name),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        self.out.push_back(msg);
    }

    fn command(
        &mut self,
        c: &COMMAND_LONG_DATA,
        view: &StationView,
        now: Duration,
    ) -> Option<StationRequest> {
        let heard = self.heard(view, now);
        match decide(c, view, heard, self.cfg.touchdown_height) {
            Decision::Answer(result, why) => {
                self.ack(c.command, result);
                if let Some(why) = why {
                    self.text(MavSeverity::MAV_SEVERITY_WARNING, why);
                }
                None
            }
            Decision::Defer(request, awaiting) => {
                if let Some(p) = self
                    .pending
                    .iter_mut()
                    .find(|p| p.command == c.command && p.awaiting == awaiting)
                {
                    // A resend while the first is under way (the GCS's retry): the same answer.
                    if p.announced {
                        self.out
                            .push_back(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                                command: c.command,
                                result: MavResult::MAV_RESULT_IN_PROGRESS,
                            }));
                    }
                    return None;
                }
                self.pending.push(Pending {
                    command: c.command,
                    awaiting,
                    since: now,
                    announced: false,
                });
                if request.is_some() {
                    self.stats.requests += 1;
                }
                request
            }
        }
    }

    /// One pass at `now`: settles deferred commands, reports transitions, sends what is due.
    pub fn update(&mut self, view: &StationView, now: Duration) {
        let heard = self.heard(view, now);
        if view.poses != self.poses {
            self.poses = view.poses;
            self.pose_at = Some(now);
        }
        self.transitions(view, heard);
        self.settle(view, now);
        if !heard {
            return;
        }
        let Some((tm_at, tm)) = view.telemetry else {
            return;
        };
        if self.attitude_sent_for != Some(tm_at) {
            self.attitude_sent_for = Some(tm_at);
            self.out.push_back(attitude(&tm, tm_at));
        }
        if now >= self.next_stream {
            self.next_stream = next_slot(self.next_stream, self.cfg.stream_period, now);
            if let Some(at) = self.pose_at {
                self.out.push_back(local_position(view, at));
            }
            if view.has_setpoint && !view.phase.is_finished() {
                self.out.push_back(attitude_target(view, now));
                self.out.push_back(position_target(view, now));
            }
        }
        if now >= self.next_status {
            self.next_status = next_slot(self.next_status, self.cfg.status_period, now);
            self.measure_link(view, &tm);
            self.out.push_back(heartbeat(view.phase, &tm));
            let sys = self.sys_status(view, &tm, now);
            self.out.push_back(sys);
            self.out.push_back(self.radio_status(view));
        }
    }

    fn settle(&mut self, view: &StationView, now: Duration) {
        let mut i = 0;
        while i < self.pending.len() {
            let p = self.pending[i];
            let result = p.awaiting.resolve(view.phase).or_else(|| {
                (now.saturating_sub(p.since) > self.cfg.command_timeout)
                    .then_some(MavResult::MAV_RESULT_FAILED)
            });
            match result {
                Some(r) => {
                    self.pending.remove(i);
                    self.ack(p.command, r);
                }
                None => {
                    if !p.announced {
                        self.pending[i].announced = true;
                        self.ack(p.command, MavResult::MAV_RESULT_IN_PROGRESS);
                    }
                    i += 1;
                }
            }
        }
    }

    fn transitions(&mut self, view: &StationView, heard: bool) {
        let first_contact = heard && !self.ever_heard;
        self.ever_heard |= heard;
        let tm = view.telemetry.filter(|_| heard).map(|(_, t)| t);
        let now_seen = Seen {
            phase: view.phase,
            heard,
            arm: tm.map(|t| t.arm),
            failsafe: tm.map(|t| t.failsafe),
        };
        let Some(before) = self.seen.replace(now_seen) else {
            return;
        };
        if before != now_seen {
            // A new state goes out at once (the ground may exit right after the final disarm).
            self.next_status = Duration::ZERO;
        }
        use MavSeverity::*;
        if before.heard != heard {
            if first_contact {
                self.text(MAV_SEVERITY_INFO, "Vehicle connected");
            } else if heard {
                self.text(MAV_SEVERITY_INFO, "Vehicle telemetry back");
            } else {
                self.text(MAV_SEVERITY_CRITICAL, "Vehicle telemetry lost");
            }
        }
        // Before the phase change it causes; 50 characters: "Arm refused: pre-flight failed: gyro
        // not still" fits.
        if view.refusal != self.last_refusal {
            self.last_refusal = view.refusal;
            if let Some((kind, reason)) = view.refusal {
                self.text(MAV_SEVERITY_WARNING, &format!("{kind:?} refused: {reason}"));
            }
        }
        if before.phase != view.phase {
            let (sev, text): (MavSeverity, String) = match view.phase {
                MissionPhase::WaitPose => (MAV_SEVERITY_INFO, "Mission: waiting for pose".into()),
                MissionPhase::Arming if self.cfg.gcs_arms => (
                    MAV_SEVERITY_NOTICE,
                    "Ready to arm: arming starts the mission".into(),
                ),
                MissionPhase::Arming => (MAV_SEVERITY_INFO, "Mission: arming".into()),
                MissionPhase::Flying => (MAV_SEVERITY_INFO, "Mission: flying the scenario".into()),
                MissionPhase::Landing => (MAV_SEVERITY_INFO, "Mission: landing".into()),
                MissionPhase::Disarming => (MAV_SEVERITY_INFO, "Mission: disarming".into()),
                MissionPhase::Done => (MAV_SEVERITY_INFO, "Mission done: disarmed".into()),
                MissionPhase::Aborted => {
                    let reason = view.abort_reason.unwrap_or("see the ground log");
                    (MAV_SEVERITY_CRITICAL, format!("Mission aborted: {reason}"))
                }
            };
            self.text(sev, &text);
        }
        // The failsafe stage means something only while the motors run (see mapping::system_status).
        let running = now_seen.arm.is_some_and(mapping::motors_armed);
        if let (Some(a), Some(b)) = (before.failsafe, now_seen.failsafe)
            && a != b
            && running
        {
            let (sev, text) = match b {
                FailsafeState::Nominal => (MAV_SEVERITY_INFO, "Failsafe cleared: setpoints fresh"),
                FailsafeState::Hold => (
                    MAV_SEVERITY_WARNING,
                    "Failsafe: setpoints stale, holding the last",
                ),
                FailsafeState::LevelDescend => {
                    (MAV_SEVERITY_CRITICAL, "Failsafe: levelling and descending")
                }
            };
            self.text(sev, text);
        }
        if let (Some(a), Some(b)) = (before.arm, now_seen.arm)
            && a != b
        {
            let (sev, text) = match b {
                ArmState::Disarmed => (MAV_SEVERITY_INFO, "Vehicle disarmed"),
                ArmState::Armed => (MAV_SEVERITY_INFO, "Vehicle armed"),
                ArmState::Landing => (MAV_SEVERITY_WARNING, "Vehicle descending to touchdown"),
                ArmState::Killed => (
                    MAV_SEVERITY_EMERGENCY,
                    "Motors killed (latched until disarm)",
                ),
            };
            self.text(sev, text);
        }
    }

    /// Delivery over the window that ends now; starts the next window.
    fn measure_link(&mut self, view: &StationView, tm: &Telemetry) {
        let now_mark = LinkMark {
            up_received: tm.link.received,
            up_lost: tm.link.lost,
            down_frames: view.downlink.frames,
            down_lost: view.downlink.lost,
        };
        if let Some(m) = self.mark {
            let up = mapping::delivery_ratio(
                u64::from(now_mark.up_received.wrapping_sub(m.up_received)),
                u64::from(now_mark.up_lost.wrapping_sub(m.up_lost)),
            );
            let down = mapping::delivery_ratio(
                now_mark.down_frames.saturating_sub(m.down_frames),
                now_mark.down_lost.saturating_sub(m.down_lost),
            );
            self.quality = (up, down);
        }
        self.mark = Some(now_mark);
    }

    fn sys_status(&self, view: &StationView, tm: &Telemetry, now: Duration) -> MavMessage {
        use MavSysStatusSensor as S;
        let attitude = S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
        let position = S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION;
        let mocap = S::MAV_SYS_STATUS_SENSOR_VISION_POSITION;
        let present = mocap | attitude | position;
        let mut enabled = mocap;
        let armed = mapping::armed(view.phase, tm.arm);
        if armed {
            enabled |= attitude;
        }
        if matches!(view.phase, MissionPhase::Flying | MissionPhase::Landing) {
            enabled |= position;
        }
        let pose_fresh = self
            .pose_at
            .is_some_and(|at| now.saturating_sub(at) <= self.cfg.pose_timeout);
        let mut health = present;
        if !pose_fresh {
            health -= mocap | position;
        }
        if (armed && tm.failsafe != FailsafeState::Nominal) || tm.arm == ArmState::Killed {
            health -= attitude | position;
        }
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: present,
            onboard_control_sensors_enabled: enabled,
            onboard_control_sensors_health: health,
            // The vehicle does not report its loop load or its battery.
            load: 0,
            voltage_battery: u16::MAX,
            current_battery: -1,
            battery_remaining: -1,
            drop_rate_comm: mapping::drop_rate_centi_percent(self.quality.0),
            errors_comm: tm.link.crc_errors,
            errors_count1: (view.downlink.crc_errors & 0xFFFF) as u16,
            errors_count2: (view.downlink.lost & 0xFFFF) as u16,
            errors_count3: 0,
            errors_count4: 0,
        })
    }

    fn radio_status(&self, view: &StationView) -> MavMessage {
        let (up, down) = self.quality;
        MavMessage::RADIO_STATUS(RADIO_STATUS_DATA {
            rxerrors: (view.downlink.crc_errors & 0xFFFF) as u16,
            fixed: 0,
            // Sent from the ground's side: "local" is what the ground receives (the downlink),
            // "remote" what the vehicle receives (the uplink).
            rssi: mapping::quality_byte(down),
            remrssi: mapping::quality_byte(up),
            // The radio carries no MAVLink: nothing for the GCS to throttle.
            txbuf: 100,
            noise: u8::MAX,
            remnoise: u8::MAX,
        })
    }
}

/// The next slot of a periodic stream: one period on, or one period after `now` after a stall.
fn next_slot(due: Duration, period: Duration, now: Duration) -> Duration {
    let next = due + period;
    if next <= now { now + period } else { next }
}

fn heartbeat(phase: MissionPhase, tm: &Telemetry) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mapping::custom_mode(phase, tm.failsafe),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: mapping::base_mode(phase, tm.arm),
        system_status: mapping::system_status(phase, tm),
        mavlink_version: 3,
    })
}

fn attitude(tm: &Telemetry, at: Duration) -> MavMessage {
    let eta = tm.attitude_rad.map(f64::from);
    let [p, q, r] = mapping::body_rates(eta, tm.rates_rad_s.map(f64::from));
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: time_boot_ms(at),
        roll: tm.attitude_rad[0],
        pitch: tm.attitude_rad[1],
        yaw: tm.attitude_rad[2],
        rollspeed: p as f32,
        pitchspeed: q as f32,
        yawspeed: r as f32,
    })
}

fn local_position(view: &StationView, at: Duration) -> MavMessage {
    let e = &view.estimate;
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: time_boot_ms(at),
        x: e.pos.x as f32,
        y: e.pos.y as f32,
        z: e.pos.z as f32,
        vx: e.vel.x as f32,
        vy: e.vel.y as f32,
        vz: e.vel.z as f32,
    })
}

fn attitude_target(view: &StationView, now: Duration) -> MavMessage {
    let o = &view.output;
    let psi = view.reference.psi;
    let q = mapping::quaternion(o.phi_d, o.theta_d, psi[0]);
    let [p, qr, r] = mapping::body_rates(
        [o.phi_d, o.theta_d, psi[0]],
        [o.phi_rate_d, o.theta_rate_d, psi[1]],
    );
    MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
        time_boot_ms: time_boot_ms(now),
        q: q.map(|v| v as f32),
        body_roll_rate: p as f32,
        body_pitch_rate: qr as f32,
        body_yaw_rate: r as f32,
        // The setpoint carries ũ [m/s²], not a throttle: without the vehicle's mass and maximum
        // thrust there is no honest 0..1 value, so the field is marked unused.
        thrust: 0.0,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
    })
}

fn position_target(view: &StationView, now: Duration) -> MavMessage {
    let r = &view.reference;
    MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: time_boot_ms(now),
        x: r.x[0] as f32,
        y: r.y[0] as f32,
        z: r.z[0] as f32,
        vx: r.x[1] as f32,
        vy: r.y[1] as f32,
        vz: r.z[1] as f32,
        afx: r.x[2] as f32,
        afy: r.y[2] as f32,
        afz: r.z[2] as f32,
        yaw: r.psi[0] as f32,
        yaw_rate: r.psi[1] as f32,
        // Every field is meaningful: position, velocity and acceleration (not force), ψ and ψ̇.
        type_mask: PositionTargetTypemask::empty(),
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}
