//! The `sim` backend: IMU samples from and motor commands to `sim-link` over UDP on the
//! loopback, in the [`sim_imu_wire`](super::sim_imu_wire) format. One non-blocking socket (duplicated
//! for the two halves); fixed receive buffer; a lost or late datagram just means "no new sample".
//!
//! A sample carries the packet's raw gyro and accelerometer (what the node's estimator reads) and
//! its Euler fields as the exact attitude (read only by the `ideal` estimator).

use core::time::Duration;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

use super::sim_imu_wire::{IMU_PACKET_LEN, ImuPacket, MotorPacket};
use super::{Imu, ImuSample, Motors};
use crate::law::AttitudeState;

/// Opens the socket pair: bound to `local` (port 0 = any), connected to sim-link at `sim_addr`.
pub fn open(local: SocketAddr, sim_addr: SocketAddr) -> std::io::Result<(SimImu, SimMotors)> {
    let socket = UdpSocket::bind(local)?;
    socket.connect(sim_addr)?;
    socket.set_nonblocking(true)?;
    let motors_socket = socket.try_clone()?;
    Ok((
        SimImu {
            socket,
            bad_packets: 0,
            last_seq: None,
            received: 0,
        },
        SimMotors {
            socket: motors_socket,
            seq: 0,
            send_errors: 0,
        },
    ))
}

/// IMU half: newest valid [`ImuPacket`] since the last read.
#[derive(Debug)]
pub struct SimImu {
    socket: UdpSocket,
    bad_packets: u64,
    last_seq: Option<u32>,
    received: u64,
}

impl SimImu {
    /// Datagrams rejected by the wire decoder.
    pub fn bad_packets(&self) -> u64 {
        self.bad_packets
    }
    /// Valid samples received.
    pub fn received(&self) -> u64 {
        self.received
    }
}

impl Imu for SimImu {
    fn faults(&self) -> u64 {
        self.bad_packets
    }

    fn read(&mut self, now: Duration) -> Option<ImuSample> {
        // One byte larger than a packet so an oversized datagram is seen as such, not truncated.
        let mut buf = [0u8; IMU_PACKET_LEN + 1];
        let mut newest: Option<ImuPacket> = None;
        loop {
            match self.socket.recv(&mut buf) {
                Ok(n) => match ImuPacket::decode(&buf[..n]) {
                    Ok(p) => {
                        self.received += 1;
                        newest = Some(p);
                    }
                    Err(_) => self.bad_packets += 1,
                },
                // WouldBlock: queue drained. ConnectionRefused: sim-link not (yet) listening.
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(_) => break,
            }
        }
        let p = newest?;
        self.last_seq = Some(p.seq);
        let f = |a: [f32; 3]| [f64::from(a[0]), f64::from(a[1]), f64::from(a[2])];
        let [phi, theta, psi] = f(p.euler);
        let [phi_rate, theta_rate, psi_rate] = f(p.euler_rates);
        Some(ImuSample {
            at: now,
            gyro: f(p.gyro),
            accel: f(p.accel),
            exact_attitude: Some(AttitudeState {
                phi,
                theta,
                psi,
                phi_rate,
                theta_rate,
                psi_rate,
            }),
        })
    }
}

/// Motor half: one [`MotorPacket`] per write.
#[derive(Debug)]
pub struct SimMotors {
    socket: UdpSocket,
    seq: u32,
    send_errors: u64,
}

impl SimMotors {
    /// Datagrams that could not be sent (sim-link absent, buffer full).
    pub fn send_errors(&self) -> u64 {
        self.send_errors
    }

    fn send(&mut self, duty: [f32; 4], armed: bool, now: Duration) {
        let packet = MotorPacket {
            seq: self.seq,
            time_us: u64::try_from(now.as_micros()).unwrap_or(u64::MAX),
            duty,
            armed,
        };
        self.seq = self.seq.wrapping_add(1);
        if self.socket.send(&packet.encode()).is_err() {
            self.send_errors += 1;
        }
    }
}

impl Motors for SimMotors {
    fn faults(&self) -> u64 {
        self.send_errors
    }

    fn write(&mut self, duties: &[f64; 4], armed: bool, now: Duration) {
        let mut d = [0.0f32; 4];
        if armed {
            for (o, &i) in d.iter_mut().zip(duties) {
                *o = if i.is_finite() {
                    i.clamp(0.0, 1.0) as f32
                } else {
                    0.0
                };
            }
        }
        self.send(d, armed, now);
    }

    fn stop(&mut self) {
        self.send([0.0; 4], false, crate::rt::clock::monotonic_now());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::sim_imu_wire::MOTOR_PACKET_LEN;

    #[test]
    fn exchanges_packets_with_a_fake_sim_link() {
        let sim = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sim.set_read_timeout(Some(Duration::from_secs(2)))
            .expect("timeout");
        let (mut imu, mut motors) = open(
            "127.0.0.1:0".parse().expect("addr"),
            sim.local_addr().expect("addr"),
        )
        .expect("open");
        assert_eq!(imu.read(Duration::ZERO), None);

        motors.write(&[0.5, 2.0, f64::NAN, 0.25], true, Duration::from_millis(3));
        let mut buf = [0u8; 64];
        let (n, onboard_addr) = sim.recv_from(&mut buf).expect("motor packet");
        assert_eq!(n, MOTOR_PACKET_LEN);
        let m = MotorPacket::decode(&buf[..n]).expect("valid");
        assert_eq!(m.duty, [0.5, 1.0, 0.0, 0.25]);
        assert!(m.armed);
        assert_eq!(m.time_us, 3000);

        // Two samples and a garbage datagram: the newest valid one wins, garbage is counted.
        for seq in [1u32, 2] {
            let p = ImuPacket {
                seq,
                euler: [0.1 * seq as f32, -0.05, 3.0],
                euler_rates: [0.5, 0.25, -0.125],
                gyro: [0.25 * seq as f32, -0.5, 0.125],
                accel: [0.5, -0.25, -9.75],
                ..Default::default()
            };
            sim.send_to(&p.encode(), onboard_addr).expect("send");
        }
        sim.send_to(b"junk", onboard_addr).expect("send");
        std::thread::sleep(Duration::from_millis(20));
        let s = imu.read(Duration::from_millis(5)).expect("sample");
        // Raw fields as sent (f32 → f64 exactly), the Euler fields as the exact attitude.
        assert_eq!(s.gyro, [0.5, -0.5, 0.125]);
        assert_eq!(s.accel, [0.5, -0.25, -9.75]);
        let exact = s.exact_attitude.expect("the simulator knows the attitude");
        assert!((exact.phi - 0.2).abs() < 1e-6);
        assert_eq!((exact.theta, exact.psi), (f64::from(-0.05f32), 3.0));
        assert_eq!(
            (exact.phi_rate, exact.theta_rate, exact.psi_rate),
            (0.5, 0.25, -0.125)
        );
        assert_eq!(s.at, Duration::from_millis(5));
        assert_eq!(imu.bad_packets(), 1);
        assert_eq!(imu.received(), 2);
        assert_eq!(imu.read(Duration::from_millis(6)), None);

        motors.write(&[0.7; 4], false, Duration::from_millis(4));
        let (n, _) = sim.recv_from(&mut buf).expect("motor packet");
        let m = MotorPacket::decode(&buf[..n]).expect("valid");
        assert_eq!(
            m.duty, [0.0; 4],
            "disarmed sends zero duty whatever was asked"
        );
        assert!(!m.armed);
    }
}
