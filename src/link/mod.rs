//! The receiver link: byte sources behind one trait, and how to find receivers.
//!
//! Both USB personalities of the receiver carry the same byte stream (spec §1):
//! CDC-ACM is a serial port opened with `serialport` ([`serial`]), vendor bulk is
//! interface 0 with bulk IN `0x81` / OUT `0x01`, opened with `nusb` ([`usb`]). Each is a
//! [`Connector`] that opens a [`LinkSource`]; everything above — parsing, recording,
//! reconnecting, the screen — sees only the trait, and is tested with pseudo-terminals
//! and in-memory sources. The `nusb` path cannot be exercised on machines without a USB
//! subsystem; it is kept thin (open, claim, read, write).

pub mod devices;
pub mod serial;
pub mod sim_source;
pub mod usb;

use std::io;

/// The receiver's USB vendor ID (pid.codes).
pub const RECEIVER_VID: u16 = 0x1209;
/// The receiver's USB product ID.
pub const RECEIVER_PID: u16 = 0x000A;

/// An open byte stream to a receiver.
pub trait LinkSource: Send {
    /// What it is, for the screen and the log (e.g. `/dev/ttyACM0`).
    fn describe(&self) -> String;
    /// Reads what has arrived, waiting a short while (about 100 ms) at most.
    /// `Ok(0)` means nothing arrived in time; an error means the link is gone.
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize>;
    /// Sends host command bytes.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
}

/// Opens (and reopens, after a loss) a [`LinkSource`].
pub trait Connector: Send {
    /// What it connects to.
    fn describe(&self) -> String;
    /// Tries once to open the link.
    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>>;
}

/// The link's condition, as the screen names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkState {
    /// opening for the first time
    Connecting,
    /// bytes are flowing
    Streaming,
    /// the link went away (unplug, silence, error), with why
    Lost(String),
    /// waiting to try again
    Reconnecting {
        /// attempts so far
        attempt: u32,
        /// the last error
        reason: String,
    },
    /// stopped on request
    Stopped,
}

impl std::fmt::Display for LinkState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Connecting => write!(f, "connecting"),
            Self::Streaming => write!(f, "streaming"),
            Self::Lost(why) => write!(f, "lost: {why}"),
            Self::Reconnecting { attempt, reason } => {
                write!(f, "reconnecting (attempt {attempt}): {reason}")
            }
            Self::Stopped => write!(f, "stopped"),
        }
    }
}

/// Maps a read timeout to "nothing yet" and everything else to itself.
pub(crate) fn quiet_on_timeout(r: io::Result<usize>) -> io::Result<usize> {
    match r {
        Err(e)
            if matches!(
                e.kind(),
                io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
            ) =>
        {
            Ok(0)
        }
        Ok(0) => Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            "the port closed",
        )),
        other => other,
    }
}

/// A connector whose first link is already open: a caller that tried once itself
/// (to report a failure at once) hands on what it opened; reconnections go to the
/// connector as usual.
pub struct Opened {
    first: Option<Box<dyn LinkSource>>,
    connector: Box<dyn Connector>,
}

impl Opened {
    /// `first`, then `connector` for every later connection.
    #[must_use]
    pub fn new(first: Box<dyn LinkSource>, connector: Box<dyn Connector>) -> Self {
        Self {
            first: Some(first),
            connector,
        }
    }
}

impl Connector for Opened {
    fn describe(&self) -> String {
        self.connector.describe()
    }

    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>> {
        match self.first.take() {
            Some(s) => Ok(s),
            None => self.connector.connect(),
        }
    }
}
