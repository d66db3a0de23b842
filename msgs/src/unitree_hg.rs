//! `unitree_hg`: the Unitree G1 low-level API (`rt/lowcmd`, `rt/lowstate`), laid out exactly as
//! the robot's IDL defines it, with Unitree's CRC.
//!
//! The CRC is Unitree's `crc32_core`: polynomial 0x04C11DB7, initial value 0xFFFFFFFF, bits fed
//! most significant first from 32-bit little-endian words, no reflection, no final xor. It runs
//! over the packed C struct (natural alignment, zeroed padding) without the trailing `crc` word:
//! [`LowCmd`] 1004 bytes (250 words hashed), [`LowState`] 2092 bytes (522 words hashed). The CDR
//! encoding on the wire lays fields out differently, so the CRC is computed from the fields, not
//! from the wire bytes.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::{ros_message, serde_helpers::fixed_array};

/// Number of motor slots in `LowCmd` / `LowState` (the G1 29 DoF uses 0..28).
pub const NUM_MOTORS: usize = 35;

/// One motor command.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorCmd {
    /// 0 = no torque, 1 = enabled.
    pub mode: u8,
    /// Target position (rad).
    pub q: f32,
    /// Target velocity (rad/s).
    pub dq: f32,
    /// Feed-forward torque (N m).
    pub tau: f32,
    /// Position gain.
    pub kp: f32,
    /// Velocity gain.
    pub kd: f32,
    /// Reserved.
    pub reserve: u32,
}
ros_message!(MotorCmd, "ros2", "unitree_hg", "MotorCmd", []);

/// Low-level command, topic `rt/lowcmd`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LowCmd {
    /// 0 = PR, 1 = AB (ankle and waist parallel mechanism mode).
    pub mode_pr: u8,
    /// Robot type; copy from `LowState`.
    pub mode_machine: u8,
    /// One command per motor slot.
    #[serde(with = "fixed_array")]
    pub motor_cmd: [MotorCmd; NUM_MOTORS],
    /// Reserved.
    pub reserve: [u32; 4],
    /// Unitree CRC of the other fields (see the module docs).
    pub crc: u32,
}
ros_message!(LowCmd, "ros2", "unitree_hg", "LowCmd", [MotorCmd], crc);

impl Default for LowCmd {
    fn default() -> Self {
        LowCmd {
            mode_pr: 0,
            mode_machine: 0,
            motor_cmd: [MotorCmd::default(); NUM_MOTORS],
            reserve: [0; 4],
            crc: 0,
        }
    }
}

/// Pelvis IMU.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct IMUState {
    /// Orientation w, x, y, z.
    pub quaternion: [f32; 4],
    /// Angular velocity, body frame (rad/s).
    pub gyroscope: [f32; 3],
    /// Acceleration, body frame (m/s^2).
    pub accelerometer: [f32; 3],
    /// Roll, pitch, yaw (rad).
    pub rpy: [f32; 3],
    /// Temperature.
    pub temperature: i16,
}
ros_message!(IMUState, "ros2", "unitree_hg", "IMUState", []);

/// One motor state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorState {
    /// Motor mode.
    pub mode: u8,
    /// Position (rad).
    pub q: f32,
    /// Velocity (rad/s).
    pub dq: f32,
    /// Acceleration (rad/s^2).
    pub ddq: f32,
    /// Estimated torque (N m).
    pub tau_est: f32,
    /// Temperatures.
    pub temperature: [i16; 2],
    /// Voltage.
    pub vol: f32,
    /// Sensor words.
    pub sensor: [u32; 2],
    /// Motor status bits.
    pub motorstate: u32,
    /// Reserved.
    pub reserve: [u32; 4],
}
ros_message!(MotorState, "ros2", "unitree_hg", "MotorState", []);

/// Low-level state, topic `rt/lowstate` (500 Hz on the robot).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LowState {
    /// Firmware version.
    pub version: [u32; 2],
    /// 0 = PR, 1 = AB.
    pub mode_pr: u8,
    /// Robot type (5 = G1 29 DoF rev 1.0).
    pub mode_machine: u8,
    /// Tick counter.
    pub tick: u32,
    /// Pelvis IMU.
    pub imu_state: IMUState,
    /// One state per motor slot.
    #[serde(with = "fixed_array")]
    pub motor_state: [MotorState; NUM_MOTORS],
    /// Raw wireless remote frame (decode with `rpl_msgs::WirelessRemote::from_raw`).
    #[serde(with = "fixed_array")]
    pub wireless_remote: [u8; 40],
    /// Reserved.
    pub reserve: [u32; 4],
    /// Unitree CRC of the other fields.
    pub crc: u32,
}
ros_message!(LowState, "ros2", "unitree_hg", "LowState", [IMUState, MotorState], crc);

