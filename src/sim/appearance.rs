//! How the images look: lighting, lens and sensor effects, and the radio, each
//! adjustable, with the three presets `clean`, `bench` and `harsh`.
//!
//! Intensities are linear, 0 = black, 1 = full scale of the sensor. The spacer's
//! four LEDs sit around the lens behind a diffusing shell, so light and camera are
//! (nearly) co-located: diffuse light falls off with the cosine of incidence and the
//! square of distance, and the polished metal's highlight is a band where the
//! surface normal points back at the lens (`reference-device.md` §3).

use std::str::FromStr;

use super::{Error, Result};

/// Every adjustable effect of an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Appearance {
    /// overall LED exposure (scales all lit surfaces)
    pub exposure: f32,
    /// diffuse reflectance of the polished metal
    pub metal_albedo: f32,
    /// diffuse reflectance of the matt black markers
    pub marker_albedo: f32,
    /// light scattered inside the shell that reaches every lit surface (markers too),
    /// so markers stay brighter than the shell and the notch
    pub surface_ambient: f32,
    /// level of the shell interior (rays that miss the component)
    pub shell_level: f32,
    /// level seen through the notch between the condyles
    pub notch_level: f32,
    /// strength of the specular highlight on bare metal (0 = none)
    pub highlight: f32,
    /// sharpness of the highlight: `cos(normal, view)^shininess`
    pub shininess: f32,
    /// vignetting: brightness falls by this fraction at the image circle's edge
    pub vignetting: f32,
    /// amplitude of the slowly varying, fixed unevenness of the LED light (fraction)
    pub unevenness: f32,
    /// defocus blur, Gaussian σ in pixels at 240² (scaled with resolution; 0 = sharp)
    pub defocus_px: f32,
    /// read noise σ, in full-scale units (8/255 is the spec's harsh figure)
    pub noise_sigma: f32,
    /// shot noise: variance added per unit of intensity (`σ² = read² + shot · I`)
    pub shot_noise: f32,
    /// supersampling grid per side at edge pixels (1 = none)
    pub supersampling: u8,
    /// the lens's image circle, degrees off axis; pixels beyond it are black
    pub image_circle_deg: f64,
    /// seed of the fixed unevenness pattern (a property of the device, not the frame)
    pub pattern_seed: u64,
}

impl Appearance {
    /// The brightest a noise-free pixel can be: ambient, diffuse and highlight at
    /// normal incidence at the reference distance, at full exposure.
    #[must_use]
    pub fn brightest(&self) -> f32 {
        self.exposure * (self.surface_ambient + self.metal_albedo + self.highlight)
    }

    /// The sensor noise σ at an intensity: `√(read² + shot · I)`.
    #[must_use]
    pub fn noise_sigma_at(&self, intensity: f32) -> f32 {
        (self.noise_sigma * self.noise_sigma + self.shot_noise * intensity.max(0.0)).sqrt()
    }
}

/// The image circle used when nothing else is said: pixels whose ray is this far off
/// the optical axis, or farther, are black.
pub const DEFAULT_IMAGE_CIRCLE_DEG: f64 = 88.0;

/// The radio link's quality, which sets how many rows are lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Radio {
    /// mean RSSI, dBm
    pub rssi_dbm: f64,
    /// frame-to-frame RSSI fluctuation, dB (σ of a slow random walk's step)
    pub rssi_jitter_db: f64,
    /// RSSI at which half the radio packets are lost, dBm
    pub loss_midpoint_dbm: f64,
    /// how sharply loss rises as RSSI falls, dB
    pub loss_slope_db: f64,
    /// fraction of the lost radio packets that arrived with a bad CRC (the rest never
    /// arrived); these count in STATUS `radio_crc_fail`
    pub crc_fail_share: f64,
    /// `false` makes the link perfect whatever the RSSI (the `clean` preset)
    pub lossy: bool,
}

impl Radio {
    /// Probability that one radio packet (one image row) is lost at an RSSI: a
    /// logistic fall-off around the midpoint, the usual shape of a packet error rate
    /// against signal strength.
    #[must_use]
    pub fn loss_probability(&self, rssi_dbm: f64) -> f64 {
        if !self.lossy {
            return 0.0;
        }
        1.0 / (1.0 + ((rssi_dbm - self.loss_midpoint_dbm) / self.loss_slope_db).exp())
    }
}

