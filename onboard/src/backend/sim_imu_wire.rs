//! Wire format between `sim-link` (the simulated vehicle) and the onboard daemon's `sim` backend.
//!
//! Transport: UDP datagrams on 127.0.0.1, one message per datagram, all integers and floats
//! little-endian. Two messages:
//!
//! - [`ImuPacket`] (sim-link → onboard, [`IMU_PACKET_LEN`] = 64 bytes): the IMU sample the vehicle
//!   would read, sent at the IMU rate (1 kHz) to the source address of the most recent
//!   [`MotorPacket`] sim-link received.
//! - [`MotorPacket`] (onboard → sim-link, [`MOTOR_PACKET_LEN`] = 36 bytes): the four duties and
//!   the armed flag, sent by onboard once per 1 kHz tick *even while disarmed* (duties 0), so
//!   sim-link learns onboard's address before the first arm.
//!
//! Both start with the same 4-byte header:
//!
//! | offset | size | field   | value                                   |
//! |--------|------|---------|-----------------------------------------|
//! | 0      | 2    | magic   | `b"QS"` (0x51 0x53)                     |
//! | 2      | 1    | version | [`WIRE_VERSION`] (1)                    |
//! | 3      | 1    | kind    | 1 = IMU sample, 2 = motor command       |
//!
//! [`ImuPacket`] body (offsets from the start of the datagram):
//!
//! | offset | type     | field        | unit / meaning                                            |
//! |--------|----------|--------------|-----------------------------------------------------------|
//! | 4      | u32      | seq          | increments by one per packet, wraps                       |
//! | 8      | u64      | time_us      | sender's sample time \[µs\] since an arbitrary epoch         |
//! | 16     | 3 × f32  | euler        | φ (roll), θ (pitch), ψ (yaw) \[rad\], ZYX, NED/FRD           |
//! | 28     | 3 × f32  | euler_rates  | φ̇, θ̇, ψ̇ [rad/s] (Euler-angle rates, not body rates)      |
//! | 40     | 3 × f32  | gyro         | body rates p, q, r [rad/s], FRD                            |
//! | 52     | 3 × f32  | accel        | specific force [m/s²], FRD (level at rest: (0, 0, −9.81)) |
//!
//! bytes 40..64 are raw sensor data; sim-link always fills them (the onboard `sim` backend uses the
//! Euler fields, an onboard estimator could use the raw ones).
//!
//! [`MotorPacket`] body:
//!
//! | offset | type     | field   | unit / meaning                                              |
//! |--------|----------|---------|-------------------------------------------------------------|
//! | 4      | u32      | seq     | increments by one per packet, wraps                         |
//! | 8      | u64      | time_us | onboard's tick time \[µs\] since onboard's own epoch          |
//! | 16     | 4 × f32  | duty    | PWM duty of motors 1..4 as a fraction 0.0..=1.0 (not %)     |
//! | 32     | u8       | armed   | 1 = armed (motors may turn), 0 = disarmed/killed            |
//! | 33     | 3        | pad     | zero                                                        |
//!
//! Motor numbering and geometry are those of `onboard::mixer` (the vehicle parameters).
//! A receiver must reject a datagram whose length, magic, version or kind is wrong
//! ([`WireError`]), and should treat a non-finite float as a bad packet: decode does that.

/// Current wire version; bump on any layout change.
pub const WIRE_VERSION: u8 = 1;
/// Magic bytes at the start of every datagram.
pub const MAGIC: [u8; 2] = *b"QS";
/// Kind byte of an [`ImuPacket`].
pub const KIND_IMU: u8 = 1;
/// Kind byte of a [`MotorPacket`].
pub const KIND_MOTOR: u8 = 2;
/// Length of an encoded [`ImuPacket`] \[bytes\].
pub const IMU_PACKET_LEN: usize = 64;
/// Length of an encoded [`MotorPacket`] \[bytes\].
pub const MOTOR_PACKET_LEN: usize = 36;

