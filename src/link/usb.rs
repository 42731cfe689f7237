//! The vendor-bulk personality through `nusb`: interface 0, bulk IN `0x81` with several
//! transfers in flight, bulk OUT `0x01`.
//!
//! Kept thin on purpose: machines without a USB subsystem (CI) cannot open a device, so
//! everything above this file is tested through [`LinkSource`] with other sources.
//! How to check it against a receiver is in the README.

use std::io::{self, Read, Write};
use std::time::Duration;

use nusb::MaybeFuture;
use nusb::transfer::{Bulk, In, Out};

use super::{Connector, LinkSource, RECEIVER_PID, RECEIVER_VID, quiet_on_timeout};

/// Bulk IN endpoint.
pub const EP_IN: u8 = 0x81;
/// Bulk OUT endpoint.
pub const EP_OUT: u8 = 0x01;
/// IN transfers kept in flight, so the receiver never waits on the host.
const TRANSFERS_IN_FLIGHT: usize = 8;
/// Bytes per IN transfer (32 max-size packets).
const TRANSFER_BYTES: usize = 16 * 1024;

/// Which USB device to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbSelector {
    /// vendor ID
    pub vid: u16,
    /// product ID
    pub pid: u16,
    /// serial number, if one must match
    pub serial: Option<String>,
}

impl Default for UsbSelector {
    fn default() -> Self {
        Self {
            vid: RECEIVER_VID,
            pid: RECEIVER_PID,
            serial: None,
        }
    }
}

impl std::str::FromStr for UsbSelector {
    type Err = String;

    /// `VID:PID[:SERIAL]` in hex, e.g. `1209:000a:KBRX-000123`; empty = the receiver's.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.is_empty() {
            return Ok(Self::default());
        }
        let mut parts = s.splitn(3, ':');
        let hex = |p: Option<&str>, what: &str| {
            let p = p.ok_or_else(|| {
                format!("usb selector {s:?} has no {what} (expected VID:PID[:SERIAL])")
            })?;
            u16::from_str_radix(p.trim_start_matches("0x"), 16)
                .map_err(|_| format!("usb selector {s:?}: {what} {p:?} is not hex"))
        };
        let vid = hex(parts.next(), "vendor id")?;
        let pid = hex(parts.next(), "product id")?;
        Ok(Self {
            vid,
            pid,
            serial: parts.next().map(str::to_owned),
        })
    }
}

/// An open vendor-bulk receiver.
pub struct UsbSource {
    name: String,
    reader: nusb::io::EndpointRead<Bulk>,
    writer: nusb::io::EndpointWrite<Bulk>,
}

impl LinkSource for UsbSource {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        quiet_on_timeout(Read::read(&mut self.reader, buf))
    }

    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.writer.write_all(bytes)?;
        self.writer.flush()
    }
}

/// Opens the first device matching a selector.
#[derive(Debug, Clone, Default)]
pub struct UsbConnector {
    /// which device
    pub selector: UsbSelector,
}

impl Connector for UsbConnector {
    fn describe(&self) -> String {
        format!("usb {:04x}:{:04x}", self.selector.vid, self.selector.pid)
    }

    fn connect(&mut self) -> io::Result<Box<dyn LinkSource>> {
        let sel = &self.selector;
        let info = nusb::list_devices()
            .wait()
            .map_err(io::Error::other)?
            .find(|d| {
                d.vendor_id() == sel.vid
                    && d.product_id() == sel.pid
                    && sel
                        .serial
                        .as_deref()
                        .is_none_or(|s| d.serial_number() == Some(s))
            })
            .ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::NotFound,
                    format!("no usb device {:04x}:{:04x}", sel.vid, sel.pid),
                )
            })?;
        let name = format!(
            "usb {:04x}:{:04x} {}",
            sel.vid,
            sel.pid,
            info.serial_number().unwrap_or("?")
        );
        let device = info.open().wait().map_err(io::Error::other)?;
        let iface = device.claim_interface(0).wait().map_err(io::Error::other)?;
        let mut reader = iface
            .endpoint::<Bulk, In>(EP_IN)
            .map_err(io::Error::other)?
            .reader(TRANSFER_BYTES)
            .with_num_transfers(TRANSFERS_IN_FLIGHT);
        reader.set_read_timeout(Duration::from_millis(100));
        let writer = iface
            .endpoint::<Bulk, Out>(EP_OUT)
            .map_err(io::Error::other)?
            .writer(512);
        Ok(Box::new(UsbSource {
            name,
            reader,
            writer,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selectors() {
        assert_eq!("".parse::<UsbSelector>().unwrap(), UsbSelector::default());
        let s: UsbSelector = "1209:000a:KBRX-1".parse().unwrap();
        assert_eq!(
            (s.vid, s.pid, s.serial.as_deref()),
            (0x1209, 0x000A, Some("KBRX-1"))
        );
        let e = "12z9:000a".parse::<UsbSelector>().unwrap_err();
        assert!(e.contains("\"12z9\" is not hex"), "{e}");
        assert!(
            "1209"
                .parse::<UsbSelector>()
                .unwrap_err()
                .contains("no product id")
        );
    }
}
