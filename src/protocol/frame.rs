//! The FRAME packet (`0x01`): header, line-valid bitmap and RGB565 pixels (spec §2.1).

use super::{Error, PacketType, Result, packet};

/// Rows 0–3 of every frame carry the force block, not image (spec §3).
pub const FORCE_ROWS: usize = 4;
/// Bytes of the fixed FRAME header.
pub const HEADER_LEN: usize = 24;
/// The only pixel format of version 1: RGB565, OV7670 byte order.
pub const PIXEL_FORMAT_RGB565: u8 = 1;

/// Bytes of the line-valid bitmap for `height` rows.
#[must_use]
pub const fn bitmap_len(height: usize) -> usize {
    height.div_ceil(8)
}

/// The payload length a FRAME of these dimensions must have.
#[must_use]
pub const fn payload_len(width: usize, height: usize) -> usize {
    HEADER_LEN + bitmap_len(height) + width * height * 2
}

/// The fixed fields of a FRAME.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct FrameHeader {
    /// the device's frame counter (wraps)
    pub frame_seq: u32,
    /// device clock at the start of exposure, µs
    pub device_time_us: u64,
    /// 240 or 480
    pub width: u16,
    /// equal to width
    pub height: u16,
    /// 1 = RGB565
    pub pixel_format: u8,
    /// signal strength of this frame's radio packets, dBm
    pub rssi_dbm: i8,
    /// radio packets the frame should have had
    pub radio_expected: u16,
    /// radio packets received, ≤ expected
    pub radio_received: u16,
}

impl FrameHeader {
    /// Reads the 24 fixed bytes.
    pub fn decode(p: &[u8]) -> Result<Self> {
        if p.len() < HEADER_LEN {
            return Err(Error::ShortPayload {
                kind: "FRAME",
                len: p.len(),
                need: HEADER_LEN,
            });
        }
        let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
        let mut t = [0u8; 8];
        t.copy_from_slice(&p[4..12]);
        Ok(Self {
            frame_seq: u32::from_le_bytes([p[0], p[1], p[2], p[3]]),
            device_time_us: u64::from_le_bytes(t),
            width: u16_at(12),
            height: u16_at(14),
            pixel_format: p[16],
            rssi_dbm: p[17] as i8,
            radio_expected: u16_at(18),
            radio_received: u16_at(20),
        })
    }

    /// The 24 header bytes (reserved bytes zero).
    #[must_use]
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..4].copy_from_slice(&self.frame_seq.to_le_bytes());
        b[4..12].copy_from_slice(&self.device_time_us.to_le_bytes());
        b[12..14].copy_from_slice(&self.width.to_le_bytes());
        b[14..16].copy_from_slice(&self.height.to_le_bytes());
        b[16] = self.pixel_format;
        b[17] = self.rssi_dbm as u8;
        b[18..20].copy_from_slice(&self.radio_expected.to_le_bytes());
        b[20..22].copy_from_slice(&self.radio_received.to_le_bytes());
        b
    }

    /// Whether the console can use this frame's image: a supported size, square, RGB565.
    /// Frames that parse but fail this are logged as `bad_frame`.
    #[must_use]
    pub fn is_supported(&self) -> bool {
        matches!(self.width, 240 | 480)
            && self.height == self.width
            && self.pixel_format == PIXEL_FORMAT_RGB565
    }
}

/// A zero-copy view of a FRAME payload whose length matches its dimensions.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// fixed fields
    pub header: FrameHeader,
    /// line-valid bitmap, ⌈height/8⌉ bytes
    pub line_valid: &'a [u8],
    /// `width·height·2` bytes of RGB565, row-major, rows 0–3 the force block
    pub pixels: &'a [u8],
}

impl<'a> FrameView<'a> {
    /// Views a FRAME payload; its length must equal `24 + ⌈h/8⌉ + 2wh` exactly.
    pub fn parse(payload: &'a [u8]) -> Result<Self> {
        let header = FrameHeader::decode(payload)?;
        let (w, h) = (usize::from(header.width), usize::from(header.height));
        let need = payload_len(w, h);
        if payload.len() != need {
            return Err(Error::FrameLength {
                width: header.width,
                height: header.height,
                len: payload.len(),
                need,
            });
        }
        let bm_end = HEADER_LEN + bitmap_len(h);
        Ok(Self {
            header,
            line_valid: &payload[HEADER_LEN..bm_end],
            pixels: &payload[bm_end..],
        })
    }

