//! A scripted vehicle speaking the real protocol to a [`Station`] on virtual time (shared by the
//! station test files).
#![allow(dead_code)]

use core::time::Duration;

use ground::gains::GroundGains;
use ground::law::GroundLaw;
use ground::pose_filter::{PoseFilter, PoseFilterParams, PoseMeasurement};
use ground::scenario::Scenario;
use ground::station::{Station, StationConfig};
use nalgebra::Vector3;
use protocol::{
    ArmState, AuthDecoder, AuthSender, CommandAck, CommandKind, Decoder, Direction, FailsafeState,
    Key, LinkCounters, LinkDecoder, LinkSender, Message, PreviewAck, PreviewChunk, PreviewStatus,
    RefusalReason, Sender, Telemetry,
};

/// A vehicle that acks every command, reports its state in telemetry and sits exactly on the reference
/// (or wherever the test puts it).
pub struct Rig {
    pub st: Station,
    pub now: Duration,
    pub arm: ArmState,
    pub failsafe: FailsafeState,
    pub pos: Vector3<f64>,
    pub follow: bool,
    pub sent: Vec<(Duration, Message)>,
    /// The vehicle's ends of the link (keyed or not, as the station's).
    pub vehicle_tx: LinkSender,
    pub vehicle_rx: LinkDecoder,
    pub pose_every: Duration,
    pub next_pose: Duration,
    pub poses_on: bool,
    /// Whether the vehicle sends telemetry (every 20 ms).
    pub telemetry_on: bool,
    /// Whether the vehicle answers commands at all.
    pub acks_on: bool,
    /// A command kind the vehicle refuses (negative ack, state unchanged).
    pub refuse: Option<CommandKind>,
    /// Mocap noise: every other pose is this far off in x \[m\] (0: exact poses).
    pub jitter_m: f64,
    poses_sent: u64,
    /// The reason its negative ack gives (default: none given, as an old vehicle).
    pub refuse_with: RefusalReason,
    /// Whether the vehicle answers the trajectory preview's chunks (as the onboard node does:
    /// refused while armed, accepted with the blob's CRC once all are held).
    pub preview_acks_on: bool,
    /// The chunks held: (upload id, mask, blob).
    preview: (u8, u16, Vec<u8>),
}

impl Rig {
    pub fn new(cfg: StationConfig, scenario: &str) -> Self {
        // The scripted poses are exact: bit-identical while the reference holds still, which is no
        // frozen stream (sim-link turns the test off for a noise-free mocap too).
        let filter = PoseFilterParams {
            frozen_run: 0,
            ..PoseFilterParams::default()
        };
        Self::with_filter(cfg, scenario, filter)
    }

    /// The rig with the station's pose filter tuned by `filter`.
    pub fn with_filter(cfg: StationConfig, scenario: &str, filter: PoseFilterParams) -> Self {
        let scenario = Scenario::load(scenario).expect("scenario");
        let st = Station::new(
            cfg,
            scenario,
            GroundLaw::new(GroundGains::paper()),
            PoseFilter::new(filter),
        );
        Self {
            st,
            now: Duration::ZERO,
            arm: ArmState::Disarmed,
            failsafe: FailsafeState::Nominal,
            pos: Vector3::zeros(),
            follow: true,
            sent: Vec::new(),
            vehicle_tx: LinkSender::Plain(Sender::new()),
            vehicle_rx: LinkDecoder::Plain(Decoder::new()),
            pose_every: Duration::from_millis(10),
            next_pose: Duration::from_millis(10),
            poses_on: true,
            telemetry_on: true,
            acks_on: true,
            refuse: None,
            jitter_m: 0.0,
            poses_sent: 0,
            refuse_with: RefusalReason::Unspecified,
            preview_acks_on: true,
            preview: (0, 0, Vec::new()),
        }
    }

    /// The same rig with both ends keyed with `key`.
    pub fn keyed(cfg: StationConfig, scenario: &str, key: &Key) -> Self {
        let mut rig = Self::new(cfg, scenario);
        rig.st = rig.st.with_link(
            LinkSender::Auth(AuthSender::new(
                key,
                Direction::GroundToVehicle,
                0,
                u64::MAX,
            )),
            LinkDecoder::Auth(AuthDecoder::new(key, Direction::VehicleToGround, None)),
        );
        rig.vehicle_tx = LinkSender::Auth(AuthSender::new(
            key,
            Direction::VehicleToGround,
            0,
            u64::MAX,
        ));
        rig.vehicle_rx = LinkDecoder::Auth(AuthDecoder::new(key, Direction::GroundToVehicle, None));
        rig
    }

