//! The command-line choice of a receiver, shared by `record` and the console.

use clap::Args;

use crate::link::Connector;
use crate::link::devices::{self, DeviceKind};
use crate::link::serial::SerialConnector;
use crate::link::usb::{UsbConnector, UsbSelector};

/// `--port PATH` or `--usb [VID:PID[:SERIAL]]`.
#[derive(Debug, Args, Clone)]
pub struct LinkArgs {
    /// Serial port of a CDC-ACM receiver (or a pseudo-terminal).
    #[arg(long, env = "KNEEBENCH_PORT", conflicts_with = "usb")]
    pub port: Option<String>,
    /// A vendor-bulk receiver, optionally VID:PID[:SERIAL] in hex (default 1209:000a).
    #[arg(long, env = "KNEEBENCH_USB", num_args = 0..=1, default_missing_value = "")]
    pub usb: Option<String>,
}

/// Which receiver to use.
pub enum Choice {
    /// open this one
    Connector(Box<dyn Connector>),
    /// no receiver found: the caller decides (the console runs the simulator)
    None,
    /// several receivers: the user must choose
    Several(Vec<String>),
}

impl LinkArgs {
    /// The connector the arguments name, or the only receiver present.
    pub fn choose(&self) -> anyhow::Result<Choice> {
        if let Some(p) = &self.port {
            return Ok(Choice::Connector(Box::new(SerialConnector {
                path: p.clone(),
            })));
        }
        if let Some(u) = &self.usb {
            let selector: UsbSelector = u.parse().map_err(anyhow::Error::msg)?;
            return Ok(Choice::Connector(Box::new(UsbConnector { selector })));
        }
        let found = devices::scan();
        let rx = devices::receivers(&found);
        Ok(match rx.as_slice() {
            [] => Choice::None,
            [one] => match one.kind {
                DeviceKind::ReceiverUsb => Choice::Connector(Box::new(UsbConnector {
                    selector: UsbSelector {
                        serial: one.serial.clone(),
                        ..UsbSelector::default()
                    },
                })),
                _ => Choice::Connector(Box::new(SerialConnector {
                    path: one.path.clone(),
                })),
            },
            many => Choice::Several(many.iter().map(|d| d.path.clone()).collect()),
        })
    }
}
