//! Provenance of a calibrated profile section: when, from what and with what residuals
//! (`[[provenance]]` in the profile, [`crate::profile::Provenance`]).

use std::io::Read;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use crate::profile::{InputFile, Profile, Provenance};

/// Size and CRC-32 of a file, read in pieces (captures are large).
pub fn input_file(path: &Path) -> std::io::Result<InputFile> {
    let mut f = std::fs::File::open(path)?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok(InputFile {
        path: path.display().to_string(),
        bytes,
        crc32: format!("{:08x}", hasher.finalize()),
    })
}

/// `YYYY-MM-DDTHH:MM:SSZ` of a time.
#[must_use]
pub fn rfc3339_utc(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil-from-days
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Puts `entry` into the profile, replacing an earlier one for the same section.
pub fn record(profile: &mut Profile, entry: Provenance) {
    profile.provenance.retain(|p| p.section != entry.section);
    profile.provenance.push(entry);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_by_hand() {
        assert_eq!(rfc3339_utc(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        let t = UNIX_EPOCH + std::time::Duration::from_secs(1_767_225_600 + 86_400 * 59 + 3_723);
        assert_eq!(rfc3339_utc(t), "2026-03-01T01:02:03Z");
        let leap = UNIX_EPOCH + std::time::Duration::from_secs(951_782_400);
        assert_eq!(rfc3339_utc(leap), "2000-02-29T00:00:00Z");
    }
}