    pub fn reply(&mut self, msg: Message) {
        let mut b = [0u8; protocol::MAX_FRAME_LEN];
        let n = self.vehicle_tx.encode_next(&msg, &mut b).expect("encode");
        self.st.handle_bytes(&b[..n], self.now);
    }

    pub fn telemetry(&mut self) {
        self.reply(Message::Telemetry(Telemetry {
            attitude_rad: [0.0; 3],
            rates_rad_s: [0.0; 3],
            beta3: [0.0; 2],
            pwm_duty: [0.5; 4],
            arm: self.arm,
            failsafe: self.failsafe,
            link: LinkCounters::default(),
            // No echo: the scripted vehicle's delay is not measured, the law aims at now.
            echo: None,
        }));
    }

    /// Advances virtual time by 1 ms steps up to `t`.
    pub fn run_until(&mut self, t: Duration) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        while self.now < t {
            self.now += Duration::from_millis(1);
            if self.poses_on && self.now >= self.next_pose {
                self.next_pose += self.pose_every;
                if self.follow {
                    let r = self.st.reference();
                    let z = self.pos.z;
                    self.pos = Vector3::new(r.x[0], r.y[0], r.z[0]);
                    if self.arm == ArmState::Landing {
                        // Landing, the vehicle's own descent loop sets the vertical: 0.3 m/s here.
                        self.pos.z = (z + 0.3 * self.pose_every.as_secs_f64()).min(0.0);
                    }
                }
                self.poses_sent += 1;
                let jitter = Vector3::new(self.jitter_m * (self.poses_sent % 2) as f64, 0.0, 0.0);
                self.st.handle_pose(
                    PoseMeasurement {
                        pos: self.pos + jitter,
                        psi: 0.0,
                        captured_at: self.now,
                    },
                    self.now,
                );
            }
            while let Some(n) = self.st.poll_transmit(self.now, &mut buf) {
                let mut got = Vec::new();
                self.vehicle_rx.feed(&buf[..n], |f| got.push(f));
                assert_eq!(got.len(), 1, "station emits valid frames");
                let f = got[0];
                self.sent.push((self.now, f.message));
                if let Message::Command(c) = f.message
                    && self.acks_on
                {
                    let accepted = self.refuse != Some(c.kind);
                    if accepted {
                        match c.kind {
                            CommandKind::Arm => self.arm = ArmState::Armed,
                            CommandKind::Disarm | CommandKind::Kill => {
                                self.arm = ArmState::Disarmed
                            }
                            CommandKind::Land => self.arm = ArmState::Landing,
                        }
                    }
                    self.reply(Message::CommandAck(if accepted {
                        CommandAck::accepted(c.kind)
                    } else {
                        CommandAck::refused(c.kind, self.refuse_with)
                    }));
                }
                if let Message::PreviewChunk(c) = f.message
                    && self.preview_acks_on
                {
                    let ack = self.preview_chunk(&c);
                    self.reply(Message::PreviewAck(ack));
                }
            }
            if self.telemetry_on && self.now.as_millis() % 20 == 5 {
                self.telemetry();
            }
        }
    }

    fn preview_chunk(&mut self, c: &PreviewChunk) -> PreviewAck {
        let n = usize::from(c.count) * 16;
        if matches!(self.arm, ArmState::Armed | ArmState::Landing) {
            return PreviewAck {
                upload: c.upload,
                status: PreviewStatus::RefusedArmed,
                received: 0,
                crc: 0,
            };
        }
        if self.preview.0 != c.upload || self.preview.2.len() != n {
            self.preview = (c.upload, 0, vec![0; n]);
        }
        let at = usize::from(c.index) * 16;
        self.preview.2[at..at + 16].copy_from_slice(&c.data);
        self.preview.1 |= 1 << c.index;
        let all = (1u32 << c.count) - 1;
        let done = u32::from(self.preview.1) == all;
        PreviewAck {
            upload: c.upload,
            status: if done {
                PreviewStatus::Accepted
            } else {
                PreviewStatus::Receiving
            },
            received: self.preview.1,
            crc: if done {
                protocol::checksum::crc32c(&self.preview.2)
            } else {
                0
            },
        }
    }

    pub fn setpoint_times(&self) -> Vec<Duration> {
        self.sent
            .iter()
            .filter(|(_, m)| matches!(m, Message::Setpoint(_)))
            .map(|(t, _)| *t)
            .collect()
    }
}

pub fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}
