//! `run.json`: a run's provenance (what was run, on what, by which build) and its
//! counts, written beside the logs so a later `kneebench diff` can tell whether two
//! runs are comparable and what differs between them.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Error, Result};

/// The file's name inside a run's directory.
pub const RUN_FILE: &str = "run.json";

/// The build: the crate's version and the git commit it was built from (unknown
/// when built outside a repository).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Version {
    /// `CARGO_PKG_VERSION`
    #[serde(rename = "crate")]
    pub krate: String,
    /// `git rev-parse HEAD` at build time
    pub commit: Option<String>,
}

impl Version {
    /// This binary's.
    #[must_use]
    pub fn current() -> Self {
        Self {
            krate: env!("CARGO_PKG_VERSION").to_owned(),
            commit: option_env!("KNEEBENCH_GIT_COMMIT").map(str::to_owned),
        }
    }
}

/// Frames by status.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameCounts {
    /// rows of `frames.csv`
    pub total: u64,
    /// `status=ok`
    pub ok: u64,
    /// `status=no_pose`
    pub no_pose: u64,
    /// `status=bad_frame`
    pub bad_frame: u64,
}

/// What went wrong in the stream, counted (never fatal).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Damage {
    /// every damage event of the parser (garbage bytes apart)
    pub events: u64,
    /// CRC-32 mismatches
    pub bad_crc: u64,
    /// good CRC, non-zero flags
    pub bad_flags: u64,
    /// declared lengths over 1 MiB
    pub too_long: u64,
    /// unknown packet types
    pub unknown_type: u64,
    /// payloads too short for their type
    pub short_payload: u64,
    /// a packet cut off by the end of the capture
    pub truncated: u64,
    /// bytes outside every packet
    pub garbage_bytes: u64,
    /// force blocks refused by their checks
    pub force_blocks_rejected: u64,
    /// a zstd stream that ended early or was damaged, with the decoder's words
    pub compressed_stream_cut: Option<String>,
}

impl Damage {
    /// From the reader's counters and the analyzer's force-block count.
    #[must_use]
    pub fn new(read: &crate::capture::ReadReport, force_blocks_rejected: u64) -> Self {
        Self {
            compressed_stream_cut: read.compression_damage.clone(),
            ..Self::of_stream(&read.parse, force_blocks_rejected)
        }
    }

    /// From a live stream's parser counters and the analyzer's force-block count.
    #[must_use]
    pub fn of_stream(p: &crate::protocol::ParseStats, force_blocks_rejected: u64) -> Self {
        Self {
            events: p.damage_events(),
            bad_crc: p.bad_crc,
            bad_flags: p.bad_flags,
            too_long: p.too_long,
            unknown_type: p.unknown_type,
            short_payload: p.short_payload,
            truncated: p.truncated,
            garbage_bytes: p.garbage_bytes,
            force_blocks_rejected,
            compressed_stream_cut: None,
        }
    }
}

/// The contents of `run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// the build that made the run
    pub version: Version,
    /// the command (`replay`)
    pub command: String,
    /// the capture as named on the command line
    pub capture: String,
    /// SHA-256 of the capture file as it lies on disk (compressed or not)
    pub capture_sha256: String,
    /// its size in bytes
    pub capture_bytes: u64,
    /// whether it is zstd-compressed
    pub capture_compressed: bool,
    /// the profile as named on the command line
    pub profile: String,
    /// where it was found
    pub profile_path: String,
    /// SHA-256 of the profile's text
    pub profile_sha256: String,
    /// the profile's own name (`name` in it)
    #[serde(default)]
    pub profile_name: String,
    /// how the profile's sections were measured (its `[[provenance]]`: the camera's
    /// and the force sensors' calibration residuals)
    #[serde(default)]
    pub provenance: Vec<crate::profile::Provenance>,
    /// the limits the profile declares for a commissioning certificate
    #[serde(default)]
    pub acceptance: crate::profile::AcceptanceSection,
    /// the profile's seated height of the platform, mm (the `t_z` of a setting)
    #[serde(default)]
    pub seated_height_mm: Option<f64>,
    /// the receiver's identity from its last INFO (serial, firmware, paired device)
    #[serde(default)]
    pub receiver: Option<crate::protocol::Info>,
    /// the pose method
    pub method: String,
    /// every option of the command line that is not a path of the run itself
    pub options: BTreeMap<String, String>,
    /// when the run started, UTC, `YYYY-MM-DDTHH:MM:SSZ`
    pub started_utc: String,
    /// how long it took, s
    pub elapsed_s: f64,
    /// frames by status
    pub frames: FrameCounts,
    /// damage counted in the stream
    pub damage: Damage,
}

impl RunInfo {
    /// A run of `command` by this build on `profile` (named `profile_arg` on the
    /// command line, found as `source`) with `method`; the capture, options, times and
    /// counts are the caller's to fill in.
    #[must_use]
    pub fn new(
        command: &str,
        profile_arg: &str,
        profile: &crate::profile::Profile,
        source: &crate::profile::ProfileSource,
        method: &str,
    ) -> Self {
        Self {
            version: Version::current(),
            command: command.to_owned(),
            capture: String::new(),
            capture_sha256: String::new(),
            capture_bytes: 0,
            capture_compressed: false,
            profile: profile_arg.to_owned(),
            profile_path: source.path.display().to_string(),
            profile_sha256: sha256_hex(source.text.as_bytes()),
            profile_name: profile.name.clone(),
            provenance: profile.provenance.clone(),
            acceptance: profile.acceptance,
            seated_height_mm: Some(profile.platform.seated_height_mm),
            receiver: None,
            method: method.to_owned(),
            options: BTreeMap::from([
                ("method".to_owned(), method.to_owned()),
                ("profile".to_owned(), profile_arg.to_owned()),
            ]),
            started_utc: String::new(),
            elapsed_s: 0.0,
            frames: FrameCounts::default(),
            damage: Damage::default(),
        }
    }

    /// Writes `dir/run.json` (through a temporary file, so a reader never sees half).
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json(&dir.join(RUN_FILE), self)
    }

    /// Reads `dir/run.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(RUN_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| Error::Io {
            path,
            source: std::io::Error::other(e),
        })
    }
}

/// Writes `value` as pretty JSON with a final newline, whole (through a temporary
/// file renamed into place).
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| Error::Io {
        path: path.to_owned(),
        source: e.into(),
    })?;
    text.push('\n');
    super::write_atomic(path, text.as_bytes())
}

/// SHA-256 of a file, read in pieces (captures are large), lowercase hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest as _;
    use std::io::Read as _;
    let io = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 18];
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(crate::capture::hex(&h.finalize()))
}

/// SHA-256 of bytes, lowercase hex.
#[must_use]
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    crate::capture::hex(&sha2::Sha256::digest(bytes))
}