/// Why a datagram was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Datagram length differs from the message's fixed length.
    #[error("sim wire: datagram is {got} bytes, expected {expected}")]
    Length { got: usize, expected: usize },
    /// First two bytes are not `b"QS"`.
    #[error("sim wire: bad magic")]
    Magic,
    /// Version byte is not [`WIRE_VERSION`].
    #[error("sim wire: version {0}, expected {WIRE_VERSION}")]
    Version(u8),
    /// Kind byte does not match the message being decoded.
    #[error("sim wire: kind {got}, expected {expected}")]
    Kind { got: u8, expected: u8 },
    /// A float field is NaN or infinite.
    #[error("sim wire: non-finite value in field {0}")]
    NonFinite(&'static str),
}

/// One IMU sample from the simulated vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuPacket {
    /// Packet counter, wraps.
    pub seq: u32,
    /// Sample time \[µs\] since the sender's epoch.
    pub time_us: u64,
    /// φ, θ, ψ \[rad\].
    pub euler: [f32; 3],
    /// φ̇, θ̇, ψ̇ [rad/s].
    pub euler_rates: [f32; 3],
    /// Body rates p, q, r [rad/s], FRD.
    pub gyro: [f32; 3],
    /// Specific force [m/s²], FRD.
    pub accel: [f32; 3],
}

/// One motor command from onboard.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorPacket {
    /// Packet counter, wraps.
    pub seq: u32,
    /// Tick time \[µs\] since onboard's epoch.
    pub time_us: u64,
    /// Duty of motors 1..4, fraction 0.0..=1.0.
    pub duty: [f32; 4],
    /// Motors may turn.
    pub armed: bool,
}

fn check_header(buf: &[u8], expected_len: usize, kind: u8) -> Result<(), WireError> {
    if buf.len() != expected_len {
        return Err(WireError::Length {
            got: buf.len(),
            expected: expected_len,
        });
    }
    if buf[0..2] != MAGIC {
        return Err(WireError::Magic);
    }
    if buf[2] != WIRE_VERSION {
        return Err(WireError::Version(buf[2]));
    }
    if buf[3] != kind {
        return Err(WireError::Kind {
            got: buf[3],
            expected: kind,
        });
    }
    Ok(())
}

fn write_header(buf: &mut [u8], kind: u8) {
    buf[0..2].copy_from_slice(&MAGIC);
    buf[2] = WIRE_VERSION;
    buf[3] = kind;
}