impl Default for LowState {
    fn default() -> Self {
        LowState {
            version: [0; 2],
            mode_pr: 0,
            mode_machine: 0,
            tick: 0,
            imu_state: IMUState::default(),
            motor_state: [MotorState::default(); NUM_MOTORS],
            wireless_remote: [0; 40],
            reserve: [0; 4],
            crc: 0,
        }
    }
}

/// A field that holds NaN or an infinity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NonFiniteField {
    /// Field name, e.g. `motor_cmd.q` or `imu_state.gyroscope`.
    pub field: &'static str,
    /// Motor slot or array index.
    pub index: usize,
}

impl fmt::Display for NonFiniteField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}[{}] is not finite", self.field, self.index)
    }
}

impl std::error::Error for NonFiniteField {}

fn check_finite(field: &'static str, values: &[f32]) -> Result<(), NonFiniteField> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(NonFiniteField { field, index }),
        None => Ok(()),
    }
}

/// Number of 32-bit words in the packed `LowCmd` C struct, the crc word included.
pub const LOW_CMD_WORDS: usize = 251;
/// Number of 32-bit words in the packed `LowState` C struct, the crc word included.
pub const LOW_STATE_WORDS: usize = 523;

fn two_u8(a: u8, b: u8) -> u32 {
    u32::from(a) | (u32::from(b) << 8)
}

fn two_i16(a: i16, b: i16) -> u32 {
    u32::from(a as u16) | (u32::from(b as u16) << 16)
}

impl LowCmd {
    /// The packed C struct as little-endian words (padding zero), the crc word last.
    pub fn packed_words(&self) -> [u32; LOW_CMD_WORDS] {
        let mut w = [0u32; LOW_CMD_WORDS];
        w[0] = two_u8(self.mode_pr, self.mode_machine);
        for (i, m) in self.motor_cmd.iter().enumerate() {
            let o = 1 + 7 * i;
            w[o] = u32::from(m.mode);
            w[o + 1] = m.q.to_bits();
            w[o + 2] = m.dq.to_bits();
            w[o + 3] = m.tau.to_bits();
            w[o + 4] = m.kp.to_bits();
            w[o + 5] = m.kd.to_bits();
            w[o + 6] = m.reserve;
        }
        w[246..250].copy_from_slice(&self.reserve);
        w[250] = self.crc;
        w
    }

    /// The CRC the robot expects for the current fields.
    pub fn compute_crc(&self) -> u32 {
        crc32_core(&self.packed_words()[..LOW_CMD_WORDS - 1])
    }

    /// Sets `crc` to [`Self::compute_crc`].
    pub fn stamp_crc(&mut self) {
        self.crc = self.compute_crc();
    }

    /// Whether `crc` matches the fields.
    pub fn crc_ok(&self) -> bool {
        self.crc == self.compute_crc()
    }

    /// The first non-finite float among the first `motors` motor commands.
    pub fn check_finite(&self, motors: usize) -> Result<(), NonFiniteField> {
        for (i, m) in self.motor_cmd.iter().take(motors).enumerate() {
            for (field, v) in [
                ("motor_cmd.q", m.q),
                ("motor_cmd.dq", m.dq),
                ("motor_cmd.tau", m.tau),
                ("motor_cmd.kp", m.kp),
                ("motor_cmd.kd", m.kd),
            ] {
                if !v.is_finite() {
                    return Err(NonFiniteField { field, index: i });
                }
            }
        }
        Ok(())
    }
}

