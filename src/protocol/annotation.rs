//! ANNOTATION packets (`0x81`, spec §5): the ground truth in force from that point of
//! the stream on.
//!
//! The payload is a UTF-8 JSON object; `kind` is required. `setting` carries the
//! platform setting read from its scales (and optional known loads), `moving` marks
//! frames taken while the platform moves. Unknown keys are ignored.

use serde::{Deserialize, Serialize};

/// A platform setting, as read from the scales.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Setting {
    /// pitch θ, degrees
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch_deg: Option<f64>,
    /// yaw ψ, degrees
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_deg: Option<f64>,
    /// mediolateral translation, mm
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tx_mm: Option<f64>,
    /// free-text label
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// known medial load, N
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub medial_n: Option<f64>,
    /// known lateral load, N
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lateral_n: Option<f64>,
    /// known loads on the six sensors, N (force calibration)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel_n: Option<[f64; 6]>,
}

/// What an ANNOTATION says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Annotation {
    /// a platform setting in force from here on
    Setting(Setting),
    /// the platform is moving: frames are logged, left out of statistics
    Moving {
        /// free-text label
        #[serde(default, skip_serializing_if = "Option::is_none")]
        label: Option<String>,
    },
}

/// Why an ANNOTATION payload was not understood.
#[derive(Debug, thiserror::Error)]
pub enum AnnotationError {
    /// Not UTF-8 JSON, not an object, no `kind`, an unknown `kind` or a mistyped key.
    #[error("annotation {snippet:?} is not understood: {reason}")]
    Invalid {
        /// the start of the payload, for the message
        snippet: String,
        /// what serde said
        reason: String,
    },
}

impl Annotation {
    /// Parses an ANNOTATION payload.
    pub fn decode(payload: &[u8]) -> Result<Self, AnnotationError> {
        serde_json::from_slice(payload).map_err(|e| {
            let text = String::from_utf8_lossy(payload);
            let snippet: String = text.chars().take(60).collect();
            AnnotationError::Invalid {
                snippet,
                reason: e.to_string(),
            }
        })
    }

    /// The compact JSON payload.
    #[must_use]
    pub fn to_payload(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("annotations always serialise")
    }

    /// Appends the whole ANNOTATION packet.
    pub fn encode(&self, out: &mut Vec<u8>) -> super::Result<()> {
        super::packet::encode(super::PacketType::Annotation, &self.to_payload(), out)
    }

    /// Its label, if any.
    #[must_use]
    pub fn label(&self) -> Option<&str> {
        match self {
            Self::Setting(s) => s.label.as_deref(),
            Self::Moving { label } => label.as_deref(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_specs_examples() {
        let a = Annotation::decode(
            br#"{"kind": "setting", "pitch_deg": 30.0, "yaw_deg": -5.0, "tx_mm": 10.0,
 "label": "p30 y-5 t10", "medial_n": 40.0, "lateral_n": 35.0}"#,
        )
        .unwrap();
        let Annotation::Setting(s) = &a else {
            panic!("{a:?}")
        };
        assert_eq!(
            (s.pitch_deg, s.yaw_deg, s.tx_mm),
            (Some(30.0), Some(-5.0), Some(10.0))
        );
        assert_eq!((s.medial_n, s.lateral_n), (Some(40.0), Some(35.0)));
        assert_eq!(a.label(), Some("p30 y-5 t10"));
        let m = Annotation::decode(br#"{"kind": "moving", "label": "platform moving"}"#).unwrap();
        assert_eq!(
            m,
            Annotation::Moving {
                label: Some("platform moving".into())
            }
        );
        assert_eq!(Annotation::decode(&a.to_payload()).unwrap(), a);
    }

    #[test]
    fn unknown_keys_ignored_and_bad_input_explained() {
        let a = Annotation::decode(br#"{"kind":"setting","pitch_deg":1,"operator":"jk"}"#).unwrap();
        assert!(matches!(
            a,
            Annotation::Setting(Setting {
                pitch_deg: Some(1.0),
                ..
            })
        ));
        for bad in [
            &b"{\"pitch_deg\":1}"[..],
            b"[1]",
            b"\xFF",
            br#"{"kind":"dance"}"#,
        ] {
            let e = Annotation::decode(bad).unwrap_err().to_string();
            assert!(e.starts_with("annotation "), "{e}");
        }
        let c = Annotation::decode(br#"{"kind":"setting","channel_n":[1,2,3,4,5,6]}"#).unwrap();
        assert!(matches!(
            c,
            Annotation::Setting(Setting {
                channel_n: Some(_),
                ..
            })
        ));
    }
}
