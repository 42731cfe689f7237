//! The CDC-ACM personality: a serial port (the baud rate is ignored by the receiver).

use std::io::{self, Read, Write};
use std::time::Duration;

use super::{Connector, LinkSource, quiet_on_timeout};

/// How long one read waits for bytes.
const READ_TIMEOUT: Duration = Duration::from_millis(100);

/// An open serial port.
pub struct SerialSource {
    path: String,
    port: Box<dyn serialport::SerialPort>,
}

impl LinkSource for SerialSource {
    fn describe(&self) -> String {
        self.path.clone()
    }

    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        quiet_on_timeout(self.port.read(buf))
    }

    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)?;
        self.port.flush()
    }
}

/// Opens a serial port by path.
#[derive(Debug, Clone)]
pub struct SerialConnector {
    /// e.g. `/dev/ttyACM0`, or a pseudo-terminal
    pub path: String,
}

impl Connector for SerialConnector {
    fn describe(&self) -> String {
        format!("serial {}", self.path)
    }

    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>> {
        let port = serialport::new(&self.path, 115_200)
            .timeout(READ_TIMEOUT)
            .open()
            .map_err(|e| io::Error::other(format!("serial port {:?}: {e}", self.path)))?;
        Ok(Box::new(SerialSource {
            path: self.path.clone(),
            port,
        }))
    }
}