impl LowState {
    /// The packed C struct as little-endian words (padding zero), the crc word last.
    pub fn packed_words(&self) -> [u32; LOW_STATE_WORDS] {
        let mut w = [0u32; LOW_STATE_WORDS];
        w[0] = self.version[0];
        w[1] = self.version[1];
        w[2] = two_u8(self.mode_pr, self.mode_machine);
        w[3] = self.tick;
        let imu = &self.imu_state;
        let floats =
            imu.quaternion.iter().chain(&imu.gyroscope).chain(&imu.accelerometer).chain(&imu.rpy);
        for (slot, f) in w[4..17].iter_mut().zip(floats) {
            *slot = f.to_bits();
        }
        w[17] = u32::from(imu.temperature as u16);
        for (i, m) in self.motor_state.iter().enumerate() {
            let o = 18 + 14 * i;
            w[o] = u32::from(m.mode);
            w[o + 1] = m.q.to_bits();
            w[o + 2] = m.dq.to_bits();
            w[o + 3] = m.ddq.to_bits();
            w[o + 4] = m.tau_est.to_bits();
            w[o + 5] = two_i16(m.temperature[0], m.temperature[1]);
            w[o + 6] = m.vol.to_bits();
            w[o + 7] = m.sensor[0];
            w[o + 8] = m.sensor[1];
            w[o + 9] = m.motorstate;
            w[o + 10..o + 14].copy_from_slice(&m.reserve);
        }
        for (k, c) in self.wireless_remote.chunks_exact(4).enumerate() {
            w[508 + k] = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        w[518..522].copy_from_slice(&self.reserve);
        w[522] = self.crc;
        w
    }

    /// The CRC the robot computes for the current fields.
    pub fn compute_crc(&self) -> u32 {
        crc32_core(&self.packed_words()[..LOW_STATE_WORDS - 1])
    }

    /// Sets `crc` to [`Self::compute_crc`].
    pub fn stamp_crc(&mut self) {
        self.crc = self.compute_crc();
    }

    /// Whether `crc` matches the fields.
    pub fn crc_ok(&self) -> bool {
        self.crc == self.compute_crc()
    }

    /// The first non-finite float in the IMU or among the first `motors` motor states.
    pub fn check_finite(&self, motors: usize) -> Result<(), NonFiniteField> {
        let imu = &self.imu_state;
        check_finite("imu_state.quaternion", &imu.quaternion)?;
        check_finite("imu_state.gyroscope", &imu.gyroscope)?;
        check_finite("imu_state.accelerometer", &imu.accelerometer)?;
        check_finite("imu_state.rpy", &imu.rpy)?;
        for (i, m) in self.motor_state.iter().take(motors).enumerate() {
            for (field, v) in [
                ("motor_state.q", m.q),
                ("motor_state.dq", m.dq),
                ("motor_state.ddq", m.ddq),
                ("motor_state.tau_est", m.tau_est),
            ] {
                if !v.is_finite() {
                    return Err(NonFiniteField { field, index: i });
                }
            }
        }
        Ok(())
    }
}

/// Little-endian bytes of packed words (the C struct in memory).
pub fn words_to_bytes<const W: usize, const B: usize>(words: &[u32; W]) -> [u8; B] {
    const { assert!(B == 4 * W) };
    let mut out = [0u8; B];
    for (c, w) in out.chunks_exact_mut(4).zip(words) {
        c.copy_from_slice(&w.to_le_bytes());
    }
    out
}

const CRC_POLY: u32 = 0x04C1_1DB7;

/// `CRC_TABLES[k][i]`: the CRC register after byte `i` is followed by `k` zero bytes (the
/// slicing-by-4 tables; `CRC_TABLES[0]` is the classic byte table).
const CRC_TABLES: [[u32; 256]; 4] = {
    let mut t = [[0u32; 256]; 4];
    let mut i = 0;
    while i < 256 {
        let mut c = (i as u32) << 24;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x8000_0000 != 0 { (c << 1) ^ CRC_POLY } else { c << 1 };
            b += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 4 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev << 8) ^ t[0][(prev >> 24) as usize];
            i += 1;
        }
        k += 1;
    }
    t
};

