//! RGB565 pixels in the OV7670 byte order: first byte `RRRRRGGG`, second `GGGBBBBB`.
//!
//! The vision chain works on the G channel (6 bits, the finest, as in the paper's
//! Multi-Scale Retinex on G); the display uses all three. Fields are widened to
//! 8 bits by bit replication so full scale maps to 255.

/// The three fields of one pixel, unwidened (R 0–31, G 0–63, B 0–31).
#[must_use]
pub const fn fields(hi: u8, lo: u8) -> (u8, u8, u8) {
    let v = (hi as u16) << 8 | lo as u16;
    ((v >> 11) as u8 & 31, (v >> 5) as u8 & 63, v as u8 & 31)
}

/// One pixel widened to 8-bit RGB.
#[must_use]
pub const fn rgb8(hi: u8, lo: u8) -> [u8; 3] {
    let (r, g, b) = fields(hi, lo);
    [r << 3 | r >> 2, g << 2 | g >> 4, b << 3 | b >> 2]
}

/// The G channel of one pixel, widened to 8 bits.
#[must_use]
pub const fn green8(hi: u8, lo: u8) -> u8 {
    let g = (hi & 0x07) << 3 | lo >> 5;
    g << 2 | g >> 4
}

/// Packs 8-bit RGB into the two wire bytes, rounding each field to nearest.
#[must_use]
pub fn pack_rgb8(r: u8, g: u8, b: u8) -> [u8; 2] {
    let r5 = (u16::from(r) * 31 + 127) / 255;
    let g6 = (u16::from(g) * 63 + 127) / 255;
    let b5 = (u16::from(b) * 31 + 127) / 255;
    (r5 << 11 | g6 << 5 | b5).to_be_bytes()
}

/// The G channel of a run of pixels (two bytes each) into `out`, widened to 8 bits.
pub fn green_into(pixels: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(pixels.chunks_exact(2).map(|p| green8(p[0], p[1])));
}

/// All three channels of a run of pixels into `out` (RGB, 3 bytes a pixel).
pub fn rgb_into(pixels: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(pixels.len() / 2 * 3);
    for p in pixels.chunks_exact(2) {
        out.extend_from_slice(&rgb8(p[0], p[1]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literal_pixels() {
        // pure red, green, blue and white in OV7670 order
        assert_eq!(rgb8(0xF8, 0x00), [255, 0, 0]);
        assert_eq!(rgb8(0x07, 0xE0), [0, 255, 0]);
        assert_eq!(rgb8(0x00, 0x1F), [0, 0, 255]);
        assert_eq!(rgb8(0xFF, 0xFF), [255, 255, 255]);
        // G = 0b100001 split across the two bytes: 100 | 001
        assert_eq!(fields(0x04, 0x20), (0, 33, 0));
        assert_eq!(green8(0x04, 0x20), 33 << 2 | 33 >> 4);
    }

    #[test]
    fn pack_then_unpack_is_within_quantisation() {
        for v in (0..=255u8).step_by(3) {
            let [hi, lo] = pack_rgb8(v, v, v);
            let [r, g, b] = rgb8(hi, lo);
            assert!(i16::from(r).abs_diff(i16::from(v)) <= 4);
            assert!(i16::from(g).abs_diff(i16::from(v)) <= 2);
            assert!(i16::from(b).abs_diff(i16::from(v)) <= 4);
            assert_eq!(green8(hi, lo), g);
        }
    }
}