/// The named presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Preset {
    /// no noise, no blur, no highlights, no radio loss: for accuracy checks
    Clean,
    /// what the bench usually looks like
    #[default]
    Bench,
    /// a bad day: σ up to 8/255, strong vignetting and highlights, defocus, lost rows
    Harsh,
}

impl Preset {
    /// All presets, for tests and help text.
    pub const ALL: [Self; 3] = [Self::Clean, Self::Bench, Self::Harsh];

    /// Its name on the command line.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Clean => "clean",
            Self::Bench => "bench",
            Self::Harsh => "harsh",
        }
    }

    /// The image appearance of the preset.
    #[must_use]
    pub fn appearance(self) -> Appearance {
        let base = Appearance {
            exposure: 1.0,
            metal_albedo: 0.55,
            marker_albedo: 0.10,
            surface_ambient: 0.07,
            shell_level: 0.035,
            notch_level: 0.02,
            highlight: 0.0,
            shininess: 24.0,
            vignetting: 0.25,
            unevenness: 0.0,
            defocus_px: 0.0,
            noise_sigma: 0.0,
            shot_noise: 0.0,
            supersampling: 8,
            image_circle_deg: DEFAULT_IMAGE_CIRCLE_DEG,
            pattern_seed: 0x6b6e_6565,
        };
        match self {
            Self::Clean => base,
            Self::Bench => Appearance {
                exposure: 0.8,
                highlight: 0.25,
                vignetting: 0.45,
                unevenness: 0.12,
                defocus_px: 0.6,
                noise_sigma: 3.0 / 255.0,
                shot_noise: 0.0004,
                supersampling: 3,
                ..base
            },
            Self::Harsh => Appearance {
                exposure: 0.6,
                highlight: 0.5,
                shininess: 16.0,
                vignetting: 0.7,
                unevenness: 0.25,
                defocus_px: 1.1,
                noise_sigma: 6.0 / 255.0,
                shot_noise: 0.0004,
                supersampling: 3,
                ..base
            },
        }
    }

    /// The radio link of the preset.
    #[must_use]
    pub fn radio(self) -> Radio {
        let base = Radio {
            rssi_dbm: -55.0,
            rssi_jitter_db: 0.5,
            loss_midpoint_dbm: -88.0,
            loss_slope_db: 3.0,
            crc_fail_share: 0.4,
            lossy: true,
        };
        match self {
            Self::Clean => Radio {
                lossy: false,
                rssi_jitter_db: 0.0,
                ..base
            },
            Self::Bench => Radio {
                rssi_dbm: -66.0,
                ..base
            },
            Self::Harsh => Radio {
                rssi_dbm: -77.0,
                rssi_jitter_db: 1.5,
                ..base
            },
        }
    }
}

impl FromStr for Preset {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| Error::Parse {
                what: "preset",
                text: s.to_owned(),
                reason: "expected clean, bench or harsh".into(),
            })
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_by_name_and_their_order_of_harshness() {
        for p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
        }
        assert!(
            "dim"
                .parse::<Preset>()
                .unwrap_err()
                .to_string()
                .contains("\"dim\"")
        );
        let [c, b, h] = Preset::ALL.map(Preset::appearance);
        assert!(
            c.noise_sigma == 0.0 && b.noise_sigma < h.noise_sigma && h.noise_sigma <= 8.0 / 255.0
        );
        assert!(c.vignetting < b.vignetting && b.vignetting < h.vignetting);
        assert!(c.defocus_px < b.defocus_px && b.defocus_px < h.defocus_px);
        // reference-device.md §3: sensor noise up to σ ≈ 8/255, at any brightness
        for a in [c, b, h] {
            assert!(a.noise_sigma_at(a.brightest()) <= 8.0 / 255.0, "{a:?}");
        }
        assert!(h.noise_sigma_at(h.brightest()) > 6.5 / 255.0);
        let [rc, rb, rh] = Preset::ALL.map(Preset::radio);
        assert!(rc.loss_probability(rc.rssi_dbm) <= 0.0);
        let (pb, ph) = (
            rb.loss_probability(rb.rssi_dbm),
            rh.loss_probability(rh.rssi_dbm),
        );
        assert!(pb < ph && ph * 240.0 > 1.0 && ph < 0.1, "{pb} {ph}");
    }
}
