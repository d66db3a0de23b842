//! `rpl-tools`: the library behind the `rpl` command.
//!
//! - `rpl msg list | show | encode | decode`: the message catalogue, `.msg` schemas (as a
//!   recorder writes them), and JSON <-> CDR transcoding with exactly the encoder the nodes use.
//! - `rpl topic echo | pub`: print or publish any catalogued type on any topic, as JSON.
//!
//! What it does not do: no node logic; it is a debugging and test tool.

use std::io::{BufRead, Write};

use rpl_msgs::RosMessage;
use rpl_runtime::cdr;

/// Errors of the transcoders; each names the input line.
#[derive(Debug)]
pub struct LineError {
    /// 1-based input line.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

impl std::fmt::Display for LineError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for LineError {}

/// Reads JSON messages of type `M`, one per line, and writes each one's CDR payload (with the
/// encapsulation header) as a hex line. With `stamp_checksum`, checksummed types get theirs
/// recomputed first.
pub fn encode_lines<M: RosMessage>(
    input: impl BufRead,
    mut output: impl Write,
    stamp_checksum: bool,
) -> Result<usize, Box<dyn std::error::Error>> {
    let mut n = 0;
    let mut buf = Vec::new();
    for (i, line) in input.lines().enumerate() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let mut m: M = serde_json::from_str(&line).map_err(|e| LineError {
            line: i + 1,
            message: format!("not a {}: {e}", M::TYPE.full_name),
        })?;
        if stamp_checksum {
            m.stamp_checksum();
        }
        cdr::encode_into(&m, &mut buf)
            .map_err(|e| LineError { line: i + 1, message: e.to_string() })?;
        writeln!(output, "{}", hex(&buf))?;
        n += 1;
    }
    Ok(n)
}

/// Reads hex CDR payloads, one per line, and writes each as a JSON line.
pub fn decode_lines<M: RosMessage>(
    input: impl BufRead,
    mut output: impl Write,
) -> Result<usize, Box<dyn std::error::Error>> {
    let mut n = 0;
    for (i, line) in input.lines().enumerate() {
        let line = line?;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let bytes = unhex(line).map_err(|message| LineError { line: i + 1, message })?;
        let m: M = cdr::decode(&bytes).map_err(|e| LineError {
            line: i + 1,
            message: format!("not a {}: {e}", M::TYPE.full_name),
        })?;
        writeln!(output, "{}", serde_json::to_string(&m)?)?;
        n += 1;
    }
    Ok(n)
}

/// Lower-case hex.
pub fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[usize::from(b >> 4)] as char);
        s.push(DIGITS[usize::from(b & 15)] as char);
    }
    s
}

/// Parses hex (either case).
pub fn unhex(s: &str) -> Result<Vec<u8>, String> {
    if !s.len().is_multiple_of(2) {
        return Err(format!("odd number of hex digits ({})", s.len()));
    }
    let digit = |c: u8| -> Result<u8, String> {
        match c {
            b'0'..=b'9' => Ok(c - b'0'),
            b'a'..=b'f' => Ok(c - b'a' + 10),
            b'A'..=b'F' => Ok(c - b'A' + 10),
            _ => Err(format!("`{}` is not a hex digit", c as char)),
        }
    };
    s.as_bytes().chunks_exact(2).map(|p| Ok(digit(p[0])? << 4 | digit(p[1])?)).collect()
}

#[cfg(test)]
mod tests {
    use rpl_msgs::{nav_msgs::Odometry, unitree_hg::LowCmd};

    use super::*;

    #[test]
    fn hex_round_trip() {
        let b = [0u8, 1, 0xab, 0xff];
        assert_eq!(hex(&b), "0001abff");
        assert_eq!(unhex("0001ABff").expect("hex"), b);
        assert!(unhex("abc").is_err());
        assert!(unhex("zz").is_err());
    }

    #[test]
    fn ros2msg_schema_is_ros2_bag_layout() {
        let d = Odometry::TYPE.ros2msg_schema();
        assert!(d.starts_with("std_msgs/Header header\n"));
        let sep = format!("{}\nMSG: std_msgs/Header\n", "=".repeat(80));
        assert!(d.contains(&sep), "{d}");
        assert_eq!(d.matches("MSG: ").count(), 9);
    }

    #[test]
    fn encode_then_decode_is_identity_and_stamps_crc() {
        let mut cmd = LowCmd { mode_machine: 5, ..LowCmd::default() };
        cmd.motor_cmd[2].q = 0.5;
        let json = serde_json::to_string(&cmd).expect("json");
        let mut hexed = Vec::new();
        assert_eq!(encode_lines::<LowCmd>(json.as_bytes(), &mut hexed, true).expect("encode"), 1);
        let mut back = Vec::new();
        decode_lines::<LowCmd>(hexed.as_slice(), &mut back).expect("decode");
        let decoded: LowCmd = serde_json::from_slice(&back).expect("json back");
        assert!(decoded.crc_ok());
        cmd.stamp_crc();
        assert_eq!(decoded, cmd);
    }

    #[test]
    fn bad_lines_are_named() {
        let e = encode_lines::<LowCmd>("\n{\"mode_pr\": 1}\n".as_bytes(), Vec::new(), false)
            .expect_err("incomplete");
        assert!(e.to_string().starts_with("line 2: not a unitree_hg/msg/LowCmd"), "{e}");
        let e = decode_lines::<LowCmd>("00010000ff\n".as_bytes(), Vec::new()).expect_err("short");
        assert!(e.to_string().starts_with("line 1:"), "{e}");
    }
}
