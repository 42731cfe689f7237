//! The force block in rows 0–3 of a FRAME (spec §3).
//!
//! `"FB" | n | 0 | n × (sample_seq u16 LE, 6 × i24 BE) | crc16 BE`, the CRC-16/CCITT-FALSE
//! over bytes 0 up to 4+20n. A block that is damaged in any way, or that lies even partly
//! in a row the radio lost, is rejected whole: its samples are missing, never guessed.

use super::crc::crc16_ccitt_false;

/// Bytes of one sample: the u16 sequence number and six 24-bit codes.
pub const SAMPLE_LEN: usize = 20;
/// The most samples one block may hold.
pub const MAX_SAMPLES: usize = 16;
/// Force channels.
pub const CHANNELS: usize = 6;
/// The largest and smallest 24-bit two's-complement codes.
pub const CODE_MAX: i32 = (1 << 23) - 1;
/// See [`CODE_MAX`].
pub const CODE_MIN: i32 = -(1 << 23);

/// One 30 Hz ADC sample of the six channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ForceSample {
    /// increments by one per sample, wrapping
    pub sample_seq: u16,
    /// raw ADC codes, channels 0–5
    pub codes: [i32; CHANNELS],
}

/// Why a force block was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ForceBlockError {
    /// The first two bytes are not `"FB"`.
    #[error("force block magic is not \"FB\"")]
    Magic,
    /// More than 16 samples, or more than fit in rows 0–3.
    #[error("force block sample count {0} is over the limit")]
    Count(u8),
    /// The CRC-16 does not match.
    #[error("force block crc mismatch")]
    Crc,
    /// The block lies in a row the line-valid bitmap marks as lost.
    #[error("force block lies in lost row {0}")]
    LostRow(usize),
}

impl ForceBlockError {
    /// Short machine-readable name (`magic`, `count`, `crc`, `lost_row`).
    #[must_use]
    pub const fn code(self) -> &'static str {
        match self {
            Self::Magic => "magic",
            Self::Count(_) => "count",
            Self::Crc => "crc",
            Self::LostRow(_) => "lost_row",
        }
    }
}

/// A decoded force block.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ForceBlock {
    /// the samples taken since the previous frame, oldest first
    pub samples: Vec<ForceSample>,
}

fn i24_be(b: &[u8]) -> i32 {
    let v = i32::from(b[0]) << 16 | i32::from(b[1]) << 8 | i32::from(b[2]);
    (v << 8) >> 8
}

impl ForceBlock {
    /// Bytes the block occupies on the wire (magic to CRC).
    #[must_use]
    pub fn wire_len(n: usize) -> usize {
        4 + SAMPLE_LEN * n + 2
    }

    /// Decodes the block from the bytes of rows 0–3, with `row_valid(r)` telling
    /// whether row `r` arrived whole and `row_bytes` the bytes per row.
    pub fn decode(
        rows: &[u8],
        row_bytes: usize,
        row_valid: impl Fn(usize) -> bool,
    ) -> Result<Self, ForceBlockError> {
        if rows.len() < 6 || rows[0] != b'F' || rows[1] != b'B' {
            return Err(ForceBlockError::Magic);
        }
        let n = rows[2];
        let end = 4 + SAMPLE_LEN * usize::from(n);
        if usize::from(n) > MAX_SAMPLES || end + 2 > rows.len() {
            return Err(ForceBlockError::Count(n));
        }
        let stored = u16::from_be_bytes([rows[end], rows[end + 1]]);
        if stored != crc16_ccitt_false(&rows[..end]) {
            return Err(ForceBlockError::Crc);
        }
        if let Some(last_row) = (end + 1).checked_div(row_bytes) {
            if let Some(r) = (0..=last_row).find(|&r| !row_valid(r)) {
                return Err(ForceBlockError::LostRow(r));
            }
        }
        let samples = rows[4..end]
            .chunks_exact(SAMPLE_LEN)
            .map(|s| {
                let mut codes = [0i32; CHANNELS];
                for (c, code) in codes.iter_mut().enumerate() {
                    *code = i24_be(&s[2 + 3 * c..5 + 3 * c]);
                }
                ForceSample {
                    sample_seq: u16::from_le_bytes([s[0], s[1]]),
                    codes,
                }
            })
            .collect();
        Ok(Self { samples })
    }

    /// Writes the block into `rows` (the bytes of rows 0–3), zeroing the rest.
    ///
    /// Codes are clamped to the 24-bit range, as the ADC saturates. Returns `false`
    /// (and writes nothing) if there are more than 16 samples or the block does not fit.
    pub fn encode_into(samples: &[ForceSample], rows: &mut [u8]) -> bool {
        let end = 4 + SAMPLE_LEN * samples.len();
        if samples.len() > MAX_SAMPLES || end + 2 > rows.len() {
            return false;
        }
        rows.fill(0);
        rows[0] = b'F';
        rows[1] = b'B';
        rows[2] = samples.len() as u8;
        for (s, out) in samples
            .iter()
            .zip(rows[4..end].chunks_exact_mut(SAMPLE_LEN))
        {
            out[..2].copy_from_slice(&s.sample_seq.to_le_bytes());
            for (c, &code) in s.codes.iter().enumerate() {
                let v = code.clamp(CODE_MIN, CODE_MAX).to_be_bytes();
                out[2 + 3 * c..5 + 3 * c].copy_from_slice(&v[1..]);
            }
        }
        let crc = crc16_ccitt_false(&rows[..end]);
        rows[end..end + 2].copy_from_slice(&crc.to_be_bytes());
        true
    }

