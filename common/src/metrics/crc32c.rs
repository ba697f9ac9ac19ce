//! CRC-32C (Castagnoli), the checksum TFRecord files and checkpoints use, and TensorFlow's "mask" over it.
//!
//! The `crc32c` crate: the CPU's CRC32 instruction (SSE 4.2, ARMv8), a table where there is none. A
//! checkpoint with a large replay is hundreds of MB checksummed on save and on load: over 64 MiB the
//! byte-at-a-time table this replaced took 0.74 s, the crate 0.045 s (16x, measured on a loaded 2-core
//! host, which is the case the stop grace is sized for).

/// CRC-32C of `data`.
pub fn crc32c(data: &[u8]) -> u32 {
    ::crc32c::crc32c(data)
}

/// TFRecord stores CRCs masked, so that a CRC computed over data that itself contains CRCs stays strong.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_published_check_values() {
        // The standard check value of CRC-32C ("123456789"), and RFC 3720's 32 zero bytes vector.
        assert_eq!(crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8a91_36aa);
        assert_eq!(crc32c(&[0xffu8; 32]), 0x62a8_ab43);
        assert_eq!(crc32c(b""), 0);
    }

    /// The byte-at-a-time table it replaced, as a reference for arbitrary data.
    fn by_table(data: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &byte in data {
            crc ^= byte as u32;
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0x82f6_3b78
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    #[test]
    fn agrees_with_the_bitwise_definition_at_every_length_and_alignment() {
        let data: Vec<u8> = (0..4099u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for start in 0..9 {
            for len in [0, 1, 7, 8, 15, 16, 63, 64, 255, 1024, 4090] {
                let d = &data[start..start + len];
                assert_eq!(crc32c(d), by_table(d), "start {start}, len {len}");
            }
        }
    }
}
