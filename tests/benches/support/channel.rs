//! The link benches' source: the simulator's bytes handed over a channel, so the
//! benches time the processing, not a serial port. Included by `live.rs` and
//! `screen.rs` with `#[path]`.

use std::io;
use std::sync::mpsc;
use std::time::Duration;

use kneebench::link::{Connector, LinkSource};

/// Reads what the bench thread sends; end of stream when it hangs up.
pub struct ChannelSource(mpsc::Receiver<Vec<u8>>, Vec<u8>);

impl LinkSource for ChannelSource {
    fn describe(&self) -> String {
        "bench channel".into()
    }
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.1.is_empty() {
            match self.0.recv_timeout(Duration::from_millis(100)) {
                Ok(b) => self.1 = b,
                Err(mpsc::RecvTimeoutError::Timeout) => return Ok(0),
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(io::ErrorKind::UnexpectedEof.into());
                }
            }
        }
        let n = buf.len().min(self.1.len());
        buf[..n].copy_from_slice(&self.1[..n]);
        self.1.drain(..n);
        Ok(n)
    }
    fn send(&mut self, _: &[u8]) -> io::Result<()> {
        Ok(())
    }
}

/// Connects once, to the channel.
pub struct ChannelConnector(pub Option<mpsc::Receiver<Vec<u8>>>);

impl Connector for ChannelConnector {
    fn describe(&self) -> String {
        "bench channel".into()
    }
    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>> {
        let rx = self
            .0
            .take()
            .ok_or_else(|| io::Error::other("connected once"))?;
        Ok(Box::new(ChannelSource(rx, Vec::new())))
    }
}
