//! CDR encoding exactly as ros2-client / RustDDS put messages on the wire: the 4-byte
//! encapsulation header (`00 01 00 00`, CDR little endian) followed by the serde CDR body.

use byteorder::LittleEndian;
use rustdds::{RepresentationIdentifier, serialization};
use serde::{Serialize, de::DeserializeOwned};

/// Encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why bytes could not be decoded or a value encoded.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Fewer than 4 bytes: no encapsulation header.
    #[error("payload of {0} bytes has no encapsulation header")]
    TooShort(usize),
    /// An encapsulation this decoder does not read.
    #[error("unsupported encapsulation {0:02x?} (plain CDR only)")]
    Encapsulation([u8; 2]),
    /// The body does not match the type.
    #[error("CDR: {0}")]
    Cdr(#[from] serialization::Error),
}

/// Appends the header and the CDR body of `msg` to `out` (cleared first).
pub fn encode_into<M: Serialize>(msg: &M, out: &mut Vec<u8>) -> Result<(), CdrError> {
    out.clear();
    out.extend_from_slice(&CDR_LE_HEADER);
    // Alignment in CDR is relative to the start of the body; the serializer counts its own
    // bytes, so writing after the header keeps the alignment right.
    serialization::to_writer::<M, LittleEndian, _>(&mut *out, msg)?;
    Ok(())
}

/// The header and the CDR body of `msg`.
pub fn encode<M: Serialize>(msg: &M) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::new();
    encode_into(msg, &mut out)?;
    Ok(out)
}

/// Decodes a header + body payload (little- or big-endian plain CDR, as RustDDS accepts).
pub fn decode<M: DeserializeOwned>(payload: &[u8]) -> Result<M, CdrError> {
    if payload.len() < 4 {
        return Err(CdrError::TooShort(payload.len()));
    }
    let id = [payload[0], payload[1]];
    let rep = if id == [0x00, 0x01] {
        RepresentationIdentifier::CDR_LE
    } else if id == [0x00, 0x00] {
        RepresentationIdentifier::CDR_BE
    } else {
        return Err(CdrError::Encapsulation(id));
    };
    let (m, _) = serialization::deserialize_from_cdr_with_rep_id::<M>(&payload[4..], rep)?;
    Ok(m)
}

#[cfg(test)]
mod tests {
    use rpl_msgs::{builtin_interfaces::Time, std_msgs::Header};

    use super::*;

    #[test]
    fn header_layout_is_ros2s() {
        let h = Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "ab".into() };
        let b = encode(&h).expect("encode");
        assert_eq!(
            b,
            [0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0],
            "sec, nanosec, string length with NUL, bytes, NUL"
        );
        assert_eq!(decode::<Header>(&b).expect("decode"), h);
    }

    #[test]
    fn bad_payloads_are_errors_not_panics() {
        assert!(matches!(decode::<Header>(&[0, 1]), Err(CdrError::TooShort(2))));
        assert!(matches!(decode::<Header>(&[0, 7, 0, 0, 0]), Err(CdrError::Encapsulation(_))));
        assert!(matches!(decode::<Header>(&[0, 1, 0, 0, 1, 0]), Err(CdrError::Cdr(_))));
        // A string length far beyond the payload.
        assert!(decode::<Header>(&[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 255, 255, 255, 0]).is_err());
    }
}