    /// Per-channel mean of the raw codes, `None` without samples.
    #[must_use]
    pub fn mean_codes(&self) -> Option<[f64; CHANNELS]> {
        if self.samples.is_empty() {
            return None;
        }
        let mut sum = [0f64; CHANNELS];
        for s in &self.samples {
            for (acc, &c) in sum.iter_mut().zip(&s.codes) {
                *acc += f64::from(c);
            }
        }
        let n = self.samples.len() as f64;
        Some(sum.map(|s| s / n))
    }
}

/// Counts force samples missing from the stream by their `sample_seq` (spec §3),
/// across rejected blocks and dropped frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ForceSampleTracker {
    last_seq: Option<u16>,
    /// samples received in accepted blocks
    pub received: u64,
    /// samples whose sequence numbers were skipped
    pub missing: u64,
}

impl ForceSampleTracker {
    /// Accounts for an accepted block's samples; returns how many went missing before them.
    pub fn observe(&mut self, samples: &[ForceSample]) -> u64 {
        let mut missing = 0;
        for s in samples {
            if let Some(last) = self.last_seq {
                // A repeated or backwards number (a receiver restart) is a new start,
                // not 65535 lost samples: gaps above half the range are taken as resets.
                let gap = s.sample_seq.wrapping_sub(last);
                if gap > 0 && gap < 0x8000 {
                    missing += u64::from(gap - 1);
                }
            }
            self.last_seq = Some(s.sample_seq);
        }
        self.received += samples.len() as u64;
        self.missing += missing;
        missing
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u16, base: i32) -> ForceSample {
        ForceSample {
            sample_seq: seq,
            codes: [base, -base, CODE_MAX, CODE_MIN, 1, -1],
        }
    }

    #[test]
    fn literal_block() {
        let mut rows = vec![0xEEu8; 4 * 480];
        assert!(ForceBlock::encode_into(
            &[sample(0x1234, 0x0001_0203)],
            &mut rows
        ));
        assert_eq!(&rows[..4], b"FB\x01\x00");
        assert_eq!(&rows[4..6], &[0x34, 0x12]);
        // channel 0 = 0x0001_0203 big-endian, channel 1 = -0x0001_0203 two's complement
        assert_eq!(&rows[6..12], &[0x01, 0x02, 0x03, 0xFE, 0xFD, 0xFD]);
        assert_eq!(&rows[12..15], &[0x7F, 0xFF, 0xFF]);
        assert_eq!(&rows[15..18], &[0x80, 0x00, 0x00]);
        let crc = crc16_ccitt_false(&rows[..24]);
        assert_eq!(&rows[24..26], &crc.to_be_bytes());
        assert!(rows[26..].iter().all(|&b| b == 0));
        let b = ForceBlock::decode(&rows, 480, |_| true).unwrap();
        assert_eq!(b.samples, vec![sample(0x1234, 0x0001_0203)]);
    }

    #[test]
    fn every_rejection() {
        let samples: Vec<_> = (0..16).map(|i| sample(i, i32::from(i) * 1000)).collect();
        let mut rows = vec![0u8; 4 * 480];
        assert!(ForceBlock::encode_into(&samples, &mut rows));
        assert_eq!(
            ForceBlock::decode(&rows, 480, |_| true)
                .unwrap()
                .samples
                .len(),
            16
        );
        // 16 samples = 326 bytes: row 0 only at 240 px (480 B a row)
        let mut bad = rows.clone();
        bad[0] = b'X';
        assert_eq!(
            ForceBlock::decode(&bad, 480, |_| true),
            Err(ForceBlockError::Magic)
        );
        let mut bad = rows.clone();
        bad[2] = 17;
        assert_eq!(
            ForceBlock::decode(&bad, 480, |_| true),
            Err(ForceBlockError::Count(17))
        );
        let mut bad = rows.clone();
        bad[100] ^= 1;
        assert_eq!(
            ForceBlock::decode(&bad, 480, |_| true),
            Err(ForceBlockError::Crc)
        );
        assert_eq!(
            ForceBlock::decode(&rows, 480, |r| r != 0),
            Err(ForceBlockError::LostRow(0))
        );
        // a lost row 1 does not touch a block that ends in row 0
        assert!(ForceBlock::decode(&rows, 480, |r| r != 1).is_ok());
        // with 200-byte rows the block spans rows 0..=1
        assert_eq!(
            ForceBlock::decode(&rows, 200, |r| r != 1),
            Err(ForceBlockError::LostRow(1))
        );
        assert_eq!(
            ForceBlock::decode(&[0u8; 4], 480, |_| true),
            Err(ForceBlockError::Magic)
        );
        assert!(!ForceBlock::encode_into(&[sample(0, 0); 17], &mut rows));
    }

    #[test]
    fn missing_samples_counted_across_wrap() {
        let mut t = ForceSampleTracker::default();
        assert_eq!(t.observe(&[sample(65533, 0), sample(65534, 0)]), 0);
        assert_eq!(t.observe(&[sample(1, 0)]), 2); // 65535 and 0 missing
        assert_eq!(t.observe(&[]), 0);
        assert_eq!(t.observe(&[sample(2, 0), sample(5, 0)]), 2);
        assert_eq!((t.received, t.missing), (5, 4));
    }
}
