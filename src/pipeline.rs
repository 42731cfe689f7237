//! Assembles the per-frame processing chain for a profile: the [`Analyzer`] with the
//! vision + pose stage this build has. Live link and replay both call this, so they
//! always process frames identically.

use crate::analysis::Analyzer;
use crate::profile::Profile;

/// The analyzer every command uses.
#[must_use]
pub fn analyzer(profile: Profile) -> Analyzer {
    Analyzer::new(profile)
}