    /// Width in pixels.
    #[must_use]
    pub fn width(&self) -> usize {
        usize::from(self.header.width)
    }

    /// Height in pixels.
    #[must_use]
    pub fn height(&self) -> usize {
        usize::from(self.header.height)
    }

    /// Whether row `r` arrived whole (bit `r % 8` of byte `r / 8`).
    #[must_use]
    pub fn row_valid(&self, r: usize) -> bool {
        self.line_valid
            .get(r / 8)
            .is_some_and(|b| b >> (r % 8) & 1 == 1)
    }

    /// How many rows the radio lost.
    #[must_use]
    pub fn lost_rows(&self) -> usize {
        (0..self.height()).filter(|&r| !self.row_valid(r)).count()
    }

    /// The bytes of row `r`.
    #[must_use]
    pub fn row(&self, r: usize) -> &'a [u8] {
        let stride = self.width() * 2;
        &self.pixels[r * stride..(r + 1) * stride]
    }

    /// The bytes of rows 0–3, where the force block lives.
    #[must_use]
    pub fn force_rows(&self) -> &'a [u8] {
        let n = (FORCE_ROWS * self.width() * 2).min(self.pixels.len());
        &self.pixels[..n]
    }
}

/// Appends a whole FRAME packet.
///
/// `line_valid` is the bitmap (⌈height/8⌉ bytes) and `pixels` the `2wh` RGB565 bytes.
pub fn encode(
    header: &FrameHeader,
    line_valid: &[u8],
    pixels: &[u8],
    out: &mut Vec<u8>,
) -> Result<()> {
    let (w, h) = (usize::from(header.width), usize::from(header.height));
    if pixels.len() != w * h * 2 {
        return Err(Error::PixelLength {
            width: header.width,
            height: header.height,
            len: pixels.len(),
            need: w * h * 2,
        });
    }
    if line_valid.len() != bitmap_len(h) {
        return Err(Error::ShortPayload {
            kind: "FRAME bitmap",
            len: line_valid.len(),
            need: bitmap_len(h),
        });
    }
    let mut payload = Vec::with_capacity(payload_len(w, h));
    payload.extend_from_slice(&header.to_bytes());
    payload.extend_from_slice(line_valid);
    payload.extend_from_slice(pixels);
    packet::encode(PacketType::Frame, &payload, out)
}

/// A bitmap with every one of `height` rows valid except those in `lost`.
#[must_use]
pub fn bitmap_with_lost(height: usize, lost: impl IntoIterator<Item = usize>) -> Vec<u8> {
    let mut bm = vec![0u8; bitmap_len(height)];
    for r in 0..height {
        bm[r / 8] |= 1 << (r % 8);
    }
    for r in lost {
        if r < height {
            bm[r / 8] &= !(1 << (r % 8));
        }
    }
    bm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_of_the_two_resolutions() {
        assert_eq!(payload_len(240, 240), 24 + 30 + 115_200);
        assert_eq!(payload_len(480, 480), 24 + 60 + 460_800);
    }

    #[test]
    fn view_reads_rows_and_bitmap() {
        let h = FrameHeader {
            frame_seq: 7,
            device_time_us: 99,
            width: 240,
            height: 240,
            pixel_format: 1,
            rssi_dbm: -60,
            radio_expected: 480,
            radio_received: 479,
        };
        let bm = bitmap_with_lost(240, [5, 239]);
        let mut px = vec![0u8; 240 * 240 * 2];
        px[240 * 2 * 6] = 0xAB;
        let mut out = Vec::new();
        encode(&h, &bm, &px, &mut out).unwrap();
        let payload = &out[8..out.len() - 4];
        let v = FrameView::parse(payload).unwrap();
        assert_eq!(v.header, h);
        assert_eq!(v.lost_rows(), 2);
        assert!(!v.row_valid(5) && v.row_valid(6) && !v.row_valid(239));
        assert_eq!(v.row(6)[0], 0xAB);
        assert_eq!(v.force_rows().len(), 4 * 480);
        assert!(FrameView::parse(&payload[..payload.len() - 1]).is_err());
    }
}