fn put_f32s(buf: &mut [u8], at: usize, values: &[f32]) {
    for (i, v) in values.iter().enumerate() {
        buf[at + 4 * i..at + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
}

fn get_f32s<const N: usize>(
    buf: &[u8],
    at: usize,
    field: &'static str,
) -> Result<[f32; N], WireError> {
    let mut out = [0.0f32; N];
    for (i, slot) in out.iter_mut().enumerate() {
        let b = &buf[at + 4 * i..at + 4 * i + 4];
        let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        if !v.is_finite() {
            return Err(WireError::NonFinite(field));
        }
        *slot = v;
    }
    Ok(out)
}

fn get_u32(buf: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([buf[at], buf[at + 1], buf[at + 2], buf[at + 3]])
}

fn get_u64(buf: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&buf[at..at + 8]);
    u64::from_le_bytes(b)
}

impl ImuPacket {
    /// Encodes into the fixed 64-byte layout.
    pub fn encode(&self) -> [u8; IMU_PACKET_LEN] {
        let mut buf = [0u8; IMU_PACKET_LEN];
        write_header(&mut buf, KIND_IMU);
        buf[4..8].copy_from_slice(&self.seq.to_le_bytes());
        buf[8..16].copy_from_slice(&self.time_us.to_le_bytes());
        put_f32s(&mut buf, 16, &self.euler);
        put_f32s(&mut buf, 28, &self.euler_rates);
        put_f32s(&mut buf, 40, &self.gyro);
        put_f32s(&mut buf, 52, &self.accel);
        buf
    }

    /// Decodes a received datagram; `buf` must be exactly one datagram.
    pub fn decode(buf: &[u8]) -> Result<Self, WireError> {
        check_header(buf, IMU_PACKET_LEN, KIND_IMU)?;
        Ok(Self {
            seq: get_u32(buf, 4),
            time_us: get_u64(buf, 8),
            euler: get_f32s(buf, 16, "euler")?,
            euler_rates: get_f32s(buf, 28, "euler_rates")?,
            gyro: get_f32s(buf, 40, "gyro")?,
            accel: get_f32s(buf, 52, "accel")?,
        })
    }
}

impl MotorPacket {
    /// Encodes into the fixed 36-byte layout.
    pub fn encode(&self) -> [u8; MOTOR_PACKET_LEN] {
        let mut buf = [0u8; MOTOR_PACKET_LEN];
        write_header(&mut buf, KIND_MOTOR);
        buf[4..8].copy_from_slice(&self.seq.to_le_bytes());
        buf[8..16].copy_from_slice(&self.time_us.to_le_bytes());
        put_f32s(&mut buf, 16, &self.duty);
        buf[32] = u8::from(self.armed);
        buf
    }

    /// Decodes a received datagram; `buf` must be exactly one datagram. Duties are not clamped
    /// here: the receiver decides what an out-of-range duty means (sim-link saturates to 0..1).
    pub fn decode(buf: &[u8]) -> Result<Self, WireError> {
        check_header(buf, MOTOR_PACKET_LEN, KIND_MOTOR)?;
        Ok(Self {
            seq: get_u32(buf, 4),
            time_us: get_u64(buf, 8),
            duty: get_f32s(buf, 16, "duty")?,
            armed: buf[32] != 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known-good bytes: a change here is a wire break and needs a version bump.
    #[test]
    fn motor_packet_known_bytes() {
        let p = MotorPacket {
            seq: 7,
            time_us: 1_000_000,
            duty: [0.5, 0.25, 1.0, 0.0],
            armed: true,
        };
        let bytes = p.encode();
        let expected: [u8; MOTOR_PACKET_LEN] = [
            0x51, 0x53, 0x01, 0x02, // header
            0x07, 0x00, 0x00, 0x00, // seq
            0x40, 0x42, 0x0F, 0x00, 0x00, 0x00, 0x00, 0x00, // 1e6 µs
            0x00, 0x00, 0x00, 0x3F, // 0.5
            0x00, 0x00, 0x80, 0x3E, // 0.25
            0x00, 0x00, 0x80, 0x3F, // 1.0
            0x00, 0x00, 0x00, 0x00, // 0.0
            0x01, 0x00, 0x00, 0x00, // armed + pad
        ];
        assert_eq!(bytes, expected);
        assert_eq!(MotorPacket::decode(&bytes), Ok(p));
    }

    #[test]
    fn imu_packet_known_bytes() {
        let p = ImuPacket {
            seq: 0x0102_0304,
            time_us: 2,
            euler: [1.0, -1.0, 0.5],
            euler_rates: [0.0; 3],
            gyro: [0.0; 3],
            accel: [0.0, 0.0, -2.0],
        };
        let b = p.encode();
        assert_eq!(&b[0..4], b"QS\x01\x01");
        assert_eq!(&b[4..8], &[0x04, 0x03, 0x02, 0x01]);
        assert_eq!(&b[8..16], &[2, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            &b[16..28],
            &[0, 0, 0x80, 0x3F, 0, 0, 0x80, 0xBF, 0, 0, 0, 0x3F]
        );
        assert_eq!(&b[60..64], &[0, 0, 0, 0xC0]);
        assert_eq!(ImuPacket::decode(&b), Ok(p));
    }

    #[test]
    fn rejects_bad_datagrams() {
        let good = ImuPacket::default().encode();
        assert_eq!(
            ImuPacket::decode(&good[..63]),
            Err(WireError::Length {
                got: 63,
                expected: 64
            })
        );
        let mut bad = good;
        bad[0] = b'X';
        assert_eq!(ImuPacket::decode(&bad), Err(WireError::Magic));
        let mut bad = good;
        bad[2] = 9;
        assert_eq!(ImuPacket::decode(&bad), Err(WireError::Version(9)));
        let motor = MotorPacket::default().encode();
        assert_eq!(
            MotorPacket::decode(&good),
            Err(WireError::Length {
                got: 64,
                expected: 36
            })
        );
        let mut wrong_kind = motor;
        wrong_kind[3] = KIND_IMU;
        assert_eq!(
            MotorPacket::decode(&wrong_kind),
            Err(WireError::Kind {
                got: 1,
                expected: 2
            })
        );
        let mut nan = good;
        nan[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(ImuPacket::decode(&nan), Err(WireError::NonFinite("euler")));
    }
}
