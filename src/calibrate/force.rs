//! Force calibration.