/// Unitree's `crc32_core` over `words` (a word at a time, slicing-by-4; the same result as the
/// bit-serial original).
pub fn crc32_core(words: &[u32]) -> u32 {
    let t = &CRC_TABLES;
    let mut crc = 0xFFFF_FFFFu32;
    for w in words {
        let x = crc ^ w;
        crc = t[3][(x >> 24) as usize]
            ^ t[2][((x >> 16) & 0xFF) as usize]
            ^ t[1][((x >> 8) & 0xFF) as usize]
            ^ t[0][(x & 0xFF) as usize];
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unitree's bit-serial loop, transcribed, as the reference for the table version.
    fn crc32_core_bitwise(words: &[u32]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &data in words {
            let mut xbit = 1u32 << 31;
            for _ in 0..32 {
                if crc & 0x8000_0000 != 0 {
                    crc = (crc << 1) ^ CRC_POLY;
                } else {
                    crc <<= 1;
                }
                if data & xbit != 0 {
                    crc ^= CRC_POLY;
                }
                xbit >>= 1;
            }
        }
        crc
    }

    #[test]
    fn crc_test_vector_all_zero_lowcmd() {
        assert_eq!(LowCmd::default().compute_crc(), 0xFE17_2F9F);
    }

    #[test]
    fn crc_test_vector_29_motors_enabled() {
        let mut cmd = LowCmd { mode_machine: 5, ..LowCmd::default() };
        for (i, m) in cmd.motor_cmd.iter_mut().take(29).enumerate() {
            *m = MotorCmd { mode: 1, q: 0.25 * i as f32, kp: 40.0, kd: 1.0, ..MotorCmd::default() };
        }
        assert_eq!(cmd.compute_crc(), 0x21C4_F79E);
        cmd.stamp_crc();
        assert!(cmd.crc_ok());
        cmd.motor_cmd[3].q += 1e-6;
        assert!(!cmd.crc_ok(), "a changed field must invalidate the CRC");
    }

    #[test]
    fn table_crc_matches_bitwise_original() {
        let mut x = 0x1234_5678u32;
        for len in [0usize, 1, 2, 7, 250, 522] {
            let words: Vec<u32> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x
                })
                .collect();
            assert_eq!(crc32_core(&words), crc32_core_bitwise(&words), "len {len}");
        }
    }

    #[test]
    fn packed_sizes_match_the_c_structs() {
        assert_eq!(LOW_CMD_WORDS * 4, 1004);
        assert_eq!(LOW_STATE_WORDS * 4, 2092);
        let bytes: [u8; 1004] = words_to_bytes(&LowCmd::default().packed_words());
        assert_eq!(bytes.len(), 1004);
    }

    #[test]
    fn lowstate_packing_places_every_field() {
        // Each field set to a distinct value must land at its C offset.
        let mut s = LowState {
            version: [1, 2],
            mode_pr: 3,
            mode_machine: 5,
            tick: 77,
            ..LowState::default()
        };
        s.imu_state.quaternion = [1.0, 0.5, 0.25, 0.125];
        s.imu_state.rpy[2] = -2.0;
        s.imu_state.temperature = -3;
        s.motor_state[34].reserve[3] = 0xDEAD_BEEF;
        s.motor_state[0].temperature = [-1, 2];
        s.wireless_remote[39] = 0xAB;
        s.reserve[3] = 9;
        s.crc = 0x55;
        let b: [u8; 2092] = words_to_bytes(&s.packed_words());
        assert_eq!(&b[0..8], &[1, 0, 0, 0, 2, 0, 0, 0]);
        assert_eq!(&b[8..12], &[3, 5, 0, 0]);
        assert_eq!(&b[12..16], &77u32.to_le_bytes());
        assert_eq!(&b[16..20], &1.0f32.to_le_bytes());
        assert_eq!(&b[64..68], &(-2.0f32).to_le_bytes());
        assert_eq!(&b[68..72], &[0xFD, 0xFF, 0, 0]);
        // motor 0 at 72, 56 bytes each; temperature at +20.
        assert_eq!(&b[92..96], &[0xFF, 0xFF, 2, 0]);
        assert_eq!(&b[72 + 34 * 56 + 52..72 + 35 * 56], &0xDEAD_BEEFu32.to_le_bytes());
        assert_eq!(b[2032 + 39], 0xAB);
        assert_eq!(&b[2084..2088], &9u32.to_le_bytes());
        assert_eq!(&b[2088..2092], &0x55u32.to_le_bytes());
    }

    #[test]
    fn lowstate_crc_detects_any_changed_field() {
        let mut s = LowState::default();
        s.stamp_crc();
        assert!(s.crc_ok());
        let mut t = s;
        t.wireless_remote[5] = 1;
        assert!(!t.crc_ok());
        let mut t = s;
        t.imu_state.temperature = 1;
        assert!(!t.crc_ok());
    }

    #[test]
    fn non_finite_fields_are_named() {
        let mut c = LowCmd::default();
        assert!(c.check_finite(29).is_ok());
        c.motor_cmd[7].kd = f32::NAN;
        let e = c.check_finite(29).expect_err("nan");
        assert_eq!(e, NonFiniteField { field: "motor_cmd.kd", index: 7 });
        assert_eq!(e.to_string(), "motor_cmd.kd[7] is not finite");
        assert!(c.check_finite(7).is_ok(), "only the first n motors are checked");

        let mut s = LowState::default();
        s.imu_state.gyroscope[1] = f32::INFINITY;
        assert_eq!(
            s.check_finite(29),
            Err(NonFiniteField { field: "imu_state.gyroscope", index: 1 })
        );
        let mut s = LowState::default();
        s.motor_state[28].dq = f32::NEG_INFINITY;
        assert_eq!(s.check_finite(29), Err(NonFiniteField { field: "motor_state.dq", index: 28 }));
    }
}
