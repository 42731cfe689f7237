//! Finding receivers: serial ports (USB VID/PID from sysfs) and vendor-bulk devices.
//! Where the system has no `/sys/class/tty` or no USB subsystem, that kind of search
//! finds nothing instead of failing.

use nusb::MaybeFuture;

use super::{RECEIVER_PID, RECEIVER_VID};

/// How a found device is reached.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeviceKind {
    /// a receiver in its CDC-ACM personality
    ReceiverSerial,
    /// a receiver in its vendor-bulk personality
    ReceiverUsb,
    /// some other serial port
    OtherSerial,
}

/// One device found.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FoundDevice {
    /// what it is
    pub kind: DeviceKind,
    /// the port path, or `usb VID:PID`
    pub path: String,
    /// USB serial number, if known
    pub serial: Option<String>,
}

/// Every serial port and receiver USB device this machine shows.
#[must_use]
pub fn scan() -> Vec<FoundDevice> {
    let mut out = Vec::new();
    for p in serialport::available_ports().unwrap_or_default() {
        let (kind, serial) = match &p.port_type {
            serialport::SerialPortType::UsbPort(u)
                if u.vid == RECEIVER_VID && u.pid == RECEIVER_PID =>
            {
                (DeviceKind::ReceiverSerial, u.serial_number.clone())
            }
            _ => (DeviceKind::OtherSerial, None),
        };
        out.push(FoundDevice {
            kind,
            path: p.port_name,
            serial,
        });
    }
    if let Ok(devices) = nusb::list_devices().wait() {
        for d in devices.filter(|d| d.vendor_id() == RECEIVER_VID && d.product_id() == RECEIVER_PID)
        {
            // a CDC-ACM receiver shows up here too; only vendor-bulk ones are listed
            let vendor = d.interfaces().any(|i| i.class() == 0xFF);
            if vendor {
                out.push(FoundDevice {
                    kind: DeviceKind::ReceiverUsb,
                    path: format!("usb {:04x}:{:04x}", d.vendor_id(), d.product_id()),
                    serial: d.serial_number().map(str::to_owned),
                });
            }
        }
    }
    out
}

/// The receivers among what [`scan`] found.
#[must_use]
pub fn receivers(found: &[FoundDevice]) -> Vec<&FoundDevice> {
    found
        .iter()
        .filter(|d| d.kind != DeviceKind::OtherSerial)
        .collect()
}
