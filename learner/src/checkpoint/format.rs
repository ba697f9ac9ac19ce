//! The byte format: magic, version, CRC-32C of the payload, its length, then named sections
//! (see the module documentation of [`super`] for the table). Nothing here knows what a section means.

use std::path::Path;

use hive_common::metrics::crc32c::crc32c;

use super::CheckpointError;

/// The first eight bytes of every Hive checkpoint.
pub const MAGIC: [u8; 8] = *b"HIVECKPT";
/// The format version this code writes and reads.
pub const VERSION: u32 = 1;
/// Bytes before the payload: magic, version, CRC, payload length.
pub const PREFIX_LEN: usize = 24;

/// The file's bytes: the prefix, then each `(name, data)` section in order.
pub(super) fn frame<'a>(sections: impl IntoIterator<Item = (&'a str, &'a [u8])>) -> Vec<u8> {
    let mut payload = Vec::new();
    for (name, data) in sections {
        payload.extend_from_slice(&(name.len() as u32).to_le_bytes());
        payload.extend_from_slice(name.as_bytes());
        payload.extend_from_slice(&(data.len() as u64).to_le_bytes());
        payload.extend_from_slice(data);
    }
    let mut out = Vec::with_capacity(PREFIX_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&crc32c(&payload).to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// The sections of a file's bytes as (name, data), in file order; `path` is only for the messages.
/// `complete`: the whole file, CRC checked, the sections filling the payload exactly; otherwise its
/// first bytes only (a header read), no CRC, the complete sections among them.
pub(super) fn sections_of<'a>(
    bytes: &'a [u8],
    path: &Path,
    complete: bool,
) -> Result<Vec<(&'a str, &'a [u8])>, CheckpointError> {
    let payload = check_prefix(bytes, path, complete)?;
    sections(payload, complete).map_err(|reason| CheckpointError::Malformed {
        path: path.to_path_buf(),
        reason,
    })
}

/// Checks magic, version and length; with `crc`, the checksum too. Returns the payload.
fn check_prefix<'a>(bytes: &'a [u8], path: &Path, crc: bool) -> Result<&'a [u8], CheckpointError> {
    let path = path.to_path_buf();
    let got = bytes.len() as u64;
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        // A prefix of the magic is a truncated checkpoint; anything else is another kind of file.
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
            return Err(CheckpointError::Truncated {
                path,
                expected: PREFIX_LEN as u64,
                got,
            });
        }
        let found = bytes[..bytes.len().min(MAGIC.len())].to_vec();
        return Err(CheckpointError::NotACheckpoint { path, found });
    }
    if bytes.len() < 12 {
        return Err(CheckpointError::Truncated {
            path,
            expected: PREFIX_LEN as u64,
            got,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or_default());
    if version != VERSION {
        return Err(CheckpointError::UnsupportedVersion { path, found: version });
    }
    if bytes.len() < PREFIX_LEN {
        return Err(CheckpointError::Truncated {
            path,
            expected: PREFIX_LEN as u64,
            got,
        });
    }
    let stored = u32::from_le_bytes(bytes[12..16].try_into().unwrap_or_default());
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap_or_default());
    let expected = len.saturating_add(PREFIX_LEN as u64);
    if got < expected {
        // Reading only the header: a truncated tail does not matter yet.
        if !crc {
            return Ok(&bytes[PREFIX_LEN..]);
        }
        return Err(CheckpointError::Truncated { path, expected, got });
    }
    if got > expected {
        return Err(CheckpointError::TrailingBytes { path, expected, got });
    }
    let payload = &bytes[PREFIX_LEN..];
    if crc {
        let computed = crc32c(payload);
        if computed != stored {
            return Err(CheckpointError::Corrupt {
                path,
                stored,
                computed,
            });
        }
    }
    Ok(payload)
}

/// The payload's sections as (name, data), in file order. With `complete`, the sections must fill the
/// payload exactly; without (a header-only read of the file's first bytes), the complete ones are returned.
fn sections(payload: &[u8], complete: bool) -> Result<Vec<(&str, &[u8])>, String> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < payload.len() {
        let take = |at: usize, n: usize| -> Option<&[u8]> { payload.get(at..at.checked_add(n)?) };
        let Some(name_len) = take(at, 4) else { break };
        let name_len = u32::from_le_bytes(name_len.try_into().unwrap_or_default()) as usize;
        let Some(name) = take(at + 4, name_len) else { break };
        let name =
            std::str::from_utf8(name).map_err(|_| format!("a section name at byte {at} is not UTF-8"))?;
        let Some(len) = take(at + 4 + name_len, 8) else {
            break;
        };
        let len = u64::from_le_bytes(len.try_into().unwrap_or_default()) as usize;
        let start = at + 12 + name_len;
        let Some(data) = take(start, len) else { break };
        out.push((name, data));
        at = start + len;
    }
    if complete && at != payload.len() {
        return Err(format!(
            "the section at payload byte {at} runs past the payload's end ({} bytes)",
            payload.len()
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file of a few sections, long enough to cut 100 bytes off.
    fn file() -> Vec<u8> {
        let weights: Vec<u8> = (0..=255u8).collect();
        frame([("header", &b"{\"algo\":\"ppo\"}"[..]), ("weights", &weights[..])])
    }

    fn refusal(bytes: &[u8]) -> String {
        let e = sections_of(bytes, Path::new("run/checkpoints/x.ckpt"), true).unwrap_err();
        e.to_string()
    }

    #[test]
    fn sections_come_back_in_order_and_a_header_read_takes_the_complete_ones() {
        let b = file();
        let s = sections_of(&b, Path::new("x"), true).unwrap();
        assert_eq!(
            s.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
            ["header", "weights"]
        );
        assert_eq!(s[1].1.len(), 256);
        // The first bytes only: the header section is complete, the weights are not.
        let head = sections_of(&b[..PREFIX_LEN + 40], Path::new("x"), false).unwrap();
        assert_eq!(head.iter().map(|(n, _)| *n).collect::<Vec<_>>(), ["header"]);
    }

    #[test]
    fn refuses_another_kind_of_file() {
        let msg = refusal(b"algo = \"ppo\"\nenv = \"CartPole-v1\"\n");
        assert!(msg.contains("is not a Hive checkpoint"), "{msg}");
        assert!(msg.contains("HIVECKPT"), "{msg}");
        assert!(refusal(b"").contains("is not a Hive checkpoint") || refusal(b"").contains("truncated"));
    }

    #[test]
    fn refuses_an_unsupported_version() {
        let mut b = file();
        b[8..12].copy_from_slice(&7u32.to_le_bytes());
        let msg = refusal(&b);
        assert!(
            msg.contains("format version 7") && msg.contains("reads version 1"),
            "{msg}"
        );
    }

    #[test]
    fn refuses_a_truncated_file_with_both_lengths() {
        let b = file();
        let cut = b.len() - 100;
        let msg = refusal(&b[..cut]);
        assert!(
            msg.contains(&format!("truncated: expected {} bytes, got {cut}", b.len())),
            "{msg}"
        );
        let msg = refusal(&b[..10]);
        assert!(msg.contains("truncated: expected 24 bytes, got 10"), "{msg}");
        let mut longer = b.clone();
        longer.push(0);
        assert!(refusal(&longer).contains("extra bytes"));
    }

    #[test]
    fn refuses_a_flipped_bit() {
        let mut b = file();
        let at = b.len() / 2;
        b[at] ^= 0x10;
        let msg = refusal(&b);
        assert!(msg.contains("is corrupt") && msg.contains("CRC-32C"), "{msg}");
    }
}
